#include "model/iso_surface.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <random>
#include <set>
#include <vector>

#include "model/mesh_cgal.h"

namespace mocap {
namespace {

// Samples f on a cube [-half, half]^3 with the given spacing.
ScalarGrid SampleCube(const std::function<double(const Vec3&)>& f, double half, double spacing) {
  const int n = static_cast<int>(std::ceil(2 * half / spacing)) + 1;
  ScalarGrid g = ScalarGrid::Filled(Vec3::Constant(-half), spacing, {n, n, n}, 0.0);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) g.at(i, j, k) = f(g.Position(i, j, k));
    }
  }
  return g;
}

double SphereField(const Vec3& p, double r) { return p.norm() - r; }

double TorusField(const Vec3& p, double major, double minor) {
  const double q = std::hypot(p.x(), p.y()) - major;
  return std::hypot(q, p.z()) - minor;
}

// The extraction tests run for both triangulations.
class IsoSurfaceTest : public ::testing::TestWithParam<IsoSurfaceMethod> {
 protected:
  TriMesh Extract(const ScalarGrid& g, double iso = 0.0,
                  const EdgeCrossingFn& crossing = EdgeCrossingFn()) const {
    return ExtractIsoSurface(g, iso, crossing, GetParam());
  }
  Result<TriMesh> Sparse(const SampleLattice& l, const std::vector<std::array<int, 3>>& cubes,
                         const SampleFieldFn& field, double iso = 0.0,
                         const EdgeCrossingFn& crossing = EdgeCrossingFn(), int threads = 1) const {
    return ExtractIsoSurfaceInCubes(l, cubes, field, iso, crossing, threads, GetParam());
  }
};

TEST(ScalarGrid, LayoutIsXFastest) {
  ScalarGrid g = ScalarGrid::Filled(Vec3(1, 2, 3), 0.5, {4, 3, 2}, 0.0);
  ASSERT_TRUE(g.Validate().ok());
  EXPECT_EQ(g.Index(1, 0, 0), 1u);
  EXPECT_EQ(g.Index(0, 1, 0), 4u);
  EXPECT_EQ(g.Index(0, 0, 1), 12u);
  EXPECT_TRUE(g.Position(2, 1, 1).isApprox(Vec3(2, 2.5, 3.5)));
  g.values.pop_back();
  EXPECT_FALSE(g.Validate().ok());
  g = ScalarGrid::Filled(Vec3::Zero(), -1.0, {2, 2, 2}, 0.0);
  EXPECT_FALSE(g.Validate().ok());
}

TEST_P(IsoSurfaceTest, SphereIsClosedManifoldGenusZeroOutwardAndAccurate) {
  const double r = 0.5, h = 0.01;
  const ScalarGrid g = SampleCube([&](const Vec3& p) { return SphereField(p, r); }, 0.6, h);
  const TriMesh m = Extract(g);
  ASSERT_GT(m.num_faces(), 1000);
  EXPECT_TRUE(IsClosed(m));
  EXPECT_TRUE(IsTwoManifold(m));
  EXPECT_EQ(EulerCharacteristic(m), 2);
  EXPECT_EQ(CountConnectedComponents(m), 1);
  EXPECT_TRUE(IsOutwardOriented(m));
  // Piecewise-linear interpolation of a surface of curvature 1/r on cells of size h is off by
  // O(h^2 / r), about 2e-4 relative here: 1% leaves a wide margin yet fails for any systematic
  // bias of a fraction of a cell (1% of volume = 0.33% of radius = 0.17 cells).
  const double analytic = 4.0 / 3.0 * kPi * r * r * r;
  EXPECT_NEAR(SignedVolume(m), analytic, 0.01 * analytic);
  // Every vertex lies on a grid edge where the field changes sign: within the interpolation
  // error (h^2 / (8 r) = 2.5e-5, doubled for the diagonal edges) of the sphere.
  for (int v = 0; v < m.num_vertices(); ++v) {
    ASSERT_NEAR(Vec3(m.V.row(v)).norm(), r, 1e-4) << "vertex " << v;
  }
  // Every triangle faces away from the centre, not just the total.
  for (int f = 0; f < m.num_faces(); ++f) {
    const Vec3 a = m.V.row(m.F(f, 0)), b = m.V.row(m.F(f, 1)), c = m.V.row(m.F(f, 2));
    ASSERT_GT((b - a).cross(c - a).dot(a + b + c), 0.0) << "face " << f;
  }
}

