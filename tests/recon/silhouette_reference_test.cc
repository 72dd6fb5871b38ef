// The silhouette functions against straightforward whole-image references: CleanMask works on
// runs and crops, RawForegroundFromPlate and SilhouetteFromPlate on rows at a time, and both
// must give exactly, bit for bit, what the plain image operations give.
#include "recon/silhouette/silhouette.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace mocap {
namespace {

cv::Mat Ellipse(int radius) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
}

// CleanMask over whole images with OpenCV: the smoothing and morphology, labelling with stats,
// a distance transform of the kept components, and labelling of the background.
cv::Mat ReferenceCleanMask(const cv::Mat& raw, const SilhouetteOptions& given) {
  if (raw.empty() || !given.Validate().ok()) return cv::Mat();
  const SilhouetteOptions options = ScaledToImage(given, raw.size());
  if (raw.channels() != 1 && raw.channels() != 3 && raw.channels() != 4) return cv::Mat();
  cv::Mat mask;
  if (raw.channels() != 1) {
    cv::Mat grey;
    cv::cvtColor(raw, grey, raw.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    mask = grey > 0;
  } else {
    mask = raw > 0;
  }
  if (options.median_size > 0) cv::medianBlur(mask, mask, options.median_size);
  if (options.open_radius > 0) {
    cv::morphologyEx(mask, mask, cv::MORPH_OPEN, Ellipse(options.open_radius));
  }
  if (options.close_radius > 0) {
    const int r = options.close_radius;
    cv::Mat padded;
    cv::copyMakeBorder(mask, padded, r, r, r, r, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::morphologyEx(padded, padded, cv::MORPH_CLOSE, Ellipse(r));
    mask = padded(cv::Rect(r, r, mask.cols, mask.rows)).clone();
  }
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  int largest = 0;
  for (int i = 1; i < n; ++i) largest = std::max(largest, stats.at<int>(i, cv::CC_STAT_AREA));
  const double keep_area = std::max(static_cast<double>(options.min_component_area),
                                    options.component_fraction * largest);
  const double core_area =
      options.far_distance > 0 ? std::max(keep_area, options.far_fraction * largest) : keep_area;
  std::vector<uint8_t> keep(n, 0);
  int kept_area = 0;
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area >= core_area) {
      keep[i] = 255;
      kept_area += area;
    }
  }
  // Keeps the components of min_area <= area < max_area within max_distance of the kept ones,
  // by the distance transform of the kept components.
  auto keep_near = [&](double max_distance, double min_area, double max_area) {
    if (max_distance <= 0 || kept_area == 0) return;
    cv::Mat not_kept(mask.size(), CV_8UC1);
    for (int y = 0; y < mask.rows; ++y) {
      for (int x = 0; x < mask.cols; ++x) {
        not_kept.at<uint8_t>(y, x) = keep[labels.at<int>(y, x)] ? 0 : 255;
      }
    }
    cv::Mat dist;
    cv::distanceTransform(not_kept, dist, cv::DIST_L2, 3);
    std::vector<float> nearest(n, std::numeric_limits<float>::infinity());
    for (int y = 0; y < mask.rows; ++y) {
      for (int x = 0; x < mask.cols; ++x) {
        const int l = labels.at<int>(y, x);
        if (l > 0 && !keep[l]) nearest[l] = std::min(nearest[l], dist.at<float>(y, x));
      }
    }
    for (int i = 1; i < n; ++i) {
      const int area = stats.at<int>(i, cv::CC_STAT_AREA);
      if (!keep[i] && area >= min_area && area < max_area && nearest[i] <= max_distance) {
        keep[i] = 255;
        kept_area += area;
      }
    }
  };
  if (core_area > keep_area) keep_near(options.far_distance, keep_area, core_area);
  keep_near(options.attach_distance, options.min_component_area, core_area);
  cv::Mat out(mask.size(), CV_8UC1);
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) out.at<uint8_t>(y, x) = keep[labels.at<int>(y, x)];
  }
  if (options.fill_holes && kept_area > 0) {
    const cv::Mat background = out == 0;
    const int nb =
        cv::connectedComponentsWithStats(background, labels, stats, centroids, 4, CV_32S);
    const double max_hole = options.max_hole_fraction * kept_area;
    std::vector<uint8_t> fill(nb, 0);
    for (int i = 1; i < nb; ++i) {
      const int left = stats.at<int>(i, cv::CC_STAT_LEFT), top = stats.at<int>(i, cv::CC_STAT_TOP);
      const int w = stats.at<int>(i, cv::CC_STAT_WIDTH), h = stats.at<int>(i, cv::CC_STAT_HEIGHT);
      const bool touches_border =
          left == 0 || top == 0 || left + w == out.cols || top + h == out.rows;
      if (!touches_border && stats.at<int>(i, cv::CC_STAT_AREA) <= max_hole) fill[i] = 255;
    }
    for (int y = 0; y < out.rows; ++y) {
      for (int x = 0; x < out.cols; ++x) out.at<uint8_t>(y, x) |= fill[labels.at<int>(y, x)];
    }
  }
  return out;
}

