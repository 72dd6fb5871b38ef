#include "recon/pipeline/pipeline.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>

#include "model/gltf_io.h"
#include "recon/export/atomic_file.h"
#include "recon/export/motion_export.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

std::string FrameName(int frame) {
  std::string s = std::to_string(frame);
  return std::string(s.size() < 6 ? 6 - s.size() : 0, '0') + s;
}

// The fit of a previous run in out_dir: body.glb and the fitted frames' poses from fit.json.
Result<FitStageReport> ReadFit(const fs::path& out_dir) {
  FitStageReport report;
  MOCAP_ASSIGN_OR_RETURN(report.body, ReadGltfBody(out_dir / "body.glb"));
  const fs::path path = out_dir / "fit.json";
  std::ifstream in(path);
  if (!in) return NotFound(path.string() + ": cannot open");
  json j;
  try {
    j = json::parse(in);
    report.stature = j.value("stature_m", 0.0);
    report.stature_estimate = j.value("stature_estimate_m", 0.0);
    for (const json& f : j.at("frames")) {
      FitFrameReport fr;
      fr.frame = f.at("frame").get<int>();
      const std::vector<double> q = f.at("pose").get<std::vector<double>>();
      fr.q = Eigen::Map<const Eigen::VectorXd>(q.data(), static_cast<Eigen::Index>(q.size()));
      // The agreement of the pose (0 where an older fit.json has none: unknown).
      if (f.contains("silhouette")) fr.score.mean_iou = f["silhouette"].value("mean_iou", 0.0);
      if (fr.q.size() != report.body.skeleton.num_dofs()) {
        return DataLoss(path.string() + ": frames[].pose of frame " + std::to_string(fr.frame) +
                        " has " + std::to_string(fr.q.size()) + " entries, body.glb's skeleton " +
                        std::to_string(report.body.skeleton.num_dofs()) + " dofs");
      }
      report.frames.push_back(std::move(fr));
    }
  } catch (const json::exception& e) {
    return DataLoss(path.string() + ": " + e.what());
  }
  if (report.frames.empty()) return DataLoss(path.string() + ": no fitted frames");
  return report;
}

json TrackJson(const TrackStageReport& t, const BodyModel& body) {
  json frames = json::array();
  for (const TrackFrameReport& f : t.frames) {
    frames.push_back({{"index", f.frame},
                      {"valid", f.valid},
                      {"key_frame", f.key_frame},
                      {"drift_window", f.drift_window},
                      {"drift_ramp", f.drift_ramp},
                      {"rescued", f.rescued},
                      {"limbs_searched", f.limbs_searched},
                      {"limbs_moved", f.limbs_moved},
                      {"limb_search_iou", f.limbs_searched ? json{{"recent", f.limb_recent_iou},
                                                                  {"before", f.limb_before_iou},
                                                                  {"found", f.limb_found_iou}}
                                                           : json()},
                      {"reinitialised", f.reinitialised},
                      {"tracked_cost", f.tracked_cost},
                      {"key_cost", f.key_cost},
                      {"key_replaced", f.key_replaced},
                      {"q", std::vector<double>(f.q.data(), f.q.data() + f.q.size())},
                      {"view_iou", f.view_iou},
                      {"mean_iou", f.mean_iou},
                      {"contacts", f.contacts},
                      {"held_off_floor", f.held_off_floor},
                      {"image_motion_constraints", f.image_motion_constraints},
                      {"mask_parts_dropped", f.mask_parts_dropped},
                      {"residuals_m",
                       {{"model_to_hull_rms", f.model_to_hull_rms},
                        {"hull_to_model_rms", f.hull_to_model_rms},
                        {"silhouette_rms", f.silhouette_rms}}},
                      {"timings_s",
                       {{"masks", f.seconds_masks},
                        {"hull", f.seconds_hull},
                        {"track", f.seconds_track},
                        {"wall", f.seconds_wall}}}});
  }
  std::vector<std::string> joint_names;
  for (const Joint& j : body.skeleton.joints()) joint_names.push_back(j.name);
  return {{"cameras", t.cameras},
          {"dof_names", body.skeleton.DofNames()},
          {"joint_names", joint_names},
          {"floor", {t.floor[0], t.floor[1], t.floor[2], t.floor[3]}},
          {"lost_below_iou", t.lost_below_iou},
          {"valid_frames", t.valid_frames},
          {"key_frames", t.key_frames},
          {"timings_s",
           {{"total", t.seconds},
            {"masks", t.seconds_masks},
            {"hulls", t.seconds_hulls},
            {"track", t.seconds_track}}},
          {"frames", frames}};
}

}  // namespace

