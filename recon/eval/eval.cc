#include "recon/eval/eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <system_error>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "model/body_model.h"
#include "model/canonical_skeleton.h"
#include "model/gltf_io.h"
#include "model/mesh_io.h"
#include "recon/camera/calibration_io.h"
#include "recon/export/atomic_file.h"
#include "recon/export/motion_export.h"
#include "recon/fit/silhouette_score.h"
#include "recon/raycast/ray_caster.h"

namespace mocap {

namespace fs = std::filesystem;
using Json = nlohmann::json;

namespace {

constexpr char kReportFormat[] = "mocap.report/1";
constexpr char kPosesFormat[] = "mocap.poses/1";
constexpr char kEvalFormat[] = "mocap.eval/1";

bool Exists(const fs::path& p) {
  std::error_code ec;
  return fs::exists(p, ec);
}

Result<Json> ReadJsonFile(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return NotFound(path.string() + ": not found");
  std::ifstream f(path, std::ios::binary);
  if (!f) return Internal(path.string() + ": cannot be opened");
  std::ostringstream s;
  s << f.rdbuf();
  try {
    return Json::parse(s.str());
  } catch (const Json::exception& e) {
    return DataLoss(path.string() + ": not valid JSON: " + e.what());
  }
}

std::string FrameName(int frame) {
  std::ostringstream s;
  s << std::setw(6) << std::setfill('0') << frame;
  return s.str();
}

// The joint a pose entry belongs to: "left_knee.flexion" -> "left_knee".
std::string JointOfDof(const std::string& dof) {
  const size_t dot = dof.rfind('.');
  return dot == std::string::npos ? dof : dof.substr(0, dot);
}

bool IsTranslationDof(const std::string& dof) {
  const size_t dot = dof.rfind('.');
  if (dot == std::string::npos) return false;
  const std::string d = dof.substr(dot + 1);
  return d == "tx" || d == "ty" || d == "tz";
}

// Skeleton joint names in index order, from the pose layout: every joint has at least one
// pose entry, and entries are grouped by joint in joint order (model/skeleton.h).
std::vector<std::string> JointOrderFromDofs(const std::vector<std::string>& dof_names) {
  std::vector<std::string> joints;
  for (const std::string& d : dof_names) {
    const std::string j = JointOfDof(d);
    if (joints.empty() || joints.back() != j) joints.push_back(j);
  }
  return joints;
}

Result<std::vector<std::string>> StringList(const Json& j, const std::string& field) {
  if (!j.is_array()) return InvalidArgument(field + ": expected a list of strings");
  std::vector<std::string> out;
  for (size_t i = 0; i < j.size(); ++i) {
    if (!j[i].is_string()) {
      return InvalidArgument(field + "[" + std::to_string(i) + "]: expected a string");
    }
    out.push_back(j[i].get<std::string>());
  }
  return out;
}

Result<Eigen::VectorXd> NumberVector(const Json& j, size_t size, const std::string& field,
                                     const std::string& size_of) {
  if (!j.is_array()) return InvalidArgument(field + ": expected a list of numbers");
  if (j.size() != size) {
    return InvalidArgument(field + ": " + std::to_string(j.size()) + " values, " + size_of +
                           " has " + std::to_string(size));
  }
  Eigen::VectorXd v(static_cast<int>(size));
  for (size_t i = 0; i < size; ++i) {
    if (!j[i].is_number() || !std::isfinite(j[i].get<double>())) {
      return InvalidArgument(field + "[" + std::to_string(i) + "]: expected a finite number");
    }
    v[static_cast<int>(i)] = j[i].get<double>();
  }
  return v;
}

Result<int> IndexField(const Json& frame, const std::string& field) {
  const auto it = frame.find("index");
  if (it == frame.end() || !it->is_number_integer() || it->get<int64_t>() < 0 ||
      it->get<int64_t>() > std::numeric_limits<int>::max()) {
    return InvalidArgument(field + ".index: missing or not a frame number");
  }
  return static_cast<int>(it->get<int64_t>());
}

// report.json's track.
struct TrackFrame {
  int index = 0;
  Eigen::VectorXd q;
  bool has_contacts = false;
  std::vector<int> contacts;
};
struct Track {
  std::vector<std::string> dof_names;
  std::vector<std::string> joint_names;  // skeleton order: track.joint_names, or from the dofs
  std::vector<TrackFrame> frames;
  bool any_contacts = false;  // some frame has a contacts field
};

Result<Track> ParseTrack(const Json& track) {
  if (!track.is_object()) return InvalidArgument("track: expected an object");
  Track out;
  const auto dofs = track.find("dof_names");
  if (dofs == track.end()) return InvalidArgument("track.dof_names: missing");
  MOCAP_ASSIGN_OR_RETURN(out.dof_names, StringList(*dofs, "track.dof_names"));
  const auto frames = track.find("frames");
  if (frames == track.end() || !frames->is_array()) {
    return InvalidArgument("track.frames: missing or not a list");
  }
  if (const auto joints = track.find("joint_names"); joints != track.end()) {
    MOCAP_ASSIGN_OR_RETURN(out.joint_names, StringList(*joints, "track.joint_names"));
  } else {
    out.joint_names = JointOrderFromDofs(out.dof_names);
  }
  const int num_joints = static_cast<int>(out.joint_names.size());
  for (size_t k = 0; k < frames->size(); ++k) {
    const Json& fj = (*frames)[k];
    const std::string at = "track.frames[" + std::to_string(k) + "]";
    if (!fj.is_object()) return InvalidArgument(at + ": expected an object");
    TrackFrame f;
    MOCAP_ASSIGN_OR_RETURN(f.index, IndexField(fj, at));
    if (!out.frames.empty() && f.index <= out.frames.back().index) {
      return InvalidArgument(at + ".index " + std::to_string(f.index) +
                             " does not follow the previous frame's " +
                             std::to_string(out.frames.back().index));
    }
    const auto q = fj.find("q");
    if (q == fj.end()) return InvalidArgument(at + ".q: missing");
    MOCAP_ASSIGN_OR_RETURN(f.q,
                           NumberVector(*q, out.dof_names.size(), at + ".q", "track.dof_names"));
    if (const auto c = fj.find("contacts"); c != fj.end()) {
      if (!c->is_array()) return InvalidArgument(at + ".contacts: expected a list of joints");
      f.has_contacts = true;
      out.any_contacts = true;
      for (size_t i = 0; i < c->size(); ++i) {
        const Json& v = (*c)[i];
        if (!v.is_number_integer() || v.get<int64_t>() < 0 || v.get<int64_t>() >= num_joints) {
          return InvalidArgument(at + ".contacts[" + std::to_string(i) + "]: " + v.dump() +
                                 " is not a joint index of the skeleton (0.." +
                                 std::to_string(num_joints - 1) + ")");
        }
        f.contacts.push_back(static_cast<int>(v.get<int64_t>()));
      }
    }
    out.frames.push_back(std::move(f));
  }
  return out;
}

// The result's track, if report.json exists and has one.
Result<std::optional<Track>> ReadTrack(const fs::path& result_dir,
                                       std::vector<std::string>* notes) {
  const fs::path path = result_dir / "report.json";
  if (!Exists(path)) {
    notes->push_back(
        "no report.json in the result: joint angles and silhouettes are absent, "
        "foot contacts come from the estimate");
    return std::optional<Track>();
  }
  MOCAP_ASSIGN_OR_RETURN(const Json j, ReadJsonFile(path));
  if (!j.is_object()) return InvalidArgument(path.string() + ": expected a JSON object");
  const auto format = j.find("format");
  if (format == j.end() || !format->is_string() || format->get<std::string>() != kReportFormat) {
    return InvalidArgument(path.string() + ": format: " +
                           (format == j.end() ? std::string("missing") : format->dump()) +
                           ", expected \"" + kReportFormat + "\"");
  }
  const auto track = j.find("track");
  if (track == j.end() || track->is_null()) {
    notes->push_back(
        "report.json has no track: joint angles and silhouettes are absent, foot "
        "contacts come from the estimate");
    return std::optional<Track>();
  }
  Result<Track> parsed = ParseTrack(*track);
  if (!parsed.ok()) return parsed.status().WithContext(path.string());
  return std::optional<Track>(std::move(parsed).value());
}

// truth/poses.json: dof names and the pose of each frame, by index.
struct TruthPoses {
  std::vector<std::string> dof_names;
  std::map<int, Eigen::VectorXd> q;
};

Result<std::optional<TruthPoses>> ReadTruthPoses(const fs::path& truth_dir,
                                                 std::vector<std::string>* notes) {
  const fs::path path = truth_dir / "poses.json";
  if (!Exists(path)) {
    notes->push_back("no poses.json in the truth: joint angles are absent");
    return std::optional<TruthPoses>();
  }
  MOCAP_ASSIGN_OR_RETURN(const Json j, ReadJsonFile(path));
  const std::string where = path.string();
  if (!j.is_object()) return InvalidArgument(where + ": expected a JSON object");
  const auto format = j.find("format");
  if (format == j.end() || !format->is_string() || format->get<std::string>() != kPosesFormat) {
    return InvalidArgument(where + ": format: expected \"" + std::string(kPosesFormat) + "\"");
  }
  TruthPoses out;
  const auto dofs = j.find("dof_names");
  if (dofs == j.end()) return InvalidArgument(where + ": dof_names: missing");
  Result<std::vector<std::string>> names = StringList(*dofs, "dof_names");
  if (!names.ok()) return names.status().WithContext(where);
  out.dof_names = std::move(names).value();
  const auto frames = j.find("frames");
  if (frames == j.end() || !frames->is_array()) {
    return InvalidArgument(where + ": frames: missing or not a list");
  }
  for (size_t k = 0; k < frames->size(); ++k) {
    const Json& fj = (*frames)[k];
    const std::string at = "frames[" + std::to_string(k) + "]";
    if (!fj.is_object()) return InvalidArgument(where + ": " + at + ": expected an object");
    Result<int> index = IndexField(fj, at);
    if (!index.ok()) return index.status().WithContext(where);
    const auto q = fj.find("q");
    if (q == fj.end()) return InvalidArgument(where + ": " + at + ".q: missing");
    Result<Eigen::VectorXd> v = NumberVector(*q, out.dof_names.size(), at + ".q", "dof_names");
    if (!v.ok()) return v.status().WithContext(where);
    out.q[*index] = std::move(v).value();
  }
  return std::optional<TruthPoses>(std::move(out));
}

Result<fs::path> FindTruthDir(const fs::path& truth_dir) {
  std::error_code ec;
  if (!fs::is_directory(truth_dir, ec)) {
    return NotFound("truth folder " + truth_dir.string() + ": not found");
  }
  if (Exists(truth_dir / "truth" / "joints.json")) return truth_dir / "truth";
  if (Exists(truth_dir / "joints.json")) return truth_dir;
  return NotFound("truth folder " + truth_dir.string() + ": holds neither joints.json nor " +
                  "truth/joints.json (give a synthetic capture or its truth/ folder)");
}

int UpAxis(const std::string& up) { return up == "x" ? 0 : up == "y" ? 1 : 2; }

Vec3 Horizontal(Vec3 v, int up) {
  v[up] = 0;
  return v;
}

// Per-frame similarity alignment of `estimate` onto `truth` (both #J by 3); the aligned points.
Points3 AlignSimilarity(const Points3& estimate, const Points3& truth) {
  const Eigen::Matrix3Xd src = estimate.transpose();
  const Eigen::Matrix3Xd dst = truth.transpose();
  const Eigen::Matrix4d t = Eigen::umeyama(src, dst, /*with_scaling=*/true);
  const Eigen::Matrix3Xd moved =
      (t.topLeftCorner<3, 3>() * src).colwise() + t.topRightCorner<3, 1>();
  return moved.transpose();
}

double MeanRowNorm(const Points3& d) { return d.rowwise().norm().mean(); }

void EvaluateJointAngles(const Track& track, const TruthPoses& poses, EvalReport* report) {
  if (track.dof_names != poses.dof_names) {
    report->notes.push_back(
        "joint angles are absent: the result's skeleton (report.json track.dof_names, " +
        std::to_string(track.dof_names.size()) + " entries) is not the truth's (poses.json " +
        "dof_names, " + std::to_string(poses.dof_names.size()) + " entries)");
    return;
  }
  EvalReport::JointAngles angles;
  std::vector<std::string> joints;
  std::vector<int> joint_of;  // per dof: index into joints, -1 for translations
  for (const std::string& d : track.dof_names) {
    if (IsTranslationDof(d)) {
      joint_of.push_back(-1);
      continue;
    }
    const std::string j = JointOfDof(d);
    if (joints.empty() || joints.back() != j) joints.push_back(j);
    joint_of.push_back(static_cast<int>(joints.size()) - 1);
  }
  std::vector<double> sum(joints.size(), 0.0);
  std::vector<int> count(joints.size(), 0);
  double total = 0;
  int total_count = 0;
  for (const TrackFrame& f : track.frames) {
    const auto it = poses.q.find(f.index);
    if (it == poses.q.end()) continue;
    ++angles.frames;
    for (size_t d = 0; d < joint_of.size(); ++d) {
      if (joint_of[d] < 0) continue;
      const int i = static_cast<int>(d);
      const double e = std::abs(std::remainder(f.q[i] - it->second[i], 2 * kPi)) * 180.0 / kPi;
      sum[joint_of[d]] += e;
      ++count[joint_of[d]];
      total += e;
      ++total_count;
    }
  }
  if (angles.frames == 0 || total_count == 0) {
    report->notes.push_back(
        "joint angles are absent: no track frame is in poses.json" +
        std::string(total_count == 0 && angles.frames > 0 ? " with a rotational pose entry" : ""));
    return;
  }
  angles.joints = joints;
  for (size_t j = 0; j < joints.size(); ++j) {
    angles.mean_error_deg.push_back(count[j] > 0 ? sum[j] / count[j] : 0.0);
  }
  angles.mean_error_deg_all = total / total_count;
  report->joint_angles = std::move(angles);
}

// The frames of the track that the truth holds, every iou_frame_step-th of them: the frames the
// posed model is compared on.
std::vector<const TrackFrame*> ModelFrames(const Track& track, const std::set<int>& truth_indices,
                                           int step) {
  std::vector<const TrackFrame*> chosen;
  int k = 0;
  for (const TrackFrame& f : track.frames) {
    if (truth_indices.count(f.index) == 0) continue;
    if (k++ % step == 0) chosen.push_back(&f);
  }
  return chosen;
}

// body.glb, checked against the track's pose entries.
Result<BodyModel> ReadResultBody(const fs::path& body_path, const Track& track) {
  MOCAP_ASSIGN_OR_RETURN(BodyModel body, ReadGltfBody(body_path));
  if (body.skeleton.num_dofs() != static_cast<int>(track.dof_names.size())) {
    return InvalidArgument(
        body_path.string() + ": the skeleton has " + std::to_string(body.skeleton.num_dofs()) +
        " pose entries, report.json's track.dof_names " + std::to_string(track.dof_names.size()));
  }
  return body;
}

Status EvaluateSilhouettes(const fs::path& result_dir, const fs::path& truth_dir,
                           const Track& track, const std::set<int>& truth_indices,
                           const EvalOptions& options, EvalReport* report) {
  const fs::path body_path = result_dir / "body.glb";
  const fs::path intri = truth_dir / "cameras" / "intri.yml";
  const fs::path extri = truth_dir / "cameras" / "extri.yml";
  const fs::path masks_dir = truth_dir / "masks";
  auto absent = [&](const std::string& why) {
    report->notes.push_back("silhouettes are absent: " + why);
    return Status::Ok();
  };
  if (!Exists(body_path)) return absent("no body.glb in the result");
  if (!Exists(intri) || !Exists(extri)) return absent("no cameras/intri.yml, extri.yml in truth");
  if (!Exists(masks_dir)) return absent("no masks/ in the truth");
  const std::vector<const TrackFrame*> chosen =
      ModelFrames(track, truth_indices, options.iou_frame_step);
  if (chosen.empty()) return absent("no frame of the track is in the truth");

  MOCAP_ASSIGN_OR_RETURN(const BodyModel body, ReadResultBody(body_path, track));
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Camera> cameras, ReadEasyMocapCalibration(intri, extri));
  const int nc = static_cast<int>(cameras.size());
  EvalReport::Silhouettes s;
  for (const Camera& c : cameras) s.cameras.push_back(c.name);
  s.mean_iou.assign(nc, 0.0);
  s.min_iou.assign(nc, 1.0);
  SilhouetteTargetOptions target_options;
  target_options.search_scale = 1;  // full resolution only: scoring, not searching
  for (const TrackFrame* f : chosen) {
    std::vector<cv::Mat> masks;
    for (const Camera& c : cameras) {
      const fs::path p = masks_dir / c.name / (FrameName(f->index) + ".png");
      cv::Mat m = cv::imread(p.string(), cv::IMREAD_GRAYSCALE);
      if (m.empty()) return NotFound(p.string() + ": truth mask missing or unreadable");
      masks.push_back(std::move(m));
    }
    MOCAP_ASSIGN_OR_RETURN(const SilhouetteTarget target,
                           SilhouetteTarget::Create(cameras, masks, target_options));
    const SilhouetteScore score = ScoreMesh(target, body.PosedMesh(f->q), ScoreResolution::kFull);
    for (int v = 0; v < nc; ++v) {
      s.mean_iou[v] += score.view_iou[v] / static_cast<double>(chosen.size());
      s.min_iou[v] = std::min(s.min_iou[v], score.view_iou[v]);
    }
    s.frames.push_back(f->index);
  }
  double sum = 0;
  s.min_iou_all = 1.0;
  for (int v = 0; v < nc; ++v) {
    sum += s.mean_iou[v];
    s.min_iou_all = std::min(s.min_iou_all, s.min_iou[v]);
  }
  s.mean_iou_all = nc > 0 ? sum / nc : 0.0;
  report->silhouettes = std::move(s);
  return Status::Ok();
}

Status EvaluateSurface(const fs::path& result_dir, const fs::path& truth_dir, const Track& track,
                       const std::set<int>& truth_indices, int up, const EvalOptions& options,
                       EvalReport* report) {
  const fs::path body_path = result_dir / "body.glb";
  const fs::path meshes_dir = truth_dir / "meshes";
  auto absent = [&](const std::string& why) {
    report->notes.push_back("surface is absent: " + why);
    return Status::Ok();
  };
  if (!Exists(body_path)) return absent("no body.glb in the result");
  if (!Exists(meshes_dir)) return absent("no meshes/ in the truth");
  std::vector<const TrackFrame*> chosen;
  for (const TrackFrame* f : ModelFrames(track, truth_indices, options.iou_frame_step)) {
    if (Exists(meshes_dir / (FrameName(f->index) + ".ply"))) chosen.push_back(f);
  }
  if (chosen.empty()) return absent("the truth has no mesh of the frames compared");
  MOCAP_ASSIGN_OR_RETURN(const BodyModel body, ReadResultBody(body_path, track));
  SurfaceDistanceAccumulator acc;
  EvalReport::Surface s;
  for (const TrackFrame* f : chosen) {
    const fs::path p = meshes_dir / (FrameName(f->index) + ".ply");
    MOCAP_ASSIGN_OR_RETURN(const TriMesh truth, ReadMesh(p));
    const TriMesh posed = body.PosedMesh(f->q);
    const Status added = acc.Add(posed, truth);
    if (!added.ok()) return added.WithContext(p.string());
    s.frames.push_back(f->index);
    s.lowest_point_error_mm += 1000 * (posed.V.col(up).minCoeff() - truth.V.col(up).minCoeff());
  }
  s.lowest_point_error_mm /= static_cast<double>(s.frames.size());
  const SurfaceDistance d = acc.Summary();
  s.mean_mm = 1000 * d.mean;
  s.p95_mm = 1000 * d.p95;
  s.max_mm = 1000 * d.max;
  s.model_to_truth_mean_mm = 1000 * d.a_to_b_mean;
  s.truth_to_model_mean_mm = 1000 * d.b_to_a_mean;
  report->surface = std::move(s);
  return Status::Ok();
}

// Accumulates drift statistics over runs of contact frames of named joints.
class DriftAccumulator {
 public:
  explicit DriftAccumulator(int up) : up_(up) {}
  // Frame `pos` of `joint`, in contact or not; `continues` is false when this frame does not
  // follow the previous one (a gap), which ends every run.
  void Add(const std::string& joint, bool contact, const Vec3& pos, bool continues) {
    Run& r = runs_[joint];
    if (!contact || !continues) r.active = false;
    if (!contact) return;
    ++contact_frames_;
    joints_.insert(joint);
    if (!r.active) {
      r.active = true;
      r.start = pos;
      ++contacts_;
      return;
    }
    const double d = Horizontal(pos - r.start, up_).norm();
    sum_ += d;
    ++count_;
    max_ = std::max(max_, d);
  }

