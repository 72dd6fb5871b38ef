// The masks of a capture's frames, all views at once: the capture's own masks/ or silhouettes
// computed from its images, chosen once for the whole capture.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "model/status.h"
#include "recon/capture/capture.h"
#include "recon/progress.h"
#include "recon/silhouette/silhouette_stage.h"

namespace mocap {

// Where masks come from: masks/ when the capture has them (auto), always masks/, or always
// silhouettes computed from the images.
enum class MaskSource { kAuto, kMasks, kImages };

class FrameMasks {
 public:
  // Fails when `source` is kMasks and the capture has no masks/ folder; computed silhouettes
  // prepare every camera first (plates, or a learned background: SilhouetteSource::Create).
  static Result<std::unique_ptr<FrameMasks>> Create(const Capture& capture, MaskSource source,
                                                    const SilhouetteStageOptions& options,
                                                    const Progress& progress = {});
  ~FrameMasks();
  FrameMasks(const FrameMasks&) = delete;
  FrameMasks& operator=(const FrameMasks&) = delete;

  // True when the masks are the capture's own masks/.
  bool from_capture() const;
  // "masks" (the capture's own), "plate" or "learned" for each camera.
  const std::string& method(int cam) const;

  // The masks (CV_8UC1, 0 / 255) of every camera at capture position k, read or computed over
  // the views in parallel. With `clean`, the capture's own masks get the clean-up computed
  // silhouettes get (CleanMask with the plate options: speckle and pinholes removed), which the
  // hull does not need but silhouette agreement does; computed silhouettes are clean already.
  // Learned masks are repaired by the other views (SilhouetteStageOptions::repair), with the
  // pixels given back per camera in `restored` when not null (zeros where nothing is repaired).
  Result<std::vector<cv::Mat>> Masks(int k, bool clean, std::vector<int>* restored = nullptr) const;

 private:
  struct Impl;
  explicit FrameMasks(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocap
