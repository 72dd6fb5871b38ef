#include "recon/fit/pose_refine.h"
#include "tests/support/random_pose.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <ctime>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "model/body_template.h"
#include "model/kinematics.h"
#include "recon/camera/rig.h"
#include "recon/hull/visual_hull.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/raycast/ray_caster.h"
#include "tests/support/expect_error.h"

namespace mocap {
namespace {

using testing::ExpectError;

// Stride of the mask boundary pixels used as silhouette rays: at 512 x 512 a view's outline is
// about 1,500 pixels, so every 4th gives ~400 rays a view.
constexpr int kBoundaryStride = 4;

// The synthetic frame: the template body in a known pose seen by a ring of 8 cameras of
// 512 x 512 pixels (a pixel is ~1.4 cm at the body), its masks, boundary rays and its visual
// hull carved at 1 cm.
struct Scene {
  BodyModel body;
  Eigen::VectorXd truth;
  std::vector<Camera> cameras;
  std::vector<cv::Mat> masks;
  TriMesh hull;
  std::unique_ptr<RayCaster> hull_caster;
  std::vector<SilhouetteRays> silhouettes;
  bool ok = false;
};

// A walking-and-reaching pose, turned 25 degrees, well inside the joint limits.
Eigen::VectorXd TruthPose(const Skeleton& sk) { return testing::WalkingReachingPose(sk); }

Status BuildData(const std::vector<Camera>& cameras, const TriMesh& posed, Scene* s) {
  s->masks.clear();
  s->silhouettes.clear();
  for (const Camera& c : cameras) {
    s->masks.push_back(RasteriseSilhouette(c, posed));
    s->silhouettes.push_back({c, MaskBoundaryPixels(s->masks.back(), kBoundaryStride)});
  }
  VisualHullOptions ho;
  ho.working_volume = Eigen::AlignedBox3d(Vec3(-1, -1, 0), Vec3(1, 1, 2.2));
  ho.voxel_size = 0.01;
  ho.top_block_cells = 16;
  MOCAP_ASSIGN_OR_RETURN(HullResult hull, ComputeVisualHull(cameras, s->masks, ho));
  s->hull = std::move(hull.mesh);
  MOCAP_ASSIGN_OR_RETURN(s->hull_caster, RayCaster::Create(s->hull));
  return Status::Ok();
}

const Scene& GetScene() {
  static const Scene* scene = [] {
    auto* s = new Scene;
    auto body = MakeTemplateBody();
    if (!body.ok()) {
      ADD_FAILURE() << body.status().ToString();
      return s;
    }
    s->body = std::move(body).value();
    s->truth = TruthPose(s->body.skeleton);
    RingRigOptions ro;
    ro.width = ro.height = 512;
    ro.focal_length_px = 430.0 * 512 / 1024;  // the default field of view
    s->cameras = MakeRingRig(ro);
    const TriMesh posed = s->body.PosedMesh(s->truth);
    const Status st = BuildData(s->cameras, posed, s);
    if (!st.ok()) {
      ADD_FAILURE() << st.ToString();
      return s;
    }
    s->ok = true;
    return s;
  }();
  return *scene;
}

PoseFitData SceneData(const Scene& s) {
  PoseFitData d;
  d.hull = &s.hull;
  d.hull_caster = s.hull_caster.get();
  d.silhouettes = s.silhouettes;
  return d;
}

// The truth perturbed as a local refinement must undo: the root by 5 cm and 10 degrees (about
// a random axis), the limbs' main joints (shoulders, elbows, hips, knees) by 15 degrees on each
// axis and the other joints by 5 degrees, each with a random sign; clamped into the limits.
Eigen::VectorXd Perturb(const Skeleton& sk, const Eigen::VectorXd& truth, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> gauss;
  std::bernoulli_distribution coin;
  Eigen::VectorXd q = truth;
  const Vec3 t = Vec3(gauss(rng), gauss(rng), gauss(rng)).normalized() * 0.05;
  q.head<3>() += t;
  q.segment<3>(3) += Vec3(gauss(rng), gauss(rng), gauss(rng)).normalized() * Deg(10);
  for (int j = 1; j < sk.num_joints(); ++j) {
    const std::string& name = sk.joint(j).name;
    const bool limb =
        name.find("shoulder") != std::string::npos || name.find("elbow") != std::string::npos ||
        name.find("hip") != std::string::npos || name.find("knee") != std::string::npos;
    for (int k = 0; k < sk.dof_count(j); ++k) {
      q[sk.dof_offset(j) + k] += (coin(rng) ? 1 : -1) * Deg(limb ? 15 : 5);
    }
  }
  return sk.Clamp(q);
}

// CPU time of the process (all threads), seconds: on a shared machine a steadier measure of the
// work than the wall clock.
double ProcessCpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct JointError {
  double mean = 0;
  double max = 0;
};

JointError JointErrors(const Skeleton& sk, const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  const Points3 pa = ForwardKinematics(sk, a).JointPositions();
  const Points3 pb = ForwardKinematics(sk, b).JointPositions();
  const Eigen::VectorXd d = (pa - pb).rowwise().norm();
  return {d.mean(), d.maxCoeff()};
}

TEST(MaskBoundaryPixels, FindsTheOutlineAndSkipsTheImageBorder) {
  cv::Mat mask = cv::Mat::zeros(20, 30, CV_8UC1);
  mask(cv::Rect(5, 4, 10, 6)).setTo(255);  // x 5..14, y 4..9
  const auto all = MaskBoundaryPixels(mask, 1);
  // The outline of a 10 x 6 rectangle: 2 * (10 + 6) - 4 pixels.
  ASSERT_EQ(all.size(), 28u);
  for (const Eigen::Vector2d& p : all) {
    const bool on_edge = p.x() == 5 || p.x() == 14 || p.y() == 4 || p.y() == 9;
    EXPECT_TRUE(on_edge) << p.transpose();
  }
  EXPECT_EQ(MaskBoundaryPixels(mask, 2).size(), 14u);
  EXPECT_EQ(MaskBoundaryPixels(mask, 0).size(), 28u);  // stride < 1 counts as 1
  // A rectangle touching the left border: no outline along the border.
  cv::Mat edge = cv::Mat::zeros(20, 30, CV_8UC1);
  edge(cv::Rect(0, 4, 10, 6)).setTo(1);
  const auto e = MaskBoundaryPixels(edge, 1);
  EXPECT_EQ(e.size(), 2u * 10 + 6 - 2);  // top, bottom and right edges
  for (const Eigen::Vector2d& p : e) EXPECT_FALSE(p.x() == 0 && p.y() > 4 && p.y() < 9);
  EXPECT_TRUE(MaskBoundaryPixels(cv::Mat(), 1).empty());
}

TEST(PoseRefineOptions, ValidateNamesTheField) {
  EXPECT_TRUE(PoseRefineOptions().Validate().ok());
  PoseRefineOptions o;
  o.outer_iterations = 0;
  ExpectError(o.Validate(), {"outer_iterations"}, "zero passes");
  o = PoseRefineOptions();
  o.silhouette_weight = -1;
  ExpectError(o.Validate(), {"silhouette_weight"}, "negative weight");
  o = PoseRefineOptions();
  o.max_correspondence_distance = 0;
  ExpectError(o.Validate(), {"max_correspondence_distance"}, "zero distance");
  o = PoseRefineOptions();
  o.contour_cosine = 1.5;
  ExpectError(o.Validate(), {"contour_cosine"}, "cosine above 1");
  o = PoseRefineOptions();
  o.threads = -2;
  ExpectError(o.Validate(), {"threads"}, "negative threads");
}

// Full refinement from perturbed poses. Tolerance: mean joint error below 15 mm and the worst
// joint below 40 mm. The data are a 1 cm hull and masks whose pixels cover ~1.4 cm at the body;
// the hull is larger than the body in its concavities (a systematic bias of ~1 cm), so joint
// centres are determined to about a centimetre, and twist about a limb's own axis is weakly
// observed (it moves joint centres little). The perturbation starts from a mean error above
// 40 mm, so that the test measures the refinement, not the start.
TEST(RefinePose, RecoversPerturbedPoses) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const PoseFitData data = SceneData(s);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  for (uint32_t seed : {1u, 2u, 3u}) {
    const Eigen::VectorXd q0 = Perturb(s.body.skeleton, s.truth, seed);
    const JointError before = JointErrors(s.body.skeleton, q0, s.truth);
    ASSERT_GT(before.mean, 0.04) << "seed " << seed << ": the perturbation is too small to test";
    auto r = (*refiner)->Refine(q0, data, PoseRefineOptions());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const JointError after = JointErrors(s.body.skeleton, r->q, s.truth);
    std::printf(
        "seed %u: joints mean %.1f -> %.1f mm (max %.1f -> %.1f), cost %.3g -> %.3g, rms m2h "
        "%.1f h2m %.1f sil %.1f mm, %d passes, %d LM iterations, %.0f ms (correspondences %.0f, "
        "solver %.0f)\n",
        seed, 1e3 * before.mean, 1e3 * after.mean, 1e3 * before.max, 1e3 * after.max,
        r->initial_cost, r->final_cost, 1e3 * r->model_to_hull_rms, 1e3 * r->hull_to_model_rms,
        1e3 * r->silhouette_rms, r->iterations, r->solver_iterations, 1e3 * r->seconds,
        1e3 * r->correspondence_seconds, 1e3 * r->solver_seconds);
    EXPECT_LT(after.mean, 0.015) << "seed " << seed;
    EXPECT_LT(after.max, 0.040) << "seed " << seed;
    EXPECT_LT(r->final_cost, r->initial_cost) << "seed " << seed;
    EXPECT_GT(r->final_residuals.model_to_hull_pairs, 0);
    EXPECT_GT(r->final_residuals.hull_to_model_pairs, 0);
    EXPECT_GT(r->final_residuals.silhouette_pairs, 0);
  }
}

// Prepared geometry (the hull's normals, the boundary pixels' rays, found once for a frame)
// gives the same refinement as data without it; geometry prepared for other data is an error,
// not a refinement against the wrong rays.
TEST(RefinePose, PreparedGeometryGivesTheSameResultAndMustMatchItsData) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const PoseFitData plain = SceneData(s);
  PoseFitData prepared = plain;
  prepared.geometry = PrepareFitGeometry(prepared);
  const Eigen::VectorXd q0 = Perturb(s.body.skeleton, s.truth, 4);
  PoseRefineOptions o;
  o.outer_iterations = 2;
  auto a = RefinePose(s.body, q0, plain, o);
  auto b = RefinePose(s.body, q0, prepared, o);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(a->q, b->q);
  EXPECT_EQ(a->final_cost, b->final_cost);
  // Other boundary pixels in one view (as many as before), fewer views, another hull.
  PoseFitData moved = prepared;
  for (Eigen::Vector2d& px : moved.silhouettes[2].boundary_pixels) px.x() += 1;
  ExpectError(RefinePose(s.body, q0, moved, o).status(), {"geometry", "view 2"},
              "geometry of other boundary pixels");
  PoseFitData fewer = prepared;
  fewer.silhouettes.pop_back();
  ExpectError(RefinePose(s.body, q0, fewer, o).status(), {"geometry", "views"},
              "geometry of more views");
  const TriMesh other_hull = s.hull;
  PoseFitData other = prepared;
  other.hull = &other_hull;
  ExpectError(RefinePose(s.body, q0, other, o).status(), {"geometry", "hull"},
              "geometry of another hull");
}

