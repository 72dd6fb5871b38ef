#include "recon/fit/pose_init.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <numeric>
#include <queue>
#include <string>
#include <unordered_map>
#include <utility>

#include <Eigen/Cholesky>

#include "model/kinematics.h"

namespace mocap {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// A library pose: dof name -> value (radians); everything else at the rest pose.
struct LibraryPose {
  const char* name;
  std::vector<std::pair<const char*, double>> values;
};

// Poses that people are commonly found in, for the canonical skeleton (its rest is an A pose).
// Sided values are given for the left and mirrored by MirrorPose where a pose comes both ways.
const std::vector<LibraryPose>& Library() {
  static const std::vector<LibraryPose> library = {
      {"a_pose", {}},
      {"arms_down", {{"left_shoulder.abduction", -0.65}, {"right_shoulder.abduction", -0.65}}},
      {"t_pose", {{"left_shoulder.abduction", 0.78}, {"right_shoulder.abduction", 0.78}}},
      {"arms_up", {{"left_shoulder.abduction", 2.0}, {"right_shoulder.abduction", 2.0}}},
      {"step_left",
       {{"left_hip.flexion", 0.45},
        {"left_knee.flexion", 0.15},
        {"right_hip.flexion", -0.3},
        {"right_knee.flexion", 0.35},
        {"left_shoulder.abduction", -0.55},
        {"right_shoulder.abduction", -0.55},
        {"left_shoulder.flexion", -0.35},
        {"right_shoulder.flexion", 0.35},
        {"left_elbow.flexion", 0.3},
        {"right_elbow.flexion", 0.3}}},
      {"step_right",
       {{"right_hip.flexion", 0.45},
        {"right_knee.flexion", 0.15},
        {"left_hip.flexion", -0.3},
        {"left_knee.flexion", 0.35},
        {"left_shoulder.abduction", -0.55},
        {"right_shoulder.abduction", -0.55},
        {"right_shoulder.flexion", -0.35},
        {"left_shoulder.flexion", 0.35},
        {"left_elbow.flexion", 0.3},
        {"right_elbow.flexion", 0.3}}},
      {"crouch",
       {{"left_hip.flexion", 1.1},
        {"right_hip.flexion", 1.1},
        {"left_knee.flexion", 1.6},
        {"right_knee.flexion", 1.6},
        {"left_ankle.dorsiflexion", 0.4},
        {"right_ankle.dorsiflexion", 0.4},
        {"spine.flexion", 0.3},
        {"left_shoulder.flexion", 0.6},
        {"right_shoulder.flexion", 0.6}}},
  };
  return library;
}

// Index of each dof by name.
std::unordered_map<std::string, int> DofIndex(const Skeleton& skeleton) {
  std::unordered_map<std::string, int> index;
  const std::vector<std::string> names = skeleton.DofNames();
  for (int i = 0; i < static_cast<int>(names.size()); ++i) index[names[i]] = i;
  return index;
}

Eigen::VectorXd ClampToLimits(const Skeleton& skeleton, Eigen::VectorXd q) {
  for (int j = 0; j < skeleton.num_joints(); ++j) {
    const Joint& joint = skeleton.joint(j);
    const int first_rotation = skeleton.dof_offset(j) + (joint.type == JointType::kFree ? 3 : 0);
    for (size_t k = 0; k < joint.axes.size(); ++k) {
      double& v = q[first_rotation + static_cast<int>(k)];
      v = std::clamp(v, joint.lower[k], joint.upper[k]);
    }
  }
  return q;
}

// Moves the root so that the posed surface's mean vertex stands above `centre` (x, y: the
// hull's mean vertex) with the body's lowest vertex at `floor_z`. (The pelvis joint lies behind
// the body's centre, by a distance that turns with the heading.)
void StandOn(const BodyModel& model, const Vec3& centre, double floor_z, Eigen::VectorXd* q) {
  (*q)[0] = 0;
  (*q)[1] = 0;
  (*q)[2] = 0;
  const Points3 v = model.PosedVertices(*q);
  const Vec3 mean = v.colwise().mean().transpose();
  (*q)[0] = centre.x() - mean.x();
  (*q)[1] = centre.y() - mean.y();
  (*q)[2] = floor_z - v.col(2).minCoeff();
}

struct Candidate {
  PoseHypothesis h;
  bool refined = false;
};

// Geodesic distances over the mesh's edges from `source` (Dijkstra); unreachable = infinity.
std::vector<double> GeodesicFrom(const TriMesh& mesh,
                                 const std::vector<std::vector<int>>& neighbours, int source) {
  std::vector<double> d(mesh.V.rows(), std::numeric_limits<double>::infinity());
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  d[source] = 0;
  queue.emplace(0.0, source);
  while (!queue.empty()) {
    const auto [dist, v] = queue.top();
    queue.pop();
    if (dist > d[v]) continue;
    for (const int u : neighbours[v]) {
      const double nd = dist + (mesh.V.row(u) - mesh.V.row(v)).norm();
      if (nd < d[u]) {
        d[u] = nd;
        queue.emplace(nd, u);
      }
    }
  }
  return d;
}

std::vector<std::vector<int>> VertexNeighbours(const TriMesh& mesh) {
  std::vector<std::vector<int>> n(mesh.V.rows());
  for (int f = 0; f < mesh.F.rows(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int a = mesh.F(f, k), b = mesh.F(f, (k + 1) % 3);
      n[a].push_back(b);
      n[b].push_back(a);
    }
  }
  for (auto& list : n) {
    std::sort(list.begin(), list.end());
    list.erase(std::unique(list.begin(), list.end()), list.end());
  }
  return n;
}

// Damped least squares on the positions of a few points of the skeleton (joints or sites),
// from q0, with a mild pull towards q0 and the joint limits by clamping.
struct PointTarget {
  int joint = -1;  // the joint the point is attached to
  int site = -1;   // or a site (then joint is the site's joint)
  Vec3 target = Vec3::Zero();
  double weight = 1.0;
};

Eigen::VectorXd SolveIk(const Skeleton& skeleton, const Eigen::VectorXd& q0,
                        const std::vector<PointTarget>& targets, int iterations) {
  Eigen::VectorXd q = q0;
  const int n = skeleton.num_dofs();
  double lambda = 1e-2;
  auto residual = [&](const Eigen::VectorXd& pose, Eigen::MatrixXd* J) {
    const KinematicState state = ForwardKinematics(skeleton, pose);
    Eigen::VectorXd r(3 * targets.size());
    if (J != nullptr) J->setZero(3 * targets.size(), n);
    for (size_t t = 0; t < targets.size(); ++t) {
      const PointTarget& pt = targets[t];
      const Vec3 p =
          pt.site >= 0 ? SitePosition(skeleton, state, pt.site) : state.JointPosition(pt.joint);
      r.segment<3>(3 * t) = pt.weight * (p - pt.target);
      if (J != nullptr) {
        const Eigen::Matrix3Xd Jp = pt.site >= 0 ? SiteJacobian(skeleton, state, pt.site)
                                                 : PointJacobian(skeleton, state, pt.joint, p);
        J->middleRows<3>(3 * t) = pt.weight * Jp;
      }
    }
    return r;
  };
  constexpr double kPrior = 0.02;  // pull towards q0 (per rad), keeps unconstrained dofs still
  Eigen::MatrixXd J;
  for (int it = 0; it < iterations; ++it) {
    const Eigen::VectorXd r = residual(q, &J);
    const double cost = r.squaredNorm() + kPrior * kPrior * (q - q0).squaredNorm();
    Eigen::MatrixXd A = J.transpose() * J;
    A.diagonal().array() += kPrior * kPrior + lambda;
    const Eigen::VectorXd g = J.transpose() * r + kPrior * kPrior * (q - q0);
    const Eigen::VectorXd step = -A.ldlt().solve(g);
    const Eigen::VectorXd trial = ClampToLimits(skeleton, q + step);
    const Eigen::VectorXd rt = residual(trial, nullptr);
    const double trial_cost = rt.squaredNorm() + kPrior * kPrior * (trial - q0).squaredNorm();
    if (trial_cost < cost) {
      q = trial;
      lambda = std::max(1e-6, lambda * 0.3);
      if (cost - trial_cost < 1e-10) break;
    } else {
      lambda *= 10;
      if (lambda > 1e6) break;
    }
  }
  return q;
}

// One limb of the canonical skeleton for the limb search: the two swing dofs of its proximal
// ball joint, that joint's twist and the distal hinge, with the values tried (radians).
struct LimbDofs {
  int swing_a = -1, swing_b = -1, twist = -1, bend = -1;
  std::vector<double> a_values, b_values;  // swing grid
  // The distal hinge in the first stage besides its current value and straight: a limb folded
  // tight lies where neither of those puts it (a forearm raised to the chest while the upper
  // arm hangs). The arms' 140 degrees (and 140 among the second stage's bends): on the accuracy
  // benchmark, far template 131_01, whose subject crouches with the right elbow at 134-139
  // degrees, MPJPE 25.5 -> 22.5 mm, and over the 11 cases' 110 fit frames the mean joint error
  // 30.6 -> 30.1 mm (MakeHuman 131_01 rose 35.1 -> 36.8 mm, a fit frame more with an arm on
  // the wrong side of the body); 858 -> 1058 poses a search.
  std::vector<double> folded;
  std::vector<double> bends;   // distal hinge, second stage
  std::vector<double> twists;  // twist offsets from the current value, second stage
  bool arm = false;
};

std::vector<double> Degrees(std::initializer_list<double> degrees) {
  std::vector<double> r;
  for (const double d : degrees) r.push_back(d * kPi / 180.0);
  return r;
}

// The arms and legs whose dofs the skeleton has (a canonical skeleton has all four).
std::vector<LimbDofs> Limbs(const std::unordered_map<std::string, int>& dof) {
  std::vector<LimbDofs> limbs;
  auto find = [&](const std::string& name) {
    const auto it = dof.find(name);
    return it == dof.end() ? -1 : it->second;
  };
  for (const char* side : {"left_", "right_"}) {
    const std::string p = side;
    LimbDofs arm;
    arm.swing_a = find(p + "shoulder.abduction");
    arm.swing_b = find(p + "shoulder.flexion");
    arm.twist = find(p + "shoulder.twist");
    arm.bend = find(p + "elbow.flexion");
    arm.a_values = Degrees({-50, -30, -10, 10, 30, 50, 70, 90, 110, 130});
    arm.b_values = Degrees({-60, -30, 0, 30, 60, 90, 120, 150});
    arm.folded = Degrees({140});
    arm.bends = Degrees({0, 30, 60, 90, 120, 140});
    arm.twists = Degrees({-60, -30, 0, 30, 60});
    arm.arm = true;
    LimbDofs leg;
    leg.swing_a = find(p + "hip.flexion");
    leg.swing_b = find(p + "hip.abduction");
    leg.twist = find(p + "hip.twist");
    leg.bend = find(p + "knee.flexion");
    leg.a_values = Degrees({-30, -15, 0, 15, 30, 45, 60, 75, 90, 105, 120});
    leg.b_values = Degrees({-20, 0, 20, 40});
    leg.bends = Degrees({0, 25, 50, 75, 100, 125});
    leg.twists = Degrees({-30, 0, 30});
    for (const LimbDofs& l : {arm, leg}) {
      if (l.swing_a >= 0 && l.swing_b >= 0 && l.twist >= 0 && l.bend >= 0) limbs.push_back(l);
    }
  }
  return limbs;
}

// The search's cost of a pose: its silhouette cost at the search resolution.
class SearchCost {
 public:
  SearchCost(const BodyModel& model, const SilhouetteTarget& target)
      : model_(model), target_(target) {}
  double operator()(const Eigen::VectorXd& q) const {
    return ScoreMesh(target_, model_.PosedMesh(q)).cost;
  }

