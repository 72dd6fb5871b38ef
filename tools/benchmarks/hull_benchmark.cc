// Speed of the visual hull: 8 views of 1024x1024 (the default ring rig), 5 mm cells over a
// 2 m x 2 m x 2.2 m volume; silhouettes (differencing against the clean plates) and the hull
// from them, a frame at a time; the hierarchical hull alone on the renderer's exact masks (with
// and without the surface's remeshing); and plain dense carving of the same lattice, which
// reports its speed against the hull's of the same run. Target: <= 15 ms a frame for
// silhouettes + hull on 2 cores.
// Run: build/bin/hull_benchmark
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "model/body_template.h"
#include "recon/camera/rig.h"
#include "recon/hull/visual_hull.h"
#include "recon/silhouette/silhouette.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

#include "tools/benchmarks/benchmark_support.h"

namespace mocap {
namespace {

struct Scene {
  std::vector<Camera> cameras;
  std::vector<std::vector<cv::Mat>> masks;   // per frame, per camera: the exact silhouettes
  std::vector<std::vector<cv::Mat>> images;  // per frame, per camera: the colour images
  std::vector<cv::Mat> plates;               // per camera: the clean background plates
};

using bench::Die;

const Scene& GetScene() {
  static const Scene scene = [] {
    Scene s;
    auto body = MakeTemplateBody();
    if (!body.ok()) Die(body.status());
    s.cameras = MakeRingRig(RingRigOptions());
    ProceduralMotionOptions po;
    po.num_frames = 10;
    po.circle_radius = 0.5;  // inside the 2 m x 2 m volume
    auto poses = MakeProceduralMotion(body->skeleton, po);
    if (!poses.ok()) Die(poses.status());
    auto renderer =
        SceneRenderer::Create(s.cameras, body->rest_mesh, body->part_labels, RenderOptions());
    if (!renderer.ok()) Die(renderer.status());
    std::vector<RenderedView> views;
    for (const auto& q : *poses) {
      const Status st = (*renderer)->Render(body->PosedVertices(q), 1.0, &views);
      if (!st.ok()) Die(st);
      s.masks.emplace_back();
      s.images.emplace_back();
      for (const RenderedView& v : views) {
        s.masks.back().push_back(v.mask);
        s.images.back().push_back(v.colour);
      }
    }
    for (int c = 0; c < (*renderer)->num_cameras(); ++c) s.plates.push_back((*renderer)->Plate(c));
    return s;
  }();
  return scene;
}

VisualHullOptions BenchmarkOptions() {
  VisualHullOptions o;
  o.working_volume = Eigen::AlignedBox3d(Vec3(-1, -1, 0), Vec3(1, 1, 2.2));
  o.voxel_size = 0.005;
  return o;
}

// Minor page faults of the process so far. Fresh memory is costly on some virtual machines
// (about 18 us a 4 KiB page on the one these figures come from, 4.5 ms a MiB), so the hull keeps
// its working storage from one frame to the next; this shows what is left.
double PageFaults() {
  rusage u;
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_minflt);
}

// Mean wall-clock time of one hull on exact masks (seconds) and of its carving, from
// BM_VisualHull/remesh:0, for the dense carving's ratio.
double hull_seconds = 0, carve_seconds = 0;

// A frame from the colour images: the 8 silhouettes against the plates (default options, one
// view after another, each parallel inside), then the hull from them (default surface, no
// remeshing). The silhouettes' IoU against the exact masks checks that the hull gets real input.
void BM_SilhouettesAndHull(benchmark::State& state) {
  const Scene& s = GetScene();
  const VisualHullOptions o = BenchmarkOptions();
  const SilhouetteOptions so;
  double sil = 0, hull_total = 0, carve = 0, extract = 0, min_iou = 1, faces = 0;
  size_t f = 0, n = 0;
  std::vector<cv::Mat> masks(s.cameras.size());
  // A frame's masks, the views in parallel as the hull stage computes them.
  auto make_masks = [&](size_t frame) {
    std::vector<Status> errors(s.cameras.size());
#pragma omp parallel for schedule(dynamic)
    for (int c = 0; c < static_cast<int>(s.cameras.size()); ++c) {
      auto m = SilhouetteFromPlate(s.images[frame][c], s.plates[c], so);
      if (!m.ok()) {
        errors[c] = m.status();
        continue;
      }
      masks[c] = std::move(*m);
    }
    for (const Status& e : errors) MOCAP_RETURN_IF_ERROR(e);
    return Status::Ok();
  };
  // One frame first, untimed: the hull's first frame allocates its working storage (fresh pages
  // cost milliseconds a MiB here, see PageFaults), 0.6 s that would otherwise be the single timed
  // iteration of this benchmark.
  Status warm = make_masks(0);
  if (warm.ok()) warm = ComputeVisualHull(s.cameras, masks, o).status();
  if (!warm.ok()) {
    state.SkipWithError(warm.ToString().c_str());
    return;
  }
  const double faults0 = PageFaults();
  for (auto _ : state) {
    const size_t frame = f++ % s.images.size();
    const auto t0 = std::chrono::steady_clock::now();
    if (const Status st = make_masks(frame); !st.ok()) {
      state.SkipWithError(st.ToString().c_str());
      return;
    }
    sil += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    auto hull = ComputeVisualHull(s.cameras, masks, o);
    if (!hull.ok()) {
      state.SkipWithError(hull.status().ToString().c_str());
      return;
    }
    hull_total += hull->timings.total;
    carve += hull->timings.carve;
    extract += hull->timings.extract;
    faces += hull->mesh.num_faces();
    ++n;
    benchmark::DoNotOptimize(hull->mesh.V.data());
    state.PauseTiming();
    for (size_t c = 0; c < s.cameras.size(); ++c) {
      min_iou = std::min(min_iou, MaskIoU(masks[c], s.masks[frame][c]));
    }
    state.ResumeTiming();
  }
  if (n == 0) return;
  const double ms = 1e3 / static_cast<double>(n);
  state.counters["silhouettes_ms"] = sil * ms;
  state.counters["hull_ms"] = hull_total * ms;
  state.counters["carve_ms"] = carve * ms;
  state.counters["extract_ms"] = extract * ms;
  state.counters["faces"] = faces / n;
  state.counters["min_mask_iou"] = min_iou;
  state.counters["page_faults"] = (PageFaults() - faults0) / n;
}
BENCHMARK(BM_SilhouettesAndHull)->Unit(benchmark::kMillisecond)->UseRealTime();

// The hierarchical hull on exact masks with options `o`, its phases as counters.
void RunVisualHull(benchmark::State& state, const VisualHullOptions& o) {
  const Scene& s = GetScene();
  HullTimings sum;
  double tested = 0, occupied = 0, faces = 0;
  std::vector<double> per_level;
  size_t i = 0, n = 0;
  const double faults0 = PageFaults();
  for (auto _ : state) {
    auto hull = ComputeVisualHull(s.cameras, s.masks[i++ % s.masks.size()], o);
    if (!hull.ok()) {
      state.SkipWithError(hull.status().ToString().c_str());
      return;
    }
    const HullTimings& t = hull->timings;
    sum.distance_transforms += t.distance_transforms;
    sum.carve += t.carve;
    sum.grid += t.grid;
    sum.components += t.components;
    sum.extract += t.extract;
    sum.cleanup += t.cleanup;
    sum.remesh += t.remesh;
    sum.total += t.total;
    per_level.resize(hull->cells_tested.size(), 0.0);
    for (size_t l = 0; l < hull->cells_tested.size(); ++l) {
      tested += static_cast<double>(hull->cells_tested[l]);
      per_level[l] += static_cast<double>(hull->cells_tested[l]);
    }
    occupied += static_cast<double>(hull->occupied_cells);
    faces += hull->mesh.num_faces();
    ++n;
    benchmark::DoNotOptimize(hull->mesh.V.data());
  }
  if (n == 0) return;
  const double ms = 1e3 / static_cast<double>(n);
  state.counters["dt_ms"] = sum.distance_transforms * ms;
  state.counters["carve_ms"] = sum.carve * ms;
  state.counters["grid_ms"] = sum.grid * ms;
  state.counters["components_ms"] = sum.components * ms;
  state.counters["extract_ms"] = sum.extract * ms;
  state.counters["cleanup_ms"] = sum.cleanup * ms;
  state.counters["remesh_ms"] = sum.remesh * ms;
  state.counters["tested"] = tested / n;
  // Blocks tested at each level, from the coarsest (32 cells a side) to single lattice points.
  for (size_t l = 0; l < per_level.size(); ++l) {
    state.counters["tested_level" + std::to_string(l)] = per_level[l] / n;
  }
  state.counters["occupied"] = occupied / n;
  state.counters["faces"] = faces / n;
  state.counters["total_ms"] = sum.total * ms;
  state.counters["page_faults"] = (PageFaults() - faults0) / n;
  if (o.surface.target_edge_length == 0 && !o.exhaustive_evaluation) {
    hull_seconds = sum.total / n;
    carve_seconds = sum.carve / n;
  }
}

// Arg: 1 = the surface remeshed to 1 cm edges (collapse + isotropic remeshing), 0 = the
// marching-cubes surface as extracted (the default).
void BM_VisualHull(benchmark::State& state) {
  VisualHullOptions o = BenchmarkOptions();
  o.surface.target_edge_length = state.range(0) == 0 ? 0.0 : 0.01;
  RunVisualHull(state, o);
}
BENCHMARK(BM_VisualHull)
    ->Arg(0)
    ->Arg(1)
    ->ArgName("remesh")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The same hull (no remeshing) by the reference evaluation: every point on its own in every
// view, each block's views asked afresh (VisualHullOptions::exhaustive_evaluation); the same
// result, for the speed-up of the fast evaluation in the same run.
void BM_VisualHullReference(benchmark::State& state) {
  VisualHullOptions o = BenchmarkOptions();
  o.exhaustive_evaluation = true;
  RunVisualHull(state, o);
}
BENCHMARK(BM_VisualHullReference)->Unit(benchmark::kMillisecond)->UseRealTime();

// Every lattice point of the same volume tested in every view (17.6 million points).
void BM_DenseCarve(benchmark::State& state) {
  const Scene& s = GetScene();
  const VisualHullOptions o = BenchmarkOptions();
  double occupied = 0, seconds = 0;
  size_t i = 0, n = 0;
  for (auto _ : state) {
    auto dense = DenseCarve(s.cameras, s.masks[i++ % s.masks.size()], o);
    if (!dense.ok()) {
      state.SkipWithError(dense.status().ToString().c_str());
      return;
    }
    occupied += static_cast<double>(dense->occupied_cells);
    seconds += dense->seconds;
    ++n;
    benchmark::DoNotOptimize(dense->occupied.data());
  }
  if (n == 0) return;
  state.counters["occupied"] = occupied / n;
  // The speed-ups of this run: dense carving against the hierarchical carving, and against the
  // whole hull (carving, components and surface) on the same masks.
  const double dense_seconds = seconds / n;
  if (carve_seconds > 0) state.counters["x_carve"] = dense_seconds / carve_seconds;
  if (hull_seconds > 0) state.counters["x_hull"] = dense_seconds / hull_seconds;
}
BENCHMARK(BM_DenseCarve)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
