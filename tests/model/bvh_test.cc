#include "model/bvh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <iterator>
#include <random>
#include <set>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "tests/support/test_data.h"

#include "tests/support/random_pose.h"

namespace mocap {
namespace {

const char* const kCmuFiles[] = {"bvh/cmu/12_03.bvh", "bvh/cmu/131_01.bvh", "bvh/cmu/02_02.bvh"};

// A small file exercising what the CMU files do not: position channels on a child, a joint
// without channels, two rotation channels, a non-standard order and an unnamed End Site.
const char* const kSmallBvh = R"(HIERARCHY
ROOT root
{
  OFFSET 1 2 3
  CHANNELS 6 Zposition Xposition Yposition Yrotation Xrotation Zrotation
  JOINT arm
  {
    OFFSET 10 0 0
    CHANNELS 2 Xrotation Zrotation
    JOINT hand
    {
      OFFSET 5 0 0
      CHANNELS 4 Xposition Yposition Zposition Yrotation
      End Site
      {
        OFFSET 2 0 0
      }
    }
  }
  JOINT fixed
  {
    OFFSET 0 -4 0
    CHANNELS 0
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
0 0 0 0 0 0 0 0 0.5 0.25 -1 0
1 2 3 10 20 30 40 50 0.5 0.25 -1 60
-1 -2 -3 -10 -20 -30 -40 -50 0.5 0.25 -1 -60
)";

Result<BvhMotion> ReadShared(const std::filesystem::path& path) { return ReadBvh(path); }

TEST(Bvh, ParsesTheCmuFilesAsDescribed) {
  struct Expected {
    const char* file;
    int joints;
    int frames;
    const char* root;
    double unit;
  };
  const Expected expected[] = {{"bvh/cmu/12_03.bvh", 31, 566, "Hips", 0.0564},
                               {"bvh/cmu/131_01.bvh", 31, 994, "Hips", 0.0564},
                               {"bvh/cmu/02_02.bvh", 43, 299, "hip", 0.01}};
  for (const Expected& e : expected) {
    MOCAP_REQUIRE_SHARED_FILE(path, e.file);
    const Result<BvhMotion> m = ReadShared(path);
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    EXPECT_TRUE(m->Validate().ok()) << m->Validate().ToString();
    EXPECT_EQ(m->num_joints(), e.joints) << e.file;
    EXPECT_EQ(m->num_frames(), e.frames) << e.file;
    EXPECT_EQ(m->joints[0].name, e.root) << e.file;
    EXPECT_NEAR(m->frame_time, 1.0 / 120.0, 1e-6) << e.file;
    EXPECT_EQ(m->joints[0].channels.size(), 6u);
    EXPECT_DOUBLE_EQ(EstimateBvhUnit(*m), e.unit) << e.file;
  }
  // 131_01 mixes orders: legs Z Y X, arms Z X Y.
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/131_01.bvh");
  const Result<BvhMotion> m = ReadBvh(path);
  ASSERT_TRUE(m.ok());
  const BvhJoint& knee = m->joints[m->Find("LeftKnee")];
  const BvhJoint& elbow = m->joints[m->Find("LeftElbow")];
  EXPECT_EQ(knee.channels[1], BvhChannel::kYrotation);
  EXPECT_EQ(elbow.channels[1], BvhChannel::kXrotation);
  EXPECT_TRUE(m->joints[m->Find("LeftToe")].has_end_site);
  EXPECT_NEAR(m->joints[m->Find("LeftToe")].end_site.z(), 1.13491, 1e-12);
}

// (a) read -> write -> read keeps the hierarchy and every channel. The writer keeps 8 decimals
// (error <= 5e-9); 1e-4 is the required round-trip accuracy.
TEST(Bvh, RoundTripOfTheCmuFilesKeepsEveryChannel) {
  for (const char* file : kCmuFiles) {
    MOCAP_REQUIRE_SHARED_FILE(path, file);
    const Result<BvhMotion> a = ReadBvh(path);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    const std::filesystem::path out = testing::ScratchDir("bvh_round_trip") / path.filename();
    ASSERT_TRUE(WriteBvh(*a, out).ok());
    const Result<BvhMotion> b = ReadBvh(out);
    ASSERT_TRUE(b.ok()) << b.status().ToString();
    ASSERT_EQ(a->num_joints(), b->num_joints());
    for (int j = 0; j < a->num_joints(); ++j) {
      EXPECT_EQ(a->joints[j].name, b->joints[j].name);
      EXPECT_EQ(a->joints[j].parent, b->joints[j].parent);
      EXPECT_EQ(a->joints[j].channels, b->joints[j].channels) << a->joints[j].name;
      EXPECT_EQ(a->joints[j].has_end_site, b->joints[j].has_end_site);
      EXPECT_LT((a->joints[j].offset - b->joints[j].offset).cwiseAbs().maxCoeff(), 1e-6);
      EXPECT_LT((a->joints[j].end_site - b->joints[j].end_site).cwiseAbs().maxCoeff(), 1e-6);
    }
    EXPECT_DOUBLE_EQ(a->frame_time, b->frame_time);
    ASSERT_EQ(a->frames.rows(), b->frames.rows());
    ASSERT_EQ(a->frames.cols(), b->frames.cols());
    const double worst = (a->frames - b->frames).cwiseAbs().maxCoeff();
    EXPECT_LT(worst, 1e-4) << file;
    EXPECT_LE(worst, 5.01e-9) << file << ": the writer rounds to 8 decimals";
  }
}

// (b) our kinematics on the converted skeleton reproduce the file's own evaluation. Both are
// exact products of rotations in double precision: 1e-6 m leaves room only for rounding.
TEST(Bvh, ConvertedSkeletonReproducesTheFilesJointPositions) {
  for (const char* file : kCmuFiles) {
    MOCAP_REQUIRE_SHARED_FILE(path, file);
    const Result<BvhMotion> m = ReadBvh(path);
    ASSERT_TRUE(m.ok());
    const Result<BvhSkeletonMotion> sm = BvhToSkeleton(*m);
    ASSERT_TRUE(sm.ok()) << sm.status().ToString();
    const Skeleton& sk = sm->skeleton;
    ASSERT_EQ(sk.num_joints(), m->num_joints());
    ASSERT_EQ(static_cast<int>(sm->poses.size()), m->num_frames());
    ASSERT_EQ(static_cast<int>(sk.sites().size()), static_cast<int>(m->EndSiteJoints().size()));
    EXPECT_NEAR(sm->fps, 120.0, 1e-3);
    const Mat3 A = WorldFromBvhAxes(true);
    double worst = 0.0;
    int checked = 0;
    for (int f = 0; f < m->num_frames(); f += 7) {
      const Points3 bvh = BvhJointPositions(*m, f);
      const Points3 ends = BvhEndSitePositions(*m, f);
      const KinematicState st = ForwardKinematics(sk, sm->poses[f]);
      for (int j = 0; j < sk.num_joints(); ++j) {
        const Vec3 expected = sm->scale * (A * bvh.row(j).transpose());
        worst = std::max(worst, (st.JointPosition(j) - expected).norm());
      }
      for (int k = 0; k < ends.rows(); ++k) {
        const Vec3 expected = sm->scale * (A * ends.row(k).transpose());
        worst = std::max(worst, (SitePosition(sk, st, k) - expected).norm());
      }
      ++checked;
    }
    EXPECT_GT(checked, 40);
    std::cout << "[ measured ] " << file << ": worst joint/End Site difference " << worst
              << " m over " << checked << " frames\n";
    EXPECT_LT(worst, 1e-6) << file;
    // The motion is a real one: the figure moves and stands upright in Z-up metres.
    const KinematicState st0 = ForwardKinematics(sk, sm->poses[0]);
    const int head =
        sk.Find(std::string(file).find("02_02") != std::string::npos ? "head" : "Head");
    ASSERT_GE(head, 0);
    EXPECT_GT(st0.JointPosition(head).z() - st0.JointPosition(0).z(), 0.3) << file;
  }
}

TEST(Bvh, SmallFileCoversChannelVariants) {
  const Result<BvhMotion> m = ParseBvh(kSmallBvh, "small.bvh");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  ASSERT_EQ(m->num_joints(), 4);
  EXPECT_EQ(m->num_channels(), 12);
  EXPECT_EQ(m->ChannelOffsets(), (std::vector<int>{0, 6, 8, 12}));
  EXPECT_EQ(m->joints[3].name, "fixed");
  EXPECT_TRUE(m->joints[3].channels.empty());
  // Frame 1 evaluated by hand: the root's position channels are in the order Z X Y.
  const Points3 p = BvhJointPositions(*m, 1);
  EXPECT_LT((p.row(0).transpose() - Vec3(1 + 2, 2 + 3, 3 + 1)).norm(), 1e-12);
  // The arm's position: root rotation Ry(10) Rx(20) Rz(30) applied to (10, 0, 0).
  const Mat3 r0 = AxisAngle(Vec3::UnitY(), Deg(10)) * AxisAngle(Vec3::UnitX(), Deg(20)) *
                  AxisAngle(Vec3::UnitZ(), Deg(30));
  const Vec3 arm = Vec3(3, 5, 4) + r0 * Vec3(10, 0, 0);
  EXPECT_LT((p.row(1).transpose() - arm).norm(), 1e-12);
  const Mat3 r1 = r0 * AxisAngle(Vec3::UnitX(), Deg(40)) * AxisAngle(Vec3::UnitZ(), Deg(50));
  const Vec3 hand = arm + r1 * Vec3(5 + 0.5, 0.25, -1);
  EXPECT_LT((p.row(2).transpose() - hand).norm(), 1e-12);
  const Points3 e = BvhEndSitePositions(*m, 1);
  ASSERT_EQ(e.rows(), 2);
  const Mat3 r2 = r1 * AxisAngle(Vec3::UnitY(), Deg(60));
  EXPECT_LT((e.row(0).transpose() - (hand + r2 * Vec3(2, 0, 0))).norm(), 1e-12);

  // Conversion: constant position channels fold into the offset, the channel-less joint is
  // locked, two rotation channels make a universal joint.
  BvhImportOptions o;
  o.scale = 0.01;
  const Result<BvhSkeletonMotion> sm = BvhToSkeleton(*m, o);
  ASSERT_TRUE(sm.ok()) << sm.status().ToString();
  const Skeleton& sk = sm->skeleton;
  EXPECT_EQ(sk.joint(1).type, JointType::kUniversal);
  EXPECT_EQ(sk.joint(2).type, JointType::kHinge);
  EXPECT_EQ(sk.joint(3).type, JointType::kHinge);
  EXPECT_EQ(sk.joint(3).lower[0], 0.0);
  EXPECT_EQ(sk.joint(3).upper[0], 0.0);
  EXPECT_EQ(sk.sites()[0].name, "hand_end");
  const Mat3 A = WorldFromBvhAxes(true);
  for (int f = 0; f < 3; ++f) {
    const Points3 bvh = BvhJointPositions(*m, f);
    const KinematicState st = ForwardKinematics(sk, sm->poses[f]);
    for (int j = 0; j < 4; ++j) {
      EXPECT_LT((st.JointPosition(j) - 0.01 * (A * bvh.row(j).transpose())).norm(), 1e-12);
    }
  }
  // An animated child position channel cannot be a rotational joint.
  BvhMotion animated = *m;
  animated.frames(2, 8) = 0.75;
  const Result<BvhSkeletonMotion> bad = BvhToSkeleton(animated, o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("'hand'"), std::string::npos) << bad.status().message();
  EXPECT_NE(bad.status().message().find("Xposition is animated"), std::string::npos);
}

using testing::RandomPose;

// (c) our skeleton -> BVH file -> our skeleton keeps every joint's world position. The file keeps
// 8 decimals of its units and of degrees: <= 5e-9 m per offset even in metres and 9e-11 rad per
// angle, far below the required 1e-6 m.
TEST(Bvh, CanonicalSkeletonThroughAFileKeepsJointPositions) {
  const Skeleton sk = MakeCanonicalSkeleton();
  std::mt19937 rng(2024);
  std::vector<Eigen::VectorXd> poses;
  for (int f = 0; f < 40; ++f) poses.push_back(RandomPose(sk, rng));
  // A slow continuous motion too, whose angles must come out continuous.
  for (int f = 0; f < 40; ++f) {
    Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
    q[3] = 0.2 * f;  // the root turns round more than once
    q[sk.dof_offset(sk.Find("left_elbow"))] = Deg(3.0 * f);
    poses.push_back(q);
  }
  struct Case {
    BvhUpAxis up;
    const char* order;
    double units;
  };
  for (const Case c : {Case{BvhUpAxis::kY, "ZXY", 100.0}, Case{BvhUpAxis::kY, "XYZ", 100.0},
                       Case{BvhUpAxis::kZ, "YZX", 1.0}, Case{BvhUpAxis::kY, "ZYX", 39.37}}) {
    BvhExportOptions eo;
    eo.up = c.up;
    eo.rotation_order = c.order;
    eo.units_per_metre = c.units;
    const Result<BvhMotion> exported = SkeletonToBvh(sk, poses, 30.0, eo);
    ASSERT_TRUE(exported.ok()) << exported.status().ToString();
    const std::filesystem::path file = testing::ScratchDir("bvh_export") / "canonical.bvh";
    ASSERT_TRUE(WriteBvh(*exported, file).ok());
    const Result<BvhMotion> read = ReadBvh(file);
    ASSERT_TRUE(read.ok()) << read.status().ToString();
    EXPECT_EQ(read->num_joints(), sk.num_joints());
    EXPECT_EQ(read->EndSiteJoints().size(), 5u);  // the leaves: head, wrists, toes
    BvhImportOptions io;
    io.scale = 1.0 / c.units;
    io.y_up_to_z_up = c.up == BvhUpAxis::kY;
    const Result<BvhSkeletonMotion> back = BvhToSkeleton(*read, io);
    ASSERT_TRUE(back.ok()) << back.status().ToString();
    EXPECT_NEAR(back->fps, 30.0, 1e-9);
    double worst = 0.0;
    for (size_t f = 0; f < poses.size(); ++f) {
      const KinematicState a = ForwardKinematics(sk, poses[f]);
      const KinematicState b = ForwardKinematics(back->skeleton, back->poses[f]);
      for (int j = 0; j < sk.num_joints(); ++j) {
        const int k = back->skeleton.Find(sk.joint(j).name);
        ASSERT_GE(k, 0) << sk.joint(j).name;
        worst = std::max(worst, (a.JointPosition(j) - b.JointPosition(k)).norm());
      }
      // Sites on leaf joints come back as End Sites.
      for (const char* site : {"head_top", "left_toe_tip", "right_hand_tip"}) {
        const int s = sk.FindSite(site);
        const int joint = back->skeleton.Find(sk.joint(sk.sites()[s].joint).name);
        const int t = back->skeleton.FindSite(sk.joint(sk.sites()[s].joint).name + "_end");
        ASSERT_GE(t, 0) << site;
        EXPECT_EQ(back->skeleton.sites()[t].joint, joint);
        worst =
            std::max(worst, (SitePosition(sk, a, s) - SitePosition(back->skeleton, b, t)).norm());
      }
    }
    std::cout << "[ measured ] export " << c.order << ", " << c.units
              << " units/m: worst joint/site difference " << worst << " m\n";
    EXPECT_LT(worst, 1e-6) << c.order;
    // Continuity: no jump of more than 90 degrees between the slow frames.
    const int root_col = 3;
    for (int f = 41; f < 80; ++f) {
      EXPECT_LT(std::abs(read->frames(f, root_col) - read->frames(f - 1, root_col)) +
                    std::abs(read->frames(f, root_col + 1) - read->frames(f - 1, root_col + 1)) +
                    std::abs(read->frames(f, root_col + 2) - read->frames(f - 1, root_col + 2)),
                90.0)
          << c.order << " frame " << f;
    }
  }
}

TEST(Bvh, EulerAnglesRecomposeInEveryOrder) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-kPi, kPi);
  const std::array<int, 3> orders[] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2},
                                       {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (const auto& order : orders) {
    for (int trial = 0; trial < 200; ++trial) {
      Vec3 angles(u(rng), u(rng) / 2, u(rng));
      if (trial == 0) angles[1] = kPi / 2;  // gimbal lock
      if (trial == 1) angles[1] = -kPi / 2;
      const Mat3 r = RotationFromEuler(angles, order);
      const Vec3 e = EulerFromRotation(r, order);
      EXPECT_LE(std::abs(e[1]), kPi / 2 + 1e-12);
      EXPECT_LT((RotationFromEuler(e, order) - r).norm(), 1e-9)
          << order[0] << order[1] << order[2] << " trial " << trial;
      // Near the previous angles, the previous angles themselves come back (mod nothing).
      const Vec3 near = angles + Vec3(0.01, -0.01, 0.01);
      const Vec3 g = EulerFromRotation(r, order, &near);
      if (std::abs(std::abs(angles[1]) - kPi / 2) > 1e-3) {
        EXPECT_LT((g - angles).norm(), 1e-9) << "trial " << trial;
      }
    }
  }
}

// (d) malformed input gives an error naming the file, the line and what was expected.
TEST(Bvh, MalformedInputNamesTheLine) {
  const std::string good = kSmallBvh;
  struct Case {
    std::string text;
    std::string expect;  // substrings of the message
    std::string expect2;
  };
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string t = good;
    const size_t p = t.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    return t.replace(p, from.size(), to);
  };
  const std::vector<Case> cases = {
      {good.substr(0, good.find("MOTION") - 3), "unexpected end of file", "'}'"},
      {good.substr(0, good.rfind("-1 -2 -3")), "truncated", "says 3 frames, the file has 2"},
      {replace("1 2 3 10 20 30 40 50 0.5 0.25 -1 60", "1 2 3 10 20 30 40 50 0.5 0.25 -1"),
       "small.bvh:34:", "expected 12 values"},
      {replace("CHANNELS 2 Xrotation Zrotation", "CHANNELS 2 Xrotation Wrotation"),
       "small.bvh:9:", "unknown channel 'Wrotation'"},
      {replace("1 2 3 10 20", "1 2 3 1O 20"), "small.bvh:34:", "expected a number, found '1O'"},
      {replace("Frames: 3", "Frames: 2"), "small.bvh:35:", "frame count mismatch"},
      {replace("Frames: 3", "Frames: 4"), "truncated", "says 4 frames"},
      {replace("OFFSET 10 0 0", "OFFSET 10 0 x"), "small.bvh:8:", "OFFSET z of joint 'arm'"},
      {replace("JOINT hand\n    {", "JOINT hand\n"), "small.bvh:12:", "expected '{'"},
      {replace("      }\n    }\n  }\n  JOINT fixed", "      }\n    }\n  JOINT fixed"),
       "small.bvh:", "expected '}'"},
      {replace("Frame Time: 0.04", "Frame Time: -0.04"), "small.bvh:32:", "positive frame time"},
      {replace("HIERARCHY", "HIERARCHIE"), "small.bvh:1:", "expected 'HIERARCHY'"},
      {replace("OFFSET 0 -4 0\n", ""), "small.bvh:", "joint 'fixed' has no OFFSET"},
      {replace("CHANNELS 0", "CHANNELS -1"), "small.bvh:23:", "channel count"},
      {replace("1 2 3 10 20", "1 2 3 nan 20"), "small.bvh:34:", "expected a number"},
      {"", "expected 'HIERARCHY'", ""},
      {"HIERARCHY\nROOT\n{\n", "small.bvh:2:", "joint name"},
  };
  for (const Case& c : cases) {
    const Result<BvhMotion> m = ParseBvh(c.text, "small.bvh");
    ASSERT_FALSE(m.ok()) << "accepted input expected to fail with: " << c.expect2;
    const std::string msg = m.status().message();
    EXPECT_NE(msg.find("small.bvh"), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.expect), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.expect2), std::string::npos) << msg;
  }
  // A missing file names the path.
  const Result<BvhMotion> missing = ReadBvh("/nonexistent/walk.bvh");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("/nonexistent/walk.bvh"), std::string::npos);
}

