// Renders a posed subject from calibrated cameras by Embree ray casting: colour images over a
// textured background, exact masks, and (for debugging) depth and body-part label images.
#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct RenderOptions {
  bool render_depth = false;                      // also render depth images, default off
  bool render_labels = false;                     // also render body-part label images, default off
  Vec3 light_direction = Vec3(0.35, -0.45, 1.0);  // towards the light (normalised), default above
  double ambient = 0.35;          // share of light that is ambient, in [0, 1], default 0.35
  bool shadows = false;           // soft shadows of the subject on the floor, default off
  double shadow_strength = 0.45;  // darkening under the subject in [0, 1], default 0.45
  double shadow_softness = 0.06;  // blur radius of the shadow's edge (m), default 0.06
  double floor_extent = 4.0;      // half side of the textured floor square (m), default 4
  double wall_radius = 5.0;       // radius of the textured cylindrical wall (m), default 5

  Status Validate() const;
};

// One camera's rendering of one frame.
struct RenderedView {
  cv::Mat colour;  // CV_8UC3, BGR
  cv::Mat mask;    // CV_8UC1, 255 = subject, 0 = background
  cv::Mat depth;   // CV_32FC1, camera-frame z of the subject (m), 0 elsewhere; if asked for
  cv::Mat labels;  // CV_8UC1, 1 + part label of the subject, 0 elsewhere; if asked for
};

class SceneRenderer {
 public:
  // `subject_rest`: the subject's topology and rest positions (for its texture, which moves with
  // the skin). `part_labels`: #V part indices (may be empty). Renders the background plates.
  static Result<std::unique_ptr<SceneRenderer>> Create(const std::vector<Camera>& cameras,
                                                       const TriMesh& subject_rest,
                                                       const std::vector<int>& part_labels,
                                                       const RenderOptions& options);
  ~SceneRenderer();

  // The clean background plate of camera i (CV_8UC3, BGR), at gain 1.
  const cv::Mat& Plate(int camera) const;
  int num_cameras() const;

  // Renders every camera for the subject at `posed_vertices` (#V by 3); `gain` scales all light
  // (lighting change over a capture). `views` gets one entry per camera.
  Status Render(const Points3& posed_vertices, double gain, std::vector<RenderedView>* views);

 private:
  struct Impl;
  explicit SceneRenderer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocap
