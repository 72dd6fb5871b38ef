#include "recon/camera/calibration_import.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "recon/camera/calibration_io.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

fs::path WriteFile(const std::string& test, const std::string& name, const std::string& text) {
  const fs::path path = testing::ScratchDir(test) / name;
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// Replaces the first occurrence of `from` (which must be present) by `to`.
std::string Replace(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

// Expects an error whose message contains every one of `parts`.
template <typename T>
void ExpectError(const Result<T>& result, const std::vector<std::string>& parts) {
  ASSERT_FALSE(result.ok());
  for (const std::string& p : parts) {
    EXPECT_NE(result.status().message().find(p), std::string::npos)
        << "'" << p << "' not in: " << result.status().ToString();
  }
}

// The point closest, in least squares, to all optical axes of the cameras, and the RMS distance
// (metres) of the axes from it.
Vec3 AxesMeetingPoint(const std::vector<Camera>& cameras, double* rms) {
  Mat3 A = Mat3::Zero();
  Vec3 b = Vec3::Zero();
  for (const Camera& cam : cameras) {
    const Vec3 d = cam.OpticalAxis();
    const Mat3 Q = Mat3::Identity() - d * d.transpose();
    A += Q;
    b += Q * cam.Centre();
  }
  const Vec3 x = A.ldlt().solve(b);
  double sum = 0.0;
  for (const Camera& cam : cameras) {
    const Vec3 v = x - cam.Centre();
    sum += (v - v.dot(cam.OpticalAxis()) * cam.OpticalAxis()).squaredNorm();
  }
  *rms = std::sqrt(sum / static_cast<double>(cameras.size()));
  return x;
}

constexpr char kDemoQca[] = "pose2sim-demo/Demo_SinglePerson/calibration/Calib.qca.txt";
constexpr char kDemoVideos[] = "pose2sim-demo/Demo_SinglePerson/videos/cam01.mp4";

TEST(QualisysTest, DemoFileCamerasFaceTheWalkway) {
  MOCAP_REQUIRE_SHARED_FILE(file, kDemoQca);
  const auto cameras = ReadQualisysCalibration(file);
  ASSERT_TRUE(cameras.ok()) << cameras.status().ToString();
  ASSERT_EQ(cameras->size(), 4u);
  double rms = 0.0;
  const Vec3 centre = AxesMeetingPoint(*cameras, &rms);
  // Measured: the axes pass within 0.086 m RMS of (-0.94, -0.02, 0.59). 0.25 m allows for the
  // rig aiming at slightly different parts of a ~2 m walkway, while any wrong sign or a
  // transposed rotation leaves the axes metres apart (1.6 m at best).
  EXPECT_LT(rms, 0.25);
  for (size_t i = 0; i < cameras->size(); ++i) {
    const Camera& cam = (*cameras)[i];
    EXPECT_EQ(cam.name, "cam0" + std::to_string(i + 1));
    EXPECT_TRUE(cam.Validate().ok()) << cam.Validate().ToString();
    // fov_video is 0..1087 x 0..1919: portrait.
    EXPECT_EQ(cam.width, 1088);
    EXPECT_EQ(cam.height, 1920);
    // Focal lengths ~1680 px: 107600 / 64.
    EXPECT_GT(cam.K(0, 0), 1000.0);
    EXPECT_GT(cam.K(1, 1), 1000.0);
    EXPECT_NEAR(cam.K(0, 0), cam.K(1, 1), 1.0);
    // The principal point lies within 40 px of the image centre in the file.
    EXPECT_NEAR(cam.K(0, 2), 543.5, 40.0);
    EXPECT_NEAR(cam.K(1, 2), 959.5, 40.0);
    const double depth = cam.CamFromWorld(centre).z();
    // Cameras stand 3.3 to 3.8 m from the meeting point; require at least 1 m in front.
    EXPECT_GT(depth, 1.0) << cam.name;
    Eigen::Vector2d pixel;
    ASSERT_TRUE(cam.Project(centre, &pixel)) << cam.name;
    EXPECT_TRUE(cam.InImage(pixel)) << cam.name << " " << pixel.transpose();
    // World +Z is up (camera heights 1.7 to 2.1 m): a point 0.5 m above the centre appears
    // higher in the image (smaller v), with little horizontal motion, so the portrait images are
    // upright rather than rotated by 90 or 180 degrees.
    Eigen::Vector2d above;
    ASSERT_TRUE(cam.Project(centre + Vec3(0, 0, 0.5), &above));
    EXPECT_LT(above.y(), pixel.y() - 100.0) << cam.name;
    EXPECT_LT(std::abs(above.x() - pixel.x()), 0.5 * std::abs(above.y() - pixel.y())) << cam.name;
    EXPECT_GT(cam.Centre().z(), 1.0) << cam.name;
  }
  // The demo's cameras through Pose2Sim's TOML and back (k3 is 0 in the file).
  const auto toml = CamerasToToml(*cameras);
  ASSERT_TRUE(toml.ok()) << toml.status().ToString();
  const auto back = ReadTomlCalibration(WriteFile("qualisys_demo_toml", "Calib.toml", *toml));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    Eigen::Vector2d p, q;
    ASSERT_TRUE((*cameras)[i].Project(centre, &p));
    ASSERT_TRUE((*back)[i].Project(centre, &q));
    // Doubles are printed with 17 digits; Rodrigues costs a few ulps: 1e-9 px.
    EXPECT_LT((p - q).norm(), 1e-9);
  }
}

TEST(QualisysTest, DemoVideoSizesOverrideTheWindow) {
  MOCAP_REQUIRE_SHARED_FILE(file, kDemoQca);
  MOCAP_REQUIRE_SHARED_FILE(video, kDemoVideos);
  QualisysReadOptions options;
  options.video_dir = video.parent_path();
  const auto cameras = ReadQualisysCalibration(file, options);
  ASSERT_TRUE(cameras.ok()) << cameras.status().ToString();
  ASSERT_EQ(cameras->size(), 4u);
  const auto plain = ReadQualisysCalibration(file);
  ASSERT_TRUE(plain.ok());
  // Measured with cv::VideoCapture: cam01 and cam02 are 1080x1920, cam03 and cam04 1088x1920.
  const int widths[4] = {1080, 1080, 1088, 1088};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ((*cameras)[i].width, widths[i]) << i;
    EXPECT_EQ((*cameras)[i].height, 1920) << i;
    EXPECT_EQ((*cameras)[i].K, (*plain)[i].K);  // cropping at the right keeps K
  }
  QualisysReadOptions missing;
  missing.video_dir = testing::ScratchDir("qualisys_no_videos");
  ExpectError(ReadQualisysCalibration(file, missing), {"cam01", "no video"});
}

