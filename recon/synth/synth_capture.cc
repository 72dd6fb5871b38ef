#include "recon/synth/synth_capture.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "model/body_template.h"
#include "model/bvh.h"
#include "model/gltf_io.h"
#include "model/joint_map.h"
#include "model/makehuman.h"
#include "model/mesh_io.h"
#include "model/retarget.h"
#include "recon/camera/calibration_io.h"

namespace mocap {

namespace fs = std::filesystem;
using Json = nlohmann::json;

namespace {

std::string FrameName(int frame) {
  std::ostringstream s;
  s << std::setw(6) << std::setfill('0') << frame;
  return s.str();
}

Status WriteJson(const fs::path& path, const Json& j) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp);
    if (!f) return Internal(path.string() + ": cannot write");
    f << j.dump(1) << "\n";
    if (!f) return Internal(path.string() + ": write failed");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) return Internal(path.string() + ": " + ec.message());
  return Status::Ok();
}

Status MakeDirs(const fs::path& p) {
  std::error_code ec;
  fs::create_directories(p, ec);
  if (ec) return Internal(p.string() + ": cannot create folder: " + ec.message());
  return Status::Ok();
}

struct Subject {
  BodyModel body;
  CanonicalJointMap joint_map;
  std::string kind;
  Json params;
};

bool HasCanonicalNames(const Skeleton& sk) {
  for (const std::string& n : CanonicalJointNames()) {
    if (sk.Find(n) < 0) return false;
  }
  return true;
}

Result<Subject> LoadSubject(const SynthOptions& o) {
  Subject s;
  switch (o.subject) {
    case SynthSubject::kTemplate: {
      MOCAP_ASSIGN_OR_RETURN(s.body, MakeTemplateBody(o.shape));
      s.joint_map = IdentityCanonicalMap(s.body.skeleton);
      s.kind = "template";
      const std::vector<double> v = o.shape.ToVector();
      const std::vector<std::string> names = ShapeParams::Names();
      for (size_t i = 0; i < v.size(); ++i) s.params["shape"][names[i]] = v[i];
      break;
    }
    case SynthSubject::kMakeHuman: {
      MakeHumanOptions mo;
      mo.data_dir = o.makehuman_dir.string();
      for (const std::string& t : o.makehuman_targets) mo.targets.push_back({t, 1.0});
      MOCAP_ASSIGN_OR_RETURN(MakeHumanBody mh, LoadMakeHumanBody(mo));
      s.body = std::move(mh.model);
      MOCAP_ASSIGN_OR_RETURN(s.joint_map, MakeHumanCanonicalMap(s.body.skeleton));
      s.kind = "makehuman";
      s.params["data_dir"] = o.makehuman_dir.string();
      s.params["targets"] = mh.applied_targets;
      break;
    }
    case SynthSubject::kGltf: {
      MOCAP_ASSIGN_OR_RETURN(s.body, ReadGltfBody(o.gltf_path));
      if (!HasCanonicalNames(s.body.skeleton)) {
        return InvalidArgument(o.gltf_path.string() +
                               ": the skeleton does not name the canonical joints (pelvis, spine, "
                               "..., right_toe), so its truth joints cannot be written");
      }
      s.joint_map = IdentityCanonicalMap(s.body.skeleton);
      s.kind = "gltf";
      s.params["file"] = o.gltf_path.string();
      break;
    }
  }
  MOCAP_RETURN_IF_ERROR(s.body.Validate());
  return s;
}

// The canonical procedural motion carried over to a skeleton with other names (the MakeHuman
// rig) through a BVH of the canonical skeleton and retargeting by a name map.
const std::map<std::string, std::string>& MakeHumanToCanonical() {
  static const std::map<std::string, std::string> m = {{"Hips", "pelvis"},
                                                       {"LowerBack", "spine"},
                                                       {"Spine1", "chest"},
                                                       {"Neck", "neck"},
                                                       {"Head", "head"},
                                                       {"LeftShoulder", "left_clavicle"},
                                                       {"LeftArm", "left_shoulder"},
                                                       {"LeftForeArm", "left_elbow"},
                                                       {"LeftHand", "left_wrist"},
                                                       {"LeftUpLeg", "left_hip"},
                                                       {"LeftLeg", "left_knee"},
                                                       {"LeftFoot", "left_ankle"},
                                                       {"LeftToeBase", "left_toe"},
                                                       {"RightShoulder", "right_clavicle"},
                                                       {"RightArm", "right_shoulder"},
                                                       {"RightForeArm", "right_elbow"},
                                                       {"RightHand", "right_wrist"},
                                                       {"RightUpLeg", "right_hip"},
                                                       {"RightLeg", "right_knee"},
                                                       {"RightFoot", "right_ankle"},
                                                       {"RightToeBase", "right_toe"}};
  return m;
}

