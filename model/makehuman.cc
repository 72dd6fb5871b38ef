#include "model/makehuman.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <utility>

#include <nlohmann/json.hpp>

namespace mocap {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

constexpr char kBodyGroup[] = "body";

// The polygons of one OBJ group, as 0-based vertex indices.
using Polygons = std::vector<std::vector<int>>;

struct ObjData {
  std::vector<Vec3> vertices;              // in the file's frame and units
  std::map<std::string, Polygons> groups;  // faces of groups with the same name merged
};

Result<std::string> ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path.string() + ": cannot open the file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLoss(path.string() + ": read error");
  return ss.str();
}

// Splits `line` into whitespace-separated tokens.
std::vector<std::string> Tokens(const std::string& line) {
  std::vector<std::string> t;
  std::istringstream ss(line);
  std::string s;
  while (ss >> s) t.push_back(s);
  return t;
}

bool ParseDouble(const std::string& s, double* out) {
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end == s.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) return false;
  *out = v;
  return true;
}

bool ParseInt(const std::string& s, long* out) {
  errno = 0;
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (end == s.c_str() || *end != '\0' || errno == ERANGE) return false;
  *out = v;
  return true;
}

// Reads the vertices and the faces per group of an OBJ file ("v", "g", "f"; other records are
// skipped). Face tokens "v", "v/vt", "v//vn", "v/vt/vn" with 1-based or negative (relative)
// indices; faces before any "g" belong to the group "default".
Result<ObjData> ReadObj(const fs::path& path) {
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  ObjData obj;
  std::string group = "default";
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  // Faces are checked against the vertex count at the end, since an OBJ may list vertices after
  // the faces that use them; keep the line of each face for the message.
  std::vector<std::pair<std::string, int>> face_lines;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::vector<std::string> t = Tokens(line);
    if (t.empty() || t[0][0] == '#') continue;
    const std::string where = path.string() + ": line " + std::to_string(line_no);
    if (t[0] == "v") {
      Vec3 p;
      if (t.size() < 4 || !ParseDouble(t[1], &p.x()) || !ParseDouble(t[2], &p.y()) ||
          !ParseDouble(t[3], &p.z())) {
        return InvalidArgument(where + ": expected 'v x y z' with finite numbers");
      }
      obj.vertices.push_back(p);
    } else if (t[0] == "g") {
      group = t.size() > 1 ? t[1] : "default";
    } else if (t[0] == "f") {
      if (t.size() < 4) return InvalidArgument(where + ": a face needs at least 3 vertices");
      std::vector<int> face;
      for (size_t k = 1; k < t.size(); ++k) {
        long idx = 0;
        if (!ParseInt(t[k].substr(0, t[k].find('/')), &idx) || idx == 0) {
          return InvalidArgument(where + ": bad vertex reference '" + t[k] + "'");
        }
        const long n = static_cast<long>(obj.vertices.size());
        const long zero_based = idx > 0 ? idx - 1 : n + idx;
        if (zero_based < 0 || zero_based > std::numeric_limits<int>::max()) {
          return OutOfRange(where + ": vertex " + std::to_string(idx) + " is out of range");
        }
        face.push_back(static_cast<int>(zero_based));
      }
      obj.groups[group].push_back(std::move(face));
      face_lines.emplace_back(group, line_no);
    }
  }
  // Check every face's indices against the final vertex count.
  std::map<std::string, size_t> next_face;
  for (const auto& [g, ln] : face_lines) {
    const std::vector<int>& face = obj.groups[g][next_face[g]++];
    for (int v : face) {
      if (v >= static_cast<int>(obj.vertices.size())) {
        return OutOfRange(path.string() + ": line " + std::to_string(ln) + ": vertex " +
                          std::to_string(v + 1) + " is out of range (the file has " +
                          std::to_string(obj.vertices.size()) + " vertices)");
      }
    }
  }
  return obj;
}

Result<Json> ReadJson(const fs::path& path) {
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  try {
    return Json::parse(text);
  } catch (const Json::exception& e) {
    return InvalidArgument(path.string() + ": not valid JSON: " + e.what());
  }
}

