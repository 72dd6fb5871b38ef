#include "model/mesh_io.h"

// OpenMesh's VectorT leaves its components uninitialised by design and PropertyT::push_back
// copies a default-constructed one, which GCC flags at -O2. The IO header must come before the
// mesh kernel.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/IO/importer/ImporterT.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/System/omstream.hh>
#pragma GCC diagnostic pop

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>
#include <system_error>

namespace mocap {

namespace {

namespace fs = std::filesystem;

struct OmTraits : public OpenMesh::DefaultTraits {
  using Point = OpenMesh::Vec3d;
  using Normal = OpenMesh::Vec3d;
};
using OmMesh = OpenMesh::TriMesh_ArrayKernelT<OmTraits>;

enum class MeshFormat { kObj, kPly, kOff };

Result<MeshFormat> FormatOf(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (ext == ".obj") return MeshFormat::kObj;
  if (ext == ".ply") return MeshFormat::kPly;
  if (ext == ".off") return MeshFormat::kOff;
  return InvalidArgument(path.string() + ": unknown mesh format '" + ext +
                         "' (expected .obj, .ply or .off)");
}

// Checks that `path` names a readable, non-empty regular file.
Status CheckReadable(const fs::path& path) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) return NotFound(path.string() + ": no such file");
  if (!fs::is_regular_file(st)) return InvalidArgument(path.string() + ": not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return Status(StatusCode::kPermissionDenied, path.string() + ": cannot be opened for reading");
  }
  if (fs::file_size(path, ec) == 0 && !ec) return InvalidArgument(path.string() + ": empty file");
  return Status::Ok();
}

