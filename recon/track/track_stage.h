// Tracking the subject through a capture (Yamamoto's survey, §4), with their personalised body.
//
// Per frame: the frame's masks and visual hull; the pose predicted from the last two frames
// (constant velocity, damped); the pose change solved from the stacked equations of every view
// (model-to-hull and hull-to-model point-to-plane terms from Embree ray casts, silhouette rays
// through every view's mask boundary), joint limits as bounds, a temporal term towards the
// prediction, and floor contacts: a foot found at the floor with near-zero speed is held to it,
// n^T p = d (§4.2), and at the place along the floor where the contact began (so it does not
// slide) until the data pull it more than contact_release away or contact_lift off the floor. The
// frame's agreement with the masks is measured by rendering the posed model; a frame below
// `lost_iou` (or below a fraction of the fitted frames' agreement, where the masks allow less)
// is marked invalid and the next one re-initialises: the global fit
// (recon/fit/pose_init.h) and the pose tracked on from the lost frame are both found, and the one
// of lower silhouette cost is kept.
//
// Drift (§4.3): every key_frame_interval frames, and at a frame whose agreement fell below
// `rekey_iou` (and by `rekey_drop` below that of the last key frame, or `rekey_wait` frames after
// it), the pose is re-fitted from scratch; where the key-frame pose is clearly better
// than the tracked one (key_frame_margin), the difference is spread over the frames since the last
// key frame by a windowed batch solve that keeps their feet on the floor
// (recon/track/drift_correction.h: a smooth correction, no jump), and tracking continues from the
// key frame.
#pragma once

#include <algorithm>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "model/body_model.h"
#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/fit/pose_init.h"
#include "recon/fit/pose_refine.h"
#include "recon/hull/hull_stage.h"
#include "recon/hull/visual_hull.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette_stage.h"
#include "recon/track/drift_correction.h"
#include "recon/track/image_motion.h"

