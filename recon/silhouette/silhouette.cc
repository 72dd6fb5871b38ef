#include "recon/silhouette/silhouette.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

namespace mocap {
namespace {

std::string SizeString(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows);
}

std::string TypeString(const cv::Mat& m) { return cv::typeToString(m.type()); }

Status CheckColourImage(const cv::Mat& m, const std::string& what) {
  if (m.empty()) return InvalidArgument(what + " is empty");
  if (m.type() != CV_8UC3) {
    return InvalidArgument(what + " has type " + TypeString(m) + ", expected CV_8UC3 (BGR)");
  }
  return Status::Ok();
}

cv::Mat Blurred(const cv::Mat& m, double sigma) {
  if (sigma <= 0) return m;
  cv::Mat out;
  cv::GaussianBlur(m, out, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  return out;
}

cv::Mat Ellipse(int radius) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
}

// The frame divided by a gain (saturating), or the frame itself for a gain of 1.
cv::Mat DivideGain(const cv::Mat& frame, double gain) {
  if (gain == 1.0) return frame;
  cv::Mat out;
  frame.convertTo(out, -1, 1.0 / gain);
  return out;
}

}  // namespace

Status SilhouetteOptions::Validate() const {
  if (!(blur_sigma >= 0 && blur_sigma <= 20)) {
    return InvalidArgument("silhouette: blur_sigma must be in [0, 20] px");
  }
  if (!(chroma_threshold > 0 && chroma_threshold <= 442)) {
    return InvalidArgument("silhouette: chroma_threshold must be in (0, 442] grey levels");
  }
  if (!(shadow_min_ratio >= 0 && shadow_min_ratio < 1)) {
    return InvalidArgument("silhouette: shadow_min_ratio must be in [0, 1)");
  }
  if (!(highlight_max_ratio >= 1 && highlight_max_ratio <= 10)) {
    return InvalidArgument("silhouette: highlight_max_ratio must be in [1, 10]");
  }
  if (!(highlight_threshold >= 0 && highlight_threshold <= 442)) {
    return InvalidArgument("silhouette: highlight_threshold must be in [0, 442] grey levels");
  }
  if (!(max_gain_change > 0 && max_gain_change < 1)) {
    return InvalidArgument("silhouette: max_gain_change must be in (0, 1)");
  }
  if (median_size < 0 || median_size > 15 || (median_size > 0 && median_size % 2 == 0)) {
    return InvalidArgument("silhouette: median_size must be 0 or odd in [1, 15] px");
  }
  if (open_radius < 0 || open_radius > 50) {
    return InvalidArgument("silhouette: open_radius must be in [0, 50] px");
  }
  if (close_radius < 0 || close_radius > 50) {
    return InvalidArgument("silhouette: close_radius must be in [0, 50] px");
  }
  if (!(component_fraction > 0 && component_fraction <= 1)) {
    return InvalidArgument("silhouette: component_fraction must be in (0, 1]");
  }
  if (attach_distance < 0 || attach_distance > 100) {
    return InvalidArgument("silhouette: attach_distance must be in [0, 100] px");
  }
  if (min_component_area < 0) {
    return InvalidArgument("silhouette: min_component_area must be >= 0 px");
  }
  if (!(max_hole_fraction >= 0 && max_hole_fraction <= 1)) {
    return InvalidArgument("silhouette: max_hole_fraction must be in [0, 1]");
  }
  if (refine_band < 0 || refine_band > 10) {
    return InvalidArgument("silhouette: refine_band must be in [0, 10] px");
  }
  if (!(refine_min_contrast >= 0 && refine_min_contrast <= 442)) {
    return InvalidArgument("silhouette: refine_min_contrast must be in [0, 442] grey levels");
  }
  if (!(size_reference >= 0 && size_reference <= 100000)) {
    return InvalidArgument("silhouette: size_reference must be in [0, 100000] px");
  }
  return Status::Ok();
}

