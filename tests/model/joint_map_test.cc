#include "model/joint_map.h"

#include <gtest/gtest.h>

#include <random>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"

namespace mocap {
namespace {

// A pose with every rotation uniform in [-0.8, 0.8] rad inside the limits and the root moved by
// up to 0.5 m.
Eigen::VectorXd RandomPose(const Skeleton& sk, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  Eigen::VectorXd q(sk.num_dofs());
  for (int d = 0; d < q.size(); ++d) q[d] = u(rng);
  return sk.Clamp(q);
}

Joint Ball(const std::string& name, int parent, const Vec3& offset) {
  Joint j;
  j.name = name;
  j.parent = parent;
  j.offset = offset;
  j.type = parent < 0 ? JointType::kFree : JointType::kBall;
  j.axes = {Vec3::UnitX(), Vec3::UnitY(), Vec3::UnitZ()};
  return j;
}

// A skeleton with the MakeHuman CMU-style bone names and rough positions (metres), built here
// so that the map is tested without the shared data.
Skeleton MakeHumanLikeSkeleton(bool with_head_site = true, bool with_left_foot = true) {
  Skeleton sk;
  const int hips = sk.AddJoint(Ball("Hips", -1, Vec3(0, 0, 0.90)));
  const int lower_back = sk.AddJoint(Ball("LowerBack", hips, Vec3(0, 0.02, 0.05)));
  const int spine = sk.AddJoint(Ball("Spine", lower_back, Vec3(0, -0.03, 0.16)));
  const int spine1 = sk.AddJoint(Ball("Spine1", spine, Vec3(0, 0.03, 0.15)));
  const int neck = sk.AddJoint(Ball("Neck", spine1, Vec3(0, -0.01, 0.16)));
  const int neck1 = sk.AddJoint(Ball("Neck1", neck, Vec3(0, -0.03, 0.05)));
  const int head = sk.AddJoint(Ball("Head", neck1, Vec3(0, 0.02, 0.05)));
  sk.AddSite({"Head_tail", head, Vec3(0, 0.01, 0.14)});
  if (with_head_site) sk.AddSite({"Head_centre", head, Vec3(0, -0.04, 0.04)});
  for (int side = 0; side < 2; ++side) {
    const double sx = side == 0 ? 1 : -1;
    const std::string s = side == 0 ? "Left" : "Right";
    const int clav = sk.AddJoint(Ball(s + "Shoulder", spine1, Vec3(sx * 0.03, -0.07, 0.09)));
    const int arm = sk.AddJoint(Ball(s + "Arm", clav, Vec3(sx * 0.14, 0.05, 0.0)));
    const int fore = sk.AddJoint(Ball(s + "ForeArm", arm, Vec3(sx * 0.15, 0, -0.18)));
    sk.AddJoint(Ball(s + "Hand", fore, Vec3(sx * 0.12, -0.16, -0.10)));
    const int hipj = sk.AddJoint(Ball(side == 0 ? "LHipJoint" : "RHipJoint", hips, Vec3::Zero()));
    const int up = sk.AddJoint(Ball(s + "UpLeg", hipj, Vec3(sx * 0.11, 0, -0.02)));
    const int leg = sk.AddJoint(Ball(s + "Leg", up, Vec3(sx * 0.05, -0.02, -0.42)));
    if (side == 0 && !with_left_foot) continue;
    const int foot = sk.AddJoint(Ball(s + "Foot", leg, Vec3(sx * 0.06, 0.03, -0.38)));
    sk.AddJoint(Ball(s + "ToeBase", foot, Vec3(0, -0.14, -0.05)));
  }
  return sk;
}

TEST(IdentityCanonicalMap, GivesTheCanonicalSkeletonsJoints) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const CanonicalJointMap map = IdentityCanonicalMap(sk);
  ASSERT_TRUE(map.Validate(sk).ok()) << map.Validate(sk).ToString();
  std::mt19937 rng(7);
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd q =
        trial == 0 ? Eigen::VectorXd::Zero(sk.num_dofs()) : RandomPose(sk, rng);
    const KinematicState st = ForwardKinematics(sk, q);
    const Points3 p = CanonicalJointPositions(map, sk, st);
    ASSERT_EQ(p.rows(), static_cast<int>(CanonicalJointNames().size()));
    for (int i = 0; i < p.rows(); ++i) {
      const int j = sk.Find(CanonicalJointNames()[i]);
      EXPECT_LT((p.row(i).transpose() - st.JointPosition(j)).norm(), 1e-12) << map.names[i];
    }
  }
}

