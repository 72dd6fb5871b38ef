// A built-in motion for the canonical skeleton, so that a synthetic capture needs no file:
// walking round a circle with arm swing, then arm gestures that vary the pose.
#pragma once

#include <vector>

#include "model/skeleton.h"
#include "model/status.h"

namespace mocap {

struct ProceduralMotionOptions {
  int num_frames = 60;             // frames to generate, default 60
  double fps = 30.0;               // frames per second, default 30
  double circle_radius = 0.8;      // radius of the walked circle (m), default 0.8
  double walk_speed = 0.7;         // along the circle (m/s), default 0.7
  double gait_period = 1.1;        // one full gait cycle (s), default 1.1
  double gesture_period = 3.0;     // arm raise and lower cycle (s), default 3
  double gesture_amplitude = 1.0;  // 0 = no arm gestures, 1 = raise to 60 degrees, default 1

  Status Validate() const;
};

// Pose vectors (skeleton layout) per frame for a skeleton built by MakeCanonicalSkeleton().
// The root height is chosen per frame so that the lower foot rests on the floor z = 0.
Result<std::vector<Eigen::VectorXd>> MakeProceduralMotion(const Skeleton& canonical_skeleton,
                                                          const ProceduralMotionOptions& options);

}  // namespace mocap
