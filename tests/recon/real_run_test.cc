// The whole pipeline (mocap run) on real video: the Pose2Sim four-camera demo (one person walking,
// a bystander at the edge of the room, no background plates, so the learned background model).
// Skipped when the third-party data is absent.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/bvh.h"
#include "recon/pipeline/pipeline.h"
#include "tests/support/demo_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using testing::kPose2SimDemo;
using testing::MakeDemoCapture;

json ReadJson(const fs::path& path) {
  std::ifstream in(path);
  return json::parse(in);
}

// Every other frame of the first 60: the subject stands through most of them and walks off at
// the end. The background is learned over the whole recording (the demo's 100 frames), not only
// the frames read, which would take in the standing subject. The learned masks agree with no pose
// as well as synthetic ones do (the fitted frames score about 0.7), so frames are judged lost
// against the fit's own agreement, and all but a few stay valid; the motion is a person's: the
// pelvis at standing height, moving along the walkway. (The walkway is a platform above the
// calibration's floor plane, so the feet are not checked against z = 0.)
TEST(RealRun, TheDemoIsTrackedThroughout) {
  MOCAP_REQUIRE_SHARED_FILE(calib, std::string(kPose2SimDemo) + "/calibration/Calib.qca.txt");
  MOCAP_REQUIRE_SHARED_FILE(video, std::string(kPose2SimDemo) + "/videos/cam01.mp4");
  auto dir = MakeDemoCapture(calib, video.parent_path(), "real_run_capture");
  ASSERT_TRUE(dir.ok()) << dir.status().ToString();

  PipelineOptions o;
  o.capture_dir = *dir;
  o.out_dir = testing::ScratchDir("real_run_out");
  fs::remove_all(o.out_dir);
  o.capture.end_frame = 60;
  o.capture.frame_step = 2;
  o.fit.fit_frames = 5;         // fewer than the default 10, to keep the test near a minute
  o.fit.candidate_frames = 15;  // half of the 30 frames read
  o.fit.write_overlays = false;
  auto report = RunPipeline(o);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  ASSERT_EQ(report->frames, 30);
  for (const char* f : {"body.glb", "body.obj", "fit.json", "joints.json", "motion.bvh",
                        "motion.glb", "report.json"}) {
    EXPECT_TRUE(fs::is_regular_file(o.out_dir / f)) << f;
  }

  // The threshold: 0.85 of the fitted frames' median IoU, below lost_iou on these masks.
  const json fit = ReadJson(o.out_dir / "fit.json");
  std::vector<double> fit_ious;
  for (const json& f : fit.at("frames")) {
    fit_ious.push_back(f.at("silhouette").at("mean_iou").get<double>());
  }
  ASSERT_FALSE(fit_ious.empty());
  std::sort(fit_ious.begin(), fit_ious.end());
  const size_t m = fit_ious.size() / 2;
  const double median =
      fit_ious.size() % 2 == 1 ? fit_ious[m] : 0.5 * (fit_ious[m - 1] + fit_ious[m]);
  const json run = ReadJson(o.out_dir / "report.json");
  const json& track = run.at("track");
  const double lost_below = track.at("lost_below_iou").get<double>();
  std::printf("fit median IoU %.3f, lost below %.3f, %d of %d frames valid, %.1f s\n", median,
              lost_below, report->valid_frames, report->frames, report->seconds);
  EXPECT_LT(median, o.track.lost_iou / o.track.lost_fraction_of_fit);
  EXPECT_NEAR(lost_below, o.track.lost_fraction_of_fit * median, 1e-9);
  EXPECT_DOUBLE_EQ(lost_below, report->lost_below_iou);
  int above_lost_iou = 0;
  for (const json& f : track.at("frames")) {
    const double iou = f.at("mean_iou").get<double>();
    EXPECT_EQ(f.at("valid").get<bool>(), iou >= lost_below) << "frame " << f.at("index");
    if (iou >= o.track.lost_iou) ++above_lost_iou;
  }
  std::printf("frames at or above lost_iou %.2f: %d\n", o.track.lost_iou, above_lost_iou);
  // Measured: 30 of 30 valid, 17 of them at or above lost_iou 0.7. With the background learned
  // from these 30 frames only (SilhouetteStageOptions::learn_from_selection), the fit's median
  // was 0.625 and 24 of 30 frames were valid.
  EXPECT_GE(report->valid_frames, 28);
  EXPECT_GE(median, 0.65);  // measured 0.685
  // The run says that its masks agree poorly with the body, and why such masks may.
  bool warned = false;
  for (const std::string& w : report->warnings) {
    if (w.find("median IoU") != std::string::npos &&
        w.find("a learned background") != std::string::npos) {
      warned = true;
    }
  }
  EXPECT_TRUE(warned) << "no warning of the masks' agreement";

  // The motion: joints.json in the capture's frames, the pelvis at a standing adult's height
  // and travelling along the walkway, the ankles below it.
  const json joints = ReadJson(o.out_dir / "joints.json");
  const std::vector<std::string> names = joints.at("joint_names").get<std::vector<std::string>>();
  auto index = [&](const std::string& n) {
    return static_cast<int>(std::find(names.begin(), names.end(), n) - names.begin());
  };
  const int pelvis = index("pelvis"), left = index("left_ankle"), right = index("right_ankle");
  ASSERT_LT(pelvis, static_cast<int>(names.size()));
  ASSERT_LT(left, static_cast<int>(names.size()));
  ASSERT_LT(right, static_cast<int>(names.size()));
  const json& frames = joints.at("frames");
  ASSERT_EQ(frames.size(), 30u);
  std::vector<double> first, last;
  for (const json& f : frames) {
    const int k = f.at("index").get<int>();
    EXPECT_EQ(k % 2, 0) << "frame " << k;
    if (!f.at("valid").get<bool>()) continue;
    const std::vector<std::vector<double>> p = f.at("joints");
    for (const std::vector<double>& j : p) {
      for (double c : j) ASSERT_TRUE(std::isfinite(c)) << "frame " << k;
    }
    EXPECT_GT(p[pelvis][2], 0.75) << "frame " << k;
    EXPECT_LT(p[pelvis][2], 1.2) << "frame " << k;
    // Both ankles well below the pelvis (a knee raised in the walk lifts one to 0.5 m below it).
    EXPECT_LT(std::max(p[left][2], p[right][2]), p[pelvis][2] - 0.3) << "frame " << k;
    if (first.empty()) first = p[pelvis];
    last = p[pelvis];
  }
  ASSERT_FALSE(first.empty());
  const double travel = std::hypot(last[0] - first[0], last[1] - first[1]);
  std::printf("pelvis travel over the clip %.2f m\n", travel);
  EXPECT_GT(travel, 0.2);

  // motion.bvh re-reads with a frame per tracked frame, at the rate of the frames read.
  auto bvh = ReadBvh(o.out_dir / "motion.bvh");
  ASSERT_TRUE(bvh.ok()) << bvh.status().ToString();
  EXPECT_EQ(bvh->num_frames(), 30);
  EXPECT_NEAR(bvh->frame_time, 2.0 / run.at("fps").get<double>(), 1e-9);
}

}  // namespace
}  // namespace mocap
