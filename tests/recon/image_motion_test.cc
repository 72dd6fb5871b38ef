#include "recon/track/image_motion.h"
#include "tests/support/random_pose.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "model/kinematics.h"
#include "recon/camera/rig.h"
#include "recon/fit/pose_refine.h"
#include "recon/hull/visual_hull.h"
#include "recon/raycast/ray_caster.h"
#include "recon/synth/image_effects.h"
#include "recon/synth/renderer.h"
#include "tests/support/expect_error.h"

namespace mocap {
namespace {

using testing::AddDof;
using testing::ExpectError;

// The previous frame's pose: walking and reaching, turned 25 degrees, inside the limits.
Eigen::VectorXd PreviousPose(const Skeleton& sk) { return testing::WalkingReachingPose(sk); }

// The motion to the next frame, times `scale`: at scale 1 the body moves 3.7 mm and turns 0.3
// degrees, the limbs by 0.5 to 0.8 degrees: surface motion of 5.5 mm (median, 0.8 px in these
// cameras) up to 13 mm at the hands and feet (2 px).
Eigen::VectorXd NextPose(const Skeleton& sk, const Eigen::VectorXd& previous, double scale) {
  Eigen::VectorXd q = previous;
  AddDof(sk, &q, "pelvis.tx", scale * 0.003);
  AddDof(sk, &q, "pelvis.ty", scale * -0.002);
  AddDof(sk, &q, "pelvis.tz", scale * 0.001);
  AddDof(sk, &q, "pelvis.yaw", scale * Deg(0.3));
  AddDof(sk, &q, "spine.flexion", scale * Deg(0.4));
  AddDof(sk, &q, "left_shoulder.flexion", scale * Deg(0.8));
  AddDof(sk, &q, "left_elbow.flexion", scale * Deg(-0.8));
  AddDof(sk, &q, "right_shoulder.flexion", scale * Deg(0.7));
  AddDof(sk, &q, "left_hip.flexion", scale * Deg(-0.6));
  AddDof(sk, &q, "left_knee.flexion", scale * Deg(0.6));
  AddDof(sk, &q, "right_hip.flexion", scale * Deg(0.5));
  return sk.Clamp(q);
}

// Sensor noise of the rendered images (grey levels), as the synthetic captures' realistic preset
// has.
constexpr double kNoiseSigma = 1.5;

// The template body and a renderer of its textured surface (the texture moves with the skin) for
// the default ring of 8 cameras of 1024 x 1024 pixels (a pixel is ~7 mm at the body).
struct Scene {
  BodyModel body;
  std::vector<Camera> cameras;
  std::unique_ptr<SceneRenderer> renderer;
  Eigen::VectorXd q_prev, q_true;
  std::vector<RenderedView> prev, cur;           // renders at q_prev and q_true (with depth)
  std::vector<cv::Mat> prev_images, cur_images;  // their colour images with noise
  bool ok = false;

