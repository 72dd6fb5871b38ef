#include "model/mesh_cgal.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "model/iso_surface.h"

namespace mocap {
namespace {

// An axis-aligned box as 12 outward triangles.
TriMesh MakeBox(const Vec3& lo, const Vec3& hi) {
  TriMesh m;
  m.V.resize(8, 3);
  for (int c = 0; c < 8; ++c) {
    m.V.row(c) << ((c & 1) ? hi.x() : lo.x()), ((c & 2) ? hi.y() : lo.y()),
        ((c & 4) ? hi.z() : lo.z());
  }
  // Each side as a quad of corners in cyclic order, split into two triangles, then oriented
  // against the box centre.
  const int quads[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4},
                           {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
  m.F.resize(12, 3);
  const Vec3 centre = 0.5 * (lo + hi);
  for (int q = 0; q < 6; ++q) {
    for (int t = 0; t < 2; ++t) {
      int a = quads[q][0], b = quads[q][1 + t], c = quads[q][2 + t];
      const Vec3 pa = m.V.row(a), pb = m.V.row(b), pc = m.V.row(c);
      if ((pb - pa).cross(pc - pa).dot(pa - centre) < 0) std::swap(b, c);
      m.F.row(2 * q + t) << a, b, c;
    }
  }
  return m;
}

TriMesh Concatenate(const TriMesh& a, const TriMesh& b) {
  TriMesh m;
  m.V.resize(a.num_vertices() + b.num_vertices(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.num_faces() + b.num_faces(), 3);
  m.F << a.F, (b.F.array() + a.num_vertices()).matrix();
  return m;
}

TriMesh WithoutFaces(const TriMesh& m, int first, int count) {
  TriMesh out;
  out.V = m.V;
  out.F.resize(m.num_faces() - count, 3);
  int row = 0;
  for (int f = 0; f < m.num_faces(); ++f) {
    if (f < first || f >= first + count) out.F.row(row++) = m.F.row(f);
  }
  return out;
}

// A sphere of radius r from the iso-surface of its distance field.
TriMesh MakeSphere(double r, double spacing) {
  const int n = static_cast<int>(std::ceil(2.4 * r / spacing)) + 1;
  ScalarGrid g = ScalarGrid::Filled(Vec3::Constant(-1.2 * r), spacing, {n, n, n}, 0.0);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) g.at(i, j, k) = g.Position(i, j, k).norm() - r;
    }
  }
  return ExtractIsoSurface(g);
}

double MeanEdgeLength(const TriMesh& m) {
  double sum = 0;
  for (int f = 0; f < m.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      sum += (m.V.row(m.F(f, k)) - m.V.row(m.F(f, (k + 1) % 3))).norm();
    }
  }
  return sum / (3.0 * m.num_faces());
}

TEST(MeshChecks, CubeIsAClosedOutwardSphereTopology) {
  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  EXPECT_TRUE(IsClosed(cube));
  EXPECT_TRUE(IsTwoManifold(cube));
  EXPECT_EQ(EulerCharacteristic(cube), 2);
  EXPECT_EQ(CountConnectedComponents(cube), 1);
  EXPECT_FALSE(DoesSelfIntersect(cube));
  EXPECT_TRUE(IsOutwardOriented(cube));
  EXPECT_NEAR(SignedVolume(cube), 1.0, 1e-12);

  TriMesh inverted = cube;
  inverted.F.col(1).swap(inverted.F.col(2));
  EXPECT_TRUE(IsTwoManifold(inverted));
  EXPECT_FALSE(IsOutwardOriented(inverted));
}