TEST_P(IsoSurfaceTest, TorusHasEulerCharacteristicZeroAndItsVolume) {
  const double major = 0.4, minor = 0.15, h = 0.008;
  const ScalarGrid g =
      SampleCube([&](const Vec3& p) { return TorusField(p, major, minor); }, 0.6, h);
  const TriMesh m = Extract(g);
  EXPECT_TRUE(IsClosed(m));
  EXPECT_TRUE(IsTwoManifold(m));
  EXPECT_EQ(EulerCharacteristic(m), 0);
  EXPECT_EQ(CountConnectedComponents(m), 1);
  EXPECT_TRUE(IsOutwardOriented(m));
  // Same argument as for the sphere, with the tube's curvature 1/minor: ~5e-4 relative.
  const double analytic = 2 * kPi * kPi * major * minor * minor;
  EXPECT_NEAR(SignedVolume(m), analytic, 0.01 * analytic);
}

TEST_P(IsoSurfaceTest, ValuesExactlyAtTheIsoValueStayManifold) {
  // An integer-valued field (an octahedron |x|+|y|+|z| <= 5 in cells) puts many samples exactly
  // on the iso value, the case that breaks marching schemes which do not classify them.
  const int n = 15;
  ScalarGrid g = ScalarGrid::Filled(Vec3::Zero(), 1.0, {n, n, n}, 0.0);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i)
        g.at(i, j, k) = std::abs(i - 7) + std::abs(j - 7) + std::abs(k - 7) - 5;
    }
  }
  const TriMesh m = Extract(g);
  EXPECT_TRUE(IsClosed(m));
  EXPECT_TRUE(IsTwoManifold(m));
  EXPECT_EQ(EulerCharacteristic(m), 2);
  EXPECT_TRUE(IsOutwardOriented(m));
  EXPECT_FALSE(DoesSelfIntersect(m));
}

TEST_P(IsoSurfaceTest, InsideReachingTheGridBoundaryIsClosedOff) {
  // Inside everywhere: the boundary samples count as outside, giving a closed box.
  const ScalarGrid g = ScalarGrid::Filled(Vec3::Zero(), 0.1, {6, 5, 4}, -1.0);
  const TriMesh m = Extract(g);
  EXPECT_TRUE(IsClosed(m));
  EXPECT_TRUE(IsTwoManifold(m));
  EXPECT_EQ(EulerCharacteristic(m), 2);
  EXPECT_TRUE(IsOutwardOriented(m));
}

TEST_P(IsoSurfaceTest, NothingInsideGivesAnEmptyMeshAndSeparateBlobsSeparateComponents) {
  const ScalarGrid empty = ScalarGrid::Filled(Vec3::Zero(), 0.1, {5, 5, 5}, 1.0);
  EXPECT_EQ(Extract(empty).num_faces(), 0);
  const ScalarGrid two = SampleCube(
      [](const Vec3& p) {
        return std::min(SphereField(p - Vec3(0.25, 0, 0), 0.2),
                        SphereField(p + Vec3(0.25, 0, 0), 0.2));
      },
      0.5, 0.02);
  const TriMesh m = Extract(two);
  EXPECT_EQ(CountConnectedComponents(m), 2);
  EXPECT_EQ(EulerCharacteristic(m), 4);
  EXPECT_TRUE(IsOutwardOriented(m));
}