  // The camera images of the body at pose q, with noise from `seed`.
  Status Images(const Eigen::VectorXd& q, double gain, uint32_t seed, std::vector<cv::Mat>* images,
                std::vector<RenderedView>* views = nullptr) const {
    std::vector<RenderedView> local;
    std::vector<RenderedView>* v = views ? views : &local;
    MOCAP_RETURN_IF_ERROR(renderer->Render(body.PosedVertices(q), gain, v));
    images->clear();
    for (size_t i = 0; i < v->size(); ++i) {
      cv::Mat c = (*v)[i].colour.clone();
      AddImageNoise(&c, kNoiseSigma, seed + static_cast<uint32_t>(i));
      images->push_back(c);
    }
    return Status::Ok();
  }
};

Scene& GetScene() {
  static Scene* scene = [] {
    auto* s = new Scene;
    auto body = MakeTemplateBody();
    if (!body.ok()) {
      ADD_FAILURE() << body.status().ToString();
      return s;
    }
    s->body = std::move(body).value();
    s->cameras = MakeRingRig(RingRigOptions());
    s->q_prev = PreviousPose(s->body.skeleton);
    s->q_true = NextPose(s->body.skeleton, s->q_prev, 1.0);
    RenderOptions ro;
    ro.render_depth = true;
    auto renderer = SceneRenderer::Create(s->cameras, s->body.rest_mesh, s->body.part_labels, ro);
    if (!renderer.ok()) {
      ADD_FAILURE() << renderer.status().ToString();
      return s;
    }
    s->renderer = std::move(renderer).value();
    Status st = s->Images(s->q_prev, 1.0, 100, &s->prev_images, &s->prev);
    if (st.ok()) st = s->Images(s->q_true, 1.0, 200, &s->cur_images, &s->cur);
    if (!st.ok()) {
      ADD_FAILURE() << st.ToString();
      return s;
    }
    s->ok = true;
    return s;
  }();
  return *scene;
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

Vec3 ConstraintPoint(const BodyModel& body, const Points3& V, const SurfaceConstraint& c) {
  Vec3 p = Vec3::Zero();
  for (int k = 0; k < 3; ++k)
    p += c.barycentric[k] * V.row(body.rest_mesh.F(c.face, k)).transpose();
  return p;
}

// Plane distances n . p(q) - d of the constraints at pose q (m).
std::vector<double> PlaneResiduals(const BodyModel& body, const Eigen::VectorXd& q,
                                   const std::vector<SurfaceConstraint>& constraints) {
  const Points3 V = body.PosedVertices(q);
  std::vector<double> r;
  for (const SurfaceConstraint& c : constraints) {
    r.push_back(c.normal.dot(ConstraintPoint(body, V, c)) - c.offset);
  }
  return r;
}

// The weighted root mean square of residuals.
double WeightedRms(const std::vector<double>& r, const std::vector<SurfaceConstraint>& c) {
  double s = 0, w = 0;
  for (size_t i = 0; i < r.size(); ++i) s += c[i].weight * r[i] * r[i], w += c[i].weight;
  return w > 0 ? std::sqrt(s / w) : 0;
}

double CpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// The tracker's refinement settings (recon/track/track_stage.cc) with a temporal term towards
// the previous pose.
PoseRefineOptions TrackingOptions() {
  PoseRefineOptions o;
  o.outer_iterations = 2;
  o.solver_iterations = 8;
  o.temporal_weight = 2e-4;
  return o;
}

TEST(ImageMotionOptions, ValidateNamesTheField) {
  EXPECT_TRUE(ImageMotionOptions().Validate().ok());
  struct Case {
    const char* field;
    void (*set)(ImageMotionOptions*);
  };
  const Case cases[] = {
      {"stride", [](ImageMotionOptions* o) { o->stride = 0; }},
      {"blur_sigma", [](ImageMotionOptions* o) { o->blur_sigma = -1; }},
      {"min_gradient", [](ImageMotionOptions* o) { o->min_gradient = std::nan(""); }},
      {"max_temporal_difference", [](ImageMotionOptions* o) { o->max_temporal_difference = 0; }},
      {"depth_tolerance", [](ImageMotionOptions* o) { o->depth_tolerance = 0; }},
      {"border_margin", [](ImageMotionOptions* o) { o->border_margin = -2; }},
      {"occlusion_depth_jump", [](ImageMotionOptions* o) { o->occlusion_depth_jump = 0; }},
      {"min_view_cosine", [](ImageMotionOptions* o) { o->min_view_cosine = 1; }},
      {"max_weight", [](ImageMotionOptions* o) { o->max_weight = 0.5; }},
      {"threads", [](ImageMotionOptions* o) { o->threads = -1; }},
  };
  for (const Case& c : cases) {
    ImageMotionOptions o;
    c.set(&o);
    ExpectError(o.Validate(), {c.field}, c.field);
  }
  PoseRefineOptions r;
  r.image_motion_weight = -1;
  ExpectError(r.Validate(), {"image_motion_weight"}, "negative image-motion weight");
  r = PoseRefineOptions();
  r.image_motion_robust_scale = -0.1;
  ExpectError(r.Validate(), {"image_motion_robust_scale"}, "negative robust scale");
}

// The constraints built from the two frames' images with q_cur = q_prev measure the motion: the
// true pose satisfies them much better than the previous one. Each constraint's prediction of
// the surface point's motion along its normal, -(n . p(q_prev) - d), is regressed on the true
// motion along the normal (weighted as the solver weighs them): the slope must lie in
// [0.75, 1.1] and the correlation exceed 0.8 (measured: 0.99 and 0.93). Brightness constancy is
// not exact here: the Lambert shading changes as the normals turn, the renderer samples the
// finest texture at pixel centres (it aliases, and the aliased part does not move with the
// surface), and there are 1.5 grey levels of noise; these set the loose bounds. The weighted RMS
// at the truth must be below 60% of the one at q_prev (measured 37%: 1.3 and 3.5 mm).
TEST(ImageMotion, ConstraintsMeasureTheMotion) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  auto builder = ImageMotionBuilder::Create(s.body);
  ASSERT_TRUE(builder.ok()) << builder.status().ToString();
  auto r = (*builder)->Build(s.q_prev, s.q_prev, s.cameras, s.prev_images, s.cur_images,
                             ImageMotionOptions());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->samples.size(), r->constraints.size());
  ASSERT_EQ(r->views.size(), s.cameras.size());
  int total = 0;
  for (size_t i = 0; i < r->views.size(); ++i) {
    const ImageMotionViewStats& v = r->views[i];
    std::printf(
        "camera %s: %d on the body, %d interior, %d textured, %d visible, %d kept, gain "
        "%.4f\n",
        s.cameras[i].name.c_str(), v.on_body, v.interior, v.textured, v.visible, v.kept, v.gain);
    EXPECT_GT(v.kept, 50) << "camera " << s.cameras[i].name;
    EXPECT_LE(v.kept, v.visible);
    EXPECT_LE(v.visible, v.textured);
    EXPECT_LE(v.textured, v.interior);
    EXPECT_LE(v.interior, v.on_body);
    // Equal lighting in both frames: the gain estimate is 1 up to the noise and the shading
    // change of the turned surfaces (measured: within 0.5%).
    EXPECT_NEAR(v.gain, 1.0, 0.01) << "camera " << s.cameras[i].name;
    total += v.kept;
  }
  EXPECT_EQ(total, static_cast<int>(r->constraints.size()));

