#include "recon/fit/pose_refine.h"

#include <ceres/ceres.h>
#include <omp.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <string>
#include <tuple>
#include <utility>

#include <opencv2/core.hpp>

#include "model/kinematics.h"
#include "model/skinning.h"

namespace mocap {

namespace {

// Along a camera ray, hits this close in front of a contour vertex are its own surface, not an
// occluder (m): a grazing ray crosses up to a few centimetres of the vertex's own limb.
constexpr double kVisibilityMargin = 0.025;

std::string Num(double v) { return FormatNumber(v); }

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// ---------------------------------------------------------------------------------------------
// Rotations.

Mat3 Skew(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Mat3 ExpSO3(const Vec3& w) {
  const double theta = w.norm();
  if (theta < 1e-12) return Mat3::Identity() + Skew(w);
  return AxisAngle(w / theta, theta);
}

// Rotation vector of R, angle in [0, pi].
Vec3 LogSO3(const Mat3& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// Left Jacobian of SO(3): exp(w + d) = exp(J_l(w) d) exp(w) to first order.
Mat3 LeftJacobian(const Vec3& w) {
  const double theta = w.norm();
  const Mat3 K = Skew(w);
  if (theta < 1e-6) return Mat3::Identity() + 0.5 * K + K * K / 6.0;
  const double t2 = theta * theta;
  return Mat3::Identity() + (1.0 - std::cos(theta)) / t2 * K +
         (theta - std::sin(theta)) / (t2 * theta) * K * K;
}

// Inverse of LeftJacobian (singular at theta = 2 pi only; angles here are at most pi, where the
// coefficient below stays finite as 1 / pi^2).
Mat3 LeftJacobianInverse(const Vec3& w) {
  const double theta = w.norm();
  const Mat3 K = Skew(w);
  if (theta < 1e-6) return Mat3::Identity() - 0.5 * K + K * K / 12.0;
  const double s = std::max(std::sin(theta), 1e-9);
  const double c = 1.0 / (theta * theta) - (1.0 + std::cos(theta)) / (2.0 * theta * s);
  return Mat3::Identity() - 0.5 * K + c * K * K;
}

// The angle nearest to `reference` that equals `angle` modulo 2 pi.
double WrapNear(double angle, double reference) {
  return angle - 2.0 * kPi * std::round((angle - reference) / (2.0 * kPi));
}

// The root's rotation R = R(a0, t0) R(a1, t1) R(a2, t2) for three orthonormal axes. With
// B = [a0 a1 s*a2] (s = det sign, so B is a rotation), B^T R B = Rx(t0) Ry(t1) Rz(s t2).
struct RootAngles {
  Mat3 B = Mat3::Identity();
  double s = 1.0;
  std::array<Vec3, 3> axes;

  Mat3 Rotation(const Vec3& t) const {
    return AxisAngle(axes[0], t[0]) * AxisAngle(axes[1], t[1]) * AxisAngle(axes[2], t[2]);
  }

  // Angles of R, of the two solutions (and 2 pi shifts) the one nearest to `near`.
  Vec3 Angles(const Mat3& R, const Vec3& near) const {
    const Mat3 M = B.transpose() * R * B;
    const double sb = std::clamp(M(0, 2), -1.0, 1.0);
    const double b = std::asin(sb);
    double a, c;
    if (std::abs(sb) < 1.0 - 1e-12) {
      a = std::atan2(-M(1, 2), M(2, 2));
      c = std::atan2(-M(0, 1), M(0, 0));
    } else {  // gimbal lock: only a + c (or a - c) is determined; keep c at the reference
      c = s * near[2];
      const Mat3 Ma = M * Eigen::AngleAxisd(-c, Vec3::UnitZ()).toRotationMatrix();
      a = std::atan2(Ma(2, 1), Ma(1, 1));
    }
    const std::array<Vec3, 2> candidates = {Vec3(a, b, s * c),
                                            Vec3(a + kPi, kPi - b, s * (c + kPi))};
    Vec3 best = candidates[0];
    double best_d = std::numeric_limits<double>::infinity();
    for (Vec3 t : candidates) {
      for (int k = 0; k < 3; ++k) t[k] = WrapNear(t[k], near[k]);
      const double d = (t - near).squaredNorm();
      if (d < best_d) {
        best_d = d;
        best = t;
      }
    }
    return best;
  }
};

// ---------------------------------------------------------------------------------------------
// The solver's parameters: the free dofs, with the root's angles replaced by a rotation vector
// when `delta_root`.

struct ParamLayout {
  int num_dofs = 0;
  std::vector<int> dof_of_param;  // #params
  std::vector<int> param_of_dof;  // #dofs, -1 when fixed
  bool delta_root = false;
  int root_joint = 0;      // the root's joint index
  int root_first = 0;      // the root's first dof
  int root_rot = 3;        // the root's first rotation dof
  int root_rot_count = 3;  // and their number
  RootAngles root;         // with delta_root

  int num_params() const { return static_cast<int>(dof_of_param.size()); }
  bool IsRootRotation(int dof) const { return dof >= root_rot && dof < root_rot + root_rot_count; }
  bool IsRootDof(int dof) const { return dof >= root_first && dof < root_rot + root_rot_count; }
};

// The point of one pass: the pose it starts from.
struct PassOrigin {
  Eigen::VectorXd q_start;
  Mat3 R0 = Mat3::Identity();  // root rotation at q_start (delta_root)
};

std::vector<double> ParamsFromPose(const ParamLayout& L, const Eigen::VectorXd& q) {
  std::vector<double> x(L.num_params());
  for (int i = 0; i < L.num_params(); ++i) {
    const int d = L.dof_of_param[i];
    x[i] = (L.delta_root && L.IsRootRotation(d)) ? 0.0 : q[d];
  }
  return x;
}

Eigen::VectorXd PoseFromParams(const ParamLayout& L, const PassOrigin& origin, const double* x) {
  Eigen::VectorXd q = origin.q_start;
  for (int i = 0; i < L.num_params(); ++i) {
    const int d = L.dof_of_param[i];
    if (!(L.delta_root && L.IsRootRotation(d))) q[d] = x[i];
  }
  if (L.delta_root) {
    const int p = L.param_of_dof[L.root_rot];
    const Vec3 w(x[p], x[p + 1], x[p + 2]);
    const Vec3 near = origin.q_start.segment<3>(L.root_rot);
    q.segment<3>(L.root_rot) = L.root.Angles(ExpSO3(w) * origin.R0, near);
  }
  return q;
}

Vec3 RootRotationVector(const ParamLayout& L, const double* x) {
  const int p = L.param_of_dof[L.root_rot];
  return Vec3(x[p], x[p + 1], x[p + 2]);
}

// ---------------------------------------------------------------------------------------------
// Posed positions and Jacobians of the vertices that residuals use, shared by all residual
// blocks: Ceres copies each evaluation point into the parameter array before it calls the
// callback, which computes them once for every block.

class PoseCache final : public ceres::EvaluationCallback {
 public:
  explicit PoseCache(const BodyModel& model) : model_(model) {}

  // Starts a pass: the parameters' layout, the pass's start pose, the vertices (model indices,
  // one slot each) whose positions and Jacobians the residuals read, and the parameter array
  // x (#params) the problem solves for. Buffers keep their memory from pass to pass.
  void Reset(const ParamLayout& layout, const PassOrigin& origin, std::vector<int> vertices,
             const double* x) {
    layout_ = layout;
    origin_ = origin;
    vertices_ = std::move(vertices);
    user_x_ = x;
    const int np = layout_.num_params();
    x_.assign(np, std::numeric_limits<double>::quiet_NaN());
    have_jacobians_ = false;
    positions_.resize(3 * vertices_.size());
    // Zeroed once per pass: Compute() writes the columns of the dofs that move each vertex, the
    // same ones at every pose, and the others stay zero.
    jacobians_.assign(3 * vertices_.size() * static_cast<size_t>(np), 0.0);
    PrepareSlots();
  }

  void PrepareForEvaluation(bool evaluate_jacobians, bool new_evaluation_point) override {
    const bool same = std::equal(x_.begin(), x_.end(), user_x_);
    if (!new_evaluation_point && same && (have_jacobians_ || !evaluate_jacobians)) return;
    Compute(user_x_, evaluate_jacobians);
  }

  const double* Position(int slot) const { return &positions_[3 * slot]; }
  // Row-major 3 by #params.
  const double* Jacobian(int slot) const {
    return &jacobians_[3 * static_cast<size_t>(slot) * layout_.num_params()];
  }

 private:
  // What of a slot's Jacobian does not change with the pose, found once per pass: its vertex's
  // influences, and the joints that move it (each with W, the sum of the weights of the
  // influences it moves, and those influences as a bit mask), in the order the chains from the
  // influences to the root first reach them; and per joint, its dofs that are free parameters
  // (the root's rotation apart when it is solved as a delta).
  struct Influence {
    int joint;
    double weight;
  };
  struct Mover {
    int joint;
    double W;
    unsigned mask;
  };
  struct DofColumn {
    int dof, param;
  };

  void PrepareSlots() {
    const Skeleton& sk = model_.skeleton;
    const int nj = sk.num_joints();
    joint_columns_.assign(nj + 1, 0);
    columns_.clear();
    for (int j = 0; j < nj; ++j) {
      joint_columns_[j] = static_cast<int>(columns_.size());
      for (int d = sk.dof_offset(j); d < sk.dof_offset(j) + sk.dof_count(j); ++d) {
        const int i = layout_.param_of_dof[d];
        if (i < 0 || (layout_.delta_root && layout_.IsRootRotation(d))) continue;
        columns_.push_back({d, i});
      }
    }
    joint_columns_[nj] = static_cast<int>(columns_.size());
    parents_.resize(nj);
    for (int j = 0; j < nj; ++j) parents_[j] = sk.joint(j).parent;

    const int n = static_cast<int>(vertices_.size());
    slot_influences_.assign(n + 1, 0);
    slot_movers_.assign(n + 1, 0);
    influences_.clear();
    movers_.clear();
    std::vector<int> mover_of_joint(nj, -1);
    for (int s = 0; s < n; ++s) {
      const int v = vertices_[s];
      slot_influences_[s] = static_cast<int>(influences_.size());
      slot_movers_[s] = static_cast<int>(movers_.size());
      int k_local = 0;
      for (int k = 0; k < kMaxInfluences; ++k) {
        const int j = model_.weights.joints(v, k);
        if (j < 0) continue;
        const double w = model_.weights.weights(v, k);
        if (!(w > 0)) continue;
        influences_.push_back({j, w});
        for (int a = j; a >= 0; a = parents_[a]) {
          if (mover_of_joint[a] < 0) {
            mover_of_joint[a] = static_cast<int>(movers_.size());
            movers_.push_back({a, 0.0, 0u});
          }
          Mover& m = movers_[mover_of_joint[a]];
          m.W += w;
          m.mask |= 1u << k_local;
        }
        ++k_local;
      }
      for (size_t m = slot_movers_[s]; m < movers_.size(); ++m) {
        mover_of_joint[movers_[m].joint] = -1;
      }
    }
    slot_influences_[n] = static_cast<int>(influences_.size());
    slot_movers_[n] = static_cast<int>(movers_.size());
  }

  void Compute(const double* x, bool jacobians) {
    const int np = layout_.num_params();
    const Eigen::VectorXd q = PoseFromParams(layout_, origin_, x);
    const Skeleton& sk = model_.skeleton;
    const KinematicState state = ForwardKinematics(sk, q);
    const std::vector<Isometry3> transforms = SkinningTransforms(sk, state);
    Points3 dq_positions;
    if (model_.skinning == SkinningMethod::kDualQuaternion) {
      dq_positions = SkinDualQuaternion(model_.rest_mesh.V, model_.weights, transforms);
    }
    Mat3 root_block = Mat3::Identity();
    if (layout_.delta_root) root_block = LeftJacobian(RootRotationVector(layout_, x));
    const Vec3 root_origin = state.JointPosition(layout_.root_joint);
    const int n = static_cast<int>(vertices_.size());
    // The dofs' world axes and kinds, once per evaluation.
    axes_.resize(columns_.size());
    translation_.resize(columns_.size());
    for (size_t c = 0; c < columns_.size(); ++c) {
      const int d = columns_[c].dof;
      axes_[c] = state.dof_axis_in_world.row(d).transpose();
      translation_[c] = state.dof_is_translation[d];
    }
    joint_origins_.resize(sk.num_joints());
    for (int j = 0; j < sk.num_joints(); ++j) joint_origins_[j] = state.JointPosition(j);
    // Serial: called once per evaluation from the solver's thread, a few milliseconds; parallel
    // regions here cost more than they save when the cores are shared.
    //
    // Jacobian of the blended vertex p = sum_k w_k p_k: for a dof of joint j, with W_j and P_j
    // the sums of w_k and w_k p_k over the bones k that joint j moves, the column is
    // a x (P_j - W_j o_j) for a rotation and W_j a for a translation (the weighted sum of the
    // bones' PointJacobian columns, one cross product per joint instead of one per bone).
    for (int s = 0; s < n; ++s) {
      const int v = vertices_[s];
      const Vec3 rest = model_.rest_mesh.V.row(v).transpose();
      const int i0 = slot_influences_[s], ni = slot_influences_[s + 1] - i0;
      std::array<Vec3, kMaxInfluences> pk;
      Vec3 p = Vec3::Zero();
      for (int k = 0; k < ni; ++k) {
        const Influence& inf = influences_[i0 + k];
        pk[k] = transforms[inf.joint] * rest;
        p += inf.weight * pk[k];
      }
      // Dual-quaternion models: exact positions, the linear-blend Jacobian as its
      // approximation (the two agree to first order away from large bone rotations).
      if (dq_positions.rows() > 0) p = dq_positions.row(v).transpose();
      for (int r = 0; r < 3; ++r) positions_[3 * s + r] = p[r];
      if (!jacobians) continue;
      double* out = &jacobians_[3 * static_cast<size_t>(s) * np];
      for (int m = slot_movers_[s]; m < slot_movers_[s + 1]; ++m) {
        const Mover& mover = movers_[m];
        Vec3 P = Vec3::Zero();
        for (int k = 0; k < ni; ++k) {
          if ((mover.mask >> k) & 1u) P += influences_[i0 + k].weight * pk[k];
        }
        const Vec3 arm = P - mover.W * joint_origins_[mover.joint];
        for (int c = joint_columns_[mover.joint]; c < joint_columns_[mover.joint + 1]; ++c) {
          const Vec3& axis = axes_[c];
          const Vec3 col = translation_[c] ? Vec3(mover.W * axis) : axis.cross(arm);
          const int i = columns_[c].param;
          for (int r = 0; r < 3; ++r) out[r * np + i] = col[r];
        }
      }
      if (layout_.delta_root) {
        // Rotating the whole body by exp(J_l(w) dw) about the root: dp = -[p - o]x J_l dw.
        const Mat3 Jr = -Skew(p - root_origin) * root_block;
        const int p0 = layout_.param_of_dof[layout_.root_rot];
        for (int r = 0; r < 3; ++r) {
          for (int c = 0; c < 3; ++c) out[r * np + p0 + c] = Jr(r, c);
        }
      }
    }
    std::copy(x, x + np, x_.begin());
    have_jacobians_ = jacobians;
  }

  const BodyModel& model_;
  ParamLayout layout_;
  PassOrigin origin_;
  std::vector<int> vertices_;       // #slots model vertex indices
  const double* user_x_ = nullptr;  // the problem's parameters

  std::vector<double> x_;  // the point of the values below
  bool have_jacobians_ = false;
  std::vector<double> positions_;  // #slots by 3
  std::vector<double> jacobians_;  // #slots by 3 by #params

  // PrepareSlots(): per slot, its ranges of influences_ and movers_ (#slots + 1 offsets); per
  // joint, its range of columns_ (#joints + 1 offsets).
  std::vector<int> slot_influences_, slot_movers_, joint_columns_, parents_;
  std::vector<Influence> influences_;
  std::vector<Mover> movers_;
  std::vector<DofColumn> columns_;
  // Compute(): per column its world axis and whether it translates, per joint its origin.
  std::vector<Vec3> axes_;
  std::vector<char> translation_;
  std::vector<Vec3> joint_origins_;
};

// One correspondence: a plane with unit normal n through the data point; the model point is
// sum_k b_k p_{v_k} (one vertex, or a triangle's three).
struct Pair {
  std::array<int, 3> v = {-1, -1, -1};  // model vertices, -1 unused
  std::array<double, 3> b = {0, 0, 0};  // their barycentric weights
  Vec3 n = Vec3::Zero();                // plane normal (unit)
  double offset = 0;                    // n . (a point of the plane)
  double residual = 0;                  // at the pose the pair was found at (m)
  double weight = 1;                    // relative weight within its term (image motion)
};

// Cauchy's rho(s) = b log(1 + s / b), b = scale^2 (identity for scale 0), as Ceres defines it;
// and its derivative.
double Rho(double s, double scale) {
  if (scale <= 0) return s;
  const double b = scale * scale;
  return b * std::log1p(s / b);
}
double RhoDerivative(double s, double scale) {
  if (scale <= 0) return 1.0;
  return 1.0 / (1.0 + s / (scale * scale));
}

// The solver's parameter blocks: one per joint with free parameters, each a contiguous range of
// the parameter array (a joint's dofs are contiguous and so are its free parameters).
struct BlockLayout {
  std::vector<int> first;           // per block: first parameter
  std::vector<int> size;            // per block: parameter count
  std::vector<int> joint;           // per block: its joint
  std::vector<int> block_of_joint;  // per joint: its block, -1 without free parameters
};

BlockLayout MakeBlocks(const Skeleton& sk, const ParamLayout& L) {
  BlockLayout b;
  b.block_of_joint.assign(sk.num_joints(), -1);
  for (int j = 0; j < sk.num_joints(); ++j) {
    int first = -1, count = 0;
    for (int d = sk.dof_offset(j); d < sk.dof_offset(j) + sk.dof_count(j); ++d) {
      if (L.param_of_dof[d] < 0) continue;
      if (first < 0) first = L.param_of_dof[d];
      ++count;
    }
    if (count == 0) continue;
    b.block_of_joint[j] = static_cast<int>(b.first.size());
    b.first.push_back(first);
    b.size.push_back(count);
    b.joint.push_back(j);
  }
  return b;
}

// The correspondences of one data term whose model points depend on the same parameter blocks,
// as one residual block.
//   e_i = n_i . (sum_k b_ik p_k(x)) - offset_i            the plane distance (m)
//   r_i = sqrt(w w_i / N) sign(e_i) sqrt(rho(e_i^2))       so 1/2 r_i^2 = 1/2 w w_i/N rho(e_i^2)
// with w_i the pair's relative weight (1 but for image motion) and N the sum of the term's w_i
// (its number of pairs when they are all 1). Variables: the parameter blocks `blocks`. Jacobian:
//   dr_i/dx = sqrt(w w_i / N) rho'(e_i^2) |e_i| / sqrt(rho(e_i^2)) n_i^T sum_k b_ik J_k(x)
// (the factor tends to 1 as e_i -> 0), J_k from the kinematic chain (PoseCache). Writing the
// robust cost as plain squares lets one block carry many pairs with a dense Jacobian, instead of
// one block per pair; grouping by blocks keeps the Jacobian sparse (a hand does not move the
// other leg).
class TermResidual final : public ceres::CostFunction {
 public:
  TermResidual(const PoseCache* cache, std::vector<const Pair*> pairs,
               std::vector<std::array<int, 3>> slots, std::vector<int> blocks,
               const BlockLayout& layout, double weight, double term_total, double scale,
               int num_params)
      : cache_(cache),
        pairs_(std::move(pairs)),
        slots_(std::move(slots)),
        blocks_(std::move(blocks)),
        layout_(layout),
        sqrt_w_(std::sqrt(weight / term_total)),
        scale_(scale),
        num_params_(num_params) {
    set_num_residuals(static_cast<int>(pairs_.size()));
    sqrt_pair_w_.reserve(pairs_.size());
    for (const Pair* p : pairs_) sqrt_pair_w_.push_back(std::sqrt(p->weight));
    for (int b : blocks_) {
      mutable_parameter_block_sizes()->push_back(layout_.size[b]);
      block_first_.push_back(layout_.first[b]);
      block_size_.push_back(layout_.size[b]);
    }
  }

  bool Evaluate(double const* const* /*parameters*/, double* residuals,
                double** jacobians) const override {
    const int np = num_params_;
    const int m = static_cast<int>(pairs_.size());
    const int nb = static_cast<int>(blocks_.size());
    for (int i = 0; i < m; ++i) {
      const Pair& pair = *pairs_[i];
      const std::array<int, 3>& slots = slots_[i];
      double e = -pair.offset;
      for (int k = 0; k < 3; ++k) {
        if (slots[k] < 0) continue;
        const double* p = cache_->Position(slots[k]);
        e += pair.b[k] * (pair.n.x() * p[0] + pair.n.y() * p[1] + pair.n.z() * p[2]);
      }
      const double s = e * e;
      const double rho = Rho(s, scale_);
      const double root = std::sqrt(rho);
      // sqrt_pair_w_ is exactly 1 for unweighted pairs: their values are those without it.
      const double sqrt_w = sqrt_w_ * sqrt_pair_w_[i];
      residuals[i] = sqrt_w * (e < 0 ? -root : root);
      if (jacobians == nullptr) continue;
      const double factor =
          sqrt_w * (root > 1e-150 ? RhoDerivative(s, scale_) * std::abs(e) / root : 1.0);
      // Per model point: its rows of the cache's Jacobian and the plane normal scaled by the
      // factor and its barycentric weight.
      const double* J[3];
      double g[3][3];
      int nk = 0;
      for (int k = 0; k < 3; ++k) {
        if (slots[k] < 0) continue;
        J[nk] = cache_->Jacobian(slots[k]);
        const double f = factor * pair.b[k];
        g[nk][0] = f * pair.n.x();
        g[nk][1] = f * pair.n.y();
        g[nk][2] = f * pair.n.z();
        ++nk;
      }
      for (int bi = 0; bi < nb; ++bi) {
        if (jacobians[bi] == nullptr) continue;
        const int first = block_first_[bi], size = block_size_[bi];
        double* row = jacobians[bi] + static_cast<size_t>(i) * size;
        if (nk == 1) {
          const double* Jk = J[0] + first;
          for (int c = 0; c < size; ++c) {
            row[c] = g[0][0] * Jk[c] + g[0][1] * Jk[np + c] + g[0][2] * Jk[2 * np + c];
          }
          continue;
        }
        std::fill(row, row + size, 0.0);
        for (int k = 0; k < nk; ++k) {
          const double* Jk = J[k] + first;
          for (int c = 0; c < size; ++c) {
            row[c] += g[k][0] * Jk[c] + g[k][1] * Jk[np + c] + g[k][2] * Jk[2 * np + c];
          }
        }
      }
    }
    return true;
  }

 private:
  const PoseCache* cache_;
  const std::vector<const Pair*> pairs_;
  const std::vector<std::array<int, 3>> slots_;
  const std::vector<int> blocks_;
  const BlockLayout& layout_;
  const double sqrt_w_;
  std::vector<double> sqrt_pair_w_;            // per pair: sqrt of its relative weight
  std::vector<int> block_first_, block_size_;  // per block: its first parameter and its size
  const double scale_;
  const int num_params_;
};

// Prior on one joint's free parameters: r_k = sqrt(w) (x_k - mu_k). Jacobian: sqrt(w) I.
class PriorResidual final : public ceres::CostFunction {
 public:
  PriorResidual(std::vector<double> mean, double weight)
      : mean_(std::move(mean)), sqrt_w_(std::sqrt(weight)) {
    set_num_residuals(static_cast<int>(mean_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(mean_.size()));
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const int m = static_cast<int>(mean_.size());
    for (int k = 0; k < m; ++k) residuals[k] = sqrt_w_ * (parameters[0][k] - mean_[k]);
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      std::fill(jacobians[0], jacobians[0] + static_cast<size_t>(m) * m, 0.0);
      for (int k = 0; k < m; ++k) jacobians[0][k * m + k] = sqrt_w_;
    }
    return true;
  }

 private:
  std::vector<double> mean_;
  double sqrt_w_;
};

// Temporal term on one joint's free parameters, r = sqrt(w) (q(x) (-) q_ref):
//   translations and joint angles: x_k - ref_d (root angles solved directly: wrapped to
//   [-pi, pi]), Jacobian 1;
//   the root's rotation vector w (delta_root): phi = log(exp(w) R0 R_ref^T), Jacobian
//   J_l^-1(phi) J_l(w).
class TemporalResidual final : public ceres::CostFunction {
 public:
  TemporalResidual(const ParamLayout& layout, const PassOrigin& origin,
                   const Eigen::VectorXd& reference, double weight, int first, int size)
      : layout_(layout),
        reference_(reference),
        sqrt_w_(std::sqrt(weight)),
        first_(first),
        size_(size) {
    if (layout_.delta_root) {
      R0_ref_t_ =
          origin.R0 * layout_.root.Rotation(reference.segment<3>(layout_.root_rot)).transpose();
    }
    set_num_residuals(size);
    mutable_parameter_block_sizes()->push_back(size);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const double* x = parameters[0];
    double* J = (jacobians != nullptr) ? jacobians[0] : nullptr;
    if (J != nullptr) std::fill(J, J + static_cast<size_t>(size_) * size_, 0.0);
    int rot = -1;  // local index of the root's rotation vector
    for (int k = 0; k < size_; ++k) {
      const int d = layout_.dof_of_param[first_ + k];
      if (layout_.delta_root && layout_.IsRootRotation(d)) {
        if (rot < 0) rot = k;
        continue;
      }
      double diff = x[k] - reference_[d];
      if (layout_.IsRootRotation(d)) diff = WrapNear(diff, 0.0);
      residuals[k] = sqrt_w_ * diff;
      if (J != nullptr) J[k * size_ + k] = sqrt_w_;
    }
    if (rot >= 0) {
      const Vec3 w(x[rot], x[rot + 1], x[rot + 2]);
      const Vec3 phi = LogSO3(ExpSO3(w) * R0_ref_t_);
      for (int r = 0; r < 3; ++r) residuals[rot + r] = sqrt_w_ * phi[r];
      if (J != nullptr) {
        const Mat3 D = sqrt_w_ * LeftJacobianInverse(phi) * LeftJacobian(w);
        for (int r = 0; r < 3; ++r) {
          for (int c = 0; c < 3; ++c) J[(rot + r) * size_ + rot + c] = D(r, c);
        }
      }
    }
    return true;
  }

 private:
  const ParamLayout& layout_;
  const Eigen::VectorXd& reference_;
  double sqrt_w_;
  int first_, size_;
  Mat3 R0_ref_t_ = Mat3::Identity();
};

}  // namespace

std::vector<Eigen::Vector2d> MaskBoundaryPixels(const cv::Mat& mask, int stride) {
  std::vector<Eigen::Vector2d> out;
  if (mask.empty() || mask.channels() != 1) return out;
  cv::Mat fg;
  try {
    fg = mask != 0;
  } catch (const cv::Exception&) {
    return out;
  }
  stride = std::max(stride, 1);
  long count = 0;
  const int rows = fg.rows, cols = fg.cols;
  for (int y = 0; y < rows; ++y) {
    const uint8_t* row = fg.ptr<uint8_t>(y);
    const uint8_t* up = y > 0 ? fg.ptr<uint8_t>(y - 1) : nullptr;
    const uint8_t* down = y + 1 < rows ? fg.ptr<uint8_t>(y + 1) : nullptr;
    for (int x = 0; x < cols; ++x) {
      if (!row[x]) continue;
      const bool boundary = (x > 0 && !row[x - 1]) || (x + 1 < cols && !row[x + 1]) ||
                            (up && !up[x]) || (down && !down[x]);
      if (!boundary) continue;
      if (count++ % stride == 0) out.emplace_back(x, y);
    }
  }
  return out;
}

Status PoseRefineOptions::Validate() const {
  const auto bad = [](const std::string& field, const std::string& why) {
    return InvalidArgument("pose refine options: " + field + " " + why);
  };
  if (outer_iterations < 1) return bad("outer_iterations", "must be >= 1");
  if (solver_iterations < 1) return bad("solver_iterations", "must be >= 1");
  const std::pair<const char*, double> weights[] = {{"model_to_hull_weight", model_to_hull_weight},
                                                    {"hull_to_model_weight", hull_to_model_weight},
                                                    {"silhouette_weight", silhouette_weight},
                                                    {"anchor_weight", anchor_weight},
                                                    {"image_motion_weight", image_motion_weight},
                                                    {"prior_weight", prior_weight},
                                                    {"temporal_weight", temporal_weight}};
  for (const auto& [name, w] : weights) {
    if (!std::isfinite(w) || w < 0) return bad(name, "= " + Num(w) + ": must be finite and >= 0");
  }
  if (!std::isfinite(robust_scale) || robust_scale < 0) {
    return bad("robust_scale", "= " + Num(robust_scale) + " m: must be finite and >= 0");
  }
  if (!std::isfinite(image_motion_robust_scale) || image_motion_robust_scale < 0) {
    return bad("image_motion_robust_scale",
               "= " + Num(image_motion_robust_scale) + " m: must be finite and >= 0");
  }
  if (!std::isfinite(max_correspondence_distance) || max_correspondence_distance <= 0) {
    return bad("max_correspondence_distance",
               "= " + Num(max_correspondence_distance) + " m: must be finite and > 0");
  }
  if (!(max_normal_angle > 0 && max_normal_angle <= kPi)) {
    return bad("max_normal_angle", "= " + Num(max_normal_angle) + " rad: must be in (0, pi]");
  }
  if (!(contour_cosine > 0 && contour_cosine <= 1)) {
    return bad("contour_cosine", "= " + Num(contour_cosine) + ": must be in (0, 1]");
  }
  if (model_vertex_stride < 1) return bad("model_vertex_stride", "must be >= 1");
  if (hull_vertex_stride < 1) return bad("hull_vertex_stride", "must be >= 1");
  if (!std::isfinite(convergence_tolerance) || convergence_tolerance < 0) {
    return bad("convergence_tolerance",
               "= " + Num(convergence_tolerance) + " m: must be finite and >= 0");
  }
  if (threads < 0) return bad("threads", "= " + std::to_string(threads) + ": must be >= 0");
  return Status::Ok();
}

namespace {

// Correspondences of the data terms at one pose (anchors and image motion: given, with their
// residuals at the pose).
struct Correspondences {
  std::vector<Pair> model_to_hull, hull_to_model, silhouette, anchors, image_motion;
};

// The frame's data prepared once per call: hull normals, silhouette rays.
struct PreparedData {
  const TriMesh* hull = nullptr;
  const RayCaster* hull_caster = nullptr;
  std::shared_ptr<const FitGeometry> geometry;   // the hull's normals, the rays' directions
  const Points3* hull_face_normals = nullptr;    // #F by 3, in *geometry
  const Points3* hull_vertex_normals = nullptr;  // #V by 3, in *geometry
  std::vector<PointAnchor> anchors;
  const std::vector<SurfaceConstraint>* image_motion = nullptr;
  struct View {
    const Camera* camera = nullptr;
    Vec3 centre = Vec3::Zero();
    const std::vector<Vec3>* directions = nullptr;         // unit, per boundary pixel, in *geometry
    const std::vector<Eigen::Vector2d>* pixels = nullptr;  // the data's boundary pixels
  };
  std::vector<View> views;
};

double Rms(const std::vector<Pair>& pairs) {
  if (pairs.empty()) return 0;
  double s = 0;
  for (const Pair& p : pairs) s += p.residual * p.residual;
  return std::sqrt(s / pairs.size());
}

int ResolveThreads(int threads) {
  return threads > 0 ? threads : std::max(1, omp_get_max_threads());
}

Vec3 FaceNormal(const Points3& V, const Faces3& F, int f) {
  const Vec3 a = V.row(F(f, 0)).transpose();
  const Vec3 b = V.row(F(f, 1)).transpose();
  const Vec3 c = V.row(F(f, 2)).transpose();
  const Vec3 n = (b - a).cross(c - a);
  const double len = n.norm();
  return len > 0 ? Vec3(n / len) : Vec3::Zero();
}

// Nearest hits of a batch of rays, one ray at a time, on `threads` threads (none spawned for
// 1). The rays here (along vertex normals, or from cameras to vertices of several views) are
// incoherent, and Embree traces them singly faster than in packets of 16: the model-to-hull
// rays of a tracked frame take 0.69 ms a search against 1.07.
void IntersectAll(const RayCaster& caster, const std::vector<Ray>& rays, int threads,
                  std::vector<RayHit>* hits) {
  hits->resize(rays.size());
  const int n = static_cast<int>(rays.size());
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads) if (threads > 1)
  for (int i = 0; i < n; ++i) (*hits)[i] = caster.Intersect1(rays[i]);
}

// Occlusion of a batch of rays, one ray at a time (see IntersectAll), on `threads` threads.
void OccludedAll(const RayCaster& caster, const std::vector<Ray>& rays, int threads,
                 std::vector<char>* occluded) {
  occluded->assign(rays.size(), 0);
  const int n = static_cast<int>(rays.size());
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads) if (threads > 1)
  for (int i = 0; i < n; ++i) (*occluded)[i] = caster.Occluded1(rays[i]) ? 1 : 0;
}

// Closest point within max_distance, searched first within a fifth of it: the query visits
// every triangle whose bounds meet its sphere, and most pairs are close.
ClosestPoint ClosestInTwoSteps(const RayCaster& caster, const Vec3& p, double max_distance) {
  ClosestPoint near = caster.Closest(p, 0.2 * max_distance);
  if (near.face >= 0) return near;
  return caster.Closest(p, max_distance);
}

// Barycentric weights of p (on or near triangle a b c).
std::array<double, 3> Barycentric(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 e0 = b - a, e1 = c - a, ep = p - a;
  const double d00 = e0.dot(e0), d01 = e0.dot(e1), d11 = e1.dot(e1);
  const double d20 = ep.dot(e0), d21 = ep.dot(e1);
  const double den = d00 * d11 - d01 * d01;
  if (!(std::abs(den) > 0)) return {1.0, 0.0, 0.0};
  const double v = (d11 * d20 - d01 * d21) / den;
  const double w = (d00 * d21 - d01 * d20) / den;
  return {1.0 - v - w, v, w};
}

// The pairs of surface constraints, with their residuals on the posed mesh.
std::vector<Pair> SurfacePairs(const std::vector<SurfaceConstraint>& constraints,
                               const TriMesh& posed) {
  std::vector<Pair> out(constraints.size());
  for (size_t i = 0; i < constraints.size(); ++i) {
    const SurfaceConstraint& c = constraints[i];
    Pair& pair = out[i];
    Vec3 p = Vec3::Zero();
    for (int k = 0; k < 3; ++k) {
      pair.v[k] = posed.F(c.face, k);
      pair.b[k] = c.barycentric[k];
      p += c.barycentric[k] * posed.V.row(pair.v[k]).transpose();
    }
    pair.n = c.normal;
    pair.offset = c.offset;
    pair.weight = c.weight;
    pair.residual = c.normal.dot(p) - c.offset;
  }
  return out;
}

}  // namespace

std::shared_ptr<const FitGeometry> PrepareFitGeometry(const PoseFitData& data) {
  auto g = std::make_shared<FitGeometry>();
  g->hull = data.hull;
  if (data.hull != nullptr) {
    const TriMesh& h = *data.hull;
    g->hull_face_normals.resize(h.num_faces(), 3);
    for (int f = 0; f < h.num_faces(); ++f) g->hull_face_normals.row(f) = FaceNormal(h.V, h.F, f);
    g->hull_vertex_normals = VertexNormals(h);
  }
  for (const SilhouetteRays& s : data.silhouettes) {
    g->centres.push_back(s.camera.Centre());
    g->pixels.push_back(s.boundary_pixels);
    std::vector<Vec3>& directions = g->directions.emplace_back(s.boundary_pixels.size());
    for (size_t k = 0; k < s.boundary_pixels.size(); ++k) {
      Vec3 origin;
      s.camera.PixelRay(s.boundary_pixels[k], &origin, &directions[k]);
    }
  }
  return g;
}

Status FitGeometry::Matches(const PoseFitData& data) const {
  const auto differs = [](const std::string& what) {
    return InvalidArgument("data: geometry was prepared for other data (" + what + ")");
  };
  if (hull != data.hull) return differs("another hull");
  if (hull != nullptr && (hull_face_normals.rows() != hull->num_faces() ||
                          hull_vertex_normals.rows() != hull->num_vertices())) {
    return differs("the hull's faces or vertices changed");
  }
  if (directions.size() != data.silhouettes.size()) {
    return differs(std::to_string(directions.size()) + " views, the data have " +
                   std::to_string(data.silhouettes.size()));
  }
  for (size_t v = 0; v < directions.size(); ++v) {
    const SilhouetteRays& s = data.silhouettes[v];
    if (pixels[v] != s.boundary_pixels || centres[v] != s.camera.Centre()) {
      return differs("view " + std::to_string(v) + " (camera '" + s.camera.name +
                     "'): another camera or other boundary pixels");
    }
  }
  return Status::Ok();
}

struct PoseRefiner::Impl {
  BodyModel model;
  std::unique_ptr<RayCaster> posed_caster;  // the posed model, refit per pass
  std::unique_ptr<PoseCache> cache;         // the solver's posed vertices and Jacobians
  // Per model vertex: bit j set when joint j moves it (an ancestor of one of its bones), in
  // vertex_joint_words 64-bit words, #V by vertex_joint_words.
  std::vector<uint64_t> vertex_joints;
  size_t vertex_joint_words = 1;
  ParamLayout base_layout;  // no fixed dofs; delta_root if the root allows
  bool root_allows_delta = false;

