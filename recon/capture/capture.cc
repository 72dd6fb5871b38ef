#include "recon/capture/capture.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "recon/camera/calibration_io.h"

namespace mocap {

namespace fs = std::filesystem;

struct Capture::Source {
  std::string name;
  int offset = 0;                // file frame = capture frame + offset
  bool video = false;            // frames from video_path, else from images
  std::vector<fs::path> images;  // image files in frame order
  fs::path video_path;
  int video_frames = 0;         // frames the video reports
  std::vector<fs::path> masks;  // mask files in frame order; empty without masks
  fs::path background_path;     // empty without a plate
  cv::Mat background;           // the decoded plate

  std::mutex mutex;
  std::unique_ptr<cv::VideoCapture> reader;  // guarded by mutex
  int next_frame = 0;                        // guarded by mutex: the file frame read() returns
};

namespace {

constexpr const char* kImageExtensions[] = {".jpg", ".jpeg", ".png"};
constexpr const char* kVideoExtensions[] = {".mp4", ".avi", ".mkv", ".mov"};
// Forward gaps up to this many frames are skipped by grabbing instead of seeking: grabbing is
// exact in every container, and for short gaps no slower than a seek (which decodes forward from
// the previous key frame anyway).
constexpr int kMaxGrabGap = 32;

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool HasExtension(const fs::path& p, const char* const* begin, const char* const* end) {
  const std::string ext = Lower(p.extension().string());
  return std::find_if(begin, end, [&](const char* e) { return ext == e; }) != end;
}

bool IsImageFile(const fs::path& p) {
  return HasExtension(p, std::begin(kImageExtensions), std::end(kImageExtensions));
}

std::string SizeString(int width, int height) {
  return std::to_string(width) + "x" + std::to_string(height);
}

// "camera 01: frame 3: /capture/images/01/000003.jpg" — the context of messages about one frame
// (frame < 0: none; empty file: none).
std::string Context(const std::string& camera, int frame, const fs::path& file) {
  std::string s = "camera " + camera;
  if (frame >= 0) s += ": frame " + std::to_string(frame);
  if (!file.empty()) s += ": " + file.string();
  return s;
}

// Context() + ": ", the prefix of a message.
std::string Where(const std::string& camera, int frame, const fs::path& file) {
  return Context(camera, frame, file) + ": ";
}

bool AllDigits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return std::isdigit(static_cast<unsigned char>(c)) != 0;
  });
}

// The image files of a folder in file-name order. Numeric names must be consecutive, because a
// missing file would otherwise shift every later frame of the camera silently.
Status ListImages(const std::string& camera, const fs::path& folder, std::vector<fs::path>* files) {
  files->clear();
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_regular_file(ec) && IsImageFile(it->path())) files->push_back(it->path());
  }
  if (ec) return DataLoss(Where(camera, -1, folder) + "cannot be listed: " + ec.message());
  std::sort(files->begin(), files->end(),
            [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
  if (files->empty()) {
    return NotFound(Where(camera, -1, folder) + "no .jpg, .jpeg or .png files");
  }
  const bool numeric = std::all_of(files->begin(), files->end(), [](const fs::path& p) {
    return AllDigits(p.stem().string()) && p.stem().string().size() < 10;
  });
  if (!numeric) return Status::Ok();
  for (size_t i = 1; i < files->size(); ++i) {
    const long prev = std::stol((*files)[i - 1].stem().string());
    const long cur = std::stol((*files)[i].stem().string());
    if (cur != prev + 1) {
      return InvalidArgument(Where(camera, -1, folder) + "file numbers are not consecutive: " +
                             (*files)[i - 1].filename().string() + " is followed by " +
                             (*files)[i].filename().string());
    }
  }
  return Status::Ok();
}

Status ReadBytes(const fs::path& file, std::vector<uchar>* bytes) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return NotFound("cannot be opened");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) return DataLoss("cannot be read");
  in.seekg(0, std::ios::beg);
  bytes->resize(static_cast<size_t>(size));
  if (size > 0) in.read(reinterpret_cast<char*>(bytes->data()), size);
  if (!in) return DataLoss("cannot be read");
  return Status::Ok();
}

