#include "recon/silhouette/silhouette.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "model/canonical_skeleton.h"
#include "recon/camera/rig.h"
#include "recon/synth/image_effects.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

constexpr int kNumFrames = 20;
constexpr int kSize = 320;

// One synthetic capture shared by the tests: the template body walking for kNumFrames frames,
// seen by the 8-camera ring at 320x320, soft shadows on the floor.
class SilhouetteTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto body = MakeTemplateBody();
    ASSERT_TRUE(body.ok()) << body.status().ToString();
    body_ = new BodyModel(std::move(body).value());
    RingRigOptions ro;
    ro.width = kSize;
    ro.height = kSize;
    ro.focal_length_px = 430.0 * kSize / 1024.0;
    cameras_ = new std::vector<Camera>(MakeRingRig(ro));
    ASSERT_EQ(cameras_->size(), 8u);
    RenderOptions render;
    render.shadows = true;
    auto renderer = SceneRenderer::Create(*cameras_, body_->rest_mesh, body_->part_labels, render);
    ASSERT_TRUE(renderer.ok()) << renderer.status().ToString();
    renderer_ = renderer->release();
    ProceduralMotionOptions po;
    po.num_frames = kNumFrames;
    po.fps = 5.0;  // 4 s of walking (2.8 m round the circle), a subsample as a learned model gets
    auto motion = MakeProceduralMotion(body_->skeleton, po);
    ASSERT_TRUE(motion.ok()) << motion.status().ToString();
    poses_ = new std::vector<Eigen::VectorXd>(std::move(motion).value());
  }
  static void TearDownTestSuite() {
    delete poses_;
    delete renderer_;
    delete cameras_;
    delete body_;
  }

  // The gain of frame f: a lighting change sweeping 0.88 .. 1.12 over the sequence.
  static double Gain(int f) { return 1.0 + 0.12 * std::sin(2 * kPi * f / kNumFrames + 0.3); }

  // Renders frame f with `gain` and, with noise > 0, Gaussian image noise of that sigma.
  static std::vector<RenderedView> RenderFrame(int f, double gain, double noise) {
    std::vector<RenderedView> views;
    const Status s = renderer_->Render(body_->PosedVertices((*poses_)[f]), gain, &views);
    EXPECT_TRUE(s.ok()) << s.ToString();
    if (noise > 0) {
      for (size_t c = 0; c < views.size(); ++c) {
        AddImageNoise(&views[c].colour, noise, static_cast<uint32_t>(1000 * f + c + 1));
      }
    }
    return views;
  }

  // The plate of camera c with sensor noise of its own (a plate is a photograph too).
  static cv::Mat NoisyPlate(int c, double noise) {
    cv::Mat plate = renderer_->Plate(c).clone();
    AddImageNoise(&plate, noise, static_cast<uint32_t>(777 + c));
    return plate;
  }

  static BodyModel* body_;
  static std::vector<Camera>* cameras_;
  static SceneRenderer* renderer_;
  static std::vector<Eigen::VectorXd>* poses_;
};

BodyModel* SilhouetteTest::body_ = nullptr;
std::vector<Camera>* SilhouetteTest::cameras_ = nullptr;
SceneRenderer* SilhouetteTest::renderer_ = nullptr;
std::vector<Eigen::VectorXd>* SilhouetteTest::poses_ = nullptr;

