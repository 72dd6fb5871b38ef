// `mocap silhouettes`: a capture's silhouettes written in the capture layout (masks/).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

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
  auto no_repair = std::make_shared<bool>(false);
  cmd->add_flag("--no-repair", *no_repair,
                "leave learned masks as they are (default: pixels the other views agree on and "
                "the person's colours explain are given back)");
  cmd->add_option("--learn-frames", opts->learn_frames,
                  "frames to learn a background from, sampled over the whole recording")
      ->capture_default_str();
  cmd->add_flag("--learn-from-selection", opts->learn_from_selection,
                "sample the frames to learn from among those --frames selects only");
  // The cleaning flags apply to both paths; each shows the learned model's default. Sizes of the
  // learned model's cleaning are for a 1920 px view and scale with each view's size.
  auto given = std::make_shared<std::vector<std::function<void(SilhouetteOptions*)>>>();
  auto clean_option = [&](const std::string& name, auto member, const std::string& help) {
    auto* learned = &(opts->learned.clean.*member);
    auto* opt = cmd->add_option(name, *learned, help)->capture_default_str();
    given->push_back([opt, learned, member](SilhouetteOptions* plate) {
      if (opt->count() > 0) plate->*member = *learned;
    });
    return opt;
  };
  clean_option("--chroma-threshold", &SilhouetteOptions::chroma_threshold,
               "chromaticity distance that makes a pixel foreground (grey levels)");
  clean_option("--shadow-ratio", &SilhouetteOptions::shadow_min_ratio,
               "darkest brightness ratio still taken as shadow");
  clean_option("--blur", &SilhouetteOptions::blur_sigma,
               "Gaussian pre-blur of image and background (px; learned: of a 1920 px view)");
  clean_option("--median", &SilhouetteOptions::median_size,
               "median filter of the raw mask (px, odd; learned: of a 1920 px view)");
  clean_option("--open-radius", &SilhouetteOptions::open_radius,
               "opening radius (px; learned: of a 1920 px view)");
  clean_option("--close-radius", &SilhouetteOptions::close_radius,
               "closing radius (px; learned: of a 1920 px view)");
  clean_option("--hole-fraction", &SilhouetteOptions::max_hole_fraction,
               "fill holes up to this fraction of the mask's area")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--quiet-fraction", opts->learned.quiet_fraction,
                  "quiet median: share of the frames, least moving at a pixel, whose median is "
                  "its background")
      ->check(CLI::Range(0.01, 1.0))
      ->capture_default_str();
  cmd->add_option("--quiet-window", opts->learned.quiet_window,
                  "quiet median: window of the local motion, as a fraction of the view's size")
      ->check(CLI::Range(0.001, 0.5))
      ->capture_default_str();
  auto method = std::make_shared<std::string>("quiet");
  cmd->add_option("--learn-method", *method,
                  "background model for cameras without a plate: quiet (median of the frames "
                  "with least local motion), mog2 or knn")
      ->check(CLI::IsMember({"quiet", "mog2", "knn"}))
      ->capture_default_str();
  cmd->callback([flags, opts, out, no_plates, no_repair, method, given, &context] {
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
    PrintWarnings("mocap silhouettes", capture->warnings());
    SilhouetteStageOptions o = *opts;
    o.use_plates = !*no_plates;
    if (*no_repair) o.repair.enabled = false;
    for (const auto& apply : *given) apply(&o.plate);
    o.learned.method = *method == "mog2"  ? BackgroundModelOptions::Method::kMog2
                       : *method == "knn" ? BackgroundModelOptions::Method::kKnn
                                          : BackgroundModelOptions::Method::kQuietMedian;
    TerminalProgress progress(context.cancel);
    auto report = WriteSilhouettes(*capture, o, *out, progress.sink());
    progress.Finish();
    if (!report.ok()) {
      std::cerr << "mocap silhouettes: " << report.status().ToString() << "\n";
      context.exit_code = report.status().code() == StatusCode::kCancelled ? 130 : 1;
      return;
    }
    std::printf("%-8s %-8s %7s %12s %12s %10s\n", "camera", "method", "frames", "mean area",
                "restored px", "truth IoU");
    for (const auto& c : report->cameras) {
      std::printf("%-8s %-8s %7d %12.0f %12lld ", c.camera.c_str(), c.method.c_str(), c.frames,
                  c.mean_area, static_cast<long long>(c.pixels_restored));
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
