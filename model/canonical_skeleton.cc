#include "model/canonical_skeleton.h"

#include <cmath>
#include <limits>

namespace mocap {

namespace {

using P = ShapeProportions;

// A rotation axis of the left side mirrored to the right side (reflection x -> -x acts on a
// rotation axis, a pseudo-vector, as (x, -y, -z)): equal angles then mean mirrored motions.
Vec3 Mirror(const Vec3& axis, bool right) {
  return right ? Vec3(axis.x(), -axis.y(), -axis.z()) : axis;
}

Joint MakeJoint(const std::string& name, int parent, const Vec3& offset, JointType type,
                std::vector<Vec3> axes, std::vector<std::string> dof_names,
                const std::vector<double>& lower_deg, const std::vector<double>& upper_deg) {
  Joint j;
  j.name = name;
  j.parent = parent;
  j.offset = offset;
  j.type = type;
  for (Vec3& a : axes) a.normalize();
  j.axes = std::move(axes);
  j.dof_names = std::move(dof_names);
  for (double d : lower_deg) j.lower.push_back(Deg(d));
  for (double d : upper_deg) j.upper.push_back(Deg(d));
  return j;
}

}  // namespace

Status ShapeParams::Validate() const {
  if (!(stature >= 0.5 && stature <= 2.5)) {
    return InvalidArgument("shape: stature " + std::to_string(stature) +
                           " m is outside [0.5, 2.5]");
  }
  const std::vector<double> v = ToVector();
  const std::vector<std::string> names = Names();
  for (size_t i = 1; i < v.size(); ++i) {
    if (!(v[i] >= 0.5 && v[i] <= 2.0)) {
      return InvalidArgument("shape: " + names[i] + " = " + std::to_string(v[i]) +
                             " is outside [0.5, 2]");
    }
  }
  return Status::Ok();
}

std::vector<std::string> ShapeParams::Names() {
  return {"stature",      "torso_length",     "neck_length",    "head_size",   "shoulder_width",
          "hip_width",    "upper_arm_length", "forearm_length", "hand_length", "thigh_length",
          "shank_length", "foot_length",      "chest_girth",    "waist_girth", "hip_girth",
          "neck_girth",   "upper_arm_girth",  "forearm_girth",  "thigh_girth", "calf_girth"};
}

std::vector<double> ShapeParams::ToVector() const {
  return {stature,      torso_length,     neck_length,    head_size,   shoulder_width,
          hip_width,    upper_arm_length, forearm_length, hand_length, thigh_length,
          shank_length, foot_length,      chest_girth,    waist_girth, hip_girth,
          neck_girth,   upper_arm_girth,  forearm_girth,  thigh_girth, calf_girth};
}

Result<ShapeParams> ShapeParams::FromVector(const std::vector<double>& v) {
  if (v.size() != Names().size()) {
    return InvalidArgument("shape: expected " + std::to_string(Names().size()) + " values, got " +
                           std::to_string(v.size()));
  }
  ShapeParams s;
  double* fields[] = {&s.stature,         &s.torso_length,  &s.neck_length,      &s.head_size,
                      &s.shoulder_width,  &s.hip_width,     &s.upper_arm_length, &s.forearm_length,
                      &s.hand_length,     &s.thigh_length,  &s.shank_length,     &s.foot_length,
                      &s.chest_girth,     &s.waist_girth,   &s.hip_girth,        &s.neck_girth,
                      &s.upper_arm_girth, &s.forearm_girth, &s.thigh_girth,      &s.calf_girth};
  for (size_t i = 0; i < v.size(); ++i) *fields[i] = v[i];
  MOCAP_RETURN_IF_ERROR(s.Validate());
  return s;
}

const std::vector<std::string>& CanonicalJointNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n = {"pelvis", "spine", "chest", "neck", "head"};
    for (const char* side : {"left_", "right_"}) {
      for (const char* j : {"clavicle", "shoulder", "elbow", "wrist"})
        n.push_back(std::string(side) + j);
    }
    for (const char* side : {"left_", "right_"}) {
      for (const char* j : {"hip", "knee", "ankle", "toe"}) n.push_back(std::string(side) + j);
    }
    return n;
  }();
  return names;
}

