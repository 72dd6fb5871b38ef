#include "model/retarget.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"

namespace mocap {

namespace {

constexpr double kOrientationLever = 0.1;  // metres: an orientation error of 1 rad weighs 0.1 m

// ---------------------------------------------------------------------------------------------
// Points of the two skeletons.

// A point of the source: a joint or the End Site of a joint.
struct SourcePoint {
  int joint = -1;
  bool end_site = false;
};

// A point of the target: a joint (local = 0) or a site (local = its offset), carried by `joint`.
struct TargetPoint {
  int joint = -1;
  int site = -1;  // -1 for a joint
  Vec3 local = Vec3::Zero();
};

bool ResolveSource(const BvhMotion& source, const std::string& name, SourcePoint* point) {
  const int j = source.Find(name);
  if (j >= 0) {
    *point = {j, false};
    return true;
  }
  const std::string suffix = "_end";
  if (name.size() > suffix.size() &&
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
    const int e = source.Find(name.substr(0, name.size() - suffix.size()));
    if (e >= 0 && source.joints[e].has_end_site) {
      *point = {e, true};
      return true;
    }
  }
  return false;
}

bool ResolveTarget(const Skeleton& target, const std::string& name, TargetPoint* point) {
  const int j = target.Find(name);
  if (j >= 0) {
    *point = {j, -1, Vec3::Zero()};
    return true;
  }
  const int s = target.FindSite(name);
  if (s >= 0) {
    *point = {target.sites()[s].joint, s, target.sites()[s].offset};
    return true;
  }
  return false;
}

Vec3 TargetRestPosition(const Skeleton& target, const TargetPoint& p) {
  return target.RestPosition(p.joint) + p.local;
}

// Sum of bone lengths from `ancestor` down to `joint`, or -1 if `ancestor` is not above it.
double TargetChainLength(const Skeleton& sk, int ancestor, int joint) {
  double length = 0.0;
  for (int j = joint; j >= 0; j = sk.joint(j).parent) {
    if (j == ancestor) return length;
    length += sk.joint(j).offset.norm();
  }
  return -1.0;
}

double SourceChainLength(const BvhMotion& m, int ancestor, int joint) {
  double length = 0.0;
  for (int j = joint; j >= 0; j = m.joints[j].parent) {
    if (j == ancestor) return length;
    length += m.joints[j].offset.norm();
  }
  return -1.0;
}

// ---------------------------------------------------------------------------------------------
// The least-squares problem of one frame.

struct TermPoint {
  int joint;
  Vec3 local;    // in the joint's frame
  double coeff;  // the term's vector is sum coeff * world point
};

enum class TermKind { kAnchor, kFoot, kSegment, kOrientation, kFloor, kAboveFloor };

struct Term {
  TermKind kind;
  std::vector<TermPoint> points;
  double weight;
  // Set up per kind (see build_goals in RetargetBvh).
  int node = -1;           // the mapped point the term is about
  int parent_node = -1;    // segments: the nearest mapped ancestor
  int axis = 0;            // orientation: which frame axis
  int side = -1;           // floor: which foot
  bool direction = false;  // segments: copy the source's direction (else turn the rest vector)
  Vec3 rest_vector = Vec3::Zero();         // segments: target rest p_n - p_m
  Mat3 rest_alignment = Mat3::Identity();  // orientation: Q
  std::vector<double> rest_heights;        // floor: each point's rest height (m)
};

// Index of the floor term's point lowest above its rest height at a kinematic state.
int LowestPoint(const Term& t, const KinematicState& st) {
  int best = 0;
  double low = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < t.points.size(); ++i) {
    const TermPoint& p = t.points[i];
    const double h = (st.world_from_joint[p.joint] * p.local).z() - t.rest_heights[i];
    if (h < low) {
      low = h;
      best = static_cast<int>(i);
    }
  }
  return best;
}

// The term's value at a kinematic state: sum coeff * p; for a floor term (0, 0, h), h the
// height of its point `chosen` above that point's rest height; for an above-floor term
// (0, 0, min(h, 0)) of its one point, which only a point below its rest height feels.
Vec3 TermValue(const Term& t, const KinematicState& st, int chosen = 0) {
  if (t.kind == TermKind::kFloor || t.kind == TermKind::kAboveFloor) {
    const TermPoint& p = t.points[chosen];
    const double h = (st.world_from_joint[p.joint] * p.local).z() - t.rest_heights[chosen];
    return Vec3(0, 0, t.kind == TermKind::kFloor ? h : std::min(h, 0.0));
  }
  Vec3 v = Vec3::Zero();
  for (const TermPoint& p : t.points) v += p.coeff * (st.world_from_joint[p.joint] * p.local);
  return v;
}

// One frame's least squares over the pose q (the dofs marked active):
//   E(q) = sum_k (scale_k * weight_k)^2 |value_k(q) - goal_k|^2 + temporal^2 |q - previous|^2,
// value_k = sum_i coeff_i * p_i(q) for points p_i carried by joints (TermValue), whose Jacobian
// is sum_i coeff_i * PointJacobian(p_i); a floor term keeps only the height row of its chosen
// point's, an above-floor term that row only while the point is below its rest height.
class FrameProblem {
 public:
  FrameProblem(const Skeleton& sk, const std::vector<Term>& terms, const RetargetOptions& o)
      : sk_(sk), terms_(terms), options_(o), lower_(sk.LowerBounds()), upper_(sk.UpperBounds()) {
    active_.assign(sk.num_dofs(), true);
    goals_.assign(terms.size(), Vec3::Zero());
    scales_.assign(terms.size(), 1.0);
    chosen_.assign(terms.size(), 0);
  }

