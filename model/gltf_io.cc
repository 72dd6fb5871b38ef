#include "model/gltf_io.h"

// TINYGLTF_IMPLEMENTATION is compiled into Debian's libtinygltf; only the declarations here.
#include <tiny_gltf.h>

#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>

namespace mocap {

namespace {

namespace fs = std::filesystem;
using tinygltf::Value;

constexpr char kExtrasKey[] = "mocap";
constexpr char kExtrasFormat[] = "mocap.body/1";
constexpr char kPartAttribute[] = "_PART";
// Limits of the ball joints of a skeleton read without our extras (radians).
constexpr double kWideLimit = kPi;

// ----------------------------------------------------------------------------------------------
// Writing.

// Appends 4-byte-aligned views and accessors to the model's single buffer.
class BufferWriter {
 public:
  explicit BufferWriter(tinygltf::Model* model) : model_(model) { model_->buffers.emplace_back(); }

  int AddView(const void* bytes, size_t size, int target) {
    std::vector<unsigned char>& data = model_->buffers[0].data;
    while (data.size() % 4 != 0) data.push_back(0);
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = data.size();
    view.byteLength = size;
    view.target = target;
    const auto* p = static_cast<const unsigned char*>(bytes);
    data.insert(data.end(), p, p + size);
    model_->bufferViews.push_back(view);
    return static_cast<int>(model_->bufferViews.size()) - 1;
  }

  // `values` holds count * (components of `type`) elements of the C type of `component_type`.
  template <typename T>
  int AddAccessor(const std::vector<T>& values, int component_type, int type, int target,
                  bool with_min_max) {
    const int n = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(type));
    tinygltf::Accessor a;
    a.bufferView = AddView(values.data(), values.size() * sizeof(T), target);
    a.componentType = component_type;
    a.type = type;
    a.count = values.size() / static_cast<size_t>(n);
    if (with_min_max) {
      a.minValues.assign(n, std::numeric_limits<double>::infinity());
      a.maxValues.assign(n, -std::numeric_limits<double>::infinity());
      for (size_t i = 0; i < values.size(); ++i) {
        const double v = static_cast<double>(values[i]);
        a.minValues[i % n] = std::min(a.minValues[i % n], v);
        a.maxValues[i % n] = std::max(a.maxValues[i % n], v);
      }
    }
    model_->accessors.push_back(a);
    return static_cast<int>(model_->accessors.size()) - 1;
  }

