#include "recon/camera/camera.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <Eigen/LU>

namespace mocap {
namespace {

// Tolerance of Validate() on R R^T = I and det R = +1 (largest absolute error).
constexpr double kRotationTolerance = 1e-6;

template <typename Derived>
bool AllFinite(const Eigen::MatrixBase<Derived>& m) {
  return m.array().isFinite().all();
}

}  // namespace

Camera Camera::LookAt(const std::string& name, int width, int height, const Mat3& K,
                      const Vec3& eye, const Vec3& target, const Vec3& up) {
  Camera cam;
  cam.name = name;
  cam.width = width;
  cam.height = height;
  cam.K = K;
  const Vec3 forward = (target - eye).normalized();
  // Right = forward x up; if up is (nearly) parallel to forward use the world axis that is most
  // perpendicular to forward instead, so the result is always a rotation.
  Vec3 right = forward.cross(up);
  if (right.norm() < 1e-9 * std::max(1.0, up.norm())) {
    Eigen::Index axis = 0;
    forward.cwiseAbs().minCoeff(&axis);
    right = forward.cross(Vec3::Unit(axis));
  }
  right.normalize();
  const Vec3 down = forward.cross(right);
  cam.R.row(0) = right.transpose();
  cam.R.row(1) = down.transpose();
  cam.R.row(2) = forward.transpose();
  cam.T = -cam.R * eye;
  return cam;
}

Eigen::Matrix2d Camera::DistortionJacobian(const Eigen::Vector2d& undistorted) const {
  const double x = undistorted.x(), y = undistorted.y();
  const double k1 = dist[0], k2 = dist[1], p1 = dist[2], p2 = dist[3], k3 = dist[4];
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
  const double cross = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y;
  Eigen::Matrix2d J;
  J << radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x, cross,  //
      cross, radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x;
  return J;
}

bool Camera::Project(const Vec3& point_in_world, Eigen::Vector2d* pixel) const {
  return ProjectFromCamera(CamFromWorld(point_in_world), pixel);
}

Eigen::Vector2d Camera::UndistortPixel(const Eigen::Vector2d& pixel) const {
  const double yd = (pixel.y() - K(1, 2)) / K(1, 1);
  const double xd = (pixel.x() - K(0, 2) - K(0, 1) * yd) / K(0, 0);
  Eigen::Vector2d target(xd, yd);  // not const: returned by move below
  if ((dist.array() == 0.0).all()) return target;

  // Damped Newton on distort(x) = target, started at the distorted point (the distortion of a
  // real lens is a small correction there). Each step is halved until the residual decreases, so
  // the iteration never walks away from a good estimate.
  Eigen::Vector2d x = target;
  Eigen::Vector2d residual = DistortNormalized(x) - target;
  double cost = residual.squaredNorm();
  constexpr int kMaxIterations = 50;
  constexpr double kConverged = 1e-32;  // squared residual, i.e. |residual| < 1e-16
  for (int it = 0; it < kMaxIterations && cost > kConverged; ++it) {
    const Eigen::Matrix2d J = DistortionJacobian(x);
    const double det = J.determinant();
    if (!(std::abs(det) > 1e-12)) break;  // at the fold of the polynomial: no local inverse
    const Eigen::Vector2d step = J.inverse() * residual;
    bool improved = false;
    double t = 1.0;
    for (int halving = 0; halving < 30; ++halving, t *= 0.5) {
      const Eigen::Vector2d candidate = x - t * step;
      const Eigen::Vector2d r = DistortNormalized(candidate) - target;
      const double c = r.squaredNorm();
      if (c < cost) {
        x = candidate;
        residual = r;
        cost = c;
        improved = true;
        break;
      }
    }
    if (!improved) break;  // rounding level reached
  }
  return x;
}

void Camera::PixelRay(const Eigen::Vector2d& pixel, Vec3* origin_in_world,
                      Vec3* unit_direction_in_world) const {
  const Eigen::Vector2d n = UndistortPixel(pixel);
  *origin_in_world = Centre();
  *unit_direction_in_world = (R.transpose() * Vec3(n.x(), n.y(), 1.0)).normalized();
}

Eigen::Matrix<double, 2, 3> Camera::ProjectionJacobian(const Vec3& point_in_world) const {
  const Vec3 p = CamFromWorld(point_in_world);
  const double iz = 1.0 / p.z();
  const Eigen::Vector2d n(p.x() * iz, p.y() * iz);
  Eigen::Matrix<double, 2, 3> dn_dp;
  dn_dp << iz, 0.0, -n.x() * iz,  //
      0.0, iz, -n.y() * iz;
  Eigen::Matrix2d A;
  A << K(0, 0), K(0, 1),  //
      0.0, K(1, 1);
  return A * DistortionJacobian(n) * dn_dp * R;
}

namespace {

// The radial part of the distortion, r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) of the undistorted
// normalised radius r, must keep increasing at least half way to the image's farthest corner:
// past its fold a pixel has no undistorted position, and points far outside the view project
// into the image. A real lens calibration may fold near the corners it never saw the pattern in
// (where a person rarely is), but one that folds nearer the centre than that is in the wrong
// order or units, or belongs to another lens model. The tangential terms (p1, p2), small for
// real lenses, are left out of the test.
Status CheckDistortionUnfolded(const Camera& c) {
  const double k1 = c.dist[0], k2 = c.dist[1], k3 = c.dist[4];
  if (k1 == 0 && k2 == 0 && k3 == 0) return Status::Ok();
  // The farthest image corner's distorted normalised radius.
  double corner = 0;
  for (const double u : {-0.5, c.width - 0.5}) {
    for (const double v : {-0.5, c.height - 0.5}) {
      const double y = (v - c.K(1, 2)) / c.K(1, 1);
      const double x = (u - c.K(0, 2) - c.K(0, 1) * y) / c.K(0, 0);
      corner = std::max(corner, std::hypot(x, y));
    }
  }
  const double needed = 0.5 * corner;
  auto radial = [&](double r) {
    const double r2 = r * r;
    return r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)));
  };
  auto slope = [&](double r) {
    const double r2 = r * r;
    return 1 + r2 * (3 * k1 + r2 * (5 * k2 + r2 * 7 * k3));
  };
  const double focal = std::min(c.K(0, 0), c.K(1, 1));
  auto px = [&](double r) { return FormatNumber(std::round(r * focal)); };
  const std::string coefficients =
      "(k1 " + FormatNumber(k1) + ", k2 " + FormatNumber(k2) + ", k3 " + FormatNumber(k3) + ")";
  // Out from the centre in steps of 1/200 of the corner's radius (Validate runs wherever cameras
  // are taken in, the pose refinement's every call among them), as far as a view of 89 degrees
  // off the axis (tan 89 = 57).
  const double step = corner / 200, far = std::max(57.3, 2 * corner);
  for (double r = step; r <= far; r += step) {
    if (radial(r) >= needed) return Status::Ok();
    if (!(slope(r) > 0)) {
      return InvalidArgument("dist: the radial distortion " + coefficients + " folds back " +
                             px(radial(r)) +
                             " px from the principal point, less than half way to the image's "
                             "farthest corner (" +
                             px(corner) +
                             " px); expected the coefficients of a lens, in OpenCV's order k1, "
                             "k2, p1, p2, k3, whose distortion is invertible over the image");
    }
  }
  return InvalidArgument("dist: the radial distortion " + coefficients +
                         " never reaches half way to the image's farthest corner (" + px(corner) +
                         " px); expected the coefficients of a lens whose distortion is "
                         "invertible over the image");
}

}  // namespace