TEST(IdentityCanonicalMap, AMissingNameFailsValidation) {
  Skeleton sk;
  sk.AddJoint(Ball("pelvis", -1, Vec3(0, 0, 1)));
  const CanonicalJointMap map = IdentityCanonicalMap(sk);
  const Status s = map.Validate(sk);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("'spine'"), std::string::npos) << s.ToString();
  // The joints it has are still placed; the missing ones are NaN, not a silent zero.
  const Points3 p =
      CanonicalJointPositions(map, sk, ForwardKinematics(sk, Eigen::VectorXd::Zero(6)));
  EXPECT_NEAR(p(0, 2), 1.0, 1e-12);
  EXPECT_TRUE(std::isnan(p(1, 0)));
}

TEST(CanonicalJointSource, OffsetsAndBlendsFollowTheJoints) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const int elbow = sk.Find("left_elbow"), wrist = sk.Find("left_wrist");
  // A point 3 cm in front of the rest elbow, fixed to the elbow's frame.
  const Vec3 rest_point = sk.RestPosition(elbow) + Vec3(0, -0.03, 0);
  const CanonicalJointSource off = CanonicalJointSource::AtRestPoint(sk, elbow, rest_point);
  const CanonicalJointSource mid = CanonicalJointSource::Blend(
      CanonicalJointSource::AtJoint(elbow), CanonicalJointSource::AtJoint(wrist), 0.25);
  CanonicalJointMap map = IdentityCanonicalMap(sk);
  map.sources[0] = off;
  map.sources[1] = mid;
  ASSERT_TRUE(map.Validate(sk).ok());

  std::mt19937 rng(3);
  const Eigen::VectorXd q = RandomPose(sk, rng);
  const KinematicState st = ForwardKinematics(sk, q);
  const Points3 p = CanonicalJointPositions(map, sk, st);
  // Rigid with the elbow: the offset turns with the elbow's world rotation.
  const Vec3 expected_off = st.world_from_joint[elbow] * Vec3(0, -0.03, 0);
  EXPECT_LT((p.row(0).transpose() - expected_off).norm(), 1e-12);
  EXPECT_GT((expected_off - st.JointPosition(elbow) - Vec3(0, -0.03, 0)).norm(), 1e-3)
      << "the pose should rotate the offset";
  const Vec3 expected_mid = 0.75 * st.JointPosition(elbow) + 0.25 * st.JointPosition(wrist);
  EXPECT_LT((p.row(1).transpose() - expected_mid).norm(), 1e-12);

  // A site source is the site.
  const int site = sk.FindSite("left_hand_tip");
  map.sources[2] = CanonicalJointSource::AtSite(sk, site);
  EXPECT_LT(
      (CanonicalJointPositions(map, sk, st).row(2).transpose() - SitePosition(sk, st, site)).norm(),
      1e-12);
}

// The Jacobian against central differences of CanonicalJointPositions. With h = 1e-6 the
// truncation error is O(h^2) ~ 1e-12 and rounding ~1e-10; 1e-7 leaves margin and still catches
// a missing or wrongly weighted term (errors of order 0.1).
TEST(CanonicalJointJacobian, MatchesFiniteDifferences) {
  const Skeleton sk = MakeCanonicalSkeleton();
  CanonicalJointMap map = IdentityCanonicalMap(sk);
  const int elbow = sk.Find("left_elbow"), wrist = sk.Find("left_wrist");
  map.sources[4] =
      CanonicalJointSource::Blend(CanonicalJointSource::AtRestPoint(
                                      sk, elbow, sk.RestPosition(elbow) + Vec3(0.01, -0.02, 0.03)),
                                  CanonicalJointSource::AtJoint(wrist), 0.4);
  std::mt19937 rng(11);
  const Eigen::VectorXd q = RandomPose(sk, rng);
  const KinematicState st = ForwardKinematics(sk, q);
  const double h = 1e-6;
  for (int k : {0, 4, 8, 20}) {
    const Eigen::Matrix3Xd J = CanonicalJointJacobian(map, sk, st, k);
    for (int d = 0; d < sk.num_dofs(); ++d) {
      Eigen::VectorXd qp = q, qm = q;
      qp[d] += h;
      qm[d] -= h;
      const Vec3 fd = (CanonicalJointPositions(map, sk, ForwardKinematics(sk, qp)).row(k) -
                       CanonicalJointPositions(map, sk, ForwardKinematics(sk, qm)).row(k))
                          .transpose() /
                      (2 * h);
      EXPECT_LT((J.col(d) - fd).norm(), 1e-7) << map.names[k] << " dof " << d;
    }
  }
}

