#include "recon/track/track_stage.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <future>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <system_error>

#include "model/kinematics.h"
#include "model/mesh_io.h"
#include "recon/fit/silhouette_score.h"
#include "recon/hull/mask_support.h"
#include "recon/raycast/ray_caster.h"
#include "recon/silhouette/frame_masks.h"
#include "recon/track/drift_correction.h"

namespace mocap {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

constexpr double kPi = 3.14159265358979323846;

namespace fs = std::filesystem;

std::string FrameName(int frame) {
  std::string s = std::to_string(frame);
  return std::string(s.size() < 6 ? 6 - s.size() : 0, '0') + s;
}

double Wrap(double a) { return std::remainder(a, 2 * kPi); }

// One frame's data for the solver: masks, hull, its Embree scene, the silhouette target.
struct FrameData {
  std::vector<cv::Mat> masks;
  std::vector<cv::Mat> images;  // the frame's images, for the image-motion term only
  HullResult hull;
  std::unique_ptr<RayCaster> caster;
  std::unique_ptr<SilhouetteTarget> target;
  bool usable = false;  // a hull with faces
  std::string why_not;
};

// A point of a foot that can rest on the floor: the model vertex and the joint it reports as.
struct FootPoint {
  int vertex = -1;
  int joint = -1;
  int side = 0;       // 0 left, 1 right
  bool edge = false;  // the sole's edge point, which sets the foot's roll
};

// The difference a - b of two poses, root angles wrapped to (-pi, pi].
Eigen::VectorXd PoseDifference(const Skeleton& sk, const Eigen::VectorXd& a,
                               const Eigen::VectorXd& b) {
  Eigen::VectorXd d = a - b;
  const Joint& root = sk.joint(0);
  const int first_rot = sk.dof_offset(0) + (root.type == JointType::kFree ? 3 : 0);
  for (int k = 0; k < RotationCount(root.type); ++k) d[first_rot + k] = Wrap(d[first_rot + k]);
  return d;
}

// The points of each foot that rest on the floor when it is flat: on the sole of the foot
// segment (vertices the ankle dominates, within 1 cm of its lowest), the rearmost (heel) and the
// foremost (ball) along the foot and the one furthest from the line through those two (an
// edge, within 2 cm of the lowest), which together fix the foot segment; and the lowest vertex of
// the toes. A foot is held only when all its points are: the heel, ball and toe points on the
// floor below them, the edge point above the floor by its height less the mean height of the
// others when the contact begins, so that the foot keeps the roll it has relative to them. Held
// flat, a foot that the model rolls a little put its ankle and toes where the subject's are not:
// on the accuracy benchmark's 19 captures (resumed tracking) MPJPE summed 470.5 -> 467.2 mm,
// offset-free 199.9 -> 196.0, and the feet's sliding where the truth's rest (stance_sliding,
// summed over the 11 seed-1 captures) 100.6 -> 81.4 mm, as low as without contacts (81.7).
std::vector<FootPoint> FindFootPoints(const BodyModel& body) {
  std::vector<FootPoint> points;
  const Skeleton& sk = body.skeleton;
  const Points3& V = body.rest_mesh.V;
  auto dominated = [&](int v, int j) {
    double w = 0;
    for (int k = 0; k < kMaxInfluences; ++k) {
      if (body.weights.joints(v, k) == j) w += body.weights.weights(v, k);
    }
    return w >= 0.5;
  };
  for (int side = 0; side < 2; ++side) {
    const std::string prefix = side == 0 ? "left_" : "right_";
    const int ankle = sk.Find(prefix + "ankle"), toe = sk.Find(prefix + "toe");
    if (ankle < 0 || toe < 0) continue;
    Eigen::Vector3d forward = sk.RestPosition(toe) - sk.RestPosition(ankle);
    forward.z() = 0;
    if (!(forward.norm() > 1e-6)) continue;
    forward.normalize();
    double lowest = std::numeric_limits<double>::infinity();
    for (int v = 0; v < V.rows(); ++v) {
      if (dominated(v, ankle)) lowest = std::min(lowest, V(v, 2));
    }
    int heel = -1, ball = -1, tip = -1;
    for (int v = 0; v < V.rows(); ++v) {
      if (dominated(v, ankle) && V(v, 2) <= lowest + 0.01) {
        const double along = forward.dot(V.row(v).transpose());
        if (heel < 0 || along < forward.dot(V.row(heel).transpose())) heel = v;
        if (ball < 0 || along > forward.dot(V.row(ball).transpose())) ball = v;
      }
      if (dominated(v, toe) && (tip < 0 || V(v, 2) < V(tip, 2))) tip = v;
    }
    if (heel < 0 || ball < 0 || tip < 0 || heel == ball) continue;
    // The sole vertex furthest from the heel-ball line, so that three points fix the foot.
    const Eigen::Vector3d h = V.row(heel).transpose(), b = V.row(ball).transpose();
    const Eigen::Vector3d axis = (b - h).normalized();
    int edge = -1;
    double edge_distance = 0;
    for (int v = 0; v < V.rows(); ++v) {
      if (!dominated(v, ankle) || V(v, 2) > lowest + 0.02) continue;
      const Eigen::Vector3d d = V.row(v).transpose() - h;
      const double off = (d - axis.dot(d) * axis).norm();
      if (off > edge_distance) {
        edge_distance = off;
        edge = v;
      }
    }
    points.push_back({heel, ankle, side});
    points.push_back({ball, ankle, side});
    if (edge >= 0 && edge_distance > 0.01) points.push_back({edge, ankle, side, true});
    points.push_back({tip, toe, side});
  }
  return points;
}

}  // namespace

