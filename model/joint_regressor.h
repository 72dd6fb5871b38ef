// Joint centres regressed from a body's rest surface, and the personalised body built on them.
//
// Each joint centre is a fixed, sparse, affine combination of rest vertices (weights summing to
// 1, so that moving the surface rigidly moves the joints with it). The weights are learned once
// from the template: the base body is reshaped (shape_deform.h) to many random shapes, whose
// canonical skeletons give the joint centres, and per joint a ridge-regularised least-squares
// problem is solved over its candidate vertices: the nearest vertices of the two segments that
// meet at it (those skin-weighted most to the joint's bone and to its parent's). Joint centres
// then follow a personalised surface, displacement field included. Deep joints are an
// extrapolation from the surface and need the largest weights: at the defaults the hips' sum to
// |w|_1 ~ 9 (|w|_2 ~ 0.5), every other joint's to |w|_1 < 4.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Sparse>

#include "model/body_model.h"
#include "model/canonical_skeleton.h"
#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

struct JointRegressorOptions {
  int num_samples = 100;         // shapes sampled to learn from, default 100
  double shape_range = 0.25;     // each shape entry uniform within +-this fraction, default 0.25
  int vertices_per_joint = 256;  // candidate vertices per joint and bone, default 256
  double ridge = 1e-6;  // weight of |w|^2 (m^2) against the mean squared joint error (m^2) over
                        // the samples, default 1e-6
  uint32_t seed = 1;    // random seed of the shape samples, default 1

  // num_samples in [10, 100000], shape_range in [0, 0.6], vertices_per_joint in [1, 4096],
  // ridge in (0, 1].
  Status Validate() const;
};

struct JointRegressor {
  std::vector<std::string> joint_names;  // one per row of `weights`
  int num_vertices = 0;                  // the surface it applies to
  // #joints by #V, each row's entries summing to 1.
  Eigen::SparseMatrix<double, Eigen::RowMajor> weights;

  // Joint centres (#joints by 3) of rest vertices (#V by 3, num_vertices rows).
  Points3 Apply(const Points3& rest_vertices) const;
  // Index of the row for joint `name`, or -1.
  int Find(const std::string& name) const;
  // Sizes agree, entries are finite, rows sum to 1 (within 1e-9).
  Status Validate() const;
};

// Learns the regressor of every joint of base.skeleton from shapes sampled around `base_shape`
// (base's skeleton must be MakeCanonicalSkeleton(base_shape), see BodyReshaper::Create).
// About 0.6 s for the default template and options.
Result<JointRegressor> LearnJointRegressor(
    const BodyModel& base, const ShapeParams& base_shape,
    const JointRegressorOptions& options = JointRegressorOptions());

// The body on personalised rest vertices (#V by 3, same topology as base): base's faces, skin
// weights, part labels and skinning; the skeleton keeps base's joint types, axes and limits, with
// the joints moved to the regressed centres of `rest_vertices` and each site moved by the
// displacement (rest_vertices - base.rest_mesh.V) of the surface nearest to it.
Result<BodyModel> PersonalisedBody(const BodyModel& base, const Points3& rest_vertices,
                                   const JointRegressor& regressor);

}  // namespace mocap