  std::optional<EvalReport::FootSliding> Summary(const std::string& from) const {
    if (contact_frames_ == 0) return std::nullopt;
    EvalReport::FootSliding s;
    s.contacts_from = from;
    s.joints.assign(joints_.begin(), joints_.end());
    s.contacts = contacts_;
    s.contact_frames = contact_frames_;
    s.mean_drift_mm = count_ > 0 ? 1000.0 * sum_ / count_ : 0.0;
    s.max_drift_mm = 1000.0 * max_;
    return s;
  }

 private:
  struct Run {
    bool active = false;
    Vec3 start = Vec3::Zero();
  };
  int up_;
  std::map<std::string, Run> runs_;
  std::set<std::string> joints_;
  int contacts_ = 0, contact_frames_ = 0, count_ = 0;
  double sum_ = 0, max_ = 0;
};

Status EvaluateFootSliding(const JointsFile& result, const std::optional<Track>& track,
                           const EvalOptions& options, EvalReport* report) {
  const int up = UpAxis(result.up);
  DriftAccumulator drift(up);
  std::map<int, int> row_of_index;
  for (size_t k = 0; k < result.frames.size(); ++k) {
    row_of_index[result.frames[k].index] = static_cast<int>(k);
  }
  if (track && track->any_contacts) {
    const std::vector<std::string>& joint_order = track->joint_names;
    std::set<std::string> feet;
    for (const TrackFrame& f : track->frames) {
      for (int c : f.contacts) feet.insert(joint_order[c]);
    }
    for (const std::string& foot : feet) {
      if (result.Find(foot) < 0) {
        return InvalidArgument("report.json: track contacts name joint '" + foot +
                               "', which the result's joints.json does not list");
      }
    }
    int previous_row = -2;
    for (const TrackFrame& f : track->frames) {
      const auto it = row_of_index.find(f.index);
      if (it == row_of_index.end()) {
        previous_row = -2;
        continue;
      }
      const bool continues = it->second == previous_row + 1;
      previous_row = it->second;
      const Points3& p = result.frames[it->second].joints;
      for (const std::string& foot : feet) {
        const bool contact = std::find_if(f.contacts.begin(), f.contacts.end(), [&](int c) {
                               return joint_order[c] == foot;
                             }) != f.contacts.end();
        drift.Add(foot, contact, p.row(result.Find(foot)).transpose(), continues);
      }
    }
    report->foot_sliding = drift.Summary("report");
    if (!report->foot_sliding) report->notes.push_back("foot sliding is absent: no contacts");
    return Status::Ok();
  }
  // Contacts from the estimate: toes low and slow.
  const std::vector<std::string> toes = {"left_toe", "right_toe"};
  const int n = static_cast<int>(result.frames.size());
  for (const std::string& toe : toes) {
    const int j = result.Find(toe);
    for (int k = 0; k < n; ++k) {
      const Vec3 p = result.frames[k].joints.row(j).transpose();
      double speed = 0;
      if (n > 1) {
        const int a = std::max(0, k - 1), b = std::min(n - 1, k + 1);
        const double dt = (result.frames[b].index - result.frames[a].index) / result.fps;
        speed = (result.frames[b].joints.row(j) - result.frames[a].joints.row(j)).norm() / dt;
      }
      const bool contact = p[up] <= options.contact_height && speed <= options.contact_speed;
      drift.Add(toe, contact, p, /*continues=*/true);
    }
  }
  report->notes.push_back(std::string("foot contacts from the estimate (") +
                          (track ? "report.json's track has no contacts" : "no track") +
                          "): toes at most " + FormatNumber(options.contact_height) +
                          " m high moving at most " + FormatNumber(options.contact_speed) + " m/s");
  report->foot_sliding = drift.Summary("estimate");
  if (!report->foot_sliding) report->notes.push_back("foot sliding is absent: no contacts");
  return Status::Ok();
}

Json OptionalNumber(const std::optional<double>& v) { return v ? Json(*v) : Json(nullptr); }

// EvalReport::joint_body_offset_mm and mpjpe_body_offset_removed_mm, from the compared frames'
// estimated and true joints (rows in report->joint_names order, metres).
void BodyFrameOffsets(const std::vector<Points3>& est, const std::vector<Points3>& tru,
                      EvalReport* report) {
  const std::vector<std::string>& names = report->joint_names;
  auto index = [&](const char* n) {
    const auto it = std::find(names.begin(), names.end(), n);
    return it == names.end() ? -1 : static_cast<int>(it - names.begin());
  };
  const int pelvis = index("pelvis"), left = index("left_hip"), right = index("right_hip"),
            neck = index("neck");
  if (pelvis < 0 || left < 0 || right < 0 || neck < 0) {
    report->notes.push_back(
        "body-frame offsets are absent: the joints lack pelvis, left_hip, right_hip or neck");
    return;
  }
  const int nf = static_cast<int>(tru.size());
  const int nj = static_cast<int>(names.size());
  // Rows: the body's right, forward and up axes in the world.
  std::vector<Mat3> axes(nf);
  for (int k = 0; k < nf; ++k) {
    const Points3& t = tru[k];
    Vec3 x = (t.row(right) - t.row(left)).transpose();
    Vec3 z = (t.row(neck) - t.row(pelvis)).transpose();
    if (!(x.norm() > 1e-9)) {
      report->notes.push_back("body-frame offsets are absent: the truth's hips coincide in frame " +
                              std::to_string(report->per_frame[k].index));
      return;
    }
    x.normalize();
    z -= x.dot(z) * x;
    if (!(z.norm() > 1e-9)) {
      report->notes.push_back(
          "body-frame offsets are absent: the truth's trunk lies along its hips in frame " +
          std::to_string(report->per_frame[k].index));
      return;
    }
    z.normalize();
    axes[k].row(0) = x.transpose();
    axes[k].row(1) = z.cross(x).transpose();
    axes[k].row(2) = z.transpose();
  }
  Points3 offset = Points3::Zero(nj, 3);
  for (int k = 0; k < nf; ++k) {
    offset += (est[k] - tru[k]) * axes[k].transpose() / nf;
  }
  double sum = 0;
  for (int k = 0; k < nf; ++k) {
    sum += MeanRowNorm((est[k] - tru[k]) * axes[k].transpose() - offset);
  }
  report->joint_body_offset_mm = 1000.0 * offset;
  report->mpjpe_body_offset_removed_mm = 1000.0 * sum / nf;
}

// EvalReport::stance_sliding, from the compared frames (capture indices `indices`, the result's
// `fps`, the world's `up` axis).
void StanceSliding(const std::vector<Points3>& est, const std::vector<Points3>& tru,
                   const std::vector<int>& indices, double fps, int up, const EvalOptions& options,
                   EvalReport* report) {
  const int nf = static_cast<int>(tru.size());
  // The error's drift from a rest's start is the estimate's drift beyond the truth's.
  DriftAccumulator drift(up);
  for (const char* name : {"left_ankle", "left_toe", "right_ankle", "right_toe"}) {
    const auto it = std::find(report->joint_names.begin(), report->joint_names.end(), name);
    if (it == report->joint_names.end() || nf < 2) continue;
    const int j = static_cast<int>(it - report->joint_names.begin());
    std::vector<double> heights(nf);
    for (int k = 0; k < nf; ++k) heights[k] = tru[k](j, up);
    std::vector<double> sorted = heights;
    const size_t p5 = sorted.size() / 20;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(p5), sorted.end());
    const double low = sorted[p5];
    for (int k = 1; k < nf; ++k) {
      const int gap = indices[k] - indices[k - 1];
      const double speed = (tru[k].row(j) - tru[k - 1].row(j)).norm() * fps / std::max(gap, 1);
      const bool rest = heights[k] <= low + options.stance_band && speed <= options.contact_speed;
      drift.Add(name, rest, (est[k].row(j) - tru[k].row(j)).transpose(), gap == 1);
    }
  }
  report->stance_sliding = drift.Summary("truth");
  if (!report->stance_sliding) {
    report->notes.push_back("stance sliding is absent: the truth's feet never rest");
  }
}