  const Points3 V = s.body.PosedVertices(s.q_prev);
  double max_weight = 0;
  for (size_t i = 0; i < r->constraints.size(); ++i) {
    const SurfaceConstraint& c = r->constraints[i];
    const ImageMotionSample& m = r->samples[i];
    ASSERT_GE(m.camera, 0);
    ASSERT_LT(m.camera, static_cast<int>(s.cameras.size()));
    EXPECT_NEAR(c.normal.norm(), 1.0, 1e-12);
    EXPECT_NEAR(c.barycentric.sum(), 1.0, 1e-6);
    EXPECT_GT(c.weight, 0);
    max_weight = std::max(max_weight, c.weight);
    // The plane's normal is perpendicular to the viewing ray (a flow constraint says nothing
    // about depth), and the samples are where the builder says.
    const Camera& cam = s.cameras[m.camera];
    const Vec3 p = ConstraintPoint(s.body, V, c);
    EXPECT_LT(std::abs(c.normal.dot((p - cam.Centre()).normalized())), 1e-9);
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.Project(p, &px));
    EXPECT_LT((px - m.pixel).norm(), 1e-9);
    EXPECT_LT((px - m.previous_pixel).norm(), 1e-9);  // q_cur = q_prev
    // The threshold is applied before the camera's gain is known; g then uses the gain (here
    // within 1% of 1).
    EXPECT_GE(m.gradient.norm(), 0.99 * ImageMotionOptions().min_gradient);
    EXPECT_LE(std::abs(m.temporal_difference), ImageMotionOptions().max_temporal_difference);
  }
  EXPECT_LE(max_weight, ImageMotionOptions().max_weight);

  const std::vector<double> at_truth = PlaneResiduals(s.body, s.q_true, r->constraints);
  const std::vector<double> at_prev = PlaneResiduals(s.body, s.q_prev, r->constraints);
  double sxy = 0, sxx = 0, syy = 0, sw = 0;
  for (size_t i = 0; i < at_truth.size(); ++i) {
    const double predicted = -at_prev[i], moved = at_truth[i] - at_prev[i];
    const double w = r->constraints[i].weight;
    sxy += w * predicted * moved, sxx += w * moved * moved, syy += w * predicted * predicted;
    sw += w;
  }
  const double slope = sxy / sxx, correlation = sxy / std::sqrt(sxx * syy);
  const double rms_truth = WeightedRms(at_truth, r->constraints);
  const double rms_prev = WeightedRms(at_prev, r->constraints);
  std::printf(
      "%zu constraints in %.1f ms; motion along the normals %.2f mm rms; predicted / true "
      "slope %.3f, correlation %.3f; weighted rms at the truth %.2f mm, at q_prev %.2f "
      "mm\n",
      r->constraints.size(), 1e3 * r->seconds, 1e3 * std::sqrt(sxx / sw), slope, correlation,
      1e3 * rms_truth, 1e3 * rms_prev);
  EXPECT_GT(r->constraints.size(), 1000u);
  EXPECT_GT(slope, 0.75);
  EXPECT_LT(slope, 1.1);
  EXPECT_GT(correlation, 0.8);
  EXPECT_LT(rms_truth, 0.6 * rms_prev);
}

// Refining from q_prev with the image-motion term alone (and the tracker's temporal term towards
// q_prev, and the prior) moves the pose towards the truth: the mean joint error falls by a factor
// of 4 (measured 6.4: 6.7 -> 1.06 mm) and the worst joint improves (12.1 -> 2.4 mm); building the
// constraints again at that solution and refining again (one more Lucas-Kanade step) lowers the
// mean further (measured 0.97 mm). Also reports the cost of building and of the refinement for 8
// views of 1024 x 1024 (best of 5 builds; the machine is shared, so times are reported, not
// asserted).
TEST(ImageMotion, RefiningWithTheTermMovesTowardsTheTruth) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  auto builder = ImageMotionBuilder::Create(s.body);
  ASSERT_TRUE(builder.ok());
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok());
  const ImageMotionOptions o;
  double best_ms = 1e9, best_cpu_ms = 1e9;
  ImageMotionConstraints c;
  for (int rep = 0; rep < 5; ++rep) {
    const double cpu0 = CpuSeconds();
    auto r = (*builder)->Build(s.q_prev, s.q_prev, s.cameras, s.prev_images, s.cur_images, o);
    const double cpu = CpuSeconds() - cpu0;
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    best_ms = std::min(best_ms, 1e3 * r->seconds);
    best_cpu_ms = std::min(best_cpu_ms, 1e3 * cpu);
    c = std::move(r).value();
  }
  PoseFitData data;
  data.image_motion = c.constraints;
  data.temporal_reference = &s.q_prev;
  const PoseRefineOptions ro = TrackingOptions();
  auto fit = (*refiner)->Refine(s.q_prev, data, ro);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  const JointError before = JointErrors(s.body.skeleton, s.q_prev, s.q_true);
  const JointError after = JointErrors(s.body.skeleton, fit->q, s.q_true);
  auto again = (*builder)->Build(s.q_prev, fit->q, s.cameras, s.prev_images, s.cur_images, o);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  data.image_motion = again->constraints;
  auto fit2 = (*refiner)->Refine(fit->q, data, ro);
  ASSERT_TRUE(fit2.ok()) << fit2.status().ToString();
  const JointError after2 = JointErrors(s.body.skeleton, fit2->q, s.q_true);
  std::printf(
      "%zu constraints, built in %.1f ms wall, %.1f ms cpu (best of 5); image motion alone: "
      "joints mean %.2f -> %.2f -> %.2f mm (max %.2f -> %.2f -> %.2f), rms %.2f -> %.2f "
      "mm, refine %.1f ms (%d LM iterations)\n",
      c.constraints.size(), best_ms, best_cpu_ms, 1e3 * before.mean, 1e3 * after.mean,
      1e3 * after2.mean, 1e3 * before.max, 1e3 * after.max, 1e3 * after2.max,
      1e3 * fit->initial_residuals.image_motion_rms, 1e3 * fit->final_residuals.image_motion_rms,
      1e3 * fit->seconds, fit->solver_iterations);
  EXPECT_EQ(fit->final_residuals.image_motion_pairs, static_cast<int>(c.constraints.size()));
  EXPECT_LT(fit->final_residuals.image_motion_rms, fit->initial_residuals.image_motion_rms);
  EXPECT_LT(after.mean, before.mean / 4);
  EXPECT_LT(after.max, before.max);
  EXPECT_LT(after2.mean, after.mean);
}

