// The visual hull (Yamamoto's survey, §2.2): the intersection of the viewing cones of the
// silhouettes, carved hierarchically into a voxel lattice and turned into a closed surface.
//
// Lattice: the working volume is covered by cubes of side voxel_size; the lattice point of cube
// (i, j, k) is its centre, min + voxel_size * (i + 0.5, j + 0.5, k + 0.5), for 0 <= i < dims[0]
// and so on, with dims = ceil(extent / voxel_size). A view sees a point when the point projects
// in front of the camera and into the image. A lattice point is occupied when at least
// `min_views` views see it and at most `tolerance` of the views that see it put it on background
// (the silhouette field below is positive there). Views that do not see a point never carve it;
// with min_views the point is empty when too few see it, which keeps the corners of the working
// volume that few cameras watch from turning into ghosts on rigs whose views overlap only in part.
//
// Carving is coarse to fine: blocks of 2^L x 2^L x 2^L lattice points are tested against every
// view with a conservative footprint (a square around the projected centre, of a bound on the
// projected radius of the block's circumscribed sphere) and a summed-area table of the mask: the
// pixels that the points' signed distances interpolate (below) are counted in O(1). A block is
// certainly outside a view when the footprint lies in the image and none of those pixels is
// foreground, certainly inside when all are, certainly unseen when the footprint misses the
// image; a block is empty when more than `tolerance` views certainly carve it or too few views
// can see it, full when no more than `tolerance` views may carve it and at least `min_views`
// certainly see it, and split into 8 otherwise. Only blocks that the surface passes through reach
// the finest level, so the work grows with the hull's surface.
//
// Components: the occupied lattice points are grouped into connected components (the 6
// neighbours along the lattice's edges, the connectivity of the marching cubes below, so that
// each component has closed surfaces of its own). Per component, a view agrees with it when most of
// its points are seen by the view and lie on the view's foreground. Only the components that the
// most views agree on are kept (a bystander or a ghost at the edge of the volume is seen by fewer
// cameras than the subject at its centre), and of those the ones with at least
// min_component_volume_fraction of the largest one's volume.
//
// Surface: marching cubes (model/iso_surface.h) in the lattice's cubes that the surface
// passes through only (ExtractIsoSurfaceInCubes), vertices placed where the silhouette field
// crosses zero; the field is evaluated at those cubes' corners and nowhere else in the box. The
// field at a point is the (tolerance + 1)-th largest, over the views that see it, of the mask's
// signed distance (pixels, positive on background) times depth / focal length (metres), or
// +voxel_size where fewer than min_views views see it; the signed distance is interpolated
// bilinearly between pixel centres, and the field is negative exactly where the point is occupied.
// The extracted surface is closed and 2-manifold by construction; it can optionally be remeshed
// isotropically (CGAL), which costs about a second a frame at 5 mm and so is off by default.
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
  // Target edge length of the remeshed surface (m); default 0: the marching-cubes surface as
  // it is (no collapse, no remeshing). 0.01 gives an even 1 cm surface at about a second a frame.
  double target_edge_length = 0;
  int remesh_iterations = 3;  // isotropic remeshing iterations, >= 1 when remeshing; default 3
  // Components whose volume is below this fraction of the largest kept one's are dropped
  // (ghosts of the carving), in [0, 1]; default 0.05.
  double min_component_volume_fraction = 0.05;
  // Keep only the components that the most views agree on (see the top of this file); off: every
  // component passes to the volume test above. Default on.
  bool keep_most_agreed = true;
  bool fill_holes = true;  // close any boundary left after the clean-up, default on

  Status Validate() const;
};