// Checks a PLY header before OpenMesh reads it (OpenMesh 9's PLY reader loops forever on a
// header without `end_header`, so an untrusted file must not reach it unchecked) and returns the
// number of faces it declares.
Result<long> CheckPlyHeader(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  const std::string where = path.string();
  std::string line;
  constexpr int kMaxHeaderLines = 10000;
  bool format = false, vertices = false;
  long faces = 0;
  for (int n = 1; n <= kMaxHeaderLines && std::getline(in, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string keyword;
    ls >> keyword;
    if (n == 1) {
      if (keyword != "ply") return DataLoss(where + ": not a PLY file (no 'ply' magic line)");
      continue;
    }
    if (keyword == "end_header") {
      if (!format) return DataLoss(where + ": PLY header has no 'format' line");
      if (!vertices) return DataLoss(where + ": PLY header has no 'element vertex' line");
      return faces;
    }
    if (keyword == "format") {
      std::string kind;
      ls >> kind;
      if (kind != "ascii" && kind != "binary_little_endian" && kind != "binary_big_endian") {
        return DataLoss(where + ":" + std::to_string(n) + ": unknown PLY format '" + kind + "'");
      }
      format = true;
    } else if (keyword == "element") {
      std::string name;
      long count = -1;
      ls >> name >> count;
      if (count < 0) {
        return DataLoss(where + ":" + std::to_string(n) + ": bad element line '" + line + "'");
      }
      if (name == "vertex") vertices = true;
      if (name == "face") faces = count;
    } else if (keyword != "property" && keyword != "comment" && keyword != "obj_info" &&
               !keyword.empty()) {
      return DataLoss(where + ":" + std::to_string(n) + ": unknown PLY header keyword '" + keyword +
                      "'");
    }
  }
  return DataLoss(where + ": PLY header has no 'end_header' line (truncated?)");
}

// The number of faces an OBJ file lists (its `f` lines).
long CountObjFaces(const fs::path& path) {
  std::ifstream in(path);
  std::string line;
  long faces = 0;
  while (std::getline(in, line)) {
    size_t i = line.find_first_not_of(" \t");
    if (i != std::string::npos && line[i] == 'f' && i + 1 < line.size() &&
        (line[i + 1] == ' ' || line[i + 1] == '\t')) {
      ++faces;
    }
  }
  return faces;
}

// The number of faces an ASCII OFF header declares, or -1 when it cannot tell (binary OFF).
long CountOffFaces(const fs::path& path) {
  std::ifstream in(path);
  std::string token;
  if (!(in >> token) || token.size() < 3 || token.compare(token.size() - 3, 3, "OFF") != 0) {
    return -1;
  }
  long counts[2];
  for (long& c : counts) {
    while (in >> token && token[0] == '#') std::getline(in, token);
    char* end = nullptr;
    c = std::strtol(token.c_str(), &end, 10);
    if (end == token.c_str() || *end != '\0') return -1;  // "BINARY" or malformed
  }
  return counts[1];
}

// The standard importer, counting the faces the file declares and those it could not add as
// given. OpenMesh's half-edge structure cannot hold a non-manifold ("complex") edge or vertex:
// the stock importer then re-adds the face on duplicated vertices, and a polygon whose first
// fan triangles fail loses them silently.
class CheckingImporter : public OpenMesh::IO::ImporterT<OmMesh> {
 public:
  using Base = OpenMesh::IO::ImporterT<OmMesh>;
  using Base::add_face;

  explicit CheckingImporter(OmMesh& mesh) : Base(mesh), mesh_(mesh) {}

  OpenMesh::FaceHandle add_face(const VHandles& indices) override {
    ++file_faces_;
    const size_t vertices_before = mesh_.n_vertices();
    const size_t faces_before = mesh_.n_faces();
    const OpenMesh::FaceHandle fh = Base::add_face(indices);
    const size_t expected = indices.size() >= 3 ? indices.size() - 2 : 0;
    if (mesh_.n_vertices() != vertices_before) {
      ++split_faces_;
    } else if (!fh.is_valid() || mesh_.n_faces() - faces_before != expected) {
      ++dropped_faces_;
    }
    return fh;
  }

  size_t file_faces() const { return file_faces_; }
  size_t split_faces() const { return split_faces_; }
  size_t dropped_faces() const { return dropped_faces_; }

 private:
  OmMesh& mesh_;
  size_t file_faces_ = 0;
  size_t split_faces_ = 0;
  size_t dropped_faces_ = 0;
};

TriMesh ToTriMesh(const OmMesh& om) {
  TriMesh mesh;
  mesh.V.resize(static_cast<Eigen::Index>(om.n_vertices()), 3);
  for (const auto vh : om.vertices()) {
    const OpenMesh::Vec3d& p = om.point(vh);
    mesh.V.row(vh.idx()) << p[0], p[1], p[2];
  }
  mesh.F.resize(static_cast<Eigen::Index>(om.n_faces()), 3);
  for (const auto fh : om.faces()) {
    int k = 0;
    for (const auto vh : om.fv_range(fh)) {
      if (k < 3) mesh.F(fh.idx(), k) = vh.idx();
      ++k;
    }
  }
  return mesh;
}

// Parses a non-negative or negative (relative) OBJ vertex index at the start of `token`.
// Returns the 0-based index, or -1 when the token is not an index.
long ParseObjIndex(const std::string& token, size_t vertices_so_far) {
  const char* begin = token.c_str();
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(begin, &end, 10);
  if (end == begin || errno != 0 || (*end != '\0' && *end != '/') || v == 0) return -1;
  if (v < 0) {
    const long i = static_cast<long>(vertices_so_far) + v;
    return i < 0 ? -1 : i;
  }
  return v - 1;
}

}  // namespace

Status MeshWriteOptions::Validate() const {
  if (vertex_normals.size() > 0 && !vertex_normals.allFinite()) {
    return InvalidArgument("mesh write options: vertex_normals are not finite");
  }
  return Status::Ok();
}

Result<TriMesh> ReadMesh(const fs::path& path) {
  MOCAP_ASSIGN_OR_RETURN(const MeshFormat format, FormatOf(path));
  MOCAP_RETURN_IF_ERROR(CheckReadable(path));
  long declared_faces = -1;
  if (format == MeshFormat::kPly) {
    MOCAP_ASSIGN_OR_RETURN(declared_faces, CheckPlyHeader(path));
  } else if (format == MeshFormat::kObj) {
    declared_faces = CountObjFaces(path);
  } else {
    declared_faces = CountOffFaces(path);
  }
  OmMesh om;
  CheckingImporter importer(om);
  OpenMesh::IO::Options opt;
  bool ok = false;
  try {
    ok = OpenMesh::IO::IOManager().read(path.string(), importer, opt);
  } catch (const std::exception& e) {
    return DataLoss(path.string() + ": cannot be read as a mesh: " + e.what());
  }
  if (!ok) return DataLoss(path.string() + ": cannot be read as a mesh (malformed or truncated)");
  if (om.n_vertices() == 0) return InvalidArgument(path.string() + ": the mesh has no vertices");
  if (om.n_faces() == 0) return InvalidArgument(path.string() + ": the mesh has no faces");
  if (importer.split_faces() > 0 || importer.dropped_faces() > 0) {
    std::ostringstream msg;
    msg << path.string() << ": " << importer.split_faces() + importer.dropped_faces() << " of "
        << importer.file_faces() << " faces cannot be read as given: " << importer.split_faces()
        << " have a non-manifold (complex) edge or vertex, " << importer.dropped_faces()
        << " repeat a vertex or lie on such an edge";
    return InvalidArgument(msg.str());
  }
  // Readers skip some faces before they reach the importer (an OBJ face that repeats a vertex).
  if (declared_faces >= 0 && static_cast<long>(importer.file_faces()) != declared_faces) {
    return InvalidArgument(path.string() + ": the file lists " + std::to_string(declared_faces) +
                           " faces but " + std::to_string(importer.file_faces()) +
                           " could be read (the others are degenerate or malformed)");
  }
  return ToTriMesh(om);
}

