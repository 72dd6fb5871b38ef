// Pictures of a fit for people to judge: a camera image with the posed model's outline, its
// skeleton and the observed mask's contour drawn on it.
#pragma once

#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct OverlayOptions {
  cv::Scalar model_colour = cv::Scalar(0, 255, 0);   // model outline (BGR), default green
  cv::Scalar mask_colour = cv::Scalar(255, 0, 255);  // observed mask's contour, default magenta
  cv::Scalar bone_colour = cv::Scalar(255, 255, 0);  // bone lines, default cyan
  cv::Scalar joint_colour = cv::Scalar(0, 0, 255);   // joint dots, default red
  int line_thickness = 1;  // outlines and bones (px of the output image), in [1, 20]; default 1
  int joint_radius = 3;    // joint dots (px of the output image), in [0, 50], 0 = none; default 3

  Status Validate() const;
};

// A BGR copy (CV_8UC3) of `image` (CV_8UC1 gray or CV_8UC3 BGR) with, in this order (later on
// top): the contour of `mask` (CV_8UC1, nonzero = foreground; optional), the outline of the
// posed mesh's silhouette (V #V by 3 world metres), the bones (pairs of indices into
// `joint_positions`, #joints by 3 world metres) as lines and the joints as dots. The image may
// be the camera's size or a scaled copy of it (a thumbnail): the camera is scaled to the image,
// and a mask of another size is resized to it. Joints behind the camera and bones with an index
// out of range are not drawn. Returns an empty Mat for an empty image, an image of another type,
// or options that do not validate.
cv::Mat DrawFitOverlay(const cv::Mat& image, const Camera& camera, const TriMesh& posed_mesh,
                       const Points3& joint_positions,
                       const std::vector<std::pair<int, int>>& bones,
                       const cv::Mat& mask = cv::Mat(), const OverlayOptions& options = {});

}  // namespace mocap