 private:
  tinygltf::Model* model_;
};

Value Number(double x) { return Value(x); }
Value Text(const std::string& s) { return Value(s); }
Value Vec3Value(const Vec3& v) {
  return Value(Value::Array{Number(v.x()), Number(v.y()), Number(v.z())});
}
// JSON has no infinity: infinite limits are written as the strings "inf" and "-inf".
Value LimitValue(double x) {
  if (std::isinf(x)) return Text(x > 0 ? "inf" : "-inf");
  return Number(x);
}

Value BodyExtras(const BodyModel& body) {
  const Skeleton& sk = body.skeleton;
  Value::Array joints;
  for (const Joint& j : sk.joints()) {
    Value::Array axes, lower, upper, dof_names;
    for (const Vec3& a : j.axes) axes.push_back(Vec3Value(a));
    for (double l : j.lower) lower.push_back(LimitValue(l));
    for (double u : j.upper) upper.push_back(LimitValue(u));
    for (const std::string& d : j.dof_names) dof_names.push_back(Text(d));
    Value::Object o;
    o["name"] = Text(j.name);
    o["parent"] = Value(j.parent);
    o["type"] = Text(JointTypeName(j.type));
    o["axes"] = Value(std::move(axes));
    o["lower"] = Value(std::move(lower));
    o["upper"] = Value(std::move(upper));
    o["dof_names"] = Value(std::move(dof_names));
    joints.push_back(Value(std::move(o)));
  }
  Value::Array sites;
  for (const Site& s : sk.sites()) {
    Value::Object o;
    o["name"] = Text(s.name);
    o["joint"] = Value(s.joint);
    o["offset"] = Vec3Value(s.offset);
    sites.push_back(Value(std::move(o)));
  }
  Value::Array part_names;
  for (const std::string& p : body.part_names) part_names.push_back(Text(p));
  Value::Object root;
  root["format"] = Text(kExtrasFormat);
  root["joints"] = Value(std::move(joints));
  root["sites"] = Value(std::move(sites));
  root["part_names"] = Value(std::move(part_names));
  root["skinning"] =
      Text(body.skinning == SkinningMethod::kDualQuaternion ? "dual_quaternion" : "linear");
  Value::Object extras;
  extras[kExtrasKey] = Value(std::move(root));
  return Value(std::move(extras));
}

// A joint's rotation relative to its parent at pose q: R(axis_0, q_0) R(axis_1, q_1) ...
Mat3 LocalRotation(const Skeleton& sk, int j, const Eigen::VectorXd& q) {
  const Joint& joint = sk.joint(j);
  int d = sk.dof_offset(j) + (joint.type == JointType::kFree ? 3 : 0);
  Mat3 r = Mat3::Identity();
  for (const Vec3& axis : joint.axes) r = r * AxisAngle(axis, q[d++]);
  return r;
}

void AddAnimation(const BodyModel& body, const GltfWriteOptions& options, BufferWriter* buffers,
                  tinygltf::Model* model) {
  const Skeleton& sk = body.skeleton;
  const std::vector<Eigen::VectorXd>& poses = *options.poses;
  const Mat3 a = GltfFromWorld();
  std::vector<float> times(poses.size());
  for (size_t k = 0; k < poses.size(); ++k) {
    times[k] = static_cast<float>(static_cast<double>(k) / options.fps);
  }
  const int input = buffers->AddAccessor(times, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_SCALAR,
                                         0, /*with_min_max=*/true);
  tinygltf::Animation anim;
  anim.name = options.animation_name;
  auto add_channel = [&](int node, const char* path, int output) {
    tinygltf::AnimationSampler sampler;
    sampler.input = input;
    sampler.output = output;
    sampler.interpolation = "LINEAR";
    anim.samplers.push_back(sampler);
    tinygltf::AnimationChannel channel;
    channel.sampler = static_cast<int>(anim.samplers.size()) - 1;
    channel.target_node = node;
    channel.target_path = path;
    anim.channels.push_back(channel);
  };
  // The root's translation: its rest offset plus the pose's translation, in glTF axes.
  std::vector<float> translation;
  translation.reserve(3 * poses.size());
  for (const Eigen::VectorXd& q : poses) {
    const Vec3 t = a * (sk.joint(0).offset + q.segment<3>(sk.dof_offset(0)));
    for (int c = 0; c < 3; ++c) translation.push_back(static_cast<float>(t[c]));
  }
  add_channel(0, "translation",
              buffers->AddAccessor(translation, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3,
                                   0, /*with_min_max=*/false));
  for (int j = 0; j < sk.num_joints(); ++j) {
    std::vector<float> rotation;
    rotation.reserve(4 * poses.size());
    Eigen::Quaterniond previous = Eigen::Quaterniond::Identity();
    for (const Eigen::VectorXd& q : poses) {
      Eigen::Quaterniond r(Mat3(a * LocalRotation(sk, j, q) * a.transpose()));
      r.normalize();
      // Keep consecutive keys in one hemisphere so that interpolation takes the short way.
      if (r.dot(previous) < 0) r.coeffs() = -r.coeffs();
      previous = r;
      for (double c : {r.x(), r.y(), r.z(), r.w()}) rotation.push_back(static_cast<float>(c));
    }
    add_channel(j, "rotation",
                buffers->AddAccessor(rotation, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC4, 0,
                                     /*with_min_max=*/false));
  }
  model->animations.push_back(std::move(anim));
}

// ----------------------------------------------------------------------------------------------
// Reading.

// The elements of an accessor as doubles, count * components of them; normalised integer
// components are mapped to [0, 1] or [-1, 1] as the glTF specification says.
struct AccessorData {
  size_t count = 0;
  int components = 0;
  std::vector<double> values;
};

Result<AccessorData> ReadAccessor(const tinygltf::Model& m, int index, const std::string& what) {
  if (index < 0 || index >= static_cast<int>(m.accessors.size())) {
    return InvalidArgument(what + ": accessor " + std::to_string(index) + " does not exist");
  }
  const tinygltf::Accessor& a = m.accessors[index];
  const std::string where = what + " (accessor " + std::to_string(index) + ")";
  if (a.sparse.isSparse) return InvalidArgument(where + ": sparse accessors are not supported");
  const int csize = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(a.componentType));
  const int ncomp = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
  if (csize <= 0 || ncomp <= 0) return InvalidArgument(where + ": unknown component type");
  if ((a.type == TINYGLTF_TYPE_MAT2 || a.type == TINYGLTF_TYPE_MAT3) && csize < 4) {
    return InvalidArgument(where + ": padded small-integer matrices are not supported");
  }
  AccessorData out;
  out.count = a.count;
  out.components = ncomp;
  out.values.assign(a.count * static_cast<size_t>(ncomp), 0.0);
  if (a.bufferView < 0) return out;  // all zeros, as the specification says
  if (a.bufferView >= static_cast<int>(m.bufferViews.size())) {
    return InvalidArgument(where + ": buffer view " + std::to_string(a.bufferView) +
                           " does not exist");
  }
  const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
  if (view.buffer < 0 || view.buffer >= static_cast<int>(m.buffers.size())) {
    return InvalidArgument(where + ": its buffer view names no buffer");
  }
  const std::vector<unsigned char>& buffer = m.buffers[view.buffer].data;
  const int stride = a.ByteStride(view);
  if (stride <= 0) return InvalidArgument(where + ": bad byte stride");
  const size_t element = static_cast<size_t>(csize) * static_cast<size_t>(ncomp);
  if (a.count > 0) {
    const size_t end = a.byteOffset + static_cast<size_t>(stride) * (a.count - 1) + element;
    if (end > view.byteLength || view.byteOffset + view.byteLength > buffer.size()) {
      return DataLoss(where + ": reaches past the end of its buffer");
    }
  }
  const unsigned char* base = buffer.data() + view.byteOffset + a.byteOffset;
  for (size_t i = 0; i < a.count; ++i) {
    const unsigned char* e = base + static_cast<size_t>(stride) * i;
    for (int c = 0; c < ncomp; ++c) {
      const unsigned char* p = e + static_cast<size_t>(c) * static_cast<size_t>(csize);
      double v = 0;
      switch (a.componentType) {
        case TINYGLTF_COMPONENT_TYPE_FLOAT: {
          float f;
          std::memcpy(&f, p, 4);
          v = f;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_DOUBLE: {
          std::memcpy(&v, p, 8);
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
          v = a.normalized ? *p / 255.0 : *p;
          break;
        case TINYGLTF_COMPONENT_TYPE_BYTE: {
          const auto s = static_cast<int8_t>(*p);
          v = a.normalized ? std::max(s / 127.0, -1.0) : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
          uint16_t s;
          std::memcpy(&s, p, 2);
          v = a.normalized ? s / 65535.0 : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_SHORT: {
          int16_t s;
          std::memcpy(&s, p, 2);
          v = a.normalized ? std::max(s / 32767.0, -1.0) : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
          uint32_t s;
          std::memcpy(&s, p, 4);
          v = s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_INT: {
          int32_t s;
          std::memcpy(&s, p, 4);
          v = s;
          break;
        }
        default:
          return InvalidArgument(where + ": unknown component type");
      }
      out.values[i * static_cast<size_t>(ncomp) + static_cast<size_t>(c)] = v;
    }
  }
  return out;
}

Eigen::Matrix4d NodeLocalMatrix(const tinygltf::Node& n) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  if (n.matrix.size() == 16) {
    for (int i = 0; i < 16; ++i) m(i % 4, i / 4) = n.matrix[i];  // column-major
    return m;
  }
  Eigen::Matrix3d rs = Eigen::Matrix3d::Identity();
  if (n.rotation.size() == 4) {
    rs = Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2])
             .normalized()
             .toRotationMatrix();
  }
  if (n.scale.size() == 3) {
    rs = rs * Eigen::Vector3d(n.scale[0], n.scale[1], n.scale[2]).asDiagonal();
  }
  m.topLeftCorner<3, 3>() = rs;
  if (n.translation.size() == 3) {
    m.topRightCorner<3, 1>() << n.translation[0], n.translation[1], n.translation[2];
  }
  return m;
}

// Reads of our extras. Each returns an error naming the field; `where` is the context.
Result<double> ReadNumber(const Value& v, const std::string& where) {
  if (!v.IsNumber()) return InvalidArgument(where + ": expected a number");
  return v.GetNumberAsDouble();
}

Result<double> ReadLimit(const Value& v, const std::string& where) {
  if (v.IsString()) {
    const std::string& s = v.Get<std::string>();
    if (s == "inf" || s == "+inf") return std::numeric_limits<double>::infinity();
    if (s == "-inf") return -std::numeric_limits<double>::infinity();
    return InvalidArgument(where + ": expected a number, \"inf\" or \"-inf\"");
  }
  return ReadNumber(v, where);
}

Result<Vec3> ReadVec3(const Value& v, const std::string& where) {
  if (!v.IsArray() || v.ArrayLen() != 3) return InvalidArgument(where + ": expected 3 numbers");
  Vec3 out;
  for (int c = 0; c < 3; ++c) {
    MOCAP_ASSIGN_OR_RETURN(out[c], ReadNumber(v.Get(c), where));
  }
  return out;
}

// An array member of an object; tinygltf drops empty arrays, so a missing one reads as empty.
Result<const Value*> ArrayMember(const Value& obj, const char* key, const std::string& where) {
  static const Value kEmpty{Value::Array{}};
  if (!obj.Has(key)) return &kEmpty;
  const Value& v = obj.Get(key);
  if (!v.IsArray()) return InvalidArgument(where + ": '" + key + "' is not an array");
  return &v;
}

Result<std::string> StringMember(const Value& obj, const char* key, const std::string& where) {
  if (!obj.Has(key) || !obj.Get(key).IsString()) {
    return InvalidArgument(where + ": '" + key + "' is missing or not a string");
  }
  return obj.Get(key).Get<std::string>();
}

Result<JointType> ParseJointType(const std::string& s, const std::string& where) {
  for (JointType t :
       {JointType::kFree, JointType::kBall, JointType::kUniversal, JointType::kHinge}) {
    if (s == JointTypeName(t)) return t;
  }
  return InvalidArgument(where + ": unknown joint type '" + s + "'");
}

// Applies our extras: part names and skinning method, and, if they describe the skin's joints
// (same names and parents, in our order), joint types, axes, limits, dof names and sites; extras
// of another skeleton (a file edited by another tool) leave the skeleton as read from the skin.
Status ApplyExtras(const Value& mocap, Skeleton* skeleton, BodyModel* body,
                   const std::string& where_file) {
  const std::string where = where_file + ": extras '" + kExtrasKey + "'";
  MOCAP_ASSIGN_OR_RETURN(const std::string format, StringMember(mocap, "format", where));
  if (format != kExtrasFormat) {
    return InvalidArgument(where + ": unknown format '" + format + "' (expected " + kExtrasFormat +
                           ")");
  }
  MOCAP_ASSIGN_OR_RETURN(const Value* joints, ArrayMember(mocap, "joints", where));
  MOCAP_ASSIGN_OR_RETURN(const Value* part_names, ArrayMember(mocap, "part_names", where));
  std::vector<std::string> parts;
  for (size_t i = 0; i < part_names->ArrayLen(); ++i) {
    const Value& p = part_names->Get(static_cast<int>(i));
    if (!p.IsString()) return InvalidArgument(where + ": part_names[" + std::to_string(i) + "]");
    parts.push_back(p.Get<std::string>());
  }
  if (!parts.empty()) body->part_names = parts;
  if (mocap.Has("skinning")) {
    MOCAP_ASSIGN_OR_RETURN(const std::string s, StringMember(mocap, "skinning", where));
    if (s == "linear") {
      body->skinning = SkinningMethod::kLinear;
    } else if (s == "dual_quaternion") {
      body->skinning = SkinningMethod::kDualQuaternion;
    } else {
      return InvalidArgument(where + ": unknown skinning '" + s + "'");
    }
  }

  // The joints must be the skin's, in our order, with the same parents.
  if (static_cast<int>(joints->ArrayLen()) != skeleton->num_joints()) return Status::Ok();
  for (int i = 0; i < skeleton->num_joints(); ++i) {
    const Value& j = joints->Get(i);
    if (!j.IsObject() || !j.Has("name") || !j.Get("name").IsString() ||
        j.Get("name").Get<std::string>() != skeleton->joint(i).name) {
      return Status::Ok();
    }
    const int parent = j.Has("parent") ? j.Get("parent").GetNumberAsInt() : -1;
    if (parent != skeleton->joint(i).parent) return Status::Ok();
  }
  Skeleton out;
  for (int i = 0; i < skeleton->num_joints(); ++i) {
    const Value& j = joints->Get(i);
    Joint joint = skeleton->joint(i);
    const std::string wj = where + ": joint " + std::to_string(i) + " '" + joint.name + "'";
    MOCAP_ASSIGN_OR_RETURN(const std::string type, StringMember(j, "type", wj));
    MOCAP_ASSIGN_OR_RETURN(joint.type, ParseJointType(type, wj));
    MOCAP_ASSIGN_OR_RETURN(const Value* axes, ArrayMember(j, "axes", wj));
    MOCAP_ASSIGN_OR_RETURN(const Value* lower, ArrayMember(j, "lower", wj));
    MOCAP_ASSIGN_OR_RETURN(const Value* upper, ArrayMember(j, "upper", wj));
    MOCAP_ASSIGN_OR_RETURN(const Value* dofs, ArrayMember(j, "dof_names", wj));
    const size_t n = static_cast<size_t>(RotationCount(joint.type));
    if (axes->ArrayLen() != n || lower->ArrayLen() != n || upper->ArrayLen() != n ||
        dofs->ArrayLen() != n) {
      return InvalidArgument(wj + ": a " + type + " joint needs " + std::to_string(n) +
                             " axes, limits and dof names");
    }
    joint.axes.clear();
    joint.lower.clear();
    joint.upper.clear();
    joint.dof_names.clear();
    for (size_t k = 0; k < n; ++k) {
      const int ik = static_cast<int>(k);
      const std::string wk = wj + ": dof " + std::to_string(k);
      MOCAP_ASSIGN_OR_RETURN(const Vec3 axis, ReadVec3(axes->Get(ik), wk + " axis"));
      MOCAP_ASSIGN_OR_RETURN(const double lo, ReadLimit(lower->Get(ik), wk + " lower"));
      MOCAP_ASSIGN_OR_RETURN(const double hi, ReadLimit(upper->Get(ik), wk + " upper"));
      if (!dofs->Get(ik).IsString()) return InvalidArgument(wk + ": name is not a string");
      joint.axes.push_back(axis);
      joint.lower.push_back(lo);
      joint.upper.push_back(hi);
      joint.dof_names.push_back(dofs->Get(ik).Get<std::string>());
    }
    out.AddJoint(std::move(joint));
  }
  MOCAP_ASSIGN_OR_RETURN(const Value* sites, ArrayMember(mocap, "sites", where));
  for (size_t i = 0; i < sites->ArrayLen(); ++i) {
    const Value& s = sites->Get(static_cast<int>(i));
    const std::string ws = where + ": site " + std::to_string(i);
    if (!s.IsObject()) return InvalidArgument(ws + ": not an object");
    Site site;
    MOCAP_ASSIGN_OR_RETURN(site.name, StringMember(s, "name", ws));
    if (!s.Has("joint") || !s.Get("joint").IsNumber()) {
      return InvalidArgument(ws + ": 'joint' is missing");
    }
    site.joint = s.Get("joint").GetNumberAsInt();
    if (!s.Has("offset")) return InvalidArgument(ws + ": 'offset' is missing");
    MOCAP_ASSIGN_OR_RETURN(site.offset, ReadVec3(s.Get("offset"), ws + ": offset"));
    out.AddSite(std::move(site));
  }
  MOCAP_RETURN_IF_ERROR(out.Validate().WithContext(where));
  *skeleton = std::move(out);
  return Status::Ok();
}

// Ignores images: a body model needs none, and decoding them costs time.
bool SkipImage(tinygltf::Image*, const int, std::string*, std::string*, int, int,
               const unsigned char*, int, void*) {
  return true;
}

Result<tinygltf::Model> LoadModel(const fs::path& path) {
  const std::string where = path.string();
  std::error_code ec;
  if (!fs::exists(path, ec)) return NotFound(where + ": no such file");
  if (!fs::is_regular_file(path, ec)) return InvalidArgument(where + ": not a regular file");
  char magic[4] = {0, 0, 0, 0};
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) return Status(StatusCode::kPermissionDenied, where + ": cannot be opened");
    in.read(magic, 4);
    if (in.gcount() == 0) return InvalidArgument(where + ": empty file");
  }
  const bool binary = std::memcmp(magic, "glTF", 4) == 0;
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(&SkipImage, nullptr);
  tinygltf::Model model;
  std::string err, warn;
  bool ok = false;
  try {
    ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path.string())
                : loader.LoadASCIIFromFile(&model, &err, &warn, path.string());
  } catch (const std::exception& e) {
    return DataLoss(where + ": cannot be read as glTF: " + e.what());
  }
  if (!ok) {
    while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
    return DataLoss(where + ": cannot be read as glTF" + (err.empty() ? "" : ": " + err));
  }
  return model;
}

