#include "model/mesh_cgal.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Polygon_mesh_processing/remesh.h>
#include <CGAL/Polygon_mesh_processing/self_intersections.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/Surface_mesh.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <exception>
#include <iterator>
#include <numeric>
#include <string>
#include <vector>

namespace mocap {

namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point>;
using VertexIndex = SurfaceMesh::Vertex_index;
namespace PMP = CGAL::Polygon_mesh_processing;

bool IndicesInRange(const TriMesh& mesh) {
  const int nv = mesh.num_vertices();
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      if (mesh.F(f, k) < 0 || mesh.F(f, k) >= nv) return false;
    }
  }
  return true;
}

// One use of an edge by a face: the unordered key, the face, and whether the face runs along
// it from the smaller to the larger vertex index.
struct EdgeUse {
  int64_t key;
  int face;
  bool forward;
  bool operator<(const EdgeUse& o) const { return key < o.key; }
};

// Every face's three edge uses, sorted by edge (indices must be in range).
std::vector<EdgeUse> SortedEdgeUses(const TriMesh& mesh) {
  std::vector<EdgeUse> uses;
  uses.reserve(static_cast<size_t>(mesh.num_faces()) * 3);
  const int64_t n = mesh.num_vertices();
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int a = mesh.F(f, k), b = mesh.F(f, (k + 1) % 3);
      const int lo = std::min(a, b), hi = std::max(a, b);
      uses.push_back({lo * n + hi, f, a < b});
    }
  }
  std::sort(uses.begin(), uses.end());
  return uses;
}

class UnionFind {
 public:
  explicit UnionFind(int n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0); }
  int Find(int x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  void Union(int a, int b) { parent_[Find(a)] = Find(b); }

 private:
  std::vector<int> parent_;
};

// Component id (0..count-1) of every face, connected through shared edges.
std::vector<int> FaceComponents(const TriMesh& mesh, int* count) {
  const std::vector<EdgeUse> uses = SortedEdgeUses(mesh);
  UnionFind uf(mesh.num_faces());
  for (size_t i = 1; i < uses.size(); ++i) {
    if (uses[i].key == uses[i - 1].key) uf.Union(uses[i].face, uses[i - 1].face);
  }
  std::vector<int> root_id(mesh.num_faces(), -1);
  std::vector<int> comp(mesh.num_faces());
  int n = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const int r = uf.Find(f);
    if (root_id[r] < 0) root_id[r] = n++;
    comp[f] = root_id[r];
  }
  *count = n;
  return comp;
}

// The faces of `keep` with their vertices renumbered and unused vertices dropped.
TriMesh SubMesh(const TriMesh& mesh, const std::vector<bool>& keep) {
  std::vector<int> new_index(mesh.num_vertices(), -1);
  int nv = 0, nf = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    if (!keep[f]) continue;
    ++nf;
    for (int k = 0; k < 3; ++k) {
      int& id = new_index[mesh.F(f, k)];
      if (id < 0) id = nv++;
    }
  }
  TriMesh out;
  out.V.resize(nv, 3);
  out.F.resize(nf, 3);
  for (int v = 0; v < mesh.num_vertices(); ++v) {
    if (new_index[v] >= 0) out.V.row(new_index[v]) = mesh.V.row(v);
  }
  int row = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    if (!keep[f]) continue;
    for (int k = 0; k < 3; ++k) out.F(row, k) = new_index[mesh.F(f, k)];
    ++row;
  }
  return out;
}

// Builds a CGAL surface mesh; fails (naming the face) if the mesh is not an oriented manifold.
Result<SurfaceMesh> ToSurfaceMesh(const TriMesh& mesh, const std::string& what) {
  if (!IndicesInRange(mesh)) return InvalidArgument(what + ": a face indexes a missing vertex");
  SurfaceMesh sm;
  sm.reserve(mesh.num_vertices(), mesh.num_faces() * 3 / 2, mesh.num_faces());
  std::vector<VertexIndex> vid(mesh.num_vertices());
  for (int v = 0; v < mesh.num_vertices(); ++v) {
    vid[v] = sm.add_vertex(Point(mesh.V(v, 0), mesh.V(v, 1), mesh.V(v, 2)));
  }
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const auto face = sm.add_face(vid[mesh.F(f, 0)], vid[mesh.F(f, 1)], vid[mesh.F(f, 2)]);
    if (face == SurfaceMesh::null_face()) {
      return InvalidArgument(what + ": face " + std::to_string(f) +
                             " makes the mesh non-manifold or inconsistently oriented");
    }
  }
  return sm;
}