Skeleton MakeCanonicalSkeleton(const ShapeParams& s) {
  const double H = s.stature;
  const double foot = P::kFootLength * H * s.foot_length;
  const double ankle_z = P::kAnkleHeight * H * s.foot_length;
  const double thigh = P::kThigh * H * s.thigh_length;
  const double shank = P::kShank * H * s.shank_length;
  const Vec3 leg_dir(std::sin(kRestLegAngle), 0, -std::cos(kRestLegAngle));
  const double hip_z = ankle_z + (thigh + shank) * std::cos(kRestLegAngle);
  const double torso = H * s.torso_length;
  const double pelvis_z = hip_z + (P::kPelvisHeight - P::kHipHeight) * H * s.hip_width;
  const Vec3 pelvis(0, P::kPelvisBack * H * s.hip_girth, pelvis_z);
  const double spine_y = P::kSpineBack * H * s.waist_girth;
  const double chest_y = P::kChestBack * H * s.chest_girth;
  const double neck_y = P::kNeckBack * H * s.neck_girth;

  Skeleton sk;
  const std::vector<std::string> ball3 = {"flexion", "lateral_bend", "twist"};
  const int pelvis_j = sk.AddJoint(MakeJoint(
      "pelvis", -1, pelvis, JointType::kFree, {Vec3::UnitZ(), Vec3::UnitX(), Vec3::UnitY()},
      {"yaw", "pitch", "roll"}, {-1e9, -1e9, -1e9}, {1e9, 1e9, 1e9}));
  // Root rotations are unbounded: a person may turn round any number of times.
  for (int k = 0; k < 3; ++k) {
    sk.mutable_joint(pelvis_j).lower[k] = -std::numeric_limits<double>::infinity();
    sk.mutable_joint(pelvis_j).upper[k] = std::numeric_limits<double>::infinity();
  }
  // Spine: +X flexes forward (the top moves towards -Y).
  const std::vector<Vec3> spine_axes = {Vec3::UnitX(), Vec3::UnitY(), Vec3::UnitZ()};
  const int spine_j = sk.AddJoint(
      MakeJoint("spine", pelvis_j,
                Vec3(0, spine_y - pelvis.y(), (P::kSpineHeight - P::kPelvisHeight) * torso),
                JointType::kBall, spine_axes, ball3, {-30, -30, -35}, {50, 30, 35}));
  const int chest_j = sk.AddJoint(MakeJoint(
      "chest", spine_j, Vec3(0, chest_y - spine_y, (P::kChestHeight - P::kSpineHeight) * torso),
      JointType::kBall, spine_axes, ball3, {-25, -25, -30}, {40, 25, 30}));
  const int neck_j = sk.AddJoint(MakeJoint(
      "neck", chest_j, Vec3(0, neck_y - chest_y, (P::kNeckHeight - P::kChestHeight) * torso),
      JointType::kBall, spine_axes, ball3, {-50, -40, -70}, {60, 40, 70}));
  // The head's centre is above the hip-joint line again.
  const int head_j = sk.AddJoint(MakeJoint(
      "head", neck_j, Vec3(0, -neck_y, (P::kHeadCentreHeight - P::kNeckHeight) * H * s.neck_length),
      JointType::kBall, spine_axes, ball3, {-30, -20, -20}, {30, 20, 20}));
  sk.AddSite({"head_top", head_j, Vec3(0, 0, (1.0 - P::kHeadCentreHeight) * H * s.head_size)});

  const Vec3 chest_pos = sk.RestPosition(chest_j);
  for (int side = 0; side < 2; ++side) {
    const bool right = side == 1;
    const double sx = right ? -1.0 : 1.0;
    const std::string p = right ? "right_" : "left_";
    const Vec3 clav_pos(sx * P::kClavicleLateral * H * s.shoulder_width,
                        -P::kClavicleForward * H * s.chest_girth,
                        chest_pos.z() + (P::kClavicleHeight - P::kChestHeight) * torso);
    const Vec3 shoulder_pos(sx * P::kShoulderLateral * H * s.shoulder_width, 0,
                            chest_pos.z() + (P::kShoulderHeight - P::kChestHeight) * torso);
    // Elevation raises the lateral end (towards +Z), protraction moves it forwards (-Y).
    const int clav =
        sk.AddJoint(MakeJoint(p + "clavicle", chest_j, clav_pos - chest_pos, JointType::kUniversal,
                              {Mirror(-Vec3::UnitY(), right), Mirror(-Vec3::UnitZ(), right)},
                              {"elevation", "protraction"}, {-10, -15}, {35, 25}));
    const Vec3 arm(sx * std::cos(kRestArmAngle), 0, -std::sin(kRestArmAngle));
    // Left-side axes, mirrored for the right: abduction raises the arm in the frontal plane,
    // flexion swings it forwards, twist turns it about its own length.
    const Vec3 left_arm(std::cos(kRestArmAngle), 0, -std::sin(kRestArmAngle));
    const Vec3 left_bend(-std::sin(kRestArmAngle), 0, -std::cos(kRestArmAngle));
    const int shoulder = sk.AddJoint(MakeJoint(
        p + "shoulder", clav, shoulder_pos - clav_pos, JointType::kBall,
        {Mirror(-Vec3::UnitY(), right), Mirror(-Vec3::UnitX(), right), Mirror(left_arm, right)},
        {"abduction", "flexion", "twist"}, {-55, -70, -90}, {135, 160, 90}));
    const int elbow = sk.AddJoint(
        MakeJoint(p + "elbow", shoulder, arm * P::kUpperArm * H * s.upper_arm_length,
                  JointType::kHinge, {Mirror(left_bend, right)}, {"flexion"}, {-5}, {150}));
    const int wrist = sk.AddJoint(
        MakeJoint(p + "wrist", elbow, arm * P::kForearm * H * s.forearm_length,
                  JointType::kUniversal, {Mirror(Vec3::UnitY(), right), Mirror(left_bend, right)},
                  {"flexion", "deviation"}, {-70, -25}, {70, 35}));
    sk.AddSite({p + "hand_tip", wrist, arm * P::kHand * H * s.hand_length});
  }
  for (int side = 0; side < 2; ++side) {
    const bool right = side == 1;
    const double sx = right ? -1.0 : 1.0;
    const std::string p = right ? "right_" : "left_";
    const Vec3 hip_pos(sx * P::kHipLateral * H * s.hip_width, 0, hip_z);
    const Vec3 dir(sx * leg_dir.x(), 0, leg_dir.z());
    // The knee's axis is perpendicular to the (slightly abducted) leg, in the frontal plane.
    const Vec3 knee_axis(std::cos(kRestLegAngle), 0, std::sin(kRestLegAngle));
    // Flexion swings the leg forwards, abduction outwards, twist about the vertical.
    const int hip =
        sk.AddJoint(MakeJoint(p + "hip", pelvis_j, hip_pos - pelvis, JointType::kBall,
                              {Mirror(-Vec3::UnitX(), right), Mirror(-Vec3::UnitY(), right),
                               Mirror(Vec3::UnitZ(), right)},
                              {"flexion", "abduction", "twist"}, {-30, -30, -45}, {125, 50, 45}));
    const int knee = sk.AddJoint(MakeJoint(p + "knee", hip, dir * thigh, JointType::kHinge,
                                           {Mirror(knee_axis, right)}, {"flexion"}, {-5}, {150}));
    const int ankle =
        sk.AddJoint(MakeJoint(p + "ankle", knee, dir * shank, JointType::kUniversal,
                              {Mirror(-Vec3::UnitX(), right), Mirror(Vec3::UnitY(), right)},
                              {"dorsiflexion", "inversion"}, {-50, -25}, {30, 25}));
    const Vec3 ankle_pos = sk.RestPosition(ankle);
    const Vec3 toe_pos(ankle_pos.x(), -(P::kBallOfFoot - P::kHeelBehindAnkle) * foot,
                       0.45 * ankle_z);
    const int toe = sk.AddJoint(MakeJoint(p + "toe", ankle, toe_pos - ankle_pos, JointType::kHinge,
                                          {-Vec3::UnitX()}, {"extension"}, {-30}, {60}));
    sk.AddSite(
        {p + "heel", ankle, Vec3(0, P::kHeelBehindAnkle * foot, 0.3 * ankle_z - ankle_pos.z())});
    sk.AddSite({p + "toe_tip", toe, Vec3(0, -(1.0 - P::kBallOfFoot) * foot, -0.1 * ankle_z)});
  }
  return sk;
}

}  // namespace mocap
