#include "recon/fit/overlay.h"

#include <cmath>
#include <string>

#include <opencv2/imgproc.hpp>

#include "recon/raycast/mesh_raster.h"

namespace mocap {
namespace {

// The camera of an image of `width` x `height` that shows the same view as `camera`'s image
// resized to it (pixel centres at integers, so c' = (c + 0.5) * s - 0.5).
Camera ResizedCamera(const Camera& camera, int width, int height) {
  if (width == camera.width && height == camera.height) return camera;
  const double sx = static_cast<double>(width) / camera.width;
  const double sy = static_cast<double>(height) / camera.height;
  Camera c = camera;
  c.width = width;
  c.height = height;
  c.K(0, 0) = camera.K(0, 0) * sx;
  c.K(0, 1) = camera.K(0, 1) * sx;
  c.K(0, 2) = (camera.K(0, 2) + 0.5) * sx - 0.5;
  c.K(1, 1) = camera.K(1, 1) * sy;
  c.K(1, 2) = (camera.K(1, 2) + 0.5) * sy - 0.5;
  return c;
}

void DrawMaskContour(const cv::Mat& mask01, const cv::Scalar& colour, int thickness,
                     cv::Mat* canvas) {
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask01, contours, cv::RETR_LIST, cv::CHAIN_APPROX_NONE);
  cv::drawContours(*canvas, contours, -1, colour, thickness, cv::LINE_8);
}

// Projected point rounded to a pixel, false when it does not project or is absurdly far out
// (cv::Point holds ints).
bool ProjectToPoint(const Camera& camera, const Vec3& p, cv::Point* out) {
  Eigen::Vector2d px;
  if (!camera.Project(p, &px)) return false;
  constexpr double kLimit = 1e6;
  if (!(std::abs(px.x()) < kLimit && std::abs(px.y()) < kLimit)) return false;
  *out = cv::Point(static_cast<int>(std::lround(px.x())), static_cast<int>(std::lround(px.y())));
  return true;
}

cv::Mat Draw(const cv::Mat& image, const Camera& camera, const TriMesh& posed_mesh,
             const Points3& joint_positions, const std::vector<std::pair<int, int>>& bones,
             const cv::Mat& mask, const OverlayOptions& options) {
  cv::Mat canvas;
  if (image.type() == CV_8UC3) {
    canvas = image.clone();
  } else if (image.type() == CV_8UC1) {
    cv::cvtColor(image, canvas, cv::COLOR_GRAY2BGR);
  } else {
    return cv::Mat();
  }
  const Camera cam = ResizedCamera(camera, canvas.cols, canvas.rows);

  if (!mask.empty() && mask.channels() == 1) {
    cv::Mat m = mask != 0;
    if (m.size() != canvas.size()) {
      cv::Mat resized;
      cv::resize(m, resized, canvas.size(), 0, 0, cv::INTER_NEAREST);
      m = resized;
    }
    DrawMaskContour(m, options.mask_colour, options.line_thickness, &canvas);
  }

  const bool faces_valid = posed_mesh.num_faces() > 0 && posed_mesh.F.minCoeff() >= 0 &&
                           posed_mesh.F.maxCoeff() < posed_mesh.num_vertices();
  if (faces_valid) {
    const cv::Mat silhouette = RasteriseSilhouette(cam, posed_mesh);
    DrawMaskContour(silhouette, options.model_colour, options.line_thickness, &canvas);
  }

  const int nj = static_cast<int>(joint_positions.rows());
  std::vector<cv::Point> points(nj);
  std::vector<char> visible(nj, 0);
  for (int j = 0; j < nj; ++j) {
    visible[j] = ProjectToPoint(cam, joint_positions.row(j).transpose(), &points[j]) ? 1 : 0;
  }
  for (const auto& [a, b] : bones) {
    if (a < 0 || b < 0 || a >= nj || b >= nj || !visible[a] || !visible[b]) continue;
    cv::line(canvas, points[a], points[b], options.bone_colour, options.line_thickness, cv::LINE_8);
  }
  if (options.joint_radius > 0) {
    for (int j = 0; j < nj; ++j) {
      if (visible[j]) {
        cv::circle(canvas, points[j], options.joint_radius, options.joint_colour, cv::FILLED,
                   cv::LINE_8);
      }
    }
  }
  return canvas;
}

}  // namespace

Status OverlayOptions::Validate() const {
  if (line_thickness < 1 || line_thickness > 20) {
    return InvalidArgument("overlay options: line_thickness = " + std::to_string(line_thickness) +
                           " is not in [1, 20]");
  }
  if (joint_radius < 0 || joint_radius > 50) {
    return InvalidArgument("overlay options: joint_radius = " + std::to_string(joint_radius) +
                           " is not in [0, 50]");
  }
  return Status::Ok();
}

cv::Mat DrawFitOverlay(const cv::Mat& image, const Camera& camera, const TriMesh& posed_mesh,
                       const Points3& joint_positions,
                       const std::vector<std::pair<int, int>>& bones, const cv::Mat& mask,
                       const OverlayOptions& options) {
  if (image.empty() || !options.Validate().ok()) return cv::Mat();
  if (camera.width <= 0 || camera.height <= 0) return cv::Mat();
  try {
    return Draw(image, camera, posed_mesh, joint_positions, bones, mask, options);
  } catch (const cv::Exception&) {
    return cv::Mat();  // e.g. out of memory for an absurd image size
  }
}

}  // namespace mocap