// A minimal Qualisys file in the documented layout, with attributes out of order, single quotes,
// extra whitespace and line breaks inside tags.
std::string MinimalQca() {
  return R"(<?xml version="1.0"?>
<!-- hand-written -->
<calibration type="regular">
  <cameras>
    <camera serial = "A1" viewrotation="0" active='1'>
      <fov_video top="4" left='8'   right="1087"
                 bottom="1923"/>
      <intrinsic focalLengthV="64640" centerPointU="34000" focalLengthU="64000"
          centerPointV="61440" skew="0" radialDistortion1="-0.1" radialDistortion2="0.02"
          radialDistortion3="0.001" tangentalDistortion1="0.0005" tangentalDistortion2="-0.0003"/>
      <transform z="3000" y="2000" x="1000"
          r11="1" r12="0" r13="0" r21="0" r22="0" r23="1" r31="0" r32="-1" r33="0" />
    </camera>
  </cameras>
</calibration>
)";
}

TEST(QualisysTest, MinimalFileKnownValues) {
  const fs::path file = WriteFile("qualisys_minimal", "rig.qca.txt", MinimalQca());
  const auto cameras = ReadQualisysCalibration(file);
  ASSERT_TRUE(cameras.ok()) << cameras.status().ToString();
  ASSERT_EQ(cameras->size(), 1u);
  const Camera& cam = cameras->front();
  EXPECT_EQ(cam.name, "A1");
  EXPECT_EQ(cam.width, 1080);
  EXPECT_EQ(cam.height, 1920);
  // Exact binary fractions: compare exactly up to rounding of one division (1e-12).
  EXPECT_NEAR(cam.K(0, 0), 1000.0, 1e-12);
  EXPECT_NEAR(cam.K(1, 1), 1010.0, 1e-12);
  EXPECT_NEAR(cam.K(0, 2), 34000.0 / 64.0 - 8.0, 1e-12);
  EXPECT_NEAR(cam.K(1, 2), 960.0 - 4.0, 1e-12);
  // Distortion in the file is 64 times OpenCV's (Pose2Sim's convention).
  EXPECT_DOUBLE_EQ(cam.dist[0], -0.1 / 64);
  EXPECT_DOUBLE_EQ(cam.dist[1], 0.02 / 64);
  EXPECT_DOUBLE_EQ(cam.dist[2], 0.0005 / 64);
  EXPECT_DOUBLE_EQ(cam.dist[3], -0.0003 / 64);
  EXPECT_DOUBLE_EQ(cam.dist[4], 0.001 / 64);
  QualisysReadOptions raw;
  raw.distortion_divisor = 1.0;
  const auto as_opencv = ReadQualisysCalibration(file, raw);
  ASSERT_TRUE(as_opencv.ok()) << as_opencv.status().ToString();
  EXPECT_DOUBLE_EQ(as_opencv->front().dist[0], -0.1);
  raw.distortion_divisor = 0.0;
  ExpectError(ReadQualisysCalibration(file, raw), {"distortion_divisor"});
  // Rows of the file are the camera axes: camera -Z = file row 3 = (0, -1, 0), so the camera
  // looks along world +Y; image down = -(row 2) = (0, 0, -1), world down.
  EXPECT_LT((cam.OpticalAxis() - Vec3(0, 1, 0)).norm(), 1e-12);
  EXPECT_LT((cam.R.row(1).transpose() - Vec3(0, 0, -1)).norm(), 1e-12);
  EXPECT_LT((cam.Centre() - Vec3(1.0, 2.0, 3.0)).norm(), 1e-12);
  EXPECT_TRUE(cam.Validate().ok());
  // A point 5 m ahead of the camera projects onto the principal point.
  Eigen::Vector2d pixel;
  ASSERT_TRUE(cam.Project(Vec3(1.0, 7.0, 3.0), &pixel));
  EXPECT_LT((pixel - Eigen::Vector2d(cam.K(0, 2), cam.K(1, 2))).norm(), 1e-9);
}