TEST(MeshChecks, DetectsBoundaryBadOrientationAndNonManifoldVertices) {
  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  const TriMesh open = WithoutFaces(cube, 0, 2);
  EXPECT_FALSE(IsClosed(open));
  EXPECT_TRUE(IsTwoManifold(open));  // a manifold with boundary
  EXPECT_EQ(EulerCharacteristic(open), 1);
  EXPECT_FALSE(IsOutwardOriented(open));

  TriMesh one_flipped = cube;
  std::swap(one_flipped.F(3, 1), one_flipped.F(3, 2));
  EXPECT_TRUE(IsClosed(one_flipped));
  EXPECT_FALSE(IsTwoManifold(one_flipped));

  // Two cubes sharing only a corner: every edge is fine but the shared vertex has two fans.
  const TriMesh a = MakeBox(Vec3::Zero(), Vec3::Ones());
  TriMesh bowtie = Concatenate(a, MakeBox(Vec3::Ones(), Vec3::Constant(2)));
  for (int f = 0; f < bowtie.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (bowtie.F(f, k) == 8) bowtie.F(f, k) = 7;  // corner (1,1,1) of both boxes
    }
  }
  EXPECT_TRUE(IsClosed(bowtie));
  EXPECT_FALSE(IsTwoManifold(bowtie));

  // A fin: a third face on an edge.
  TriMesh fin = cube;
  fin.V.conservativeResize(9, 3);
  fin.V.row(8) << 0.5, 0.5, 3.0;
  fin.F.conservativeResize(13, 3);
  fin.F.row(12) << cube.F(0, 0), cube.F(0, 1), 8;
  EXPECT_FALSE(IsTwoManifold(fin));

  TriMesh degenerate = cube;
  degenerate.F(0, 1) = degenerate.F(0, 0);
  EXPECT_FALSE(IsTwoManifold(degenerate));
  EXPECT_TRUE(DoesSelfIntersect(degenerate));

  TriMesh bad_index = cube;
  bad_index.F(0, 0) = 99;
  EXPECT_FALSE(IsClosed(bad_index));
  EXPECT_FALSE(IsTwoManifold(bad_index));
}

TEST(MeshChecks, OverlappingCubesSelfIntersectDisjointOnesDoNot) {
  const TriMesh a = MakeBox(Vec3::Zero(), Vec3::Ones());
  const TriMesh overlapping = Concatenate(a, MakeBox(Vec3::Constant(0.5), Vec3::Constant(1.5)));
  EXPECT_EQ(CountConnectedComponents(overlapping), 2);
  EXPECT_TRUE(IsTwoManifold(overlapping));
  EXPECT_TRUE(DoesSelfIntersect(overlapping));
  const TriMesh disjoint = Concatenate(a, MakeBox(Vec3::Constant(2), Vec3::Constant(3)));
  EXPECT_FALSE(DoesSelfIntersect(disjoint));
  EXPECT_EQ(EulerCharacteristic(disjoint), 4);
  EXPECT_TRUE(IsOutwardOriented(disjoint));
  // A hollow box: the inner wall faces into the cavity. Nothing intersects, but as documented
  // the inner component's negative volume makes the whole not outward.
  TriMesh inner = MakeBox(Vec3::Ones(), Vec3::Constant(2));
  inner.F.col(1).swap(inner.F.col(2));
  const TriMesh hollow = Concatenate(MakeBox(Vec3::Zero(), Vec3::Constant(3)), inner);
  EXPECT_FALSE(DoesSelfIntersect(hollow));
  EXPECT_FALSE(IsOutwardOriented(hollow));
}

TEST(MeshChecks, NonManifoldSoupIsStillTestedForIntersection) {
  // Two overlapping boxes that also share a corner vertex index: not a manifold, so the test
  // runs on the triangle soup and must still find the crossing faces.
  const TriMesh a = MakeBox(Vec3::Zero(), Vec3::Ones());
  TriMesh soup = Concatenate(a, MakeBox(Vec3::Constant(0.5), Vec3::Constant(1.5)));
  for (int f = 12; f < soup.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (soup.F(f, k) == 8) soup.F(f, k) = 0;  // b's corner (0.5,0.5,0.5) onto a's (0,0,0)
    }
  }
  ASSERT_FALSE(IsTwoManifold(soup));
  EXPECT_TRUE(DoesSelfIntersect(soup));
  EXPECT_TRUE(DoesSelfIntersect(Concatenate(a, a)));  // coincident copies
}

TEST(MeshChecks, TorusHasEulerCharacteristicZero) {
  const int nu = 24, nv = 12;
  TriMesh t;
  t.V.resize(nu * nv, 3);
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const double u = 2 * kPi * i / nu, v = 2 * kPi * j / nv;
      t.V.row(i * nv + j) << (1 + 0.3 * std::cos(v)) * std::cos(u),
          (1 + 0.3 * std::cos(v)) * std::sin(u), 0.3 * std::sin(v);
    }
  }
  t.F.resize(2 * nu * nv, 3);
  for (int i = 0; i < nu; ++i) {
    for (int j = 0; j < nv; ++j) {
      const int a = i * nv + j, b = ((i + 1) % nu) * nv + j;
      const int c = ((i + 1) % nu) * nv + (j + 1) % nv, d = i * nv + (j + 1) % nv;
      t.F.row(2 * (i * nv + j)) << a, b, c;
      t.F.row(2 * (i * nv + j) + 1) << a, c, d;
    }
  }
  EXPECT_TRUE(IsClosed(t));
  EXPECT_TRUE(IsTwoManifold(t));
  EXPECT_EQ(EulerCharacteristic(t), 0);
  EXPECT_FALSE(DoesSelfIntersect(t));
  EXPECT_TRUE(IsOutwardOriented(t));
}

