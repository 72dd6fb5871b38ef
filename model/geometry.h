// Basic geometry types shared by every layer.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mocap {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Isometry3 = Eigen::Isometry3d;

// Row-major #N by 3 arrays, so that a row is one vertex or one face.
using Points3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using Faces3 = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

// A triangle mesh.
//   V  #V by 3 vertex positions (metres)
//   F  #F by 3 vertex indices, counter-clockwise seen from outside
struct TriMesh {
  Points3 V;
  Faces3 F;

  int num_vertices() const { return static_cast<int>(V.rows()); }
  int num_faces() const { return static_cast<int>(F.rows()); }
};

// Per-vertex unit normals (area-weighted face normals).  N #V by 3.
Points3 VertexNormals(const TriMesh& mesh);
// Signed volume enclosed by the mesh (positive for outward orientation).
double SignedVolume(const TriMesh& mesh);
// Sum of triangle areas.
double SurfaceArea(const TriMesh& mesh);

// Volume (cubic metres) and centroid of a solid.
struct SolidMoments {
  double volume = 0;
  Vec3 centroid = Vec3::Zero();
};
// The part at z >= z_min of the solid a closed, outward-oriented mesh encloses: the faces
// clipped to that half-space, the divergence theorem with fields that have no z-component, so
// that the open cut at z = z_min (its cap) adds nothing and need not be built. Exact for a
// closed mesh; volume 0 and centroid 0 when nothing lies above z_min.
SolidMoments SolidMomentsAbove(const TriMesh& mesh, double z_min);

// Rotation of `angle` radians about the unit `axis`.
inline Mat3 AxisAngle(const Vec3& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis).toRotationMatrix();
}

constexpr double kPi = 3.14159265358979323846;
constexpr double Deg(double degrees) { return degrees * kPi / 180.0; }

}  // namespace mocap