namespace mocap {

struct TrackStageOptions {
  MaskSource masks_from = MaskSource::kAuto;  // masks/ when present (auto), or one of them
  SilhouetteStageOptions silhouettes;         // when silhouettes are computed from the images
  // The hulls tracked against (voxel 1.5 cm, no remeshing by default); min_views 0 and an empty
  // working volume: chosen as the hull stage does.
  VisualHullOptions hull;
  PoseRefineOptions refine;  // the per-frame solve (tracking defaults, see the constructor)
  // The pose prior of the per-frame solve, refine.prior_weight, holds for this many cameras;
  // with N cameras the solve uses prior_weight * prior_views / N: more views leave less of the
  // pose for the prior to decide. >= 0, 0 = not scaled; default 4 (8 cameras halve the prior,
  // 4 keep it). On the accuracy benchmark (REUSE_FITS=1), against the prior unscaled at 1e-5:
  // the 8-view cases' MPJPE summed 237.8 -> 230.9 mm (MakeHuman 131_01 35.1 -> 33.5, with a
  // target 34.3 -> 31.7, far template 131_01 18.8 -> 17.8, 12_03 13.5 -> 12.8; the others
  // within 0.4 mm). Four views with half the prior lost an arm for a second (MPJPE 38.6 -> 39.7,
  // offset-free 12.1 -> 15.0), hence the scaling; 8 views with a fifth of it lost one in the
  // MakeHuman-with-a-target 131_01 clip (worst frame 53.4 -> 77.6 mm).
  int prior_views = 4;
  // Re-initialisation and key frames (12 headings, no limb search; the finalists screened at key
  // frames, where the tracked pose competes; see the constructor).
  PoseInitOptions init;
  // Frames between key frames re-fitted from scratch, >= 2, or 0 for none; default 60.
  int key_frame_interval = 60;
  // Mean silhouette IoU over the views below which a frame is a key frame, in [0, 1]; 0.8.
  double rekey_iou = 0.8;
  // ... when it has also dropped by more than this below the IoU kept at the last key frame, in
  // [0, 1], default 0.05, or when rekey_wait frames have passed since that key frame (>= 1,
  // default 5). Agreement that the global fit itself did not better (poor masks, loose
  // clothing: a real capture may never reach rekey_iou) re-keys every few frames, not at every
  // frame.
  double rekey_drop = 0.05;
  int rekey_wait = 5;
  // A tracked frame below rekey_iou is first solved again with this many correspondence passes
  // (the fit's count) before a key frame is considered, >= 0 (0: not); default 6. Fast limbs
  // (a swinging leg) can be more than a frame's two passes away from the prediction, and the
  // longer solve catches them for a fraction of a global fit's cost.
  int rescue_passes = 6;
  // A tracked frame whose mean IoU has fallen more than limb_search_drop (in [0, 1], default
  // 0.03) below the best of the last limb_search_window (>= 1, default 10) frames is searched
  // limb by limb from its pose (recon/fit/pose_init.h, SearchLimbs), at most once every
  // limb_search_wait frames (>= 1, default 5); the result is kept if its IoU is higher (by
  // limb_search_recovery, below). A limb swung faster than the prediction follows ends further
  // from it than the correspondences reach, and the rest of the body still agrees well enough
  // that no key frame is due.
  // The searched pose is refined without the temporal term (SearchLimbs), whose reference, the
  // prediction, is the pose that lost the limb. Default on. Each search scores about 1060 poses
  // (0.4-0.5 s). On the accuracy benchmark the 131_01 clips, where the subject crouches and folds
  // an arm, improved: MPJPE 38.2 -> 35.1 mm (MakeHuman), 36.4 -> 32.4 (MakeHuman with a target),
  // 26.6 -> 25.5 (far template), their worst frames 73.0 / 70.2 -> 50.7 / 50.7 mm; every other
  // case stayed within 0.1 mm (measured with 860 poses a search, before the folded arms of
  // pose_init.cc's Limbs). Their tracking took 6.5-7.1 s -> 11.4-15.9 s for 249 frames. With
  // the folded arms, track_benchmark's tracking at 100 / 200 / 400 frames is 32.7 / 17.3 / 21.2
  // ms a frame, against 15.8 / 16.5 / 18.7 without the search; at a drop of 0.04 instead of 0.03
  // it was 15.7 / - / 19.2, but MakeHuman-with-a-target 131_01 rose 34.0 -> 37.4 mm.
  bool limb_search = true;
  double limb_search_drop = 0.03;
  int limb_search_window = 10;
  int limb_search_wait = 5;
  // The searched pose is kept only if its IoU wins back at least this fraction (in [0, 1],
  // default 0.25) of the drop below that best. On the accuracy benchmark's 19 captures, 30
  // searches moved a limb; the three that won back 11-17% of their drop made the frame worse
  // (one put a wrist 58 cm off, MakeHuman with a target, 131_01, for five frames until the next
  // search: 32.8 -> 76.1 mm), while those winning back 40% or more made it better or left it
  // alike. A limb lost in a swing, when found, regains most of what it cost.
  double limb_search_recovery = 0.25;
  // A key-frame pose replaces a tracked one that still agrees (mean IoU >= rekey_iou) only when
  // its silhouette cost (fit/silhouette_score.h) is lower by more than this, >= 0; default 0.03.
  // A tracked arm lost in the 131_01 clips' crouch scored 0.04 worse than the key frame's pose
  // (MakeHuman, frame 114), which 0.05 kept. On the accuracy benchmark (resumed tracking,
  // margins 0.05 / 0.04 / 0.03 / 0.02 / 0.01), MPJPE of MakeHuman 131_01 38.0 / 36.9 / 36.9 /
  // 36.9 / 37.1 mm, with a target 34.3 / 34.3 / 34.3 / 33.5 / 36.2, far template 20.9 / 20.9 /
  // 18.8 / 19.0 / 19.0 (its worst frame 52.5 -> 31.0 at 0.03); the 12_03 and 02_02 clips the
  // same at 0.03, and the real demo (100 frames) the same 9 of 22 key frames replaced.
  double key_frame_margin = 0.03;
  // Mean silhouette IoU below which a frame is lost (valid: false), in [0, rekey_iou]; 0.7;
  double lost_iou = 0.7;
  // ... or, when the fitted frames' own poses agree less with their masks (fit_iou below: a
  // learned background, loose clothing), below this fraction of their median agreement, if that
  // is lower; in [0, 1], 0 = lost_iou alone; default 0.85. The masks bound the agreement that
  // any pose reaches: on the Pose2Sim demo (learned background) the fitted frames' median is
  // 0.75 and well-tracked frames score 0.70-0.81, so 0.7 alone marked frames lost that agree as
  // well as the fit's own; 0.85 of the median (0.64 there) marks a frame lost when it falls
  // clearly below what the masks allow. The accuracy benchmark's synthetic captures fit at
  // 0.87-0.94, where lost_iou is the lower and decides.
  double lost_fraction_of_fit = 0.85;
  // The median mean IoU of the fitted frames' poses on the personalised body (FitFrameReport's
  // score), in [0, 1], 0 = unknown (lost_iou alone); the pipeline sets it from the fit.
  double fit_iou = 0;
  // The IoU below which a frame is lost under the two rules above.
  double LostBelowIou() const {
    return fit_iou > 0 && lost_fraction_of_fit > 0
               ? std::min(lost_iou, lost_fraction_of_fit * fit_iou)
               : lost_iou;
  }
  // Damping of the constant-velocity prediction, in [0, 1]: 0 = the last pose, 1 = full
  // velocity; default 0.7.
  double prediction_damping = 0.7;
  bool floor_contacts = true;  // detect foot contacts and hold those feet, default on
  // A contact begins where all of a foot's points are at most contact_height above the floor
  // (m), > 0, default 0.02, and move at most contact_speed (m/s), > 0, default 0.25. The
  // height is no more than contact_lift's, at which a held foot is let go: at 0.04 a foot at
  // the top of a low swing (its ankle 10 cm up, the heel and toe 2-4 cm, slow as it turns)
  // began a contact, was pulled to the floor and dragged the body 40 mm down for a frame, which
  // then searched its limbs for nothing (track_benchmark, built-in motion, frames 24 and 89);
  // a foot held still 33 mm up was held every other frame (track_stage_test,
  // AFootStillInTheAirIsNotHeldToTheFloor).
  // From 0.04 to 0.02: track_benchmark's tracking 32.1 / 16.7 / 21.3 -> 15.3 / 16.0 / 18.3 ms a
  // frame at 100 / 200 / 400 frames; on the accuracy benchmark (resumed tracking) MPJPE far
  // template 12_03 15.0 -> 13.5 mm, 02_02 15.7 -> 15.2, 131_01 22.8 -> 20.9, the corrupted
  // masks 15.0 -> 13.9, MakeHuman 131_01 35.8 -> 38.0 (its lost arm at frames 97-135), the
  // other MakeHuman cases within 0.3 mm.
  double contact_height = 0.02;
  double contact_speed = 0.25;
  // A held foot is released when the frame's data move it further than this along the floor
  // from where its contact began (m), > 0; default 0.015,
  double contact_release = 0.015;
  // or lift it more than this above the floor (m), > 0; default 0.02. A foot rolling onto its
  // toes (the heel rising) leaves a contact this way before the hold drags its ankle along: on
  // the MakeHuman 131_01 clip the release at contact_height (0.04) and 0.03 along let an ankle
  // move 21 mm in a contact, against 4.7 mm now. A held point that the data push more than this
  // below the floor releases its foot too: going down into a crouch on MakeHuman 131_01, a toe
  // pushed 2 cm into the floor while its heel rose a few millimetres dragged the ankle 11.6 mm
  // in a contact that nothing lifted, 1.9 mm with this.
  double contact_lift = 0.02;
  // Weight of the contact term (per m^2, over all the held points together), default 1000: a
  // held point 1 cm off costs as much as a 30 cm mean residual of a data term, so contacts act
  // as constraints.
  double contact_weight = 1000.0;
  // A frame whose solve with its feet held on the floor agrees with the silhouettes (mean IoU) by
  // more than this less than its solve without them holds each of those feet, for the rest of
  // its contact, at the mean height the free solve gives its points instead (all raised or
  // lowered by the same amount, so the foot keeps its pitch), still at the place the contact
  // began along the floor; in [0, 1], 0 = never; default 0.01. A floor plane that is off, or a
  // model whose soles do not sit where the images put the feet, otherwise pulls the body to the
  // plane against the data: track_stage_test's floor given 15 mm low put a standing subject's
  // pelvis 13.0 mm low, 2.4 mm with this. Resumed tracking on the accuracy benchmark (the 11
  // cases of seed 1 and the 8 of 12_03 with seeds 2 and 3): MPJPE summed 469.9 -> 473.0 mm, the
  // difference from arm losses far from any raised foot (MakeHuman-with-a-target 131_01 frames
  // 170-179, four views with seeds 1 and 2: the tracking takes another path); the feet slid no
  // more (largest slides 0.4 / 2.3 / 2.4 mm -> 0.6 / 2.0 / 2.9 on MakeHuman 12_03, 131_01 and with
  // a target 02_02); the clean MakeHuman 131_01 capture's largest slide 11.2 -> 8.9 mm and its
  // last frame's IoU 0.875 -> 0.910 (a stance whose held feet dragged the body). Holding each
  // point at its own free height instead tilted feet and slid them up to 7.9 mm; letting such
  // contacts go left too few held in a walk.
  double contact_iou_drop = 0.01;
  // The survey's image-motion constraint (recon/track/image_motion.h): after a frame's solve,
  // brightness constancy of the body's pixels between the previous frame's images and this
  // one's, and one more pass with it (weight: refine.image_motion_weight); default off.
  bool image_motion = false;
  // Drop the parts of each mask that no part of the frame's hull projects into: what the other
  // views do not see (a reflection, a shadow, a bystander in one view) before the solve and the
  // scoring (recon/hull/mask_support.h); default on.
  bool consistent_masks = true;
  // Every n-th boundary pixel of each mask casts a silhouette ray in the solve (the silhouette
  // target's boundary_stride), >= 1; default 12 (the fit's is 4: a frame moves little from the
  // prediction, and a third of the rays cost a third of the time for the same accuracy; see
  // refine.model_vertex_stride in the constructor).
  int boundary_stride = 12;
  ImageMotionOptions image_motion_options;  // its samples
  DriftCorrectionOptions drift;             // the windowed batch solve of a drift correction
  // Worker threads of the key frames' global fits and the limb search, 0 = all cores, default 0
  // (the frame-to-frame solve has one, refine.threads).
  int threads = 0;
  // When set, each frame's hull is written there as NNNNNN.ply (whole files only); default none.
  std::filesystem::path write_hulls_to;

