// Synthetic subjects shared by the tests.
#pragma once

#include "model/canonical_skeleton.h"

namespace mocap::testing {

// The far-from-default template subject of the accuracy benchmark (tools/benchmarks/accuracy.sh,
// template_far; also fit_benchmark's subject): short, with heavy thighs and chest, short upper arms
// and long shanks.
inline ShapeParams FarFromDefaultShape() {
  ShapeParams s;
  s.stature = 1.62;
  s.thigh_girth = 1.2;
  s.chest_girth = 1.15;
  s.upper_arm_length = 0.92;
  s.shank_length = 1.07;
  return s;
}

}  // namespace mocap::testing
