// The silhouette of a mesh in a camera, by rasterising its projected triangles (pixel centres
// inside a triangle are set): the same sampling as one ray per pixel centre, without ray casts.
#pragma once

#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "recon/camera/camera.h"

namespace mocap {

// CV_8UC1 mask of the camera's size, 255 where a triangle covers the pixel centre. Triangles with
// a vertex behind the camera are skipped.
cv::Mat RasteriseSilhouette(const Camera& camera, const TriMesh& mesh);

// The same for a closed mesh with outward normals (a visual hull, a body): only the triangles
// that face the camera are rasterised. Every ray through the silhouette enters the volume through
// one of them first, so the mask is the same (up to pixel centres on a shared edge) at about half
// the cost.
cv::Mat RasteriseClosedSilhouette(const Camera& camera, const TriMesh& mesh);

// Sets the pixels of `raster` (CV_8UC1) whose centres lie inside triangle (a, b, c), given in
// pixels, either orientation.
void RasteriseTriangle(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                       cv::Mat* raster);

}  // namespace mocap