Json PointJson(const Points3& p, int row) { return {p(row, 0), p(row, 1), p(row, 2)}; }

std::string Fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

}  // namespace

Status EvalOptions::Validate() const {
  if (iou_frame_step < 0) {
    return InvalidArgument("eval options: iou_frame_step " + std::to_string(iou_frame_step) +
                           " must be >= 0 (0 = no silhouettes)");
  }
  if (!(off_threshold > 0) || !std::isfinite(off_threshold)) {
    return InvalidArgument("eval options: off_threshold " + FormatNumber(off_threshold) +
                           " m must be positive");
  }
  if (!(contact_height >= 0) || !std::isfinite(contact_height)) {
    return InvalidArgument("eval options: contact_height " + FormatNumber(contact_height) +
                           " m must be >= 0");
  }
  if (!(contact_speed >= 0) || !std::isfinite(contact_speed)) {
    return InvalidArgument("eval options: contact_speed " + FormatNumber(contact_speed) +
                           " m/s must be >= 0");
  }
  if (!(stance_band > 0) || !std::isfinite(stance_band)) {
    return InvalidArgument("eval options: stance_band " + FormatNumber(stance_band) +
                           " m must be positive");
  }
  return Status::Ok();
}

namespace {

// Per vertex: a third of the area of its triangles.
Result<std::vector<double>> VertexAreas(const TriMesh& m, const char* which) {
  if (m.V.rows() == 0 || m.F.rows() == 0) {
    return InvalidArgument(std::string("surface distance: the ") + which + " mesh is empty");
  }
  std::vector<double> w(m.V.rows(), 0.0);
  for (int f = 0; f < m.F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      if (m.F(f, c) < 0 || m.F(f, c) >= m.V.rows()) {
        return InvalidArgument(std::string("surface distance: the ") + which + " mesh's face " +
                               std::to_string(f) + " has vertex index " +
                               std::to_string(m.F(f, c)) + ", expected 0.." +
                               std::to_string(m.V.rows() - 1));
      }
    }
    const Vec3 a = m.V.row(m.F(f, 0)).transpose(), b = m.V.row(m.F(f, 1)).transpose(),
               c = m.V.row(m.F(f, 2)).transpose();
    const double third = (b - a).cross(c - a).norm() / 6.0;
    for (int k = 0; k < 3; ++k) w[m.F(f, k)] += third;
  }
  double total = 0;
  for (double x : w) total += x;
  if (!(total > 0) || !std::isfinite(total)) {
    return InvalidArgument(std::string("surface distance: the ") + which +
                           " mesh has no area (or a non-finite one)");
  }
  for (double& x : w) x /= 2 * total;  // the direction's weights sum to one half
  return w;
}

}  // namespace

