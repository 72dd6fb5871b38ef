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
#include "recon/hull/visual_hull.h"
#include "recon/silhouette/silhouette_stage.h"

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

struct MaskRepairResult {
  std::vector<cv::Mat> masks;        // the repaired masks (CV_8UC1, 0 / 255)
  std::vector<int> pixels_restored;  // per view: pixels given back to the person
  std::vector<int> pixels_disputed;  // per view: pixels the tolerant hull covers and the mask
                                     // left out, after the opening (see MaskRepairOptions)
  TriMesh hull;                      // the tolerant hull that was projected
};

// The repair of learned masks by the other views (see MaskRepairOptions, recon/silhouette/
// silhouette_stage.h): the tolerant hull of all the masks (`hull_base` gives the working volume
// and min_views; the voxel size and tolerance are the repair's) is projected into every view with
// repairable[v]. Of the pixels it covers and masks[v] does not, inside the mask's outline and
// opened by open_radius, those whose colour in images[v] (CV_8UC3) is at least
// min_likelihood_ratio times likelier under the histogram of the view's agreed person pixels (in
// the mask and the projection) than under that of its agreed background pixels (in neither:
// around the whole person, or near the pixel's disputed region, whichever is likelier) are
// restored, in parts that touch the mask and hold at least min_part_fraction of its area; holes
// left inside them are filled. Other views, and every view when fewer than 3 cameras or no hull,
// are returned as they are. Errors name the camera and field: counts, sizes and types that do
// not match, bad options.
Result<MaskRepairResult> RestoreAgreedPixels(const std::vector<Camera>& cameras,
                                             const std::vector<cv::Mat>& images,
                                             const std::vector<cv::Mat>& masks,
                                             const std::vector<bool>& repairable,
                                             const VisualHullOptions& hull_base,
                                             const MaskRepairOptions& options);

}  // namespace mocap
