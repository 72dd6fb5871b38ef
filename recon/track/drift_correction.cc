#include "recon/track/drift_correction.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <string>

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "model/kinematics.h"
#include "model/skinning.h"

namespace mocap {

Status DriftCorrectionOptions::Validate() const {
  if (!(anchor_weight > 0) || !std::isfinite(anchor_weight)) {
    return InvalidArgument("drift correction: anchor_weight " + FormatNumber(anchor_weight) +
                           " must be finite and > 0");
  }
  if (iterations < 1) {
    return InvalidArgument("drift correction: iterations " + std::to_string(iterations) +
                           " must be >= 1");
  }
  if (!(place_weight >= 0) || !std::isfinite(place_weight)) {
    return InvalidArgument("drift correction: place_weight " + FormatNumber(place_weight) +
                           " must be finite and >= 0");
  }
  if (!(body_weight >= 0) || !std::isfinite(body_weight)) {
    return InvalidArgument("drift correction: body_weight " + FormatNumber(body_weight) +
                           " must be finite and >= 0");
  }
  if (!(max_body_shift > 0) || !std::isfinite(max_body_shift)) {
    return InvalidArgument("drift correction: max_body_shift " + FormatNumber(max_body_shift) +
                           " must be finite and > 0");
  }
  if (!(tolerance >= 0) || !std::isfinite(tolerance)) {
    return InvalidArgument("drift correction: tolerance " + FormatNumber(tolerance) +
                           " must be finite and >= 0");
  }
  return Status::Ok();
}

namespace {

bool SameAnchor(const PointAnchor& a, const PointAnchor& b) {
  return a.vertex == b.vertex && a.normal == b.normal && a.offset == b.offset;
}

bool Has(const std::vector<PointAnchor>& anchors, const PointAnchor& a) {
  return std::any_of(anchors.begin(), anchors.end(),
                     [&](const PointAnchor& b) { return SameAnchor(a, b); });
}

// One residual: normal . (p_vertex(q_b) - p_vertex(q_a)) with frames a < b of the window, or,
// with a = -1, normal . p_vertex(q_b) - offset.
struct Row {
  int a = -1, b = -1;
  int vertex = -1;
  Eigen::Vector3d normal;
  double offset = 0;
  bool slide = false;  // a no-slide row (else a floor-height, fixed-place or place-prior row)
  bool place = false;  // a place-prior row (weight options.place_weight)
};

// The positions and Jacobians of the vertices the rows use, per frame.
struct FrameVertices {
  std::map<int, Eigen::Vector3d> p;
  std::map<int, Eigen::Matrix3Xd> J;
};

void PoseVertices(const BodyModel& body, const Eigen::VectorXd& q, FrameVertices* fv) {
  const Skeleton& sk = body.skeleton;
  const KinematicState state = ForwardKinematics(sk, q);
  const std::vector<Isometry3> transforms = SkinningTransforms(sk, state);
  const Points3 V = body.PosedVertices(q);
  for (auto& [v, p] : fv->p) {
    p = V.row(v).transpose();
    fv->J[v] = SkinnedVertexJacobian(sk, state, transforms, body.rest_mesh.V, body.weights, v);
  }
}

// Per dof, the share of the body its joint moves: the skinning weight of the joint's subtree,
// summed over the vertices, over the vertex count (1 for the root's dofs), at least 1e-3.
Eigen::VectorXd MovedShare(const BodyModel& body) {
  const Skeleton& sk = body.skeleton;
  std::vector<double> own(sk.num_joints(), 0.0);
  for (int v = 0; v < body.weights.joints.rows(); ++v) {
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = body.weights.joints(v, k);
      if (j >= 0) own[j] += body.weights.weights(v, k);
    }
  }
  // Parents come before children: accumulate each subtree into its root, last joint first.
  std::vector<double> subtree = own;
  for (int j = sk.num_joints() - 1; j > 0; --j) {
    if (sk.joint(j).parent >= 0) subtree[sk.joint(j).parent] += subtree[j];
  }
  const double total = std::max(1e-12, subtree[0]);
  Eigen::VectorXd share(sk.num_dofs());
  for (int j = 0; j < sk.num_joints(); ++j) {
    for (int k = 0; k < sk.dof_count(j); ++k) {
      share[sk.dof_offset(j) + k] = std::max(1e-3, subtree[j] / total);
    }
  }
  return share;
}

}  // namespace