// Three times the motion (median 16 mm, 2.4 px; 40 mm at the extremities): one step from q_prev
// leaves much of it, but re-linearising at each solution converges (Lucas-Kanade iterations). The
// mean joint error falls in each of the first three steps and ends below 3 mm after four
// (measured: 20.2 -> 5.7 -> 1.9 -> 1.7 -> 1.7 mm).
TEST(ImageMotion, LargerMotionConvergesOverSteps) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Eigen::VectorXd q_true = NextPose(s.body.skeleton, s.q_prev, 3.0);
  std::vector<cv::Mat> images;
  const Status st = s.Images(q_true, 1.0, 300, &images);
  ASSERT_TRUE(st.ok()) << st.ToString();
  auto builder = ImageMotionBuilder::Create(s.body);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(builder.ok() && refiner.ok());
  PoseFitData data;
  data.temporal_reference = &s.q_prev;
  Eigen::VectorXd q = s.q_prev;
  std::vector<double> errors = {JointErrors(s.body.skeleton, q, q_true).mean};
  for (int step = 0; step < 4; ++step) {
    auto c = (*builder)->Build(s.q_prev, q, s.cameras, s.prev_images, images, ImageMotionOptions());
    ASSERT_TRUE(c.ok()) << c.status().ToString();
    data.image_motion = c->constraints;
    auto fit = (*refiner)->Refine(q, data, TrackingOptions());
    ASSERT_TRUE(fit.ok()) << fit.status().ToString();
    q = fit->q;
    errors.push_back(JointErrors(s.body.skeleton, q, q_true).mean);
    std::printf("step %d: %zu constraints, joints mean %.2f mm\n", step, c->constraints.size(),
                1e3 * errors.back());
  }
  for (int k = 1; k <= 3; ++k) EXPECT_LT(errors[k], errors[k - 1]) << "step " << k - 1;
  EXPECT_LT(errors.back(), 0.003);
}

// A global lighting change between the frames (4% brighter) is compensated: every camera's gain
// estimate is within 1% of 1.04, and the refinement is as good as without the change (mean joint
// error within 0.5 mm of the equal-lighting result, below 2.5 mm); without compensation the
// constraints are biased (a 4% gain is ~5 grey levels, as much as the motion's own temporal
// differences) and the result is worse.
TEST(ImageMotion, CompensatesAGlobalGainChange) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  std::vector<cv::Mat> brighter;
  const Status st = s.Images(s.q_true, 1.04, 200, &brighter);
  ASSERT_TRUE(st.ok()) << st.ToString();
  auto builder = ImageMotionBuilder::Create(s.body);
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(builder.ok() && refiner.ok());
  PoseFitData data;
  data.temporal_reference = &s.q_prev;
  std::vector<double> errors;
  for (int c = 0; c < 3; ++c) {
    ImageMotionOptions o;
    o.compensate_gain = c != 2;
    const std::vector<cv::Mat>& images = c == 0 ? s.cur_images : brighter;
    auto r = (*builder)->Build(s.q_prev, s.q_prev, s.cameras, s.prev_images, images, o);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    if (c == 1) {
      for (size_t i = 0; i < r->views.size(); ++i) {
        std::printf("camera %s: gain %.4f\n", s.cameras[i].name.c_str(), r->views[i].gain);
        EXPECT_NEAR(r->views[i].gain, 1.04, 0.01) << "camera " << s.cameras[i].name;
      }
    }
    if (c == 2) {
      for (const ImageMotionViewStats& v : r->views) EXPECT_EQ(v.gain, 1.0);
    }
    data.image_motion = r->constraints;
    auto fit = (*refiner)->Refine(s.q_prev, data, TrackingOptions());
    ASSERT_TRUE(fit.ok()) << fit.status().ToString();
    errors.push_back(JointErrors(s.body.skeleton, fit->q, s.q_true).mean);
  }
  std::printf("joints mean: equal light %.2f mm, 4%% brighter %.2f mm compensated, %.2f mm not\n",
              1e3 * errors[0], 1e3 * errors[1], 1e3 * errors[2]);
  EXPECT_LT(errors[1], 0.0025);
  EXPECT_NEAR(errors[1], errors[0], 0.0005);
  EXPECT_GT(errors[2], errors[1]);
}