 private:
  const BodyModel& model_;
  const SilhouetteTarget& target_;
};

// The costs of many poses, in parallel.
std::vector<double> ScoreAll(const SearchCost& cost_of, const std::vector<Eigen::VectorXd>& poses,
                             int threads) {
  std::vector<double> cost(poses.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic)
  for (int i = 0; i < static_cast<int>(poses.size()); ++i) cost[i] = cost_of(poses[i]);
  return cost;
}

// The first stage's poses of a limb: q with each swing of the grid, the distal joint as it is,
// straight and folded; only swings more than `away` (radians) from q's in either dof when away
// > 0. `swings` (optional) gets each pose's swing.
std::vector<Eigen::VectorXd> SwingGrid(const Skeleton& sk, const LimbDofs& limb,
                                       const Eigen::VectorXd& q, double away,
                                       std::vector<std::pair<double, double>>* swings) {
  std::vector<double> bends = {q[limb.bend], 0.0};
  bends.insert(bends.end(), limb.folded.begin(), limb.folded.end());
  std::vector<Eigen::VectorXd> trials;
  for (const double a : limb.a_values) {
    for (const double b : limb.b_values) {
      if (away > 0 &&
          !(std::abs(a - q[limb.swing_a]) > away || std::abs(b - q[limb.swing_b]) > away)) {
        continue;
      }
      for (const double bend : bends) {
        Eigen::VectorXd t = q;
        t[limb.swing_a] = a;
        t[limb.swing_b] = b;
        t[limb.bend] = bend;
        trials.push_back(ClampToLimits(sk, t));
        if (swings != nullptr) swings->emplace_back(a, b);
      }
    }
  }
  return trials;
}

// A limb's grid pose in another place (kAlternativeApart in either swing dof) than the pose
// the search keeps, scoring within kNearTie of it, is a near tie: the unrefined grid, in steps
// of 20-30 degrees, leaves either pose well off its optimum and cannot tell the two places
// apart. SearchLimbs refines up to kMaxTies ties (of places apart from each other) as well, and
// takes one only if its refined cost is below the kept pose's by more than kTieWin:
// silhouettes alone are a weak judge between two places of a limb, and a marginal win is not
// worth the jump. On pose_init_test's arm fitted overhead, the arm down the side and the arm
// kept up scored 0.120 and 0.124 on the grid, and after a change of the hull below a
// micrometre 0.131 and 0.124; refined, 0.098-0.100 against 0.127. On 12 bodies and hulls near
// that test's, the arm came down in 2 without the ties and in 7 with them (10% instead of 25%:
// 5). On the accuracy benchmark, refining a tie and taking the lower cost however small its
// win made the MPJPEs' sum 278.2 -> 289.9 mm; as here, 277.8 mm (only MakeHuman 131_01
// changed: 36.7 -> 36.3 mm, its worst frame 63.0 -> 65.7 mm).
constexpr double kNearTie = 0.25;
constexpr double kTieWin = 0.10;
constexpr int kMaxTies = 3;
constexpr double kAlternativeApart = 40 * kPi / 180;

// The limb search (see pose_init.h): from q, of search-resolution cost *cost, the two sides'
// legs and then arms swapped (taken from the mirror image), then each limb in turn over its
// grid, holding the rest of the body. A change is kept when it lowers the cost by more than
// `margin`; *cost is updated and *scored counts the poses scored. `alternatives` (optional)
// gets the returned pose with one limb in a near-tie place (kNearTie above), for up to kMaxTies
// ties of the limbs that moved, the closest first.
Eigen::VectorXd SearchLimbsFrom(const BodyModel& model, const SearchCost& cost_of,
                                const std::vector<LimbDofs>& limbs, Eigen::VectorXd q,
                                double margin, int threads, double* cost, int* scored,
                                std::vector<Eigen::VectorXd>* alternatives = nullptr) {
  const Skeleton& sk = model.skeleton;
  auto take_best = [&](const std::vector<Eigen::VectorXd>& trials) {
    if (trials.empty()) return -1;
    const std::vector<double> c = ScoreAll(cost_of, trials, threads);
    *scored += static_cast<int>(trials.size());
    const int i = static_cast<int>(std::min_element(c.begin(), c.end()) - c.begin());
    if (!(c[i] < *cost - margin)) return -1;
    *cost = c[i];
    return i;
  };
  // The sides swapped: a leg raised on the wrong side, say, which no one limb's move mends.
  {
    const std::vector<std::string> names = sk.DofNames();
    const Eigen::VectorXd mirrored = MirrorPose(sk, q);
    std::vector<Eigen::VectorXd> trials;
    for (const auto& parts : {std::vector<std::string>{"hip.", "knee.", "ankle.", "toe."},
                              std::vector<std::string>{"shoulder.", "elbow.", "wrist."}}) {
      Eigen::VectorXd t = q;
      bool any = false;
      for (size_t d = 0; d < names.size(); ++d) {
        for (const std::string& part : parts) {
          for (const char* side : {"left_", "right_"}) {
            if (names[d].rfind(side + part, 0) == 0) {
              t[d] = mirrored[d];
              any = true;
            }
          }
        }
      }
      if (any) trials.push_back(ClampToLimits(sk, t));
    }
    const int i = take_best(trials);
    if (i >= 0) q = trials[i];
  }
  // The near ties so far: cost ratio to the kept pose, limb (index into limbs) and pose (of
  // whose entries only that limb's are taken).
  struct Tie {
    double gap;
    int limb;
    Eigen::VectorXd pose;
  };
  std::vector<Tie> ties;
  for (const LimbDofs& limb : limbs) {
    // Stage 1: the swing grid, with the distal joint as it is, straight and folded.
    std::vector<std::pair<double, double>> swings;
    const std::vector<Eigen::VectorXd> trials = SwingGrid(sk, limb, q, 0, &swings);
    const std::vector<double> c = ScoreAll(cost_of, trials, threads);
    *scored += static_cast<int>(trials.size());
    std::vector<int> order(trials.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int x, int y) { return c[x] < c[y]; });
    // Stage 2: the best few swings, with the distal joint bent and the limb twisted.
    constexpr int kSwings = 4;
    std::vector<std::pair<double, double>> kept;
    std::vector<Eigen::VectorXd> second;
    for (const int i : order) {
      if (static_cast<int>(kept.size()) == kSwings) break;
      if (std::find(kept.begin(), kept.end(), swings[i]) != kept.end()) continue;
      kept.push_back(swings[i]);
      second.push_back(trials[i]);  // the stage-1 pose itself
      for (const double bend : limb.bends) {
        for (const double twist : limb.twists) {
          Eigen::VectorXd t = trials[i];
          t[limb.bend] = bend;
          t[limb.twist] = q[limb.twist] + twist;
          second.push_back(ClampToLimits(sk, t));
        }
      }
    }
    const std::vector<double> c2 = ScoreAll(cost_of, second, threads);
    *scored += static_cast<int>(second.size());
    const int i =
        second.empty() ? -1 : static_cast<int>(std::min_element(c2.begin(), c2.end()) - c2.begin());
    if (i < 0 || !(c2[i] < *cost - margin)) continue;  // the limb stays
    // The limb moves: its near ties, the best poses of places apart from the kept one's and
    // from each other (kAlternativeApart in a swing dof), among the grid's and q's own, best
    // first.
    if (alternatives != nullptr) {
      auto apart = [&](const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
        return std::abs(a[limb.swing_a] - b[limb.swing_a]) > kAlternativeApart ||
               std::abs(a[limb.swing_b] - b[limb.swing_b]) > kAlternativeApart;
      };
      std::vector<std::pair<double, const Eigen::VectorXd*>> near;
      for (size_t t = 0; t < second.size(); ++t) {
        if (c2[t] <= c2[i] * (1 + kNearTie)) near.emplace_back(c2[t], &second[t]);
      }
      if (*cost <= c2[i] * (1 + kNearTie)) near.emplace_back(*cost, &q);
      std::stable_sort(near.begin(), near.end(),
                       [](const auto& x, const auto& y) { return x.first < y.first; });
      std::vector<const Eigen::VectorXd*> places = {&second[i]};
      for (const auto& [c, pose] : near) {
        bool new_place = true;
        for (const Eigen::VectorXd* p : places) new_place = new_place && apart(*pose, *p);
        if (!new_place) continue;
        places.push_back(pose);
        ties.push_back({c / std::max(c2[i], 1e-12), static_cast<int>(&limb - limbs.data()), *pose});
      }
    }
    q = second[i];
    *cost = c2[i];
  }
  if (alternatives != nullptr) {
    alternatives->clear();
    std::stable_sort(ties.begin(), ties.end(),
                     [](const Tie& x, const Tie& y) { return x.gap < y.gap; });
    for (const Tie& tie : ties) {
      if (static_cast<int>(alternatives->size()) == kMaxTies) break;
      const LimbDofs& limb = limbs[tie.limb];
      Eigen::VectorXd t = q;
      for (const int d : {limb.swing_a, limb.swing_b, limb.twist, limb.bend}) t[d] = tie.pose[d];
      alternatives->push_back(ClampToLimits(sk, t));
    }
  }
  return q;
}

