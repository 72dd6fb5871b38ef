// Speed of a frame's masks (recon/silhouette/frame_masks.h): a synthetic capture of 8 views of
// 1024x1024 with the realistic options (image noise, lighting drift, shadows, mask noise: jitter,
// speckle, holes; JPEG frames, PNG masks, background plates). Per frame of all 8 views, with the
// views in parallel as FrameMasks reads them:
//   BM_CaptureMasks       FrameMasks::Masks(k, clean = true) from the capture's masks/
//   BM_CaptureMasksRead   decoding the masks only (Capture::Mask), the floor of the above
//   BM_CaptureMasksClean  CleanMask on decoded masks only
//   BM_PlateSilhouettes   FrameMasks::Masks(k, true) from the images and the plates
//   BM_ImagesRead         decoding the images only (Capture::Image), the floor of the above
//   BM_PlateCompute       SilhouetteFromPlate on decoded images only (refined: JPEG frames)
//   BM_LearnedSilhouettes FrameMasks::Masks(k, true) from the images, learned background
//   BM_LearnedCompute     BackgroundModel::Mask on decoded images only
// Counters ms_per_frame: wall time per frame of 8 views; cpu_ms_per_frame: CPU time of all
// threads per frame. Target: masks from masks/ <= 20 ms of wall time on 2 cores.
// Run: build/bin/masks_benchmark [--benchmark_filter=...]; the capture is rendered into
// $TMPDIR (or /tmp)/mocap_track_benchmark_100 once (the one track_benchmark renders) and reused.
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <vector>

#include "recon/capture/capture.h"
#include "recon/silhouette/frame_masks.h"
#include "recon/silhouette/silhouette.h"
#include "recon/silhouette/silhouette_stage.h"
#include "recon/synth/synth_capture.h"

#include "tools/benchmarks/benchmark_support.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr int kDecodedFrames = 4;  // frames held decoded for the compute-only benchmarks
constexpr int kLearnFrames = 12;   // frames the learned background is learned from

using bench::Die;

// The capture of track_benchmark's 100-frame clip (same options), rendered when missing.
fs::path CapturePath() { return bench::RealisticCapture(100); }

const Capture& TheCapture() {
  static const Capture* capture = [] {
    auto c = Capture::Open(CapturePath());
    if (!c.ok()) Die(c.status());
    return new Capture(std::move(c).value());
  }();
  return *capture;
}

double Ms(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// CPU time of the whole process, all threads (ms).
double ProcessCpuMs() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return 1e3 * t.tv_sec + 1e-6 * t.tv_nsec;
}

// Runs `frame(k)` for frames k = 0, 1, ... (cycling) and reports the wall time per frame and the
// CPU time per frame of all threads (which a machine shared with other work inflates less).
template <typename F>
void TimeFrames(benchmark::State& state, int num_frames, F&& frame) {
  double total_ms = 0, cpu_ms = 0;
  int k = 0;
  for (auto _ : state) {
    const auto t0 = Clock::now();
    const double c0 = ProcessCpuMs();
    frame(k);
    total_ms += Ms(t0);
    cpu_ms += ProcessCpuMs() - c0;
    k = (k + 1) % num_frames;
  }
  const double n = static_cast<double>(std::max<int64_t>(1, state.iterations()));
  state.counters["ms_per_frame"] = total_ms / n;
  state.counters["cpu_ms_per_frame"] = cpu_ms / n;
}

// Every view's result of `per_view(c)` (a Result<cv::Mat>), the views in parallel.
template <typename F>
std::vector<cv::Mat> AllViews(int nc, F&& per_view) {
  std::vector<cv::Mat> out(nc);
  std::vector<Status> errors(nc);
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < nc; ++c) {
    Result<cv::Mat> m = per_view(c);
    if (m.ok()) {
      out[c] = std::move(m).value();
    } else {
      errors[c] = m.status();
    }
  }
  for (const Status& e : errors) {
    if (!e.ok()) Die(e);
  }
  return out;
}

void MasksOf(benchmark::State& state, MaskSource source, const SilhouetteStageOptions& options) {
  const Capture& capture = TheCapture();
  auto masks = FrameMasks::Create(capture, source, options);
  if (!masks.ok()) Die(masks.status());
  double area = 0;
  TimeFrames(state, capture.num_frames(), [&](int k) {
    auto m = (*masks)->Masks(k, true);
    if (!m.ok()) Die(m.status());
    area += cv::countNonZero(m->front());
    benchmark::DoNotOptimize(m->data());
  });
  state.counters["view0_area_px"] = area / std::max<int64_t>(1, state.iterations());
}

