#include "model/kinematics.h"

namespace mocap {

Points3 KinematicState::JointPositions() const {
  Points3 p(world_from_joint.size(), 3);
  for (size_t i = 0; i < world_from_joint.size(); ++i) {
    p.row(static_cast<int>(i)) = world_from_joint[i].translation().transpose();
  }
  return p;
}

KinematicState ForwardKinematics(const Skeleton& skeleton, const Eigen::VectorXd& q) {
  const int nj = skeleton.num_joints();
  KinematicState s;
  s.world_from_joint.resize(nj);
  s.dof_axis_in_world.resize(skeleton.num_dofs(), 3);
  s.dof_joint.resize(skeleton.num_dofs());
  s.dof_is_translation.assign(skeleton.num_dofs(), false);
  for (int i = 0; i < nj; ++i) {
    const Joint& joint = skeleton.joint(i);
    int d = skeleton.dof_offset(i);
    Isometry3 world_from_parent =
        joint.parent < 0 ? Isometry3::Identity() : s.world_from_joint[joint.parent];
    // The joint's frame before its own rotations: the parent's frame moved by the rest offset.
    Isometry3 m = world_from_parent * Eigen::Translation3d(joint.offset);
    if (joint.type == JointType::kFree) {
      for (int k = 0; k < 3; ++k) {
        const Vec3 axis = Vec3::Unit(k);
        const Vec3 axis_w = world_from_parent.linear() * axis;
        s.dof_axis_in_world.row(d) = axis_w.transpose();
        s.dof_joint[d] = i;
        s.dof_is_translation[d] = true;
        m.translation() += axis_w * q[d];
        ++d;
      }
    }
    for (size_t k = 0; k < joint.axes.size(); ++k) {
      const Vec3 axis_w = m.linear() * joint.axes[k];
      s.dof_axis_in_world.row(d) = axis_w.transpose();
      s.dof_joint[d] = i;
      m.linear() = m.linear() * AxisAngle(joint.axes[k], q[d]);
      ++d;
    }
    s.world_from_joint[i] = m;
  }
  return s;
}

void AccumulatePointJacobian(const Skeleton& skeleton, const KinematicState& state, int joint,
                             const Vec3& point_in_world, double w, Eigen::Ref<Eigen::Matrix3Xd> J) {
  for (int j = joint; j >= 0; j = skeleton.joint(j).parent) {
    const int o = skeleton.dof_offset(j);
    const int n = skeleton.dof_count(j);
    const Vec3 origin = state.world_from_joint[j].translation();
    for (int d = o; d < o + n; ++d) {
      const Vec3 a = state.dof_axis_in_world.row(d).transpose();
      if (state.dof_is_translation[d]) {
        J.col(d) += w * a;
      } else {
        J.col(d) += w * a.cross(point_in_world - origin);
      }
    }
  }
}

Eigen::Matrix3Xd PointJacobian(const Skeleton& skeleton, const KinematicState& state, int joint,
                               const Vec3& point_in_world) {
  Eigen::Matrix3Xd J = Eigen::Matrix3Xd::Zero(3, skeleton.num_dofs());
  AccumulatePointJacobian(skeleton, state, joint, point_in_world, 1.0, J);
  return J;
}

Vec3 SitePosition(const Skeleton& skeleton, const KinematicState& state, int site) {
  const Site& s = skeleton.sites()[site];
  return state.world_from_joint[s.joint] * s.offset;
}

Eigen::Matrix3Xd SiteJacobian(const Skeleton& skeleton, const KinematicState& state, int site) {
  return PointJacobian(skeleton, state, skeleton.sites()[site].joint,
                       SitePosition(skeleton, state, site));
}

std::vector<Isometry3> SkinningTransforms(const Skeleton& skeleton, const KinematicState& state) {
  std::vector<Isometry3> t(skeleton.num_joints());
  const Points3 rest = skeleton.RestPositions();
  for (int i = 0; i < skeleton.num_joints(); ++i) {
    // Rest frames have world orientation, so the inverse rest transform is a translation.
    t[i] = state.world_from_joint[i] * Eigen::Translation3d(-rest.row(i).transpose());
  }
  return t;
}

}  // namespace mocap
