#include "model/geometry.h"

namespace mocap {

Points3 VertexNormals(const TriMesh& mesh) {
  Points3 n = Points3::Zero(mesh.V.rows(), 3);
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0));
    const Vec3 b = mesh.V.row(mesh.F(f, 1));
    const Vec3 c = mesh.V.row(mesh.F(f, 2));
    const Vec3 fn = (b - a).cross(c - a);  // length = 2 * area: area weighting
    for (int k = 0; k < 3; ++k) n.row(mesh.F(f, k)) += fn.transpose();
  }
  for (int v = 0; v < n.rows(); ++v) {
    const double len = n.row(v).norm();
    if (len > 0) n.row(v) /= len;
  }
  return n;
}

double SignedVolume(const TriMesh& mesh) {
  double vol = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0));
    const Vec3 b = mesh.V.row(mesh.F(f, 1));
    const Vec3 c = mesh.V.row(mesh.F(f, 2));
    vol += a.dot(b.cross(c));
  }
  return vol / 6.0;
}

double SurfaceArea(const TriMesh& mesh) {
  double area = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0));
    const Vec3 b = mesh.V.row(mesh.F(f, 1));
    const Vec3 c = mesh.V.row(mesh.F(f, 2));
    area += 0.5 * (b - a).cross(c - a).norm();
  }
  return area;
}

}  // namespace mocap
