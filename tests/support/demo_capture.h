// The Pose2Sim four-camera demo (third-party data, ../shared/data/pose2sim-demo) as a capture
// folder for the tests that run on real video.
#pragma once

#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

#include "model/status.h"
#include "recon/camera/calibration_import.h"
#include "recon/camera/calibration_io.h"
#include "tests/support/test_data.h"

namespace mocap::testing {

// The demo's folder under the shared data.
inline constexpr char kPose2SimDemo[] = "pose2sim-demo/Demo_SinglePerson";

// A capture folder in the scratch directory `scratch_name`: the Qualisys calibration `calib`
// converted (image sizes from the videos in `videos`), and those videos linked as
// videos/<cam>.mp4.
inline Result<std::filesystem::path> MakeDemoCapture(const std::filesystem::path& calib,
                                                     const std::filesystem::path& videos,
                                                     const std::string& scratch_name) {
  namespace fs = std::filesystem;
  QualisysReadOptions qo;
  qo.video_dir = videos;
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Camera> cameras, ReadQualisysCalibration(calib, qo));
  const fs::path dir = ScratchDir(scratch_name);
  MOCAP_RETURN_IF_ERROR(WriteEasyMocapCalibration(cameras, dir / "intri.yml", dir / "extri.yml"));
  std::error_code ec;
  fs::create_directories(dir / "videos", ec);
  for (const Camera& c : cameras) {
    fs::create_symlink(videos / (c.name + ".mp4"), dir / "videos" / (c.name + ".mp4"), ec);
    if (ec) return Internal("cannot link the video of camera " + c.name + ": " + ec.message());
  }
  return dir;
}

}  // namespace mocap::testing