TrackStageOptions::TrackStageOptions() {
  // 1.5 cm cells: a hull of under half the faces of a 1 cm one (its Embree scene and its hull-to-
  // model samples cost that much less), and on the accuracy captures no less accurate: the
  // silhouette rays carry the detail.
  hull.voxel_size = 0.015;
  hull.surface.target_edge_length = 0;
  // Frame to frame the pose moves little: fewer, shorter passes than a fit from far away, and a
  // temporal term towards the prediction that keeps still parts still.
  refine.outer_iterations = 2;
  refine.solver_iterations = 8;
  refine.temporal_weight = 2e-4;
  // A third of the fit's model vertex samples in the data terms and half its hull samples:
  // every 12th model vertex (about 500) and every 64th hull vertex (about 500 of a 1.5 cm hull).
  // Against every 8th model vertex and every 8th boundary pixel (boundary_stride), the accuracy
  // benchmark's MPJPE moved by at most 1 mm in each case (0.4 mm less summed over its 11
  // cases; the worst frames of the 131_01 clips rose by up to 4 mm), and a solve costs a
  // quarter less (fit_benchmark's BM_TrackedFrameSolve 12.1 -> 9.3 ms a frame, track_benchmark
  // at 400 frames 20.8 -> 18.4 ms).
  refine.model_vertex_stride = 12;
  refine.hull_vertex_stride = 64;
  // The solve runs on one thread: the next frame's masks and hull are computed on the other
  // cores meanwhile, and parallel loops in the correspondence search then wait for threads that
  // those cores are busy with (track_benchmark, 100 frames: 24.9 ms a frame against 27.7 with
  // every core).
  refine.threads = 1;
  // The residuals reported per frame are those of the last pass's correspondences at the
  // result: a correspondence search less per solve (about 13 ms a frame), the same poses.
  refine.final_search = false;
  // No line search along the steps: a solve starts near its solution from the prediction, and
  // the line search's extra evaluations were a tenth of tracking (track_benchmark, 100 frames:
  // 19.7 ms a frame against 22.2).
  refine.line_search = false;
  init.headings = 12;
  // Key frames' poses from nothing without the limb search: its 860 poses (now 1060) were 40% of a
  // key frame's time (track_benchmark, 400 frames: 6.7 ms a frame of key frames against 10.7), and
  // a key pose with a wrong limb does not replace a tracked pose that agrees better. On the
  // accuracy benchmark only the two MakeHuman 131_01 clips changed, one 3.0 mm worse without it
  // and the other 3.4 mm better. With the tracked frames' limb search on (limb_search), adding it
  // moved the three 131_01 clips by -1.6 to +1.7 mm (far template 25.5 -> 23.9, MakeHuman 35.1
  // -> 34.9, MakeHuman with a target 32.4 -> 34.1) and track_benchmark's 400-frame clip from
  // 20.0 to 24.5 ms a frame.
  init.search_limbs = false;
  // Of the finalists and their mirror images, only those that score nearly as well as the best
  // after a brief refinement, and are not the same pose as a better one, are refined fully:
  // mostly one instead of four (fit_benchmark's BM_KeyFramePose: 362 ms a key frame against
  // 558).
  init.screen_finalists = true;
  // Nor a line search in the brief refinements, as in tracking's own solves: 355 -> 305 ms a
  // key frame (BM_KeyFramePose). The full refinement keeps it. On the accuracy benchmark every
  // case kept its figures within 0.2 mm.
  init.brief.line_search = false;
  // And the brief refinements sample the data as tracking's solves do (refine, above), not as a
  // fit does (every 4th model vertex, every 32nd hull vertex): BM_KeyFramePose 299 -> 266 ms a
  // key frame. A brief refinement only ranks the hypotheses; the full refinement keeps the fit's
  // samples. On the accuracy benchmark (where this is the first frame's search) every case kept
  // its MPJPE within 0.4 mm but four views, 40.0 -> 38.4 mm.
  init.brief.model_vertex_stride = 12;
  init.brief.hull_vertex_stride = 64;
}

