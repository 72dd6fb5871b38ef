#include "recon/fit/fit_stage.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>
#include <utility>

#include <Eigen/Eigenvalues>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "model/body_template.h"
#include "model/gltf_io.h"
#include "model/kinematics.h"
#include "model/mesh_io.h"
#include "model/shape_deform.h"
#include "recon/fit/overlay.h"
#include "recon/raycast/ray_caster.h"

namespace mocap {
namespace {

// A volume in litres for messages: 0.1 L steps from 1 L up, 0.001 L below.
std::string Litres(double cubic_metres) {
  const double l = cubic_metres * 1000;
  char text[64];
  std::snprintf(text, sizeof text, std::abs(l) >= 1 ? "%.1f" : "%.3f", l);
  return text;
}

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using json = nlohmann::json;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One candidate frame: masks, hull and what the selection looks at.
struct CandidateFrame {
  int k = 0;      // capture position
  int frame = 0;  // capture frame number
  std::vector<cv::Mat> masks;
  HullResult hull;
  std::unique_ptr<RayCaster> caster;
  std::unique_ptr<SilhouetteTarget> target;
  Eigen::VectorXd descriptor;
  double height = 0;
  bool usable = false;
  std::string why_not;
};

// The top of the body above the floor plane (m).
double HeightAboveFloor(const TriMesh& mesh, const Eigen::Vector4d& floor) {
  double top = -std::numeric_limits<double>::infinity();
  for (int i = 0; i < mesh.V.rows(); ++i) {
    top = std::max(top, floor.head<3>().dot(mesh.V.row(i).transpose()) + floor[3]);
  }
  return top;
}

// A heading-invariant description of the hull's shape: its height, volume, and in each of
// kHeightBins slices from the floor to the top the 90th percentile of the vertices' horizontal
// distance from the hull's vertical axis (arms out, a leg raised, a crouch change it).
constexpr int kHeightBins = 10;

Eigen::VectorXd HullDescriptor(const TriMesh& mesh, const Eigen::Vector4d& floor, double height,
                               double volume) {
  const Vec3 up = floor.head<3>();
  const Vec3 mean = mesh.V.colwise().mean().transpose();
  std::vector<std::vector<double>> radii(kHeightBins);
  for (int i = 0; i < mesh.V.rows(); ++i) {
    const Vec3 p = mesh.V.row(i).transpose();
    const double h = up.dot(p) + floor[3];
    const int bin =
        std::clamp(static_cast<int>(h / std::max(height, 1e-3) * kHeightBins), 0, kHeightBins - 1);
    const Vec3 d = p - mean;
    radii[bin].push_back((d - up.dot(d) * up).norm());
  }
  Eigen::VectorXd desc(kHeightBins + 2);
  for (int b = 0; b < kHeightBins; ++b) {
    std::vector<double>& r = radii[b];
    if (r.empty()) {
      desc[b] = 0;
      continue;
    }
    const size_t k = static_cast<size_t>(0.9 * (r.size() - 1));
    std::nth_element(r.begin(), r.begin() + k, r.end());
    desc[b] = r[k];
  }
  desc[kHeightBins] = height;
  desc[kHeightBins + 1] = std::cbrt(volume);
  return desc;
}

std::string FrameName(int frame) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%06d", frame);
  return buf;
}

json ScoreJson(const SilhouetteScore& s, const std::vector<std::string>& cameras) {
  json views = json::object();
  for (size_t v = 0; v < s.view_iou.size() && v < cameras.size(); ++v) {
    views[cameras[v]] = {{"iou", s.view_iou[v]},
                         {"contour_distance_px", s.view_contour_distance[v]}};
  }
  return {{"mean_iou", s.mean_iou},
          {"min_iou", s.min_iou},
          {"mean_contour_distance_px", s.mean_contour_distance},
          {"views", views}};
}

Status WriteText(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) return Internal(tmp.string() + ": cannot open for writing");
    out << text;
    if (!out) return Internal(tmp.string() + ": write failed");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) return Internal(path.string() + ": cannot rename into place: " + ec.message());
  return Status::Ok();
}

}  // namespace

