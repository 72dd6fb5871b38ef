#include "model/joint_regressor.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>

#include <Eigen/Dense>

#include "model/shape_deform.h"

namespace mocap {

namespace {

// Site displacement: inverse-distance mean over this many nearest vertices.
constexpr int kSiteNeighbours = 4;

// The bone a vertex is weighted to most.
int DominantBone(const SkinWeights& w, int v) {
  int best = -1;
  for (int k = 0; k < kMaxInfluences; ++k) {
    if (w.joints(v, k) >= 0 && (best < 0 || w.weights(v, k) > w.weights(v, best))) best = k;
  }
  return best < 0 ? -1 : w.joints(v, best);
}

// Candidate vertices of joint j: the `count` nearest to the joint among the vertices of the
// bone it rotates (those weighted to it most), and as many among those of its parent's bone,
// so that both segments that meet at the joint take part (the root's own bone gets both shares).
std::vector<int> Candidates(const BodyModel& base, int j, int count) {
  const Skeleton& sk = base.skeleton;
  const Vec3 centre = sk.RestPosition(j);
  const int parent = sk.joint(j).parent;
  std::vector<std::pair<double, int>> own, upper;
  for (int v = 0; v < base.rest_mesh.num_vertices(); ++v) {
    const int b = DominantBone(base.weights, v);
    const double d = (Vec3(base.rest_mesh.V.row(v)) - centre).squaredNorm();
    if (b == j) own.emplace_back(d, v);
    if (b == parent && parent >= 0) upper.emplace_back(d, v);
  }
  std::vector<int> out;
  auto take = [&out](std::vector<std::pair<double, int>>& pool, size_t n) {
    n = std::min(n, pool.size());
    std::partial_sort(pool.begin(), pool.begin() + n, pool.end());
    for (size_t i = 0; i < n; ++i) out.push_back(pool[i].second);
  };
  take(own, parent >= 0 ? count : 2 * count);
  take(upper, count);
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

Status JointRegressorOptions::Validate() const {
  if (num_samples < 10 || num_samples > 100000) {
    return InvalidArgument("joint regressor options: num_samples " + std::to_string(num_samples) +
                           " is outside [10, 100000]");
  }
  if (!(shape_range >= 0 && shape_range <= 0.6)) {
    return InvalidArgument("joint regressor options: shape_range " + FormatNumber(shape_range) +
                           " is outside [0, 0.6]");
  }
  if (vertices_per_joint < 1 || vertices_per_joint > 4096) {
    return InvalidArgument("joint regressor options: vertices_per_joint " +
                           std::to_string(vertices_per_joint) + " is outside [1, 4096]");
  }
  if (!(ridge > 0 && ridge <= 1)) {
    return InvalidArgument("joint regressor options: ridge " + FormatNumber(ridge) +
                           " is outside (0, 1]");
  }
  return Status::Ok();
}

Points3 JointRegressor::Apply(const Points3& rest_vertices) const {
  return Points3(weights * rest_vertices);
}

int JointRegressor::Find(const std::string& name) const {
  for (size_t i = 0; i < joint_names.size(); ++i) {
    if (joint_names[i] == name) return static_cast<int>(i);
  }
  return -1;
}

Status JointRegressor::Validate() const {
  if (weights.rows() != static_cast<Eigen::Index>(joint_names.size())) {
    return InvalidArgument("joint regressor: " + std::to_string(weights.rows()) + " rows for " +
                           std::to_string(joint_names.size()) + " joint names");
  }
  if (num_vertices <= 0 || weights.cols() != num_vertices) {
    return InvalidArgument("joint regressor: " + std::to_string(weights.cols()) + " columns for " +
                           std::to_string(num_vertices) + " vertices");
  }
  for (int r = 0; r < weights.outerSize(); ++r) {
    double sum = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(weights, r); it; ++it) {
      if (!std::isfinite(it.value())) {
        return InvalidArgument("joint regressor: joint " + joint_names[r] +
                               ": a weight is not finite");
      }
      sum += it.value();
    }
    if (std::abs(sum - 1.0) > 1e-9) {
      return InvalidArgument("joint regressor: joint " + joint_names[r] + ": weights sum to " +
                             FormatNumber(sum) + ", expected 1");
    }
  }
  return Status::Ok();
}

Result<JointRegressor> LearnJointRegressor(const BodyModel& base, const ShapeParams& base_shape,
                                           const JointRegressorOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_ASSIGN_OR_RETURN(const BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  const int nv = base.rest_mesh.num_vertices();
  const int nj = base.skeleton.num_joints();
  const int ns = options.num_samples;

  // Random shapes around the base and their surfaces and joint centres.
  std::mt19937 rng(options.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const std::vector<double> x0 = base_shape.ToVector();
  std::vector<Points3> surfaces(ns);
  std::vector<Points3> joints(ns);
  for (int s = 0; s < ns; ++s) {
    std::vector<double> x = x0;
    for (size_t k = 0; k < x.size(); ++k) {
      x[k] *= 1.0 + options.shape_range * unit(rng);
      x[k] = k == 0 ? std::clamp(x[k], 0.5, 2.5) : std::clamp(x[k], 0.5, 2.0);
    }
    MOCAP_ASSIGN_OR_RETURN(const ShapeParams shape, ShapeParams::FromVector(x));
    MOCAP_ASSIGN_OR_RETURN(surfaces[s], reshaper.RestVertices(shape));
    joints[s] = MakeCanonicalSkeleton(shape).RestPositions();
  }

  // Per joint: minimise (1/ns) |A w - b|^2 + ridge |w|^2 subject to sum(w) = 1, through the
  // KKT system [2 (A^T A / ns + ridge I), 1; 1^T, 0] [w; mu] = [2 A^T b / ns; 1].
  std::vector<Eigen::Triplet<double>> triplets;
  JointRegressor reg;
  for (int j = 0; j < nj; ++j) {
    reg.joint_names.push_back(base.skeleton.joint(j).name);
    const std::vector<int> cand = Candidates(base, j, options.vertices_per_joint);
    const int m = static_cast<int>(cand.size());
    if (m == 0) {
      return FailedPrecondition("joint regressor: joint " + base.skeleton.joint(j).name +
                                " has no vertex weighted mostly to it or its parent");
    }
    Eigen::MatrixXd ata = Eigen::MatrixXd::Zero(m, m);
    Eigen::VectorXd atb = Eigen::VectorXd::Zero(m);
    Eigen::MatrixXd a(3, m);
    for (int s = 0; s < ns; ++s) {
      for (int i = 0; i < m; ++i) a.col(i) = surfaces[s].row(cand[i]).transpose();
      ata.noalias() += a.transpose() * a;
      atb.noalias() += a.transpose() * joints[s].row(j).transpose();
    }
    Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(m + 1, m + 1);
    kkt.topLeftCorner(m, m) = 2.0 * (ata / ns + options.ridge * Eigen::MatrixXd::Identity(m, m));
    kkt.block(0, m, m, 1).setOnes();
    kkt.block(m, 0, 1, m).setOnes();
    Eigen::VectorXd rhs(m + 1);
    rhs.head(m) = 2.0 * atb / ns;
    rhs[m] = 1.0;
    const Eigen::VectorXd sol = kkt.partialPivLu().solve(rhs);
    if (!sol.allFinite()) {
      return Internal("joint regressor: joint " + base.skeleton.joint(j).name +
                      ": the least-squares system is singular");
    }
    // Re-impose the sum exactly (the solve leaves rounding of ~1e-14).
    const double sum = sol.head(m).sum();
    for (int i = 0; i < m; ++i) triplets.emplace_back(j, cand[i], sol[i] / sum);
  }
  reg.num_vertices = nv;
  reg.weights.resize(nj, nv);
  reg.weights.setFromTriplets(triplets.begin(), triplets.end());
  MOCAP_RETURN_IF_ERROR(reg.Validate());
  return reg;
}

Result<BodyModel> PersonalisedBody(const BodyModel& base, const Points3& rest_vertices,
                                   const JointRegressor& regressor) {
  MOCAP_RETURN_IF_ERROR(base.Validate().WithContext("personalised body: base body"));
  MOCAP_RETURN_IF_ERROR(regressor.Validate().WithContext("personalised body"));
  const int nv = base.rest_mesh.num_vertices();
  if (rest_vertices.rows() != nv) {
    return InvalidArgument("personalised body: " + std::to_string(rest_vertices.rows()) +
                           " rest vertices for a base body of " + std::to_string(nv));
  }
  if (!rest_vertices.allFinite()) {
    return InvalidArgument("personalised body: a rest vertex is not finite");
  }
  if (regressor.num_vertices != nv) {
    return InvalidArgument("personalised body: the joint regressor is for " +
                           std::to_string(regressor.num_vertices) +
                           " vertices, the base body has " + std::to_string(nv));
  }
  const Skeleton& old_sk = base.skeleton;
  const Points3 centres = regressor.Apply(rest_vertices);
  std::vector<Vec3> position(old_sk.num_joints());
  for (int j = 0; j < old_sk.num_joints(); ++j) {
    const int row = regressor.Find(old_sk.joint(j).name);
    if (row < 0) {
      return NotFound("personalised body: the joint regressor has no joint " +
                      old_sk.joint(j).name);
    }
    position[j] = centres.row(row).transpose();
  }

  BodyModel body = base;
  body.rest_mesh.V = rest_vertices;
  Skeleton& sk = body.skeleton;
  for (int j = 0; j < sk.num_joints(); ++j) {
    const int parent = sk.joint(j).parent;
    sk.mutable_joint(j).offset = parent < 0 ? position[j] : Vec3(position[j] - position[parent]);
  }
  for (size_t i = 0; i < sk.sites().size(); ++i) {
    Site& site = sk.mutable_sites()[i];
    const Vec3 old_pos = old_sk.SiteRestPosition(static_cast<int>(i));
    std::vector<std::pair<double, int>> near;
    near.reserve(nv);
    for (int v = 0; v < nv; ++v) {
      near.emplace_back((Vec3(base.rest_mesh.V.row(v)) - old_pos).norm(), v);
    }
    const int k = std::min(kSiteNeighbours, nv);
    std::partial_sort(near.begin(), near.begin() + k, near.end());
    Vec3 disp = Vec3::Zero();
    double wsum = 0;
    for (int n = 0; n < k; ++n) {
      const int v = near[n].second;
      const double w = 1.0 / (near[n].first + 1e-6);
      disp += w * (rest_vertices.row(v) - base.rest_mesh.V.row(v)).transpose();
      wsum += w;
    }
    site.offset = old_pos + disp / wsum - position[site.joint];
  }
  MOCAP_RETURN_IF_ERROR(body.Validate().WithContext("personalised body"));
  return body;
}

}  // namespace mocap
