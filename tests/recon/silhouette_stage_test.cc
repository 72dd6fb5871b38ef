// The silhouette stage on whole synthetic captures written by `mocap synth` at full size: the
// issue's requirement (mean IoU >= 0.97 against the truth masks with noise, shadows and lighting
// change) measured on 1024 px JPEG frames, where compression shifts the raw boundary.
#include "recon/silhouette/silhouette_stage.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "recon/capture/capture.h"
#include "recon/synth/synth_capture.h"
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

}  // namespace
}  // namespace mocap