// Adds weight * the offsets of a target file to `vertices` (base.obj frame).
Status ApplyTarget(const fs::path& path, double weight, std::vector<Vec3>* vertices) {
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::vector<std::string> t = Tokens(line);
    if (t.empty() || t[0][0] == '#') continue;
    const std::string where = path.string() + ": line " + std::to_string(line_no);
    long idx = 0;
    Vec3 d;
    if (t.size() != 4 || !ParseInt(t[0], &idx) || !ParseDouble(t[1], &d.x()) ||
        !ParseDouble(t[2], &d.y()) || !ParseDouble(t[3], &d.z())) {
      return InvalidArgument(where + ": expected 'index dx dy dz'");
    }
    if (idx < 0 || idx >= static_cast<long>(vertices->size())) {
      return OutOfRange(where + ": vertex index " + std::to_string(idx) +
                        " is out of range (base.obj has " + std::to_string(vertices->size()) +
                        " vertices)");
    }
    (*vertices)[idx] += weight * d;
  }
  return Status::Ok();
}

// Splits polygons into triangles: a quad along its shorter diagonal (the split that keeps the
// triangles closer to equilateral), a larger polygon as a fan from its first vertex.
std::vector<Eigen::Vector3i> Triangulate(const Polygons& polygons, const std::vector<Vec3>& p) {
  std::vector<Eigen::Vector3i> tris;
  tris.reserve(2 * polygons.size());
  for (const std::vector<int>& f : polygons) {
    if (f.size() == 4) {
      const double ac = (p[f[0]] - p[f[2]]).squaredNorm();
      const double bd = (p[f[1]] - p[f[3]]).squaredNorm();
      if (ac <= bd) {
        tris.emplace_back(f[0], f[1], f[2]);
        tris.emplace_back(f[0], f[2], f[3]);
      } else {
        tris.emplace_back(f[0], f[1], f[3]);
        tris.emplace_back(f[1], f[2], f[3]);
      }
    } else {
      for (size_t k = 1; k + 1 < f.size(); ++k) tris.emplace_back(f[0], f[k], f[k + 1]);
    }
  }
  return tris;
}

struct BoneEnd {
  Vec3 position = Vec3::Zero();          // from the strategy, Z-up metres before the floor offset
  Vec3 default_position = Vec3::Zero();  // the rig's default_position (same frame)
};

struct Bone {
  std::string name;
  std::string parent;
  BoneEnd head, tail;
};

Result<Vec3> ReadVec3(const Json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 3) return InvalidArgument(where + ": expected [x, y, z]");
  Vec3 v;
  for (int k = 0; k < 3; ++k) {
    if (!j[k].is_number()) return InvalidArgument(where + ": expected [x, y, z]");
    v[k] = j[k].get<double>();
  }
  if (!v.allFinite()) return InvalidArgument(where + ": not finite");
  return v;
}

Result<int> ReadVertexIndex(const Json& j, int num_vertices, const std::string& where) {
  if (!j.is_number_integer()) return InvalidArgument(where + ": expected an integer vertex index");
  const long long idx = j.get<long long>();
  if (idx < 0 || idx >= num_vertices) {
    return OutOfRange(where + ": vertex index " + std::to_string(idx) +
                      " is out of range (base.obj has " + std::to_string(num_vertices) +
                      " vertices)");
  }
  return static_cast<int>(idx);
}

