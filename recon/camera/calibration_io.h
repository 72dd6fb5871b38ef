// EasyMocap calibration files: intri.yml and extri.yml (OpenCV FileStorage YAML).
//
// intri.yml
//   names      sequence of camera names (strings; integers are accepted and printed in decimal)
//   K_<cam>    3x3 intrinsics, pixels
//   dist_<cam> distortion (k1, k2, p1, p2, k3). D_<cam> is read when dist_<cam> is absent. Any
//              1xN or Nx1 shape is accepted for N = 4 (k3 = 0 is appended), 5, or 8, 12, 14
//              (OpenCV's longer models) provided the coefficients after the fifth are zero: the
//              camera model has five, and dropping non-zero ones would silently move every pixel.
//   H_<cam>    image height, pixels (an integer)
//   W_<cam>    image width, pixels (an integer)
// extri.yml
//   names      sequence of camera names: the same set as intri.yml's
//   R_<cam>    rotation as a Rodrigues vector (3x1 or 1x3), world to camera
//   Rot_<cam>  the same rotation as a 3x3 matrix
//              At least one of R_/Rot_ is required; when both are present they must agree.
//   T_<cam>    translation (3x1 or 1x3), world to camera, metres
//
// Every error names the file, the camera and the key at fault, and what was expected.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

// An image size in pixels.
struct ImageSize {
  int width = 0;   // pixels
  int height = 0;  // pixels
};

struct CalibrationReadOptions {
  // Image size (pixels) for cameras whose W_<cam> / H_<cam> are missing, by camera name; default
  // empty. Values in the file take precedence.
  std::map<std::string, ImageSize> size_by_camera;
  // Image size (pixels) for the cameras missing from the file and from size_by_camera; default
  // 0x0, which makes a missing W_<cam> / H_<cam> an error naming the key.
  ImageSize default_size;
  // Largest absolute element error (dimensionless) allowed in Rot_<cam> R^T R = I and between
  // R_<cam> and Rot_<cam>; default 1e-5, because EasyMocap prints 6 decimals, so rounding alone
  // leaves errors of a few 1e-6 in a valid file. Accepted rotations are made exactly orthonormal.
  double rotation_tolerance = 1e-5;

  Status Validate() const;
};

// Reads the cameras listed in intri.yml, in that file's order. R comes from R_<cam> when it is
// present (as EasyMocap does), otherwise from Rot_<cam> projected onto the nearest rotation.
// Every camera passes Camera::Validate().
Result<std::vector<Camera>> ReadEasyMocapCalibration(const std::filesystem::path& intri,
                                                     const std::filesystem::path& extri,
                                                     const CalibrationReadOptions& options = {});

// ReadEasyMocapCalibration(capture_dir / "intri.yml", capture_dir / "extri.yml", options).
Result<std::vector<Camera>> ReadCaptureCalibration(const std::filesystem::path& capture_dir,
                                                   const CalibrationReadOptions& options = {});

// Writes intri.yml (names, K_, dist_ 1x5, H_, W_) and extri.yml (names, R_, Rot_, T_) with
// cv::FileStorage, full double precision. Parent folders are created. Every camera must pass
// Camera::Validate(), and names must be unique, non-empty and made of [A-Za-z0-9_-] (they become
// YAML keys).
Status WriteEasyMocapCalibration(const std::vector<Camera>& cameras,
                                 const std::filesystem::path& intri,
                                 const std::filesystem::path& extri);

}  // namespace mocap