Status TrackStageOptions::Validate() const {
  auto bad = [](const std::string& field, const std::string& why) {
    return InvalidArgument("track: " + field + " " + why);
  };
  if (prior_views < 0) return bad("prior_views", "must be >= 0 (0: the prior not scaled)");
  if (key_frame_interval != 0 && key_frame_interval < 2) {
    return bad("key_frame_interval", "must be 0 (none) or >= 2");
  }
  if (!(rekey_iou >= 0 && rekey_iou <= 1)) return bad("rekey_iou", "must be in [0, 1]");
  if (boundary_stride < 1 || boundary_stride > 1000) {
    return bad("boundary_stride", "must be in [1, 1000]");
  }
  if (!(rekey_drop >= 0 && rekey_drop <= 1)) return bad("rekey_drop", "must be in [0, 1]");
  if (rekey_wait < 1) return bad("rekey_wait", "must be >= 1");
  if (rescue_passes < 0) return bad("rescue_passes", "must be >= 0");
  if (!(limb_search_drop >= 0 && limb_search_drop <= 1)) {
    return bad("limb_search_drop", "must be in [0, 1]");
  }
  if (limb_search_window < 1) return bad("limb_search_window", "must be >= 1");
  if (limb_search_wait < 1) return bad("limb_search_wait", "must be >= 1");
  if (!(limb_search_recovery >= 0 && limb_search_recovery <= 1)) {
    return bad("limb_search_recovery", "must be in [0, 1]");
  }
  if (!(lost_iou >= 0 && lost_iou <= rekey_iou))
    return bad("lost_iou", "must be in [0, rekey_iou]");
  if (!(lost_fraction_of_fit >= 0 && lost_fraction_of_fit <= 1)) {
    return bad("lost_fraction_of_fit", "must be in [0, 1] (0: lost_iou alone)");
  }
  if (!(fit_iou >= 0 && fit_iou <= 1)) return bad("fit_iou", "must be in [0, 1] (0: unknown)");
  if (!(key_frame_margin >= 0 && std::isfinite(key_frame_margin))) {
    return bad("key_frame_margin", "must be finite and >= 0");
  }
  if (!(prediction_damping >= 0 && prediction_damping <= 1)) {
    return bad("prediction_damping", "must be in [0, 1]");
  }
  if (!(contact_height > 0 && std::isfinite(contact_height))) {
    return bad("contact_height", "must be > 0 (m)");
  }
  if (!(contact_speed > 0 && std::isfinite(contact_speed))) {
    return bad("contact_speed", "must be > 0 (m/s)");
  }
  if (!(contact_release > 0 && std::isfinite(contact_release))) {
    return bad("contact_release", "must be > 0 (m)");
  }
  if (!(contact_lift > 0 && std::isfinite(contact_lift))) {
    return bad("contact_lift", "must be > 0 (m)");
  }
  if (!(contact_weight >= 0 && std::isfinite(contact_weight))) {
    return bad("contact_weight", "must be finite and >= 0");
  }
  if (!(contact_iou_drop >= 0 && contact_iou_drop <= 1)) {
    return bad("contact_iou_drop", "must be in [0, 1]");
  }
  if (threads < 0) return bad("threads", "must be >= 0");
  if (image_motion) {
    MOCAP_RETURN_IF_ERROR(image_motion_options.Validate().WithContext("track: image motion"));
  }
  MOCAP_RETURN_IF_ERROR(silhouettes.Validate().WithContext("track"));
  MOCAP_RETURN_IF_ERROR(refine.Validate().WithContext("track: refine"));
  MOCAP_RETURN_IF_ERROR(init.Validate().WithContext("track: init"));
  MOCAP_RETURN_IF_ERROR(drift.Validate().WithContext("track"));
  VisualHullOptions h = hull;
  return h.Validate().WithContext("track: hull");
}

