// The pose of a body model in one frame from nothing: no T-pose, no manual initialisation
// (Yamamoto's survey, §3.3: a global search over forward-kinematics hypotheses scored by
// silhouette agreement, then local refinement).
//
// 1. Locate: the hull's centroid and extent give the body's place on the floor and its height.
// 2. Parts (§2.3): the hull's extremities, the vertices farthest along the surface (geodesic
//    distance over the mesh's edges) from the hull's centre that are local maxima over a radius
//    of a hand's size, are the candidates for the head, hands and feet. They are labelled in a
//    few ways: the head is the highest or (below a raised hand) the second highest, the lowest
//    of the rest a foot, the other foot the next lowest or one of the two after it (a raised
//    knee or a kick), the two others farthest along the surface hands.
// 3. Hypotheses: for each of `headings` root headings, every pose of a small library (standing,
//    arms down or raised, walking steps either way) with the body stood on the floor at the
//    hull's centre, and for each labelling a pose by inverse kinematics from the extremities
//    (§3.3.2) with the left and right sides assigned by that heading; a raised foot is also
//    solved with its knee bent. All are scored by silhouette agreement
//    (fit/silhouette_score.h: IoU and contour distance at the search resolution), in parallel.
// 4. Search: the best `refine_candidates` are refined (fit/pose_refine.h: hull and silhouette
//    terms) briefly and rescored. The best `final_candidates` are checked against their mirror
//    images (left and right swapped: a body seen from behind with its sides swapped casts
//    nearly the same silhouettes), and all are refined fully (or, screened, only those that
//    score nearly as well as the best after a brief refinement and are not the same pose as a
//    better one); the pose with the lowest silhouette cost wins.
// 5. Limbs: the winner can still be wrong in one limb further from its place than the
//    refinement's correspondences reach (an arm raised where the hypothesis had it down, a
//    leg raised on the wrong side). Both sides' legs, then both arms, are tried swapped; then
//    each arm and leg in turn over a grid of its proximal joint's swing (the distal joint as it
//    was and straight), and the best few swings again with the distal joint bent and the limb
//    twisted, the rest of the body held. When a limb moved, the pose is refined fully again and
//    kept if its silhouette cost is lower than the winner's.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/geometry.h"
#include "model/status.h"
#include "recon/fit/pose_refine.h"
#include "recon/fit/silhouette_score.h"
#include "recon/raycast/ray_caster.h"

namespace mocap {

struct PoseInitOptions {
  int headings = 12;  // root headings tried, evenly over the full turn, in [1, 360]; default 12
  int refine_candidates = 6;  // hypotheses refined briefly after scoring, >= 1; default 6
  int final_candidates = 2;   // of those, mirror-checked and refined fully, >= 1; default 2
  // Screening, default false (every finalist and mirror image is refined fully): the mirror
  // images are first refined briefly, and a finalist or mirror image is refined fully only when
  // its brief cost is at most finalist_cost_ratio (>= 1, default 1.5) times the best one's, and
  // some joint lies further than duplicate_distance (m, in [0, 1), default 0.03) from where it
  // is in every better one. Fewer full refinements, for callers that run many searches and
  // have a pose of their own to compare with (tracking's key frames).
  bool screen_finalists = false;
  double finalist_cost_ratio = 1.5;
  double duplicate_distance = 0.03;
  bool use_extremities = true;  // add inverse-kinematics hypotheses from the hull's extremities
  bool check_mirror = true;     // compare each finalist with its mirror image, default true
  // 5. Limbs: search each arm and leg of the winning pose over a grid of its own (and both
  // sides' legs, then arms, swapped), default true; a change must lower the silhouette cost by
  // more than limb_margin (>= 0, default 0.002).
  bool search_limbs = true;
  double limb_margin = 0.002;
  // Then each arm's best grid poses of this many swings away from the pose's, each refined
  // briefly from two elbow angles (SearchLimbs' refined_starts), >= 0, default 0 (none): on the
  // template scaled to the stature they did not change the fit frames' poses of the accuracy
  // benchmark's captures; the fit's second search on the personalised body is where they help
  // (FitStageOptions::limb_research).
  int limb_refined_starts = 0;
  // Extremities: local maxima of geodesic distance from the hull's centre over this radius (m),
  // > 0; default 0.25.
  double extremity_radius = 0.25;
  PoseRefineOptions brief;  // the brief refinement (defaults: 2 passes of 6 iterations, no
                            // final search: hypotheses are judged by their silhouette score)
  PoseRefineOptions full;   // the full refinement (defaults: PoseRefineOptions())
  int threads = 0;          // threads for scoring and refining hypotheses, 0 = all; default 0

