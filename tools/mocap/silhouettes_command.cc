// `mocap silhouettes`: a capture's silhouettes written in the capture layout (masks/).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <iostream>

#include "recon/silhouette/silhouette_stage.h"
#include "tools/mocap/capture_flags.h"
#include "tools/mocap/commands.h"
#include "tools/mocap/terminal_progress.h"

namespace mocap::cli {

void AddSilhouettesCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "silhouettes",
      "separate the person from the background in every image: differencing against clean "
      "plates (background/), or a background model learned from the capture");
  auto flags = std::make_shared<CaptureFlags>();
  auto opts = std::make_shared<SilhouetteStageOptions>();
  auto out = std::make_shared<std::string>();
  auto no_plates = std::make_shared<bool>(false);
  AddCaptureFlags(cmd, flags.get());
  cmd->add_option("--out", *out, "folder to write masks/<cam>/NNNNNN.png into")->required();
  cmd->add_flag("--no-plates", *no_plates, "ignore background/ plates and learn a model");
  cmd->add_option("--learn-frames", opts->learn_frames, "frames to learn a background from")
      ->capture_default_str();
  cmd->add_option("--chroma-threshold", opts->plate.chroma_threshold,
                  "chromaticity distance that makes a pixel foreground")
      ->capture_default_str();
  cmd->add_option("--shadow-ratio", opts->plate.shadow_min_ratio,
                  "darkest brightness ratio still taken as shadow")
      ->capture_default_str();
  cmd->add_option("--open-radius", opts->plate.open_radius, "opening radius (px)")
      ->capture_default_str();
  cmd->add_option("--close-radius", opts->plate.close_radius, "closing radius (px)")
      ->capture_default_str();
  cmd->callback([flags, opts, out, no_plates, &context] {
    auto co = ToCaptureOptions(*flags);
    if (!co.ok()) {
      std::cerr << "mocap silhouettes: " << co.status().message() << "\n";
      context.exit_code = 2;
      return;
    }
    auto capture = Capture::Open(flags->capture_dir, *co);
    if (!capture.ok()) {
      std::cerr << "mocap silhouettes: " << capture.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    SilhouetteStageOptions o = *opts;
    o.use_plates = !*no_plates;
    o.learned.clean = o.plate;  // one set of cleaning parameters for both paths
    TerminalProgress progress(context.cancel);
    auto report = WriteSilhouettes(*capture, o, *out, progress.sink());
    progress.Finish();
    if (!report.ok()) {
      std::cerr << "mocap silhouettes: " << report.status().ToString() << "\n";
      context.exit_code = report.status().code() == StatusCode::kCancelled ? 130 : 1;
      return;
    }
    std::printf("%-8s %-8s %7s %12s %10s\n", "camera", "method", "frames", "mean area",
                "truth IoU");
    for (const auto& c : report->cameras) {
      std::printf("%-8s %-8s %7d %12.0f ", c.camera.c_str(), c.method.c_str(), c.frames,
                  c.mean_area);
      if (c.mean_truth_iou >= 0) {
        std::printf("%10.4f\n", c.mean_truth_iou);
      } else {
        std::printf("%10s\n", "-");
      }
    }
    std::printf("wrote %s/masks (%.1f s)\n", out->c_str(), report->seconds);
  });
}

}  // namespace mocap::cli
