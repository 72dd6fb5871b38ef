// Random poses for tests of kinematics and file formats.
#pragma once

#include <random>

#include "model/skeleton.h"

namespace mocap::testing {

// A pose drawn uniformly inside the joint limits; unbounded entries (the root) within +-1 m for
// translations and +-pi for rotations.
Eigen::VectorXd RandomPose(const Skeleton& skeleton, std::mt19937& rng);

}  // namespace mocap::testing