// The tracker's use: a small change from the previous frame, few passes. Reports the time; the
// check is on accuracy (timings on a shared 2-core machine are reported, not asserted).
TEST(RefinePose, TrackingStepIsFastAndAccurate) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const PoseFitData data = SceneData(s);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  // A frame-to-frame change: 2 cm, and a third of the perturbation above on the joints.
  Eigen::VectorXd q0 = s.truth + (Perturb(s.body.skeleton, s.truth, 7) - s.truth) / 3.0;
  q0 = s.body.skeleton.Clamp(q0);
  // The tracker's sampling: every 6th model vertex, every 48th hull vertex, every 2nd of the
  // boundary pixels (~1,000 + 1,700 + 1,600 pairs).
  PoseFitData sparse = data;
  for (SilhouetteRays& view : sparse.silhouettes) {
    std::vector<Eigen::Vector2d> kept;
    for (size_t i = 0; i < view.boundary_pixels.size(); i += 2) {
      kept.push_back(view.boundary_pixels[i]);
    }
    view.boundary_pixels = std::move(kept);
  }
  PoseRefineOptions o;
  o.outer_iterations = 3;
  o.solver_iterations = 6;
  o.model_vertex_stride = 6;
  o.hull_vertex_stride = 48;
  const JointError before = JointErrors(s.body.skeleton, q0, s.truth);
  for (int threads : {0, 1}) {
    o.threads = threads;
    double best_ms = 1e9, best_cpu_ms = 1e9;
    PoseRefineResult last;
    for (int rep = 0; rep < 3; ++rep) {
      const double cpu0 = ProcessCpuSeconds();
      auto r = (*refiner)->Refine(q0, sparse, o);
      const double cpu = ProcessCpuSeconds() - cpu0;
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      best_ms = std::min(best_ms, 1e3 * r->seconds);
      best_cpu_ms = std::min(best_cpu_ms, 1e3 * cpu);
      last = *r;
    }
    const JointError after = JointErrors(s.body.skeleton, last.q, s.truth);
    std::printf(
        "tracking step, threads %d (%d model vertices, %d hull vertices, %d pairs): joints mean "
        "%.1f -> %.1f mm, %d passes, %d LM iterations, best of 3: %.1f ms wall, %.1f ms cpu "
        "(last: correspondences %.1f, solver %.1f ms wall)\n",
        threads, s.body.rest_mesh.num_vertices(), s.hull.num_vertices(),
        last.final_residuals.model_to_hull_pairs + last.final_residuals.hull_to_model_pairs +
            last.final_residuals.silhouette_pairs,
        1e3 * before.mean, 1e3 * after.mean, last.iterations, last.solver_iterations, best_ms,
        best_cpu_ms, 1e3 * last.correspondence_seconds, 1e3 * last.solver_seconds);
    EXPECT_LT(after.mean, 0.015) << "threads " << threads;
  }
}

