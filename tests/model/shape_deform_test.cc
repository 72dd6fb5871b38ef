#include "model/shape_deform.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "model/body_template.h"
#include "model/joint_regressor.h"
#include "model/mesh_cgal.h"
#include "model/mesh_laplacian.h"
#include "tests/support/expect_error.h"

namespace mocap {
namespace {

using Clock = std::chrono::steady_clock;

double Millis(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// The default template, built once for all tests (0.6 s).
const BodyModel& DefaultTemplate() {
  static const BodyModel body = [] {
    Result<BodyModel> b = MakeTemplateBody();
    EXPECT_TRUE(b.ok()) << b.status().ToString();
    return b.ok() ? std::move(b).value() : BodyModel();
  }();
  return body;
}

// The regressor learned from the default template with default options, learned once.
const JointRegressor& DefaultRegressor() {
  static const JointRegressor reg = [] {
    const auto t0 = Clock::now();
    Result<JointRegressor> r = LearnJointRegressor(DefaultTemplate(), ShapeParams());
    std::printf("LearnJointRegressor: %.0f ms\n", Millis(t0, Clock::now()));
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? std::move(r).value() : JointRegressor();
  }();
  return reg;
}

// A shape with every entry of the default drawn uniformly within +-range.
ShapeParams RandomShape(std::mt19937* rng, double range) {
  std::uniform_real_distribution<double> u(-range, range);
  std::vector<double> x = ShapeParams().ToVector();
  for (double& v : x) v *= 1 + u(*rng);
  return ShapeParams::FromVector(x).value();
}

// Closest point distance from p to triangle (a, b, c) (Ericson, Real-Time Collision Detection,
// 5.1.5: the Voronoi regions of the vertices, edges and face).
double PointTriangleDistance(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + d1 / (d1 - d3) * ab)).norm();
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + d2 / (d2 - d6) * ac)).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return (p - (b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b))).norm();
  }
  const double denom = 1.0 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

// Distance from every vertex of `from` to the surface `to`: an upper bound from the nearest
// vertex, then every triangle whose bounding box is nearer than the bound (exact).
std::vector<double> DistancesToSurface(const TriMesh& from, const TriMesh& to) {
  std::vector<Eigen::AlignedBox3d> boxes(to.num_faces());
  for (int f = 0; f < to.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) boxes[f].extend(Vec3(to.V.row(to.F(f, k))));
  }
  std::vector<double> out(from.num_vertices());
  for (int v = 0; v < from.num_vertices(); ++v) {
    const Vec3 p = from.V.row(v);
    double best = (to.V.rowwise() - p.transpose()).rowwise().squaredNorm().minCoeff();
    best = std::sqrt(best);
    for (int f = 0; f < to.num_faces(); ++f) {
      if (boxes[f].exteriorDistance(p) >= best) continue;
      best = std::min(best, PointTriangleDistance(p, to.V.row(to.F(f, 0)), to.V.row(to.F(f, 1)),
                                                  to.V.row(to.F(f, 2))));
    }
    out[v] = best;
  }
  return out;
}

struct SurfaceDistance {
  double mean = 0, p95 = 0, max = 0;
};

// Two-sided closest-point distance between surfaces, over the vertices of both.
SurfaceDistance TwoSidedDistance(const TriMesh& a, const TriMesh& b) {
  std::vector<double> d = DistancesToSurface(a, b);
  const std::vector<double> d2 = DistancesToSurface(b, a);
  d.insert(d.end(), d2.begin(), d2.end());
  SurfaceDistance s;
  for (double x : d) s.mean += x;
  s.mean /= d.size();
  std::sort(d.begin(), d.end());
  s.p95 = d[static_cast<size_t>(0.95 * (d.size() - 1))];
  s.max = d.back();
  return s;
}

Vec3 FaceNormal(const Points3& V, const Faces3& F, int f) {
  const Vec3 a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
  return (b - a).cross(c - a);
}