// The tracker's use: the frame refined with the hull and the silhouettes first, then the
// constraints built at that solution and the frame refined again with them. With the previous
// frame's pose exact (as here) the image motion is the most precise of the data (the 1.5 cm hull
// is ~1 cm too large in concavities): the mean joint error must fall by 15%, against the first
// refinement and against the same second one without the constraints (measured 1.50 -> 1.04 mm,
// 1.47 mm without). With an inexact previous pose the gain is smaller: the constraints carry its
// error (recon/track/image_motion.h, "Drift"). Reports the extra time of the second refinement.
TEST(ImageMotion, ImprovesTheHullAndSilhouetteFit) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  std::vector<cv::Mat> masks;
  PoseFitData data;
  for (size_t i = 0; i < s.cameras.size(); ++i) {
    masks.push_back(s.cur[i].mask);
    data.silhouettes.push_back({s.cameras[i], MaskBoundaryPixels(s.cur[i].mask, 4)});
  }
  VisualHullOptions ho;
  ho.working_volume = Eigen::AlignedBox3d(Vec3(-1, -1, 0), Vec3(1, 1, 2.2));
  ho.voxel_size = 0.015;  // the tracker's
  ho.top_block_cells = 16;
  ho.surface.target_edge_length = 0;
  auto hull = ComputeVisualHull(s.cameras, masks, ho);
  ASSERT_TRUE(hull.ok()) << hull.status().ToString();
  auto caster = RayCaster::Create(hull->mesh);
  ASSERT_TRUE(caster.ok());
  data.hull = &hull->mesh;
  data.hull_caster = caster->get();
  data.temporal_reference = &s.q_prev;
  auto refiner = PoseRefiner::Create(s.body);
  auto builder = ImageMotionBuilder::Create(s.body);
  ASSERT_TRUE(refiner.ok() && builder.ok());
  const PoseRefineOptions ro = TrackingOptions();
  auto first = (*refiner)->Refine(s.q_prev, data, ro);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  auto c = (*builder)->Build(s.q_prev, first->q, s.cameras, s.prev_images, s.cur_images,
                             ImageMotionOptions());
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  PoseFitData with = data;
  with.image_motion = c->constraints;
  // The second refinement with the constraints, and the same without them: the time the term
  // adds (best of 3 of each, wall and process CPU time).
  PoseRefineResult second, plain;
  double ms[2] = {1e9, 1e9}, cpu_ms[2] = {1e9, 1e9};
  for (int rep = 0; rep < 3; ++rep) {
    for (int k = 0; k < 2; ++k) {
      const double cpu0 = CpuSeconds();
      auto r = (*refiner)->Refine(first->q, k == 0 ? with : data, ro);
      const double cpu = CpuSeconds() - cpu0;
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      ms[k] = std::min(ms[k], 1e3 * r->seconds);
      cpu_ms[k] = std::min(cpu_ms[k], 1e3 * cpu);
      (k == 0 ? second : plain) = std::move(r).value();
    }
  }
  const JointError e0 = JointErrors(s.body.skeleton, s.q_prev, s.q_true);
  const JointError e1 = JointErrors(s.body.skeleton, first->q, s.q_true);
  const JointError e2 = JointErrors(s.body.skeleton, second.q, s.q_true);
  const JointError e3 = JointErrors(s.body.skeleton, plain.q, s.q_true);
  std::printf(
      "joints mean %.2f -> %.2f mm (hull, silhouettes) -> %.2f mm (with %zu image-motion "
      "constraints built in %.1f ms; %.2f mm without them); second refine, best of 3: "
      "%.1f ms wall, %.1f ms cpu with the constraints (%d LM iterations), %.1f ms wall, "
      "%.1f ms cpu without (%d)\n",
      1e3 * e0.mean, 1e3 * e1.mean, 1e3 * e2.mean, c->constraints.size(), 1e3 * c->seconds,
      1e3 * e3.mean, ms[0], cpu_ms[0], second.solver_iterations, ms[1], cpu_ms[1],
      plain.solver_iterations);
  EXPECT_GT(second.final_residuals.image_motion_pairs, 1000);
  EXPECT_GT(second.final_residuals.model_to_hull_pairs, 0);
  EXPECT_EQ(plain.final_residuals.image_motion_pairs, 0);
  EXPECT_LT(e2.mean, 0.85 * e1.mean);
  EXPECT_LT(e2.mean, 0.85 * e3.mean);
}