// The arms' refined starts (see SearchLimbs in pose_init.h): from q, of cost *cost, each arm's
// stage-1 grid (the swings with the elbow as it is, straight and folded) scored, the best poses
// of up to `starts` swings away from q's (more than 25 degrees in either swing dof) and apart from
// each other (45 degrees) each refined briefly from its grid elbow and from the elbow half bent
// (70 degrees), and the refined pose of lowest cost kept if it beats *cost by more than
// `margin`. A grid pose is scored unrefined and q is a local optimum of the data, so a grid pose
// some degrees from a better place scores worse than q: on the MakeHuman 131_01 capture's fit
// frames 139 and 158, an arm fitted overhead scored 0.138 and 0.128 against every grid pose's
// 0.14 or more, and the arm down the side, refined, 0.126 and 0.122.
Eigen::VectorXd RefinedArmStarts(const BodyModel& model, const SearchCost& cost_of,
                                 const std::vector<LimbDofs>& limbs, const PoseFitData& fit,
                                 const PoseRefineOptions& refine, int starts, double margin,
                                 int threads, PoseRefiner* refiner, Eigen::VectorXd q, double* cost,
                                 int* scored, int* refined) {
  const Skeleton& sk = model.skeleton;
  PoseRefineOptions brief = refine;
  brief.outer_iterations = 2;
  brief.solver_iterations = 6;
  brief.final_search = false;
  brief.temporal_weight = 0;
  const double away = 25 * kPi / 180, apart = 45 * kPi / 180, half_bent = 70 * kPi / 180;
  for (const LimbDofs& limb : limbs) {
    if (!limb.arm) continue;
    const std::vector<Eigen::VectorXd> trials = SwingGrid(sk, limb, q, away, nullptr);
    const std::vector<double> c = ScoreAll(cost_of, trials, threads);
    *scored += static_cast<int>(trials.size());
    std::vector<int> order(trials.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int x, int y) { return c[x] < c[y]; });
    std::vector<std::pair<double, double>> picked;
    Eigen::VectorXd best;
    double best_cost = *cost - margin;
    for (const int i : order) {
      if (static_cast<int>(picked.size()) == starts) break;
      const double a = trials[i][limb.swing_a], b = trials[i][limb.swing_b];
      bool near = false;
      for (const auto& [pa, pb] : picked) {
        near = near || (std::abs(a - pa) <= apart && std::abs(b - pb) <= apart);
      }
      if (near) continue;
      picked.emplace_back(a, b);
      for (const double bend : {trials[i][limb.bend], half_bent}) {
        Eigen::VectorXd start = trials[i];
        start[limb.bend] = bend;
        auto r = refiner->Refine(ClampToLimits(sk, start), fit, brief);
        if (!r.ok()) continue;  // a start the solver refuses is no candidate
        ++*refined;
        const double rc = cost_of(r->q);
        ++*scored;
        if (rc < best_cost) {
          best_cost = rc;
          best = r->q;
        }
      }
    }
    if (best.size() > 0) {
      q = best;
      *cost = best_cost;
    }
  }
  return q;
}

}  // namespace

