#include "recon/raycast/ray_caster.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace mocap {

namespace {

void EmbreeError(void* /*user*/, RTCError code, const char* message) {
  std::fprintf(stderr, "embree error %d: %s\n", static_cast<int>(code), message ? message : "");
}

// One Embree device for the process, created on first use: a device owns Embree's thread pool
// and settings, and creating one per mesh (every frame's hull) costs more than building the
// mesh's scene. Devices are thread-safe; the device lives until the process ends.
RTCDevice SharedDevice() {
  static RTCDevice device = [] {
    RTCDevice d = rtcNewDevice(nullptr);
    if (d) rtcSetDeviceErrorFunction(d, EmbreeError, nullptr);
    return d;
  }();
  return device;
}

}  // namespace

struct RayCaster::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  RTCGeometry geometry = nullptr;
  float* vertices = nullptr;  // Embree-owned, #V x 3 floats plus padding
  bool deforming = true;      // UpdateVertices() allowed
  // Copies for closest-point queries (double precision).
  Points3 V;
  Faces3 F;

  ~Impl() {
    if (scene) rtcReleaseScene(scene);
  }
};

RayCaster::RayCaster(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RayCaster::~RayCaster() = default;

Result<std::unique_ptr<RayCaster>> RayCaster::Create(const TriMesh& mesh, MeshMotion motion) {
  if (mesh.num_vertices() == 0 || mesh.num_faces() == 0) {
    return InvalidArgument("ray caster: the mesh is empty");
  }
  if (mesh.F.minCoeff() < 0 || mesh.F.maxCoeff() >= mesh.num_vertices()) {
    return InvalidArgument("ray caster: a face indexes a vertex out of range");
  }
  auto impl = std::make_unique<Impl>();
  impl->device = SharedDevice();
  if (!impl->device) return Internal("ray caster: Embree could not create a device");
  impl->scene = rtcNewScene(impl->device);
  impl->deforming = motion == MeshMotion::kDeforming;
  RTCGeometry geom = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  // Embree 3 honours a geometry's REFIT quality only in a scene of LOW build quality: in a
  // MEDIUM or HIGH scene every commit after a vertex update is a full SAH rebuild (3.6 ms for
  // a 13k-face body, against 0.35 ms for the refit).
  rtcSetSceneBuildQuality(impl->scene, RTC_BUILD_QUALITY_LOW);
  if (impl->deforming) {
    rtcSetSceneFlags(impl->scene, RTC_SCENE_FLAG_DYNAMIC);
    rtcSetGeometryBuildQuality(geom, RTC_BUILD_QUALITY_REFIT);
  } else {
    // Built once and queried a few thousand times (a frame's hull): the quick Morton build of
    // the geometry's own BVH too (a MEDIUM geometry in a LOW scene is still an SAH build).
    rtcSetGeometryBuildQuality(geom, RTC_BUILD_QUALITY_LOW);
  }
  // One float of padding at the end: Embree reads vertices with 16-byte loads.
  impl->vertices = static_cast<float*>(
      rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                              static_cast<size_t>(mesh.num_vertices()) + 1));
  auto* indices = static_cast<unsigned*>(
      rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                              3 * sizeof(unsigned), static_cast<size_t>(mesh.num_faces())));
  if (!impl->vertices || !indices) {
    rtcReleaseGeometry(geom);
    return Internal("ray caster: Embree could not allocate buffers");
  }
  for (int v = 0; v < mesh.num_vertices(); ++v) {
    for (int k = 0; k < 3; ++k) impl->vertices[3 * v + k] = static_cast<float>(mesh.V(v, k));
  }
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) indices[3 * f + k] = static_cast<unsigned>(mesh.F(f, k));
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(impl->scene, geom);
  rtcReleaseGeometry(geom);  // the scene holds it
  impl->geometry = geom;
  rtcCommitScene(impl->scene);
  impl->V = mesh.V;
  impl->F = mesh.F;
  return std::unique_ptr<RayCaster>(new RayCaster(std::move(impl)));
}

