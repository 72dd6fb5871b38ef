#include "recon/export/motion_export.h"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>

#include "model/bvh.h"
#include "model/canonical_skeleton.h"
#include "model/gltf_io.h"
#include "model/joint_map.h"
#include "model/kinematics.h"
#include "recon/export/atomic_file.h"

namespace mocap {

namespace fs = std::filesystem;
using Json = nlohmann::json;

namespace {

constexpr char kJointsFormat[] = "mocap.joints/1";

bool IsUpAxis(const std::string& up) { return up == "x" || up == "y" || up == "z"; }

Status CheckFps(double fps, const std::string& where) {
  if (!(fps > 0) || !std::isfinite(fps)) {
    return InvalidArgument(where + ": fps " + FormatNumber(fps) + " must be positive and finite");
  }
  return Status::Ok();
}

// Indices >= 0, strictly increasing; poses of the skeleton's size and finite.
Status CheckFrames(const Skeleton& skeleton, const std::vector<MotionFrame>& frames,
                   const std::string& where) {
  for (size_t k = 0; k < frames.size(); ++k) {
    const MotionFrame& f = frames[k];
    const std::string at =
        where + ": frame " + std::to_string(k) + " (index " + std::to_string(f.index) + ")";
    if (f.index < 0) return InvalidArgument(at + ": the index is negative");
    if (k > 0 && f.index <= frames[k - 1].index) {
      return InvalidArgument(at + ": the index does not follow the previous frame's " +
                             std::to_string(frames[k - 1].index));
    }
    if (f.q.size() != skeleton.num_dofs()) {
      return InvalidArgument(at + ": the pose has " + std::to_string(f.q.size()) +
                             " entries, the skeleton has " + std::to_string(skeleton.num_dofs()) +
                             " dofs");
    }
    if (!f.q.allFinite()) return InvalidArgument(at + ": the pose is not finite");
  }
  return Status::Ok();
}

Status CheckJointsFile(const JointsFile& j, const std::string& where) {
  MOCAP_RETURN_IF_ERROR(CheckFps(j.fps, where));
  if (!IsUpAxis(j.up)) return InvalidArgument(where + ": up '" + j.up + "' is not x, y or z");
  if (j.joint_names.empty()) return InvalidArgument(where + ": joint_names is empty");
  std::set<std::string> seen;
  for (size_t i = 0; i < j.joint_names.size(); ++i) {
    if (j.joint_names[i].empty()) {
      return InvalidArgument(where + ": joint_names[" + std::to_string(i) + "] is empty");
    }
    if (!seen.insert(j.joint_names[i]).second) {
      return InvalidArgument(where + ": joint_names[" + std::to_string(i) + "] '" +
                             j.joint_names[i] + "' is listed twice");
    }
  }
  const int nj = static_cast<int>(j.joint_names.size());
  for (size_t k = 0; k < j.frames.size(); ++k) {
    const JointsFile::Frame& f = j.frames[k];
    const std::string at = where + ": frames[" + std::to_string(k) + "]";
    if (f.index < 0) return InvalidArgument(at + ".index " + std::to_string(f.index) + " < 0");
    if (k > 0 && f.index <= j.frames[k - 1].index) {
      return InvalidArgument(at + ".index " + std::to_string(f.index) +
                             " does not follow the previous frame's " +
                             std::to_string(j.frames[k - 1].index));
    }
    if (f.joints.rows() != nj) {
      return InvalidArgument(at + ".joints: " + std::to_string(f.joints.rows()) +
                             " joints, joint_names has " + std::to_string(nj));
    }
    if (!f.joints.allFinite()) return InvalidArgument(at + ".joints: a value is not finite");
  }
  return Status::Ok();
}

std::string JointsText(const JointsFile& j) {
  // One frame a line: readable, diffable, and a long capture stays a modest file.
  Json head = {{"format", kJointsFormat},
               {"units", "m"},
               {"up", j.up},
               {"fps", j.fps},
               {"joint_names", j.joint_names}};
  std::string text = head.dump();
  text.pop_back();  // the closing brace
  text += ",\"frames\":[";
  for (size_t k = 0; k < j.frames.size(); ++k) {
    const JointsFile::Frame& f = j.frames[k];
    Json joints = Json::array();
    for (int r = 0; r < f.joints.rows(); ++r) {
      joints.push_back({f.joints(r, 0), f.joints(r, 1), f.joints(r, 2)});
    }
    const Json frame = {{"index", f.index}, {"valid", f.valid}, {"joints", std::move(joints)}};
    text += (k == 0 ? "\n" : ",\n") + frame.dump();
  }
  text += "\n]}\n";
  return text;
}

Result<std::string> ReadText(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return NotFound(path.string() + ": not found");
  if (fs::is_directory(path, ec)) return InvalidArgument(path.string() + ": is a folder");
  std::ifstream f(path, std::ios::binary);
  if (!f) return Internal(path.string() + ": cannot be opened");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) return DataLoss(path.string() + ": read failed");
  return s.str();
}

// A finite number at `j` or an error naming `field`.
Result<double> NumberField(const Json& j, const std::string& field) {
  if (!j.is_number()) return InvalidArgument(field + ": expected a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) return InvalidArgument(field + ": not finite");
  return v;
}

Result<JointsFile> ParseJointsJson(const Json& j) {
  if (!j.is_object()) return InvalidArgument("expected a JSON object");
  const auto format = j.find("format");
  if (format == j.end() || !format->is_string()) {
    return InvalidArgument(std::string("format: missing (expected \"") + kJointsFormat + "\")");
  }
  if (format->get<std::string>() != kJointsFormat) {
    return InvalidArgument("format: '" + format->get<std::string>() + "', expected '" +
                           kJointsFormat + "'");
  }
  if (const auto units = j.find("units"); units != j.end()) {
    if (!units->is_string() || units->get<std::string>() != "m") {
      return InvalidArgument("units: " + units->dump() + ", expected \"m\"");
    }
  }
  JointsFile out;
  if (const auto up = j.find("up"); up != j.end()) {
    if (!up->is_string()) return InvalidArgument("up: expected \"x\", \"y\" or \"z\"");
    out.up = up->get<std::string>();
  }
  const auto fps = j.find("fps");
  if (fps == j.end()) return InvalidArgument("fps: missing");
  MOCAP_ASSIGN_OR_RETURN(out.fps, NumberField(*fps, "fps"));
  const auto names = j.find("joint_names");
  if (names == j.end() || !names->is_array()) {
    return InvalidArgument("joint_names: missing or not a list");
  }
  for (size_t i = 0; i < names->size(); ++i) {
    if (!(*names)[i].is_string()) {
      return InvalidArgument("joint_names[" + std::to_string(i) + "]: expected a string");
    }
    out.joint_names.push_back((*names)[i].get<std::string>());
  }
  const auto frames = j.find("frames");
  if (frames == j.end() || !frames->is_array()) {
    return InvalidArgument("frames: missing or not a list");
  }
  const int nj = static_cast<int>(out.joint_names.size());
  out.frames.reserve(frames->size());
  for (size_t k = 0; k < frames->size(); ++k) {
    const Json& fj = (*frames)[k];
    const std::string at = "frames[" + std::to_string(k) + "]";
    if (!fj.is_object()) return InvalidArgument(at + ": expected an object");
    JointsFile::Frame f;
    const auto index = fj.find("index");
    if (index == fj.end() || !index->is_number_integer()) {
      return InvalidArgument(at + ".index: missing or not an integer");
    }
    f.index = index->get<int>();
    if (const auto valid = fj.find("valid"); valid != fj.end()) {
      if (!valid->is_boolean()) return InvalidArgument(at + ".valid: expected true or false");
      f.valid = valid->get<bool>();
    }
    const auto joints = fj.find("joints");
    if (joints == fj.end() || !joints->is_array()) {
      return InvalidArgument(at + ".joints: missing or not a list");
    }
    if (static_cast<int>(joints->size()) != nj) {
      return InvalidArgument(at + ".joints: " + std::to_string(joints->size()) +
                             " joints, joint_names has " + std::to_string(nj));
    }
    f.joints.resize(nj, 3);
    for (int r = 0; r < nj; ++r) {
      const Json& p = (*joints)[r];
      const std::string field = at + ".joints[" + std::to_string(r) + "]";
      if (!p.is_array() || p.size() != 3) {
        return InvalidArgument(field + ": expected [x, y, z]");
      }
      for (int c = 0; c < 3; ++c) {
        MOCAP_ASSIGN_OR_RETURN(f.joints(r, c), NumberField(p[c], field));
      }
    }
    out.frames.push_back(std::move(f));
  }
  return out;
}

std::vector<Eigen::VectorXd> Poses(const std::vector<MotionFrame>& frames) {
  std::vector<Eigen::VectorXd> poses;
  poses.reserve(frames.size());
  for (const MotionFrame& f : frames) poses.push_back(f.q);
  return poses;
}

Status CheckAnimation(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                      const std::string& where) {
  MOCAP_RETURN_IF_ERROR(CheckFps(fps, where));
  if (frames.empty()) return InvalidArgument(where + ": no frames to write");
  MOCAP_RETURN_IF_ERROR(body.skeleton.Validate().WithContext(where));
  return CheckFrames(body.skeleton, frames, where);
}

}  // namespace

int JointsFile::Find(const std::string& name) const {
  for (size_t i = 0; i < joint_names.size(); ++i) {
    if (joint_names[i] == name) return static_cast<int>(i);
  }
  return -1;
}

Result<std::vector<std::string>> MotionJointNames(const Skeleton& skeleton) {
  std::vector<std::string> names = CanonicalJointNames();
  for (const std::string& n : names) {
    if (skeleton.Find(n) < 0) {
      return NotFound("the body's skeleton has no joint '" + n +
                      "' (the canonical joints must carry their names)");
    }
  }
  const std::set<std::string> canonical(names.begin(), names.end());
  for (const Joint& j : skeleton.joints()) {
    if (canonical.count(j.name) == 0) names.push_back(j.name);
  }
  return names;
}

double MotionKeyRate(const std::vector<MotionFrame>& frames, double fps) {
  if (frames.size() < 2) return fps;
  const double span = frames.back().index - frames.front().index;
  if (!(span > 0)) return fps;
  return fps * static_cast<double>(frames.size() - 1) / span;
}

namespace {

Result<JointsFile> MotionJointsFor(const BodyModel& body, const std::vector<MotionFrame>& frames,
                                   double fps, const std::string& where) {
  const Skeleton& sk = body.skeleton;
  MOCAP_RETURN_IF_ERROR(CheckFps(fps, where));
  MOCAP_RETURN_IF_ERROR(sk.Validate().WithContext(where));
  MOCAP_RETURN_IF_ERROR(CheckFrames(sk, frames, where));
  JointsFile out;
  Result<std::vector<std::string>> names = MotionJointNames(sk);
  if (!names.ok()) return names.status().WithContext(where);
  out.joint_names = std::move(names).value();
  out.fps = fps;
  const CanonicalJointMap map = IdentityCanonicalMap(sk);
  MOCAP_RETURN_IF_ERROR(map.Validate(sk).WithContext(where));
  const int nc = static_cast<int>(map.names.size());
  std::vector<int> others;
  for (size_t i = nc; i < out.joint_names.size(); ++i) {
    others.push_back(sk.Find(out.joint_names[i]));
  }
  out.frames.reserve(frames.size());
  for (const MotionFrame& f : frames) {
    const KinematicState state = ForwardKinematics(sk, f.q);
    JointsFile::Frame jf;
    jf.index = f.index;
    jf.valid = f.valid;
    jf.joints.resize(static_cast<int>(out.joint_names.size()), 3);
    jf.joints.topRows(nc) = CanonicalJointPositions(map, sk, state);
    for (size_t i = 0; i < others.size(); ++i) {
      jf.joints.row(nc + static_cast<int>(i)) = state.JointPosition(others[i]).transpose();
    }
    out.frames.push_back(std::move(jf));
  }
  return out;
}

}  // namespace

Result<JointsFile> MotionJoints(const BodyModel& body, const std::vector<MotionFrame>& frames,
                                double fps) {
  return MotionJointsFor(body, frames, fps, "motion joints");
}

Status WriteJointsJson(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                       const fs::path& path) {
  MOCAP_ASSIGN_OR_RETURN(const JointsFile joints,
                         MotionJointsFor(body, frames, fps, path.string()));
  return WriteJointsJson(joints, path);
}

Status WriteJointsJson(const JointsFile& joints, const fs::path& path) {
  MOCAP_RETURN_IF_ERROR(CheckJointsFile(joints, path.string()));
  return WriteFileAtomically(path, JointsText(joints));
}

Result<JointsFile> ReadJointsJson(const fs::path& path) {
  const std::string where = path.string();
  MOCAP_ASSIGN_OR_RETURN(const std::string text, ReadText(path));
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::exception& e) {
    return DataLoss(where + ": not valid JSON: " + e.what());
  }
  Result<JointsFile> parsed = ParseJointsJson(j);
  if (!parsed.ok()) return parsed.status().WithContext(where);
  MOCAP_RETURN_IF_ERROR(CheckJointsFile(*parsed, where));
  return parsed;
}

