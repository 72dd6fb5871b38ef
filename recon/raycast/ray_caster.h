// Ray casting and closest-point queries against one triangle mesh (Embree 3 behind a pimpl).
//
// A deforming mesh keeps one Embree geometry: UpdateVertices() rewrites the vertex buffer and
// refits the BVH instead of rebuilding the scene.
#pragma once

#include <limits>
#include <memory>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

struct Ray {
  Eigen::Vector3f origin = Eigen::Vector3f::Zero();
  Eigen::Vector3f direction = Eigen::Vector3f::UnitZ();  // need not be unit; t is in its units
  float tnear = 0.0f;
  float tfar = std::numeric_limits<float>::infinity();
};

struct RayHit {
  float t = std::numeric_limits<float>::infinity();
  int face = -1;       // triangle index, -1 for a miss
  float u = 0, v = 0;  // barycentrics: point = (1-u-v) V0 + u V1 + v V2
  bool hit() const { return face >= 0; }
};

struct ClosestPoint {
  Vec3 point = Vec3::Zero();
  int face = -1;  // -1 if nothing lies within the search radius
  double distance = std::numeric_limits<double>::infinity();
};

// How a caster's mesh is used: a deforming mesh (a posed body) keeps a BVH that UpdateVertices()
// refits; a static one (a frame's hull) gets a faster build and cannot be updated.
enum class MeshMotion { kDeforming, kStatic };

class RayCaster {
 public:
  // Builds the scene. Fails for an empty mesh or out-of-range face indices.
  static Result<std::unique_ptr<RayCaster>> Create(const TriMesh& mesh,
                                                   MeshMotion motion = MeshMotion::kDeforming);
  ~RayCaster();
  RayCaster(const RayCaster&) = delete;
  RayCaster& operator=(const RayCaster&) = delete;

  // New positions for the same vertices (V #V by 3); refits the BVH. Fails for a static mesh.
  Status UpdateVertices(const Points3& V);

  int num_vertices() const;
  int num_faces() const;

  // Nearest hit of each ray. Rays go in packets of 16 over a parallel loop.
  void Intersect(const std::vector<Ray>& rays, std::vector<RayHit>* hits) const;
  // One packet of up to 16 rays (count <= 16), for callers that run their own parallel loop.
  void IntersectPacket(const Ray* rays, int count, RayHit* hits) const;
  RayHit Intersect1(const Ray& ray) const;
  // Whether anything lies on each ray of a packet (count <= 16) between tnear and tfar: an
  // any-hit query, cheaper than the nearest hit.
  void OccludedPacket(const Ray* rays, int count, bool* occluded) const;
  // True if anything lies on the ray between tnear and tfar.
  bool Occluded1(const Ray& ray) const;

  // Closest surface point to `query` within `max_distance` (metres).
  ClosestPoint Closest(const Vec3& query,
                       double max_distance = std::numeric_limits<double>::infinity()) const;

 private:
  struct Impl;
  explicit RayCaster(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Closest point on triangle (a, b, c) to p (exact, all Voronoi regions).
Vec3 ClosestPointOnTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c);

}  // namespace mocap