  std::vector<Vec3>& goals() { return goals_; }
  std::vector<double>& scales() { return scales_; }
  // Per term: which of a floor term's points it holds.
  std::vector<int>& chosen() { return chosen_; }
  std::vector<bool>& active() { return active_; }
  void set_previous(const Eigen::VectorXd& q) { previous_ = q; }
  void set_temporal_weight(double w) { temporal_ = w; }

  double Cost(const Eigen::VectorXd& q) const {
    const KinematicState st = ForwardKinematics(sk_, q);
    double c = 0.0;
    for (size_t k = 0; k < terms_.size(); ++k) {
      const double w = terms_[k].weight * scales_[k];
      if (w <= 0.0) continue;
      c += w * w * (TermValue(terms_[k], st, chosen_[k]) - goals_[k]).squaredNorm();
    }
    if (temporal_ > 0.0 && previous_.size() == q.size()) {
      c += temporal_ * temporal_ * (q - previous_).squaredNorm();
    }
    return c;
  }

  // Mean distance of the position terms (anchor, ankles, segments) to their goals.
  double MeanPositionError(const Eigen::VectorXd& q) const {
    const KinematicState st = ForwardKinematics(sk_, q);
    double sum = 0.0;
    int n = 0;
    for (size_t k = 0; k < terms_.size(); ++k) {
      const TermKind kind = terms_[k].kind;
      if (kind == TermKind::kOrientation || kind == TermKind::kFloor ||
          kind == TermKind::kAboveFloor) {
        continue;
      }
      sum += (TermValue(terms_[k], st) - goals_[k]).norm();
      ++n;
    }
    return n > 0 ? sum / n : 0.0;
  }

  // Levenberg–Marquardt from q, projecting onto the joint limits; returns iterations used.
  int Solve(Eigen::VectorXd* q, int max_iterations, RetargetTermination* termination) const {
    const int n = sk_.num_dofs();
    double lambda = options_.initial_damping;
    double cost = Cost(*q);
    const int m = 3 * static_cast<int>(terms_.size());
    Eigen::MatrixXd J(m, n);
    Eigen::VectorXd r(m);
    Eigen::MatrixXd H(n, n);
    Eigen::VectorXd g(n);
    *termination = RetargetTermination::kMaxIterations;
    int it = 0;
    for (; it < max_iterations; ++it) {
      // The stacked residuals r and Jacobian J (3 rows a term), then H = J^T J, g = J^T r.
      J.setZero();
      r.setZero();
      const KinematicState st = ForwardKinematics(sk_, *q);
      for (size_t k = 0; k < terms_.size(); ++k) {
        const Term& t = terms_[k];
        const double w = t.weight * scales_[k];
        if (w <= 0.0) continue;
        auto J3 = J.middleRows<3>(3 * static_cast<int>(k));
        r.segment<3>(3 * static_cast<int>(k)) = w * (TermValue(t, st, chosen_[k]) - goals_[k]);
        if (t.kind == TermKind::kFloor || t.kind == TermKind::kAboveFloor) {
          // Only the height counts; an above-floor term has no gradient above its rest height.
          if (t.kind == TermKind::kFloor || r[3 * static_cast<int>(k) + 2] < 0.0) {
            const TermPoint& p = t.points[chosen_[k]];
            AccumulatePointJacobian(sk_, st, p.joint, st.world_from_joint[p.joint] * p.local, w,
                                    J3);
            J3.row(0).setZero();
            J3.row(1).setZero();
          }
        } else {
          for (const TermPoint& p : t.points) {
            AccumulatePointJacobian(sk_, st, p.joint, st.world_from_joint[p.joint] * p.local,
                                    w * p.coeff, J3);
          }
        }
      }
      H.setZero();
      H.selfadjointView<Eigen::Lower>().rankUpdate(J.transpose());
      H.triangularView<Eigen::StrictlyUpper>() = H.transpose();
      g.noalias() = J.transpose() * r;
      if (temporal_ > 0.0 && previous_.size() == n) {
        H.diagonal().array() += temporal_ * temporal_;
        g += temporal_ * temporal_ * (*q - previous_);
      }
      // Dofs held at a limit by a gradient pushing outwards stay out of this step (a projected
      // Gauss-Newton step on the free dofs), so the clamped step still descends.
      std::vector<bool> fixed(n, false);
      for (int d = 0; d < n; ++d) {
        fixed[d] = !active_[d] || ((*q)[d] <= lower_[d] + 1e-12 && g[d] > 0.0) ||
                   ((*q)[d] >= upper_[d] - 1e-12 && g[d] < 0.0);
      }
      for (int d = 0; d < n; ++d) {
        if (!fixed[d]) continue;
        H.row(d).setZero();
        H.col(d).setZero();
        H(d, d) = 1.0;
        g[d] = 0.0;
      }
      bool accepted = false;
      double new_cost = cost;
      Eigen::VectorXd q_new;
      for (int attempt = 0; attempt < 12 && !accepted; ++attempt) {
        Eigen::MatrixXd A = H;
        A.diagonal() += lambda * H.diagonal() + Eigen::VectorXd::Constant(n, 1e-12);
        const Eigen::VectorXd delta = -A.ldlt().solve(g);
        if (!delta.allFinite()) {
          lambda *= 10.0;
          continue;
        }
        q_new = (*q + delta).cwiseMax(lower_).cwiseMin(upper_);
        new_cost = Cost(q_new);
        if (new_cost < cost) {
          accepted = true;
          lambda = std::max(lambda / 3.0, 1e-12);
        } else {
          lambda *= 4.0;
        }
      }
      if (!accepted) {
        *termination = RetargetTermination::kConverged;
        break;
      }
      const double decrease = cost - new_cost;
      *q = q_new;
      cost = new_cost;
      if (decrease <= options_.tolerance * std::max(cost, 1e-300) || cost < 1e-24) {
        *termination = RetargetTermination::kConverged;
        ++it;
        break;
      }
    }
    return it;
  }

