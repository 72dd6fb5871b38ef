#include "recon/capture/capture.h"

#include <gtest/gtest.h>

#include <fstream>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "recon/synth/synth_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

constexpr int kSize = 160;  // image width and height of the fixture, pixels
constexpr int kFrames = 3;

// A synthetic capture (4 cameras "00".."03", 160x160, 3 frames, JPEG images, PNG masks and
// background plates, capture.json with fps 30 and frame_range [0, 3)), written once; each test
// works on its own copy.
class CaptureTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    base_ = new fs::path(mocap::testing::ScratchDir("capture_base"));
    SynthOptions o;
    o.out_dir = *base_;
    o.num_frames = kFrames;
    o.rig.num_cameras = 4;
    o.rig.width = o.rig.height = kSize;
    o.rig.focal_length_px = 430.0 * kSize / 1024;
    o.write_truth_meshes = false;
    auto summary = WriteSyntheticCapture(o);
    ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  }
  static void TearDownTestSuite() {
    delete base_;
    base_ = nullptr;
  }

  // A fresh copy of the fixture.
  static fs::path Copy(const std::string& name) {
    const fs::path dir = mocap::testing::ScratchDir("capture_" + name);
    fs::copy(*base_, dir, fs::copy_options::recursive | fs::copy_options::overwrite_existing);
    return dir;
  }

  static fs::path* base_;
};

fs::path* CaptureTest::base_ = nullptr;

// Passes when `text` contains `part`.
::testing::AssertionResult Contains(const char* text_expr, const char* /*part_expr*/,
                                    const std::string& text, const std::string& part) {
  if (text.find(part) != std::string::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure()
         << text_expr << " is \"" << text << "\", which does not contain \"" << part << "\"";
}

void WriteText(const fs::path& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << text;
}

// Cuts a file to half its size, as an interrupted copy would.
void CutInHalf(const fs::path& p) { fs::resize_file(p, fs::file_size(p) / 2); }

// Largest absolute difference of two images of the same size and type (0 when equal).
double MaxDiff(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return 1e9;
  return cv::norm(a, b, cv::NORM_INF);
}

std::string Frame(int i) {
  char name[16];
  std::snprintf(name, sizeof(name), "%06d", i);
  return name;
}

Result<Capture> OpenWith(const fs::path& dir, CaptureOptions o = {}) {
  return Capture::Open(dir, o);
}

TEST_F(CaptureTest, OpensTheSyntheticCaptureAndReadsTheFiles) {
  auto capture = Capture::Open(*base_);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->camera_names(), (std::vector<std::string>{"00", "01", "02", "03"}));
  EXPECT_EQ(capture->num_frames(), kFrames);
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{0, 1, 2}));
  EXPECT_DOUBLE_EQ(capture->fps(), 30.0);
  EXPECT_EQ(capture->up_axis(), UpAxis::kZ);
  EXPECT_EQ(capture->floor_plane(), Eigen::Vector4d(0, 0, 1, 0));
  EXPECT_TRUE(capture->has_masks());
  EXPECT_TRUE(capture->has_backgrounds());
  EXPECT_FALSE(capture->notes().empty());
  for (int c = 0; c < capture->num_cameras(); ++c) {
    const std::string cam = capture->cameras()[c].name;
    EXPECT_FALSE(capture->is_video(c));
    EXPECT_EQ(capture->cameras()[c].width, kSize);
    for (int k = 0; k < capture->num_frames(); ++k) {
      // Exactly the pixels OpenCV decodes from the files.
      auto image = capture->Image(c, k);
      ASSERT_TRUE(image.ok()) << image.status().ToString();
      const fs::path file = *base_ / "images" / cam / (Frame(k) + ".jpg");
      EXPECT_EQ(capture->ImagePath(c, k), file);
      EXPECT_EQ(MaxDiff(*image, cv::imread(file.string(), cv::IMREAD_COLOR)), 0) << file;
      auto mask = capture->Mask(c, k);
      ASSERT_TRUE(mask.ok()) << mask.status().ToString();
      const fs::path mask_file = *base_ / "masks" / cam / (Frame(k) + ".png");
      EXPECT_EQ(MaxDiff(*mask, cv::imread(mask_file.string(), cv::IMREAD_GRAYSCALE)), 0);
      EXPECT_GT(cv::countNonZero(*mask), 0) << "the subject is in every view";
    }
    auto plate = capture->Background(c);
    ASSERT_TRUE(plate.ok()) << plate.status().ToString();
    const fs::path plate_file = *base_ / "background" / (cam + ".png");
    EXPECT_EQ(MaxDiff(*plate, cv::imread(plate_file.string(), cv::IMREAD_COLOR)), 0);
  }
  // Frames of different cameras differ (the views are not mixed up).
  EXPECT_GT(MaxDiff(*capture->Image(0, 0), *capture->Image(1, 0)), 0);
  EXPECT_FALSE(capture->Image(4, 0).ok());
  EXPECT_FALSE(capture->Image(0, 3).ok());
  EXPECT_EQ(*capture->CameraIndex("02"), 2);
  EXPECT_FALSE(capture->CameraIndex("07").ok());
}