PoseInitOptions::PoseInitOptions() {
  brief.outer_iterations = 2;
  brief.solver_iterations = 6;
  // A briefly refined hypothesis is judged by its silhouette score, not by its residuals: no
  // correspondence search at its result (the same poses, one search less each).
  brief.final_search = false;
}

Status PoseInitOptions::Validate() const {
  if (headings < 1 || headings > 360) {
    return InvalidArgument("pose init: headings must be in [1, 360]");
  }
  if (refine_candidates < 1) return InvalidArgument("pose init: refine_candidates must be >= 1");
  if (final_candidates < 1) return InvalidArgument("pose init: final_candidates must be >= 1");
  if (!(finalist_cost_ratio >= 1 && std::isfinite(finalist_cost_ratio))) {
    return InvalidArgument("pose init: finalist_cost_ratio must be finite and >= 1");
  }
  if (!(duplicate_distance >= 0 && duplicate_distance < 1)) {
    return InvalidArgument("pose init: duplicate_distance must be in [0, 1) m");
  }
  if (!(extremity_radius > 0 && extremity_radius < 10)) {
    return InvalidArgument("pose init: extremity_radius must be in (0, 10) m");
  }
  if (threads < 0) return InvalidArgument("pose init: threads must be >= 0");
  if (!(limb_margin >= 0 && limb_margin < 1)) {
    return InvalidArgument("pose init: limb_margin must be in [0, 1)");
  }
  if (limb_refined_starts < 0) {
    return InvalidArgument("pose init: limb_refined_starts must be >= 0");
  }
  MOCAP_RETURN_IF_ERROR(brief.Validate().WithContext("pose init: brief refinement"));
  MOCAP_RETURN_IF_ERROR(full.Validate().WithContext("pose init: full refinement"));
  return Status::Ok();
}

