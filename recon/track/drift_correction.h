// Drift removal at key frames (Yamamoto's survey, §4.3) by a windowed batch solve.
//
// Tracking accumulates error. When a key frame's pose, re-fitted from scratch, replaces the
// tracked one, the difference delta = q_key (-) q_tracked must be spread over the frames tracked
// since the previous key frame, so that no frame jumps, and so that feet planted on the floor in
// those frames neither slide nor leave the floor. The frames of the window are solved together,
// for corrections c_i of their tracked poses q_i (i = 1..m), with c_0 = 0 at the previous key
// frame (its pose stays) and c_{m+1} = delta at the new one:
//
//   E(c) = sum_{i=0..m} |c_{i+1} - c_i|^2_S                         the correction is smooth
//        + w sum_i sum_{floor anchors a of i} (n_a . p_a(q_i + c_i) - d_a)^2     on the floor
//        + w sum_i sum_{other anchors a of i and i+1} (n_a . (p_a(q_{i+1} + c_{i+1})
//                                                      - p_a(q_i + c_i)))^2     no sliding
//        + b sum_i |c_i - r_i|^2_{S, off the held legs}        the body follows the ramp r
//
// An anchor (model/pose_refine.h) whose normal is the floor's holds a foot point at the floor's
// height, which drift does not change. The others (the two directions along the floor) held the
// point where its contact began; that place drifted with the tracking, so the correction moves
// it with the body, and only asks the point not to move between consecutive frames of the
// contact (the same anchor in both). In the first frame of the window, an anchor the previous
// key frame also had keeps its place, as that frame's pose does not change. A contact that began
// inside the window could then move as a whole along the floor at almost no cost; a weak prior
// (place_weight) holds each of its points near where the ramp below would put it.
//
// S weighs each dof by the share of the body its joint moves (the skinning weight of its subtree:
// 1 for the root, about 0.02 for an ankle), so that a held foot is kept flat by the ankle rather
// than by tilting the body over it; angles in radians and translations in metres weigh alike.
// The last term holds the dofs of the joints off the held legs (the root, trunk, head, arms, a
// free leg) near the ramp r_i = i / (m + 1) delta. Without it, the anchors' weight makes a
// fraction of a millimetre on a held point worth several centimetres of the whole body: where
// the held points cannot all be met exactly (the foot's shape against the floor, a leg at its
// limits), the solve moved the pelvis by up to 15 cm for a tenth of a millimetre.
// Without anchors the minimum is the linear ramp c_i = i / (m + 1) delta, whatever S.
// With them the legs of a frame with planted feet give where the ramp would slide the foot, and
// the difference spreads smoothly to the neighbouring frames instead of jumping where a contact
// begins and ends. The residuals are linearised with the skinned vertices' Jacobians
// (model/skinning.h) and the whole window is solved as one sparse block-tridiagonal system, by
// Levenberg-Marquardt; poses are kept within the joint limits.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/status.h"
#include "recon/fit/pose_refine.h"

namespace mocap {

// One tracked frame between two key frames.
struct DriftWindowFrame {
  Eigen::VectorXd q;                 // the tracked pose (body skeleton layout)
  std::vector<PointAnchor> anchors;  // the floor anchors it was solved with (may be empty)
};

struct DriftCorrectionOptions {
  // Weight of the anchor residuals (per m^2 each) against the smoothness (per rad^2 or m^2 of a
  // step), > 0; default 1e5: a held point 1 mm off costs as much as a step of 0.3 rad.
  double anchor_weight = 1e5;
  // Weight of the place prior (per m^2 each), >= 0; default 10: each point of a contact that
  // began inside the window is held near where the ramp puts it, 1 cm off costing as much as
  // 0.1 mm off a held place. 0: such a contact may move anywhere along the floor.
  double place_weight = 10.0;
  // Weight of the body's departure from the ramp (per rad^2 or m^2, times the dof's share), for
  // the dofs off the held legs, >= 0; default 1000: the pelvis 1 cm off the ramp costs as much as
  // a held point 1 mm off its place. 0: the body is as free as the legs.
  double body_weight = 1000.0;
  int iterations = 20;  // Levenberg-Marquardt iterations (re-linearised), >= 1; default 20
  // Stop when no correction changed by more than this in an iteration (rad or m); 1e-6.
  double tolerance = 1e-6;
  // A solve that holds the feet by moving the rest of the body, the root (pelvis) or any joint
  // off the held legs (trunk, head, arms, a free leg) further than this from where the ramp
  // puts it in some frame (m), is not taken: the ramp is, and the feet move with it. This
  // happens when the key pose's legs differ from the tracked ones beyond what the joint limits
  // let the held feet absorb, or when its feet stand elsewhere. The joints from the root to a
  // held point may move further. > 0; default 0.05.
  double max_body_shift = 0.05;

  Status Validate() const;
};

struct DriftCorrectionResult {
  std::vector<Eigen::VectorXd> q;  // the corrected poses, one per window frame
  // At the result (m): the largest |n . p - d| of a floor anchor (or of a place kept from the
  // previous key frame), and the largest slide of a held point between consecutive frames.
  double max_anchor_residual = 0;
  double max_slide = 0;
  int iterations = 0;  // Levenberg-Marquardt iterations taken
  bool ramp = false;   // the solve was not taken (max_body_shift): q is the plain ramp
};

// Corrects the `window` frames' poses, the key frame after them to be moved by
// `end_correction` (size skeleton.num_dofs(): the pose difference, root angles wrapped).
// `floor_normal` is the floor's unit normal; `previous_anchors` those the key frame before the
// window was solved with (may be empty). Errors name the frame and field at fault: a pose's
// size or values, an anchor's vertex or normal, the correction's size, the floor normal.
Result<DriftCorrectionResult> CorrectDrift(const BodyModel& body,
                                           const std::vector<DriftWindowFrame>& window,
                                           const Eigen::VectorXd& end_correction,
                                           const Eigen::Vector3d& floor_normal,
                                           const std::vector<PointAnchor>& previous_anchors = {},
                                           const DriftCorrectionOptions& options = {});

}  // namespace mocap