// EstimateGain pixel by pixel: the median of the brightness ratios from a histogram, over every
// `step`-th row; by default (0) EstimateGain's step, one row in max(1, pixels / 2^17).
double ReferenceEstimateGain(const cv::Mat& image, const cv::Mat& plate, int step = 0) {
  constexpr int kBins = 4096;
  constexpr double kMaxRatio = 4.0;
  std::vector<int> histogram(kBins, 0);
  int count = 0;
  if (step == 0) {
    const int64_t pixels = static_cast<int64_t>(image.rows) * image.cols;
    step = static_cast<int>(std::max<int64_t>(1, pixels / (1 << 17)));
  }
  for (int y = 0; y < image.rows; y += step) {
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b a = image.at<cv::Vec3b>(y, x), b = plate.at<cv::Vec3b>(y, x);
      const int sp = b[0] + b[1] + b[2];
      if (sp < 30) continue;
      if (std::max({a[0], a[1], a[2], b[0], b[1], b[2]}) >= 250) continue;
      const double ratio = (a[0] + a[1] + a[2]) / static_cast<double>(sp);
      ++histogram[std::min(kBins - 1, static_cast<int>(ratio / kMaxRatio * kBins))];
      ++count;
    }
  }
  if (count < 100) return 1.0;
  const double half = 0.5 * count;
  int cumulative = 0;
  for (int bin = 0; bin < kBins; ++bin) {
    if (cumulative + histogram[bin] >= half) {
      return (bin + (half - cumulative) / std::max(1, histogram[bin])) * kMaxRatio / kBins;
    }
    cumulative += histogram[bin];
  }
  return 1.0;
}

// RawForegroundFromPlate pixel by pixel (valid options and inputs).
cv::Mat ReferenceRawForeground(const cv::Mat& image, const cv::Mat& plate,
                               const SilhouetteOptions& given, double* gain_out) {
  const SilhouetteOptions options = ScaledToImage(given, image.size());
  cv::Mat img, bg;
  if (options.blur_sigma > 0) {
    cv::GaussianBlur(image, img, cv::Size(0, 0), options.blur_sigma, options.blur_sigma,
                     cv::BORDER_REPLICATE);
    cv::GaussianBlur(plate, bg, cv::Size(0, 0), options.blur_sigma, options.blur_sigma,
                     cv::BORDER_REPLICATE);
  } else {
    img = image;
    bg = plate;
  }
  const double gain = options.compensate_gain ? ReferenceEstimateGain(img, bg) : 1.0;
  *gain_out = gain;
  const float inv_gain = static_cast<float>(1.0 / gain);
  const float cd2_max = static_cast<float>(options.chroma_threshold * options.chroma_threshold);
  const float lo = static_cast<float>(options.shadow_min_ratio);
  const float hi = static_cast<float>(options.highlight_max_ratio);
  const float bright_max = static_cast<float>(options.highlight_threshold);
  cv::Mat raw(image.size(), CV_8UC1);
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b i = img.at<cv::Vec3b>(y, x), b = bg.at<cv::Vec3b>(y, x);
      std::array<float, 3> c, p;
      float cp = 0, pp = 0;
      for (int ch = 0; ch < 3; ++ch) {
        c[ch] = i[ch] * inv_gain;
        p[ch] = std::max(1.0f, static_cast<float>(b[ch]));
        cp += c[ch] * p[ch];
        pp += p[ch] * p[ch];
      }
      const float alpha = cp / pp;
      float cd2 = 0;
      for (int ch = 0; ch < 3; ++ch) {
        const float d = c[ch] - alpha * p[ch];
        cd2 += d * d;
      }
      const bool too_bright = alpha > hi && (alpha - 1.0f) * std::sqrt(pp) > bright_max;
      raw.at<uint8_t>(y, x) = cd2 > cd2_max || alpha < lo || too_bright ? 255 : 0;
    }
  }
  return raw;
}