SilhouetteOptions LearnedModelCleaning() {
  SilhouetteOptions o;
  o.size_reference = 1920.0;
  o.blur_sigma = 2.0;
  o.median_size = 5;
  o.open_radius = 3;
  o.close_radius = 10;
  o.max_hole_fraction = 0.3;
  return o;
}

SilhouetteOptions ScaledToImage(const SilhouetteOptions& options, cv::Size size) {
  SilhouetteOptions o = options;
  if (options.size_reference <= 0 || size.width <= 0 || size.height <= 0) return o;
  const double f = std::max(size.width, size.height) / options.size_reference;
  auto scaled = [f](int px, int max) {
    // Rounded down: a radius of one pixel is not small on a small view.
    return std::clamp(static_cast<int>(std::floor(px * f + 1e-9)), 0, max);
  };
  o.blur_sigma = std::min(20.0, options.blur_sigma * f);
  if (options.median_size > 0) {
    // The median's radius scales; its side stays odd.
    const int radius = static_cast<int>(std::floor((options.median_size - 1) / 2 * f + 1e-9));
    o.median_size = std::min(15, 2 * radius + 1);
    if (o.median_size == 1) o.median_size = 0;
  }
  o.open_radius = scaled(options.open_radius, 50);
  o.close_radius = scaled(options.close_radius, 50);
  // A closing of one pixel already bridges the gaps between the legs of a person 100 px tall
  // (measured on 320 px views: IoU 0.91 against 0.96 without), so that a scaled closing that
  // small is none.
  if (o.close_radius < 2) o.close_radius = 0;
  o.attach_distance = scaled(options.attach_distance, 100);
  o.min_component_area = static_cast<int>(std::lround(options.min_component_area * f * f));
  o.size_reference = 0.0;
  return o;
}

double EstimateGain(const cv::Mat& image, const cv::Mat& plate) {
  if (image.empty() || image.type() != CV_8UC3 || plate.type() != CV_8UC3 ||
      image.size() != plate.size()) {
    return 1.0;
  }
  // A histogram of the ratios in [0, 4) at a resolution of 1/1024: the median to that precision
  // in one pass, without sorting a million values.
  constexpr int kBins = 4096;
  constexpr double kMaxRatio = 4.0;
  std::vector<int> histogram(kBins, 0);
  int count = 0;
  for (int y = 0; y < image.rows; ++y) {
    const cv::Vec3b* pi = image.ptr<cv::Vec3b>(y);
    const cv::Vec3b* pp = plate.ptr<cv::Vec3b>(y);
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b& a = pi[x];
      const cv::Vec3b& b = pp[x];
      // Dark plate pixels give noisy ratios; saturated ones clip the gain.
      const int sp = b[0] + b[1] + b[2];
      if (sp < 30) continue;
      if (std::max({a[0], a[1], a[2], b[0], b[1], b[2]}) >= 250) continue;
      const double ratio = (a[0] + a[1] + a[2]) / static_cast<double>(sp);
      const int bin = std::min(kBins - 1, static_cast<int>(ratio / kMaxRatio * kBins));
      ++histogram[bin];
      ++count;
    }
  }
  if (count < 100) return 1.0;
  const double half = 0.5 * count;
  int cumulative = 0;
  for (int bin = 0; bin < kBins; ++bin) {
    if (cumulative + histogram[bin] >= half) {
      const double within = (half - cumulative) / std::max(1, histogram[bin]);
      return (bin + within) * kMaxRatio / kBins;
    }
    cumulative += histogram[bin];
  }
  return 1.0;
}