  Status CheckInputs(const Eigen::VectorXd& q, const PoseFitData& data,
                     const PoseRefineOptions& options) const;
  ParamLayout MakeLayout(const PoseRefineOptions& options) const;
  Result<PreparedData> Prepare(const PoseFitData& data) const;
  Status Find(const Eigen::VectorXd& q, const PreparedData& data, const PoseRefineOptions& options,
              int threads, Correspondences* out);
  double Cost(const Correspondences& c, const Eigen::VectorXd& q, const PoseFitData& data,
              const PoseRefineOptions& options) const;
  PoseFitResiduals Summarise(const Correspondences& c, const Eigen::VectorXd& q,
                             const PoseFitData& data, const PoseRefineOptions& options) const;
  // One pass: solves with `corr` fixed, from q. Returns the new pose.
  Result<Eigen::VectorXd> Solve(const Eigen::VectorXd& q, const Correspondences& corr,
                                const PoseFitData& data, const PoseRefineOptions& options,
                                const ParamLayout& layout, int* iterations);
};

Status PoseRefiner::Impl::CheckInputs(const Eigen::VectorXd& q, const PoseFitData& data,
                                      const PoseRefineOptions& options) const {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  const Skeleton& sk = model.skeleton;
  const int n = sk.num_dofs();
  const std::vector<std::string> names = sk.DofNames();
  if (q.size() != n) {
    return InvalidArgument("pose: " + std::to_string(q.size()) + " entries, the skeleton has " +
                           std::to_string(n) + " dofs");
  }
  for (int d = 0; d < n; ++d) {
    if (!std::isfinite(q[d])) return InvalidArgument("pose: " + names[d] + " is not finite");
  }
  if (!options.fixed_dofs.empty() && static_cast<int>(options.fixed_dofs.size()) != n) {
    return InvalidArgument("pose refine options: fixed_dofs has " +
                           std::to_string(options.fixed_dofs.size()) + " entries, expected " +
                           std::to_string(n) + " (one per dof)");
  }
  const std::pair<const char*, const Eigen::VectorXd*> refs[] = {
      {"temporal_reference", data.temporal_reference}, {"prior_mean", data.prior_mean}};
  for (const auto& [name, ref] : refs) {
    if (ref == nullptr) continue;
    if (ref->size() != n) {
      return InvalidArgument(std::string("data: ") + name + " has " + std::to_string(ref->size()) +
                             " entries, the skeleton has " + std::to_string(n) + " dofs");
    }
    if (!ref->allFinite()) return InvalidArgument(std::string("data: ") + name + " is not finite");
  }
  if (data.hull != nullptr && data.hull_caster == nullptr) {
    return InvalidArgument("data: a hull is given without its ray caster (hull_caster is null)");
  }
  if (data.hull == nullptr && data.hull_caster != nullptr) {
    return InvalidArgument("data: hull_caster is given without its hull (hull is null)");
  }
  if (data.hull != nullptr && (data.hull_caster->num_vertices() != data.hull->num_vertices() ||
                               data.hull_caster->num_faces() != data.hull->num_faces())) {
    return InvalidArgument("data: hull_caster has " +
                           std::to_string(data.hull_caster->num_vertices()) + " vertices and " +
                           std::to_string(data.hull_caster->num_faces()) + " faces, the hull " +
                           std::to_string(data.hull->num_vertices()) + " and " +
                           std::to_string(data.hull->num_faces()) + ": not built from it");
  }
  for (size_t i = 0; i < data.silhouettes.size(); ++i) {
    const SilhouetteRays& s = data.silhouettes[i];
    const std::string where =
        "data: silhouettes[" + std::to_string(i) + "] (camera '" + s.camera.name + "')";
    const Status st = s.camera.Validate();
    if (!st.ok()) return st.WithContext(where);
    for (size_t k = 0; k < s.boundary_pixels.size(); ++k) {
      if (!s.boundary_pixels[k].allFinite()) {
        return InvalidArgument(where + ": boundary pixel " + std::to_string(k) + " is not finite");
      }
    }
  }
  for (size_t i = 0; i < data.anchors.size(); ++i) {
    const PointAnchor& a = data.anchors[i];
    const std::string where = "data: anchors[" + std::to_string(i) + "]";
    if (a.vertex < 0 || a.vertex >= model.rest_mesh.num_vertices()) {
      return InvalidArgument(where + ": vertex " + std::to_string(a.vertex) +
                             " is not a vertex of the model (it has " +
                             std::to_string(model.rest_mesh.num_vertices()) + ")");
    }
    if (!a.normal.allFinite() || std::abs(a.normal.norm() - 1.0) > 1e-6 ||
        !std::isfinite(a.offset)) {
      return InvalidArgument(where +
                             ": the normal must be a finite unit vector and the offset "
                             "finite");
    }
  }
  const bool hull_term = data.hull != nullptr &&
                         (options.model_to_hull_weight > 0 || options.hull_to_model_weight > 0);
  const bool sil_term = !data.silhouettes.empty() && options.silhouette_weight > 0;
  for (size_t i = 0; i < data.image_motion.size(); ++i) {
    const SurfaceConstraint& c = data.image_motion[i];
    const std::string where = "data: image_motion[" + std::to_string(i) + "]";
    if (c.face < 0 || c.face >= model.rest_mesh.num_faces()) {
      return InvalidArgument(where + ": face " + std::to_string(c.face) +
                             " is not a face of the model (it has " +
                             std::to_string(model.rest_mesh.num_faces()) + ")");
    }
    if (!c.barycentric.allFinite() || std::abs(c.barycentric.sum() - 1.0) > 1e-6) {
      return InvalidArgument(where + ": the barycentric weights must be finite and sum to 1");
    }
    if (!c.normal.allFinite() || std::abs(c.normal.norm() - 1.0) > 1e-6 ||
        !std::isfinite(c.offset)) {
      return InvalidArgument(where +
                             ": the normal must be a finite unit vector, the offset finite");
    }
    if (!std::isfinite(c.weight) || !(c.weight > 0)) {
      return InvalidArgument(where + ": weight " + Num(c.weight) + " must be finite and > 0");
    }
  }
  const bool anchor_term = !data.anchors.empty() && options.anchor_weight > 0;
  const bool motion_term = !data.image_motion.empty() && options.image_motion_weight > 0;
  if (!hull_term && !sil_term && !anchor_term && !motion_term) {
    return InvalidArgument(
        "data: nothing to fit: no hull, no silhouettes, no anchors and no image-motion "
        "constraints (or their weights are 0)");
  }
  return Status::Ok();
}

ParamLayout PoseRefiner::Impl::MakeLayout(const PoseRefineOptions& options) const {
  const Skeleton& sk = model.skeleton;
  ParamLayout L;
  L.num_dofs = sk.num_dofs();
  L.root_joint = 0;
  L.root_first = sk.dof_offset(0);
  const Joint& root = sk.joint(0);
  L.root_rot = L.root_first + (root.type == JointType::kFree ? 3 : 0);
  L.root_rot_count = RotationCount(root.type);
  const Eigen::VectorXd lo = sk.LowerBounds(), hi = sk.UpperBounds();
  L.param_of_dof.assign(L.num_dofs, -1);
  for (int d = 0; d < L.num_dofs; ++d) {
    const bool fixed = (!options.fixed_dofs.empty() && options.fixed_dofs[d]) || !(lo[d] < hi[d]);
    if (fixed) continue;
    L.param_of_dof[d] = L.num_params();
    L.dof_of_param.push_back(d);
  }
  L.delta_root = root_allows_delta;
  for (int k = 0; k < L.root_rot_count && L.delta_root; ++k) {
    if (L.param_of_dof[L.root_rot + k] < 0) L.delta_root = false;
  }
  if (L.delta_root) {
    for (int k = 0; k < 3; ++k) L.root.axes[k] = root.axes[k];
    L.root.B.col(0) = root.axes[0];
    L.root.B.col(1) = root.axes[1];
    L.root.B.col(2) = root.axes[2];
    L.root.s = L.root.B.determinant() < 0 ? -1.0 : 1.0;
    L.root.B.col(2) *= L.root.s;
  }
  return L;
}

Result<PreparedData> PoseRefiner::Impl::Prepare(const PoseFitData& data) const {
  PreparedData p;
  p.hull = data.hull;
  p.hull_caster = data.hull_caster;
  p.anchors = data.anchors;
  p.image_motion = &data.image_motion;
  if (data.geometry != nullptr) {
    MOCAP_RETURN_IF_ERROR(data.geometry->Matches(data));
    p.geometry = data.geometry;
  } else {
    p.geometry = PrepareFitGeometry(data);
  }
  const FitGeometry& g = *p.geometry;
  p.hull_face_normals = &g.hull_face_normals;
  p.hull_vertex_normals = &g.hull_vertex_normals;
  for (size_t v = 0; v < data.silhouettes.size(); ++v) {
    const SilhouetteRays& s = data.silhouettes[v];
    PreparedData::View view;
    view.camera = &s.camera;
    view.centre = g.centres[v];
    view.pixels = &s.boundary_pixels;
    view.directions = &g.directions[v];
    p.views.push_back(view);
  }
  return p;
}

Status PoseRefiner::Impl::Find(const Eigen::VectorXd& q, const PreparedData& data,
                               const PoseRefineOptions& options, int threads,
                               Correspondences* out) {
  *out = Correspondences();
  const double max_d = options.max_correspondence_distance;
  const double min_cos = std::cos(options.max_normal_angle);
  TriMesh posed;
  posed.V = model.PosedVertices(q);
  posed.F = model.rest_mesh.F;
  const Points3 N = VertexNormals(posed);
  const bool need_caster = (data.hull != nullptr && options.hull_to_model_weight > 0) ||
                           (!data.views.empty() && options.silhouette_weight > 0);
  if (need_caster) MOCAP_RETURN_IF_ERROR(posed_caster->UpdateVertices(posed.V));

  // Model to hull: rays along the vertex normal both ways, else the closest hull point.
  if (data.hull != nullptr && options.model_to_hull_weight > 0) {
    std::vector<int> samples;
    for (int v = 0; v < posed.num_vertices(); v += options.model_vertex_stride) {
      if (N.row(v).squaredNorm() > 0) samples.push_back(v);
    }
    const int n = static_cast<int>(samples.size());
    std::vector<Ray> rays(2 * n);
    for (int s = 0; s < n; ++s) {
      const int v = samples[s];
      for (int k = 0; k < 2; ++k) {
        Ray& r = rays[2 * s + k];
        r.origin = posed.V.row(v).transpose().cast<float>();
        r.direction = (k == 0 ? 1.0 : -1.0) * N.row(v).transpose().cast<float>();
        r.tnear = 0.0f;
        r.tfar = static_cast<float>(max_d);
      }
    }
    std::vector<RayHit> hits;
    IntersectAll(*data.hull_caster, rays, threads, &hits);
    std::vector<Pair> found(n);
    std::vector<char> ok(n, 0);
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
    for (int s = 0; s < n; ++s) {
      const int v = samples[s];
      const Vec3 p = posed.V.row(v).transpose();
      const Vec3 nv = N.row(v).transpose();
      double best_t = std::numeric_limits<double>::infinity();
      Vec3 point = Vec3::Zero(), normal = Vec3::Zero();
      for (int k = 0; k < 2; ++k) {
        const RayHit& h = hits[2 * s + k];
        if (!h.hit() || h.t >= best_t) continue;
        const Vec3 nh = data.hull_face_normals->row(h.face).transpose();
        if (nh.dot(nv) < min_cos) continue;
        best_t = h.t;
        point = p + (k == 0 ? 1.0 : -1.0) * h.t * nv;
        normal = nh;
      }
      if (!std::isfinite(best_t)) {
        const ClosestPoint c = ClosestInTwoSteps(*data.hull_caster, p, max_d);
        if (c.face < 0) continue;
        const Vec3 nh = data.hull_face_normals->row(c.face).transpose();
        if (nh.dot(nv) < min_cos) continue;
        point = c.point;
        normal = nh;
      }
      Pair& pair = found[s];
      pair.v = {v, -1, -1};
      pair.b = {1.0, 0.0, 0.0};
      pair.n = normal;
      pair.offset = normal.dot(point);
      pair.residual = normal.dot(p) - pair.offset;
      ok[s] = 1;
    }
    for (int s = 0; s < n; ++s) {
      if (ok[s]) out->model_to_hull.push_back(found[s]);
    }
  }

  // Hull to model: closest point of the posed model to each sampled hull vertex.
  if (data.hull != nullptr && options.hull_to_model_weight > 0) {
    const TriMesh& hull = *data.hull;
    const int n =
        (hull.num_vertices() + options.hull_vertex_stride - 1) / options.hull_vertex_stride;
    std::vector<Pair> found(n);
    std::vector<char> ok(n, 0);
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
    for (int s = 0; s < n; ++s) {
      const int hv = s * options.hull_vertex_stride;
      const Vec3 h = hull.V.row(hv).transpose();
      const ClosestPoint c = ClosestInTwoSteps(*posed_caster, h, max_d);
      if (c.face < 0) continue;
      const Vec3 nf = FaceNormal(posed.V, posed.F, c.face);
      if (nf.dot(data.hull_vertex_normals->row(hv).transpose()) < min_cos) continue;
      Pair& pair = found[s];
      // The model point moves as the triangle's vertex of largest barycentric weight: its
      // residual n . (p_v - h) equals n . (c - h) (both lie in the triangle's plane) and its
      // Jacobian is nearly the same, at a third of the cost of blending the three.
      const std::array<double, 3> b = Barycentric(
          c.point, posed.V.row(posed.F(c.face, 0)).transpose(),
          posed.V.row(posed.F(c.face, 1)).transpose(), posed.V.row(posed.F(c.face, 2)).transpose());
      const int k = static_cast<int>(std::max_element(b.begin(), b.end()) - b.begin());
      pair.v = {posed.F(c.face, k), -1, -1};
      pair.b = {1.0, 0.0, 0.0};
      pair.n = nf;
      pair.offset = nf.dot(h);
      pair.residual = nf.dot(c.point) - pair.offset;
      ok[s] = 1;
    }
    for (int s = 0; s < n; ++s) {
      if (ok[s]) out->hull_to_model.push_back(found[s]);
    }
  }

  // Silhouette: each boundary ray with the nearest visible contour vertex in the image.
  if (!data.views.empty() && options.silhouette_weight > 0) {
    const int nv = posed.num_vertices();
    const int num_views = static_cast<int>(data.views.size());
    // Per view, a grid of the contour vertices' pixels, cells as large as max_d at the nearest
    // depth. Whether a vertex is visible (no other part of the body hides it from the camera)
    // is asked only of the vertices that are the nearest to some boundary pixel (below).
    constexpr int kSplit = 3;
    struct Grid {
      std::vector<int> vertex;             // contour vertices projecting into the image
      std::vector<Eigen::Vector2d> pixel;  // their projections
      std::vector<double> distance;        // from the camera centre (m)
      std::vector<uint8_t> state;          // kUnknown, kVisible or kHidden
      // Cells of `cell` pixels, gw by gh, each split into kSplit by kSplit sub-cells; sub-cell
      // (fx, fy) of the fw = kSplit gw by fh = kSplit gh holds order[start[c] .. start[c + 1]),
      // c = fy fw + fx, and cell_pixel holds pixel[order[k]] in that order.
      std::vector<int> start, order;
      std::vector<Eigen::Vector2d> cell_pixel;
      double cell = 1;
      int gw = 0, gh = 0, fw = 0, fh = 0;
      void CellOf(const Eigen::Vector2d& px, int* cx, int* cy) const {
        *cx = std::clamp(static_cast<int>(std::floor((px.x() + 0.5) / cell)), 0, gw - 1);
        *cy = std::clamp(static_cast<int>(std::floor((px.y() + 0.5) / cell)), 0, gh - 1);
      }
      // The sub-cell, within the cell CellOf gives.
      void SubCellOf(const Eigen::Vector2d& px, int* fx, int* fy) const {
        int cx, cy;
        CellOf(px, &cx, &cy);
        const double sub = cell / kSplit;
        const int sx = std::clamp(static_cast<int>(std::floor((px.x() + 0.5 - cx * cell) / sub)), 0,
                                  kSplit - 1);
        const int sy = std::clamp(static_cast<int>(std::floor((px.y() + 0.5 - cy * cell) / sub)), 0,
                                  kSplit - 1);
        *fx = kSplit * cx + sx;
        *fy = kSplit * cy + sy;
      }
    };
    constexpr uint8_t kUnknown = 0, kVisible = 1, kHidden = 2;
    std::vector<Grid> grids(num_views);
    std::vector<double> min_depth(num_views, std::numeric_limits<double>::infinity());
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
    for (int c = 0; c < num_views; ++c) {
      const PreparedData::View& view = data.views[c];
      const Camera& cam = *view.camera;
      Grid& g = grids[c];
      // The vertices on the contour, as seen from the camera centre, in one branch-free pass
      // (about a third of them pass), then those of them that project into the image.
      std::vector<int> on_contour(nv);
      std::vector<double> contour_dist(nv);
      int num_on = 0;
      const double* P = posed.V.data();
      const double* NV = N.data();
      const double ox = view.centre.x(), oy = view.centre.y(), oz = view.centre.z();
      for (int v = 0; v < nv; ++v) {
        const double dx = P[3 * v] - ox, dy = P[3 * v + 1] - oy, dz = P[3 * v + 2] - oz;
        const double nx = NV[3 * v], ny = NV[3 * v + 1], nz = NV[3 * v + 2];
        const double dist = std::sqrt(dx * dx + dy * dy + dz * dz);
        const double nn = nx * nx + ny * ny + nz * nz;
        // Bitwise, not short-circuit: no branches (a zero distance gives a NaN ratio, which the
        // first test rejects anyway).
        const bool on = (dist > kVisibilityMargin) & (nn != 0) &
                        (std::abs((nx * dx + ny * dy + nz * dz) / dist) < options.contour_cosine);
        on_contour[num_on] = v;
        contour_dist[num_on] = dist;
        num_on += on ? 1 : 0;
      }
      g.vertex.reserve(num_on);
      g.pixel.reserve(num_on);
      g.distance.reserve(num_on);
      for (int k = 0; k < num_on; ++k) {
        const int v = on_contour[k];
        const Vec3 in_camera = cam.CamFromWorld(posed.V.row(v).transpose());
        Eigen::Vector2d px;
        if (!cam.ProjectFromCamera(in_camera, &px) || !cam.InImage(px)) continue;
        g.vertex.push_back(v);
        g.pixel.push_back(px);
        g.distance.push_back(contour_dist[k]);
        min_depth[c] = std::min(min_depth[c], in_camera.z());
      }
      g.state.assign(g.vertex.size(), kUnknown);
      if (g.vertex.empty()) continue;
      const double f = std::max(cam.K(0, 0), cam.K(1, 1));
      g.cell = std::clamp(f * max_d / min_depth[c], 4.0, 256.0);
      g.gw = static_cast<int>(std::ceil((cam.width + 1) / g.cell)) + 1;
      g.gh = static_cast<int>(std::ceil((cam.height + 1) / g.cell)) + 1;
      g.fw = kSplit * g.gw;
      g.fh = kSplit * g.gh;
      g.start.assign(g.fw * g.fh + 1, 0);
      std::vector<int> cell_index(g.vertex.size());
      for (size_t k = 0; k < g.vertex.size(); ++k) {
        int fx, fy;
        g.SubCellOf(g.pixel[k], &fx, &fy);
        cell_index[k] = fy * g.fw + fx;
        ++g.start[cell_index[k] + 1];
      }
      for (int i = 0; i < g.fw * g.fh; ++i) g.start[i + 1] += g.start[i];
      std::vector<int> fill(g.start.begin(), g.start.end() - 1);
      g.order.resize(g.vertex.size());
      for (size_t k = 0; k < g.vertex.size(); ++k) {
        g.order[fill[cell_index[k]]++] = static_cast<int>(k);
      }
      g.cell_pixel.resize(g.order.size());
      for (size_t k = 0; k < g.order.size(); ++k) g.cell_pixel[k] = g.pixel[g.order[k]];
    }

    // Every boundary pixel of every view: the nearest visible contour vertex in the cells
    // around it. In rounds: each open pixel takes its nearest vertex not known to be hidden; the
    // vertices taken whose visibility is not known yet are tested in one batch of rays from the
    // cameras, and the pixels whose vertex proved hidden look again. (Testing each pixel's four
    // nearest at once, to save rounds, cast three times the rays for the same result:
    // fit_benchmark's BM_TrackedFrameSolve 12.6 -> 12.1 ms, BM_KeyFramePose 295 -> 288 ms.)
    std::vector<std::pair<int, int>> rays_of_views;  // (view, pixel index)
    for (int c = 0; c < num_views; ++c) {
      if (grids[c].vertex.empty()) continue;
      for (int i = 0; i < static_cast<int>(data.views[c].pixels->size()); ++i) {
        rays_of_views.emplace_back(c, i);
      }
    }
    const int npx = static_cast<int>(rays_of_views.size());
    std::vector<int> nearest(npx, -1);
    std::vector<int> open(npx);
    for (int r = 0; r < npx; ++r) open[r] = r;
    while (!open.empty()) {
      const int num_open = static_cast<int>(open.size());
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
      for (int o = 0; o < num_open; ++o) {
        const int r = open[o];
        const auto [c, i] = rays_of_views[r];
        const Grid& g = grids[c];
        const Eigen::Vector2d& px = (*data.views[c].pixels)[i];
        int cx, cy;
        g.CellOf(px, &cx, &cy);
        // The nearest in the 3 x 3 cells around px's cell: the sub-cells in rings around px's,
        // until a ring lies farther than the nearest found (ties: the first met).
        int best = -1;
        double best_d2 = std::numeric_limits<double>::infinity();
        const int x_lo = kSplit * std::max(cx - 1, 0);
        const int x_hi = kSplit * (std::min(cx + 1, g.gw - 1) + 1) - 1;
        const int y_lo = kSplit * std::max(cy - 1, 0);
        const int y_hi = kSplit * (std::min(cy + 1, g.gh - 1) + 1) - 1;
        int fx0, fy0;
        g.SubCellOf(px, &fx0, &fy0);
        const int rings = std::max({fx0 - x_lo, x_hi - fx0, fy0 - y_lo, y_hi - fy0});
        const double sub = g.cell / kSplit;
        auto visit = [&](int x, int y) {
          const int cell = y * g.fw + x;
          // The cell's pixels are read in order; a vertex's state only once it is near.
          for (int k = g.start[cell]; k < g.start[cell + 1]; ++k) {
            const double d2 = (g.cell_pixel[k] - px).squaredNorm();
            if (!(d2 < best_d2)) continue;
            const int candidate = g.order[k];
            if (g.state[candidate] == kHidden) continue;
            best_d2 = d2;
            best = candidate;
          }
        };
        for (int ring = 0; ring <= rings; ++ring) {
          // Every pixel of a sub-cell `ring` away is at least (ring - 1) sub-cells from px (less
          // a margin for the rounding of the cells' bounds).
          const double reach = std::max(0.0, (ring - 1) * sub - 1e-6);
          if (ring >= 2 && best_d2 <= reach * reach) break;
          for (int y = std::max(fy0 - ring, y_lo); y <= std::min(fy0 + ring, y_hi); ++y) {
            if (y == fy0 - ring || y == fy0 + ring) {
              for (int x = std::max(fx0 - ring, x_lo); x <= std::min(fx0 + ring, x_hi); ++x) {
                visit(x, y);
              }
            } else {
              if (fx0 - ring >= x_lo) visit(fx0 - ring, y);
              if (ring > 0 && fx0 + ring <= x_hi) visit(fx0 + ring, y);
            }
          }
        }
        nearest[r] = best;
      }
      // The vertices to test, each once.
      std::vector<std::pair<int, int>> asked;  // (view, grid index)
      std::vector<int> still_open;
      for (const int r : open) {
        const int c = rays_of_views[r].first, k = nearest[r];
        if (k < 0) continue;
        Grid& g = grids[c];
        if (g.state[k] == kVisible) continue;
        still_open.push_back(r);
        if (g.state[k] == kUnknown) {
          asked.emplace_back(c, k);
          g.state[k] = kHidden + 1;  // asked in this round
        }
      }
      if (asked.empty()) break;
      std::vector<Ray> rays(asked.size());
      for (size_t a = 0; a < asked.size(); ++a) {
        const auto [c, k] = asked[a];
        const Grid& g = grids[c];
        const Vec3& centre = data.views[c].centre;
        const Vec3 d = posed.V.row(g.vertex[k]).transpose() - centre;
        rays[a].origin = centre.cast<float>();
        rays[a].direction = (d / g.distance[k]).cast<float>();
        rays[a].tnear = 0.0f;
        rays[a].tfar = static_cast<float>(g.distance[k] - kVisibilityMargin);
      }
      std::vector<char> hidden;
      OccludedAll(*posed_caster, rays, threads, &hidden);
      for (size_t a = 0; a < asked.size(); ++a) {
        grids[asked[a].first].state[asked[a].second] = hidden[a] ? kHidden : kVisible;
      }
      open.clear();
      for (const int r : still_open) {
        if (grids[rays_of_views[r].first].state[nearest[r]] == kHidden) open.push_back(r);
      }
    }
    std::vector<Pair> found(npx);
    std::vector<char> ok(npx, 0);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int r = 0; r < npx; ++r) {
      const auto [c, i] = rays_of_views[r];
      const PreparedData::View& view = data.views[c];
      const Grid& g = grids[c];
      const int best = nearest[r];
      if (best < 0) continue;
      const int v = g.vertex[best];
      const Vec3 p = posed.V.row(v).transpose();
      const Vec3& d = (*view.directions)[i];
      const Vec3 rel = p - view.centre;
      if ((rel - rel.dot(d) * d).norm() > max_d) continue;
      const Vec3 nvtx = N.row(v).transpose();
      const Vec3 m = nvtx - nvtx.dot(d) * d;
      const double mlen = m.norm();
      if (!(mlen > 1e-6)) continue;
      Pair& pair = found[r];
      pair.v = {v, -1, -1};
      pair.b = {1.0, 0.0, 0.0};
      pair.n = m / mlen;
      pair.offset = pair.n.dot(view.centre);
      pair.residual = pair.n.dot(p) - pair.offset;
      ok[r] = 1;
    }
    for (int r = 0; r < npx; ++r) {
      if (ok[r]) out->silhouette.push_back(found[r]);
    }
  }
  // Anchors: fixed planes, their residuals at this pose.
  if (options.anchor_weight > 0) {
    for (const PointAnchor& a : data.anchors) {
      Pair pair;
      pair.v = {a.vertex, -1, -1};
      pair.b = {1.0, 0.0, 0.0};
      pair.n = a.normal;
      pair.offset = a.offset;
      pair.residual = a.normal.dot(posed.V.row(a.vertex).transpose()) - a.offset;
      out->anchors.push_back(pair);
    }
  }
  // Image motion: fixed surface points and planes, their residuals at this pose.
  if (options.image_motion_weight > 0 && data.image_motion != nullptr) {
    out->image_motion = SurfacePairs(*data.image_motion, posed);
  }
  return Status::Ok();
}

