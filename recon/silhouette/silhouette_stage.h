// The silhouette stage over a whole capture: per camera, differencing against its clean plate
// when there is one, else a background model learned from a sample of the capture's frames.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette.h"

namespace mocap {

struct SilhouetteStageOptions {
  SilhouetteOptions plate;         // differencing against clean plates
  BackgroundModelOptions learned;  // the learned model, for cameras without a plate
  bool use_plates = true;          // use background/ plates where present, default true
  int learn_frames = 60;  // frames sampled evenly over the capture to learn from, default 60
  // Boundary refinement (SilhouetteOptions::refine_band) for cameras whose frames are lossy:
  // JPEG images and videos store colour at half resolution, so that differencing grows the
  // person by about a pixel all round; where the plate's (or learned model's) refine_band is 0
  // these cameras use this band (px), 0 = never; default 2. Lossless frames (PNG) keep theirs:
  // on them the raw boundary is already exact and the refinement measured slightly worse.
  int lossy_refine_band = 2;

  Status Validate() const;
};

// Silhouettes of a capture's frames, camera by camera, computed on demand.
class SilhouetteSource {
 public:
  // Prepares every camera: loads its plate, or learns its background model (which reads
  // `learn_frames` frames of that camera).
  static Result<std::unique_ptr<SilhouetteSource>> Create(const Capture& capture,
                                                          const SilhouetteStageOptions& options,
                                                          const Progress& progress = {});
  ~SilhouetteSource();

  // The silhouette (CV_8UC1, 0/255) of camera `cam` at capture position `k`.
  Result<cv::Mat> Mask(int cam, int k);
  // "plate" or "learned" for each camera.
  const std::string& method(int cam) const;

 private:
  struct Impl;
  explicit SilhouetteSource(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct SilhouetteCameraReport {
  std::string camera;
  std::string method;  // "plate" or "learned"
  int frames = 0;
  double mean_area = 0;        // mean silhouette area (pixels)
  double mean_truth_iou = -1;  // mean IoU against truth/masks/ when the capture has them, else -1
};

struct SilhouetteStageReport {
  std::vector<SilhouetteCameraReport> cameras;
  double seconds = 0;
};

// Writes OUT/masks/<cam>/NNNNNN.png (capture frame numbers) for every frame and camera of the
// capture, so that a user can inspect and correct them and feed them back as masks/.
Result<SilhouetteStageReport> WriteSilhouettes(const Capture& capture,
                                               const SilhouetteStageOptions& options,
                                               const std::filesystem::path& out_dir,
                                               const Progress& progress = {});

}  // namespace mocap