TEST_F(CaptureTest, SelectsCamerasAndFrames) {
  CaptureOptions o;
  o.cameras = {"03", "01"};
  o.first_frame = 1;
  auto capture = OpenWith(*base_, o);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  // The calibration's order, whatever the order of the options.
  EXPECT_EQ(capture->camera_names(), (std::vector<std::string>{"01", "03"}));
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{1, 2}));
  EXPECT_EQ(MaxDiff(*capture->Image(1, 0),
                    cv::imread((*base_ / "images/03/000001.jpg").string(), cv::IMREAD_COLOR)),
            0);

  o = {};
  o.frame_step = 2;
  capture = OpenWith(*base_, o);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{0, 2}));
  EXPECT_EQ(capture->ImagePath(0, 1), *base_ / "images/00/000002.jpg");

  o = {};
  o.end_frame = 2;
  capture = OpenWith(*base_, o);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{0, 1}));

  o = {};
  o.cameras = {"01", "07"};
  capture = OpenWith(*base_, o);
  ASSERT_FALSE(capture.ok());
  EXPECT_EQ(capture.status().code(), StatusCode::kNotFound);
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 07 is not in the calibration");

  o = {};
  o.frame_step = 0;
  EXPECT_PRED_FORMAT2(Contains, OpenWith(*base_, o).status().message(), "frame_step");
  o = {};
  o.cameras = {"01", "01"};
  EXPECT_PRED_FORMAT2(Contains, OpenWith(*base_, o).status().message(), "camera 01 twice");
}

// The recording's frames stay readable whatever frames are selected (a background is learned
// over all of them): the range is capture.json's, and a frame outside the selection reads as it
// does when selected; one the camera does not have is an error naming the camera and frame.
TEST_F(CaptureTest, ReadsTheRecordingsFramesOutsideTheSelection) {
  CaptureOptions o;
  o.first_frame = 1;
  o.end_frame = 2;
  auto capture = OpenWith(*base_, o);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{1}));
  EXPECT_EQ(capture->recording_first(), 0);
  EXPECT_EQ(capture->recording_end(), kFrames);
  for (int frame : {0, 2}) {
    auto image = capture->RecordingImage(2, frame);
    ASSERT_TRUE(image.ok()) << image.status().ToString();
    EXPECT_EQ(MaxDiff(*image, cv::imread((*base_ / "images/02" / (Frame(frame) + ".jpg")).string(),
                                         cv::IMREAD_COLOR)),
              0)
        << "frame " << frame;
  }
  EXPECT_EQ(MaxDiff(*capture->RecordingImage(0, 1), *capture->Image(0, 0)), 0);
  auto missing = capture->RecordingImage(2, kFrames + 4);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kOutOfRange);
  EXPECT_PRED_FORMAT2(Contains, missing.status().message(), "camera 02");
  EXPECT_PRED_FORMAT2(Contains, missing.status().message(), "frame " + std::to_string(kFrames + 4));
  EXPECT_FALSE(capture->RecordingImage(7, 0).ok());
}