TEST(ReshapeBody, OwnShapeIsTheIdentity) {
  const BodyModel& base = DefaultTemplate();
  ASSERT_GT(base.rest_mesh.num_vertices(), 0);
  Result<BodyModel> same = ReshapeBody(base, ShapeParams(), ShapeParams());
  ASSERT_TRUE(same.ok()) << same.status().ToString();
  // Every bone map is o + s u + r with the base's own frame: exact up to rounding (~1e-16 m).
  EXPECT_LT((same->rest_mesh.V - base.rest_mesh.V).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(same->rest_mesh.F, base.rest_mesh.F);
  EXPECT_EQ(same->weights.joints, base.weights.joints);
  EXPECT_EQ(same->weights.weights, base.weights.weights);
  EXPECT_EQ(same->part_labels, base.part_labels);
  EXPECT_LT((same->skeleton.RestPositions() - base.skeleton.RestPositions()).norm(), 1e-12);

  // The same holds for a base of another shape.
  ShapeParams tall;
  tall.stature = 1.9;
  tall.thigh_girth = 1.1;
  Result<BodyModel> tall_base = MakeTemplateBody(tall);
  ASSERT_TRUE(tall_base.ok()) << tall_base.status().ToString();
  Result<Points3> v = ReshapedRestVertices(*tall_base, tall, tall);
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  EXPECT_LT((*v - tall_base->rest_mesh.V).cwiseAbs().maxCoeff(), 1e-9);
}

// Checks the reshaped body against the template built for `shape` and the base's topology.
void ExpectReshapedLikeTemplate(const ShapeParams& shape, double max_mean_mm, double max_p95_mm) {
  const BodyModel& base = DefaultTemplate();
  const auto t0 = Clock::now();
  Result<BodyModel> reshaped = ReshapeBody(base, ShapeParams(), shape);
  const double ms = Millis(t0, Clock::now());
  ASSERT_TRUE(reshaped.ok()) << reshaped.status().ToString();
  ASSERT_TRUE(reshaped->Validate().ok()) << reshaped->Validate().ToString();
  std::printf("ReshapeBody (bind + reshape, %d vertices): %.2f ms\n", base.rest_mesh.num_vertices(),
              ms);

  // The skeleton is the canonical one of the new shape.
  const Skeleton expected = MakeCanonicalSkeleton(shape);
  EXPECT_LT((reshaped->skeleton.RestPositions() - expected.RestPositions()).norm(), 1e-12);
  // Topology, weights and labels are the base's.
  EXPECT_EQ(reshaped->rest_mesh.F, base.rest_mesh.F);
  EXPECT_EQ(reshaped->part_labels, base.part_labels);
  EXPECT_TRUE(IsClosed(reshaped->rest_mesh));
  EXPECT_TRUE(IsTwoManifold(reshaped->rest_mesh));
  EXPECT_FALSE(DoesSelfIntersect(reshaped->rest_mesh));
  EXPECT_GT(SignedVolume(reshaped->rest_mesh), 0);
  // No face flips: each face's normal keeps within 60 degrees of its base direction (a
  // smooth stretch of +-25% turns normals by well under 30 degrees) and keeps a positive area.
  int flipped = 0;
  double min_cos = 1;
  for (int f = 0; f < base.rest_mesh.num_faces(); ++f) {
    const Vec3 n0 = FaceNormal(base.rest_mesh.V, base.rest_mesh.F, f);
    const Vec3 n1 = FaceNormal(reshaped->rest_mesh.V, base.rest_mesh.F, f);
    const double c = n0.dot(n1) / (n0.norm() * n1.norm());
    min_cos = std::min(min_cos, c);
    if (!(c > 0.5)) ++flipped;
  }
  EXPECT_EQ(flipped, 0) << "smallest cosine " << min_cos;

  // The surface is close to the template built for the shape, a mesh of different topology.
  Result<BodyModel> built = MakeTemplateBody(shape);
  ASSERT_TRUE(built.ok()) << built.status().ToString();
  const SurfaceDistance d = TwoSidedDistance(reshaped->rest_mesh, built->rest_mesh);
  std::printf(
      "reshaped vs template of the shape: mean %.2f mm, 95%% %.2f mm, max %.2f mm; "
      "smallest face-normal cosine %.3f\n",
      1e3 * d.mean, 1e3 * d.p95, 1e3 * d.max, min_cos);
  const SurfaceDistance before = TwoSidedDistance(base.rest_mesh, built->rest_mesh);
  std::printf("  (base vs template of the shape: mean %.2f mm, max %.2f mm)\n", 1e3 * before.mean,
              1e3 * before.max);
  EXPECT_LT(d.mean, 1e-3 * max_mean_mm);
  EXPECT_LT(d.p95, 1e-3 * max_p95_mm);
  // The reshaping explains most of the difference between the two shapes' templates.
  EXPECT_LT(d.mean, 0.25 * before.mean);
}

TEST(ReshapeBody, TallerWithLongerLegsMatchesThatShapesTemplate) {
  ShapeParams shape;
  shape.stature = 1.88;
  shape.thigh_length = 1.12;
  shape.shank_length = 1.08;
  shape.upper_arm_length = 1.05;
  // Both surfaces sample the same implicit field up to the remeshing of a 2 cm-edge mesh (a
  // chord of 2 cm on a 5 cm radius limb sags by 1 mm); where blends between primitives change
  // with the shape (crotch, armpits) the scaled surface departs by a few mm more.
  ExpectReshapedLikeTemplate(shape, 2.0, 5.0);
}

TEST(ReshapeBody, GirthsMatchThatShapesTemplate) {
  ShapeParams shape;
  shape.stature = 1.68;
  shape.chest_girth = 1.1;
  shape.waist_girth = 1.15;
  shape.hip_girth = 1.08;
  shape.thigh_girth = 1.15;
  shape.calf_girth = 1.05;
  shape.upper_arm_girth = 0.92;
  shape.forearm_girth = 0.95;
  shape.shoulder_width = 1.05;
  shape.head_size = 0.95;
  shape.foot_length = 1.05;
  // Girths change the blends between primitives more than lengths do (thigh against trunk,
  // waist against arms), hence a looser bound than for lengths.
  ExpectReshapedLikeTemplate(shape, 3.0, 8.0);
}

TEST(ReshapeBody, JacobianAgreesWithCentralDifferences) {
  const BodyModel& base = DefaultTemplate();
  Result<BodyReshaper> reshaper = BodyReshaper::Create(base, ShapeParams());
  ASSERT_TRUE(reshaper.ok()) << reshaper.status().ToString();
  std::mt19937 rng(7);
  // Away from the base shape, so that every term (rotation, ratios) is exercised.
  const ShapeParams shape = RandomShape(&rng, 0.2);
  const auto t0 = Clock::now();
  Result<Eigen::MatrixXd> jac = reshaper->Jacobian(shape);
  const double ms = Millis(t0, Clock::now());
  ASSERT_TRUE(jac.ok()) << jac.status().ToString();
  ASSERT_EQ(jac->rows(), 3 * base.rest_mesh.num_vertices());
  ASSERT_EQ(jac->cols(), kShapeVectorSize);
  std::printf("Jacobian (%d x %d): %.2f ms\n", static_cast<int>(jac->rows()),
              static_cast<int>(jac->cols()), ms);
  const std::vector<double> x = shape.ToVector();
  // Step 1e-5: truncation h^2 f''' ~ 1e-10 m, rounding 1e-16 * 2 m / h ~ 2e-11 m; 1e-7 m per
  // unit of shape leaves a wide margin and is far below any real term (~0.01-1 m).
  const double h = 1e-5;
  double worst = 0;
  for (int k = 0; k < kShapeVectorSize; ++k) {
    std::vector<double> lo = x, hi = x;
    lo[k] -= h;
    hi[k] += h;
    Result<Points3> vlo = reshaper->RestVertices(ShapeParams::FromVector(lo).value());
    Result<Points3> vhi = reshaper->RestVertices(ShapeParams::FromVector(hi).value());
    ASSERT_TRUE(vlo.ok() && vhi.ok());
    const Points3 fd = (*vhi - *vlo) / (2 * h);
    for (int v = 0; v < fd.rows(); ++v) {
      for (int c = 0; c < 3; ++c)
        worst = std::max(worst, std::abs(fd(v, c) - (*jac)(3 * v + c, k)));
    }
    EXPECT_GT(jac->col(k).norm(), 1e-3) << ShapeParams::Names()[k] << " moves nothing";
  }
  std::printf("Jacobian vs central differences: max abs difference %.3g m\n", worst);
  EXPECT_LT(worst, 1e-7);

  // Evaluate gives the same vertices as RestVertices, and the timing of the optimiser's call.
  Points3 v;
  Eigen::MatrixXd j;
  ASSERT_TRUE(reshaper->Evaluate(shape, &v, &j).ok());
  EXPECT_LT((v - reshaper->RestVertices(shape).value()).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((j - *jac).cwiseAbs().maxCoeff(), 1e-15);
  const int reps = 50;
  const auto t1 = Clock::now();
  for (int r = 0; r < reps; ++r) ASSERT_TRUE(reshaper->RestVertices(shape).ok());
  const double per = Millis(t1, Clock::now()) / reps;
  std::printf("BodyReshaper::RestVertices (%d vertices): %.3f ms per call\n",
              base.rest_mesh.num_vertices(), per);
  // The aim is < 5 ms; only a gross regression fails here, on a shared machine.
  EXPECT_LT(per, 50.0);
}

TEST(ReshapeBody, RejectsAMismatchedBaseAndInvalidShapes) {
  const BodyModel& base = DefaultTemplate();
  ShapeParams wrong;
  wrong.stature = 1.6;
  testing::ExpectError(ReshapeBody(base, wrong, ShapeParams()).status(),
                       {"pelvis", "canonical skeleton"}, "base of another shape");
  ShapeParams bad;
  bad.thigh_girth = 3.0;
  testing::ExpectError(ReshapeBody(base, ShapeParams(), bad).status(), {"thigh_girth"},
                       "invalid shape");
  BodyModel other = base;
  other.skeleton.mutable_joint(3).name = "collar";
  testing::ExpectError(BodyReshaper::Create(other, ShapeParams()).status(), {"collar", "neck"},
                       "renamed joint");
}

TEST(JointRegressor, ReproducesHeldOutShapesJoints) {
  const BodyModel& base = DefaultTemplate();
  const JointRegressor& reg = DefaultRegressor();
  ASSERT_TRUE(reg.Validate().ok()) << reg.Validate().ToString();
  ASSERT_EQ(static_cast<int>(reg.joint_names.size()), base.skeleton.num_joints());
  // Sparse: at most vertices_per_joint from each of the two bones that meet at the joint.
  double max_abs_sum = 0, max_norm = 0;
  for (int r = 0; r < reg.weights.rows(); ++r) {
    EXPECT_LE(reg.weights.row(r).nonZeros(), 2 * JointRegressorOptions().vertices_per_joint);
    double abs_sum = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(reg.weights, r); it; ++it) {
      abs_sum += std::abs(it.value());
    }
    max_abs_sum = std::max(max_abs_sum, abs_sum);
    max_norm = std::max(max_norm, reg.weights.row(r).norm());
  }
  std::printf("regressor: %d weights of %d x %d, largest per joint: sum |w| %.2f, |w| %.2f\n",
              static_cast<int>(reg.weights.nonZeros()), static_cast<int>(reg.weights.rows()),
              static_cast<int>(reg.weights.cols()), max_abs_sum, max_norm);
  // Bounded amplification of surface noise: independent per-vertex noise of s metres moves a
  // joint by |w| s, a smooth displacement d by about d (the weights are affine). The hips, deep
  // under the buttocks, need the largest weights (sum |w| ~ 9, |w| ~ 0.5 at the defaults).
  EXPECT_LT(max_norm, 1.0);
  EXPECT_LT(max_abs_sum, 15.0);

  Result<BodyReshaper> reshaper = BodyReshaper::Create(base, ShapeParams());
  ASSERT_TRUE(reshaper.ok());
  std::mt19937 rng(12345);  // not the learning seed
  double sum = 0, worst = 0;
  int count = 0;
  for (int s = 0; s < 30; ++s) {
    const ShapeParams shape = RandomShape(&rng, 0.25);
    const Points3 joints = reg.Apply(reshaper->RestVertices(shape).value());
    const Points3 truth = MakeCanonicalSkeleton(shape).RestPositions();
    for (int j = 0; j < joints.rows(); ++j) {
      const double e = (joints.row(j) - truth.row(j)).norm();
      sum += e;
      worst = std::max(worst, e);
      ++count;
    }
  }
  std::printf("regressed joints of held-out shapes: mean %.3f mm, max %.3f mm\n", 1e3 * sum / count,
              1e3 * worst);
  // The reshaped surface is nearly linear in the shape over +-25%; the residual is the
  // curvature of that map and the ridge's pull.
  EXPECT_LT(sum / count, 3e-4);
  EXPECT_LT(worst, 2e-3);

  // Affine weights: a rigid translation of the surface translates every joint with it.
  const Points3 v = base.rest_mesh.V;
  const Vec3 shift(0.3, -0.2, 0.1);
  const Points3 moved = v.rowwise() + shift.transpose();
  EXPECT_LT(((reg.Apply(moved) - reg.Apply(v)).rowwise() - shift.transpose()).norm(), 1e-12);
}

TEST(JointRegressor, PersonalisedBodyFollowsTheSurface) {
  const BodyModel& base = DefaultTemplate();
  const JointRegressor& reg = DefaultRegressor();
  ShapeParams shape;
  shape.stature = 1.62;
  shape.torso_length = 1.05;
  shape.forearm_length = 0.95;
  shape.thigh_girth = 1.1;
  Result<Points3> rest = ReshapedRestVertices(base, ShapeParams(), shape);
  ASSERT_TRUE(rest.ok());
  Result<BodyModel> body = PersonalisedBody(base, *rest, reg);
  ASSERT_TRUE(body.ok()) << body.status().ToString();
  const Skeleton canonical = MakeCanonicalSkeleton(shape);
  // Joints: the regressor's accuracy on reshaped surfaces (see above).
  double worst = 0;
  for (int j = 0; j < canonical.num_joints(); ++j) {
    worst = std::max(worst, (body->skeleton.RestPosition(j) - canonical.RestPosition(j)).norm());
    EXPECT_EQ(body->skeleton.joint(j).type, base.skeleton.joint(j).type);
    EXPECT_EQ(body->skeleton.joint(j).lower, base.skeleton.joint(j).lower);
    EXPECT_EQ(body->skeleton.joint(j).axes.size(), base.skeleton.joint(j).axes.size());
  }
  EXPECT_LT(worst, 2e-3);
  // Sites lie on the surface's ends and move with it, so they land on the canonical sites of the
  // shape within the reshaping's local departure from the template of that shape (~1 mm).
  double worst_site = 0;
  for (int s = 0; s < static_cast<int>(canonical.sites().size()); ++s) {
    worst_site = std::max(
        worst_site, (body->skeleton.SiteRestPosition(s) - canonical.SiteRestPosition(s)).norm());
  }
  std::printf("personalised body: worst joint %.2f mm, worst site %.2f mm\n", 1e3 * worst,
              1e3 * worst_site);
  EXPECT_LT(worst_site, 3e-3);
  // The rest pose of the personalised body is its rest surface.
  EXPECT_LT((body->PosedVertices(body->RestPose()) - *rest).cwiseAbs().maxCoeff(), 1e-12);

  // A displacement field moves joints and sites: translating the surface translates them.
  const Vec3 shift(0.05, 0.02, -0.01);
  const Points3 moved = rest->rowwise() + shift.transpose();
  Result<BodyModel> shifted = PersonalisedBody(base, moved, reg);
  ASSERT_TRUE(shifted.ok());
  EXPECT_LT(((shifted->skeleton.RestPositions() - body->skeleton.RestPositions()).rowwise() -
             shift.transpose())
                .norm(),
            1e-12);
  for (int s = 0; s < static_cast<int>(canonical.sites().size()); ++s) {
    EXPECT_LT(
        (shifted->skeleton.SiteRestPosition(s) - body->skeleton.SiteRestPosition(s) - shift).norm(),
        1e-12);
  }

  testing::ExpectError(PersonalisedBody(base, rest->topRows(10), reg).status(),
                       {"10 rest vertices"}, "wrong vertex count");
}

// A flat square grid of n by n vertices with jittered interior vertices.
TriMesh JitteredGrid(int n, double jitter, std::mt19937* rng) {
  std::uniform_real_distribution<double> u(-jitter, jitter);
  TriMesh m;
  m.V.resize(n * n, 3);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const bool interior = i > 0 && j > 0 && i < n - 1 && j < n - 1;
      m.V.row(i * n + j) << i + (interior ? u(*rng) : 0), j + (interior ? u(*rng) : 0), 0;
    }
  }
  m.F.resize(2 * (n - 1) * (n - 1), 3);
  int f = 0;
  for (int i = 0; i + 1 < n; ++i) {
    for (int j = 0; j + 1 < n; ++j) {
      const int a = i * n + j, b = (i + 1) * n + j, c = (i + 1) * n + j + 1, d = i * n + j + 1;
      m.F.row(f++) << a, b, c;
      m.F.row(f++) << a, c, d;
    }
  }
  return m;
}