// Without the final correspondence search: the same pose, one search less, and residual figures
// from the last pass's correspondences at the result, close to those found there.
TEST(RefinePose, WithoutTheFinalSearchGivesTheSamePose) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const PoseFitData data = SceneData(s);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  const Eigen::VectorXd q0 =
      s.body.skeleton.Clamp(s.truth + (Perturb(s.body.skeleton, s.truth, 7) - s.truth) / 3.0);
  PoseRefineOptions o;
  o.outer_iterations = 2;
  o.threads = 1;
  auto full = (*refiner)->Refine(q0, data, o);
  o.final_search = false;
  auto spared = (*refiner)->Refine(q0, data, o);
  ASSERT_TRUE(full.ok()) << full.status().ToString();
  ASSERT_TRUE(spared.ok()) << spared.status().ToString();
  EXPECT_EQ(spared->q, full->q);
  EXPECT_EQ(spared->iterations, full->iterations);
  std::printf(
      "final search: correspondences %.1f ms with it, %.1f ms without; model-to-hull rms %.2f / "
      "%.2f mm, silhouette rms %.2f / %.2f mm\n",
      1e3 * full->correspondence_seconds, 1e3 * spared->correspondence_seconds,
      1e3 * full->model_to_hull_rms, 1e3 * spared->model_to_hull_rms, 1e3 * full->silhouette_rms,
      1e3 * spared->silhouette_rms);
  // One search fewer: the final one, after the last pass.
  EXPECT_EQ(full->correspondence_searches, full->iterations + 1);
  EXPECT_EQ(spared->correspondence_searches, full->correspondence_searches - 1);
  EXPECT_GT(spared->final_residuals.model_to_hull_pairs, 0);
  EXPECT_GT(spared->final_residuals.silhouette_pairs, 0);
  // The last pass's pairs, found before its step, at the result: a little above the figures of
  // pairs found there (measured 30-35% above after this step of 2 cm), never below half.
  for (const auto& [a, b] : {std::pair{spared->model_to_hull_rms, full->model_to_hull_rms},
                             std::pair{spared->hull_to_model_rms, full->hull_to_model_rms},
                             std::pair{spared->silhouette_rms, full->silhouette_rms}}) {
    EXPECT_GT(a, 0.5 * b);
    EXPECT_LT(a, 1.6 * b);
  }
}

