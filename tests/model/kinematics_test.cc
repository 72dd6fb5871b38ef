#include <gtest/gtest.h>

#include <random>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "model/skinning.h"

#include "tests/support/random_pose.h"

namespace mocap {
namespace {

using testing::RandomPose;

TEST(CanonicalSkeleton, HasTheDesignsJointsAndValidates) {
  const Skeleton sk = MakeCanonicalSkeleton();
  ASSERT_TRUE(sk.Validate().ok()) << sk.Validate().ToString();
  ASSERT_EQ(sk.num_joints(), 21);
  for (const std::string& name : CanonicalJointNames()) EXPECT_GE(sk.Find(name), 0) << name;
  EXPECT_EQ(sk.joint(0).type, JointType::kFree);
  EXPECT_EQ(sk.joint(sk.Find("left_elbow")).type, JointType::kHinge);
  EXPECT_EQ(sk.joint(sk.Find("right_knee")).type, JointType::kHinge);
  EXPECT_EQ(sk.joint(sk.Find("left_hip")).type, JointType::kBall);
  EXPECT_EQ(sk.num_dofs(), 48);
  EXPECT_EQ(static_cast<int>(sk.DofNames().size()), sk.num_dofs());
}

TEST(CanonicalSkeleton, ProportionsFollowStature) {
  for (double h : {1.55, 1.75, 1.95}) {
    ShapeParams s;
    s.stature = h;
    const Skeleton sk = MakeCanonicalSkeleton(s);
    const double top = sk.SiteRestPosition(sk.FindSite("head_top")).z();
    EXPECT_NEAR(top, h, 0.01 * h);
    // Knee height 0.285 H and shoulder height ~0.80 H (Drillis & Contini).
    EXPECT_NEAR(sk.RestPosition(sk.Find("left_knee")).z(), 0.285 * h, 0.01 * h);
    EXPECT_NEAR(sk.RestPosition(sk.Find("left_shoulder")).z(), 0.803 * h, 0.01 * h);
    // Left is +X, the subject faces -Y: the toe is in front of the ankle.
    EXPECT_GT(sk.RestPosition(sk.Find("left_hip")).x(), 0);
    EXPECT_LT(sk.RestPosition(sk.Find("left_toe")).y(), sk.RestPosition(sk.Find("left_ankle")).y());
  }
}

TEST(ForwardKinematics, RestPoseGivesRestPositions) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const KinematicState st = ForwardKinematics(sk, Eigen::VectorXd::Zero(sk.num_dofs()));
  EXPECT_LT((st.JointPositions() - sk.RestPositions()).norm(), 1e-12);
}

TEST(ForwardKinematics, PositiveFlexionMeansTheAnatomicalMotion) {
  const Skeleton sk = MakeCanonicalSkeleton();
  for (const char* side : {"left_", "right_"}) {
    Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
    const std::string s = side;
    q[sk.dof_offset(sk.Find(s + "knee"))] = Deg(90);
    q[sk.dof_offset(sk.Find(s + "elbow"))] = Deg(90);
    q[sk.dof_offset(sk.Find(s + "hip"))] = Deg(30);  // hip flexion
    const KinematicState st = ForwardKinematics(sk, q);
    const Vec3 hip = st.JointPosition(sk.Find(s + "hip"));
    const Vec3 knee = st.JointPosition(sk.Find(s + "knee"));
    const Vec3 ankle = st.JointPosition(sk.Find(s + "ankle"));
    const Vec3 elbow = st.JointPosition(sk.Find(s + "elbow"));
    const Vec3 wrist = st.JointPosition(sk.Find(s + "wrist"));
    EXPECT_LT(knee.y(), hip.y() - 0.1) << side << ": hip flexion moves the knee forwards";
    EXPECT_GT(ankle.y(), knee.y() + 0.2) << side << ": knee flexion moves the ankle backwards";
    EXPECT_LT(wrist.y(), elbow.y() - 0.2) << side << ": elbow flexion moves the wrist forwards";
    // Knee at 90 degrees: thigh and shank perpendicular.
    EXPECT_NEAR((knee - hip).normalized().dot((ankle - knee).normalized()), 0.0, 1e-9);
  }
}

// Central differences of a point's world position, one column per dof.
template <typename F>
Eigen::Matrix3Xd NumericJacobian(const Eigen::VectorXd& q, F position) {
  Eigen::Matrix3Xd J(3, q.size());
  const double h = 1e-6;
  for (int d = 0; d < q.size(); ++d) {
    Eigen::VectorXd qp = q, qm = q;
    qp[d] += h;
    qm[d] -= h;
    J.col(d) = (position(qp) - position(qm)) / (2 * h);
  }
  return J;
}

TEST(Jacobian, PointJacobianMatchesCentralDifferences) {
  const Skeleton sk = MakeCanonicalSkeleton();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd q = RandomPose(sk, rng);
    const KinematicState st = ForwardKinematics(sk, q);
    for (int j = 0; j < sk.num_joints(); ++j) {
      const Vec3 local(u(rng), u(rng), u(rng));
      const Vec3 p = st.world_from_joint[j] * local;
      const Eigen::Matrix3Xd J = PointJacobian(sk, st, j, p);
      const Eigen::Matrix3Xd Jn = NumericJacobian(q, [&](const Eigen::VectorXd& x) {
        return Vec3(ForwardKinematics(sk, x).world_from_joint[j] * local);
      });
      const double rel = (J - Jn).norm() / std::max(1e-12, Jn.norm());
      EXPECT_LT(rel, 1e-6) << "trial " << trial << " joint " << sk.joint(j).name;
    }
  }
}