// Places one bone end (`end` is the JSON of "head" or "tail") on the mesh. `zup` holds the
// converted base.obj vertices; `cube_vertices` the vertex set of each OBJ group.
Result<BoneEnd> PlaceBoneEnd(const Json& end, const std::vector<Vec3>& zup,
                             const std::map<std::string, std::vector<int>>& cube_vertices,
                             const std::string& where) {
  if (!end.is_object()) return InvalidArgument(where + ": expected an object");
  BoneEnd e;
  if (!end.contains("default_position")) {
    return InvalidArgument(where + ": no default_position");
  }
  MOCAP_ASSIGN_OR_RETURN(e.default_position,
                         ReadVec3(end["default_position"], where + ": default_position"));
  if (!end.contains("strategy")) {
    e.position = e.default_position;
    return e;
  }
  if (!end["strategy"].is_string()) return InvalidArgument(where + ": strategy is not a string");
  const std::string strategy = end["strategy"].get<std::string>();
  const int nv = static_cast<int>(zup.size());
  auto indices = [&](const char* key, size_t min_count,
                     size_t max_count) -> Result<std::vector<int>> {
    if (!end.contains(key) || !end[key].is_array() || end[key].size() < min_count ||
        end[key].size() > max_count) {
      return InvalidArgument(where + ": strategy " + strategy + " needs '" + key + "' with " +
                             (min_count == max_count ? std::to_string(min_count)
                                                     : "at least " + std::to_string(min_count)) +
                             " vertex indices");
    }
    std::vector<int> out;
    for (const Json& j : end[key]) {
      MOCAP_ASSIGN_OR_RETURN(const int idx, ReadVertexIndex(j, nv, where + ": " + key));
      out.push_back(idx);
    }
    return out;
  };
  if (strategy == "CUBE") {
    if (!end.contains("cube_name") || !end["cube_name"].is_string()) {
      return InvalidArgument(where + ": strategy CUBE needs a cube_name");
    }
    const std::string cube = end["cube_name"].get<std::string>();
    const auto it = cube_vertices.find(cube);
    if (it == cube_vertices.end()) {
      return NotFound(where + ": joint cube '" + cube + "' is not a group of base.obj");
    }
    Vec3 sum = Vec3::Zero();
    for (int v : it->second) sum += zup[v];
    e.position = sum / static_cast<double>(it->second.size());
  } else if (strategy == "VERTEX") {
    if (!end.contains("vertex_index")) {
      return InvalidArgument(where + ": strategy VERTEX needs a vertex_index");
    }
    MOCAP_ASSIGN_OR_RETURN(const int v, ReadVertexIndex(end["vertex_index"], nv, where));
    e.position = zup[v];
  } else if (strategy == "MEAN") {
    MOCAP_ASSIGN_OR_RETURN(const std::vector<int> idx,
                           indices("vertex_indices", 1, std::numeric_limits<size_t>::max()));
    Vec3 sum = Vec3::Zero();
    for (int v : idx) sum += zup[v];
    e.position = sum / static_cast<double>(idx.size());
  } else if (strategy == "XYZ") {
    MOCAP_ASSIGN_OR_RETURN(const std::vector<int> idx, indices("vertex_indices", 3, 3));
    e.position = Vec3(zup[idx[0]].x(), zup[idx[1]].y(), zup[idx[2]].z());
  } else {
    return InvalidArgument(where + ": unknown strategy '" + strategy + "'");
  }
  return e;
}

// The bones of a rig file, in file order.
Result<std::vector<Bone>> ReadRig(const fs::path& path, const std::vector<Vec3>& zup,
                                  const std::map<std::string, Polygons>& groups) {
  MOCAP_ASSIGN_OR_RETURN(const Json rig, ReadJson(path));
  const std::string file = path.filename().string();
  if (!rig.is_object() || rig.empty()) {
    return InvalidArgument(file + ": expected an object of bones");
  }
  std::map<std::string, std::vector<int>> cube_vertices;
  for (const auto& [name, polygons] : groups) {
    std::set<int> s;
    for (const auto& f : polygons) s.insert(f.begin(), f.end());
    cube_vertices[name] = std::vector<int>(s.begin(), s.end());
  }
  std::vector<Bone> bones;
  for (auto it = rig.begin(); it != rig.end(); ++it) {
    const std::string where = file + ": bone '" + it.key() + "'";
    const Json& b = it.value();
    if (!b.is_object()) return InvalidArgument(where + ": expected an object");
    Bone bone;
    bone.name = it.key();
    if (!b.contains("parent") || !b["parent"].is_string()) {
      return InvalidArgument(where + ": 'parent' must be a string (\"\" for the root)");
    }
    bone.parent = b["parent"].get<std::string>();
    for (const char* key : {"head", "tail"}) {
      if (!b.contains(key)) return InvalidArgument(where + ": no " + key);
    }
    MOCAP_ASSIGN_OR_RETURN(bone.head,
                           PlaceBoneEnd(b["head"], zup, cube_vertices, where + ": head"));
    MOCAP_ASSIGN_OR_RETURN(bone.tail,
                           PlaceBoneEnd(b["tail"], zup, cube_vertices, where + ": tail"));
    bones.push_back(std::move(bone));
  }
  return bones;
}

