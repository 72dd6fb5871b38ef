#include <gtest/gtest.h>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "recon/synth/procedural_motion.h"

namespace mocap {
namespace {

TEST(ProceduralMotion, StaysInsideTheLimitsOnTheFloorAndMovesSmoothly) {
  const Skeleton sk = MakeCanonicalSkeleton();
  ProceduralMotionOptions o;
  o.num_frames = 120;
  auto poses = MakeProceduralMotion(sk, o);
  ASSERT_TRUE(poses.ok()) << poses.status().ToString();
  ASSERT_EQ(poses->size(), 120u);
  const Eigen::VectorXd lo = sk.LowerBounds(), hi = sk.UpperBounds();
  const int heel = sk.FindSite("left_heel"), toe = sk.FindSite("right_toe_tip");
  ASSERT_GE(heel, 0);
  ASSERT_GE(toe, 0);
  double rest_sole = 1e9;
  for (const char* s : {"left_heel", "left_toe_tip", "right_heel", "right_toe_tip"}) {
    rest_sole = std::min(rest_sole, sk.SiteRestPosition(sk.FindSite(s)).z());
  }
  for (size_t f = 0; f < poses->size(); ++f) {
    const Eigen::VectorXd& q = (*poses)[f];
    EXPECT_TRUE(((q.array() >= lo.array()) && (q.array() <= hi.array())).all()) << "frame " << f;
    const KinematicState st = ForwardKinematics(sk, q);
    double low = 1e9;
    for (const char* s : {"left_heel", "left_toe_tip", "right_heel", "right_toe_tip"}) {
      low = std::min(low, SitePosition(sk, st, sk.FindSite(s)).z());
    }
    EXPECT_NEAR(low, rest_sole, 1e-9) << "frame " << f << ": the lower foot is on the floor";
    // Pelvis on the circle of radius 0.8 m about the origin.
    const Vec3 pelvis = st.JointPosition(0);
    EXPECT_NEAR(std::hypot(pelvis.x(), pelvis.y()), 0.8, 1e-9);
    if (f > 0) {
      // At 30 fps no joint angle moves more than 12 degrees between frames.
      const Eigen::VectorXd d = (q - (*poses)[f - 1]).tail(q.size() - 3).cwiseAbs();
      EXPECT_LT(d.maxCoeff(), Deg(12)) << "frame " << f;
    }
  }
}

TEST(ProceduralMotion, NeedsTheCanonicalSkeletonAndValidOptions) {
  Skeleton other;
  Joint root;
  root.name = "root";
  root.type = JointType::kFree;
  root.axes = {Vec3::UnitZ(), Vec3::UnitX(), Vec3::UnitY()};
  other.AddJoint(root);
  EXPECT_FALSE(MakeProceduralMotion(other, ProceduralMotionOptions()).ok());
  ProceduralMotionOptions bad;
  bad.fps = 0;
  EXPECT_FALSE(MakeProceduralMotion(MakeCanonicalSkeleton(), bad).ok());
}

}  // namespace
}  // namespace mocap
