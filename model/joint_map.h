// The design's canonical joints (pelvis, spine, ..., right_toe) located on any skeleton.
//
// Each canonical joint is a weighted blend of points rigidly attached to joints of the skeleton:
//   p = sum_k w_k * (world_from_joint[joint_k] * offset_k),  sum_k w_k = 1,
// so a joint centre (one term, zero offset), a point fixed to a bone (one term with an offset),
// a site, or the midpoint of two joints (two terms of weight 1/2) are all expressible, and the
// point follows the skeleton through forward kinematics. Offsets are in the joint's frame, which
// at the rest pose has the world's orientation (model/skeleton.h), so a rest-pose world offset
// can be used as it is.
#pragma once

#include <string>
#include <vector>

#include "model/geometry.h"
#include "model/kinematics.h"
#include "model/skeleton.h"
#include "model/status.h"

namespace mocap {

// Where one canonical joint is on a skeleton.
struct CanonicalJointSource {
  struct Term {
    int joint = -1;              // joint index in the skeleton
    Vec3 offset = Vec3::Zero();  // point in the joint's frame (metres)
    double weight = 1.0;         // blend weight (unitless); a source's weights sum to 1
  };
  std::vector<Term> terms;

  // The centre of joint j.
  static CanonicalJointSource AtJoint(int joint);
  // A point fixed to joint j, given by its rest-pose world position.
  static CanonicalJointSource AtRestPoint(const Skeleton& skeleton, int joint,
                                          const Vec3& point_in_world);
  // A site of the skeleton.
  static CanonicalJointSource AtSite(const Skeleton& skeleton, int site);
  // (1 - t) * a + t * b of two sources (t = 0.5: the midpoint).
  static CanonicalJointSource Blend(const CanonicalJointSource& a, const CanonicalJointSource& b,
                                    double t);
};

// One source per canonical joint, in CanonicalJointNames() order.
struct CanonicalJointMap {
  std::vector<std::string> names;             // CanonicalJointNames()
  std::vector<CanonicalJointSource> sources;  // #names

  // Checks one source per canonical name, each with at least one term, joint indices inside
  // the skeleton, finite offsets, non-negative weights summing to 1 (within 1e-9).
  Status Validate(const Skeleton& skeleton) const;
};

// World positions of the canonical joints at a state of `skeleton`, #canonical by 3.
Points3 CanonicalJointPositions(const CanonicalJointMap& map, const Skeleton& skeleton,
                                const KinematicState& state);

// The 3 by #dofs Jacobian of canonical joint k: sum_t w_t * PointJacobian(joint_t, p_t).
Eigen::Matrix3Xd CanonicalJointJacobian(const CanonicalJointMap& map, const Skeleton& skeleton,
                                        const KinematicState& state, int k);

// The map of a skeleton whose joints carry the canonical names (MakeCanonicalSkeleton()): each
// canonical joint is the joint of that name. A name the skeleton lacks gets an empty source,
// which Validate() reports.
CanonicalJointMap IdentityCanonicalMap(const Skeleton& skeleton);

// The map of the MakeHuman CMU-style rig (LoadMakeHumanBody): bone heads are the rig's joint
// centres, which lie inside the body.
//   pelvis   Hips head: the point the pelvis turns about when this rig poses the body, inside
//            the pelvis 24 mm above and 2 mm in front of the midpoint of the hip-joint centres.
//            The canonical template's pelvis also sits above that midpoint (by 0.03 stature),
//            so the root bone is the closer match; where a protocol defines the pelvis as the
//            midpoint of the hip-joint centres, Blend() of the two hips gives it
//   spine    Spine head (lumbar spine; LowerBack's head is only 46 mm above the Hips head)
//   chest    Spine1 head          neck   Neck head (base of the neck)
//   head     the Head_centre site (LoadMakeHumanBody): the centroid of the solid above the chin,
//            as the template's head joint is the centre of its head. (The midpoint of the Head
//            bone, skull base to crown, lies 54 mm behind and above it.)
//   per side clavicle LeftShoulder (sterno-clavicular joint), shoulder LeftArm (gleno-humeral
//            centre), elbow LeftForeArm, wrist LeftHand, hip LeftUpLeg (hip-joint centre),
//            knee LeftLeg, ankle LeftFoot, toe LeftToeBase (ball of the foot); Right... alike.
// Fails naming the first bone or site the skeleton lacks.
Result<CanonicalJointMap> MakeHumanCanonicalMap(const Skeleton& makehuman_skeleton);

}  // namespace mocap