TEST_P(IsoSurfaceTest, IsoValueSelectsTheLevelSet) {
  const ScalarGrid g = SampleCube([](const Vec3& p) { return p.norm(); }, 0.6, 0.02);
  const TriMesh m = Extract(g, 0.3);
  ASSERT_GT(m.num_vertices(), 0);
  for (int v = 0; v < m.num_vertices(); ++v) ASSERT_NEAR(Vec3(m.V.row(v)).norm(), 0.3, 2e-3);
}

TEST_P(IsoSurfaceTest, CrossingCallbackPlacesVertices) {
  // A coarse grid where linear interpolation is visibly off, and a callback that solves for the
  // exact intersection of each edge with the sphere: every vertex must then be on the sphere to
  // rounding error, while the linear placement is off by up to ~h^2 / (8 r) = 3e-3.
  // The radius keeps every sample at least 1e-3 from the sphere, so that no exact crossing falls
  // into the clamped ends of an edge.
  const double r = 0.473, h = 0.1;
  const ScalarGrid g = SampleCube([&](const Vec3& p) { return p.squaredNorm() - r * r; }, 0.7, h);
  int calls = 0;
  const EdgeCrossingFn exact = [&](const Vec3& a, const Vec3& b, double, double) {
    ++calls;
    const Vec3 d = b - a;  // |a + t d|^2 = r^2
    const double qa = d.squaredNorm(), qb = 2 * a.dot(d), qc = a.squaredNorm() - r * r;
    const double disc = std::sqrt(qb * qb - 4 * qa * qc);
    const double t0 = (-qb - disc) / (2 * qa), t1 = (-qb + disc) / (2 * qa);
    return (t0 >= 0 && t0 <= 1) ? t0 : t1;
  };
  const TriMesh exact_mesh = Extract(g, 0.0, exact);
  const TriMesh linear_mesh = Extract(g, 0.0);
  ASSERT_EQ(exact_mesh.num_vertices(), linear_mesh.num_vertices());
  EXPECT_EQ(calls, exact_mesh.num_vertices());  // once per crossed edge
  double worst_exact = 0, worst_linear = 0;
  for (int v = 0; v < exact_mesh.num_vertices(); ++v) {
    worst_exact = std::max(worst_exact, std::abs(Vec3(exact_mesh.V.row(v)).norm() - r));
    worst_linear = std::max(worst_linear, std::abs(Vec3(linear_mesh.V.row(v)).norm() - r));
  }
  EXPECT_LT(worst_exact, 1e-12);
  EXPECT_GT(worst_linear, 1e-3);
  EXPECT_TRUE(IsClosed(exact_mesh));
  EXPECT_TRUE(IsTwoManifold(exact_mesh));
}

SampleLattice LatticeOf(const ScalarGrid& g) {
  SampleLattice l;
  l.origin = g.origin;
  l.spacing = g.spacing;
  l.dims = g.dims;
  return l;
}

// The cubes of a grid whose corners are not all on one side of iso (boundary samples outside),
// in scan order.
std::vector<std::array<int, 3>> MixedCubes(const ScalarGrid& g, double iso) {
  auto inside = [&](int i, int j, int k) {
    if (i == 0 || j == 0 || k == 0 || i + 1 == g.dims[0] || j + 1 == g.dims[1] ||
        k + 1 == g.dims[2]) {
      return false;
    }
    return g.at(i, j, k) < iso;
  };
  std::vector<std::array<int, 3>> cubes;
  for (int k = 0; k + 1 < g.dims[2]; ++k) {
    for (int j = 0; j + 1 < g.dims[1]; ++j) {
      for (int i = 0; i + 1 < g.dims[0]; ++i) {
        int count = 0;
        for (int c = 0; c < 8; ++c) count += inside(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2));
        if (count != 0 && count != 8) cubes.push_back({i, j, k});
      }
    }
  }
  return cubes;
}

