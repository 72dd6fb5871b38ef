// The silhouette stage on whole synthetic captures written by `mocap synth` at full size: the
// issue's requirement (mean IoU >= 0.97 against the truth masks with noise, shadows and lighting
// change) measured on 1024 px JPEG frames, where compression shifts the raw boundary; and on the
// real video of the Pose2Sim demo (skipped when that third-party data is absent).
#include "recon/silhouette/silhouette_stage.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "recon/capture/capture.h"
#include "recon/synth/synth_capture.h"
#include "tests/support/demo_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;

// Writes a realistic 1024 px capture of `frames` frames (JPEG unless `format` says otherwise).
fs::path WriteCapture(const std::string& name, const std::string& format, int frames) {
  SynthOptions o;
  o.out_dir = ScratchDir("silhouette_stage_test") / name;
  fs::remove_all(o.out_dir);
  o.num_frames = frames;
  o.EnableRealism();
  o.image_format = format;
  o.write_truth_meshes = false;
  auto summary = WriteSyntheticCapture(o);
  EXPECT_TRUE(summary.ok()) << summary.status().ToString();
  return o.out_dir;
}

struct Measured {
  double mean = 0, worst = 1;
};

Measured RunStage(const fs::path& capture_dir, const SilhouetteStageOptions& options,
                  const std::string& label) {
  Measured m;
  auto capture = Capture::Open(capture_dir);
  EXPECT_TRUE(capture.ok()) << capture.status().ToString();
  if (!capture.ok()) return m;
  auto report = WriteSilhouettes(*capture, options, capture_dir / ("out_" + label));
  EXPECT_TRUE(report.ok()) << report.status().ToString();
  if (!report.ok()) return m;
  double sum = 0;
  for (const SilhouetteCameraReport& c : report->cameras) {
    std::printf("%s camera %s (%s): mean IoU %.4f over %d frames\n", label.c_str(),
                c.camera.c_str(), c.method.c_str(), c.mean_truth_iou, c.frames);
    EXPECT_GE(c.mean_truth_iou, 0.0) << "the capture has truth masks";
    sum += c.mean_truth_iou;
    m.worst = std::min(m.worst, c.mean_truth_iou);
  }
  m.mean = sum / report->cameras.size();
  std::printf("%s: mean IoU %.4f, worst view %.4f\n", label.c_str(), m.mean, m.worst);
  return m;
}

TEST(SilhouetteStageTest, RealisticJpegCaptureMeetsTheIouRequirement) {
  const fs::path dir = WriteCapture("jpeg", "jpg", 4);
  SilhouetteStageOptions options;
  const Measured refined = RunStage(dir, options, "refined");
  // The requirement of the silhouette stage: mean IoU >= 0.97 over the views (measured 0.974).
  EXPECT_GE(refined.mean, 0.97);
  // Every view near it: the worst (measured 0.944) sees a pale forearm over a floor tile of
  // nearly its colour and brightness, a part that no differencing can separate.
  EXPECT_GE(refined.worst, 0.93);

  // Without the boundary refinement for lossy frames the masks are about a pixel too wide all
  // round (measured 0.95): the refinement must be what meets the requirement.
  options.lossy_refine_band = 0;
  const Measured raw = RunStage(dir, options, "unrefined");
  EXPECT_GT(refined.mean, raw.mean + 0.01);
}

// Writes a small capture without background plates (so that its background is learned) into
// silhouette_stage_test/`name`: `frames` frames from `cameras` cameras of `size` px (the default
// field of view), no truth meshes.
fs::path WritePlatelessCapture(const std::string& name, int frames, int cameras, int size) {
  SynthOptions o;
  o.out_dir = ScratchDir("silhouette_stage_test") / name;
  fs::remove_all(o.out_dir);
  o.num_frames = frames;
  o.rig.num_cameras = cameras;
  o.rig.width = o.rig.height = size;
  o.rig.focal_length_px = 430.0 * size / 1024;
  o.write_truth_meshes = false;
  auto summary = WriteSyntheticCapture(o);
  EXPECT_TRUE(summary.ok()) << summary.status().ToString();
  fs::remove_all(o.out_dir / "background");
  return o.out_dir;
}

