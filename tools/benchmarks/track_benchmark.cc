// Speed of tracking and of the whole pipeline (recon/track/track_stage.h, recon/pipeline): a
// synthetic capture of the template reshaped (1.62 m, heavy thighs and chest, short upper arms,
// long shanks) in the built-in motion, 8 views of 1024x1024 with the realistic options, fitted
// once (4 fit frames), then tracked through clips of 100, 200 and 400 frames. Counters per
// frame, after the first: track_ms (tracking beyond the hull: the solver's data, prediction,
// solve, contacts, scoring), hull_ms, masks_ms (these overlap: the next frame is prepared while
// one is solved), wall_ms (elapsed), key_frame_ms (the key frames' share of it), limb_searches
// and limb_search_ms (frames searched limb by limb, and their share of track_ms); frames_per_s
// of tracking with masks and hulls, from the elapsed time;
// drift_corrections (key frames whose pose replaced the tracked one); peak_rss_mb (the
// process's peak resident memory); and valid. Targets: tracking <= 20 ms a
// frame, >= 10 frames a second in all, <= 1 GB, cost linear in frames.
// Run: build/bin/track_benchmark [--benchmark_filter=...]; the captures are rendered into
// $TMPDIR (or /tmp)/mocap_track_benchmark_N once and reused.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>

#include "recon/capture/capture.h"
#include "recon/fit/fit_stage.h"
#include "recon/synth/synth_capture.h"
#include "recon/track/track_stage.h"

#include "tools/benchmarks/benchmark_support.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

using bench::Die;

fs::path CaptureOf(int frames) { return bench::RealisticCapture(frames); }

// The fitted body and poses of a capture, once per clip length.
const FitStageReport& FitOf(int frames, const Capture& capture) {
  static std::map<int, FitStageReport> fits;
  auto it = fits.find(frames);
  if (it != fits.end()) return it->second;
  FitStageOptions fo;
  fo.fit_frames = 4;
  fo.write_overlays = false;
  auto fit = RunFit(capture, fo, CaptureOf(frames) / "benchmark_fit");
  if (!fit.ok()) Die(fit.status());
  return fits.emplace(frames, std::move(fit).value()).first->second;
}

double PeakRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

void BM_TrackClip(benchmark::State& state) {
  const int frames = static_cast<int>(state.range(0));
  auto capture = Capture::Open(CaptureOf(frames));
  if (!capture.ok()) Die(capture.status());
  const FitStageReport& fit = FitOf(frames, *capture);
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : fit.frames) initial.emplace_back(f.frame, f.q);
  TrackStageReport last;
  for (auto _ : state) {
    auto track = RunTrack(*capture, fit.body, initial, TrackStageOptions());
    if (!track.ok()) Die(track.status());
    last = std::move(track).value();
  }
  // After the first frame, which is initialised from the fit. The steps' times (track: the
  // solver's data, prediction, solve, contacts, scoring) overlap, as the next frame is prepared
  // while one is solved; wall_ms is the elapsed time per frame, and frames_per_s its inverse.
  double track = 0, hull = 0, masks = 0, wall = 0, key = 0, limb = 0;
  int drift_corrections = 0, limb_searches = 0;
  for (size_t k = 1; k < last.frames.size(); ++k) {
    drift_corrections += last.frames[k].drift_window > 0 ? 1 : 0;
    if (last.frames[k].limbs_searched) {
      ++limb_searches;
      limb += last.frames[k].seconds_track;
    }
    track += last.frames[k].seconds_track;
    hull += last.frames[k].seconds_hull;
    masks += last.frames[k].seconds_masks;
    wall += last.frames[k].seconds_wall;
    if (last.frames[k].key_frame) key += last.frames[k].seconds_wall;
  }
  const double n = std::max<size_t>(1, last.frames.size() - 1);
  state.counters["track_ms"] = 1000 * track / n;
  state.counters["hull_ms"] = 1000 * hull / n;
  state.counters["masks_ms"] = 1000 * masks / n;
  state.counters["wall_ms"] = 1000 * wall / n;
  // The key frames' global fits, spread over all frames.
  state.counters["key_frame_ms"] = 1000 * key / n;
  state.counters["frames_per_s"] = n / std::max(1e-9, wall);
  state.counters["key_frames"] = last.key_frames;
  // Frames whose agreement dropped enough for the limb search, and their tracking time spread
  // over all frames (part of track_ms).
  state.counters["limb_searches"] = limb_searches;
  state.counters["limb_search_ms"] = 1000 * limb / n;
  // Key frames whose pose replaced the tracked one, the correction spread by the batch solve.
  state.counters["drift_corrections"] = drift_corrections;
  state.counters["valid"] = static_cast<double>(last.valid_frames) / last.frames.size();
  state.counters["peak_rss_mb"] = PeakRssMb();
}
BENCHMARK(BM_TrackClip)
    ->Arg(100)
    ->Arg(200)
    ->Arg(400)
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();

}  // namespace
}  // namespace mocap

BENCHMARK_MAIN();