// Number of pixels where two masks differ, or -1 when their sizes or types differ.
int Differences(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return -1;
  if (a.empty()) return 0;
  return cv::countNonZero(a != b);
}

// A raw mask as capture masks and plate differencing give them: a body (an ellipse with limbs),
// holes in it (small and large), a pocket open to the outside, fragments near it (within and
// beyond the attach distance, around the area thresholds), blobs far away and touching the
// border and the corners, and speckle. Foreground values are any nonzero grey level.
cv::Mat RandomRawMask(cv::Size size, double speckle, std::mt19937& rng) {
  cv::Mat m(size, CV_8UC1, cv::Scalar(0));
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  auto pt = [&](double fx, double fy) {
    return cv::Point(static_cast<int>(fx * size.width), static_cast<int>(fy * size.height));
  };
  const int s = std::min(size.width, size.height);
  const cv::Point centre = pt(uniform(0.3, 0.7), uniform(0.3, 0.7));
  const cv::Size axes(std::max(1, static_cast<int>(uniform(0.06, 0.2) * s)),
                      std::max(1, static_cast<int>(uniform(0.1, 0.3) * s)));
  cv::ellipse(m, centre, axes, uniform(0, 180), 0, 360, cv::Scalar(255), cv::FILLED);
  const int limbs = std::uniform_int_distribution<int>(0, 4)(rng);
  for (int i = 0; i < limbs; ++i) {
    const cv::Point end = centre + cv::Point(static_cast<int>(uniform(-0.4, 0.4) * s),
                                             static_cast<int>(uniform(-0.4, 0.4) * s));
    cv::line(m, centre, end, cv::Scalar(200), std::max(1, static_cast<int>(uniform(1, 0.03 * s))));
  }
  // Holes: single pixels, small discs (filled) and a large one (beyond max_hole_fraction).
  const int holes = std::uniform_int_distribution<int>(0, 6)(rng);
  for (int i = 0; i < holes; ++i) {
    const cv::Point c = centre + cv::Point(static_cast<int>(uniform(-0.6, 0.6) * axes.width),
                                           static_cast<int>(uniform(-0.6, 0.6) * axes.height));
    const int r = i == 0 ? static_cast<int>(0.5 * std::min(axes.width, axes.height))
                         : static_cast<int>(uniform(0, 0.01 * s + 2));
    cv::circle(m, c, r, cv::Scalar(0), cv::FILLED);
  }
  // A pocket: a background channel from inside the body to its outside.
  if (uniform(0, 1) < 0.5) {
    cv::line(m, centre, centre + cv::Point(axes.width * 2, 0), cv::Scalar(0), 2);
  }
  // Fragments near the body: areas around min_component_area (20 px) and 5% of the body, at
  // distances around attach_distance (12 px).
  const int fragments = std::uniform_int_distribution<int>(0, 8)(rng);
  for (int i = 0; i < fragments; ++i) {
    const double angle = uniform(0, 2 * CV_PI);
    const double d = uniform(0.8, 1.3) * std::max(axes.width, axes.height) + uniform(0, 20);
    const cv::Point c = centre + cv::Point(static_cast<int>(d * std::cos(angle)),
                                           static_cast<int>(d * std::sin(angle)));
    const int w = std::uniform_int_distribution<int>(1, 9)(rng);
    const int h = std::uniform_int_distribution<int>(1, 9)(rng);
    cv::rectangle(m, cv::Rect(c.x, c.y, w, h), cv::Scalar(uniform(1, 255)), cv::FILLED);
  }
  // Blobs anywhere, often on the border or in a corner.
  const int blobs = std::uniform_int_distribution<int>(0, 5)(rng);
  for (int i = 0; i < blobs; ++i) {
    cv::Point c = pt(uniform(0, 1), uniform(0, 1));
    const int kind = std::uniform_int_distribution<int>(0, 3)(rng);
    if (kind == 1) c.x = uniform(0, 1) < 0.5 ? 0 : size.width - 1;
    if (kind == 2) c.y = uniform(0, 1) < 0.5 ? 0 : size.height - 1;
    if (kind == 3) c = pt(uniform(0, 1) < 0.5 ? 0 : 1, uniform(0, 1) < 0.5 ? 0 : 1);
    cv::circle(m, c, static_cast<int>(uniform(0, 0.08 * s)), cv::Scalar(uniform(1, 255)),
               cv::FILLED);
  }
  // Speckle: single pixels and pairs.
  std::bernoulli_distribution speck(speckle);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      if (speck(rng)) {
        m.at<uint8_t>(y, x) = 255;
        if (uniform(0, 1) < 0.2 && x + 1 < size.width) m.at<uint8_t>(y, x + 1) = 9;
      }
    }
  }
  return m;
}