// The plates are noise-free renderings, as a synthetic capture writes them (background/<cam>.png)
// and as a plate averaged over many frames nearly is; the images have noise of sigma 3.
TEST_F(SilhouetteTest, PlateDifferencingMatchesExactMasksUnderNoiseShadowsAndLightChange) {
  const SilhouetteOptions options;
  const int num_cameras = renderer_->num_cameras();
  std::vector<cv::Mat> plates;
  for (int c = 0; c < num_cameras; ++c) plates.push_back(renderer_->Plate(c));
  std::vector<double> sum(num_cameras, 0.0), worst(num_cameras, 1.0);
  int frames = 0;
  // Frames spread over the sequence, including the extreme gains 0.88 and 1.12.
  for (int f = 0; f < kNumFrames; f += 3) {
    const double gain = Gain(f);
    const std::vector<RenderedView> views = RenderFrame(f, gain, 3.0);
    for (int c = 0; c < num_cameras; ++c) {
      auto mask = SilhouetteFromPlate(views[c].colour, plates[c], options);
      ASSERT_TRUE(mask.ok()) << mask.status().ToString();
      ASSERT_EQ(mask->type(), CV_8UC1);
      const double iou = MaskIoU(*mask, views[c].mask);
      sum[c] += iou;
      worst[c] = std::min(worst[c], iou);
    }
    ++frames;
  }
  double total = 0;
  for (int c = 0; c < num_cameras; ++c) {
    std::printf("camera %s: mean IoU %.4f, worst %.4f over %d frames\n",
                (*cameras_)[c].name.c_str(), sum[c] / frames, worst[c], frames);
    total += sum[c] / frames;
    // Each view by itself stays near the requirement on the mean. The worst view (measured
    // 0.953) sees a skin-coloured forearm against a floor of nearly its colour and brightness.
    EXPECT_GE(sum[c] / frames, 0.93) << "camera " << (*cameras_)[c].name;
  }
  const double mean = total / num_cameras;
  std::printf("all cameras: mean IoU %.4f\n", mean);
  // The requirement: mean IoU >= 0.97 against the exact masks. At 320x320 the subject is about
  // 80 px tall, so 0.97 allows errors of only about one pixel along part of the outline.
  EXPECT_GE(mean, 0.97);
}

TEST_F(SilhouetteTest, PureGainChangeOfThePlateIsEmpty) {
  for (const double gain : {0.88, 0.94, 1.06, 1.12}) {
    for (int c = 0; c < renderer_->num_cameras(); c += 3) {
      cv::Mat image;
      renderer_->Plate(c).convertTo(image, -1, gain);
      AddImageNoise(&image, 3.0, static_cast<uint32_t>(c + 11));
      double estimated = 0;
      auto raw = RawForegroundFromPlate(image, NoisyPlate(c, 3.0), SilhouetteOptions(), &estimated);
      ASSERT_TRUE(raw.ok()) << raw.status().ToString();
      // The median ratio is exact up to rounding to grey levels and noise: 0.5% is a tenth of the
      // smallest gain tested here.
      EXPECT_NEAR(estimated, gain, 0.005) << "camera " << c;
      auto mask = SilhouetteFromPlate(image, NoisyPlate(c, 3.0), SilhouetteOptions());
      ASSERT_TRUE(mask.ok());
      EXPECT_EQ(cv::countNonZero(*mask), 0) << "gain " << gain << ", camera " << c;
    }
  }
  // Without compensation the same change is foreground somewhere: the test can fail.
  SilhouetteOptions no_gain;
  no_gain.compensate_gain = false;
  no_gain.highlight_max_ratio = 1.05;
  cv::Mat bright;
  renderer_->Plate(0).convertTo(bright, -1, 1.12);
  auto mask = SilhouetteFromPlate(bright, renderer_->Plate(0), no_gain);
  ASSERT_TRUE(mask.ok());
  EXPECT_GT(cv::countNonZero(*mask), 0);
}