Status WriteMesh(const TriMesh& mesh, const fs::path& path, const MeshWriteOptions& options) {
  MOCAP_ASSIGN_OR_RETURN(const MeshFormat format, FormatOf(path));
  MOCAP_RETURN_IF_ERROR(options.Validate().WithContext(path.string()));
  const std::string where = path.string();
  const int nv = mesh.num_vertices();
  if (nv == 0) return InvalidArgument(where + ": the mesh to write has no vertices");
  if (!mesh.V.allFinite()) return InvalidArgument(where + ": vertex positions are not finite");
  const bool normals = options.vertex_normals.rows() > 0;
  const bool colors = options.vertex_colors.rows() > 0;
  if (normals && options.vertex_normals.rows() != nv) {
    return InvalidArgument(where + ": " + std::to_string(options.vertex_normals.rows()) +
                           " vertex normals for " + std::to_string(nv) + " vertices");
  }
  if (colors && options.vertex_colors.rows() != nv) {
    return InvalidArgument(where + ": " + std::to_string(options.vertex_colors.rows()) +
                           " vertex colours for " + std::to_string(nv) + " vertices");
  }
  if (colors && format == MeshFormat::kObj) {
    return InvalidArgument(where + ": OBJ files cannot store vertex colours (use .ply or .off)");
  }

  OmMesh om;
  OpenMesh::IO::Options opt;
  if (normals) {
    om.request_vertex_normals();
    opt += OpenMesh::IO::Options::VertexNormal;
  }
  if (colors) {
    om.request_vertex_colors();
    opt += OpenMesh::IO::Options::VertexColor;
  }
  std::vector<OmMesh::VertexHandle> vh(nv);
  for (int i = 0; i < nv; ++i) {
    vh[i] = om.add_vertex(OpenMesh::Vec3d(mesh.V(i, 0), mesh.V(i, 1), mesh.V(i, 2)));
    if (normals) {
      om.set_normal(vh[i],
                    OpenMesh::Vec3d(options.vertex_normals(i, 0), options.vertex_normals(i, 1),
                                    options.vertex_normals(i, 2)));
    }
    if (colors) {
      om.set_color(vh[i], OmMesh::Color(options.vertex_colors(i, 0), options.vertex_colors(i, 1),
                                        options.vertex_colors(i, 2)));
    }
  }
  for (int f = 0; f < mesh.num_faces(); ++f) {
    int idx[3];
    for (int k = 0; k < 3; ++k) {
      idx[k] = mesh.F(f, k);
      if (idx[k] < 0 || idx[k] >= nv) {
        return InvalidArgument(where + ": face " + std::to_string(f) + " indexes vertex " +
                               std::to_string(idx[k]) + " of " + std::to_string(nv));
      }
    }
    if (!om.add_face(vh[idx[0]], vh[idx[1]], vh[idx[2]]).is_valid()) {
      return InvalidArgument(where + ": face " + std::to_string(f) + " (" + std::to_string(idx[0]) +
                             ", " + std::to_string(idx[1]) + ", " + std::to_string(idx[2]) +
                             ") repeats a vertex or makes a non-manifold edge or vertex, which "
                             "the half-edge writer cannot store");
    }
  }
  if (format == MeshFormat::kPly && options.binary) {
    opt += OpenMesh::IO::Options::Binary;
    opt += OpenMesh::IO::Options::LSB;
  }
  // OpenMesh's information log ("[OBJWriter] : write file") off, once: the commands print
  // what they wrote themselves. Its error stream stays on.
  static const bool log_off = [] {
    omlog().disable();
    return true;
  }();
  (void)log_off;
  bool ok = false;
  try {
    // 9 significant digits restore a float exactly.
    ok = OpenMesh::IO::write_mesh(om, path.string(), opt, /*precision=*/9);
  } catch (const std::exception& e) {
    return Internal(where + ": cannot write the mesh: " + e.what());
  }
  if (!ok) return Internal(where + ": cannot write the mesh (is the folder writable?)");
  return Status::Ok();
}