// Options for one case: the defaults, the learned model's cleaning, or a random mixture of the
// smoothing, morphology, component and hole settings within Validate()'s bounds.
SilhouetteOptions RandomOptions(int kind, std::mt19937& rng) {
  SilhouetteOptions o;
  if (kind == 0) return o;
  if (kind == 1) return LearnedModelCleaning();
  auto pick = [&](std::vector<int> values) {
    return values[std::uniform_int_distribution<size_t>(0, values.size() - 1)(rng)];
  };
  o.median_size = pick({0, 0, 3, 5, 7, 9, 15});
  o.open_radius = pick({0, 0, 1, 2, 4});
  o.close_radius = pick({0, 0, 2, 5, 10});
  o.component_fraction = pick({1, 5, 5, 30, 100}) / 100.0;
  o.min_component_area = pick({0, 1, 20, 20, 200});
  o.attach_distance = pick({0, 1, 12, 12, 30, 100});
  o.far_distance = pick({0, 0, 5, 20, 60});
  o.far_fraction = pick({20, 50, 50, 100}) / 100.0;
  o.fill_holes = pick({0, 1, 1}) == 1;
  o.max_hole_fraction = pick({0, 5, 30, 100}) / 100.0;
  if (pick({0, 0, 0, 1}) == 1) o.size_reference = pick({320, 1920});
  return o;
}

// Every branch of CleanMask, on masks with noise, near and far blobs, holes, objects touching
// the border, in random sizes (down to smaller than the filters' windows): the result is
// exactly the reference's, no pixel may differ. The cases must exercise the rules: each of the
// filters, the attachment, the hole filling and the component filter must change the result of
// more than 20 of the 400 cases (with this seed they change 155, 42, 90 and 268).
TEST(CleanMaskReferenceTest, RandomMasksMatchTheWholeImageReference) {
  std::mt19937 rng(20240611);
  int filtered = 0, attached = 0, filled = 0, removed = 0, far = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int kind = trial % 5 == 0 ? 0 : trial % 5 == 1 ? 1 : 2;
    const SilhouetteOptions options = RandomOptions(kind, rng);
    cv::Size size(std::uniform_int_distribution<int>(1, 260)(rng),
                  std::uniform_int_distribution<int>(1, 260)(rng));
    if (trial % 7 == 0) {
      size = cv::Size(std::uniform_int_distribution<int>(1, 12)(rng),
                      std::uniform_int_distribution<int>(1, 12)(rng));
    }
    const double speckle = std::uniform_int_distribution<int>(0, 3)(rng) * 0.004;
    const cv::Mat raw = RandomRawMask(size, speckle, rng);
    const cv::Mat expected = ReferenceCleanMask(raw, options);
    const cv::Mat got = CleanMask(raw, options);
    ASSERT_EQ(Differences(got, expected), 0)
        << "trial " << trial << ": " << size << " median " << options.median_size << " open "
        << options.open_radius << " close " << options.close_radius << " attach "
        << options.attach_distance << " far " << options.far_distance << " " << options.far_fraction
        << " min area " << options.min_component_area << " fraction " << options.component_fraction
        << " holes " << options.fill_holes << " " << options.max_hole_fraction << " size_reference "
        << options.size_reference;
    // Which rules changed something, judged with the reference.
    const SilhouetteOptions scaled = ScaledToImage(options, size);
    if (scaled.median_size > 0 || scaled.open_radius > 0 || scaled.close_radius > 0) {
      SilhouetteOptions plain = options;
      plain.median_size = plain.open_radius = plain.close_radius = 0;
      plain.size_reference = 0;
      plain.min_component_area = scaled.min_component_area;
      plain.attach_distance = scaled.attach_distance;
      plain.far_distance = scaled.far_distance;
      if (Differences(ReferenceCleanMask(raw, plain), expected) > 0) ++filtered;
    }
    SilhouetteOptions no_attach = options;
    no_attach.attach_distance = 0;
    if (Differences(ReferenceCleanMask(raw, no_attach), expected) > 0) ++attached;
    SilhouetteOptions no_holes = options;
    no_holes.fill_holes = false;
    if (Differences(ReferenceCleanMask(raw, no_holes), expected) > 0) ++filled;
    SilhouetteOptions everything = options;
    everything.min_component_area = 0;
    everything.component_fraction = 1e-9;
    everything.far_distance = 0;
    if (Differences(ReferenceCleanMask(raw, everything), expected) > 0) ++removed;
    SilhouetteOptions near_or_far = options;
    near_or_far.far_distance = 0;
    if (Differences(ReferenceCleanMask(raw, near_or_far), expected) > 0) ++far;
  }
  std::printf("changed by: filters %d, attachment %d, holes %d, components %d, far rule %d\n",
              filtered, attached, filled, removed, far);
  EXPECT_GT(filtered, 20);
  EXPECT_GT(attached, 20);
  EXPECT_GT(filled, 20);
  EXPECT_GT(removed, 20);
  EXPECT_GT(far, 20);
}