// OpenCV's JPEG decoder fills a truncated file's missing rows with grey and returns the image with
// only a warning, so completeness is checked on the bytes: a JPEG ends with the end-of-image
// marker FF D9 (some writers pad a few bytes after it; the marker cannot occur inside
// entropy-coded data, where FF is always followed by 00 or a restart marker), and a PNG ends with
// its IEND chunk.
// On a file's size and its first and last bytes (head: at least its first 8, tail: up to its
// last 32, fewer only when the file is shorter).
Status CheckComplete(size_t size, const uchar* head, size_t head_n, const uchar* tail,
                     size_t tail_n) {
  if (size == 0) return DataLoss("empty file");
  if (head_n >= 3 && head[0] == 0xFF && head[1] == 0xD8 && head[2] == 0xFF) {
    for (size_t i = 0; i + 1 < tail_n; ++i) {
      if (tail[i] == 0xFF && tail[i + 1] == 0xD9) return Status::Ok();
    }
    return DataLoss("truncated JPEG (no end-of-image marker)");
  }
  static const uchar kPngSignature[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  if (head_n >= 8 && std::equal(kPngSignature, kPngSignature + 8, head)) {
    static const uchar kIend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82};
    if (size >= 8 + 12 && tail_n >= 12 && std::equal(kIend, kIend + 12, tail + tail_n - 12)) {
      return Status::Ok();
    }
    return DataLoss("truncated PNG (no IEND chunk at the end)");
  }
  return DataLoss("not a JPEG or PNG file");
}

constexpr size_t kTailBytes = 32;

Status CheckComplete(const std::vector<uchar>& b) {
  const size_t tail = std::min(b.size(), kTailBytes);
  return CheckComplete(b.size(), b.data(), std::min<size_t>(b.size(), 8),
                       b.data() + b.size() - tail, tail);
}

// The same check without reading the whole file: its first 8 and last 32 bytes.
Status CheckFileComplete(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return DataLoss("cannot be opened");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) return DataLoss("cannot be read");
  uchar head[8] = {0}, tail[kTailBytes] = {0};
  const size_t head_n = std::min<size_t>(static_cast<size_t>(size), sizeof(head));
  const size_t tail_n = std::min<size_t>(static_cast<size_t>(size), kTailBytes);
  in.seekg(0, std::ios::beg);
  in.read(reinterpret_cast<char*>(head), static_cast<std::streamsize>(head_n));
  in.seekg(size - static_cast<std::streamoff>(tail_n), std::ios::beg);
  in.read(reinterpret_cast<char*>(tail), static_cast<std::streamsize>(tail_n));
  if (!in) return DataLoss("cannot be read");
  return CheckComplete(static_cast<size_t>(size), head, head_n, tail, tail_n);
}

// Reads and decodes an image file (flags: cv::IMREAD_COLOR or cv::IMREAD_GRAYSCALE), detecting
// truncated files. Messages do not name the file: the caller adds it with the camera and frame.
Result<cv::Mat> DecodeImage(const fs::path& file, int flags) {
  std::vector<uchar> bytes;
  MOCAP_RETURN_IF_ERROR(ReadBytes(file, &bytes));
  MOCAP_RETURN_IF_ERROR(CheckComplete(bytes));
  cv::Mat image;
  try {
    image = cv::imdecode(bytes, flags);
  } catch (const cv::Exception& e) {
    return DataLoss(std::string("cannot be decoded: ") + e.what());
  }
  if (image.empty()) return DataLoss("cannot be decoded");
  if (image.depth() != CV_8U) {
    return DataLoss("expected 8 bits per channel, got depth " + std::to_string(image.depth()));
  }
  return image;
}

Status CheckSize(const cv::Mat& image, const Camera& camera, const char* what) {
  if (image.cols == camera.width && image.rows == camera.height) return Status::Ok();
  return InvalidArgument(std::string(what) + " size " + SizeString(image.cols, image.rows) +
                         " does not match the calibration's " +
                         SizeString(camera.width, camera.height));
}

struct CaptureJson {
  bool has_fps = false;
  double fps = 0;
  bool has_up = false;
  UpAxis up = UpAxis::kZ;
  bool has_floor = false;
  Eigen::Vector4d floor = Eigen::Vector4d::Zero();
  bool has_range = false;
  int first = 0;
  int end = 0;
  std::map<std::string, int> offsets;
  std::string notes;
  std::vector<std::string> warnings;  // fields not read
};

