// `mocap fit`: the subject's own body model from a capture (body.glb, body.obj, fit.json,
// overlays/).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <iostream>

#include "recon/fit/fit_stage.h"
#include "tools/mocap/capture_flags.h"
#include "tools/mocap/commands.h"
#include "tools/mocap/terminal_progress.h"

namespace mocap::cli {

void AddFitCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "fit",
      "find the subject's pose with no initialisation and build their own body model "
      "(body.glb, body.obj, fit.json, overlays/)");
  auto flags = std::make_shared<CaptureFlags>();
  auto opts = std::make_shared<FitStageOptions>();
  auto out = std::make_shared<std::string>();
  auto masks_from = std::make_shared<std::string>("auto");
  auto no_overlays = std::make_shared<bool>(false);
  auto no_shape = std::make_shared<bool>(false);
  AddCaptureFlags(cmd, flags.get());
  cmd->add_option("--out", *out, "result folder")->required();
  cmd->add_option("--fit-frames", opts->fit_frames, "frames of varied poses to fit the shape over")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  auto* candidates = cmd->add_option("--candidate-frames", opts->candidate_frames,
                                     "frames examined to choose the fit frames from")
                         ->check(CLI::PositiveNumber)
                         ->capture_default_str();
  AddMasksFromFlag(cmd, masks_from.get());
  cmd->add_option("--voxel", opts->hull.voxel_size, "hull cell size (m)")->capture_default_str();
  cmd->add_option("--tolerance", opts->hull.tolerance,
                  "hull: a cell survives when inside N-K of the N views that see it")
      ->capture_default_str();
  cmd->add_option("--headings", opts->init.headings, "root headings tried from nothing")
      ->check(CLI::Range(1, 360))
      ->capture_default_str();
  cmd->add_flag("--no-shape", *no_shape, "poses only, on the template scaled to the stature");
  auto no_field = std::make_shared<bool>(false);
  cmd->add_flag("--no-displacement", *no_field,
                "shape parameters only, without the per-vertex displacement field");
  cmd->add_option("--shape-prior", opts->shape.shape_prior_weight,
                  "weight pulling the shape parameters towards the template's proportions")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--limb-research", opts->limb_research,
                "after the shape fit, search each fit frame's limbs again on the personalised "
                "body and fit the shape again where a limb moved far (slower)");
  cmd->add_flag("--no-overlays", *no_overlays, "do not write overlays/");
  cmd->add_flag("--learn-from-selection", opts->silhouettes.learn_from_selection,
                "learn a background (cameras without plates) from the selected frames only, not "
                "from the whole recording");
  cmd->callback([flags, opts, out, masks_from, no_overlays, no_shape, no_field, candidates,
                 &context] {
    auto co = ToCaptureOptions(*flags);
    if (!co.ok()) {
      std::cerr << "mocap fit: " << co.status().message() << "\n";
      context.exit_code = 2;
      return;
    }
    FitStageOptions o = *opts;
    // The default number of candidates grows with --fit-frames; one given explicitly must be
    // enough (FitStageOptions::Validate says so otherwise).
    if (candidates->count() == 0) o.candidate_frames = std::max(o.candidate_frames, o.fit_frames);
    o.write_overlays = !*no_overlays;
    o.personalise = !*no_shape;
    o.shape.displacement_field = !*no_field;
    o.masks_from = ToMaskSource(*masks_from);
    if (const Status valid = o.Validate(); !valid.ok()) {
      std::cerr << "mocap fit: " << valid.message() << "\n";
      context.exit_code = 2;
      return;
    }
    auto capture = Capture::Open(flags->capture_dir, *co);
    if (!capture.ok()) {
      std::cerr << "mocap fit: " << capture.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    PrintWarnings("mocap fit", capture->warnings());
    TerminalProgress progress(context.cancel);
    auto report = RunFit(*capture, o, *out, progress.sink());
    progress.Finish();
    if (!report.ok()) {
      std::cerr << "mocap fit: " << report.status().ToString() << "\n";
      context.exit_code = report.status().code() == StatusCode::kCancelled ? 130 : 1;
      return;
    }
    if (const std::string w = PoorMaskAgreementWarning(*capture, o.masks_from, *report);
        !w.empty()) {
      PrintWarnings("mocap fit", {w});
    }
    std::printf("stature %.3f m (hull estimate %.3f m)\n", report->stature,
                report->stature_estimate);
    std::printf("%7s %9s %9s %10s %10s  %s\n", "frame", "mean IoU", "min IoU", "contour px",
                "init s", "from");
    for (const FitFrameReport& f : report->frames) {
      std::printf("%7d %9.4f %9.4f %10.2f %10.2f  %s\n", f.frame, f.score.mean_iou, f.score.min_iou,
                  f.score.mean_contour_distance, f.init_seconds, f.init_source.c_str());
    }
    std::printf(
        "wrote %s/body.glb, body.obj, fit.json%s (hulls %.1f s, poses %.1f s, shape %.1f s "
        "[poses %.1f, parameters %.1f, displacement %.1f], total %.1f s)\n",
        out->c_str(), o.write_overlays ? ", overlays/" : "", report->seconds_hulls,
        report->seconds_init, report->seconds_shape, report->seconds_shape_poses,
        report->seconds_shape_params, report->seconds_shape_field, report->seconds);
  });
}

}  // namespace mocap::cli