const char* PipelineKindName(PipelineKind kind) {
  switch (kind) {
    case PipelineKind::kHulls:
      return "hulls";
    case PipelineKind::kBodyModel:
      return "body";
    case PipelineKind::kMotion:
      return "motion";
  }
  return "?";
}

Result<PipelineKind> ParsePipelineKind(const std::string& name) {
  for (PipelineKind k : {PipelineKind::kHulls, PipelineKind::kBodyModel, PipelineKind::kMotion}) {
    if (name == PipelineKindName(k)) return k;
  }
  return InvalidArgument("kind '" + name + "': expected hulls, body or motion");
}

Status PipelineOptions::Validate() const {
  if (capture_dir.empty()) return InvalidArgument("pipeline: no capture folder given");
  if (out_dir.empty()) return InvalidArgument("pipeline: no result folder given");
  MOCAP_RETURN_IF_ERROR(capture.Validate().WithContext("pipeline: capture"));
  switch (kind) {
    case PipelineKind::kHulls:
      return hulls.Validate();
    case PipelineKind::kBodyModel:
      return fit.Validate();
    case PipelineKind::kMotion:
      MOCAP_RETURN_IF_ERROR(fit.Validate());
      return track.Validate();
  }
  return Status::Ok();
}

Result<PipelineReport> RunPipeline(const PipelineOptions& options, const Progress& progress) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  PipelineReport report;
  report.kind = options.kind;
  progress.Report("load", 0.0, options.capture_dir.string());
  MOCAP_ASSIGN_OR_RETURN(const Capture capture,
                         Capture::Open(options.capture_dir, options.capture));
  report.frames = capture.num_frames();
  report.warnings = capture.warnings();
  progress.Report("load", 1.0,
                  std::to_string(capture.num_cameras()) + " cameras, " +
                      std::to_string(capture.num_frames()) + " frames");
  const fs::path& out = options.out_dir;
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return Internal(out.string() + ": cannot create the result folder: " + ec.message());

  if (options.kind == PipelineKind::kHulls) {
    MOCAP_ASSIGN_OR_RETURN(const HullStageReport hulls,
                           WriteHulls(capture, options.hulls, out, progress));
    report.stages_run = {"hulls"};
    if (options.hulls.write_meshes) {
      for (const HullFrameReport& f : hulls.frames) {
        report.artifacts.push_back("hulls/" + FrameName(f.frame) + ".ply");
      }
    }
    report.artifacts.push_back("report.json");
    report.seconds = Seconds(t0);
    return report;
  }

  json j = {{"format", "mocap.report/1"},
            {"kind", PipelineKindName(options.kind)},
            {"capture", capture.dir().string()},
            {"cameras", capture.camera_names()},
            {"fps", capture.fps()},
            {"frames", capture.frame_indices()},
            {"warnings", report.warnings}};
  json timings = json::object();

  // Fit and personalise (or the finished fit of an earlier run).
  FitStageReport fit;
  const auto fit_start = Clock::now();
  bool resumed = false;
  if (options.resume && fs::is_regular_file(out / "body.glb") &&
      fs::is_regular_file(out / "fit.json")) {
    auto previous = ReadFit(out);
    if (previous.ok()) {
      fit = std::move(previous).value();
      resumed = true;
      report.stages_resumed.push_back("fit");
      progress.Report("fit", 1.0, "resumed from " + (out / "fit.json").string());
    } else {
      j["warnings"].push_back("the earlier fit could not be reused (" +
                              previous.status().message() + "); fitted again");
    }
  }
  if (!resumed) {
    MOCAP_ASSIGN_OR_RETURN(fit, RunFit(capture, options.fit, out, progress));
    report.stages_run.push_back("fit");
  }
  timings["fit"] = Seconds(fit_start);
  if (const std::string w = PoorMaskAgreementWarning(capture, options.fit.masks_from, fit);
      !w.empty()) {
    j["warnings"].push_back(w);
  }
  for (const char* f : {"body.glb", "body.obj", "fit.json"}) report.artifacts.push_back(f);
  {
    std::vector<int> frames;
    for (const FitFrameReport& f : fit.frames) frames.push_back(f.frame);
    j["fit"] = {{"frames_used", frames},
                {"stature_m", fit.stature},
                {"stature_estimate_m", fit.stature_estimate},
                {"resumed", resumed}};
  }

  if (options.kind == PipelineKind::kMotion) {
    if (progress.Cancelled()) return Cancelled("pipeline: cancelled after the fit");
    std::vector<std::pair<int, Eigen::VectorXd>> initial;
    for (const FitFrameReport& f : fit.frames) initial.emplace_back(f.frame, f.q);
    TrackStageOptions track_options = options.track;
    track_options.fit_iou = MedianFitIou(fit);
    if (options.write_hulls) track_options.write_hulls_to = out / "hulls";
    const auto track_start = Clock::now();
    MOCAP_ASSIGN_OR_RETURN(const TrackStageReport track,
                           RunTrack(capture, fit.body, initial, track_options, progress));
    report.stages_run.push_back("track");
    timings["track"] = Seconds(track_start);
    report.valid_frames = track.valid_frames;
    report.lost_below_iou = track.lost_below_iou;
    if (options.write_hulls) {
      for (const TrackFrameReport& f : track.frames) {
        report.artifacts.push_back("hulls/" + FrameName(f.frame) + ".ply");
      }
    }

    const auto export_start = Clock::now();
    progress.Report("export", 0.0, "joints.json, motion.bvh, motion.glb");
    std::vector<MotionFrame> motion;
    for (const TrackFrameReport& f : track.frames) motion.push_back({f.frame, f.valid, f.q});
    MOCAP_RETURN_IF_ERROR(WriteJointsJson(fit.body, motion, capture.fps(), out / "joints.json"));
    MOCAP_RETURN_IF_ERROR(WriteMotionBvh(fit.body, motion, capture.fps(), out / "motion.bvh"));
    MOCAP_RETURN_IF_ERROR(WriteMotionGlb(fit.body, motion, capture.fps(), out / "motion.glb"));
    report.stages_run.push_back("export");
    for (const char* f : {"joints.json", "motion.bvh", "motion.glb"}) {
      report.artifacts.push_back(f);
    }
    timings["export"] = Seconds(export_start);
    progress.Report("export", 1.0, "done");
    j["track"] = TrackJson(track, fit.body);
    const int n = static_cast<int>(track.frames.size());
    if (track.valid_frames < n) {
      j["warnings"].push_back(std::to_string(n - track.valid_frames) + " of " + std::to_string(n) +
                              " frames lost (valid: false)");
    }
  }
  report.seconds = Seconds(t0);
  timings["total"] = report.seconds;
  j["timings_s"] = timings;
  j["stages_run"] = report.stages_run;
  j["stages_resumed"] = report.stages_resumed;
  report.artifacts.push_back("report.json");
  j["artifacts"] = report.artifacts;
  report.warnings = j["warnings"].get<std::vector<std::string>>();
  MOCAP_RETURN_IF_ERROR(WriteFileAtomically(out / "report.json", j.dump(1) + "\n"));
  return report;
}

}  // namespace mocap