TEST_F(CaptureTest, AppliesPerCameraOffsets) {
  const fs::path dir = Copy("offsets");
  // Camera 01's file n + 1 shows capture frame n, so it has capture frames 0 and 1 only.
  WriteText(dir / "capture.json", R"({"fps": 25, "frame_range": [0, 2], "offsets": {"01": 1}})");
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_DOUBLE_EQ(capture->fps(), 25.0);
  EXPECT_EQ(capture->frame_offset(1), 1);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(MaxDiff(*capture->Image(1, k),
                      cv::imread((dir / "images/01" / (Frame(k + 1) + ".jpg")).string())),
              0);
    EXPECT_EQ(MaxDiff(*capture->Mask(1, k),
                      cv::imread((dir / "masks/01" / (Frame(k + 1) + ".png")).string(),
                                 cv::IMREAD_GRAYSCALE)),
              0);
    EXPECT_EQ(MaxDiff(*capture->Image(0, k),
                      cv::imread((dir / "images/00" / (Frame(k) + ".jpg")).string())),
              0);
  }

  // Without a frame range the capture is the frames every camera has: a negative offset (camera
  // 02 started one frame late) removes frame 0, the positive one frame 2.
  WriteText(dir / "capture.json", R"({"offsets": {"01": 1, "02": -1}})");
  capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->frame_indices(), (std::vector<int>{1}));
  EXPECT_EQ(capture->ImagePath(2, 0), dir / "images/02/000000.jpg");
  EXPECT_EQ(capture->ImagePath(1, 0), dir / "images/01/000002.jpg");

  // The full range needs camera 01's file 3, which does not exist.
  WriteText(dir / "capture.json", R"({"frame_range": [0, 3], "offsets": {"01": 1}})");
  capture = Capture::Open(dir);
  ASSERT_FALSE(capture.ok());
  EXPECT_EQ(capture.status().code(), StatusCode::kOutOfRange);
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 01: frame 2: ");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "images/01");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "file number 3 (offset 1)");
}

// Writes every camera's images as videos/<cam>.avi (Motion JPEG) at `fps` and removes the image
// folders. A bright square whose position depends on the frame makes each frame recognisable.
// Returns false if this OpenCV build cannot write such a video. `sources` receives the frames
// written, per camera.
bool ConvertToVideos(const fs::path& dir, int frames, double fps,
                     std::vector<std::vector<cv::Mat>>* sources) {
  fs::create_directories(dir / "videos");
  sources->clear();
  for (const char* cam : {"00", "01", "02", "03"}) {
    cv::VideoWriter writer((dir / "videos" / (std::string(cam) + ".avi")).string(),
                           cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps,
                           cv::Size(kSize, kSize));
    if (!writer.isOpened()) return false;
    sources->emplace_back();
    for (int k = 0; k < frames; ++k) {
      cv::Mat image = cv::imread((dir / "images" / cam / (Frame(k % kFrames) + ".jpg")).string());
      cv::rectangle(image, cv::Rect(10 + 45 * k, 10, 30, 30), cv::Scalar(255, 255, 255),
                    cv::FILLED);
      writer.write(image);
      sources->back().push_back(image);
    }
    writer.release();
    fs::remove_all(dir / "images" / cam);
  }
  return true;
}

