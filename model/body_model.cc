#include "model/body_model.h"

namespace mocap {

Status BodyModel::Validate() const {
  MOCAP_RETURN_IF_ERROR(skeleton.Validate());
  const int nv = rest_mesh.num_vertices();
  if (nv == 0) return InvalidArgument("body model: the mesh has no vertices");
  for (int f = 0; f < rest_mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (rest_mesh.F(f, k) < 0 || rest_mesh.F(f, k) >= nv) {
        return InvalidArgument("body model: face " + std::to_string(f) +
                               " indexes a vertex out of range");
      }
    }
  }
  MOCAP_RETURN_IF_ERROR(weights.Validate(nv, skeleton.num_joints()).WithContext("body model"));
  if (!part_labels.empty()) {
    if (static_cast<int>(part_labels.size()) != nv) {
      return InvalidArgument("body model: " + std::to_string(part_labels.size()) +
                             " part labels for " + std::to_string(nv) + " vertices");
    }
    for (int l : part_labels) {
      if (l < 0 || l >= static_cast<int>(part_names.size())) {
        return InvalidArgument("body model: part label " + std::to_string(l) + " has no name");
      }
    }
  }
  return Status::Ok();
}

Points3 BodyModel::PosedVertices(const Eigen::VectorXd& q) const {
  const KinematicState state = ForwardKinematics(skeleton, q);
  return Skin(skinning, rest_mesh.V, weights, SkinningTransforms(skeleton, state));
}

TriMesh BodyModel::PosedMesh(const Eigen::VectorXd& q) const {
  return TriMesh{PosedVertices(q), rest_mesh.F};
}

}  // namespace mocap
