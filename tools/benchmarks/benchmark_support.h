// What the benchmarks share: failing loudly, and the realistic synthetic capture that the
// tracking and mask benchmarks read.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "model/status.h"
#include "recon/synth/synth_capture.h"

namespace mocap::bench {

// Prints the status and ends the benchmark process.
[[noreturn]] inline void Die(const Status& s) {
  std::fprintf(stderr, "%s\n", s.ToString().c_str());
  std::exit(1);
}

// A capture of `frames` frames of the template reshaped (1.62 m, heavy thighs and chest, short
// upper arms, long shanks) in the built-in motion, 8 views of 1024x1024 with the realistic
// options: rendered into $TMPDIR (or /tmp)/mocap_track_benchmark_N once and reused.
inline std::filesystem::path RealisticCapture(int frames) {
  const char* tmp = std::getenv("TMPDIR");
  const std::filesystem::path dir = std::filesystem::path(tmp ? tmp : "/tmp") /
                                    ("mocap_track_benchmark_" + std::to_string(frames));
  if (std::filesystem::is_regular_file(dir / "capture.json")) return dir;
  SynthOptions so;
  so.out_dir = dir;
  so.num_frames = frames;
  so.EnableRealism();
  so.shape.stature = 1.62;
  so.shape.thigh_girth = 1.2;
  so.shape.chest_girth = 1.15;
  so.shape.upper_arm_length = 0.92;
  so.shape.shank_length = 1.07;
  so.write_truth_meshes = false;
  auto summary = WriteSyntheticCapture(so);
  if (!summary.ok()) Die(summary.status());
  return dir;
}

}  // namespace mocap::bench