// Bone indices parents first: a depth-first walk from the single root, children in name order.
Result<std::vector<int>> BoneOrder(const std::vector<Bone>& bones, const std::string& file) {
  std::map<std::string, int> index;
  for (size_t i = 0; i < bones.size(); ++i) index[bones[i].name] = static_cast<int>(i);
  int root = -1;
  std::map<std::string, std::vector<int>> children;  // std::map: children in name order below
  for (size_t i = 0; i < bones.size(); ++i) {
    const Bone& b = bones[i];
    if (b.parent.empty()) {
      if (root >= 0) {
        return InvalidArgument(file + ": bones '" + bones[root].name + "' and '" + b.name +
                               "' both have no parent; a rig has one root");
      }
      root = static_cast<int>(i);
    } else if (index.count(b.parent) == 0) {
      return InvalidArgument(file + ": bone '" + b.name + "': unknown parent bone '" + b.parent +
                             "'");
    } else {
      children[b.parent].push_back(static_cast<int>(i));
    }
  }
  if (root < 0) return InvalidArgument(file + ": no root bone (one with parent \"\")");
  for (auto& [name, c] : children) {
    std::sort(c.begin(), c.end(), [&](int a, int b) { return bones[a].name < bones[b].name; });
  }
  std::vector<int> order;
  std::vector<int> stack = {root};
  while (!stack.empty()) {
    const int i = stack.back();
    stack.pop_back();
    order.push_back(i);
    const auto it = children.find(bones[i].name);
    if (it == children.end()) continue;
    for (auto c = it->second.rbegin(); c != it->second.rend(); ++c) stack.push_back(*c);
  }
  if (order.size() != bones.size()) {
    // Bones whose parent chain is a cycle are never reached from the root.
    for (size_t i = 0; i < bones.size(); ++i) {
      if (std::find(order.begin(), order.end(), static_cast<int>(i)) == order.end()) {
        return InvalidArgument(file + ": bone '" + bones[i].name +
                               "' is not connected to the root (its parents form a cycle)");
      }
    }
  }
  return order;
}

// Readable part name of a bone of the CMU-style rig; other bones keep their own name.
std::string PartOfBone(const std::string& bone) {
  static const std::map<std::string, std::string> parts = [] {
    std::map<std::string, std::string> m = {
        {"Hips", "pelvis"},       {"LHipJoint", "pelvis"}, {"RHipJoint", "pelvis"},
        {"LowerBack", "abdomen"}, {"Spine", "abdomen"},    {"Spine1", "chest"},
        {"Neck", "neck"},         {"Neck1", "neck"},       {"Head", "head"}};
    for (const char* side : {"Left", "Right"}) {
      const std::string s = side;
      const std::string p = s == "Left" ? "left_" : "right_";
      m[s + "Shoulder"] = p + "clavicle";
      m[s + "Arm"] = p + "upper_arm";
      m[s + "ForeArm"] = p + "forearm";
      m[s + "Hand"] = p + "hand";
      m[s + "FingerBase"] = p + "hand";
      m[s + "HandFinger1"] = p + "hand";
      m[(s == "Left" ? std::string("L") : std::string("R")) + "Thumb"] = p + "hand";
      m[s + "UpLeg"] = p + "thigh";
      m[s + "Leg"] = p + "shank";
      m[s + "Foot"] = p + "foot";
      m[s + "ToeBase"] = p + "foot";
    }
    return m;
  }();
  const auto it = parts.find(bone);
  return it == parts.end() ? bone : it->second;
}

Joint MakeBoneJoint(const std::string& name, int parent, const Vec3& offset) {
  Joint j;
  j.name = name;
  j.parent = parent;
  j.offset = offset;
  j.type = parent < 0 ? JointType::kFree : JointType::kBall;
  j.axes = {Vec3::UnitX(), Vec3::UnitY(), Vec3::UnitZ()};
  j.dof_names = {"rx", "ry", "rz"};
  // The root turns without bound; other bones get wide limits, since the rig carries none.
  const double limit = parent < 0 ? std::numeric_limits<double>::infinity() : kPi;
  j.lower.assign(3, -limit);
  j.upper.assign(3, limit);
  return j;
}

