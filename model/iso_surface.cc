#include "model/iso_surface.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

namespace mocap {

namespace {

// Cube corner c sits at offset (c & 1, (c >> 1) & 1, (c >> 2) & 1) from the cube's first sample.
Eigen::Vector3i CornerOffset(int c) { return {c & 1, (c >> 1) & 1, (c >> 2) & 1}; }

// One surface triangle of a tetrahedron: three tetrahedron edges, each as (inside local vertex,
// outside local vertex), in counter-clockwise order seen from the outside.
struct TetTriangle {
  int in[3];
  int out[3];
};

// The Kuhn split: tetrahedron t walks from corner 0 to corner 7 along the axes in the order of
// the t-th permutation, so its local vertices are cube corners.
struct KuhnTables {
  int corners[6][4];
  // Triangles per tetrahedron and inside mask (bit v set if local vertex v is inside).
  std::vector<TetTriangle> triangles[6][16];

  KuhnTables() {
    const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    for (int t = 0; t < 6; ++t) {
      int c = 0;
      corners[t][0] = c;
      for (int s = 0; s < 3; ++s) {
        c |= 1 << perms[t][s];
        corners[t][s + 1] = c;
      }
      for (int mask = 1; mask < 15; ++mask) BuildCase(t, mask);
    }
  }

  // Adds a triangle through the given edges, ordered so that its normal points to the outside
  // vertex `probe`. The test uses the edges' midpoints in exact integer lattice coordinates; the
  // interpolated triangle has the same orientation because it never degenerates while its
  // vertices slide along their edges.
  void AddOriented(int t, int mask, TetTriangle tri, int probe) {
    Eigen::Vector3i m[3];
    for (int k = 0; k < 3; ++k) {
      m[k] = CornerOffset(corners[t][tri.in[k]]) + CornerOffset(corners[t][tri.out[k]]);
    }
    const Eigen::Vector3i n = (m[1] - m[0]).cross(m[2] - m[0]);
    const Eigen::Vector3i to_probe = 2 * CornerOffset(corners[t][probe]) - m[0];
    if (n.dot(to_probe) < 0) {
      std::swap(tri.in[1], tri.in[2]);
      std::swap(tri.out[1], tri.out[2]);
    }
    triangles[t][mask].push_back(tri);
  }