Status SurfaceDistanceAccumulator::Add(const TriMesh& a, const TriMesh& b) {
  MOCAP_ASSIGN_OR_RETURN(const std::vector<double> wa, VertexAreas(a, "first"));
  MOCAP_ASSIGN_OR_RETURN(const std::vector<double> wb, VertexAreas(b, "second"));
  MOCAP_ASSIGN_OR_RETURN(const std::unique_ptr<RayCaster> ca,
                         RayCaster::Create(a, MeshMotion::kStatic));
  MOCAP_ASSIGN_OR_RETURN(const std::unique_ptr<RayCaster> cb,
                         RayCaster::Create(b, MeshMotion::kStatic));
  std::vector<std::pair<double, double>> added(wa.size() + wb.size());
  const int na = static_cast<int>(wa.size()), nb = static_cast<int>(wb.size());
#pragma omp parallel for schedule(static)
  for (int i = 0; i < na + nb; ++i) {
    const double d = i < na ? cb->Closest(a.V.row(i).transpose()).distance
                            : ca->Closest(b.V.row(i - na).transpose()).distance;
    added[i] = {d, i < na ? wa[i] : wb[i - na]};
  }
  double ab = 0, ba = 0;
  for (int i = 0; i < na + nb; ++i) (i < na ? ab : ba) += added[i].first * added[i].second;
  a_to_b_ += 2 * ab;  // each direction's weights sum to one half
  b_to_a_ += 2 * ba;
  samples_.insert(samples_.end(), added.begin(), added.end());
  ++pairs_;
  return Status::Ok();
}

