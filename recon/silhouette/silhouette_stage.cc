#include "recon/silhouette/silhouette_stage.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>

#include <opencv2/imgcodecs.hpp>

#include "recon/silhouette/frame_masks.h"

namespace mocap {

namespace fs = std::filesystem;

Status SilhouetteStageOptions::Validate() const {
  MOCAP_RETURN_IF_ERROR(plate.Validate().WithContext("silhouettes: plate options"));
  MOCAP_RETURN_IF_ERROR(learned.Validate().WithContext("silhouettes: learned-model options"));
  if (learn_frames < 1) return InvalidArgument("silhouettes: learn_frames must be >= 1");
  if (lossy_refine_band < 0 || lossy_refine_band > 10) {
    return InvalidArgument("silhouettes: lossy_refine_band must be in [0, 10] px");
  }
  return repair.Validate().WithContext("silhouettes: repair");
}

Status MaskRepairOptions::Validate() const {
  if (!(voxel_size >= 0.002 && voxel_size <= 0.1)) {
    return InvalidArgument("voxel_size = " + std::to_string(voxel_size) +
                           " m must be in [0.002, 0.1]");
  }
  if (tolerance < 1) {
    return InvalidArgument("tolerance = " + std::to_string(tolerance) + " must be >= 1");
  }
  if (bins < 4 || bins > 64) {
    return InvalidArgument("bins = " + std::to_string(bins) + " must be in [4, 64]");
  }
  if (!(min_likelihood_ratio > 1) || !std::isfinite(min_likelihood_ratio)) {
    return InvalidArgument("min_likelihood_ratio = " + std::to_string(min_likelihood_ratio) +
                           " must be > 1");
  }
  if (!(outline_close >= 0 && outline_close <= 0.5)) {
    return InvalidArgument("outline_close = " + std::to_string(outline_close) +
                           " must be in [0, 0.5]");
  }
  if (open_radius < 0 || open_radius > 50) {
    return InvalidArgument("open_radius = " + std::to_string(open_radius) +
                           " px must be in [0, 50]");
  }
  if (!(min_part_fraction >= 0 && min_part_fraction <= 1)) {
    return InvalidArgument("min_part_fraction = " + std::to_string(min_part_fraction) +
                           " must be in [0, 1]");
  }
  return Status::Ok();
}

namespace {

// Whether camera `cam`'s frames are lossy-compressed: a video, or JPEG images.
bool IsLossy(const Capture& capture, int cam) {
  if (capture.is_video(cam) || capture.num_frames() == 0) return true;
  std::string ext = capture.ImagePath(cam, 0).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  return ext == ".jpg" || ext == ".jpeg";
}

}  // namespace

struct SilhouetteSource::Impl {
  const Capture* capture = nullptr;
  SilhouetteStageOptions options;
  std::vector<cv::Mat> plates;                   // empty where the camera uses a learned model
  std::vector<SilhouetteOptions> plate_options;  // per camera: options.plate, refined if lossy
  std::vector<std::unique_ptr<BackgroundModel>> models;
  std::vector<std::string> methods;
};

SilhouetteSource::SilhouetteSource(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SilhouetteSource::~SilhouetteSource() = default;

Result<std::unique_ptr<SilhouetteSource>> SilhouetteSource::Create(
    const Capture& capture, const SilhouetteStageOptions& options, const Progress& progress) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  impl->capture = &capture;
  impl->options = options;
  const int nc = capture.num_cameras();
  impl->plates.resize(nc);
  impl->plate_options.assign(nc, options.plate);
  impl->models.resize(nc);
  impl->methods.resize(nc);
  for (int c = 0; c < nc; ++c) {
    const std::string& name = capture.cameras()[c].name;
    const bool lossy = IsLossy(capture, c);
    if (lossy && impl->plate_options[c].refine_band == 0) {
      impl->plate_options[c].refine_band = options.lossy_refine_band;
    }
    if (options.use_plates && capture.has_background(c)) {
      MOCAP_ASSIGN_OR_RETURN(impl->plates[c], capture.Background(c));
      impl->methods[c] = "plate";
      continue;
    }
    // The capture frames to sample from: the recording's, or the selected ones.
    const int first = options.learn_from_selection ? 0 : capture.recording_first();
    const int n = options.learn_from_selection
                      ? capture.num_frames()
                      : capture.recording_end() - capture.recording_first();
    const int samples = std::min(n, options.learn_frames);
    // A model that remembers exactly the frames it learns from: a longer history dilutes them
    // with the initial state.
    BackgroundModelOptions learned = options.learned;
    learned.history = std::max(1, samples);
    if (lossy && learned.clean.refine_band == 0) {
      learned.clean.refine_band = options.lossy_refine_band;
    }
    MOCAP_ASSIGN_OR_RETURN(impl->models[c], BackgroundModel::Create(learned));
    int learned_from = 0;
    Status unread;  // the first frame outside the selection that could not be read
    for (int s = 0; s < samples; ++s) {
      if (progress.Cancelled()) return Cancelled("silhouettes: cancelled");
      const int k =
          samples > 1 ? static_cast<int>(static_cast<long>(s) * (n - 1) / (samples - 1)) : 0;
      Result<cv::Mat> image =
          options.learn_from_selection ? capture.Image(c, k) : capture.RecordingImage(c, first + k);
      if (!image.ok()) {
        // A selected frame must read (Open checked its file); one outside the selection may be
        // what the selection leaves out on purpose, and is skipped.
        const std::vector<int>& selected = capture.frame_indices();
        if (options.learn_from_selection ||
            std::binary_search(selected.begin(), selected.end(), first + k)) {
          return image.status();
        }
        if (unread.ok()) unread = image.status();
        continue;
      }
      MOCAP_RETURN_IF_ERROR(impl->models[c]->Learn(*image).WithContext("camera " + name));
      ++learned_from;
    }
    if (learned_from == 0) {
      return unread.WithContext("camera " + name + ": no frame to learn a background from");
    }
    // Before the next camera: a model that keeps its frames releases them here.
    MOCAP_RETURN_IF_ERROR(impl->models[c]->Finish().WithContext("camera " + name));
    impl->methods[c] = "learned";
    progress.Report(
        "background", static_cast<double>(c + 1) / nc,
        "camera " + name + ": learned from " + std::to_string(learned_from) + " frames" +
            (options.learn_from_selection ? "" : " of the recording's " + std::to_string(n)));
  }
  return std::unique_ptr<SilhouetteSource>(new SilhouetteSource(std::move(impl)));
}

const std::string& SilhouetteSource::method(int cam) const { return impl_->methods[cam]; }

Result<cv::Mat> SilhouetteSource::Mask(int cam, int k, cv::Mat* image_out) {
  MOCAP_ASSIGN_OR_RETURN(const cv::Mat image, impl_->capture->Image(cam, k));
  if (image_out != nullptr) *image_out = image;
  const std::string where = "camera " + impl_->capture->cameras()[cam].name + ", frame " +
                            std::to_string(impl_->capture->frame_index(k));
  if (!impl_->plates[cam].empty()) {
    auto mask = SilhouetteFromPlate(image, impl_->plates[cam], impl_->plate_options[cam]);
    if (!mask.ok()) return mask.status().WithContext(where);
    return mask;
  }
  auto mask = impl_->models[cam]->Mask(image);
  if (!mask.ok()) return mask.status().WithContext(where);
  return mask;
}

Result<SilhouetteStageReport> WriteSilhouettes(const Capture& capture,
                                               const SilhouetteStageOptions& options,
                                               const fs::path& out_dir, const Progress& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  // Frame by frame, all views at once: the masks the other stages use, repaired by the views.
  MOCAP_ASSIGN_OR_RETURN(const std::unique_ptr<FrameMasks> masks,
                         FrameMasks::Create(capture, MaskSource::kImages, options, progress));
  SilhouetteStageReport report;
  const int nc = capture.num_cameras(), nf = capture.num_frames();
  std::vector<fs::path> dirs(nc);
  std::vector<double> iou_sum(nc, 0.0);
  std::vector<int> iou_count(nc, 0);
  for (int c = 0; c < nc; ++c) {
    const std::string& name = capture.cameras()[c].name;
    dirs[c] = out_dir / "masks" / name;
    std::error_code ec;
    fs::create_directories(dirs[c], ec);
    if (ec) return Internal(dirs[c].string() + ": cannot create folder: " + ec.message());
    SilhouetteCameraReport cr;
    cr.camera = name;
    cr.method = masks->method(c);
    report.cameras.push_back(cr);
  }
  for (int k = 0; k < nf; ++k) {
    if (progress.Cancelled()) return Cancelled("silhouettes: cancelled");
    std::vector<int> restored;
    MOCAP_ASSIGN_OR_RETURN(const std::vector<cv::Mat> frame, masks->Masks(k, false, &restored));
    char file[32];
    std::snprintf(file, sizeof(file), "%06d.png", capture.frame_index(k));
    for (int c = 0; c < nc; ++c) {
      SilhouetteCameraReport& cr = report.cameras[c];
      if (!cv::imwrite((dirs[c] / file).string(), frame[c])) {
        return Internal((dirs[c] / file).string() + ": cannot write");
      }
      cr.mean_area += cv::countNonZero(frame[c]) / static_cast<double>(nf);
      cr.pixels_restored += restored[c];
      const fs::path truth = capture.dir() / "truth" / "masks" / cr.camera / file;
      if (fs::exists(truth)) {
        const cv::Mat t = cv::imread(truth.string(), cv::IMREAD_GRAYSCALE);
        if (!t.empty()) {
          iou_sum[c] += MaskIoU(frame[c], t);
          ++iou_count[c];
        }
      }
      ++cr.frames;
    }
    progress.Report("silhouettes", (k + 1.0) / nf,
                    "frame " + std::to_string(capture.frame_index(k)));
  }
  for (int c = 0; c < nc; ++c) {
    if (iou_count[c] > 0) report.cameras[c].mean_truth_iou = iou_sum[c] / iou_count[c];
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

}  // namespace mocap