// Samples never come from surface hidden at either pose, nor from near the model's outline. The
// previous pose raises the right arm in front of the body, so that some of what q_cur shows was
// hidden at q_prev. Checked against the renderer's own full-resolution depth and masks (an
// independent ray cast per pixel): at each sample's pixel in each frame the rendered depth is
// that of the sample's surface point, within 2 cm (the pixel centre is up to 0.7 px from the
// sample's projection, ~5 mm of surface at the steepest views kept; a hidden surface lies at
// least a limb's thickness, ~6 cm, behind); and the pixel is at least border_margin (2 px) from
// the outline in the rendered masks (measured: 3 px). The check can fail: the samples of a build
// that does not know the raised arm (q_prev = q_cur) include many it hides.
TEST(ImageMotion, SamplesAreVisibleAndAwayFromTheOutline) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  Eigen::VectorXd q_occluding = s.q_prev;
  AddDof(sk, &q_occluding, "right_shoulder.flexion", Deg(90));
  AddDof(sk, &q_occluding, "right_shoulder.abduction", Deg(-30));
  AddDof(sk, &q_occluding, "right_elbow.flexion", Deg(60));
  q_occluding = sk.Clamp(q_occluding);
  std::vector<RenderedView> occluding_views;
  std::vector<cv::Mat> occluding_images;
  Status st = s.Images(q_occluding, 1.0, 400, &occluding_images, &occluding_views);
  ASSERT_TRUE(st.ok()) << st.ToString();
  // Distance of each pixel to the nearest background pixel, per camera and frame.
  std::vector<cv::Mat> dist_prev, dist_cur;
  for (size_t i = 0; i < s.cameras.size(); ++i) {
    cv::Mat d0, d1;
    cv::distanceTransform(occluding_views[i].mask, d0, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    cv::distanceTransform(s.prev[i].mask, d1, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    dist_prev.push_back(d0);
    dist_cur.push_back(d1);
  }
  const Points3 V0 = s.body.PosedVertices(q_occluding), V1 = s.body.PosedVertices(s.q_prev);
  // Counts of samples whose point is hidden, or near the outline, in either frame.
  struct Counts {
    int hidden = 0, near_outline = 0;
    double nearest = 1e9;
  };
  const auto check = [&](const ImageMotionConstraints& r) {
    Counts n;
    for (size_t i = 0; i < r.constraints.size(); ++i) {
      const ImageMotionSample& m = r.samples[i];
      const Camera& cam = s.cameras[m.camera];
      for (int frame = 0; frame < 2; ++frame) {
        const Vec3 p = ConstraintPoint(s.body, frame == 0 ? V0 : V1, r.constraints[i]);
        Eigen::Vector2d px;
        if (!cam.Project(p, &px) || !cam.InImage(px)) {
          ++n.hidden;
          continue;
        }
        const int x = static_cast<int>(std::lround(px.x()));
        const int y = static_cast<int>(std::lround(px.y()));
        const RenderedView& view = frame == 0 ? occluding_views[m.camera] : s.prev[m.camera];
        const float depth = view.depth.at<float>(y, x);
        if (depth <= 0 || std::abs(depth - cam.CamFromWorld(p).z()) > 0.02) ++n.hidden;
        const double d = (frame == 0 ? dist_prev : dist_cur)[m.camera].at<float>(y, x);
        n.nearest = std::min(n.nearest, d);
        if (d < ImageMotionOptions().border_margin) ++n.near_outline;
      }
    }
    return n;
  };
  auto builder = ImageMotionBuilder::Create(s.body);
  ASSERT_TRUE(builder.ok());
  auto r = (*builder)->Build(q_occluding, s.q_prev, s.cameras, occluding_images, s.prev_images,
                             ImageMotionOptions());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  int rejected = 0;  // samples the visibility test at q_prev removed
  for (const ImageMotionViewStats& v : r->views) rejected += v.textured - v.visible;
  for (size_t i = 0; i < r->samples.size(); ++i) {
    Eigen::Vector2d px;
    ASSERT_TRUE(s.cameras[r->samples[i].camera].Project(
        ConstraintPoint(s.body, V0, r->constraints[i]), &px));
    EXPECT_LT((px - r->samples[i].previous_pixel).norm(), 1e-9);
  }
  const Counts kept = check(*r);
  auto unaware = (*builder)->Build(s.q_prev, s.q_prev, s.cameras, s.prev_images, s.prev_images,
                                   ImageMotionOptions());
  ASSERT_TRUE(unaware.ok()) << unaware.status().ToString();
  const Counts control = check(*unaware);
  std::printf(
      "%zu constraints (%d removed as hidden at q_prev): %d from hidden surface, %d near "
      "the outline, nearest %.1f px; a build without the raised arm: %d of %zu hidden\n",
      r->constraints.size(), rejected, kept.hidden, kept.near_outline, kept.nearest, control.hidden,
      unaware->constraints.size());
  EXPECT_GT(r->constraints.size(), 1000u);
  EXPECT_GT(rejected, 0);
  EXPECT_EQ(kept.hidden, 0);
  EXPECT_EQ(kept.near_outline, 0);
  EXPECT_GT(control.hidden, 50) << "the raised arm hides too little: the case tests nothing";
}

TEST(ImageMotion, RejectsBadInputs) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  auto builder = ImageMotionBuilder::Create(s.body);
  ASSERT_TRUE(builder.ok());
  const ImageMotionOptions o;
  const auto build = [&](const Eigen::VectorXd& q0, const Eigen::VectorXd& q1,
                         const std::vector<Camera>& cams, const std::vector<cv::Mat>& prev,
                         const std::vector<cv::Mat>& cur, const ImageMotionOptions& opt) {
    return (*builder)->Build(q0, q1, cams, prev, cur, opt).status();
  };
  const std::vector<Camera>& cams = s.cameras;
  std::vector<cv::Mat> fewer(s.cur_images.begin(), s.cur_images.end() - 1);
  ExpectError(build(s.q_prev, s.q_prev, cams, s.prev_images, fewer, o), {"7 current", "8 cameras"},
              "one image missing");
  std::vector<cv::Mat> small = s.cur_images;
  cv::resize(s.cur_images[3], small[3], cv::Size(640, 480));
  ExpectError(build(s.q_prev, s.q_prev, cams, s.prev_images, small, o),
              {"camera '" + cams[3].name + "'", "current image", "640x480", "1024x1024"},
              "wrong image size");
  std::vector<cv::Mat> wide = s.prev_images;
  s.prev_images[5].convertTo(wide[5], CV_16UC3);
  ExpectError(build(s.q_prev, s.q_prev, cams, wide, s.cur_images, o),
              {"camera '" + cams[5].name + "'", "previous image", "CV_16UC3"}, "wrong type");
  std::vector<cv::Mat> empty = s.prev_images;
  empty[0] = cv::Mat();
  ExpectError(build(s.q_prev, s.q_prev, cams, empty, s.cur_images, o),
              {"camera '" + cams[0].name + "'", "empty"}, "empty image");
  // Grey images are accepted.
  std::vector<cv::Mat> grey_prev, grey_cur;
  for (size_t i = 0; i < cams.size(); ++i) {
    cv::Mat g;
    cv::cvtColor(s.prev_images[i], g, cv::COLOR_BGR2GRAY);
    grey_prev.push_back(g);
    cv::cvtColor(s.cur_images[i], g, cv::COLOR_BGR2GRAY);
    grey_cur.push_back(g);
  }
  auto grey = (*builder)->Build(s.q_prev, s.q_prev, cams, grey_prev, grey_cur, o);
  ASSERT_TRUE(grey.ok()) << grey.status().ToString();
  EXPECT_GT(grey->constraints.size(), 1000u);
  const int n = s.body.skeleton.num_dofs();
  ExpectError(build(Eigen::VectorXd::Zero(n - 1), s.q_prev, cams, s.prev_images, s.cur_images, o),
              {"q_prev", std::to_string(n - 1), std::to_string(n)}, "short q_prev");
  Eigen::VectorXd nan = s.q_prev;
  nan[4] = std::nan("");
  ExpectError(build(s.q_prev, nan, cams, s.prev_images, s.cur_images, o), {"q_cur", "finite"},
              "non-finite q_cur");
  std::vector<Camera> bad = cams;
  bad[6].K(0, 0) = -5;
  ExpectError(build(s.q_prev, s.q_prev, bad, s.prev_images, s.cur_images, o),
              {"camera '" + cams[6].name + "'"}, "invalid camera");
  ImageMotionOptions bad_options;
  bad_options.stride = 0;
  ExpectError(build(s.q_prev, s.q_prev, cams, s.prev_images, s.cur_images, bad_options), {"stride"},
              "invalid options");
}