SurfaceDistance SurfaceDistanceAccumulator::Summary() const {
  SurfaceDistance s;
  s.pairs = pairs_;
  if (pairs_ == 0) return s;
  s.a_to_b_mean = a_to_b_ / pairs_;
  s.b_to_a_mean = b_to_a_ / pairs_;
  s.mean = 0.5 * (s.a_to_b_mean + s.b_to_a_mean);
  std::vector<std::pair<double, double>> sorted = samples_;
  std::sort(sorted.begin(), sorted.end());
  const double total = pairs_;  // every pair's weights sum to one
  double below = 0;
  s.p95 = sorted.back().first;
  for (const auto& [d, w] : sorted) {
    below += w;
    if (below >= 0.95 * total) {
      s.p95 = d;
      break;
    }
  }
  s.max = sorted.back().first;
  return s;
}

Result<EvalReport> EvaluateResult(const fs::path& result_dir, const fs::path& truth_dir,
                                  const EvalOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  std::error_code ec;
  if (!fs::is_directory(result_dir, ec)) {
    return NotFound("result folder " + result_dir.string() + ": not found");
  }
  EvalReport report;
  report.result_dir = result_dir;
  MOCAP_ASSIGN_OR_RETURN(report.truth_dir, FindTruthDir(truth_dir));
  MOCAP_ASSIGN_OR_RETURN(const JointsFile result, ReadJointsJson(result_dir / "joints.json"));
  MOCAP_ASSIGN_OR_RETURN(const JointsFile truth, ReadJointsJson(report.truth_dir / "joints.json"));
  if (result.up != truth.up) {
    return InvalidArgument((result_dir / "joints.json").string() + ": up '" + result.up +
                           "' differs from the truth's '" + truth.up + "'");
  }

  // Canonical joints, by name, in both.
  std::vector<int> result_col, truth_col;
  for (const std::string& name : CanonicalJointNames()) {
    const int r = result.Find(name), t = truth.Find(name);
    if (r < 0) {
      return NotFound((result_dir / "joints.json").string() + ": joint_names lacks the " +
                      "canonical joint '" + name + "'");
    }
    if (t < 0) {
      return NotFound((report.truth_dir / "joints.json").string() + ": joint_names lacks the " +
                      "canonical joint '" + name + "'");
    }
    report.joint_names.push_back(name);
    result_col.push_back(r);
    truth_col.push_back(t);
  }
  const int nj = static_cast<int>(report.joint_names.size());

  // Frames in both.
  report.result_frames = static_cast<int>(result.frames.size());
  report.truth_frames = static_cast<int>(truth.frames.size());
  std::map<int, int> truth_row;
  std::set<int> truth_indices;
  for (size_t k = 0; k < truth.frames.size(); ++k) {
    truth_row[truth.frames[k].index] = static_cast<int>(k);
    truth_indices.insert(truth.frames[k].index);
  }
  for (const JointsFile::Frame& f : result.frames) report.valid_frames += f.valid ? 1 : 0;
  report.valid_share = report.result_frames > 0
                           ? static_cast<double>(report.valid_frames) / report.result_frames
                           : 0.0;
  std::vector<int> indices;
  std::vector<bool> valid;
  std::vector<Points3> est, tru;
  for (const JointsFile::Frame& f : result.frames) {
    const auto it = truth_row.find(f.index);
    if (it == truth_row.end()) continue;
    Points3 e(nj, 3), t(nj, 3);
    for (int j = 0; j < nj; ++j) {
      e.row(j) = f.joints.row(result_col[j]);
      t.row(j) = truth.frames[it->second].joints.row(truth_col[j]);
    }
    indices.push_back(f.index);
    valid.push_back(f.valid);
    est.push_back(std::move(e));
    tru.push_back(std::move(t));
  }
  report.frames = static_cast<int>(indices.size());
  if (report.frames == 0) {
    return InvalidArgument((result_dir / "joints.json").string() + ": no frame index is also in " +
                           (report.truth_dir / "joints.json").string());
  }
  const int nf = report.frames;

  // Position errors.
  report.off_threshold_mm = 1000.0 * options.off_threshold;
  Points3 offset = Points3::Zero(nj, 3);
  report.joint_mpjpe_mm.assign(nj, 0.0);
  double sum = 0, sum_valid = 0, sum_pa = 0;
  int n_valid = 0;
  report.per_frame.resize(nf);
  for (int k = 0; k < nf; ++k) {
    const Points3 d = est[k] - tru[k];
    const Eigen::VectorXd norms = d.rowwise().norm();
    const double frame_mpjpe = norms.mean();
    EvalReport::Frame& pf = report.per_frame[k];
    pf.index = indices[k];
    pf.valid = valid[k];
    pf.mpjpe_mm = 1000.0 * frame_mpjpe;
    sum += frame_mpjpe;
    if (valid[k]) {
      sum_valid += frame_mpjpe;
      ++n_valid;
      if (frame_mpjpe > options.off_threshold) ++report.valid_frames_off;
    }
    if (report.worst_frame < 0 || 1000.0 * frame_mpjpe > report.worst_frame_mpjpe_mm) {
      report.worst_frame = indices[k];
      report.worst_frame_mpjpe_mm = 1000.0 * frame_mpjpe;
    }
    for (int j = 0; j < nj; ++j) report.joint_mpjpe_mm[j] += 1000.0 * norms[j] / nf;
    offset += d / nf;
    sum_pa += MeanRowNorm(AlignSimilarity(est[k], tru[k]) - tru[k]);
  }
  report.mpjpe_mm = 1000.0 * sum / nf;
  report.mpjpe_valid_mm = n_valid > 0 ? 1000.0 * sum_valid / n_valid : 0.0;
  report.pa_mpjpe_mm = 1000.0 * sum_pa / nf;
  report.joint_offset_mm = 1000.0 * offset;
  double sum_removed = 0;
  for (int k = 0; k < nf; ++k) {
    const double removed = MeanRowNorm(est[k] - tru[k] - offset);
    sum_removed += removed;
    report.per_frame[k].offset_removed_mm = 1000.0 * removed;
  }
  report.mpjpe_offset_removed_mm = 1000.0 * sum_removed / nf;
  BodyFrameOffsets(est, tru, &report);
  StanceSliding(est, tru, indices, result.fps, UpAxis(result.up), options, &report);
  // The worst second: a sliding window of the result's fps in compared frames.
  {
    const int w = std::clamp(static_cast<int>(std::lround(std::min(result.fps, 1e6))), 1, nf);
    double window = 0;
    for (int k = 0; k < nf; ++k) {
      window += report.per_frame[k].mpjpe_mm;
      if (k >= w) window -= report.per_frame[k - w].mpjpe_mm;
      if (k + 1 >= w &&
          (report.worst_second_first < 0 || window / w > report.worst_second_mpjpe_mm)) {
        report.worst_second_first = indices[k + 1 - w];
        report.worst_second_last = indices[k];
        report.worst_second_mpjpe_mm = window / w;
      }
    }
  }

  // Acceleration error over evenly spaced triples.
  double sum_acc = 0;
  int n_acc = 0;
  for (int k = 1; k + 1 < nf; ++k) {
    const int s = indices[k] - indices[k - 1];
    if (indices[k + 1] - indices[k] != s) continue;
    const Points3 acc_e = est[k + 1] - 2 * est[k] + est[k - 1];
    const Points3 acc_t = tru[k + 1] - 2 * tru[k] + tru[k - 1];
    sum_acc += MeanRowNorm(acc_e - acc_t) / (static_cast<double>(s) * s);
    ++n_acc;
  }
  if (n_acc > 0) {
    report.accel_error_mm = 1000.0 * sum_acc / n_acc;
  } else {
    report.notes.push_back("acceleration error is absent: fewer than three evenly spaced frames");
  }

  // What needs report.json.
  MOCAP_ASSIGN_OR_RETURN(const std::optional<Track> track, ReadTrack(result_dir, &report.notes));
  if (track) {
    MOCAP_ASSIGN_OR_RETURN(const std::optional<TruthPoses> poses,
                           ReadTruthPoses(report.truth_dir, &report.notes));
    if (poses) EvaluateJointAngles(*track, *poses, &report);
    if (options.iou_frame_step > 0) {
      MOCAP_RETURN_IF_ERROR(EvaluateSilhouettes(result_dir, report.truth_dir, *track, truth_indices,
                                                options, &report));
    } else {
      report.notes.push_back("silhouettes are absent: skipped (iou_frame_step 0)");
    }
    if (options.iou_frame_step > 0) {
      MOCAP_RETURN_IF_ERROR(EvaluateSurface(result_dir, report.truth_dir, *track, truth_indices,
                                            UpAxis(result.up), options, &report));
    } else {
      report.notes.push_back("surface is absent: skipped (iou_frame_step 0)");
    }
  }
  MOCAP_RETURN_IF_ERROR(EvaluateFootSliding(result, track, options, &report));
  return report;
}

