#include "recon/camera/calibration_io.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "recon/camera/rig.h"
#include "tests/support/test_data.h"

#include "tests/support/expect_error.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

// An OpenCV YAML document as ordered top-level entries, so that a test can break one key.
class YamlDoc {
 public:
  void Set(const std::string& key, const std::string& value) {
    for (auto& [k, v] : entries_) {
      if (k == key) {
        v = value;
        return;
      }
    }
    entries_.emplace_back(key, value);
  }
  void Erase(const std::string& key) {
    for (auto it = entries_.begin(); it != entries_.end(); ++it) {
      if (it->first == key) {
        entries_.erase(it);
        return;
      }
    }
    ADD_FAILURE() << "no key " << key;
  }
  // The document text; `eol` "\r\n" gives EasyMocap's line ends.
  std::string Text(bool directive = true, const std::string& eol = "\n") const {
    std::string s = directive ? "%YAML:1.0\n---\n" : "";
    for (const auto& [k, v] : entries_) s += k + ": " + v + "\n";
    std::string out;
    for (const char c : s) {
      if (c == '\n') {
        out += eol;
      } else {
        out += c;
      }
    }
    return out;
  }

 private:
  std::vector<std::pair<std::string, std::string>> entries_;
};

std::string Fmt(double v, int decimals) {
  char buf[64];
  if (decimals < 0) {
    std::snprintf(buf, sizeof(buf), "%.17g", v);
  } else {
    std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  }
  return buf;
}

// An !!opencv-matrix value; decimals < 0 prints every digit, 6 is what EasyMocap prints.
std::string MatrixYaml(int rows, int cols, const std::vector<double>& data, int decimals = -1) {
  std::string s = "!!opencv-matrix\n  rows: " + std::to_string(rows) +
                  "\n  cols: " + std::to_string(cols) + "\n  dt: d\n  data: [";
  for (size_t i = 0; i < data.size(); ++i) s += (i ? ", " : "") + Fmt(data[i], decimals);
  return s + "]";
}

template <typename Derived>
std::string MatrixYaml(const Eigen::MatrixBase<Derived>& m, int decimals = -1) {
  std::vector<double> data;
  for (int r = 0; r < m.rows(); ++r) {
    for (int c = 0; c < m.cols(); ++c) data.push_back(m(r, c));
  }
  return MatrixYaml(static_cast<int>(m.rows()), static_cast<int>(m.cols()), data, decimals);
}

std::string NamesYaml(const std::vector<std::string>& names) {
  std::string s;
  for (const std::string& n : names) s += "\n  - \"" + n + "\"";
  return s;
}

Vec3 Rodrigues(const Mat3& R) {
  cv::Mat m(3, 3, CV_64F), r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m.at<double>(i, j) = R(i, j);
  }
  cv::Rodrigues(m, r);
  return Vec3(r.at<double>(0), r.at<double>(1), r.at<double>(2));
}

Mat3 FromRodrigues(const Vec3& v) {
  cv::Mat r = (cv::Mat_<double>(3, 1) << v.x(), v.y(), v.z()), m;
  cv::Rodrigues(r, m);
  Mat3 R;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) R(i, j) = m.at<double>(i, j);
  }
  return R;
}

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  ASSERT_TRUE(out.good()) << path;
}

// Cameras of a ring with distortion and a little calibration error, so that no entry is special.
std::vector<Camera> TestCameras(int count) {
  RingRigOptions options;
  options.num_cameras = count;
  options.width = 1280;
  options.height = 720;
  options.distortion << -0.21, 0.043, 1.3e-3, -7e-4, -0.011;
  std::vector<Camera> cameras = MakeRingRig(options);
  for (size_t i = 0; i < cameras.size(); ++i) {
    cameras[i] = PerturbCamera(cameras[i], 0.01, 0.02, 100 + static_cast<uint32_t>(i));
    cameras[i].K(0, 0) += 3.3 * i;
    cameras[i].K(0, 2) += 0.7 * i;
    cameras[i].dist[0] += 0.01 * i;
  }
  return cameras;
}

