// The subject's own body (Yamamoto's survey, §6(3): the body's shape measured from video):
// the template's shape solved jointly over several frames of varied poses, then a per-vertex
// displacement field, the skeleton re-estimated inside the personalised surface.
//
// Rounds of, in turn:
//  1. Poses: each frame's pose refined (fit/pose_refine.h) with the current body.
//  2. Shape: the 20 shape parameters (ShapeParams: stature, segment lengths, girths) by
//     Gauss-Newton over every frame at once, the poses held, with the residuals (metres)
//       silhouette   for each view, the model's contour vertices (normal nearly perpendicular
//                    to the viewing ray, projecting onto the outline of the model's own mask)
//                    at their signed distance from the observed mask's outline, pixels times
//                    depth / focal length: zero on the outline, positive outside the mask;
//       inside hull  each sampled model vertex outside the hull, by its distance from it: the
//                    hull contains the body, so the model may not leave it (one-sided, because
//                    the hull over-estimates the concavities between the legs and under the
//                    arms, which the silhouettes resolve);
//       prior        each parameter's distance from the starting shape in units of its spread
//                    among adults (kShapePriorWidths: segment lengths and widths vary by about
//                    5% of stature between people, girths by about 15%), so that the lengths of
//                    segments the silhouettes see poorly (where a straight limb bends) stay
//                    near the population's proportions while girths follow the data.
//     The Jacobian is by central differences of the reshaped (model/shape_deform.h), posed
//     model, the vertex sets and signs held over an iteration.
// Then the displacement field: each contour vertex of each view asks to move along its normal by
// minus its silhouette residual, each vertex outside the hull back to it; the targets are
// averaged per vertex over views and frames and spread over the surface by a Laplacian-smoothed
// solve (model/mesh_laplacian.h), clamped to max_displacement. The joints follow the shape: by
// default they are the skeleton of the solved shape parameters (every segment length and
// offset scales with the surface's parameters); optionally they are re-estimated from the
// displaced surface by the template's joint regressor (model/joint_regressor.h), which
// however amplifies local displacements (at the wrists it shortened the forearm by 27% on a
// synthetic subject, against 8% from the parameters alone). The poses are refined once more on
// the final body.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/canonical_skeleton.h"
#include "model/geometry.h"
#include "model/joint_regressor.h"
#include "model/status.h"
#include "recon/fit/pose_refine.h"
#include "recon/fit/silhouette_score.h"
#include "recon/raycast/ray_caster.h"

namespace mocap {

// One frame of the shape fit. Pointers are borrowed and must outlive the call.
struct ShapeFitFrame {
  int frame = 0;                             // capture frame number, for reports
  const TriMesh* hull = nullptr;             // the frame's visual hull
  const RayCaster* hull_caster = nullptr;    // its Embree scene
  const SilhouetteTarget* target = nullptr;  // the frame's masks
  Eigen::VectorXd q;                         // starting pose (e.g. from InitialisePose)
};

// Prior widths of the shape vector's entries (ShapeParams::ToVector order): stature 0.03 m (the
// hull measures it), lengths and widths 0.05, girths 0.15 (dimensionless multipliers).
std::vector<double> ShapePriorWidths();

struct ShapeFitOptions {
  // Pose / shape alternations, >= 1; default 5. Holding one while solving the other moves
  // slowly along a valley of the two together (where a nearly straight limb bends, say): the
  // shape's steps shrink by about a third a round. On the far-shape template capture (5 fit
  // frames) the joint error was 11.4 / 10.6 / 10.1 mm with 3 / 5 / 8 rounds, each round after
  // the first costing about 1.5 s for 5 frames.
  int rounds = 5;
  int gauss_newton_iterations = 3;  // shape iterations per round, >= 1; default 3
  // The rounds stop once a round's shape step is below this (the largest change of an entry of
  // the shape vector: metres of stature, dimensionless ratios), >= 0; default 0.002.
  double shape_tolerance = 0.002;
  // A round after the first whose rms silhouette residual rises by more than this fraction
  // over the last round's is undone and ends the rounds, >= 0; default 0.02. (Synthetic
  // captures rise by 0.8% at most from round to round; the real four-camera demo's second round
  // rose 2.6%, and its later rounds kept rising while the shape wandered.)
  double max_round_rise = 0.02;
  // Correspondence passes of the pose refinement in the rounds after the first, whose poses
  // start converged for a nearly equal shape (the first round and the final poses run
  // refine.outer_iterations), >= 1; default 2.
  int later_round_passes = 2;
  // Weight of the prior (per squared prior width), >= 0; default 4e-6: a change of one width
  // costs as much as 2 mm of rms residual.
  double shape_prior_weight = 4e-6;
  double inside_hull_weight = 1.0;       // weight of the inside-hull residuals, >= 0; default 1
  double inside_hull_tolerance = 0.005;  // distance outside the hull not penalised (m), 0.005
  int vertex_stride = 3;        // every n-th model vertex enters the residuals, >= 1; default 3
  double contour_cosine = 0.3;  // contour vertices: |cos(normal, ray)| below this; default 0.3
  // Silhouette residuals larger than this are dropped as outliers (m), > 0; default 0.08.
  double max_silhouette_residual = 0.08;
  bool displacement_field = true;  // solve the per-vertex displacement field, default on
  // Smoothness of the displacement field (mesh_laplacian.h), >= 0; default 20.
  double displacement_smoothness = 20.0;
  double max_displacement = 0.03;  // largest displacement of a vertex (m), > 0; default 0.03
  PoseRefineOptions refine;        // the per-frame pose refinement
  // Joints of the personalised body: false (default) the skeleton of the shape parameters, true
  // regressed from the displaced surface (see above).
  bool joints_from_surface = false;
  JointRegressorOptions regressor;  // learning the joint regressor, with joints_from_surface
  int threads = 0;                  // 0 = all cores

  Status Validate() const;
};

struct ShapeFitFrameResult {
  int frame = 0;
  Eigen::VectorXd q;            // the pose on the final body
  SilhouetteScore score;        // of the final body at that pose, full resolution
  PoseRefineResult refinement;  // the last pose refinement
};

struct ShapeFitResult {
  ShapeParams shape;     // the solved shape parameters
  Points3 displacement;  // #V by 3, rest-pose displacement field (m)
  BodyModel body;        // the personalised body (joints regressed from its surface)
  std::vector<ShapeFitFrameResult> frames;
  std::vector<double> round_silhouette_rms;  // rms silhouette residual after each round (m)
  std::vector<double> round_shape_steps;     // each round's shape step (see shape_tolerance)
  int round_undone = -1;                     // the round undone by max_round_rise, or -1
  double seconds = 0;                        // the whole fit
  double seconds_poses = 0;                  // of which pose refinement
  double seconds_shape = 0;                  // shape parameters (Gauss-Newton)
  double seconds_displacement = 0;           // the displacement field (and the joint regressor)
};

// Fits the shape of `base` (the template built for `base_shape`: its skeleton is
// MakeCanonicalSkeleton(base_shape)) to the frames. Errors name the frame or option at fault.
Result<ShapeFitResult> FitShape(const BodyModel& base, const ShapeParams& base_shape,
                                const ShapeParams& initial_shape,
                                const std::vector<ShapeFitFrame>& frames,
                                const ShapeFitOptions& options = ShapeFitOptions());

}  // namespace mocap