Status WriteEvalJson(const EvalReport& r, const fs::path& path) {
  Json per_joint = Json::object();
  for (size_t j = 0; j < r.joint_names.size(); ++j) {
    per_joint[r.joint_names[j]] = {
        {"mpjpe_mm", r.joint_mpjpe_mm[j]},
        {"mean_offset_mm", PointJson(r.joint_offset_mm, static_cast<int>(j))}};
    if (r.joint_body_offset_mm) {
      per_joint[r.joint_names[j]]["mean_body_offset_mm"] =
          PointJson(*r.joint_body_offset_mm, static_cast<int>(j));
    }
  }
  Json angles = nullptr;
  if (r.joint_angles) {
    Json per = Json::object();
    for (size_t j = 0; j < r.joint_angles->joints.size(); ++j) {
      per[r.joint_angles->joints[j]] = r.joint_angles->mean_error_deg[j];
    }
    angles = {{"frames", r.joint_angles->frames},
              {"mean_error_deg", r.joint_angles->mean_error_deg_all},
              {"per_joint_mean_error_deg", per}};
  }
  Json silhouettes = nullptr;
  if (r.silhouettes) {
    Json per = Json::object();
    for (size_t c = 0; c < r.silhouettes->cameras.size(); ++c) {
      per[r.silhouettes->cameras[c]] = {{"mean_iou", r.silhouettes->mean_iou[c]},
                                        {"min_iou", r.silhouettes->min_iou[c]}};
    }
    silhouettes = {{"frames", r.silhouettes->frames},
                   {"mean_iou", r.silhouettes->mean_iou_all},
                   {"min_iou", r.silhouettes->min_iou_all},
                   {"per_camera", per}};
  }
  Json surface = nullptr;
  if (r.surface) {
    surface = {{"frames", r.surface->frames},
               {"mean_mm", r.surface->mean_mm},
               {"p95_mm", r.surface->p95_mm},
               {"max_mm", r.surface->max_mm},
               {"model_to_truth_mean_mm", r.surface->model_to_truth_mean_mm},
               {"truth_to_model_mean_mm", r.surface->truth_to_model_mean_mm},
               {"lowest_point_error_mm", r.surface->lowest_point_error_mm}};
  }
  Json sliding = nullptr;
  if (r.foot_sliding) {
    sliding = {{"contacts_from", r.foot_sliding->contacts_from},
               {"joints", r.foot_sliding->joints},
               {"contacts", r.foot_sliding->contacts},
               {"contact_frames", r.foot_sliding->contact_frames},
               {"mean_drift_mm", r.foot_sliding->mean_drift_mm},
               {"max_drift_mm", r.foot_sliding->max_drift_mm}};
  }
  Json stance = nullptr;
  if (r.stance_sliding) {
    stance = {{"joints", r.stance_sliding->joints},
              {"runs", r.stance_sliding->contacts},
              {"frames", r.stance_sliding->contact_frames},
              {"mean_drift_mm", r.stance_sliding->mean_drift_mm},
              {"max_drift_mm", r.stance_sliding->max_drift_mm}};
  }
  Json per_frame = Json::array();
  for (const EvalReport::Frame& f : r.per_frame) {
    per_frame.push_back({{"index", f.index},
                         {"valid", f.valid},
                         {"mpjpe_mm", f.mpjpe_mm},
                         {"offset_removed_mm", f.offset_removed_mm}});
  }
  const Json j = {{"format", kEvalFormat},
                  {"result", r.result_dir.string()},
                  {"truth", r.truth_dir.string()},
                  {"frames",
                   {{"result", r.result_frames},
                    {"truth", r.truth_frames},
                    {"compared", r.frames},
                    {"valid", r.valid_frames},
                    {"valid_share", r.valid_share},
                    {"valid_off", r.valid_frames_off},
                    {"off_threshold_mm", r.off_threshold_mm}}},
                  {"joints", r.joint_names},
                  {"mpjpe_mm", r.mpjpe_mm},
                  {"mpjpe_valid_mm", r.mpjpe_valid_mm},
                  {"mpjpe_offset_removed_mm", r.mpjpe_offset_removed_mm},
                  {"mpjpe_body_offset_removed_mm", OptionalNumber(r.mpjpe_body_offset_removed_mm)},
                  {"pa_mpjpe_mm", r.pa_mpjpe_mm},
                  {"worst_frame", {{"index", r.worst_frame}, {"mpjpe_mm", r.worst_frame_mpjpe_mm}}},
                  {"worst_second",
                   {{"first", r.worst_second_first},
                    {"last", r.worst_second_last},
                    {"mpjpe_mm", r.worst_second_mpjpe_mm}}},
                  {"per_frame", per_frame},
                  {"accel_error_mm_per_frame2", OptionalNumber(r.accel_error_mm)},
                  {"per_joint", per_joint},
                  {"joint_angles", angles},
                  {"silhouettes", silhouettes},
                  {"surface", surface},
                  {"foot_sliding", sliding},
                  {"stance_sliding", stance},
                  {"notes", r.notes}};
  return WriteFileAtomically(path, j.dump(1) + "\n");
}