// Edits (insertions, deletions, substitutions) between two strings.
size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

std::string JsonKind(const nlohmann::json& j) {
  if (j.is_number_integer()) return "an integer";
  if (j.is_number()) return "a number";
  if (j.is_string()) return "a string";
  if (j.is_boolean()) return "a boolean";
  if (j.is_array()) return "an array";
  if (j.is_object()) return "an object";
  return "null";
}

bool FitsInt(const nlohmann::json& j) {
  if (!j.is_number_integer()) return false;
  if (j.is_number_unsigned()) return j.get<uint64_t>() <= static_cast<uint64_t>(INT32_MAX);
  const int64_t v = j.get<int64_t>();
  return v >= INT32_MIN && v <= INT32_MAX;
}

Status ReadCaptureJson(const fs::path& file, const std::set<std::string>& camera_names,
                       CaptureJson* out) {
  const std::string where = file.string() + ": ";
  std::ifstream in(file, std::ios::binary);
  if (!in) return NotFound(where + "cannot be opened");
  std::ostringstream content;
  content << in.rdbuf();
  const std::string text = content.str();
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    // The line of the error, from the byte offset nlohmann reports (1-based, past the fault).
    const size_t byte = std::min<size_t>(e.byte > 0 ? e.byte - 1 : 0, text.size());
    const int line = 1 + static_cast<int>(std::count(text.begin(), text.begin() + byte, '\n'));
    return InvalidArgument(where + "line " + std::to_string(line) +
                           ": not valid JSON: " + e.what());
  }
  if (!j.is_object()) return InvalidArgument(where + "expected a JSON object, got " + JsonKind(j));
  auto field_error = [&](const std::string& field, const std::string& expected,
                         const nlohmann::json& got) {
    return InvalidArgument(where + field + ": expected " + expected + ", got " + JsonKind(got) +
                           " " + got.dump());
  };
  if (j.contains("fps")) {
    const auto& v = j["fps"];
    if (!v.is_number() || !std::isfinite(v.get<double>()) || v.get<double>() <= 0) {
      return field_error("fps", "a positive number", v);
    }
    out->has_fps = true;
    out->fps = v.get<double>();
  }
  if (j.contains("up")) {
    const auto& v = j["up"];
    const std::string s = v.is_string() ? Lower(v.get<std::string>()) : "";
    if (s != "z" && s != "y") return field_error("up", "\"z\" or \"y\"", v);
    out->has_up = true;
    out->up = s == "z" ? UpAxis::kZ : UpAxis::kY;
  }
  if (j.contains("floor")) {
    const auto& v = j["floor"];
    bool ok = v.is_array() && v.size() == 4;
    for (size_t i = 0; ok && i < 4; ++i) {
      ok = v[i].is_number() && std::isfinite(v[i].get<double>());
      if (ok) out->floor[static_cast<int>(i)] = v[i].get<double>();
    }
    if (!ok) return field_error("floor", "an array of 4 finite numbers [a, b, c, d]", v);
    const double norm = out->floor.head<3>().norm();
    if (!(norm > 1e-12)) return field_error("floor", "a plane with a non-zero normal (a, b, c)", v);
    out->floor /= norm;
    out->has_floor = true;
  }
  if (j.contains("frame_range")) {
    const auto& v = j["frame_range"];
    if (!v.is_array() || v.size() != 2 || !FitsInt(v[0]) || !FitsInt(v[1]) || v[0].get<int>() < 0 ||
        v[1].get<int>() <= v[0].get<int>()) {
      return field_error("frame_range", "[first, end) as 2 integers with 0 <= first < end", v);
    }
    out->has_range = true;
    out->first = v[0].get<int>();
    out->end = v[1].get<int>();
  }
  if (j.contains("offsets")) {
    const auto& v = j["offsets"];
    if (!v.is_object()) return field_error("offsets", "an object {camera: frames}", v);
    for (const auto& [name, value] : v.items()) {
      if (!camera_names.count(name)) {
        return InvalidArgument(where + "offsets: camera " + name + " is not in the calibration");
      }
      if (!FitsInt(value)) return field_error("offsets: " + name, "an integer", value);
      out->offsets[name] = value.get<int>();
    }
  }
  if (j.contains("notes")) {
    const auto& v = j["notes"];
    if (!v.is_string()) return field_error("notes", "a string", v);
    out->notes = v.get<std::string>();
  }
  // Fields not read: most likely a misspelt one, whose setting would be lost without a word.
  const std::vector<std::string> read = {"fps", "up", "floor", "frame_range", "offsets", "notes"};
  const std::vector<std::string> known_unread = {"format", "image_format"};
  std::string read_list;
  for (const std::string& name : read) read_list += (read_list.empty() ? "" : ", ") + name;
  for (const auto& [key, value] : j.items()) {
    if (std::find(read.begin(), read.end(), key) != read.end() ||
        std::find(known_unread.begin(), known_unread.end(), key) != known_unread.end()) {
      continue;
    }
    std::string closest;
    size_t best = 3;  // a suggestion only within 2 edits, or where one name holds the other
    const std::string lower = Lower(key);
    for (const std::string& name : read) {
      const size_t d =
          lower.find(name) != std::string::npos || name.find(lower) != std::string::npos
              ? 1
              : EditDistance(lower, name);
      if (d < best) {
        best = d;
        closest = name;
      }
    }
    out->warnings.push_back(where + "field \"" + key + "\" is not read" +
                            (closest.empty() ? "" : " (did you mean \"" + closest + "\"?)") +
                            "; the fields read are " + read_list);
  }
  return Status::Ok();
}

