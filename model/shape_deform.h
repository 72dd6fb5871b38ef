// Topology-preserving reshaping of a body model from one shape (stature, segment lengths, girths)
// to another: the mesh keeps its faces, skin weights and part labels, only the rest vertices move.
//
// Each bone b (the segment that joint b rotates, from the joint to its child joint or end site:
// pelvis -> spine, ..., head -> head_top, left_wrist -> left_hand_tip, left_toe -> left_toe_tip)
// carries a frame: origin o at the joint, unit axis u towards the segment's end, length L. A rest
// vertex v bound to b has the axial coordinate s = (v - o).u and the radial vector
// r = (v - o) - s u. In the new shape's frame (o', u', L') the vertex goes to
//
//   p_b(v) = o' + s' u' + g(t) Q r,   t = s / L,
//   s' = c0 s                     for s < 0   (overhang behind the joint)
//   s' = (L' / L) s               for 0 <= s <= L
//   s' = L' + c1 (s - L)          for s > L   (overhang beyond the segment's end)
//
// where Q is the smallest rotation taking u to u', g(t) the girth ratio new/old interpolated
// linearly between girth levels along the segment (clamped outside [0, 1]), and c0, c1 the
// ratios of what lies beyond the ends: the neighbouring segment's length ratio where the chain
// continues (so that bones that share a vertex agree on it), the cap's girth ratio at a free end.
// The reshaped vertex is the skin-weighted mean sum_b w_b p_b(v) / sum_b w_b. With the shape
// unchanged every map is the identity, so reshaping a body to its own shape returns it.
//
// Girths and cap sizes follow the built-in template's construction (body_template.h): trunk
// levels hip -> waist -> chest, neck, upper arm -> elbow -> forearm, thigh -> knee -> calf; the
// head, hands and feet scale uniformly with head_size, hand_length and foot_length times stature.
#pragma once

#include <memory>
#include <vector>

#include "model/body_model.h"
#include "model/canonical_skeleton.h"
#include "model/geometry.h"
#include "model/status.h"

namespace mocap {

// Number of entries of ShapeParams::ToVector().
constexpr int kShapeVectorSize = 20;

// A base body bound to its bones once, then reshaped many times (e.g. inside a shape optimiser).
// Cost for ~6,500 vertices: RestVertices well under 5 ms, Jacobian a few ms more.
class BodyReshaper {
 public:
  // Binds the rest vertices of `base`, whose skeleton must be MakeCanonicalSkeleton(base_shape)
  // (the canonical joints in order, rest positions within 1e-5 m).
  static Result<BodyReshaper> Create(const BodyModel& base, const ShapeParams& base_shape);

  BodyReshaper(BodyReshaper&&) noexcept;
  BodyReshaper& operator=(BodyReshaper&&) noexcept;
  ~BodyReshaper();

  int num_vertices() const;
  const ShapeParams& base_shape() const;

  // The rest vertices for `shape`, #V by 3 (metres).
  Result<Points3> RestVertices(const ShapeParams& shape) const;
  // The Jacobian dV/dx of the rest vertices with respect to the shape vector x = shape.ToVector():
  // #V*3 by kShapeVectorSize, row 3 v + c is coordinate c of vertex v. Analytic per vertex; the
  // bone frames' derivatives are central differences of the canonical skeleton, whose joint
  // positions are quadratic in x, so that these are exact up to rounding.
  Result<Eigen::MatrixXd> Jacobian(const ShapeParams& shape) const;
  // Both at once (the Jacobian reuses the frames the vertices need). Either pointer may be null.
  Status Evaluate(const ShapeParams& shape, Points3* vertices, Eigen::MatrixXd* jacobian) const;

  // The reshaped body: skeleton MakeCanonicalSkeleton(shape), the base's faces, skin weights,
  // part labels and skinning method, and the reshaped rest vertices.
  Result<BodyModel> Reshape(const ShapeParams& shape) const;

 private:
  struct Impl;
  explicit BodyReshaper(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Reshapes `base` (built for `base_shape`, its skeleton MakeCanonicalSkeleton(base_shape)) to
// `shape`, keeping its topology, skin weights and part labels (see the top of this file).
Result<BodyModel> ReshapeBody(const BodyModel& base, const ShapeParams& base_shape,
                              const ShapeParams& shape);

// The same, returning only the rest vertices (#V by 3).
Result<Points3> ReshapedRestVertices(const BodyModel& base, const ShapeParams& base_shape,
                                     const ShapeParams& shape);

// dV/dx at `shape` (#V*3 by kShapeVectorSize, see BodyReshaper::Jacobian).
Result<Eigen::MatrixXd> ReshapeJacobian(const BodyModel& base, const ShapeParams& base_shape,
                                        const ShapeParams& shape);

}  // namespace mocap
