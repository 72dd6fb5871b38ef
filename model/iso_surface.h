// Extraction of a closed, 2-manifold triangle mesh from a scalar field sampled on a regular grid.
//
// The method is marching tetrahedra on the Kuhn (Freudenthal) split of every grid cube into six
// tetrahedra that share the cube's main diagonal. The split is the same in every cube, so the
// tetrahedra of neighbouring cubes meet face to face, and the field's linear interpolant on them
// is one piecewise-linear function whose zero set is a 2-manifold without ambiguous cases. A
// surface vertex lies on each grid edge whose end values straddle the iso value and is shared by
// every tetrahedron around that edge, so the mesh is watertight.
#pragma once

#include <array>
#include <functional>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// Scalar samples on a regular axis-aligned grid; values below the iso value are inside.
//   Sample (i, j, k), 0 <= i < dims[0], 0 <= j < dims[1], 0 <= k < dims[2], sits at
//   origin + spacing * (i, j, k) and is values[i + dims[0] * (j + dims[1] * k)] (x fastest).
struct ScalarGrid {
  Vec3 origin = Vec3::Zero();           // position of sample (0, 0, 0) (metres)
  double spacing = 1.0;                 // distance between neighbouring samples (metres)
  std::array<int, 3> dims = {0, 0, 0};  // samples along x, y, z
  std::vector<double> values;           // dims[0] * dims[1] * dims[2] samples, layout above

  // A grid of the given size with every value set to `fill`.
  static ScalarGrid Filled(const Vec3& origin, double spacing, const std::array<int, 3>& dims,
                           double fill);
  size_t Index(int i, int j, int k) const {
    return static_cast<size_t>(i) + static_cast<size_t>(dims[0]) *
                                        (static_cast<size_t>(j) + static_cast<size_t>(dims[1]) * k);
  }
  double& at(int i, int j, int k) { return values[Index(i, j, k)]; }
  double at(int i, int j, int k) const { return values[Index(i, j, k)]; }
  Vec3 Position(int i, int j, int k) const { return origin + spacing * Vec3(i, j, k); }
  // Checks that the spacing is positive and finite and that values has dims' product entries.
  Status Validate() const;
};

// Where the surface crosses the grid edge from sample position a (field value fa) to sample b
// (fb), as a fraction t of the way from a to b; called once for each edge with one end inside
// and one outside (a is the end nearer the grid's origin). The result is clamped to
// [0.001, 0.999] so that vertices stay distinct.
using EdgeCrossingFn = std::function<double(const Vec3& a, const Vec3& b, double fa, double fb)>;

// The iso-surface {f = iso} as a closed, 2-manifold mesh whose triangles face the side where f
// is larger (outwards, for a field that is negative inside). A sample equal to iso counts as
// outside, and samples on the grid's boundary count as outside whatever their value, so the
// surface is closed even where the inside reaches the grid's edge. Vertices are placed by linear
// interpolation along the grid edges. An empty mesh if no sample is inside.
TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso = 0.0);

// The same, with each vertex placed by `crossing` (e.g. from a sub-voxel signed distance)
// instead of by linear interpolation.
TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso, const EdgeCrossingFn& crossing);

}  // namespace mocap
