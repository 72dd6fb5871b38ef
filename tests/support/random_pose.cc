#include "tests/support/random_pose.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mocap::testing {

Eigen::VectorXd RandomPose(const Skeleton& sk, std::mt19937& rng) {
  Eigen::VectorXd q(sk.num_dofs());
  const Eigen::VectorXd lo = sk.LowerBounds(), hi = sk.UpperBounds();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < sk.num_joints(); ++i) {
    const int o = sk.dof_offset(i);
    const bool free = sk.joint(i).type == JointType::kFree;
    for (int d = o; d < o + sk.dof_count(i); ++d) {
      const double span = (free && d < o + 3) ? 1.0 : kPi;
      const double a = std::isfinite(lo[d]) ? lo[d] : -span;
      const double b = std::isfinite(hi[d]) ? hi[d] : span;
      q[d] = a + (b - a) * u(rng);
    }
  }
  return q;
}

void AddDof(const Skeleton& sk, Eigen::VectorXd* q, const std::string& name, double delta) {
  const std::vector<std::string> names = sk.DofNames();
  for (size_t d = 0; d < names.size(); ++d) {
    if (names[d] == name) {
      (*q)[d] += delta;
      return;
    }
  }
  ADD_FAILURE() << "no dof " << name;
}

Eigen::VectorXd WalkingReachingPose(const Skeleton& sk) {
  const auto deg = [](double a) { return a * kPi / 180.0; };
  Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
  AddDof(sk, &q, "pelvis.tx", 0.05);
  AddDof(sk, &q, "pelvis.ty", -0.04);
  AddDof(sk, &q, "pelvis.yaw", deg(25));
  AddDof(sk, &q, "spine.flexion", deg(8));
  AddDof(sk, &q, "chest.twist", deg(10));
  AddDof(sk, &q, "neck.flexion", deg(10));
  AddDof(sk, &q, "left_shoulder.abduction", deg(25));
  AddDof(sk, &q, "left_shoulder.flexion", deg(35));
  AddDof(sk, &q, "left_elbow.flexion", deg(50));
  AddDof(sk, &q, "right_shoulder.flexion", deg(-20));
  AddDof(sk, &q, "right_elbow.flexion", deg(30));
  AddDof(sk, &q, "left_hip.flexion", deg(25));
  AddDof(sk, &q, "left_knee.flexion", deg(40));
  AddDof(sk, &q, "right_hip.flexion", deg(-10));
  AddDof(sk, &q, "right_knee.flexion", deg(10));
  return q;
}

}  // namespace mocap::testing