TEST(FillHoles, ClosesAMissingSide) {
  const TriMesh open = WithoutFaces(MakeBox(Vec3::Zero(), Vec3::Ones()), 4, 2);
  ASSERT_FALSE(IsClosed(open));
  const Result<TriMesh> filled = FillHoles(open);
  ASSERT_TRUE(filled.ok()) << filled.status().ToString();
  EXPECT_TRUE(IsClosed(*filled));
  EXPECT_TRUE(IsTwoManifold(*filled));
  EXPECT_EQ(EulerCharacteristic(*filled), 2);
  EXPECT_TRUE(IsOutwardOriented(*filled));
  EXPECT_NEAR(SignedVolume(*filled), 1.0, 1e-9);  // the planar patch restores the unit cube

  // A sphere with a cap cut off: the patch spans the hole, and the volume comes back to within
  // the cap's (the patch is a roughly flat disk: the cap above it, 0.1% of the ball, is lost).
  const TriMesh sphere = MakeSphere(1.0, 0.08);
  TriMesh capped;
  capped.V = sphere.V;
  std::vector<int> rows;
  for (int f = 0; f < sphere.num_faces(); ++f) {
    const double z =
        (sphere.V(sphere.F(f, 0), 2) + sphere.V(sphere.F(f, 1), 2) + sphere.V(sphere.F(f, 2), 2)) /
        3.0;
    if (z < 0.9) rows.push_back(f);
  }
  capped.F.resize(static_cast<int>(rows.size()), 3);
  for (size_t i = 0; i < rows.size(); ++i) capped.F.row(i) = sphere.F.row(rows[i]);
  ASSERT_FALSE(IsClosed(capped));
  const Result<TriMesh> refilled = FillHoles(capped);
  ASSERT_TRUE(refilled.ok()) << refilled.status().ToString();
  EXPECT_TRUE(IsClosed(*refilled));
  EXPECT_EQ(EulerCharacteristic(*refilled), 2);
  EXPECT_FALSE(DoesSelfIntersect(*refilled));
  EXPECT_NEAR(SignedVolume(*refilled), SignedVolume(sphere), 0.01 * SignedVolume(sphere));
}

TEST(FillHoles, RejectsNonManifoldInput) {
  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  TriMesh fin = cube;
  fin.V.conservativeResize(9, 3);
  fin.V.row(8) << 0.5, 0.5, 3.0;
  fin.F.conservativeResize(13, 3);
  fin.F.row(12) << cube.F(0, 0), cube.F(0, 1), 8;
  const Result<TriMesh> r = FillHoles(fin);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
}

TEST(IsotropicRemesh, ReachesTheTargetEdgeLengthAndKeepsTheSurface) {
  const double r = 0.5;
  const TriMesh sphere = MakeSphere(r, 0.02);
  const double target = 0.06;
  const Result<TriMesh> remeshed = IsotropicRemesh(sphere, target, 5);
  ASSERT_TRUE(remeshed.ok()) << remeshed.status().ToString();
  EXPECT_TRUE(IsClosed(*remeshed));
  EXPECT_TRUE(IsTwoManifold(*remeshed));
  EXPECT_EQ(EulerCharacteristic(*remeshed), 2);
  EXPECT_TRUE(IsOutwardOriented(*remeshed));
  EXPECT_FALSE(DoesSelfIntersect(*remeshed));
  // CGAL keeps edges within [4/5, 4/3] of the target; the mean must be near it.
  const double mean = MeanEdgeLength(*remeshed);
  EXPECT_GT(mean, 0.8 * target);
  EXPECT_LT(mean, 1.33 * target);
  EXPECT_LT(remeshed->num_vertices(), sphere.num_vertices() / 4);
  // Vertices are projected onto the input triangles, which lie within 1e-4 of the sphere; the
  // input's own chords (edges ~0.02 m) sag by ~l^2/(8r) = 1e-4 below it.
  for (int v = 0; v < remeshed->num_vertices(); ++v) {
    ASSERT_NEAR(Vec3(remeshed->V.row(v)).norm(), r, 5e-4);
  }
}

