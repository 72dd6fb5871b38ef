// Re-reads a synthetic capture from disk and checks it against its own truth: an independent
// check of the camera convention, the calibration files and the masks.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "model/status.h"

namespace mocap {

struct CaptureCheckOptions {
  int max_frames = 0;  // frames to check, 0 = all, default 0
  // Thresholds for `passed` (see CaptureCheck).
  // Share of truth vertices within 2 px of a mask pixel, default 0.995. Not 1: parts thinner
  // than a pixel (fingers at low resolution) may cover no pixel centre at all.
  double min_vertices_inside = 0.995;
  double min_mesh_iou = 0.97;      // IoU of the rasterised truth mesh vs mask, default 0.97
  double min_joints_inside = 1.0;  // share of truth joints inside the masks, default 1
};

struct CaptureCheck {
  int num_cameras = 0;
  int num_frames = 0;
  // Share of truth-mesh vertices whose projection lies on a mask pixel (within 2 px), over all
  // views and frames, and the smallest share of any one view and frame.
  double vertices_inside_fraction = 0;
  double min_view_vertices_inside_fraction = 0;
  // Intersection over union of the truth mesh's rasterised projection and the exact mask.
  double mean_mesh_iou = 0;
  double min_mesh_iou = 0;
  // Share of truth joints (inside the body, so inside every silhouette) on mask pixels.
  double joints_inside_fraction = 0;
  // Largest difference between the capture's calibration and the true one (rotation in
  // degrees, camera centre in metres): non-zero when calibration error was asked for.
  double max_calibration_rotation_error = 0;
  double max_calibration_centre_error = 0;
  bool passed = false;
  std::vector<std::string> problems;  // what failed, naming the camera and frame
};

// Reads DIR/intri.yml + extri.yml, DIR/truth/cameras/, truth/meshes/, truth/masks/ and
// truth/joints.json; checks the frames that have a truth surface (truth/subject.json's
// truth_mesh_step, when the capture was written with one). A capture without truth meshes is
// an error.
Result<CaptureCheck> CheckSyntheticCapture(const std::filesystem::path& dir,
                                           const CaptureCheckOptions& options = {});

}  // namespace mocap