TEST_F(CaptureTest, ReadsVideos) {
  const fs::path dir = Copy("videos");
  std::vector<std::vector<cv::Mat>> sources;
  if (!ConvertToVideos(dir, kFrames, 25.0, &sources)) {
    GTEST_SKIP() << "this OpenCV build cannot write Motion JPEG .avi files";
  }
  fs::remove(dir / "capture.json");  // the frame rate then comes from the videos
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->num_frames(), kFrames);
  EXPECT_DOUBLE_EQ(capture->fps(), 25.0);
  std::vector<std::vector<cv::Mat>> sequential(4);
  for (int c = 0; c < 4; ++c) {
    EXPECT_TRUE(capture->is_video(c));
    for (int k = 0; k < kFrames; ++k) {
      auto image = capture->Image(c, k);
      ASSERT_TRUE(image.ok()) << image.status().ToString();
      ASSERT_EQ(image->size(), cv::Size(kSize, kSize));
      ASSERT_EQ(image->type(), CV_8UC3);
      // Motion JPEG is lossy: the mean error of a re-encoded 160x160 frame is about 1 grey level
      // at OpenCV's writer quality; 4 allows for the codec while failing on a wrong frame, whose
      // square alone (900 pixels at ~200 levels off, over 25600) moves the mean by ~7.
      cv::Mat diff;
      cv::absdiff(*image, sources[c][k], diff);
      const double mean = cv::mean(diff.reshape(1))[0];
      EXPECT_LT(mean, 4.0) << "camera " << c << " frame " << k;
      // The frame's own square is there (bright), the next frame's is not.
      cv::Mat grey;
      cv::cvtColor(*image, grey, cv::COLOR_BGR2GRAY);
      EXPECT_GT(cv::mean(grey(cv::Rect(15 + 45 * k, 15, 20, 20)))[0], 230);
      sequential[c].push_back(*image);
    }
  }
  // Out of order (seeking back) and skipping: the same decoded frames.
  for (int k : {2, 0, 1, 0, 2}) {
    EXPECT_EQ(MaxDiff(*capture->Image(1, k), sequential[1][k]), 0) << "frame " << k;
  }
  CaptureOptions o;
  o.frame_step = 2;
  auto stepped = OpenWith(dir, o);
  ASSERT_TRUE(stepped.ok()) << stepped.status().ToString();
  EXPECT_EQ(MaxDiff(*stepped->Image(3, 1), sequential[3][2]), 0);
  EXPECT_EQ(stepped->ImagePath(3, 1), dir / "videos/03.avi");
}

TEST_F(CaptureTest, RejectsAVideoShorterThanTheRange) {
  const fs::path dir = Copy("short_video");
  std::vector<std::vector<cv::Mat>> sources;
  if (!ConvertToVideos(dir, kFrames, 30.0, &sources)) {
    GTEST_SKIP() << "this OpenCV build cannot write Motion JPEG .avi files";
  }
  WriteText(dir / "capture.json", R"({"frame_range": [0, 5]})");
  auto capture = Capture::Open(dir);
  ASSERT_FALSE(capture.ok());
  EXPECT_EQ(capture.status().code(), StatusCode::kOutOfRange);
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 00: frame 4: ");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "videos/00.avi");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "but there are 3 frames");
}

TEST_F(CaptureTest, ReportsAVideoThatEndsEarly) {
  const fs::path dir = Copy("cut_video");
  std::vector<std::vector<cv::Mat>> sources;
  if (!ConvertToVideos(dir, 6, 30.0, &sources)) {
    GTEST_SKIP() << "this OpenCV build cannot write Motion JPEG .avi files";
  }
  fs::remove(dir / "capture.json");
  fs::remove_all(dir / "masks");  // 3 masks, 6 frames
  // An interrupted copy: the header still announces 6 frames, the data stops after about 3.
  const fs::path video = dir / "videos/02.avi";
  CutInHalf(video);
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  ASSERT_EQ(capture->num_frames(), 6) << "the container's frame count";
  int readable = 0;
  Status failure;
  for (int k = 0; k < capture->num_frames(); ++k) {
    auto image = capture->Image(2, k);
    if (!image.ok()) {
      failure = image.status();
      break;
    }
    ++readable;
  }
  ASSERT_FALSE(failure.ok()) << "all 6 frames of a video cut in half were read";
  EXPECT_GE(readable, 1);
  EXPECT_EQ(failure.code(), StatusCode::kDataLoss);
  EXPECT_PRED_FORMAT2(
      Contains, failure.message(),
      "camera 02: frame " + std::to_string(readable) + ": " + video.string() + ": the video ends");
  // The other cameras are intact.
  EXPECT_TRUE(capture->Image(1, 5).ok());
}