// Skinning weights of the kept vertices. `old_to_new` maps base.obj vertices to rest-mesh
// vertices (-1 where not kept).
Result<SkinWeights> ReadWeights(const fs::path& path,
                                const std::map<std::string, int>& joint_of_bone,
                                const std::vector<int>& old_to_new, int num_kept,
                                const std::vector<int>& source_vertex, double min_weight) {
  MOCAP_ASSIGN_OR_RETURN(const Json root, ReadJson(path));
  const std::string file = path.filename().string();
  if (!root.is_object() || !root.contains("weights") || !root["weights"].is_object()) {
    return InvalidArgument(file + ": expected an object with a 'weights' object");
  }
  const int num_joints = static_cast<int>(joint_of_bone.size());
  Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(num_kept, num_joints);
  const int nv = static_cast<int>(old_to_new.size());
  const Json& weights = root["weights"];
  for (auto it = weights.begin(); it != weights.end(); ++it) {
    const std::string where = file + ": bone '" + it.key() + "'";
    const auto j = joint_of_bone.find(it.key());
    if (j == joint_of_bone.end()) return InvalidArgument(where + ": not a bone of the rig");
    if (!it.value().is_array())
      return InvalidArgument(where + ": expected [[vertex, weight], ...]");
    for (const Json& entry : it.value()) {
      if (!entry.is_array() || entry.size() != 2 || !entry[1].is_number()) {
        return InvalidArgument(where + ": expected [vertex, weight] pairs");
      }
      MOCAP_ASSIGN_OR_RETURN(const int v, ReadVertexIndex(entry[0], nv, where));
      const double w = entry[1].get<double>();
      if (!std::isfinite(w) || w < 0) {
        return InvalidArgument(where + ": vertex " + std::to_string(v) +
                               ": weight is negative or not finite");
      }
      if (old_to_new[v] >= 0) dense(old_to_new[v], j->second) += w;
    }
  }
  for (int v = 0; v < num_kept; ++v) {
    if (!(dense.row(v).maxCoeff() > 0)) {
      return InvalidArgument(file + ": skin vertex " + std::to_string(source_vertex[v]) +
                             " of base.obj has no weight");
    }
    // Drop stray influences; the largest one is kept whatever min_weight is.
    const double cut = min_weight * dense.row(v).sum();
    const double largest = dense.row(v).maxCoeff();
    for (int j = 0; j < num_joints; ++j) {
      if (dense(v, j) < cut && dense(v, j) < largest) dense(v, j) = 0;
    }
  }
  return SkinWeights::FromDense(dense);
}

}  // namespace

Status MakeHumanOptions::Validate() const {
  if (data_dir.empty()) return InvalidArgument("makehuman options: data_dir is empty");
  if (rig.empty()) return InvalidArgument("makehuman options: rig is empty");
  if (!(min_weight >= 0.0 && min_weight <= 0.2)) {
    return InvalidArgument("makehuman options: min_weight " + std::to_string(min_weight) +
                           " is outside [0, 0.2]");
  }
  for (size_t i = 0; i < targets.size(); ++i) {
    const std::string where = "makehuman options: targets[" + std::to_string(i) + "]";
    if (targets[i].file.empty()) return InvalidArgument(where + ": file is empty");
    if (!(std::abs(targets[i].weight) <= 2.0)) {
      return InvalidArgument(where + " (" + targets[i].file + "): weight " +
                             std::to_string(targets[i].weight) + " is outside [-2, 2]");
    }
  }
  return Status::Ok();
}

Vec3 MakeHumanToZUp(const Vec3& p) { return 0.1 * Vec3(p.x(), -p.z(), p.y()); }