Eigen::VectorXd MirrorPose(const Skeleton& skeleton, const Eigen::VectorXd& q) {
  Eigen::VectorXd m = q;
  const std::vector<std::string> names = skeleton.DofNames();
  const std::unordered_map<std::string, int> index = DofIndex(skeleton);
  for (int j = 0; j < skeleton.num_joints(); ++j) {
    const Joint& joint = skeleton.joint(j);
    const int first = skeleton.dof_offset(j);
    const bool left = joint.name.rfind("left_", 0) == 0;
    const bool right = joint.name.rfind("right_", 0) == 0;
    if (left || right) {
      const std::string other = (left ? "right_" : "left_") + joint.name.substr(left ? 5 : 6);
      for (int k = 0; k < skeleton.dof_count(j); ++k) {
        const std::string dof = names[first + k];
        const auto it = index.find(other + dof.substr(joint.name.size()));
        if (it != index.end()) m[first + k] = q[it->second];
      }
      continue;
    }
    // A joint on the midline: rotations about the lateral axis (X) keep their sign, those about
    // the other axes change it. The root keeps its translation and heading (the mirror plane
    // runs along the heading) and negates its roll.
    const int first_rotation = first + (joint.type == JointType::kFree ? 3 : 0);
    for (size_t k = 0; k < joint.axes.size(); ++k) {
      const Vec3& a = joint.axes[k];
      const bool lateral = std::abs(a.x()) > 0.99;
      const bool heading = joint.type == JointType::kFree && std::abs(a.z()) > 0.99;
      if (!lateral && !heading) m[first_rotation + static_cast<int>(k)] *= -1;
    }
  }
  return m;
}

std::vector<Vec3> HullExtremities(const TriMesh& hull, double radius) {
  std::vector<Vec3> out;
  if (hull.V.rows() < 4 || hull.F.rows() < 4) return out;
  const std::vector<std::vector<int>> neighbours = VertexNeighbours(hull);
  const Vec3 centroid = hull.V.colwise().mean().transpose();
  int source = 0;
  (hull.V.rowwise() - centroid.transpose()).rowwise().squaredNorm().minCoeff(&source);
  const std::vector<double> d = GeodesicFrom(hull, neighbours, source);
  // Candidates: maxima over their one-ring, farthest first.
  std::vector<int> candidates;
  for (int v = 0; v < hull.V.rows(); ++v) {
    if (!std::isfinite(d[v]) || d[v] < 0.3) continue;
    bool is_max = true;
    for (const int u : neighbours[v]) is_max = is_max && d[u] <= d[v];
    if (is_max) candidates.push_back(v);
  }
  std::sort(candidates.begin(), candidates.end(), [&](int a, int b) { return d[a] > d[b]; });
  // Bounded searches reuse one distance array, resetting only what they touched.
  std::vector<double> local(hull.V.rows(), std::numeric_limits<double>::infinity());
  std::vector<int> touched;
  using Item = std::pair<double, int>;
  for (const int v : candidates) {
    bool near_found = false;
    for (const Vec3& e : out) {
      near_found = near_found || (hull.V.row(v).transpose() - e).norm() < radius;
    }
    if (near_found) continue;
    // A maximum over the geodesic ball of the radius.
    bool is_max = true;
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
    local[v] = 0;
    touched.push_back(v);
    queue.emplace(0.0, v);
    while (!queue.empty() && is_max) {
      const auto [dist, a] = queue.top();
      queue.pop();
      if (dist > local[a]) continue;
      if (d[a] > d[v]) is_max = false;
      for (const int b : neighbours[a]) {
        const double nd = dist + (hull.V.row(b) - hull.V.row(a)).norm();
        if (nd <= radius && nd < local[b]) {
          if (!std::isfinite(local[b])) touched.push_back(b);
          local[b] = nd;
          queue.emplace(nd, b);
        }
      }
    }
    for (const int t : touched) local[t] = std::numeric_limits<double>::infinity();
    touched.clear();
    if (is_max) out.push_back(hull.V.row(v).transpose());
    if (out.size() >= 8) break;
  }
  return out;
}

PoseFitData MakePoseFitData(const TriMesh* hull, const RayCaster* hull_caster,
                            const SilhouetteTarget& target) {
  PoseFitData fit;
  fit.hull = hull;
  fit.hull_caster = hull_caster;
  for (int v = 0; v < target.num_views(); ++v) {
    fit.silhouettes.push_back({target.camera(v), target.BoundaryPixels(v)});
  }
  fit.geometry = PrepareFitGeometry(fit);
  return fit;
}

