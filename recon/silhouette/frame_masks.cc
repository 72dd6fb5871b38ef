#include "recon/silhouette/frame_masks.h"

#include <opencv2/imgproc.hpp>

#include "recon/hull/hull_stage.h"
#include "recon/hull/mask_support.h"
#include "recon/silhouette/silhouette.h"

namespace mocap {

struct FrameMasks::Impl {
  const Capture* capture = nullptr;
  SilhouetteStageOptions options;
  bool use_masks = false;
  std::unique_ptr<SilhouetteSource> silhouettes;
  // The learned views, repaired by the others (MaskRepairOptions), and the carving the repair's
  // tolerant hull uses; empty when nothing is repaired.
  std::vector<bool> repairable;
  VisualHullOptions repair_hull;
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
    const int nc = capture.num_cameras();
    std::vector<bool> learned(nc, false);
    bool any = false;
    for (int c = 0; c < nc; ++c) {
      learned[c] = impl->silhouettes->method(c) == "learned";
      any = any || learned[c];
    }
    if (options.repair.enabled && nc >= 3 && any) {
      // The hull stage's carving requirement and volume; a rig without them has no hull to
      // repair with, which the hull stage itself reports.
      auto min_views = ChooseMinViews(capture.cameras());
      if (min_views.ok()) {
        auto volume = SharedFieldOfView(capture.cameras(), *min_views);
        if (volume.ok()) {
          impl->repair_hull.min_views = *min_views;
          impl->repair_hull.working_volume = *volume;
          impl->repairable = std::move(learned);
        }
      }
    }
  }
  return std::unique_ptr<FrameMasks>(new FrameMasks(std::move(impl)));
}

bool FrameMasks::from_capture() const { return impl_->use_masks; }

const std::string& FrameMasks::method(int cam) const {
  static const std::string kMasks = "masks";
  return impl_->use_masks ? kMasks : impl_->silhouettes->method(cam);
}

Result<std::vector<cv::Mat>> FrameMasks::Masks(int k, bool clean,
                                               std::vector<int>* restored) const {
  const Capture& capture = *impl_->capture;
  const int nc = capture.num_cameras();
  if (restored != nullptr) restored->assign(nc, 0);
  const bool repair = !impl_->repairable.empty();
  std::vector<cv::Mat> masks(nc), images(repair ? nc : 0);
  std::vector<Status> errors(nc);
  // The views in parallel: a capture reads, and a silhouette source computes, different cameras
  // independently.
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < nc; ++c) {
    Result<cv::Mat> mask = impl_->use_masks
                               ? capture.Mask(c, k)
                               : impl_->silhouettes->Mask(c, k, repair ? &images[c] : nullptr);
    if (!mask.ok()) {
      errors[c] = mask.status();
      continue;
    }
    cv::Mat m = std::move(mask).value();
    if (impl_->use_masks) {
      if (clean) {
        m = CleanMask(m, impl_->options.plate);
        if (m.empty()) {
          errors[c] =
              Internal("camera " + capture.cameras()[c].name + ", frame " +
                       std::to_string(capture.frame_index(k)) + ": the mask could not be cleaned");
          continue;
        }
      } else {
        cv::threshold(m, m, 0, 255, cv::THRESH_BINARY);
      }
    }
    masks[c] = std::move(m);
  }
  for (const Status& e : errors) MOCAP_RETURN_IF_ERROR(e);
  if (repair) {
    auto repaired = RestoreAgreedPixels(capture.cameras(), images, masks, impl_->repairable,
                                        impl_->repair_hull, impl_->options.repair);
    if (!repaired.ok()) {
      return repaired.status().WithContext("frame " + std::to_string(capture.frame_index(k)));
    }
    if (restored != nullptr) *restored = repaired->pixels_restored;
    return std::move(repaired->masks);
  }
  return masks;
}

}  // namespace mocap