namespace {

double DataCost(const std::vector<Pair>& pairs, double weight, double scale) {
  if (pairs.empty() || weight <= 0) return 0;
  double sum = 0;
  for (const Pair& p : pairs) sum += Rho(p.residual * p.residual, scale);
  return 0.5 * weight / pairs.size() * sum;
}

// DataCost with the pairs' relative weights: 1/2 w / sum_i w_i sum_i w_i rho(r_i^2).
double WeightedDataCost(const std::vector<Pair>& pairs, double weight, double scale) {
  if (pairs.empty() || weight <= 0) return 0;
  double sum = 0, total = 0;
  for (const Pair& p : pairs) {
    sum += p.weight * Rho(p.residual * p.residual, scale);
    total += p.weight;
  }
  return 0.5 * weight / total * sum;
}

}  // namespace

double PoseRefiner::Impl::Cost(const Correspondences& c, const Eigen::VectorXd& q,
                               const PoseFitData& data, const PoseRefineOptions& options) const {
  const double s = options.robust_scale;
  double cost = DataCost(c.model_to_hull, options.model_to_hull_weight, s) +
                DataCost(c.hull_to_model, options.hull_to_model_weight, s) +
                DataCost(c.silhouette, options.silhouette_weight, s) +
                DataCost(c.anchors, options.anchor_weight, 0.0);
  if (!c.image_motion.empty()) {
    cost += WeightedDataCost(c.image_motion, options.image_motion_weight,
                             options.image_motion_robust_scale);
  }
  // The prior and temporal terms over the dofs the solver moves (fixed dofs are constants).
  const ParamLayout L = MakeLayout(options);
  if (options.prior_weight > 0) {
    double sum = 0;
    for (int d : L.dof_of_param) {
      if (L.IsRootDof(d)) continue;
      const double mu = data.prior_mean ? (*data.prior_mean)[d] : 0.0;
      sum += (q[d] - mu) * (q[d] - mu);
    }
    cost += 0.5 * options.prior_weight * sum;
  }
  if (options.temporal_weight > 0 && data.temporal_reference != nullptr) {
    const Eigen::VectorXd& ref = *data.temporal_reference;
    double sum = 0;
    for (int d : L.dof_of_param) {
      if (L.delta_root && L.IsRootRotation(d)) continue;
      double diff = q[d] - ref[d];
      if (L.IsRootRotation(d)) diff = WrapNear(diff, 0.0);
      sum += diff * diff;
    }
    if (L.delta_root) {
      const Vec3 phi = LogSO3(L.root.Rotation(q.segment<3>(L.root_rot)) *
                              L.root.Rotation(ref.segment<3>(L.root_rot)).transpose());
      sum += phi.squaredNorm();
    }
    cost += 0.5 * options.temporal_weight * sum;
  }
  return cost;
}

