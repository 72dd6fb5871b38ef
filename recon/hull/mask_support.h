// Multi-view consistency of the masks: a part of a mask (a connected component) that no part of
// the visual hull projects into is not seen by the other views — a reflection, a shadow, a
// bystander one camera alone sees — and is dropped. The hull is carved from the masks, so the
// person's parts are always supported; this only removes what the views do not agree on.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct MaskSupportOptions {
  // A mask part is kept when at least this many hull vertices project into it, >= 1; default 3.
  int min_vertices = 3;

  Status Validate() const;  // names the field at fault
};

struct MaskSupportResult {
  std::vector<cv::Mat> masks;       // the masks without their unsupported parts (CV_8UC1)
  std::vector<int> parts_dropped;   // per view: connected parts removed
  std::vector<int> pixels_dropped;  // per view: foreground pixels removed
};

// Per view, keeps the 8-connected parts of masks[v] (CV_8UC1, nonzero = foreground, the camera's
// size) that hull vertices project into. An empty hull leaves the masks as they are. Errors name
// the camera: a count or a size that does not match, a wrong type.
Result<MaskSupportResult> KeepHullSupportedParts(const std::vector<Camera>& cameras,
                                                 const std::vector<cv::Mat>& masks,
                                                 const TriMesh& hull,
                                                 const MaskSupportOptions& options = {});

}  // namespace mocap
