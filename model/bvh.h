// BVH (Biovision hierarchy) motion files: a data model faithful to the file, reading and
// writing, direct evaluation of the file's semantics, and conversion to and from our Skeleton and
// pose vectors.
//
// BVH semantics used throughout (those of Blender, MotionBuilder and most readers):
//  * Every joint has an OFFSET (file units, in its parent's frame) and a list of channels in file
//    order. Its transform relative to the parent is
//        parent_from_joint = Translate(OFFSET + t) * R(c_0) * R(c_1) * ...
//    where t collects its position channels (Xposition adds to x, ...) and R(c_k) is the
//    elementary rotation about the file's X, Y or Z axis by the channel's value in degrees, for
//    the rotation channels in file order. "Zrotation Xrotation Yrotation" is thus Rz * Rx * Ry
//    (intrinsic), the same product as our joints' (model/skeleton.h).
//  * Position channels add to the OFFSET. Files whose root OFFSET is zero (the usual case, and
//    what SkeletonToBvh writes) read the same under the other convention, where they replace it.
//  * All channels zero is the file's rest pose; every joint frame is then parallel to the file's.
//  * Files are usually Y up with the figure facing +Z and its left towards +X. Our world is Z up
//    facing -Y with the left towards +X: world = (x, -z, y) of the file, a proper rotation.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "model/geometry.h"
#include "model/skeleton.h"
#include "model/status.h"

namespace mocap {

enum class BvhChannel { kXposition, kYposition, kZposition, kXrotation, kYrotation, kZrotation };

// The file's spelling, e.g. "Zrotation".
const char* BvhChannelName(BvhChannel channel);
bool IsPositionChannel(BvhChannel channel);
// 0, 1, 2 for the X, Y, Z channels.
int BvhChannelAxis(BvhChannel channel);

struct BvhJoint {
  std::string name;
  int parent = -1;                   // index of the parent joint; -1 for the root
  Vec3 offset = Vec3::Zero();        // OFFSET in the parent's frame (file units)
  std::vector<BvhChannel> channels;  // in file order; any subset and order, on any joint
  bool has_end_site = false;         // the joint has an "End Site" child
  Vec3 end_site = Vec3::Zero();      // the End Site's OFFSET in this joint's frame (file units)
};

// Row-major, so that a row is one frame.
using BvhFrames = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct BvhMotion {
  std::vector<BvhJoint> joints;    // one root (joint 0), parents before children
  double frame_time = 1.0 / 30.0;  // seconds per frame ("Frame Time")
  // #frames by #channels: each row one frame, the joints' channels in joint order and then in
  // each joint's channel order (file units, degrees).
  BvhFrames frames;

  int num_joints() const { return static_cast<int>(joints.size()); }
  int num_frames() const { return static_cast<int>(frames.rows()); }
  // Total number of channels over all joints.
  int num_channels() const;
  // Column of each joint's first channel in `frames`, #joints.
  std::vector<int> ChannelOffsets() const;
  // Index of the joint called `name`, or -1.
  int Find(const std::string& name) const;
  std::vector<int> Children(int joint) const;
  // Joints that have an End Site, in joint order.
  std::vector<int> EndSiteJoints() const;

  // Checks one root at index 0, parents before children, finite values, frame_time > 0 and
  // frames.cols() == num_channels().
  Status Validate() const;
};

// Parses BVH text. Errors name `source_name`, the line and what was expected (truncated file,
// wrong number of values in a frame line, unknown channel, non-numeric value, frame count
// mismatch, missing braces). A second ROOT is not supported.
Result<BvhMotion> ParseBvh(const std::string& text, const std::string& source_name);
Result<BvhMotion> ReadBvh(const std::filesystem::path& path);

// The file's text: joints depth first (children in index order, so a motion read by ParseBvh is
// written in its own order), values in fixed notation with 8 decimals (error <= 5e-9 unit or
// degree), the frame time with every digit. Empty for a motion that fails Validate().
std::string FormatBvh(const BvhMotion& motion);
Status WriteBvh(const BvhMotion& motion, const std::filesystem::path& path);

// file_from_joint of every joint at `frame`, evaluated directly from the file's semantics with
// 4x4 matrices. Empty if `frame` is outside [0, num_frames()).
std::vector<Eigen::Matrix4d> BvhGlobalTransforms(const BvhMotion& motion, int frame);
// #joints by 3 joint positions at `frame` in the file's frame and units (empty if out of range).
Points3 BvhJointPositions(const BvhMotion& motion, int frame);
// #EndSiteJoints() by 3 End Site positions at `frame`, rows in EndSiteJoints() order.
Points3 BvhEndSitePositions(const BvhMotion& motion, int frame);
// The rest-pose (all channels zero) joint positions, #joints by 3, file units.
Points3 BvhRestPositions(const BvhMotion& motion);

// Rotation taking file directions to our world's: (x, y, z) -> (x, -z, y) for a Y-up file, the
// identity for a Z-up one.
Mat3 WorldFromBvhAxes(bool y_up_to_z_up);

// Metres per file unit, estimated from the height of the rest pose (joints and End Sites along
// the up axis) as the one of these common units that makes the figure closest to 1.55 m tall:
// metre 1, decimetre 0.1, CMU's 0.0564 (inch / 0.45, the "MotionBuilder/3dsMax-friendly" CMU
// conversions), inch 0.0254, centimetre 0.01, millimetre 0.001. Neighbouring units differ by
// a factor of at least 1.77, so a figure between about 1.17 m and 2.06 m tall is found in the
// right one.
double EstimateBvhUnit(const BvhMotion& motion, bool y_up = true);

struct BvhImportOptions {
  double scale = 0.0;        // metres per file unit; 0 = EstimateBvhUnit(); default 0
  bool y_up_to_z_up = true;  // the file is Y up: rotate it into our Z-up world; default true

