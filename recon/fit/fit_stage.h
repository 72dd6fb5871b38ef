// `mocap fit`: from a capture to the subject's own body model.
//
//   1. Candidates: up to candidate_frames frames spread evenly over the capture; for each, its
//      masks (the capture's, cleaned like computed silhouettes, or silhouettes from its images)
//      and its visual hull.
//   2. Fit frames: fit_frames of them with varied poses, by farthest-point sampling of a
//      heading-invariant hull descriptor (per height slice the horizontal reach of the hull from
//      its axis, its height and volume), from the tallest hull, skipping the neighbours of
//      chosen frames while there are enough others; frames whose hull is not one body of human
//      volume are skipped.
//   3. Stature: the tallest candidate hull's height (hulls are tight at the top of the head).
//   4. Pose from nothing in every fit frame (fit/pose_init.h), on the template reshaped to that
//      stature. A frame whose pose agrees with its silhouettes much less than the others' (mean
//      IoU below their median by more than reject_iou_margin: an unusual pose the search did not
//      find, such as a high kick or a kneel) would bend the shape to a wrong pose: it is set
//      aside and the next frame of the sampling order is tried instead, up to spare_frames.
//   5. Shape over the fit frames jointly (fit/shape_fit.h); then each frame's limbs searched
//      again on the personalised body, and the shape solved again where a limb moved far
//      (limb_research).
//   6. Output in OUT: body.glb (the personalised, skinned and rigged model in its rest pose),
//      body.obj (its rest surface), fit.json (shape parameters, the frames used, per frame the
//      pose, the joint centres (world, metres, in the skeleton's joint order), silhouette
//      agreement and residuals), overlays/<cam>_NNNNNN.png (each fitted frame's
//      image with the model's outline, skeleton and the mask's contour).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/canonical_skeleton.h"
#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/fit/pose_init.h"
#include "recon/fit/shape_fit.h"
#include "recon/hull/hull_stage.h"
#include "recon/hull/visual_hull.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette_stage.h"

namespace mocap {

struct FitStageOptions {
  int fit_frames = 10;        // frames the shape is fitted over, >= 1; default 10
  int candidate_frames = 40;  // frames examined to choose them from, >= fit_frames; default 40
  MaskSource masks_from = MaskSource::kAuto;  // masks/ when present (auto), or one of them
  SilhouetteStageOptions silhouettes;         // when silhouettes are computed from the images
  // The hulls the fit uses (voxel 1 cm, no remeshing by default). min_views 0 and an empty
  // working volume: chosen as the hull stage does (ChooseMinViews, SharedFieldOfView).
  VisualHullOptions hull;
  // Plausible hull volumes of one person (m^3); frames outside are not fitted; default
  // [0.02, 0.25].
  double min_volume = 0.02;
  double max_volume = 0.25;
  // A fit frame whose pose from nothing has a mean IoU below the median of the fit frames' by
  // more than this is not fitted, >= 0; default 0.1.
  double reject_iou_margin = 0.1;
  // Further frames, in the sampling order, tried in place of those set aside, >= 0; default 5.
  int spare_frames = 5;
  PoseInitOptions init;        // pose from nothing
  ShapeFitOptions shape;       // the shape fit
  bool personalise = true;     // fit the shape (false: poses only, on the stature-scaled template)
  bool write_overlays = true;  // overlays/<cam>_NNNNNN.png, default on
  // After the shape fit, each fit frame's limbs searched again on the personalised body (the
  // limb search of init, each arm also from limb_research_starts refined starts, >= 1, default
  // 3: SearchLimbs' refined_starts); when a joint of some frame moves more than
  // limb_research_distance (m, > 0, default 0.1: a limb on the wrong side, not a correction),
  // the shape is fitted again from those poses, and that fit kept if its frames' mean silhouette
  // cost is lower. Needs init.search_limbs. The poses from nothing are found on the
  // stature-scaled template, where a limb can end far from its place, and the shape fit then
  // bends the body to it. Default off (`mocap fit --limb-research`): on the accuracy benchmark it
  // brought the fit frames' mean joint error of MakeHuman 131_01 from 47.4 to 34.4 mm (4 frames
  // with a wrist 500-580 mm off, 2 of them mended), far template 131_01 from 47.2 to 39.3 and
  // over the 10 cases from 28.7 to 27.2 mm, but tracking with the bodies it gave did not
  // improve: MPJPE far template 131_01 19.2 -> 23.3 mm (its forearm fitted 11.5% short, not
  // 5.7%), MakeHuman 02_02 27.9 -> 30.5, the other cases within 0.6 mm; and it adds 10-18 s to
  // a fit of 10 frames.
  bool limb_research = false;
  int limb_research_starts = 3;
  double limb_research_distance = 0.1;