Result<MakeHumanBody> LoadMakeHumanBody(const MakeHumanOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  const fs::path dir(options.data_dir);
  const fs::path obj_path = dir / "base.obj";
  MOCAP_ASSIGN_OR_RETURN(ObjData obj, ReadObj(obj_path));
  MakeHumanBody out;
  // Quads are split on the unmodified base mesh, so that every shape has the same triangles.
  const std::vector<Vec3> base_vertices = obj.vertices;

  for (const MakeHumanTarget& t : options.targets) {
    fs::path p(t.file);
    if (p.is_relative()) p = dir / p;
    MOCAP_RETURN_IF_ERROR(ApplyTarget(p, t.weight, &obj.vertices));
    out.applied_targets.push_back(p.stem().string());
  }

  std::vector<Vec3> zup(obj.vertices.size());
  for (size_t i = 0; i < zup.size(); ++i) zup[i] = MakeHumanToZUp(obj.vertices[i]);

  // The skin: the body group's vertices, renumbered in their base.obj order.
  const auto body_it = obj.groups.find(kBodyGroup);
  if (body_it == obj.groups.end() || body_it->second.empty()) {
    return InvalidArgument(obj_path.string() + ": no faces in group '" + kBodyGroup + "'");
  }
  const std::vector<Eigen::Vector3i> tris = Triangulate(body_it->second, base_vertices);
  std::vector<int> old_to_new(zup.size(), -1);
  for (const Eigen::Vector3i& t : tris) {
    for (int k = 0; k < 3; ++k) old_to_new[t[k]] = 0;
  }
  for (size_t i = 0; i < zup.size(); ++i) {
    if (old_to_new[i] < 0) continue;
    old_to_new[i] = static_cast<int>(out.source_vertex.size());
    out.source_vertex.push_back(static_cast<int>(i));
  }
  const int nv = static_cast<int>(out.source_vertex.size());
  double z_min = std::numeric_limits<double>::infinity();
  for (int v : out.source_vertex) z_min = std::min(z_min, zup[v].z());
  out.floor_offset = -z_min;
  const Vec3 lift(0, 0, out.floor_offset);

  TriMesh& mesh = out.model.rest_mesh;
  mesh.V.resize(nv, 3);
  for (int v = 0; v < nv; ++v) mesh.V.row(v) = (zup[out.source_vertex[v]] + lift).transpose();
  mesh.F.resize(static_cast<int>(tris.size()), 3);
  for (size_t f = 0; f < tris.size(); ++f) {
    for (int k = 0; k < 3; ++k) mesh.F(static_cast<int>(f), k) = old_to_new[tris[f][k]];
  }
  // The conversion is a rotation, so it keeps the file's winding; flip it if the file's faces
  // point inwards.
  if (SignedVolume(mesh) < 0) mesh.F.col(1).swap(mesh.F.col(2));

  // The skeleton.
  const fs::path rig_path = dir / ("rig." + options.rig + ".json");
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Bone> bones, ReadRig(rig_path, zup, obj.groups));
  MOCAP_ASSIGN_OR_RETURN(const std::vector<int> order,
                         BoneOrder(bones, rig_path.filename().string()));
  std::map<std::string, int> joint_of_bone;
  Skeleton& sk = out.model.skeleton;
  out.rig_default_positions.resize(static_cast<int>(bones.size()), 3);
  for (int b : order) {
    const Bone& bone = bones[b];
    const int parent = bone.parent.empty() ? -1 : joint_of_bone.at(bone.parent);
    const Vec3 head = bone.head.position + lift;
    const Vec3 offset = parent < 0 ? head : Vec3(head - sk.RestPosition(parent));
    const int j = sk.AddJoint(MakeBoneJoint(bone.name, parent, offset));
    joint_of_bone[bone.name] = j;
    out.rig_default_positions.row(j) = (bone.head.default_position + lift).transpose();
  }
  for (int b : order) {
    const int j = joint_of_bone.at(bones[b].name);
    if (!sk.Children(j).empty()) continue;
    sk.AddSite({bones[b].name + "_tail", j, bones[b].tail.position + lift - sk.RestPosition(j)});
  }

  const fs::path weights_path = dir / ("weights." + options.rig + ".json");
  MOCAP_ASSIGN_OR_RETURN(out.model.weights, ReadWeights(weights_path, joint_of_bone, old_to_new, nv,
                                                        out.source_vertex, options.min_weight));

  // Part labels from the dominant bone (FromDense keeps the largest weight first).
  std::map<std::string, int> part_index;
  out.model.part_labels.resize(nv);
  for (int v = 0; v < nv; ++v) {
    const std::string part = PartOfBone(sk.joint(out.model.weights.joints(v, 0)).name);
    auto [it, inserted] = part_index.emplace(part, static_cast<int>(part_index.size()));
    if (inserted) out.model.part_names.push_back(part);
    out.model.part_labels[v] = it->second;
  }
  // The head's centre: the centroid of the solid above the lowest vertex of the head part (the
  // chin), fixed to the Head bone. The rig's own Head bone runs from the skull base to the crown,
  // whose midpoint lies 43 mm behind and 33 mm above that centroid on the unmodified body.
  const int head_joint = sk.Find("Head");
  const auto head_part = part_index.find("head");
  if (head_joint >= 0 && head_part != part_index.end()) {
    double chin = std::numeric_limits<double>::infinity();
    for (int v = 0; v < nv; ++v) {
      if (out.model.part_labels[v] == head_part->second) chin = std::min(chin, mesh.V(v, 2));
    }
    const SolidMoments head = SolidMomentsAbove(mesh, chin);
    if (head.volume > 0) {
      sk.AddSite({"Head_centre", head_joint, head.centroid - sk.RestPosition(head_joint)});
    }
  }
  out.model.skinning = SkinningMethod::kLinear;
  MOCAP_RETURN_IF_ERROR(out.model.Validate().WithContext(options.data_dir));
  return out;
}

}  // namespace mocap
