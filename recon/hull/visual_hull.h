// The visual hull (Yamamoto's survey, §2.2): the intersection of the viewing cones of the
// silhouettes, carved hierarchically into a voxel lattice and turned into a closed surface.
//
// Lattice: the working volume is covered by cubes of side voxel_size; the lattice point of cube
// (i, j, k) is its centre, min + voxel_size * (i + 0.5, j + 0.5, k + 0.5), for 0 <= i < dims[0]
// and so on, with dims = ceil(extent / voxel_size). A lattice point is occupied when at most
// `tolerance` of the views that see it (it projects in front of the camera and into the image)
// put it on background (the silhouette field below is positive there). Views that do not see a
// point never carve it.
//
// Carving is coarse to fine: blocks of 2^L x 2^L x 2^L lattice points are tested against every
// view with a conservative footprint (the projected centre and a bound on the projected radius of
// the block's circumscribed sphere) read from per-view distance transforms of the mask (distance
// to the nearest foreground and to the nearest background pixel). A block is certainly outside a
// view when the distance to foreground exceeds the radius, certainly inside when the distance to
// background does; blocks undecided in enough views are split into 8. Only blocks that the
// surface passes through reach the finest level, so the work grows with the hull's surface.
//
// Surface: marching tetrahedra (model/iso_surface.h) on the lattice, vertices placed where the
// silhouette field crosses zero. The field at a point is the (tolerance + 1)-th largest, over
// the views that see it, of the mask's signed distance (pixels, positive on background) times
// depth / focal length (metres); the signed distance is interpolated bilinearly between pixel
// centres, and the field is negative exactly where the point is occupied. The surface is then
// cleaned up: short edges collapsed, small components dropped, any hole filled, and the rest
// remeshed isotropically.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct HullSurfaceOptions {
  // Target edge length of the remeshed surface (m); default 0.01. 0 keeps the marching-tetrahedra
  // surface as it is (no collapse, no remeshing).
  double target_edge_length = 0.01;
  int remesh_iterations = 3;  // isotropic remeshing iterations, >= 1 when remeshing; default 3
  // Components whose enclosed volume is below this fraction of the largest one's are dropped
  // (ghosts of the carving), in [0, 1]; default 0.05.
  double min_component_volume_fraction = 0.05;
  bool fill_holes = true;  // close any boundary left after the clean-up, default on

  Status Validate() const;
};

struct VisualHullOptions {
  // The carved volume (world, metres). Default (an empty box): CommonFieldOfView(cameras).
  Eigen::AlignedBox3d working_volume;
  double voxel_size = 0.005;  // side of the finest cells (m), in [0.001, 0.5]; default 0.005
  // A lattice point survives if inside at least N - tolerance of the N views that see it;
  // >= 0, default 0 (the strict intersection of the viewing cones).
  int tolerance = 0;
  // With tolerance > 0: views whose masks carve a large part of the tolerant hull that the others
  // keep (more than 4 times the median view's share and 5% of the hull) are dropped, up to
  // `tolerance` of them, and the rest are intersected with the tolerance that remains; default
  // on. Off: plain voting (what DenseCarve does).
  bool reject_outlier_views = true;
  // Side of the coarsest blocks, in finest cells, a power of two in [2, 256]; default 32
  // (16 cm blocks at 5 mm).
  int top_block_cells = 32;
  HullSurfaceOptions surface;  // surface extraction and clean-up

  Status Validate() const;
};

// Wall-clock times of the phases of ComputeVisualHull (seconds).
struct HullTimings {
  double distance_transforms = 0;  // per-view distance transforms of the masks
  double carve = 0;                // hierarchical carving
  double grid = 0;                 // the scalar field on the lattice around the hull
  double extract = 0;              // marching tetrahedra
  double cleanup = 0;              // component filter and hole filling
  double remesh = 0;               // edge collapse and isotropic remeshing (both together)
  double total = 0;                // everything, from the masks to the final mesh
};

struct HullResult {
  TriMesh mesh;       // closed 2-manifold surface, outward normals; empty if no hull
  double volume = 0;  // enclosed volume of `mesh` (m^3)
  double area = 0;    // surface area of `mesh` (m^2)
  Eigen::AlignedBox3d working_volume;   // the carved volume actually used (metres)
  std::array<int, 3> dims = {0, 0, 0};  // lattice points along x, y, z
  // Blocks tested against the views at each level: [0] the coarsest blocks, the last entry the
  // single lattice points evaluated at the finest level.
  std::vector<int64_t> cells_tested;
  int64_t occupied_cells = 0;       // occupied lattice points
  std::vector<int> rejected_views;  // indices of the cameras dropped as outliers, ascending
  HullTimings timings;
};

// Plain voxel carving of the same lattice, every point tested in every view: the reference for
// the hierarchical carving's correctness and speed.
struct DenseCarveResult {
  std::array<int, 3> dims = {0, 0, 0};  // lattice points along x, y, z
  // dims[0] * dims[1] * dims[2] flags (1 = occupied), x fastest: i + dims[0] * (j + dims[1] * k).
  std::vector<uint8_t> occupied;
  int64_t occupied_cells = 0;  // number of occupied lattice points
  double seconds = 0;          // wall-clock time of the carving
};

// The largest box standing on the floor (z >= 0) that every camera sees whole: a box with a
// square footprint centred below the cameras' centroid, whose 8 corners project in front of and
// into every image (for pinhole cameras the frustum is convex, so then the whole box does);
// the volume is maximised over heights up to the highest camera. Fails if no box of at least
// 1 cm is seen by all.
Result<Eigen::AlignedBox3d> CommonFieldOfView(const std::vector<Camera>& cameras);

// The visual hull of `masks` (one CV_8UC1 per camera, nonzero = foreground, of the camera's
// size). Errors name the camera or option at fault.
Result<HullResult> ComputeVisualHull(const std::vector<Camera>& cameras,
                                     const std::vector<cv::Mat>& masks,
                                     const VisualHullOptions& options);

// Plain carving of the lattice of ComputeVisualHull (same volume, voxel size and tolerance, plain
// voting: reject_outlier_views is ignored).
Result<DenseCarveResult> DenseCarve(const std::vector<Camera>& cameras,
                                    const std::vector<cv::Mat>& masks,
                                    const VisualHullOptions& options);

}  // namespace mocap
