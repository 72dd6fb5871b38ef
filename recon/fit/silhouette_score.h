// How well a posed body mesh explains the silhouettes of several calibrated views: per-view
// intersection over union of the model's mask with the observed mask, and the symmetric mean
// distance between their contours. Built for a global pose search that scores thousands of
// candidates (a coarse "search" resolution, well under a millisecond for 8 views) and for
// reporting at full resolution.
//
// Model masks are pixel-centre samplings of the mesh: a pixel is inside when its centre is
// covered by a projected triangle (the same sampling as one ray per pixel centre, which the
// Embree renderer of the synthetic captures uses). At the search resolution, the observed masks
// are reduced by `search_scale`: a coarse pixel is foreground when at least half of its
// search_scale x search_scale block is, and the camera is scaled to match (fx, fy, s divided by
// the scale, principal point moved so that a coarse pixel's centre is its block's centre).
//
// Contour distance of one view, in full-resolution pixels: with dC_X(p) the Euclidean distance
// from pixel centre p to the nearest contour pixel of mask X (its foreground pixels with a
// background 4-neighbour; outside the image counts as background),
//   d = scale * (mean over model contour pixels of dC_observed + mean over observed contour
//                pixels of dC_model) / 2,
// so it is 0 when the contours coincide. When only one of the two masks is empty the view's
// distance is the image diagonal (full-res pixels); when both are, 0. The IoU of two empty masks
// is 1.
//
// Cost, the one scalar a search minimises:
//   cost = (1 - mean_iou) + contour_weight * mean_contour_distance.
// The IoU term is the agreement that matters; the contour term adds a slope where the IoU is
// flat (a model beside the person overlaps nothing, however far away it is).
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

// How model masks are made. Both sample pixel centres; fit_benchmark measures them on 8 views of
// 1024 x 1024 (CPU time per 8-view evaluation of the template body, on a 2-core machine shared
// with other work: at the search resolution kRaster 0.9-1.1 ms, kRaster drawing every face
// 2.0 ms, kEmbree 6.5 ms; at full resolution 6, 9 and 38 ms).
enum class ModelMaskRenderer {
  // Fixed-point rasterisation of the projected mesh (1/256 px). With cull_back_faces, the
  // silhouette of the camera-facing triangles is filled from its contour edges by the nonzero
  // winding rule (see silhouette_score.cc), otherwise every triangle is drawn.
  kRaster,
  // One Embree ray per pixel centre inside the model's projected bounding box (a per-scratch
  // scene, refitted for each new pose).
  kEmbree,
};

struct SilhouetteTargetOptions {
  int search_scale = 4;          // masks and cameras downsampled by this factor for fast scoring
                                 // (1 = full res), in [1, 16]; default 4
  int boundary_stride = 4;       // BoundaryPixels() keeps every n-th contour pixel (raster order),
                                 // in [1, 1000]; default 4
  double contour_weight = 0.01;  // weight of mean_contour_distance in the cost, per full-res
                                 // pixel, >= 0; default 0.01 (10 px count as 0.1 of IoU)
  ModelMaskRenderer renderer = ModelMaskRenderer::kRaster;  // model masks; default kRaster
  bool cull_back_faces = true;  // kRaster: only the triangles facing the camera make the
                                // silhouette, which for a closed mesh with outward (counter-
                                // clockwise) faces, such as a posed body, covers the same pixels
                                // as all of them, three times faster; false for open meshes or
                                // meshes of mixed orientation. Default true

  Status Validate() const;
};

// The observed side of the comparison: per view the camera, the mask, distance transforms and
// contour pixels, at full and at search resolution. Immutable after Create(); copies share the
// data, and every const method may be called from many threads at once.
class SilhouetteTarget {
 public:
  // One mask per camera (CV_8UC1, nonzero = foreground) of the camera's image size. Errors name
  // the camera: "camera 03: mask size 640x480 does not match the calibration's 1024x1024".
  static Result<SilhouetteTarget> Create(const std::vector<Camera>& cameras,
                                         const std::vector<cv::Mat>& masks,
                                         const SilhouetteTargetOptions& options = {});