Result<cv::Mat> RawForegroundFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                       const SilhouetteOptions& given, double* gain_out) {
  MOCAP_RETURN_IF_ERROR(given.Validate());
  const SilhouetteOptions options = ScaledToImage(given, image.size());
  MOCAP_RETURN_IF_ERROR(CheckColourImage(image, "image"));
  MOCAP_RETURN_IF_ERROR(CheckColourImage(plate, "plate"));
  if (image.size() != plate.size()) {
    return InvalidArgument("image size " + SizeString(image) + " does not match plate size " +
                           SizeString(plate));
  }
  try {
    const cv::Mat img = Blurred(image, options.blur_sigma);
    const cv::Mat bg = Blurred(plate, options.blur_sigma);
    double gain = 1.0;
    if (options.compensate_gain) {
      gain = EstimateGain(img, bg);
      if (std::abs(gain - 1.0) > options.max_gain_change) {
        return InvalidArgument("image brightness is " + std::to_string(gain) +
                               " times the plate's, beyond the allowed change of " +
                               std::to_string(options.max_gain_change) +
                               ": is it the plate of this camera?");
      }
    }
    if (gain_out != nullptr) *gain_out = gain;
    const float inv_gain = static_cast<float>(1.0 / gain);
    const float cd2_max = static_cast<float>(options.chroma_threshold * options.chroma_threshold);
    const float lo = static_cast<float>(options.shadow_min_ratio);
    const float hi = static_cast<float>(options.highlight_max_ratio);
    const float bright_max = static_cast<float>(options.highlight_threshold);
    cv::Mat raw(image.size(), CV_8UC1);
    cv::parallel_for_(cv::Range(0, image.rows), [&](const cv::Range& rows) {
      for (int y = rows.start; y < rows.end; ++y) {
        const cv::Vec3b* pi = img.ptr<cv::Vec3b>(y);
        const cv::Vec3b* pb = bg.ptr<cv::Vec3b>(y);
        uint8_t* out = raw.ptr<uint8_t>(y);
        for (int x = 0; x < image.cols; ++x) {
          std::array<float, 3> c, p;
          float cp = 0, pp = 0;
          for (int ch = 0; ch < 3; ++ch) {
            c[ch] = pi[x][ch] * inv_gain;
            // A black plate pixel has no chromaticity; one grey level keeps alpha defined.
            p[ch] = std::max(1.0f, static_cast<float>(pb[x][ch]));
            cp += c[ch] * p[ch];
            pp += p[ch] * p[ch];
          }
          // Brightness distortion: the scale of the plate colour closest to the pixel's.
          const float alpha = cp / pp;
          // Chromatic distortion: the distance of the pixel's colour from alpha times the plate.
          float cd2 = 0;
          for (int ch = 0; ch < 3; ++ch) {
            const float d = c[ch] - alpha * p[ch];
            cd2 += d * d;
          }
          const bool chromatic = cd2 > cd2_max;
          const bool too_dark = alpha < lo;
          const bool too_bright = alpha > hi && (alpha - 1.0f) * std::sqrt(pp) > bright_max;
          out[x] = chromatic || too_dark || too_bright ? 255 : 0;
        }
      }
    });
    return raw;
  } catch (const cv::Exception& e) {
    return Internal(std::string("silhouette: OpenCV: ") + e.what());
  }
}

Result<cv::Mat> SilhouetteFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                    const SilhouetteOptions& given) {
  MOCAP_RETURN_IF_ERROR(given.Validate());
  const SilhouetteOptions options = ScaledToImage(given, image.size());
  double gain = 1.0;
  MOCAP_ASSIGN_OR_RETURN(cv::Mat raw, RawForegroundFromPlate(image, plate, options, &gain));
  try {
    return RefineBoundary(CleanMask(raw, options), image, plate, gain, options);
  } catch (const cv::Exception& e) {
    return Internal(std::string("silhouette: OpenCV: ") + e.what());
  }
}