Result<DriftCorrectionResult> CorrectDrift(const BodyModel& body,
                                           const std::vector<DriftWindowFrame>& window,
                                           const Eigen::VectorXd& end_correction,
                                           const Eigen::Vector3d& floor_normal,
                                           const std::vector<PointAnchor>& previous_anchors,
                                           const DriftCorrectionOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  const Skeleton& sk = body.skeleton;
  const int n = sk.num_dofs();
  const int nv = static_cast<int>(body.rest_mesh.V.rows());
  if (end_correction.size() != n) {
    return InvalidArgument("drift correction: the key frame's correction has " +
                           std::to_string(end_correction.size()) + " entries, the skeleton " +
                           std::to_string(n) + " dofs");
  }
  if (!end_correction.allFinite()) {
    return InvalidArgument("drift correction: the key frame's correction is not finite");
  }
  if (!floor_normal.allFinite() || std::abs(floor_normal.norm() - 1) > 1e-6) {
    return InvalidArgument("drift correction: the floor normal must be a unit vector");
  }
  auto check_anchors = [&](const std::vector<PointAnchor>& anchors,
                           const std::string& where) -> Status {
    for (size_t a = 0; a < anchors.size(); ++a) {
      const PointAnchor& an = anchors[a];
      if (an.vertex < 0 || an.vertex >= nv) {
        return InvalidArgument(where + ": anchor " + std::to_string(a) + ": vertex " +
                               std::to_string(an.vertex) + " is not one of the model's " +
                               std::to_string(nv));
      }
      if (!an.normal.allFinite() || std::abs(an.normal.norm() - 1) > 1e-6 ||
          !std::isfinite(an.offset)) {
        return InvalidArgument(where + ": anchor " + std::to_string(a) +
                               ": normal must be a unit vector and offset finite");
      }
    }
    return Status::Ok();
  };
  MOCAP_RETURN_IF_ERROR(check_anchors(previous_anchors, "drift correction: previous key frame"));
  for (size_t i = 0; i < window.size(); ++i) {
    const std::string where = "drift correction: window frame " + std::to_string(i);
    if (window[i].q.size() != n) {
      return InvalidArgument(where + ": pose has " + std::to_string(window[i].q.size()) +
                             " entries, the skeleton " + std::to_string(n) + " dofs");
    }
    if (!window[i].q.allFinite()) return InvalidArgument(where + ": pose is not finite");
    MOCAP_RETURN_IF_ERROR(check_anchors(window[i].anchors, where));
  }
  const int m = static_cast<int>(window.size());
  DriftCorrectionResult result;
  result.q.resize(m);
  // The starting point: the linear ramp, the minimum without anchors.
  std::vector<Eigen::VectorXd> c(m);
  for (int i = 0; i < m; ++i) {
    c[i] = static_cast<double>(i + 1) / (m + 1) * end_correction;
    result.q[i] = sk.Clamp(window[i].q + c[i]);
    c[i] = result.q[i] - window[i].q;
  }
  const std::vector<Eigen::VectorXd> ramp = result.q;

  // The residual rows: floor height; the place of a contact that began before the window; no
  // sliding between consecutive frames of a contact.
  std::vector<Row> rows;
  std::vector<FrameVertices> fv(m);
  // Along-floor anchors held at a fixed place through the chain of no-slide rows: those of a
  // contact that began before the window, per frame.
  std::vector<std::vector<PointAnchor>> pinned(m);
  // An anchor along the floor's normal holds a height; the others hold a place along the floor.
  auto on_floor_normal = [&](const PointAnchor& an) {
    return std::abs(an.normal.dot(floor_normal)) > 0.999;
  };
  for (int i = 0; i < m; ++i) {
    for (const PointAnchor& an : window[i].anchors) {
      const bool floor = on_floor_normal(an);
      if (floor || (i == 0 && Has(previous_anchors, an))) {
        rows.push_back({-1, i, an.vertex, an.normal, an.offset, false});
      }
      if (!floor && ((i == 0 && Has(previous_anchors, an)) || (i > 0 && Has(pinned[i - 1], an)))) {
        pinned[i].push_back(an);
      }
      // Along the floor, the contact also links this frame to the next (the first frame's
      // fixed place then holds the whole contact).
      if (!floor && i + 1 < m && Has(window[i + 1].anchors, an)) {
        rows.push_back({i, i + 1, an.vertex, an.normal, 0.0, true});
        fv[i + 1].p[an.vertex];
      }
      fv[i].p[an.vertex];
    }
  }
  if (m == 0 || rows.empty()) return result;
  auto residual = [&](const Row& row) {
    const double pb = row.normal.dot(fv[row.b].p.at(row.vertex));
    return row.a < 0 ? pb - row.offset : pb - row.normal.dot(fv[row.a].p.at(row.vertex));
  };
  auto pose_all = [&](const std::vector<Eigen::VectorXd>& q) {
    for (int i = 0; i < m; ++i) {
      if (!fv[i].p.empty()) PoseVertices(body, q[i], &fv[i]);
    }
  };
  // A contact that began inside the window may move along the floor as a whole: the no-slide
  // rows do not see that, and the smoothness alone hardly does (the legs of a frame move a foot
  // cheaply), so the solve could move it anywhere along the floor. A weak prior holds each of
  // its points near where the ramp puts it, so that the contact moves with the drift's
  // correction at that time.
  pose_all(result.q);
  for (int i = 0; i < m; ++i) {
    for (const PointAnchor& an : window[i].anchors) {
      const bool floor = on_floor_normal(an);
      if (floor || Has(pinned[i], an)) continue;
      Row row{-1, i, an.vertex, an.normal, an.normal.dot(fv[i].p.at(an.vertex)), false};
      row.place = true;
      rows.push_back(row);
    }
  }

  // The joints free to hold the feet: those on the way from the root to a held point (the held
  // legs), which absorb the feet's corrections. The root and every other joint (trunk, head,
  // arms, a free leg) are held near the ramp (body_weight) and guarded (max_body_shift).
  std::vector<bool> leg(sk.num_joints(), false);
  for (const Row& row : rows) {
    if (row.vertex < 0) continue;
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = body.weights.joints(row.vertex, k);
      if (j < 0 || !(body.weights.weights(row.vertex, k) > 0)) continue;
      for (int a = 1; a < sk.num_joints(); ++a) {
        if (sk.IsAncestorOrSelf(a, j)) leg[a] = true;
      }
    }
  }
  const Eigen::VectorXd s = MovedShare(body);
  // Per dof, the weight of its correction's departure from the ramp: body_weight times its share
  // for the dofs off the held legs, 0 on them.
  Eigen::VectorXd body_prior = Eigen::VectorXd::Zero(n);
  for (int j = 0; j < sk.num_joints(); ++j) {
    for (int k = 0; k < sk.dof_count(j); ++k) {
      const int d = sk.dof_offset(j) + k;
      if (!leg[j]) body_prior[d] = options.body_weight * s[d];
    }
  }
  std::vector<Eigen::VectorXd> ramp_c(m);  // the ramp's corrections (within the limits)
  for (int i = 0; i < m; ++i) ramp_c[i] = ramp[i] - window[i].q;
  auto smooth_cost = [&](const std::vector<Eigen::VectorXd>& cc) {
    double e = cc[0].cwiseAbs2().dot(s) + (end_correction - cc[m - 1]).cwiseAbs2().dot(s);
    for (int i = 0; i + 1 < m; ++i) e += (cc[i + 1] - cc[i]).cwiseAbs2().dot(s);
    for (int i = 0; i < m; ++i) e += (cc[i] - ramp_c[i]).cwiseAbs2().dot(body_prior);
    return e;
  };
  auto weight = [&](const Row& row) {
    return row.place ? options.place_weight : options.anchor_weight;
  };
  auto anchor_cost = [&] {
    double e = 0;
    for (const Row& row : rows) e += weight(row) * residual(row) * residual(row);
    return e;
  };

  // Levenberg-Marquardt on the whole window. The smoothness part of the normal equations is the
  // path graph's Laplacian (2 on the diagonal, -1 beside it) per dof, times the dof's weight,
  // c_0 = 0 and c_{m+1} = delta entering its gradient; each row adds w g^T g, g its Jacobian (in
  // one or two neighbouring frames). A step that does not lower E is refused and the damping
  // raised.
  const int N = m * n;
  double cost = smooth_cost(c) + anchor_cost();
  double lambda = 1e-3;
  for (int it = 0; it < options.iterations; ++it) {
    Eigen::VectorXd grad = Eigen::VectorXd::Zero(N);  // half the gradient of E
    for (int i = 0; i < m; ++i) {
      const Eigen::VectorXd prev = i > 0 ? c[i - 1] : Eigen::VectorXd::Zero(n);
      const Eigen::VectorXd next = i + 1 < m ? c[i + 1] : end_correction;
      grad.segment(i * n, n) =
          s.cwiseProduct(2 * c[i] - prev - next) + body_prior.cwiseProduct(c[i] - ramp_c[i]);
    }
    // Gauss-Newton blocks of the rows, keyed by (frame, frame).
    std::map<std::pair<int, int>, Eigen::MatrixXd> blocks;
    auto block = [&](int a, int b) -> Eigen::MatrixXd& {
      auto [it2, fresh] = blocks.try_emplace({a, b});
      if (fresh) it2->second.setZero(n, n);
      return it2->second;
    };
    for (const Row& row : rows) {
      const double r = residual(row);
      const Eigen::RowVectorXd gb = row.normal.transpose() * fv[row.b].J.at(row.vertex);
      const double w = weight(row);
      grad.segment(row.b * n, n) += w * r * gb.transpose();
      block(row.b, row.b) += w * gb.transpose() * gb;
      if (row.a >= 0) {
        const Eigen::RowVectorXd ga = -row.normal.transpose() * fv[row.a].J.at(row.vertex);
        grad.segment(row.a * n, n) += w * r * ga.transpose();
        block(row.a, row.a) += w * ga.transpose() * ga;
        block(row.a, row.b) += w * ga.transpose() * gb;
        block(row.b, row.a) += w * gb.transpose() * ga;
      }
    }
    std::vector<Eigen::Triplet<double>> base;
    base.reserve(static_cast<size_t>(3 * N));
    for (int i = 0; i < m; ++i) {
      for (int d = 0; d < n; ++d) {
        const int row = i * n + d;
        if (i > 0) base.emplace_back(row, row - n, -s[d]);
        if (i + 1 < m) base.emplace_back(row, row + n, -s[d]);
      }
    }
    for (const auto& [ab, H] : blocks) {
      for (int x = 0; x < n; ++x) {
        for (int y = 0; y < n; ++y) {
          if (H(x, y) != 0) base.emplace_back(ab.first * n + x, ab.second * n + y, H(x, y));
        }
      }
    }
    // Marquardt's damping: lambda times the normal matrix's own diagonal, so that it acts on
    // the anchor rows' scale (1e5 per m^2) as on the smoothness's (the dofs' shares).
    Eigen::VectorXd diagonal(N);
    for (int row = 0; row < N; ++row) diagonal[row] = 2.0 * s[row % n] + body_prior[row % n];
    for (const auto& [ab, H] : blocks) {
      if (ab.first == ab.second) diagonal.segment(ab.first * n, n) += H.diagonal();
    }
    bool accepted = false;
    for (int attempt = 0; attempt < 10 && !accepted; ++attempt) {
      std::vector<Eigen::Triplet<double>> triplets = base;
      for (int row = 0; row < N; ++row)
        triplets.emplace_back(row, row,
                              2.0 * s[row % n] + body_prior[row % n] + lambda * diagonal[row]);
      Eigen::SparseMatrix<double> A(N, N);
      A.setFromTriplets(triplets.begin(), triplets.end());
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
      if (solver.info() != Eigen::Success) {
        return Internal("drift correction: the window's normal equations could not be factored");
      }
      const Eigen::VectorXd step = solver.solve(-grad);
      if (solver.info() != Eigen::Success || !step.allFinite()) {
        return Internal("drift correction: the window's normal equations could not be solved");
      }
      std::vector<Eigen::VectorXd> c_new(m), q_new(m);
      double change = 0;
      for (int i = 0; i < m; ++i) {
        q_new[i] = sk.Clamp(window[i].q + c[i] + step.segment(i * n, n));
        c_new[i] = q_new[i] - window[i].q;
        change = std::max(change, (c_new[i] - c[i]).cwiseAbs().maxCoeff());
      }
      const std::vector<FrameVertices> fv_old = fv;
      pose_all(q_new);
      const double cost_new = smooth_cost(c_new) + anchor_cost();
      if (cost_new <= cost) {
        accepted = true;
        c = std::move(c_new);
        result.q = std::move(q_new);
        cost = cost_new;
        lambda = std::max(1e-9, lambda / 2);
        result.iterations = it + 1;
        if (change <= options.tolerance) it = options.iterations;  // converged
      } else {
        fv = fv_old;
        lambda *= 8;
      }
    }
    if (!accepted) break;  // no step lowers the cost: at its minimum to working precision
  }
  // The body's shift from the ramp: a solve that holds a foot by moving the rest of the body is
  // replaced by the ramp.
  for (int i = 0; i < m && !result.ramp; ++i) {
    const KinematicState solved = ForwardKinematics(sk, result.q[i]);
    const KinematicState ramped = ForwardKinematics(sk, ramp[i]);
    for (int j = 0; j < sk.num_joints(); ++j) {
      if (leg[j]) continue;
      if ((solved.JointPosition(j) - ramped.JointPosition(j)).norm() > options.max_body_shift) {
        result.q = ramp;
        result.ramp = true;
        pose_all(result.q);
        break;
      }
    }
  }
  for (const Row& row : rows) {
    const double r = std::abs(residual(row));
    if (row.place) {
      continue;
    } else if (row.slide) {
      result.max_slide = std::max(result.max_slide, r);
    } else {
      result.max_anchor_residual = std::max(result.max_anchor_residual, r);
    }
  }
  return result;
}

}  // namespace mocap
