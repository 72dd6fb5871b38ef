#include "recon/camera/calibration_io.h"

#include <cmath>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>
#include <system_error>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <opencv2/core.hpp>

namespace mocap {
namespace {

namespace fs = std::filesystem;

// "intri.yml: camera 01: K_01: " — the prefix of every message about one key.
std::string Where(const fs::path& file, const std::string& camera, const std::string& key) {
  std::string s = file.string() + ": ";
  if (!camera.empty()) s += "camera " + camera + ": ";
  if (!key.empty()) s += key + ": ";
  return s;
}

std::string NodeKind(const cv::FileNode& node) {
  if (node.isInt()) return "an integer";
  if (node.isReal()) return "a number";
  if (node.isString()) return "a string";
  if (node.isSeq()) return "a sequence";
  if (node.isMap()) return "a map";
  return "an empty value";
}

// Reads a whole file and parses it as OpenCV YAML. OpenCV refuses a file without the "%YAML"
// directive that its own writer and EasyMocap put first; such files (written by hand or by other
// YAML writers) are accepted by adding the directive, and parse errors then report the file's own
// line numbers.
Status OpenYaml(const fs::path& file, cv::FileStorage* storage) {
  std::error_code ec;
  if (!fs::exists(file, ec)) return NotFound(file.string() + ": file does not exist");
  if (!fs::is_regular_file(file, ec)) return InvalidArgument(file.string() + ": not a file");
  std::ifstream in(file, std::ios::binary);
  std::ostringstream content;
  content << in.rdbuf();
  if (!in.good() && !in.eof()) return DataLoss(file.string() + ": cannot be read");
  std::string text = content.str();
  int added_lines = 0;
  if (text.compare(0, 5, "%YAML") != 0) {
    text = "%YAML:1.0\n" + text;
    added_lines = 1;
  }
  try {
    if (!storage->open(
            text, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML)) {
      return InvalidArgument(file.string() + ": not a valid OpenCV YAML file");
    }
  } catch (const cv::Exception& e) {
    // OpenCV puts "(<line>): <message>" into the function field of its parse errors.
    std::string detail = e.func;
    const size_t open = detail.find('('), close = detail.find("): ");
    if (open != std::string::npos && close != std::string::npos && close > open + 1) {
      const std::string digits = detail.substr(open + 1, close - open - 1);
      char* end = nullptr;
      const long line = std::strtol(digits.c_str(), &end, 10);
      if (end != nullptr && *end == '\0') {
        detail = "line " + std::to_string(line - added_lines) + ": " + detail.substr(close + 3);
      }
    } else if (detail.empty()) {
      detail = e.err;
    }
    return InvalidArgument(file.string() + ": not a valid OpenCV YAML file (" + detail + ")");
  }
  const cv::FileNode root = storage->root();
  if (!root.empty() && !root.isMap()) {
    return InvalidArgument(file.string() +
                           ": expected a map of keys (names, K_<cam>, ...) at the "
                           "top level, found " +
                           NodeKind(root));
  }
  return Status::Ok();
}

// The camera names of a file, in order.
Result<std::vector<std::string>> ReadNames(const cv::FileStorage& storage, const fs::path& file) {
  const std::string where = Where(file, "", "names");
  const cv::FileNode node = storage["names"];
  if (node.empty() || node.isNone()) {
    return InvalidArgument(where + "missing (expected a sequence of camera names)");
  }
  if (!node.isSeq()) {
    return InvalidArgument(where + "expected a sequence of camera names, found " + NodeKind(node));
  }
  std::vector<std::string> names;
  std::set<std::string> seen;
  for (int i = 0; i < static_cast<int>(node.size()); ++i) {
    const cv::FileNode item = node[i];
    std::string name;
    if (item.isString()) {
      name = static_cast<std::string>(item);
    } else if (item.isInt()) {
      name = std::to_string(static_cast<int>(item));
    } else {
      return InvalidArgument(where + "entry " + std::to_string(i) + ": expected a string, found " +
                             NodeKind(item));
    }
    if (name.empty()) {
      return InvalidArgument(where + "entry " + std::to_string(i) + ": empty camera name");
    }
    if (!seen.insert(name).second) {
      return InvalidArgument(where + "camera " + name + " is listed twice");
    }
    names.push_back(name);
  }
  if (names.empty()) return InvalidArgument(where + "empty (expected at least one camera name)");
  return names;
}

// An !!opencv-matrix node (rows, cols, dt, data) as a double matrix with finite entries.
// Parsed here rather than by cv::read so that every malformation gets a precise message.
Result<Eigen::MatrixXd> ReadMatrix(const cv::FileNode& node, const std::string& where) {
  if (!node.isMap()) {
    return InvalidArgument(where + "expected an !!opencv-matrix (rows, cols, dt, data), found " +
                           NodeKind(node));
  }
  const cv::FileNode rows_node = node["rows"], cols_node = node["cols"], data = node["data"];
  const cv::FileNode dt = node["dt"];
  if (!rows_node.isInt() || !cols_node.isInt()) {
    return InvalidArgument(where + "expected integer 'rows' and 'cols' in the !!opencv-matrix");
  }
  const int rows = static_cast<int>(rows_node), cols = static_cast<int>(cols_node);
  if (rows <= 0 || cols <= 0) {
    return InvalidArgument(where + "expected a non-empty matrix, found " + std::to_string(rows) +
                           "x" + std::to_string(cols));
  }
  if (!dt.empty() && dt.isString()) {
    const std::string type = static_cast<std::string>(dt);
    if (type.size() != 1 || std::string("ucwsifdh").find(type[0]) == std::string::npos) {
      return InvalidArgument(where + "expected a single-channel matrix, found dt '" + type + "'");
    }
  }
  if (!data.isSeq()) {
    return InvalidArgument(where + "expected a 'data' sequence of numbers in the !!opencv-matrix");
  }
  const size_t expected = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  if (data.size() != expected) {
    return InvalidArgument(where + "a " + std::to_string(rows) + "x" + std::to_string(cols) +
                           " matrix needs " + std::to_string(expected) + " values, found " +
                           std::to_string(data.size()));
  }
  Eigen::MatrixXd m(rows, cols);
  for (int i = 0; i < rows * cols; ++i) {
    const cv::FileNode value = data[i];
    if (!value.isInt() && !value.isReal()) {
      return InvalidArgument(where + "value " + std::to_string(i) + ": expected a number, found " +
                             NodeKind(value));
    }
    const double v = static_cast<double>(value);
    if (!std::isfinite(v)) {
      return InvalidArgument(where + "value (" + std::to_string(i / cols) + ", " +
                             std::to_string(i % cols) + ") is " + FormatNumber(v) +
                             " (expected a finite number)");
    }
    m(i / cols, i % cols) = v;
  }
  return m;
}

std::string Shape(const Eigen::MatrixXd& m) {
  return std::to_string(m.rows()) + "x" + std::to_string(m.cols());
}

Result<Eigen::MatrixXd> ReadRequiredMatrix(const cv::FileStorage& storage, const fs::path& file,
                                           const std::string& camera, const std::string& key,
                                           const std::string& expected) {
  const cv::FileNode node = storage[key];
  if (node.empty() || node.isNone()) {
    return InvalidArgument(Where(file, camera, key) + "missing (expected " + expected + ")");
  }
  return ReadMatrix(node, Where(file, camera, key));
}

// A 3-vector stored as 3x1 or 1x3.
Result<Vec3> ReadVector3(const cv::FileStorage& storage, const fs::path& file,
                         const std::string& camera, const std::string& key,
                         const std::string& what) {
  MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd m,
                         ReadRequiredMatrix(storage, file, camera, key, "a 3x1 " + what));
  if (!((m.rows() == 3 && m.cols() == 1) || (m.rows() == 1 && m.cols() == 3))) {
    return InvalidArgument(Where(file, camera, key) + "expected a 3x1 " + what + ", found " +
                           Shape(m));
  }
  return Vec3(m(0), m(1), m(2));
}

// W_<cam> / H_<cam>: a positive integer (an integral real is accepted), or `fallback` (> 0) when
// the key is absent.
Result<int> ReadImageExtent(const cv::FileStorage& storage, const fs::path& file,
                            const std::string& camera, const std::string& key, int fallback,
                            const char* what) {
  const std::string where = Where(file, camera, key);
  const cv::FileNode node = storage[key];
  if (node.empty() || node.isNone()) {
    if (fallback > 0) return fallback;
    return InvalidArgument(where + "missing (expected the image " + what +
                           " in pixels as an integer; or pass a size in CalibrationReadOptions)");
  }
  double v = 0.0;
  if (node.isInt()) {
    v = static_cast<int>(node);
  } else if (node.isReal()) {
    v = static_cast<double>(node);
  } else {
    return InvalidArgument(where + "expected the image " + what + " as an integer, found " +
                           NodeKind(node));
  }
  if (!std::isfinite(v) || v != std::floor(v) || v <= 0 || v > 1e6) {
    return InvalidArgument(where + "expected a positive integer image " + what + ", found " +
                           FormatNumber(v));
  }
  return static_cast<int>(v);
}

Mat3 RotationFromRodrigues(const Vec3& r) {
  const double angle = r.norm();
  if (angle < 1e-12) {  // first order: I + [r]x, exact to rounding at this size
    Mat3 m;
    m << 1.0, -r.z(), r.y(),  //
        r.z(), 1.0, -r.x(),   //
        -r.y(), r.x(), 1.0;
    return m;
  }
  return Eigen::AngleAxisd(angle, r / angle).toRotationMatrix();
}

Vec3 RodriguesFromRotation(const Mat3& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// The rotation nearest to m (Frobenius norm), for a matrix whose determinant is positive.
Mat3 NearestRotation(const Mat3& m) {
  const Eigen::JacobiSVD<Mat3> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 r = svd.matrixU() * svd.matrixV().transpose();
  if (r.determinant() < 0) {
    Mat3 u = svd.matrixU();
    u.col(2) = -u.col(2);
    r = u * svd.matrixV().transpose();
  }
  return r;
}

// Reads one camera's intrinsics from intri.yml into *cam.
Status ReadIntrinsics(const cv::FileStorage& storage, const fs::path& file, const std::string& name,
                      const CalibrationReadOptions& options, Camera* cam) {
  const std::string k_key = "K_" + name;
  MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd K,
                         ReadRequiredMatrix(storage, file, name, k_key, "a 3x3 intrinsic matrix"));
  if (K.rows() != 3 || K.cols() != 3) {
    return InvalidArgument(Where(file, name, k_key) + "expected a 3x3 matrix, found " + Shape(K));
  }
  if (!(K(0, 0) > 0.0) || !(K(1, 1) > 0.0)) {
    return InvalidArgument(Where(file, name, k_key) +
                           "focal lengths fx = " + FormatNumber(K(0, 0)) +
                           ", fy = " + FormatNumber(K(1, 1)) + " (expected both positive)");
  }
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || K(2, 2) != 1.0) {
    return InvalidArgument(Where(file, name, k_key) +
                           "expected the form [fx s cx; 0 fy cy; 0 0 1], found last row [" +
                           FormatNumber(K(2, 0)) + ", " + FormatNumber(K(2, 1)) + ", " +
                           FormatNumber(K(2, 2)) + "] and K(1,0) = " + FormatNumber(K(1, 0)));
  }
  cam->K = K;

