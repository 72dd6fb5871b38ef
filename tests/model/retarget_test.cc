#include "model/retarget.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <numeric>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "model/makehuman.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

double Mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

double Max(const std::vector<double>& v) {
  return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end());
}

TEST(Retarget, DetectsTheNamingOfEachCmuFile) {
  const std::pair<const char*, BvhNaming> files[] = {
      {"bvh/cmu/12_03.bvh", BvhNaming::kMotionBuilder},
      {"bvh/cmu/131_01.bvh", BvhNaming::k3dsMax},
      {"bvh/cmu/02_02.bvh", BvhNaming::kDaz}};
  const Skeleton canonical = MakeCanonicalSkeleton();
  for (const auto& [file, naming] : files) {
    MOCAP_REQUIRE_SHARED_FILE(path, file);
    const Result<BvhMotion> m = ReadBvh(path);
    ASSERT_TRUE(m.ok());
    EXPECT_EQ(DetectBvhNaming(*m), naming) << file;
    const BvhJointMap map = BuiltInJointMap(naming);
    // Every canonical joint is mapped except the DAZ toes, which that skeleton lacks.
    for (const std::string& j : CanonicalJointNames()) {
      const bool daz_toe = naming == BvhNaming::kDaz && j.find("_toe") != std::string::npos;
      EXPECT_EQ(map.count(j), daz_toe ? 0u : 1u) << file << " " << j;
    }
    const Status s = CheckJointMap(map, canonical, *m, "built-in map");
    EXPECT_TRUE(s.ok()) << s.ToString();
    // The other namings do not fit this file.
    for (BvhNaming other : {BvhNaming::kMotionBuilder, BvhNaming::k3dsMax, BvhNaming::kDaz}) {
      if (other != naming) {
        EXPECT_FALSE(CheckJointMap(BuiltInJointMap(other), canonical, *m, "map").ok());
      }
    }
  }
}

TEST(Retarget, UserMapFromJsonAndItsErrors) {
  const std::filesystem::path dir = testing::ScratchDir("retarget_json");
  {
    std::ofstream(dir / "map.json") << R"({"pelvis": "Hips", "left_hip": "LeftUpLeg"})";
    std::ofstream(dir / "broken.json") << R"({"pelvis": "Hips", )";
    std::ofstream(dir / "number.json") << R"({"pelvis": 3})";
  }
  const Result<BvhJointMap> map = ReadJointMapJson(dir / "map.json");
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  EXPECT_EQ(map->size(), 2u);
  EXPECT_EQ(map->at("left_hip"), "LeftUpLeg");
  const Result<BvhJointMap> broken = ReadJointMapJson(dir / "broken.json");
  ASSERT_FALSE(broken.ok());
  EXPECT_NE(broken.status().message().find("broken.json"), std::string::npos);
  const Result<BvhJointMap> number = ReadJointMapJson(dir / "number.json");
  ASSERT_FALSE(number.ok());
  EXPECT_NE(number.status().message().find("\"pelvis\""), std::string::npos);
  EXPECT_FALSE(ReadJointMapJson(dir / "absent.json").ok());

  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/12_03.bvh");
  const Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok());
  const Skeleton canonical = MakeCanonicalSkeleton();
  // A source joint the file lacks, and a target joint the skeleton lacks, are named.
  BvhJointMap bad = BuiltInJointMap(BvhNaming::kMotionBuilder);
  bad["left_knee"] = "LeftKnee";
  RetargetOptions o;
  o.joint_map = bad;
  o.joint_map_name = "walk_map.json";
  Result<RetargetResult> r = RetargetBvh(*m, canonical, o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("walk_map.json"), std::string::npos);
  EXPECT_NE(r.status().message().find("'LeftKnee'"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("'left_knee'"), std::string::npos);
  bad = BuiltInJointMap(BvhNaming::kMotionBuilder);
  bad["left_kneee"] = "LeftLeg";
  o.joint_map = bad;
  r = RetargetBvh(*m, canonical, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("'left_kneee'"), std::string::npos) << r.status().message();
  // A map without the legs cannot set the scale or the floor.
  bad = BuiltInJointMap(BvhNaming::kMotionBuilder);
  bad.erase("right_ankle");
  o.joint_map = bad;
  r = RetargetBvh(*m, canonical, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("right_ankle"), std::string::npos) << r.status().message();
}