// NOLINTNEXTLINE(bugprone-exception-escape): the json member's constructor cannot throw here.
struct Motion {
  std::vector<Eigen::VectorXd> poses;
  Json source;
};

Result<Motion> LoadMotion(const SynthOptions& o, const Subject& s) {
  Motion m;
  const Skeleton& sk = s.body.skeleton;
  if (!o.poses.empty()) {
    for (size_t f = 0; f < o.poses.size(); ++f) {
      if (o.poses[f].size() != sk.num_dofs()) {
        return InvalidArgument(
            "synth: pose " + std::to_string(f) + " has " + std::to_string(o.poses[f].size()) +
            " values, the subject's skeleton " + std::to_string(sk.num_dofs()) + " dofs");
      }
      if (!o.poses[f].allFinite()) {
        return InvalidArgument("synth: pose " + std::to_string(f) + " is not finite");
      }
    }
    const size_t n =
        o.num_frames > 0 ? std::min<size_t>(o.num_frames, o.poses.size()) : o.poses.size();
    m.poses.assign(o.poses.begin(), o.poses.begin() + static_cast<std::ptrdiff_t>(n));
    m.source["kind"] = "poses";
    m.source["frames"] = static_cast<int>(n);
    return m;
  }
  if (o.bvh_path.empty()) {
    ProceduralMotionOptions po = o.procedural;
    po.num_frames = o.num_frames > 0 ? o.num_frames : po.num_frames;
    po.fps = o.fps;
    m.source["kind"] = "procedural";
    m.source["frames"] = po.num_frames;
    if (HasCanonicalNames(sk) && sk.num_dofs() == MakeCanonicalSkeleton().num_dofs()) {
      MOCAP_ASSIGN_OR_RETURN(m.poses, MakeProceduralMotion(sk, po));
      return m;
    }
    if (o.subject != SynthSubject::kMakeHuman) {
      return InvalidArgument(
          "synth: the built-in motion needs a subject with the canonical "
          "skeleton; give a BVH file with --bvh");
    }
    const Skeleton canonical = MakeCanonicalSkeleton();
    MOCAP_ASSIGN_OR_RETURN(const std::vector<Eigen::VectorXd> cq,
                           MakeProceduralMotion(canonical, po));
    BvhExportOptions eo;
    MOCAP_ASSIGN_OR_RETURN(const BvhMotion bvh, SkeletonToBvh(canonical, cq, o.fps, eo));
    RetargetOptions ro;
    ro.joint_map = MakeHumanToCanonical();
    ro.joint_map_name = "MakeHuman to canonical joints";
    ro.hips = {"LeftUpLeg", "RightUpLeg"};
    ro.ankles = {"LeftFoot", "RightFoot"};
    MOCAP_ASSIGN_OR_RETURN(RetargetResult r, RetargetBvh(bvh, sk, ro));
    m.poses = std::move(r.poses);
    return m;
  }
  MOCAP_ASSIGN_OR_RETURN(BvhMotion bvh, ReadBvh(o.bvh_path));
  if (bvh.num_frames() == 0) return InvalidArgument(o.bvh_path.string() + ": no frames");
  if (o.first_frame < 0 || o.first_frame >= bvh.num_frames()) {
    return OutOfRange(o.bvh_path.string() + ": first frame " + std::to_string(o.first_frame) +
                      " is outside the file's " + std::to_string(bvh.num_frames()) + " frames");
  }
  // Resample to the capture's frame rate by taking the nearest source frame.
  std::vector<int> picks;
  const double step = 1.0 / (o.fps * bvh.frame_time);
  for (int k = 0;; ++k) {
    const int src = o.first_frame + static_cast<int>(std::lround(k * step));
    if (src >= bvh.num_frames()) break;
    if (o.num_frames > 0 && k >= o.num_frames) break;
    picks.push_back(src);
  }
  Eigen::MatrixXd frames(picks.size(), bvh.frames.cols());
  for (size_t k = 0; k < picks.size(); ++k)
    frames.row(static_cast<int>(k)) = bvh.frames.row(picks[k]);
  bvh.frames = frames;
  bvh.frame_time = 1.0 / o.fps;
  // Without a map file the map is automatic: the built-in map of the file's naming for a
  // canonical skeleton, identical names otherwise (the MakeHuman rig is named like CMU's files).
  RetargetOptions ro;
  if (!o.joint_map_path.empty()) {
    MOCAP_ASSIGN_OR_RETURN(ro.joint_map, ReadJointMapJson(o.joint_map_path));
    ro.joint_map_name = o.joint_map_path.string();
  } else if (o.subject == SynthSubject::kMakeHuman) {
    // The MakeHuman rig is named like the MotionBuilder conversions (12_03). Files of another
    // built-in naming (3dsMax: 131_01, DAZ: 02_02) are mapped through the canonical joints:
    // MakeHuman joint -> canonical joint -> the naming's joint.
    const BvhNaming naming = DetectBvhNaming(bvh);
    if (naming != BvhNaming::kMotionBuilder && naming != BvhNaming::kUnknown) {
      const BvhJointMap to_source = BuiltInJointMap(naming);
      for (const auto& [mh, canonical] : MakeHumanToCanonical()) {
        const auto it = to_source.find(canonical);
        if (it != to_source.end()) ro.joint_map[mh] = it->second;
      }
      // Where the naming has no toe joint (DAZ), its toe tip instead: with nothing mapped below
      // the ankle, nothing turns the foot about the vertical, and it pointed anywhere.
      for (const auto& [site, side] :
           {std::pair<const char*, const char*>{"LeftToeBase_tail", "left_"},
            {"RightToeBase_tail", "right_"}}) {
        const auto tip = to_source.find(std::string(side) + "toe_tip");
        if (to_source.count(std::string(side) + "toe") == 0 && tip != to_source.end() &&
            s.body.skeleton.FindSite(site) >= 0) {
          ro.joint_map[site] = tip->second;
        }
      }
      ro.joint_map_name = std::string("MakeHuman to ") + BvhNamingName(naming) + " joints";
      ro.hips = {"LeftUpLeg", "RightUpLeg"};
      ro.ankles = {"LeftFoot", "RightFoot"};
    }
  }
  MOCAP_ASSIGN_OR_RETURN(RetargetResult r, RetargetBvh(bvh, sk, ro));
  m.poses = std::move(r.poses);
  // Retargeting puts the mapped joints on the floor; a body's skin may reach lower than its
  // joints do (the MakeHuman heels). Put the surface itself on the floor: the lowest skin point,
  // median over the clip (a foot is down in most frames of a capture), at z = 0.
  std::vector<double> lowest;
  for (const Eigen::VectorXd& q : m.poses) {
    lowest.push_back(s.body.PosedVertices(q).col(2).minCoeff());
  }
  std::nth_element(lowest.begin(), lowest.begin() + lowest.size() / 2, lowest.end());
  const double lift = -lowest[lowest.size() / 2];
  for (Eigen::VectorXd& q : m.poses) q[2] += lift;
  m.source["floor_lift_m"] = lift;
  if (o.centre_path && !m.poses.empty()) {
    // The root's first two dofs are its world x and y (the skeleton's free root).
    Eigen::Vector2d lo = m.poses[0].head<2>(), hi = lo;
    for (const Eigen::VectorXd& q : m.poses) {
      lo = lo.cwiseMin(q.head<2>());
      hi = hi.cwiseMax(q.head<2>());
    }
    const Eigen::Vector2d shift = -(lo + hi) / 2;
    for (Eigen::VectorXd& q : m.poses) q.head<2>() += shift;
    m.source["path_shift_m"] = {shift.x(), shift.y()};
  }
  m.source["kind"] = "bvh";
  m.source["file"] = o.bvh_path.string();
  m.source["source_frames"] = picks;
  double residual = 0;
  for (double e : r.residual) residual += e / std::max<size_t>(1, r.residual.size());
  m.source["mean_retarget_residual_m"] = residual;
  m.source["scale_m_per_unit"] = r.scale;
  return m;
}

