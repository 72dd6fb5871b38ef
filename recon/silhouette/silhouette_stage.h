// The silhouette stage over a whole capture: per camera, differencing against its clean plate
// when there is one, else a background model learned from a sample of the capture's frames.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette.h"

namespace mocap {

// Repair of learned masks by the other views (RestoreAgreedPixels, recon/hull/mask_support.h).
// A learned background takes in the parts of a person who stands still at the same pixels for
// much of the capture: the torso of someone who moves on the spot vanishes from that view's
// masks, and no choice of frames recovers the background behind it. The other views still see
// it. A tolerant visual hull of all the views (each point carved by at most `tolerance` of them)
// is projected into each learned view; where it covers pixels the mask left out, the pixels whose
// colour the person's own pixels in that view explain far better than the background around
// them are given back to the person.
struct MaskRepairOptions {
  bool enabled = true;  // repair learned masks with 3 or more cameras, default on
  // Cells of the tolerant hull (m), in [0.002, 0.1]; default 0.02. On the Pose2Sim demo 1 cm
  // gave back 3-5% more pixels at 2.5 times the cost (0.29 s a frame of four 1920x1080 views).
  double voxel_size = 0.02;
  int tolerance = 1;  // views that may carve a point of it, >= 1; default 1
  int bins = 16;      // colour histogram bins per channel, in [4, 64]; default 16
  // A disputed pixel is the person's when its colour is this many times likelier among the
  // person's pixels than among the background's (histograms normalised), > 1; default 1.5. The
  // background's likelihood is the larger of two: the agreed background around the whole person,
  // and that near the pixel's disputed region (within half the region's size and 8 open radii),
  // so that a ghost between an arm and the body is compared with what lies beyond the arm. On
  // the Pose2Sim demo 4 gave back a few specks of the torso its skin shares with the walls.
  double min_likelihood_ratio = 1.5;
  // Only pixels inside the mask's outline may be restored: the mask closed by this fraction of
  // its larger side and its holes filled (dimensionless, in [0, 0.5]); default 0.08 (72 px of a
  // person 900 px tall). The person's parts that a learned background takes in lie inside the
  // outline of the rest; the tolerant hull's ghosts beside the body do not.
  double outline_close = 0.08;
  // Disputed regions are opened by this radius (px) first, so that the thin ring the hull's
  // surface leaves around the mask (its vertices lie where the masks' signed distances cross
  // zero, a pixel or two off) is never restored; >= 0; default 4.
  int open_radius = 4;
  // Restored parts smaller than this fraction of the mask's area are dropped, in [0, 1];
  // default 0.002.
  double min_part_fraction = 0.002;

  Status Validate() const;
};

struct SilhouetteStageOptions {
  SilhouetteOptions plate;         // differencing against clean plates
  BackgroundModelOptions learned;  // the learned model, for cameras without a plate
  bool use_plates = true;          // use background/ plates where present, default true
  int learn_frames = 60;  // frames sampled evenly over the capture to learn from, default 60
  // Where those frames are sampled: over the whole recording (Capture::recording_first() to
  // recording_end(), whatever frames the run reads), or, with this set, over the frames read
  // only. Default off: a background is the rig's, not the clip's, and a short clip shows the
  // subject at much the same places in all its frames. A frame outside the selection that does
  // not read is skipped. On the Pose2Sim demo, frames 0-59 every other one (the subject
  // standing through most of them; mocap run, 5 fit frames) fitted at a median IoU of 0.63 with
  // 24 of 30 frames valid when learned from those 30 frames, at 0.69 with all 30 valid when
  // learned over the demo's 100 (tests/recon/real_run_test.cc).
  bool learn_from_selection = false;
  // Boundary refinement (SilhouetteOptions::refine_band) for cameras whose frames are lossy:
  // JPEG images and videos store colour at half resolution, so that differencing grows the
  // person by about a pixel all round; where the plate's (or learned model's) refine_band is 0
  // these cameras use this band (px), 0 = never; default 2. Lossless frames (PNG) keep theirs:
  // on them the raw boundary is already exact and the refinement measured slightly worse.
  int lossy_refine_band = 2;
  MaskRepairOptions repair;  // learned masks repaired by the other views (FrameMasks)

  Status Validate() const;
};

// Silhouettes of a capture's frames, camera by camera, computed on demand.
class SilhouetteSource {
 public:
  // Prepares every camera: loads its plate, or learns its background model (which reads
  // `learn_frames` frames of that camera).
  static Result<std::unique_ptr<SilhouetteSource>> Create(const Capture& capture,
                                                          const SilhouetteStageOptions& options,
                                                          const Progress& progress = {});
  ~SilhouetteSource();

  // The silhouette (CV_8UC1, 0/255) of camera `cam` at capture position `k`; the image it was
  // computed from in `image` when not null.
  Result<cv::Mat> Mask(int cam, int k, cv::Mat* image = nullptr);
  // "plate" or "learned" for each camera.
  const std::string& method(int cam) const;

 private:
  struct Impl;
  explicit SilhouetteSource(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct SilhouetteCameraReport {
  std::string camera;
  std::string method;  // "plate" or "learned"
  int frames = 0;
  double mean_area = 0;         // mean silhouette area (pixels)
  int64_t pixels_restored = 0;  // given back by the mask repair, over all frames
  double mean_truth_iou = -1;   // mean IoU against truth/masks/ when the capture has them, else -1
};

struct SilhouetteStageReport {
  std::vector<SilhouetteCameraReport> cameras;
  double seconds = 0;
};

// Writes OUT/masks/<cam>/NNNNNN.png (capture frame numbers) for every frame and camera of the
// capture, so that a user can inspect and correct them and feed them back as masks/: the masks
// the hull, fit and track stages compute (FrameMasks), learned ones repaired by the views.
Result<SilhouetteStageReport> WriteSilhouettes(const Capture& capture,
                                               const SilhouetteStageOptions& options,
                                               const std::filesystem::path& out_dir,
                                               const Progress& progress = {});

}  // namespace mocap
