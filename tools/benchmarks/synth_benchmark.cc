// Rendering speed of synthetic captures: 8 views of 1024x1024 per frame (target < 200 ms on
// 2 cores). Run: build/bin/synth_benchmark
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>

#include "model/body_template.h"
#include "recon/camera/rig.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

struct Scene {
  BodyModel body;
  std::vector<Camera> cameras;
  std::vector<Points3> frames;
};

const Scene& GetScene() {
  static const Scene scene = [] {
    Scene s;
    auto body = MakeTemplateBody();
    if (!body.ok()) {
      std::fprintf(stderr, "%s\n", body.status().ToString().c_str());
      std::exit(1);
    }
    s.body = std::move(body).value();
    s.cameras = MakeRingRig(RingRigOptions());
    ProceduralMotionOptions po;
    po.num_frames = 30;
    auto poses = MakeProceduralMotion(s.body.skeleton, po);
    for (const auto& q : *poses) s.frames.push_back(s.body.PosedVertices(q));
    return s;
  }();
  return scene;
}

void BM_RenderFrame(benchmark::State& state) {
  const Scene& s = GetScene();
  RenderOptions ro;
  ro.shadows = state.range(0) != 0;
  auto renderer = SceneRenderer::Create(s.cameras, s.body.rest_mesh, s.body.part_labels, ro);
  if (!renderer.ok()) {
    state.SkipWithError(renderer.status().ToString().c_str());
    return;
  }
  std::vector<RenderedView> views;
  size_t i = 0;
  for (auto _ : state) {
    const Status st = (*renderer)->Render(s.frames[i++ % s.frames.size()], 1.0, &views);
    if (!st.ok()) state.SkipWithError(st.ToString().c_str());
    benchmark::DoNotOptimize(views.data());
  }
  state.counters["views"] = static_cast<double>(s.cameras.size());
  state.counters["vertices"] = s.body.rest_mesh.num_vertices();
}
BENCHMARK(BM_RenderFrame)
    ->Arg(0)
    ->Arg(1)
    ->ArgName("shadows")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