TEST(QualisysTest, MalformedFilesNameFileCameraAndField) {
  const std::string good = MinimalQca();
  const std::string t = "qualisys_malformed";
  ExpectError(ReadQualisysCalibration(
                  WriteFile(t, "a.qca.txt", Replace(good, "focalLengthV=\"64640\"", ""))),
              {"a.qca.txt", "camera A1", "intrinsic.focalLengthV", "missing"});
  ExpectError(
      ReadQualisysCalibration(WriteFile(t, "b.qca.txt", Replace(good, "y=\"2000\"", "y=\"2km\""))),
      {"b.qca.txt", "camera A1", "transform.y", "'2km' is not a finite number"});
  ExpectError(ReadQualisysCalibration(
                  WriteFile(t, "c.qca.txt", "<calibration><cameras>\n</cameras></calibration>")),
              {"c.qca.txt", "no <camera>"});
  ExpectError(
      ReadQualisysCalibration(WriteFile(t, "d.qca.txt", Replace(good, "r22=\"0\"", "r22=\"0.5\""))),
      {"d.qca.txt", "camera A1", "transform r11..r33", "not a rotation"});
  ExpectError(
      ReadQualisysCalibration(WriteFile(t, "e.qca.txt", Replace(good, "r32=\"-1\"", "r32=\"1\""))),
      {"e.qca.txt", "camera A1", "determinant"});
  ExpectError(ReadQualisysCalibration(WriteFile(
                  t, "f.qca.txt", Replace(good, "viewrotation=\"0\"", "viewrotation=\"90\""))),
              {"f.qca.txt", "camera A1", "viewrotation", "not supported"});
  ExpectError(ReadQualisysCalibration(WriteFile(t, "g.qca.txt", Replace(good, "</camera>", ""))),
              {"g.qca.txt", "line", "</cameras>"});
  ExpectError(
      ReadQualisysCalibration(WriteFile(t, "h.qca.txt", Replace(good, "serial = \"A1\"", ""))),
      {"h.qca.txt", "camera #1", "serial", "missing"});
  ExpectError(ReadQualisysCalibration(
                  WriteFile(t, "i.qca.txt", Replace(good, "<fov_video", "<fov_marker"))),
              {"i.qca.txt", "camera A1", "fov_video", "missing element"});
  ExpectError(ReadQualisysCalibration(
                  WriteFile(t, "j.qca.txt", Replace(good, "bottom=\"1923\"", "bottom=\"2\""))),
              {"j.qca.txt", "camera A1", "fov_video bottom - top + 1"});
  ExpectError(ReadQualisysCalibration(testing::ScratchDir(t) / "absent.qca.txt"),
              {"absent.qca.txt", "does not exist"});
}