  std::string dist_key = "dist_" + name;
  {
    const cv::FileNode node = storage[dist_key];
    if (node.empty() || node.isNone()) dist_key = "D_" + name;
  }
  MOCAP_ASSIGN_OR_RETURN(
      const Eigen::MatrixXd d,
      ReadRequiredMatrix(
          storage, file, name, dist_key,
          "1x5 distortion coefficients (k1, k2, p1, p2, k3), as dist_" + name + " or D_" + name));
  const Eigen::Index n = d.size();
  const bool vector_shape = d.rows() == 1 || d.cols() == 1;
  if (!vector_shape || !(n == 4 || n == 5 || n == 8 || n == 12 || n == 14)) {
    return InvalidArgument(Where(file, name, dist_key) +
                           "expected 4, 5, 8, 12 or 14 coefficients as a 1xN or Nx1 matrix, "
                           "found " +
                           Shape(d));
  }
  const Eigen::VectorXd coefficients = Eigen::Map<const Eigen::VectorXd>(d.data(), n);
  for (Eigen::Index i = 5; i < n; ++i) {
    if (coefficients[i] != 0.0) {
      return InvalidArgument(Where(file, name, dist_key) + "coefficient " + std::to_string(i) +
                             " is " + FormatNumber(coefficients[i]) +
                             " but only the 5-coefficient model (k1, k2, p1, p2, k3) is "
                             "supported (expected the coefficients after the fifth to be 0)");
    }
  }
  cam->dist.setZero();
  cam->dist.head(std::min<Eigen::Index>(n, 5)) = coefficients.head(std::min<Eigen::Index>(n, 5));