// CMU's toe joints sit a little below the ankle, MakeHuman's ball of the foot near the sole.
// Retargeted onto MakeHuman, a CMU foot standing still on the floor must stand flat: in the
// frames where the target's ankle and toe joints are both still (a foot flat on the floor), the
// ankle-to-toe pitch is the rest pose's and the toe joint is at its rest height above the sole.
// Copying the source's direction and ankle height gave median pitch errors of 13.8 and 16.0
// degrees (toes up, the heel through the floor); measured now: 1.0 and 1.7 degrees.
TEST(Retarget, PlantedFeetStandFlatOnARigWithAnotherFoot) {
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/12_03.bvh");
  MOCAP_REQUIRE_SHARED_FILE(base, "makehuman/base.obj");
  MakeHumanOptions mo;
  mo.data_dir = base.parent_path().string();
  const Result<MakeHumanBody> mh = LoadMakeHumanBody(mo);
  ASSERT_TRUE(mh.ok()) << mh.status().ToString();
  const Skeleton& sk = mh->model.skeleton;
  const Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  const Result<RetargetResult> r = RetargetBvh(*m, sk);  // MakeHuman's rig is named like CMU's
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const int n = static_cast<int>(r->poses.size());
  std::vector<KinematicState> st;
  for (const auto& q : r->poses) st.push_back(ForwardKinematics(sk, q));
  const KinematicState rest = ForwardKinematics(sk, Eigen::VectorXd::Zero(sk.num_dofs()));
  auto pitch = [](const Vec3& d) { return std::atan2(d.z(), d.head<2>().norm()); };
  const double fps = 1.0 / m->frame_time;
  const int k = std::max(1, static_cast<int>(std::lround(0.05 * fps)));
  for (const char* side : {"Left", "Right"}) {
    const int ankle = sk.Find(std::string(side) + "Foot");
    const int toe = sk.Find(std::string(side) + "ToeBase");
    ASSERT_GE(ankle, 0);
    ASSERT_GE(toe, 0);
    const double rest_pitch = pitch(rest.JointPosition(toe) - rest.JointPosition(ankle));
    std::vector<double> pitch_error, toe_height;
    for (int f = k; f + k < n; ++f) {
      auto speed = [&](int j) {
        return (st[f + k].JointPosition(j) - st[f - k].JointPosition(j)).head<2>().norm() * fps /
               (2.0 * k);
      };
      if (speed(ankle) >= 0.1 || speed(toe) >= 0.1) continue;
      pitch_error.push_back(
          std::abs(pitch(st[f].JointPosition(toe) - st[f].JointPosition(ankle)) - rest_pitch));
      toe_height.push_back(st[f].JointPosition(toe).z() - rest.JointPosition(toe).z());
    }
    std::vector<double> abs_height;
    for (double h : toe_height) abs_height.push_back(std::abs(h));
    std::nth_element(pitch_error.begin(), pitch_error.begin() + pitch_error.size() / 2,
                     pitch_error.end());
    std::nth_element(abs_height.begin(), abs_height.begin() + abs_height.size() / 2,
                     abs_height.end());
    ASSERT_GT(static_cast<int>(pitch_error.size()), n / 10) << side << ": no flat-foot frames";
    const double median_pitch = pitch_error[pitch_error.size() / 2];
    const double median_height = abs_height[abs_height.size() / 2];
    std::cout << "[ measured ] 12_03 -> MakeHuman, " << side << " foot: " << pitch_error.size()
              << " flat-foot frames, median pitch error " << median_pitch * 180 / kPi
              << " deg, median toe height off rest " << median_height * 100 << " cm, ankle lift "
              << r->ankle_lift * 100 << " cm\n";
    EXPECT_LT(median_pitch, Deg(4)) << side;
    EXPECT_LT(median_height, 0.01) << side;
  }
}

// Retargeting a file onto its own skeleton (named like the source, found by the identical-name
// map) must give the source's motion back: every term can be met exactly, so the residual is at
// the solver's tolerance and the joints sit where the file puts them (up to the floor shift).
TEST(Retarget, OntoItsOwnSkeletonReproducesTheMotion) {
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/12_03.bvh");
  const Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok());
  BvhImportOptions io;
  io.scale = 0.0564;
  const Result<BvhSkeletonMotion> own = BvhToSkeleton(*m, io);
  ASSERT_TRUE(own.ok());
  // Without the floor terms, which would hold the feet to the target's rest-pose sole heights
  // (for this skeleton those of CMU's rest pose, not of a standing foot).
  RetargetOptions o;
  o.contact_weight = 0.0;
  o.fit_floor_slope = false;
  const Result<RetargetResult> r = RetargetBvh(*m, own->skeleton, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->joint_map.size(), static_cast<size_t>(m->num_joints() + 7));
  EXPECT_NEAR(r->scale, 0.0564, 1e-12);
  const double shift = r->target_sole + r->ankle_lift - r->scale * r->source_floor;
  double worst = 0.0;
  for (int f = 0; f < m->num_frames(); ++f) {
    const KinematicState a = ForwardKinematics(own->skeleton, own->poses[f]);
    const KinematicState b = ForwardKinematics(own->skeleton, r->poses[f]);
    for (int j = 0; j < own->skeleton.num_joints(); ++j) {
      worst = std::max(worst, (a.JointPosition(j) + Vec3(0, 0, shift) - b.JointPosition(j)).norm());
    }
  }
  std::cout << "[ measured ] self-retarget: worst joint error " << worst * 1000
            << " mm, mean residual " << Mean(r->residual) * 1000 << " mm\n";
  // 1 mm: the LM stops on a relative cost decrease of 1e-10, far below this.
  EXPECT_LT(worst, 1e-3);
  EXPECT_LT(Max(r->residual), 1e-3);
}