TEST_F(SilhouetteTest, ShadowOnTheFloorIsBackground) {
  const std::vector<RenderedView> views = RenderFrame(0, 1.0, 0.0);
  int shadow_pixels = 0, raw_foreground = 0, mask_foreground = 0;
  for (int c = 0; c < renderer_->num_cameras(); ++c) {
    const cv::Mat& plate = renderer_->Plate(c);
    // The shadow: off the subject, darker than the plate by more than noise.
    cv::Mat diff;
    cv::absdiff(views[c].colour, plate, diff);
    cv::Mat grey;
    cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
    const cv::Mat shadow = (grey > 8) & (views[c].mask == 0);
    auto raw = RawForegroundFromPlate(views[c].colour, plate, SilhouetteOptions());
    auto mask = SilhouetteFromPlate(views[c].colour, plate, SilhouetteOptions());
    ASSERT_TRUE(raw.ok() && mask.ok());
    shadow_pixels += cv::countNonZero(shadow);
    raw_foreground += cv::countNonZero(shadow & *raw);
    mask_foreground += cv::countNonZero(shadow & *mask);
  }
  std::printf("shadow pixels %d: raw foreground %d, cleaned foreground %d\n", shadow_pixels,
              raw_foreground, mask_foreground);
  // The scene has a shadow to test (at 320x320 a few hundred pixels per view).
  ASSERT_GT(shadow_pixels, 8 * 100);
  // The renderer's shadow scales the floor's colour (measured: no shadow pixel is foreground);
  // 1% allows a pixel or two per view where the shadow's edge meets the feet.
  EXPECT_LT(raw_foreground, 0.01 * shadow_pixels);
  EXPECT_LT(mask_foreground, 0.01 * shadow_pixels);
  // Differencing on brightness alone would take the shadow for the person.
  SilhouetteOptions strict;
  strict.shadow_min_ratio = 0.95;
  int strict_foreground = 0;
  for (int c = 0; c < renderer_->num_cameras(); ++c) {
    cv::Mat diff;
    cv::absdiff(views[c].colour, renderer_->Plate(c), diff);
    cv::Mat grey;
    cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
    const cv::Mat shadow = (grey > 8) & (views[c].mask == 0);
    auto raw = RawForegroundFromPlate(views[c].colour, renderer_->Plate(c), strict);
    ASSERT_TRUE(raw.ok());
    strict_foreground += cv::countNonZero(shadow & *raw);
  }
  EXPECT_GT(strict_foreground, 0.5 * shadow_pixels);
}

TEST_F(SilhouetteTest, LargestComponentRuleRemovesASmallSeparateBlob) {
  const std::vector<RenderedView> views = RenderFrame(5, 1.0, 0.0);
  const cv::Mat& exact = views[0].mask;
  cv::Mat with_blob = exact.clone();
  // A blob of 29 px in a corner, well away from the subject: above the area floor (10 px here),
  // below the fraction (5%) of the subject's area.
  cv::circle(with_blob, cv::Point(20, 20), 3, cv::Scalar(255), cv::FILLED);
  ASSERT_EQ(cv::countNonZero(exact(cv::Rect(0, 0, 40, 40))), 0);
  const int blob = cv::countNonZero(with_blob(cv::Rect(0, 0, 40, 40)));
  SilhouetteOptions options;
  options.min_component_area = 10;
  ASSERT_GT(blob, options.min_component_area);
  ASSERT_LT(blob, options.component_fraction * cv::countNonZero(exact));
  const cv::Mat cleaned = CleanMask(with_blob, options);
  EXPECT_EQ(cv::countNonZero(cleaned(cv::Rect(0, 0, 40, 40))), 0);
  // The rest is the exact mask but for stray pixels of the rendering.
  EXPECT_GT(MaskIoU(cleaned, exact), 0.995);
  // With a fraction small enough the blob counts as a part of the subject and stays.
  options.component_fraction = 0.001;
  const cv::Mat kept = CleanMask(with_blob, options);
  EXPECT_EQ(cv::countNonZero(kept(cv::Rect(0, 0, 40, 40))), blob);
}