// Full-size views (1024 x 1024) as the capture's masks are: speckle scattered over the whole
// view, which makes the foreground's bounding box the whole image, with the default cleaning
// and the learned model's (a median, an opening and a closing).
TEST(CleanMaskReferenceTest, LargeViewsWithScatteredSpeckleMatch) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 6; ++trial) {
    const cv::Mat raw = RandomRawMask(cv::Size(1024, 1024), trial < 3 ? 2e-4 : 4e-3, rng);
    for (const SilhouetteOptions& options : {SilhouetteOptions(), LearnedModelCleaning()}) {
      const cv::Mat expected = ReferenceCleanMask(raw, options);
      ASSERT_GT(cv::countNonZero(expected), 0);
      EXPECT_EQ(Differences(CleanMask(raw, options), expected), 0) << "trial " << trial;
    }
  }
}

// Empty, full and dense-noise masks, masks of other depths, colour masks (a pixel of (1, 0, 0)
// is black in grey), a view into a larger image, and the degenerate sizes.
TEST(CleanMaskReferenceTest, SpecialMasksMatch) {
  std::mt19937 rng(3);
  std::vector<cv::Mat> masks;
  masks.push_back(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)));
  masks.push_back(cv::Mat(480, 640, CV_8UC1, cv::Scalar(255)));
  masks.push_back(cv::Mat(1, 1, CV_8UC1, cv::Scalar(255)));
  masks.push_back(cv::Mat(1, 1, CV_8UC1, cv::Scalar(0)));
  cv::Mat noise(300, 200, CV_8UC1);
  cv::randu(noise, 0, 2);
  masks.push_back(noise.clone());  // half the pixels: runs everywhere, the filters' fall-back
  cv::Mat frame(480, 640, CV_8UC1, cv::Scalar(255));
  frame(cv::Rect(1, 1, 638, 478)).setTo(0);  // a one-pixel frame round an empty view
  masks.push_back(frame);
  cv::Mat ring(200, 200, CV_8UC1, cv::Scalar(0));
  cv::circle(ring, cv::Point(100, 100), 60, cv::Scalar(255), 3);  // one hole, most of the mask
  masks.push_back(ring);
  const cv::Mat body = RandomRawMask(cv::Size(400, 300), 0.002, rng);
  cv::Mat wide16;
  body.convertTo(wide16, CV_16U, 200);
  masks.push_back(wide16);
  cv::Mat real32;
  body.convertTo(real32, CV_32F, 1.0 / 255);
  masks.push_back(real32);
  cv::Mat colour;
  cv::cvtColor(body, colour, cv::COLOR_GRAY2BGR);
  colour.at<cv::Vec3b>(10, 10) = cv::Vec3b(1, 0, 0);
  colour.at<cv::Vec3b>(11, 10) = cv::Vec3b(0, 0, 3);
  masks.push_back(colour);
  cv::Mat colour4;
  cv::cvtColor(colour, colour4, cv::COLOR_BGR2BGRA);
  masks.push_back(colour4);
  const cv::Mat big = RandomRawMask(cv::Size(500, 500), 0.001, rng);
  masks.push_back(big(cv::Rect(37, 21, 301, 333)));  // not continuous
  std::vector<SilhouetteOptions> all = {SilhouetteOptions(), LearnedModelCleaning()};
  SilhouetteOptions morph;
  morph.median_size = 5;
  morph.open_radius = 2;
  morph.close_radius = 5;
  all.push_back(morph);
  SilhouetteOptions everything;
  everything.max_hole_fraction = 1.0;
  everything.component_fraction = 1.0;
  everything.attach_distance = 100;
  all.push_back(everything);
  for (size_t i = 0; i < masks.size(); ++i) {
    for (size_t j = 0; j < all.size(); ++j) {
      const cv::Mat expected = ReferenceCleanMask(masks[i], all[j]);
      ASSERT_FALSE(expected.empty());
      EXPECT_EQ(Differences(CleanMask(masks[i], all[j]), expected), 0)
          << "mask " << i << ", options " << j;
    }
  }
  // Invalid input gives an empty result, as the reference does.
  EXPECT_TRUE(CleanMask(cv::Mat(), SilhouetteOptions()).empty());
  EXPECT_TRUE(CleanMask(cv::Mat(10, 10, CV_8UC2, cv::Scalar(1, 1)), SilhouetteOptions()).empty());
  SilhouetteOptions bad;
  bad.median_size = 4;
  EXPECT_TRUE(CleanMask(masks[1], bad).empty());
}

