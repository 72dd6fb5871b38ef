#include "model/skinning.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace mocap {

SkinWeights SkinWeights::FromDense(const Eigen::MatrixXd& dense) {
  SkinWeights w;
  const int nv = static_cast<int>(dense.rows());
  w.joints.setConstant(nv, kMaxInfluences, -1);
  w.weights.setZero(nv, kMaxInfluences);
  std::vector<int> order(dense.cols());
  for (int v = 0; v < nv; ++v) {
    std::iota(order.begin(), order.end(), 0);
    const int keep = std::min<int>(kMaxInfluences, static_cast<int>(order.size()));
    std::partial_sort(order.begin(), order.begin() + keep, order.end(),
                      [&](int a, int b) { return dense(v, a) > dense(v, b); });
    double sum = 0;
    for (int k = 0; k < keep; ++k) {
      if (dense(v, order[k]) <= 0) break;
      w.joints(v, k) = order[k];
      w.weights(v, k) = dense(v, order[k]);
      sum += dense(v, order[k]);
    }
    if (sum > 0) w.weights.row(v) /= sum;
  }
  return w;
}

Eigen::MatrixXd SkinWeights::ToDense(int num_joints) const {
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(num_vertices(), num_joints);
  for (int v = 0; v < num_vertices(); ++v) {
    for (int k = 0; k < kMaxInfluences; ++k) {
      if (joints(v, k) >= 0) d(v, joints(v, k)) += weights(v, k);
    }
  }
  return d;
}

Status SkinWeights::Validate(int num_vertices, int num_joints) const {
  if (joints.rows() != num_vertices || weights.rows() != num_vertices) {
    return InvalidArgument("skin weights: " + std::to_string(joints.rows()) +
                           " rows, expected one per vertex (" + std::to_string(num_vertices) + ")");
  }
  for (int v = 0; v < num_vertices; ++v) {
    double sum = 0;
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = joints(v, k);
      const double w = weights(v, k);
      if (!std::isfinite(w) || w < 0) {
        return InvalidArgument("skin weights: vertex " + std::to_string(v) +
                               ": weight is negative or not finite");
      }
      if (j < -1 || j >= num_joints || (j == -1 && w != 0)) {
        return InvalidArgument("skin weights: vertex " + std::to_string(v) + ": joint index " +
                               std::to_string(j) + " out of range");
      }
      sum += w;
    }
    if (std::abs(sum - 1.0) > 1e-6) {
      return InvalidArgument("skin weights: vertex " + std::to_string(v) + ": weights sum to " +
                             std::to_string(sum) + ", expected 1");
    }
  }
  return Status::Ok();
}

Points3 SkinLinear(const Points3& rest, const SkinWeights& weights,
                   const std::vector<Isometry3>& transforms) {
  Points3 out(rest.rows(), 3);
  for (int v = 0; v < rest.rows(); ++v) {
    const Vec3 p = rest.row(v).transpose();
    Vec3 acc = Vec3::Zero();
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = weights.joints(v, k);
      if (j < 0) continue;
      acc += weights.weights(v, k) * (transforms[j] * p);
    }
    out.row(v) = acc.transpose();
  }
  return out;
}

namespace {

// A unit dual quaternion (real part r, dual part d) of a rigid transform.
struct DualQuat {
  Eigen::Vector4d r;  // w x y z
  Eigen::Vector4d d;
};

Eigen::Vector4d QuatMul(const Eigen::Vector4d& a, const Eigen::Vector4d& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

DualQuat ToDualQuat(const Isometry3& t) {
  const Eigen::Quaterniond q(t.linear());
  DualQuat dq;
  dq.r = {q.w(), q.x(), q.y(), q.z()};
  const Eigen::Vector4d tq(0, t.translation().x(), t.translation().y(), t.translation().z());
  dq.d = 0.5 * QuatMul(tq, dq.r);
  return dq;
}

}  // namespace

Points3 SkinDualQuaternion(const Points3& rest, const SkinWeights& weights,
                           const std::vector<Isometry3>& transforms) {
  std::vector<DualQuat> dqs(transforms.size());
  for (size_t i = 0; i < transforms.size(); ++i) dqs[i] = ToDualQuat(transforms[i]);
  Points3 out(rest.rows(), 3);
  for (int v = 0; v < rest.rows(); ++v) {
    Eigen::Vector4d r = Eigen::Vector4d::Zero();
    Eigen::Vector4d d = Eigen::Vector4d::Zero();
    int first = -1;
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = weights.joints(v, k);
      if (j < 0) continue;
      if (first < 0) first = j;
      // Quaternions q and -q are the same rotation: blend within one hemisphere.
      const double sign = dqs[j].r.dot(dqs[first].r) < 0 ? -1.0 : 1.0;
      r += sign * weights.weights(v, k) * dqs[j].r;
      d += sign * weights.weights(v, k) * dqs[j].d;
    }
    const double n = r.norm();
    const Vec3 p = rest.row(v).transpose();
    if (first < 0 || n < 1e-12) {
      out.row(v) = p.transpose();
      continue;
    }
    r /= n;
    d /= n;
    const Eigen::Quaterniond q(r[0], r[1], r[2], r[3]);
    // Translation t = 2 d r*, after removing the component of d along r (normalisation).
    d -= r.dot(d) * r;
    const Eigen::Vector4d rc(r[0], -r[1], -r[2], -r[3]);
    const Eigen::Vector4d t = 2.0 * QuatMul(d, rc);
    out.row(v) = (q * p + Vec3(t[1], t[2], t[3])).transpose();
  }
  return out;
}

Points3 Skin(SkinningMethod method, const Points3& rest, const SkinWeights& weights,
             const std::vector<Isometry3>& transforms) {
  return method == SkinningMethod::kLinear ? SkinLinear(rest, weights, transforms)
                                           : SkinDualQuaternion(rest, weights, transforms);
}

Eigen::Matrix3Xd SkinnedVertexJacobian(const Skeleton& skeleton, const KinematicState& state,
                                       const std::vector<Isometry3>& transforms,
                                       const Points3& rest, const SkinWeights& weights, int v) {
  Eigen::Matrix3Xd J = Eigen::Matrix3Xd::Zero(3, skeleton.num_dofs());
  const Vec3 p = rest.row(v).transpose();
  for (int k = 0; k < kMaxInfluences; ++k) {
    const int j = weights.joints(v, k);
    if (j < 0) continue;
    AccumulatePointJacobian(skeleton, state, j, transforms[j] * p, weights.weights(v, k), J);
  }
  return J;
}

}  // namespace mocap
