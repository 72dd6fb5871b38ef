// Speed of the visual hull: 8 views of 1024x1024 (the default ring rig), 5 mm cells over a
// 2 m x 2 m x 2.2 m volume; the hierarchical hull (with and without the surface's remeshing)
// and plain dense carving of the same lattice. Target: <= 15 ms a frame for silhouettes + hull.
// Run: build/bin/hull_benchmark
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "model/body_template.h"
#include "recon/camera/rig.h"
#include "recon/hull/visual_hull.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

struct Scene {
  std::vector<Camera> cameras;
  std::vector<std::vector<cv::Mat>> masks;  // per frame, per camera
};

[[noreturn]] void Die(const Status& s) {
  std::fprintf(stderr, "%s\n", s.ToString().c_str());
  std::exit(1);
}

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
      for (const RenderedView& v : views) s.masks.back().push_back(v.mask);
    }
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

// Arg: 1 = the surface remeshed to 1 cm edges (collapse + isotropic remeshing), 0 = the
// marching-tetrahedra surface as extracted (the default).
void BM_VisualHull(benchmark::State& state) {
  const Scene& s = GetScene();
  VisualHullOptions o = BenchmarkOptions();
  o.surface.target_edge_length = state.range(0) == 0 ? 0.0 : 0.01;
  HullTimings sum;
  double tested = 0, occupied = 0, faces = 0;
  std::vector<double> per_level;
  size_t i = 0, n = 0;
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
}
BENCHMARK(BM_VisualHull)
    ->Arg(0)
    ->Arg(1)
    ->ArgName("remesh")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Every lattice point of the same volume tested in every view (17.6 million points).
void BM_DenseCarve(benchmark::State& state) {
  const Scene& s = GetScene();
  const VisualHullOptions o = BenchmarkOptions();
  double occupied = 0;
  size_t i = 0, n = 0;
  for (auto _ : state) {
    auto dense = DenseCarve(s.cameras, s.masks[i++ % s.masks.size()], o);
    if (!dense.ok()) {
      state.SkipWithError(dense.status().ToString().c_str());
      return;
    }
    occupied += static_cast<double>(dense->occupied_cells);
    ++n;
    benchmark::DoNotOptimize(dense->occupied.data());
  }
  if (n > 0) state.counters["occupied"] = occupied / n;
}
BENCHMARK(BM_DenseCarve)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