// The refiner checks the constraints it is given and names the one at fault.
TEST(PoseRefinerImageMotion, RejectsBadConstraints) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  PoseFitData data;
  data.image_motion.resize(3);
  for (SurfaceConstraint& c : data.image_motion) c.face = 10;
  const PoseRefineOptions o;
  ASSERT_TRUE(RefinePose(s.body, s.q_prev, data, o).ok());
  PoseFitData bad = data;
  bad.image_motion[1].face = s.body.rest_mesh.num_faces();
  ExpectError(RefinePose(s.body, s.q_prev, bad, o).status(), {"image_motion[1]", "face"},
              "face out of range");
  bad = data;
  bad.image_motion[2].barycentric = Vec3(0.5, 0.5, 0.5);
  ExpectError(RefinePose(s.body, s.q_prev, bad, o).status(), {"image_motion[2]", "sum to 1"},
              "barycentrics");
  bad = data;
  bad.image_motion[0].normal = Vec3(0, 0, 2);
  ExpectError(RefinePose(s.body, s.q_prev, bad, o).status(), {"image_motion[0]", "unit"},
              "normal not unit");
  bad = data;
  bad.image_motion[2].weight = 0;
  ExpectError(RefinePose(s.body, s.q_prev, bad, o).status(), {"image_motion[2]", "weight"},
              "zero weight");
  // With the term's weight 0 the constraints are no data.
  PoseRefineOptions off;
  off.image_motion_weight = 0;
  ExpectError(RefinePose(s.body, s.q_prev, data, off).status(), {"nothing to fit"}, "term off");
}

// Random constraints on the body: points of random faces, random unit normals, offsets with
// residuals of up to +-1.2 cm (well into the robust loss's tail at 4 mm), random weights.
std::vector<SurfaceConstraint> RandomConstraints(const BodyModel& body, const Eigen::VectorXd& q,
                                                 int count, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> face(0, body.rest_mesh.num_faces() - 1);
  std::uniform_real_distribution<double> unit(0, 1), offset(-0.012, 0.012), weight(0.2, 3);
  std::normal_distribution<double> gauss;
  const Points3 V = body.PosedVertices(q);
  std::vector<SurfaceConstraint> out;
  for (int i = 0; i < count; ++i) {
    SurfaceConstraint c;
    c.face = face(rng);
    const double a = unit(rng), b = unit(rng) * (1 - a);
    c.barycentric = Vec3(a, b, 1 - a - b);
    c.normal = Vec3(gauss(rng), gauss(rng), gauss(rng)).normalized();
    c.offset = c.normal.dot(ConstraintPoint(body, V, c)) + offset(rng);
    c.weight = weight(rng);
    out.push_back(c);
  }
  return out;
}

// The term's residuals as the header defines them, computed here from the posed vertices:
// r_i = sqrt(w w_i / sum w) sign(e_i) sqrt(rho(e_i^2)), e_i = n_i . p_i - d_i, with Cauchy's
// rho(s) = b log(1 + s / b), b = scale^2.
Eigen::VectorXd HandResiduals(const BodyModel& body, const Points3& V,
                              const std::vector<SurfaceConstraint>& constraints,
                              const PoseRefineOptions& o) {
  double total = 0;
  for (const SurfaceConstraint& c : constraints) total += c.weight;
  const double b = o.image_motion_robust_scale * o.image_motion_robust_scale;
  Eigen::VectorXd r(constraints.size());
  for (size_t i = 0; i < constraints.size(); ++i) {
    const SurfaceConstraint& c = constraints[i];
    const double e = c.normal.dot(ConstraintPoint(body, V, c)) - c.offset;
    const double rho = b * std::log1p(e * e / b);
    r[i] = std::sqrt(o.image_motion_weight * c.weight / total) * (e < 0 ? -1 : 1) * std::sqrt(rho);
  }
  return r;
}

