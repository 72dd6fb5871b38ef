// Speed of silhouette scoring (recon/fit/silhouette_score.h): the template body scored against
// 8 views of 1024x1024 (the default ring rig), at the search resolution (4x coarser) and at full
// resolution, with the two model-mask renderers (kRaster: silhouettes filled from the contour
// of the camera-facing faces; kEmbree: one ray per pixel centre in the model's box) and the
// rasteriser drawing every face (no culling). Also: posing plus scoring, many candidates in
// parallel as a pose search runs them, and building the target. Target: well under 1 ms per
// 8-view evaluation at the search resolution.
//
// And the fit itself, on a subject that is not the template (the template reshaped: 1.62 m,
// heavy thighs and chest, short upper arms, long shanks) in 10 poses of the built-in motion,
// masks rasterised in the 8 views, hulls at 1 cm: BM_PoseFromNothing (one frame, target <= 5 s)
// and BM_Personalise (the shape over 10 frames from their found poses, target <= 30 s), on 2
// cores, wall-clock time. BM_KeyFramePose: a tracking key frame's search from nothing with the
// subject's own body; BM_TrackedFrameSolve: tracking's per-frame solve from the frame before.
// Run: build/bin/fit_benchmark
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <utility>
#include <vector>

#include "model/body_template.h"
#include "model/kinematics.h"
#include "model/shape_deform.h"
#include "recon/camera/rig.h"
#include "recon/fit/pose_init.h"
#include "recon/fit/shape_fit.h"
#include "recon/fit/silhouette_score.h"
#include "recon/hull/visual_hull.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/raycast/ray_caster.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"
#include "recon/track/track_stage.h"

#include "tests/support/subjects.h"
#include "tools/benchmarks/benchmark_support.h"