// One vertex's influences before they are cut to four.
using Influences = std::vector<std::pair<int, double>>;

}  // namespace

Mat3 GltfFromWorld() {
  Mat3 a;
  a << 1, 0, 0,  //
      0, 0, 1,   //
      0, -1, 0;
  return a;
}

Status GltfWriteOptions::Validate() const {
  if (!(fps > 0) || !std::isfinite(fps)) {
    return InvalidArgument("glTF write options: fps " + std::to_string(fps) +
                           " must be positive and finite");
  }
  if (poses != nullptr && poses->empty()) {
    return InvalidArgument("glTF write options: poses is given but holds no frame");
  }
  return Status::Ok();
}

Status WriteGlb(const BodyModel& body, const fs::path& path, const GltfWriteOptions& options) {
  const std::string where = path.string();
  MOCAP_RETURN_IF_ERROR(options.Validate().WithContext(where));
  MOCAP_RETURN_IF_ERROR(body.Validate().WithContext(where));
  const Skeleton& sk = body.skeleton;
  const TriMesh& mesh = body.rest_mesh;
  const int nv = mesh.num_vertices();
  const int nj = sk.num_joints();
  if (mesh.num_faces() == 0) return InvalidArgument(where + ": the body mesh has no faces");
  if (nj > 65536) return InvalidArgument(where + ": more than 65536 joints");
  if (sk.joint(0).type != JointType::kFree && options.poses != nullptr) {
    return InvalidArgument(where + ": an animation needs a free root joint");
  }
  if (options.poses != nullptr) {
    for (size_t k = 0; k < options.poses->size(); ++k) {
      const Eigen::VectorXd& q = (*options.poses)[k];
      if (q.size() != sk.num_dofs() || !q.allFinite()) {
        return InvalidArgument(where + ": frame " + std::to_string(k) + ": the pose has " +
                               std::to_string(q.size()) + " entries (the skeleton has " +
                               std::to_string(sk.num_dofs()) + " dofs) or is not finite");
      }
    }
  }

  const Mat3 a = GltfFromWorld();
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "mocap";
  BufferWriter buffers(&model);

  // Vertex attributes.
  std::vector<float> positions, normals, weights, parts;
  std::vector<uint16_t> joints;
  positions.reserve(3 * nv);
  normals.reserve(3 * nv);
  const Points3 vertex_normals = VertexNormals(mesh);
  for (int v = 0; v < nv; ++v) {
    const Vec3 p = a * mesh.V.row(v).transpose();
    Vec3 n = a * vertex_normals.row(v).transpose();
    // An isolated or degenerate vertex has no normal; glTF requires unit normals.
    n = (n.allFinite() && n.norm() > 1e-12) ? Vec3(n.normalized()) : Vec3::UnitY();
    for (int c = 0; c < 3; ++c) {
      positions.push_back(static_cast<float>(p[c]));
      normals.push_back(static_cast<float>(n[c]));
    }
    // Weights in float must still sum to 1: the largest takes up the rounding.
    float w[kMaxInfluences];
    int largest = 0;
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = body.weights.joints(v, k);
      w[k] = j < 0 ? 0.0f : static_cast<float>(body.weights.weights(v, k));
      // An unused influence points at joint 0, as the specification asks of zero weights.
      joints.push_back(static_cast<uint16_t>(j < 0 || w[k] == 0.0f ? 0 : j));
      if (w[k] > w[largest]) largest = k;
    }
    float others = 0.0f;
    for (int k = 0; k < kMaxInfluences; ++k) {
      if (k != largest) others += w[k];
    }
    w[largest] = 1.0f - others;
    weights.insert(weights.end(), w, w + kMaxInfluences);
    if (!body.part_labels.empty()) parts.push_back(static_cast<float>(body.part_labels[v]));
  }
  std::vector<uint32_t> indices;
  indices.reserve(3 * mesh.num_faces());
  for (int f = 0; f < mesh.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) indices.push_back(static_cast<uint32_t>(mesh.F(f, k)));
  }
  tinygltf::Primitive prim;
  prim.mode = TINYGLTF_MODE_TRIANGLES;
  prim.attributes["POSITION"] =
      buffers.AddAccessor(positions, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3,
                          TINYGLTF_TARGET_ARRAY_BUFFER, /*with_min_max=*/true);
  prim.attributes["NORMAL"] =
      buffers.AddAccessor(normals, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3,
                          TINYGLTF_TARGET_ARRAY_BUFFER, false);
  prim.attributes["JOINTS_0"] =
      buffers.AddAccessor(joints, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TYPE_VEC4,
                          TINYGLTF_TARGET_ARRAY_BUFFER, false);
  prim.attributes["WEIGHTS_0"] =
      buffers.AddAccessor(weights, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC4,
                          TINYGLTF_TARGET_ARRAY_BUFFER, false);
  if (!parts.empty()) {
    prim.attributes[kPartAttribute] =
        buffers.AddAccessor(parts, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_SCALAR,
                            TINYGLTF_TARGET_ARRAY_BUFFER, false);
  }
  prim.indices =
      buffers.AddAccessor(indices, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR,
                          TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER, false);
  tinygltf::Mesh gmesh;
  gmesh.name = "body";
  gmesh.primitives.push_back(prim);
  model.meshes.push_back(gmesh);

  // Joint nodes: node j is joint j, at its rest offset from its parent, unrotated.
  for (int j = 0; j < nj; ++j) {
    tinygltf::Node node;
    node.name = sk.joint(j).name;
    const Vec3 t = a * sk.joint(j).offset;
    node.translation = {t.x(), t.y(), t.z()};
    model.nodes.push_back(node);
  }
  for (int j = 1; j < nj; ++j) model.nodes[sk.joint(j).parent].children.push_back(j);

  // Inverse bind matrices: the rest frames have world orientation, so each is a translation.
  const Points3 rest = sk.RestPositions();
  std::vector<float> ibm;
  ibm.reserve(16 * nj);
  for (int j = 0; j < nj; ++j) {
    const Vec3 t = -(a * rest.row(j).transpose());
    float m[16] = {};  // column-major: identity rotation, translation in the last column
    m[0] = m[5] = m[10] = m[15] = 1.0f;
    for (int c = 0; c < 3; ++c) m[12 + c] = static_cast<float>(t[c]);
    ibm.insert(ibm.end(), m, m + 16);
  }
  tinygltf::Skin skin;
  skin.name = "skeleton";
  skin.skeleton = 0;
  for (int j = 0; j < nj; ++j) skin.joints.push_back(j);
  skin.inverseBindMatrices =
      buffers.AddAccessor(ibm, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_MAT4, 0, false);
  model.skins.push_back(skin);

  // The extras go on the skinned mesh's node (tinygltf 2.7 does not write a skin's extras).
  tinygltf::Node mesh_node;
  mesh_node.name = "body";
  mesh_node.mesh = 0;
  mesh_node.skin = 0;
  mesh_node.extras = BodyExtras(body);
  model.nodes.push_back(mesh_node);

  tinygltf::Scene scene;
  scene.name = "body";
  scene.nodes = {0, nj};
  model.scenes.push_back(scene);
  model.defaultScene = 0;

  if (options.poses != nullptr) AddAnimation(body, options, &buffers, &model);

  std::ostringstream glb;
  try {
    tinygltf::TinyGLTF writer;
    if (!writer.WriteGltfSceneToStream(&model, glb, /*prettyPrint=*/false,
                                       /*writeBinary=*/true)) {
      return Internal(where + ": tinygltf could not serialise the model");
    }
  } catch (const std::exception& e) {
    return Internal(where + ": tinygltf could not serialise the model: " + e.what());
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return Internal(where + ": cannot be opened for writing");
  const std::string bytes = glb.str();
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return Internal(where + ": write failed");
  return Status::Ok();
}