FitStageOptions::FitStageOptions() {
  hull.voxel_size = 0.01;
  hull.surface.target_edge_length = 0;
}

Status FitStageOptions::Validate() const {
  if (fit_frames < 1) return InvalidArgument("fit: fit_frames must be >= 1");
  if (candidate_frames < fit_frames) {
    return InvalidArgument("fit: candidate_frames (" + std::to_string(candidate_frames) +
                           ") must be >= fit_frames (" + std::to_string(fit_frames) + ")");
  }
  if (!(min_volume > 0 && max_volume > min_volume)) {
    return InvalidArgument("fit: need 0 < min_volume < max_volume (m^3)");
  }
  if (!(reject_iou_margin >= 0)) {
    return InvalidArgument("fit: reject_iou_margin must be >= 0, got " +
                           std::to_string(reject_iou_margin));
  }
  if (spare_frames < 0) {
    return InvalidArgument("fit: spare_frames must be >= 0, got " + std::to_string(spare_frames));
  }
  if (limb_research_starts < 1) {
    return InvalidArgument("fit: limb_research_starts must be >= 1, got " +
                           std::to_string(limb_research_starts));
  }
  if (!(limb_research_distance > 0 && std::isfinite(limb_research_distance))) {
    return InvalidArgument("fit: limb_research_distance must be > 0 (m), got " +
                           std::to_string(limb_research_distance));
  }
  MOCAP_RETURN_IF_ERROR(silhouettes.Validate().WithContext("fit"));
  MOCAP_RETURN_IF_ERROR(init.Validate().WithContext("fit"));
  MOCAP_RETURN_IF_ERROR(shape.Validate().WithContext("fit"));
  VisualHullOptions h = hull;
  return h.Validate().WithContext("fit: hull");
}