TEST_F(CaptureTest, ReportsMissingCalibrationAndImages) {
  const fs::path dir = Copy("missing");
  fs::remove(dir / "intri.yml");
  auto capture = Capture::Open(dir);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "intri.yml");

  const fs::path dir2 = Copy("no_images");
  fs::remove_all(dir2 / "images/02");
  capture = Capture::Open(dir2);
  ASSERT_FALSE(capture.ok());
  EXPECT_EQ(capture.status().code(), StatusCode::kNotFound);
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 02: no images");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "videos/02");
  // Without camera 02 the capture opens.
  CaptureOptions o;
  o.cameras = {"00", "01", "03"};
  EXPECT_TRUE(OpenWith(dir2, o).ok());

  // A missing file in the middle would shift the frames after it.
  fs::remove(dir2 / "images/01/000001.jpg");
  capture = OpenWith(dir2, o);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 01: ");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "000000.jpg is followed by 000002.jpg");

  // A frame range beyond the images.
  const fs::path dir3 = Copy("range");
  fs::remove(dir3 / "images/03/000002.jpg");
  capture = Capture::Open(dir3);
  ASSERT_FALSE(capture.ok());
  EXPECT_EQ(capture.status().code(), StatusCode::kOutOfRange);
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 03: frame 2: ");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "images/03");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "but there are 2 images");
  o = {};
  o.end_frame = 5;
  capture = OpenWith(*base_, o);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "end_frame 5 is after");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "capture.json");
  fs::remove(dir3 / "capture.json");
  o.end_frame = 3;
  capture = OpenWith(dir3, o);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 03: frame 2: ");

  // Masks.
  const fs::path dir4 = Copy("no_masks");
  fs::remove_all(dir4 / "masks");
  o = {};
  o.require_masks = true;
  capture = OpenWith(dir4, o);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "masks are required");
  capture = Capture::Open(dir4);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_FALSE(capture->has_masks());
  EXPECT_EQ(capture->Mask(0, 0).status().code(), StatusCode::kFailedPrecondition);
  // Masks numbered from another first frame than the images would pair the wrong frames.
  const fs::path dir5 = Copy("mask_numbers");
  fs::remove(dir5 / "masks/01/000000.png");
  capture = Capture::Open(dir5);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(),
                      "camera 01: " + (dir5 / "masks/01").string() +
                          ": the masks start at 000001.png but the images at 000000.jpg");
  fs::create_directories(dir4 / "masks/00");
  capture = Capture::Open(dir4);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "camera 00: ");
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(), "no .jpg, .jpeg or .png files");
}

TEST_F(CaptureTest, ReportsSizesThatDoNotMatchTheCalibration) {
  const cv::Mat small(80, 100, CV_8UC3, cv::Scalar(10, 20, 30));
  const fs::path dir = Copy("sizes");
  ASSERT_TRUE(cv::imwrite((dir / "images/03/000000.jpg").string(), small));
  auto capture = Capture::Open(dir);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(),
                      "camera 03: frame 0: " + (dir / "images/03/000000.jpg").string() +
                          ": image size 100x80 does not match the calibration's 160x160");

  // A size that changes mid-capture is found when that frame is read.
  const fs::path dir2 = Copy("size_change");
  ASSERT_TRUE(cv::imwrite((dir2 / "images/03/000002.jpg").string(), small));
  capture = Capture::Open(dir2);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto image = capture->Image(3, 2);
  ASSERT_FALSE(image.ok());
  EXPECT_PRED_FORMAT2(Contains, image.status().message(), "camera 03: frame 2: ");
  EXPECT_PRED_FORMAT2(Contains, image.status().message(), "000002.jpg: image size 100x80");
  EXPECT_TRUE(capture->Image(3, 1).ok());

  const fs::path dir3 = Copy("mask_size");
  ASSERT_TRUE(cv::imwrite((dir3 / "masks/01/000000.png").string(), cv::Mat(80, 80, CV_8U, 255)));
  capture = Capture::Open(dir3);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(Contains, capture.status().message(),
                      "camera 01: frame 0: " + (dir3 / "masks/01/000000.png").string() +
                          ": mask size 80x80 does not match the calibration's 160x160");

  const fs::path dir4 = Copy("plate_size");
  ASSERT_TRUE(cv::imwrite((dir4 / "background/02.png").string(), small));
  capture = Capture::Open(dir4);
  ASSERT_FALSE(capture.ok());
  EXPECT_PRED_FORMAT2(
      Contains, capture.status().message(),
      "camera 02: " + (dir4 / "background/02.png").string() + ": background plate size 100x80");
  // Without plates the capture opens, and says so.
  fs::remove(dir4 / "background/02.png");
  capture = Capture::Open(dir4);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_FALSE(capture->has_backgrounds());
  EXPECT_TRUE(capture->has_background(1));
  EXPECT_EQ(capture->Background(2).status().code(), StatusCode::kNotFound);
}

