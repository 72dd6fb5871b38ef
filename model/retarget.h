// Retargeting a BVH motion onto any of our skeletons through a joint-name map.
//
// Method. The source's joint and End Site positions are evaluated from the file
// (BvhGlobalTransforms), rotated into our Z-up world and scaled by the ratio of the target's
// leg length to the source's (hip to ankle along the chain, left and right summed), about the
// source's floor: a source height z above the floor becomes scale * z + target sole height +
// ankle lift, where the target sole height is the lowest of the mapped foot points (ankle, toe,
// End Sites below the ankles) in the target's rest pose, and the ankle lift is the target's rest
// ankle height above that sole less the source's ankle height in its planted frames (median,
// scaled): how high an ankle stands above the sole is anatomy (CMU's ankle joints sit lower,
// scaled, than MakeHuman's), and a planted foot must stand flat on the target's sole. The source
// floor is a plane fitted to each foot's lowest mapped point in the frames where that point is
// planted (a capture's floor may be tilted in its world by a fraction of a degree, which over a
// walk of several metres is centimetres), the source being turned about a horizontal axis to level
// it; without planted frames it is a low percentile of the lowest foot point. Horizontally the
// scaled positions are kept, and so is the heading: the target walks the actor's path, scaled like
// its legs.
//
// Each frame is then solved for the target pose q by damped least squares (Levenberg–Marquardt
// on the analytic PointJacobian of model/kinematics.h, joint limits by projection with the dofs
// pressed against a limit held out of the step, warm started from the previous frame; the first
// frame starts from the best of 64 root orientations). The terms, all in metres:
//   anchor      the midpoint of the target's hips at the source hips' midpoint;
//   ankles      each target ankle at the source's ankle;
//   segments    for every other mapped target point n with nearest mapped ancestor m, the
//               vector p_n - p_m equal to
//                 |rest vector| * the source's current direction m'->n'  when m has n as its only
//                   mapped child (a limb segment: directions are copied, so the source's T-pose,
//                   or any other rest pose, does not matter, only its motion), or
//                 R_m' * rest vector  otherwise (a branching segment such as the pelvis or the
//                   chest, a source segment of zero length, or one of
//                   RetargetOptions::turned_segments, or a foot from its ankle): the target's
//                   own rest vector turned by the source joint's world rotation R_m', because
//                   both skeletons' rests agree on the trunk (upright, facing forwards) and on
//                   the feet (flat on the floor) but not on their shape (the toe joint of CMU's
//                   rigs sits a little below the ankle, MakeHuman's near the sole: copying the
//                   direction would stand the target on its heels, its toes raised);
//   orientation for every mapped ball or free joint, its world rotation near R_m' * Q_m, where
//               Q_m turns the target's rest direction to its one mapped child onto the source's
//               (identity for branching joints and turned segments), lever 0.1 m: this fixes the
//               twists positions leave free (head yaw, a straight limb's roll) and weighs little
//               otherwise; for the ankles only the up axis, so that the feet do not roll onto their
//               edges;
//   floor       no sole point (joints below the ankle, sites on the ankle and below) lower than
//               its rest height; and, for a planted foot (the source foot's lowest point slow
//               and near the floor), the sole point lowest in a first solve without this term
//               at its rest height, in a second solve. Taking that point from the first solve,
//               which follows the source's foot, lets a rolling foot pass from heel to toes;
//   temporal    a small pull towards the previous frame's pose, for what remains free.
// The per-frame residual is the mean, over the anchor, ankle and segment terms, of the distance
// between the target point (or vector) and its goal: what the target's proportions, joint types
// and limits leave unmatched.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "model/bvh.h"
#include "model/skeleton.h"
#include "model/status.h"