// Each data term alone, from the same perturbed pose, lowers its own residual: the final RMS
// (correspondences found at the final pose) is below 60% of the initial one, and the joints get
// closer to the truth. 60% is loose on purpose: a single term with its gaps (the hull's
// concavities, silhouettes' depth ambiguity) does not pin every dof.
TEST(RefinePose, EachTermAloneReducesItsOwnResidual) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Eigen::VectorXd q0 = Perturb(s.body.skeleton, s.truth, 11);
  const JointError before = JointErrors(s.body.skeleton, q0, s.truth);
  struct Case {
    const char* name;
    double m2h, h2m, sil;
  };
  for (const Case& c : {Case{"model to hull", 1, 0, 0}, Case{"hull to model", 0, 1, 0},
                        Case{"silhouette", 0, 0, 1}}) {
    PoseFitData data = SceneData(s);
    if (c.sil == 0) data.silhouettes.clear();
    if (c.m2h == 0 && c.h2m == 0) {
      data.hull = nullptr;
      data.hull_caster = nullptr;
    }
    PoseRefineOptions o;
    o.model_to_hull_weight = c.m2h;
    o.hull_to_model_weight = c.h2m;
    o.silhouette_weight = c.sil;
    auto r = RefinePose(s.body, q0, data, o);
    ASSERT_TRUE(r.ok()) << c.name << ": " << r.status().ToString();
    double rms0 = 0, rms1 = 0;
    int pairs1 = 0;
    if (c.m2h > 0) {
      rms0 = r->initial_residuals.model_to_hull_rms, rms1 = r->final_residuals.model_to_hull_rms;
      pairs1 = r->final_residuals.model_to_hull_pairs;
      EXPECT_EQ(r->final_residuals.hull_to_model_pairs, 0) << c.name;
    } else if (c.h2m > 0) {
      rms0 = r->initial_residuals.hull_to_model_rms, rms1 = r->final_residuals.hull_to_model_rms;
      pairs1 = r->final_residuals.hull_to_model_pairs;
      EXPECT_EQ(r->final_residuals.model_to_hull_pairs, 0) << c.name;
    } else {
      rms0 = r->initial_residuals.silhouette_rms, rms1 = r->final_residuals.silhouette_rms;
      pairs1 = r->final_residuals.silhouette_pairs;
    }
    const JointError after = JointErrors(s.body.skeleton, r->q, s.truth);
    std::printf("%s alone: rms %.1f -> %.1f mm (%d pairs), joints mean %.1f -> %.1f mm\n", c.name,
                1e3 * rms0, 1e3 * rms1, pairs1, 1e3 * before.mean, 1e3 * after.mean);
    EXPECT_GT(pairs1, 100) << c.name;
    EXPECT_LT(rms1, 0.6 * rms0) << c.name;
    EXPECT_LT(after.mean, before.mean) << c.name;
  }
}

