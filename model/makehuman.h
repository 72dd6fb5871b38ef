// The MakeHuman body (base mesh "hm08" with an MPFB rig and its skin weights) as a BodyModel.
//
// Input files, in MakeHumanOptions::data_dir:
//   base.obj               the base mesh: decimetres, Y up, facing +Z. Its `body` group is the
//                          skin (quads, closed, manifold); `joint-*` groups are small cubes whose
//                          centroids are the rig's joint positions; other groups are helpers.
//   rig.<rig>.json         bone -> {parent, head, tail}; each end has a placement `strategy`
//                          (CUBE: centroid of the group `cube_name`; VERTEX: vertex `vertex_index`;
//                          MEAN: mean of `vertex_indices`; XYZ: x, y and z taken from three
//                          vertices `vertex_indices`) and a `default_position` (Z-up metres).
//   weights.<rig>.json     {"weights": {bone: [[base.obj vertex index, weight], ...]}}
//   *.target               optional shape targets: lines `index dx dy dz` (decimetres, base.obj
//                          frame) that move base.obj vertices by weight * (dx, dy, dz).
//
// Frame: the model's frame is the project's (Z up, metres, the subject facing -Y with its left at
// +X, the floor z = 0). A base.obj point p converts as 0.1 * (p.x, -p.z, p.y), then the body is
// moved up so that its lowest skin vertex is on z = 0 (MakeHumanBody::floor_offset).
//
// Joint positions. Every bone end is placed by its strategy, evaluated on the (target-deformed)
// mesh, so the skeleton follows the shape. The rig's `default_position`s are not used when a
// strategy is given: they were recorded on a different body and disagree with this mesh. On the
// unmodified base.obj the bone heads' default positions differ from the strategy positions by
// 35 mm on average and up to 58 mm (the default wrists are 48 mm lower, the ankles 39 mm more
// medial, the thumbs 41 mm lower), and the default ankle and finger joints lie outside the base
// mesh's skin, whereas every bone head placed by its strategy lies inside it. An end without a
// strategy falls back to its default_position (moved by the same floor offset).
#pragma once

#include <string>
#include <vector>

#include "model/body_model.h"
#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// One shape target to apply to the base mesh.
struct MakeHumanTarget {
  std::string file;     // path of a .target file; a relative path is taken inside data_dir
  double weight = 1.0;  // multiplier of the target's offsets (unitless), default 1, in [-2, 2]
};

struct MakeHumanOptions {
  std::string data_dir;                  // folder with base.obj and the rig files, required
  std::string rig = "cmu_mb";            // rig name: reads rig.<rig>.json, weights.<rig>.json
  std::vector<MakeHumanTarget> targets;  // shape targets applied in order, default none
  // Influences below this fraction of a vertex's total weight are dropped before the largest 4
  // are kept (unitless), default 0.01, in [0, 0.2]. The cmu_mb weights carry stray weights of up
  // to 0.5% on bones of the other side of the body (a right toe following the left toe).
  double min_weight = 0.01;

  // Checks that data_dir and rig are given, min_weight is inside [0, 0.2] and every target has a
  // file and a finite weight inside [-2, 2].
  Status Validate() const;
};

struct MakeHumanBody {
  // Skeleton: one joint per rig bone, named as the bone, at the bone's head, parented as in the
  // rig (parents first: a depth-first walk from the root, children in name order). The root is
  // a free joint, every other bone a ball joint about the world X, Y, Z axes with limits of
  // +-pi; leaf bones' tails are sites "<bone>_tail", and the site "Head_centre" on the
  // Head bone is the centroid of the solid above the head part's lowest vertex. Mesh: the `body`
  // group, its quads split along the shorter diagonal of the unmodified base mesh (so every shape
  // has the same triangles), outward oriented. Weights: the rig's, the largest 4 per vertex,
  // renormalised. Part labels: the bone of largest weight, grouped into parts (pelvis, abdomen,
  // chest, neck, head, <side>_clavicle, _upper_arm, _forearm, _hand, _thigh, _shank, _foot; a bone
  // outside this rig's naming is a part of its own name).
  BodyModel model;
  // The names (file stems) of the applied targets, in the order applied.
  std::vector<std::string> applied_targets;
  // Per rest_mesh vertex: its index in base.obj's vertex list (0-based), #V.
  std::vector<int> source_vertex;
  // Per joint: the rig's default_position of the bone head in the model's frame, #joints by 3.
  Points3 rig_default_positions;
  // Metres added to z after the axis conversion, to put the lowest skin vertex on z = 0.
  double floor_offset = 0.0;
};

// base.obj's frame (decimetres, Y up, facing +Z) to Z-up metres facing -Y, before the floor
// offset: 0.1 * (x, -z, y).
Vec3 MakeHumanToZUp(const Vec3& point_in_obj);

// Loads the MakeHuman body. Errors name the file and what was wrong: a missing file, malformed
// OBJ/JSON/target lines, a vertex index out of range, an unknown bone or parent bone, a missing
// joint cube, a skin vertex without weights.
Result<MakeHumanBody> LoadMakeHumanBody(const MakeHumanOptions& options);

}  // namespace mocap