// Full-precision EasyMocap documents for `cameras`.
void MakeDocs(const std::vector<Camera>& cameras, YamlDoc* intri, YamlDoc* extri) {
  std::vector<std::string> names;
  for (const Camera& c : cameras) names.push_back(c.name);
  intri->Set("names", NamesYaml(names));
  extri->Set("names", NamesYaml(names));
  for (const Camera& c : cameras) {
    intri->Set("K_" + c.name, MatrixYaml(c.K));
    intri->Set("dist_" + c.name, MatrixYaml(c.dist.transpose()));
    intri->Set("H_" + c.name, std::to_string(c.height));
    intri->Set("W_" + c.name, std::to_string(c.width));
    extri->Set("R_" + c.name, MatrixYaml(Rodrigues(c.R)));
    extri->Set("Rot_" + c.name, MatrixYaml(c.R));
    extri->Set("T_" + c.name, MatrixYaml(c.T));
  }
}

void ExpectSameCamera(const Camera& a, const Camera& b, double tol) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.width, b.width) << a.name;
  EXPECT_EQ(a.height, b.height) << a.name;
  EXPECT_LT((a.K - b.K).cwiseAbs().maxCoeff(), tol) << a.name;
  EXPECT_LT((a.dist - b.dist).cwiseAbs().maxCoeff(), tol) << a.name;
  EXPECT_LT((a.R - b.R).cwiseAbs().maxCoeff(), tol) << a.name;
  EXPECT_LT((a.T - b.T).cwiseAbs().maxCoeff(), tol) << a.name;
}

using testing::ExpectError;

TEST(CalibrationIo, WriteThenReadRoundTrips) {
  const fs::path dir = testing::ScratchDir("calibration_round_trip");
  std::vector<Camera> cameras = TestCameras(8);
  cameras[3].K(0, 1) = 0.25;  // skew survives too
  cameras[5].name = "side_cam-2";
  ASSERT_TRUE(WriteEasyMocapCalibration(cameras, dir / "intri.yml", dir / "extri.yml").ok());
  const Result<std::vector<Camera>> read = ReadCaptureCalibration(dir);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  ASSERT_EQ(read->size(), cameras.size());
  // Doubles are written with 17 significant digits (exact); R comes back through a Rodrigues
  // vector, which costs a few 1e-16. 1e-12 is the contract.
  for (size_t i = 0; i < cameras.size(); ++i) ExpectSameCamera((*read)[i], cameras[i], 1e-12);
}

