// A skinned, articulated body: skeleton, rest-pose surface, skinning weights and part labels.
#pragma once

#include <string>
#include <vector>

#include "model/geometry.h"
#include "model/kinematics.h"
#include "model/skeleton.h"
#include "model/skinning.h"

namespace mocap {

struct BodyModel {
  Skeleton skeleton;
  TriMesh rest_mesh;                    // the surface at q = 0
  SkinWeights weights;                  // one row per rest_mesh vertex
  std::vector<int> part_labels;         // #V indices into part_names
  std::vector<std::string> part_names;  // e.g. "head", "left_upper_arm"
  SkinningMethod skinning = SkinningMethod::kLinear;

  // Checks the skeleton, mesh indices, weights and labels against one another.
  Status Validate() const;
  // The surface at pose q (#V by 3), skinned with `skinning`.
  Points3 PosedVertices(const Eigen::VectorXd& q) const;
  TriMesh PosedMesh(const Eigen::VectorXd& q) const;
  Eigen::VectorXd RestPose() const { return Eigen::VectorXd::Zero(skeleton.num_dofs()); }
};

}  // namespace mocap