TEST(IsotropicRemesh, UsesTheGivenProjection) {
  const double r = 0.5;
  const TriMesh sphere = MakeSphere(r, 0.05);
  const SurfaceProjection onto_sphere = [&](const Vec3& p) -> Vec3 { return r * p.normalized(); };
  const Result<TriMesh> remeshed = IsotropicRemesh(sphere, 0.04, 3, onto_sphere);
  ASSERT_TRUE(remeshed.ok()) << remeshed.status().ToString();
  EXPECT_TRUE(IsClosed(*remeshed));
  EXPECT_EQ(EulerCharacteristic(*remeshed), 2);
  // Every vertex went through the exact projection (the coarse input's chords sag by ~6e-4).
  for (int v = 0; v < remeshed->num_vertices(); ++v) {
    ASSERT_NEAR(Vec3(remeshed->V.row(v)).norm(), r, 1e-12);
  }
}

TEST(IsotropicRemesh, RejectsBadInput) {
  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  EXPECT_EQ(IsotropicRemesh(cube, 0.0, 3).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(IsotropicRemesh(cube, 0.1, -1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(IsotropicRemesh(cube, 0.1, 1, SurfaceProjection()).status().code(),
            StatusCode::kInvalidArgument);
  TriMesh one_flipped = cube;
  std::swap(one_flipped.F(3, 1), one_flipped.F(3, 2));
  const Result<TriMesh> r = IsotropicRemesh(one_flipped, 0.1, 1);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("face"), std::string::npos) << r.status().message();
}

TEST(CollapseShortEdges, ReducesADenseIsoSurfaceKeepingItsTopology) {
  const double r = 0.5;
  const TriMesh sphere = MakeSphere(r, 0.01);
  const Result<TriMesh> coarse = CollapseShortEdges(sphere, 0.03, 0.06);
  ASSERT_TRUE(coarse.ok()) << coarse.status().ToString();
  EXPECT_TRUE(IsClosed(*coarse));
  EXPECT_TRUE(IsTwoManifold(*coarse));
  EXPECT_EQ(EulerCharacteristic(*coarse), 2);
  EXPECT_TRUE(IsOutwardOriented(*coarse));
  EXPECT_FALSE(DoesSelfIntersect(*coarse));
  // Most of the ~0.005 m edges are gone: the vertex count drops by well over 10 times.
  EXPECT_LT(coarse->num_vertices(), sphere.num_vertices() / 10);
  int short_edges = 0, edges = 0;
  double longest = 0;
  for (int f = 0; f < coarse->num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const double l =
          (coarse->V.row(coarse->F(f, k)) - coarse->V.row(coarse->F(f, (k + 1) % 3))).norm();
      longest = std::max(longest, l);
      short_edges += l < 0.03;
      ++edges;
    }
  }
  // No collapse creates an edge above the maximum; a few short edges may stay where a collapse
  // would have broken the link condition or turned a face.
  EXPECT_LE(longest, 0.06 + 1e-12);
  EXPECT_LT(short_edges, edges / 10);
  // Midpoints of chords of length <= 0.06 sag at most l^2 / (8 r) = 1e-3 below the sphere, and
  // repeated collapses compound little more than that.
  for (int v = 0; v < coarse->num_vertices(); ++v) {
    ASSERT_NEAR(Vec3(coarse->V.row(v)).norm(), r, 3e-3);
  }
}

TEST(CollapseShortEdges, KeepsATorusATorusAndRejectsBadInput) {
  const int n = 81;
  const double h = 0.015;
  ScalarGrid g = ScalarGrid::Filled(Vec3::Constant(-0.6), h, {n, n, n}, 0.0);
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        const Vec3 p = g.Position(i, j, k);
        g.at(i, j, k) = std::hypot(std::hypot(p.x(), p.y()) - 0.35, p.z()) - 0.12;
      }
    }
  }
  const TriMesh torus = ExtractIsoSurface(g);
  ASSERT_EQ(EulerCharacteristic(torus), 0);
  const Result<TriMesh> coarse = CollapseShortEdges(torus, 0.05, 0.1);
  ASSERT_TRUE(coarse.ok()) << coarse.status().ToString();
  EXPECT_TRUE(IsTwoManifold(*coarse));
  EXPECT_TRUE(IsClosed(*coarse));
  EXPECT_EQ(EulerCharacteristic(*coarse), 0);
  EXPECT_EQ(CountConnectedComponents(*coarse), 1);
  EXPECT_LT(coarse->num_vertices(), torus.num_vertices() / 10);

  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  EXPECT_FALSE(CollapseShortEdges(cube, 0.1, 0.05).ok());
  EXPECT_FALSE(CollapseShortEdges(cube, 0.0, 0.05).ok());
  TriMesh one_flipped = cube;
  std::swap(one_flipped.F(3, 1), one_flipped.F(3, 2));
  EXPECT_EQ(CollapseShortEdges(one_flipped, 0.1, 0.2).status().code(),
            StatusCode::kInvalidArgument);
  // Nothing to collapse: the cube's edges are all longer than the minimum.
  const Result<TriMesh> same = CollapseShortEdges(cube, 0.5, 2.0);
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(same->num_faces(), 12);
}