// ------------------------------------------------------------------------------------------------

constexpr char kToml[] = R"(# Pose2Sim calibration
[cam_01]
name = "cam01"   # trailing comment
size = [ 1088.0, 1920.0]
matrix = [ [ 1680.5, 0.0, 533.0], [ 0.0, 1681.0, 948.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.046, 0.14, 0.0006, 0.0007]
rotation = [ 0.0, 0.0, 1.5707963267948966]
translation = [ 1.0, -2.0, 3.5]
fisheye = false

[cam_02]
name = 'second'
size = [640, 480]
matrix = [
  [500, 0, 320],  # rows may span lines
  [0, 500, 240],
  [0, 0, 1],
]
distortions = [0, 0, 0, 0, 0.01]
rotation = [0.0, 0.0, 0.0]
translation = [0, 0, 4]
fisheye = false

[metadata]
adjusted = false
error = 0.0
)";

TEST(TomlTest, HandWrittenFile) {
  const fs::path file = WriteFile("toml_hand", "Calib.toml", kToml);
  const auto cameras = ReadTomlCalibration(file);
  ASSERT_TRUE(cameras.ok()) << cameras.status().ToString();
  ASSERT_EQ(cameras->size(), 2u);
  const Camera& a = (*cameras)[0];
  EXPECT_EQ(a.name, "cam01");
  EXPECT_EQ(a.width, 1088);
  EXPECT_EQ(a.height, 1920);
  EXPECT_EQ(a.K(0, 0), 1680.5);
  EXPECT_EQ(a.K(1, 2), 948.0);
  EXPECT_EQ(a.dist[3], 0.0007);
  EXPECT_EQ(a.dist[4], 0.0);
  // A quarter turn about Z: x_cam = (-y, x, z). 1e-15: rounding of sin/cos of pi/2.
  EXPECT_LT((a.R * Vec3(1, 0, 0) - Vec3(0, 1, 0)).norm(), 1e-15);
  EXPECT_EQ(a.T, Vec3(1.0, -2.0, 3.5));
  const Camera& b = (*cameras)[1];
  EXPECT_EQ(b.name, "second");
  EXPECT_EQ(b.K(0, 2), 320.0);
  EXPECT_EQ(b.dist[4], 0.01);
  EXPECT_EQ(b.R, Mat3::Identity());
}