Result<TriMesh> ReadObjGroup(const fs::path& path, const std::string& group,
                             std::vector<int>* original_vertex) {
  MOCAP_RETURN_IF_ERROR(CheckReadable(path));
  std::ifstream in(path);
  const std::string where = path.string();
  std::vector<Vec3> vertices;
  // Triangles by original 0-based vertex index, checked against the final count at the end
  // (positive indices may refer forwards).
  std::vector<std::array<long, 3>> triangles;
  std::vector<std::string> group_names;  // in order of first appearance, for the error
  std::set<std::string> seen;
  bool in_group = false;
  bool group_found = false;
  std::string line;
  std::vector<long> polygon;
  long line_no = 0;
  // "file:line", built only for an error.
  const auto at = [&where, &line_no] { return where + ":" + std::to_string(line_no); };
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string keyword;
    if (!(ls >> keyword) || keyword[0] == '#') continue;
    if (keyword == "v") {
      double xyz[3];
      for (double& c : xyz) {
        if (!(ls >> c)) return DataLoss(at() + ": a vertex needs three coordinates");
      }
      vertices.emplace_back(xyz[0], xyz[1], xyz[2]);
    } else if (keyword == "g") {
      in_group = false;
      std::string name;
      while (ls >> name) {
        if (seen.insert(name).second) group_names.push_back(name);
        if (name == group) in_group = group_found = true;
      }
    } else if (keyword == "f" && in_group) {
      polygon.clear();
      std::string token;
      while (ls >> token) {
        const long i = ParseObjIndex(token, vertices.size());
        if (i < 0) return DataLoss(at() + ": bad face vertex '" + token + "'");
        polygon.push_back(i);
      }
      if (polygon.size() < 3) return DataLoss(at() + ": a face needs at least three vertices");
      for (size_t k = 1; k + 1 < polygon.size(); ++k) {
        triangles.push_back({polygon[0], polygon[k], polygon[k + 1]});
      }
    }
  }
  if (in.bad()) return DataLoss(where + ": read error");
  if (!group_found) {
    std::string names;
    for (size_t i = 0; i < group_names.size() && i < 8; ++i) {
      names += (i ? ", " : "") + group_names[i];
    }
    if (group_names.size() > 8) names += ", ...";
    return NotFound(
        where + ": no group '" + group + "'" +
        (names.empty() ? std::string(" (the file has no groups)") : " (groups: " + names + ")"));
  }
  if (triangles.empty()) return InvalidArgument(where + ": group '" + group + "' has no faces");

  const long n = static_cast<long>(vertices.size());
  std::vector<int> new_index(vertices.size(), -1);
  for (const auto& t : triangles) {
    for (long i : t) {
      if (i >= n) {
        return DataLoss(where + ": group '" + group + "' uses vertex " + std::to_string(i + 1) +
                        " but the file has " + std::to_string(n));
      }
      new_index[i] = 0;
    }
  }
  std::vector<int> kept;
  for (long i = 0; i < n; ++i) {
    if (new_index[i] == 0) {
      new_index[i] = static_cast<int>(kept.size());
      kept.push_back(static_cast<int>(i));
    }
  }
  TriMesh mesh;
  mesh.V.resize(static_cast<Eigen::Index>(kept.size()), 3);
  for (size_t k = 0; k < kept.size(); ++k) {
    mesh.V.row(static_cast<Eigen::Index>(k)) = vertices[kept[k]].transpose();
  }
  mesh.F.resize(static_cast<Eigen::Index>(triangles.size()), 3);
  for (size_t f = 0; f < triangles.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      mesh.F(static_cast<Eigen::Index>(f), k) = new_index[triangles[f][k]];
    }
  }
  if (original_vertex != nullptr) *original_vertex = std::move(kept);
  return mesh;
}

}  // namespace mocap