PoseFitResiduals PoseRefiner::Impl::Summarise(const Correspondences& c, const Eigen::VectorXd& q,
                                              const PoseFitData& data,
                                              const PoseRefineOptions& options) const {
  PoseFitResiduals r;
  r.cost = Cost(c, q, data, options);
  r.model_to_hull_rms = Rms(c.model_to_hull);
  r.hull_to_model_rms = Rms(c.hull_to_model);
  r.silhouette_rms = Rms(c.silhouette);
  r.anchor_rms = Rms(c.anchors);
  r.anchors = static_cast<int>(c.anchors.size());
  r.model_to_hull_pairs = static_cast<int>(c.model_to_hull.size());
  r.hull_to_model_pairs = static_cast<int>(c.hull_to_model.size());
  r.silhouette_pairs = static_cast<int>(c.silhouette.size());
  r.image_motion_rms = Rms(c.image_motion);
  r.image_motion_pairs = static_cast<int>(c.image_motion.size());
  return r;
}

Result<Eigen::VectorXd> PoseRefiner::Impl::Solve(const Eigen::VectorXd& q,
                                                 const Correspondences& corr,
                                                 const PoseFitData& data,
                                                 const PoseRefineOptions& options,
                                                 const ParamLayout& layout, int* iterations) {
  const int np = layout.num_params();
  PassOrigin origin;
  origin.q_start = q;
  if (layout.delta_root) origin.R0 = layout.root.Rotation(q.segment<3>(layout.root_rot));

  // The model vertices the residuals use, each given one slot of the cache.
  std::vector<int> slot_of_vertex(model.rest_mesh.num_vertices(), -1);
  std::vector<int> vertices;
  const std::vector<Pair>* terms[] = {&corr.model_to_hull, &corr.hull_to_model, &corr.silhouette,
                                      &corr.anchors, &corr.image_motion};
  for (const std::vector<Pair>* term : terms) {
    for (const Pair& p : *term) {
      for (int v : p.v) {
        if (v >= 0 && slot_of_vertex[v] < 0) {
          slot_of_vertex[v] = static_cast<int>(vertices.size());
          vertices.push_back(v);
        }
      }
    }
  }
  std::vector<double> x = ParamsFromPose(layout, q);
  cache->Reset(layout, origin, std::move(vertices), x.data());
  const BlockLayout blocks = MakeBlocks(model.skeleton, layout);
  const int nb = static_cast<int>(blocks.first.size());

  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.evaluation_callback = cache.get();
  ceres::Problem problem(problem_options);
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;
  std::vector<double*> block_ptr(nb);
  for (int b = 0; b < nb; ++b) {
    block_ptr[b] = x.data() + blocks.first[b];
    problem.AddParameterBlock(block_ptr[b], blocks.size[b]);
  }

  // Data terms, grouped by the set of blocks their model points depend on.
  const int words = static_cast<int>(vertex_joint_words);
  std::vector<uint64_t> has_block(words, 0);
  for (int j = 0; j < model.skeleton.num_joints(); ++j) {
    if (blocks.block_of_joint[j] >= 0) has_block[j / 64] |= uint64_t{1} << (j % 64);
  }
  // (pairs, weight, robust scale): anchors are constraints, in plain least squares.
  const std::tuple<const std::vector<Pair>*, double, double> weighted[] = {
      {&corr.model_to_hull, options.model_to_hull_weight, options.robust_scale},
      {&corr.hull_to_model, options.hull_to_model_weight, options.robust_scale},
      {&corr.silhouette, options.silhouette_weight, options.robust_scale},
      {&corr.anchors, options.anchor_weight, 0.0},
      {&corr.image_motion, options.image_motion_weight, options.image_motion_robust_scale}};
  for (const auto& [pairs, weight, scale] : weighted) {
    if (pairs->empty() || weight <= 0) continue;
    // The term's total relative weight: its number of pairs, but for image motion.
    double total = 0;
    for (const Pair& pair : *pairs) total += pair.weight;
    struct Group {
      std::vector<const Pair*> pairs;
      std::vector<std::array<int, 3>> slots;
    };
    std::map<std::vector<uint64_t>, Group> groups;
    std::vector<uint64_t> key(words);
    for (const Pair& pair : *pairs) {
      std::fill(key.begin(), key.end(), 0);
      std::array<int, 3> slots = {-1, -1, -1};
      for (int k = 0; k < 3; ++k) {
        const int v = pair.v[k];
        if (v < 0) continue;
        slots[k] = slot_of_vertex[v];
        for (int w = 0; w < words; ++w) key[w] |= vertex_joints[v * words + w];
      }
      for (int w = 0; w < words; ++w) key[w] &= has_block[w];
      Group& g = groups[key];
      g.pairs.push_back(&pair);
      g.slots.push_back(slots);
    }
    for (auto& [mask, g] : groups) {
      std::vector<int> group_blocks;
      std::vector<double*> ptrs;
      for (int j = 0; j < model.skeleton.num_joints(); ++j) {
        if ((mask[j / 64] >> (j % 64)) & 1) {
          group_blocks.push_back(blocks.block_of_joint[j]);
          ptrs.push_back(block_ptr[blocks.block_of_joint[j]]);
        }
      }
      if (group_blocks.empty()) continue;  // moved by fixed dofs only: a constant
      costs.push_back(std::make_unique<TermResidual>(cache.get(), std::move(g.pairs),
                                                     std::move(g.slots), std::move(group_blocks),
                                                     blocks, weight, total, scale, np));
      problem.AddResidualBlock(costs.back().get(), nullptr, ptrs);
    }
  }
  for (int b = 0; b < nb; ++b) {
    const int j = blocks.joint[b];
    if (options.prior_weight > 0 && j != layout.root_joint) {
      std::vector<double> mean(blocks.size[b]);
      for (int k = 0; k < blocks.size[b]; ++k) {
        const int d = layout.dof_of_param[blocks.first[b] + k];
        mean[k] = data.prior_mean ? (*data.prior_mean)[d] : 0.0;
      }
      costs.push_back(std::make_unique<PriorResidual>(std::move(mean), options.prior_weight));
      problem.AddResidualBlock(costs.back().get(), nullptr, block_ptr[b]);
    }
    if (options.temporal_weight > 0 && data.temporal_reference != nullptr) {
      costs.push_back(std::make_unique<TemporalResidual>(layout, origin, *data.temporal_reference,
                                                         options.temporal_weight, blocks.first[b],
                                                         blocks.size[b]));
      problem.AddResidualBlock(costs.back().get(), nullptr, block_ptr[b]);
    }
  }
  // Joint limits as bounds (the root's rotation vector, when used, is unbounded).
  const Eigen::VectorXd lo = model.skeleton.LowerBounds(), hi = model.skeleton.UpperBounds();
  for (int b = 0; b < nb; ++b) {
    for (int k = 0; k < blocks.size[b]; ++k) {
      const int d = layout.dof_of_param[blocks.first[b] + k];
      if (layout.delta_root && layout.IsRootRotation(d)) continue;
      if (std::isfinite(lo[d])) problem.SetParameterLowerBound(block_ptr[b], k, lo[d]);
      if (std::isfinite(hi[d])) problem.SetParameterUpperBound(block_ptr[b], k, hi[d]);
    }
  }

  ceres::Solver::Options so;
  so.minimizer_type = ceres::TRUST_REGION;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  // The normal equations are small (#params square) but J is sparse: each group of pairs moves
  // only its chain's joints.
  if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)) {
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  } else if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
  } else {
    so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  }
  so.max_num_iterations = options.solver_iterations;
  // One thread: the evaluation is a few milliseconds, and sharing it costs more than it saves
  // (threads serve the correspondence searches).
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.function_tolerance = 1e-6;
  if (!options.line_search) so.max_num_line_search_step_size_iterations = 0;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  *iterations += static_cast<int>(summary.iterations.size()) - 1;
  if (summary.termination_type == ceres::FAILURE) {
    return Internal("pose refinement: the solver failed: " + summary.message);
  }
  return model.skeleton.Clamp(PoseFromParams(layout, origin, x.data()));
}