// The sparse extraction against the dense one on the same field: only the mixed cubes, given
// shuffled and partly twice, must give the dense mesh exactly (the same vertex coordinates and
// faces in the same order, so the same topology), evaluating the field once per distinct corner.
void ExpectSparseEqualsDense(const ScalarGrid& g, double iso, IsoSurfaceMethod method) {
  const TriMesh dense = ExtractIsoSurface(g, iso, {}, method);
  std::vector<std::array<int, 3>> cubes = MixedCubes(g, iso);
  ASSERT_FALSE(cubes.empty());
  std::set<std::array<int, 3>> corners;
  for (const auto& q : cubes) {
    for (int c = 0; c < 8; ++c)
      corners.insert({q[0] + (c & 1), q[1] + ((c >> 1) & 1), q[2] + (c >> 2)});
  }
  std::mt19937 rng(7);
  std::shuffle(cubes.begin(), cubes.end(), rng);
  const size_t n = cubes.size();
  for (size_t c = 0; c < n; c += 5) cubes.push_back(cubes[c]);  // duplicates count once
  int calls = 0;
  std::set<std::array<int, 3>> asked;
  const SampleFieldFn field = [&](int i, int j, int k) {
    ++calls;
    asked.insert({i, j, k});
    return g.at(i, j, k);
  };
  auto sparse = ExtractIsoSurfaceInCubes(LatticeOf(g), cubes, field, iso, {}, 1, method);
  ASSERT_TRUE(sparse.ok()) << sparse.status().ToString();
  EXPECT_EQ(sparse->num_vertices(), dense.num_vertices());
  EXPECT_EQ(sparse->num_faces(), dense.num_faces());
  EXPECT_TRUE(sparse->F == dense.F);
  EXPECT_TRUE(sparse->V == dense.V);
  EXPECT_EQ(calls, static_cast<int>(corners.size()));  // each corner once, nothing else
  EXPECT_TRUE(asked == corners);
  EXPECT_TRUE(IsClosed(*sparse));
  EXPECT_TRUE(IsTwoManifold(*sparse));
  // Slabs of layers marched on several threads and joined: the same mesh again, whatever the
  // number of slabs (the field is read-only here, so safe to share).
  const SampleFieldFn shared = [&](int i, int j, int k) { return g.at(i, j, k); };
  for (int threads : {2, 3, 7}) {
    auto parallel = ExtractIsoSurfaceInCubes(LatticeOf(g), cubes, shared, iso, {}, threads, method);
    ASSERT_TRUE(parallel.ok()) << parallel.status().ToString();
    EXPECT_TRUE(parallel->F == dense.F) << threads << " threads";
    EXPECT_TRUE(parallel->V == dense.V) << threads << " threads";
  }
}

TEST_P(IsoSurfaceTest, InCubesMixedCubesGiveExactlyTheDenseMesh) {
  // A sphere, a torus (genus one), two separate blobs and the integer octahedron whose samples
  // lie exactly on the iso value, each through the sparse and the dense extraction.
  const IsoSurfaceMethod method = GetParam();
  ExpectSparseEqualsDense(SampleCube([](const Vec3& p) { return SphereField(p, 0.5); }, 0.6, 0.02),
                          0.0, method);
  ExpectSparseEqualsDense(
      SampleCube([](const Vec3& p) { return TorusField(p, 0.4, 0.15); }, 0.6, 0.015), 0.0, method);
  ExpectSparseEqualsDense(SampleCube(
                              [](const Vec3& p) {
                                return std::min(SphereField(p - Vec3(0.25, 0, 0), 0.2),
                                                SphereField(p + Vec3(0.25, 0, 0), 0.2));
                              },
                              0.5, 0.02),
                          0.0, method);
  ExpectSparseEqualsDense(SampleCube([](const Vec3& p) { return p.norm(); }, 0.6, 0.02), 0.3,
                          method);
  const int n = 15;
  ScalarGrid octa = ScalarGrid::Filled(Vec3(0.1, -0.2, 0.3), 0.5, {n, n, n}, 0.0);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        octa.at(i, j, k) = std::abs(i - 7) + std::abs(j - 7) + std::abs(k - 7) - 5;
      }
    }
  }
  ExpectSparseEqualsDense(octa, 0.0, method);
  // Inside reaching the lattice's boundary: closed off there as in the dense extraction.
  ExpectSparseEqualsDense(ScalarGrid::Filled(Vec3::Zero(), 0.1, {6, 5, 4}, -1.0), 0.0, method);
}