TEST(MeshLaplacian, SymmetricWithConstantsInTheKernel) {
  const TriMesh& mesh = DefaultTemplate().rest_mesh;
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  Eigen::VectorXd x(mesh.num_vertices());
  for (int i = 0; i < x.size(); ++i) x[i] = g(rng);
  for (LaplacianKind kind :
       {LaplacianKind::kUniform, LaplacianKind::kCotangent, LaplacianKind::kClampedCotangent}) {
    const Eigen::SparseMatrix<double> L = MeshLaplacian(mesh, kind);
    const Eigen::SparseMatrix<double> Lt = L.transpose();
    EXPECT_LT((L - Lt).norm(), 1e-12 * L.norm()) << LaplacianKindName(kind);
    EXPECT_LT((L * Eigen::VectorXd::Ones(mesh.num_vertices())).cwiseAbs().maxCoeff(), 1e-9)
        << LaplacianKindName(kind);
    EXPECT_GT(x.dot(L * x), 0) << LaplacianKindName(kind);
    const Eigen::SparseMatrix<double> N = NormalizedMeshLaplacian(mesh, kind);
    EXPECT_LT((N * Eigen::VectorXd::Ones(mesh.num_vertices())).cwiseAbs().maxCoeff(), 1e-12);
  }
  // Uniform: the diagonal is each vertex's valence.
  const Eigen::SparseMatrix<double> U = MeshLaplacian(mesh, LaplacianKind::kUniform);
  EXPECT_NEAR(U.diagonal().mean(), 6.0, 0.05);  // a closed genus-0 mesh: 6 - 12 / #V
}