cv::Mat DepthToMillimetres(const cv::Mat& depth) {
  cv::Mat mm;
  depth.convertTo(mm, CV_16UC1, 1000.0);
  return mm;
}

}  // namespace

void SynthOptions::EnableRealism() {
  image_noise = 3.0;
  lighting_change = 0.12;
  render.shadows = true;
  mask_noise.boundary_jitter = 1.5;
  mask_noise.speckle = 2e-4;
  mask_noise.holes = 2;
  calibration_rotation_error = 0.1;
  calibration_translation_error = 0.003;
}

Status SynthOptions::Validate() const {
  if (out_dir.empty()) return InvalidArgument("synth: an output folder is required (--out)");
  MOCAP_RETURN_IF_ERROR(shape.Validate().WithContext("synth"));
  if (subject == SynthSubject::kGltf && gltf_path.empty()) {
    return InvalidArgument("synth: a glTF subject needs a file (--gltf)");
  }
  if (subject == SynthSubject::kMakeHuman && makehuman_dir.empty()) {
    return InvalidArgument("synth: a MakeHuman subject needs its data folder (--makehuman-dir)");
  }
  if (!poses.empty() && !bvh_path.empty()) {
    return InvalidArgument("synth: give the motion as a BVH file or as poses, not both");
  }
  if (first_frame < 0) return InvalidArgument("synth: first_frame must be >= 0");
  if (truth_mesh_step < 1) {
    return InvalidArgument("synth: truth_mesh_step " + std::to_string(truth_mesh_step) +
                           " must be >= 1");
  }
  if (num_frames < 0) return InvalidArgument("synth: num_frames must be >= 0");
  if (!(fps > 0 && fps <= 1000)) return InvalidArgument("synth: fps must be in (0, 1000]");
  MOCAP_RETURN_IF_ERROR(rig.Validate().WithContext("synth"));
  MOCAP_RETURN_IF_ERROR(render.Validate().WithContext("synth"));
  if (!(image_noise >= 0 && image_noise <= 100)) {
    return InvalidArgument("synth: image_noise must be in [0, 100] grey levels");
  }
  if (!(lighting_change >= 0 && lighting_change < 1)) {
    return InvalidArgument("synth: lighting_change must be in [0, 1)");
  }
  if (!(mask_noise.boundary_jitter >= 0) || !(mask_noise.speckle >= 0 && mask_noise.speckle < 1) ||
      mask_noise.holes < 0 || !(mask_noise.hole_radius > 0)) {
    return InvalidArgument("synth: mask noise: jitter >= 0, speckle in [0, 1), holes >= 0");
  }
  if (!(calibration_rotation_error >= 0) || !(calibration_translation_error >= 0)) {
    return InvalidArgument("synth: calibration errors must be >= 0");
  }
  if (image_format != "jpg" && image_format != "png") {
    return InvalidArgument("synth: image_format must be jpg or png, got '" + image_format + "'");
  }
  if (jpeg_quality < 1 || jpeg_quality > 100) {
    return InvalidArgument("synth: jpeg_quality must be in [1, 100]");
  }
  return Status::Ok();
}

