// A calibrated pinhole camera with OpenCV's 5-coefficient lens distortion.
//
// Conventions (DESIGN.md, "Units and frames"):
//   x_cam = R * x_world + T                      world to camera, metres
//   (x, y) = (x_cam.x / z, x_cam.y / z)          normalised image coordinates
//   (xd, yd) = distort(x, y)                     OpenCV's (k1, k2, p1, p2, k3) model
//   (u, v, 1)^T = K * (xd, yd, 1)^T              pixels
//   C = -R^T T                                   camera centre in the world
// The camera looks along its +Z axis, +X is right and +Y is down in the image, as in OpenCV.
// Pixel centres are at integer coordinates (OpenCV's convention): pixel (0, 0) covers
// [-0.5, 0.5) x [-0.5, 0.5), and the image covers [-0.5, width - 0.5) x [-0.5, height - 0.5).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

struct Camera {
  // Points closer to the image plane than this (camera z, metres) do not project.
  static constexpr double kMinDepth = 1e-9;

  std::string name;  // the calibration's camera name, e.g. "01"
  int width = 0;     // image width, pixels
  int height = 0;    // image height, pixels
  // Intrinsics [fx s cx; 0 fy cy; 0 0 1] in pixels (s, the skew, is normally 0).
  Mat3 K = Mat3::Identity();
  // Distortion (k1, k2, p1, p2, k3), OpenCV's order; zeros for an ideal pinhole.
  Eigen::Matrix<double, 5, 1> dist = Eigen::Matrix<double, 5, 1>::Zero();
  Mat3 R = Mat3::Identity();  // rotation, world to camera
  Vec3 T = Vec3::Zero();      // translation, world to camera, metres

  // A camera at `eye` looking at `target` (world, metres), with `up` (world) pointing up in the
  // image; zero distortion. When `up` is parallel to the viewing direction another world axis is
  // used in its place. If eye == target the rotation is not finite and Validate() fails.
  static Camera LookAt(const std::string& name, int width, int height, const Mat3& K,
                       const Vec3& eye, const Vec3& target, const Vec3& up = Vec3::UnitZ());

  // Camera centre in the world, C = -R^T T (metres).
  Vec3 Centre() const { return -R.transpose() * T; }
  // Unit viewing direction (camera +Z) in the world.
  Vec3 OpticalAxis() const { return R.row(2).transpose(); }
  // The point in the camera frame, R * p + T.
  Vec3 CamFromWorld(const Vec3& point_in_world) const { return R * point_in_world + T; }

  // Pixel of a world point. Returns false (and leaves *pixel untouched) when the point is not in
  // front of the camera (camera z <= kMinDepth). A point in front may still fall outside the
  // image: see InImage(). Far outside the field of view the distortion polynomial is not
  // monotonic, so such points may land inside the image; callers that care check the angle.
  bool Project(const Vec3& point_in_world, Eigen::Vector2d* pixel) const;
  // Project() of a point given in the camera frame (CamFromWorld), for callers that need its
  // depth as well. Inline: loops over many vertices call it.
  bool ProjectFromCamera(const Vec3& point_in_camera, Eigen::Vector2d* pixel) const {
    if (!(point_in_camera.z() > kMinDepth)) return false;
    const Eigen::Vector2d d = DistortNormalized(Eigen::Vector2d(
        point_in_camera.x() / point_in_camera.z(), point_in_camera.y() / point_in_camera.z()));
    *pixel =
        Eigen::Vector2d(K(0, 0) * d.x() + K(0, 1) * d.y() + K(0, 2), K(1, 1) * d.y() + K(1, 2));
    return true;
  }

  // distort(x, y) of normalised undistorted coordinates (OpenCV's model).
  Eigen::Vector2d DistortNormalized(const Eigen::Vector2d& undistorted) const {
    const double x = undistorted.x(), y = undistorted.y();
    const double k1 = dist[0], k2 = dist[1], p1 = dist[2], p2 = dist[3], k3 = dist[4];
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
  }
  // The 2 by 2 Jacobian d distort / d (x, y) at `undistorted`.
  Eigen::Matrix2d DistortionJacobian(const Eigen::Vector2d& undistorted) const;

  // Normalised undistorted coordinates (x, y) of a pixel: K^-1, then the inverse of the
  // distortion by damped Newton iterations started at the distorted point. Converges to ~1e-15
  // wherever the distortion is locally invertible (inside the fold of the polynomial, which
  // covers the image of any real lens calibration); elsewhere returns the best iterate found.
  Eigen::Vector2d UndistortPixel(const Eigen::Vector2d& pixel) const;

  // The viewing ray of a pixel: origin = Centre(), unit direction in the world.
  void PixelRay(const Eigen::Vector2d& pixel, Vec3* origin_in_world,
                Vec3* unit_direction_in_world) const;

  // Whether the pixel lies in the image, [-0.5, width - 0.5) x [-0.5, height - 0.5).
  bool InImage(const Eigen::Vector2d& pixel) const {
    return pixel.x() >= -0.5 && pixel.x() < width - 0.5 && pixel.y() >= -0.5 &&
           pixel.y() < height - 0.5;
  }

  // The 2 by 3 Jacobian d pixel / d point_in_world (including distortion), at a point in front of
  // the camera: K[0:2, 0:2] * D(x, y) * [1/z 0 -x/z^2; 0 1/z -y/z^2] * R, with x, y, z the point
  // in the camera frame and D the distortion Jacobian at (x/z, y/z).
  Eigen::Matrix<double, 2, 3> ProjectionJacobian(const Vec3& point_in_world) const;

  // OK, or an error naming the camera and the field: positive image size, finite values,
  // positive focal lengths, K's last row (0, 0, 1), R orthonormal with det +1 within 1e-6.
  Status Validate() const;
};

// How messages name camera `index` of a rig: "camera 03", or "camera #2" when it has no name.
std::string CameraLabel(const std::vector<Camera>& cameras, size_t index);

}  // namespace mocap