  ImageSize fallback = options.default_size;
  if (auto it = options.size_by_camera.find(name); it != options.size_by_camera.end()) {
    if (it->second.width > 0) fallback.width = it->second.width;
    if (it->second.height > 0) fallback.height = it->second.height;
  }
  MOCAP_ASSIGN_OR_RETURN(
      cam->width, ReadImageExtent(storage, file, name, "W_" + name, fallback.width, "width"));
  MOCAP_ASSIGN_OR_RETURN(
      cam->height, ReadImageExtent(storage, file, name, "H_" + name, fallback.height, "height"));
  return Status::Ok();
}

// Reads one camera's extrinsics from extri.yml into *cam.
Status ReadExtrinsics(const cv::FileStorage& storage, const fs::path& file, const std::string& name,
                      const CalibrationReadOptions& options, Camera* cam) {
  const std::string r_key = "R_" + name, rot_key = "Rot_" + name, t_key = "T_" + name;
  const cv::FileNode r_node = storage[r_key], rot_node = storage[rot_key];
  const bool has_r = !(r_node.empty() || r_node.isNone());
  const bool has_rot = !(rot_node.empty() || rot_node.isNone());
  if (!has_r && !has_rot) {
    return InvalidArgument(Where(file, name, r_key) + "missing (expected a 3x1 Rodrigues vector " +
                           r_key + " or a 3x3 rotation matrix " + rot_key + ")");
  }
  const double tol = options.rotation_tolerance;
  std::optional<Mat3> from_r, from_rot;
  if (has_r) {
    MOCAP_ASSIGN_OR_RETURN(const Vec3 r,
                           ReadVector3(storage, file, name, r_key, "Rodrigues rotation vector"));
    from_r = RotationFromRodrigues(r);
  }
  if (has_rot) {
    MOCAP_ASSIGN_OR_RETURN(const Eigen::MatrixXd m,
                           ReadMatrix(rot_node, Where(file, name, rot_key)));
    if (m.rows() != 3 || m.cols() != 3) {
      return InvalidArgument(Where(file, name, rot_key) + "expected a 3x3 rotation matrix, found " +
                             Shape(m));
    }
    const Mat3 rot = m;
    const double error = (rot.transpose() * rot - Mat3::Identity()).cwiseAbs().maxCoeff();
    if (error > tol) {
      return InvalidArgument(Where(file, name, rot_key) +
                             "not a rotation: max |R^T R - I| = " + FormatNumber(error) +
                             " (expected orthonormal within " + FormatNumber(tol) + ")");
    }
    if (rot.determinant() < 0.0) {
      return InvalidArgument(Where(file, name, rot_key) + "not a rotation: determinant " +
                             FormatNumber(rot.determinant()) + " (a reflection; expected +1)");
    }
    from_rot = NearestRotation(rot);
  }
  if (from_r && from_rot) {
    const double diff = (*from_r - *from_rot).cwiseAbs().maxCoeff();
    if (diff > tol) {
      return InvalidArgument(Where(file, name, r_key + " / " + rot_key) +
                             "the Rodrigues vector and the rotation matrix disagree: max element "
                             "difference " +
                             FormatNumber(diff) + " (expected within " + FormatNumber(tol) + ")");
    }
  }
  cam->R = from_r ? *from_r : *from_rot;
  MOCAP_ASSIGN_OR_RETURN(cam->T, ReadVector3(storage, file, name, t_key, "translation (metres)"));
  return Status::Ok();
}