// Foot height at contact: the lowest of the toe joint, heel site and toe-tip site above the
// template's own rest-pose sole height (the lowest of the three at rest). A foot is in contact
// where its horizontal speed (of the mean of those three points, over +-50 ms, which averages
// out the few millimetres of frame-to-frame noise of the captures) is below 0.2 m/s: a walking
// foot in swing moves at 2 to 5 m/s, a planted foot nearly not at all.
struct FootStats {
  std::vector<double> contact_heights;
  int frames = 0;
};

FootStats MeasureFeet(const Skeleton& sk, const std::vector<Eigen::VectorXd>& poses, double fps) {
  FootStats stats;
  const int n = static_cast<int>(poses.size());
  std::vector<KinematicState> st;
  for (const auto& q : poses) st.push_back(ForwardKinematics(sk, q));
  for (const char* side : {"left_", "right_"}) {
    const std::string p = side;
    const int toe = sk.Find(p + "toe");
    const int heel = sk.FindSite(p + "heel");
    const int tip = sk.FindSite(p + "toe_tip");
    auto points = [&](const KinematicState& s) {
      return std::array<Vec3, 3>{s.JointPosition(toe), SitePosition(sk, s, heel),
                                 SitePosition(sk, s, tip)};
    };
    const KinematicState rest = ForwardKinematics(sk, Eigen::VectorXd::Zero(sk.num_dofs()));
    double rest_sole = std::numeric_limits<double>::infinity();
    for (const Vec3& v : points(rest)) rest_sole = std::min(rest_sole, v.z());
    const int k = std::max(1, static_cast<int>(std::lround(0.05 * fps)));
    for (int f = k; f + k < n; ++f) {
      Vec3 before = Vec3::Zero(), after = Vec3::Zero();
      for (const Vec3& v : points(st[f - k])) before += v / 3.0;
      for (const Vec3& v : points(st[f + k])) after += v / 3.0;
      const double speed = (after - before).head<2>().norm() * fps / (2.0 * k);
      if (speed >= 0.2) continue;
      double low = std::numeric_limits<double>::infinity();
      for (const Vec3& v : points(st[f])) low = std::min(low, v.z());
      stats.contact_heights.push_back(low - rest_sole);
    }
  }
  stats.frames = n;
  return stats;
}