 private:
  const Skeleton& sk_;
  const std::vector<Term>& terms_;
  const RetargetOptions& options_;
  Eigen::VectorXd lower_, upper_;
  std::vector<Vec3> goals_;
  std::vector<double> scales_;
  std::vector<int> chosen_;
  std::vector<bool> active_;
  Eigen::VectorXd previous_;
  double temporal_ = 0.0;
};

// Percentile p (0..100) of values, by linear interpolation between order statistics.
double Percentile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double x = std::clamp(p / 100.0, 0.0, 1.0) * static_cast<double>(values.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(x));
  const size_t k = std::min(i + 1, values.size() - 1);
  return values[i] + (x - static_cast<double>(i)) * (values[k] - values[i]);
}

// The floor under the stance-phase foot points, z = height + slope . (x, y): least squares over
// the samples, a slope fitted only along horizontal directions in which the samples spread by
// at least `min_spread` (a standing actor gives no slope), refitted once without the samples
// off by more than 3 robust standard deviations. A slope above 2 degrees is no capture floor's
// and is dropped (the floor is then level at the samples' mean height).
struct FloorFit {
  double height = 0.0;  // at x = y = 0
  Eigen::Vector2d slope = Eigen::Vector2d::Zero();
};

FloorFit FitFloor(const std::vector<Vec3>& samples, double min_spread, bool fit_slope) {
  std::vector<bool> use(samples.size(), true);
  FloorFit fit;
  for (int round = 0; round < 2; ++round) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    int n = 0;
    for (size_t i = 0; i < samples.size(); ++i) {
      if (!use[i]) continue;
      mean += samples[i].head<2>();
      ++n;
    }
    if (n == 0) break;
    mean /= n;
    Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
    for (size_t i = 0; i < samples.size(); ++i) {
      if (!use[i]) continue;
      const Eigen::Vector2d d = samples[i].head<2>() - mean;
      cov += d * d.transpose() / n;
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
    std::vector<Eigen::Vector2d> dirs;
    for (int k = 0; k < 2; ++k) {
      if (fit_slope && std::sqrt(std::max(eig.eigenvalues()[k], 0.0)) >= min_spread) {
        dirs.push_back(eig.eigenvectors().col(k));
      }
    }
    const int m = 1 + static_cast<int>(dirs.size());
    Eigen::MatrixXd M = Eigen::MatrixXd::Zero(m, m);
    Eigen::VectorXd b = Eigen::VectorXd::Zero(m);
    for (size_t i = 0; i < samples.size(); ++i) {
      if (!use[i]) continue;
      Eigen::VectorXd row(m);
      row[0] = 1.0;
      for (size_t k = 0; k < dirs.size(); ++k) {
        row[1 + k] = dirs[k].dot(samples[i].head<2>() - mean);
      }
      M += row * row.transpose();
      b += row * samples[i].z();
    }
    const Eigen::VectorXd x = M.ldlt().solve(b);
    Eigen::Vector2d slope = Eigen::Vector2d::Zero();
    for (size_t k = 0; k < dirs.size(); ++k) slope += x[1 + k] * dirs[k];
    double mean_z = x[0];
    if (slope.norm() > std::tan(Deg(2.0))) {
      slope.setZero();
      mean_z = b[0] / M(0, 0);
    }
    fit.slope = slope;
    fit.height = mean_z - slope.dot(mean);
    // Robust spread of the residuals, then drop the outliers for the second round.
    std::vector<double> res;
    for (size_t i = 0; i < samples.size(); ++i) {
      if (use[i]) {
        res.push_back(std::abs(samples[i].z() - fit.height - fit.slope.dot(samples[i].head<2>())));
      }
    }
    const double sigma = 1.4826 * Percentile(res, 50.0);
    for (size_t i = 0; i < samples.size(); ++i) {
      const double r = std::abs(samples[i].z() - fit.height - fit.slope.dot(samples[i].head<2>()));
      use[i] = r <= 3.0 * sigma + 1e-12;
    }
  }
  return fit;
}

// ---------------------------------------------------------------------------------------------
// Built-in maps.

struct SideNames {
  const char* clavicle;
  const char* shoulder;
  const char* elbow;
  const char* wrist;
  const char* hand_tip;
  const char* hip;
  const char* knee;
  const char* ankle;
  const char* toe;  // may be null
  const char* toe_tip;
};

struct Naming {
  const char* pelvis;
  const char* spine;
  const char* chest;
  const char* neck;
  const char* head;
  const char* head_top;  // may be null
  SideNames left, right;
};

// The CMU skeleton (lowerback, upperback, thorax, lowerneck, upperneck, head, clavicle, humerus,
// radius, wrist, hand, femur, tibia, foot, toes) under its three conversions. The canonical neck
// (base of the neck, just above the shoulders) is the joint at the top of CMU's lower neck, the
// canonical head the skull base (CMU's Head joint); the hand tips are the End Sites of the index
// (MotionBuilder), finger (3dsMax) or middle finger (DAZ) chain.
const Naming kMotionBuilder = {
    "Hips",
    "Spine",
    "Spine1",
    "Neck1",
    "Head",
    "Head_end",
    {"LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandIndex1_end", "LeftUpLeg",
     "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_end"},
    {"RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandIndex1_end", "RightUpLeg",
     "RightLeg", "RightFoot", "RightToeBase", "RightToeBase_end"}};