// A body cut in two where the clothes match the background (legs a small gap below the
// torso), and a blob of a third of the body's area far from it, as a change of the light on a
// glossy floor leaves: the far rule drops the blob and keeps the legs; without it both stay.
TEST(CleanMaskTest, FarRuleDropsALargeDistantBlobAndKeepsNearParts) {
  constexpr int kW = 400, kH = 400;
  cv::Mat raw(kH, kW, CV_8UC1, cv::Scalar(0));
  const cv::Rect torso(150, 40, 60, 140), legs(155, 190, 50, 120), blob(10, 330, 80, 45);
  raw(torso).setTo(255);
  raw(legs).setTo(255);  // 10 px below the torso: beyond attach_distance 5, within far 40
  raw(blob).setTo(255);  // more than 100 px from both
  const int body = torso.area() + legs.area();
  ASSERT_GT(blob.area(), 0.3 * torso.area());
  ASSERT_LT(blob.area(), 0.5 * torso.area());
  ASSERT_GT(legs.area(), 0.5 * torso.area());
  SilhouetteOptions options;
  options.attach_distance = 5;
  options.fill_holes = false;
  // Without the rule the blob is a part (more than component_fraction of the largest).
  cv::Mat cleaned = CleanMask(raw, options);
  EXPECT_EQ(cv::countNonZero(cleaned(blob)), blob.area());
  EXPECT_EQ(cv::countNonZero(cleaned), body + blob.area());
  options.far_distance = 40;
  options.far_fraction = 0.5;
  cleaned = CleanMask(raw, options);
  EXPECT_EQ(cv::countNonZero(cleaned(blob)), 0);
  EXPECT_EQ(cv::countNonZero(cleaned), body);
  // A component of less than far_fraction near the body stays: the legs made smaller.
  cv::Mat small_legs = raw.clone();
  small_legs(cv::Rect(legs.x, legs.y + 60, legs.width, legs.height - 60)).setTo(0);
  ASSERT_LT(legs.width * 60, 0.5 * torso.area());
  cleaned = CleanMask(small_legs, options);
  EXPECT_EQ(cv::countNonZero(cleaned), torso.area() + legs.width * 60);
  // A blob as large as far_fraction of the largest is kept wherever it is.
  options.far_fraction = 0.3;
  cleaned = CleanMask(raw, options);
  EXPECT_EQ(cv::countNonZero(cleaned(blob)), blob.area());
  // And the rule scales with the view like the other sizes: 40 px at a 4000 px reference is
  // 4 px on this 400 px image, too short to reach the smaller legs.
  options.far_fraction = 0.5;
  options.size_reference = 4000;
  options.attach_distance = 50;  // 5 px here
  cleaned = CleanMask(small_legs, options);
  EXPECT_EQ(cv::countNonZero(cleaned), torso.area());
}

TEST_F(SilhouetteTest, HolesInsideTheBodyAreFilled) {
  const std::vector<RenderedView> views = RenderFrame(10, 1.0, 0.0);
  for (int c = 0; c < renderer_->num_cameras(); ++c) {
    const cv::Mat& exact = views[c].mask;
    // Holes of radius 1 (5 px) at three pixels 3 px or more inside the outline, so that each is
    // enclosed by foreground.
    cv::Mat inner;
    cv::erode(exact, inner, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(7, 7)));
    std::vector<cv::Point> inside;
    cv::findNonZero(inner, inside);
    ASSERT_GT(inside.size(), 30u) << "camera " << c;
    cv::Mat holed = exact.clone();
    const std::vector<cv::Point> centres = {inside[inside.size() / 6], inside[inside.size() / 2],
                                            inside[5 * inside.size() / 6]};
    for (const cv::Point& p : centres) cv::circle(holed, p, 1, cv::Scalar(0), cv::FILLED);
    ASSERT_GT(cv::countNonZero(holed != exact), 10);
    SilhouetteOptions options;
    const cv::Mat filled = CleanMask(holed, options);
    for (const cv::Point& p : centres) {
      EXPECT_EQ(filled.at<uint8_t>(p), 255) << "camera " << c << " hole at " << p;
    }
    // Nothing else changes: the result is that of the mask without the holes (which differs from
    // the exact mask by a pixel or two: stray single pixels of the rendering).
    EXPECT_EQ(cv::countNonZero(filled != CleanMask(exact, options)), 0) << "camera " << c;
    EXPECT_LE(cv::countNonZero(filled != exact), 5) << "camera " << c;
    // Holes above max_hole_fraction of the mask stay (a gap between an arm and the body).
    options.max_hole_fraction = 1e-4;
    EXPECT_EQ(CleanMask(holed, options).at<uint8_t>(centres[0]), 0) << "camera " << c;
    options = SilhouetteOptions();
    options.fill_holes = false;
    EXPECT_EQ(CleanMask(holed, options).at<uint8_t>(centres[0]), 0) << "camera " << c;
  }
}