namespace mocap {
namespace {

struct Scene {
  BodyModel body;
  std::vector<Camera> cameras;
  std::vector<cv::Mat> masks;          // of the first pose
  std::vector<Eigen::VectorXd> poses;  // candidates: the truth and poses near it
  std::vector<TriMesh> meshes;         // the candidates posed
};

using bench::Die;

const Scene& GetScene() {
  static const Scene scene = [] {
    Scene s;
    auto body = MakeTemplateBody();
    if (!body.ok()) Die(body.status());
    s.body = std::move(body).value();
    s.cameras = MakeRingRig(RingRigOptions());
    ProceduralMotionOptions po;
    po.num_frames = 16;
    auto poses = MakeProceduralMotion(s.body.skeleton, po);
    if (!poses.ok()) Die(poses.status());
    s.poses = *poses;
    auto renderer =
        SceneRenderer::Create(s.cameras, s.body.rest_mesh, s.body.part_labels, RenderOptions());
    if (!renderer.ok()) Die(renderer.status());
    std::vector<RenderedView> views;
    const Status st = (*renderer)->Render(s.body.PosedVertices(s.poses[0]), 1.0, &views);
    if (!st.ok()) Die(st);
    for (const RenderedView& v : views) s.masks.push_back(v.mask);
    for (const auto& q : s.poses) s.meshes.push_back(s.body.PosedMesh(q));
    return s;
  }();
  return scene;
}

SilhouetteTarget MakeTarget(ModelMaskRenderer renderer, bool cull) {
  const Scene& s = GetScene();
  SilhouetteTargetOptions o;
  o.renderer = renderer;
  o.cull_back_faces = cull;
  auto t = SilhouetteTarget::Create(s.cameras, s.masks, o);
  if (!t.ok()) Die(t.status());
  return std::move(t).value();
}

// Args: resolution (0 search, 1 full), renderer (0 raster, 1 Embree, 2 raster without culling).
void BM_ScoreMesh(benchmark::State& state) {
  const Scene& s = GetScene();
  const ScoreResolution res =
      state.range(0) == 0 ? ScoreResolution::kSearch : ScoreResolution::kFull;
  const int r = static_cast<int>(state.range(1));
  const SilhouetteTarget target =
      MakeTarget(r == 1 ? ModelMaskRenderer::kEmbree : ModelMaskRenderer::kRaster, r != 2);
  SilhouetteScratch scratch;
  size_t i = 0;
  double iou = 0;
  for (auto _ : state) {
    const SilhouetteScore score = ScoreMesh(target, s.meshes[i++ % s.meshes.size()], res, &scratch);
    iou += score.mean_iou;
    benchmark::DoNotOptimize(score.cost);
  }
  state.counters["mean_iou"] = iou / static_cast<double>(state.iterations());
  state.counters["views"] = target.num_views();
}
BENCHMARK(BM_ScoreMesh)
    ->ArgsProduct({{0, 1}, {0, 1, 2}})
    ->ArgNames({"full", "renderer"})
    ->Unit(benchmark::kMillisecond);

// What a search pays per candidate: skinning the template at a pose, then scoring it.
void BM_PoseAndScore(benchmark::State& state) {
  const Scene& s = GetScene();
  const SilhouetteTarget target = MakeTarget(ModelMaskRenderer::kRaster, true);
  SilhouetteScratch scratch;
  size_t i = 0;
  for (auto _ : state) {
    const TriMesh mesh = s.body.PosedMesh(s.poses[i++ % s.poses.size()]);
    benchmark::DoNotOptimize(ScoreMesh(target, mesh, ScoreResolution::kSearch, &scratch).cost);
  }
}
BENCHMARK(BM_PoseAndScore)->Unit(benchmark::kMillisecond);

// Candidates scored in an OpenMP loop (the thread-local scratch of ScoreMesh's short form);
// the time per candidate is the real time divided by 64.
void BM_ScoreCandidatesParallel(benchmark::State& state) {
  const Scene& s = GetScene();
  const SilhouetteTarget target = MakeTarget(ModelMaskRenderer::kRaster, true);
  constexpr int kCandidates = 64;
  std::vector<double> costs(kCandidates);
  for (auto _ : state) {
#pragma omp parallel for schedule(dynamic, 4)
    for (int c = 0; c < kCandidates; ++c) {
      costs[c] = ScoreMesh(target, s.meshes[c % s.meshes.size()]).cost;
    }
    benchmark::DoNotOptimize(costs.data());
  }
  state.SetItemsProcessed(state.iterations() * kCandidates);
}
BENCHMARK(BM_ScoreCandidatesParallel)->Unit(benchmark::kMillisecond)->UseRealTime();

// Distance transforms, contours and downsampled masks of 8 views.
void BM_CreateTarget(benchmark::State& state) {
  const Scene& s = GetScene();
  for (auto _ : state) {
    auto t = SilhouetteTarget::Create(s.cameras, s.masks);
    if (!t.ok()) {
      state.SkipWithError(t.status().ToString().c_str());
      return;
    }
    benchmark::DoNotOptimize(t->num_views());
  }
}
BENCHMARK(BM_CreateTarget)->Unit(benchmark::kMillisecond)->UseRealTime();

// The fit's frames: the subject in 10 poses, with masks, hulls and targets.
struct FitScene {
  BodyModel subject;
  std::vector<HullResult> hulls;
  std::vector<std::unique_ptr<RayCaster>> casters;
  std::vector<SilhouetteTarget> targets;
  std::vector<Eigen::VectorXd> found;  // poses from nothing, filled by the first benchmark run
};

FitScene& GetFitScene() {
  static FitScene* scene = [] {
    auto* f = new FitScene;
    const Scene& s = GetScene();
    const ShapeParams shape = testing::FarFromDefaultShape();
    auto subject = ReshapeBody(s.body, ShapeParams(), shape);
    if (!subject.ok()) Die(subject.status());
    f->subject = std::move(subject).value();
    ProceduralMotionOptions po;
    po.num_frames = 90;
    auto poses = MakeProceduralMotion(f->subject.skeleton, po);
    if (!poses.ok()) Die(poses.status());
    VisualHullOptions ho;
    ho.voxel_size = 0.01;
    for (int k = 0; k < 10; ++k) {
      const TriMesh posed = f->subject.PosedMesh((*poses)[9 * k]);
      std::vector<cv::Mat> masks;
      for (const Camera& c : s.cameras) masks.push_back(RasteriseSilhouette(c, posed));
      auto hull = ComputeVisualHull(s.cameras, masks, ho);
      if (!hull.ok()) Die(hull.status());
      f->hulls.push_back(std::move(hull).value());
      auto target = SilhouetteTarget::Create(s.cameras, masks);
      if (!target.ok()) Die(target.status());
      f->targets.push_back(std::move(target).value());
    }
    for (const HullResult& h : f->hulls) {
      auto caster = RayCaster::Create(h.mesh);
      if (!caster.ok()) Die(caster.status());
      f->casters.push_back(std::move(caster).value());
    }
    return f;
  }();
  return *scene;
}

// The pose of `body` from nothing in the scene's frames in turn, one a benchmark iteration.
void SearchFrames(benchmark::State& state, const FitScene& f, const BodyModel& body,
                  const PoseInitOptions& options) {
  int k = 0;
  for (auto _ : state) {
    PoseInitData data;
    data.hull = &f.hulls[k].mesh;
    data.hull_caster = f.casters[k].get();
    data.target = &f.targets[k];
    auto r = InitialisePose(body, data, options);
    if (!r.ok()) Die(r.status());
    benchmark::DoNotOptimize(r->q);
    k = (k + 1) % static_cast<int>(f.hulls.size());
  }
}

// The shape `mocap fit` starts from: the template's proportions at the subject's stature.
ShapeParams StartingShape() {
  ShapeParams initial;
  initial.stature = 1.62;
  return initial;
}

// The template reshaped to StartingShape(), the body `mocap fit` searches poses with.
BodyModel StartingBody() {
  auto body = ReshapeBody(GetScene().body, ShapeParams(), StartingShape());
  if (!body.ok()) Die(body.status());
  return std::move(body).value();
}

// Pose from nothing in one frame (the template at the subject's stature, as `mocap fit` uses).
void BM_PoseFromNothing(benchmark::State& state) {
  FitScene& f = GetFitScene();
  SearchFrames(state, f, StartingBody(), PoseInitOptions());
}
BENCHMARK(BM_PoseFromNothing)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(3);

// A tracking key frame's pose from nothing (the track stage's options: no limb search), with
// the subject's own body, over the 10 frames in turn. Its time is what a key frame adds to
// tracking (track_benchmark's key_frame_ms spreads it over the frames).
void BM_KeyFramePose(benchmark::State& state) {
  FitScene& f = GetFitScene();
  SearchFrames(state, f, f.subject, TrackStageOptions().init);
}
BENCHMARK(BM_KeyFramePose)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(10);

// Tracking's per-frame solve (the track stage's refine options: one thread, two short passes,
// the temporal term): the subject in 10 frames of the built-in motion, each solved from the
// pose of the frame before it as the prediction, against its hull at the track stage's cells
// and its silhouettes at the track stage's boundary stride. Counters: solve_ms, a frame, and of
// it correspondences_ms (the searches) and solver_ms (Ceres); solver_iterations, a frame (both
// passes); error_mm, the mean joint error of the solved poses against the truth (a check that a
// faster solve still finds the poses).
void BM_TrackedFrameSolve(benchmark::State& state) {
  struct TrackScene {
    std::vector<HullResult> hulls;
    std::vector<std::unique_ptr<RayCaster>> casters;
    std::vector<SilhouetteTarget> targets;
    std::vector<Eigen::VectorXd> predicted, truth;
  };
  static TrackScene* scene = [] {
    auto* t = new TrackScene;
    const FitScene& f = GetFitScene();
    const Scene& s = GetScene();
    const TrackStageOptions track;
    ProceduralMotionOptions po;
    po.num_frames = 92;
    auto poses = MakeProceduralMotion(f.subject.skeleton, po);
    if (!poses.ok()) Die(poses.status());
    SilhouetteTargetOptions to;
    to.boundary_stride = track.boundary_stride;
    for (int k = 0; k < 10; ++k) {
      const int frame = 9 * k + 1;
      const TriMesh posed = f.subject.PosedMesh((*poses)[frame]);
      std::vector<cv::Mat> masks;
      for (const Camera& c : s.cameras) masks.push_back(RasteriseSilhouette(c, posed));
      auto hull = ComputeVisualHull(s.cameras, masks, track.hull);
      if (!hull.ok()) Die(hull.status());
      auto caster = RayCaster::Create(hull->mesh);
      if (!caster.ok()) Die(caster.status());
      auto target = SilhouetteTarget::Create(s.cameras, masks, to);
      if (!target.ok()) Die(target.status());
      t->hulls.push_back(std::move(hull).value());
      t->casters.push_back(std::move(caster).value());
      t->targets.push_back(std::move(target).value());
      t->predicted.push_back((*poses)[frame - 1]);
      t->truth.push_back((*poses)[frame]);
    }
    return t;
  }();
  const FitScene& f = GetFitScene();
  auto refiner = PoseRefiner::Create(f.subject);
  if (!refiner.ok()) Die(refiner.status());
  const PoseRefineOptions options = TrackStageOptions().refine;
  const int n = static_cast<int>(scene->hulls.size());
  double error = 0, seconds = 0, correspondences = 0, solver = 0;
  int solves = 0, iterations = 0;
  for (auto _ : state) {
    error = 0;
    for (int k = 0; k < n; ++k) {
      const auto start = std::chrono::steady_clock::now();
      PoseFitData data =
          MakePoseFitData(&scene->hulls[k].mesh, scene->casters[k].get(), scene->targets[k]);
      data.temporal_reference = &scene->predicted[k];
      auto r = (*refiner)->Refine(scene->predicted[k], data, options);
      seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      ++solves;
      if (!r.ok()) Die(r.status());
      correspondences += r->correspondence_seconds;
      solver += r->solver_seconds;
      iterations += r->solver_iterations;
      const Points3 a = ForwardKinematics(f.subject.skeleton, r->q).JointPositions();
      const Points3 b = ForwardKinematics(f.subject.skeleton, scene->truth[k]).JointPositions();
      error += (a - b).rowwise().norm().mean() / n;
    }
  }
  state.counters["solve_ms"] = 1000 * seconds / std::max(1, solves);
  state.counters["correspondences_ms"] = 1000 * correspondences / std::max(1, solves);
  state.counters["solver_ms"] = 1000 * solver / std::max(1, solves);
  state.counters["solver_iterations"] = static_cast<double>(iterations) / std::max(1, solves);
  state.counters["error_mm"] = 1000 * error;
}
BENCHMARK(BM_TrackedFrameSolve)->Unit(benchmark::kMillisecond)->UseRealTime();

// The shape over 10 frames from their poses found from nothing.
void BM_Personalise(benchmark::State& state) {
  FitScene& f = GetFitScene();
  const BodyModel body = StartingBody();
  std::vector<ShapeFitFrame> frames;
  for (size_t k = 0; k < f.hulls.size(); ++k) {
    PoseInitData data;
    data.hull = &f.hulls[k].mesh;
    data.hull_caster = f.casters[k].get();
    data.target = &f.targets[k];
    auto r = InitialisePose(body, data);
    if (!r.ok()) Die(r.status());
    ShapeFitFrame frame;
    frame.frame = static_cast<int>(k);
    frame.hull = data.hull;
    frame.hull_caster = data.hull_caster;
    frame.target = data.target;
    frame.q = r->q;
    frames.push_back(frame);
  }
  for (auto _ : state) {
    auto r = FitShape(GetScene().body, ShapeParams(), StartingShape(), frames);
    if (!r.ok()) Die(r.status());
    state.counters["poses_s"] = r->seconds_poses;
    state.counters["parameters_s"] = r->seconds_shape;
    state.counters["displacement_s"] = r->seconds_displacement;
    benchmark::DoNotOptimize(r->shape);
  }
}
BENCHMARK(BM_Personalise)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1);

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