Status WriteMotionBvh(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                      const fs::path& path) {
  const std::string where = path.string();
  MOCAP_RETURN_IF_ERROR(CheckAnimation(body, frames, fps, where));
  BvhExportOptions options;  // the design's convention: Y up, centimetres
  options.units_per_metre = 100.0;
  options.up = BvhUpAxis::kY;
  Result<BvhMotion> motion =
      SkeletonToBvh(body.skeleton, Poses(frames), MotionKeyRate(frames, fps), options);
  if (!motion.ok()) return motion.status().WithContext(where);
  const std::string text = FormatBvh(*motion);
  if (text.empty()) return Internal(where + ": the motion could not be formatted as BVH");
  return WriteFileAtomically(path, text);
}

Status WriteMotionGlb(const BodyModel& body, const std::vector<MotionFrame>& frames, double fps,
                      const fs::path& path) {
  const std::string where = path.string();
  MOCAP_RETURN_IF_ERROR(CheckAnimation(body, frames, fps, where));
  const std::vector<Eigen::VectorXd> poses = Poses(frames);
  GltfWriteOptions options;
  options.poses = &poses;
  options.fps = MotionKeyRate(frames, fps);
  options.animation_name = "motion";
  const fs::path tmp = TemporaryPathFor(path);
  const Status written = WriteGlb(body, tmp, options);
  if (!written.ok()) {
    std::error_code ec;
    fs::remove(tmp, ec);
    // Name the destination, not the temporary.
    std::string message = written.message();
    const std::string tmp_name = tmp.string();
    for (size_t at = message.find(tmp_name); at != std::string::npos;
         at = message.find(tmp_name, at + where.size())) {
      message.replace(at, tmp_name.size(), where);
    }
    return {written.code(), message};
  }
  return ReplaceAtomically(tmp, path);
}

}  // namespace mocap
