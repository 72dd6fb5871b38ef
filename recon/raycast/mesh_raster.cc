#include "recon/raycast/mesh_raster.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace mocap {

void RasteriseTriangle(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                       cv::Mat* raster) {
  const double area = (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
  if (std::abs(area) < 1e-12) return;
  const double s = area > 0 ? 1.0 : -1.0;
  const int x0 = std::max(0, static_cast<int>(std::ceil(std::min({a.x(), b.x(), c.x()}))));
  const int x1 =
      std::min(raster->cols - 1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}))));
  const int y0 = std::max(0, static_cast<int>(std::ceil(std::min({a.y(), b.y(), c.y()}))));
  const int y1 =
      std::min(raster->rows - 1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}))));
  auto edge = [](const Eigen::Vector2d& p, const Eigen::Vector2d& q, double x, double y) {
    return (q.x() - p.x()) * (y - p.y()) - (q.y() - p.y()) * (x - p.x());
  };
  for (int y = y0; y <= y1; ++y) {
    uint8_t* row = raster->ptr<uint8_t>(y);
    for (int x = x0; x <= x1; ++x) {
      if (s * edge(a, b, x, y) >= 0 && s * edge(b, c, x, y) >= 0 && s * edge(c, a, x, y) >= 0) {
        row[x] = 255;
      }
    }
  }
}

namespace {

cv::Mat Rasterise(const Camera& camera, const TriMesh& mesh, bool front_only) {
  cv::Mat raster = cv::Mat::zeros(camera.height, camera.width, CV_8UC1);
  std::vector<Eigen::Vector2d> px(mesh.num_vertices());
  std::vector<char> ok(mesh.num_vertices());
  for (int v = 0; v < mesh.num_vertices(); ++v) {
    ok[v] = camera.Project(mesh.V.row(v).transpose(), &px[v]) ? 1 : 0;
  }
  const Vec3 centre = camera.Centre();
  for (int t = 0; t < mesh.num_faces(); ++t) {
    const int a = mesh.F(t, 0), b = mesh.F(t, 1), c = mesh.F(t, 2);
    if (!ok[a] || !ok[b] || !ok[c]) continue;
    if (front_only) {
      const Vec3 pa = mesh.V.row(a).transpose();
      const Vec3 n = (mesh.V.row(b).transpose() - pa).cross(mesh.V.row(c).transpose() - pa);
      if (n.dot(centre - pa) <= 0) continue;  // faces away from the camera, or edge on
    }
    RasteriseTriangle(px[a], px[b], px[c], &raster);
  }
  return raster;
}

}  // namespace

cv::Mat RasteriseSilhouette(const Camera& camera, const TriMesh& mesh) {
  return Rasterise(camera, mesh, false);
}

cv::Mat RasteriseClosedSilhouette(const Camera& camera, const TriMesh& mesh) {
  return Rasterise(camera, mesh, true);
}

}  // namespace mocap