TEST_P(IsoSurfaceTest, InCubesCrossingCallbackAndMissingCubes) {
  const double r = 0.473;
  const ScalarGrid g = SampleCube([&](const Vec3& p) { return p.squaredNorm() - r * r; }, 0.7, 0.1);
  const SampleFieldFn field = [&](int i, int j, int k) { return g.at(i, j, k); };
  // A callback that moves every vertex to the middle of its edge, in both extractions alike.
  int dense_calls = 0, sparse_calls = 0;
  const EdgeCrossingFn mid_dense = [&](const Vec3&, const Vec3&, double, double) {
    ++dense_calls;
    return 0.5;
  };
  const EdgeCrossingFn mid_sparse = [&](const Vec3&, const Vec3&, double, double) {
    ++sparse_calls;
    return 0.5;
  };
  std::vector<std::array<int, 3>> cubes = MixedCubes(g, 0.0);
  const TriMesh dense = Extract(g, 0.0, mid_dense);
  auto sparse = Sparse(LatticeOf(g), cubes, field, 0.0, mid_sparse);
  ASSERT_TRUE(sparse.ok());
  EXPECT_TRUE(sparse->V == dense.V);
  EXPECT_TRUE(sparse->F == dense.F);
  EXPECT_EQ(sparse_calls, dense_calls);
  EXPECT_EQ(sparse_calls, sparse->num_vertices());
  // Every cube of the lattice listed: uniform cubes add nothing.
  std::vector<std::array<int, 3>> all;
  for (int k = 0; k + 1 < g.dims[2]; ++k) {
    for (int j = 0; j + 1 < g.dims[1]; ++j) {
      for (int i = 0; i + 1 < g.dims[0]; ++i) all.push_back({i, j, k});
    }
  }
  auto everything = Sparse(LatticeOf(g), all, field);
  ASSERT_TRUE(everything.ok());
  EXPECT_TRUE(everything->F == Extract(g).F);
  // A mixed cube left out leaves a hole: the surface is no longer closed.
  cubes.erase(cubes.begin() + static_cast<long>(cubes.size() / 2));
  auto holed = Sparse(LatticeOf(g), cubes, field);
  ASSERT_TRUE(holed.ok());
  EXPECT_LT(holed->num_faces(), dense.num_faces());
  EXPECT_FALSE(IsClosed(*holed));
  // Nothing listed: an empty mesh, and the field is never asked.
  int calls = 0;
  auto none = Sparse(LatticeOf(g), {}, [&](int, int, int) {
    ++calls;
    return -1.0;
  });
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(none->num_faces(), 0);
  EXPECT_EQ(calls, 0);
}

TEST_P(IsoSurfaceTest, InCubesRejectsCubesOutsideTheLatticeAndBadLattices) {
  SampleLattice l;
  l.dims = {4, 4, 4};
  const SampleFieldFn field = [](int, int, int) { return -1.0; };
  EXPECT_TRUE(Sparse(l, {{2, 2, 2}}, field).ok());
  for (const std::array<int, 3>& bad : {std::array<int, 3>{3, 0, 0}, {0, -1, 0}, {0, 0, 3}}) {
    auto r = Sparse(l, {{0, 0, 0}, bad}, field);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("cube 1"), std::string::npos) << r.status().ToString();
  }
  l.spacing = 0;
  EXPECT_FALSE(Sparse(l, {{0, 0, 0}}, field).ok());
  l.spacing = 1;
  EXPECT_FALSE(Sparse(l, {{0, 0, 0}}, SampleFieldFn()).ok());
  EXPECT_FALSE(Sparse(l, {{0, 0, 0}}, field, 0.0, {}, 0).ok());
}

