// Random poses for tests of kinematics and file formats.
#pragma once

#include <random>
#include <string>

#include "model/skeleton.h"

namespace mocap::testing {

// A pose drawn uniformly inside the joint limits; unbounded entries (the root) within +-1 m for
// translations and +-pi for rotations.
Eigen::VectorXd RandomPose(const Skeleton& skeleton, std::mt19937& rng);

// Adds `delta` to the dof called `name` (Skeleton::DofNames()); a test failure if there is none.
void AddDof(const Skeleton& skeleton, Eigen::VectorXd* q, const std::string& name, double delta);

// A walking-and-reaching pose of the canonical skeleton, turned 25 degrees, well inside the joint
// limits: arms and legs bent, trunk flexed and twisted.
Eigen::VectorXd WalkingReachingPose(const Skeleton& skeleton);

}  // namespace mocap::testing
