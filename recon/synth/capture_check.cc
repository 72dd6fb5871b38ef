#include "recon/synth/capture_check.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "model/mesh_io.h"
#include "recon/camera/calibration_io.h"
#include "recon/raycast/mesh_raster.h"

namespace mocap {

namespace fs = std::filesystem;

namespace {

std::string FrameName(int frame) {
  std::ostringstream s;
  s << std::setw(6) << std::setfill('0') << frame;
  return s.str();
}

}  // namespace

Result<CaptureCheck> CheckSyntheticCapture(const fs::path& dir, const CaptureCheckOptions& opts) {
  CaptureCheck out;
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Camera> written, ReadCaptureCalibration(dir));
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Camera> cameras,
                         ReadCaptureCalibration(dir / "truth" / "cameras"));
  if (written.size() != cameras.size()) {
    return InvalidArgument(dir.string() + ": the capture's calibration has " +
                           std::to_string(written.size()) + " cameras, the truth " +
                           std::to_string(cameras.size()));
  }
  out.num_cameras = static_cast<int>(cameras.size());
  for (size_t c = 0; c < cameras.size(); ++c) {
    const Eigen::AngleAxisd d(written[c].R * cameras[c].R.transpose());
    out.max_calibration_rotation_error =
        std::max(out.max_calibration_rotation_error, d.angle() * 180.0 / 3.14159265358979);
    out.max_calibration_centre_error = std::max(out.max_calibration_centre_error,
                                                (written[c].Centre() - cameras[c].Centre()).norm());
  }
  const fs::path joints_path = dir / "truth" / "joints.json";
  std::ifstream jf(joints_path);
  if (!jf) return NotFound(joints_path.string() + ": cannot open");
  nlohmann::json joints;
  try {
    jf >> joints;
  } catch (const std::exception& e) {
    return InvalidArgument(joints_path.string() + ": not valid JSON: " + e.what());
  }
  if (!joints.contains("frames") || !joints["frames"].is_array()) {
    return InvalidArgument(joints_path.string() + ": no 'frames' array");
  }
  // The frames with a truth surface (truth/subject.json's truth_mesh_step; every frame when the
  // file or the entry is absent, as in captures written before it).
  int mesh_step = 1;
  {
    const fs::path subject_path = dir / "truth" / "subject.json";
    std::ifstream sf(subject_path);
    if (sf) {
      nlohmann::json subject;
      try {
        sf >> subject;
      } catch (const std::exception& e) {
        return InvalidArgument(subject_path.string() + ": not valid JSON: " + e.what());
      }
      const auto step = subject.find("truth_mesh_step");
      if (step != subject.end()) {
        if (!step->is_number_integer() || step->get<int>() < 0) {
          return InvalidArgument(subject_path.string() + ": truth_mesh_step: " + step->dump() +
                                 ", expected an integer >= 0");
        }
        mesh_step = step->get<int>();
      }
    }
  }
  if (mesh_step == 0) {
    return NotFound((dir / "truth" / "meshes").string() +
                    ": the capture was written without truth meshes, which the check needs");
  }
  int frames = static_cast<int>(joints["frames"].size());
  if (opts.max_frames > 0) frames = std::min(frames, opts.max_frames);
  out.num_frames = frames;

  long vertices_total = 0, vertices_in = 0, joints_total = 0, joints_in = 0;
  double iou_sum = 0;
  int iou_count = 0;
  out.min_view_vertices_inside_fraction = 1.0;
  out.min_mesh_iou = 1.0;
  const cv::Mat grow = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  for (int f = 0; f < frames; ++f) {
    const nlohmann::json& fr = joints["frames"][f];
    const int index = fr.value("index", f);
    if (index % mesh_step != 0) continue;  // no truth surface of this frame
    const fs::path mesh_path = dir / "truth" / "meshes" / (FrameName(index) + ".ply");
    MOCAP_ASSIGN_OR_RETURN(const TriMesh mesh, ReadMesh(mesh_path));
    std::vector<Vec3> joint_points;
    try {
      for (const auto& j : fr.at("joints")) {
        joint_points.emplace_back(j.at(0).get<double>(), j.at(1).get<double>(),
                                  j.at(2).get<double>());
      }
    } catch (const std::exception& e) {
      return InvalidArgument(joints_path.string() + ": frame " + std::to_string(f) +
                             ": malformed joints: " + e.what());
    }
    for (size_t c = 0; c < cameras.size(); ++c) {
      const Camera& cam = cameras[c];
      const fs::path mask_path = dir / "truth" / "masks" / cam.name / (FrameName(index) + ".png");
      const cv::Mat mask = cv::imread(mask_path.string(), cv::IMREAD_GRAYSCALE);
      if (mask.empty()) return NotFound(mask_path.string() + ": missing or unreadable");
      if (mask.cols != cam.width || mask.rows != cam.height) {
        return InvalidArgument(mask_path.string() + ": size " + std::to_string(mask.cols) + "x" +
                               std::to_string(mask.rows) + " does not match camera " + cam.name +
                               "'s " + std::to_string(cam.width) + "x" +
                               std::to_string(cam.height));
      }
      cv::Mat near;  // mask grown by two pixels: sub-pixel parts may cover no pixel centre
      cv::dilate(mask, near, grow);
      auto inside = [&](const Vec3& p) {
        Eigen::Vector2d px;
        if (!cam.Project(p, &px)) return false;
        const int x = static_cast<int>(std::lround(px.x())),
                  y = static_cast<int>(std::lround(px.y()));
        return x >= 0 && y >= 0 && x < cam.width && y < cam.height && near.at<uint8_t>(y, x) > 0;
      };
      // Vertices and the rasterised projection of every triangle.
      long in_view = 0, n_view = 0;
      for (int v = 0; v < mesh.num_vertices(); ++v) {
        Eigen::Vector2d p;
        if (!cam.Project(mesh.V.row(v).transpose(), &p) || !cam.InImage(p)) continue;
        ++n_view;
        if (inside(mesh.V.row(v).transpose())) ++in_view;
      }
      // Independent of the renderer: the projected triangles, rasterised at pixel centres.
      const cv::Mat raster = RasteriseSilhouette(cam, mesh);
      const double inter = cv::countNonZero(raster & mask);
      const double uni = cv::countNonZero(raster | mask);
      const double iou = uni > 0 ? inter / uni : 1.0;
      iou_sum += iou;
      ++iou_count;
      out.min_mesh_iou = std::min(out.min_mesh_iou, iou);
      const double frac = n_view > 0 ? static_cast<double>(in_view) / n_view : 1.0;
      out.min_view_vertices_inside_fraction = std::min(out.min_view_vertices_inside_fraction, frac);
      vertices_total += n_view;
      vertices_in += in_view;
      if (frac < opts.min_vertices_inside || iou < opts.min_mesh_iou) {
        std::ostringstream s;
        s << "camera " << cam.name << ", frame " << index << ": " << std::fixed
          << std::setprecision(4) << 100 * frac << "% of vertices inside the mask, IoU " << iou;
        out.problems.push_back(s.str());
      }
      for (size_t j = 0; j < joint_points.size(); ++j) {
        Eigen::Vector2d p;
        if (!cam.Project(joint_points[j], &p) || !cam.InImage(p)) continue;
        ++joints_total;
        if (inside(joint_points[j])) {
          ++joints_in;
        } else {
          out.problems.push_back("camera " + cam.name + ", frame " + std::to_string(index) +
                                 ": truth joint " + std::to_string(j) +
                                 " projects outside the mask");
        }
      }
    }
  }
  out.vertices_inside_fraction =
      vertices_total > 0 ? static_cast<double>(vertices_in) / vertices_total : 0.0;
  out.joints_inside_fraction =
      joints_total > 0 ? static_cast<double>(joints_in) / joints_total : 0.0;
  out.mean_mesh_iou = iou_count > 0 ? iou_sum / iou_count : 0.0;
  out.passed = frames > 0 && out.vertices_inside_fraction >= opts.min_vertices_inside &&
               out.min_mesh_iou >= opts.min_mesh_iou &&
               out.joints_inside_fraction >= opts.min_joints_inside;
  if (frames == 0) out.problems.push_back("the capture has no frames");
  return out;
}

}  // namespace mocap
