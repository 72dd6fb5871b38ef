#include "recon/track/drift_correction.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "model/body_template.h"
#include "model/kinematics.h"
#include "recon/fit/pose_refine.h"
#include "tests/support/expect_error.h"
#include "tests/support/random_pose.h"

namespace mocap {
namespace {

using testing::AddDof;
using testing::ExpectError;

constexpr int kWindow = 30;                          // frames between the two key frames
constexpr int kContactFirst = 8, kContactLast = 20;  // the left foot held in these frames

// A known motion: walking and reaching, the body swaying and the left leg swinging.
Eigen::VectorXd TruthPose(const Skeleton& sk, int i) {
  Eigen::VectorXd q = testing::WalkingReachingPose(sk);
  AddDof(sk, &q, "pelvis.tx", 0.01 * std::sin(i / 5.0));
  AddDof(sk, &q, "pelvis.ty", 0.004 * i);
  AddDof(sk, &q, "left_hip.flexion", Deg(10) * std::sin(i / 7.0));
  AddDof(sk, &q, "left_knee.flexion", Deg(8) * (1 - std::cos(i / 7.0)));
  AddDof(sk, &q, "spine.twist", Deg(5) * std::sin(i / 9.0));
  return sk.Clamp(q);
}

// The tracking error at the key frame after the window: body and left leg.
Eigen::VectorXd Drift(const Skeleton& sk) {
  Eigen::VectorXd d = Eigen::VectorXd::Zero(sk.num_dofs());
  AddDof(sk, &d, "pelvis.tx", 0.03);
  AddDof(sk, &d, "pelvis.ty", -0.02);
  AddDof(sk, &d, "pelvis.yaw", Deg(2));
  AddDof(sk, &d, "spine.flexion", Deg(3));
  AddDof(sk, &d, "left_hip.flexion", Deg(-3));
  AddDof(sk, &d, "left_knee.flexion", Deg(4));
  AddDof(sk, &d, "right_hip.abduction", Deg(2));
  return d;
}

// Three vertices of the left foot's sole: lowest, rearmost and foremost of its part.
std::vector<int> LeftFootVertices(const BodyModel& body) {
  const int part =
      static_cast<int>(std::find(body.part_names.begin(), body.part_names.end(), "left_foot") -
                       body.part_names.begin());
  const Points3& V = body.rest_mesh.V;
  int low = -1, back = -1, front = -1;
  for (int v = 0; v < V.rows(); ++v) {
    if (body.part_labels[v] != part) continue;
    if (low < 0 || V(v, 2) < V(low, 2)) low = v;
    if (back < 0 || V(v, 1) > V(back, 1)) back = v;
    if (front < 0 || V(v, 1) < V(front, 1)) front = v;
  }
  return {low, back, front};
}

// The left foot's vertices held at `place` (their world positions) by three anchors each: the
// floor's normal (+Z) and the two directions along the floor.
std::vector<PointAnchor> FootAnchors(const std::vector<int>& foot, const Points3& place) {
  std::vector<PointAnchor> anchors;
  for (size_t k = 0; k < foot.size(); ++k) {
    for (int axis = 0; axis < 3; ++axis) {
      const Eigen::Vector3d n = Eigen::Vector3d::Unit(axis);
      anchors.push_back({foot[k], n, n.dot(place.row(static_cast<int>(k)).transpose())});
    }
  }
  return anchors;
}

// The pose nearest to q that holds `anchors` (inverse kinematics by the pose refiner).
Eigen::VectorXd Hold(PoseRefiner& refiner, const Eigen::VectorXd& q,
                     const std::vector<PointAnchor>& anchors) {
  PoseFitData data;
  data.anchors = anchors;
  data.temporal_reference = &q;
  PoseRefineOptions o;
  o.outer_iterations = 1;
  o.solver_iterations = 50;
  o.prior_weight = 0;
  o.temporal_weight = 1.0;
  o.anchor_weight = 1e4;
  auto r = refiner.Refine(q, data, o);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_LE(r->final_residuals.anchor_rms, 2e-4);
  return r->q;
}

struct Scenario {
  BodyModel body;
  std::vector<int> foot;               // the left foot's held vertices
  std::vector<Eigen::VectorXd> truth;  // frames 0 .. kWindow + 1
  std::vector<DriftWindowFrame> window;
  Eigen::VectorXd end_correction;
};

// The truth keeps the left foot planted throughout (the body sways and turns over it); the
// tracking found the contact in frames kContactFirst..kContactLast. The tracked poses drift from
// the truth, the error growing with the square of time (slowly at first), so that the linear
// ramp is not the answer; the key frame after the window is exact. While tracking held the foot
// (with `anchors`), it held it on the floor, at the place where its contact began in the drifted
// tracking: the tracked contact frames hold that place, and carry those anchors.
Scenario MakeScenario(bool anchors, int contact_first = kContactFirst,
                      int contact_last = kContactLast) {
  Scenario s;
  auto body = MakeTemplateBody();
  EXPECT_TRUE(body.ok()) << body.status().ToString();
  s.body = *body;
  const Skeleton& sk = s.body.skeleton;
  auto refiner = PoseRefiner::Create(s.body);
  EXPECT_TRUE(refiner.ok()) << refiner.status().ToString();
  const Eigen::VectorXd D = Drift(sk);
  s.foot = LeftFootVertices(s.body);
  auto foot_at = [&](const Eigen::VectorXd& q) {
    const Points3 V = s.body.PosedVertices(q);
    Points3 P(s.foot.size(), 3);
    for (size_t k = 0; k < s.foot.size(); ++k) P.row(static_cast<int>(k)) = V.row(s.foot[k]);
    return P;
  };
  const Points3 truth_place = foot_at(TruthPose(sk, 0));
  for (int i = 0; i <= kWindow + 1; ++i) {
    s.truth.push_back(Hold(**refiner, TruthPose(sk, i), FootAnchors(s.foot, truth_place)));
  }
  auto tracked = [&](int i) {
    const double t = static_cast<double>(i) / (kWindow + 1);
    return Eigen::VectorXd(s.truth[i] + t * t * D);
  };
  // Where the drifted tracking began the contact, on the (true) floor.
  Points3 tracked_place = foot_at(tracked(contact_first));
  tracked_place.col(2) = truth_place.col(2);
  for (int i = 1; i <= kWindow; ++i) {
    DriftWindowFrame f;
    f.q = tracked(i);
    if (anchors && i >= contact_first && i <= contact_last) {
      f.anchors = FootAnchors(s.foot, tracked_place);
      f.q = Hold(**refiner, f.q, f.anchors);
    }
    s.window.push_back(f);
  }
  s.end_correction = -D;
  return s;
}

Vec3 LeftAnkle(const Skeleton& sk, const Eigen::VectorXd& q) {
  return ForwardKinematics(sk, q).JointPosition(sk.Find("left_ankle"));
}

double MeanJointError(const Skeleton& sk, const Eigen::VectorXd& q, const Eigen::VectorXd& truth) {
  return (ForwardKinematics(sk, q).JointPositions() - ForwardKinematics(sk, truth).JointPositions())
      .rowwise()
      .norm()
      .mean();
}

const Eigen::Vector3d kUp = Eigen::Vector3d::UnitZ();

TEST(DriftCorrectionTest, WithoutAnchorsIsTheLinearRamp) {
  const Scenario s = MakeScenario(false);
  auto r = CorrectDrift(s.body, s.window, s.end_correction, kUp);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->q.size(), s.window.size());
  EXPECT_EQ(r->iterations, 0);
  double worst = 0;
  for (int i = 0; i < kWindow; ++i) {
    const Eigen::VectorXd ramp =
        s.window[i].q + static_cast<double>(i + 1) / (kWindow + 1) * s.end_correction;
    worst = std::max(worst, (r->q[i] - ramp).cwiseAbs().maxCoeff());
  }
  EXPECT_LE(worst, 1e-12);
}

TEST(DriftCorrectionTest, PlantedFeetDoNotSlideAndNoFrameJumps) {
  const Scenario s = MakeScenario(true);
  const Skeleton& sk = s.body.skeleton;
  auto r = CorrectDrift(s.body, s.window, s.end_correction, kUp);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  // The ramp: each frame moved by its share of the correction alone.
  std::vector<Eigen::VectorXd> ramp;
  for (int i = 0; i < kWindow; ++i) {
    ramp.push_back(
        sk.Clamp(s.window[i].q + static_cast<double>(i + 1) / (kWindow + 1) * s.end_correction));
  }
  // Planted: the held foot points move less than 0.5 mm from frame to frame of the contact
  // and stay at the floor's height; the ramp slides them.
  auto slide = [&](const std::vector<Eigen::VectorXd>& q) {
    double worst = 0;
    for (int i = kContactFirst; i < kContactLast; ++i) {
      const Points3 a = s.body.PosedVertices(q[i - 1]), b = s.body.PosedVertices(q[i]);
      for (int v : s.foot) worst = std::max(worst, (b.row(v) - a.row(v)).norm());
    }
    return worst;
  };
  const double ramp_slide = slide(ramp), batch_slide = slide(r->q);
  std::printf(
      "drift: %d iterations; held points slide %.3f mm a frame at most (the ramp: %.2f mm), "
      "floor residual %.3f mm\n",
      r->iterations, 1000 * batch_slide, 1000 * ramp_slide, 1000 * r->max_anchor_residual);
  EXPECT_LE(batch_slide, 0.0005);
  EXPECT_LE(r->max_slide, 0.0005);
  EXPECT_LE(r->max_anchor_residual, 0.0005);
  EXPECT_GE(ramp_slide, 0.001);  // so that the scenario tests something

  // No jump: the correction moves the ankle by little from one frame to the next, also where
  // the contact begins and ends (frames 7-8 and 20-21): the ankle's step differs little from
  // its tracked step. (The tracked steps themselves are the tracking's: at the contact's end the
  // drifted foot leaves the place it was held at.) Holding the feet of each contact frame on its
  // own, with the ramp elsewhere, would leave the ankle at its tracked place in the contact and
  // move it by the ramp's share beside it.
  std::vector<Eigen::VectorXd> one_by_one = ramp;
  for (int i = kContactFirst; i <= kContactLast; ++i) one_by_one[i - 1] = s.window[i - 1].q;
  auto worst_step = [&](const std::vector<Eigen::VectorXd>& q, int* at) {
    double worst = 0;
    auto tracked = [&](int i) {
      return i == 0             ? s.truth[0]
             : i == kWindow + 1 ? Eigen::VectorXd(s.truth[i] - s.end_correction)
                                : s.window[i - 1].q;
    };
    auto corrected = [&](int i) {
      return i == 0 ? s.truth[0] : i == kWindow + 1 ? s.truth[i] : q[i - 1];
    };
    for (int i = 0; i <= kWindow; ++i) {
      const Vec3 step = LeftAnkle(sk, corrected(i + 1)) - LeftAnkle(sk, corrected(i));
      const Vec3 tracked_step = LeftAnkle(sk, tracked(i + 1)) - LeftAnkle(sk, tracked(i));
      const double e = (step - tracked_step).norm();
      if (e > worst) {
        worst = e;
        *at = i;
      }
    }
    return worst;
  };
  int batch_at = -1, own_at = -1, ramp_at = -1;
  const double batch_step = worst_step(r->q, &batch_at);
  const double own_step = worst_step(one_by_one, &own_at);
  const double ramp_step = worst_step(ramp, &ramp_at);
  std::printf(
      "largest step of the ankle's correction: batch solve %.2f mm (frames %d-%d), frames held "
      "one by one %.1f mm (frames %d-%d), the ramp (feet sliding) %.2f mm\n",
      1000 * batch_step, batch_at, batch_at + 1, 1000 * own_step, own_at, own_at + 1,
      1000 * ramp_step);
  // The batch solve takes the ankle's correction over the frames outside the contact, so its
  // steps there are larger than the ramp's, which spreads it over all frames and slides the foot.
  EXPECT_LE(batch_step, 0.25 * own_step);
  EXPECT_LE(batch_step, 3 * ramp_step);

  // And the window is as close to the truth as the ramp brings it, closer than tracked.
  double tracked_error = 0, ramp_error = 0, batch_error = 0;
  for (int i = 0; i < kWindow; ++i) {
    tracked_error += MeanJointError(sk, s.window[i].q, s.truth[i + 1]) / kWindow;
    ramp_error += MeanJointError(sk, ramp[i], s.truth[i + 1]) / kWindow;
    batch_error += MeanJointError(sk, r->q[i], s.truth[i + 1]) / kWindow;
  }
  std::printf("mean joint error: tracked %.1f mm, ramp %.1f mm, batch solve %.1f mm\n",
              1000 * tracked_error, 1000 * ramp_error, 1000 * batch_error);
  EXPECT_LE(batch_error, 1.1 * ramp_error);
  EXPECT_LT(batch_error, tracked_error);
  // The dofs far from the foot keep the ramp's share of the correction.
  const int arm = sk.dof_offset(sk.Find("left_shoulder"));
  for (int i = 0; i < kWindow; ++i) {
    EXPECT_NEAR(r->q[i][arm], ramp[i][arm], 1e-6) << "frame " << i + 1;
  }
}

// A window that begins inside a contact (the key frame before it held the foot): the contact
// keeps the place where it began in every one of its frames, not only in the window's first.
TEST(DriftCorrectionTest, AContactFromBeforeTheWindowKeepsItsPlaceThroughout) {
  const Scenario s = MakeScenario(true);
  // Window frames kContactFirst + 2 .. kWindow; the key frame before them, kContactFirst + 1,
  // is one of the contact's.
  const std::vector<DriftWindowFrame> window(s.window.begin() + kContactFirst + 1, s.window.end());
  const std::vector<PointAnchor>& previous = s.window[kContactFirst].anchors;
  auto r = CorrectDrift(s.body, window, s.end_correction, kUp, previous);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  double worst = 0;
  int held_frames = 0;
  for (size_t i = 0; i < window.size(); ++i) {
    if (window[i].anchors.empty()) continue;
    ++held_frames;
    const Points3 V = s.body.PosedVertices(r->q[i]);
    for (const PointAnchor& a : window[i].anchors) {
      worst = std::max(worst, std::abs(a.normal.dot(V.row(a.vertex).transpose()) - a.offset));
    }
  }
  std::printf(
      "contact from before the window: %d held frames, held points at most %.3f mm "
      "from their places\n",
      held_frames, 1000 * worst);
  EXPECT_GE(held_frames, 5);
  EXPECT_LE(worst, 0.0005);
  EXPECT_LE(r->max_slide, 0.0005);
  EXPECT_LE(r->max_anchor_residual, 0.0005);
}

// Tracking holds a contact softly: its held poses leave the foot a few millimetres off the
// place its anchors name, differently in each frame. The correction removes that sliding, and
// moves the contact along the floor no more than the drift's correction moves the foot (the
// ramp's share at those frames): the anchors along the floor only link consecutive frames, so
// nothing else says where a contact that began inside the window should be.
TEST(DriftCorrectionTest, ASoftlyHeldContactMovesWithTheCorrectionOnly) {
  constexpr int kFirst = 1, kLast = 13;  // from the window's first frame
  Scenario s = MakeScenario(true, kFirst, kLast);
  const Skeleton& sk = s.body.skeleton;
  // The held frames' poses moved off their places: a few millimetres of the pelvis along the
  // floor and of the ankle, alternating, as a soft contact term leaves them.
  for (int i = kFirst; i <= kLast; ++i) {
    const double sign = i % 2 == 0 ? 1.0 : -1.0;
    AddDof(sk, &s.window[i - 1].q, "pelvis.tx", 0.004 * sign);
    AddDof(sk, &s.window[i - 1].q, "left_ankle.dorsiflexion", Deg(1.5) * sign);
  }
  auto r = CorrectDrift(s.body, s.window, s.end_correction, kUp);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  // Along the floor, per held point: how far the result moved it from its tracked position,
  // and how far the ramp moves it.
  double worst_move = 0, worst_ramp = 0, worst_slide = 0;
  for (int i = kFirst; i <= kLast; ++i) {
    const DriftWindowFrame& f = s.window[i - 1];
    const Eigen::VectorXd ramp =
        sk.Clamp(f.q + static_cast<double>(i) / (kWindow + 1) * s.end_correction);
    const Points3 tracked = s.body.PosedVertices(f.q), ramped = s.body.PosedVertices(ramp),
                  corrected = s.body.PosedVertices(r->q[i - 1]);
    for (int v : s.foot) {
      const Eigen::Vector2d moved = (corrected.row(v) - tracked.row(v)).head<2>().transpose();
      const Eigen::Vector2d by_ramp = (ramped.row(v) - tracked.row(v)).head<2>().transpose();
      worst_move = std::max(worst_move, moved.norm());
      worst_ramp = std::max(worst_ramp, by_ramp.norm());
    }
    if (i > kFirst) {
      const Points3 before = s.body.PosedVertices(r->q[i - 2]);
      for (int v : s.foot)
        worst_slide = std::max(worst_slide, (corrected.row(v) - before.row(v)).norm());
    }
  }
  std::printf(
      "softly held contact: held points moved %.1f mm along the floor at most (the ramp: %.1f "
      "mm), slide %.3f mm a frame, floor residual %.3f mm, %d iterations\n",
      1000 * worst_move, 1000 * worst_ramp, 1000 * worst_slide, 1000 * r->max_anchor_residual,
      r->iterations);
  EXPECT_LE(worst_move, worst_ramp + 0.005);
  EXPECT_LE(worst_slide, 0.001);
  EXPECT_LE(r->max_anchor_residual, 0.001);
}

// The key pose's left leg differs from the tracked one by more than the held foot can take up
// within the joint limits (the ankle bent past its limits, the knee and hip far from the
// tracked ones): holding the foot through the contact (frames 8-20) then takes moving the whole
// body over it, as the MakeHuman walk met (13 cm). Without the body's prior (body_weight 0),
// that solve is refused for the ramp, which moves the foot instead of the body; with it, the
// body stays near the ramp and the solve is taken.
TEST(DriftCorrectionTest, HoldingAFootByMovingTheWholeBodyFallsBackToTheRamp) {
  Scenario s = MakeScenario(true);
  const Skeleton& sk = s.body.skeleton;
  AddDof(sk, &s.end_correction, "left_ankle.dorsiflexion", Deg(45));
  AddDof(sk, &s.end_correction, "left_ankle.inversion", Deg(30));
  AddDof(sk, &s.end_correction, "left_knee.flexion", Deg(50));
  AddDof(sk, &s.end_correction, "left_hip.flexion", Deg(-25));
  DriftCorrectionOptions unguarded;
  unguarded.body_weight = 0;
  unguarded.max_body_shift = 1e9;
  DriftCorrectionOptions guarded;
  guarded.body_weight = 0;
  auto free = CorrectDrift(s.body, s.window, s.end_correction, kUp, {}, unguarded);
  ASSERT_TRUE(free.ok()) << free.status().ToString();
  auto root_shift = [&](const DriftCorrectionResult& r) {
    double worst = 0;
    for (int i = 0; i < kWindow; ++i) {
      const Eigen::VectorXd ramp =
          sk.Clamp(s.window[i].q + static_cast<double>(i + 1) / (kWindow + 1) * s.end_correction);
      worst = std::max(worst, (ForwardKinematics(sk, r.q[i]).JointPosition(0) -
                               ForwardKinematics(sk, ramp).JointPosition(0))
                                  .norm());
    }
    return worst;
  };
  auto r = CorrectDrift(s.body, s.window, s.end_correction, kUp, {}, guarded);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  auto held = CorrectDrift(s.body, s.window, s.end_correction, kUp);
  ASSERT_TRUE(held.ok()) << held.status().ToString();
  std::printf(
      "without the body's prior: unguarded solve: root moved %.1f mm from the ramp; guarded: "
      "%.1f mm (ramp %d); with it: %.1f mm (ramp %d), slide %.1f mm\n",
      1000 * root_shift(*free), 1000 * root_shift(*r), r->ramp ? 1 : 0, 1000 * root_shift(*held),
      held->ramp ? 1 : 0, 1000 * held->max_slide);
  // The scenario is one the unguarded solve meets by moving the body.
  ASSERT_GT(root_shift(*free), DriftCorrectionOptions().max_body_shift);
  EXPECT_FALSE(free->ramp);
  EXPECT_TRUE(r->ramp);
  EXPECT_LE(root_shift(*r), 1e-9);
  // The body's prior keeps the body near the ramp (the root within 1 cm) without the guard.
  EXPECT_FALSE(held->ramp);
  EXPECT_LE(root_shift(*held), 0.01);
  // An ordinary window (the scenario's own correction, its contact held) is solved, not ramped.
  const Scenario plain = MakeScenario(true);
  auto solved = CorrectDrift(plain.body, plain.window, plain.end_correction, kUp);
  ASSERT_TRUE(solved.ok()) << solved.status().ToString();
  EXPECT_FALSE(solved->ramp);
}

TEST(DriftCorrectionTest, BadInputIsAClearError) {
  Scenario s = MakeScenario(true);
  {
    auto window = s.window;
    window[3].q.conservativeResize(5);
    ExpectError(CorrectDrift(s.body, window, s.end_correction, kUp).status(),
                {"window frame 3", "pose has 5 entries"}, "short pose");
  }
  {
    auto window = s.window;
    window[kContactFirst - 1].anchors[0].vertex = -2;
    ExpectError(CorrectDrift(s.body, window, s.end_correction, kUp).status(),
                {"window frame " + std::to_string(kContactFirst - 1), "anchor 0", "vertex -2"},
                "bad vertex");
  }
  {
    auto window = s.window;
    window[kContactFirst].anchors[1].normal = Eigen::Vector3d(0, 0, 2);
    ExpectError(CorrectDrift(s.body, window, s.end_correction, kUp).status(),
                {"anchor 1", "unit vector"}, "bad normal");
  }
  ExpectError(CorrectDrift(s.body, s.window, Eigen::VectorXd::Zero(4), kUp).status(),
              {"correction has 4 entries"}, "short correction");
  DriftCorrectionOptions o;
  o.anchor_weight = 0;
  ExpectError(CorrectDrift(s.body, s.window, s.end_correction, kUp, {}, o).status(),
              {"anchor_weight"}, "zero weight");
  DriftCorrectionOptions no_shift;
  no_shift.max_body_shift = 0;
  ExpectError(CorrectDrift(s.body, s.window, s.end_correction, kUp, {}, no_shift).status(),
              {"max_body_shift"}, "zero body shift");
  DriftCorrectionOptions negative_body;
  negative_body.body_weight = -1;
  ExpectError(CorrectDrift(s.body, s.window, s.end_correction, kUp, {}, negative_body).status(),
              {"body_weight"}, "negative body weight");
  ExpectError(CorrectDrift(s.body, s.window, s.end_correction, Eigen::Vector3d(0, 0, 0.5)).status(),
              {"floor normal"}, "short floor normal");
  {
    std::vector<PointAnchor> previous = s.window[kContactFirst].anchors;
    previous[2].vertex = 1 << 30;
    ExpectError(CorrectDrift(s.body, s.window, s.end_correction, kUp, previous).status(),
                {"previous key frame", "anchor 2"}, "bad previous anchor");
  }
  // An empty window is nothing to correct, not an error.
  auto none = CorrectDrift(s.body, {}, s.end_correction, kUp);
  ASSERT_TRUE(none.ok()) << none.status().ToString();
  EXPECT_TRUE(none->q.empty());
}

}  // namespace
}  // namespace mocap