TEST(MeshLaplacian, CotangentHasLinearPrecisionUniformDoesNot) {
  std::mt19937 rng(5);
  const int n = 9;
  const TriMesh grid = JitteredGrid(n, 0.25, &rng);
  Eigen::VectorXd f(grid.num_vertices());
  for (int v = 0; v < f.size(); ++v) f[v] = 0.7 * grid.V(v, 0) - 1.3 * grid.V(v, 1) + 2.0;
  auto interior_max = [&](const Eigen::VectorXd& y) {
    double m = 0;
    for (int i = 1; i + 1 < n; ++i) {
      for (int j = 1; j + 1 < n; ++j) m = std::max(m, std::abs(y[i * n + j]));
    }
    return m;
  };
  // The cotangent Laplacian of a linear function vanishes at interior vertices of any flat
  // triangulation (rounding ~1e-15); the uniform one only on a regular grid, and the jitter of a
  // quarter cell leaves ~0.1 in the units of f.
  EXPECT_LT(interior_max(MeshLaplacian(grid, LaplacianKind::kCotangent) * f), 1e-12);
  EXPECT_GT(interior_max(MeshLaplacian(grid, LaplacianKind::kUniform) * f), 1e-2);
}

TEST(SmoothDisplacementField, InterpolatesTargetsAndIsSmooth) {
  const TriMesh& mesh = DefaultTemplate().rest_mesh;
  const int nv = mesh.num_vertices();
  // A smooth field of 1 cm amplitude and ~1 m wavelength.
  auto smooth = [](const Vec3& p) {
    return Vec3(0.01 * std::sin(3 * p.z()), 0.01 * std::cos(4 * p.x()),
                0.01 * std::sin(2 * p.y() + p.z()));
  };
  Points3 truth(nv, 3);
  for (int v = 0; v < nv; ++v) truth.row(v) = smooth(mesh.V.row(v)).transpose();

  // A constant field is reproduced exactly from a few targets.
  Eigen::VectorXd sparse_w = Eigen::VectorXd::Zero(nv);
  for (int v = 0; v < nv; v += 97) sparse_w[v] = 1.0;
  const Points3 constant = Points3::Constant(nv, 3, 0.02);
  Result<Points3> c = SmoothDisplacementField(mesh, constant, sparse_w, 1.0);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_LT((*c - constant).cwiseAbs().maxCoeff(), 1e-9);

  // Targets at one vertex in ten: interpolated where given, and the smooth field between.
  Eigen::VectorXd w = Eigen::VectorXd::Zero(nv);
  for (int v = 0; v < nv; v += 10) w[v] = 1.0;
  const auto t0 = Clock::now();
  Result<DisplacementFieldSolver> solver = DisplacementFieldSolver::Create(mesh, w, 1e-3);
  const double factor_ms = Millis(t0, Clock::now());
  ASSERT_TRUE(solver.ok()) << solver.status().ToString();
  const auto t1 = Clock::now();
  Result<Points3> d = solver->Solve(truth);
  const double solve_ms = Millis(t1, Clock::now());
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  // The reference: each vertex takes the target of the nearest vertex that has one.
  double at_targets = 0, between = 0, between_mean = 0, nearest_mean = 0;
  int num_between = 0;
  for (int v = 0; v < nv; ++v) {
    const double e = (d->row(v) - truth.row(v)).norm();
    if (w[v] > 0) {
      at_targets = std::max(at_targets, e);
      continue;
    }
    between = std::max(between, e);
    between_mean += e;
    ++num_between;
    double best = 1e9;
    int nearest = -1;
    for (int u = 0; u < nv; u += 10) {
      const double dist = (mesh.V.row(u) - mesh.V.row(v)).squaredNorm();
      if (dist < best) {
        best = dist;
        nearest = u;
      }
    }
    nearest_mean += (truth.row(nearest) - truth.row(v)).norm();
  }
  between_mean /= num_between;
  nearest_mean /= num_between;
  std::printf(
      "displacement field (%d vertices): factorise %.1f ms, solve %.2f ms; error at "
      "targets max %.4f mm, between mean %.4f mm max %.3f mm (nearest target: mean "
      "%.4f mm)\n",
      nv, factor_ms, solve_ms, 1e3 * at_targets, 1e3 * between_mean, 1e3 * between,
      1e3 * nearest_mean);
  // 1 cm amplitude. The field meets its targets within 0.1 mm. Between them it is a smooth
  // interpolant, several times closer to the truth than the nearest target's value; its worst
  // case (~1.2 mm) is on thin, strongly curved parts (fingers, toes), where a function smooth in
  // space is not harmonic on the surface.
  EXPECT_LT(at_targets, 1e-4);
  EXPECT_LT(between_mean, 0.25 * nearest_mean);
  EXPECT_LT(between, 2.5e-3);

  // Noisy targets everywhere: the smoothing removes most of the noise.
  std::mt19937 rng(9);
  std::normal_distribution<double> g(0.0, 0.003);
  Points3 noisy = truth;
  for (int v = 0; v < nv; ++v) noisy.row(v) += Eigen::RowVector3d(g(rng), g(rng), g(rng));
  Result<Points3> s = SmoothDisplacementField(mesh, noisy, Eigen::VectorXd::Ones(nv), 10.0);
  ASSERT_TRUE(s.ok());
  const double noise_rms = std::sqrt((noisy - truth).squaredNorm() / nv);
  const double fit_rms = std::sqrt((*s - truth).squaredNorm() / nv);
  const Eigen::SparseMatrix<double> N =
      NormalizedMeshLaplacian(mesh, LaplacianKind::kClampedCotangent);
  const double rough_noisy = (N * Eigen::MatrixXd(noisy)).norm();
  const double rough_fit = (N * Eigen::MatrixXd(*s)).norm();
  std::printf("noisy targets: rms error %.3f mm -> %.3f mm, roughness %.4f -> %.4f\n",
              1e3 * noise_rms, 1e3 * fit_rms, rough_noisy, rough_fit);
  EXPECT_LT(fit_rms, 0.3 * noise_rms);
  EXPECT_LT(rough_fit, 0.1 * rough_noisy);
}

