#include "recon/camera/rig.h"

#include <cmath>
#include <random>
#include <sstream>
#include <string>

namespace mocap {
namespace {

// "07" for i = 7 of 8 cameras; at least two digits, more when there are 100 or more cameras.
std::string RingCameraName(int i, int count) {
  int digits = 2;
  for (int n = count - 1; n >= 100; n /= 10) ++digits;
  std::string s = std::to_string(i);
  if (static_cast<int>(s.size()) < digits) s.insert(0, digits - s.size(), '0');
  return s;
}

}  // namespace

Eigen::AlignedBox3d DefaultWorkingVolume() {
  return Eigen::AlignedBox3d(Vec3(-1.5, -1.5, 0.0), Vec3(1.5, 1.5, 2.2));
}

Status RingRigOptions::Validate() const {
  const std::string where = "RingRigOptions: ";
  if (num_cameras < 1) {
    return InvalidArgument(where + "num_cameras: expected at least 1, found " +
                           std::to_string(num_cameras));
  }
  if (!(radius > 0.0) || !std::isfinite(radius)) {
    return InvalidArgument(where + "radius: expected a positive distance in metres, found " +
                           FormatNumber(radius));
  }
  if (!std::isfinite(min_height) || !std::isfinite(max_height) || min_height > max_height) {
    return InvalidArgument(where +
                           "min_height, max_height: expected finite heights with "
                           "min_height <= max_height, found " +
                           FormatNumber(min_height) + ", " + FormatNumber(max_height));
  }
  if (!std::isfinite(azimuth_offset)) {
    return InvalidArgument(where + "azimuth_offset: expected a finite angle in radians");
  }
  if (!target.array().isFinite().all()) {
    return InvalidArgument(where + "target: expected a finite point");
  }
  if (width <= 0 || height <= 0) {
    return InvalidArgument(where + "width, height: expected a positive image size, found " +
                           std::to_string(width) + "x" + std::to_string(height));
  }
  if (!(focal_length_px > 0.0) || !std::isfinite(focal_length_px)) {
    return InvalidArgument(where + "focal_length_px: expected a positive focal length, found " +
                           FormatNumber(focal_length_px));
  }
  if (!distortion.array().isFinite().all()) {
    return InvalidArgument(where + "distortion: expected finite coefficients");
  }
  return Status::Ok();
}

std::vector<Camera> MakeRingRig(const RingRigOptions& options) {
  std::vector<Camera> cameras;
  if (!options.Validate().ok()) return cameras;
  Mat3 K = Mat3::Identity();
  K(0, 0) = K(1, 1) = options.focal_length_px;
  K(0, 2) = 0.5 * (options.width - 1);
  K(1, 2) = 0.5 * (options.height - 1);
  cameras.reserve(options.num_cameras);
  for (int i = 0; i < options.num_cameras; ++i) {
    const double azimuth = options.azimuth_offset + 2.0 * kPi * i / options.num_cameras;
    const double z = (i % 2 == 0) ? options.min_height : options.max_height;
    const Vec3 eye(options.radius * std::cos(azimuth), options.radius * std::sin(azimuth), z);
    Camera cam = Camera::LookAt(RingCameraName(i, options.num_cameras), options.width,
                                options.height, K, eye, options.target, Vec3::UnitZ());
    cam.dist = options.distortion;
    cameras.push_back(std::move(cam));
  }
  return cameras;
}

Camera PerturbCamera(const Camera& camera, double rotation_sigma_rad, double translation_sigma_m,
                     uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Vec3 w, t;
  for (int k = 0; k < 3; ++k) w[k] = rotation_sigma_rad * normal(rng);
  for (int k = 0; k < 3; ++k) t[k] = translation_sigma_m * normal(rng);
  Camera out = camera;
  const double angle = w.norm();
  if (angle > 0.0) out.R = Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() * camera.R;
  out.T = camera.T + t;
  return out;
}

}  // namespace mocap
