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
//      stature.
//   5. Shape over the fit frames jointly (fit/shape_fit.h).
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
  PoseInitOptions init;        // pose from nothing
  ShapeFitOptions shape;       // the shape fit
  bool personalise = true;     // fit the shape (false: poses only, on the stature-scaled template)
  bool write_overlays = true;  // overlays/<cam>_NNNNNN.png, default on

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

struct FitStageReport {
  ShapeParams shape;
  double stature_estimate = 0;  // from the hulls (m)
  double stature = 0;           // of the personalised body: floor to the top of its head (m)
  std::vector<FitFrameReport> frames;
  std::vector<int> candidate_frames;  // capture frame numbers examined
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
};

// Runs the fit and writes its outputs into out_dir (created if needed).
Result<FitStageReport> RunFit(const Capture& capture, const FitStageOptions& options,
                              const std::filesystem::path& out_dir, const Progress& progress = {});

}  // namespace mocap
