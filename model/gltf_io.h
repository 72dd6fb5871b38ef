// glTF 2.0 files of the body model: a skinned mesh, its skeleton and optionally its motion.
//
// Frames: the body lives in our world frame (Z up, metres); glTF is Y up, metres. Positions map
// as p_gltf = A p with A = GltfFromWorld(), i.e. (x, y, z) -> (x, z, -y); rotations as
// R_gltf = A R A^T; the same A is applied to vertices, normals, joint offsets, inverse bind
// matrices and animated rotations and translations, and undone on reading.
//
// What is written (WriteGlb): one mesh primitive with POSITION, NORMAL, JOINTS_0 (unsigned
// short), WEIGHTS_0 (float), the indices and, when the body has part labels, the custom
// attribute _PART (float label index); one node per joint, children under their parent, with
// the rest offset as translation; a skin with inverse bind matrices; and, when poses are given,
// an animation "motion" with the root's translation and every joint's rotation (LINEAR, one key
// per frame). The extras of the skinned mesh's node carry what glTF has no place for, under
// "mocap":
//   {"format": "mocap.body/1", "joints": [{"name", "parent", "type", "axes", "lower", "upper",
//    "dof_names"}], "sites": [{"name", "joint", "offset"}], "part_names": [...],
//    "skinning": "linear" | "dual_quaternion"}
// with axes and site offsets in our Z-up frame and infinite limits as the strings "inf", "-inf".
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "model/body_model.h"
#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// The rotation taking our Z-up world to glTF's Y-up frame: (x, y, z) -> (x, z, -y).
Mat3 GltfFromWorld();

struct GltfWriteOptions {
  // Optional animation: one pose vector per frame (skeleton.h layout, Skeleton::num_dofs()
  // entries each); not owned, must outlive the call. Default null: no animation.
  const std::vector<Eigen::VectorXd>* poses = nullptr;
  double fps = 30.0;                      // frame rate of `poses` (frames per second), default 30
  std::string animation_name = "motion";  // name of the glTF animation, default "motion"

  Status Validate() const;
};

// Writes the body (and its motion, if given) as a binary glTF (.glb) file.
Status WriteGlb(const BodyModel& body, const std::filesystem::path& path,
                const GltfWriteOptions& options = {});

// Reads the first skin of a .glb or .gltf file and the mesh it deforms as a body model.
//
// The bind pose becomes the rest pose. Our rest frames have world orientation, so bind-pose
// rotations are baked in: a joint's offset is the world difference of its and its parent's bind
// positions, and its rotation axes are the world directions of its bind-pose local X, Y, Z axes.
// Without our extras the root is a free joint and every other joint a ball joint with limits
// of +-180 degrees; skin weights keep the largest four influences (JOINTS_0/_1...), renormalised.
// With our extras (and the same joint names), joint types, axes, limits, dof names, sites, part
// names and the skinning method are restored, so a file written by WriteGlb reads back as the
// same model. Errors name the file and what is missing or inconsistent.
Result<BodyModel> ReadGltfBody(const std::filesystem::path& path);

}  // namespace mocap
