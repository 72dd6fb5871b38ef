// The visual-hull stage over a capture: per frame, masks (the capture's own, or silhouettes
// computed from its images) carved into a hull, written as PLY, with a report per frame.
#pragma once

#include <filesystem>
#include <vector>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/hull/visual_hull.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette_stage.h"

namespace mocap {

enum class MaskSource { kAuto, kMasks, kImages };

struct HullStageOptions {
  VisualHullOptions hull;  // carving and surface; an empty working volume means the
                           // cameras' common field of view
  MaskSource masks_from =
      MaskSource::kAuto;               // masks/ when present (auto), or always one, default auto
  SilhouetteStageOptions silhouettes;  // when silhouettes are computed from the images
  bool write_meshes = true;            // write hulls/NNNNNN.ply, default on

  Status Validate() const;
};

struct HullFrameReport {
  int frame = 0;             // capture frame number
  double seconds_masks = 0;  // reading or computing the masks
  double seconds_hull = 0;   // ComputeVisualHull
  int64_t occupied_cells = 0;
  int64_t cells_tested = 0;      // over all levels
  double volume = 0;             // m^3
  double area = 0;               // m^2
  double height = 0;             // top of the hull above the floor z = 0 (m)
  std::vector<double> view_iou;  // per camera: the hull's reprojection vs the mask
  int components = 0;            // connected components of the surface
};

struct HullStageReport {
  std::vector<std::string> cameras;
  std::vector<HullFrameReport> frames;
  Eigen::AlignedBox3d working_volume;
  double seconds = 0;
};

// Computes every frame's hull; writes OUT/hulls/NNNNNN.ply and OUT/report.json.
Result<HullStageReport> WriteHulls(const Capture& capture, const HullStageOptions& options,
                                   const std::filesystem::path& out_dir,
                                   const Progress& progress = {});

}  // namespace mocap