  PoseInitOptions();
  Status Validate() const;
};

// One scored hypothesis, for reports.
struct PoseHypothesis {
  std::string source;       // "library:<name>", "extremities:<labelling>", "mirror of ..."
  double heading = 0;       // root yaw it started from (radians)
  double initial_cost = 0;  // silhouette cost before refinement (search resolution)
  double cost = 0;          // after the refinement it got (equal to initial_cost if none)
  Eigen::VectorXd q;
};

struct PoseInitResult {
  Eigen::VectorXd q;            // the chosen pose (skeleton layout)
  SilhouetteScore score;        // of the chosen pose, at full resolution
  PoseRefineResult refinement;  // its last (full) refinement
  std::string source;           // the hypothesis it came from ("... + limbs": moved by step 5)
  bool limbs_moved = false;     // the limb search bettered it
  int hypotheses_scored = 0;
  int hypotheses_refined = 0;
  std::vector<Vec3> extremities;          // hull extremities found (world, metres)
  std::vector<PoseHypothesis> finalists;  // after the full refinement, best first
  double seconds = 0;
};

// The data of one frame, as the search needs it. Pointers are borrowed.
struct PoseInitData {
  const TriMesh* hull = nullptr;             // the frame's visual hull (required)
  const RayCaster* hull_caster = nullptr;    // Embree scene of *hull (required)
  const SilhouetteTarget* target = nullptr;  // the frame's masks (required)
};

// The refinement's data for one frame: its hull and caster, and the rays through the boundary
// pixels of each of the target's views (pointers borrowed, as in PoseFitData), with their
// geometry prepared (PrepareFitGeometry) for every refinement against them.
PoseFitData MakePoseFitData(const TriMesh* hull, const RayCaster* hull_caster,
                            const SilhouetteTarget& target);

// Finds the pose of `model` (a canonical-skeleton body: joints named as in
// canonical_skeleton.h) in one frame. Errors name the missing input or the option at fault.
Result<PoseInitResult> InitialisePose(const BodyModel& model, const PoseInitData& data,
                                      const PoseInitOptions& options = PoseInitOptions());

// Step 5 alone, from pose q of a canonical-skeleton body in one frame (tracking calls it where
// a limb may have been lost): the limb search scored on `target` at the search resolution, from
// q's cost `cost` (negative: scored here), keeping a change that lowers it by more than
// `margin` (in [0, 1)); when a limb moved, the pose is refined on `fit` with `refine` by
// `refiner` (a refiner of `model`) and kept if its cost is still lower than q's. When a limb
// that moved had grid poses in other places scoring within 25% of the one kept (near ties,
// which the unrefined grid cannot decide), up to 3 of them are refined too, and one is taken
// if its cost is lower by more than 10%. These refinements have no temporal term
// (refine.temporal_weight is taken as 0): a reference in `fit`, such as tracking's prediction, is
// the pose that lost the limb. `threads` for the scoring, 0 = all. With refined_starts > 0 (>= 0),
// each arm is then tried from its best grid poses of that many swings away from its own, each
// refined briefly (2 passes of 6 iterations, no temporal term) from its grid elbow and from the
// elbow half bent, the best kept if it beats the cost by `margin`: an unrefined grid pose scores
// worse than a refined pose with the arm in the wrong place (pose_init.cc, RefinedArmStarts); about
// 40 ms a refinement.
struct LimbSearchResult {
  Eigen::VectorXd q;       // the pose kept: q itself unless `moved`
  bool moved = false;      // a limb moved and the refined pose scored better
  bool refined = false;    // a refinement was run
  double cost_before = 0;  // q's silhouette cost (search resolution)
  double cost = 0;         // the kept pose's
  int scored = 0;          // poses scored
  int starts_refined = 0;  // refined starts run (refined_starts, below)
  // Near ties refined too: grid poses of a limb that moved, elsewhere than the one kept and
  // scoring within 25% of it (pose_init.cc, kNearTie), at most 3.
  int alternatives_refined = 0;
  PoseRefineResult refinement;  // when moved
};
Result<LimbSearchResult> SearchLimbs(const BodyModel& model, const SilhouetteTarget& target,
                                     const PoseFitData& fit, const Eigen::VectorXd& q, double cost,
                                     double margin, const PoseRefineOptions& refine, int threads,
                                     PoseRefiner* refiner, int refined_starts = 0);

// The mirror image of pose q of a canonical-skeleton body in the vertical plane through the
// root along its heading: left and right joints' values swapped, the lateral-bend and twist of
// the trunk, neck and head and the root's roll negated.
Eigen::VectorXd MirrorPose(const Skeleton& skeleton, const Eigen::VectorXd& q);

// The hull's extremities (see above): vertices of `hull` whose geodesic distance from the
// vertex nearest the centroid is a local maximum within `radius` and at least 0.3 m.
std::vector<Vec3> HullExtremities(const TriMesh& hull, double radius);

}  // namespace mocap
