// The hull stage on real video: the Pose2Sim four-camera demo (one person walking, a bystander
// at the edge of the room, no background plates), with silhouettes from the learned background
// model. Skipped when the third-party data is absent.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "recon/capture/capture.h"
#include "recon/hull/hull_stage.h"
#include "tests/support/demo_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

using testing::kPose2SimDemo;
using testing::MakeDemoCapture;

TEST(RealHull, OnePersonOfHumanSizeInTheDemo) {
  MOCAP_REQUIRE_SHARED_FILE(calib, std::string(kPose2SimDemo) + "/calibration/Calib.qca.txt");
  MOCAP_REQUIRE_SHARED_FILE(video, std::string(kPose2SimDemo) + "/videos/cam01.mp4");
  auto dir = MakeDemoCapture(calib, video.parent_path(), "real_hull_capture");
  ASSERT_TRUE(dir.ok()) << dir.status().ToString();
  // Every 10th of the 100 frames (the background is learned over all 100, 60 of them sampled):
  // 10 hulls at 1 cm keep the test short.
  CaptureOptions co;
  co.frame_step = 10;
  auto capture = Capture::Open(*dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  ASSERT_EQ(capture->num_cameras(), 4);

  HullStageOptions o;
  o.masks_from = MaskSource::kImages;
  // The person is about 900 px tall in these 1080 x 1920 views: a closing of 10 px (about 2 cm
  // on the person) bridges the cracks that the learned model leaves where the clothes match the
  // floor, and holes up to 30% of the mask (the torso's inside) are filled.
  o.silhouettes.learned.clean.close_radius = 10;
  o.silhouettes.learned.clean.max_hole_fraction = 0.3;
  o.hull.voxel_size = 0.01;
  o.write_meshes = false;
  const fs::path out = testing::ScratchDir("real_hull_out");
  auto report = WriteHulls(*capture, o, out, {});
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  // The rig's common view of all four cameras is too small for a person: 3 of 4 are required.
  EXPECT_EQ(report->min_views, 3);
  EXPECT_GE(report->working_volume.sizes().x(), kPersonFootprint);
  EXPECT_GE(report->working_volume.sizes().y(), kPersonFootprint);
  EXPECT_TRUE(fs::exists(out / "report.json"));
  ASSERT_EQ(report->frames.size(), 10u);

  int whole = 0, bystander_dropped = 0;
  std::printf("%6s %9s %8s %6s %8s\n", "frame", "volume L", "height", "parts", "dropped");
  for (const HullFrameReport& f : report->frames) {
    int dropped_by_views = 0;
    for (const HullComponent& c : f.components_found) {
      if (!c.kept && c.views_agreeing < 4 && c.volume > 0.001) ++dropped_by_views;
    }
    std::printf("%6d %9.1f %8.3f %6d %8d\n", f.frame, 1e3 * f.volume, f.height, f.components,
                static_cast<int>(f.components_found.size()) - f.components);
    // The top of the hull is the top of the head above the floor: 1.4-2.0 m for an adult, in
    // every frame (the head is seen well in all views; at 1 cm no further slack is needed).
    EXPECT_GE(f.height, 1.4) << "frame " << f.frame;
    EXPECT_LE(f.height, 2.0) << "frame " << f.frame;
    // No frame far beyond a person's hull (measured at most 211 L, frame 90 with the arms
    // outstretched; MOG2's masks gave 260-320 L from frame 75 on).
    EXPECT_LE(f.volume, 0.220) << "frame " << f.frame;
    // One component of a person's size. The body itself is 60-80 L, but the hull of four views
    // is an outer bound of it, up to about twice its volume where the views are far apart (and
    // the learned masks lose parts where the clothes match the floor), so 40-200 L.
    if (f.components == 1 && f.volume >= 0.040 && f.volume <= 0.200) ++whole;
    // A part of the volume of at least a litre that fewer than all four views agree on: the
    // bystander at the room's edge, or a ghost of the cones.
    if (dropped_by_views > 0) ++bystander_dropped;
  }
  // Measured with the quiet-median silhouettes of this capture, repaired by the views: frames
  // 0-80 give one person-sized component (102-181 L), frame 90 one of 211 L. Without the repair
  // only frames 60, 80 and 90 did (79-187 L): frames 0-50 split the person into 2-6 parts that
  // every view agrees on, where the learned model took the standing person's torso and shorts
  // in one view (MOG2 before the quiet median: 4 of 10 frames, 260-320 L from frame 75 on). The
  // bystander stands still, so the quiet median learns her as background: a part of a litre that
  // the views disagree on is left in 1 frame (MOG2: in every frame, as she was in its masks).
  EXPECT_GE(whole, 8);
  EXPECT_LE(bystander_dropped, 3);
}

}  // namespace
}  // namespace mocap