// A closed box surface, edges of about `edge` metres, outward normals.
TriMesh GridBox(const Vec3& lo, const Vec3& hi, double edge) {
  TriMesh m;
  std::vector<Vec3> verts;
  std::vector<Eigen::Vector3i> faces;
  for (int axis = 0; axis < 3; ++axis) {
    for (int side = 0; side < 2; ++side) {
      const int u = (axis + 1) % 3, v = (axis + 2) % 3;
      const int nu = std::max(1, static_cast<int>(std::ceil((hi[u] - lo[u]) / edge)));
      const int nv = std::max(1, static_cast<int>(std::ceil((hi[v] - lo[v]) / edge)));
      const int base = static_cast<int>(verts.size());
      for (int j = 0; j <= nv; ++j) {
        for (int i = 0; i <= nu; ++i) {
          Vec3 p;
          p[axis] = side ? hi[axis] : lo[axis];
          p[u] = lo[u] + (hi[u] - lo[u]) * i / nu;
          p[v] = lo[v] + (hi[v] - lo[v]) * j / nv;
          verts.push_back(p);
        }
      }
      for (int j = 0; j < nv; ++j) {
        for (int i = 0; i < nu; ++i) {
          const int a = base + j * (nu + 1) + i, b = a + 1, c = a + nu + 1, d = c + 1;
          // (u, v, axis) is right-handed: counter-clockwise in (u, v) faces +axis.
          if (side) {
            faces.emplace_back(a, b, d);
            faces.emplace_back(a, d, c);
          } else {
            faces.emplace_back(a, d, b);
            faces.emplace_back(a, c, d);
          }
        }
      }
    }
  }
  m.V.resize(verts.size(), 3);
  for (size_t i = 0; i < verts.size(); ++i) m.V.row(i) = verts[i].transpose();
  m.F.resize(faces.size(), 3);
  for (size_t i = 0; i < faces.size(); ++i) m.F.row(i) = faces[i].transpose();
  return m;
}

