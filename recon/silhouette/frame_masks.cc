#include "recon/silhouette/frame_masks.h"

#include <opencv2/imgproc.hpp>

#include "recon/silhouette/silhouette.h"

namespace mocap {

struct FrameMasks::Impl {
  const Capture* capture = nullptr;
  SilhouetteStageOptions options;
  bool use_masks = false;
  std::unique_ptr<SilhouetteSource> silhouettes;
};

FrameMasks::FrameMasks(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FrameMasks::~FrameMasks() = default;

Result<std::unique_ptr<FrameMasks>> FrameMasks::Create(const Capture& capture, MaskSource source,
                                                       const SilhouetteStageOptions& options,
                                                       const Progress& progress) {
  auto impl = std::make_unique<Impl>();
  impl->capture = &capture;
  impl->options = options;
  impl->use_masks =
      source == MaskSource::kMasks || (source == MaskSource::kAuto && capture.has_masks());
  if (impl->use_masks && !capture.has_masks()) {
    return FailedPrecondition(capture.dir().string() +
                              ": masks were asked for (--masks-from masks), but the capture has "
                              "no masks/ folder");
  }
  if (!impl->use_masks) {
    MOCAP_RETURN_IF_ERROR(options.Validate());
    MOCAP_ASSIGN_OR_RETURN(impl->silhouettes, SilhouetteSource::Create(capture, options, progress));
  }
  return std::unique_ptr<FrameMasks>(new FrameMasks(std::move(impl)));
}

bool FrameMasks::from_capture() const { return impl_->use_masks; }

Result<std::vector<cv::Mat>> FrameMasks::Masks(int k, bool clean) const {
  const Capture& capture = *impl_->capture;
  const int nc = capture.num_cameras();
  std::vector<cv::Mat> masks(nc);
  std::vector<Status> errors(nc);
  // The views in parallel: a capture reads, and a silhouette source computes, different cameras
  // independently.
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < nc; ++c) {
    Result<cv::Mat> mask = impl_->use_masks ? capture.Mask(c, k) : impl_->silhouettes->Mask(c, k);
    if (!mask.ok()) {
      errors[c] = mask.status();
      continue;
    }
    cv::Mat m = std::move(mask).value();
    if (impl_->use_masks) {
      if (clean) {
        m = CleanMask(m, impl_->options.plate);
        if (m.empty()) {
          errors[c] = Internal("camera " + capture.cameras()[c].name + ", frame " +
                               std::to_string(capture.frame_index(k)) +
                               ": the mask could not be cleaned");
          continue;
        }
      } else {
        cv::threshold(m, m, 0, 255, cv::THRESH_BINARY);
      }
    }
    masks[c] = std::move(m);
  }
  for (const Status& e : errors) MOCAP_RETURN_IF_ERROR(e);
  return masks;
}

}  // namespace mocap
