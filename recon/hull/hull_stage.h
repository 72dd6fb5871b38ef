// The visual-hull stage over a capture: per frame, masks (the capture's own, or silhouettes
// computed from its images) carved into a hull, written as PLY, with a report per frame.
#pragma once

#include <filesystem>
#include <vector>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/hull/visual_hull.h"
#include "recon/progress.h"
#include "recon/silhouette/frame_masks.h"
#include "recon/silhouette/silhouette_stage.h"

namespace mocap {

struct HullStageOptions {
  // Carving and surface. min_views 0: the most views whose shared field of view holds a person
  // (ChooseMinViews); an empty working volume: SharedFieldOfView(cameras, min_views).
  VisualHullOptions hull;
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
  int64_t cells_tested = 0;                     // over all levels
  double volume = 0;                            // m^3
  double area = 0;                              // m^2
  double height = 0;                            // top of the hull above the floor z = 0 (m)
  std::vector<double> view_iou;                 // per camera: the hull's reprojection vs the mask
  std::vector<int> pixels_restored;             // per camera: given back by the mask repair
  int components = 0;                           // components kept: the surface's parts
  std::vector<HullComponent> components_found;  // of the carving, kept or dropped, largest first
};

struct HullStageReport {
  std::vector<std::string> cameras;
  std::vector<HullFrameReport> frames;
  Eigen::AlignedBox3d working_volume;
  int min_views = 0;  // the requirement used (chosen when the options left it 0)
  double seconds = 0;
};

// The floor footprint (m, each side) that a shared field of view must reach to hold a walking
// person, for ChooseMinViews.
inline constexpr double kPersonFootprint = 1.8;

// The largest number of views, from all of the cameras down to 2 (or 1 with a single camera),
// whose SharedFieldOfView is at least kPersonFootprint wide along x and y; if none is, the one
// with the largest footprint area. All 8 of a ring of 8 around a 2 m floor; 3 of the 4 cameras
// of a rig whose common view is smaller than a person.
Result<int> ChooseMinViews(const std::vector<Camera>& cameras);

// Computes every frame's hull; writes OUT/hulls/NNNNNN.ply and OUT/report.json.
Result<HullStageReport> WriteHulls(const Capture& capture, const HullStageOptions& options,
                                   const std::filesystem::path& out_dir,
                                   const Progress& progress = {});

}  // namespace mocap
