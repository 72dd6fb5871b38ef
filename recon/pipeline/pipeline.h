// The whole reconstruction of one capture, as the command line (`mocap run`, `mocap fit`,
// `mocap hull`) and the service's workers run it: load -> silhouettes -> hulls -> fit and
// personalise -> track -> export, each stage reporting progress and checking for cancellation.
//
// Kinds of run and what they write into out_dir:
//   kHulls      hulls/NNNNNN.ply and report.json (the hull stage's).
//   kBodyModel  body.glb, body.obj, fit.json, overlays/, report.json.
//   kMotion     body.glb, body.obj, fit.json, motion.glb, motion.bvh, joints.json, report.json,
//               and hulls/ when write_hulls is set: the design's result folder.
// Every file is written to a temporary name in out_dir and renamed when whole, so a run that is
// killed leaves whole files or none. With `resume`, stages whose outputs are already whole in
// out_dir (body.glb and fit.json for the fit) are read back instead of run again.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/fit/fit_stage.h"
#include "recon/hull/hull_stage.h"
#include "recon/progress.h"
#include "recon/track/track_stage.h"

namespace mocap {

enum class PipelineKind { kHulls, kBodyModel, kMotion };

// "hulls", "body", "motion".
const char* PipelineKindName(PipelineKind kind);
Result<PipelineKind> ParsePipelineKind(const std::string& name);

struct PipelineOptions {
  std::filesystem::path capture_dir;  // the capture folder (required)
  std::filesystem::path out_dir;      // the result folder, created if needed (required)
  PipelineKind kind = PipelineKind::kMotion;  // what to compute, default the motion
  CaptureOptions capture;                     // frame range, step and camera subset
  HullStageOptions hulls;                     // kHulls, and the hulls/ of kMotion
  FitStageOptions fit;                        // kBodyModel, and the fit of kMotion
  TrackStageOptions track;                    // kMotion
  bool write_hulls = false;                   // kMotion: also write hulls/, default off
  bool resume = false;  // reuse whole outputs of finished stages in out_dir, default off

  // Paths given, and every stage's options valid.
  Status Validate() const;
};

struct PipelineReport {
  PipelineKind kind = PipelineKind::kMotion;
  std::vector<std::string> stages_run;      // in order, e.g. {"fit", "track", "export"}
  std::vector<std::string> stages_resumed;  // read back from out_dir instead of run
  std::vector<std::string> artifacts;       // files written, relative to out_dir
  int frames = 0;                           // frames of the capture processed
  int valid_frames = 0;                     // kMotion: frames tracked with agreement
  double lost_below_iou = 0;                // kMotion: the mean IoU below which a frame was lost
  double seconds = 0;                       // wall clock of the whole run
  // What the run found questionable but went on with (the capture's, then the stages'), as
  // report.json's warnings.
  std::vector<std::string> warnings;
};

// Runs the pipeline. Errors name the input at fault (camera, frame, file, option); a cancelled
// run returns kCancelled and keeps the outputs already whole.
Result<PipelineReport> RunPipeline(const PipelineOptions& options, const Progress& progress = {});

}  // namespace mocap