TEST(TomlTest, RoundTrip) {
  std::vector<Camera> cameras;
  Mat3 K;
  K << 1200.25, 0.0, 640.5, 0.0, 1199.75, 360.25, 0.0, 0.0, 1.0;
  for (int i = 0; i < 4; ++i) {
    const double a = 0.7 + 1.6 * i;
    Camera cam =
        Camera::LookAt("c" + std::to_string(i), 1280, 720, K,
                       Vec3(3 * std::cos(a), 3 * std::sin(a), 1.5 + 0.1 * i), Vec3(0.1, -0.2, 1.0));
    cam.dist << -0.1 * i, 0.01, 0.001, -0.002, 0.0;
    cameras.push_back(cam);
  }
  const auto text = CamerasToToml(cameras);
  ASSERT_TRUE(text.ok()) << text.status().ToString();
  const auto back = ReadTomlCalibration(WriteFile("toml_round", "rt.toml", *text));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), cameras.size());
  for (size_t i = 0; i < cameras.size(); ++i) {
    const Camera& c = cameras[i];
    const Camera& r = (*back)[i];
    EXPECT_EQ(r.name, c.name);
    EXPECT_EQ(r.width, c.width);
    EXPECT_EQ(r.height, c.height);
    // 17 significant digits round-trip doubles exactly; the rotation goes through a Rodrigues
    // vector, which costs a few ulps (1e-14).
    EXPECT_EQ(r.K, c.K);
    EXPECT_EQ(r.dist, c.dist);
    EXPECT_LT((r.R - c.R).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_EQ(r.T, c.T);
  }
  cameras[1].dist[4] = 0.5;
  ExpectError(CamerasToToml(cameras), {"camera c1", "k3"});
  const auto with_k3 = CamerasToToml(cameras, /*keep_k3=*/true);
  ASSERT_TRUE(with_k3.ok());
  const auto back_k3 = ReadTomlCalibration(WriteFile("toml_round", "k3.toml", *with_k3));
  ASSERT_TRUE(back_k3.ok()) << back_k3.status().ToString();
  EXPECT_EQ((*back_k3)[1].dist[4], 0.5);
}

TEST(TomlTest, MalformedFilesNameFileCameraAndField) {
  const std::string t = "toml_malformed";
  const std::string good = kToml;
  ExpectError(
      ReadTomlCalibration(WriteFile(t, "a.toml", Replace(good, "matrix = [ [", "matrx = [ ["))),
      {"a.toml", "camera cam01", "matrix", "missing"});
  ExpectError(ReadTomlCalibration(WriteFile(
                  t, "b.toml", Replace(good, "[ -0.046, 0.14, 0.0006, 0.0007]", "[1, 2, 3]"))),
              {"b.toml", "camera cam01", "distortions", "expected 4 values"});
  ExpectError(ReadTomlCalibration(WriteFile(t, "c.toml", Replace(good, "1681.0", "\"1681\""))),
              {"c.toml", "camera cam01", "matrix row 1", "element 1", "expected a number"});
  ExpectError(ReadTomlCalibration(WriteFile(t, "d.toml", Replace(good, "1681.0", "16x1"))),
              {"d.toml", "line 5", "'16x1'"});
  ExpectError(ReadTomlCalibration(
                  WriteFile(t, "e.toml", Replace(good, "fisheye = false", "fisheye = true"))),
              {"e.toml", "camera cam01", "fisheye"});
  ExpectError(ReadTomlCalibration(WriteFile(t, "f.toml", "[metadata]\nerror = 0.1\n")),
              {"f.toml", "no camera table"});
  ExpectError(ReadTomlCalibration(
                  WriteFile(t, "g.toml", Replace(good, "[ 1088.0, 1920.0]", "[1088.5, 1920]"))),
              {"g.toml", "camera cam01", "size[0]", "positive integer"});
  ExpectError(ReadTomlCalibration(
                  WriteFile(t, "h.toml", Replace(good, "[ 1.0, -2.0, 3.5]", "[ 1.0, -2.0, 3.5"))),
              {"h.toml", "line 9", "translation", "array opened on line 8"});
  ExpectError(ReadTomlCalibration(
                  WriteFile(t, "i.toml", Replace(good, "name = 'second'", "name = \"cam01\""))),
              {"i.toml", "camera cam01", "appears twice"});
  ExpectError(ReadTomlCalibration(WriteFile(
                  t, "j.toml", Replace(good, "0.0, 1681.0, 948.0", "0.5, 1681.0, 948.0"))),
              {"j.toml", "camera cam01", "matrix", "last row"});
}