TEST(CalibrationIo, WrittenFilesReadTheSameWithPlainFileStorage) {
  const fs::path dir = testing::ScratchDir("calibration_plain_file_storage");
  const std::vector<Camera> cameras = TestCameras(3);
  ASSERT_TRUE(
      WriteEasyMocapCalibration(cameras, dir / "in" / "intri.yml", dir / "ex" / "extri.yml").ok());
  cv::FileStorage intri((dir / "in" / "intri.yml").string(), cv::FileStorage::READ);
  cv::FileStorage extri((dir / "ex" / "extri.yml").string(), cv::FileStorage::READ);
  ASSERT_TRUE(intri.isOpened() && extri.isOpened());
  for (cv::FileStorage* storage : {&intri, &extri}) {
    const cv::FileNode names = (*storage)["names"];
    ASSERT_TRUE(names.isSeq());
    ASSERT_EQ(names.size(), cameras.size());
    for (size_t i = 0; i < cameras.size(); ++i) {
      EXPECT_TRUE(names[static_cast<int>(i)].isString()) << "names are strings, not numbers";
      EXPECT_EQ(static_cast<std::string>(names[static_cast<int>(i)]), cameras[i].name);
    }
  }
  for (const Camera& cam : cameras) {
    cv::Mat K, dist, R, Rot, T;
    intri["K_" + cam.name] >> K;
    intri["dist_" + cam.name] >> dist;
    extri["R_" + cam.name] >> R;
    extri["Rot_" + cam.name] >> Rot;
    extri["T_" + cam.name] >> T;
    ASSERT_EQ(K.rows, 3);
    ASSERT_EQ(K.cols, 3);
    ASSERT_EQ(dist.rows, 1);
    ASSERT_EQ(dist.cols, 5);
    ASSERT_EQ(R.total(), 3u);
    ASSERT_EQ(Rot.rows, 3);
    ASSERT_EQ(T.rows, 3);
    ASSERT_EQ(T.cols, 1);
    EXPECT_EQ(static_cast<int>(intri["H_" + cam.name]), cam.height);
    EXPECT_EQ(static_cast<int>(intri["W_" + cam.name]), cam.width);
    const Mat3 from_r = FromRodrigues(Vec3(R.at<double>(0), R.at<double>(1), R.at<double>(2)));
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        EXPECT_EQ(K.at<double>(i, j), cam.K(i, j));
        EXPECT_EQ(Rot.at<double>(i, j), cam.R(i, j));
        // OpenCV's own Rodrigues of our R_ gives our R: the two agree on the convention.
        EXPECT_NEAR(from_r(i, j), cam.R(i, j), 1e-12);
      }
      EXPECT_EQ(T.at<double>(i), cam.T[i]);
    }
    for (int k = 0; k < 5; ++k) EXPECT_EQ(dist.at<double>(k), cam.dist[k]);
  }
}