  TrackStageOptions();
  Status Validate() const;
};

struct TrackFrameReport {
  int frame = 0;           // capture frame number
  bool valid = true;       // tracked with agreement (mean IoU >= TrackStageOptions::LostBelowIou())
  bool key_frame = false;  // re-fitted from scratch
  // At a key frame whose pose replaced the tracked one: the frames since the last key frame its
  // correction was spread over (0 otherwise).
  int drift_window = 0;
  // The window's batch solve would have held the feet only by moving the whole body, so its
  // plain ramp was taken instead (recon/track/drift_correction.h, max_body_shift).
  bool drift_ramp = false;
  // Its agreement was poor after the usual passes, and solving again with rescue_passes bettered
  // it (the pose kept is that solve's).
  bool rescued = false;
  // Its agreement had dropped and the limb search (limb_search) ran; and it moved a limb for a
  // higher IoU (by limb_search_recovery).
  bool limbs_searched = false;
  bool limbs_moved = false;
  // Where the limb search ran, the mean IoUs it was decided on: the best of the recent frames,
  // the frame's before the search, and the searched pose's (-1 when the search found no other
  // pose). 0 where it did not run.
  double limb_recent_iou = 0, limb_before_iou = 0, limb_found_iou = 0;
  // Its feet were held, but holding them on the floor agreed less with the silhouettes than the
  // free solve (contact_iou_drop): they were held at the height the images give them instead.
  bool held_off_floor = false;
  // The frame before was lost (or had no hull): the pose tracked on from it and the global fit
  // were both found, and the better kept.
  bool reinitialised = false;
  // At a key frame: the silhouette cost (recon/fit/silhouette_score.h) of the pose tracked into
  // this frame (0 when nothing was tracked) and of the key-frame pose, and whether the key-frame
  // pose replaced the tracked one.
  double tracked_cost = 0;
  double key_cost = 0;
  bool key_replaced = false;
  Eigen::VectorXd q;             // the pose (body skeleton layout)
  std::vector<double> view_iou;  // silhouette agreement per camera
  double mean_iou = 0;           // over the cameras
  double model_to_hull_rms = 0;  // residuals of the solve (m)
  double hull_to_model_rms = 0;
  double silhouette_rms = 0;
  std::vector<int> contacts;         // feet held to the floor: skeleton joint indices
  int image_motion_constraints = 0;  // pixel samples of the image-motion term used
  int mask_parts_dropped = 0;        // mask parts no hull part projects into, all views
  // Time spent on each step. The next frame's masks, hull and solver data are prepared on a
  // second thread while a frame is solved, so these add up to more than the wall time.
  double seconds_masks = 0;  // reading or computing the masks
  double seconds_hull = 0;
  double seconds_track = 0;  // solver data, prediction, solve and scoring
  // Wall time from the end of the previous frame to the end of this one (waiting for its data
  // included): 1 / seconds_wall is the rate at which frames come out.
  double seconds_wall = 0;
};

struct TrackStageReport {
  std::vector<std::string> cameras;
  std::vector<TrackFrameReport> frames;                 // one per capture frame read, in order
  Eigen::Vector4d floor = Eigen::Vector4d(0, 0, 1, 0);  // the floor plane used
  double lost_below_iou = 0;  // frames below this mean IoU were lost (LostBelowIou)
  int valid_frames = 0;
  int key_frames = 0;
  double seconds = 0;
  double seconds_masks = 0;
  double seconds_hulls = 0;
  double seconds_track = 0;
};

// Tracks `body` through every frame `capture` reads, starting from the fitted poses at the
// frames in `initial` (capture frame number and pose; may be empty: the first frame is then
// initialised from nothing).
Result<TrackStageReport> RunTrack(const Capture& capture, const BodyModel& body,
                                  const std::vector<std::pair<int, Eigen::VectorXd>>& initial,
                                  const TrackStageOptions& options, const Progress& progress = {});

}  // namespace mocap