// A surface mesh from a triangle soup, duplicating vertices where the soup is not manifold.
SurfaceMesh SoupToSurfaceMesh(const TriMesh& mesh) {
  std::vector<Point> points(mesh.num_vertices());
  for (int v = 0; v < mesh.num_vertices(); ++v) {
    points[v] = Point(mesh.V(v, 0), mesh.V(v, 1), mesh.V(v, 2));
  }
  std::vector<std::array<size_t, 3>> polygons(mesh.num_faces());
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) polygons[f][k] = static_cast<size_t>(mesh.F(f, k));
  }
  PMP::orient_polygon_soup(points, polygons);
  SurfaceMesh sm;
  PMP::polygon_soup_to_polygon_mesh(points, polygons, sm);
  return sm;
}

TriMesh FromSurfaceMesh(SurfaceMesh& sm) {
  sm.collect_garbage();
  TriMesh out;
  out.V.resize(static_cast<Eigen::Index>(sm.number_of_vertices()), 3);
  out.F.resize(static_cast<Eigen::Index>(sm.number_of_faces()), 3);
  for (VertexIndex v : sm.vertices()) {
    const Point& p = sm.point(v);
    out.V.row(static_cast<Eigen::Index>(v.idx())) << p.x(), p.y(), p.z();
  }
  Eigen::Index row = 0;
  for (auto f : sm.faces()) {
    int k = 0;
    for (VertexIndex v : CGAL::vertices_around_face(sm.halfedge(f), sm)) {
      if (k < 3) out.F(row, k) = static_cast<int>(v.idx());
      ++k;
    }
    ++row;
  }
  return out;
}

Result<TriMesh> Remesh(const TriMesh& mesh, double target_edge_length, int iterations,
                       const SurfaceProjection* project) {
  if (!(target_edge_length > 0) || !std::isfinite(target_edge_length)) {
    return InvalidArgument("isotropic remeshing: target edge length " +
                           std::to_string(target_edge_length) + " is not positive and finite");
  }
  if (iterations < 0) {
    return InvalidArgument("isotropic remeshing: iterations " + std::to_string(iterations) +
                           " is negative");
  }
  if (project != nullptr && !*project) {
    return InvalidArgument("isotropic remeshing: the projection is empty");
  }
  MOCAP_ASSIGN_OR_RETURN(SurfaceMesh sm, ToSurfaceMesh(mesh, "isotropic remeshing"));
  try {
    const auto np = PMP::parameters::number_of_iterations(static_cast<unsigned>(iterations));
    if (project != nullptr) {
      const SurfaceMesh* smp = &sm;
      auto functor = [smp, project](VertexIndex v) {
        const Point& p = smp->point(v);
        const Vec3 q = (*project)(Vec3(p.x(), p.y(), p.z()));
        return Point(q.x(), q.y(), q.z());
      };
      PMP::isotropic_remeshing(sm.faces(), target_edge_length, sm, np.projection_functor(functor));
    } else {
      PMP::isotropic_remeshing(sm.faces(), target_edge_length, sm, np);
    }
  } catch (const std::exception& e) {
    return Internal(std::string("isotropic remeshing failed: ") + e.what());
  }
  return FromSurfaceMesh(sm);
}

}  // namespace

bool IsClosed(const TriMesh& mesh) {
  if (mesh.num_faces() == 0 || !IndicesInRange(mesh)) return false;
  const std::vector<EdgeUse> uses = SortedEdgeUses(mesh);
  for (size_t i = 0; i < uses.size();) {
    size_t j = i;
    while (j < uses.size() && uses[j].key == uses[i].key) ++j;
    if (j - i < 2) return false;
    i = j;
  }
  return true;
}