TEST(CalibrationIo, ReadsFilesInTheEasyMocapLayout) {
  // Written the way EasyMocap's FileStorage writes them: CRLF, 6 decimals, quoted names; dist
  // as 5x1 for one camera, as D_ for another and as 1x4 for the third.
  const fs::path dir = testing::ScratchDir("calibration_easymocap_layout");
  const std::vector<Camera> truth = TestCameras(3);
  const std::vector<std::string> names = {"01", "02", "03"};
  YamlDoc intri, extri;
  intri.Set("names", NamesYaml(names));
  extri.Set("names", NamesYaml(names));
  std::vector<Vec3> rvecs;
  for (int i = 0; i < 3; ++i) {
    const Camera& c = truth[i];
    const std::string n = names[i];
    intri.Set("K_" + n, MatrixYaml(c.K, 6));
    if (i == 0) intri.Set("dist_" + n, MatrixYaml(c.dist, 6));
    if (i == 1) intri.Set("D_" + n, MatrixYaml(c.dist.transpose(), 6));
    if (i == 2) intri.Set("dist_" + n, MatrixYaml(c.dist.head<4>().transpose(), 6));
    intri.Set("H_" + n, std::to_string(c.height));
    intri.Set("W_" + n, std::to_string(c.width));
    rvecs.push_back(Rodrigues(c.R));
    extri.Set("R_" + n, MatrixYaml(rvecs.back(), 6));
    extri.Set("Rot_" + n, MatrixYaml(c.R, 6));
    extri.Set("T_" + n, MatrixYaml(c.T, 6));
  }
  WriteText(dir / "intri.yml", intri.Text(true, "\r\n"));
  WriteText(dir / "extri.yml", extri.Text(true, "\r\n"));
  const Result<std::vector<Camera>> read = ReadCaptureCalibration(dir);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  ASSERT_EQ(read->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const Camera& c = (*read)[i];
    EXPECT_EQ(c.name, names[i]);
    EXPECT_EQ(c.width, 1280);
    EXPECT_EQ(c.height, 720);
    // Values were printed with 6 decimals: they come back to within half a unit of the last one.
    EXPECT_LT((c.K - truth[i].K).cwiseAbs().maxCoeff(), 5.1e-7);
    EXPECT_LT((c.T - truth[i].T).cwiseAbs().maxCoeff(), 5.1e-7);
    EXPECT_LT((c.dist.head<4>() - truth[i].dist.head<4>()).cwiseAbs().maxCoeff(), 5.1e-7);
    if (i == 2) {
      EXPECT_EQ(c.dist[4], 0.0) << "a 1x4 dist is zero-padded";
    } else {
      EXPECT_NEAR(c.dist[4], truth[i].dist[4], 5.1e-7);
    }
    // R is EasyMocap's: the Rodrigues vector as printed, made a matrix (OpenCV's formula).
    Vec3 printed;
    for (int k = 0; k < 3; ++k) printed[k] = std::stod(Fmt(rvecs[i][k], 6));
    EXPECT_LT((c.R - FromRodrigues(printed)).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_TRUE(c.Validate().ok());
  }
}

TEST(CalibrationIo, AcceptsAMissingDirectiveIntegerNamesAndRotOnly) {
  const fs::path dir = testing::ScratchDir("calibration_lenient");
  std::vector<Camera> truth = TestCameras(2);
  truth[0].name = "1";
  truth[1].name = "2";
  YamlDoc intri, extri;
  MakeDocs(truth, &intri, &extri);
  intri.Set("names", "\n  - 1\n  - 2");  // unquoted: numbers, as some hand-written files have
  extri.Erase("R_1");                    // only the matrix, at 6 decimals
  extri.Set("Rot_1", MatrixYaml(truth[0].R, 6));
  extri.Erase("Rot_2");  // only the Rodrigues vector
  WriteText(dir / "intri.yml", intri.Text(false));
  WriteText(dir / "extri.yml", extri.Text(false));
  const Result<std::vector<Camera>> read = ReadCaptureCalibration(dir);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  ASSERT_EQ(read->size(), 2u);
  EXPECT_EQ((*read)[0].name, "1");
  EXPECT_EQ((*read)[1].name, "2");
  const Mat3& R = (*read)[0].R;
  // A 6-decimal matrix is projected onto the nearest rotation: orthonormal to rounding, and
  // within the printing error of the truth.
  EXPECT_LT((R * R.transpose() - Mat3::Identity()).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LT((R - truth[0].R).cwiseAbs().maxCoeff(), 2e-6);
  EXPECT_LT(((*read)[1].R - truth[1].R).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(CalibrationIo, LongerDistortionModelsNeedZeroExtraCoefficients) {
  const fs::path dir = testing::ScratchDir("calibration_dist8");
  const std::vector<Camera> truth = TestCameras(1);
  const std::string n = truth[0].name;
  YamlDoc intri, extri;
  MakeDocs(truth, &intri, &extri);
  std::vector<double> eight(truth[0].dist.data(), truth[0].dist.data() + 5);
  eight.insert(eight.end(), {0.0, 0.0, 0.0});
  intri.Set("dist_" + n, MatrixYaml(8, 1, eight));
  WriteText(dir / "intri.yml", intri.Text());
  WriteText(dir / "extri.yml", extri.Text());
  const Result<std::vector<Camera>> read = ReadCaptureCalibration(dir);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ((*read)[0].dist, truth[0].dist);

  eight[5] = 0.02;  // k4 of the rational model: not representable
  intri.Set("dist_" + n, MatrixYaml(1, 8, eight));
  WriteText(dir / "intri.yml", intri.Text());
  ExpectError(ReadCaptureCalibration(dir).status(),
              {(dir / "intri.yml").string(), "camera " + n, "dist_" + n, "coefficient 5"},
              "non-zero k4");
}

TEST(CalibrationIo, MissingImageSizeIsAnErrorUnlessTheCallerGivesOne) {
  const fs::path dir = testing::ScratchDir("calibration_sizes");
  // Without distortion: the sizes given below put the principal point far from the centre, and
  // the cameras' lens would fold inside such images (Camera::Validate).
  std::vector<Camera> truth = TestCameras(2);
  for (Camera& c : truth) c.dist.setZero();
  const std::string a = truth[0].name, b = truth[1].name;
  YamlDoc intri, extri;
  MakeDocs(truth, &intri, &extri);
  intri.Erase("W_" + a);
  intri.Erase("H_" + a);
  intri.Erase("W_" + b);
  WriteText(dir / "intri.yml", intri.Text());
  WriteText(dir / "extri.yml", extri.Text());
  ExpectError(ReadCaptureCalibration(dir).status(),
              {(dir / "intri.yml").string(), "camera " + a, "W_" + a, "width"}, "no W_");

  CalibrationReadOptions options;
  options.default_size = {640, 480};
  options.size_by_camera[a] = {1920, 1080};
  const Result<std::vector<Camera>> read = ReadCaptureCalibration(dir, options);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ((*read)[0].width, 1920);
  EXPECT_EQ((*read)[0].height, 1080);
  EXPECT_EQ((*read)[1].width, 640);               // the default, W_ is missing
  EXPECT_EQ((*read)[1].height, truth[1].height);  // the file's H_ wins

  options.rotation_tolerance = 0.0;
  ExpectError(ReadCaptureCalibration(dir, options).status(), {"rotation_tolerance"}, "bad options");
}

// One malformation of otherwise valid files, and what its message must name besides the file.
struct Malformation {
  std::string what;
  bool in_extri;  // which file is at fault
  std::function<void(YamlDoc* intri, YamlDoc* extri)> edit;
  std::vector<std::string> names;  // camera and field
};

TEST(CalibrationIo, EachMalformationIsReportedWithFileCameraAndField) {
  const fs::path dir = testing::ScratchDir("calibration_malformed");
  const std::vector<Camera> truth = TestCameras(3);
  const std::string c = truth[1].name;  // the camera at fault, "01"
  Mat3 scaled = truth[1].R * 1.001;
  Mat3 reflected = truth[1].R;
  reflected.row(1) *= -1.0;
  const Mat3 other = AxisAngle(Vec3::UnitX(), 0.01) * truth[1].R;

  const std::vector<Malformation> cases = {
      {"names missing", false, [](YamlDoc* i, YamlDoc*) { i->Erase("names"); }, {"names"}},
      {"names missing in extri", true, [](YamlDoc*, YamlDoc* e) { e->Erase("names"); }, {"names"}},
      {"names not a list",
       false,
       [](YamlDoc* i, YamlDoc*) { i->Set("names", "\"00\""); },
       {"names", "sequence"}},
      {"names empty", false, [](YamlDoc* i, YamlDoc*) { i->Set("names", "[]"); }, {"names"}},
      {"names twice",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("names", NamesYaml({"00", c, c, "02"}));
       },
       {"camera " + c, "names", "twice"}},
      {"camera only in intri",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("names", NamesYaml({"00", "02"}));
       },
       {"camera " + c, "names", "missing"}},
      {"camera only in extri",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("names", NamesYaml({"00", "02"}));
       },
       {"camera " + c, "names", "missing"}},
      {"K missing",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Erase("K_" + c); },
       {"camera " + c, "K_" + c, "missing"}},
      {"K 3x4",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("K_" + c, MatrixYaml(3, 4, {500, 0, 300, 0, 0, 500, 200, 0, 0, 0, 1, 0}));
       },
       {"camera " + c, "K_" + c, "3x3", "3x4"}},
      {"K too few values",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("K_" + c, "!!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 2, 3]");
       },
       {"camera " + c, "K_" + c, "9 values"}},
      {"K a scalar",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Set("K_" + c, "500"); },
       {"camera " + c, "K_" + c, "opencv-matrix"}},
      {"fx negative",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         Mat3 K = truth[1].K;
         K(0, 0) = -K(0, 0);
         i->Set("K_" + c, MatrixYaml(K));
       },
       {"camera " + c, "K_" + c, "focal"}},
      {"fy zero",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         Mat3 K = truth[1].K;
         K(1, 1) = 0.0;
         i->Set("K_" + c, MatrixYaml(K));
       },
       {"camera " + c, "K_" + c, "focal"}},
      {"K NaN",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("K_" + c,
                "!!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                "  data: [500, 0, .Nan, 0, 500, 200, 0, 0, 1]");
       },
       {"camera " + c, "K_" + c, "finite"}},
      {"dist missing",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Erase("dist_" + c); },
       {"camera " + c, "dist_" + c, "D_" + c, "missing"}},
      {"dist 3x3",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Set("dist_" + c, MatrixYaml(Mat3::Identity())); },
       {"camera " + c, "dist_" + c, "3x3"}},
      {"dist infinite",
       false,
       [&](YamlDoc* i, YamlDoc*) {
         i->Set("dist_" + c,
                "!!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n"
                "  data: [0.1, -.Inf, 0, 0, 0]");
       },
       {"camera " + c, "dist_" + c, "finite"}},
      {"H not an integer",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Set("H_" + c, "720.5"); },
       {"camera " + c, "H_" + c, "integer"}},
      {"W negative",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Set("W_" + c, "-1280"); },
       {"camera " + c, "W_" + c, "positive"}},
      {"W a string",
       false,
       [&](YamlDoc* i, YamlDoc*) { i->Set("W_" + c, "wide"); },
       {"camera " + c, "W_" + c, "integer"}},
      {"no rotation",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Erase("R_" + c);
         e->Erase("Rot_" + c);
       },
       {"camera " + c, "R_" + c, "Rot_" + c, "missing"}},
      {"R 2x1",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("R_" + c, MatrixYaml(2, 1, {0.1, 0.2}));
       },
       {"camera " + c, "R_" + c, "3x1", "2x1"}},
      {"Rot 3x1",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("Rot_" + c, MatrixYaml(3, 1, {0.1, 0.2, 0.3}));
       },
       {"camera " + c, "Rot_" + c, "3x3"}},
      {"Rot not orthonormal",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Erase("R_" + c);
         e->Set("Rot_" + c, MatrixYaml(scaled));
       },
       {"camera " + c, "Rot_" + c, "orthonormal"}},
      {"Rot a reflection",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Erase("R_" + c);
         e->Set("Rot_" + c, MatrixYaml(reflected));
       },
       {"camera " + c, "Rot_" + c, "reflection"}},
      {"R and Rot disagree",
       true,
       [&](YamlDoc*, YamlDoc* e) { e->Set("Rot_" + c, MatrixYaml(other)); },
       {"camera " + c, "R_" + c, "Rot_" + c, "disagree"}},
      {"R NaN",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("R_" + c, "!!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [.nan, 0, 0]");
       },
       {"camera " + c, "R_" + c, "finite"}},
      {"T missing",
       true,
       [&](YamlDoc*, YamlDoc* e) { e->Erase("T_" + c); },
       {"camera " + c, "T_" + c, "missing"}},
      {"T 4x1",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("T_" + c, MatrixYaml(4, 1, {1, 2, 3, 1}));
       },
       {"camera " + c, "T_" + c, "3x1", "4x1"}},
      {"T infinite",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("T_" + c, "!!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [1, .Inf, 0]");
       },
       {"camera " + c, "T_" + c, "finite"}},
      {"T two-channel",
       true,
       [&](YamlDoc*, YamlDoc* e) {
         e->Set("T_" + c, "!!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: \"2d\"\n  data: [1, 2, 3]");
       },
       {"camera " + c, "T_" + c, "single-channel"}},
  };
  const fs::path intri_path = dir / "intri.yml", extri_path = dir / "extri.yml";
  for (const Malformation& m : cases) {
    YamlDoc intri, extri;
    MakeDocs(truth, &intri, &extri);
    m.edit(&intri, &extri);
    WriteText(intri_path, intri.Text());
    WriteText(extri_path, extri.Text());
    const Result<std::vector<Camera>> read = ReadEasyMocapCalibration(intri_path, extri_path);
    std::vector<std::string> parts = m.names;
    parts.push_back((m.in_extri ? extri_path : intri_path).string() + ": ");
    ExpectError(read.status(), parts, m.what);
  }

  // The unmodified documents read, so each failure above is the malformation's.
  YamlDoc intri, extri;
  MakeDocs(truth, &intri, &extri);
  WriteText(intri_path, intri.Text());
  WriteText(extri_path, extri.Text());
  const Result<std::vector<Camera>> read = ReadEasyMocapCalibration(intri_path, extri_path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  for (size_t i = 0; i < truth.size(); ++i) ExpectSameCamera((*read)[i], truth[i], 1e-12);
}