Status Camera::Validate() const {
  const std::string where = "camera " + (name.empty() ? std::string("(unnamed)") : name) + ": ";
  if (width <= 0 || height <= 0) {
    return InvalidArgument(where + "image size: expected positive width and height, found " +
                           std::to_string(width) + "x" + std::to_string(height));
  }
  if (!AllFinite(K)) return InvalidArgument(where + "K: contains a NaN or infinite value");
  if (!(K(0, 0) > 0.0)) {
    return InvalidArgument(where + "K: focal length fx = " + FormatNumber(K(0, 0)) +
                           " is not positive");
  }
  if (!(K(1, 1) > 0.0)) {
    return InvalidArgument(where + "K: focal length fy = " + FormatNumber(K(1, 1)) +
                           " is not positive");
  }
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || K(2, 2) != 1.0) {
    return InvalidArgument(where +
                           "K: expected the form [fx s cx; 0 fy cy; 0 0 1], found last rows [" +
                           FormatNumber(K(1, 0)) + " .. ; " + FormatNumber(K(2, 0)) + " " +
                           FormatNumber(K(2, 1)) + " " + FormatNumber(K(2, 2)) + "]");
  }
  if (!AllFinite(dist)) return InvalidArgument(where + "dist: contains a NaN or infinite value");
  if (const Status fold = CheckDistortionUnfolded(*this); !fold.ok()) {
    return InvalidArgument(where + fold.message());
  }
  if (!AllFinite(R)) return InvalidArgument(where + "R: contains a NaN or infinite value");
  const double orthonormality = (R * R.transpose() - Mat3::Identity()).cwiseAbs().maxCoeff();
  if (orthonormality > kRotationTolerance) {
    return InvalidArgument(where +
                           "R: not orthonormal (max |R R^T - I| = " + FormatNumber(orthonormality) +
                           ", tolerance " + FormatNumber(kRotationTolerance) + ")");
  }
  const double det = R.determinant();
  if (std::abs(det - 1.0) > kRotationTolerance) {
    return InvalidArgument(where + "R: determinant " + FormatNumber(det) +
                           " is not +1 (a reflection is not a rotation)");
  }
  if (!AllFinite(T)) return InvalidArgument(where + "T: contains a NaN or infinite value");
  return Status::Ok();
}

std::string CameraLabel(const std::vector<Camera>& cameras, size_t index) {
  const std::string& name = cameras[index].name;
  return name.empty() ? "camera #" + std::to_string(index) : "camera " + name;
}

}  // namespace mocap