bool IsTwoManifold(const TriMesh& mesh) {
  if (!IndicesInRange(mesh)) return false;
  const int nv = mesh.num_vertices(), nf = mesh.num_faces();
  for (int f = 0; f < nf; ++f) {
    if (mesh.F(f, 0) == mesh.F(f, 1) || mesh.F(f, 1) == mesh.F(f, 2) ||
        mesh.F(f, 2) == mesh.F(f, 0)) {
      return false;
    }
  }
  // The corners of every vertex v, as (next, previous) vertex of its faces, bucketed by v.
  std::vector<int> offset(nv + 1, 0);
  for (int f = 0; f < nf; ++f) {
    for (int k = 0; k < 3; ++k) ++offset[mesh.F(f, k) + 1];
  }
  for (int v = 0; v < nv; ++v) offset[v + 1] += offset[v];
  std::vector<std::array<int, 2>> corners(static_cast<size_t>(nf) * 3);
  std::vector<int> fill(offset.begin(), offset.end() - 1);
  for (int f = 0; f < nf; ++f) {
    for (int k = 0; k < 3; ++k) {
      corners[fill[mesh.F(f, k)]++] = {mesh.F(f, (k + 1) % 3), mesh.F(f, (k + 2) % 3)};
    }
  }
  std::vector<char> visited;
  for (int v = 0; v < nv; ++v) {
    const int begin = offset[v], n = offset[v + 1] - offset[v];
    if (n == 0) continue;
    const std::array<int, 2>* c = &corners[begin];
    // Each edge from v leaves through at most one face and arrives through at most one: then
    // every edge has one or two faces, in opposite directions.
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        if (c[i][0] == c[j][0] || c[i][1] == c[j][1]) return false;
      }
    }
    // The link edges next -> previous chain the faces around v; they must form one chain (an
    // open fan at a boundary, a closed one inside).
    visited.assign(n, 0);
    visited[0] = 1;
    int count = 1;
    for (int dir = 0; dir < 2; ++dir) {  // forwards, then backwards from the first corner
      int cur = 0;
      while (true) {
        int nxt = -1;
        for (int j = 0; j < n && nxt < 0; ++j) {
          if (dir == 0 ? c[j][0] == c[cur][1] : c[j][1] == c[cur][0]) nxt = j;
        }
        if (nxt < 0 || visited[nxt]) break;
        visited[nxt] = 1;
        ++count;
        cur = nxt;
      }
    }
    if (count != n) return false;
  }
  return true;
}

int EulerCharacteristic(const TriMesh& mesh) {
  if (!IndicesInRange(mesh)) return 0;
  std::vector<bool> used(mesh.num_vertices(), false);
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) used[mesh.F(f, k)] = true;
  }
  const int v = static_cast<int>(std::count(used.begin(), used.end(), true));
  const std::vector<EdgeUse> uses = SortedEdgeUses(mesh);
  int e = 0;
  for (size_t i = 0; i < uses.size(); ++i) {
    if (i == 0 || uses[i].key != uses[i - 1].key) ++e;
  }
  return v - e + mesh.num_faces();
}

int CountConnectedComponents(const TriMesh& mesh) {
  if (!IndicesInRange(mesh)) return 0;
  int count = 0;
  FaceComponents(mesh, &count);
  return count;
}

bool DoesSelfIntersect(const TriMesh& mesh) {
  if (mesh.num_faces() == 0 || !IndicesInRange(mesh)) return false;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    if (mesh.F(f, 0) == mesh.F(f, 1) || mesh.F(f, 1) == mesh.F(f, 2) ||
        mesh.F(f, 2) == mesh.F(f, 0)) {
      return true;  // a degenerate face
    }
  }
  try {
    Result<SurfaceMesh> sm = ToSurfaceMesh(mesh, "self-intersection test");
    if (sm.ok()) return PMP::does_self_intersect(*sm);
    return PMP::does_self_intersect(SoupToSurfaceMesh(mesh));
  } catch (const std::exception&) {
    // CGAL rejects only input it cannot test, which is degenerate in some way.
    return true;
  }
}

namespace {

// Signed volume enclosed by each face component (`comp` from FaceComponents).
std::vector<double> ComponentVolumes(const TriMesh& mesh, const std::vector<int>& comp, int count) {
  std::vector<double> volume(count, 0.0);
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0));
    const Vec3 b = mesh.V.row(mesh.F(f, 1));
    const Vec3 c = mesh.V.row(mesh.F(f, 2));
    volume[comp[f]] += a.dot(b.cross(c)) / 6.0;
  }
  return volume;
}

}  // namespace

bool IsOutwardOriented(const TriMesh& mesh) {
  if (!IsClosed(mesh) || !IsTwoManifold(mesh)) return false;
  int count = 0;
  const std::vector<int> comp = FaceComponents(mesh, &count);
  std::vector<double> volume = ComponentVolumes(mesh, comp, count);
  return std::all_of(volume.begin(), volume.end(), [](double v) { return v > 0; });
}

Result<TriMesh> IsotropicRemesh(const TriMesh& mesh, double target_edge_length, int iterations) {
  return Remesh(mesh, target_edge_length, iterations, nullptr);
}

Result<TriMesh> IsotropicRemesh(const TriMesh& mesh, double target_edge_length, int iterations,
                                const SurfaceProjection& project) {
  return Remesh(mesh, target_edge_length, iterations, &project);
}