// A plate and a frame of it: a textured background with black, dark and saturated patches,
// the frame at a gain with noise, a person of other colours, a shadow (darker by a factor) and
// a highlight (brighter than the gain) beside it.
struct PlateAndFrame {
  cv::Mat plate, frame;
};

PlateAndFrame RandomPlateAndFrame(cv::Size size, double gain, std::mt19937& rng) {
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  PlateAndFrame out;
  cv::Mat low(std::max(1, size.height / 16), std::max(1, size.width / 16), CV_8UC3);
  cv::randu(low, 20, 230);
  cv::resize(low, out.plate, size, 0, 0, cv::INTER_LINEAR);
  cv::Mat grain(size, CV_8UC3);
  cv::randu(grain, 0, 20);
  out.plate += grain;
  auto patch = [&](cv::Mat& m, const cv::Scalar& colour) {
    const cv::Point c(static_cast<int>(uniform(0, size.width)),
                      static_cast<int>(uniform(0, size.height)));
    cv::circle(m, c, static_cast<int>(uniform(1, 0.1 * size.width + 2)), colour, cv::FILLED);
  };
  patch(out.plate, cv::Scalar(0, 0, 0));
  patch(out.plate, cv::Scalar(5, 8, 3));
  patch(out.plate, cv::Scalar(255, 252, 251));
  out.plate.convertTo(out.frame, -1, gain);
  cv::Mat noise(size, CV_16SC3);
  cv::randn(noise, 0, 3);
  cv::Mat frame16;
  out.frame.convertTo(frame16, CV_16SC3);
  frame16 += noise;
  frame16.convertTo(out.frame, CV_8UC3);
  const cv::Rect person(static_cast<int>(uniform(0, 0.6) * size.width),
                        static_cast<int>(uniform(0, 0.4) * size.height),
                        static_cast<int>(uniform(0.05, 0.4) * size.width) + 1,
                        static_cast<int>(uniform(0.2, 0.6) * size.height) + 1);
  const cv::Rect clipped = person & cv::Rect(cv::Point(0, 0), size);
  cv::Mat body = out.frame(clipped);
  cv::Mat colours(body.size(), CV_8UC3);
  cv::randu(colours, 0, 256);
  cv::GaussianBlur(colours, colours, cv::Size(9, 9), 3);
  colours.copyTo(body);
  // Shadow and highlight: the frame scaled in a box beside the person.
  const cv::Rect beside = cv::Rect(clipped.x + clipped.width, clipped.y + clipped.height / 2,
                                   clipped.width, clipped.height / 2) &
                          cv::Rect(cv::Point(0, 0), size);
  if (!beside.empty()) {
    cv::Mat region = out.frame(beside);
    region.convertTo(region, -1, uniform(0, 1) < 0.5 ? uniform(0.3, 0.8) : uniform(1.05, 1.4));
  }
  return out;
}