void BM_CaptureMasks(benchmark::State& state) {
  MasksOf(state, MaskSource::kMasks, SilhouetteStageOptions());
}
BENCHMARK(BM_CaptureMasks)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_CaptureMasksRead(benchmark::State& state) {
  const Capture& capture = TheCapture();
  TimeFrames(state, capture.num_frames(), [&](int k) {
    auto m = AllViews(capture.num_cameras(), [&](int c) { return capture.Mask(c, k); });
    benchmark::DoNotOptimize(m.data());
  });
}
BENCHMARK(BM_CaptureMasksRead)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_CaptureMasksClean(benchmark::State& state) {
  const Capture& capture = TheCapture();
  const int nc = capture.num_cameras();
  std::vector<std::vector<cv::Mat>> decoded;
  decoded.reserve(kDecodedFrames);
  for (int k = 0; k < kDecodedFrames; ++k) {
    decoded.push_back(AllViews(nc, [&](int c) { return capture.Mask(c, k); }));
  }
  const SilhouetteOptions options = SilhouetteStageOptions().plate;
  TimeFrames(state, kDecodedFrames, [&](int k) {
    auto m = AllViews(nc, [&](int c) -> Result<cv::Mat> {
      cv::Mat clean = CleanMask(decoded[k][c], options);
      if (clean.empty()) return Internal("CleanMask failed");
      return clean;
    });
    benchmark::DoNotOptimize(m.data());
  });
}
BENCHMARK(BM_CaptureMasksClean)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PlateSilhouettes(benchmark::State& state) {
  MasksOf(state, MaskSource::kImages, SilhouetteStageOptions());
}
BENCHMARK(BM_PlateSilhouettes)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ImagesRead(benchmark::State& state) {
  const Capture& capture = TheCapture();
  TimeFrames(state, capture.num_frames(), [&](int k) {
    auto m = AllViews(capture.num_cameras(), [&](int c) { return capture.Image(c, k); });
    benchmark::DoNotOptimize(m.data());
  });
}
BENCHMARK(BM_ImagesRead)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PlateCompute(benchmark::State& state) {
  const Capture& capture = TheCapture();
  const int nc = capture.num_cameras();
  std::vector<std::vector<cv::Mat>> decoded;
  decoded.reserve(kDecodedFrames);
  for (int k = 0; k < kDecodedFrames; ++k) {
    decoded.push_back(AllViews(nc, [&](int c) { return capture.Image(c, k); }));
  }
  const std::vector<cv::Mat> plates = AllViews(nc, [&](int c) { return capture.Background(c); });
  // The options SilhouetteSource gives a camera with JPEG frames.
  const SilhouetteStageOptions stage;
  SilhouetteOptions options = stage.plate;
  if (options.refine_band == 0) options.refine_band = stage.lossy_refine_band;
  TimeFrames(state, kDecodedFrames, [&](int k) {
    auto m =
        AllViews(nc, [&](int c) { return SilhouetteFromPlate(decoded[k][c], plates[c], options); });
    benchmark::DoNotOptimize(m.data());
  });
}
BENCHMARK(BM_PlateCompute)->Unit(benchmark::kMillisecond)->UseRealTime();

SilhouetteStageOptions LearnedOptions() {
  SilhouetteStageOptions options;
  options.use_plates = false;
  options.learn_frames = kLearnFrames;
  return options;
}

void BM_LearnedSilhouettes(benchmark::State& state) {
  MasksOf(state, MaskSource::kImages, LearnedOptions());
}
BENCHMARK(BM_LearnedSilhouettes)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_LearnedCompute(benchmark::State& state) {
  const Capture& capture = TheCapture();
  const int nc = capture.num_cameras();
  const int n = capture.num_frames();
  // The models SilhouetteSource learns for cameras without plates, with JPEG frames.
  const SilhouetteStageOptions stage = LearnedOptions();
  BackgroundModelOptions learned = stage.learned;
  learned.history = kLearnFrames;
  if (learned.clean.refine_band == 0) learned.clean.refine_band = stage.lossy_refine_band;
  std::vector<std::unique_ptr<BackgroundModel>> models(nc);
  for (int c = 0; c < nc; ++c) {
    auto model = BackgroundModel::Create(learned);
    if (!model.ok()) Die(model.status());
    models[c] = std::move(model).value();
    for (int s = 0; s < kLearnFrames; ++s) {
      auto image =
          capture.Image(c, static_cast<int>(static_cast<long>(s) * (n - 1) / (kLearnFrames - 1)));
      if (!image.ok()) Die(image.status());
      const Status learnt = models[c]->Learn(*image);
      if (!learnt.ok()) Die(learnt);
    }
    const Status finished = models[c]->Finish();
    if (!finished.ok()) Die(finished);
  }
  std::vector<std::vector<cv::Mat>> decoded;
  decoded.reserve(kDecodedFrames);
  for (int k = 0; k < kDecodedFrames; ++k) {
    decoded.push_back(AllViews(nc, [&](int c) { return capture.Image(c, k); }));
  }
  TimeFrames(state, kDecodedFrames, [&](int k) {
    auto m = AllViews(nc, [&](int c) { return models[c]->Mask(decoded[k][c]); });
    benchmark::DoNotOptimize(m.data());
  });
}
BENCHMARK(BM_LearnedCompute)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
