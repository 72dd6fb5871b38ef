// An articulated skeleton: a tree of joints with rest offsets, degrees of freedom and limits.
//
// Frames: at the rest pose every joint frame has the world's orientation (X = the subject's
// left, Y = backwards, Z = up for the built-in template) and sits at its rest position, so a
// joint's rotational axes are given in world directions at rest. A pose q = 0 is the rest pose.
//
// Pose vector layout (Skeleton::num_dofs() entries, joints in index order, parents first):
//   free joint (the root):  tx ty tz (metres, added to the rest position, world axes),
//                           then three rotations (radians) about its axes in order;
//   ball joint:  3 rotations, universal: 2, hinge: 1 (radians), about the joint's axes in order.
// A joint's rotation is R = R(axis_0, q_0) * R(axis_1, q_1) * ... (intrinsic: later axes are
// carried by the earlier rotations).
#pragma once

#include <string>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

enum class JointType { kFree, kBall, kUniversal, kHinge };

// Number of pose entries of a joint type: 6, 3, 2, 1.
int DofCount(JointType type);
// Number of rotational degrees of freedom of a type: 3, 3, 2, 1.
int RotationCount(JointType type);
const char* JointTypeName(JointType type);

struct Joint {
  std::string name;
  int parent = -1;             // index of the parent joint; -1 for the root
  Vec3 offset = Vec3::Zero();  // rest position minus the parent's rest position (metres)
  JointType type = JointType::kBall;
  std::vector<Vec3> axes;     // unit rotation axes in the joint's rest frame, RotationCount()
  std::vector<double> lower;  // per rotation: lower limit (radians), may be -inf
  std::vector<double> upper;  // per rotation: upper limit (radians), may be +inf
  std::vector<std::string> dof_names;  // per rotation: e.g. "flexion"
};

// A named point fixed to a joint (end of a limb, top of the head): used to shape surfaces.
struct Site {
  std::string name;
  int joint = -1;
  Vec3 offset = Vec3::Zero();  // rest position minus the joint's rest position (metres)
};

class Skeleton {
 public:
  // Adds a joint whose parent (if any) was added before; returns its index.
  int AddJoint(Joint joint);
  int AddSite(Site site);

  int num_joints() const { return static_cast<int>(joints_.size()); }
  int num_dofs() const { return num_dofs_; }
  const Joint& joint(int i) const { return joints_[i]; }
  Joint& mutable_joint(int i) { return joints_[i]; }
  const std::vector<Joint>& joints() const { return joints_; }
  const std::vector<Site>& sites() const { return sites_; }
  std::vector<Site>& mutable_sites() { return sites_; }

  // Index of the joint called `name`, or -1.
  int Find(const std::string& name) const;
  int FindSite(const std::string& name) const;
  // First pose entry of joint i and its count.
  int dof_offset(int i) const { return dof_offsets_[i]; }
  int dof_count(int i) const { return DofCount(joints_[i].type); }
  std::vector<int> Children(int i) const;
  // True if `ancestor` is `joint` or lies on the path from `joint` to the root.
  bool IsAncestorOrSelf(int ancestor, int joint) const;

  // World position of joint i at the rest pose.
  Vec3 RestPosition(int i) const;
  Vec3 SiteRestPosition(int site) const;
  // All rest positions, #joints by 3.
  Points3 RestPositions() const;

  // Names "joint.dof" for each pose entry, e.g. "pelvis.tx", "left_knee.flexion".
  std::vector<std::string> DofNames() const;
  // Pose-vector bounds (translations unbounded).
  Eigen::VectorXd LowerBounds() const;
  Eigen::VectorXd UpperBounds() const;
  // Clamps q into the joint limits.
  Eigen::VectorXd Clamp(const Eigen::VectorXd& q) const;

  // Checks the tree (one root, parents before children, unique names), axes and limits.
  Status Validate() const;

 private:
  std::vector<Joint> joints_;
  std::vector<Site> sites_;
  std::vector<int> dof_offsets_;
  int num_dofs_ = 0;
};

}  // namespace mocap