Result<FitStageReport> RunFit(const Capture& capture, const FitStageOptions& options,
                              const fs::path& out_dir, const Progress& progress) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  if (capture.num_frames() == 0) return InvalidArgument("fit: the capture has no frames");
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return Internal(out_dir.string() + ": cannot create folder: " + ec.message());
  if (options.write_overlays) {
    fs::create_directories(out_dir / "overlays", ec);
    if (ec) return Internal((out_dir / "overlays").string() + ": cannot create: " + ec.message());
  }
  const std::vector<Camera>& cameras = capture.cameras();
  FitStageReport report;
  report.cameras = capture.camera_names();

  // Masks and hulls of the candidate frames.
  MOCAP_ASSIGN_OR_RETURN(
      const std::unique_ptr<FrameMasks> frame_masks,
      FrameMasks::Create(capture, options.masks_from, options.silhouettes, progress));
  VisualHullOptions hull_options = options.hull;
  if (hull_options.min_views == 0) {
    MOCAP_ASSIGN_OR_RETURN(hull_options.min_views, ChooseMinViews(cameras));
  }
  if (hull_options.working_volume.isEmpty()) {
    MOCAP_ASSIGN_OR_RETURN(hull_options.working_volume,
                           SharedFieldOfView(cameras, hull_options.min_views));
  }
  const auto t_hulls = Clock::now();
  const int n = capture.num_frames();
  const int num_candidates = std::min(n, options.candidate_frames);
  std::vector<CandidateFrame> candidates(num_candidates);
  for (int i = 0; i < num_candidates; ++i) {
    if (progress.Cancelled()) return Cancelled("fit: cancelled");
    CandidateFrame& c = candidates[i];
    c.k = num_candidates > 1
              ? static_cast<int>(static_cast<long>(i) * (n - 1) / (num_candidates - 1))
              : 0;
    c.frame = capture.frame_index(c.k);
    report.candidate_frames.push_back(c.frame);
    // A capture's own masks may carry speckle and pinholes, which the hull ignores but the
    // silhouette agreement would not: they get the same clean-up as computed silhouettes.
    MOCAP_ASSIGN_OR_RETURN(c.masks, frame_masks->Masks(c.k, true));
    auto hull = ComputeVisualHull(cameras, c.masks, hull_options);
    if (!hull.ok()) return hull.status().WithContext("fit: frame " + std::to_string(c.frame));
    c.hull = std::move(hull).value();
    c.masks = std::vector<cv::Mat>();  // read again if the frame is chosen
    progress.Report("hulls", static_cast<double>(i + 1) / num_candidates,
                    "frame " + std::to_string(c.frame));
    if (c.hull.mesh.V.rows() == 0) {
      c.why_not = "no hull";
      continue;
    }
    if (c.hull.volume < options.min_volume || c.hull.volume > options.max_volume) {
      c.why_not = "hull volume " + Litres(c.hull.volume) + " L";
      continue;
    }
    c.height = HeightAboveFloor(c.hull.mesh, capture.floor_plane());
    c.descriptor = HullDescriptor(c.hull.mesh, capture.floor_plane(), c.height, c.hull.volume);
    c.usable = true;
  }
  // Only the chosen frames' masks and hulls are needed from here: the others are let go, so the
  // candidates (40 frames of 8 views) do not all stay in memory; the chosen are read again.
  auto release = [](CandidateFrame* c) {
    c->masks = std::vector<cv::Mat>();
    c->hull.mesh = TriMesh();
  };
  report.seconds_hulls = Seconds(t_hulls);

  // Fit frames: farthest-point sampling of the normalised descriptors from the tallest hull.
  std::vector<int> usable;
  for (int i = 0; i < num_candidates; ++i) {
    if (candidates[i].usable) usable.push_back(i);
  }
  if (usable.empty()) {
    std::string why;
    for (const CandidateFrame& c : candidates) {
      if (why.size() < 200) why += " frame " + std::to_string(c.frame) + ": " + c.why_not + ";";
    }
    return FailedPrecondition("fit: no frame has a hull of one person's volume (" +
                              Litres(options.min_volume) + " to " + Litres(options.max_volume) +
                              " L):" + why);
  }
  const int desc_size = candidates[usable.front()].descriptor.size();
  Eigen::VectorXd scale = Eigen::VectorXd::Zero(desc_size);
  {
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(desc_size);
    for (const int i : usable) mean += candidates[i].descriptor;
    mean /= usable.size();
    for (const int i : usable) scale += (candidates[i].descriptor - mean).cwiseAbs2();
    scale = (scale / usable.size()).cwiseSqrt().cwiseMax(1e-3);
  }
  // The sampling order: the tallest hull first, then each time the frame farthest from those
  // before it. The first fit_frames are fitted; the next spare_frames replace those set aside.
  std::vector<int> order;
  {
    int tallest = usable.front();
    for (const int i : usable) {
      if (candidates[i].height > candidates[tallest].height) tallest = i;
    }
    report.stature_estimate = candidates[tallest].height;
    order.push_back(tallest);
    std::vector<double> nearest(num_candidates, std::numeric_limits<double>::infinity());
    const int wanted = std::min<int>(options.fit_frames + options.spare_frames, usable.size());
    while (static_cast<int>(order.size()) < wanted) {
      const int last = order.back();
      int best = -1;
      for (const int i : usable) {
        const double d =
            (candidates[i].descriptor - candidates[last].descriptor).cwiseQuotient(scale).norm();
        nearest[i] = std::min(nearest[i], d);
        if (std::find(order.begin(), order.end(), i) != order.end()) continue;
        // Neighbours of a chosen frame are nearly the same pose; skip them while others remain.
        const bool adjacent =
            std::any_of(order.begin(), order.end(), [&](int c) { return std::abs(c - i) <= 1; });
        if (adjacent && static_cast<int>(usable.size()) >= 3 * options.fit_frames) continue;
        if (best < 0 || nearest[i] > nearest[best]) best = i;
      }
      if (best < 0) break;
      order.push_back(best);
    }
  }
  for (int i = 0; i < num_candidates; ++i) {
    if (std::find(order.begin(), order.end(), i) == order.end()) release(&candidates[i]);
  }
  auto prepare = [&](CandidateFrame* c) -> Status {
    MOCAP_ASSIGN_OR_RETURN(c->masks, frame_masks->Masks(c->k, true));
    MOCAP_ASSIGN_OR_RETURN(c->caster, RayCaster::Create(c->hull.mesh, MeshMotion::kStatic));
    MOCAP_ASSIGN_OR_RETURN(SilhouetteTarget target, SilhouetteTarget::Create(cameras, c->masks));
    c->target = std::make_unique<SilhouetteTarget>(std::move(target));
    return Status::Ok();
  };
  auto set_aside = [&](CandidateFrame* c) {
    release(c);
    c->caster.reset();
    c->target.reset();
  };

  // The template, and the template at the estimated stature.
  const ShapeParams base_shape;
  MOCAP_ASSIGN_OR_RETURN(const BodyModel base, MakeTemplateBody(base_shape));
  MOCAP_ASSIGN_OR_RETURN(const BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  ShapeParams initial_shape;
  initial_shape.stature = std::clamp(report.stature_estimate, 1.2, 2.3);
  MOCAP_ASSIGN_OR_RETURN(const BodyModel initial_body, reshaper.Reshape(initial_shape));

  // Pose from nothing in every fit frame; frames that agree far less than the others are set
  // aside and replaced by spare frames of the sampling order.
  const auto t_init = Clock::now();
  const int first_count = std::min<int>(options.fit_frames, order.size());
  std::vector<PoseInitResult> found_at(num_candidates);
  auto initialise = [&](int i) -> Status {
    CandidateFrame& c = candidates[i];
    MOCAP_RETURN_IF_ERROR(prepare(&c).WithContext("fit: frame " + std::to_string(c.frame)));
    PoseInitData data;
    data.hull = &c.hull.mesh;
    data.hull_caster = c.caster.get();
    data.target = c.target.get();
    auto found = InitialisePose(initial_body, data, options.init);
    if (!found.ok()) return found.status().WithContext("fit: frame " + std::to_string(c.frame));
    found_at[i] = std::move(found).value();
    return Status::Ok();
  };
  for (int j = 0; j < first_count; ++j) {
    if (progress.Cancelled()) return Cancelled("fit: cancelled");
    MOCAP_RETURN_IF_ERROR(initialise(order[j]));
    progress.Report("pose", static_cast<double>(j + 1) / first_count,
                    "frame " + std::to_string(candidates[order[j]].frame) + ": mean IoU " +
                        std::to_string(found_at[order[j]].score.mean_iou));
  }
  {
    std::vector<double> ious;
    for (int j = 0; j < first_count; ++j) ious.push_back(found_at[order[j]].score.mean_iou);
    std::nth_element(ious.begin(), ious.begin() + ious.size() / 2, ious.end());
    report.reject_below_iou = ious[ious.size() / 2] - options.reject_iou_margin;
  }
  std::vector<int> chosen;
  auto judge = [&](int i) {
    const PoseInitResult& f = found_at[i];
    if (f.score.mean_iou >= report.reject_below_iou) {
      chosen.push_back(i);
      return;
    }
    report.rejected.push_back({candidates[i].frame, f.score.mean_iou, f.source});
    set_aside(&candidates[i]);
  };
  for (int j = 0; j < first_count; ++j) judge(order[j]);
  for (size_t j = first_count; j < order.size() && static_cast<int>(chosen.size()) < first_count;
       ++j) {
    if (progress.Cancelled()) return Cancelled("fit: cancelled");
    MOCAP_RETURN_IF_ERROR(initialise(order[j]));
    progress.Report("pose", 1.0,
                    "spare frame " + std::to_string(candidates[order[j]].frame) + ": mean IoU " +
                        std::to_string(found_at[order[j]].score.mean_iou));
    judge(order[j]);
  }
  for (size_t j = 0; j < order.size(); ++j) {
    const int i = order[j];
    if (std::find(chosen.begin(), chosen.end(), i) == chosen.end()) set_aside(&candidates[i]);
  }
  std::sort(chosen.begin(), chosen.end());
  std::vector<ShapeFitFrame> fit_frames;
  std::vector<FitFrameReport> frame_reports;
  for (const int i : chosen) {
    const CandidateFrame& c = candidates[i];
    const PoseInitResult& found = found_at[i];
    ShapeFitFrame f;
    f.frame = c.frame;
    f.hull = &c.hull.mesh;
    f.hull_caster = c.caster.get();
    f.target = c.target.get();
    f.q = found.q;
    fit_frames.push_back(f);
    FitFrameReport fr;
    fr.frame = c.frame;
    fr.q = found.q;
    fr.score = found.score;
    fr.init_seconds = found.seconds;
    fr.init_source = found.source;
    fr.hull_volume = c.hull.volume;
    fr.hull_height = c.height;
    fr.refinement = found.refinement;
    frame_reports.push_back(std::move(fr));
  }
  report.seconds_init = Seconds(t_init);

  // The subject's shape.
  const auto t_shape = Clock::now();
  if (options.personalise) {
    progress.Report("shape", 0.0, std::to_string(fit_frames.size()) + " frames");
    MOCAP_ASSIGN_OR_RETURN(ShapeFitResult shape,
                           FitShape(base, base_shape, initial_shape, fit_frames, options.shape));
    report.shape = shape.shape;
    report.body = std::move(shape.body);
    report.seconds_shape_poses = shape.seconds_poses;
    report.seconds_shape_params = shape.seconds_shape;
    report.seconds_shape_field = shape.seconds_displacement;
    if (options.limb_research && options.init.search_limbs) {
      if (progress.Cancelled()) return Cancelled("fit: cancelled");
      progress.Report("shape", 0.9, "limbs searched again on the personalised body");
      const auto t_research = Clock::now();
      // report.body: the personalised body (moved there from shape.body above).
      MOCAP_ASSIGN_OR_RETURN(const std::unique_ptr<PoseRefiner> refiner,
                             PoseRefiner::Create(report.body));
      PoseRefineOptions full = options.init.full;
      full.threads = options.init.threads;
      std::vector<ShapeFitFrame> again = fit_frames;
      for (size_t j = 0; j < fit_frames.size(); ++j) {
        const ShapeFitFrame& f = fit_frames[j];
        const PoseFitData data = MakePoseFitData(f.hull, f.hull_caster, *f.target);
        auto limbs = SearchLimbs(report.body, *f.target, data, shape.frames[j].q, -1.0,
                                 options.init.limb_margin, full, options.init.threads,
                                 refiner.get(), options.limb_research_starts);
        if (!limbs.ok()) return limbs.status().WithContext("fit: frame " + std::to_string(f.frame));
        again[j].q = shape.frames[j].q;
        if (!limbs->moved) continue;
        const Skeleton& sk = report.body.skeleton;
        const Points3 before = ForwardKinematics(sk, shape.frames[j].q).JointPositions();
        const Points3 after = ForwardKinematics(sk, limbs->q).JointPositions();
        if ((after - before).rowwise().norm().maxCoeff() > options.limb_research_distance) {
          again[j].q = limbs->q;
          report.limbs_researched.push_back(f.frame);
        }
      }
      if (!report.limbs_researched.empty()) {
        progress.Report("shape", 0.95,
                        std::to_string(report.limbs_researched.size()) +
                            " frames with limbs moved: the shape fitted again");
        MOCAP_ASSIGN_OR_RETURN(ShapeFitResult second,
                               FitShape(base, base_shape, initial_shape, again, options.shape));
        report.seconds_shape_poses += second.seconds_poses;
        report.seconds_shape_params += second.seconds_shape;
        report.seconds_shape_field += second.seconds_displacement;
        // Kept when its frames agree with their silhouettes better on the whole (mean cost at
        // full resolution): a second search that moved a limb the wrong way is not taken.
        auto mean_cost = [](const ShapeFitResult& r) {
          double sum = 0;
          for (const ShapeFitFrameResult& f : r.frames) sum += f.score.cost;
          return sum / std::max<size_t>(1, r.frames.size());
        };
        if (mean_cost(second) < mean_cost(shape)) {
          shape = std::move(second);
          report.shape = shape.shape;
          report.body = std::move(shape.body);
        } else {
          report.limbs_researched.clear();
        }
      }
      report.seconds_limb_research = Seconds(t_research);
    }
    report.shape_round_silhouette_rms = shape.round_silhouette_rms;
    report.shape_round_steps = shape.round_shape_steps;
    report.shape_round_undone = shape.round_undone;
    for (size_t j = 0; j < frame_reports.size(); ++j) {
      frame_reports[j].q = shape.frames[j].q;
      frame_reports[j].score = shape.frames[j].score;
      frame_reports[j].refinement = shape.frames[j].refinement;
    }
    progress.Report("shape", 1.0, "done");
  } else {
    report.shape = initial_shape;
    report.body = initial_body;
  }
  report.seconds_shape = Seconds(t_shape);
  report.frames = std::move(frame_reports);
  {
    const int head = report.body.skeleton.FindSite("head_top");
    report.stature = head >= 0 ? report.body.skeleton.SiteRestPosition(head).z() -
                                     report.body.rest_mesh.V.col(2).minCoeff()
                               : report.body.rest_mesh.V.col(2).maxCoeff() -
                                     report.body.rest_mesh.V.col(2).minCoeff();
  }

  // Outputs.
  MOCAP_RETURN_IF_ERROR(WriteGlb(report.body, out_dir / "body.glb.tmp"));
  fs::rename(out_dir / "body.glb.tmp", out_dir / "body.glb", ec);
  if (ec) return Internal((out_dir / "body.glb").string() + ": cannot rename: " + ec.message());
  {
    // WriteMesh chooses the format by the extension: write under a temporary stem.
    const fs::path tmp = out_dir / "body.tmp.obj";
    MOCAP_RETURN_IF_ERROR(WriteMesh(report.body.rest_mesh, tmp));
    fs::rename(tmp, out_dir / "body.obj", ec);
    if (ec) return Internal((out_dir / "body.obj").string() + ": cannot rename: " + ec.message());
  }
  std::vector<std::pair<int, int>> bones;
  for (int j = 1; j < report.body.skeleton.num_joints(); ++j) {
    bones.emplace_back(report.body.skeleton.joint(j).parent, j);
  }
  if (options.write_overlays) {
    for (size_t j = 0; j < report.frames.size(); ++j) {
      const FitFrameReport& fr = report.frames[j];
      const CandidateFrame& c = candidates[chosen[j]];
      const TriMesh posed = report.body.PosedMesh(fr.q);
      const Points3 joints = ForwardKinematics(report.body.skeleton, fr.q).JointPositions();
      for (int cam = 0; cam < capture.num_cameras(); ++cam) {
        MOCAP_ASSIGN_OR_RETURN(const cv::Mat image, capture.Image(cam, c.k));
        const cv::Mat overlay =
            DrawFitOverlay(image, cameras[cam], posed, joints, bones, c.masks[cam]);
        const fs::path path =
            out_dir / "overlays" / (cameras[cam].name + "_" + FrameName(fr.frame) + ".png");
        try {
          if (overlay.empty() || !cv::imwrite(path.string(), overlay)) {
            return Internal(path.string() + ": cannot write the overlay");
          }
        } catch (const cv::Exception& e) {
          return Internal(path.string() + ": " + e.what());
        }
      }
    }
  }

  json j;
  j["format"] = "mocap.fit/1";
  j["capture"] = capture.dir().string();
  j["cameras"] = report.cameras;
  {
    json shape = json::object();
    const std::vector<std::string> names = ShapeParams::Names();
    const std::vector<double> values = report.shape.ToVector();
    for (size_t i = 0; i < names.size(); ++i) shape[names[i]] = values[i];
    j["shape"] = shape;
  }
  {
    json rounds = json::array();
    for (size_t r = 0; r < report.shape_round_steps.size(); ++r) {
      rounds.push_back({{"silhouette_rms_m", report.shape_round_silhouette_rms[r]},
                        {"shape_step", report.shape_round_steps[r]},
                        {"undone", static_cast<int>(r) == report.shape_round_undone}});
    }
    j["shape_rounds"] = rounds;
    j["limbs_researched"] = report.limbs_researched;
  }
  j["stature_m"] = report.stature;
  j["stature_estimate_m"] = report.stature_estimate;
  j["dof_names"] = report.body.skeleton.DofNames();
  {
    std::vector<std::string> names;
    for (const Joint& joint : report.body.skeleton.joints()) names.push_back(joint.name);
    j["joint_names"] = names;
  }
  j["candidate_frames"] = report.candidate_frames;
  {
    json rejected = json::array();
    for (const RejectedFitFrame& r : report.rejected) {
      rejected.push_back({{"frame", r.frame}, {"mean_iou", r.mean_iou}, {"init", r.init_source}});
    }
    j["frames_set_aside"] = {{"below_mean_iou", report.reject_below_iou}, {"frames", rejected}};
  }
  json frames = json::array();
  std::vector<int> used;
  for (const FitFrameReport& fr : report.frames) {
    used.push_back(fr.frame);
    const Points3 joints = ForwardKinematics(report.body.skeleton, fr.q).JointPositions();
    json joint_list = json::array();
    for (int r = 0; r < joints.rows(); ++r) {
      joint_list.push_back({joints(r, 0), joints(r, 1), joints(r, 2)});
    }
    frames.push_back({{"frame", fr.frame},
                      {"joints", joint_list},
                      {"pose", std::vector<double>(fr.q.data(), fr.q.data() + fr.q.size())},
                      {"silhouette", ScoreJson(fr.score, report.cameras)},
                      {"residuals_m",
                       {{"model_to_hull_rms", fr.refinement.model_to_hull_rms},
                        {"hull_to_model_rms", fr.refinement.hull_to_model_rms},
                        {"silhouette_rms", fr.refinement.silhouette_rms}}},
                      {"init", {{"source", fr.init_source}, {"seconds", fr.init_seconds}}},
                      {"hull", {{"volume_m3", fr.hull_volume}, {"height_m", fr.hull_height}}}});
  }
  j["frames_used"] = used;
  j["frames"] = frames;
  report.seconds = Seconds(t0);
  j["timings_s"] = {{"hulls", report.seconds_hulls},
                    {"pose_from_nothing", report.seconds_init},
                    {"shape", report.seconds_shape},
                    {"shape_poses", report.seconds_shape_poses},
                    {"shape_parameters", report.seconds_shape_params},
                    {"shape_displacement", report.seconds_shape_field},
                    {"limb_research", report.seconds_limb_research},
                    {"total", report.seconds}};
  MOCAP_RETURN_IF_ERROR(WriteText(out_dir / "fit.json", j.dump(1) + "\n"));
  return report;
}