cv::Mat CleanMask(const cv::Mat& raw, const SilhouetteOptions& given) {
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
    // Pad so that the closing does not glue the mask to the image border.
    const int r = options.close_radius;
    cv::Mat padded;
    cv::copyMakeBorder(mask, padded, r, r, r, r, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::morphologyEx(padded, padded, cv::MORPH_CLOSE, Ellipse(r));
    mask = padded(cv::Rect(r, r, mask.cols, mask.rows)).clone();
  }

  // Connected components: keep those within component_fraction of the largest.
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  int largest = 0;
  for (int i = 1; i < n; ++i) largest = std::max(largest, stats.at<int>(i, cv::CC_STAT_AREA));
  const double keep_area = std::max(static_cast<double>(options.min_component_area),
                                    options.component_fraction * largest);
  std::vector<uint8_t> keep(n, 0);
  int kept_area = 0;
  bool any_small = false;
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area >= keep_area) {
      keep[i] = 255;
      kept_area += area;
    } else if (area >= options.min_component_area) {
      any_small = true;
    }
  }
  if (any_small && options.attach_distance > 0 && kept_area > 0) {
    // Distance of every pixel to the kept components; a small component is attached when its
    // nearest pixel lies within attach_distance.
    cv::Mat not_kept(mask.size(), CV_8UC1);
    for (int y = 0; y < mask.rows; ++y) {
      const int* l = labels.ptr<int>(y);
      uint8_t* o = not_kept.ptr<uint8_t>(y);
      for (int x = 0; x < mask.cols; ++x) o[x] = keep[l[x]] ? 0 : 255;
    }
    cv::Mat dist;
    cv::distanceTransform(not_kept, dist, cv::DIST_L2, 3);
    std::vector<float> nearest(n, std::numeric_limits<float>::infinity());
    for (int y = 0; y < mask.rows; ++y) {
      const int* l = labels.ptr<int>(y);
      const float* d = dist.ptr<float>(y);
      for (int x = 0; x < mask.cols; ++x) {
        if (l[x] > 0 && !keep[l[x]]) nearest[l[x]] = std::min(nearest[l[x]], d[x]);
      }
    }
    for (int i = 1; i < n; ++i) {
      const int area = stats.at<int>(i, cv::CC_STAT_AREA);
      if (!keep[i] && area >= options.min_component_area && nearest[i] <= options.attach_distance) {
        keep[i] = 255;
        kept_area += area;
      }
    }
  }
  cv::Mat out(mask.size(), CV_8UC1);
  for (int y = 0; y < out.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    uint8_t* o = out.ptr<uint8_t>(y);
    for (int x = 0; x < out.cols; ++x) o[x] = keep[l[x]];
  }

  // Holes: background components (4-connected, the dual of 8-connected foreground) that do not
  // touch the border, i.e. what a flood fill from the border does not reach.
  if (options.fill_holes && kept_area > 0) {
    const cv::Mat background = out == 0;
    const int nb =
        cv::connectedComponentsWithStats(background, labels, stats, centroids, 4, CV_32S);
    const double max_hole = options.max_hole_fraction * kept_area;
    std::vector<uint8_t> fill(nb, 0);
    bool any = false;
    for (int i = 1; i < nb; ++i) {
      const int left = stats.at<int>(i, cv::CC_STAT_LEFT), top = stats.at<int>(i, cv::CC_STAT_TOP);
      const int w = stats.at<int>(i, cv::CC_STAT_WIDTH), h = stats.at<int>(i, cv::CC_STAT_HEIGHT);
      const bool touches_border =
          left == 0 || top == 0 || left + w == out.cols || top + h == out.rows;
      if (!touches_border && stats.at<int>(i, cv::CC_STAT_AREA) <= max_hole) {
        fill[i] = 255;
        any = true;
      }
    }
    if (any) {
      for (int y = 0; y < out.rows; ++y) {
        const int* l = labels.ptr<int>(y);
        uint8_t* o = out.ptr<uint8_t>(y);
        for (int x = 0; x < out.cols; ++x) o[x] |= fill[l[x]];
      }
    }
  }
  return out;
}