int RayCaster::num_vertices() const { return static_cast<int>(impl_->V.rows()); }
int RayCaster::num_faces() const { return static_cast<int>(impl_->F.rows()); }

Status RayCaster::UpdateVertices(const Points3& V) {
  if (!impl_->deforming) {
    return FailedPrecondition("ray caster: the mesh was built static; it cannot be updated");
  }
  if (V.rows() != impl_->V.rows()) {
    return InvalidArgument("ray caster: " + std::to_string(V.rows()) +
                           " vertices given, the mesh has " + std::to_string(impl_->V.rows()));
  }
  for (int v = 0; v < V.rows(); ++v) {
    for (int k = 0; k < 3; ++k) impl_->vertices[3 * v + k] = static_cast<float>(V(v, k));
  }
  impl_->V = V;
  rtcUpdateGeometryBuffer(impl_->geometry, RTC_BUFFER_TYPE_VERTEX, 0);
  rtcCommitGeometry(impl_->geometry);
  rtcCommitScene(impl_->scene);
  return Status::Ok();
}

namespace {

// Packs up to 16 rays into an Embree packet; the lanes past `count` are inactive copies of the
// first ray.
void PackRays(const Ray* rays, int count, int* valid, RTCRay16* r) {
  for (int i = 0; i < 16; ++i) {
    const bool active = i < count;
    valid[i] = active ? -1 : 0;
    const Ray& ray = rays[active ? i : 0];
    r->org_x[i] = ray.origin.x();
    r->org_y[i] = ray.origin.y();
    r->org_z[i] = ray.origin.z();
    r->dir_x[i] = ray.direction.x();
    r->dir_y[i] = ray.direction.y();
    r->dir_z[i] = ray.direction.z();
    r->tnear[i] = ray.tnear;
    r->tfar[i] = ray.tfar;
    r->time[i] = 0.0f;
    r->mask[i] = 0xFFFFFFFFu;
    r->id[i] = static_cast<unsigned>(i);
    r->flags[i] = 0;
  }
}

}  // namespace

void RayCaster::IntersectPacket(const Ray* rays, int count, RayHit* hits) const {
  alignas(64) int valid[16];
  alignas(64) RTCRayHit16 rh;
  PackRays(rays, count, valid, &rh.ray);
  for (int i = 0; i < 16; ++i) {
    rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
    rh.hit.primID[i] = RTC_INVALID_GEOMETRY_ID;
  }
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  rtcIntersect16(valid, impl_->scene, &context, &rh);
  for (int i = 0; i < count; ++i) {
    RayHit& h = hits[i];
    if (rh.hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) {
      h = RayHit();
    } else {
      h.t = rh.ray.tfar[i];
      h.face = static_cast<int>(rh.hit.primID[i]);
      h.u = rh.hit.u[i];
      h.v = rh.hit.v[i];
    }
  }
}

void RayCaster::OccludedPacket(const Ray* rays, int count, bool* occluded) const {
  alignas(64) int valid[16];
  alignas(64) RTCRay16 r;
  PackRays(rays, count, valid, &r);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  rtcOccluded16(valid, impl_->scene, &context, &r);
  // Embree sets tfar to -inf for the occluded rays.
  for (int i = 0; i < count; ++i) occluded[i] = r.tfar[i] < 0.0f;
}

void RayCaster::Intersect(const std::vector<Ray>& rays, std::vector<RayHit>* hits) const {
  hits->resize(rays.size());
  const long n = static_cast<long>(rays.size());
  const long packets = (n + 15) / 16;
#pragma omp parallel for schedule(dynamic, 64)
  for (long p = 0; p < packets; ++p) {
    const long first = p * 16;
    const int count = static_cast<int>(std::min<long>(16, n - first));
    IntersectPacket(rays.data() + first, count, hits->data() + first);
  }
}