TEST(Bvh, InvalidMotionsAreRefused) {
  Result<BvhMotion> m = ParseBvh(kSmallBvh, "small.bvh");
  ASSERT_TRUE(m.ok());
  BvhMotion bad = *m;
  bad.joints[2].parent = 3;  // a parent after its child
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_TRUE(FormatBvh(bad).empty());
  EXPECT_FALSE(WriteBvh(bad, testing::ScratchDir("bvh_invalid") / "bad.bvh").ok());
  EXPECT_FALSE(BvhToSkeleton(bad).ok());
  bad = *m;
  bad.frames.conservativeResize(Eigen::NoChange, 11);  // one channel short
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_TRUE(BvhJointPositions(bad, 0).rows() == 0);
  EXPECT_EQ(BvhJointPositions(*m, 3).rows(), 0);  // frame out of range
  bad = *m;
  bad.joints[2].channels.push_back(BvhChannel::kZrotation);  // 4 rotation channels
  bad.joints[2].channels.push_back(BvhChannel::kXrotation);
  bad.joints[2].channels.push_back(BvhChannel::kYrotation);
  bad.frames = BvhFrames::Zero(3, bad.num_channels());
  const Result<BvhSkeletonMotion> four = BvhToSkeleton(bad);
  ASSERT_FALSE(four.ok());
  EXPECT_NE(four.status().message().find("4 rotation channels"), std::string::npos);
  BvhImportOptions o;
  o.scale = -1;
  EXPECT_FALSE(BvhToSkeleton(*m, o).ok());
  BvhExportOptions e;
  e.rotation_order = "XXY";
  EXPECT_FALSE(e.Validate().ok());
  EXPECT_FALSE(SkeletonToBvh(MakeCanonicalSkeleton(), {}, 30.0, e).ok());
  EXPECT_FALSE(SkeletonToBvh(MakeCanonicalSkeleton(), {Eigen::VectorXd::Zero(3)}, 30.0).ok());
}