PoseRefiner::PoseRefiner(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
PoseRefiner::~PoseRefiner() = default;

const BodyModel& PoseRefiner::model() const { return impl_->model; }

Result<std::unique_ptr<PoseRefiner>> PoseRefiner::Create(const BodyModel& model) {
  MOCAP_RETURN_IF_ERROR(model.Validate().WithContext("pose refiner: body model"));
  auto impl = std::make_unique<Impl>();
  impl->model = model;
  MOCAP_ASSIGN_OR_RETURN(impl->posed_caster, RayCaster::Create(impl->model.rest_mesh));
  impl->cache = std::make_unique<PoseCache>(impl->model);
  const Skeleton& sk = impl->model.skeleton;
  const size_t words = (sk.num_joints() + 63) / 64;
  impl->vertex_joint_words = words;
  impl->vertex_joints.assign(words * model.rest_mesh.num_vertices(), 0);
  for (int v = 0; v < model.rest_mesh.num_vertices(); ++v) {
    for (int k = 0; k < kMaxInfluences; ++k) {
      if (model.weights.joints(v, k) < 0 || model.weights.weights(v, k) <= 0) continue;
      for (int j = model.weights.joints(v, k); j >= 0; j = sk.joint(j).parent) {
        impl->vertex_joints[v * words + j / 64] |= uint64_t{1} << (j % 64);
      }
    }
  }
  const Joint& root = model.skeleton.joint(0);
  bool delta = root.type == JointType::kFree;
  for (int k = 0; k < 3 && delta; ++k) {
    if (std::isfinite(root.lower[k]) || std::isfinite(root.upper[k])) delta = false;
    for (int l = 0; l < k; ++l) {
      if (std::abs(root.axes[k].dot(root.axes[l])) > 1e-9) delta = false;
    }
  }
  impl->root_allows_delta = delta;
  return std::unique_ptr<PoseRefiner>(new PoseRefiner(std::move(impl)));
}

Result<PoseFitResiduals> PoseRefiner::Evaluate(const Eigen::VectorXd& q, const PoseFitData& data,
                                               const PoseRefineOptions& options) {
  MOCAP_RETURN_IF_ERROR(impl_->CheckInputs(q, data, options));
  MOCAP_ASSIGN_OR_RETURN(const PreparedData prepared, impl_->Prepare(data));
  Correspondences corr;
  MOCAP_RETURN_IF_ERROR(impl_->Find(q, prepared, options, ResolveThreads(options.threads), &corr));
  return impl_->Summarise(corr, q, data, options);
}

Result<TermLinearisation> PoseRefiner::LineariseImageMotion(const Eigen::VectorXd& q,
                                                            const PoseFitData& data,
                                                            const PoseRefineOptions& options) {
  MOCAP_RETURN_IF_ERROR(impl_->CheckInputs(q, data, options));
  const BodyModel& model = impl_->model;
  const ParamLayout layout = impl_->MakeLayout(options);
  TermLinearisation out;
  out.root_rotation_vector = layout.delta_root;
  const int n = options.image_motion_weight > 0 ? static_cast<int>(data.image_motion.size()) : 0;
  out.residuals = Eigen::VectorXd::Zero(n);
  out.jacobian = Eigen::MatrixXd::Zero(n, model.skeleton.num_dofs());
  if (n == 0 || layout.num_params() == 0) return out;

  // The solver's own pieces, as Solve sets them up: the pose cache at q, one residual block of
  // every constraint over every parameter block.
  TriMesh posed;
  posed.V = model.PosedVertices(q);
  posed.F = model.rest_mesh.F;
  const std::vector<Pair> pairs = SurfacePairs(data.image_motion, posed);
  PassOrigin origin;
  origin.q_start = q;
  if (layout.delta_root) origin.R0 = layout.root.Rotation(q.segment<3>(layout.root_rot));
  std::vector<int> slot_of_vertex(model.rest_mesh.num_vertices(), -1);
  std::vector<int> vertices;
  std::vector<const Pair*> pair_ptrs;
  std::vector<std::array<int, 3>> slots;
  double total = 0;
  for (const Pair& p : pairs) {
    std::array<int, 3> s = {-1, -1, -1};
    for (int k = 0; k < 3; ++k) {
      if (slot_of_vertex[p.v[k]] < 0) {
        slot_of_vertex[p.v[k]] = static_cast<int>(vertices.size());
        vertices.push_back(p.v[k]);
      }
      s[k] = slot_of_vertex[p.v[k]];
    }
    pair_ptrs.push_back(&p);
    slots.push_back(s);
    total += p.weight;
  }
  std::vector<double> x = ParamsFromPose(layout, q);
  impl_->cache->Reset(layout, origin, std::move(vertices), x.data());
  impl_->cache->PrepareForEvaluation(/*evaluate_jacobians=*/true, /*new_evaluation_point=*/true);
  const BlockLayout blocks = MakeBlocks(model.skeleton, layout);
  const int nb = static_cast<int>(blocks.first.size());
  std::vector<int> all_blocks(nb);
  for (int b = 0; b < nb; ++b) all_blocks[b] = b;
  const TermResidual term(impl_->cache.get(), std::move(pair_ptrs), std::move(slots), all_blocks,
                          blocks, options.image_motion_weight, total,
                          options.image_motion_robust_scale, layout.num_params());
  std::vector<std::vector<double>> block_jacobians(nb);
  std::vector<double*> jac_ptrs(nb);
  std::vector<const double*> params(nb);
  for (int b = 0; b < nb; ++b) {
    block_jacobians[b].resize(static_cast<size_t>(n) * blocks.size[b]);
    jac_ptrs[b] = block_jacobians[b].data();
    params[b] = x.data() + blocks.first[b];
  }
  if (!term.Evaluate(params.data(), out.residuals.data(), jac_ptrs.data())) {
    return Internal("pose refinement: the image-motion term could not be evaluated");
  }
  for (int b = 0; b < nb; ++b) {
    for (int k = 0; k < blocks.size[b]; ++k) {
      const int d = layout.dof_of_param[blocks.first[b] + k];
      for (int i = 0; i < n; ++i) {
        out.jacobian(i, d) = block_jacobians[b][static_cast<size_t>(i) * blocks.size[b] + k];
      }
    }
  }
  return out;
}

Result<PoseRefineResult> PoseRefiner::Refine(const Eigen::VectorXd& q0, const PoseFitData& data,
                                             const PoseRefineOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  MOCAP_RETURN_IF_ERROR(impl_->CheckInputs(q0, data, options));
  const int threads = ResolveThreads(options.threads);
  const Skeleton& sk = impl_->model.skeleton;
  MOCAP_ASSIGN_OR_RETURN(const PreparedData prepared, impl_->Prepare(data));
  const ParamLayout layout = impl_->MakeLayout(options);

  PoseRefineResult result;
  Eigen::VectorXd q = sk.Clamp(q0);
  Correspondences corr;
  const auto find = [&]() -> Status {
    const auto start = std::chrono::steady_clock::now();
    Status st = impl_->Find(q, prepared, options, threads, &corr);
    result.correspondence_seconds += Seconds(start);
    ++result.correspondence_searches;
    return st;
  };
  MOCAP_RETURN_IF_ERROR(find());
  result.initial_residuals = impl_->Summarise(corr, q, data, options);
  Points3 joints = ForwardKinematics(sk, q).JointPositions();
  for (int pass = 0; pass < options.outer_iterations && layout.num_params() > 0; ++pass) {
    if (pass > 0) MOCAP_RETURN_IF_ERROR(find());
    if (corr.model_to_hull.empty() && corr.hull_to_model.empty() && corr.silhouette.empty() &&
        corr.anchors.empty() && corr.image_motion.empty()) {
      break;  // nothing near the model: no data to move it
    }
    const auto solve_start = std::chrono::steady_clock::now();
    MOCAP_ASSIGN_OR_RETURN(q,
                           impl_->Solve(q, corr, data, options, layout, &result.solver_iterations));
    result.solver_seconds += Seconds(solve_start);
    ++result.iterations;
    const Points3 moved = ForwardKinematics(sk, q).JointPositions();
    const double step = (moved - joints).rowwise().norm().maxCoeff();
    joints = moved;
    if (step <= options.convergence_tolerance) {
      result.converged = true;
      break;
    }
  }
  if (options.final_search) MOCAP_RETURN_IF_ERROR(find());
  result.final_residuals = impl_->Summarise(corr, q, data, options);
  result.q = q;
  result.initial_cost = result.initial_residuals.cost;
  result.final_cost = result.final_residuals.cost;
  result.model_to_hull_rms = result.final_residuals.model_to_hull_rms;
  result.hull_to_model_rms = result.final_residuals.hull_to_model_rms;
  result.silhouette_rms = result.final_residuals.silhouette_rms;
  result.seconds = Seconds(t0);
  return result;
}

Result<PoseRefineResult> RefinePose(const BodyModel& model, const Eigen::VectorXd& q0,
                                    const PoseFitData& data, const PoseRefineOptions& options) {
  MOCAP_ASSIGN_OR_RETURN(std::unique_ptr<PoseRefiner> refiner, PoseRefiner::Create(model));
  return refiner->Refine(q0, data, options);
}

}  // namespace mocap