  int num_views() const;
  const SilhouetteTargetOptions& options() const;
  // The full-resolution camera and mask (CV_8UC1, 0 / 255) of view v.
  const Camera& camera(int v) const;
  const cv::Mat& mask(int v) const;
  // The search-resolution camera and mask of view v (the same as above when search_scale is 1).
  const Camera& search_camera(int v) const;
  const cv::Mat& search_mask(int v) const;

  // Views are indexed 0 <= v < num_views(), in the order of Create()'s cameras.
  // Distance in full-res pixels from a pixel position to the nearest foreground / background
  // pixel centre (bilinear between pixel centres; 0 on the pixels themselves). Outside the image
  // everything is background, so DistanceToBackground is 0 there, and DistanceToForeground adds
  // the distance to the image to the value at the nearest image point. A view without foreground
  // is at the image diagonal from it everywhere.
  double DistanceToForeground(int v, const Eigen::Vector2d& px) const;
  double DistanceToBackground(int v, const Eigen::Vector2d& px) const;
  // Full-res pixel centres on the mask's contour (foreground pixels with a background
  // 4-neighbour), every boundary_stride-th in raster order.
  const std::vector<Eigen::Vector2d>& BoundaryPixels(int v) const;

  struct Impl;

 private:
  explicit SilhouetteTarget(std::shared_ptr<const Impl> impl);
  std::shared_ptr<const Impl> impl_;
  friend const Impl& TargetImpl(const SilhouetteTarget& target);
};

struct SilhouetteScore {
  std::vector<double> view_iou;  // per view, intersection over union of model and observed masks
  double mean_iou = 0;           // over views
  double min_iou = 0;            // over views
  std::vector<double> view_contour_distance;  // per view, symmetric mean contour distance (above),
                                              // full-res pixels
  double mean_contour_distance = 0;           // over views, full-res pixels
  double cost = 0;  // (1 - mean_iou) + contour_weight * mean_contour_distance; lower is better
};

enum class ScoreResolution { kSearch, kFull };

// Reusable buffers (model masks, projected vertices, an Embree scene for kEmbree) for ScoreMesh.
// One scratch serves one thread at a time; it adapts to any target and mesh.
class SilhouetteScratch {
 public:
  SilhouetteScratch();
  ~SilhouetteScratch();
  SilhouetteScratch(const SilhouetteScratch&) = delete;
  SilhouetteScratch& operator=(const SilhouetteScratch&) = delete;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  friend Impl& ScratchImpl(SilhouetteScratch* scratch);
};

// Projects the posed mesh (V #V by 3 world metres, F #F by 3) into every view and compares it
// with the masks. Thread-safe: this overload uses a scratch object of the calling thread's own,
// so concurrent calls (an OpenMP loop over candidates) need nothing else. A mesh with no faces
// or with a face index out of range scores as an empty model mask; faces with a vertex behind a
// camera are left out of that view.
SilhouetteScore ScoreMesh(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                          ScoreResolution resolution = ScoreResolution::kSearch);
// The same with caller-owned buffers (not shared between threads that run at the same time).
SilhouetteScore ScoreMesh(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                          ScoreResolution resolution, SilhouetteScratch* scratch);

// The overlap alone: view_iou, mean_iou and min_iou exactly as ScoreMesh gives them, no contour
// distances (view_contour_distance empty, mean_contour_distance 0, cost = 1 - mean_iou). For
// callers that only need the agreement: the masks' contour-distance maps, made on first use,
// are not needed for it. Thread-safe as ScoreMesh.
SilhouetteScore ScoreMeshOverlap(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                                 ScoreResolution resolution = ScoreResolution::kSearch);

// The model mask that ScoreMesh compares in view v (0 <= v < num_views()): CV_8UC1, 0 / 255, of
// the view's size at that resolution.
cv::Mat RenderModelMask(const SilhouetteTarget& target, int v, const TriMesh& posed_mesh,
                        ScoreResolution resolution = ScoreResolution::kSearch);

// The camera of an image `scale` times smaller along each axis (scale >= 1, need not be an
// integer): fx, fy, skew divided by it, the principal point mapped by c' = (c + 0.5) / scale -
// 0.5 (pixel centres at integers), width and height rounded up. Distortion is unchanged.
Camera DownscaleCamera(const Camera& camera, double scale);

}  // namespace mocap
