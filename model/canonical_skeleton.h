// The canonical skeleton of the built-in template and its shape parameters.
//
// Joints (the design's canonical set): pelvis (root), spine, chest, neck, head, and per side
// left_/right_ clavicle, shoulder, elbow, wrist, hip, knee, ankle, toe. Rest pose: standing at
// the origin on the floor z = 0, facing -Y, the subject's left towards +X, arms 45 degrees below
// the horizontal (an "A pose"), legs slightly apart.
#pragma once

#include <string>
#include <vector>

#include "model/skeleton.h"

namespace mocap {

// Per-subject shape: stature, then segment length and girth multipliers (1 = the average
// proportions of ShapeProportions for that stature). Length multipliers act on their segment
// alone, so a body with longer legs is taller than `stature`: the skeleton's head_top site
// gives the resulting height.
struct ShapeParams {
  double stature = 1.75;          // standing height, floor to top of head (m), default 1.75
  double torso_length = 1.0;      // pelvis to neck base, default 1
  double neck_length = 1.0;       // neck base to head centre, default 1
  double head_size = 1.0;         // head dimensions, default 1
  double shoulder_width = 1.0;    // clavicle and shoulder lateral offsets, default 1
  double hip_width = 1.0;         // hip-joint centre lateral offsets, default 1
  double upper_arm_length = 1.0;  // shoulder to elbow, default 1
  double forearm_length = 1.0;    // elbow to wrist, default 1
  double hand_length = 1.0;       // wrist to finger tips, default 1
  double thigh_length = 1.0;      // hip to knee, default 1
  double shank_length = 1.0;      // knee to ankle, default 1
  double foot_length = 1.0;       // heel to toe tip, default 1
  double chest_girth = 1.0;       // chest circumference, default 1
  double waist_girth = 1.0;       // waist circumference, default 1
  double hip_girth = 1.0;         // hip (buttocks) circumference, default 1
  double neck_girth = 1.0;        // neck circumference, default 1
  double upper_arm_girth = 1.0;   // upper arm circumference, default 1
  double forearm_girth = 1.0;     // forearm circumference, default 1
  double thigh_girth = 1.0;       // thigh circumference, default 1
  double calf_girth = 1.0;        // calf circumference, default 1

  // Every multiplier in [0.5, 2] and stature in [0.5, 2.5] m.
  Status Validate() const;
  // The multipliers and stature as a flat vector (stature first) and back, for solvers.
  std::vector<double> ToVector() const;
  static Result<ShapeParams> FromVector(const std::vector<double>& v);
  static std::vector<std::string> Names();
};

// Average adult proportions as fractions of stature H.
//
// Lengths follow Drillis & Contini (1966), as tabulated in D. A. Winter, "Biomechanics and Motor
// Control of Human Movement", 4th ed. (2009), Fig. 4.1: shoulder height 0.818 H, elbow 0.630 H,
// wrist 0.485 H, hip (greater trochanter) 0.530 H, knee 0.285 H, ankle 0.039 H, chin 0.870 H,
// shoulder width 0.259 H, upper arm 0.186 H, forearm 0.146 H, hand 0.108 H, thigh 0.245 H,
// shank 0.246 H, foot length 0.152 H, foot width 0.055 H. The hip-joint centre's lateral offset
// follows Bell, Pedersen & Brand (1990), 36% of the inter-ASIS width (taken as 0.14 H), and the
// gleno-humeral centre lies about 0.015 H below and 0.02 H medial of the acromion.
// Girths are rounded means of adult anthropometric surveys (ANSUR II, 2012) scaled to H.
struct ShapeProportions {
  static constexpr double kPelvisHeight = 0.560;
  static constexpr double kSpineHeight = 0.672;
  static constexpr double kChestHeight = 0.756;
  static constexpr double kNeckHeight = 0.830;
  static constexpr double kHeadCentreHeight = 0.935;
  static constexpr double kClavicleHeight = 0.803;
  // The trunk's joints lie in the spine, behind the line of the hip joints (+Y, the body facing
  // -Y), and the clavicles turn at the sternum, in front of it: depths as fractions of H, each
  // scaled with the girth around it (pelvis: hips; spine: waist; chest and clavicles: chest;
  // neck: neck), so that a thicker trunk keeps them inside. They follow the CMU rig (the motions'
  // source, and the MakeHuman rig's layout).
  static constexpr double kPelvisBack = 0.025;
  static constexpr double kSpineBack = 0.026;
  static constexpr double kChestBack = 0.013;
  static constexpr double kNeckBack = 0.0075;
  static constexpr double kClavicleForward = 0.030;
  // Levels of the trunk's surface (not joints): the waist and the chest girths.
  static constexpr double kWaistLevel = 0.620;
  static constexpr double kChestLevel = 0.720;
  static constexpr double kClavicleLateral = 0.020;
  static constexpr double kShoulderHeight = 0.803;
  static constexpr double kShoulderLateral = 0.1095;
  static constexpr double kHipHeight = 0.530;
  static constexpr double kHipLateral = 0.0504;
  static constexpr double kUpperArm = 0.186;
  static constexpr double kForearm = 0.146;
  static constexpr double kHand = 0.108;
  static constexpr double kThigh = 0.245;
  static constexpr double kShank = 0.246;
  static constexpr double kAnkleHeight = 0.039;
  static constexpr double kFootLength = 0.152;
  static constexpr double kFootWidth = 0.055;
  static constexpr double kHeelBehindAnkle = 0.25;  // fraction of foot length
  static constexpr double kBallOfFoot = 0.72;       // heel to ball, fraction of foot length
  static constexpr double kChestGirth = 0.57;
  static constexpr double kWaistGirth = 0.49;
  static constexpr double kHipGirth = 0.56;
  static constexpr double kNeckGirth = 0.217;
  static constexpr double kHeadGirth = 0.326;
  static constexpr double kUpperArmGirth = 0.177;
  static constexpr double kForearmGirth = 0.154;
  static constexpr double kWristGirth = 0.097;
  static constexpr double kThighGirth = 0.314;
  static constexpr double kKneeGirth = 0.214;
  static constexpr double kCalfGirth = 0.211;
  static constexpr double kAnkleGirth = 0.131;
};

// The canonical joint names, in the skeleton's joint order.
const std::vector<std::string>& CanonicalJointNames();

// The skeleton for a shape, with sites head_top, {left,right}_hand_tip, _heel, _toe_tip.
Skeleton MakeCanonicalSkeleton(const ShapeParams& shape = ShapeParams());

// Angle of the upper arm below the horizontal in the rest pose (radians).
constexpr double kRestArmAngle = 45.0 * 3.14159265358979323846 / 180.0;
// Abduction of each leg from the vertical in the rest pose (radians).
constexpr double kRestLegAngle = 3.0 * 3.14159265358979323846 / 180.0;

}  // namespace mocap