Result<SynthSummary> WriteSyntheticCapture(const SynthOptions& o, const Progress& progress) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(o.Validate());
  progress.Report("synth", 0.0, "loading the subject");
  MOCAP_ASSIGN_OR_RETURN(const Subject subject, LoadSubject(o));
  progress.Report("synth", 0.0, "preparing the motion");
  MOCAP_ASSIGN_OR_RETURN(const Motion motion, LoadMotion(o, subject));
  const int num_frames = static_cast<int>(motion.poses.size());
  if (num_frames == 0) return InvalidArgument("synth: the motion has no frames");

  const std::vector<Camera> cameras = MakeRingRig(o.rig);
  std::vector<Camera> written = cameras;
  if (o.calibration_rotation_error > 0 || o.calibration_translation_error > 0) {
    for (size_t c = 0; c < cameras.size(); ++c) {
      written[c] =
          PerturbCamera(cameras[c], o.calibration_rotation_error * kPi / 180.0,
                        o.calibration_translation_error, o.seed * 7919u + static_cast<uint32_t>(c));
    }
  }
  const fs::path& out = o.out_dir;
  const fs::path truth = out / "truth";
  MOCAP_RETURN_IF_ERROR(MakeDirs(truth / "cameras"));
  MOCAP_RETURN_IF_ERROR(MakeDirs(out / "background"));
  if (o.write_truth_meshes) MOCAP_RETURN_IF_ERROR(MakeDirs(truth / "meshes"));
  for (const Camera& c : cameras) {
    MOCAP_RETURN_IF_ERROR(MakeDirs(out / "images" / c.name));
    MOCAP_RETURN_IF_ERROR(MakeDirs(truth / "masks" / c.name));
    if (o.write_masks) MOCAP_RETURN_IF_ERROR(MakeDirs(out / "masks" / c.name));
    if (o.render.render_depth) MOCAP_RETURN_IF_ERROR(MakeDirs(truth / "depth" / c.name));
    if (o.render.render_labels) MOCAP_RETURN_IF_ERROR(MakeDirs(truth / "labels" / c.name));
  }
  MOCAP_RETURN_IF_ERROR(WriteEasyMocapCalibration(written, out / "intri.yml", out / "extri.yml"));
  MOCAP_RETURN_IF_ERROR(WriteEasyMocapCalibration(cameras, truth / "cameras" / "intri.yml",
                                                  truth / "cameras" / "extri.yml"));

  progress.Report("synth", 0.0, "rendering the background plates");
  MOCAP_ASSIGN_OR_RETURN(
      std::unique_ptr<SceneRenderer> renderer,
      SceneRenderer::Create(cameras, subject.body.rest_mesh, subject.body.part_labels, o.render));
  for (size_t c = 0; c < cameras.size(); ++c) {
    const fs::path p = out / "background" / (cameras[c].name + ".png");
    if (!cv::imwrite(p.string(), renderer->Plate(static_cast<int>(c)))) {
      return Internal(p.string() + ": cannot write");
    }
  }

  const std::string ext = "." + o.image_format;
  const std::vector<int> image_params =
      o.image_format == "jpg" ? std::vector<int>{cv::IMWRITE_JPEG_QUALITY, o.jpeg_quality}
                              : std::vector<int>{cv::IMWRITE_PNG_COMPRESSION, 1};
  Json joints_json = {
      {"format", "mocap.joints/1"},           {"units", "m"},           {"up", "z"}, {"fps", o.fps},
      {"joint_names", CanonicalJointNames()}, {"frames", Json::array()}};
  Json poses_json = {{"format", "mocap.poses/1"},
                     {"fps", o.fps},
                     {"dof_names", subject.body.skeleton.DofNames()},
                     {"frames", Json::array()}};
  double render_seconds = 0;
  std::vector<RenderedView> views;
  for (int f = 0; f < num_frames; ++f) {
    if (progress.Cancelled()) return Cancelled("synth: cancelled at frame " + std::to_string(f));
    const Eigen::VectorXd& q = motion.poses[f];
    const KinematicState state = ForwardKinematics(subject.body.skeleton, q);
    const Points3 V = Skin(subject.body.skinning, subject.body.rest_mesh.V, subject.body.weights,
                           SkinningTransforms(subject.body.skeleton, state));
    const double t = f / o.fps;
    const double gain = 1.0 + o.lighting_change * std::sin(2 * kPi * t / 4.0 + 0.3);
    const auto r0 = Clock::now();
    MOCAP_RETURN_IF_ERROR(renderer->Render(V, gain, &views));
    render_seconds += std::chrono::duration<double>(Clock::now() - r0).count();

    const std::string name = FrameName(f);
    std::vector<std::string> errors(cameras.size());
#pragma omp parallel for schedule(dynamic, 1)
    for (int c = 0; c < static_cast<int>(cameras.size()); ++c) {
      RenderedView& view = views[c];
      const uint32_t seed = o.seed * 1000003u + static_cast<uint32_t>(f) * 131u + c;
      AddImageNoise(&view.colour, o.image_noise, seed);
      const std::string cam = cameras[c].name;
      auto write = [&](const fs::path& p, const cv::Mat& img, const std::vector<int>& params) {
        if (!cv::imwrite(p.string(), img, params)) errors[c] = p.string() + ": cannot write";
      };
      write(out / "images" / cam / (name + ext), view.colour, image_params);
      write(truth / "masks" / cam / (name + ".png"), view.mask, {cv::IMWRITE_PNG_COMPRESSION, 1});
      if (o.write_masks) {
        cv::Mat noisy = AddMaskNoise(view.mask, o.mask_noise, seed ^ 0x5bd1e995u);
        if (o.corrupt_one_mask && c == f % static_cast<int>(cameras.size())) {
          noisy = CorruptMask(noisy);
        }
        write(out / "masks" / cam / (name + ".png"), noisy, {cv::IMWRITE_PNG_COMPRESSION, 1});
      }
      if (o.render.render_depth) {
        write(truth / "depth" / cam / (name + ".png"), DepthToMillimetres(view.depth), {});
      }
      if (o.render.render_labels) write(truth / "labels" / cam / (name + ".png"), view.labels, {});
    }
    for (const std::string& e : errors) {
      if (!e.empty()) return Internal(e);
    }
    if (o.write_truth_meshes && f % o.truth_mesh_step == 0) {
      MOCAP_RETURN_IF_ERROR(
          WriteMesh(TriMesh{V, subject.body.rest_mesh.F}, truth / "meshes" / (name + ".ply")));
    }
    const Points3 J = CanonicalJointPositions(subject.joint_map, subject.body.skeleton, state);
    Json jf = {{"index", f}, {"valid", true}, {"joints", Json::array()}};
    for (int j = 0; j < J.rows(); ++j) jf["joints"].push_back({J(j, 0), J(j, 1), J(j, 2)});
    joints_json["frames"].push_back(jf);
    poses_json["frames"].push_back(
        {{"index", f}, {"q", std::vector<double>(q.data(), q.data() + q.size())}});
    progress.Report("synth", static_cast<double>(f + 1) / num_frames,
                    "frame " + std::to_string(f + 1) + "/" + std::to_string(num_frames));
  }
  MOCAP_RETURN_IF_ERROR(WriteJson(truth / "joints.json", joints_json));
  MOCAP_RETURN_IF_ERROR(WriteJson(truth / "poses.json", poses_json));
  if (o.write_truth_meshes) {
    MOCAP_RETURN_IF_ERROR(WriteMesh(subject.body.rest_mesh, truth / "rest_mesh.ply"));
  }
  Json cams = Json::array();
  for (const Camera& c : cameras) cams.push_back(c.name);
  Json subject_json = {{"format", "mocap.synth_subject/1"},
                       {"subject", subject.kind},
                       {"parameters", subject.params},
                       {"num_vertices", subject.body.rest_mesh.num_vertices()},
                       {"num_faces", subject.body.rest_mesh.num_faces()},
                       {"joints", subject.body.skeleton.num_joints()},
                       {"motion", motion.source},
                       {"cameras", cams},
                       {"image_noise", o.image_noise},
                       {"lighting_change", o.lighting_change},
                       {"shadows", o.render.shadows},
                       {"mask_noise",
                        {{"boundary_jitter_px", o.mask_noise.boundary_jitter},
                         {"speckle", o.mask_noise.speckle},
                         {"holes", o.mask_noise.holes}}},
                       {"corrupt_one_mask", o.corrupt_one_mask},
                       // Frames with a truth/meshes/ surface: index % step == 0; 0: none.
                       {"truth_mesh_step", o.write_truth_meshes ? o.truth_mesh_step : 0},
                       {"calibration_error",
                        {{"rotation_deg", o.calibration_rotation_error},
                         {"translation_m", o.calibration_translation_error}}},
                       {"seed", o.seed}};
  MOCAP_RETURN_IF_ERROR(WriteJson(truth / "subject.json", subject_json));
  Json capture = {{"format", "mocap.capture/1"},
                  {"fps", o.fps},
                  {"up", "z"},
                  {"floor", {0.0, 0.0, 1.0, 0.0}},
                  {"frame_range", {0, num_frames}},
                  {"image_format", o.image_format},
                  {"notes", "synthetic capture rendered by mocap synth; truth in truth/"}};
  MOCAP_RETURN_IF_ERROR(WriteJson(out / "capture.json", capture));

  SynthSummary s;
  s.num_frames = num_frames;
  s.num_cameras = static_cast<int>(cameras.size());
  s.num_vertices = subject.body.rest_mesh.num_vertices();
  s.subject = subject.kind;
  s.render_seconds = render_seconds;
  s.total_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return s;
}

}  // namespace mocap