namespace {

// The mutable mesh of CollapseShortEdges: faces per vertex, dead faces marked.
class CollapsibleMesh {
 public:
  explicit CollapsibleMesh(const TriMesh& mesh)
      : v_(mesh.num_vertices()),
        f_(mesh.num_faces()),
        alive_(mesh.num_faces(), 1),
        vf_(mesh.num_vertices()) {
    for (int v = 0; v < mesh.num_vertices(); ++v) v_[v] = mesh.V.row(v).transpose();
    for (int f = 0; f < mesh.num_faces(); ++f) {
      for (int k = 0; k < 3; ++k) {
        f_[f][k] = mesh.F(f, k);
        vf_[mesh.F(f, k)].push_back(f);
      }
    }
  }

  int num_faces() const { return static_cast<int>(f_.size()); }
  bool alive(int f) const { return alive_[f] != 0; }
  int corner(int f, int k) const { return f_[f][k]; }
  double SquaredLength(int a, int b) const { return (v_[a] - v_[b]).squaredNorm(); }

  // Collapses edge (a, b) into a at the midpoint if that is safe (see the header); true if done.
  bool TryCollapse(int a, int b, double max2) {
    int shared[2], count = 0;
    for (int f : vf_[a]) {
      if (f_[f][0] == b || f_[f][1] == b || f_[f][2] == b) {
        if (count == 2) return false;
        shared[count++] = f;
      }
    }
    if (count != 2) return false;  // a boundary edge
    const int c = Opposite(shared[0], a, b), d = Opposite(shared[1], a, b);
    if (c == d || vf_[c].size() <= 3 || vf_[d].size() <= 3) return false;
    Neighbours(a, &na_);
    Neighbours(b, &nb_);
    // Boundary vertices (more neighbours than faces) are left alone.
    if (na_.size() != vf_[a].size() || nb_.size() != vf_[b].size()) return false;
    common_.clear();
    std::set_intersection(na_.begin(), na_.end(), nb_.begin(), nb_.end(),
                          std::back_inserter(common_));
    if (common_.size() != 2) return false;  // the link condition
    const Vec3 m = 0.5 * (v_[a] + v_[b]);
    for (const std::vector<int>* ring : {&na_, &nb_}) {
      for (int w : *ring) {
        if (w != a && w != b && (v_[w] - m).squaredNorm() > max2) return false;
      }
    }
    Vec3 ring_normal = Vec3::Zero();
    for (int v : {a, b}) {
      for (int f : vf_[v]) ring_normal += FaceNormal(f, -1, m);
    }
    for (int v : {a, b}) {
      for (int f : vf_[v]) {
        if (f == shared[0] || f == shared[1]) continue;
        const Vec3 before = FaceNormal(f, -1, m);
        const Vec3 after = FaceNormal(f, v, m);
        const double after_norm = after.norm();
        if (after_norm < 1e-14 || after.dot(ring_normal) <= 0) return false;
        const double before_norm = before.norm();
        if (before_norm > 1e-14 && before.dot(after) < 0.5 * before_norm * after_norm) return false;
      }
    }
    // Apply: b's faces now use a; the two faces on the edge go.
    for (int f : shared) {
      alive_[f] = 0;
      for (int k = 0; k < 3; ++k) {
        std::vector<int>& list = vf_[f_[f][k]];
        list.erase(std::remove(list.begin(), list.end(), f), list.end());
      }
    }
    for (int f : vf_[b]) {
      for (int k = 0; k < 3; ++k) {
        if (f_[f][k] == b) f_[f][k] = a;
      }
      vf_[a].push_back(f);
    }
    vf_[b].clear();
    v_[a] = m;
    return true;
  }

  TriMesh Compact() const {
    std::vector<int> index(v_.size(), -1);
    int nv = 0, nf = 0;
    for (size_t v = 0; v < v_.size(); ++v) {
      if (!vf_[v].empty()) index[v] = nv++;
    }
    for (char a : alive_) nf += a;
    TriMesh out;
    out.V.resize(nv, 3);
    out.F.resize(nf, 3);
    for (size_t v = 0; v < v_.size(); ++v) {
      if (index[v] >= 0) out.V.row(index[v]) = v_[v].transpose();
    }
    int row = 0;
    for (size_t f = 0; f < f_.size(); ++f) {
      if (!alive_[f]) continue;
      for (int k = 0; k < 3; ++k) out.F(row, k) = index[f_[f][k]];
      ++row;
    }
    return out;
  }