bool IsKeySafe(const std::string& name) {
  if (name.empty()) return false;
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

cv::Mat ToCv(const Eigen::MatrixXd& m) {
  cv::Mat out(static_cast<int>(m.rows()), static_cast<int>(m.cols()), CV_64F);
  for (int r = 0; r < out.rows; ++r) {
    for (int c = 0; c < out.cols; ++c) out.at<double>(r, c) = m(r, c);
  }
  return out;
}

void WriteNames(const std::vector<Camera>& cameras, cv::FileStorage* storage) {
  *storage << "names"
           << "[";
  for (const Camera& cam : cameras) *storage << cam.name;
  *storage << "]";
}

}  // namespace

Status CalibrationReadOptions::Validate() const {
  if (default_size.width < 0 || default_size.height < 0) {
    return InvalidArgument("CalibrationReadOptions: default_size: expected non-negative sizes");
  }
  for (const auto& [name, size] : size_by_camera) {
    if (size.width < 0 || size.height < 0) {
      return InvalidArgument("CalibrationReadOptions: size_by_camera: camera " + name +
                             ": expected non-negative sizes");
    }
  }
  if (!(rotation_tolerance > 0.0) || !std::isfinite(rotation_tolerance)) {
    return InvalidArgument(
        "CalibrationReadOptions: rotation_tolerance: expected a positive "
        "finite number, found " +
        FormatNumber(rotation_tolerance));
  }
  return Status::Ok();
}

