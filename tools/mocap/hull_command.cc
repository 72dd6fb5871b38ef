// `mocap hull`: visual hulls of a capture's frames, written as PLY with a report.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <sstream>

#include "recon/hull/hull_stage.h"
#include "tools/mocap/capture_flags.h"
#include "tools/mocap/commands.h"
#include "tools/mocap/terminal_progress.h"

namespace mocap::cli {

void AddHullCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "hull", "carve the visual hull of every frame from the silhouettes (hulls/NNNNNN.ply)");
  auto flags = std::make_shared<CaptureFlags>();
  auto opts = std::make_shared<HullStageOptions>();
  auto out = std::make_shared<std::string>();
  auto masks_from = std::make_shared<std::string>("auto");
  auto volume = std::make_shared<std::string>();
  AddCaptureFlags(cmd, flags.get());
  cmd->add_option("--out", *out, "folder for hulls/ and report.json")->required();
  cmd->add_option("--voxel", opts->hull.voxel_size, "finest cell size (m)")->capture_default_str();
  cmd->add_option("--tolerance", opts->hull.tolerance,
                  "a cell survives when inside N-K of the N views that see it")
      ->capture_default_str();
  cmd->add_option("--min-views", opts->hull.min_views,
                  "a cell seen by fewer views is empty; 0: the most views whose shared field of "
                  "view holds a person")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  AddMasksFromFlag(cmd, masks_from.get());
  auto* mask_close =
      cmd->add_option("--mask-close", opts->silhouettes.learned.clean.close_radius,
                      "with silhouettes from the images: radius of the closing that bridges cracks "
                      "in them (px)")
          ->check(CLI::NonNegativeNumber)
          ->capture_default_str();
  auto* mask_holes =
      cmd->add_option(
             "--mask-holes", opts->silhouettes.learned.clean.max_hole_fraction,
             "with silhouettes from the images: fill holes up to this fraction of the mask")
          ->check(CLI::Range(0.0, 1.0))
          ->capture_default_str();
  cmd->add_option(
      "--volume", *volume,
      "working volume x0,y0,z0,x1,y1,z1 (m); default: the floor region seen by --min-views "
      "cameras");
  cmd->add_option("--edge", opts->hull.surface.target_edge_length,
                  "remeshed surface edge length (m); 0: the carved surface as it is")
      ->capture_default_str();
  cmd->add_flag("--learn-from-selection", opts->silhouettes.learn_from_selection,
                "learn a background (cameras without plates) from the selected frames only, not "
                "from the whole recording");
  cmd->callback([flags, opts, out, masks_from, volume, mask_close, mask_holes, &context] {
    auto co = ToCaptureOptions(*flags);
    if (!co.ok()) {
      std::cerr << "mocap hull: " << co.status().message() << "\n";
      context.exit_code = 2;
      return;
    }
    HullStageOptions o = *opts;
    // The mask flags apply to both kinds of silhouettes.
    if (mask_close->count() > 0) {
      o.silhouettes.plate.close_radius = o.silhouettes.learned.clean.close_radius;
    }
    if (mask_holes->count() > 0) {
      o.silhouettes.plate.max_hole_fraction = o.silhouettes.learned.clean.max_hole_fraction;
    }
    o.masks_from = ToMaskSource(*masks_from);
    if (!volume->empty()) {
      std::vector<double> v;
      std::stringstream ss(*volume);
      std::string item;
      while (std::getline(ss, item, ',')) {
        try {
          v.push_back(std::stod(item));
        } catch (const std::exception&) {
          v.clear();
          break;
        }
      }
      if (v.size() != 6 || !(v[0] < v[3] && v[1] < v[4] && v[2] < v[5])) {
        std::cerr << "mocap hull: --volume " << *volume
                  << ": expected six numbers x0,y0,z0,x1,y1,z1 with x0<x1, y0<y1, z0<z1\n";
        context.exit_code = 2;
        return;
      }
      o.hull.working_volume = Eigen::AlignedBox3d(Vec3(v[0], v[1], v[2]), Vec3(v[3], v[4], v[5]));
    }
    auto capture = Capture::Open(flags->capture_dir, *co);
    if (!capture.ok()) {
      std::cerr << "mocap hull: " << capture.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    PrintWarnings("mocap hull", capture->warnings());
    TerminalProgress progress(context.cancel);
    auto report = WriteHulls(*capture, o, *out, progress.sink());
    progress.Finish();
    if (!report.ok()) {
      std::cerr << "mocap hull: " << report.status().ToString() << "\n";
      context.exit_code = report.status().code() == StatusCode::kCancelled ? 130 : 1;
      return;
    }
    std::printf("min views %d, working volume (%.2f, %.2f, %.2f) - (%.2f, %.2f, %.2f) m\n",
                report->min_views, report->working_volume.min().x(),
                report->working_volume.min().y(), report->working_volume.min().z(),
                report->working_volume.max().x(), report->working_volume.max().y(),
                report->working_volume.max().z());
    std::printf("%7s %9s %9s %10s %9s %6s %8s %11s\n", "frame", "masks ms", "hull ms", "volume L",
                "height m", "parts", "dropped", "min IoU");
    for (const auto& f : report->frames) {
      const double min_iou =
          f.view_iou.empty() ? 0.0 : *std::min_element(f.view_iou.begin(), f.view_iou.end());
      const int dropped = static_cast<int>(f.components_found.size()) - f.components;
      std::printf("%7d %9.1f %9.1f %10.1f %9.3f %6d %8d %11.4f\n", f.frame, 1000 * f.seconds_masks,
                  1000 * f.seconds_hull, 1000 * f.volume, f.height, f.components, dropped, min_iou);
    }
    std::printf("wrote %s/hulls and %s/report.json (%.1f s)\n", out->c_str(), out->c_str(),
                report->seconds);
  });
}

}  // namespace mocap::cli
