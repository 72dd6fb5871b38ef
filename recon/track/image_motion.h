// The image-motion (optical-flow) constraint for tracking (Yamamoto's survey, eq. 6,
// G J dq + E_t = 0): a surface point of the body keeps its brightness from the previous frame to
// the current one. Linearised about the current pose estimate, each pixel sample gives one plane
// constraint on its surface point (a SurfaceConstraint of recon/fit/pose_refine.h).
//
// Per camera, the model is rendered at the previous frame's solved pose q_prev and at the current
// estimate q_cur, by Embree ray casts through every `stride`-th pixel: per grid pixel the face and
// barycentrics seen, its depth and its body part (the survey's Fig. 5). Each grid pixel on the
// body at q_cur gives a surface point (face, barycentrics), at p1 at q_cur and p0 at q_prev. It
// is kept where
//   - it is at least border_margin pixels from the model's outline and from occlusion boundaries
//     (depth steps between neighbouring grid pixels) at both poses, where brightness constancy
//     breaks, at the grid's resolution: no grid pixel within ceil(border_margin / stride) cells
//     (of the one at pi(p1), and of the four around pi(p0)) is off the model or at a depth step;
//   - it is not seen at a grazing angle at either pose (min_view_cosine);
//   - the linearisation's gradient g has |g| >= min_gradient;
//   - it is visible at q_prev: the first hit of the camera ray towards p0 lies within
//     depth_tolerance of p0, on the same face or body part;
//   - the temporal difference e = I_cur(pi(p1)) - k I_prev(pi(p0)) has |e| <=
//     max_temporal_difference, with I the blurred grey images (bilinear) and k the camera's
//     global gain change between the frames (1 when not compensated).
// With J_pi the 2 by 3 projection Jacobian at p1, brightness constancy I_cur(pi(p)) =
// k I_prev(pi(p0)) linearised at p1 reads g . J_pi (p - p1) + e = 0. With n = J_pi^T g (grey
// levels per metre, perpendicular to the viewing ray) that is the plane n^ . p = n^ . p1 - e / |n|
// (metres), n^ = n / |n|. Solving from q_cur with these planes is one Lucas-Kanade step;
// building them again at the solution and solving again iterates, which converges from motions
// of a few pixels (tests/recon/image_motion_test.cc: 2.4 px median in four steps).
//
// Weights: a plane distance carries the image noise sigma_I / |n| (metres), so the
// inverse-variance weight is |n|^2; the weights are |n|^2 / median |n|^2 over the call's
// constraints, capped at max_weight so that a few sharp colour edges, where the linearisation
// holds over less than a pixel, do not dominate.
//
// Drift: the constraints say where the current frame's surface is relative to q_prev, so they
// carry q_prev's own error into the current frame; they refine a pose that the hull and the
// silhouettes hold, they do not replace those terms.
//
// Use in tracking: after the frame's first refinement (hull, silhouettes), Build(q_prev, that
// solution, the two frames' images), then refine again from the solution with the constraints in
// PoseFitData::image_motion.
//
// Images are decoded by the caller: one CV_8UC3 (BGR) or CV_8UC1 image per camera and frame.
// Cost: per camera two grid renders (the model's projected box / stride^2 rays each) and a ray per
// candidate sample; cameras in parallel.
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "model/body_model.h"
#include "model/status.h"
#include "recon/camera/camera.h"
#include "recon/fit/pose_refine.h"