TEST(KeepLargestComponents, DropsSmallPieces) {
  const TriMesh big = MakeBox(Vec3::Zero(), Vec3::Ones());
  const TriMesh small = MakeBox(Vec3::Constant(2), Vec3::Constant(2.1));  // volume 0.001
  const TriMesh both = Concatenate(small, big);
  const TriMesh kept = KeepLargestComponents(both, 0.01);
  EXPECT_EQ(kept.num_vertices(), 8);
  EXPECT_EQ(kept.num_faces(), 12);
  EXPECT_NEAR(SignedVolume(kept), 1.0, 1e-12);  // the big one, renumbered
  EXPECT_TRUE(IsClosed(kept));
  EXPECT_EQ(KeepLargestComponents(both, 0.0001).num_faces(), 24);
  EXPECT_EQ(KeepLargestComponents(both, 0.0).num_faces(), 24);
  EXPECT_EQ(KeepLargestComponents(both, 1.0).num_faces(), 12);
}

// The solid above a plane: a box cut across, a box moved away from the origin, a box wholly
// below, and a sphere's cap, against their closed forms.
TEST(SolidMomentsAbove, MatchesBoxesAndASphericalCap) {
  const TriMesh cube = MakeBox(Vec3::Zero(), Vec3::Ones());
  const SolidMoments whole = SolidMomentsAbove(cube, -1.0);
  EXPECT_NEAR(whole.volume, 1.0, 1e-12);
  EXPECT_LT((whole.centroid - Vec3::Constant(0.5)).norm(), 1e-12);
  const SolidMoments top = SolidMomentsAbove(cube, 0.25);
  EXPECT_NEAR(top.volume, 0.75, 1e-12);
  EXPECT_LT((top.centroid - Vec3(0.5, 0.5, 0.625)).norm(), 1e-12) << top.centroid.transpose();

  // The fields' origin does not matter: a box away from it, cut through its middle.
  const Vec3 lo(3.0, -2.0, 1.0), hi(3.4, -1.5, 2.0);
  const SolidMoments moved = SolidMomentsAbove(MakeBox(lo, hi), 1.8);
  EXPECT_NEAR(moved.volume, 0.4 * 0.5 * 0.2, 1e-12);
  EXPECT_LT((moved.centroid - Vec3(3.2, -1.75, 1.9)).norm(), 1e-12) << moved.centroid.transpose();

  const SolidMoments none = SolidMomentsAbove(cube, 1.5);
  EXPECT_EQ(none.volume, 0.0);
  EXPECT_EQ(none.centroid, Vec3::Zero());

  // A cap of height h = 0.7 r (cut through faces of every slope): volume pi h^2 (3r - h) / 3,
  // centroid 3 (2r - h)^2 / (4 (3r - h)) above the centre; within the surface's 1% error.
  const double r = 0.1, h = 0.7 * r;
  const SolidMoments cap = SolidMomentsAbove(MakeSphere(r, r / 20), r - h);
  const double volume = kPi * h * h * (3 * r - h) / 3;
  EXPECT_NEAR(cap.volume, volume, 0.01 * volume);
  const double z = 3 * (2 * r - h) * (2 * r - h) / (4 * (3 * r - h));
  EXPECT_NEAR(cap.centroid.z(), z, 0.01 * r);
  EXPECT_NEAR(cap.centroid.x(), 0.0, 1e-3 * r);
  EXPECT_NEAR(cap.centroid.y(), 0.0, 1e-3 * r);
}

}  // namespace
}  // namespace mocap