RayHit RayCaster::Intersect1(const Ray& ray) const {
  RTCRayHit rh;
  rh.ray.org_x = ray.origin.x();
  rh.ray.org_y = ray.origin.y();
  rh.ray.org_z = ray.origin.z();
  rh.ray.dir_x = ray.direction.x();
  rh.ray.dir_y = ray.direction.y();
  rh.ray.dir_z = ray.direction.z();
  rh.ray.tnear = ray.tnear;
  rh.ray.tfar = ray.tfar;
  rh.ray.time = 0.0f;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  rtcIntersect1(impl_->scene, &context, &rh);
  RayHit h;
  if (rh.hit.geomID != RTC_INVALID_GEOMETRY_ID) {
    h.t = rh.ray.tfar;
    h.face = static_cast<int>(rh.hit.primID);
    h.u = rh.hit.u;
    h.v = rh.hit.v;
  }
  return h;
}

bool RayCaster::Occluded1(const Ray& ray) const {
  RTCRay r;
  r.org_x = ray.origin.x();
  r.org_y = ray.origin.y();
  r.org_z = ray.origin.z();
  r.dir_x = ray.direction.x();
  r.dir_y = ray.direction.y();
  r.dir_z = ray.direction.z();
  r.tnear = ray.tnear;
  r.tfar = ray.tfar;
  r.time = 0.0f;
  r.mask = 0xFFFFFFFFu;
  r.id = 0;
  r.flags = 0;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  rtcOccluded1(impl_->scene, &context, &r);
  // Embree sets tfar to -inf when the ray is occluded.
  return r.tfar < 0.0f;
}

Vec3 ClosestPointOnTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  // Region tests on the triangle's Voronoi regions (vertices, edges, face).
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  }
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

namespace {

struct ClosestQueryData {
  const Points3* V;
  const Faces3* F;
  Vec3 query;
  ClosestPoint best;
};

bool ClosestCallback(RTCPointQueryFunctionArguments* args) {
  auto* data = static_cast<ClosestQueryData*>(args->userPtr);
  const int f = static_cast<int>(args->primID);
  const Vec3 a = data->V->row((*data->F)(f, 0)).transpose();
  const Vec3 b = data->V->row((*data->F)(f, 1)).transpose();
  const Vec3 c = data->V->row((*data->F)(f, 2)).transpose();
  const Vec3 p = ClosestPointOnTriangle(data->query, a, b, c);
  const double d = (p - data->query).norm();
  // Ties (a closest point at a vertex or an edge that several faces share) go to the lowest
  // face index, so that the answer does not depend on the order in which the BVH visits them.
  if (d < data->best.distance || (d == data->best.distance && f < data->best.face)) {
    data->best.distance = d;
    data->best.point = p;
    data->best.face = f;
    // Rounded up, so that faces at exactly this distance are still visited.
    args->query->radius =
        std::nextafter(static_cast<float>(d), std::numeric_limits<float>::infinity());
    return true;
  }
  return false;
}

}  // namespace

ClosestPoint RayCaster::Closest(const Vec3& query, double max_distance) const {
  ClosestQueryData data{&impl_->V, &impl_->F, query, ClosestPoint()};
  data.best.distance = max_distance;
  RTCPointQuery q;
  q.x = static_cast<float>(query.x());
  q.y = static_cast<float>(query.y());
  q.z = static_cast<float>(query.z());
  q.time = 0.0f;
  q.radius = std::isfinite(max_distance) ? static_cast<float>(max_distance)
                                         : std::numeric_limits<float>::infinity();
  RTCPointQueryContext context;
  rtcInitPointQueryContext(&context);
  rtcPointQuery(impl_->scene, &q, &context, ClosestCallback, &data);
  if (data.best.face < 0) data.best.distance = std::numeric_limits<double>::infinity();
  return data.best;
}

}  // namespace mocap