Result<PoseInitResult> InitialisePose(const BodyModel& model, const PoseInitData& data,
                                      const PoseInitOptions& options) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(model.Validate().WithContext("pose init: body model"));
  if (data.hull == nullptr || data.hull->V.rows() == 0) {
    return InvalidArgument("pose init: the frame has no hull");
  }
  if (data.hull_caster == nullptr) return InvalidArgument("pose init: the hull has no ray caster");
  if (data.target == nullptr || data.target->num_views() == 0) {
    return InvalidArgument("pose init: the frame has no silhouettes");
  }
  const Skeleton& skeleton = model.skeleton;
  if (skeleton.num_joints() == 0 || skeleton.joint(0).type != JointType::kFree) {
    return InvalidArgument("pose init: the body's root must be a free joint");
  }
  const std::unordered_map<std::string, int> dof = DofIndex(skeleton);
  const auto yaw_it = dof.find(skeleton.joint(0).name + ".yaw");
  const int yaw = yaw_it != dof.end() ? yaw_it->second : 3;

  PoseInitResult result;
  const TriMesh& hull = *data.hull;
  const Vec3 lo = hull.V.colwise().minCoeff().transpose();
  const Vec3 centre = hull.V.colwise().mean().transpose();
  const double floor_z = lo.z();

  const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
  // Hypotheses: the library at every heading, and inverse kinematics from the extremities.
  std::vector<Candidate> candidates;
  for (int h = 0; h < options.headings; ++h) {
    const double heading = 2 * kPi * h / options.headings;
    for (const LibraryPose& pose : Library()) {
      Eigen::VectorXd q = model.RestPose();
      bool complete = true;
      for (const auto& [name, value] : pose.values) {
        const auto it = dof.find(name);
        if (it == dof.end()) {
          complete = false;
          break;
        }
        q[it->second] = value;
      }
      if (!complete) continue;  // not a canonical skeleton: the library does not apply
      q[yaw] = heading;
      q = ClampToLimits(skeleton, q);
      StandOn(model, centre, floor_z, &q);
      Candidate c;
      c.h.source = std::string("library:") + pose.name;
      c.h.heading = heading;
      c.h.q = q;
      candidates.push_back(std::move(c));
    }
  }
  if (options.use_extremities) {
    result.extremities = HullExtremities(hull, options.extremity_radius);
    const int head_site = skeleton.FindSite("head_top");
    const int hand_site[2] = {skeleton.FindSite("left_hand_tip"),
                              skeleton.FindSite("right_hand_tip")};
    const int ankle[2] = {skeleton.Find("left_ankle"), skeleton.Find("right_ankle")};
    if (head_site >= 0 && hand_site[0] >= 0 && hand_site[1] >= 0 && ankle[0] >= 0 &&
        ankle[1] >= 0 && result.extremities.size() >= 3) {
      // ext: highest first; rank: each one's place in the extremities' order (farthest along
      // the surface from the centre first).
      std::vector<int> by_height(result.extremities.size());
      std::iota(by_height.begin(), by_height.end(), 0);
      std::sort(by_height.begin(), by_height.end(), [&](int a, int b) {
        return result.extremities[a].z() > result.extremities[b].z();
      });
      std::vector<Vec3> ext;
      std::vector<int> rank;
      for (const int i : by_height) {
        ext.push_back(result.extremities[i]);
        rank.push_back(i);
      }
      const double height = ext.front().z() - floor_z;
      const int toe_site[2] = {skeleton.FindSite("left_toe_tip"),
                               skeleton.FindSite("right_toe_tip")};
      const double ankle_height =
          skeleton.RestPosition(ankle[0]).z() - model.rest_mesh.V.col(2).minCoeff();
      // Labellings of the extremities (indices into ext, highest first). The head is the
      // highest, or the second highest when a raised hand is above it; the lowest of the rest
      // is a foot; the other foot is the next lowest, or one of the two after it (a knee
      // raised or a leg kicked puts a foot as high as a hand); the hands are the two of the
      // rest farthest along the surface from the centre (a shoulder or an elbow that sticks
      // out is nearer). Each labelling is solved at every heading.
      auto dof_of = [&](const std::string& name) {
        const auto it = dof.find(name);
        return it != dof.end() ? it->second : -1;
      };
      const int hip_flexion[2] = {dof_of("left_hip.flexion"), dof_of("right_hip.flexion")};
      const int knee_flexion[2] = {dof_of("left_knee.flexion"), dof_of("right_knee.flexion")};
      struct Labelling {
        int head = 0;
        std::vector<int> feet, hands;
      };
      std::vector<Labelling> labellings;
      const int m = static_cast<int>(ext.size());
      for (int head = 0; head < std::min(2, m); ++head) {
        if (head > 0 && ext[head].z() - floor_z < 0.6 * height) continue;
        std::vector<int> rest;  // lowest first
        for (int i = m - 1; i >= 0; --i) {
          if (i != head) rest.push_back(i);
        }
        if (rest.empty()) continue;
        for (int second = 1; second <= 3; ++second) {
          Labelling l;
          l.head = head;
          l.feet.push_back(rest[0]);
          if (second < static_cast<int>(rest.size())) {
            if (ext[rest[second]].z() - floor_z > 0.75 * height) continue;
            l.feet.push_back(rest[second]);
          } else if (second > 1) {
            continue;
          }
          std::vector<int> others;
          for (int k = 1; k < static_cast<int>(rest.size()); ++k) {
            if (k != second) others.push_back(rest[k]);
          }
          std::sort(others.begin(), others.end(), [&](int a, int b) { return rank[a] < rank[b]; });
          for (size_t k = 0; k < others.size() && k < 2; ++k) l.hands.push_back(others[k]);
          labellings.push_back(std::move(l));
        }
      }
      // The rest pose stood on the floor at each heading: the inverse kinematics' start.
      std::vector<Eigen::VectorXd> rest_at(options.headings);
      for (int h = 0; h < options.headings; ++h) {
        rest_at[h] = model.RestPose();
        rest_at[h][yaw] = 2 * kPi * h / options.headings;
        StandOn(model, centre, floor_z, &rest_at[h]);
      }
      // The solves, collected first and run in parallel: a candidate's start and targets.
      struct IkJob {
        size_t candidate = 0;
        Eigen::VectorXd q0;
        std::vector<PointTarget> targets;
      };
      std::vector<IkJob> jobs;
      for (size_t li = 0; li < labellings.size(); ++li) {
        const Labelling& l = labellings[li];
        for (int h = 0; h < options.headings; ++h) {
          const double heading = 2 * kPi * h / options.headings;
          // The subject's left at this heading (the rest pose's left is +X).
          const Vec3 left_axis(std::cos(heading), std::sin(heading), 0);
          const Eigen::VectorXd& q0 = rest_at[h];
          std::vector<PointTarget> targets;
          bool raised[2] = {false, false};
          PointTarget t;
          t.site = head_site;
          t.joint = skeleton.sites()[head_site].joint;
          t.target = ext[l.head];
          targets.push_back(t);
          // Two points go to the sides by which is further left; one point to the side it is
          // on, seen from the hull's centre.
          auto assign = [&](const std::vector<int>& points, auto&& make) {
            if (points.size() == 2) {
              const Vec3& a = ext[points[0]];
              const Vec3& b = ext[points[1]];
              const bool first_left = a.dot(left_axis) > b.dot(left_axis);
              make(0, first_left ? a : b);
              make(1, first_left ? b : a);
            } else if (points.size() == 1) {
              const Vec3& a = ext[points[0]];
              make((a - centre).dot(left_axis) > 0 ? 0 : 1, a);
            }
          };
          assign(l.feet, [&](int side, const Vec3& p) {
            PointTarget f;
            f.weight = 0.7;
            if (p.z() - floor_z < 0.12 || toe_site[side] < 0) {
              // A foot at the floor: its ankle above the point.
              f.joint = ankle[side];
              f.target = p + Vec3(0, 0, ankle_height);
            } else {
              // A raised foot: the extremity is its toe tip.
              raised[side] = true;
              f.site = toe_site[side];
              f.joint = skeleton.sites()[toe_site[side]].joint;
              f.target = p;
            }
            targets.push_back(f);
          });
          assign(l.hands, [&](int side, const Vec3& p) {
            PointTarget f;
            f.site = hand_site[side];
            f.joint = skeleton.sites()[hand_site[side]].joint;
            f.target = p;
            targets.push_back(f);
          });
          if (targets.size() < 3) continue;
          Candidate c;
          c.h.source = "extremities:" + std::to_string(li);
          c.h.heading = heading;
          jobs.push_back({candidates.size(), q0, targets});
          candidates.push_back(std::move(c));
          // A raised foot's toe does not tell a raised knee (thigh forwards, shank down) from
          // a kick (the leg straight): solved from a straight leg the knee stays straight, so
          // the raised legs are also solved from a bent seed.
          if (raised[0] || raised[1]) {
            Eigen::VectorXd bent = q0;
            for (int side = 0; side < 2; ++side) {
              if (!raised[side] || hip_flexion[side] < 0 || knee_flexion[side] < 0) continue;
              bent[hip_flexion[side]] = 1.3;
              bent[knee_flexion[side]] = 1.7;
            }
            bent = ClampToLimits(skeleton, bent);
            Candidate b;
            b.h.source = "extremities:" + std::to_string(li) + " knee up";
            b.h.heading = heading;
            jobs.push_back({candidates.size(), std::move(bent), targets});
            candidates.push_back(std::move(b));
          }
        }
      }
#pragma omp parallel for num_threads(threads) schedule(dynamic)
      for (int j = 0; j < static_cast<int>(jobs.size()); ++j) {
        candidates[jobs[j].candidate].h.q = SolveIk(skeleton, jobs[j].q0, jobs[j].targets, 40);
      }
    }
  }

  const SearchCost cost_of(model, *data.target);
  // Score every hypothesis.