namespace mocap {

// Target joint or site name -> source BVH joint name, or "<joint>_end" for the End Site of a
// source joint (BvhToSkeleton's site names).
using BvhJointMap = std::map<std::string, std::string>;

// The joint namings of the CMU conversions.
enum class BvhNaming {
  kUnknown,
  kMotionBuilder,  // Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftArm, LeftForeArm, ... (12_03)
  k3dsMax,         // Hips, LeftHip, LeftKnee, LeftAnkle, LeftShoulder, LeftElbow, ... (131_01)
  kDaz,            // hip, abdomen, chest, lThigh, lShin, lFoot, lShldr, lForeArm, ... (02_02)
};
const char* BvhNamingName(BvhNaming naming);

// The map from the canonical joints and sites (model/canonical_skeleton.h) to a naming; empty
// for kUnknown. Canonical points the naming lacks are left out (the DAZ skeleton has no toe
// joint and no End Site on the head).
BvhJointMap BuiltInJointMap(BvhNaming naming);
// The built-in naming all of whose source joints the file has (the most specific if several
// do), or kUnknown.
BvhNaming DetectBvhNaming(const BvhMotion& source);
// Every target joint whose name is a source joint's, and every target site named like a source
// End Site ("<joint>_end"): for a target named like the source.
BvhJointMap IdenticalNameMap(const Skeleton& target, const BvhMotion& source);
// A map from JSON text, {"pelvis": "Hips", ...}; errors name `source_name`.
Result<BvhJointMap> ParseJointMapJson(const std::string& text, const std::string& source_name);
Result<BvhJointMap> ReadJointMapJson(const std::filesystem::path& path);
// Checks that every target name is a joint or site of `target` and every source name a joint
// or End Site of `source`; errors name `map_name` and the missing joint.
Status CheckJointMap(const BvhJointMap& map, const Skeleton& target, const BvhMotion& source,
                     const std::string& map_name);

struct RetargetOptions {
  // Target -> source names; empty = automatic: the built-in map of the source's naming when the
  // target has the canonical joints, else IdenticalNameMap(). Default empty.
  BvhJointMap joint_map;
  std::string joint_map_name = "joint map";  // named in errors, e.g. the JSON file; default that
  // Target joints at the top and bottom of the legs (scale, anchor, feet). Names the target
  // lacks are looked up through the built-in map of the source's naming (for a target named like
  // the source). Default the canonical names.
  std::array<std::string, 2> hips = {"left_hip", "right_hip"};
  std::array<std::string, 2> ankles = {"left_ankle", "right_ankle"};
  // Target joints whose segment to their one mapped child is turned with the source joint's
  // rotation instead of copying the source's direction: segments whose rest directions differ
  // by anatomy rather than by rest pose. The CMU clavicles rise from a low point of the
  // sternum, the template's run level from the top of the chest, so copying their direction
  // would raise the template's shoulders. Default the template's clavicles.
  std::vector<std::string> turned_segments = {"left_clavicle", "right_clavicle"};
  double scale = 0.0;       // metres per source unit; 0 = from leg lengths; default 0
  bool source_y_up = true;  // the source file is Y up (BVH's usual convention); default true
  int max_iterations = 30;  // LM iterations per frame after the first; default 30
  int first_frame_iterations = 300;  // LM iterations for the first frame (from rest); default 300
  double initial_damping = 1e-3;     // LM damping, relative to diag(J^T J); default 1e-3
  double tolerance = 1e-8;  // stop when the cost decreases by less than this fraction; 1e-8
  // A frame whose residual after the warm-started solve exceeds this (m) is solved again from
  // the limbs' rest pose, keeping the better fit; default 0.015.
  double restart_residual = 0.015;
  double anchor_weight = 1.0;            // hips-midpoint term; default 1
  double foot_weight = 3.0;              // ankle positions; default 3
  double foot_orientation_weight = 2.0;  // the feet's up axes (lever 0.1 m); default 2
  double segment_weight = 1.0;           // segment-vector terms; default 1
  double orientation_weight = 0.2;       // orientation terms (lever 0.1 m); default 0.2
  double temporal_weight = 1e-3;         // pull to the previous pose (m or rad); default 1e-3
  double contact_weight = 10.0;  // a planted foot's lowest sole point on the floor; default 10
  // A foot point slower than this many leg lengths per second is planted (contact weight 1,
  // falling to 0 at twice the speed); default 0.25 (0.2 m/s for an adult).
  double contact_speed = 0.25;
  bool fit_floor_slope = true;  // fit a tilted floor plane (false: a level one); default on
  // Without 20 planted-foot samples: the floor is this percentile (%) of the lowest foot point
  // over all frames; default 5.
  double floor_percentile = 5.0;

  Status Validate() const;
};

// Why one frame's iterations stopped.
enum class RetargetTermination { kConverged, kMaxIterations };

struct RetargetResult {
  std::vector<Eigen::VectorXd> poses;  // one target pose per source frame
  double fps = 30.0;                   // frames per second, the source's
  std::vector<double> residual;        // per frame: mean distance of the position terms (m)
  std::vector<int> iterations;         // per frame: LM iterations used
  std::vector<RetargetTermination> termination;  // per frame
  double scale = 1.0;                            // metres per source unit that was used
  // The source's floor, in its world after the axis change (Z up, source units):
  // z = source_floor + source_floor_slope . (x, y).
  double source_floor = 0.0;
  Eigen::Vector2d source_floor_slope = Eigen::Vector2d::Zero();
  double target_sole = 0.0;  // the target's rest sole height (m)
  // The floor maps to target_sole + ankle_lift (m): the target's rest ankle height above its
  // sole less the source's planted ankle height, scaled (see the top; 0 without planted frames).
  double ankle_lift = 0.0;
  BvhJointMap joint_map;                   // the map that was used
  BvhNaming naming = BvhNaming::kUnknown;  // the source's detected naming
};

// Retargets every frame of `source` onto `target` (see the file comment).
Result<RetargetResult> RetargetBvh(const BvhMotion& source, const Skeleton& target,
                                   const RetargetOptions& options = {});

}  // namespace mocap
