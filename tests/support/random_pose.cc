#include "tests/support/random_pose.h"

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

}  // namespace mocap::testing