// A file cut short (an interrupted copy or upload) is an error on opening, before any work,
// naming the camera, the frame and the file; only the selected frames' files are checked. A file
// cut after opening is still caught where it is read.
TEST_F(CaptureTest, DetectsTruncatedFiles) {
  const fs::path dir = Copy("truncated");
  // The PNG image of one frame, to cut.
  const cv::Mat frame = cv::imread((dir / "images/01/000002.jpg").string());
  fs::remove(dir / "images/01/000002.jpg");
  ASSERT_TRUE(cv::imwrite((dir / "images/01/000002.png").string(), frame));
  struct Case {
    const char* file;  // under dir
    int camera, frame;
    const char* expected;
  };
  // A JPEG cut in half still decodes in OpenCV (grey rows and a warning): the reader must notice.
  const Case cases[] = {{"images/02/000001.jpg", 2, 1, "truncated JPEG"},
                        {"images/01/000002.png", 1, 2, "truncated PNG"},
                        {"masks/00/000001.png", 0, 1, "truncated PNG"}};
  for (const Case& c : cases) {
    SCOPED_TRACE(c.file);
    const fs::path file = dir / c.file;
    const fs::path saved = dir / "saved";
    fs::copy_file(file, saved, fs::copy_options::overwrite_existing);
    CutInHalf(file);
    auto capture = Capture::Open(dir);
    ASSERT_FALSE(capture.ok());
    EXPECT_EQ(capture.status().code(), StatusCode::kDataLoss);
    EXPECT_PRED_FORMAT2(Contains, capture.status().message(),
                        "camera 0" + std::to_string(c.camera) + ": frame " +
                            std::to_string(c.frame) + ": " + file.string() + ": " + c.expected);
    // Frames that leave it out open.
    CaptureOptions before;
    before.end_frame = c.frame;
    EXPECT_TRUE(Capture::Open(dir, before).ok());
    fs::copy_file(saved, file, fs::copy_options::overwrite_existing);
  }

  // Cut after opening: found on reading, and the other frames still read.
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  for (const Case& c : cases) CutInHalf(dir / c.file);
  auto image = capture->Image(2, 1);
  ASSERT_FALSE(image.ok());
  EXPECT_EQ(image.status().code(), StatusCode::kDataLoss);
  EXPECT_PRED_FORMAT2(
      Contains, image.status().message(),
      "camera 02: frame 1: " + (dir / "images/02/000001.jpg").string() + ": truncated JPEG");
  image = capture->Image(1, 2);
  ASSERT_FALSE(image.ok());
  EXPECT_PRED_FORMAT2(
      Contains, image.status().message(),
      "camera 01: frame 2: " + (dir / "images/01/000002.png").string() + ": truncated PNG");
  auto mask = capture->Mask(0, 1);
  ASSERT_FALSE(mask.ok());
  EXPECT_PRED_FORMAT2(
      Contains, mask.status().message(),
      "camera 00: frame 1: " + (dir / "masks/00/000001.png").string() + ": truncated PNG");
  EXPECT_TRUE(capture->Image(2, 0).ok());
  EXPECT_TRUE(capture->Mask(0, 2).ok());

  // A truncated first frame fails on opening.
  CutInHalf(dir / "images/03/000000.jpg");
  auto reopened = Capture::Open(dir);
  ASSERT_FALSE(reopened.ok());
  EXPECT_PRED_FORMAT2(Contains, reopened.status().message(), "camera 03: frame 0: ");
}