namespace mocap {

struct ImageMotionOptions {
  int stride = 2;  // spacing of the pixel samples and of the model's renders (px), >= 1; default 2
  // Gaussian blur of both images before sampling intensities and gradients (px), >= 0 (0 = none);
  // default 1.
  double blur_sigma = 1.0;
  // The gradient g of the linearisation: the mean of the blurred images' gradients, the current
  // one's at pi(p1) and the previous one's at pi(p0) (a second-order linearisation: for a locally
  // quadratic image one step is exact), or the current one's alone; default the mean.
  bool symmetric_gradient = true;
  // Samples where |g| is below this are dropped (grey levels per px), >= 0; default 2.
  double min_gradient = 2.0;
  // Samples whose temporal difference |e| exceeds this are dropped (grey levels), > 0; default 30.
  double max_temporal_difference = 30.0;
  // Visibility at q_prev: the first hit towards p0 must lie within this of p0 (m), > 0;
  // default 0.01.
  double depth_tolerance = 0.01;
  // Samples nearer than this to the model's outline or an occlusion boundary, at either pose,
  // are dropped (px, measured at the grid's resolution), >= 0; default 2.
  double border_margin = 2.0;
  // A depth step larger than this between neighbouring grid pixels is an occlusion boundary (m),
  // > 0; default 0.03.
  double occlusion_depth_jump = 0.03;
  // Samples whose surface normal makes |cos| below this with the viewing ray, at either pose,
  // are dropped (grazing views), in [0, 1); default 0.3.
  double min_view_cosine = 0.3;
  // Scale the previous image by the camera's gain between the frames (a global lighting change),
  // estimated as the ratio of the mean intensities of the visible samples too smooth to carry
  // motion (|g| < min_gradient); default on.
  bool compensate_gain = true;
  // Cap on the weights |n|^2 / median |n|^2, >= 1; default 4.
  double max_weight = 4.0;
  // Cameras processed in parallel, 0 = all cores, default 0; 1 spawns no threads.
  int threads = 0;

  // Stride >= 1, values finite and in their ranges (above); names the field at fault.
  Status Validate() const;
};

// Where one constraint came from.
struct ImageMotionSample {
  int camera = -1;                                           // index into the cameras
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();           // pi(p1) in the current image (px)
  Eigen::Vector2d previous_pixel = Eigen::Vector2d::Zero();  // pi(p0) in the previous image
  double temporal_difference = 0;                            // e (grey levels)
  Eigen::Vector2d gradient = Eigen::Vector2d::Zero();        // g (grey levels per px)
};

// Per camera: how many grid samples passed each test, in order.
struct ImageMotionViewStats {
  int on_body = 0;   // grid pixels on the model at q_cur
  int interior = 0;  // and away from the boundaries and not grazing, at both poses
  int textured = 0;  // and with a gradient of at least min_gradient
  int visible = 0;   // and visible at q_prev
  int kept = 0;      // and |e| <= max_temporal_difference: constraints
  double gain = 1;   // k, the intensity ratio current / previous (1 when not compensated)
};

struct ImageMotionConstraints {
  std::vector<SurfaceConstraint> constraints;  // for PoseFitData::image_motion
  std::vector<ImageMotionSample> samples;      // one per constraint
  std::vector<ImageMotionViewStats> views;     // one per camera
  double seconds = 0;                          // wall-clock time of the call
};

// Builds image-motion constraints for one body model; keeps the Embree scenes of the model at
// the two poses between calls (refit, not rebuilt). Not thread-safe: one builder per thread.
class ImageMotionBuilder {
 public:
  // Copies the model; fails if it does not validate.
  static Result<std::unique_ptr<ImageMotionBuilder>> Create(const BodyModel& model);
  ~ImageMotionBuilder();
  ImageMotionBuilder(const ImageMotionBuilder&) = delete;
  ImageMotionBuilder& operator=(const ImageMotionBuilder&) = delete;

  // Constraints for the current frame. q_prev: the previous frame's solved pose; q_cur: the
  // current estimate (both of size num_dofs). previous_images[i] and current_images[i] are
  // camera i's images of the two frames (CV_8UC3 BGR or CV_8UC1, the camera's size). Errors name
  // the camera or pose at fault.
  Result<ImageMotionConstraints> Build(const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q_cur,
                                       const std::vector<Camera>& cameras,
                                       const std::vector<cv::Mat>& previous_images,
                                       const std::vector<cv::Mat>& current_images,
                                       const ImageMotionOptions& options);

 private:
  struct Impl;
  explicit ImageMotionBuilder(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// One-off: ImageMotionBuilder::Create(model), then Build.
Result<ImageMotionConstraints> BuildImageMotionConstraints(
    const BodyModel& model, const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q_cur,
    const std::vector<Camera>& cameras, const std::vector<cv::Mat>& previous_images,
    const std::vector<cv::Mat>& current_images, const ImageMotionOptions& options);

}  // namespace mocap