std::string FormatEvalReport(const EvalReport& r) {
  std::ostringstream s;
  auto line = [&](const std::string& label, const std::string& value) {
    s << std::left << std::setw(18) << label << value << "\n";
  };
  line("frames", std::to_string(r.frames) + " compared (result " + std::to_string(r.result_frames) +
                     ", truth " + std::to_string(r.truth_frames) + ")");
  line("valid", std::to_string(r.valid_frames) + " of " + std::to_string(r.result_frames) + " (" +
                    Fixed(100.0 * r.valid_share, 1) + "%), " + std::to_string(r.valid_frames_off) +
                    " valid off by > " + Fixed(r.off_threshold_mm, 0) + " mm");
  line("MPJPE", Fixed(r.mpjpe_mm, 1) + " mm (valid frames " + Fixed(r.mpjpe_valid_mm, 1) + ")");
  line("offset removed", Fixed(r.mpjpe_offset_removed_mm, 1) + " mm");
  line("body offset rm.", r.mpjpe_body_offset_removed_mm
                              ? Fixed(*r.mpjpe_body_offset_removed_mm, 1) + " mm"
                              : std::string("-"));
  line("PA-MPJPE", Fixed(r.pa_mpjpe_mm, 1) + " mm");
  line("worst frame",
       std::to_string(r.worst_frame) + ": " + Fixed(r.worst_frame_mpjpe_mm, 1) + " mm");
  line("worst second", "frames " + std::to_string(r.worst_second_first) + "-" +
                           std::to_string(r.worst_second_last) + ": " +
                           Fixed(r.worst_second_mpjpe_mm, 1) + " mm");
  line("acceleration",
       r.accel_error_mm ? Fixed(*r.accel_error_mm, 2) + " mm/frame^2" : std::string("-"));
  line("joint angles", r.joint_angles
                           ? Fixed(r.joint_angles->mean_error_deg_all, 2) + " deg mean (" +
                                 std::to_string(r.joint_angles->frames) + " frames)"
                           : std::string("-"));
  line("silhouette IoU", r.silhouettes
                             ? "mean " + Fixed(r.silhouettes->mean_iou_all, 3) + ", min " +
                                   Fixed(r.silhouettes->min_iou_all, 3) + " (" +
                                   std::to_string(r.silhouettes->frames.size()) + " frames)"
                             : std::string("-"));
  line("surface", r.surface ? "mean " + Fixed(r.surface->mean_mm, 1) + " mm, p95 " +
                                  Fixed(r.surface->p95_mm, 1) + " mm, max " +
                                  Fixed(r.surface->max_mm, 1) + " mm, lowest point " +
                                  Fixed(r.surface->lowest_point_error_mm, 1) + " mm (" +
                                  std::to_string(r.surface->frames.size()) + " frames)"
                            : std::string("-"));
  line("foot sliding", r.foot_sliding
                           ? "mean " + Fixed(r.foot_sliding->mean_drift_mm, 1) + " mm, max " +
                                 Fixed(r.foot_sliding->max_drift_mm, 1) + " mm over " +
                                 std::to_string(r.foot_sliding->contact_frames) +
                                 " contact frames (" + r.foot_sliding->contacts_from + ")"
                           : std::string("-"));
  line("stance sliding", r.stance_sliding
                             ? "mean " + Fixed(r.stance_sliding->mean_drift_mm, 1) + " mm, max " +
                                   Fixed(r.stance_sliding->max_drift_mm, 1) + " mm over " +
                                   std::to_string(r.stance_sliding->contact_frames) +
                                   " frames of the truth's feet at rest"
                             : std::string("-"));

  std::map<std::string, double> angle_of;
  if (r.joint_angles) {
    for (size_t j = 0; j < r.joint_angles->joints.size(); ++j) {
      angle_of[r.joint_angles->joints[j]] = r.joint_angles->mean_error_deg[j];
    }
  }
  s << "\n"
    << std::left << std::setw(16) << "joint" << std::right << std::setw(10) << "MPJPE mm"
    << std::setw(26) << "mean offset x y z mm" << std::setw(32) << "body offset right fwd up mm"
    << std::setw(11) << "angle deg"
    << "\n";
  for (size_t j = 0; j < r.joint_names.size(); ++j) {
    const int row = static_cast<int>(j);
    const auto a = angle_of.find(r.joint_names[j]);
    s << std::left << std::setw(16) << r.joint_names[j] << std::right << std::setw(10)
      << Fixed(r.joint_mpjpe_mm[j], 1) << std::setw(10) << Fixed(r.joint_offset_mm(row, 0), 1)
      << std::setw(8) << Fixed(r.joint_offset_mm(row, 1), 1) << std::setw(8)
      << Fixed(r.joint_offset_mm(row, 2), 1);
    if (r.joint_body_offset_mm) {
      const Points3& b = *r.joint_body_offset_mm;
      s << std::setw(16) << Fixed(b(row, 0), 1) << std::setw(8) << Fixed(b(row, 1), 1)
        << std::setw(8) << Fixed(b(row, 2), 1);
    } else {
      s << std::setw(32) << "-";
    }
    s << std::setw(11) << (a == angle_of.end() ? std::string("-") : Fixed(a->second, 2)) << "\n";
  }
  if (r.silhouettes) {
    s << "\n"
      << std::left << std::setw(16) << "camera" << std::right << std::setw(10) << "mean IoU"
      << std::setw(10) << "min IoU"
      << "\n";
    for (size_t c = 0; c < r.silhouettes->cameras.size(); ++c) {
      s << std::left << std::setw(16) << r.silhouettes->cameras[c] << std::right << std::setw(10)
        << Fixed(r.silhouettes->mean_iou[c], 3) << std::setw(10)
        << Fixed(r.silhouettes->min_iou[c], 3) << "\n";
    }
  }
  if (!r.notes.empty()) {
    s << "\n";
    for (const std::string& n : r.notes) s << "note: " << n << "\n";
  }
  return s.str();
}

}  // namespace mocap