TEST(CanonicalJointMap, ValidateRejectsBadSources) {
  const Skeleton sk = MakeCanonicalSkeleton();
  CanonicalJointMap map = IdentityCanonicalMap(sk);
  map.sources[3].terms[0].joint = sk.num_joints();
  EXPECT_EQ(map.Validate(sk).code(), StatusCode::kOutOfRange);
  map = IdentityCanonicalMap(sk);
  map.sources[3].terms[0].weight = 0.9;
  EXPECT_NE(map.Validate(sk).message().find("sum to"), std::string::npos);
  map = IdentityCanonicalMap(sk);
  map.sources.pop_back();
  EXPECT_FALSE(map.Validate(sk).ok());
  map = IdentityCanonicalMap(sk);
  map.names[0] = "root";
  EXPECT_FALSE(map.Validate(sk).ok());
}

TEST(MakeHumanCanonicalMap, PlacesEachJointOnItsBone) {
  const Skeleton sk = MakeHumanLikeSkeleton();
  ASSERT_TRUE(sk.Validate().ok()) << sk.Validate().ToString();
  const Result<CanonicalJointMap> map = MakeHumanCanonicalMap(sk);
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  std::mt19937 rng(5);
  const Eigen::VectorXd q = RandomPose(sk, rng);
  const KinematicState st = ForwardKinematics(sk, q);
  const Points3 p = CanonicalJointPositions(*map, sk, st);
  auto at = [&](const std::string& name) {
    const auto it = std::find(map->names.begin(), map->names.end(), name);
    return Vec3(p.row(static_cast<int>(it - map->names.begin())).transpose());
  };
  auto bone = [&](const std::string& name) { return st.JointPosition(sk.Find(name)); };
  const std::vector<std::pair<std::string, std::string>> expected = {
      {"pelvis", "Hips"},
      {"spine", "Spine"},
      {"chest", "Spine1"},
      {"neck", "Neck"},
      {"left_clavicle", "LeftShoulder"},
      {"left_shoulder", "LeftArm"},
      {"left_elbow", "LeftForeArm"},
      {"left_wrist", "LeftHand"},
      {"left_hip", "LeftUpLeg"},
      {"left_knee", "LeftLeg"},
      {"left_ankle", "LeftFoot"},
      {"left_toe", "LeftToeBase"},
      {"right_shoulder", "RightArm"},
      {"right_knee", "RightLeg"},
      {"right_toe", "RightToeBase"}};
  for (const auto& [canonical, b] : expected) {
    EXPECT_LT((at(canonical) - bone(b)).norm(), 1e-12) << canonical << " <- " << b;
  }
  // The head centre: the site LoadMakeHumanBody puts there, at any pose.
  const Vec3 centre = SitePosition(sk, st, sk.FindSite("Head_centre"));
  EXPECT_LT((at("head") - centre).norm(), 1e-12);
  EXPECT_GT((at("head") - bone("Head")).norm(), 0.05);
}

TEST(MakeHumanCanonicalMap, NamesWhatIsMissing) {
  const Result<CanonicalJointMap> no_foot =
      MakeHumanCanonicalMap(MakeHumanLikeSkeleton(true, false));
  ASSERT_FALSE(no_foot.ok());
  EXPECT_NE(no_foot.status().message().find("'LeftFoot'"), std::string::npos)
      << no_foot.status().ToString();
  const Result<CanonicalJointMap> no_site = MakeHumanCanonicalMap(MakeHumanLikeSkeleton(false));
  ASSERT_FALSE(no_site.ok());
  EXPECT_NE(no_site.status().message().find("'Head_centre'"), std::string::npos)
      << no_site.status().ToString();
  const Result<CanonicalJointMap> canonical = MakeHumanCanonicalMap(MakeCanonicalSkeleton());
  EXPECT_EQ(canonical.status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mocap
