// `mocap eval`: how far a result folder is from a synthetic capture's truth.
//
// Inputs. The result folder (DESIGN.md, "Result folder"): joints.json (required), and when
// present report.json (its "track": dof_names, and per frame index, valid, q, contacts) and
// body.glb. The truth: a capture's truth/ folder as `mocap synth` writes it, or the capture
// folder holding it: joints.json (required), poses.json, cameras/intri.yml and extri.yml,
// masks/<cam>/NNNNNN.png. A metric whose inputs are missing is absent (std::nullopt, null in
// eval.json), with a note saying why; a file that is there but malformed is an error naming it.
//
// Metrics, over the frames present in both joints.json files (matched by index) and the
// canonical joints (CanonicalJointNames(), matched by name), distances in millimetres:
//   MPJPE             mean over frames and joints of |estimate - truth|.
//   offset removed    the same after subtracting each joint's mean offset (estimate - truth)
//                     over the frames: what is left when a joint centre placed consistently
//                     elsewhere in the body (a modelling difference) is forgiven.
//   PA-MPJPE          per frame, the estimate mapped onto the truth by the similarity (scale,
//                     rotation, translation) that minimises the squared error (Umeyama 1991).
//   per joint         each joint's mean error and mean offset.
//   worst frame       the frame with the largest MPJPE.
//   acceleration      mean over joints and frame triples k-1, k, k+1 of the frames compared with
//                     a constant index step s of |(e(k+1) - 2 e(k) + e(k-1)) - (same of the
//                     truth)| / s^2, in mm/frame^2 (frame = capture frame).
//   valid             share of the result's frames marked valid, and the number of valid frames
//                     compared whose MPJPE exceeds off_threshold.
//   joint angles      when truth/poses.json's dof_names equal report.json's track.dof_names:
//                     per joint, the mean absolute difference (wrapped to +-180 degrees) of its
//                     rotational pose entries, in degrees, over the frames in both. Pose entries
//                     named <joint>.tx/.ty/.tz are the root's translation and are left out.
//   silhouettes       body.glb posed by report.json's q on every iou_frame_step-th frame of the
//                     track that the truth holds, rendered into every truth camera and compared
//                     with the truth masks (pixel-centre IoU, recon/fit/silhouette_score.h):
//                     mean and min per camera.
//   surface           body.glb posed by report.json's q on the same frames as the silhouettes,
//                     against the truth's posed surface (truth/meshes/NNNNNN.ply) where the
//                     truth has it: the distance of each surface's points to the other surface,
//                     measured over area (SurfaceDistanceAccumulator below), mean, 95th
//                     percentile and max of both directions together, and each direction's mean.
//   foot sliding      over the runs of consecutive result frames in which a foot joint is in
//                     contact, the horizontal distance (perpendicular to the up axis) of its
//                     estimated position from where the run began, mean over the frames after
//                     the first and max. Contacts are report.json's track.frames[i].contacts
//                     (skeleton joint indices, named by track.joint_names, or without it by the
//                     joints of track.dof_names in order); without them,
//                     left_toe and right_toe are in contact where, on the estimate, they are at
//                     most contact_height above the floor (up coordinate 0) and move at most
//                     contact_speed.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

struct EvalOptions {
  // Silhouette IoU and surface distance on every n-th frame of the track that the truth holds,
  // >= 0, 0 = skip; default 5 (rendering every frame of a long capture is slow).
  int iou_frame_step = 5;
  double off_threshold = 0.1;    // a valid frame with a larger MPJPE counts as off (m); 0.1
  double contact_height = 0.04;  // contacts from the estimate: toe height at most this (m); 0.04
  double contact_speed = 0.15;   // and toe speed at most this (m/s); default 0.15
  // Truth stance (stance_sliding): a foot joint at most this above its own low height (m), > 0;
  // default 0.02.
  double stance_band = 0.02;

  Status Validate() const;
};

struct EvalReport {
  std::filesystem::path result_dir;      // the result folder compared
  std::filesystem::path truth_dir;       // the truth folder used (the capture's truth/)
  std::vector<std::string> joint_names;  // the canonical joints compared

  int result_frames = 0;          // frames in the result's joints.json
  int truth_frames = 0;           // frames in the truth's joints.json
  int frames = 0;                 // frames in both (compared)
  int valid_frames = 0;           // result frames marked valid
  double valid_share = 0;         // valid_frames / result_frames, in [0, 1]
  int valid_frames_off = 0;       // valid frames compared whose MPJPE exceeds the threshold
  double off_threshold_mm = 100;  // that threshold (mm)

  double mpjpe_mm = 0;                 // over all frames compared
  double mpjpe_valid_mm = 0;           // over the valid frames compared (0 if none)
  double mpjpe_offset_removed_mm = 0;  // after removing each joint's mean offset
  double pa_mpjpe_mm = 0;              // after a per-frame similarity alignment
  std::vector<double> joint_mpjpe_mm;  // per joint_names: mean error over the frames
  Points3 joint_offset_mm;             // #joint_names by 3: mean (estimate - truth) (mm)
  // The same in the truth's body frame: per frame, axes towards the subject's right (from the
  // left hip to the right), up its trunk (pelvis to neck, square to the first) and forward (the
  // third, up x right), so that a joint placed differently in the body (a rig's convention, a
  // personalised skeleton's proportions) shows as one offset whichever way the subject faces;
  // #joint_names by 3, mm (right, forward, up). And the MPJPE after removing each joint's body-
  // frame offset, turned into each frame: what is left is pose error. Both absent when the
  // joints lack pelvis, left_hip, right_hip or neck, or a frame's hips or trunk have no length.
  std::optional<Points3> joint_body_offset_mm;
  std::optional<double> mpjpe_body_offset_removed_mm;
  int worst_frame = -1;             // index of the frame with the largest MPJPE
  double worst_frame_mpjpe_mm = 0;  // its MPJPE
  // Each compared frame, in the result's order: where in a capture the error lies.
  struct Frame {
    int index = 0;                 // capture frame number
    bool valid = true;             // as the result marks it
    double mpjpe_mm = 0;           // mean joint error
    double offset_removed_mm = 0;  // the same after removing each joint's mean offset
  };
  std::vector<Frame> per_frame;
  // The second (the result's fps in consecutive compared frames, at least 1) of the largest mean
  // MPJPE: its first and last capture frame and that mean.
  int worst_second_first = -1;
  int worst_second_last = -1;
  double worst_second_mpjpe_mm = 0;
  // Mean acceleration error (mm/frame^2); absent with fewer than three evenly spaced frames.
  std::optional<double> accel_error_mm;

