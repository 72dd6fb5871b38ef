// `mocap synth` and `mocap demo`.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>

#include "recon/eval/eval.h"
#include "recon/pipeline/pipeline.h"
#include "recon/synth/capture_check.h"
#include "recon/synth/synth_capture.h"
#include "tools/mocap/commands.h"
#include "tools/mocap/terminal_progress.h"

namespace mocap::cli {

namespace {

namespace fs = std::filesystem;

// The shared third-party data folder, if it can be found: $MOCAP_SHARED_DATA, else
// ../shared/data beside the source tree or the working directory.
fs::path FindSharedData() {
  if (const char* env = std::getenv("MOCAP_SHARED_DATA"); env != nullptr && *env != '\0') {
    return fs::path(env);
  }
  for (const fs::path& base : {fs::path(MOCAP_SOURCE_DIR), fs::current_path()}) {
    const fs::path p = base / ".." / "shared" / "data";
    if (fs::is_directory(p)) return fs::weakly_canonical(p);
  }
  return {};
}

struct SynthFlags {
  SynthOptions options;
  std::string subject = "template";
  std::vector<std::string> shape_overrides;  // name=value
  std::string distortion;                    // k1,k2,p1,p2,k3
  int resolution = 0;
  bool realistic = false;
  bool shadows = false;
  bool no_masks = false;
  bool no_truth_meshes = false;
  bool depth = false;
  bool labels = false;
};

void AddSynthFlags(CLI::App* cmd, SynthFlags* f) {
  SynthOptions& o = f->options;
  cmd->add_option("--subject", f->subject, "template | makehuman | gltf")
      ->check(CLI::IsMember({"template", "makehuman", "gltf"}))
      ->capture_default_str();
  cmd->add_option("--gltf", o.gltf_path, "glTF subject: a skinned .glb/.gltf file");
  cmd->add_option("--makehuman-dir", o.makehuman_dir,
                  "MakeHuman data folder (default: $MOCAP_SHARED_DATA/makehuman)");
  cmd->add_option("--target", o.makehuman_targets, "MakeHuman shape target file (repeatable)");
  cmd->add_option("--stature", o.shape.stature, "template subject's stature (m)")
      ->capture_default_str();
  cmd->add_option("--shape", f->shape_overrides,
                  "template shape parameter NAME=VALUE (repeatable), e.g. thigh_girth=1.2");
  cmd->add_option("--bvh", o.bvh_path, "motion file (default: the built-in procedural motion)");
  cmd->add_option("--joint-map", o.joint_map_path, "JSON map: subject joint -> BVH joint");
  cmd->add_option("--first-frame", o.first_frame, "first source frame of the BVH")
      ->capture_default_str();
  cmd->add_option("--frames", o.num_frames, "frames to render (0 = all of the BVH, 60 otherwise)")
      ->capture_default_str();
  cmd->add_option("--fps", o.fps, "capture frame rate")->capture_default_str();
  cmd->add_option("--cameras", o.rig.num_cameras, "number of cameras on the ring")
      ->capture_default_str();
  cmd->add_option("--radius", o.rig.radius, "ring radius (m)")->capture_default_str();
  cmd->add_option("--min-height", o.rig.min_height, "lowest camera (m)")->capture_default_str();
  cmd->add_option("--max-height", o.rig.max_height, "highest camera (m)")->capture_default_str();
  cmd->add_option("--resolution", f->resolution, "square image size in pixels (default 1024)");
  cmd->add_option("--width", o.rig.width, "image width (px)")->capture_default_str();
  cmd->add_option("--height", o.rig.height, "image height (px)")->capture_default_str();
  cmd->add_option("--focal", o.rig.focal_length_px, "focal length (px)")->capture_default_str();
  cmd->add_option("--distortion", f->distortion, "k1,k2,p1,p2,k3 for every camera");
  cmd->add_flag("--realistic", f->realistic,
                "noise, lighting drift, soft shadows, mask noise and calibration error");
  cmd->add_option("--noise", o.image_noise, "image noise sigma (grey levels)")
      ->capture_default_str();
  cmd->add_option("--lighting-change", o.lighting_change, "relative light drift amplitude")
      ->capture_default_str();
  cmd->add_flag("--shadows", f->shadows, "soft shadows on the floor");
  cmd->add_option("--mask-jitter", o.mask_noise.boundary_jitter, "mask outline jitter (px)")
      ->capture_default_str();
  cmd->add_option("--mask-speckle", o.mask_noise.speckle, "fraction of mask pixels flipped")
      ->capture_default_str();
  cmd->add_option("--mask-holes", o.mask_noise.holes, "holes punched into each mask")
      ->capture_default_str();
  cmd->add_flag("--centre-path", o.centre_path,
                "centre the BVH root path's box on the ring's axis (a long walk stays inside)");
  cmd->add_flag("--corrupt-one-mask", o.corrupt_one_mask,
                "in frame f, camera f mod N's mask grossly wrong (lower third gone, a false blob)");
  cmd->add_option("--calib-rotation-error", o.calibration_rotation_error,
                  "sigma of the written rotation error (deg)")
      ->capture_default_str();
  cmd->add_option("--calib-translation-error", o.calibration_translation_error,
                  "sigma of the written translation error (m)")
      ->capture_default_str();
  cmd->add_flag("--depth", f->depth, "also write truth depth images");
  cmd->add_flag("--labels", f->labels, "also write truth body-part label images");
  cmd->add_option("--format", o.image_format, "image format: jpg | png")
      ->check(CLI::IsMember({"jpg", "png"}))
      ->capture_default_str();
  cmd->add_flag("--no-masks", f->no_masks, "do not write masks/ (leave silhouettes to mocap)");
  cmd->add_flag("--no-truth-meshes", f->no_truth_meshes, "do not write truth/meshes/");
  cmd->add_option("--truth-mesh-step", o.truth_mesh_step,
                  "write truth/meshes/ of every N-th frame only (frames 0, N, 2N, ...)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--seed", o.seed, "random seed")->capture_default_str();
}

// Turns the flags into options; prints an error and returns false if one is malformed.
bool ResolveSynthFlags(SynthFlags* f) {
  SynthOptions& o = f->options;
  if (f->subject == "makehuman") o.subject = SynthSubject::kMakeHuman;
  if (f->subject == "gltf") o.subject = SynthSubject::kGltf;
  if (o.subject == SynthSubject::kMakeHuman && o.makehuman_dir.empty()) {
    const fs::path shared = FindSharedData();
    if (shared.empty()) {
      std::cerr << "mocap synth: --subject makehuman needs --makehuman-dir (or "
                   "$MOCAP_SHARED_DATA with a makehuman/ folder)\n";
      return false;
    }
    o.makehuman_dir = shared / "makehuman";
  }
  if (f->resolution > 0) o.rig.width = o.rig.height = f->resolution;
  if (!f->distortion.empty()) {
    std::vector<double> k;
    std::stringstream ss(f->distortion);
    std::string item;
    while (std::getline(ss, item, ',')) {
      try {
        k.push_back(std::stod(item));
      } catch (...) {
        std::cerr << "mocap synth: --distortion: '" << item << "' is not a number\n";
        return false;
      }
    }
    if (k.size() != 5) {
      std::cerr << "mocap synth: --distortion needs five numbers k1,k2,p1,p2,k3, got " << k.size()
                << "\n";
      return false;
    }
    for (int i = 0; i < 5; ++i) o.rig.distortion[i] = k[i];
  }
  std::vector<double> shape = o.shape.ToVector();
  const std::vector<std::string> names = ShapeParams::Names();
  for (const std::string& kv : f->shape_overrides) {
    const size_t eq = kv.find('=');
    const std::string key = kv.substr(0, eq);
    auto it = std::find(names.begin(), names.end(), key);
    if (eq == std::string::npos || it == names.end()) {
      std::cerr << "mocap synth: --shape " << kv << ": expected NAME=VALUE with NAME one of";
      for (const auto& n : names) std::cerr << " " << n;
      std::cerr << "\n";
      return false;
    }
    try {
      shape[it - names.begin()] = std::stod(kv.substr(eq + 1));
    } catch (...) {
      std::cerr << "mocap synth: --shape " << kv << ": the value is not a number\n";
      return false;
    }
  }
  auto parsed = ShapeParams::FromVector(shape);
  if (!parsed.ok()) {
    std::cerr << "mocap synth: " << parsed.status().message() << "\n";
    return false;
  }
  o.shape = *parsed;
  if (f->realistic) o.EnableRealism();
  if (f->shadows) o.render.shadows = true;
  if (f->depth) o.render.render_depth = true;
  if (f->labels) o.render.render_labels = true;
  if (f->no_masks) o.write_masks = false;
  if (f->no_truth_meshes) o.write_truth_meshes = false;
  return true;
}

void PrintSummary(const SynthSummary& s, const fs::path& out) {
  std::printf("wrote %s: %d frames x %d cameras, subject %s (%d vertices)\n", out.c_str(),
              s.num_frames, s.num_cameras, s.subject.c_str(), s.num_vertices);
  std::printf("render %.1f ms/frame (%.2f s), total %.2f s\n",
              1000.0 * s.render_seconds / std::max(1, s.num_frames), s.render_seconds,
              s.total_seconds);
}

bool PrintCheck(const CaptureCheck& c) {
  std::printf("check: calibration re-read (%d cameras), %d frames\n", c.num_cameras, c.num_frames);
  std::printf("check: truth mesh vertices inside the masks: %.4f%% (min over views %.4f%%)\n",
              100.0 * c.vertices_inside_fraction, 100.0 * c.min_view_vertices_inside_fraction);
  std::printf("check: projected truth mesh vs mask IoU: mean %.4f, min %.4f\n", c.mean_mesh_iou,
              c.min_mesh_iou);
  std::printf("check: truth joints inside the masks: %.4f%%\n", 100.0 * c.joints_inside_fraction);
  std::printf("check: %s\n", c.passed ? "PASSED" : "FAILED");
  return c.passed;
}

}  // namespace

void AddSynthCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "synth", "render a synthetic capture (images, masks, calibration) with known truth");
  auto flags = std::make_shared<SynthFlags>();
  cmd->add_option("--out", flags->options.out_dir, "capture folder to write")->required();
  AddSynthFlags(cmd, flags.get());
  auto* check = cmd->add_flag("--check", "re-read the capture and check it against its truth");
  cmd->callback([flags, check, &context] {
    if (!ResolveSynthFlags(flags.get())) {
      context.exit_code = 2;
      return;
    }
    TerminalProgress progress(context.cancel);
    auto summary = WriteSyntheticCapture(flags->options, progress.sink());
    progress.Finish();
    if (!summary.ok()) {
      std::cerr << "mocap synth: " << summary.status().ToString() << "\n";
      context.exit_code = summary.status().code() == StatusCode::kCancelled ? 130 : 1;
      return;
    }
    PrintSummary(*summary, flags->options.out_dir);
    if (check->count() > 0) {
      auto result = CheckSyntheticCapture(flags->options.out_dir);
      if (!result.ok()) {
        std::cerr << "mocap synth: check: " << result.status().ToString() << "\n";
        context.exit_code = 1;
        return;
      }
      if (!PrintCheck(*result)) context.exit_code = 1;
    }
  });
}

void AddDemoCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "demo",
      "render the bundled synthetic capture (template subject, procedural motion, realistic "
      "imperfections), reconstruct it as `mocap run` does, and print the accuracy against its "
      "truth");
  auto out = std::make_shared<fs::path>("mocap-demo");
  auto frames = std::make_shared<int>(30);
  auto fit_frames = std::make_shared<int>(5);
  cmd->add_option("--out", *out, "folder for the capture (capture/), result (result/)")
      ->capture_default_str();
  cmd->add_option("--frames", *frames, "frames to render")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--fit-frames", *fit_frames, "frames the body's shape is fitted over")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->callback([out, frames, fit_frames, &context] {
    SynthOptions o;
    o.out_dir = *out / "capture";
    o.num_frames = *frames;
    o.EnableRealism();
    std::printf("demo: rendering %d frames of the built-in subject from %d cameras into %s\n",
                o.num_frames, o.rig.num_cameras, o.out_dir.c_str());
    TerminalProgress progress(context.cancel);
    auto summary = WriteSyntheticCapture(o, progress.sink());
    progress.Finish();
    if (!summary.ok()) {
      std::cerr << "mocap demo: " << summary.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    PrintSummary(*summary, o.out_dir);
    auto result = CheckSyntheticCapture(o.out_dir);
    if (!result.ok()) {
      std::cerr << "mocap demo: check: " << result.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    if (!PrintCheck(*result)) {
      context.exit_code = 1;
      return;
    }
    PipelineOptions run;
    run.capture_dir = o.out_dir;
    run.out_dir = *out / "result";
    run.kind = PipelineKind::kMotion;
    run.fit.fit_frames = std::min(*fit_frames, *frames);
    run.fit.candidate_frames = std::max(run.fit.candidate_frames, run.fit.fit_frames);
    std::printf("demo: reconstructing it: mocap run %s --out %s\n", run.capture_dir.c_str(),
                run.out_dir.c_str());
    context.exit_code = RunPipelineOnTerminal(run, context, "mocap run");
    if (context.exit_code != 0) return;
    auto eval = EvaluateResult(run.out_dir, o.out_dir);
    if (!eval.ok()) {
      std::cerr << "mocap demo: eval: " << eval.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    std::printf("demo: accuracy against the truth (mocap eval --result %s --truth %s)\n%s",
                run.out_dir.c_str(), o.out_dir.c_str(), FormatEvalReport(*eval).c_str());
    const Status written = WriteEvalJson(*eval, run.out_dir / "eval.json");
    if (!written.ok()) {
      std::cerr << "mocap demo: " << written.ToString() << "\n";
      context.exit_code = 1;
    }
  });
}

}  // namespace mocap::cli