Result<std::vector<Camera>> ReadEasyMocapCalibration(const fs::path& intri, const fs::path& extri,
                                                     const CalibrationReadOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  try {
    cv::FileStorage intri_storage, extri_storage;
    MOCAP_RETURN_IF_ERROR(OpenYaml(intri, &intri_storage));
    MOCAP_RETURN_IF_ERROR(OpenYaml(extri, &extri_storage));
    MOCAP_ASSIGN_OR_RETURN(const std::vector<std::string> intri_names,
                           ReadNames(intri_storage, intri));
    MOCAP_ASSIGN_OR_RETURN(const std::vector<std::string> extri_names,
                           ReadNames(extri_storage, extri));
    const std::set<std::string> in_intri(intri_names.begin(), intri_names.end());
    const std::set<std::string> in_extri(extri_names.begin(), extri_names.end());
    for (const std::string& name : intri_names) {
      if (in_extri.count(name) == 0) {
        return InvalidArgument(Where(extri, name, "names") + "camera listed in " + intri.string() +
                               " is missing from this file");
      }
    }
    for (const std::string& name : extri_names) {
      if (in_intri.count(name) == 0) {
        return InvalidArgument(Where(intri, name, "names") + "camera listed in " + extri.string() +
                               " is missing from this file");
      }
    }

    std::vector<Camera> cameras;
    cameras.reserve(intri_names.size());
    for (const std::string& name : intri_names) {
      Camera cam;
      cam.name = name;
      MOCAP_RETURN_IF_ERROR(ReadIntrinsics(intri_storage, intri, name, options, &cam));
      MOCAP_RETURN_IF_ERROR(ReadExtrinsics(extri_storage, extri, name, options, &cam));
      MOCAP_RETURN_IF_ERROR(cam.Validate().WithContext(intri.string() + ", " + extri.string()));
      cameras.push_back(std::move(cam));
    }
    return cameras;
  } catch (const cv::Exception& e) {
    // Node accessors assert on unexpected node types; the checks above should leave none.
    return InvalidArgument(intri.string() + ", " + extri.string() +
                           ": malformed calibration (OpenCV: " + e.err + ")");
  }
}

Result<std::vector<Camera>> ReadCaptureCalibration(const fs::path& capture_dir,
                                                   const CalibrationReadOptions& options) {
  return ReadEasyMocapCalibration(capture_dir / "intri.yml", capture_dir / "extri.yml", options);
}

Status WriteEasyMocapCalibration(const std::vector<Camera>& cameras, const fs::path& intri,
                                 const fs::path& extri) {
  if (cameras.empty()) return InvalidArgument("calibration: no cameras to write");
  std::set<std::string> seen;
  for (const Camera& cam : cameras) {
    if (!IsKeySafe(cam.name)) {
      return InvalidArgument("camera '" + cam.name +
                             "': name: expected a non-empty name of [A-Za-z0-9_-] (it becomes a "
                             "YAML key)");
    }
    if (!seen.insert(cam.name).second) {
      return InvalidArgument("camera " + cam.name + ": name: listed twice");
    }
    MOCAP_RETURN_IF_ERROR(cam.Validate());
  }
  for (const fs::path& file : {intri, extri}) {
    if (file.has_parent_path()) {
      std::error_code ec;
      fs::create_directories(file.parent_path(), ec);
      if (ec) {
        return InvalidArgument(file.string() + ": cannot create the folder (" + ec.message() + ")");
      }
    }
  }
  try {
    {
      cv::FileStorage storage;
      if (!storage.open(intri.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML)) {
        return InvalidArgument(intri.string() + ": cannot be opened for writing");
      }
      WriteNames(cameras, &storage);
      for (const Camera& cam : cameras) {
        storage << "K_" + cam.name << ToCv(cam.K);
        storage << "dist_" + cam.name << ToCv(cam.dist.transpose());
        storage << "H_" + cam.name << cam.height;
        storage << "W_" + cam.name << cam.width;
      }
      storage.release();
    }
    {
      cv::FileStorage storage;
      if (!storage.open(extri.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML)) {
        return InvalidArgument(extri.string() + ": cannot be opened for writing");
      }
      WriteNames(cameras, &storage);
      for (const Camera& cam : cameras) {
        storage << "R_" + cam.name << ToCv(RodriguesFromRotation(cam.R));
        storage << "Rot_" + cam.name << ToCv(cam.R);
        storage << "T_" + cam.name << ToCv(cam.T);
      }
      storage.release();
    }
  } catch (const cv::Exception& e) {
    return InvalidArgument(intri.string() + ", " + extri.string() +
                           ": writing failed (OpenCV: " + e.err + ")");
  }
  for (const fs::path& file : {intri, extri}) {
    std::error_code ec;
    if (!fs::is_regular_file(file, ec) || fs::file_size(file, ec) == 0) {
      return DataLoss(file.string() + ": was not written");
    }
  }
  return Status::Ok();
}

}  // namespace mocap