// The first 4 frames of a 48-frame capture without plates, the subject walking: over 4 frames
// (0.13 s) the subject hardly moves, and a background learned from them alone takes it in; the
// background is learned over the whole recording instead, where the places the subject passes
// are empty in most frames, so that the masks of the 4 frames read hold the subject.
TEST(SilhouetteStageTest, TheBackgroundIsLearnedOverTheWholeRecording) {
  const fs::path dir = WritePlatelessCapture("walk", 48, 8, 320);
  CaptureOptions co;
  co.end_frame = 4;
  auto capture = Capture::Open(dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  ASSERT_EQ(capture->recording_end(), 48);
  auto mean_iou = [&](const SilhouetteStageOptions& so, const std::string& label) {
    auto report = WriteSilhouettes(*capture, so, dir / ("out_" + label));
    EXPECT_TRUE(report.ok()) << report.status().ToString();
    if (!report.ok()) return -1.0;
    double sum = 0;
    for (const SilhouetteCameraReport& c : report->cameras) {
      EXPECT_EQ(c.method, "learned");
      sum += c.mean_truth_iou;
    }
    const double mean = sum / report->cameras.size();
    std::printf("%s: mean IoU %.3f over frames 0-3\n", label.c_str(), mean);
    return mean;
  };
  SilhouetteStageOptions so;
  const double recording = mean_iou(so, "recording");
  so.learn_from_selection = true;
  const double selection = mean_iou(so, "selection");
  // Measured 0.881 and 0.299. Over 1.6 s of walking some of the places the subject takes in the
  // first frames are taken again in others, which the recording's background keeps a little of.
  EXPECT_GE(recording, 0.85);
  EXPECT_LT(selection, 0.5);
}

// A frame outside the selection that does not decode (cut short) is left out of the learning;
// the selected frames are masked as usual. A selected frame that does not decode stays an error
// (Capture::Open reports it first).
TEST(SilhouetteStageTest, AnUnreadableFrameOutsideTheSelectionIsNotLearnedFrom) {
  const fs::path dir = WritePlatelessCapture("cut", 6, 4, 160);
  const fs::path cut = dir / "images" / "01" / "000004.jpg";
  fs::resize_file(cut, fs::file_size(cut) / 2);
  CaptureOptions co;
  co.end_frame = 2;
  auto capture = Capture::Open(dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  std::vector<std::string> messages;
  Progress progress;
  progress.report = [&](const std::string& stage, double, const std::string& message) {
    if (stage == "background") messages.push_back(message);
  };
  auto report = WriteSilhouettes(*capture, {}, dir / "out", progress);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  ASSERT_EQ(report->cameras.size(), 4u);
  EXPECT_EQ(report->cameras[1].frames, 2);
  ASSERT_EQ(messages.size(), 4u);
  EXPECT_NE(messages[0].find("learned from 6 frames of the recording's 6"), std::string::npos)
      << messages[0];
  EXPECT_NE(messages[1].find("learned from 5 frames of the recording's 6"), std::string::npos)
      << messages[1];
}

using testing::kPose2SimDemo;
using testing::MakeDemoCapture;

// The real four-camera video without plates (one person walking on the spot on a black
// platform, a bystander standing still): the learned masks hold one person-sized component.
TEST(SilhouetteStageTest, RealVideoMasksHoldOnePerson) {
  MOCAP_REQUIRE_SHARED_FILE(calib, std::string(kPose2SimDemo) + "/calibration/Calib.qca.txt");
  MOCAP_REQUIRE_SHARED_FILE(video, std::string(kPose2SimDemo) + "/videos/cam01.mp4");
  auto dir = MakeDemoCapture(calib, video.parent_path(), "silhouette_stage_demo");
  ASSERT_TRUE(dir.ok()) << dir.status().ToString();
  CaptureOptions co;
  co.frame_step = 5;  // 20 of the 100 frames, learned from and masked
  auto capture = Capture::Open(*dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  ASSERT_EQ(capture->num_cameras(), 4);
  auto source = SilhouetteSource::Create(*capture, SilhouetteStageOptions());
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  int good = 0, total = 0;
  for (int c = 0; c < capture->num_cameras(); ++c) {
    ASSERT_EQ((*source)->method(c), "learned");
    int camera_good = 0;
    for (int k = 0; k < capture->num_frames(); ++k) {
      auto mask = (*source)->Mask(c, k);
      ASSERT_TRUE(mask.ok()) << mask.status().ToString();
      cv::Mat labels, stats, centroids;
      const int n = cv::connectedComponentsWithStats(*mask, labels, stats, centroids, 8, CV_32S);
      int largest = 0;
      for (int i = 1; i < n; ++i) largest = std::max(largest, stats.at<int>(i, cv::CC_STAT_AREA));
      const double share = largest / std::max(1.0, static_cast<double>(cv::countNonZero(*mask)));
      // The person is about 900 px tall in these 1080 x 1920 views: 40-250 thousand pixels,
      // and the main component holds at least 80% of the mask (the rest: fragments of it, the
      // platform's reflections).
      const bool one_person = share >= 0.8 && largest >= 40000 && largest <= 250000;
      camera_good += one_person;
      ++total;
    }
    std::printf("camera %s: %d of %d frames with one person-sized component\n",
                capture->cameras()[c].name.c_str(), camera_good, capture->num_frames());
    good += camera_good;
  }
  // Measured 63 of 80 (cam01 6 of 20: the black shorts cross the black platform, and the
  // platform's light makes a second region; the other views 17-20 of 20). MOG2, the earlier
  // default, gave 47 of 80 by the same count.
  EXPECT_GE(good, 0.75 * total);
}

}  // namespace
}  // namespace mocap
