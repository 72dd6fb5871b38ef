// Extraction of a closed, 2-manifold triangle mesh from a scalar field sampled on a regular grid.
//
// Two ways to triangulate the grid's cubes (IsoSurfaceMethod), both watertight and 2-manifold:
// - Marching tetrahedra on the Kuhn (Freudenthal) split of every grid cube into six tetrahedra
//   that share the cube's main diagonal. The split is the same in every cube, so the tetrahedra
//   of neighbouring cubes meet face to face, and the field's linear interpolant on them is one
//   piecewise-linear function whose zero set is a 2-manifold without ambiguous cases. Vertices
//   lie on the cube's 12 edges, its face diagonals and its main diagonal.
// - Marching cubes, vertices on the cube's 12 edges only, about a third of the triangles. Each
//   face of a cube is cut by segments between its crossed edges; a face whose inside corners
//   are diagonal ("ambiguous") cuts each inside corner off on its own, a rule that depends on
//   the face alone, so the two cubes that share a face cut it alike. The segments form closed
//   loops on the cube's surface, each a polygon fanned into triangles. Inside samples are
//   therefore connected through the grid's edges only (6-neighbours): two inside samples that
//   share only a face diagonal or a cube diagonal get separate surfaces.
// A surface vertex lies on each grid edge whose end values straddle the iso value and is shared
// by every cell around that edge, so the mesh is watertight.
#pragma once

#include <array>
#include <functional>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// How the grid's cubes are triangulated; see the top of this file.
enum class IsoSurfaceMethod {
  kTetrahedra,  // marching tetrahedra on the Kuhn split (the default)
  kCubes,       // marching cubes, inside samples joined through grid edges only
};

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

// Either of the above by `method` (an empty `crossing`: linear interpolation).
TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso, const EdgeCrossingFn& crossing,
                          IsoSurfaceMethod method);

// The layout of a ScalarGrid without its values, for fields that are known only near the
// surface: sample (i, j, k) sits at origin + spacing * (i, j, k).
struct SampleLattice {
  Vec3 origin = Vec3::Zero();           // position of sample (0, 0, 0) (metres)
  double spacing = 1.0;                 // distance between neighbouring samples (metres)
  std::array<int, 3> dims = {0, 0, 0};  // samples along x, y, z

  // Checks that the spacing is positive and finite and that no dimension is negative.
  Status Validate() const;
};

// The field's value at sample (i, j, k) of a SampleLattice.
using SampleFieldFn = std::function<double(int i, int j, int k)>;

// ExtractIsoSurface evaluated only in the listed cubes, for a surface that passes through few of
// a large lattice's cubes. Cube (i, j, k) spans samples i..i+1, j..j+1, k..k+1, with
// 0 <= i < dims[0] - 1 and so on. `field` is called once for each distinct corner of the listed
// cubes (the values are cached per sample) and nowhere else; `crossing` places the vertices as
// in ExtractIsoSurface, linear interpolation when empty. The cubes may come in any order and
// more than once; cubes whose corners are all inside or all outside produce nothing. When
// `cubes` holds every cube whose corners are not all alike, the result is exactly
// ExtractIsoSurface's on the same field and method (the same vertices and faces in the same order),
// so closed and 2-manifold; a mixed cube left out leaves a hole. With num_threads > 1 the layers of
// cubes are split into up to that many slabs marched at the same time, and the result is the
// same mesh; `field` and `crossing` must then be safe to call from several threads at once, and
// are called once per slab for the samples and edges on the planes between slabs. Fails on a
// cube outside the lattice, an invalid lattice or num_threads < 1.
Result<TriMesh> ExtractIsoSurfaceInCubes(const SampleLattice& lattice,
                                         const std::vector<std::array<int, 3>>& cubes,
                                         const SampleFieldFn& field, double iso = 0.0,
                                         const EdgeCrossingFn& crossing = EdgeCrossingFn(),
                                         int num_threads = 1,
                                         IsoSurfaceMethod method = IsoSurfaceMethod::kTetrahedra);

}  // namespace mocap
