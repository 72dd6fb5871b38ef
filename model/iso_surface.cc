#include "model/iso_surface.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <tuple>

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

// The triangles of a whole cube per inside mask (bit c set if corner c is inside): the crossed
// cube edges in the order of their first use, and each triangle as three indices into them,
// facing the outside corners.
struct CubeCases {
  struct Edge {
    uint8_t lo, hi;  // cube corners, lo's offset bits a subset of hi's
  };
  struct Case {
    std::vector<Edge> edges;
    std::vector<std::array<uint8_t, 3>> triangles;
  };
  Case cases[256];
  // The directions (lo ^ hi) of the edges the cases use, numbered: code_slot[code] is the
  // direction's place in a sample's edge cache, -1 if unused; num_codes of them (3 for cubes,
  // the axes; 7 for tetrahedra, with the diagonals).
  int code_slot[8];
  int num_codes = 0;

  explicit CubeCases(IsoSurfaceMethod method) {
    for (int mask = 1; mask < 255; ++mask) {
      if (method == IsoSurfaceMethod::kTetrahedra) {
        BuildTetrahedra(mask);
      } else {
        BuildCube(mask);
      }
    }
    bool used[8] = {};
    for (const Case& c : cases) {
      for (const Edge& e : c.edges) used[e.lo ^ e.hi] = true;
    }
    for (int code = 0; code < 8; ++code) code_slot[code] = used[code] ? num_codes++ : -1;
  }

  // The triangle through cube edges (a0, b0), (a1, b1), (a2, b2) (corner pairs in any order).
  void Add(int mask, const std::array<std::array<int, 2>, 3>& tri) {
    Case& c = cases[mask];
    std::array<uint8_t, 3> local;
    for (int e = 0; e < 3; ++e) {
      int a = tri[e][0], b = tri[e][1];
      if ((a & b) != a) std::swap(a, b);
      size_t n = 0;
      while (n < c.edges.size() && !(c.edges[n].lo == a && c.edges[n].hi == b)) ++n;
      if (n == c.edges.size())
        c.edges.push_back({static_cast<uint8_t>(a), static_cast<uint8_t>(b)});
      local[e] = static_cast<uint8_t>(n);
    }
    c.triangles.push_back(local);
  }

  // The six tetrahedra's triangles, in the order of the tetrahedra.
  void BuildTetrahedra(int mask) {
    const KuhnTables& tables = Tables();
    for (int t = 0; t < 6; ++t) {
      int tmask = 0;
      for (int v = 0; v < 4; ++v) tmask |= ((mask >> tables.corners[t][v]) & 1) << v;
      for (const TetTriangle& tri : tables.triangles[t][tmask]) {
        std::array<std::array<int, 2>, 3> edges;
        for (int e = 0; e < 3; ++e) {
          edges[e] = {tables.corners[t][tri.in[e]], tables.corners[t][tri.out[e]]};
        }
        Add(mask, edges);
      }
    }
  }