struct VisualHullOptions {
  // The carved volume (world, metres). Default (an empty box): SharedFieldOfView(cameras,
  // min_views) when min_views > 0, else CommonFieldOfView(cameras).
  Eigen::AlignedBox3d working_volume;
  double voxel_size = 0.005;  // side of the finest cells (m), in [0.001, 0.5]; default 0.005
  // A lattice point survives if inside at least N - tolerance of the N views that see it;
  // >= 0, default 0 (the strict intersection of the viewing cones).
  int tolerance = 0;
  // A lattice point seen by fewer views is empty, in [0, number of cameras]; default 0, no such
  // requirement (a point that no view sees is occupied, as the intersection of the cones is).
  // Each view dropped as an outlier (below) lowers the requirement by one.
  int min_views = 0;
  // With tolerance > 0: views whose masks carve a large part of the tolerant hull that the others
  // keep (more than 4 times the median view's share and 5% of the hull) are dropped, up to
  // `tolerance` of them, and the rest are intersected with the tolerance that remains; default
  // on. Off: plain voting (what DenseCarve does).
  bool reject_outlier_views = true;
  // Side of the coarsest blocks, in finest cells, a power of two in [2, 256]; default 32
  // (16 cm blocks at 5 mm).
  int top_block_cells = 32;
  HullSurfaceOptions surface;  // surface extraction and clean-up
  // Evaluate the field at every single lattice point of the carving in every view and the
  // surface's remaining corners one after another, instead of stopping at the view that carves
  // a point and deferring its field to the surface; the same result, slower. Default off; the
  // reference for the fast path's tests.
  bool exhaustive_evaluation = false;

  Status Validate() const;
};

// Wall-clock times of the phases of ComputeVisualHull (seconds).
struct HullTimings {
  double distance_transforms = 0;  // per-view distance transforms and summed-area tables
  double carve = 0;                // hierarchical carving
  double grid = 0;                 // the occupancy of the lattice points around the hull
  // The cubes that the surface passes through, the field at their corners, marching cubes.
  double extract = 0;
  double components = 0;  // connected components of the lattice and their agreement
  double cleanup = 0;     // hole filling after remeshing
  double remesh = 0;      // edge collapse and isotropic remeshing (both together)
  double total = 0;       // everything, from the masks to the final mesh
};

// One connected component of the occupied lattice points.
struct HullComponent {
  int64_t cells = 0;        // occupied lattice points
  double volume = 0;        // cells * voxel_size^3 (m^3)
  int views_agreeing = 0;   // views that see most of its points on their foreground
  Eigen::AlignedBox3d box;  // bounding box of its cells (metres)
  bool kept = false;        // part of the surface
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
  // The components of the carving, largest first (ties: lower lattice index first).
  std::vector<HullComponent> components;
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

// The bounding box, standing on the floor z = 0 and kSharedFieldTop high, of the floor-standing
// region that at least `min_views` cameras see: the floor columns (sampled every 1/50 of the
// cameras' spread around their centroid) whose points from z = 0 to kSharedFieldTop (every
// 0.1 m) are each seen by at least min_views cameras. min_views = 0 means all cameras. Fails if
// min_views exceeds the cameras or no column qualifies.
inline constexpr double kSharedFieldTop = 2.2;
Result<Eigen::AlignedBox3d> SharedFieldOfView(const std::vector<Camera>& cameras, int min_views);

// The signed distance to the silhouette's edge that the carving interpolates, for every pixel of
// `fg` (CV_8UC1, nonzero = foreground): 0.5 - (distance to the nearest background pixel) on
// foreground, (distance to the nearest foreground pixel) - 0.5 on background, in pixels (CV_32F,
// fg's size); exact Euclidean distances between pixel centres (the separable lower-envelope
// transform of Felzenszwalb and Huttenlocher, in integers), over the pixels of `fg` only. Where
// `fg` holds no pixel of the other kind, the distance is its diagonal plus one pixel.
void SignedDistanceOfMask(const cv::Mat& fg, cv::Mat* signed_dist);

// The visual hull of `masks` (one CV_8UC1 per camera, nonzero = foreground, of the camera's
// size). Errors name the camera or option at fault.
Result<HullResult> ComputeVisualHull(const std::vector<Camera>& cameras,
                                     const std::vector<cv::Mat>& masks,
                                     const VisualHullOptions& options);

// Plain carving of the lattice of ComputeVisualHull (same volume, voxel size, tolerance and
// min_views, plain voting: reject_outlier_views is ignored; no component filter).
Result<DenseCarveResult> DenseCarve(const std::vector<Camera>& cameras,
                                    const std::vector<cv::Mat>& masks,
                                    const VisualHullOptions& options);

}  // namespace mocap