cv::Mat RefineBoundary(const cv::Mat& mask, const cv::Mat& image, const cv::Mat& background,
                       double gain, const SilhouetteOptions& options) {
  const int band = options.refine_band;
  if (band == 0 || mask.empty() || mask.type() != CV_8UC1 || image.type() != CV_8UC3 ||
      background.type() != CV_8UC3 || image.size() != mask.size() ||
      background.size() != mask.size()) {
    return mask;
  }
  // Work inside the mask's bounding box grown by the band and the colour window.
  const int window = band + 3;  // half side of the window that averages the person's colour
  const cv::Rect box = cv::boundingRect(mask);
  if (box.area() == 0) return mask;
  const int pad = band + window + 1;
  const cv::Rect roi =
      cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
      cv::Rect(0, 0, mask.cols, mask.rows);
  const cv::Mat m = mask(roi) > 0;
  cv::Mat inner, outer, grown, shrunk;
  cv::erode(m, inner, Ellipse(band + 1), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  cv::dilate(m, outer, Ellipse(band + 1));
  outer = outer == 0;
  cv::erode(m, shrunk, Ellipse(band), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  cv::dilate(m, grown, Ellipse(band));
  // Box sums over the window around each pixel: the inner pixels' colour and count (the
  // person's colour), and the outer pixels' brightness in the image and in the background (the
  // local shading of the background: a shadow next to the person darkens it).
  const cv::Size win(2 * window + 1, 2 * window + 1);
  auto box_sum = [&](const cv::Mat& in) {
    cv::Mat sum;
    cv::boxFilter(in, sum, -1, win, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
    return sum;
  };
  cv::Mat inner_f, outer_f, colour_f, bg_f, grey_img, grey_bg;
  inner.convertTo(inner_f, CV_32F, 1.0 / 255.0);
  outer.convertTo(outer_f, CV_32F, 1.0 / 255.0);
  image(roi).convertTo(colour_f, CV_32FC3);
  background(roi).convertTo(bg_f, CV_32FC3);
  cv::transform(colour_f, grey_img, cv::Matx13f(1, 1, 1));
  cv::transform(bg_f, grey_bg, cv::Matx13f(1, 1, 1));
  cv::Mat inner3;
  cv::merge(std::vector<cv::Mat>{inner_f, inner_f, inner_f}, inner3);
  const cv::Mat sum_colour = box_sum(colour_f.mul(inner3));
  const cv::Mat sum_count = box_sum(inner_f);
  const cv::Mat sum_outer_img = box_sum(grey_img.mul(outer_f));
  const cv::Mat sum_outer_bg = box_sum(grey_bg.mul(outer_f));

  cv::Mat out = mask.clone();
  const float lo = static_cast<float>(options.shadow_min_ratio);
  const float hi = static_cast<float>(std::max(options.highlight_max_ratio, gain));
  const float min_contrast2 =
      static_cast<float>(options.refine_min_contrast * options.refine_min_contrast);
  for (int y = 0; y < roi.height; ++y) {
    const uint8_t* pg = grown.ptr<uint8_t>(y);
    const uint8_t* ps = shrunk.ptr<uint8_t>(y);
    const cv::Vec3f* pc = sum_colour.ptr<cv::Vec3f>(y);
    const float* pn = sum_count.ptr<float>(y);
    const float* poi = sum_outer_img.ptr<float>(y);
    const float* pob = sum_outer_bg.ptr<float>(y);
    const cv::Vec3b* pi = image.ptr<cv::Vec3b>(y + roi.y) + roi.x;
    const cv::Vec3b* pb = background.ptr<cv::Vec3b>(y + roi.y) + roi.x;
    uint8_t* po = out.ptr<uint8_t>(y + roi.y) + roi.x;
    for (int x = 0; x < roi.width; ++x) {
      if (pg[x] == 0 || ps[x] != 0) continue;  // not within the band of the contour
      if (pn[x] < 0.5f) continue;              // no inner pixel near: keep the decision
      // The background's shading here: the global gain, or the local ratio of image to
      // background brightness outside the person, within the shadow and highlight bounds.
      float shade = static_cast<float>(gain);
      if (pob[x] > 30.0f) shade = std::clamp(poi[x] / pob[x], lo, hi);
      float fb2 = 0, ib_fb = 0;
      for (int ch = 0; ch < 3; ++ch) {
        const float f = pc[x][ch] / pn[x];
        const float b = shade * pb[x][ch];
        fb2 += (f - b) * (f - b);
        ib_fb += (pi[x][ch] - b) * (f - b);
      }
      if (fb2 < min_contrast2) continue;  // person and background alike here
      po[x] = ib_fb >= 0.5f * fb2 ? 255 : 0;
    }
  }
  return out;
}

double MaskIoU(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size()) return 0.0;
  if (a.empty()) return 1.0;
  const cv::Mat ia = a > 0, ib = b > 0;
  const double inter = cv::countNonZero(ia & ib);
  const double uni = cv::countNonZero(ia | ib);
  return uni == 0 ? 1.0 : inter / uni;
}

// ----------------------------------------------------------------------------------------------

Status BackgroundModelOptions::Validate() const {
  if (history < 1 || history > 100000) {
    return InvalidArgument("background model: history must be in [1, 100000] frames");
  }
  if (!(mog2_var_threshold > 0)) {
    return InvalidArgument("background model: mog2_var_threshold must be > 0");
  }
  if (!(mog2_background_ratio > 0 && mog2_background_ratio <= 1)) {
    return InvalidArgument("background model: mog2_background_ratio must be in (0, 1]");
  }
  if (!(knn_dist2_threshold > 0)) {
    return InvalidArgument("background model: knn_dist2_threshold must be > 0");
  }
  if (!(shadow_threshold > 0 && shadow_threshold < 1)) {
    return InvalidArgument("background model: shadow_threshold must be in (0, 1)");
  }
  if (!(quiet_fraction > 0 && quiet_fraction <= 1)) {
    return InvalidArgument("background model: quiet_fraction must be in (0, 1]");
  }
  if (!(quiet_window > 0 && quiet_window <= 0.5)) {
    return InvalidArgument("background model: quiet_window must be in (0, 0.5]");
  }
  return clean.Validate().WithContext("background model");
}

Result<cv::Mat> EstimateQuietPlate(const std::vector<cv::Mat>& frames,
                                   const BackgroundModelOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  const int n = static_cast<int>(frames.size());
  if (n < 2)
    return InvalidArgument("quiet plate: needs at least 2 frames, got " + std::to_string(n));
  for (int t = 0; t < n; ++t) {
    MOCAP_RETURN_IF_ERROR(CheckColourImage(frames[t], "quiet plate: frame " + std::to_string(t)));
    if (frames[t].size() != frames[0].size()) {
      return InvalidArgument("quiet plate: frame " + std::to_string(t) + " has size " +
                             SizeString(frames[t]) + ", frame 0 " + SizeString(frames[0]));
    }
  }
  try {
    const cv::Size full = frames[0].size();
    // The motion is measured and the frames chosen at about 480 px: enough for windows of tens
    // of pixels, and it keeps n small images instead of n large ones.
    const double scale = std::min(1.0, 480.0 / std::max(full.width, full.height));
    const cv::Size low(std::max(1, static_cast<int>(std::lround(full.width * scale))),
                       std::max(1, static_cast<int>(std::lround(full.height * scale))));
    std::vector<cv::Mat> small(n);
    for (int t = 0; t < n; ++t) {
      cv::Mat s;
      if (low == full) {
        s = frames[t];
      } else {
        cv::resize(frames[t], s, low, 0, 0, cv::INTER_AREA);
      }
      s.convertTo(small[t], CV_32FC3);
    }
    const int window = std::max(1, static_cast<int>(std::lround(options.quiet_window *
                                                                std::max(low.width, low.height)))) |
                       1;
    std::vector<cv::Mat> motion(n);
    for (int t = 0; t < n; ++t) {
      cv::Mat m(low, CV_32F, cv::Scalar(0));
      for (const int u : {t - 1, t + 1}) {
        if (u < 0 || u >= n) continue;
        cv::Mat diff, sum;
        cv::absdiff(small[t], small[u], diff);
        cv::transform(diff, sum, cv::Matx13f(1, 1, 1));
        m = cv::max(m, sum);
      }
      cv::boxFilter(m, motion[t], -1, cv::Size(window, window), cv::Point(-1, -1), true,
                    cv::BORDER_REPLICATE);
    }
    small.clear();
    // Per low-resolution cell, the s quietest frames.
    const int s = std::clamp(static_cast<int>(std::lround(options.quiet_fraction * n)), 1, n);
    const int cells = low.area();
    std::vector<int> chosen(static_cast<size_t>(cells) * s);
    cv::parallel_for_(cv::Range(0, low.height), [&](const cv::Range& rows) {
      std::vector<std::pair<float, int>> order(n);
      for (int y = rows.start; y < rows.end; ++y) {
        for (int x = 0; x < low.width; ++x) {
          for (int t = 0; t < n; ++t) order[t] = {motion[t].at<float>(y, x), t};
          std::partial_sort(order.begin(), order.begin() + s, order.end());
          int* out = &chosen[(static_cast<size_t>(y) * low.width + x) * s];
          for (int i = 0; i < s; ++i) out[i] = order[i].second;
        }
      }
    });
    // The full-resolution plate: per pixel and channel, the median over its cell's frames.
    cv::Mat plate(full, CV_8UC3);
    cv::parallel_for_(cv::Range(0, full.height), [&](const cv::Range& rows) {
      std::vector<uint8_t> values(s);
      for (int y = rows.start; y < rows.end; ++y) {
        const int ly = std::min(low.height - 1, static_cast<int>(y * scale));
        cv::Vec3b* out = plate.ptr<cv::Vec3b>(y);
        for (int x = 0; x < full.width; ++x) {
          const int lx = std::min(low.width - 1, static_cast<int>(x * scale));
          const int* cell = &chosen[(static_cast<size_t>(ly) * low.width + lx) * s];
          for (int ch = 0; ch < 3; ++ch) {
            for (int i = 0; i < s; ++i) values[i] = frames[cell[i]].ptr<cv::Vec3b>(y)[x][ch];
            std::nth_element(values.begin(), values.begin() + s / 2, values.end());
            out[x][ch] = values[s / 2];
          }
        }
      }
    });
    return plate;
  } catch (const cv::Exception& e) {
    return Internal(std::string("quiet plate: OpenCV: ") + e.what());
  }
}

struct BackgroundModel::Impl {
  BackgroundModelOptions options;
  cv::Ptr<cv::BackgroundSubtractor> subtractor;  // MOG2 or KNN
  std::vector<cv::Mat> kept;  // kQuietMedian: the learned frames, normalised, until Finish()
  cv::Mat plate;              // kQuietMedian: the estimated plate, after Finish()
  cv::Mat reference;          // the first learned frame, blurred: the gain reference
  int frames = 0;

  bool quiet() const { return options.method == BackgroundModelOptions::Method::kQuietMedian; }

  // Estimates the quiet median's plate once and releases the frames; OK for other methods.
  Status FinishQuiet() {
    if (!quiet() || !plate.empty()) return Status::Ok();
    if (frames == 0) return FailedPrecondition("background model: no frames learned");
    if (kept.size() == 1) {
      plate = kept[0];  // one frame has no motion to measure: it is the plate
    } else {
      MOCAP_ASSIGN_OR_RETURN(plate, EstimateQuietPlate(kept, options));
    }
    kept.clear();
    kept.shrink_to_fit();
    return Status::Ok();
  }

  // The frame blurred and brought to the reference's gain.
  cv::Mat Normalised(const cv::Mat& frame, const cv::Mat& gain_reference) const {
    cv::Mat f = Blurred(frame, ScaledToImage(options.clean, frame.size()).blur_sigma);
    if (options.compensate_gain && !gain_reference.empty()) {
      f = DivideGain(f, EstimateGain(f, gain_reference));
    }
    return f;
  }

  Status Check(const cv::Mat& frame) const {
    MOCAP_RETURN_IF_ERROR(CheckColourImage(frame, "frame"));
    if (!reference.empty() && frame.size() != reference.size()) {
      return InvalidArgument("frame size " + SizeString(frame) +
                             " does not match the model's size " + SizeString(reference));
    }
    return Status::Ok();
  }
};

BackgroundModel::BackgroundModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
BackgroundModel::~BackgroundModel() = default;

Result<std::unique_ptr<BackgroundModel>> BackgroundModel::Create(
    const BackgroundModelOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  try {
    if (options.method == BackgroundModelOptions::Method::kMog2) {
      auto mog2 = cv::createBackgroundSubtractorMOG2(options.history, options.mog2_var_threshold,
                                                     options.detect_shadows);
      mog2->setShadowThreshold(options.shadow_threshold);
      mog2->setBackgroundRatio(options.mog2_background_ratio);
      impl->subtractor = mog2;
    } else if (options.method == BackgroundModelOptions::Method::kKnn) {
      auto knn = cv::createBackgroundSubtractorKNN(options.history, options.knn_dist2_threshold,
                                                   options.detect_shadows);
      knn->setShadowThreshold(options.shadow_threshold);
      impl->subtractor = knn;
    }
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
  return std::unique_ptr<BackgroundModel>(new BackgroundModel(std::move(impl)));
}

Status BackgroundModel::Learn(const cv::Mat& frame) {
  MOCAP_RETURN_IF_ERROR(impl_->Check(frame).WithContext("background model"));
  try {
    if (impl_->reference.empty()) {
      impl_->reference =
          impl_->quiet()
              ? frame.clone()
              : Blurred(frame, ScaledToImage(impl_->options.clean, frame.size()).blur_sigma);
    }
    if (impl_->quiet()) {
      if (!impl_->plate.empty()) {
        return FailedPrecondition("background model: Learn after Finish");
      }
      // Kept sharp: the plate is compared with sharp frames, SilhouetteFromPlate blurs both.
      const double gain =
          impl_->options.compensate_gain ? EstimateGain(frame, impl_->reference) : 1.0;
      impl_->kept.push_back(gain == 1.0 ? frame.clone() : DivideGain(frame, gain));
    } else {
      const cv::Mat f = impl_->Normalised(frame, impl_->reference);
      cv::Mat fg;
      impl_->subtractor->apply(f, fg, -1);  // learning rate 1 / min(frames, history)
    }
    ++impl_->frames;
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
  return Status::Ok();
}

Status BackgroundModel::Finish() { return impl_->FinishQuiet(); }

Result<cv::Mat> BackgroundModel::Mask(const cv::Mat& frame) {
  if (impl_->frames == 0) {
    return FailedPrecondition("background model: no frames learned before asking for a mask");
  }
  MOCAP_RETURN_IF_ERROR(impl_->Check(frame).WithContext("background model"));
  if (impl_->quiet()) {
    MOCAP_RETURN_IF_ERROR(Finish());
    return SilhouetteFromPlate(frame, impl_->plate, impl_->options.clean);
  }
  try {
    cv::Mat background;
    impl_->subtractor->getBackgroundImage(background);
    if (background.type() != CV_8UC3) {
      return Internal("background model: the model gives no colour background image");
    }
    // The gain against the learned background, which holds no person, rather than against the
    // first frame, which does.
    const cv::Mat f = impl_->Normalised(frame, background);
    cv::Mat fg;
    impl_->subtractor->apply(f, fg, 0.0);  // rate 0: the model is not changed
    // 255 = foreground, 127 = shadow, 0 = background.
    return RefineBoundary(CleanMask(fg > 200, impl_->options.clean), f, background, 1.0,
                          impl_->options.clean);
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
}

Result<cv::Mat> BackgroundModel::BackgroundImage() const {
  if (impl_->frames == 0) return FailedPrecondition("background model: no frames learned");
  if (impl_->quiet()) {
    // The plate is estimated once, on first use; the model's state is not otherwise visible.
    MOCAP_RETURN_IF_ERROR(impl_->FinishQuiet());
    return impl_->plate.clone();
  }
  try {
    cv::Mat background;
    impl_->subtractor->getBackgroundImage(background);
    return background;
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
}

int BackgroundModel::frames_learned() const { return impl_->frames; }

}  // namespace mocap
