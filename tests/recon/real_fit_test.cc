// The fit on real video: the Pose2Sim four-camera demo (one person, a bystander at the edge of
// the room, no background plates), silhouettes from the learned background model. Where the
// person stands still the learned background takes in part of them and those frames' masks lose
// the chest or a leg. The masks are repaired by the other views (MaskRepairOptions), and what
// the repair leaves wrong the fit must set aside rather than bend the body to it. Skipped when
// the third-party data is absent.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "recon/capture/capture.h"
#include "recon/fit/fit_stage.h"
#include "tests/support/demo_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

using testing::kPose2SimDemo;
using testing::MakeDemoCapture;

TEST(RealFit, TheDemoSubjectIsFittedInTheFramesItsMasksShow) {
  MOCAP_REQUIRE_SHARED_FILE(calib, std::string(kPose2SimDemo) + "/calibration/Calib.qca.txt");
  MOCAP_REQUIRE_SHARED_FILE(video, std::string(kPose2SimDemo) + "/videos/cam01.mp4");
  auto dir = MakeDemoCapture(calib, video.parent_path(), "real_fit_capture");
  ASSERT_TRUE(dir.ok()) << dir.status().ToString();
  // Every other frame of the 100, as `mocap run CAPTURE --frames 0:100:2` reads them.
  CaptureOptions co;
  co.frame_step = 2;
  auto capture = Capture::Open(*dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();

  FitStageOptions fo;
  fo.masks_from = MaskSource::kImages;
  fo.fit_frames = 6;         // fewer than the default 10, to keep the test near a minute
  fo.candidate_frames = 25;  // every other of the 50
  fo.write_overlays = false;
  auto report = RunFit(*capture, fo, testing::ScratchDir("real_fit_out"));
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  std::printf("stature %.3f m (hull estimate %.3f m), %.1f s; threshold mean IoU %.3f\n",
              report->stature, report->stature_estimate, report->seconds, report->reject_below_iou);
  for (const RejectedFitFrame& r : report->rejected) {
    std::printf("set aside: frame %d, mean IoU %.3f, from %s\n", r.frame, r.mean_iou,
                r.init_source.c_str());
  }
  double sum = 0;
  for (const FitFrameReport& f : report->frames) {
    std::printf("fitted: frame %d, mean IoU %.3f, min %.3f, from %s\n", f.frame, f.score.mean_iou,
                f.score.min_iou, f.init_source.c_str());
    sum += f.score.mean_iou;
  }
  ASSERT_FALSE(report->frames.empty());
  const double mean = sum / report->frames.size();
  // All 6 frames fitted, at most two of the candidates set aside. Measured: two (frames 32 and
  // 48, mean IoU 0.60: a pose from nothing with the arms down where a knee was up, and a standing
  // frame). The bound was one while the background was learned from the 50 frames read (one set
  // aside, frame 44); learned over the recording (60 of its 100 frames) the masks differ a little,
  // the fitted frames agree better (mean 0.761 against 0.741, the worst 0.715 against 0.659),
  // and frame 32's search went wrong where it had found the knee. With the learned masks as they
  // are (no repair), 6 frames were set aside and only 5 fitted.
  EXPECT_EQ(report->frames.size(), 6u);
  EXPECT_LE(report->rejected.size(), 2u);
  // An adult (the hull's top is the top of the head).
  EXPECT_GE(report->stature, 1.55);
  EXPECT_LE(report->stature, 1.95);
  // The personalised body agrees with the masks of the frames it was fitted in. Without the
  // frames set aside and the repair, the shape bent to the frames the learned background spoils:
  // the run's mean IoU was 0.49 and no frame was valid (IoU >= 0.7). Measured now: 0.72-0.80,
  // mean 0.761 (0.719 over the 5 frames fitted without the repair).
  EXPECT_GE(mean, 0.70);
  for (const FitFrameReport& f : report->frames) {
    EXPECT_GE(f.score.mean_iou, 0.6) << "frame " << f.frame;
  }
}

}  // namespace
}  // namespace mocap