TEST_F(SilhouetteTest, LearnedModelOnAMovingSubject) {
  const int num_cameras = renderer_->num_cameras();
  std::vector<std::vector<RenderedView>> frames;
  for (int f = 0; f < kNumFrames; ++f) frames.push_back(RenderFrame(f, Gain(f), 3.0));
  using Method = BackgroundModelOptions::Method;
  auto name = [](Method m) {
    return m == Method::kMog2 ? "MOG2" : m == Method::kKnn ? "KNN" : "quiet median";
  };
  for (const auto method : {Method::kMog2, Method::kKnn, Method::kQuietMedian}) {
    BackgroundModelOptions options;
    options.method = method;
    options.history = kNumFrames;  // every learned frame counts
    // The Gaussian mixtures with the cleaning they were measured with (CleanMask's own defaults);
    // the quiet median with the learned models' default, LearnedModelCleaning().
    if (method != Method::kQuietMedian) options.clean = SilhouetteOptions();
    double total = 0;
    for (int c = 0; c < num_cameras; ++c) {
      auto model = BackgroundModel::Create(options);
      ASSERT_TRUE(model.ok()) << model.status().ToString();
      for (int f = 0; f < kNumFrames; ++f) ASSERT_TRUE((*model)->Learn(frames[f][c].colour).ok());
      EXPECT_EQ((*model)->frames_learned(), kNumFrames);
      double sum = 0;
      for (int f = 0; f < kNumFrames; ++f) {
        auto mask = (*model)->Mask(frames[f][c].colour);
        ASSERT_TRUE(mask.ok()) << mask.status().ToString();
        sum += MaskIoU(*mask, frames[f][c].mask);
      }
      std::printf("%s camera %s: mean IoU %.4f over %d frames\n", name(method),
                  (*cameras_)[c].name.c_str(), sum / kNumFrames, kNumFrames);
      total += sum / kNumFrames;
    }
    const double mean = total / num_cameras;
    std::printf("%s all cameras: mean IoU %.4f\n", name(method), mean);
    // Measured 0.948 (MOG2), 0.928 (KNN) and 0.957 (quiet median) against 0.980 for the
    // plates. The Gaussian mixtures lose where the person dwells: a camera that sees the subject
    // walk along its line of sight has the same pixels covered in many of the 20 frames (the
    // worst views: 0.87 to 0.91), and those become background; the quiet median takes those
    // pixels from the frames where nothing moves near them. The bounds leave about 0.02 of margin
    // (KNN's random sampling is seeded, but sensitive to any change of the frames).
    EXPECT_GE(mean, method == Method::kKnn ? 0.90 : method == Method::kMog2 ? 0.92 : 0.935);
  }
}