TEST(Retarget, WalkOntoTheTemplateKeepsFeetOnTheFloor) {
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/12_03.bvh");
  const Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok());
  const Skeleton sk = MakeCanonicalSkeleton();
  const Result<RetargetResult> r = RetargetBvh(*m, sk);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(static_cast<int>(r->poses.size()), m->num_frames());
  EXPECT_EQ(r->naming, BvhNaming::kMotionBuilder);
  EXPECT_NEAR(r->fps, 120.0, 1e-3);
  const FootStats feet = MeasureFeet(sk, r->poses, r->fps);
  std::vector<double> abs_heights;
  for (double h : feet.contact_heights) abs_heights.push_back(std::abs(h));
  std::cout << "[ measured ] 12_03 -> template: scale " << r->scale << " m/unit, floor "
            << r->source_floor << " units, contact frames " << feet.contact_heights.size()
            << ", foot height at contact mean " << Mean(feet.contact_heights) * 100
            << " cm, max |h| " << Max(abs_heights) * 100 << " cm; residual mean "
            << Mean(r->residual) * 1000 << " mm, max " << Max(r->residual) * 1000
            << " mm; iterations mean "
            << Mean(std::vector<double>(r->iterations.begin(), r->iterations.end())) << "\n";
  // A walk has both feet planted for a good part of the time.
  EXPECT_GT(static_cast<int>(feet.contact_heights.size()), m->num_frames() / 2);
  // The requirement: foot height at contact within 2 cm.
  EXPECT_LT(Max(abs_heights), 0.02);
  // The residual is what the template cannot match: CMU's thigh is 43% of its leg, the
  // template's 50%, so with the ankle on its goal the knee is off its direction by 1 to 2 cm;
  // the hips are 7 cm further apart; knees and elbows are hinges. A mean of 1 cm per term (a
  // fortieth of a leg) and 1.5 cm in the worst frame bound that with some margin; a wrong
  // basin or a broken Jacobian gives several centimetres.
  EXPECT_LT(Mean(r->residual), 0.01);
  EXPECT_LT(Max(r->residual), 0.015);
  for (size_t f = 0; f < r->poses.size(); ++f) EXPECT_GT(r->iterations[f], 0);

  // Without the floor terms the feet follow the source's foot points, which are not its soles:
  // the contact heights then spread further.
  RetargetOptions no_floor;
  no_floor.contact_weight = 0.0;
  const Result<RetargetResult> free_feet = RetargetBvh(*m, sk, no_floor);
  ASSERT_TRUE(free_feet.ok());
  const FootStats loose = MeasureFeet(sk, free_feet->poses, free_feet->fps);
  std::vector<double> loose_heights;
  for (double h : loose.contact_heights) loose_heights.push_back(std::abs(h));
  std::cout << "[ measured ] without floor terms: max |h| at contact " << Max(loose_heights) * 100
            << " cm\n";
  EXPECT_GT(Max(loose_heights), Max(abs_heights) + 0.005);
}

// Heading of a world rotation whose rest frame faces -Y: the angle of its forward axis in the
// floor plane.
double Heading(const Mat3& world_from_joint) {
  const Vec3 forward = world_from_joint * Vec3(0, -1, 0);
  return std::atan2(forward.y(), forward.x());
}

double AngleDifference(double a, double b) { return std::abs(std::remainder(a - b, 2.0 * kPi)); }

// Every file retargets onto the template: poses inside the joint limits, the feet on the floor
// at contact, the actor's heading and path kept.
TEST(Retarget, AllThreeFilesOntoTheTemplate) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const Eigen::VectorXd lo = sk.LowerBounds(), hi = sk.UpperBounds();
  for (const char* file : {"bvh/cmu/12_03.bvh", "bvh/cmu/131_01.bvh", "bvh/cmu/02_02.bvh"}) {
    MOCAP_REQUIRE_SHARED_FILE(path, file);
    const Result<BvhMotion> m = ReadBvh(path);
    ASSERT_TRUE(m.ok());
    const Result<RetargetResult> r = RetargetBvh(*m, sk);
    ASSERT_TRUE(r.ok()) << file << ": " << r.status().ToString();
    ASSERT_EQ(static_cast<int>(r->poses.size()), m->num_frames());
    ASSERT_EQ(r->residual.size(), r->poses.size());
    for (const Eigen::VectorXd& q : r->poses) {
      ASSERT_TRUE(q.allFinite());
      EXPECT_LE((q - q.cwiseMax(lo).cwiseMin(hi)).cwiseAbs().maxCoeff(), 1e-12) << file;
    }
    // Heading and path: the template's pelvis turns and travels like the source's hips.
    const Mat3 A = WorldFromBvhAxes(true);
    const int hips = m->Find(r->joint_map.at("pelvis"));
    std::vector<double> heading_error;
    double worst_path = 0.0;
    for (int f = 0; f < m->num_frames(); f += 5) {
      const std::vector<Eigen::Matrix4d> g = BvhGlobalTransforms(*m, f);
      const KinematicState st = ForwardKinematics(sk, r->poses[f]);
      const Mat3 source_rotation = A * g[hips].block<3, 3>(0, 0) * A.transpose();
      heading_error.push_back(
          AngleDifference(Heading(source_rotation), Heading(st.world_from_joint[0].linear())));
      const Vec3 source_hips = 0.5 * A *
                               (g[m->Find(r->joint_map.at("left_hip"))].block<3, 1>(0, 3) +
                                g[m->Find(r->joint_map.at("right_hip"))].block<3, 1>(0, 3));
      const Vec3 target_hips =
          0.5 * (st.JointPosition(sk.Find("left_hip")) + st.JointPosition(sk.Find("right_hip")));
      worst_path =
          std::max(worst_path, (r->scale * source_hips.head<2>() - target_hips.head<2>()).norm());
    }
    const FootStats feet = MeasureFeet(sk, r->poses, r->fps);
    std::vector<double> abs_heights;
    for (double h : feet.contact_heights) abs_heights.push_back(std::abs(h));
    std::cout << "[ measured ] " << file << ": naming " << BvhNamingName(r->naming) << ", scale "
              << r->scale << " m/unit, floor slope " << r->source_floor_slope.norm()
              << ", ankle lift " << r->ankle_lift * 100 << " cm, residual mean "
              << Mean(r->residual) * 1000 << " mm max " << Max(r->residual) * 1000
              << " mm, heading error mean " << Mean(heading_error) * 180 / kPi << " deg max "
              << Max(heading_error) * 180 / kPi << " deg, hips path error max " << worst_path * 1000
              << " mm, contact frames " << feet.contact_heights.size() << " foot height mean "
              << Mean(feet.contact_heights) * 100 << " cm max |h| " << Max(abs_heights) * 100
              << " cm\n";
    // The pelvis's heading follows the hips' to a few degrees (the template's pelvis is also
    // pulled by its hips and spine, which the actor's skeleton places differently).
    EXPECT_LT(Mean(heading_error), Deg(5)) << file;
    EXPECT_LT(Max(heading_error), Deg(20)) << file;
    // The hips' midpoint is the anchor: off by at most a centimetre or three where the legs
    // cannot reach (the horizontal leveling of a tilted floor moves it by under a millimetre).
    // Measured: 24.6, 30.6 and 24.6 mm. The bound was 3 cm at 28.9 mm for 131_01 before the
    // feet were turned flat onto the target's sole with the ankles at its height, which holds
    // the legs a little shorter where they stretch.
    EXPECT_LT(worst_path, 0.035) << file;
    // The mean residual: what proportions (CMU's thigh is 43% of its leg, the template's 50%),
    // hinge knees and elbows and the limits leave; 1.5 cm is about a tenth of a segment.
    EXPECT_LT(Mean(r->residual), 0.015) << file;
    EXPECT_GT(static_cast<int>(feet.contact_heights.size()), m->num_frames() / 3) << file;
    EXPECT_LT(Max(abs_heights), 0.02) << file;
  }
}

