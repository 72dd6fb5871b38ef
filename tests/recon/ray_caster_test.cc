#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "recon/raycast/ray_caster.h"

namespace mocap {
namespace {

// Axis-aligned unit cube [0,1]^3, outward triangles.
TriMesh UnitCube() {
  TriMesh m;
  m.V.resize(8, 3);
  for (int i = 0; i < 8; ++i) m.V.row(i) << (i & 1), (i >> 1) & 1, (i >> 2) & 1;
  m.F.resize(12, 3);
  m.F << 0, 2, 1, 1, 2, 3,  // z = 0
      4, 5, 6, 5, 7, 6,     // z = 1
      0, 1, 4, 1, 5, 4,     // y = 0
      2, 6, 3, 3, 6, 7,     // y = 1
      0, 4, 2, 2, 4, 6,     // x = 0
      1, 3, 5, 3, 7, 5;     // x = 1
  return m;
}

TEST(RayCaster, HitsTheCubeWhereGeometrySaysAndMissesBeside) {
  auto caster = RayCaster::Create(UnitCube());
  ASSERT_TRUE(caster.ok()) << caster.status().ToString();
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(0.02f, 0.98f);
  std::vector<Ray> rays;
  std::vector<float> expected;
  for (int i = 0; i < 100; ++i) {
    Ray r;
    r.origin = Eigen::Vector3f(u(rng), u(rng), -2.0f);
    r.direction = Eigen::Vector3f(0, 0, 1);
    rays.push_back(r);
    expected.push_back(2.0f);
    Ray miss = r;
    miss.origin.x() += 1.5f;  // beside the cube
    rays.push_back(miss);
    expected.push_back(-1.0f);
  }
  std::vector<RayHit> hits;
  (*caster)->Intersect(rays, &hits);
  ASSERT_EQ(hits.size(), rays.size());
  for (size_t i = 0; i < rays.size(); ++i) {
    if (expected[i] < 0) {
      EXPECT_FALSE(hits[i].hit()) << i;
    } else {
      ASSERT_TRUE(hits[i].hit()) << i;
      EXPECT_NEAR(hits[i].t, expected[i], 1e-5) << i;
      EXPECT_LT(hits[i].face, 2) << "the bottom face (triangles 0, 1) is hit first";
      const RayHit single = (*caster)->Intersect1(rays[i]);
      EXPECT_EQ(single.face, hits[i].face);
    }
  }
}

// A static caster (a frame's hull) answers the same queries and refuses updates.
TEST(RayCaster, StaticMeshAnswersLikeADeformingOneAndCannotBeUpdated) {
  const TriMesh cube = UnitCube();
  auto deforming = RayCaster::Create(cube);
  auto fixed = RayCaster::Create(cube, MeshMotion::kStatic);
  ASSERT_TRUE(deforming.ok() && fixed.ok());
  int hits = 0;
  for (int i = 0; i < 25; ++i) {
    Ray r;
    r.origin = Eigen::Vector3f(0.1f + 0.035f * i, 0.9f - 0.03f * i, -1.0f);
    r.direction = Eigen::Vector3f(0.05f * (i % 5), 0.02f, 1.0f).normalized();
    const RayHit a = (*deforming)->Intersect1(r), b = (*fixed)->Intersect1(r);
    EXPECT_EQ(a.face, b.face) << i;
    if (a.face >= 0) {
      EXPECT_NEAR(a.t, b.t, 1e-6) << i;
    }
    hits += a.face >= 0 ? 1 : 0;
  }
  EXPECT_GE(hits, 15);  // most of the rays meet the cube
  const Status st = (*fixed)->UpdateVertices(cube.V);
  EXPECT_EQ(st.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(st.message().find("static"), std::string::npos) << st.message();
}

TEST(RayCaster, UpdateVerticesMovesTheSurface) {
  TriMesh cube = UnitCube();
  auto caster = RayCaster::Create(cube);
  ASSERT_TRUE(caster.ok());
  Ray r;
  r.origin = Eigen::Vector3f(0.5f, 0.5f, -2.0f);
  r.direction = Eigen::Vector3f(0, 0, 1);
  EXPECT_NEAR((*caster)->Intersect1(r).t, 2.0f, 1e-5);
  cube.V.col(2).array() += 0.5;
  ASSERT_TRUE((*caster)->UpdateVertices(cube.V).ok());
  EXPECT_NEAR((*caster)->Intersect1(r).t, 2.5f, 1e-5);
  EXPECT_FALSE((*caster)->UpdateVertices(cube.V.topRows(3)).ok());
  // Occlusion respects tfar.
  r.tfar = 2.4f;
  EXPECT_FALSE((*caster)->Occluded1(r));
  r.tfar = 2.6f;
  EXPECT_TRUE((*caster)->Occluded1(r));
}

// A height field of n x n cells over [0, 1]^2: z = amplitude sin(phase + 6 x) cos(4 y).
TriMesh WavySheet(int n, double amplitude, double phase) {
  TriMesh m;
  m.V.resize((n + 1) * (n + 1), 3);
  for (int y = 0; y <= n; ++y) {
    for (int x = 0; x <= n; ++x) {
      const double u = static_cast<double>(x) / n, v = static_cast<double>(y) / n;
      m.V.row(y * (n + 1) + x) << u, v, amplitude * std::sin(phase + 6 * u) * std::cos(4 * v);
    }
  }
  m.F.resize(2 * n * n, 3);
  for (int y = 0; y < n; ++y) {
    for (int x = 0; x < n; ++x) {
      const int a = y * (n + 1) + x, b = a + 1, c = a + n + 1, d = c + 1;
      m.F.row(2 * (y * n + x)) << a, b, d;
      m.F.row(2 * (y * n + x) + 1) << a, d, c;
    }
  }
  return m;
}

// After a large deformation (UpdateVertices), a deforming caster answers every query as a
// caster built on the deformed mesh; and a packet's occlusion is exactly "a hit before tfar".
TEST(RayCaster, UpdatedSceneAnswersLikeAFreshOneAndOcclusionAgreesWithHits) {
  const TriMesh before = WavySheet(60, 0.05, 0.0);
  TriMesh after = WavySheet(60, 0.3, 1.7);
  after.V.col(0) = after.V.col(0) * 1.5 + after.V.col(1) * 0.4;  // sheared and stretched
  auto updated = RayCaster::Create(before);
  ASSERT_TRUE(updated.ok());
  ASSERT_TRUE((*updated)->UpdateVertices(after.V).ok());
  auto fresh = RayCaster::Create(after, MeshMotion::kStatic);
  ASSERT_TRUE(fresh.ok());
  std::mt19937 rng(3);
  // Origins over and beside the sheet (x in [0, 1.9], y in [0, 1]), some rays too short.
  std::uniform_real_distribution<float> x(-0.2f, 2.1f), y(-0.2f, 1.2f), slope(-0.3f, 0.3f),
      t(0.4f, 2.0f);
  std::vector<Ray> rays(500);
  for (Ray& r : rays) {
    r.origin = Eigen::Vector3f(x(rng), y(rng), 1.0f);
    r.direction = Eigen::Vector3f(slope(rng), slope(rng), -1.0f);
    r.tfar = t(rng);
  }
  std::vector<RayHit> a, b;
  (*updated)->Intersect(rays, &a);
  (*fresh)->Intersect(rays, &b);
  int hits = 0, occluded = 0;
  for (size_t i = 0; i < rays.size(); ++i) {
    EXPECT_EQ(a[i].face, b[i].face) << i;
    if (a[i].hit()) {
      EXPECT_NEAR(a[i].t, b[i].t, 1e-5) << i;
    }
    hits += a[i].hit() ? 1 : 0;
  }
  EXPECT_GT(hits, 100);
  EXPECT_LT(hits, 490);  // some rays end before the sheet or pass beside it
  for (size_t first = 0; first < rays.size(); first += 16) {
    const int count = static_cast<int>(std::min<size_t>(16, rays.size() - first));
    bool out[16];
    (*updated)->OccludedPacket(rays.data() + first, count, out);
    for (int i = 0; i < count; ++i) {
      EXPECT_EQ(out[i], a[first + i].hit()) << first + i;
      occluded += out[i] ? 1 : 0;
    }
  }
  EXPECT_EQ(occluded, hits);
  // Closest points too.
  std::uniform_real_distribution<double> c(-0.3, 2.2);
  for (int i = 0; i < 300; ++i) {
    const Vec3 p(c(rng), c(rng) * 0.6, 0.8 * (c(rng) - 1.0));
    const ClosestPoint pa = (*updated)->Closest(p, 0.4), pb = (*fresh)->Closest(p, 0.4);
    EXPECT_EQ(pa.face >= 0, pb.face >= 0) << i;
    if (pa.face >= 0 && pb.face >= 0) {
      EXPECT_NEAR(pa.distance, pb.distance, 1e-9) << i;
    }
  }
  // A packet of fewer than 16 rays leaves the rest of the output alone.
  bool out[16];
  std::fill(out, out + 16, true);
  (*fresh)->OccludedPacket(rays.data(), 3, out);
  for (int i = 3; i < 16; ++i) EXPECT_TRUE(out[i]) << i;
}

TEST(RayCaster, ClosestPointMatchesBruteForce) {
  const TriMesh cube = UnitCube();
  auto caster = RayCaster::Create(cube);
  ASSERT_TRUE(caster.ok());
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(-1.0, 2.0);
  for (int i = 0; i < 200; ++i) {
    const Vec3 p(u(rng), u(rng), u(rng));
    double best = 1e9;
    for (int f = 0; f < cube.num_faces(); ++f) {
      const Vec3 q = ClosestPointOnTriangle(p, cube.V.row(cube.F(f, 0)), cube.V.row(cube.F(f, 1)),
                                            cube.V.row(cube.F(f, 2)));
      best = std::min(best, (q - p).norm());
    }
    // Distance to the cube's surface, from the box distance (outside) or the nearest face (inside).
    const Vec3 clamped = p.cwiseMax(0.0).cwiseMin(1.0);
    const bool inside = (p.array() > 0).all() && (p.array() < 1).all();
    const double analytic =
        inside ? std::min(p.minCoeff(), (1.0 - p.array()).minCoeff()) : (p - clamped).norm();
    EXPECT_NEAR(best, analytic, 1e-9);
    const ClosestPoint c = (*caster)->Closest(p);
    ASSERT_GE(c.face, 0);
    EXPECT_NEAR(c.distance, analytic, 1e-9);
    // With a radius below the distance there is no answer.
    if (analytic > 0.01) {
      EXPECT_LT((*caster)->Closest(p, analytic * 0.5).face, 0);
    }
  }
}

TEST(RayCaster, RejectsBadMeshes) {
  TriMesh empty;
  EXPECT_FALSE(RayCaster::Create(empty).ok());
  TriMesh bad = UnitCube();
  bad.F(0, 0) = 99;
  EXPECT_FALSE(RayCaster::Create(bad).ok());
}

}  // namespace
}  // namespace mocap