 private:
  int Opposite(int f, int a, int b) const {
    for (int k = 0; k < 3; ++k) {
      if (f_[f][k] != a && f_[f][k] != b) return f_[f][k];
    }
    return -1;
  }

  void Neighbours(int v, std::vector<int>* out) const {
    out->clear();
    for (int f : vf_[v]) {
      for (int k = 0; k < 3; ++k) {
        if (f_[f][k] != v) out->push_back(f_[f][k]);
      }
    }
    std::sort(out->begin(), out->end());
    out->erase(std::unique(out->begin(), out->end()), out->end());
  }

  // Normal (twice the area) of face f, with vertex `moved` (if not -1) placed at m.
  Vec3 FaceNormal(int f, int moved, const Vec3& m) const {
    Vec3 p[3];
    for (int k = 0; k < 3; ++k) p[k] = f_[f][k] == moved ? m : v_[f_[f][k]];
    return (p[1] - p[0]).cross(p[2] - p[0]);
  }

  std::vector<Vec3> v_;
  std::vector<std::array<int, 3>> f_;
  std::vector<char> alive_;
  std::vector<std::vector<int>> vf_;
  std::vector<int> na_, nb_, common_;
};

}  // namespace

Result<TriMesh> CollapseShortEdges(const TriMesh& mesh, double min_edge_length,
                                   double max_edge_length) {
  if (!(min_edge_length > 0) || !std::isfinite(min_edge_length) ||
      !(max_edge_length > min_edge_length) || !std::isfinite(max_edge_length)) {
    return InvalidArgument("edge collapse: lengths " + std::to_string(min_edge_length) + ", " +
                           std::to_string(max_edge_length) +
                           " must be positive, finite and increasing");
  }
  if (!IsTwoManifold(mesh)) {
    return InvalidArgument("edge collapse: the input is not an oriented 2-manifold");
  }
  CollapsibleMesh m(mesh);
  const double min2 = min_edge_length * min_edge_length;
  const double max2 = max_edge_length * max_edge_length;
  // A vertex moved in a pass is not moved again in that pass, so that collapses spread evenly
  // instead of cascading into one vertex.
  std::vector<int> moved_in_pass(mesh.num_vertices(), -1);
  for (int pass = 0; pass < 50; ++pass) {
    int collapsed = 0;
    for (int f = 0; f < m.num_faces(); ++f) {
      for (int k = 0; k < 3 && m.alive(f); ++k) {
        const int a = m.corner(f, k), b = m.corner(f, (k + 1) % 3);
        if (moved_in_pass[a] == pass || moved_in_pass[b] == pass) continue;
        if (m.SquaredLength(a, b) >= min2) continue;
        if (m.TryCollapse(a, b, max2)) {
          moved_in_pass[a] = pass;
          ++collapsed;
        }
      }
    }
    if (collapsed == 0) break;
  }
  return m.Compact();
}

TriMesh KeepLargestComponents(const TriMesh& mesh, double min_volume_fraction) {
  if (!IndicesInRange(mesh) || mesh.num_faces() == 0) return mesh;
  int count = 0;
  const std::vector<int> comp = FaceComponents(mesh, &count);
  std::vector<double> volume = ComponentVolumes(mesh, comp, count);
  for (double& v : volume) v = std::abs(v);
  const double largest = *std::max_element(volume.begin(), volume.end());
  std::vector<bool> keep(mesh.num_faces());
  for (int f = 0; f < mesh.num_faces(); ++f) {
    keep[f] = volume[comp[f]] >= min_volume_fraction * largest;
  }
  return SubMesh(mesh, keep);
}

Result<TriMesh> FillHoles(const TriMesh& mesh) {
  MOCAP_ASSIGN_OR_RETURN(SurfaceMesh sm, ToSurfaceMesh(mesh, "hole filling"));
  try {
    std::vector<SurfaceMesh::Halfedge_index> borders;
    PMP::extract_boundary_cycles(sm, std::back_inserter(borders));
    for (size_t i = 0; i < borders.size(); ++i) {
      std::vector<SurfaceMesh::Face_index> patch;
      std::vector<VertexIndex> added;
      PMP::triangulate_and_refine_hole(sm, borders[i], std::back_inserter(patch),
                                       std::back_inserter(added));
      if (patch.empty()) {
        return Internal("hole filling: boundary loop " + std::to_string(i) + " of " +
                        std::to_string(borders.size()) + " could not be triangulated");
      }
    }
  } catch (const std::exception& e) {
    return Internal(std::string("hole filling failed: ") + e.what());
  }
  return FromSurfaceMesh(sm);
}

}  // namespace mocap