SilhouetteOptions RandomPlateOptions(int trial, std::mt19937& rng) {
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  SilhouetteOptions o;
  if (trial % 4 == 0) return o;
  if (trial % 4 == 1) {
    o = LearnedModelCleaning();
    o.refine_band = 2;
    return o;
  }
  o.blur_sigma = uniform(0, 1) < 0.5 ? 0.0 : uniform(0.3, 3);
  o.chroma_threshold = uniform(2, 40);
  o.shadow_min_ratio = uniform(0, 0.9);
  o.highlight_max_ratio = uniform(1, 1.3);
  o.highlight_threshold = uniform(0, 30);
  o.compensate_gain = uniform(0, 1) < 0.8;
  o.refine_band = std::uniform_int_distribution<int>(0, 3)(rng);
  return o;
}

// Views of 1024 x 1024 and of 1000 x 1100 (a row count that is not a multiple of the step):
// EstimateGain reads every 8th row, bit for bit as the reference does, and its median is that of
// every pixel to within 2e-3 (the histogram's resolution is 1e-3) and the frame's gain to 0.02.
TEST(PlateReferenceTest, GainOfALargeViewFromEveryFewRowsIsTheWholeImages) {
  std::mt19937 rng(5);
  EXPECT_EQ(GainRowStep(cv::Size(1024, 1024)), 8);
  EXPECT_EQ(GainRowStep(cv::Size(1000, 1100)), 8);
  EXPECT_EQ(GainRowStep(cv::Size(512, 511)), 1);
  for (const cv::Size size : {cv::Size(1024, 1024), cv::Size(1000, 1100)}) {
    for (const double gain : {0.82, 1.0, 1.21}) {
      const PlateAndFrame pf = RandomPlateAndFrame(size, gain, rng);
      const double got = EstimateGain(pf.frame, pf.plate);
      EXPECT_EQ(got, ReferenceEstimateGain(pf.frame, pf.plate)) << size << " gain " << gain;
      const double whole = ReferenceEstimateGain(pf.frame, pf.plate, 1);
      EXPECT_NEAR(got, whole, 2e-3) << size << " gain " << gain;
      EXPECT_NEAR(got, gain, 0.02) << size << " gain " << gain;
    }
  }
}

// EstimateGain, RawForegroundFromPlate and SilhouetteFromPlate give bit for bit what the
// pixel-by-pixel reference gives, at widths that are and are not multiples of the vector width,
// on views into larger images, with and without blur and gain compensation. No pixel may
// differ, and the gains must be equal as doubles. The cases must include gains more than 5%
// from 1 (44 of 60 with this seed; at least 10 asked) and foreground to decide (60; at least
// 40).
TEST(PlateReferenceTest, DifferencingMatchesThePixelByPixelReference) {
  std::mt19937 rng(99);
  int away_from_one = 0, with_foreground = 0;
  for (int trial = 0; trial < 60; ++trial) {
    cv::Size size(std::uniform_int_distribution<int>(1, 300)(rng),
                  std::uniform_int_distribution<int>(1, 200)(rng));
    if (trial % 10 == 0) size = cv::Size(1024, 64);
    const double gain = std::uniform_real_distribution<double>(0.7, 1.3)(rng);
    PlateAndFrame pf = RandomPlateAndFrame(size, gain, rng);
    if (trial % 3 == 0) {
      // Views into larger images: rows that are not contiguous.
      PlateAndFrame big = RandomPlateAndFrame(size + cv::Size(20, 10), gain, rng);
      pf.plate = big.plate(cv::Rect(7, 3, size.width, size.height));
      pf.frame = big.frame(cv::Rect(7, 3, size.width, size.height));
    }
    const SilhouetteOptions options = RandomPlateOptions(trial, rng);
    EXPECT_EQ(EstimateGain(pf.frame, pf.plate), ReferenceEstimateGain(pf.frame, pf.plate))
        << "trial " << trial;
    double expected_gain = 0;
    const cv::Mat expected = ReferenceRawForeground(pf.frame, pf.plate, options, &expected_gain);
    double got_gain = 0;
    auto got = RawForegroundFromPlate(pf.frame, pf.plate, options, &got_gain);
    if (std::abs(expected_gain - 1.0) > options.max_gain_change) {
      EXPECT_FALSE(got.ok()) << "trial " << trial;
      continue;
    }
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    EXPECT_EQ(got_gain, expected_gain) << "trial " << trial;
    ASSERT_EQ(Differences(*got, expected), 0) << "trial " << trial << " size " << size;
    const cv::Mat expected_mask = RefineBoundary(ReferenceCleanMask(expected, options), pf.frame,
                                                 pf.plate, expected_gain, options);
    auto mask = SilhouetteFromPlate(pf.frame, pf.plate, options);
    ASSERT_TRUE(mask.ok()) << mask.status().ToString();
    EXPECT_EQ(Differences(*mask, expected_mask), 0) << "trial " << trial;
    if (std::abs(expected_gain - 1.0) > 0.05) ++away_from_one;
    if (cv::countNonZero(expected) > 0) ++with_foreground;
  }
  EXPECT_GT(away_from_one, 10);
  EXPECT_GT(with_foreground, 40);
}