std::string ListNames(const std::vector<Camera>& cameras) {
  std::string s;
  for (const Camera& c : cameras) s += (s.empty() ? "" : ", ") + c.name;
  return s;
}

// Opens a video and reads its frame count; counts by grabbing when the container does not say.
Status OpenVideo(const std::string& camera, const fs::path& path,
                 std::unique_ptr<cv::VideoCapture>* reader, int* frames, double* fps) {
  const std::string where = Where(camera, -1, path);
  try {
    *reader = std::make_unique<cv::VideoCapture>(path.string(), cv::CAP_ANY);
    if (!(*reader)->isOpened()) {
      return DataLoss(where + "cannot be opened as a video by this OpenCV build");
    }
    const double count = (*reader)->get(cv::CAP_PROP_FRAME_COUNT);
    *fps = (*reader)->get(cv::CAP_PROP_FPS);
    if (count >= 1 && std::isfinite(count)) {
      *frames = static_cast<int>(std::lround(count));
      return Status::Ok();
    }
    int n = 0;
    while ((*reader)->grab()) ++n;
    *frames = n;
    *reader = std::make_unique<cv::VideoCapture>(path.string(), cv::CAP_ANY);
    if (!(*reader)->isOpened()) return DataLoss(where + "cannot be reopened");
  } catch (const cv::Exception& e) {
    return DataLoss(where + "cannot be read as a video: " + e.what());
  }
  if (*frames == 0) return DataLoss(where + "the video has no frames");
  return Status::Ok();
}

}  // namespace

Status CaptureOptions::Validate() const {
  if (first_frame < -1) {
    return InvalidArgument("first_frame: expected >= 0 or -1 (the capture's first), got " +
                           std::to_string(first_frame));
  }
  if (end_frame < -1) {
    return InvalidArgument("end_frame: expected >= 0 or -1 (the capture's end), got " +
                           std::to_string(end_frame));
  }
  if (first_frame >= 0 && end_frame >= 0 && end_frame <= first_frame) {
    return InvalidArgument("end_frame: expected > first_frame " + std::to_string(first_frame) +
                           ", got " + std::to_string(end_frame));
  }
  if (frame_step < 1) {
    return InvalidArgument("frame_step: expected >= 1, got " + std::to_string(frame_step));
  }
  std::set<std::string> seen;
  for (const std::string& name : cameras) {
    if (name.empty()) return InvalidArgument("cameras: empty camera name");
    if (!seen.insert(name).second) return InvalidArgument("cameras: camera " + name + " twice");
  }
  return Status::Ok();
}

