// Forward kinematics p = f(q) and the analytic Jacobian dp/dq of points carried by joints.
#pragma once

#include <vector>

#include "model/geometry.h"
#include "model/skeleton.h"

namespace mocap {

// The world pose of every joint for one pose vector, plus what the Jacobian needs.
struct KinematicState {
  std::vector<Isometry3> world_from_joint;  // #joints
  // Per pose entry: the world direction of its axis at this pose (translation axis or rotation
  // axis), #dofs by 3.
  Points3 dof_axis_in_world;
  // Per pose entry: the joint it belongs to.
  std::vector<int> dof_joint;
  // Per pose entry: true for a translation.
  std::vector<bool> dof_is_translation;

  Vec3 JointPosition(int joint) const { return world_from_joint[joint].translation(); }
  // #joints by 3 world positions.
  Points3 JointPositions() const;
};

// Evaluates the skeleton at pose q (size skeleton.num_dofs()).
KinematicState ForwardKinematics(const Skeleton& skeleton, const Eigen::VectorXd& q);

// The 3 by #dofs Jacobian of a point rigidly attached to `joint`, whose world position at the
// state's pose is `point_in_world`. Columns of dofs that do not move the joint are zero.
//   translation dof:  J_k = a_k
//   rotation dof:     J_k = a_k x (p - o_k), a_k its world axis, o_k its joint's world position
Eigen::Matrix3Xd PointJacobian(const Skeleton& skeleton, const KinematicState& state, int joint,
                               const Vec3& point_in_world);

// Adds w * PointJacobian(...) into J (3 by #dofs), touching only the joint's ancestor columns.
void AccumulatePointJacobian(const Skeleton& skeleton, const KinematicState& state, int joint,
                             const Vec3& point_in_world, double w, Eigen::Ref<Eigen::Matrix3Xd> J);

// The same as PointJacobian for a site.
Eigen::Matrix3Xd SiteJacobian(const Skeleton& skeleton, const KinematicState& state, int site);

// World position of a site at the state's pose.
Vec3 SitePosition(const Skeleton& skeleton, const KinematicState& state, int site);

// Skinning transforms world_from_joint * (rest world_from_joint)^-1 for each joint: the motion
// of a rest-pose point that follows the joint rigidly.
std::vector<Isometry3> SkinningTransforms(const Skeleton& skeleton, const KinematicState& state);

}  // namespace mocap