// Labels of the 6-connected components of the inside samples (value < iso, boundary samples
// outside), -1 outside.
std::vector<int> EdgeConnectedLabels(const ScalarGrid& g, double iso) {
  std::vector<int> label(g.values.size(), -1);
  auto inside = [&](int i, int j, int k) {
    return i > 0 && j > 0 && k > 0 && i + 1 < g.dims[0] && j + 1 < g.dims[1] && k + 1 < g.dims[2] &&
           g.at(i, j, k) < iso;
  };
  int next = 0;
  for (int k = 0; k < g.dims[2]; ++k) {
    for (int j = 0; j < g.dims[1]; ++j) {
      for (int i = 0; i < g.dims[0]; ++i) {
        if (!inside(i, j, k) || label[g.Index(i, j, k)] >= 0) continue;
        std::vector<std::array<int, 3>> stack = {{i, j, k}};
        label[g.Index(i, j, k)] = next;
        while (!stack.empty()) {
          const auto q = stack.back();
          stack.pop_back();
          for (int d = 0; d < 6; ++d) {
            std::array<int, 3> n = q;
            n[d / 2] += d % 2 == 0 ? 1 : -1;
            if (!inside(n[0], n[1], n[2]) || label[g.Index(n[0], n[1], n[2])] >= 0) continue;
            label[g.Index(n[0], n[1], n[2])] = next;
            stack.push_back(n);
          }
        }
        ++next;
      }
    }
  }
  return label;
}

TEST(MarchingCubes, EveryCubeCaseIsClosedManifoldAndFacesOutwards) {
  // Each of the 254 mixed configurations of one cube, with its corners at random distances from
  // the iso value: one closed, outward, non-intersecting surface per group of inside corners
  // joined by the cube's edges.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> depth(0.05, 1.0);
  for (int mask = 1; mask < 255; ++mask) {
    ScalarGrid g = ScalarGrid::Filled(Vec3::Zero(), 1.0, {4, 4, 4}, 1.0);
    for (int c = 0; c < 8; ++c) {
      g.at(1 + (c & 1), 1 + ((c >> 1) & 1), 1 + (c >> 2)) = ((mask >> c) & 1 ? -1 : 1) * depth(rng);
    }
    const TriMesh m = ExtractIsoSurface(g, 0.0, {}, IsoSurfaceMethod::kCubes);
    ASSERT_TRUE(IsClosed(m)) << "mask " << mask;
    ASSERT_TRUE(IsTwoManifold(m)) << "mask " << mask;
    ASSERT_TRUE(IsOutwardOriented(m)) << "mask " << mask;
    ASSERT_FALSE(DoesSelfIntersect(m)) << "mask " << mask;
    const std::vector<int> labels = EdgeConnectedLabels(g, 0.0);
    ASSERT_EQ(CountConnectedComponents(m), *std::max_element(labels.begin(), labels.end()) + 1)
        << "mask " << mask;
  }
}