  Status Validate() const;
};

// A BVH skeleton and motion in our terms.
struct BvhSkeletonMotion {
  // Joint i is BVH joint i, with the same name. The root is a free joint whose rotation axes are
  // its rotation channels' (completed with unused coordinate axes, held at zero, if it has fewer
  // than 3); other joints are ball, universal or hinge joints by their number of rotation
  // channels, with those channels' axes in our world and no limits; a joint without rotation
  // channels becomes a hinge locked at 0. dof_names are the channel names ("Zrotation").
  // Site k is the End Site of EndSiteJoints()[k], named "<joint>_end".
  Skeleton skeleton;
  std::vector<Eigen::VectorXd> poses;  // one per frame: radians and metres (model/skeleton.h)
  double fps = 30.0;                   // frames per second, 1 / frame_time
  double scale = 1.0;                  // metres per file unit that was used
};

// Converts a BVH motion. Position channels on joints other than the root are folded into the
// joint's offset when they are constant over the motion; animated ones are an error, because our
// non-root joints only rotate. More than 3 rotation channels on a joint and duplicate joint
// names are errors too.
Result<BvhSkeletonMotion> BvhToSkeleton(const BvhMotion& motion,
                                        const BvhImportOptions& options = {});

enum class BvhUpAxis { kY, kZ };

struct BvhExportOptions {
  double units_per_metre = 100.0;      // file units per metre; default 100 (centimetres)
  BvhUpAxis up = BvhUpAxis::kY;        // the file's up axis; default Y (facing +Z, left +X)
  std::string rotation_order = "ZXY";  // every joint's rotation channels, a permutation of XYZ

  Status Validate() const;
};

// Writes our skeleton and poses as a BVH motion: the root with 6 channels (Xposition Yposition
// Zposition, then the rotation order), its OFFSET zero and its position channels the root's
// absolute position; every other joint with 3 rotation channels and its rest offset. Each
// joint's local rotation matrix, whatever its axes, is expressed in the exported frame and
// decomposed into Euler angles in the rotation order, kept continuous from frame to frame. Joints
// are written depth first under their skeleton names (whitespace replaced by '_'). A leaf joint
// gets an End Site at its first site, or, without one, a quarter of its bone further along its
// bone (5 cm up when the bone has no length). Sites on joints with children have no place in BVH
// and are not written.
Result<BvhMotion> SkeletonToBvh(const Skeleton& skeleton, const std::vector<Eigen::VectorXd>& poses,
                                double fps, const BvhExportOptions& options = {});

// Euler angles (radians) of a rotation: R = R_{axes[0]}(a) * R_{axes[1]}(b) * R_{axes[2]}(c)
// about the coordinate axes axes[k] in {0, 1, 2} (all different), with b in [-pi/2, pi/2].
// Of the equivalent triples, the one closest to `previous` (when given) is returned, which keeps
// a sequence of frames continuous.
Vec3 EulerFromRotation(const Mat3& rotation, const std::array<int, 3>& axes,
                       const Vec3* previous = nullptr);
// The rotation of Euler angles (radians) about coordinate axes, the inverse of the above.
Mat3 RotationFromEuler(const Vec3& angles, const std::array<int, 3>& axes);

}  // namespace mocap