Capture::Capture() = default;
Capture::Capture(Capture&&) noexcept = default;
Capture& Capture::operator=(Capture&&) noexcept = default;
Capture::~Capture() = default;

Result<Capture> Capture::Open(const fs::path& dir, const CaptureOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate().WithContext("capture options"));
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return NotFound(dir.string() + ": capture folder does not exist");
  }
  MOCAP_ASSIGN_OR_RETURN(std::vector<Camera> calibration, ReadCaptureCalibration(dir));
  if (calibration.empty()) return InvalidArgument((dir / "intri.yml").string() + ": no cameras");

  std::set<std::string> calibration_names;
  for (const Camera& c : calibration) calibration_names.insert(c.name);
  CaptureJson json;
  const fs::path json_path = dir / "capture.json";
  if (fs::exists(json_path, ec)) {
    MOCAP_RETURN_IF_ERROR(ReadCaptureJson(json_path, calibration_names, &json));
  }

  Capture capture;
  capture.dir_ = dir;
  for (const std::string& name : options.cameras) {
    if (!calibration_names.count(name)) {
      return NotFound("camera " + name + " is not in the calibration (" +
                      (dir / "intri.yml").string() + " has " + ListNames(calibration) + ")");
    }
  }
  for (const Camera& c : calibration) {
    if (options.cameras.empty() || std::find(options.cameras.begin(), options.cameras.end(),
                                             c.name) != options.cameras.end()) {
      capture.cameras_.push_back(c);
    }
  }

  const fs::path masks_dir = dir / "masks";
  capture.has_masks_ = fs::is_directory(masks_dir, ec);
  if (options.require_masks && !capture.has_masks_) {
    return NotFound(masks_dir.string() + ": masks are required but the capture has none");
  }
  const fs::path background_dir = dir / "background";
  const bool has_background_dir = fs::is_directory(background_dir, ec);

  double video_fps = 0;
  for (const Camera& camera : capture.cameras_) {
    auto source = std::make_unique<Source>();
    Source& s = *source;
    s.name = camera.name;
    if (auto it = json.offsets.find(camera.name); it != json.offsets.end()) s.offset = it->second;
    const fs::path image_dir = dir / "images" / camera.name;
    if (fs::is_directory(image_dir, ec)) {
      MOCAP_RETURN_IF_ERROR(ListImages(camera.name, image_dir, &s.images));
    } else {
      for (const char* ext : kVideoExtensions) {
        const fs::path p = dir / "videos" / (camera.name + ext);
        if (fs::is_regular_file(p, ec)) {
          s.video_path = p;
          break;
        }
      }
      if (s.video_path.empty()) {
        return NotFound("camera " + camera.name + ": no images (" + image_dir.string() +
                        "/) and no video (" + (dir / "videos" / camera.name).string() +
                        ".mp4|.avi|.mkv|.mov)");
      }
      s.video = true;
      double fps = 0;
      MOCAP_RETURN_IF_ERROR(OpenVideo(camera.name, s.video_path, &s.reader, &s.video_frames, &fps));
      if (video_fps <= 0 && fps > 0 && std::isfinite(fps)) video_fps = fps;
    }
    if (capture.has_masks_) {
      const fs::path mask_dir = masks_dir / camera.name;
      if (!fs::is_directory(mask_dir, ec)) {
        return NotFound(Where(camera.name, -1, mask_dir) +
                        "no masks for this camera, though the capture has a masks/ folder");
      }
      MOCAP_RETURN_IF_ERROR(ListImages(camera.name, mask_dir, &s.masks));
      // Masks pair with images by position; numbered files must then start at the same number.
      if (!s.video) {
        const std::string image_stem = s.images.front().stem().string();
        const std::string mask_stem = s.masks.front().stem().string();
        if (AllDigits(image_stem) && AllDigits(mask_stem) && image_stem != mask_stem) {
          return InvalidArgument(Where(camera.name, -1, mask_dir) + "the masks start at " +
                                 s.masks.front().filename().string() + " but the images at " +
                                 s.images.front().filename().string());
        }
      }
    }
    if (has_background_dir) {
      for (const char* ext : kImageExtensions) {
        const fs::path p = background_dir / (camera.name + ext);
        if (fs::is_regular_file(p, ec)) {
          s.background_path = p;
          break;
        }
      }
      if (!s.background_path.empty()) {
        auto plate = DecodeImage(s.background_path, cv::IMREAD_COLOR);
        const std::string context = Context(camera.name, -1, s.background_path);
        if (!plate.ok()) return plate.status().WithContext(context + ": background plate");
        MOCAP_RETURN_IF_ERROR(CheckSize(*plate, camera, "background plate").WithContext(context));
        s.background = std::move(plate).value();
      }
    }
    capture.sources_.push_back(std::move(source));
  }

  // The frame range: capture.json's or the frames every camera has, narrowed by the options.
  int first = 0;
  int end = 0;
  if (json.has_range) {
    first = json.first;
    end = json.end;
  } else {
    bool any = false;
    for (const auto& s : capture.sources_) {
      const int count = s->video ? s->video_frames : static_cast<int>(s->images.size());
      const int cam_first = std::max(0, -s->offset);
      const int cam_end = count - s->offset;
      first = any ? std::max(first, cam_first) : cam_first;
      end = any ? std::min(end, cam_end) : cam_end;
      any = true;
    }
  }
  capture.recording_first_ = first;
  capture.recording_end_ = end;
  const std::string range_origin = json.has_range ? json_path.string() + "'s frame_range" : "";
  if (options.first_frame >= 0) {
    if (json.has_range && options.first_frame < first) {
      return OutOfRange("first_frame " + std::to_string(options.first_frame) + " is before " +
                        range_origin + " [" + std::to_string(json.first) + ", " +
                        std::to_string(json.end) + ")");
    }
    first = options.first_frame;
  }
  if (options.end_frame >= 0) {
    if (json.has_range && options.end_frame > end) {
      return OutOfRange("end_frame " + std::to_string(options.end_frame) + " is after " +
                        range_origin + " [" + std::to_string(json.first) + ", " +
                        std::to_string(json.end) + ")");
    }
    end = options.end_frame;
  }
  if (end <= first) {
    return OutOfRange("no frames to read: the frame range is [" + std::to_string(first) + ", " +
                      std::to_string(end) + ")" +
                      (json.has_range ? "" : " (the frames every selected camera has)"));
  }
  for (int f = first; f < end; f += options.frame_step) capture.frames_.push_back(f);
  const int last = capture.frames_.back();

  // Every camera has every selected frame (and its mask).
  for (size_t c = 0; c < capture.sources_.size(); ++c) {
    const Source& s = *capture.sources_[c];
    const int count = s.video ? s.video_frames : static_cast<int>(s.images.size());
    const fs::path where_files = s.video ? s.video_path : dir / "images" / s.name;
    const std::string offset_note =
        s.offset == 0 ? "" : " (offset " + std::to_string(s.offset) + ")";
    for (const int f : {first, last}) {
      const int file_frame = f + s.offset;
      if (file_frame < 0 || file_frame >= count) {
        return OutOfRange(Where(s.name, f, where_files) + "needs " +
                          (s.video ? "video frame " : "file number ") + std::to_string(file_frame) +
                          offset_note + ", but there are " + std::to_string(count) +
                          (s.video ? " frames" : " images"));
      }
      if (capture.has_masks_ && file_frame >= static_cast<int>(s.masks.size())) {
        return OutOfRange(Where(s.name, f, masks_dir / s.name) + "needs mask number " +
                          std::to_string(file_frame) + offset_note + ", but there are " +
                          std::to_string(s.masks.size()) + " masks");
      }
    }
  }

  // The first frame of every camera (and its mask) decodes at the calibration's size. This also
  // proves that each video decodes with this OpenCV build before any work is done.
  for (int c = 0; c < capture.num_cameras(); ++c) {
    MOCAP_ASSIGN_OR_RETURN(const cv::Mat image, capture.Image(c, 0));
    (void)image;
    if (capture.has_masks_) {
      MOCAP_ASSIGN_OR_RETURN(const cv::Mat mask, capture.Mask(c, 0));
      (void)mask;
    }
  }

  // Every selected frame's image file (and mask) is whole, checked on its first and last bytes
  // only, so that a file cut short (an interrupted copy or upload) is an error here, before any
  // work, and not in the middle of a run. A 142-frame, 8-camera capture with masks (2,272 files)
  // opens in 0.6 s with its files cached, 1.5 s cold, as it did without the check.
  for (int c = 0; c < capture.num_cameras(); ++c) {
    const Source& s = *capture.sources_[c];
    for (int k = 0; k < capture.num_frames(); ++k) {
      const int file_frame = capture.frames_[k] + s.offset;
      if (!s.video) {
        const fs::path& file = s.images[file_frame];
        MOCAP_RETURN_IF_ERROR(
            CheckFileComplete(file).WithContext(Context(s.name, capture.frames_[k], file)));
      }
      if (capture.has_masks_) {
        const fs::path& file = s.masks[file_frame];
        MOCAP_RETURN_IF_ERROR(
            CheckFileComplete(file).WithContext(Context(s.name, capture.frames_[k], file)));
      }
    }
  }

  if (json.has_up) capture.up_ = json.up;
  if (json.has_floor) {
    capture.floor_ = json.floor;
    const int up_index = capture.up_ == UpAxis::kZ ? 2 : 1;
    if (capture.floor_[up_index] < 0) capture.floor_ = -capture.floor_;  // the normal points up
  } else {
    capture.floor_ =
        capture.up_ == UpAxis::kZ ? Eigen::Vector4d(0, 0, 1, 0) : Eigen::Vector4d(0, 1, 0, 0);
  }
  capture.fps_ = json.has_fps ? json.fps : (video_fps > 0 ? video_fps : 30.0);
  capture.notes_ = json.notes;
  capture.warnings_ = json.warnings;
  return capture;
}