  FitStageOptions();
  Status Validate() const;
};

struct FitFrameReport {
  int frame = 0;                // capture frame number
  Eigen::VectorXd q;            // pose on the personalised body
  SilhouetteScore score;        // agreement of the personalised body there, full resolution
  double init_seconds = 0;      // pose from nothing
  std::string init_source;      // the hypothesis the pose came from
  double hull_volume = 0;       // m^3
  double hull_height = 0;       // m above the floor
  PoseRefineResult refinement;  // the last refinement's residuals
};

// A frame set aside because its pose from nothing agreed too little with its silhouettes.
struct RejectedFitFrame {
  int frame = 0;
  double mean_iou = 0;
  std::string init_source;
};

struct FitStageReport {
  ShapeParams shape;
  double stature_estimate = 0;  // from the hulls (m)
  double stature = 0;           // of the personalised body: floor to the top of its head (m)
  std::vector<FitFrameReport> frames;
  std::vector<RejectedFitFrame> rejected;  // in the order they were tried
  double reject_below_iou = 0;             // the threshold the fit frames were held to
  std::vector<int> candidate_frames;       // capture frame numbers examined
  std::vector<std::string> cameras;
  BodyModel body;  // the personalised body
  double seconds = 0;
  double seconds_hulls = 0;
  double seconds_init = 0;
  double seconds_shape = 0;
  double seconds_shape_poses = 0;   // of seconds_shape: pose refinement
  double seconds_shape_params = 0;  // shape parameters
  // The shape fit's pose / shape rounds: rms silhouette residual (m) and shape step after each.
  std::vector<double> shape_round_silhouette_rms, shape_round_steps;
  int shape_round_undone = -1;     // a round undone for worsening the silhouettes, or -1
  double seconds_shape_field = 0;  // displacement field
  // limb_research: the fit frames whose limbs moved further than limb_research_distance, when
  // the shape fitted again from them was kept, and the time it took (search and second fit).
  std::vector<int> limbs_researched;
  double seconds_limb_research = 0;
};

// Runs the fit and writes its outputs into out_dir (created if needed).
Result<FitStageReport> RunFit(const Capture& capture, const FitStageOptions& options,
                              const std::filesystem::path& out_dir, const Progress& progress = {});

// The median mean IoU of the fitted frames' poses (FitFrameReport::score), 0 when none is known.
double MedianFitIou(const FitStageReport& fit);

// Below this median IoU of the fitted frames, the masks agree poorly with any pose: the accuracy
// benchmark's synthetic captures (realistic noise, one with a corrupted mask a frame) fit at
// 0.87-0.94, the Pose2Sim demo's learned masks at 0.75, and its first 60 frames at 0.69 (0.63
// with the background learned from those frames alone, where the subject mostly stands and is
// in part taken for background).
inline constexpr double kPoorFitIou = 0.8;

// A warning, when MedianFitIou(fit) is below kPoorFitIou, that says so and where the masks came
// from (the capture's masks/, its background/ plates, or a learned background, as `source` and
// the capture have it) with what to check; empty otherwise.
std::string PoorMaskAgreementWarning(const Capture& capture, MaskSource source,
                                     const FitStageReport& fit);

}  // namespace mocap
