// Linear blend and dual-quaternion skinning of a rest-pose surface by a skeleton.
#pragma once

#include <vector>

#include "model/geometry.h"
#include "model/kinematics.h"
#include "model/skeleton.h"

namespace mocap {

constexpr int kMaxInfluences = 4;

// Sparse skinning weights, at most kMaxInfluences joints per vertex.
//   joints   #V by 4 joint indices, -1 where unused
//   weights  #V by 4 weights (0 where unused), each row summing to 1
struct SkinWeights {
  Eigen::Matrix<int, Eigen::Dynamic, kMaxInfluences, Eigen::RowMajor> joints;
  Eigen::Matrix<double, Eigen::Dynamic, kMaxInfluences, Eigen::RowMajor> weights;

  int num_vertices() const { return static_cast<int>(joints.rows()); }
  // Builds from a dense #V by #joints matrix: keeps the largest 4 per vertex and renormalises.
  static SkinWeights FromDense(const Eigen::MatrixXd& dense);
  Eigen::MatrixXd ToDense(int num_joints) const;
  // Checks sizes, indices, non-negativity and that each row sums to 1 (within 1e-6).
  Status Validate(int num_vertices, int num_joints) const;
};

enum class SkinningMethod { kLinear, kDualQuaternion };

// Skinned positions of rest-pose vertices `rest` (#V by 3) with transforms from
// SkinningTransforms().
Points3 SkinLinear(const Points3& rest, const SkinWeights& weights,
                   const std::vector<Isometry3>& transforms);
Points3 SkinDualQuaternion(const Points3& rest, const SkinWeights& weights,
                           const std::vector<Isometry3>& transforms);
Points3 Skin(SkinningMethod method, const Points3& rest, const SkinWeights& weights,
             const std::vector<Isometry3>& transforms);

// The 3 by #dofs Jacobian of linear-blend-skinned vertex v: sum_b w_b J_b(M_b v_rest).
Eigen::Matrix3Xd SkinnedVertexJacobian(const Skeleton& skeleton, const KinematicState& state,
                                       const std::vector<Isometry3>& transforms,
                                       const Points3& rest, const SkinWeights& weights, int v);

}  // namespace mocap