// A person who stands at one place in most frames, shifting a little from frame to frame, then
// steps away: the per-pixel median there is the person, the quiet median the background.
TEST(QuietPlateTest, RecoversTheBackgroundWhereThePersonDwells) {
  constexpr int kFrames = 20, kDwell = 14, kW = 240, kH = 320;
  cv::Mat background(kH, kW, CV_8UC3);
  cv::randu(background, cv::Scalar::all(40), cv::Scalar::all(220));
  cv::GaussianBlur(background, background, cv::Size(0, 0), 2.0);  // a textured wall
  std::vector<cv::Mat> frames;
  for (int t = 0; t < kFrames; ++t) {
    cv::Mat f = background.clone();
    // Frames 0..13 at (80, 120), then at (180, 250), far away, swaying by up to 6 px (a person
    // who stands still is background to any learned model).
    const cv::Point sway((t % 4) * 2, (t % 3) * 2);
    const cv::Point centre = (t < kDwell ? cv::Point(80, 120) : cv::Point(180, 250)) + sway;
    // The body: bands of shading 4 px apart that move with it, so that its inside changes when
    // it sways, as a body's shading does.
    cv::Mat body(kH, kW, CV_8UC1, cv::Scalar(0));
    cv::ellipse(body, centre, cv::Size(25, 50), 0, 0, 360, cv::Scalar(255), cv::FILLED);
    for (int y = 0; y < kH; ++y) {
      const bool dark = ((y - centre.y + 1000) / 4) % 2 == 0;
      f.row(y).setTo(dark ? cv::Scalar(70, 100, 180) : cv::Scalar(100, 135, 215), body.row(y));
    }
    AddImageNoise(&f, 3.0, static_cast<uint32_t>(100 + t));
    frames.push_back(f);
  }
  // Where the person dwells: the ellipse's core, covered in every one of the first 14 frames.
  const cv::Rect dwell(70, 90, 20, 50);
  // The mean absolute error over the core's pixels and channels (grey levels).
  auto error = [&](const cv::Mat& plate) {
    cv::Mat diff;
    cv::absdiff(plate(dwell), background(dwell), diff);
    const cv::Scalar m = cv::mean(diff);
    return (m[0] + m[1] + m[2]) / 3;
  };
  BackgroundModelOptions options;
  auto plate = EstimateQuietPlate(frames, options);
  ASSERT_TRUE(plate.ok()) << plate.status().ToString();
  // The median of 2 quiet frames of noise sigma 3: a mean absolute error of about 2 grey levels;
  // 4 allows for the frames' noise and none of the person's colour (measured 2.4 against 30
  // for the median of all frames).
  std::printf("quiet plate: error %.2f grey levels where the person dwells\n", error(*plate));
  EXPECT_LT(error(*plate), 4.0);
  // The per-pixel median of all frames is the person there: the test can tell the two apart.
  options.quiet_fraction = 1.0;
  auto median = EstimateQuietPlate(frames, options);
  ASSERT_TRUE(median.ok()) << median.status().ToString();
  std::printf("median of all frames: error %.2f\n", error(*median));
  EXPECT_GT(error(*median), 20.0);

  // Through the model: the masks of the dwelling frames hold the person and nothing else.
  auto model = BackgroundModel::Create(BackgroundModelOptions());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  for (const cv::Mat& f : frames) ASSERT_TRUE((*model)->Learn(f).ok());
  ASSERT_TRUE((*model)->Finish().ok());
  EXPECT_FALSE((*model)->Learn(frames[0]).ok()) << "learning after Finish";
  cv::Mat truth(kH, kW, CV_8UC1, cv::Scalar(0));
  cv::ellipse(truth, cv::Point(80, 120), cv::Size(25, 50), 0, 0, 360, cv::Scalar(255), cv::FILLED);
  auto mask = (*model)->Mask(frames[0]);
  ASSERT_TRUE(mask.ok()) << mask.status().ToString();
  // Measured 0.995: the ellipse's boundary, blurred by the default pre-blur, decides the rest.
  std::printf("mask IoU %.4f\n", MaskIoU(*mask, truth));
  EXPECT_GT(MaskIoU(*mask, truth), 0.97);

  EXPECT_FALSE(EstimateQuietPlate({frames[0]}, BackgroundModelOptions()).ok()) << "one frame";
  EXPECT_FALSE(
      EstimateQuietPlate({frames[0], cv::Mat(10, 10, CV_8UC3)}, BackgroundModelOptions()).ok())
      << "sizes differ";
  BackgroundModelOptions bad;
  bad.quiet_fraction = 0;
  EXPECT_FALSE(bad.Validate().ok());
  bad = BackgroundModelOptions();
  bad.quiet_window = 0.9;
  EXPECT_FALSE(bad.Validate().ok());
}