  void BuildCase(int t, int mask) {
    std::vector<int> in, out;
    for (int v = 0; v < 4; ++v) ((mask >> v) & 1 ? in : out).push_back(v);
    if (in.size() == 1) {
      AddOriented(t, mask, {{in[0], in[0], in[0]}, {out[0], out[1], out[2]}}, out[0]);
    } else if (in.size() == 3) {
      AddOriented(t, mask, {{in[0], in[1], in[2]}, {out[0], out[0], out[0]}}, out[0]);
    } else {
      // The quadrilateral (i0,o0) (i0,o1) (i1,o1) (i1,o0), split along its first diagonal.
      const int qi[4] = {in[0], in[0], in[1], in[1]};
      const int qo[4] = {out[0], out[1], out[1], out[0]};
      AddOriented(t, mask, {{qi[0], qi[1], qi[2]}, {qo[0], qo[1], qo[2]}}, out[0]);
      AddOriented(t, mask, {{qi[0], qi[2], qi[3]}, {qo[0], qo[2], qo[3]}}, out[0]);
    }
  }
};

const KuhnTables& Tables() {
  static const KuhnTables tables;
  return tables;
}

TriMesh Extract(const ScalarGrid& grid, double iso, const EdgeCrossingFn* crossing) {
  TriMesh mesh;
  mesh.V.resize(0, 3);
  mesh.F.resize(0, 3);
  if (!grid.Validate().ok()) return mesh;
  const int nx = grid.dims[0], ny = grid.dims[1], nz = grid.dims[2];
  if (nx < 2 || ny < 2 || nz < 2) return mesh;
  const KuhnTables& tables = Tables();

  // Inside flags, with the grid's boundary samples outside.
  std::vector<uint8_t> inside(grid.values.size(), 0);
  for (int k = 1; k + 1 < nz; ++k) {
    for (int j = 1; j + 1 < ny; ++j) {
      for (int i = 1; i + 1 < nx; ++i) {
        const size_t s = grid.Index(i, j, k);
        inside[s] = grid.values[s] < iso;
      }
    }
  }
  const size_t sx = 1, sy = static_cast<size_t>(nx), sz = static_cast<size_t>(nx) * ny;
  const size_t corner_step[8] = {0, sx, sy, sx + sy, sz, sz + sx, sz + sy, sz + sx + sy};

  // Vertex ids of the grid edges whose lower sample lies in slab z = k, for two slabs at a time:
  // 7 edge directions (a non-zero 0/1 offset, code = dx + 2 dy + 4 dz) per sample.
  const size_t slab_size = static_cast<size_t>(nx) * ny * 8;
  std::vector<int> slab_ids[2] = {std::vector<int>(slab_size, -1), std::vector<int>(slab_size, -1)};
  std::vector<Vec3> vertices;
  std::vector<Eigen::Vector3i> faces;

  auto vertex_on_edge = [&](const Eigen::Vector3i& ga, const Eigen::Vector3i& gb) -> int {
    // Kuhn edges join samples whose offsets differ by a 0/1 vector: order them low to high.
    const bool a_low = ga.sum() < gb.sum();
    const Eigen::Vector3i lo = a_low ? ga : gb;
    const Eigen::Vector3i hi = a_low ? gb : ga;
    const Eigen::Vector3i d = hi - lo;
    const int code = d.x() + 2 * d.y() + 4 * d.z();
    int& id = slab_ids[lo.z() & 1][(static_cast<size_t>(lo.y()) * nx + lo.x()) * 8 + code];
    if (id >= 0) return id;
    const Vec3 pa = grid.Position(lo.x(), lo.y(), lo.z());
    const Vec3 pb = grid.Position(hi.x(), hi.y(), hi.z());
    const double fa = grid.at(lo.x(), lo.y(), lo.z());
    const double fb = grid.at(hi.x(), hi.y(), hi.z());
    double t = crossing != nullptr ? (*crossing)(pa, pb, fa, fb) : (iso - fa) / (fb - fa);
    if (!std::isfinite(t)) t = 0.5;
    t = std::clamp(t, 0.001, 0.999);
    id = static_cast<int>(vertices.size());
    vertices.push_back(pa + t * (pb - pa));
    return id;
  };

  for (int k = 0; k + 1 < nz; ++k) {
    // Slab k carries over from the previous layer of cubes; slab k + 1 starts empty.
    std::fill(slab_ids[(k + 1) & 1].begin(), slab_ids[(k + 1) & 1].end(), -1);
    if (k == 0) std::fill(slab_ids[0].begin(), slab_ids[0].end(), -1);
    for (int j = 0; j + 1 < ny; ++j) {
      for (int i = 0; i + 1 < nx; ++i) {
        const size_t s0 = grid.Index(i, j, k);
        int in[8];
        int count = 0;
        for (int c = 0; c < 8; ++c) {
          in[c] = inside[s0 + corner_step[c]];
          count += in[c];
        }
        if (count == 0 || count == 8) continue;
        const Eigen::Vector3i base(i, j, k);
        for (int t = 0; t < 6; ++t) {
          int mask = 0;
          for (int v = 0; v < 4; ++v) mask |= in[tables.corners[t][v]] << v;
          for (const TetTriangle& tri : tables.triangles[t][mask]) {
            Eigen::Vector3i f;
            for (int e = 0; e < 3; ++e) {
              f[e] = vertex_on_edge(base + CornerOffset(tables.corners[t][tri.in[e]]),
                                    base + CornerOffset(tables.corners[t][tri.out[e]]));
            }
            faces.push_back(f);
          }
        }
      }
    }
  }

  mesh.V.resize(static_cast<Eigen::Index>(vertices.size()), 3);
  for (size_t v = 0; v < vertices.size(); ++v) mesh.V.row(v) = vertices[v].transpose();
  mesh.F.resize(static_cast<Eigen::Index>(faces.size()), 3);
  for (size_t f = 0; f < faces.size(); ++f) mesh.F.row(f) = faces[f].transpose();
  return mesh;
}

}  // namespace

ScalarGrid ScalarGrid::Filled(const Vec3& origin, double spacing, const std::array<int, 3>& dims,
                              double fill) {
  ScalarGrid g;
  g.origin = origin;
  g.spacing = spacing;
  g.dims = dims;
  g.values.assign(
      static_cast<size_t>(std::max(dims[0], 0)) * std::max(dims[1], 0) * std::max(dims[2], 0),
      fill);
  return g;
}

Status ScalarGrid::Validate() const {
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    return InvalidArgument("scalar grid: spacing " + std::to_string(spacing) +
                           " is not positive and finite");
  }
  if (dims[0] < 0 || dims[1] < 0 || dims[2] < 0) {
    return InvalidArgument("scalar grid: negative dimensions");
  }
  const size_t expected = static_cast<size_t>(dims[0]) * dims[1] * dims[2];
  if (values.size() != expected) {
    return InvalidArgument("scalar grid: " + std::to_string(values.size()) + " values for " +
                           std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
                           std::to_string(dims[2]) + " samples");
  }
  return Status::Ok();
}

TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso) {
  return Extract(grid, iso, nullptr);
}

TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso, const EdgeCrossingFn& crossing) {
  return Extract(grid, iso, crossing ? &crossing : nullptr);
}

}  // namespace mocap