TriMesh Merge(const TriMesh& a, const TriMesh& b) {
  TriMesh m;
  m.V.resize(a.num_vertices() + b.num_vertices(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.num_faces() + b.num_faces(), 3);
  m.F << a.F, (b.F.array() + a.num_vertices()).matrix();
  return m;
}

// A stray blob in the hull (a 40 cm box of hull surface, as left by a chair or a shadow the
// silhouettes kept): the result stays within the tolerance of RecoversPerturbedPoses. One blob
// is far from the body (beyond the correspondence distance); the other is 8 cm from the left
// hand, inside it, where only the robust loss and the normal test keep it from pulling.
TEST(RefinePose, IsRobustToAStrayBlobInTheHull) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Eigen::VectorXd q0 = Perturb(s.body.skeleton, s.truth, 5);
  const KinematicState st = ForwardKinematics(s.body.skeleton, s.truth);
  const Vec3 hand = st.JointPosition(s.body.skeleton.Find("left_wrist"));
  struct Case {
    const char* name;
    TriMesh blob;
  };
  const Vec3 far_lo(0.55, 0.45, 0.2);
  const Vec3 near_lo(hand.x() + 0.12, hand.y() - 0.2, hand.z() - 0.2);
  for (const Case& c : {Case{"far", GridBox(far_lo, far_lo + Vec3(0.4, 0.4, 0.4), 0.01)},
                        Case{"near", GridBox(near_lo, near_lo + Vec3(0.4, 0.4, 0.4), 0.01)}}) {
    // Whether the blob lies within the correspondence distance of the body.
    auto body_caster = RayCaster::Create(s.body.PosedMesh(s.truth));
    ASSERT_TRUE(body_caster.ok());
    int reachable = 0;
    for (int v = 0; v < c.blob.num_vertices(); ++v) {
      const double max_d = PoseRefineOptions().max_correspondence_distance;
      if ((*body_caster)->Closest(c.blob.V.row(v).transpose(), max_d).face >= 0) ++reachable;
    }
    if (std::string(c.name) == "far") {
      EXPECT_EQ(reachable, 0);
    } else {
      EXPECT_GT(reachable, 500) << "the near blob is out of reach: the case tests nothing";
    }
    const TriMesh hull = Merge(s.hull, c.blob);
    auto caster = RayCaster::Create(hull);
    ASSERT_TRUE(caster.ok()) << caster.status().ToString();
    PoseFitData data = SceneData(s);
    data.hull = &hull;
    data.hull_caster = caster->get();
    auto r = RefinePose(s.body, q0, data, PoseRefineOptions());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const JointError after = JointErrors(s.body.skeleton, r->q, s.truth);
    std::printf("%s blob (%d of its vertices within reach): joints mean %.1f mm, max %.1f mm\n",
                c.name, reachable, 1e3 * after.mean, 1e3 * after.max);
    EXPECT_LT(after.mean, 0.015) << c.name;
    EXPECT_LT(after.max, 0.040) << c.name;
  }
}

// Data of a knee bent backwards 25 degrees (beyond its -5 degree limit) and a start pose beyond
// the limit too: the result is inside every limit, with the knee on its bound (within 1e-6 rad,
// the solver's projection onto the bounds is exact up to rounding).
TEST(RefinePose, RespectsJointLimits) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  const int knee = sk.dof_offset(sk.Find("right_knee"));
  Eigen::VectorXd hyper = s.truth;
  hyper[knee] = Deg(-25);
  Scene data_scene;
  const Status st = BuildData(s.cameras, s.body.PosedMesh(hyper), &data_scene);
  ASSERT_TRUE(st.ok()) << st.ToString();
  Eigen::VectorXd q0 = hyper;
  q0[knee] = Deg(-40);
  PoseRefineOptions o;
  o.outer_iterations = 3;
  auto r = RefinePose(s.body, q0, SceneData(data_scene), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const Eigen::VectorXd lo = sk.LowerBounds(), hi = sk.UpperBounds();
  for (int d = 0; d < sk.num_dofs(); ++d) {
    EXPECT_GE(r->q[d], lo[d]) << sk.DofNames()[d];
    EXPECT_LE(r->q[d], hi[d]) << sk.DofNames()[d];
  }
  EXPECT_NEAR(r->q[knee], lo[knee], 1e-6);
}

// A body lying face down (root pitch 90 degrees, where the root's angles are singular), from
// silhouettes alone: the refinement solves the root's rotation as a rotation vector and still
// converges. Tolerance 20 mm mean: silhouettes alone leave more depth ambiguity than with the
// hull (the single-term case above reaches ~7 mm from a much larger start).
TEST(RefinePose, HandlesTheRootAnglesSingularity) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  Eigen::VectorXd truth = TruthPose(sk);
  truth[2] = 0.0;      // pelvis.tz: the pelvis stays at its rest height, 0.9 m
  truth[3] = Deg(40);  // yaw
  truth[4] = Deg(90);  // pitch: lying
  truth[5] = 0.0;      // roll
  const TriMesh posed = s.body.PosedMesh(truth);
  PoseFitData data;
  for (const Camera& c : s.cameras) {
    data.silhouettes.push_back(
        {c, MaskBoundaryPixels(RasteriseSilhouette(c, posed), kBoundaryStride)});
  }
  Eigen::VectorXd q0 = truth;
  q0.head<3>() += Vec3(0.03, -0.03, 0.03);
  q0[3] += Deg(6);
  q0[5] += Deg(-6);
  const JointError before = JointErrors(sk, q0, truth);
  auto r = RefinePose(s.body, q0, data, PoseRefineOptions());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const JointError after = JointErrors(sk, r->q, truth);
  std::printf("lying: joints mean %.1f -> %.1f mm (max %.1f)\n", 1e3 * before.mean,
              1e3 * after.mean, 1e3 * after.max);
  EXPECT_TRUE(r->q.allFinite());
  EXPECT_LT(after.mean, 0.020);
  EXPECT_LT(after.mean, 0.5 * before.mean);
}