const Naming k3dsMax = {"Hips",
                        "Chest",
                        "Chest2",
                        "Neck",
                        "Head",
                        "Head_end",
                        {"LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "LFingers_end",
                         "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "LeftToe_end"},
                        {"RightCollar", "RightShoulder", "RightElbow", "RightWrist", "RFingers_end",
                         "RightHip", "RightKnee", "RightAnkle", "RightToe", "RightToe_end"}};
// DAZ/Second Life: no toe joint, and the head's End Sites are the eyes'.
const Naming kDaz = {"hip",
                     "abdomen",
                     "chest",
                     "neck",
                     "head",
                     nullptr,
                     {"lCollar", "lShldr", "lForeArm", "lHand", "lMid2_end", "lThigh", "lShin",
                      "lFoot", nullptr, "lFoot_end"},
                     {"rCollar", "rShldr", "rForeArm", "rHand", "rMid2_end", "rThigh", "rShin",
                      "rFoot", nullptr, "rFoot_end"}};

const Naming* NamingTable(BvhNaming naming) {
  switch (naming) {
    case BvhNaming::kMotionBuilder:
      return &kMotionBuilder;
    case BvhNaming::k3dsMax:
      return &k3dsMax;
    case BvhNaming::kDaz:
      return &kDaz;
    case BvhNaming::kUnknown:
      return nullptr;
  }
  return nullptr;
}

}  // namespace

const char* BvhNamingName(BvhNaming naming) {
  switch (naming) {
    case BvhNaming::kMotionBuilder:
      return "MotionBuilder";
    case BvhNaming::k3dsMax:
      return "3dsMax";
    case BvhNaming::kDaz:
      return "DAZ";
    case BvhNaming::kUnknown:
      return "unknown";
  }
  return "?";
}

BvhJointMap BuiltInJointMap(BvhNaming naming) {
  BvhJointMap map;
  const Naming* n = NamingTable(naming);
  if (!n) return map;
  auto add = [&](const std::string& target, const char* source) {
    if (source) map[target] = source;
  };
  add("pelvis", n->pelvis);
  add("spine", n->spine);
  add("chest", n->chest);
  add("neck", n->neck);
  add("head", n->head);
  add("head_top", n->head_top);
  for (int side = 0; side < 2; ++side) {
    const SideNames& s = side == 0 ? n->left : n->right;
    const std::string p = side == 0 ? "left_" : "right_";
    add(p + "clavicle", s.clavicle);
    add(p + "shoulder", s.shoulder);
    add(p + "elbow", s.elbow);
    add(p + "wrist", s.wrist);
    add(p + "hand_tip", s.hand_tip);
    add(p + "hip", s.hip);
    add(p + "knee", s.knee);
    add(p + "ankle", s.ankle);
    add(p + "toe", s.toe);
    add(p + "toe_tip", s.toe_tip);
  }
  return map;
}

BvhNaming DetectBvhNaming(const BvhMotion& source) {
  BvhNaming best = BvhNaming::kUnknown;
  size_t best_size = 0;
  for (BvhNaming naming : {BvhNaming::kMotionBuilder, BvhNaming::k3dsMax, BvhNaming::kDaz}) {
    const BvhJointMap map = BuiltInJointMap(naming);
    bool all = true;
    for (const auto& [target, name] : map) {
      SourcePoint p;
      if (!ResolveSource(source, name, &p)) {
        all = false;
        break;
      }
    }
    if (all && map.size() > best_size) {
      best = naming;
      best_size = map.size();
    }
  }
  return best;
}

BvhJointMap IdenticalNameMap(const Skeleton& target, const BvhMotion& source) {
  BvhJointMap map;
  SourcePoint p;
  for (const Joint& j : target.joints()) {
    if (source.Find(j.name) >= 0) map[j.name] = j.name;
  }
  for (const Site& s : target.sites()) {
    if (target.Find(s.name) < 0 && ResolveSource(source, s.name, &p)) map[s.name] = s.name;
  }
  return map;
}

Result<BvhJointMap> ParseJointMapJson(const std::string& text, const std::string& source_name) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return InvalidArgument(source_name + ": not valid JSON");
  if (!j.is_object()) {
    return InvalidArgument(source_name +
                           ": expected an object of target joint -> source joint names");
  }
  BvhJointMap map;
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (!it.value().is_string()) {
      return InvalidArgument(source_name + ": \"" + it.key() +
                             "\": expected a source joint name (a string)");
    }
    const std::string value = it.value().get<std::string>();
    if (value.empty() || it.key().empty()) {
      return InvalidArgument(source_name + ": \"" + it.key() + "\": empty joint name");
    }
    map[it.key()] = value;
  }
  if (map.empty()) return InvalidArgument(source_name + ": the joint map is empty");
  return map;
}

Result<BvhJointMap> ReadJointMapJson(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path.string() + ": cannot open the joint map");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ParseJointMapJson(ss.str(), path.string());
}

Status CheckJointMap(const BvhJointMap& map, const Skeleton& target, const BvhMotion& source,
                     const std::string& map_name) {
  for (const auto& [t, s] : map) {
    TargetPoint tp;
    SourcePoint sp;
    if (!ResolveTarget(target, t, &tp)) {
      return NotFound(map_name + ": target joint '" + t +
                      "' is not a joint or site of the target skeleton");
    }
    if (!ResolveSource(source, s, &sp)) {
      return NotFound(map_name + ": source joint '" + s + "' (for target '" + t +
                      "') is not a joint or End Site (\"<joint>_end\") of the BVH motion");
    }
  }
  return Status::Ok();
}