// A full 1024 x 1024 view, as the capture's cameras have: the default options refined as for
// JPEG frames, and the learned model's cleaning.
TEST(PlateReferenceTest, LargeViewMatches) {
  std::mt19937 rng(5);
  const PlateAndFrame pf = RandomPlateAndFrame(cv::Size(1024, 1024), 1.08, rng);
  SilhouetteOptions refined;
  refined.refine_band = 2;
  SilhouetteOptions learned = LearnedModelCleaning();
  learned.refine_band = 2;
  for (const SilhouetteOptions& options : {refined, learned}) {
    double gain = 0;
    const cv::Mat raw = ReferenceRawForeground(pf.frame, pf.plate, options, &gain);
    const cv::Mat expected =
        RefineBoundary(ReferenceCleanMask(raw, options), pf.frame, pf.plate, gain, options);
    ASSERT_GT(cv::countNonZero(expected), 1000);
    auto mask = SilhouetteFromPlate(pf.frame, pf.plate, options);
    ASSERT_TRUE(mask.ok()) << mask.status().ToString();
    EXPECT_EQ(Differences(*mask, expected), 0);
  }
}

// The quiet-median model, which blurs its plate once, gives the masks SilhouetteFromPlate gives
// against its background image.
TEST(PlateReferenceTest, QuietMedianModelMatchesDifferencingAgainstItsPlate) {
  std::mt19937 rng(11);
  const cv::Size size(400, 300);
  PlateAndFrame scene = RandomPlateAndFrame(size, 1.0, rng);
  BackgroundModelOptions options;
  options.clean.refine_band = 2;
  auto model = BackgroundModel::Create(options);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  std::vector<cv::Mat> frames;
  for (int t = 0; t < 12; ++t) {
    // The person moves across the view; the background is the plate with noise.
    PlateAndFrame f = RandomPlateAndFrame(size, 1.0, rng);
    cv::Mat frame = scene.plate.clone();
    const cv::Rect person(20 + 30 * t, 80, 40, 150);
    f.frame(person).copyTo(frame(person));
    frames.push_back(frame);
    ASSERT_TRUE((*model)->Learn(frame).ok());
  }
  ASSERT_TRUE((*model)->Finish().ok());
  auto plate = (*model)->BackgroundImage();
  ASSERT_TRUE(plate.ok());
  for (const cv::Mat& frame : {frames[2], frames[7]}) {
    auto got = (*model)->Mask(frame);
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    double gain = 0;
    const cv::Mat raw = ReferenceRawForeground(frame, *plate, options.clean, &gain);
    const cv::Mat expected =
        RefineBoundary(ReferenceCleanMask(raw, options.clean), frame, *plate, gain, options.clean);
    ASSERT_GT(cv::countNonZero(expected), 1000);
    EXPECT_EQ(Differences(*got, expected), 0);
  }
}

}  // namespace
}  // namespace mocap