// Random damage to a real file never crashes the reader: it either reads or reports an error.
TEST(Bvh, DamagedFilesNeverCrash) {
  MOCAP_REQUIRE_SHARED_FILE(path, "bvh/cmu/12_03.bvh");
  std::ifstream in(path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  text = text.substr(0, 12000);  // the hierarchy and a few frames
  std::mt19937 rng(99);
  int errors = 0;
  for (int trial = 0; trial < 300; ++trial) {
    std::string t = text;
    const int edits = 1 + trial % 5;
    for (int e = 0; e < edits; ++e) {
      const size_t p = rng() % t.size();
      switch (rng() % 4) {
        case 0:
          t.erase(p, 1 + rng() % 20);
          break;
        case 1:
          t[p] = "{} \n.-e9xZ"[rng() % 10];
          break;
        case 2:
          t.insert(p, "}");
          break;
        default:
          t.resize(p);
          break;
      }
      if (t.empty()) break;
    }
    const Result<BvhMotion> m = ParseBvh(t, "damaged.bvh");
    if (!m.ok()) {
      ++errors;
      EXPECT_NE(m.status().message().find("damaged.bvh"), std::string::npos);
    } else {
      EXPECT_TRUE(m->Validate().ok());
    }
  }
  EXPECT_GT(errors, 100);  // the damage is not mostly harmless
}

}  // namespace
}  // namespace mocap