std::vector<std::string> Capture::camera_names() const {
  std::vector<std::string> names;
  for (const Camera& c : cameras_) names.push_back(c.name);
  return names;
}

Result<int> Capture::CameraIndex(const std::string& name) const {
  for (int c = 0; c < num_cameras(); ++c) {
    if (cameras_[c].name == name) return c;
  }
  return NotFound("camera " + name + " is not among the capture's cameras (" + ListNames(cameras_) +
                  ")");
}

int Capture::frame_offset(int cam) const { return sources_.at(cam)->offset; }
bool Capture::is_video(int cam) const { return sources_.at(cam)->video; }

bool Capture::has_backgrounds() const {
  if (sources_.empty()) return false;
  return std::all_of(sources_.begin(), sources_.end(),
                     [](const auto& s) { return !s->background.empty(); });
}

bool Capture::has_background(int cam) const { return !sources_.at(cam)->background.empty(); }

Status Capture::CheckCamIndex(int cam, int k) const {
  if (cam < 0 || cam >= num_cameras()) {
    return OutOfRange("camera index " + std::to_string(cam) + " is outside [0, " +
                      std::to_string(num_cameras()) + ")");
  }
  if (k < 0 || k >= num_frames()) {
    return OutOfRange("camera " + cameras_[cam].name + ": frame position " + std::to_string(k) +
                      " is outside [0, " + std::to_string(num_frames()) + ")");
  }
  return Status::Ok();
}