Result<BodyModel> ReadGltfBody(const fs::path& path) {
  const std::string where = path.string();
  MOCAP_ASSIGN_OR_RETURN(const tinygltf::Model model, LoadModel(path));
  if (model.skins.empty()) return InvalidArgument(where + ": no skin (not a skinned mesh)");
  const tinygltf::Skin& skin = model.skins[0];
  const int nn = static_cast<int>(model.nodes.size());
  const int nj = static_cast<int>(skin.joints.size());
  if (nj == 0) return InvalidArgument(where + ": skin 0 has no joints");

  // Node hierarchy and default-pose global transforms.
  std::vector<int> node_parent(nn, -1);
  for (int i = 0; i < nn; ++i) {
    for (int c : model.nodes[i].children) {
      if (c < 0 || c >= nn || node_parent[c] >= 0 || c == i) {
        return InvalidArgument(where + ": node " + std::to_string(i) + " has a bad child " +
                               std::to_string(c));
      }
      node_parent[c] = i;
    }
  }
  std::vector<Eigen::Matrix4d> global(nn);
  std::vector<int> state(nn, 0);  // 0 unvisited, 1 in progress, 2 done
  std::function<Status(int)> compute = [&](int i) -> Status {
    if (state[i] == 2) return Status::Ok();
    if (state[i] == 1) return InvalidArgument(where + ": the node hierarchy has a cycle");
    state[i] = 1;
    Eigen::Matrix4d parent = Eigen::Matrix4d::Identity();
    if (node_parent[i] >= 0) {
      MOCAP_RETURN_IF_ERROR(compute(node_parent[i]));
      parent = global[node_parent[i]];
    }
    global[i] = parent * NodeLocalMatrix(model.nodes[i]);
    state[i] = 2;
    return Status::Ok();
  };

  // Joints: their parents are their nearest ancestors among the skin's joints.
  std::map<int, int> skin_index_of_node;
  for (int k = 0; k < nj; ++k) {
    const int node = skin.joints[k];
    if (node < 0 || node >= nn) {
      return InvalidArgument(where + ": skin joint " + std::to_string(k) + " names node " +
                             std::to_string(node) + ", which does not exist");
    }
    if (!skin_index_of_node.emplace(node, k).second) {
      return InvalidArgument(where + ": skin lists node " + std::to_string(node) + " twice");
    }
    MOCAP_RETURN_IF_ERROR(compute(node));
  }
  std::vector<int> skin_parent(nj, -1);
  std::vector<int> roots;
  for (int k = 0; k < nj; ++k) {
    for (int n = node_parent[skin.joints[k]]; n >= 0; n = node_parent[n]) {
      const auto it = skin_index_of_node.find(n);
      if (it != skin_index_of_node.end()) {
        skin_parent[k] = it->second;
        break;
      }
    }
    if (skin_parent[k] < 0) roots.push_back(k);
  }
  if (roots.size() != 1) {
    std::string names;
    for (size_t r = 0; r < roots.size() && r < 5; ++r) {
      names += (r ? ", '" : "'") + model.nodes[skin.joints[roots[r]]].name + "'";
    }
    return InvalidArgument(where + ": skin 0 has " + std::to_string(roots.size()) +
                           " root joints (" + names + "); one skeleton root is needed");
  }
  // Our order: the skin's own if parents come first, else depth first through the node tree
  // from the root joint (children in the nodes' order).
  std::vector<int> order;  // our index -> skin index
  bool parents_first = roots[0] == 0;
  for (int k = 1; k < nj && parents_first; ++k) parents_first = skin_parent[k] < k;
  if (parents_first) {
    for (int k = 0; k < nj; ++k) order.push_back(k);
  } else {
    std::vector<int> stack = {skin.joints[roots[0]]};
    while (!stack.empty()) {
      const int n = stack.back();
      stack.pop_back();
      const auto it = skin_index_of_node.find(n);
      if (it != skin_index_of_node.end()) order.push_back(it->second);
      const std::vector<int>& children = model.nodes[n].children;
      for (auto c = children.rbegin(); c != children.rend(); ++c) stack.push_back(*c);
    }
  }
  std::vector<int> ours(nj);
  for (int i = 0; i < nj; ++i) ours[order[i]] = i;

  // Bind pose. The mesh's bind space maps to the scene by C = G_root * IBM_root. Where the
  // default node pose is the bind pose (G_j * IBM_j = C for every joint) the node transforms
  // give the joints' bind frames in double precision; otherwise they are C * IBM_j^-1.
  std::vector<Eigen::Matrix4d> ibm(nj, Eigen::Matrix4d::Identity());
  const bool have_ibm = skin.inverseBindMatrices >= 0;
  if (have_ibm) {
    MOCAP_ASSIGN_OR_RETURN(
        const AccessorData data,
        ReadAccessor(model, skin.inverseBindMatrices, where + ": skin inverseBindMatrices"));
    if (data.components != 16 || static_cast<int>(data.count) != nj) {
      return InvalidArgument(where + ": skin inverseBindMatrices has " +
                             std::to_string(data.count) + " elements of " +
                             std::to_string(data.components) + " components; expected " +
                             std::to_string(nj) + " MAT4");
    }
    for (int k = 0; k < nj; ++k) {
      for (int i = 0; i < 16; ++i) ibm[k](i % 4, i / 4) = data.values[16 * k + i];
    }
  }
  const int root_skin = order[0];
  // Without inverse bind matrices the default node pose is taken as the bind pose, with the
  // mesh in scene coordinates.
  const Eigen::Matrix4d c = have_ibm
                                ? Eigen::Matrix4d(global[skin.joints[root_skin]] * ibm[root_skin])
                                : Eigen::Matrix4d::Identity();
  double scale = 1.0;
  for (int k = 0; k < nj; ++k) {
    scale = std::max(scale, global[skin.joints[k]].topRightCorner<3, 1>().norm());
  }
  bool default_is_bind = true;
  for (int k = 0; k < nj && have_ibm; ++k) {
    const double d = (global[skin.joints[k]] * ibm[k] - c).cwiseAbs().maxCoeff();
    if (d > 1e-5 * scale) default_is_bind = false;
  }
  std::vector<Eigen::Matrix4d> bind(nj);
  for (int k = 0; k < nj; ++k) {
    if (default_is_bind) {
      bind[k] = global[skin.joints[k]];
    } else {
      const Eigen::Matrix4d inv = ibm[k].inverse();
      if (!inv.allFinite()) {
        return InvalidArgument(where + ": inverse bind matrix " + std::to_string(k) +
                               " is singular");
      }
      bind[k] = c * inv;
    }
  }

  // The skeleton in our frame.
  const Mat3 at = GltfFromWorld().transpose();
  Skeleton skeleton;
  std::vector<Vec3> position(nj);
  std::set<std::string> names;
  for (int i = 0; i < nj; ++i) {
    const int k = order[i];
    Joint joint;
    joint.name = model.nodes[skin.joints[k]].name;
    if (joint.name.empty()) joint.name = "joint_" + std::to_string(k);
    for (int n = 2; !names.insert(joint.name).second; ++n) {
      joint.name = model.nodes[skin.joints[k]].name + "_" + std::to_string(n);
    }
    joint.parent = skin_parent[k] < 0 ? -1 : ours[skin_parent[k]];
    position[i] = at * bind[k].topRightCorner<3, 1>();
    joint.offset = joint.parent < 0 ? position[i] : Vec3(position[i] - position[joint.parent]);
    // The world directions of the bind frame's axes, without its scale or shear.
    const Mat3 frame = at * bind[k].topLeftCorner<3, 3>();
    Eigen::JacobiSVD<Mat3> svd(frame, Eigen::ComputeFullU | Eigen::ComputeFullV);
    if (!frame.allFinite() || svd.singularValues()[2] < 1e-9 * svd.singularValues()[0] ||
        svd.singularValues()[0] <= 0) {
      return InvalidArgument(where + ": joint '" + joint.name + "' has a degenerate bind frame");
    }
    Mat3 d = Mat3::Identity();
    d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
    const Mat3 r = svd.matrixU() * d * svd.matrixV().transpose();
    joint.axes = {r.col(0).normalized(), r.col(1).normalized(), r.col(2).normalized()};
    joint.dof_names = {"rx", "ry", "rz"};
    if (joint.parent < 0) {
      joint.type = JointType::kFree;
      joint.lower.assign(3, -std::numeric_limits<double>::infinity());
      joint.upper.assign(3, std::numeric_limits<double>::infinity());
    } else {
      joint.type = JointType::kBall;
      joint.lower.assign(3, -kWideLimit);
      joint.upper.assign(3, kWideLimit);
    }
    skeleton.AddJoint(std::move(joint));
  }

  // The skinned mesh: every triangle primitive of every node that uses skin 0.
  BodyModel body;
  std::vector<Vec3> vertices;
  std::vector<Influences> influences;
  std::vector<int> labels;
  bool any_labels = false, all_labels = true;
  std::vector<std::array<int, 3>> triangles;
  bool found_mesh = false;
  std::vector<int> skinned_nodes;
  for (int ni = 0; ni < nn; ++ni) {
    const tinygltf::Node& node = model.nodes[ni];
    if (node.skin != 0 || node.mesh < 0) continue;
    skinned_nodes.push_back(ni);
    if (node.mesh >= static_cast<int>(model.meshes.size())) {
      return InvalidArgument(where + ": node " + std::to_string(ni) + " names mesh " +
                             std::to_string(node.mesh) + ", which does not exist");
    }
    const tinygltf::Mesh& gmesh = model.meshes[node.mesh];
    for (size_t pi = 0; pi < gmesh.primitives.size(); ++pi) {
      const tinygltf::Primitive& prim = gmesh.primitives[pi];
      const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
      if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
          mode != TINYGLTF_MODE_TRIANGLE_FAN) {
        continue;  // points and lines are not a surface
      }
      const std::string wp = where + ": mesh '" + gmesh.name + "' primitive " + std::to_string(pi);
      auto attribute = [&](const std::string& name) {
        const auto it = prim.attributes.find(name);
        return it == prim.attributes.end() ? -1 : it->second;
      };
      if (attribute("POSITION") < 0) return InvalidArgument(wp + ": no POSITION attribute");
      if (attribute("JOINTS_0") < 0) return InvalidArgument(wp + ": no JOINTS_0 attribute");
      if (attribute("WEIGHTS_0") < 0) return InvalidArgument(wp + ": no WEIGHTS_0 attribute");
      MOCAP_ASSIGN_OR_RETURN(const AccessorData pos,
                             ReadAccessor(model, attribute("POSITION"), wp + ": POSITION"));
      if (pos.components != 3) return InvalidArgument(wp + ": POSITION is not VEC3");
      const size_t count = pos.count;
      const int base = static_cast<int>(vertices.size());
      for (size_t v = 0; v < count; ++v) {
        const Eigen::Vector4d p(pos.values[3 * v], pos.values[3 * v + 1], pos.values[3 * v + 2],
                                1.0);
        vertices.push_back(at * (c * p).head<3>());
      }
      influences.resize(vertices.size());
      for (int set = 0;; ++set) {
        const std::string jn = "JOINTS_" + std::to_string(set);
        const std::string wn = "WEIGHTS_" + std::to_string(set);
        if (attribute(jn) < 0 && attribute(wn) < 0) break;
        if (attribute(jn) < 0 || attribute(wn) < 0) {
          return InvalidArgument(wp + ": " + (attribute(jn) < 0 ? jn : wn) + " is missing");
        }
        MOCAP_ASSIGN_OR_RETURN(const AccessorData jd,
                               ReadAccessor(model, attribute(jn), wp + ": " + jn));
        MOCAP_ASSIGN_OR_RETURN(const AccessorData wd,
                               ReadAccessor(model, attribute(wn), wp + ": " + wn));
        if (jd.components != 4 || wd.components != 4) {
          return InvalidArgument(wp + ": " + jn + " and " + wn + " must be VEC4");
        }
        if (jd.count != count || wd.count != count) {
          return InvalidArgument(wp + ": " + jn + " has " + std::to_string(jd.count) + " and " +
                                 wn + " " + std::to_string(wd.count) +
                                 " elements, but POSITION has " + std::to_string(count));
        }
        for (size_t v = 0; v < count; ++v) {
          for (int s = 0; s < 4; ++s) {
            const double w = wd.values[4 * v + s];
            const double j = jd.values[4 * v + s];
            if (!(w >= 0) || !std::isfinite(w)) {
              return InvalidArgument(wp + ": vertex " + std::to_string(v) + " has weight " +
                                     std::to_string(w));
            }
            if (w == 0) continue;
            if (j < 0 || j >= nj || j != std::floor(j)) {
              return InvalidArgument(wp + ": vertex " + std::to_string(v) + " uses joint " +
                                     std::to_string(j) + " of a skin with " + std::to_string(nj));
            }
            influences[base + v].emplace_back(ours[static_cast<int>(j)], w);
          }
        }
      }
      const int part = attribute(kPartAttribute);
      if (part >= 0) {
        MOCAP_ASSIGN_OR_RETURN(const AccessorData pd, ReadAccessor(model, part, wp + ": _PART"));
        if (pd.components != 1 || pd.count != count) {
          return InvalidArgument(wp + ": _PART must be SCALAR with one element per vertex");
        }
        for (size_t v = 0; v < count; ++v) {
          const double l = pd.values[v];
          if (!(l >= 0) || l != std::floor(l) || l > 1e6) {
            return InvalidArgument(wp + ": vertex " + std::to_string(v) + " has part label " +
                                   std::to_string(l));
          }
          labels.push_back(static_cast<int>(l));
        }
        any_labels = true;
      } else {
        labels.resize(vertices.size(), 0);
        all_labels = false;
      }
      std::vector<int> idx;
      if (prim.indices >= 0) {
        MOCAP_ASSIGN_OR_RETURN(const AccessorData id,
                               ReadAccessor(model, prim.indices, wp + ": indices"));
        if (id.components != 1) return InvalidArgument(wp + ": indices are not SCALAR");
        for (double x : id.values) {
          if (x < 0 || x >= static_cast<double>(count)) {
            return InvalidArgument(wp + ": index " + std::to_string(x) + " is out of range (" +
                                   std::to_string(count) + " vertices)");
          }
          idx.push_back(static_cast<int>(x));
        }
      } else {
        for (size_t v = 0; v < count; ++v) idx.push_back(static_cast<int>(v));
      }
      const size_t ni_count = idx.size();
      if (mode == TINYGLTF_MODE_TRIANGLES) {
        if (ni_count % 3 != 0) {
          return InvalidArgument(wp + ": " + std::to_string(ni_count) +
                                 " indices are not a whole number of triangles");
        }
        for (size_t t = 0; t + 2 < ni_count; t += 3) {
          triangles.push_back({base + idx[t], base + idx[t + 1], base + idx[t + 2]});
        }
      } else if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
        for (size_t t = 0; t + 2 < ni_count; ++t) {
          const size_t o = t % 2;
          triangles.push_back({base + idx[t], base + idx[t + 1 + o], base + idx[t + 2 - o]});
        }
      } else {
        for (size_t t = 1; t + 1 < ni_count; ++t) {
          triangles.push_back({base + idx[t], base + idx[t + 1], base + idx[0]});
        }
      }
      found_mesh = true;
    }
  }
  if (!found_mesh) {
    return InvalidArgument(where + ": no node draws a triangle mesh with skin 0");
  }

  const int nv = static_cast<int>(vertices.size());
  body.rest_mesh.V.resize(nv, 3);
  for (int v = 0; v < nv; ++v) body.rest_mesh.V.row(v) = vertices[v].transpose();
  body.rest_mesh.F.resize(static_cast<int>(triangles.size()), 3);
  for (size_t t = 0; t < triangles.size(); ++t) {
    for (int k = 0; k < 3; ++k) body.rest_mesh.F(static_cast<int>(t), k) = triangles[t][k];
  }
  // Weights: merge repeated joints, keep the largest four, renormalise.
  body.weights.joints.setConstant(nv, kMaxInfluences, -1);
  body.weights.weights.setZero(nv, kMaxInfluences);
  for (int v = 0; v < nv; ++v) {
    std::map<int, double> merged;
    for (const auto& [j, w] : influences[v]) merged[j] += w;
    Influences sorted(merged.begin(), merged.end());
    std::stable_sort(sorted.begin(), sorted.end(),
                     [](const auto& x, const auto& y) { return x.second > y.second; });
    if (sorted.size() > kMaxInfluences) sorted.resize(kMaxInfluences);
    double sum = 0;
    for (const auto& jw : sorted) sum += jw.second;
    if (!(sum > 0)) {
      return InvalidArgument(where + ": vertex " + std::to_string(v) + " has no skin weight");
    }
    for (size_t s = 0; s < sorted.size(); ++s) {
      body.weights.joints(v, static_cast<int>(s)) = sorted[s].first;
      body.weights.weights(v, static_cast<int>(s)) = sorted[s].second / sum;
    }
  }
  if (any_labels && all_labels) {
    body.part_labels = labels;
    int max_label = 0;
    for (int l : labels) max_label = std::max(max_label, l);
    for (int p = 0; p <= max_label; ++p) body.part_names.push_back("part_" + std::to_string(p));
  }

  // Our extras: on the skinned mesh's node, or on the skin for writers that keep skin extras.
  const Value* mocap = nullptr;
  for (int ni : skinned_nodes) {
    if (model.nodes[ni].extras.IsObject() && model.nodes[ni].extras.Has(kExtrasKey)) {
      mocap = &model.nodes[ni].extras.Get(kExtrasKey);
      break;
    }
  }
  if (mocap == nullptr && skin.extras.IsObject() && skin.extras.Has(kExtrasKey)) {
    mocap = &skin.extras.Get(kExtrasKey);
  }
  if (mocap != nullptr) {
    if (!mocap->IsObject()) {
      return InvalidArgument(where + ": extras '" + kExtrasKey + "' is not an object");
    }
    MOCAP_RETURN_IF_ERROR(ApplyExtras(*mocap, &skeleton, &body, where));
  }
  body.skeleton = std::move(skeleton);
  MOCAP_RETURN_IF_ERROR(body.Validate().WithContext(where));
  return body;
}

}  // namespace mocap