TEST(Jacobian, SkinnedVertexJacobianMatchesCentralDifferences) {
  const Skeleton sk = MakeCanonicalSkeleton();
  std::mt19937 rng(11);
  // Random rest points with random weights over up to 4 random joints.
  const int nv = 60;
  Points3 rest(nv, 3);
  Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(nv, sk.num_joints());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::uniform_int_distribution<int> pick(0, sk.num_joints() - 1);
  for (int v = 0; v < nv; ++v) {
    rest.row(v) << u(rng) - 0.5, u(rng) - 0.5, 1.8 * u(rng);
    for (int k = 0; k < 4; ++k) dense(v, pick(rng)) += u(rng) + 0.05;
  }
  const SkinWeights w = SkinWeights::FromDense(dense);
  ASSERT_TRUE(w.Validate(nv, sk.num_joints()).ok());
  for (int trial = 0; trial < 10; ++trial) {
    const Eigen::VectorXd q = RandomPose(sk, rng);
    const KinematicState st = ForwardKinematics(sk, q);
    const std::vector<Isometry3> m = SkinningTransforms(sk, st);
    for (int v = 0; v < nv; ++v) {
      const Eigen::Matrix3Xd J = SkinnedVertexJacobian(sk, st, m, rest, w, v);
      const Eigen::Matrix3Xd Jn = NumericJacobian(q, [&](const Eigen::VectorXd& x) {
        const KinematicState s2 = ForwardKinematics(sk, x);
        return Vec3(SkinLinear(rest, w, SkinningTransforms(sk, s2)).row(v).transpose());
      });
      const double rel = (J - Jn).norm() / std::max(1e-12, Jn.norm());
      EXPECT_LT(rel, 1e-6) << "trial " << trial << " vertex " << v;
    }
  }
}

TEST(Skinning, RestPoseIsIdentityForBothMethods) {
  const Skeleton sk = MakeCanonicalSkeleton();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const int nv = 50;
  Points3 rest(nv, 3);
  Eigen::MatrixXd dense(nv, sk.num_joints());
  for (int v = 0; v < nv; ++v) {
    rest.row(v) << u(rng), u(rng), u(rng);
    for (int j = 0; j < sk.num_joints(); ++j) dense(v, j) = u(rng);
  }
  const SkinWeights w = SkinWeights::FromDense(dense);
  const KinematicState st = ForwardKinematics(sk, Eigen::VectorXd::Zero(sk.num_dofs()));
  const auto m = SkinningTransforms(sk, st);
  EXPECT_LT((SkinLinear(rest, w, m) - rest).norm(), 1e-12);
  EXPECT_LT((SkinDualQuaternion(rest, w, m) - rest).norm(), 1e-12);
}

TEST(Skinning, DualQuaternionMatchesRigidMotionForOneInfluence) {
  const Skeleton sk = MakeCanonicalSkeleton();
  std::mt19937 rng(5);
  const Eigen::VectorXd q = RandomPose(sk, rng);
  const KinematicState st = ForwardKinematics(sk, q);
  const auto m = SkinningTransforms(sk, st);
  const int j = sk.Find("left_elbow");
  Points3 rest(1, 3);
  rest << 0.4, 0.05, 1.1;
  Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(1, sk.num_joints());
  dense(0, j) = 1.0;
  const SkinWeights w = SkinWeights::FromDense(dense);
  const Vec3 expected = m[j] * Vec3(rest.row(0).transpose());
  EXPECT_LT((SkinDualQuaternion(rest, w, m).row(0).transpose() - expected).norm(), 1e-12);
  EXPECT_LT((SkinLinear(rest, w, m).row(0).transpose() - expected).norm(), 1e-12);
}

TEST(Skinning, DualQuaternionKeepsVolumeWhereLinearCollapses) {
  // A point halfway between two joints weighted 50/50 under a 150 degree twist: LBS pulls it
  // towards the axis (the "candy wrapper"), DQS keeps its distance from the axis.
  Skeleton sk;
  Joint root;
  root.name = "root";
  root.type = JointType::kFree;
  root.axes = {Vec3::UnitZ(), Vec3::UnitX(), Vec3::UnitY()};
  sk.AddJoint(root);
  Joint twist;
  twist.name = "twist";
  twist.parent = 0;
  twist.offset = Vec3(1, 0, 0);
  twist.type = JointType::kHinge;
  twist.axes = {Vec3::UnitX()};
  sk.AddJoint(twist);
  ASSERT_TRUE(sk.Validate().ok());
  Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
  q[6] = Deg(150);
  const auto m = SkinningTransforms(sk, ForwardKinematics(sk, q));
  Points3 rest(1, 3);
  rest << 1.0, 0.0, 0.1;
  Eigen::MatrixXd dense(1, 2);
  dense << 0.5, 0.5;
  const SkinWeights w = SkinWeights::FromDense(dense);
  const Vec3 lbs = SkinLinear(rest, w, m).row(0).transpose();
  const Vec3 dqs = SkinDualQuaternion(rest, w, m).row(0).transpose();
  EXPECT_LT(std::hypot(lbs.y(), lbs.z()), 0.05);
  EXPECT_NEAR(std::hypot(dqs.y(), dqs.z()), 0.1, 1e-9);
}

}  // namespace
}  // namespace mocap