// Sizes given for a 1920 px view scale to the view; small closings vanish.
TEST(ScaledToImageTest, ScalesSizesByTheLargerSide) {
  SilhouetteOptions o = LearnedModelCleaning();
  ASSERT_EQ(o.size_reference, 1920.0);
  const SilhouetteOptions same = ScaledToImage(o, cv::Size(1080, 1920));
  EXPECT_EQ(same.close_radius, o.close_radius);
  EXPECT_EQ(same.median_size, o.median_size);
  EXPECT_EQ(same.size_reference, 0.0);
  const SilhouetteOptions half = ScaledToImage(o, cv::Size(960, 540));
  EXPECT_EQ(half.close_radius, 5);
  EXPECT_EQ(half.open_radius, 1);
  EXPECT_DOUBLE_EQ(half.blur_sigma, 1.0);
  EXPECT_EQ(half.median_size, 3);
  EXPECT_EQ(half.min_component_area, 5);
  const SilhouetteOptions small = ScaledToImage(o, cv::Size(320, 320));
  EXPECT_EQ(small.close_radius, 0) << "1.7 px of closing is none";
  EXPECT_EQ(small.median_size, 0);
  SilhouetteOptions own;  // size_reference 0: unchanged
  EXPECT_EQ(ScaledToImage(own, cv::Size(4000, 3000)).attach_distance, own.attach_distance);
}

TEST_F(SilhouetteTest, BadInputsAreErrors) {
  const cv::Mat plate = renderer_->Plate(0);
  const cv::Mat small(120, 160, CV_8UC3, cv::Scalar(10, 20, 30));
  auto r = SilhouetteFromPlate(small, plate, SilhouetteOptions());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("160x120"), std::string::npos) << r.status().ToString();
  EXPECT_NE(r.status().message().find("320x320"), std::string::npos) << r.status().ToString();
  const cv::Mat grey(kSize, kSize, CV_8UC1, cv::Scalar(0));
  r = SilhouetteFromPlate(grey, plate, SilhouetteOptions());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("CV_8UC1"), std::string::npos) << r.status().ToString();
  EXPECT_FALSE(SilhouetteFromPlate(cv::Mat(), plate, SilhouetteOptions()).ok());
  EXPECT_FALSE(SilhouetteFromPlate(plate, cv::Mat(), SilhouetteOptions()).ok());
  // A plate of another scene: a gain far beyond the allowed change.
  cv::Mat dark;
  plate.convertTo(dark, -1, 0.3);
  EXPECT_FALSE(SilhouetteFromPlate(dark, plate, SilhouetteOptions()).ok());

  SilhouetteOptions bad;
  bad.chroma_threshold = 0;
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_FALSE(SilhouetteFromPlate(plate, plate, bad).ok());
  bad = SilhouetteOptions();
  bad.component_fraction = 1.5;
  EXPECT_FALSE(bad.Validate().ok());
  bad = SilhouetteOptions();
  bad.far_fraction = 0;
  EXPECT_FALSE(bad.Validate().ok());
  bad = SilhouetteOptions();
  bad.far_distance = -1;
  EXPECT_FALSE(bad.Validate().ok());
  bad = SilhouetteOptions();
  bad.shadow_min_ratio = 1.0;
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_TRUE(SilhouetteOptions().Validate().ok());
  bad = SilhouetteOptions();
  bad.median_size = 4;
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_TRUE(CleanMask(grey, bad).empty()) << "invalid options give no mask";
  EXPECT_FALSE(CleanMask(grey, SilhouetteOptions()).empty());

  BackgroundModelOptions bad_model;
  bad_model.history = 0;
  EXPECT_FALSE(BackgroundModel::Create(bad_model).ok());
  auto model = BackgroundModel::Create(BackgroundModelOptions());
  ASSERT_TRUE(model.ok());
  EXPECT_FALSE((*model)->Mask(plate).ok()) << "no frames learned yet";
  EXPECT_FALSE((*model)->BackgroundImage().ok());
  ASSERT_TRUE((*model)->Learn(plate).ok());
  auto mismatch = (*model)->Mask(small);
  ASSERT_FALSE(mismatch.ok());
  EXPECT_NE(mismatch.status().message().find("160x120"), std::string::npos);
  EXPECT_FALSE((*model)->Learn(grey).ok());

  // Masks of different sizes have no overlap; equal masks have IoU 1.
  EXPECT_EQ(MaskIoU(grey, cv::Mat(10, 10, CV_8UC1)), 0.0);
  EXPECT_EQ(MaskIoU(grey, grey), 1.0);
}

}  // namespace
}  // namespace mocap