// Fixed dofs keep their start values exactly; the others still fit.
TEST(RefinePose, HoldsFixedDofs) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  const Eigen::VectorXd q0 = Perturb(sk, s.truth, 13);
  PoseRefineOptions o;
  o.outer_iterations = 3;
  o.fixed_dofs.assign(sk.num_dofs(), false);
  const int elbow = sk.dof_offset(sk.Find("left_elbow"));
  const int yaw = 3;  // the root's first rotation: the root is then solved by its angles
  o.fixed_dofs[elbow] = true;
  o.fixed_dofs[yaw] = true;
  auto r = RefinePose(s.body, q0, SceneData(s), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->q[elbow], q0[elbow]);
  EXPECT_EQ(r->q[yaw], q0[yaw]);
  EXPECT_LT(r->final_cost, r->initial_cost);
}

// With a heavy temporal term the result follows the reference (here the truth turned by a
// further 20 degrees and moved 10 cm) rather than the data: the temporal residual of the root
// rotation is measured on rotations, not on angles.
TEST(RefinePose, TemporalTermPullsTowardsTheReference) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  Eigen::VectorXd reference = s.truth;
  reference[0] += 0.10;
  reference[3] += Deg(20);
  PoseFitData data = SceneData(s);
  data.temporal_reference = &reference;
  PoseRefineOptions o;
  o.outer_iterations = 3;
  o.temporal_weight = 10.0;  // per rad^2 and m^2, against data costs of ~1e-4
  auto r = RefinePose(s.body, s.truth, data, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_NEAR(r->q[0], reference[0], 0.01);
  EXPECT_NEAR(r->q[3], reference[3], Deg(2));
  // Without it the data keep the truth.
  o.temporal_weight = 0;
  auto free_fit = RefinePose(s.body, s.truth, data, o);
  ASSERT_TRUE(free_fit.ok());
  EXPECT_NEAR(free_fit->q[0], s.truth[0], 0.01);
  EXPECT_NEAR(free_fit->q[3], s.truth[3], Deg(2));
}

// Anchors hold a model vertex where they say, against the data: a foot vertex held 5 cm from
// where the truth has it ends within 5 mm of the anchored point (the data pull it back by the
// rest; the anchor weight is 1000 against data costs of ~1e-4), while without anchors it stays
// with the data. Anchors alone (no hull, no silhouettes) are data enough.
TEST(RefinePose, AnchorsHoldVerticesToTheirPlanes) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  const int ankle = sk.Find("left_ankle");
  int vertex = -1;
  for (int v = 0; v < s.body.rest_mesh.num_vertices(); ++v) {
    if (s.body.weights.joints(v, 0) == ankle && s.body.weights.weights(v, 0) > 0.9) vertex = v;
  }
  ASSERT_GE(vertex, 0);
  const Vec3 at_truth = s.body.PosedVertices(s.truth).row(vertex).transpose();
  const Vec3 target = at_truth + Vec3(0.05, 0, 0);
  PoseFitData data = SceneData(s);
  for (const Vec3& n : {Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1)}) {
    data.anchors.push_back({vertex, n, n.dot(target)});
  }
  PoseRefineOptions o;
  o.outer_iterations = 3;
  o.anchor_weight = 1000;
  auto r = RefinePose(s.body, s.truth, data, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const Vec3 held = s.body.PosedVertices(r->q).row(vertex).transpose();
  EXPECT_LT((held - target).norm(), 0.005) << (held - target).transpose();
  EXPECT_EQ(r->final_residuals.anchors, 3);
  EXPECT_LT(r->final_residuals.anchor_rms, 0.005);
  o.anchor_weight = 0;
  auto free_fit = RefinePose(s.body, s.truth, data, o);
  ASSERT_TRUE(free_fit.ok());
  const Vec3 free_v = s.body.PosedVertices(free_fit->q).row(vertex).transpose();
  EXPECT_LT((free_v - at_truth).norm(), 0.01);
  // Anchors only, with a temporal term: the vertex moves to the anchor.
  PoseFitData only;
  only.anchors = data.anchors;
  only.temporal_reference = &s.truth;
  o.anchor_weight = 1000;
  o.temporal_weight = 1.0;
  auto ik = RefinePose(s.body, s.truth, only, o);
  ASSERT_TRUE(ik.ok()) << ik.status().ToString();
  EXPECT_LT((s.body.PosedVertices(ik->q).row(vertex).transpose() - target).norm(), 0.002);
  // A bad anchor is named.
  PoseFitData bad = data;
  bad.anchors[1].vertex = s.body.rest_mesh.num_vertices();
  ExpectError(RefinePose(s.body, s.truth, bad, o).status(), {"anchors[1]", "vertex"},
              "anchor vertex out of range");
  bad = data;
  bad.anchors[0].normal = Vec3(2, 0, 0);
  ExpectError(RefinePose(s.body, s.truth, bad, o).status(), {"anchors[0]", "unit"},
              "anchor normal not unit");
}