double MedianFitIou(const FitStageReport& fit) {
  std::vector<double> ious;
  for (const FitFrameReport& f : fit.frames) {
    if (f.score.mean_iou > 0 && f.score.mean_iou <= 1) ious.push_back(f.score.mean_iou);
  }
  if (ious.empty()) return 0;
  std::sort(ious.begin(), ious.end());
  const size_t m = ious.size() / 2;
  return ious.size() % 2 == 1 ? ious[m] : 0.5 * (ious[m - 1] + ious[m]);
}

std::string PoorMaskAgreementWarning(const Capture& capture, MaskSource source,
                                     const FitStageReport& fit) {
  const double iou = MedianFitIou(fit);
  if (!(iou > 0 && iou < kPoorFitIou)) return "";
  std::ostringstream w;
  w.precision(2);
  w << std::fixed << "the fitted body agrees with the masks at a median IoU of " << iou
    << " over its fitted frames (synthetic captures with realistic noise: 0.87 to 0.94); ";
  if (capture.has_masks() && source != MaskSource::kImages) {
    w << "check the capture's masks/ against its images";
  } else if (capture.has_backgrounds()) {
    w << "the masks come from differencing against background/: check that the plates match "
         "the frames (lighting, a camera moved)";
  } else {
    w << "the masks come from a learned background (no background/ plates), which takes in a "
         "subject who stands still through much of the recording; plates, or a recording with "
         "more of the subject moving, give better masks";
  }
  return w.str();
}

}  // namespace mocap