  // Marching cubes by loops on the cube's surface (see the header). Points are in doubled
  // integer coordinates (an edge's vertex at the sum of its corners' offsets, its midpoint), so
  // the orientation tests and the choice of triangulation are exact.
  void BuildCube(int mask) {
    // The faces' corners in cyclic order, and their outward normals.
    static const int kFaces[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                     {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
    static const int kNormals[6][3] = {{-1, 0, 0}, {1, 0, 0},  {0, -1, 0},
                                       {0, 1, 0},  {0, 0, -1}, {0, 0, 1}};
    auto inside = [&](int c) { return ((mask >> c) & 1) != 0; };
    auto key = [](int a, int b) { return std::min(a, b) * 8 + std::max(a, b); };
    auto mid = [](int a, int b) -> Eigen::Vector3i { return CornerOffset(a) + CornerOffset(b); };
    // Oriented segments: next[key of the start edge] = the end edge, with the corner the
    // segment cuts off on its right seen from outside the cube when that corner is inside, on
    // its left when outside; so every loop runs clockwise around the inside seen from outside
    // the cube, and its triangles face the outside corners.
    int next[64];
    std::fill(next, next + 64, -1);
    std::array<int, 2> ends[64];
    auto segment = [&](int f, std::array<int, 2> p, std::array<int, 2> q, int cut) {
      const Eigen::Vector3i n(kNormals[f][0], kNormals[f][1], kNormals[f][2]);
      const Eigen::Vector3i pm = mid(p[0], p[1]), qm = mid(q[0], q[1]);
      const Eigen::Vector3i r = 2 * CornerOffset(cut) - pm;
      const int side = (qm - pm).cross(r).dot(n);  // > 0: `cut` on the left
      if ((side > 0) == inside(cut)) std::swap(p, q);
      next[key(p[0], p[1])] = key(q[0], q[1]);
      ends[key(p[0], p[1])] = p;
      ends[key(q[0], q[1])] = q;
    };
    for (int f = 0; f < 6; ++f) {
      const int* c = kFaces[f];
      int crossed[4], num_crossed = 0, num_inside = 0;
      for (int k = 0; k < 4; ++k) {
        num_inside += inside(c[k]);
        if (inside(c[k]) != inside(c[(k + 1) % 4])) crossed[num_crossed++] = k;
      }
      if (num_crossed == 2) {
        // The corner to cut: the lone inside or outside one, else one of two inside neighbours.
        int cut = -1;
        for (int k = 0; k < 4 && cut < 0; ++k) {
          const int same =
              (inside(c[(k + 1) % 4]) == inside(c[k])) + (inside(c[(k + 3) % 4]) == inside(c[k]));
          if (same == 0 || (num_inside == 2 && inside(c[k]))) cut = c[k];
        }
        const int e0 = crossed[0], e1 = crossed[1];
        segment(f, {c[e0], c[(e0 + 1) % 4]}, {c[e1], c[(e1 + 1) % 4]}, cut);
      } else if (num_crossed == 4) {
        for (int k = 0; k < 4; ++k) {
          if (!inside(c[k])) continue;
          segment(f, {c[(k + 3) % 4], c[k]}, {c[k], c[(k + 1) % 4]}, c[k]);
        }
      }
    }
    bool used[64] = {};
    for (int start = 0; start < 64; ++start) {
      if (next[start] < 0 || used[start]) continue;
      std::vector<int> loop;
      for (int e = start; !used[e]; e = next[e]) {
        used[e] = true;
        loop.push_back(e);
      }
      const int m = static_cast<int>(loop.size());
      // The fan whose smallest triangle is largest among those whose triangles all turn the
      // way of the loop (its Newell normal) and whose diagonals do not lie in a face of the
      // cube (there they would meet the triangles of the neighbouring cube); the first such
      // apex on ties.
      std::vector<Eigen::Vector3i> p(m);
      for (int v = 0; v < m; ++v) p[v] = mid(ends[loop[v]][0], ends[loop[v]][1]);
      Eigen::Vector3i normal = Eigen::Vector3i::Zero();
      for (int v = 0; v < m; ++v) normal += p[v].cross(p[(v + 1) % m]);
      // Two vertices share a face when a coordinate is 0 (or 2) at both.
      auto share_face = [&](int a, int b) {
        for (int d = 0; d < 3; ++d) {
          if (p[a][d] == p[b][d] && p[a][d] != 1) return true;
        }
        return false;
      };
      int best = -1;
      double best_area = 0;
      for (int apex = 0; apex < m; ++apex) {
        double smallest = std::numeric_limits<double>::infinity();
        for (int t = 1; t + 1 < m; ++t) {
          const Eigen::Vector3i& a = p[apex];
          const Eigen::Vector3i n = (p[(apex + t) % m] - a).cross(p[(apex + t + 1) % m] - a);
          const bool crosses_face = t + 1 < m - 1 && share_face(apex, (apex + t + 1) % m);
          smallest = std::min(smallest, n.dot(normal) > 0 && !crosses_face
                                            ? std::sqrt(n.cast<double>().squaredNorm())
                                            : -1.0);
        }
        if (smallest > best_area) {
          best_area = smallest;
          best = apex;
        }
      }
      // Every loop of the 254 cases has such an apex (the tests check each case's surface).
      best = std::max(best, 0);
      for (int t = 1; t + 1 < m; ++t) {
        Add(mask, {ends[loop[best]], ends[loop[(best + t) % m]], ends[loop[(best + t + 1) % m]]});
      }
    }
  }
};

const CubeCases& Cases(IsoSurfaceMethod method) {
  static const CubeCases tetrahedra(IsoSurfaceMethod::kTetrahedra);
  static const CubeCases cubes(IsoSurfaceMethod::kCubes);
  return method == IsoSurfaceMethod::kTetrahedra ? tetrahedra : cubes;
}

// Per-sample and per-edge caches of two consecutive layers of samples (z and z + 1), for
// marching cubes layer by layer. Each entry carries the layer it was written for (offset by an
// epoch, so that the storage serves one call after another), so that a layer's storage is
// reused two layers later without being cleared.
class LayerCaches {
 public:
  // Prepares the caches for a lattice of nx * ny samples a layer and nz layers, with
  // `num_codes` edge directions a sample (CubeCases::num_codes). The entries are packed (a
  // sample's value and stamp together, only the directions used), so that two layers of a
  // person's hull at 5 mm (19k samples a layer) stay in a core's cache.
  void Begin(int nx, int ny, int nz, int num_codes) {
    const size_t layer_size = static_cast<size_t>(nx) * ny;
    if (layer_size != layer_size_ || nx != nx_ || num_codes != num_codes_ ||
        epoch_ > std::numeric_limits<int>::max() / 2 - nz - 2) {
      nx_ = nx;
      layer_size_ = layer_size;
      num_codes_ = num_codes;
      values_.assign(2 * layer_size_, ValueEntry{-1, 0.0});
      edges_.assign(2 * layer_size_ * num_codes_, EdgeEntry{-1, -1});
      epoch_ = 0;
    } else {
      epoch_ += last_nz_ + 2;  // above every layer stamped so far
    }
    last_nz_ = nz;
  }
  // The slot of sample (i, j) of layer z.
  size_t Slot(int i, int j, int z) const {
    return static_cast<size_t>(z & 1) * layer_size_ + static_cast<size_t>(j) * nx_ + i;
  }
  // The cached value at `slot` (Slot of a sample of layer z), or nullptr; and its store.
  double* ValueAt(size_t slot, int z) {
    ValueEntry& e = values_[slot];
    return e.layer == epoch_ + z ? &e.value : nullptr;
  }
  double StoreAt(size_t slot, int z, double v) {
    values_[slot] = {epoch_ + z, v};
    return v;
  }
  // The vertex id of the edge of direction slot `code_slot` (CubeCases::code_slot) whose lower
  // sample is (i, j, z); -1 if none.
  int& EdgeId(int i, int j, int z, int code_slot) {
    EdgeEntry& e = edges_[Slot(i, j, z) * num_codes_ + code_slot];
    if (e.layer != epoch_ + z) e = {epoch_ + z, -1};
    return e.id;
  }

 private:
  struct ValueEntry {
    int layer;
    double value;
  };
  struct EdgeEntry {
    int layer;
    int id;
  };
  int nx_ = 0;
  size_t layer_size_ = 0;
  int num_codes_ = 0;
  int epoch_ = 0, last_nz_ = 0;
  std::vector<ValueEntry> values_;
  std::vector<EdgeEntry> edges_;
};

// What marching a run of cube layers produced, with vertex ids of its own.
struct SlabOutput {
  std::vector<double> vertices;  // 3 per vertex
  std::vector<int> faces;        // 3 per face
  // The vertices on edges that lie in the planes z = bottom_z and z = top_z, which the slabs
  // below and above may share: (edge key (j * nx + i) * 8 + code of the lower sample, vertex).
  std::vector<std::pair<size_t, int>> bottom, top;
  LayerCaches cache;
};

// Marches the cubes [begin, end) (in scan order) into `out`; see ExtractIsoSurfaceInCubes.
void MarchCubes(const SampleLattice& lattice, const std::array<int, 3>* begin,
                const std::array<int, 3>* end, const SampleFieldFn& field, double iso,
                const EdgeCrossingFn& crossing, const CubeCases& cases, int bottom_z, int top_z,
                SlabOutput* out) {
  const int nx = lattice.dims[0], ny = lattice.dims[1], nz = lattice.dims[2];
  LayerCaches& cache = out->cache;
  cache.Begin(nx, ny, nz, cases.num_codes);
  std::vector<double>& vertices = out->vertices;
  std::vector<int>& faces = out->faces;
  vertices.clear();
  faces.clear();
  out->bottom.clear();
  out->top.clear();
  for (const std::array<int, 3>* q = begin; q != end; ++q) {
    const int i = (*q)[0], j = (*q)[1], k = (*q)[2];
    double v[8];
    // The corners' cache slots: corner c is (i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2)).
    const size_t s0 = cache.Slot(i, j, k), s1 = cache.Slot(i, j, k + 1);
    const size_t slots[8] = {s0, s0 + 1, s0 + nx, s0 + nx + 1, s1, s1 + 1, s1 + nx, s1 + nx + 1};
    for (int c = 0; c < 8; ++c) {
      const int ck = k + (c >> 2);
      if (const double* cached = cache.ValueAt(slots[c], ck)) {
        v[c] = *cached;
      } else {
        v[c] = cache.StoreAt(slots[c], ck, field(i + (c & 1), j + ((c >> 1) & 1), ck));
      }
    }
    int mask = 0;
    if (i > 0 && j > 0 && k > 0 && i + 2 < nx && j + 2 < ny && k + 2 < nz) {
      for (int c = 0; c < 8; ++c) {
        if (v[c] < iso) mask |= 1 << c;
      }
    } else {
      for (int c = 0; c < 8; ++c) {
        const int ci = i + (c & 1), cj = j + ((c >> 1) & 1), ck = k + ((c >> 2) & 1);
        // Samples on the lattice's boundary are outside, as in the dense extraction.
        const bool boundary =
            ci == 0 || cj == 0 || ck == 0 || ci == nx - 1 || cj == ny - 1 || ck == nz - 1;
        if (!boundary && v[c] < iso) mask |= 1 << c;
      }
    }
    if (mask == 0 || mask == 255) continue;
    const CubeCases::Case& cube = cases.cases[mask];
    int ids[19];
    for (size_t e = 0; e < cube.edges.size(); ++e) {
      const int a = cube.edges[e].lo, b = cube.edges[e].hi;
      const int li = i + (a & 1), lj = j + ((a >> 1) & 1), lk = k + ((a >> 2) & 1);
      const int code = a ^ b;
      int& id = cache.EdgeId(li, lj, lk, cases.code_slot[code]);
      if (id < 0) {
        const Vec3 pa = lattice.origin + lattice.spacing * Vec3(li, lj, lk);
        const Vec3 pb = lattice.origin +
                        lattice.spacing * Vec3(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
        const double fa = v[a], fb = v[b];
        double t = crossing ? crossing(pa, pb, fa, fb) : (iso - fa) / (fb - fa);
        if (!std::isfinite(t)) t = 0.5;
        t = std::clamp(t, 0.001, 0.999);
        id = static_cast<int>(vertices.size() / 3);
        const Vec3 p = pa + t * (pb - pa);
        vertices.push_back(p.x());
        vertices.push_back(p.y());
        vertices.push_back(p.z());
        if (code < 4 && (lk == bottom_z || lk == top_z)) {
          const size_t key = (static_cast<size_t>(lj) * nx + li) * 8 + code;
          (lk == bottom_z ? out->bottom : out->top).emplace_back(key, id);
        }
      }
      ids[e] = id;
    }
    for (const std::array<uint8_t, 3>& tri : cube.triangles) {
      faces.push_back(ids[tri[0]]);
      faces.push_back(ids[tri[1]]);
      faces.push_back(ids[tri[2]]);
    }
  }
}

}  // namespace

Status SampleLattice::Validate() const {
  if (!(spacing > 0) || !std::isfinite(spacing)) {
    return InvalidArgument("sample lattice: spacing " + std::to_string(spacing) +
                           " is not positive and finite");
  }
  if (dims[0] < 0 || dims[1] < 0 || dims[2] < 0) {
    return InvalidArgument("sample lattice: negative dimensions");
  }
  if (!origin.allFinite()) return InvalidArgument("sample lattice: origin is not finite");
  return Status::Ok();
}

Result<TriMesh> ExtractIsoSurfaceInCubes(const SampleLattice& lattice,
                                         const std::vector<std::array<int, 3>>& cubes,
                                         const SampleFieldFn& field, double iso,
                                         const EdgeCrossingFn& crossing, int num_threads,
                                         IsoSurfaceMethod method) {
  MOCAP_RETURN_IF_ERROR(lattice.Validate());
  const CubeCases& cases = Cases(method);
  if (num_threads < 1) {
    return InvalidArgument("ExtractIsoSurfaceInCubes: num_threads " + std::to_string(num_threads) +
                           " is not positive");
  }
  if (!field) return InvalidArgument("ExtractIsoSurfaceInCubes: no field");
  TriMesh mesh;
  mesh.V.resize(0, 3);
  mesh.F.resize(0, 3);
  const int nx = lattice.dims[0], ny = lattice.dims[1], nz = lattice.dims[2];
  for (size_t c = 0; c < cubes.size(); ++c) {
    const std::array<int, 3>& q = cubes[c];
    if (q[0] < 0 || q[1] < 0 || q[2] < 0 || q[0] + 1 >= nx || q[1] + 1 >= ny || q[2] + 1 >= nz) {
      return OutOfRange("ExtractIsoSurfaceInCubes: cube " + std::to_string(c) + " (" +
                        std::to_string(q[0]) + ", " + std::to_string(q[1]) + ", " +
                        std::to_string(q[2]) + ") is outside the lattice of " + std::to_string(nx) +
                        "x" + std::to_string(ny) + "x" + std::to_string(nz) + " samples");
    }
  }
  if (cubes.empty()) return mesh;
  // The cubes in scan order (z slowest, x fastest), the order of the dense extraction: the same
  // order of faces and of the vertices' first use. Sorted input is taken as it is.
  auto before = [](const std::array<int, 3>& a, const std::array<int, 3>& b) {
    return std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]);
  };
  const std::vector<std::array<int, 3>>* order = &cubes;
  std::vector<std::array<int, 3>> sorted;
  if (std::adjacent_find(cubes.begin(), cubes.end(), [&](const auto& a, const auto& b) {
        return !before(a, b);
      }) != cubes.end()) {
    sorted = cubes;
    std::sort(sorted.begin(), sorted.end(), before);
    sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
    order = &sorted;
  }