// The cost at the truth is below the cost at a perturbed pose, and Evaluate agrees with what
// Refine reports at its start.
TEST(PoseRefiner, EvaluateScoresPoses) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok());
  const PoseFitData data = SceneData(s);
  const Eigen::VectorXd q0 = Perturb(s.body.skeleton, s.truth, 17);
  auto at_truth = (*refiner)->Evaluate(s.truth, data, PoseRefineOptions());
  auto at_q0 = (*refiner)->Evaluate(q0, data, PoseRefineOptions());
  ASSERT_TRUE(at_truth.ok() && at_q0.ok());
  EXPECT_LT(at_truth->cost, 0.5 * at_q0->cost);
  EXPECT_LT(at_truth->silhouette_rms, at_q0->silhouette_rms);
  PoseRefineOptions one;
  one.outer_iterations = 1;
  auto r = (*refiner)->Refine(q0, data, one);
  ASSERT_TRUE(r.ok());
  EXPECT_DOUBLE_EQ(r->initial_cost, at_q0->cost);
}

TEST(RefinePose, RejectsBadInputs) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const PoseFitData data = SceneData(s);
  const int n = s.body.skeleton.num_dofs();
  const PoseRefineOptions o;
  ExpectError(RefinePose(s.body, Eigen::VectorXd::Zero(n - 1), data, o).status(),
              {"pose", std::to_string(n - 1), std::to_string(n)}, "dof count mismatch");
  Eigen::VectorXd nan = s.truth;
  nan[7] = std::nan("");
  ExpectError(RefinePose(s.body, nan, data, o).status(), {"pose", s.body.skeleton.DofNames()[7]},
              "non-finite pose");
  PoseFitData no_caster = data;
  no_caster.hull_caster = nullptr;
  ExpectError(RefinePose(s.body, s.truth, no_caster, o).status(), {"hull_caster"},
              "hull without its caster");
  PoseFitData wrong_caster = data;
  auto other = RayCaster::Create(GridBox(Vec3(0, 0, 0), Vec3(1, 1, 1), 0.5));
  ASSERT_TRUE(other.ok());
  wrong_caster.hull_caster = other->get();
  ExpectError(RefinePose(s.body, s.truth, wrong_caster, o).status(), {"hull_caster"},
              "caster of another mesh");
  PoseFitData nothing;
  ExpectError(RefinePose(s.body, s.truth, nothing, o).status(), {"nothing to fit"}, "no data");
  PoseRefineOptions bad_fixed;
  bad_fixed.fixed_dofs.assign(3, true);
  ExpectError(RefinePose(s.body, s.truth, data, bad_fixed).status(), {"fixed_dofs", "3"},
              "fixed_dofs size");
  const Eigen::VectorXd short_ref = Eigen::VectorXd::Zero(5);
  PoseFitData bad_ref = data;
  bad_ref.temporal_reference = &short_ref;
  ExpectError(RefinePose(s.body, s.truth, bad_ref, o).status(), {"temporal_reference", "5"},
              "temporal reference size");
  PoseFitData bad_camera = data;
  bad_camera.silhouettes[2].camera.K(0, 0) = -1;
  ExpectError(RefinePose(s.body, s.truth, bad_camera, o).status(),
              {"silhouettes[2]", bad_camera.silhouettes[2].camera.name}, "invalid camera");
  PoseRefineOptions bad_options;
  bad_options.solver_iterations = 0;
  ExpectError(RefinePose(s.body, s.truth, data, bad_options).status(), {"solver_iterations"},
              "invalid options");
}

}  // namespace
}  // namespace mocap