// The image-motion term's analytic Jacobian, as the solver uses it, against central differences
// of the residuals computed independently (HandResiduals). Pose-entry columns: q_d +- h. The
// root's rotation-vector columns: the posed body turned rigidly by exp(+-h e_k) about the root
// joint. With h = 1e-6 the differences' truncation error is ~h^2 |r'''| / 6, with |r'''| up to
// ~sqrt(w w_i / W) / scale^2 in the robust loss's bend (~1e-9 here; measured 1.5e-9), and their
// rounding ~1e-16 |p| / h (~1e-10): the tolerance 1e-8 on entries of up to ~0.1 leaves room for
// both and fails for any wrong term. Also: the residuals equal the hand-computed ones, their
// half squared norm is the cost Evaluate reports, and fixed dofs get zero columns.
TEST(PoseRefinerImageMotion, JacobianMatchesCentralDifferences) {
  const Scene& s = GetScene();
  ASSERT_TRUE(s.ok);
  const Skeleton& sk = s.body.skeleton;
  auto refiner = PoseRefiner::Create(s.body);
  ASSERT_TRUE(refiner.ok());
  PoseFitData data;
  data.image_motion = RandomConstraints(s.body, s.q_prev, 300, 5);
  for (int fixed_yaw = 0; fixed_yaw < 2; ++fixed_yaw) {
    PoseRefineOptions o;
    o.prior_weight = 0;
    o.image_motion_weight = 2.0;
    if (fixed_yaw) {
      // A fixed root angle: the root's rotation is solved for as angles, and fixed columns are 0.
      o.fixed_dofs.assign(sk.num_dofs(), false);
      o.fixed_dofs[3] = true;
      o.fixed_dofs[sk.dof_offset(sk.Find("left_knee"))] = true;
    }
    auto lin = (*refiner)->LineariseImageMotion(s.q_prev, data, o);
    ASSERT_TRUE(lin.ok()) << lin.status().ToString();
    EXPECT_EQ(lin->root_rotation_vector, fixed_yaw == 0);
    ASSERT_EQ(lin->residuals.size(), 300);
    ASSERT_EQ(lin->jacobian.rows(), 300);
    ASSERT_EQ(lin->jacobian.cols(), sk.num_dofs());
    const Eigen::VectorXd hand =
        HandResiduals(s.body, s.body.PosedVertices(s.q_prev), data.image_motion, o);
    EXPECT_LT((lin->residuals - hand).cwiseAbs().maxCoeff(), 1e-12);
    auto eval = (*refiner)->Evaluate(s.q_prev, data, o);
    ASSERT_TRUE(eval.ok());
    EXPECT_NEAR(eval->cost, 0.5 * lin->residuals.squaredNorm(), 1e-15);
    EXPECT_EQ(eval->image_motion_pairs, 300);

    const double h = 1e-6;
    Eigen::MatrixXd numeric = Eigen::MatrixXd::Zero(300, sk.num_dofs());
    const Vec3 root = ForwardKinematics(sk, s.q_prev).JointPosition(0);
    const Points3 V = s.body.PosedVertices(s.q_prev);
    for (int d = 0; d < sk.num_dofs(); ++d) {
      if (!o.fixed_dofs.empty() && o.fixed_dofs[d]) continue;
      Points3 Vp, Vm;
      if (lin->root_rotation_vector && d >= 3 && d < 6) {
        Vec3 axis = Vec3::Zero();
        axis[d - 3] = 1;
        const Mat3 Rp = AxisAngle(axis, h), Rm = AxisAngle(axis, -h);
        Vp = ((V.rowwise() - root.transpose()) * Rp.transpose()).rowwise() + root.transpose();
        Vm = ((V.rowwise() - root.transpose()) * Rm.transpose()).rowwise() + root.transpose();
      } else {
        Eigen::VectorXd qp = s.q_prev, qm = s.q_prev;
        qp[d] += h;
        qm[d] -= h;
        Vp = s.body.PosedVertices(qp);
        Vm = s.body.PosedVertices(qm);
      }
      numeric.col(d) = (HandResiduals(s.body, Vp, data.image_motion, o) -
                        HandResiduals(s.body, Vm, data.image_motion, o)) /
                       (2 * h);
    }
    const double worst = (lin->jacobian - numeric).cwiseAbs().maxCoeff();
    std::printf("%s: |J| max %.3g, max |J - central differences| %.3g\n",
                fixed_yaw ? "root angles" : "root rotation vector",
                lin->jacobian.cwiseAbs().maxCoeff(), worst);
    EXPECT_GT(lin->jacobian.cwiseAbs().maxCoeff(), 1e-3);
    EXPECT_LT(worst, 1e-8);
    if (fixed_yaw) {
      EXPECT_EQ(lin->jacobian.col(3).cwiseAbs().maxCoeff(), 0.0);
      EXPECT_EQ(lin->jacobian.col(sk.dof_offset(sk.Find("left_knee"))).cwiseAbs().maxCoeff(), 0.0);
    }
  }
}

}  // namespace
}  // namespace mocap
