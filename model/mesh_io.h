// Triangle mesh files: OBJ, PLY (ASCII and binary) and OFF, and one group of an OBJ file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// Per-vertex 8-bit RGB colours, #V by 3.
using Rgb8 = Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>;

struct MeshWriteOptions {
  bool binary = true;      // PLY only: binary little-endian (true) or ASCII; default true
  Points3 vertex_normals;  // optional #V by 3 unit normals to store; default empty (none)
  Rgb8 vertex_colors;      // optional #V by 3 colours to store (PLY, OFF only); default empty

  Status Validate() const;
};

// Reads a triangle mesh from .obj, .ply (ASCII or binary) or .off, chosen by the extension.
// Polygons are fan-triangulated. Fails, naming the file, when it is missing, unreadable, has no
// vertices or faces, has an unknown extension, or has faces that cannot be read as given
// (repeated vertices, or non-manifold "complex" edges or vertices, which the half-edge reader
// would otherwise split off or drop).
Result<TriMesh> ReadMesh(const std::filesystem::path& path);

// Writes a mesh as .obj, .ply or .off, chosen by the extension. Every format stores coordinates
// in single precision (OpenMesh's writers convert to float; ASCII keeps 9 digits, enough to
// restore the float): a round trip is exact to a relative 2^-24 (6e-8). Fails on a mesh that is
// not a two-manifold the half-edge structure can hold (its faces would otherwise be dropped).
Status WriteMesh(const TriMesh& mesh, const std::filesystem::path& path,
                 const MeshWriteOptions& options = {});

// Reads the faces of the OBJ group `group` (named on a `g` line; a face belongs to every group
// of the last `g` line before it) and the vertices they use, in the order of their original
// indices. Polygons are fan-triangulated; texture and normal indices are ignored.
//   original_vertex  if not null, receives #V entries: the 0-based index in the file of each
//                    returned vertex (so per-vertex data indexed against the whole file, such as
//                    skin weights, can be carried over)
Result<TriMesh> ReadObjGroup(const std::filesystem::path& path, const std::string& group,
                             std::vector<int>* original_vertex = nullptr);

}  // namespace mocap
