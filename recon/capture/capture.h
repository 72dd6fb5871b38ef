// A capture folder (DESIGN.md, "Capture folder (input)"), opened and checked once, then read
// frame by frame.
//
//   CAPTURE/intri.yml, extri.yml       calibration (ReadCaptureCalibration)
//   CAPTURE/images/<cam>/000000.jpg    frames as images (.jpg, .jpeg, .png), in file-name order;
//                                      numeric names must be consecutive
//   CAPTURE/videos/<cam>.mp4           or frames as a video (.mp4, .avi, .mkv, .mov), when the
//                                      camera has no images/<cam>/ folder
//   CAPTURE/masks/<cam>/000000.png     optional silhouettes (0 background, > 0 person)
//   CAPTURE/background/<cam>.png       optional clean plates (.jpg, .jpeg, .png)
//   CAPTURE/capture.json               optional:
//     {"fps": 30.0,                    frames per second (> 0)
//      "up": "z",                      world up axis, "z" or "y"
//      "floor": [0, 0, 1, 0],          floor plane a x + b y + c z + d = 0 (metres)
//      "frame_range": [0, 120],        the capture's frames [first, end)
//      "offsets": {"01": 2},           per camera: its file n + offset shows capture frame n
//      "notes": "..."}                 free text
//     Other fields are not read: each gives a warning (warnings()), with the known field it is
//     closest to ("frame_offsets": did you mean "offsets"?); "format" and "image_format", which
//     mocap synth writes, are known and not read.
//
// Capture frame n of camera c is its file (or video frame) number n + offset(c), counted from 0
// in file-name order. Open() checks everything a run depends on before any frame is decoded:
// the calibration, each selected camera's images or video, the frame range against every
// camera's frames and masks, the first frame's size of every camera against the calibration, the
// masks' and background plates' sizes, capture.json, and that every selected frame's image and
// mask file is whole (on its first and last bytes: a JPEG's end-of-image marker, a PNG's IEND
// chunk). Frames are then decoded on demand, so a long capture never has to fit in memory; a file
// damaged inside, or changed after opening, is an error where it is read.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct CaptureOptions {
  // First capture frame to read; default -1 = the capture's first (capture.json's frame_range[0],
  // else the first frame every selected camera has).
  int first_frame = -1;
  // One past the last capture frame to read; default -1 = the capture's end (capture.json's
  // frame_range[1], else the end of the shortest selected camera).
  int end_frame = -1;
  int frame_step = 1;  // read every frame_step-th frame from first_frame, >= 1; default 1
  // Cameras to read, by calibration name; default empty = every camera of the calibration. The
  // cameras keep the calibration's order whatever the order here.
  std::vector<std::string> cameras;
  bool require_masks = false;  // fail when the capture has no masks/ folder; default false

  // OK, or an error naming the field: frames >= -1, end > first when both are given,
  // frame_step >= 1, camera names non-empty and unique.
  Status Validate() const;
};

enum class UpAxis { kZ, kY };

class Capture {
 public:
  // Opens and checks the capture folder `dir` (see the file comment). Every error names the file,
  // the camera, the frame and the field at fault, as applicable.
  static Result<Capture> Open(const std::filesystem::path& dir, const CaptureOptions& options = {});

  Capture(Capture&&) noexcept;
  Capture& operator=(Capture&&) noexcept;
  ~Capture();

  const std::filesystem::path& dir() const { return dir_; }
  // The selected cameras, in the calibration's order; `cam` below indexes this list.
  const std::vector<Camera>& cameras() const { return cameras_; }
  int num_cameras() const { return static_cast<int>(cameras_.size()); }
  std::vector<std::string> camera_names() const;
  // Index in cameras() of the camera named `name`, or NotFound.
  Result<int> CameraIndex(const std::string& name) const;

  // The selected frames; `k` below indexes this list, 0 <= k < num_frames().
  int num_frames() const { return static_cast<int>(frames_.size()); }
  // Capture frame numbers of the selected frames, increasing.
  const std::vector<int>& frame_indices() const { return frames_; }
  int frame_index(int k) const { return frames_.at(k); }
  // The recording's frames, [recording_first(), recording_end()): capture.json's frame_range,
  // else the frames every selected camera has, whatever the options select from them.
  int recording_first() const { return recording_first_; }
  int recording_end() const { return recording_end_; }

  double fps() const { return fps_; }     // capture.json's, else the first video's, else 30
  UpAxis up_axis() const { return up_; }  // capture.json's, default z
  // Floor plane (a, b, c, d) with a unit normal (a, b, c) pointing up: a x + b y + c z + d = 0 in
  // the world, metres. capture.json's, else z = 0 (up z) or y = 0 (up y).
  const Eigen::Vector4d& floor_plane() const { return floor_; }
  const std::string& notes() const { return notes_; }  // capture.json's notes, default empty
  // What Open() found questionable but not wrong enough to stop (capture.json fields it does not
  // read), each naming the file and field; empty when all is well.
  const std::vector<std::string>& warnings() const { return warnings_; }
  // The offset of camera `cam` (capture.json's offsets), default 0.
  int frame_offset(int cam) const;
  // Whether camera `cam` reads a video (else an image folder).
  bool is_video(int cam) const;

  bool has_masks() const { return has_masks_; }  // masks/ exists (then every camera has masks)
  // Whether every selected camera has a background plate.
  bool has_backgrounds() const;
  bool has_background(int cam) const;

  // Frame k of camera `cam`: 8-bit BGR, the calibration's size. Image folders are decoded with a
  // check for truncated files; videos are read sequentially, seeking only when frames are skipped
  // or revisited. Errors (DataLoss for unreadable, truncated or wrongly sized frames and videos
  // that end early) name the camera, the capture frame and the file. Safe to call from several
  // threads; calls for one video camera are serialised.
  Result<cv::Mat> Image(int cam, int k) const;
  // Capture frame `frame` of camera `cam`, selected or not, as Image() reads it (a background
  // learned from the whole recording reads frames outside the selection). Open() checked the
  // selected frames' files only: OutOfRange when the camera has no such frame, DataLoss for a
  // file that does not decode.
  Result<cv::Mat> RecordingImage(int cam, int frame) const;
  // The mask of frame k of camera `cam`: 8-bit, one channel, as stored (0 background, > 0
  // person), the calibration's size. FailedPrecondition when the capture has no masks.
  Result<cv::Mat> Mask(int cam, int k) const;
  // The background plate of camera `cam`: 8-bit BGR, the calibration's size (a copy of the plate
  // decoded by Open()). NotFound when the camera has none.
  Result<cv::Mat> Background(int cam) const;

  // The file frame k of camera `cam` is read from (the video for video cameras).
  std::filesystem::path ImagePath(int cam, int k) const;
  // The mask file of frame k of camera `cam`; empty without masks.
  std::filesystem::path MaskPath(int cam, int k) const;

 private:
  struct Source;  // one camera's files, video reader and its lock
  Capture();

  Status CheckCamIndex(int cam, int k) const;

  std::filesystem::path dir_;
  std::vector<Camera> cameras_;
  std::vector<std::unique_ptr<Source>> sources_;  // parallel to cameras_
  std::vector<int> frames_;
  int recording_first_ = 0, recording_end_ = 0;
  double fps_ = 30.0;
  UpAxis up_ = UpAxis::kZ;
  Eigen::Vector4d floor_ = Eigen::Vector4d(0, 0, 1, 0);
  std::string notes_;
  std::vector<std::string> warnings_;
  bool has_masks_ = false;
};

}  // namespace mocap