// ------------------------------------------------------------------------------------------------

// Two HD cameras and one VGA camera; R of 00_01 is a rotation printed with 6 decimals.
constexpr char kPanoptic[] = R"({"calibDataSource": "hand", "cameras": [
 {"name": "00_00", "type": "hd", "resolution": [1920, 1080],
  "K": [[1400, 0, 960], [0, 1401, 540], [0, 0, 1]],
  "distCoef": [-0.2, 0.1, 0.001, -0.001, -0.03],
  "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
  "t": [[10], [-20], [300]]},
 {"name": "01_01", "type": "vga", "resolution": [640, 480],
  "K": [[745, 0, 320], [0, 745, 240], [0, 0, 1]],
  "distCoef": [0, 0, 0, 0, 0],
  "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
  "t": [[0], [0], [250]]},
 {"name": "00_01", "type": "hd", "resolution": [1920, 1080],
  "K": [[1400, 0, 960], [0, 1400, 540], [0, 0, 1]],
  "distCoef": [0, 0, 0, 0, 0],
  "R": [[0.866025, -0.5, 0], [0.5, 0.866025, 0], [0, 0, 1]],
  "t": [[0], [0], [280]]}
]})";

TEST(PanopticTest, HandWrittenFile) {
  const fs::path file = WriteFile("panoptic", "calibration_x.json", kPanoptic);
  const auto all = ReadPanopticCalibration(file);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->size(), 3u);
  PanopticReadOptions hd;
  hd.camera_type = "hd";
  const auto cameras = ReadPanopticCalibration(file, hd);
  ASSERT_TRUE(cameras.ok()) << cameras.status().ToString();
  ASSERT_EQ(cameras->size(), 2u);
  const Camera& a = (*cameras)[0];
  EXPECT_EQ(a.name, "00_00");
  EXPECT_EQ(a.width, 1920);
  EXPECT_EQ(a.height, 1080);
  EXPECT_EQ(a.K(1, 1), 1401.0);
  EXPECT_EQ(a.dist[4], -0.03);
  // Centimetres to metres; 1e-15: one division.
  EXPECT_LT((a.T - Vec3(0.1, -0.2, 3.0)).norm(), 1e-15);
  const Camera& b = (*cameras)[1];
  EXPECT_EQ(b.name, "00_01");
  EXPECT_TRUE(b.Validate().ok()) << b.Validate().ToString();
  // Snapped to the nearest rotation: within the 6-decimal rounding (3e-7) of 30 degrees about Z,
  // and orthonormal to rounding (1e-15).
  EXPECT_LT((b.R - Mat3(Eigen::AngleAxisd(M_PI / 6, Vec3::UnitZ()))).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((b.R.transpose() * b.R - Mat3::Identity()).cwiseAbs().maxCoeff(), 1e-15);
  PanopticReadOptions kinect;
  kinect.camera_type = "kinect-color";
  ExpectError(ReadPanopticCalibration(file, kinect), {"calibration_x.json", "kinect-color"});
}