Result<TrackStageReport> RunTrack(const Capture& capture, const BodyModel& body,
                                  const std::vector<std::pair<int, Eigen::VectorXd>>& initial,
                                  const TrackStageOptions& options, const Progress& progress) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(body.Validate().WithContext("track: body model"));
  const Skeleton& sk = body.skeleton;
  const int n = capture.num_frames();
  if (n == 0) return InvalidArgument("track: the capture has no frames");
  std::map<int, Eigen::VectorXd> known;  // capture frame number -> fitted pose
  for (const auto& [frame, q] : initial) {
    if (q.size() != sk.num_dofs() || !q.allFinite()) {
      return InvalidArgument("track: the initial pose of frame " + std::to_string(frame) + " has " +
                             std::to_string(q.size()) + " entries (the body has " +
                             std::to_string(sk.num_dofs()) + " dofs) or is not finite");
    }
    known[frame] = q;
  }
  const std::vector<Camera>& cameras = capture.cameras();
  VisualHullOptions hull_options = options.hull;
  if (hull_options.min_views == 0) {
    MOCAP_ASSIGN_OR_RETURN(hull_options.min_views, ChooseMinViews(cameras));
  }
  if (hull_options.working_volume.isEmpty()) {
    MOCAP_ASSIGN_OR_RETURN(hull_options.working_volume,
                           SharedFieldOfView(cameras, hull_options.min_views));
  }
  MOCAP_ASSIGN_OR_RETURN(
      const std::unique_ptr<FrameMasks> frame_masks,
      FrameMasks::Create(capture, options.masks_from, options.silhouettes, progress));
  MOCAP_ASSIGN_OR_RETURN(std::unique_ptr<PoseRefiner> refiner, PoseRefiner::Create(body));
  std::unique_ptr<ImageMotionBuilder> motion_builder;
  if (options.image_motion) {
    MOCAP_ASSIGN_OR_RETURN(motion_builder, ImageMotionBuilder::Create(body));
  }
  std::vector<cv::Mat> previous_images;  // the last frame's, for the image-motion term
  if (!options.write_hulls_to.empty()) {
    std::error_code ec;
    fs::create_directories(options.write_hulls_to, ec);
    if (ec) {
      return Internal(options.write_hulls_to.string() + ": cannot create folder: " + ec.message());
    }
  }

  TrackStageReport report;
  report.cameras = capture.camera_names();
  report.floor = capture.floor_plane();
  const double lost_below = options.LostBelowIou();
  report.lost_below_iou = lost_below;
  Eigen::Vector3d floor_n = report.floor.head<3>();
  const double floor_len = floor_n.norm();
  if (!(floor_len > 0)) return InvalidArgument("track: the capture's floor plane has no normal");
  floor_n /= floor_len;
  const double floor_d = report.floor[3] / floor_len;  // n . x + d = 0 on the floor
  // Two horizontal directions, for holding a foot's place on the floor.
  Eigen::Vector3d t1 = floor_n.unitOrthogonal();
  Eigen::Vector3d t2 = floor_n.cross(t1);
  const std::vector<FootPoint> feet = FindFootPoints(body);

  PoseRefineOptions refine = options.refine;
  refine.anchor_weight = options.contact_weight;
  if (options.prior_views > 0 && !cameras.empty()) {
    refine.prior_weight *= static_cast<double>(options.prior_views) / cameras.size();
  }
  PoseInitOptions init = options.init;
  if (options.threads > 0) init.threads = options.threads;

  auto load = [&](int k, FrameData* f) -> Status {
    const auto m0 = Clock::now();
    MOCAP_ASSIGN_OR_RETURN(f->masks, frame_masks->Masks(k, true));
    if (options.image_motion) {
      const int nc = capture.num_cameras();
      f->images.resize(nc);
      std::vector<Status> errors(nc);
#pragma omp parallel for schedule(dynamic)
      for (int c = 0; c < nc; ++c) {
        auto image = capture.Image(c, k);
        if (image.ok()) {
          f->images[c] = std::move(image).value();
        } else {
          errors[c] = image.status();
        }
      }
      for (const Status& e : errors) MOCAP_RETURN_IF_ERROR(e.WithContext("track"));
    }
    report.frames[k].seconds_masks = Seconds(m0);
    const auto h0 = Clock::now();
    auto hull = ComputeVisualHull(cameras, f->masks, hull_options);
    if (!hull.ok()) {
      return hull.status().WithContext("track: frame " + std::to_string(capture.frame_index(k)));
    }
    f->hull = std::move(hull).value();
    if (options.consistent_masks && f->hull.mesh.num_vertices() > 0) {
      MOCAP_ASSIGN_OR_RETURN(MaskSupportResult kept,
                             KeepHullSupportedParts(cameras, f->masks, f->hull.mesh));
      f->masks = std::move(kept.masks);
      for (const int d : kept.parts_dropped) report.frames[k].mask_parts_dropped += d;
    }
    report.frames[k].seconds_hull = Seconds(h0);
    // The solver's data (the masks' distance transforms, the hull's Embree scene) count as
    // tracking.
    const auto p0 = Clock::now();
    SilhouetteTargetOptions target_options;
    target_options.boundary_stride = options.boundary_stride;
    MOCAP_ASSIGN_OR_RETURN(SilhouetteTarget target,
                           SilhouetteTarget::Create(cameras, f->masks, target_options));
    f->target = std::make_unique<SilhouetteTarget>(std::move(target));
    f->usable = f->hull.mesh.num_faces() > 0;
    if (!options.write_hulls_to.empty()) {
      // WriteMesh chooses the format by the extension: written under a temporary stem.
      const std::string name = FrameName(capture.frame_index(k));
      const fs::path tmp = options.write_hulls_to / (name + ".tmp.ply");
      MOCAP_RETURN_IF_ERROR(WriteMesh(f->hull.mesh, tmp));
      std::error_code ec;
      fs::rename(tmp, options.write_hulls_to / (name + ".ply"), ec);
      if (ec) return Internal(tmp.string() + ": cannot rename into place: " + ec.message());
    }
    if (f->usable) {
      MOCAP_ASSIGN_OR_RETURN(f->caster, RayCaster::Create(f->hull.mesh, MeshMotion::kStatic));
    }
    report.frames[k].seconds_track = Seconds(p0);
    return Status::Ok();
  };
  auto score = [&](const FrameData& f, const Eigen::VectorXd& q) {
    return ScoreMesh(*f.target, body.PosedMesh(q), ScoreResolution::kFull);
  };
  // The agreement alone (IoU), for a tracked frame that does not become a key frame: its
  // silhouette cost, with contour distances, is needed only to compare it with a key pose.
  auto overlap = [&](const FrameData& f, const Eigen::VectorXd& q) {
    return ScoreMeshOverlap(*f.target, body.PosedMesh(q), ScoreResolution::kFull);
  };
  // The global fit of one frame (recon/fit/pose_init.h). Its finalists are screened only where
  // a tracked pose competes with the result (init.screen_finalists, at key frames and at
  // re-initialisations that tracked on from the lost frame); a frame with no tracked pose (the
  // first, or a re-initialisation with nothing to track from) takes the result as it is, from
  // the full search.
  PoseInitOptions init_alone = init;
  init_alone.screen_finalists = false;
  auto from_nothing = [&](const FrameData& f, bool tracked) -> Result<PoseInitResult> {
    PoseInitData data;
    data.hull = &f.hull.mesh;
    data.hull_caster = f.caster.get();
    data.target = f.target.get();
    return InitialisePose(body, data, tracked ? init : init_alone);
  };

  report.frames.resize(n);
  // The floor anchors each frame was solved with, held by a drift correction.
  std::vector<std::vector<PointAnchor>> frame_anchors(n);
  std::vector<bool> replaced(n, false);  // the frame's pose is a key frame's, not the tracked one
  int last_key = -1;                     // position of the last key frame
  int last_limb_search = -1000000;       // position of the last limb search
  double last_key_iou = 1.0;             // the mean IoU of the pose kept there
  // Agreement poor enough for a key frame: below rekey_iou, and dropped since the last key frame
  // or not bettered by it for rekey_wait frames.
  auto poor_agreement = [&](int k, const SilhouetteScore& s) {
    return s.mean_iou < options.rekey_iou &&
           (last_key < 0 || s.mean_iou < last_key_iou - options.rekey_drop ||
            k - last_key >= options.rekey_wait);
  };
  bool need_init = true;      // no pose to track from
  int next_init_attempt = 0;  // after a failed re-initialisation, wait before the next
  constexpr int kRetryFrames = 5;
  // Contacts held: foot point index -> the floor point it is held at.
  std::map<int, Eigen::Vector3d> held;
  Points3 prev_foot(feet.size(), 3);
  bool have_prev_foot = false;

  // The next frame's data (masks, hull, its scene, the silhouette target) are prepared on a
  // second thread while this frame is solved: the solver's own steps run on one core. Declared
  // after everything the loader uses, so that an early return waits for it before they go.
  auto start_load = [&](int k) {
    return std::async(std::launch::async, [&load, k] {
      auto f = std::make_unique<FrameData>();
      Status st = load(k, f.get());
      return std::make_pair(std::move(st), std::move(f));
    });
  };
  std::future<std::pair<Status, std::unique_ptr<FrameData>>> next = start_load(0);
  auto frame_start = Clock::now();

  for (int k = 0; k < n; ++k) {
    auto [loaded, data_k] = next.get();
    if (progress.Cancelled()) return Cancelled("track: cancelled at frame " + std::to_string(k));
    MOCAP_RETURN_IF_ERROR(loaded);
    if (k + 1 < n) next = start_load(k + 1);
    TrackFrameReport& fr = report.frames[k];
    fr.frame = capture.frame_index(k);
    FrameData& f = *data_k;
    const auto s0 = Clock::now();

    // The prediction: constant velocity from the last two frames, damped.
    Eigen::VectorXd predicted;
    if (k >= 1) {
      predicted = report.frames[k - 1].q;
      // No velocity across a pose that a key frame replaced, a rescue solve or the limb search
      // found: the step into it is the tracking's drift or a jump in the data, not motion.
      if (k >= 2 && report.frames[k - 1].valid && report.frames[k - 2].valid && !replaced[k - 1] &&
          !report.frames[k - 1].rescued && !report.frames[k - 1].limbs_moved) {
        predicted += options.prediction_damping *
                     PoseDifference(sk, report.frames[k - 1].q, report.frames[k - 2].q);
      }
      predicted = sk.Clamp(predicted);
    }

    if (!f.usable) {
      // No hull (the subject left the volume, or every mask failed): keep the prediction.
      fr.q = k >= 1 ? predicted : Eigen::VectorXd::Zero(sk.num_dofs());
      fr.valid = false;
      fr.view_iou.assign(cameras.size(), 0.0);
      need_init = true;
      held.clear();
      have_prev_foot = false;
      fr.seconds_track += Seconds(s0);
      report.seconds_masks += fr.seconds_masks;
      report.seconds_hulls += fr.seconds_hull;
      report.seconds_track += fr.seconds_track;
      fr.seconds_wall = Seconds(frame_start);
      frame_start = Clock::now();
      progress.Report("track", static_cast<double>(k + 1) / n,
                      "frame " + std::to_string(fr.frame) + ": no hull");
      continue;
    }

    const auto it = known.find(fr.frame);
    const bool interval_due = options.key_frame_interval > 0 && last_key >= 0 &&
                              k - last_key >= options.key_frame_interval;
    Eigen::VectorXd q;
    SilhouetteScore s;
    bool tracked = false;
    // A re-initialisation after a lost frame: the global fit is searched, and the pose tracked on
    // from the lost one is solved too; the better of the two is taken, as a global search can
    // find a worse pose than the one tracking nearly kept.
    const bool reinit = need_init && k >= next_init_attempt;
    const bool track_from_prediction = !need_init || k < next_init_attempt ||
                                       (reinit && k >= 1 && report.frames[k - 1].q.size() > 0);
    if (track_from_prediction) {
      if (k == 0) return Internal("track: no pose to start from");
      PoseFitData data = MakePoseFitData(&f.hull.mesh, f.caster.get(), *f.target);
      data.temporal_reference = &predicted;
      auto r = refiner->Refine(predicted, data, refine);
      if (!r.ok()) return r.status().WithContext("track: frame " + std::to_string(fr.frame));
      q = r->q;
      // Image motion: the body's pixels keep their brightness from the last frame, linearised
      // at this solution, and one more pass with those equations stacked with the others.
      if (motion_builder && k >= 1 && report.frames[k - 1].valid && !previous_images.empty()) {
        auto built = motion_builder->Build(report.frames[k - 1].q, q, cameras, previous_images,
                                           f.images, options.image_motion_options);
        if (!built.ok())
          return built.status().WithContext("track: frame " + std::to_string(fr.frame));
        if (!built->constraints.empty()) {
          fr.image_motion_constraints = static_cast<int>(built->constraints.size());
          data.image_motion = std::move(built->constraints);
          PoseRefineOptions again = refine;
          again.outer_iterations = 1;
          auto r2 = refiner->Refine(q, data, again);
          if (!r2.ok()) return r2.status().WithContext("track: frame " + std::to_string(fr.frame));
          r = std::move(r2);
          q = r->q;
        }
      }
      bool scored = false;  // s holds q's agreement
      // Floor contacts: a foot flat on the floor and nearly still (its heel and ball points
      // both), found on this solution, is held to the floor at the place its contact began (no
      // sliding), and the frame solved again from here with those anchors. A heel strike or a
      // toe-off (one point down, the foot rolling about it) is not a contact.
      if (options.floor_contacts && !feet.empty()) {
        const Points3 V = body.PosedVertices(q);
        const double dt = (fr.frame - report.frames[k - 1].frame) / std::max(1e-6, capture.fps());
        std::map<int, Eigen::Vector3d> now_held;
        std::vector<bool> down(feet.size(), false);
        std::vector<Eigen::Vector3d> place(feet.size());
        // Per side, the mean height of the points other than the edge: where the edge point is
        // held, as far above its own height as the others are lowered to the floor.
        std::map<int, std::pair<double, int>> side_height;
        for (size_t i = 0; i < feet.size(); ++i) {
          if (feet[i].edge) continue;
          auto& [sum, count] = side_height[feet[i].side];
          sum += floor_n.dot(V.row(feet[i].vertex).transpose()) + floor_d;
          ++count;
        }
        for (size_t i = 0; i < feet.size(); ++i) {
          const Eigen::Vector3d p = V.row(feet[i].vertex).transpose();
          const double height = floor_n.dot(p) + floor_d;
          const double speed =
              have_prev_foot ? (p - prev_foot.row(i).transpose()).norm() / dt : 1e9;
          const auto h = held.find(static_cast<int>(i));
          // On the floor below the point; the edge point with the foot's roll (see
          // FindFootPoints).
          Eigen::Vector3d at = p - height * floor_n;
          if (feet[i].edge) {
            const auto& [sum, count] = side_height[feet[i].side];
            at = p - (count > 0 ? sum / count : height) * floor_n;
          }
          if (h != held.end()) {
            // A held point stays held while the frame's data keep it near the floor and near
            // the place its contact began; lifting the foot pulls it away from both, and a foot
            // pivoting down into a crouch pushes its other end into the floor. The edge point's
            // lift is from where it was held.
            const Eigen::Vector3d off = p - h->second;
            const double along = (off - floor_n.dot(off) * floor_n).norm();
            const double lift = feet[i].edge ? floor_n.dot(off) : height;
            if (lift > std::min(options.contact_lift, options.contact_height) ||
                (!feet[i].edge && height < -options.contact_lift) ||
                along > options.contact_release) {
              continue;
            }
            at = h->second;
          } else if (height > options.contact_height || speed > options.contact_speed) {
            continue;
          }
          down[i] = true;
          place[i] = at;
        }
        for (size_t i = 0; i < feet.size(); ++i) {
          bool flat = down[i];
          for (size_t o = 0; o < feet.size(); ++o) {
            if (feet[o].side == feet[i].side) flat = flat && down[o];
          }
          if (flat) now_held[static_cast<int>(i)] = place[i];
        }
        held = std::move(now_held);
        if (!held.empty() && options.contact_weight > 0) {
          // Each held point anchored at its place: across the floor and along its two axes.
          auto anchor_held = [&] {
            data.anchors.clear();
            for (const auto& [i, at] : held) {
              for (const Eigen::Vector3d& dir : {floor_n, t1, t2}) {
                data.anchors.push_back({feet[i].vertex, dir, dir.dot(at)});
              }
            }
          };
          anchor_held();
          for (const auto& [i, at] : held) {
            if (std::find(fr.contacts.begin(), fr.contacts.end(), feet[i].joint) ==
                fr.contacts.end()) {
              fr.contacts.push_back(feet[i].joint);
            }
          }
          PoseRefineOptions again = refine;
          again.outer_iterations = std::max(1, refine.outer_iterations - 1);
          auto r2 = refiner->Refine(q, data, again);
          if (!r2.ok()) return r2.status().WithContext("track: frame " + std::to_string(fr.frame));
          s = overlap(f, r2->q);
          // Feet held on the floor against the images: the held solve agrees clearly less with
          // the silhouettes than the free one, as when the floor plane is off or the model's
          // soles do not sit where the images put the feet. Each held foot is then raised or
          // lowered, for the rest of its contact, to the mean height the free solve gives its
          // held points (all by the same amount, so that the foot keeps its pitch and its ankle
          // does not swing along the floor), still at the place the contact began along the
          // floor (no sliding), and the frame is solved again.
          if (options.contact_iou_drop > 0 &&
              s.mean_iou < overlap(f, q).mean_iou - options.contact_iou_drop) {
            std::map<int, std::pair<double, int>> side_shift;  // side -> (sum, count)
            for (const auto& [i, at] : held) {
              const Eigen::Vector3d p = V.row(feet[i].vertex).transpose();
              auto& [sum, count] = side_shift[feet[i].side];
              sum += floor_n.dot(p) - floor_n.dot(at);
              ++count;
            }
            for (auto& [i, at] : held) {
              const auto& [sum, count] = side_shift[feet[i].side];
              at += (sum / count) * floor_n;
            }
            anchor_held();
            auto r3 = refiner->Refine(q, data, again);
            if (!r3.ok()) {
              return r3.status().WithContext("track: frame " + std::to_string(fr.frame));
            }
            r2 = std::move(r3);
            s = overlap(f, r2->q);
            fr.held_off_floor = true;
          }
          r = std::move(r2);
          q = r->q;
          frame_anchors[k] = data.anchors;
          scored = true;
        }
      }
      if (!scored) s = overlap(f, q);
      if (options.rescue_passes > 0 && poor_agreement(k, s)) {
        PoseRefineOptions longer = refine;
        longer.outer_iterations = options.rescue_passes;
        longer.solver_iterations = std::max(refine.solver_iterations, 15);
        auto r2 = refiner->Refine(q, data, longer);
        if (!r2.ok()) return r2.status().WithContext("track: frame " + std::to_string(fr.frame));
        const SilhouetteScore s2 = overlap(f, r2->q);
        if (s2.mean_iou > s.mean_iou) {
          r = std::move(r2);
          q = r->q;
          s = s2;
          fr.rescued = true;
        }
      }
      // A limb lost in a fast swing: the agreement drops below that of the frames before.
      if (options.limb_search && k - last_limb_search >= options.limb_search_wait) {
        double recent = 0;
        for (int i = std::max(0, k - options.limb_search_window); i < k; ++i) {
          if (report.frames[i].valid) recent = std::max(recent, report.frames[i].mean_iou);
        }
        if (s.mean_iou < recent - options.limb_search_drop) {
          last_limb_search = k;
          fr.limbs_searched = true;
          PoseRefineOptions longer = refine;
          longer.outer_iterations = std::max(refine.outer_iterations, options.rescue_passes);
          longer.solver_iterations = std::max(refine.solver_iterations, 15);
          auto limbs = SearchLimbs(body, *f.target, data, q, -1.0, init.limb_margin, longer,
                                   init.threads, refiner.get());
          if (!limbs.ok()) {
            return limbs.status().WithContext("track: frame " + std::to_string(fr.frame));
          }
          fr.limb_recent_iou = recent;
          fr.limb_before_iou = s.mean_iou;
          fr.limb_found_iou = -1;
          if (limbs->moved) {
            // Kept only if it wins back enough of the agreement lost: a limb moved elsewhere
            // for a sliver of IoU is as likely wrong as the pose it replaces.
            const SilhouetteScore s2 = overlap(f, limbs->q);
            fr.limb_found_iou = s2.mean_iou;
            if (s2.mean_iou > s.mean_iou + options.limb_search_recovery * (recent - s.mean_iou)) {
              q = limbs->q;
              s = s2;
              r = std::move(limbs->refinement);
              fr.limbs_moved = true;
            }
          }
        }
      }
      fr.model_to_hull_rms = r->model_to_hull_rms;
      fr.hull_to_model_rms = r->hull_to_model_rms;
      fr.silhouette_rms = r->silhouette_rms;
      tracked = true;
    }

    // Key frames: a fitted pose, the interval, lost agreement, or nothing to track from.
    const bool want_key =
        !tracked || reinit || it != known.end() || interval_due || poor_agreement(k, s);
    if (want_key) {
      if (tracked) s = score(f, q);  // with its contour distances, to compare with the key pose
      Eigen::VectorXd candidate;
      SilhouetteScore cs;
      if (it != known.end()) {
        candidate = it->second;
        cs = score(f, candidate);
      } else {
        auto found = from_nothing(f, tracked);
        if (found.ok()) {
          candidate = found->q;
          cs = found->score;
          if (!tracked) {
            fr.model_to_hull_rms = found->refinement.model_to_hull_rms;
            fr.hull_to_model_rms = found->refinement.hull_to_model_rms;
            fr.silhouette_rms = found->refinement.silhouette_rms;
          }
        } else if (found.status().code() == StatusCode::kCancelled) {
          return found.status();
        } else {
          // No pose from nothing in this frame (a hull no body fits): a bad frame, not the end
          // of the capture. The tracked pose stays, or the last one; the frame is scored.
          candidate = tracked
                          ? q
                          : (k >= 1 ? predicted
                                    : body.skeleton.Clamp(Eigen::VectorXd::Zero(sk.num_dofs())));
          cs = score(f, candidate);
        }
      }
      ++report.key_frames;
      fr.key_frame = true;
      fr.reinitialised = tracked && reinit;
      fr.tracked_cost = tracked ? s.cost : 0.0;
      fr.key_cost = cs.cost;
      // The key-frame pose replaces the tracked one where tracking has nothing, has lost
      // agreement, or is clearly worse: replacing it for a marginal gain would move frames that
      // were right (and feet held on the floor) for nothing.
      const bool replace = !tracked || (reinit && cs.cost < s.cost) ||
                           (s.mean_iou < options.rekey_iou && cs.cost < s.cost) ||
                           cs.cost < s.cost - options.key_frame_margin;
      if (replace) {
        replaced[k] = true;
        fr.key_replaced = true;
        // Drift: the difference between the key-frame pose and the tracked one, spread over the
        // valid frames since the last key frame by a windowed batch solve
        // (recon/track/drift_correction.h): smoothly, from nothing after the last key frame to
        // the whole difference here, with each frame's floor anchors held, so that no frame
        // jumps and planted feet stay where they were.
        // Not at a re-initialisation: the frame before was lost, so the difference is the
        // loss's, not drift.
        if (tracked && !reinit && last_key >= 0 && k - last_key > 1) {
          std::vector<int> at;
          std::vector<DriftWindowFrame> window;
          for (int i = last_key + 1; i < k; ++i) {
            if (!report.frames[i].valid) continue;
            at.push_back(i);
            window.push_back({report.frames[i].q, frame_anchors[i]});
          }
          auto corrected = CorrectDrift(body, window, PoseDifference(sk, candidate, q), floor_n,
                                        frame_anchors[last_key], options.drift);
          if (!corrected.ok()) {
            return corrected.status().WithContext("track: key frame " + std::to_string(fr.frame));
          }
          for (size_t w = 0; w < at.size(); ++w) report.frames[at[w]].q = corrected->q[w];
          fr.drift_window = static_cast<int>(at.size());
          fr.drift_ramp = corrected->ramp;
        }
        q = candidate;
        s = cs;
        held.clear();
        fr.contacts.clear();  // the pose is the key frame's, not the one held to the floor
        frame_anchors[k].clear();
      }
      last_key = k;
      last_key_iou = s.mean_iou;
    }
    fr.q = q;
    fr.view_iou = s.view_iou;
    fr.mean_iou = s.mean_iou;
    fr.valid = s.mean_iou >= lost_below;
    if (fr.valid) {
      need_init = false;
    } else {
      // Lost: the next frames re-initialise from the global fit (after a short wait when this
      // frame's re-initialisation already failed, so a run of bad frames does not cost a global
      // search each).
      held.clear();
      if (!tracked || reinit) next_init_attempt = k + kRetryFrames;
      need_init = true;
    }
    {
      const Points3 V = body.PosedVertices(q);
      for (size_t i = 0; i < feet.size(); ++i) prev_foot.row(i) = V.row(feet[i].vertex);
      have_prev_foot = true;
    }
    previous_images = std::move(f.images);
    fr.seconds_track += Seconds(s0);
    report.seconds_masks += fr.seconds_masks;
    report.seconds_hulls += fr.seconds_hull;
    report.seconds_track += fr.seconds_track;
    fr.seconds_wall = Seconds(frame_start);
    frame_start = Clock::now();
    progress.Report("track", static_cast<double>(k + 1) / n,
                    "frame " + std::to_string(fr.frame) + ": mean IoU " +
                        std::to_string(fr.mean_iou).substr(0, 5) + (fr.key_frame ? " (key)" : "") +
                        (fr.valid ? "" : " (lost)"));
  }
  for (const TrackFrameReport& fr : report.frames) report.valid_frames += fr.valid ? 1 : 0;
  report.seconds = Seconds(t0);
  return report;
}

}  // namespace mocap