  struct JointAngles {
    int frames = 0;                      // frames in both report.json and poses.json
    std::vector<std::string> joints;     // joints with rotational pose entries, skeleton order
    std::vector<double> mean_error_deg;  // per joint: mean |difference| of its rotations
    double mean_error_deg_all = 0;       // over every rotational entry and frame
  };
  std::optional<JointAngles> joint_angles;

  struct Silhouettes {
    std::vector<int> frames;           // capture frames rendered
    std::vector<std::string> cameras;  // truth cameras, calibration order
    std::vector<double> mean_iou;      // per camera, over the frames
    std::vector<double> min_iou;       // per camera, over the frames
    double mean_iou_all = 0;           // over cameras and frames
    double min_iou_all = 0;            // over cameras and frames
  };
  std::optional<Silhouettes> silhouettes;

  struct Surface {
    std::vector<int> frames;            // capture frames compared (those with a truth mesh)
    double mean_mm = 0;                 // both directions, over area
    double p95_mm = 0;                  // 95th percentile of the same
    double max_mm = 0;                  // largest distance of any vertex of either surface
    double model_to_truth_mean_mm = 0;  // the model's surface to the truth's
    double truth_to_model_mean_mm = 0;  // the truth's surface to the model's
    // Mean over the frames of the model's lowest point less the truth's, along the up axis
    // (mm): positive where the personalised body stands above where the subject's soles are.
    double lowest_point_error_mm = 0;
  };
  std::optional<Surface> surface;

  struct FootSliding {
    std::string contacts_from;        // "report" (track contacts) or "estimate" (heuristic)
    std::vector<std::string> joints;  // the foot joints that had contacts
    int contacts = 0;                 // runs of consecutive contact frames
    int contact_frames = 0;           // frames in those runs (joint-frames)
    double mean_drift_mm = 0;         // horizontal drift from the run's start, mean
    double max_drift_mm = 0;          // and max
  };
  std::optional<FootSliding> foot_sliding;
  // Foot sliding where the subject's feet truly rest: runs of consecutive compared frames in
  // which a truth foot joint (ankle, toe) is within EvalOptions::stance_band of its own low
  // height (the 5th percentile over the frames) and slower than contact_speed. Per run, the
  // estimate's horizontal drift from the run's first frame beyond the truth's own (a foot rolling
  // onto its toes moves them a little): |(e_k - e_0) - (t_k - t_0)| along the floor. Unlike
  // foot_sliding it does not depend on the result's own contacts. `joints` lists the foot joints
  // with such runs; absent when there are none.
  std::optional<FootSliding> stance_sliding;

  std::vector<std::string> notes;  // why a metric is absent, what was assumed
};

// The distance between two surfaces (metres), measured over their areas rather than their
// vertices, so that a densely tessellated part (a hand's fingers, a face) counts by the surface
// it covers and not by its number of vertices: each vertex stands for a third of the area of its
// triangles, and its distance is to the closest point of the other surface. Both directions
// count alike: per pair of surfaces, each direction's weights sum to one half.
struct SurfaceDistance {
  double mean = 0;         // over both directions
  double p95 = 0;          // the smallest distance that at least 95% of the weight lies within
  double max = 0;          // the largest distance of any vertex
  double a_to_b_mean = 0;  // the first surfaces' points to the second's, over area
  double b_to_a_mean = 0;  // and back
  int pairs = 0;           // pairs of surfaces accumulated
};

// Pools the distances of several pairs of surfaces (frames), each pair with the same weight.
class SurfaceDistanceAccumulator {
 public:
  // Adds one pair. Fails, adding nothing, for an empty mesh, a face index out of range, or a
  // surface of zero area.
  Status Add(const TriMesh& a, const TriMesh& b);
  SurfaceDistance Summary() const;  // all zero when nothing was added

 private:
  std::vector<std::pair<double, double>> samples_;  // (distance, weight)
  double a_to_b_ = 0, b_to_a_ = 0;                  // weighted sums of each direction
  int pairs_ = 0;
};

// Compares the result folder with the truth (`truth_dir`: a capture's truth/ folder or the
// capture folder). Errors name the folder or file at fault: a missing folder or joints.json, a
// malformed file, a canonical joint missing from either joints.json, no frame in both.
Result<EvalReport> EvaluateResult(const std::filesystem::path& result_dir,
                                  const std::filesystem::path& truth_dir,
                                  const EvalOptions& options = {});

// eval.json (format mocap.eval/1): every metric above, absent ones as null, written atomically.
Status WriteEvalJson(const EvalReport& report, const std::filesystem::path& path);

// A short table for the terminal: the summary, then per joint and per camera.
std::string FormatEvalReport(const EvalReport& report);

}  // namespace mocap