TEST(PanopticTest, MalformedFilesNameFileCameraAndField) {
  const std::string t = "panoptic_malformed";
  const std::string good = kPanoptic;
  ExpectError(ReadPanopticCalibration(
                  WriteFile(t, "a.json", Replace(good, "\"K\": [[745", "\"k\": [[745"))),
              {"a.json", "camera 01_01", "K", "missing"});
  ExpectError(ReadPanopticCalibration(
                  WriteFile(t, "b.json", Replace(good, "[[0.866025, -0.5, 0]", "[[0.8, -0.5, 0]"))),
              {"b.json", "camera 00_01", "R", "not a rotation"});
  ExpectError(ReadPanopticCalibration(
                  WriteFile(t, "c.json", Replace(good, "[[10], [-20], [300]]", "[10, -20]"))),
              {"c.json", "camera 00_00", "t", "expected [[tx], [ty], [tz]]"});
  ExpectError(ReadPanopticCalibration(
                  WriteFile(t, "d.json", Replace(good, "[1920, 1080]", "[1920.5, 1080]"))),
              {"d.json", "camera 00_00", "resolution"});
  ExpectError(ReadPanopticCalibration(WriteFile(t, "e.json", Replace(good, "1401", "\"1401\""))),
              {"e.json", "camera 00_00", "K", "element (1, 1)"});
  ExpectError(ReadPanopticCalibration(WriteFile(t, "f.json", Replace(good, ", -0.03]", "]"))),
              {"f.json", "camera 00_00", "distCoef", "5 numbers"});
  ExpectError(
      ReadPanopticCalibration(WriteFile(t, "k.json",
                                        Replace(good, "[[745, 0, 320], [0, 745, 240], [0, 0, 1]]",
                                                "[745, 0, 320, 0, 745, 240, 0, 0, 1]"))),
      {"k.json", "camera 01_01", "K", "flat array"});
  ExpectError(ReadPanopticCalibration(WriteFile(t, "g.json", "{\"cameras\": [}")),
              {"g.json", "not valid JSON"});
  ExpectError(ReadPanopticCalibration(WriteFile(t, "h.json", "{\"cams\": []}")),
              {"h.json", "cameras"});
}

// ------------------------------------------------------------------------------------------------

TEST(ImportCalibrationTest, PicksTheReader) {
  const std::string t = "import_dispatch";
  const auto qca = ImportCalibration(WriteFile(t, "x.qca.txt", MinimalQca()));
  ASSERT_TRUE(qca.ok()) << qca.status().ToString();
  EXPECT_EQ(qca->front().name, "A1");
  const auto toml = ImportCalibration(WriteFile(t, "x.toml", kToml));
  ASSERT_TRUE(toml.ok()) << toml.status().ToString();
  EXPECT_EQ(toml->size(), 2u);
  const auto json = ImportCalibration(WriteFile(t, "x.json", kPanoptic));
  ASSERT_TRUE(json.ok()) << json.status().ToString();
  EXPECT_EQ(json->size(), 3u);
  // Unrecognised names fall back on the content.
  const auto xml_content = ImportCalibration(WriteFile(t, "calib.xml", MinimalQca()));
  ASSERT_TRUE(xml_content.ok()) << xml_content.status().ToString();
  const auto toml_content = ImportCalibration(WriteFile(t, "calib.txt", kToml));
  ASSERT_TRUE(toml_content.ok()) << toml_content.status().ToString();
  EXPECT_EQ(toml_content->size(), 2u);
  // An EasyMocap folder.
  const fs::path folder = testing::ScratchDir("import_easymocap");
  ASSERT_TRUE(WriteEasyMocapCalibration(*toml, folder / "intri.yml", folder / "extri.yml").ok());
  const auto easymocap = ImportCalibration(folder);
  ASSERT_TRUE(easymocap.ok()) << easymocap.status().ToString();
  ASSERT_EQ(easymocap->size(), 2u);
  EXPECT_EQ((*easymocap)[1].name, "second");
  EXPECT_LT(((*easymocap)[0].R - (*toml)[0].R).cwiseAbs().maxCoeff(), 1e-12);
  ExpectError(ImportCalibration(testing::ScratchDir("import_empty")),
              {"import_empty", "intri.yml"});
  ExpectError(ImportCalibration(WriteFile(t, "notes.txt", "hello\n")),
              {"notes.txt", "unknown calibration format"});
}

}  // namespace
}  // namespace mocap
