// Synthetic camera rigs: a ring of cameras around the capture floor, and calibration noise.
//
// World frame: +Z up, the floor is z = 0, the capture area is centred at the origin.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

// The working volume the default ring is designed to see: a 3 m x 3 m floor area centred at the
// origin, 2.2 m high, x, y in [-1.5, 1.5] m and z in [0, 2.2] m.
Eigen::AlignedBox3d DefaultWorkingVolume();

struct RingRigOptions {
  int num_cameras = 8;  // cameras on the ring; default 8
  double radius = 3.0;  // horizontal distance of each camera from the world Z axis, metres; 3.0
  // Camera heights alternate between min_height (even-numbered cameras) and max_height (odd),
  // metres; defaults 1.2 and 2.5.
  double min_height = 1.2;
  double max_height = 2.5;
  // Azimuth of camera 0 about +Z, measured from +X, radians; default 0 (cameras on the axes and
  // the diagonals of the floor area).
  double azimuth_offset = 0.0;
  Vec3 target = Vec3(0.0, 0.0, 0.9);  // the point every camera looks at, metres; (0, 0, 0.9)
  int width = 1024;                   // image width, pixels; 1024
  int height = 1024;                  // image height, pixels; 1024
  // Focal length, pixels; default 430 (a field of view of 100 degrees across the image). With the
  // other defaults the 8 corners of DefaultWorkingVolume() then project inside every image with
  // at least 45 pixels to spare: the worst corner, a floor corner seen by a diagonal camera, is at
  // |x / z| = 1.077 (47.1 degrees off the axis along an image axis), 430 * 1.077 = 463 < 511.5.
  double focal_length_px = 430.0;
  // Distortion (k1, k2, p1, p2, k3) of every camera; default zeros.
  Eigen::Matrix<double, 5, 1> distortion = Eigen::Matrix<double, 5, 1>::Zero();

  Status Validate() const;
};

// The cameras of the ring, named "00", "01", ... (wider zero padding beyond 100 cameras), camera
// i at azimuth azimuth_offset + 2 pi i / num_cameras, looking at the target with +Z up in the
// image; the principal point is the image centre ((width - 1) / 2, (height - 1) / 2). Returns no
// cameras when the options do not validate.
std::vector<Camera> MakeRingRig(const RingRigOptions& options);

// The camera with calibration error, for tests of robustness: R' = exp([w]x) R and T' = T + t,
// with w (camera frame, radians) and t (metres) drawn per axis from N(0, rotation_sigma_rad^2) and
// N(0, translation_sigma_m^2) by a generator seeded with `seed`. Sigma 0 leaves that part exactly
// unchanged. The expected norms are about 1.6 sigma (the mean of a 3-dof chi distribution).
Camera PerturbCamera(const Camera& camera, double rotation_sigma_rad, double translation_sigma_m,
                     uint32_t seed);

}  // namespace mocap