#pragma omp parallel for num_threads(threads) schedule(dynamic)
  for (int i = 0; i < static_cast<int>(candidates.size()); ++i) {
    const double c = cost_of(candidates[i].h.q);
    candidates[i].h.initial_cost = c;
    candidates[i].h.cost = c;
  }
  result.hypotheses_scored = static_cast<int>(candidates.size());
  auto by_cost = [](const Candidate& a, const Candidate& b) { return a.h.cost < b.h.cost; };
  std::sort(candidates.begin(), candidates.end(), by_cost);

  // Refiners, one per thread (each keeps an Embree scene of the posed model).
  std::vector<std::unique_ptr<PoseRefiner>> refiners(threads);
  for (auto& r : refiners) {
    MOCAP_ASSIGN_OR_RETURN(r, PoseRefiner::Create(model));
  }
  const PoseFitData fit = MakePoseFitData(data.hull, data.hull_caster, *data.target);

  // Brief refinement of the first `count` of `list` not yet refined, in parallel, each rescored.
  PoseRefineOptions brief = options.brief;
  brief.threads = 1;
  auto refine_briefly = [&](std::vector<Candidate>* list, int count) -> Status {
    std::vector<Status> errors(count);
#pragma omp parallel for num_threads(threads) schedule(dynamic)
    for (int i = 0; i < count; ++i) {
      Candidate& c = (*list)[i];
      if (c.refined) continue;
      PoseRefiner& refiner = *refiners[omp_get_thread_num()];
      auto refined = refiner.Refine(c.h.q, fit, brief);
      if (!refined.ok()) {
        errors[i] = refined.status();
        continue;
      }
      c.h.q = refined->q;
      c.h.cost = cost_of(refined->q);
      c.refined = true;
    }
    for (const Status& s : errors) MOCAP_RETURN_IF_ERROR(s.WithContext("pose init"));
    return Status::Ok();
  };
  // The best few.
  const int brief_count = std::min<int>(options.refine_candidates, candidates.size());
  MOCAP_RETURN_IF_ERROR(refine_briefly(&candidates, brief_count));
  result.hypotheses_refined = brief_count;
  std::sort(candidates.begin(), candidates.begin() + brief_count, by_cost);

  // The finalists and their mirror images, all refined fully; or, when screen_finalists, the
  // mirrors refined as briefly as the finalists were, and only those whose brief cost is within
  // finalist_cost_ratio of the best one's refined fully, each once: a pose whose joints all lie
  // within duplicate_distance of a better one's (two hypotheses that converged to one pose, or
  // the mirror of a symmetric pose) is the same start.
  std::vector<Candidate> pool;
  const int final_count = std::min(options.final_candidates, brief_count);
  for (int i = 0; i < final_count; ++i) {
    pool.push_back(candidates[i]);
    if (options.check_mirror) {
      Candidate m = candidates[i];
      m.h.source = "mirror of " + candidates[i].h.source;
      m.h.q = ClampToLimits(skeleton, MirrorPose(skeleton, candidates[i].h.q));
      m.h.initial_cost = cost_of(m.h.q);
      m.refined = false;
      pool.push_back(std::move(m));
    }
  }
  std::vector<Candidate> finalists;
  if (!options.screen_finalists) {
    finalists = std::move(pool);
  } else {
    MOCAP_RETURN_IF_ERROR(refine_briefly(&pool, static_cast<int>(pool.size())));
    result.hypotheses_refined += static_cast<int>(pool.size()) - final_count;
    std::stable_sort(pool.begin(), pool.end(), by_cost);
    std::vector<Points3> kept_joints;
    for (Candidate& c : pool) {
      if (c.h.cost > options.finalist_cost_ratio * pool.front().h.cost) break;
      const Points3 joints = ForwardKinematics(skeleton, c.h.q).JointPositions();
      bool duplicate = false;
      for (const Points3& k : kept_joints) {
        if ((joints - k).rowwise().norm().maxCoeff() < options.duplicate_distance) {
          duplicate = true;
          break;
        }
      }
      if (duplicate) continue;
      kept_joints.push_back(joints);
      finalists.push_back(std::move(c));
    }
  }
  std::vector<PoseRefineResult> refinements(finalists.size());
  std::vector<Status> errors(finalists.size());
  PoseRefineOptions full = options.full;
  // One finalist alone has every thread for its correspondence searches.
  full.threads = finalists.size() == 1 ? threads : 1;