TEST(MarchingCubes, InsideSamplesJoinThroughGridEdgesOnly) {
  // Random fields: closed, 2-manifold surfaces, and every surface bounds the samples of one
  // 6-connected group (each vertex's inside end carries the same label over a surface).
  for (unsigned seed = 1; seed <= 20; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    ScalarGrid g = ScalarGrid::Filled(Vec3(0.5, -1, 2), 0.1, {9, 8, 10}, 0.0);
    for (double& v : g.values) v = u(rng) + 0.1 * static_cast<double>(seed % 3);
    const TriMesh m = ExtractIsoSurface(g, 0.0, {}, IsoSurfaceMethod::kCubes);
    ASSERT_GT(m.num_faces(), 100) << "seed " << seed;
    EXPECT_TRUE(IsClosed(m)) << "seed " << seed;
    EXPECT_TRUE(IsTwoManifold(m)) << "seed " << seed;
    EXPECT_FALSE(DoesSelfIntersect(m)) << "seed " << seed;
    EXPECT_FALSE(DoesSelfIntersect(ExtractIsoSurface(g))) << "seed " << seed;
    const std::vector<int> labels = EdgeConnectedLabels(g, 0.0);
    // The inside sample nearest each vertex: the vertex lies on a grid edge, and its inside end
    // is one of the edge's two samples.
    std::vector<int> vertex_label(m.num_vertices(), -1);
    for (int v = 0; v < m.num_vertices(); ++v) {
      Vec3 x = (Vec3(m.V.row(v)) - g.origin) / g.spacing;
      for (int a = 0; a < 3; ++a) {
        if (std::abs(x[a] - std::round(x[a])) < 1e-6) x[a] = std::round(x[a]);
      }
      const Eigen::Vector3d lo = x.array().floor(), hi = x.array().ceil();
      for (const Eigen::Vector3d& c : {lo, hi}) {
        const int l = labels[g.Index(static_cast<int>(c.x()), static_cast<int>(c.y()),
                                     static_cast<int>(c.z()))];
        if (l >= 0) vertex_label[v] = l;
      }
      ASSERT_GE(vertex_label[v], 0) << "vertex " << v << " has no inside end";
    }
    for (int f = 0; f < m.num_faces(); ++f) {
      ASSERT_EQ(vertex_label[m.F(f, 0)], vertex_label[m.F(f, 1)]) << "seed " << seed;
      ASSERT_EQ(vertex_label[m.F(f, 0)], vertex_label[m.F(f, 2)]) << "seed " << seed;
    }
  }
  // Two inside samples that share a face diagonal: two surfaces by marching cubes, one by
  // marching tetrahedra, whose Kuhn split has that diagonal as an edge.
  ScalarGrid pair = ScalarGrid::Filled(Vec3::Zero(), 1.0, {7, 7, 7}, 1.0);
  pair.at(3, 3, 3) = pair.at(4, 4, 3) = -1.0;
  EXPECT_EQ(CountConnectedComponents(ExtractIsoSurface(pair, 0.0, {}, IsoSurfaceMethod::kCubes)),
            2);
  EXPECT_EQ(CountConnectedComponents(ExtractIsoSurface(pair)), 1);
}

TEST(MarchingCubes, ASphereTakesUnderHalfTheTrianglesOfTetrahedra) {
  const ScalarGrid g = SampleCube([](const Vec3& p) { return SphereField(p, 0.5); }, 0.6, 0.01);
  const TriMesh cubes = ExtractIsoSurface(g, 0.0, {}, IsoSurfaceMethod::kCubes);
  const TriMesh tetrahedra = ExtractIsoSurface(g);
  EXPECT_LT(cubes.num_faces(), tetrahedra.num_faces() / 2);
  EXPECT_LT(cubes.num_vertices(), tetrahedra.num_vertices() / 2);
  std::printf("sphere at 1 cm: %d faces by cubes, %d by tetrahedra\n", cubes.num_faces(),
              tetrahedra.num_faces());
}

INSTANTIATE_TEST_SUITE_P(Methods, IsoSurfaceTest,
                         ::testing::Values(IsoSurfaceMethod::kTetrahedra, IsoSurfaceMethod::kCubes),
                         [](const ::testing::TestParamInfo<IsoSurfaceMethod>& info) {
                           return info.param == IsoSurfaceMethod::kTetrahedra ? "Tetrahedra"
                                                                              : "Cubes";
                         });

}  // namespace
}  // namespace mocap