Status RetargetOptions::Validate() const {
  auto bad = [](const std::string& what) { return InvalidArgument("retarget options: " + what); };
  if (!(scale >= 0.0) || !std::isfinite(scale)) return bad("scale must be >= 0 (0 = from legs)");
  if (max_iterations < 1 || first_frame_iterations < 1) return bad("iterations must be >= 1");
  if (!(initial_damping > 0.0) || !std::isfinite(initial_damping)) {
    return bad("initial_damping must be positive");
  }
  if (!(tolerance >= 0.0)) return bad("tolerance must be >= 0");
  if (!(restart_residual > 0.0)) return bad("restart_residual must be positive");
  for (double w : {anchor_weight, foot_weight, segment_weight, orientation_weight, temporal_weight,
                   contact_weight, foot_orientation_weight}) {
    if (!(w >= 0.0) || !std::isfinite(w)) return bad("weights must be finite and >= 0");
  }
  if (!(anchor_weight > 0.0)) return bad("anchor_weight must be positive");
  if (!(contact_speed > 0.0) || !std::isfinite(contact_speed)) {
    return bad("contact_speed must be positive");
  }
  if (!(floor_percentile >= 0.0 && floor_percentile <= 100.0)) {
    return bad("floor_percentile must be in [0, 100]");
  }
  for (const std::string& n : {hips[0], hips[1], ankles[0], ankles[1]}) {
    if (n.empty()) return bad("hip and ankle joint names must not be empty");
  }
  return Status::Ok();
}

