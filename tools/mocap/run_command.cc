// `mocap run`: a capture folder in, the complete result folder out (load -> silhouettes ->
// hulls -> fit -> track -> export).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <iostream>

#include "recon/pipeline/pipeline.h"
#include "tools/mocap/capture_flags.h"
#include "tools/mocap/commands.h"
#include "tools/mocap/terminal_progress.h"

namespace mocap::cli {

int RunPipelineOnTerminal(const PipelineOptions& options, Context& context, const char* who) {
  TerminalProgress progress(context.cancel);
  auto report = RunPipeline(options, progress.sink());
  progress.Finish();
  if (!report.ok()) {
    std::cerr << who << ": " << report.status().ToString() << "\n";
    if (report.status().code() == StatusCode::kCancelled) {
      std::cerr << who << ": stopped; whole files already written are kept in "
                << options.out_dir.string() << "\n";
      return 130;
    }
    return 1;
  }
  PrintWarnings(who, report->warnings);
  std::printf("%s: %d frames", who, report->frames);
  if (options.kind == PipelineKind::kMotion) {
    std::printf(", %d valid (%.1f%%; lost below mean IoU %.2f)", report->valid_frames,
                100.0 * report->valid_frames / std::max(1, report->frames), report->lost_below_iou);
  }
  std::printf(" in %.1f s (%.1f frames/s)\n", report->seconds,
              report->frames / std::max(1e-9, report->seconds));
  std::printf("%s: wrote", who);
  int listed = 0;
  for (const std::string& a : report->artifacts) {
    if (a.rfind("hulls/", 0) == 0) continue;
    std::printf("%s %s", listed++ ? "," : "", a.c_str());
  }
  if (options.write_hulls) std::printf(", hulls/");
  std::printf(" in %s\n", options.out_dir.c_str());
  return 0;
}

void AddRunCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "run",
      "reconstruct a capture: silhouettes, hulls, the subject's own body model and their motion "
      "(body.glb, motion.glb, motion.bvh, joints.json, body.obj, report.json)");
  auto flags = std::make_shared<CaptureFlags>();
  auto opts = std::make_shared<PipelineOptions>();
  auto out = std::make_shared<std::string>();
  auto masks_from = std::make_shared<std::string>("auto");
  auto no_contacts = std::make_shared<bool>(false);
  auto no_limb_search = std::make_shared<bool>(false);
  auto track_limb_search = std::make_shared<bool>(false);
  auto no_track_limb_search = std::make_shared<bool>(false);
  AddCaptureFlags(cmd, flags.get());
  cmd->add_option("--out", *out, "result folder")->required();
  cmd->add_option("--fit-frames", opts->fit.fit_frames,
                  "frames of varied poses to fit the body's shape over")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  AddMasksFromFlag(cmd, masks_from.get());
  cmd->add_option("--voxel", opts->fit.hull.voxel_size, "hull cell size of the body fit (m)")
      ->capture_default_str();
  cmd->add_option("--track-voxel", opts->track.hull.voxel_size, "hull cell size of tracking (m)")
      ->capture_default_str();
  cmd->add_option("--tolerance", opts->track.hull.tolerance,
                  "hull: a cell survives when inside N-K of the N views that see it")
      ->capture_default_str();
  cmd->add_option("--key-interval", opts->track.key_frame_interval,
                  "frames between key frames re-fitted from scratch (0: only when agreement drops)")
      ->capture_default_str();
  cmd->add_option("--key-margin", opts->track.key_frame_margin,
                  "silhouette cost by which a key frame's fit must beat the tracked pose to "
                  "replace it")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--rekey-iou", opts->track.rekey_iou,
                  "mean silhouette IoU below which a frame becomes a key frame")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--rekey-drop", opts->track.rekey_drop,
                  "... and by more than this below the IoU kept at the last key frame")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--rekey-wait", opts->track.rekey_wait,
                  "... or when this many frames have passed since the last key frame")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--rescue-passes", opts->track.rescue_passes,
                  "a frame of poor agreement is first solved again with this many passes before "
                  "a key frame (0: not)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--lost-iou", opts->track.lost_iou,
                  "mean silhouette IoU below which a frame is marked lost")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--lost-fraction", opts->track.lost_fraction_of_fit,
                  "... or, if lower, this fraction of the fitted frames' median IoU (masks that "
                  "no pose agrees with well; 0: --lost-iou alone)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_flag("--no-contacts", *no_contacts, "do not hold feet to the floor");
  cmd->add_option("--contact-iou-drop", opts->track.contact_iou_drop,
                  "a foot whose hold on the floor lowers the mean silhouette IoU by more than "
                  "this is held at the height the images give it instead (0: always on the "
                  "floor)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_flag("--no-limb-search", *no_limb_search,
                "do not search each arm and leg on its own after a pose from nothing at the "
                "fit frames");
  cmd->add_flag("--limb-research", opts->fit.limb_research,
                "after the shape fit, search each fit frame's limbs again on the personalised "
                "body and fit the shape again where a limb moved far (slower)");
  cmd->add_flag("--no-track-limb-search", *no_track_limb_search,
                "do not search each arm and leg on its own where a tracked frame's agreement "
                "drops");
  cmd->add_flag("--track-limb-search", *track_limb_search,
                "also search each arm and leg after a key frame's pose from nothing (slower)");
  cmd->add_flag("--image-motion", opts->track.image_motion,
                "add the image-motion (optical-flow) term to tracking");
  cmd->add_flag("--hulls", opts->write_hulls, "also write hulls/NNNNNN.ply");
  cmd->add_flag("--learn-from-selection", opts->fit.silhouettes.learn_from_selection,
                "learn a background (cameras without plates) from the selected frames only, not "
                "from the whole recording");
  cmd->add_flag("--resume", opts->resume,
                "reuse the fit (body.glb, fit.json) of an earlier run into the same folder");
  cmd->callback([flags, opts, out, masks_from, no_contacts, no_limb_search, track_limb_search,
                 no_track_limb_search, &context] {
    auto co = ToCaptureOptions(*flags);
    if (!co.ok()) {
      std::cerr << "mocap run: " << co.status().message() << "\n";
      context.exit_code = 2;
      return;
    }
    PipelineOptions o = *opts;
    o.kind = PipelineKind::kMotion;
    o.capture_dir = flags->capture_dir;
    o.capture = *co;
    o.out_dir = *out;
    o.fit.candidate_frames = std::max(o.fit.candidate_frames, o.fit.fit_frames);
    o.fit.hull.tolerance = o.track.hull.tolerance;
    const MaskSource source = ToMaskSource(*masks_from);
    o.fit.masks_from = o.track.masks_from = source;
    o.track.silhouettes.learn_from_selection = o.fit.silhouettes.learn_from_selection;
    o.track.floor_contacts = !*no_contacts;
    if (*no_limb_search) o.fit.init.search_limbs = false;
    if (*no_track_limb_search) o.track.limb_search = false;
    if (*track_limb_search) o.track.init.search_limbs = true;
    if (const Status valid = o.Validate(); !valid.ok()) {
      std::cerr << "mocap run: " << valid.message() << "\n";
      context.exit_code = 2;
      return;
    }
    context.exit_code = RunPipelineOnTerminal(o, context, "mocap run");
  });
}

}  // namespace mocap::cli