TEST(CalibrationIo, MissingAndUnparsableFilesAreReported) {
  const fs::path dir = testing::ScratchDir("calibration_files");
  const std::vector<Camera> truth = TestCameras(2);
  ASSERT_TRUE(WriteEasyMocapCalibration(truth, dir / "intri.yml", dir / "extri.yml").ok());

  const Result<std::vector<Camera>> no_extri =
      ReadEasyMocapCalibration(dir / "intri.yml", dir / "nothing.yml");
  ExpectError(no_extri.status(), {(dir / "nothing.yml").string(), "does not exist"}, "no extri");
  EXPECT_EQ(no_extri.status().code(), StatusCode::kNotFound);
  ExpectError(ReadCaptureCalibration(dir / "no_such_capture").status(),
              {(dir / "no_such_capture" / "intri.yml").string(), "does not exist"}, "no folder");

  WriteText(dir / "bad.yml", "%YAML:1.0\n---\nnames: [ \"00\"\nK_00: : : {\n");
  ExpectError(ReadEasyMocapCalibration(dir / "bad.yml", dir / "extri.yml").status(),
              {(dir / "bad.yml").string(), "YAML", "line 4"}, "unparsable");
  WriteText(dir / "bad.yml", "names: [ \"00\"\nK_00: : : {\n");  // same, without the directive
  ExpectError(ReadEasyMocapCalibration(dir / "bad.yml", dir / "extri.yml").status(),
              {(dir / "bad.yml").string(), "YAML", "line 2"}, "unparsable, no directive");
  WriteText(dir / "bad.yml", "%YAML:1.0\n- 1\n- 2\n");
  ExpectError(ReadEasyMocapCalibration(dir / "bad.yml", dir / "extri.yml").status(),
              {(dir / "bad.yml").string(), "top level"}, "a sequence at the top");
  WriteText(dir / "bad.yml", "");
  ExpectError(ReadEasyMocapCalibration(dir / "bad.yml", dir / "extri.yml").status(),
              {(dir / "bad.yml").string(), "names", "missing"}, "empty file");
  ExpectError(ReadEasyMocapCalibration(dir, dir / "extri.yml").status(),
              {dir.string(), "not a file"}, "a folder");
}

TEST(CalibrationIo, WriteRejectsWhatCannotBeReadBack) {
  const fs::path dir = testing::ScratchDir("calibration_write_errors");
  std::vector<Camera> cameras = TestCameras(2);
  const fs::path intri = dir / "intri.yml", extri = dir / "extri.yml";
  ExpectError(WriteEasyMocapCalibration({}, intri, extri), {"no cameras"}, "empty");
  std::vector<Camera> bad = cameras;
  bad[1].name = "cam 1";
  ExpectError(WriteEasyMocapCalibration(bad, intri, extri), {"cam 1", "name"}, "space in name");
  bad = cameras;
  bad[1].name = bad[0].name;
  ExpectError(WriteEasyMocapCalibration(bad, intri, extri), {"camera " + bad[0].name, "twice"},
              "duplicate");
  bad = cameras;
  bad[1].K(1, 1) = -1.0;
  ExpectError(WriteEasyMocapCalibration(bad, intri, extri), {"camera " + bad[1].name, "fy"},
              "invalid camera");
  EXPECT_FALSE(fs::exists(intri)) << "nothing is written when the input is rejected";
}

}  // namespace
}  // namespace mocap