fs::path Capture::ImagePath(int cam, int k) const {
  const Source& s = *sources_.at(cam);
  if (s.video) return s.video_path;
  return s.images.at(static_cast<size_t>(frames_.at(k)) + static_cast<size_t>(s.offset));
}

fs::path Capture::MaskPath(int cam, int k) const {
  const Source& s = *sources_.at(cam);
  if (!has_masks_) return {};
  return s.masks.at(static_cast<size_t>(frames_.at(k)) + static_cast<size_t>(s.offset));
}

Result<cv::Mat> Capture::Image(int cam, int k) const {
  MOCAP_RETURN_IF_ERROR(CheckCamIndex(cam, k));
  return RecordingImage(cam, frames_[k]);
}

Result<cv::Mat> Capture::RecordingImage(int cam, int frame) const {
  if (cam < 0 || cam >= num_cameras()) {
    return OutOfRange("camera index " + std::to_string(cam) + " is outside [0, " +
                      std::to_string(num_cameras()) + ")");
  }
  Source& s = *sources_[cam];
  const Camera& camera = cameras_[cam];
  const int file_frame = frame + s.offset;
  const int count = s.video ? s.video_frames : static_cast<int>(s.images.size());
  if (file_frame < 0 || file_frame >= count) {
    return OutOfRange(Where(s.name, frame, s.video ? s.video_path : dir_ / "images" / s.name) +
                      "needs " + (s.video ? "video frame " : "file number ") +
                      std::to_string(file_frame) + ", but there are " + std::to_string(count) +
                      (s.video ? " frames" : " images"));
  }
  const fs::path file = s.video ? s.video_path : s.images[static_cast<size_t>(file_frame)];
  const std::string context = Context(camera.name, frame, file);
  const std::string where = context + ": ";
  cv::Mat image;
  if (!s.video) {
    auto decoded = DecodeImage(file, cv::IMREAD_COLOR);
    if (!decoded.ok()) return decoded.status().WithContext(context);
    image = std::move(decoded).value();
  } else {
    std::lock_guard<std::mutex> lock(s.mutex);
    try {
      if (!s.reader || !s.reader->isOpened()) {
        s.reader = std::make_unique<cv::VideoCapture>(file.string(), cv::CAP_ANY);
        s.next_frame = 0;
        if (!s.reader->isOpened()) return DataLoss(where + "cannot be opened as a video");
      }
      if (file_frame != s.next_frame) {
        if (file_frame > s.next_frame && file_frame - s.next_frame <= kMaxGrabGap) {
          while (s.next_frame < file_frame) {
            if (!s.reader->grab()) {
              const int read = s.next_frame;
              s.reader.reset();
              return DataLoss(where + "the video ends after " + std::to_string(read) +
                              " frames, though it reports " + std::to_string(s.video_frames));
            }
            ++s.next_frame;
          }
        } else {
          s.reader->set(cv::CAP_PROP_POS_FRAMES, file_frame);
          s.next_frame = file_frame;
        }
      }
      if (!s.reader->read(image) || image.empty()) {
        s.reader.reset();  // reopened on the next call
        return DataLoss(where + "the video ends before video frame " + std::to_string(file_frame) +
                        ", though it reports " + std::to_string(s.video_frames) + " frames");
      }
      ++s.next_frame;
    } catch (const cv::Exception& e) {
      s.reader.reset();
      return DataLoss(where + "cannot be decoded: " + e.what());
    }
    if (image.depth() != CV_8U) {
      return DataLoss(where + "expected 8 bits per channel, got depth " +
                      std::to_string(image.depth()));
    }
    if (image.channels() == 1) {
      cv::cvtColor(image, image, cv::COLOR_GRAY2BGR);
    } else if (image.channels() == 4) {
      cv::cvtColor(image, image, cv::COLOR_BGRA2BGR);
    }
  }
  MOCAP_RETURN_IF_ERROR(CheckSize(image, camera, "image").WithContext(context));
  return image;
}