TEST_F(CaptureTest, ReportsMalformedCaptureJson) {
  const fs::path dir = Copy("json");
  struct Case {
    const char* json;
    const char* expected;
  };
  const Case cases[] = {
      {"{\"fps\": 30,\n \"up\": }", "line 2: not valid JSON"},
      {R"([1, 2])", "expected a JSON object"},
      {R"({"fps": "abc"})", "fps: expected a positive number, got a string \"abc\""},
      {R"({"fps": -1})", "fps: expected a positive number"},
      {R"({"up": "x"})", "up: expected \"z\" or \"y\""},
      {R"({"floor": [0, 0, 1]})", "floor: expected an array of 4"},
      {R"({"floor": [0, 0, 0, 1]})", "floor: expected a plane with a non-zero normal"},
      {R"({"frame_range": [3, 1]})", "frame_range: expected [first, end)"},
      {R"({"frame_range": [0, 1.5]})", "frame_range: expected [first, end)"},
      {R"({"offsets": {"09": 1}})", "offsets: camera 09 is not in the calibration"},
      {R"({"offsets": {"01": "two"}})", "offsets: 01: expected an integer"},
      {R"({"offsets": [1]})", "offsets: expected an object"},
      {R"({"notes": 3})", "notes: expected a string"},
  };
  for (const Case& c : cases) {
    WriteText(dir / "capture.json", c.json);
    auto capture = Capture::Open(dir);
    ASSERT_FALSE(capture.ok()) << c.json;
    EXPECT_EQ(capture.status().code(), StatusCode::kInvalidArgument) << c.json;
    EXPECT_PRED_FORMAT2(Contains, capture.status().message(), (dir / "capture.json").string());
    EXPECT_PRED_FORMAT2(Contains, capture.status().message(), c.expected) << c.json;
  }
  // Up y, and a floor given with a downward, unnormalised normal: normalised, pointing up.
  WriteText(dir / "capture.json", R"({"up": "y", "floor": [0, -2, 0, 1], "notes": "lab"})");
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  EXPECT_EQ(capture->up_axis(), UpAxis::kY);
  EXPECT_EQ(capture->floor_plane(), Eigen::Vector4d(0, 1, 0, -0.5));
  EXPECT_EQ(capture->notes(), "lab");
  EXPECT_DOUBLE_EQ(capture->fps(), 30.0);
  EXPECT_TRUE(capture->warnings().empty());
}

// A field capture.json does not read is most likely misspelt: the capture opens, with a warning
// naming the file, the field and the field it is closest to; the fields mocap synth writes but
// nothing reads ("format", "image_format") give none.
TEST_F(CaptureTest, WarnsOfCaptureJsonFieldsItDoesNotRead) {
  const fs::path dir = Copy("json_fields");
  WriteText(dir / "capture.json",
            R"({"format": "mocap.capture/1", "image_format": "jpg", "fps": 30,
                "frame_offsets": {"01": 1}, "FPS": 25, "Floor": [0, 0, 1, 0],
                "operator": "jane"})");
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  const std::vector<std::string>& w = capture->warnings();
  ASSERT_EQ(w.size(), 4u);
  const std::string file = (dir / "capture.json").string();
  for (const std::string& m : w) EXPECT_PRED_FORMAT2(Contains, m, file);
  // In the order of the field names (nlohmann's objects keep them sorted, capitals first).
  EXPECT_PRED_FORMAT2(Contains, w[0], "field \"FPS\" is not read (did you mean \"fps\"?)");
  EXPECT_PRED_FORMAT2(Contains, w[1], "field \"Floor\" is not read (did you mean \"floor\"?)");
  EXPECT_PRED_FORMAT2(Contains, w[2],
                      "field \"frame_offsets\" is not read (did you mean \"offsets\"?)");
  EXPECT_PRED_FORMAT2(Contains, w[3], "field \"operator\" is not read; the fields read are");
  // Nothing of the misspelt fields is taken: no offset, the fps that is spelt right.
  EXPECT_EQ(capture->frame_offset(1), 0);
  EXPECT_DOUBLE_EQ(capture->fps(), 30.0);
}

}  // namespace
}  // namespace mocap