TEST(SmoothDisplacementField, RejectsBadInput) {
  const TriMesh& mesh = DefaultTemplate().rest_mesh;
  const int nv = mesh.num_vertices();
  const Points3 t = Points3::Zero(nv, 3);
  testing::ExpectError(
      SmoothDisplacementField(mesh, t, Eigen::VectorXd::Ones(nv - 1), 1.0).status(),
      {"target weights"}, "wrong weight count");
  Eigen::VectorXd neg = Eigen::VectorXd::Ones(nv);
  neg[5] = -1;
  testing::ExpectError(SmoothDisplacementField(mesh, t, neg, 1.0).status(), {"vertex 5"},
                       "negative weight");
  testing::ExpectError(SmoothDisplacementField(mesh, t, Eigen::VectorXd::Ones(nv), -1.0).status(),
                       {"smoothness"}, "negative smoothness");
  // Two separate triangles, targets on the first only: the second is undetermined.
  TriMesh two;
  two.V.resize(6, 3);
  two.V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 0, 0, 6, 0, 0, 5, 1, 0;
  two.F.resize(2, 3);
  two.F << 0, 1, 2, 3, 4, 5;
  Eigen::VectorXd w(6);
  w << 1, 1, 1, 0, 0, 0;
  testing::ExpectError(SmoothDisplacementField(two, Points3::Zero(6, 3), w, 1.0).status(),
                       {"vertex 3"}, "component without targets");
}

}  // namespace
}  // namespace mocap