  // The mesh is built in storage kept per calling thread from one call to the next and copied
  // out at its exact size: a surface is extracted frame after frame, and fresh memory costs a
  // page fault per 4 KiB when first written, far more than the copy on some virtual machines.
  thread_local std::vector<SlabOutput> thread_slabs;
  std::vector<SlabOutput>& slabs = thread_slabs;
  const std::array<int, 3>* first = order->data();
  const size_t n = order->size();
  // Slabs of whole layers with about as many cubes each.
  std::vector<size_t> cut = {0};
  const int parts = std::max(1, std::min(num_threads, static_cast<int>(n / 1024) + 1));
  for (int s = 1; s < parts; ++s) {
    size_t c = std::max(cut.back(), n * s / parts);
    while (c > 0 && c < n && first[c][2] == first[c - 1][2]) ++c;
    if (c > cut.back() && c < n) cut.push_back(c);
  }
  cut.push_back(n);
  const int num_slabs = static_cast<int>(cut.size()) - 1;
  if (static_cast<int>(slabs.size()) < num_slabs) slabs.resize(num_slabs);
  auto march = [&](int s) {
    const int bottom = num_slabs == 1 ? -1 : first[cut[s]][2];
    const int top = num_slabs == 1 ? -1 : first[cut[s + 1] - 1][2] + 1;
    MarchCubes(lattice, first + cut[s], first + cut[s + 1], field, iso, crossing, cases, bottom,
               top, &slabs[s]);
  };
  if (num_slabs == 1) {
    march(0);
    const SlabOutput& only = slabs[0];
    mesh.V = Eigen::Map<const Points3>(only.vertices.data(),
                                       static_cast<Eigen::Index>(only.vertices.size() / 3), 3);
    mesh.F = Eigen::Map<const Faces3>(only.faces.data(),
                                      static_cast<Eigen::Index>(only.faces.size() / 3), 3);
  } else {
    // On the OpenMP threads, which the callers' own parallel loops use too: threads of another
    // pool would compete with OpenMP's, which spin a while after each loop.
#pragma omp parallel for schedule(static, 1) num_threads(num_slabs)
    for (int s = 0; s < num_slabs; ++s) march(s);
    // Renumber: the vertices of each slab in its order, except those on the plane it shares
    // with the slab below, which that slab made first; this is the order of one pass.
    size_t total_vertices = 0, total_faces = 0;
    for (int s = 0; s < num_slabs; ++s) {
      total_vertices += slabs[s].vertices.size() / 3;
      total_faces += slabs[s].faces.size() / 3;
    }
    thread_local std::vector<double> thread_vertices;
    std::vector<double>& vertices = thread_vertices;
    vertices.clear();
    vertices.reserve(3 * total_vertices);
    mesh.F.resize(static_cast<Eigen::Index>(total_faces), 3);
    std::vector<int> remap;
    std::vector<std::pair<size_t, int>> below;  // the top plane of the previous slab, global ids
    int below_z = -1;
    Eigen::Index next_face = 0;
    for (int s = 0; s < num_slabs; ++s) {
      SlabOutput& slab = slabs[s];
      const int local = static_cast<int>(slab.vertices.size() / 3);
      remap.assign(local, -1);
      if (first[cut[s]][2] == below_z) {
        for (const auto& [key, id] : slab.bottom) {
          const auto it = std::lower_bound(below.begin(), below.end(), std::make_pair(key, -1));
          if (it != below.end() && it->first == key) remap[id] = it->second;
        }
      }
      for (int v = 0; v < local; ++v) {
        if (remap[v] >= 0) continue;
        remap[v] = static_cast<int>(vertices.size() / 3);
        vertices.insert(vertices.end(), slab.vertices.begin() + 3 * v,
                        slab.vertices.begin() + 3 * v + 3);
      }
      for (size_t f = 0; f < slab.faces.size(); f += 3, ++next_face) {
        int* row = mesh.F.row(next_face).data();
        row[0] = remap[slab.faces[f]];
        row[1] = remap[slab.faces[f + 1]];
        row[2] = remap[slab.faces[f + 2]];
      }
      below.clear();
      for (const auto& [key, id] : slab.top) below.emplace_back(key, remap[id]);
      std::sort(below.begin(), below.end());
      below_z = first[cut[s + 1] - 1][2] + 1;
    }
    mesh.V = Eigen::Map<const Points3>(vertices.data(),
                                       static_cast<Eigen::Index>(vertices.size() / 3), 3);
    if (vertices.capacity() > (size_t{64} << 20)) std::vector<double>().swap(vertices);
  }
  // Do not hold on to far more than a surface needs.
  for (SlabOutput& slab : slabs) {
    if (slab.vertices.capacity() > (size_t{64} << 20)) std::vector<double>().swap(slab.vertices);
    if (slab.faces.capacity() > (size_t{64} << 20)) std::vector<int>().swap(slab.faces);
  }
  return mesh;
}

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
  return ExtractIsoSurface(grid, iso, EdgeCrossingFn(), IsoSurfaceMethod::kTetrahedra);
}

TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso, const EdgeCrossingFn& crossing) {
  return ExtractIsoSurface(grid, iso, crossing, IsoSurfaceMethod::kTetrahedra);
}

TriMesh ExtractIsoSurface(const ScalarGrid& grid, double iso, const EdgeCrossingFn& crossing,
                          IsoSurfaceMethod method) {
  TriMesh mesh;
  mesh.V.resize(0, 3);
  mesh.F.resize(0, 3);
  if (!grid.Validate().ok()) return mesh;
  const int nx = grid.dims[0], ny = grid.dims[1], nz = grid.dims[2];
  if (nx < 2 || ny < 2 || nz < 2) return mesh;
  // The cubes whose corners are not all alike, with the grid's boundary samples outside, in scan
  // order; then the sparse extraction over them, which gives every other cube nothing.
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
  std::vector<std::array<int, 3>> cubes;
  for (int k = 0; k + 1 < nz; ++k) {
    for (int j = 0; j + 1 < ny; ++j) {
      for (int i = 0; i + 1 < nx; ++i) {
        const size_t s0 = grid.Index(i, j, k);
        int count = 0;
        for (int c = 0; c < 8; ++c) count += inside[s0 + corner_step[c]];
        if (count != 0 && count != 8) cubes.push_back({i, j, k});
      }
    }
  }
  SampleLattice lattice;
  lattice.origin = grid.origin;
  lattice.spacing = grid.spacing;
  lattice.dims = grid.dims;
  auto sparse = ExtractIsoSurfaceInCubes(
      lattice, cubes, [&](int i, int j, int k) { return grid.at(i, j, k); }, iso, crossing, 1,
      method);
  return sparse.ok() ? std::move(*sparse) : mesh;
}

}  // namespace mocap
