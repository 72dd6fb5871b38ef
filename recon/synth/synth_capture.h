// `mocap synth`: renders a capture folder in the design's layout with known truth.
//
//   OUT/intri.yml, OUT/extri.yml        calibration (optionally perturbed: calibration error)
//   OUT/images/<cam>/NNNNNN.jpg|png      colour images
//   OUT/masks/<cam>/NNNNNN.png           masks (with mask noise, if asked for)
//   OUT/background/<cam>.png             clean background plates
//   OUT/capture.json                     fps, up axis, floor plane, frame range, notes
//   OUT/truth/joints.json                canonical joints per frame (mocap.joints/1)
//   OUT/truth/poses.json                 the subject skeleton's pose vectors per frame
//   OUT/truth/meshes/NNNNNN.ply          posed truth surfaces (every truth_mesh_step-th frame)
//   OUT/truth/masks/<cam>/NNNNNN.png     exact masks
//   OUT/truth/cameras/intri.yml, extri.yml  the true calibration
//   OUT/truth/subject.json               what was rendered, with its parameters
//   OUT/truth/depth/<cam>/NNNNNN.png     (debug) depth in millimetres, 16-bit
//   OUT/truth/labels/<cam>/NNNNNN.png    (debug) 1 + body-part label, 0 = background
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "model/canonical_skeleton.h"
#include "model/status.h"
#include "recon/camera/rig.h"
#include "recon/progress.h"
#include "recon/synth/image_effects.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {

enum class SynthSubject { kTemplate, kGltf, kMakeHuman };

struct SynthOptions {
  std::filesystem::path out_dir;                   // the capture folder to write (required)
  SynthSubject subject = SynthSubject::kTemplate;  // who is rendered, default the template
  ShapeParams shape;                               // template subject's shape, default average
  std::filesystem::path gltf_path;                 // glTF subject: a skinned .glb/.gltf
  std::filesystem::path makehuman_dir;  // MakeHuman subject: data folder (base.obj, rig, weights)
  std::vector<std::string> makehuman_targets;  // MakeHuman shape targets to apply (file names)
  std::filesystem::path bvh_path;  // motion file; empty = the built-in procedural motion
  // Or the motion as pose vectors of the subject's own skeleton, one per frame, rendered as they
  // are (no retargeting, so a foot may hover still above the floor); not with bvh_path. Each has
  // the skeleton's dof count (checked when the subject is loaded). num_frames > 0 takes the
  // first num_frames of them.
  std::vector<Eigen::VectorXd> poses;
  std::filesystem::path joint_map_path;  // JSON map subject joint -> BVH joint, optional
  int first_frame = 0;                   // first source frame of the BVH, default 0
  int num_frames = 0;                    // frames to render, 0 = all (BVH) / 60 (procedural)
  // Shift a BVH motion along the floor so that the box of its root's path over the rendered
  // frames is centred on the ring's axis (a long walk then leaves the volume at neither end);
  // default off: the file's own placement (retargeted, scaled).
  bool centre_path = false;
  double fps = 30.0;                   // capture frame rate (BVH motions are resampled), default 30
  ProceduralMotionOptions procedural;  // the built-in motion
  RingRigOptions rig;                  // the cameras
  RenderOptions render;                // lighting, shadows, debug images

  double image_noise = 0.0;      // Gaussian noise sigma (grey levels), default 0
  double lighting_change = 0.0;  // relative amplitude of slow light drift, default 0
  MaskNoiseOptions mask_noise;   // degradations of the written masks, default none
  // In frame f, the written mask of camera f mod N (N cameras) is grossly wrong (CorruptMask):
  // one bad view in every frame, a different one each frame. Default off.
  bool corrupt_one_mask = false;
  double calibration_rotation_error = 0.0;     // sigma of written-rotation error (deg), default 0
  double calibration_translation_error = 0.0;  // sigma of written-translation error (m), default 0

  std::string image_format = "jpg";  // "jpg" or "png", default jpg
  int jpeg_quality = 95;             // JPEG quality 1..100, default 95
  bool write_masks = true;           // write masks/ (the capture's own silhouettes), default on
  bool write_truth_meshes = true;    // write truth/meshes/, default on
  // With write_truth_meshes: the posed truth surface of every n-th frame only (capture frames
  // 0, n, 2n, ...), >= 1, default 1 (every frame); a long capture's surfaces take much room.
  int truth_mesh_step = 1;
  uint32_t seed = 1;  // seed of every random choice, default 1

  // A "realistic" preset: noise, lighting drift, soft shadows, mask noise, calibration error.
  void EnableRealism();
  Status Validate() const;
};

struct SynthSummary {
  int num_frames = 0;
  int num_cameras = 0;
  int num_vertices = 0;
  std::string subject;
  double render_seconds = 0;  // time in the renderer alone (all frames)
  double total_seconds = 0;
};

Result<SynthSummary> WriteSyntheticCapture(const SynthOptions& options,
                                           const Progress& progress = {});

}  // namespace mocap
