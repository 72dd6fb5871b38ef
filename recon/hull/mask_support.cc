#include "recon/hull/mask_support.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <opencv2/imgproc.hpp>

namespace mocap {

Status MaskSupportOptions::Validate() const {
  if (min_vertices < 1) {
    return InvalidArgument("mask support: min_vertices = " + std::to_string(min_vertices) +
                           " must be >= 1");
  }
  return Status::Ok();
}

Result<MaskSupportResult> KeepHullSupportedParts(const std::vector<Camera>& cameras,
                                                 const std::vector<cv::Mat>& masks,
                                                 const TriMesh& hull,
                                                 const MaskSupportOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  if (cameras.size() != masks.size()) {
    return InvalidArgument("mask support: " + std::to_string(cameras.size()) + " cameras but " +
                           std::to_string(masks.size()) + " masks");
  }
  for (size_t v = 0; v < cameras.size(); ++v) {
    const cv::Mat& m = masks[v];
    if (m.type() != CV_8UC1) {
      return InvalidArgument("mask support: " + CameraLabel(cameras, v) + ": mask type " +
                             cv::typeToString(m.type()) + " is not CV_8UC1");
    }
    if (m.cols != cameras[v].width || m.rows != cameras[v].height) {
      return InvalidArgument(
          "mask support: " + CameraLabel(cameras, v) + ": mask size " + std::to_string(m.cols) +
          "x" + std::to_string(m.rows) + " does not match the calibration's " +
          std::to_string(cameras[v].width) + "x" + std::to_string(cameras[v].height));
    }
  }
  const int n = static_cast<int>(cameras.size());
  MaskSupportResult out;
  out.masks.resize(n);
  out.parts_dropped.assign(n, 0);
  out.pixels_dropped.assign(n, 0);
  if (hull.num_vertices() == 0) {
    for (int v = 0; v < n; ++v) out.masks[v] = masks[v];
    return out;
  }
  std::vector<std::string> errors(n);
#pragma omp parallel for schedule(dynamic, 1)
  for (int v = 0; v < n; ++v) {
    try {
      const cv::Mat& m = masks[v];
      const cv::Rect box = cv::boundingRect(m);
      if (box.empty()) {
        out.masks[v] = m;
        continue;
      }
      // Parts of the mask inside its foreground's box (labels 1..parts).
      cv::Mat labels;
      const int parts = cv::connectedComponents(m(box), labels, 8, CV_32S) - 1;
      std::vector<int> support(parts + 1, 0);
      for (int i = 0; i < hull.num_vertices(); ++i) {
        Eigen::Vector2d px;
        if (!cameras[v].Project(hull.V.row(i).transpose(), &px)) continue;
        const int x = static_cast<int>(std::lround(px.x())) - box.x;
        const int y = static_cast<int>(std::lround(px.y())) - box.y;
        if (x < 0 || y < 0 || x >= box.width || y >= box.height) continue;
        ++support[labels.at<int>(y, x)];
      }
      std::vector<uint8_t> keep(parts + 1, 0);
      for (int p = 1; p <= parts; ++p) {
        keep[p] = support[p] >= options.min_vertices;
        if (!keep[p]) ++out.parts_dropped[v];
      }
      if (out.parts_dropped[v] == 0) {
        out.masks[v] = m;
        continue;
      }
      cv::Mat kept = m.clone();
      cv::Mat roi = kept(box);
      int dropped = 0;
      for (int y = 0; y < box.height; ++y) {
        const int* l = labels.ptr<int>(y);
        uint8_t* o = roi.ptr<uint8_t>(y);
        for (int x = 0; x < box.width; ++x) {
          if (l[x] > 0 && !keep[l[x]]) {
            o[x] = 0;
            ++dropped;
          }
        }
      }
      out.pixels_dropped[v] = dropped;
      out.masks[v] = kept;
    } catch (const cv::Exception& e) {
      errors[v] = CameraLabel(cameras, v) + ": " + e.what();
    }
  }
  for (const std::string& e : errors) {
    if (!e.empty()) return Internal("mask support: " + e);
  }
  return out;
}

}  // namespace mocap