Result<cv::Mat> Capture::Mask(int cam, int k) const {
  MOCAP_RETURN_IF_ERROR(CheckCamIndex(cam, k));
  const Camera& camera = cameras_[cam];
  if (!has_masks_) {
    return FailedPrecondition("camera " + camera.name + ": the capture has no masks (" +
                              (dir_ / "masks").string() + ")");
  }
  const fs::path file = MaskPath(cam, k);
  const std::string where = Context(camera.name, frames_[k], file);
  auto decoded = DecodeImage(file, cv::IMREAD_GRAYSCALE);
  if (!decoded.ok()) return decoded.status().WithContext(where);
  MOCAP_RETURN_IF_ERROR(CheckSize(*decoded, camera, "mask").WithContext(where));
  return decoded;
}

Result<cv::Mat> Capture::Background(int cam) const {
  if (cam < 0 || cam >= num_cameras()) {
    return OutOfRange("camera index " + std::to_string(cam) + " is outside [0, " +
                      std::to_string(num_cameras()) + ")");
  }
  const Source& s = *sources_[cam];
  if (s.background.empty()) {
    return NotFound("camera " + s.name + ": no background plate (" +
                    (dir_ / "background" / s.name).string() + ".jpg|.jpeg|.png)");
  }
  return s.background.clone();
}

}  // namespace mocap
