#include "recon/silhouette/silhouette_stage.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>

#include <opencv2/imgcodecs.hpp>

namespace mocap {

namespace fs = std::filesystem;

Status SilhouetteStageOptions::Validate() const {
  MOCAP_RETURN_IF_ERROR(plate.Validate().WithContext("silhouettes: plate options"));
  MOCAP_RETURN_IF_ERROR(learned.Validate().WithContext("silhouettes: learned-model options"));
  if (learn_frames < 1) return InvalidArgument("silhouettes: learn_frames must be >= 1");
  if (lossy_refine_band < 0 || lossy_refine_band > 10) {
    return InvalidArgument("silhouettes: lossy_refine_band must be in [0, 10] px");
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
    const int n = capture.num_frames();
    const int samples = std::min(n, options.learn_frames);
    // A model that remembers exactly the frames it learns from: a longer history dilutes them
    // with the initial state.
    BackgroundModelOptions learned = options.learned;
    learned.history = std::max(1, samples);
    if (lossy && learned.clean.refine_band == 0) {
      learned.clean.refine_band = options.lossy_refine_band;
    }
    MOCAP_ASSIGN_OR_RETURN(impl->models[c], BackgroundModel::Create(learned));
    for (int s = 0; s < samples; ++s) {
      if (progress.Cancelled()) return Cancelled("silhouettes: cancelled");
      const int k =
          samples > 1 ? static_cast<int>(static_cast<long>(s) * (n - 1) / (samples - 1)) : 0;
      MOCAP_ASSIGN_OR_RETURN(const cv::Mat image, capture.Image(c, k));
      MOCAP_RETURN_IF_ERROR(impl->models[c]->Learn(image).WithContext("camera " + name));
    }
    // Before the next camera: a model that keeps its frames releases them here.
    MOCAP_RETURN_IF_ERROR(impl->models[c]->Finish().WithContext("camera " + name));
    impl->methods[c] = "learned";
    progress.Report("background", static_cast<double>(c + 1) / nc,
                    "camera " + name + ": learned from " + std::to_string(samples) + " frames");
  }
  return std::unique_ptr<SilhouetteSource>(new SilhouetteSource(std::move(impl)));
}

const std::string& SilhouetteSource::method(int cam) const { return impl_->methods[cam]; }

Result<cv::Mat> SilhouetteSource::Mask(int cam, int k) {
  MOCAP_ASSIGN_OR_RETURN(const cv::Mat image, impl_->capture->Image(cam, k));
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
  MOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SilhouetteSource> source,
                         SilhouetteSource::Create(capture, options, progress));
  SilhouetteStageReport report;
  const int nc = capture.num_cameras(), nf = capture.num_frames();
  for (int c = 0; c < nc; ++c) {
    const std::string& name = capture.cameras()[c].name;
    const fs::path dir = out_dir / "masks" / name;
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) return Internal(dir.string() + ": cannot create folder: " + ec.message());
    SilhouetteCameraReport cr;
    cr.camera = name;
    cr.method = source->method(c);
    double iou_sum = 0;
    int iou_count = 0;
    for (int k = 0; k < nf; ++k) {
      if (progress.Cancelled()) return Cancelled("silhouettes: cancelled");
      MOCAP_ASSIGN_OR_RETURN(const cv::Mat mask, source->Mask(c, k));
      char file[32];
      std::snprintf(file, sizeof(file), "%06d.png", capture.frame_index(k));
      if (!cv::imwrite((dir / file).string(), mask)) {
        return Internal((dir / file).string() + ": cannot write");
      }
      cr.mean_area += cv::countNonZero(mask) / static_cast<double>(nf);
      const fs::path truth = capture.dir() / "truth" / "masks" / name / file;
      if (fs::exists(truth)) {
        const cv::Mat t = cv::imread(truth.string(), cv::IMREAD_GRAYSCALE);
        if (!t.empty()) {
          iou_sum += MaskIoU(mask, t);
          ++iou_count;
        }
      }
      ++cr.frames;
      progress.Report("silhouettes", (c * nf + k + 1.0) / (static_cast<double>(nc) * nf),
                      "camera " + name + ", frame " + std::to_string(capture.frame_index(k)));
    }
    if (iou_count > 0) cr.mean_truth_iou = iou_sum / iou_count;
    report.cameras.push_back(cr);
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

}  // namespace mocap