#pragma omp parallel for num_threads(threads) schedule(dynamic)
  for (int i = 0; i < static_cast<int>(finalists.size()); ++i) {
    PoseRefiner& refiner = *refiners[omp_get_thread_num()];
    auto refined = refiner.Refine(finalists[i].h.q, fit, full);
    if (!refined.ok()) {
      errors[i] = refined.status();
      continue;
    }
    finalists[i].h.q = refined->q;
    finalists[i].h.cost = cost_of(refined->q);
    refinements[i] = std::move(refined).value();
  }
  for (const Status& s : errors) MOCAP_RETURN_IF_ERROR(s.WithContext("pose init"));
  result.hypotheses_refined += static_cast<int>(finalists.size());
  std::vector<int> order(finalists.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return finalists[a].h.cost < finalists[b].h.cost; });
  for (const int i : order) result.finalists.push_back(finalists[i].h);
  const int best = order.front();
  result.q = finalists[best].h.q;
  result.source = finalists[best].h.source;
  result.refinement = refinements[best];

  // Limbs the search left where the refinement cannot reach (further than its correspondence
  // distance from where they are).
  if (options.search_limbs) {
    PoseRefineOptions again = options.full;
    again.threads = threads;
    MOCAP_ASSIGN_OR_RETURN(
        LimbSearchResult limbs,
        SearchLimbs(model, *data.target, fit, result.q, finalists[best].h.cost, options.limb_margin,
                    again, threads, refiners[0].get(), options.limb_refined_starts));
    result.hypotheses_scored += limbs.scored;
    result.hypotheses_refined += limbs.refined ? 1 : 0;
    if (limbs.moved) {
      result.q = limbs.q;
      result.source = finalists[best].h.source + " + limbs";
      result.refinement = std::move(limbs.refinement);
      result.limbs_moved = true;
    }
  }
  result.score = ScoreMesh(*data.target, model.PosedMesh(result.q), ScoreResolution::kFull);
  result.seconds = Seconds(t0);
  return result;
}

Result<LimbSearchResult> SearchLimbs(const BodyModel& model, const SilhouetteTarget& target,
                                     const PoseFitData& fit, const Eigen::VectorXd& q, double cost,
                                     double margin, const PoseRefineOptions& refine, int threads,
                                     PoseRefiner* refiner, int refined_starts) {
  if (refiner == nullptr) return InvalidArgument("limb search: no refiner");
  if (q.size() != model.skeleton.num_dofs()) {
    return InvalidArgument("limb search: the pose has " + std::to_string(q.size()) +
                           " entries, the skeleton " + std::to_string(model.skeleton.num_dofs()) +
                           " dofs");
  }
  if (!(margin >= 0 && margin < 1)) return InvalidArgument("limb search: margin must be in [0, 1)");
  if (refined_starts < 0) return InvalidArgument("limb search: refined_starts must be >= 0");
  if (threads <= 0) threads = omp_get_max_threads();
  const SearchCost cost_of(model, target);
  if (!(cost >= 0)) cost = cost_of(q);
  LimbSearchResult r;
  r.q = q;
  r.cost_before = cost;
  r.cost = cost;
  double searched = cost;
  const std::vector<LimbDofs> limbs = Limbs(DofIndex(model.skeleton));
  std::vector<Eigen::VectorXd> alternatives;
  Eigen::VectorXd moved = SearchLimbsFrom(model, cost_of, limbs, q, margin, threads, &searched,
                                          &r.scored, &alternatives);
  if (refined_starts > 0) {
    moved = RefinedArmStarts(model, cost_of, limbs, fit, refine, refined_starts, margin, threads,
                             refiner, moved, &searched, &r.scored, &r.starts_refined);
  }
  if (!(searched < cost)) return r;
  // Without the temporal term: its reference (tracking's prediction) is the pose that lost the
  // limb, and it would pull the limb back there.
  PoseRefineOptions on_data = refine;
  on_data.temporal_weight = 0;
  // The search's pose, then the near ties' (SearchLimbsFrom), which must win by kTieWin.
  std::vector<const Eigen::VectorXd*> starts = {&moved};
  for (const Eigen::VectorXd& a : alternatives) starts.push_back(&a);
  for (const Eigen::VectorXd* start : starts) {
    auto refined = refiner->Refine(*start, fit, on_data);
    if (!refined.ok()) return refined.status().WithContext("limb search");
    r.refined = true;
    const bool tie = start != &moved;
    r.alternatives_refined += tie ? 1 : 0;
    const double refined_cost = cost_of(refined->q);
    if (refined_cost < (tie ? (1 - kTieWin) * r.cost : r.cost)) {
      r.q = refined->q;
      r.cost = refined_cost;
      r.moved = true;
      r.refinement = std::move(refined).value();
    }
  }
  return r;
}

}  // namespace mocap