// A user map read from JSON gives the same motion as the built-in map it copies.
TEST(Retarget, UserMapFromJsonRetargetsLikeTheBuiltInMap) {
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/02_02.bvh");
  Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok());
  m->frames.conservativeResize(60, Eigen::NoChange);
  const BvhJointMap builtin = BuiltInJointMap(BvhNaming::kDaz);
  std::string json = "{";
  for (const auto& [t, s] : builtin)
    json += (json.size() > 1 ? ", \"" : "\"") + t + "\": \"" + s + "\"";
  json += "}";
  const std::filesystem::path file = testing::ScratchDir("retarget_user_map") / "daz.json";
  std::ofstream(file) << json;
  const Result<BvhJointMap> user = ReadJointMapJson(file);
  ASSERT_TRUE(user.ok()) << user.status().ToString();
  EXPECT_EQ(*user, builtin);
  const Skeleton sk = MakeCanonicalSkeleton();
  RetargetOptions o;
  o.joint_map = *user;
  o.joint_map_name = file.string();
  const Result<RetargetResult> a = RetargetBvh(*m, sk, o);
  const Result<RetargetResult> b = RetargetBvh(*m, sk);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok());
  ASSERT_EQ(a->poses.size(), b->poses.size());
  for (size_t f = 0; f < a->poses.size(); ++f) EXPECT_EQ(a->poses[f], b->poses[f]);
  // A scale given is used as it is.
  o.scale = 0.0105;
  const Result<RetargetResult> c = RetargetBvh(*m, sk, o);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->scale, 0.0105);
}

TEST(Retarget, OptionsAndSourcesThatCannotWork) {
  RetargetOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.max_iterations = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = RetargetOptions();
  o.foot_weight = -1;
  EXPECT_FALSE(o.Validate().ok());
  o = RetargetOptions();
  o.floor_percentile = 101;
  EXPECT_FALSE(o.Validate().ok());
  // A source with unknown names onto the template cannot be mapped automatically.
  const Result<BvhMotion> m = ParseBvh(R"(HIERARCHY
ROOT body
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  End Site
  {
    OFFSET 0 10 0
  }
}
MOTION
Frames: 1
Frame Time: 0.1
0 0 0 0 0 0
)",
                                       "tiny.bvh");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(DetectBvhNaming(*m), BvhNaming::kUnknown);
  const Result<RetargetResult> r = RetargetBvh(*m, MakeCanonicalSkeleton());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("joint map"), std::string::npos) << r.status().message();
}

}  // namespace
}  // namespace mocap
