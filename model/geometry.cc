#include "model/geometry.h"

#include <array>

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

SolidMoments SolidMomentsAbove(const TriMesh& mesh, double z_min) {
  // Over a triangle of area vector A (outward normal times area) with corners p_i:
  //   volume      = sum A_x * mean(x)                    (field (x, 0, 0))
  //   moment_x    = sum A_x * integral(x^2 / 2) / area   (field (x^2/2, 0, 0))
  //   moment_y, z = sum A_x * integral(x y), (x z)       (fields (x y, 0, 0), (x z, 0, 0))
  // with integral(u v) = area / 12 * (sum u_i v_i + sum u_i * sum v_i) for linear u, v.
  double volume = 0;
  Vec3 moment = Vec3::Zero();
  auto add = [&](const Vec3& a, const Vec3& b, const Vec3& c) {
    const double ax = 0.5 * (b - a).cross(c - a).x();  // A_x
    const Vec3 sum = a + b + c;
    auto quad = [&](int u, int v) {
      return a[u] * a[v] + b[u] * b[v] + c[u] * c[v] + sum[u] * sum[v];
    };
    volume += ax * sum.x() / 3.0;
    moment.x() += ax * quad(0, 0) / 24.0;
    moment.y() += ax * quad(0, 1) / 12.0;
    moment.z() += ax * quad(0, 2) / 12.0;
  };
  for (int f = 0; f < mesh.num_faces(); ++f) {
    std::array<Vec3, 3> p;
    int above = 0;
    for (int k = 0; k < 3; ++k) {
      p[k] = mesh.V.row(mesh.F(f, k)).transpose();
      above += p[k].z() >= z_min;
    }
    if (above == 3) {
      add(p[0], p[1], p[2]);
      continue;
    }
    if (above == 0) continue;
    // Clip to z >= z_min: walk the corners in order, keeping those above and the crossings.
    std::array<Vec3, 4> poly;
    int n = 0;
    for (int k = 0; k < 3; ++k) {
      const Vec3& s = p[k];
      const Vec3& e = p[(k + 1) % 3];
      if (s.z() >= z_min) poly[n++] = s;
      if ((s.z() >= z_min) != (e.z() >= z_min)) {
        const double t = (z_min - s.z()) / (e.z() - s.z());
        poly[n++] = s + t * (e - s);
      }
    }
    for (int k = 1; k + 1 < n; ++k) add(poly[0], poly[k], poly[k + 1]);
  }
  SolidMoments out;
  if (!(volume > 0)) return out;
  out.volume = volume;
  out.centroid = moment / volume;
  return out;
}

}  // namespace mocap