Result<RetargetResult> RetargetBvh(const BvhMotion& source, const Skeleton& target,
                                   const RetargetOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(source.Validate().WithContext("retarget source"));
  MOCAP_RETURN_IF_ERROR(target.Validate().WithContext("retarget target"));
  RetargetResult result;
  result.fps = 1.0 / source.frame_time;
  result.naming = DetectBvhNaming(source);

  // The joint map.
  BvhJointMap map = options.joint_map;
  if (map.empty()) {
    bool canonical = true;
    for (const std::string& name : CanonicalJointNames()) canonical &= target.Find(name) >= 0;
    if (canonical) {
      if (result.naming == BvhNaming::kUnknown) {
        return InvalidArgument(
            "retarget: the source's joint names follow none of the built-in namings "
            "(MotionBuilder, 3dsMax, DAZ); give a joint map");
      }
      // Keep the entries this target and source have (a target may lack some sites).
      for (const auto& [t, s] : BuiltInJointMap(result.naming)) {
        TargetPoint tp;
        SourcePoint sp;
        if (ResolveTarget(target, t, &tp) && ResolveSource(source, s, &sp)) map[t] = s;
      }
    } else {
      map = IdenticalNameMap(target, source);
      if (map.size() < 2) {
        return InvalidArgument(
            "retarget: the target has neither the canonical joints nor the source's joint "
            "names; give a joint map");
      }
    }
  }
  MOCAP_RETURN_IF_ERROR(CheckJointMap(map, target, source, options.joint_map_name));
  result.joint_map = map;

  // Mapped points ("nodes") and their tree.
  struct Node {
    std::string name;
    TargetPoint t;
    SourcePoint s;
    int parent = -1;
    std::vector<int> children;
    int foot = -1;  // 0 or 1 for a point of the left or right foot (at or below the ankle)
  };
  std::vector<Node> nodes;
  std::vector<int> joint_node(target.num_joints(), -1);
  for (const auto& [t, s] : map) {
    Node n;
    n.name = t;
    ResolveTarget(target, t, &n.t);
    ResolveSource(source, s, &n.s);
    if (n.t.site < 0) joint_node[n.t.joint] = static_cast<int>(nodes.size());
    nodes.push_back(n);
  }
  for (size_t i = 0; i < nodes.size(); ++i) {
    Node& n = nodes[i];
    for (int j = n.t.site >= 0 ? n.t.joint : target.joint(n.t.joint).parent; j >= 0;
         j = target.joint(j).parent) {
      if (joint_node[j] >= 0) {
        n.parent = joint_node[j];
        break;
      }
    }
    if (n.parent >= 0) nodes[n.parent].children.push_back(static_cast<int>(i));
  }

  // Legs.
  const BvhJointMap naming_map = BuiltInJointMap(result.naming);
  auto leg_joint = [&](const std::string& name, int* node) -> Status {
    std::string n = name;
    if (target.Find(n) < 0) {
      const auto it = naming_map.find(name);
      if (it != naming_map.end() && target.Find(it->second) >= 0) n = it->second;
    }
    const int j = target.Find(n);
    if (j < 0) {
      return NotFound("retarget: leg joint '" + name +
                      "' is not in the target skeleton (set RetargetOptions::hips/ankles)");
    }
    if (joint_node[j] < 0) {
      return NotFound(options.joint_map_name + ": the leg joint '" + n +
                      "' of the target is not mapped to a source joint");
    }
    *node = joint_node[j];
    return Status::Ok();
  };
  int hip_node[2], ankle_node[2];
  double target_leg = 0.0, source_leg = 0.0;
  for (int side = 0; side < 2; ++side) {
    MOCAP_RETURN_IF_ERROR(leg_joint(options.hips[side], &hip_node[side]));
    MOCAP_RETURN_IF_ERROR(leg_joint(options.ankles[side], &ankle_node[side]));
    const Node& h = nodes[hip_node[side]];
    const Node& a = nodes[ankle_node[side]];
    const double lt = TargetChainLength(target, h.t.joint, a.t.joint);
    const double ls = SourceChainLength(source, h.s.joint, a.s.joint);
    if (!(lt > 0.0)) {
      return InvalidArgument("retarget: target joint '" + a.name + "' does not hang below '" +
                             h.name + "'");
    }
    if (!(ls > 0.0)) {
      return InvalidArgument("retarget: source joint '" + source.joints[a.s.joint].name +
                             "' does not hang below '" + source.joints[h.s.joint].name + "'");
    }
    target_leg += lt;
    source_leg += ls;
  }
  const double s = options.scale > 0.0 ? options.scale : target_leg / source_leg;
  result.scale = s;
  for (Node& n : nodes) {
    for (int side = 0; side < 2; ++side) {
      if (target.IsAncestorOrSelf(nodes[ankle_node[side]].t.joint, n.t.joint)) n.foot = side;
    }
  }

  // Source evaluation: world directions (axes changed, file units) of every frame's points.
  const Mat3 A = WorldFromBvhAxes(options.source_y_up);
  const int nf = source.num_frames();
  const int nn = static_cast<int>(nodes.size());
  std::vector<std::vector<Vec3>> src(nf, std::vector<Vec3>(nn));      // A * file position
  std::vector<std::vector<Mat3>> src_rot(nf, std::vector<Mat3>(nn));  // world_from_joint
  for (int f = 0; f < nf; ++f) {
    const std::vector<Eigen::Matrix4d> g = BvhGlobalTransforms(source, f);
    for (int i = 0; i < nn; ++i) {
      const Eigen::Matrix4d& m = g[nodes[i].s.joint];
      Vec3 p = m.block<3, 1>(0, 3);
      if (nodes[i].s.end_site) p += m.block<3, 3>(0, 0) * source.joints[nodes[i].s.joint].end_site;
      src[f][i] = A * p;
      src_rot[f][i] = A * m.block<3, 3>(0, 0) * A.transpose();
    }
  }
  // Rest positions of both.
  const Points3 src_rest_joints = BvhRestPositions(source);
  std::vector<Vec3> src_rest(nn), tgt_rest(nn);
  double target_sole = std::numeric_limits<double>::infinity();
  for (int i = 0; i < nn; ++i) {
    const SourcePoint& sp = nodes[i].s;
    Vec3 p = src_rest_joints.row(sp.joint).transpose();
    if (sp.end_site) p += source.joints[sp.joint].end_site;
    src_rest[i] = A * p;
    tgt_rest[i] = TargetRestPosition(target, nodes[i].t);
    if (nodes[i].foot >= 0) target_sole = std::min(target_sole, tgt_rest[i].z());
  }

  // Contact: each foot's lowest mapped point, planted while it moves horizontally slower than
  // contact_speed leg lengths per second (fully) to twice that (not at all) and is near the
  // floor. The floor is fitted to the fully planted samples or, without 20 of them, a low
  // percentile of the lowest foot point over all frames.
  const double leg = source_leg / 2.0;
  // Speeds over +-50 ms: mocap noise of a few millimetres a frame would otherwise be metres per
  // second at 120 frames per second.
  const int window = std::max(1, static_cast<int>(std::lround(0.05 / source.frame_time)));
  std::vector<std::array<int, 2>> lowest_node(nf, {-1, -1});
  std::vector<std::array<double, 2>> speed_weight(nf, {0.0, 0.0});
  std::vector<double> lowest(nf, std::numeric_limits<double>::infinity());
  std::vector<Vec3> planted;
  for (int f = 0; f < nf; ++f) {
    for (int side = 0; side < 2; ++side) {
      int low = -1;
      for (int i = 0; i < nn; ++i) {
        if (nodes[i].foot == side && (low < 0 || src[f][i].z() < src[f][low].z())) low = i;
      }
      lowest_node[f][side] = low;
      if (low < 0) continue;
      lowest[f] = std::min(lowest[f], src[f][low].z());
      if (nf < 2) continue;
      const int a = std::max(f - window, 0), b = std::min(f + window, nf - 1);
      const double speed =
          (src[b][low] - src[a][low]).head<2>().norm() / ((b - a) * source.frame_time) / leg;
      speed_weight[f][side] =
          std::clamp(2.0 - speed / options.contact_speed, 0.0, 1.0);  // 1 below, 0 above twice
      if (speed_weight[f][side] >= 1.0) planted.push_back(src[f][low]);
    }
  }
  FloorFit floor;
  if (planted.size() >= 20) {
    floor = FitFloor(planted, 0.25 * leg, options.fit_floor_slope);
  } else if (nf > 0) {
    floor.height = Percentile(lowest, options.floor_percentile);
  }
  result.source_floor = floor.height;
  result.source_floor_slope = floor.slope;
  result.target_sole = target_sole;
  // Level the source on its floor: rotate the floor's normal onto +Z about the point of the
  // floor under the origin (a rotation about a horizontal axis: the heading is kept).
  const Mat3 level = Eigen::Quaterniond::FromTwoVectors(
                         Vec3(-floor.slope.x(), -floor.slope.y(), 1.0), Vec3::UnitZ())
                         .toRotationMatrix();
  for (int f = 0; f < nf; ++f) {
    for (int i = 0; i < nn; ++i) {
      src[f][i] = level * (src[f][i] - Vec3(0, 0, floor.height));
      src_rot[f][i] = level * src_rot[f][i];
    }
  }
  // Set below, from the planted frames.
  double ankle_lift = 0.0;
  auto to_target = [&](const Vec3& w) {
    return Vec3(s * w.x(), s * w.y(), s * w.z() + target_sole + ankle_lift);
  };
  // Contact weights: the speed weight times a height weight, 1 up to 0.08 leg lengths above
  // the floor and 0 from 0.16 (a foot held still in the air is not on the floor).
  std::vector<std::array<double, 2>> contact(nf, {0.0, 0.0});
  for (int f = 0; f < nf; ++f) {
    for (int side = 0; side < 2; ++side) {
      if (lowest_node[f][side] < 0) continue;
      const double h = src[f][lowest_node[f][side]].z() / leg;
      contact[f][side] = speed_weight[f][side] * std::clamp(2.0 - h / 0.08, 0.0, 1.0);
    }
  }
  // How high the ankle stands above the sole is anatomy too: CMU's ankle joints sit lower above
  // the floor, scaled, than MakeHuman's. The floor maps to the target's sole raised by the
  // target's rest ankle height above it less the source's planted ankle height (median over the
  // fully planted frames, scaled; the mean of the feet that have 5 or more), so that a planted
  // foot's ankle lands where the target's flat foot has it.
  {
    double sum = 0.0;
    int feet = 0;
    for (int side = 0; side < 2; ++side) {
      const int a = ankle_node[side];
      std::vector<double> heights;
      for (int f = 0; f < nf; ++f) {
        if (contact[f][side] >= 1.0) heights.push_back(src[f][a].z());
      }
      if (heights.size() < 5) continue;
      sum += (tgt_rest[a].z() - target_sole) - s * Percentile(heights, 50.0);
      ++feet;
    }
    if (feet > 0) ankle_lift = sum / feet;
    result.ankle_lift = ankle_lift;
  }

  // Terms.
  std::vector<Term> terms;
  {
    Term anchor;
    anchor.kind = TermKind::kAnchor;
    anchor.weight = options.anchor_weight;
    for (int side = 0; side < 2; ++side) {
      anchor.points.push_back({nodes[hip_node[side]].t.joint, Vec3::Zero(), 0.5});
    }
    terms.push_back(anchor);
  }
  const double tiny = 1e-6 * source_leg;
  // The ankles' segments (ankle to toe) are always turned: both rests stand flat on the floor,
  // but where the toe joint sits above the sole is anatomy (CMU's toe joint a little below the
  // ankle, MakeHuman's ball of the foot near the floor). Copying the source's direction would
  // stand the target on its heels with its toes raised.
  auto turned = [&](int node) {
    const Node& m = nodes[node];
    if (m.t.site >= 0) return false;
    if (node == ankle_node[0] || node == ankle_node[1]) return true;
    const std::string& name = target.joint(m.t.joint).name;
    return std::find(options.turned_segments.begin(), options.turned_segments.end(), name) !=
           options.turned_segments.end();
  };
  for (int i = 0; i < nn; ++i) {
    const Node& n = nodes[i];
    if (i == ankle_node[0] || i == ankle_node[1]) {
      Term t;
      t.kind = TermKind::kFoot;
      t.weight = options.foot_weight;
      t.node = i;
      t.points.push_back({n.t.joint, n.t.local, 1.0});
      terms.push_back(t);
    } else if (n.parent >= 0) {
      const Node& m = nodes[n.parent];
      Term t;
      t.kind = TermKind::kSegment;
      t.weight = options.segment_weight;
      t.node = i;
      t.parent_node = n.parent;
      t.points.push_back({n.t.joint, n.t.local, 1.0});
      t.points.push_back({m.t.joint, m.t.local, -1.0});
      t.rest_vector = tgt_rest[i] - tgt_rest[n.parent];
      t.direction = m.children.size() == 1 && (src_rest[i] - src_rest[n.parent]).norm() > tiny &&
                    !turned(n.parent);
      terms.push_back(t);
    }
  }
  for (int i = 0; i < nn; ++i) {
    const Node& n = nodes[i];
    // Ball and free joints, and the ankles' up axes: the others' rotations follow from their
    // parents and their own fewer axes, and matching them would pull against the positions. The
    // feet would otherwise roll: a toe direction the target cannot turn to (it has no axial
    // rotation below the hip) would be approached by rolling the foot onto its edge.
    const bool ankle = i == ankle_node[0] || i == ankle_node[1];
    if (n.t.site >= 0 || (!ankle && RotationCount(target.joint(n.t.joint).type) < 3)) continue;
    Mat3 q = Mat3::Identity();
    if (n.children.size() == 1 && !turned(i)) {
      const int c = n.children[0];
      const Vec3 vt = tgt_rest[c] - tgt_rest[i];
      const Vec3 vs = src_rest[c] - src_rest[i];
      if (vt.norm() > 1e-9 && vs.norm() > tiny) {
        q = Eigen::Quaterniond::FromTwoVectors(vt, vs).toRotationMatrix();
      }
    }
    for (int k = ankle ? 2 : 0; k < 3; ++k) {
      Term t;
      t.kind = TermKind::kOrientation;
      t.weight = ankle ? options.foot_orientation_weight : options.orientation_weight;
      t.node = i;
      t.axis = k;
      t.rest_alignment = q;
      t.points.push_back({n.t.joint, kOrientationLever * Vec3::Unit(k), 1.0});
      t.points.push_back({n.t.joint, Vec3::Zero(), -1.0});
      terms.push_back(t);
    }
  }

  // Floor contact: per foot, the lowest of its sole points (joints below the ankle, sites on
  // the ankle and below; the ankle itself if there are none) at its rest height.
  for (int side = 0; side < 2; ++side) {
    const int ankle = nodes[ankle_node[side]].t.joint;
    Term t;
    t.kind = TermKind::kFloor;
    t.weight = options.contact_weight;
    t.side = side;
    for (int j = 0; j < target.num_joints(); ++j) {
      if (j != ankle && target.IsAncestorOrSelf(ankle, j)) {
        t.points.push_back({j, Vec3::Zero(), 1.0});
        t.rest_heights.push_back(target.RestPosition(j).z());
      }
    }
    for (int k = 0; k < static_cast<int>(target.sites().size()); ++k) {
      const Site& site = target.sites()[k];
      if (target.IsAncestorOrSelf(ankle, site.joint)) {
        t.points.push_back({site.joint, site.offset, 1.0});
        t.rest_heights.push_back(target.SiteRestPosition(k).z());
      }
    }
    if (t.points.empty()) {
      t.points.push_back({ankle, Vec3::Zero(), 1.0});
      t.rest_heights.push_back(target.RestPosition(ankle).z());
    }
    // No sole point sinks below its rest height (in every frame, planted or not).
    for (size_t i = 0; i < t.points.size(); ++i) {
      Term above;
      above.kind = TermKind::kAboveFloor;
      above.weight = options.contact_weight;
      above.side = side;
      above.points = {t.points[i]};
      above.rest_heights = {t.rest_heights[i]};
      terms.push_back(above);
    }
    terms.push_back(t);
  }

  FrameProblem problem(target, terms, options);
  std::vector<Vec3>& goals = problem.goals();
  std::vector<double>& scales = problem.scales();
  auto build_goals = [&](int f) {
    for (size_t k = 0; k < terms.size(); ++k) {
      const Term& t = terms[k];
      switch (t.kind) {
        case TermKind::kAnchor:
          goals[k] = 0.5 * (to_target(src[f][hip_node[0]]) + to_target(src[f][hip_node[1]]));
          break;
        case TermKind::kFoot:
          goals[k] = to_target(src[f][t.node]);
          break;
        case TermKind::kSegment: {
          const Vec3 d = src[f][t.node] - src[f][t.parent_node];
          if (t.direction && d.norm() > tiny) {
            goals[k] = t.rest_vector.norm() * d.normalized();
          } else {
            goals[k] = src_rot[f][t.parent_node] * t.rest_vector;
          }
          break;
        }
        case TermKind::kOrientation:
          goals[k] = kOrientationLever * (src_rot[f][t.node] * t.rest_alignment).col(t.axis);
          break;
        case TermKind::kFloor:
          goals[k] = Vec3::Zero();
          scales[k] = 0.0;  // set by solve_frame
          break;
        case TermKind::kAboveFloor:
          goals[k] = Vec3::Zero();
          break;
      }
    }
  };

  // Solves frame f from q: first without the floor-contact terms, then, for planted feet, with
  // the foot's sole point that is lowest in the first pass's pose (which follows the source's
  // foot) held at its rest height. Choosing the point from that pose, not from the current one,
  // keeps a rolling foot from sticking to its heel. Returns the iterations used.
  auto solve_frame = [&](int f, Eigen::VectorXd* q, int max_iterations,
                         RetargetTermination* termination) {
    for (size_t k = 0; k < terms.size(); ++k) {
      if (terms[k].kind == TermKind::kFloor) scales[k] = 0.0;
    }
    int iterations = problem.Solve(q, max_iterations, termination);
    bool planted_foot = false;
    const KinematicState first_pass = ForwardKinematics(target, *q);
    for (size_t k = 0; k < terms.size(); ++k) {
      if (terms[k].kind != TermKind::kFloor) continue;
      scales[k] = contact[f][terms[k].side];
      problem.chosen()[k] = LowestPoint(terms[k], first_pass);
      planted_foot |= scales[k] * terms[k].weight > 0.0;
    }
    if (planted_foot) iterations += problem.Solve(q, max_iterations, termination);
    return iterations;
  };

  const int nd = target.num_dofs();
  const int root_rot = target.dof_offset(0) + 3;
  const Eigen::VectorXd lower = target.LowerBounds(), upper = target.UpperBounds();
  Eigen::VectorXd q = Eigen::VectorXd::Zero(nd);
  result.poses.reserve(nf);
  for (int f = 0; f < nf; ++f) {
    build_goals(f);
    RetargetTermination termination = RetargetTermination::kConverged;
    int iterations = 0;
    if (f == 0) {
      // The root's rotation from several starts (the actor may face any way), on the
      // orientation terms of the root's mapped point (left at zero if the root is unmapped).
      if (joint_node[0] >= 0) {
        std::vector<Term> root_terms;
        std::vector<Vec3> root_goals;
        for (size_t k = 0; k < terms.size(); ++k) {
          if (terms[k].kind == TermKind::kOrientation && terms[k].node == joint_node[0]) {
            root_terms.push_back(terms[k]);
            root_terms.back().weight = 1.0;
            root_goals.push_back(goals[k]);
          }
        }
        FrameProblem root_problem(target, root_terms, options);
        root_problem.goals() = root_goals;
        for (int d = 0; d < nd; ++d) root_problem.active()[d] = d >= root_rot && d < root_rot + 3;
        double best = std::numeric_limits<double>::infinity();
        const double seeds[] = {-kPi / 2, 0.0, kPi / 2, kPi};
        for (double a : seeds) {
          for (double b : seeds) {
            for (double c : seeds) {
              Eigen::VectorXd qs = Eigen::VectorXd::Zero(nd);
              qs.segment<3>(root_rot) << a, b, c;
              RetargetTermination unused;
              root_problem.Solve(&qs, 30, &unused);
              const double cost = root_problem.Cost(qs);
              if (cost < best - 1e-12) {
                best = cost;
                q = qs;
              }
            }
          }
        }
      }
      // Place the hips' midpoint on the anchor (the root's translations are world axes).
      const KinematicState st = ForwardKinematics(target, q);
      q.segment<3>(target.dof_offset(0)) += goals[0] - TermValue(terms[0], st);
      problem.set_previous(q);
      problem.set_temporal_weight(options.temporal_weight);
      iterations = solve_frame(f, &q, options.first_frame_iterations, &termination);
    } else {
      problem.set_previous(q);
      iterations = solve_frame(f, &q, options.max_iterations, &termination);
      // A frame the warm start fits badly may sit in a wrong basin (a foot turned over at a
      // joint limit, say): solve it again from the rest pose of the limbs under the same root,
      // and keep the better fit.
      if (problem.MeanPositionError(q) > options.restart_residual) {
        Eigen::VectorXd fresh = Eigen::VectorXd::Zero(nd);
        fresh.head(target.dof_count(0)) = q.head(target.dof_count(0));
        fresh = fresh.cwiseMax(lower).cwiseMin(upper);
        RetargetTermination fresh_termination;
        const int fresh_iterations =
            solve_frame(f, &fresh, options.first_frame_iterations, &fresh_termination);
        iterations += fresh_iterations;
        if (problem.MeanPositionError(fresh) < problem.MeanPositionError(q)) {
          q = fresh;
          termination = fresh_termination;
        }
      }
    }
    result.poses.push_back(q);
    result.residual.push_back(problem.MeanPositionError(q));
    result.iterations.push_back(iterations);
    result.termination.push_back(termination);
  }
  return result;
}

}  // namespace mocap
