// The motion outputs of a result folder (DESIGN.md, "Result folder"): joints.json, motion.bvh and
// motion.glb, each written whole or not at all (recon/export/atomic_file.h).
//
// Frames are the tracked capture frames in order. Their `index` (capture frame number) must
// increase strictly but may skip frames (a frame step > 1):
//  * joints.json keeps every index as it is.
//  * motion.bvh and motion.glb hold one key per frame, evenly spaced: BVH has a single frame time
//    and WriteGlb puts key k at time k / fps. Nothing is resampled. The key spacing is the mean
//    index step over the frames, (last - first) / (count - 1) capture frames, i.e. the file's
//    frame rate is fps / step: exact for a constant step (the usual case) and keeping the
//    duration of the motion when the step varies. The first key is the first frame (time 0).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// One tracked frame.
struct MotionFrame {
  int index = 0;      // capture frame number, >= 0
  bool valid = true;  // false where tracking was lost (q is then the best estimate)
  Eigen::VectorXd q;  // the pose, body skeleton layout (model/skeleton.h)
};

// The contents of a joints.json file (format mocap.joints/1, units metres).
struct JointsFile {
  std::vector<std::string> joint_names;  // unique, non-empty
  double fps = 30;                       // capture frames per second
  std::string up = "z";                  // the world's up axis: "x", "y" or "z"
  struct Frame {
    int index = 0;      // capture frame number
    bool valid = true;  // false where tracking was lost
    Points3 joints;     // #joint_names by 3 world positions (metres)
  };
  std::vector<Frame> frames;  // in file order

  // Index of the joint called `name`, or -1.
  int Find(const std::string& name) const;
};

// The names joints.json lists for a body: the canonical joints (CanonicalJointNames(), located
// by IdentityCanonicalMap(body.skeleton)), then the skeleton's other joints in skeleton order.
// Fails naming the first canonical joint the skeleton lacks.
Result<std::vector<std::string>> MotionJointNames(const Skeleton& skeleton);

// The joints of a body's frames: the positions MotionJointNames() lists, by forward kinematics.
// Fails naming the frame whose pose does not fit the skeleton or whose index breaks the order.
Result<JointsFile> MotionJoints(const BodyModel& body, const std::vector<MotionFrame>& frames,
                                double fps);

// joints.json of the body's frames (see MotionJoints), written atomically.
Status WriteJointsJson(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                       const std::filesystem::path& path);
// A JointsFile as it is (checked: names, a row per name in every frame, finite values).
Status WriteJointsJson(const JointsFile& joints, const std::filesystem::path& path);
// Reads and checks a joints.json; errors name the file and the field ("frames[3].joints: 20
// joints, joint_names has 21").
Result<JointsFile> ReadJointsJson(const std::filesystem::path& path);

// motion.bvh: SkeletonToBvh with the design's convention (Y up, centimetres, rotation order
// ZXY), one frame per entry (see above), written atomically. Needs at least one frame.
Status WriteMotionBvh(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                      const std::filesystem::path& path);

// motion.glb: WriteGlb with the poses as the animation "motion", one key per entry (see above),
// written to a temporary and renamed. Needs at least one frame.
Status WriteMotionGlb(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                      const std::filesystem::path& path);

// The frame rate of the BVH and glTF keys for these frames: fps / mean index step (fps when
// there are fewer than two frames).
double MotionKeyRate(const std::vector<MotionFrame>& frames, double fps);

}  // namespace mocap
