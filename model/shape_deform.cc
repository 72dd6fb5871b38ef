#include "model/shape_deform.h"

#include <array>
#include <cmath>
#include <string>
#include <utility>

namespace mocap {

namespace {

using P = ShapeProportions;
constexpr int N = kShapeVectorSize;
using RowN = Eigen::Matrix<double, 1, N>;
using Mat3N = Eigen::Matrix<double, 3, N>;

// Step of the central differences of the skeleton and the girths. Both are quadratic in the
// shape vector, so the differences are exact whatever the step; a large one keeps rounding low.
constexpr double kStep = 1e-3;

// The shape fields in ShapeParams::ToVector() order (checked against it in Create()).
const std::array<double ShapeParams::*, N>& ShapeFields() {
  static const std::array<double ShapeParams::*, N> fields = {
      &ShapeParams::stature,          &ShapeParams::torso_length,    &ShapeParams::neck_length,
      &ShapeParams::head_size,        &ShapeParams::shoulder_width,  &ShapeParams::hip_width,
      &ShapeParams::upper_arm_length, &ShapeParams::forearm_length,  &ShapeParams::hand_length,
      &ShapeParams::thigh_length,     &ShapeParams::shank_length,    &ShapeParams::foot_length,
      &ShapeParams::chest_girth,      &ShapeParams::waist_girth,     &ShapeParams::hip_girth,
      &ShapeParams::neck_girth,       &ShapeParams::upper_arm_girth, &ShapeParams::forearm_girth,
      &ShapeParams::thigh_girth,      &ShapeParams::calf_girth};
  return fields;
}

Status CheckShapeFieldOrder() {
  ShapeParams s;
  for (int i = 0; i < N; ++i) s.*ShapeFields()[i] = 1.0 + i;
  const std::vector<double> v = s.ToVector();
  if (static_cast<int>(v.size()) != N) {
    return Internal("body reshaper: ShapeParams::ToVector() has " + std::to_string(v.size()) +
                    " entries, expected " + std::to_string(N));
  }
  for (int i = 0; i < N; ++i) {
    if (v[i] != 1.0 + i) {
      return Internal("body reshaper: shape field order differs from ShapeParams::ToVector() at " +
                      ShapeParams::Names()[i]);
    }
  }
  return Status::Ok();
}

// Sizes of the template's parts (metres), each stature times a combination of multipliers: the
// radii and cap sizes that body_template.cc derives from the shape.
enum Measure {
  kStature,  // crotch depth, shoulder-top capsules
  kHipGirth,
  kWaistGirth,
  kChestGirth,
  kNeckGirth,
  kHeadSize,
  kUpperArmGirth,
  kElbowGirth,  // the mean of the upper arm's and forearm's radii
  kForearmGirth,
  kHandSize,
  kThighGirth,
  kKneeGirth,  // from the mean of the thigh and calf multipliers
  kCalfGirth,
  kFootSize,
  kNumMeasures
};

double MeasureValue(Measure m, const ShapeParams& s) {
  const double H = s.stature;
  switch (m) {
    case kStature:
      return H;
    case kHipGirth:
      return H * s.hip_girth;
    case kWaistGirth:
      return H * s.waist_girth;
    case kChestGirth:
      return H * s.chest_girth;
    case kNeckGirth:
      return H * s.neck_girth;
    case kHeadSize:
      return H * s.head_size;
    case kUpperArmGirth:
      return H * s.upper_arm_girth;
    case kElbowGirth:
      return H * (P::kUpperArmGirth * s.upper_arm_girth + P::kForearmGirth * s.forearm_girth);
    case kForearmGirth:
      return H * s.forearm_girth;
    case kHandSize:
      return H * s.hand_length;
    case kThighGirth:
      return H * s.thigh_girth;
    case kKneeGirth:
      return H * (s.thigh_girth + s.calf_girth);
    case kCalfGirth:
      return H * s.calf_girth;
    case kFootSize:
      return H * s.foot_length;
    case kNumMeasures:
      break;
  }
  return 0.0;
}

// What lies beyond one end of a segment scales with: a measure, or another bone's length.
struct EndScale {
  Measure measure = kStature;
  std::string length_of;  // a joint name: that bone's length ratio; empty: `measure`
};

struct BoneSpec {
  std::string joint;
  std::string end_joint;                          // the segment's end: a child joint, or
  std::string end_site;                           // an end site
  std::vector<std::pair<double, Measure>> girth;  // levels (t along the segment, measure)
  EndScale before, after;
};

EndScale ByMeasure(Measure m) { return {m, ""}; }
EndScale ByLength(const std::string& joint) { return {kStature, joint}; }

std::vector<BoneSpec> CanonicalBoneSpecs() {
  // The trunk's levels follow body_template.cc: hips below the pelvis joint, the waist and the
  // chest at their own heights, which lie between the joints (the levels' t along a bone may be
  // outside [0, 1]: the girth changes linearly with height from the waist to the chest).
  const double pelvis_to_spine = P::kSpineHeight - P::kPelvisHeight;
  const double spine_to_chest = P::kChestHeight - P::kSpineHeight;
  const double waist_on_pelvis = (P::kWaistLevel - P::kPelvisHeight) / pelvis_to_spine;
  const double waist_on_spine = (P::kWaistLevel - P::kSpineHeight) / spine_to_chest;
  const double chest_on_spine = (P::kChestLevel - P::kSpineHeight) / spine_to_chest;
  std::vector<BoneSpec> b = {
      {"pelvis",
       "spine",
       "",
       {{0.0, kHipGirth}, {waist_on_pelvis, kWaistGirth}},
       ByMeasure(kStature),
       ByLength("spine")},
      {"spine",
       "chest",
       "",
       {{waist_on_spine, kWaistGirth}, {chest_on_spine, kChestGirth}},
       ByLength("pelvis"),
       ByLength("chest")},
      {"chest", "neck", "", {{0.0, kChestGirth}}, ByLength("spine"), ByLength("neck")},
      {"neck", "head", "", {{0.0, kNeckGirth}}, ByLength("chest"), ByMeasure(kHeadSize)},
      {"head", "", "head_top", {{0.0, kHeadSize}}, ByMeasure(kHeadSize), ByMeasure(kHeadSize)},
  };
  for (const std::string p : {"left_", "right_"}) {
    b.push_back({p + "clavicle",
                 p + "shoulder",
                 "",
                 {{0.0, kStature}},
                 ByMeasure(kStature),
                 ByMeasure(kUpperArmGirth)});
    b.push_back({p + "shoulder",
                 p + "elbow",
                 "",
                 {{0.0, kUpperArmGirth}, {1.0, kElbowGirth}},
                 ByMeasure(kUpperArmGirth),
                 ByLength(p + "elbow")});
    // The forearm is widest 0.28 of the way to the wrist; the wrist scales with it.
    b.push_back({p + "elbow",
                 p + "wrist",
                 "",
                 {{0.0, kElbowGirth}, {0.28, kForearmGirth}},
                 ByLength(p + "shoulder"),
                 ByMeasure(kHandSize)});
    b.push_back({p + "wrist",
                 "",
                 p + "hand_tip",
                 {{0.0, kHandSize}},
                 ByLength(p + "elbow"),
                 ByMeasure(kHandSize)});
  }
  for (const std::string p : {"left_", "right_"}) {
    b.push_back({p + "hip",
                 p + "knee",
                 "",
                 {{0.0, kThighGirth}, {1.0, kKneeGirth}},
                 ByMeasure(kThighGirth),
                 ByLength(p + "knee")});
    // The calf is widest 0.3 of the way to the ankle; the ankle scales with it.
    b.push_back({p + "knee",
                 p + "ankle",
                 "",
                 {{0.0, kKneeGirth}, {0.3, kCalfGirth}},
                 ByLength(p + "hip"),
                 ByMeasure(kFootSize)});
    b.push_back({p + "ankle",
                 p + "toe",
                 "",
                 {{0.0, kFootSize}},
                 ByMeasure(kFootSize),
                 ByMeasure(kFootSize)});
    b.push_back({p + "toe",
                 "",
                 p + "toe_tip",
                 {{0.0, kFootSize}},
                 ByMeasure(kFootSize),
                 ByMeasure(kFootSize)});
  }
  return b;
}

Mat3 Cross(const Vec3& a) {
  Mat3 m;
  m << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return m;
}

// A bone resolved against the skeleton, with its frame at the base shape.
struct Bone {
  int joint = -1;
  int end_joint = -1, end_site = -1;
  std::vector<double> knot_t;
  std::vector<Measure> knot_measure;
  int before_bone = -1, after_bone = -1;  // bones whose length ratio scales the overhangs, or -1
  Measure before_measure = kStature, after_measure = kStature;
  Vec3 origin = Vec3::Zero(), axis = Vec3::UnitZ();
  double length = 1;
};

// One bone's frame at a shape, relative to the base shape, and its derivatives with respect to
// the shape vector (filled only when asked for).
struct Frame {
  Vec3 origin, axis;
  double length = 1, length_ratio = 1;
  Mat3 rotation;  // Q: the smallest rotation from the base axis to `axis`
  double before = 1, after = 1;
  std::vector<double> knot_ratio;
  // Q = c I + [k]x + k k^T / (1 + c), k = u0 x u, c = u0 . u.
  Vec3 k;
  double c = 1;

  Mat3N d_origin, d_axis;
  RowN d_length_ratio, d_before, d_after;
  std::vector<RowN> d_knot;
  Mat3N cross_u0_d_axis;  // [u0]x d_axis
  RowN u0_d_axis;         // u0^T d_axis
};

// One skin influence of a vertex, in its bone's base frame.
struct Influence {
  int bone;
  double weight;  // normalised so that a vertex's weights sum to exactly 1
  double s;       // axial coordinate (m)
  Vec3 r;         // radial vector (m)
};

}  // namespace

struct BodyReshaper::Impl {
  ShapeParams base_shape;
  BodyModel base;           // the skeleton is replaced on Reshape; kept for faces, weights, labels
  std::vector<Bone> bones;  // indexed by joint
  std::array<double, kNumMeasures> base_measure{};
  std::vector<int> vertex_begin;  // #V + 1 offsets into influences
  std::vector<Influence> influences;

  Status ComputeFrames(const ShapeParams& shape, bool derivatives,
                       std::vector<Frame>* frames) const;
  void EvaluateVertices(const std::vector<Frame>& frames, Points3* vertices,
                        Eigen::MatrixXd* jacobian) const;
};

namespace {

Vec3 EndPosition(const Skeleton& sk, const Bone& b) {
  return b.end_joint >= 0 ? sk.RestPosition(b.end_joint) : sk.SiteRestPosition(b.end_site);
}

}  // namespace

Status BodyReshaper::Impl::ComputeFrames(const ShapeParams& shape, bool derivatives,
                                         std::vector<Frame>* frames) const {
  const int nb = static_cast<int>(bones.size());
  const Skeleton sk = MakeCanonicalSkeleton(shape);
  std::array<double, kNumMeasures> ratio{};
  for (int m = 0; m < kNumMeasures; ++m) {
    ratio[m] = MeasureValue(static_cast<Measure>(m), shape) / base_measure[m];
  }
  frames->assign(nb, Frame());
  std::vector<Vec3> delta(nb);  // end minus origin
  for (int i = 0; i < nb; ++i) {
    const Bone& b = bones[i];
    Frame& f = (*frames)[i];
    f.origin = sk.RestPosition(b.joint);
    delta[i] = EndPosition(sk, b) - f.origin;
    f.length = delta[i].norm();
    if (!(f.length > 1e-9)) {
      return InvalidArgument("body reshaper: bone " + sk.joint(b.joint).name +
                             " has zero length for this shape");
    }
    f.axis = delta[i] / f.length;
    f.length_ratio = f.length / b.length;
    f.k = b.axis.cross(f.axis);
    f.c = b.axis.dot(f.axis);
    if (f.c < 0.5) {
      return InvalidArgument("body reshaper: bone " + sk.joint(b.joint).name +
                             " turns by more than 60 degrees between the shapes");
    }
    f.rotation = f.c * Mat3::Identity() + Cross(f.k) + f.k * f.k.transpose() / (1 + f.c);
    f.knot_ratio.resize(b.knot_measure.size());
    for (size_t n = 0; n < b.knot_measure.size(); ++n) f.knot_ratio[n] = ratio[b.knot_measure[n]];
  }
  for (int i = 0; i < nb; ++i) {
    const Bone& b = bones[i];
    Frame& f = (*frames)[i];
    f.before = b.before_bone >= 0 ? (*frames)[b.before_bone].length_ratio : ratio[b.before_measure];
    f.after = b.after_bone >= 0 ? (*frames)[b.after_bone].length_ratio : ratio[b.after_measure];
  }
  if (!derivatives) return Status::Ok();

  // Central differences of the quadratic quantities: joint positions and measures.
  std::vector<Mat3N> d_origin(nb, Mat3N::Zero()), d_delta(nb, Mat3N::Zero());
  Eigen::Matrix<double, kNumMeasures, N> d_ratio;
  for (int k = 0; k < N; ++k) {
    ShapeParams lo = shape, hi = shape;
    lo.*ShapeFields()[k] -= kStep;
    hi.*ShapeFields()[k] += kStep;
    const Skeleton sk_lo = MakeCanonicalSkeleton(lo), sk_hi = MakeCanonicalSkeleton(hi);
    for (int i = 0; i < nb; ++i) {
      const Bone& b = bones[i];
      const Vec3 o_lo = sk_lo.RestPosition(b.joint), o_hi = sk_hi.RestPosition(b.joint);
      d_origin[i].col(k) = (o_hi - o_lo) / (2 * kStep);
      d_delta[i].col(k) =
          ((EndPosition(sk_hi, b) - o_hi) - (EndPosition(sk_lo, b) - o_lo)) / (2 * kStep);
    }
    for (int m = 0; m < kNumMeasures; ++m) {
      const Measure mm = static_cast<Measure>(m);
      d_ratio(m, k) = (MeasureValue(mm, hi) - MeasureValue(mm, lo)) / (2 * kStep) / base_measure[m];
    }
  }
  for (int i = 0; i < nb; ++i) {
    const Bone& b = bones[i];
    Frame& f = (*frames)[i];
    f.d_origin = d_origin[i];
    const RowN d_length = f.axis.transpose() * d_delta[i];
    f.d_length_ratio = d_length / b.length;
    f.d_axis = (Mat3::Identity() - f.axis * f.axis.transpose()) * d_delta[i] / f.length;
    f.cross_u0_d_axis = Cross(b.axis) * f.d_axis;
    f.u0_d_axis = b.axis.transpose() * f.d_axis;
    f.d_knot.resize(b.knot_measure.size());
    for (size_t n = 0; n < b.knot_measure.size(); ++n) f.d_knot[n] = d_ratio.row(b.knot_measure[n]);
  }
  for (int i = 0; i < nb; ++i) {
    const Bone& b = bones[i];
    Frame& f = (*frames)[i];
    f.d_before = b.before_bone >= 0 ? RowN((*frames)[b.before_bone].d_length_ratio)
                                    : RowN(d_ratio.row(b.before_measure));
    f.d_after = b.after_bone >= 0 ? RowN((*frames)[b.after_bone].d_length_ratio)
                                  : RowN(d_ratio.row(b.after_measure));
  }
  return Status::Ok();
}

void BodyReshaper::Impl::EvaluateVertices(const std::vector<Frame>& frames, Points3* vertices,
                                          Eigen::MatrixXd* jacobian) const {
  const int nv = static_cast<int>(vertex_begin.size()) - 1;
  if (vertices != nullptr) vertices->resize(nv, 3);
  if (jacobian != nullptr) jacobian->setZero(3 * nv, N);
  Mat3N jv;
  for (int v = 0; v < nv; ++v) {
    Vec3 p = Vec3::Zero();
    if (jacobian != nullptr) jv.setZero();
    for (int n = vertex_begin[v]; n < vertex_begin[v + 1]; ++n) {
      const Influence& in = influences[n];
      const Bone& b = bones[in.bone];
      const Frame& f = frames[in.bone];
      // Axial coordinate and its derivative's coefficients (d s' = ds_dlen dL'/L + ...).
      const double t = in.s / b.length;
      double s_new, ds_dlength_ratio = 0, ds_dbefore = 0, ds_dafter = 0;
      if (in.s < 0) {
        s_new = f.before * in.s;
        ds_dbefore = in.s;
      } else if (in.s > b.length) {
        s_new = f.length + f.after * (in.s - b.length);
        ds_dlength_ratio = b.length;
        ds_dafter = in.s - b.length;
      } else {
        s_new = f.length_ratio * in.s;
        ds_dlength_ratio = in.s;
      }
      // Girth ratio: linear between the levels, constant outside them.
      const std::vector<double>& kt = b.knot_t;
      const int last = static_cast<int>(kt.size()) - 1;
      int k0 = 0, k1 = 0;
      double beta = 0;  // weight of level k1
      if (t >= kt[last]) {
        k0 = k1 = last;
      } else if (t > kt[0]) {
        while (k0 + 1 < last && t > kt[k0 + 1]) ++k0;
        k1 = k0 + 1;
        beta = (t - kt[k0]) / (kt[k1] - kt[k0]);
      }
      const double g = (1 - beta) * f.knot_ratio[k0] + beta * f.knot_ratio[k1];
      const Vec3 qr = f.rotation * in.r;
      p += in.weight * (f.origin + s_new * f.axis + g * qr);
      if (jacobian == nullptr) continue;
      const RowN ds =
          ds_dlength_ratio * f.d_length_ratio + ds_dbefore * f.d_before + ds_dafter * f.d_after;
      const RowN dg = (1 - beta) * f.d_knot[k0] + beta * f.d_knot[k1];
      // d(Q r)/dx = M(r) d_axis with M(r) = r u0^T - [r]x [u0]x
      //   + (k r^T [u0]x + (k.r) [u0]x) / (1 + c) - (k.r) / (1 + c)^2 k u0^T.
      const double kr = f.k.dot(in.r);
      const double ic = 1.0 / (1 + f.c);
      const Mat3N dqr =
          in.r * f.u0_d_axis - Cross(in.r) * f.cross_u0_d_axis +
          ic * (f.k * (in.r.transpose() * f.cross_u0_d_axis) + kr * f.cross_u0_d_axis) -
          kr * ic * ic * f.k * f.u0_d_axis;
      jv += in.weight * (f.d_origin + f.axis * ds + s_new * f.d_axis + qr * dg + g * dqr);
    }
    if (vertices != nullptr) vertices->row(v) = p.transpose();
    if (jacobian != nullptr) jacobian->middleRows<3>(3 * v) = jv;
  }
}

BodyReshaper::BodyReshaper(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
BodyReshaper::BodyReshaper(BodyReshaper&&) noexcept = default;
BodyReshaper& BodyReshaper::operator=(BodyReshaper&&) noexcept = default;
BodyReshaper::~BodyReshaper() = default;

int BodyReshaper::num_vertices() const { return impl_->base.rest_mesh.num_vertices(); }
const ShapeParams& BodyReshaper::base_shape() const { return impl_->base_shape; }

Result<BodyReshaper> BodyReshaper::Create(const BodyModel& base, const ShapeParams& base_shape) {
  MOCAP_RETURN_IF_ERROR(CheckShapeFieldOrder());
  MOCAP_RETURN_IF_ERROR(base_shape.Validate().WithContext("body reshaper: base shape"));
  MOCAP_RETURN_IF_ERROR(base.Validate().WithContext("body reshaper: base body"));
  const Skeleton canonical = MakeCanonicalSkeleton(base_shape);
  const Skeleton& sk = base.skeleton;
  if (sk.num_joints() != canonical.num_joints()) {
    return InvalidArgument("body reshaper: base body has " + std::to_string(sk.num_joints()) +
                           " joints, the canonical skeleton " +
                           std::to_string(canonical.num_joints()));
  }
  for (int j = 0; j < sk.num_joints(); ++j) {
    if (sk.joint(j).name != canonical.joint(j).name) {
      return InvalidArgument("body reshaper: base body joint " + std::to_string(j) + " is '" +
                             sk.joint(j).name + "', expected '" + canonical.joint(j).name + "'");
    }
    const double err = (sk.RestPosition(j) - canonical.RestPosition(j)).norm();
    if (err > 1e-5) {
      return InvalidArgument("body reshaper: base body joint " + sk.joint(j).name + " lies " +
                             FormatNumber(err) +
                             " m from its place in the canonical skeleton of the base shape");
    }
  }

  auto impl = std::make_unique<Impl>();
  impl->base_shape = base_shape;
  impl->base = base;
  for (int m = 0; m < kNumMeasures; ++m) {
    impl->base_measure[m] = MeasureValue(static_cast<Measure>(m), base_shape);
  }
  const int nj = canonical.num_joints();
  impl->bones.assign(nj, Bone());
  std::vector<bool> seen(nj, false);
  for (const BoneSpec& spec : CanonicalBoneSpecs()) {
    const int j = canonical.Find(spec.joint);
    if (j < 0) return Internal("body reshaper: no joint " + spec.joint);
    Bone& b = impl->bones[j];
    b.joint = j;
    seen[j] = true;
    if (!spec.end_joint.empty()) {
      b.end_joint = canonical.Find(spec.end_joint);
      if (b.end_joint < 0) return Internal("body reshaper: no joint " + spec.end_joint);
    } else {
      b.end_site = canonical.FindSite(spec.end_site);
      if (b.end_site < 0) return Internal("body reshaper: no site " + spec.end_site);
    }
    for (const auto& [t, m] : spec.girth) {
      b.knot_t.push_back(t);
      b.knot_measure.push_back(m);
    }
    auto resolve = [&](const EndScale& e, int* bone, Measure* measure) -> Status {
      *measure = e.measure;
      *bone = e.length_of.empty() ? -1 : canonical.Find(e.length_of);
      if (!e.length_of.empty() && *bone < 0) {
        return Internal("body reshaper: no joint " + e.length_of);
      }
      return Status::Ok();
    };
    MOCAP_RETURN_IF_ERROR(resolve(spec.before, &b.before_bone, &b.before_measure));
    MOCAP_RETURN_IF_ERROR(resolve(spec.after, &b.after_bone, &b.after_measure));
    b.origin = canonical.RestPosition(j);
    const Vec3 d = EndPosition(canonical, b) - b.origin;
    b.length = d.norm();
    b.axis = d / b.length;
  }
  for (int j = 0; j < nj; ++j) {
    if (!seen[j])
      return Internal("body reshaper: joint " + canonical.joint(j).name + " has no bone");
  }

  const int nv = base.rest_mesh.num_vertices();
  impl->vertex_begin.assign(nv + 1, 0);
  impl->influences.reserve(static_cast<size_t>(nv) * 2);
  for (int v = 0; v < nv; ++v) {
    impl->vertex_begin[v] = static_cast<int>(impl->influences.size());
    const Vec3 x = base.rest_mesh.V.row(v).transpose();
    double sum = 0;
    for (int k = 0; k < kMaxInfluences; ++k) {
      if (base.weights.joints(v, k) >= 0) sum += base.weights.weights(v, k);
    }
    for (int k = 0; k < kMaxInfluences; ++k) {
      const int j = base.weights.joints(v, k);
      const double w = base.weights.weights(v, k);
      if (j < 0 || w <= 0) continue;
      const Bone& b = impl->bones[j];
      Influence in;
      in.bone = j;
      in.weight = w / sum;
      in.s = (x - b.origin).dot(b.axis);
      in.r = (x - b.origin) - in.s * b.axis;
      impl->influences.push_back(in);
    }
  }
  impl->vertex_begin[nv] = static_cast<int>(impl->influences.size());
  return BodyReshaper(std::move(impl));
}

Status BodyReshaper::Evaluate(const ShapeParams& shape, Points3* vertices,
                              Eigen::MatrixXd* jacobian) const {
  MOCAP_RETURN_IF_ERROR(shape.Validate().WithContext("body reshaper"));
  std::vector<Frame> frames;
  MOCAP_RETURN_IF_ERROR(impl_->ComputeFrames(shape, jacobian != nullptr, &frames));
  impl_->EvaluateVertices(frames, vertices, jacobian);
  return Status::Ok();
}

Result<Points3> BodyReshaper::RestVertices(const ShapeParams& shape) const {
  Points3 v;
  MOCAP_RETURN_IF_ERROR(Evaluate(shape, &v, nullptr));
  return v;
}

Result<Eigen::MatrixXd> BodyReshaper::Jacobian(const ShapeParams& shape) const {
  Eigen::MatrixXd j;
  MOCAP_RETURN_IF_ERROR(Evaluate(shape, nullptr, &j));
  return j;
}

Result<BodyModel> BodyReshaper::Reshape(const ShapeParams& shape) const {
  MOCAP_ASSIGN_OR_RETURN(Points3 v, RestVertices(shape));
  BodyModel body = impl_->base;
  body.skeleton = MakeCanonicalSkeleton(shape);
  body.rest_mesh.V = std::move(v);
  return body;
}

Result<BodyModel> ReshapeBody(const BodyModel& base, const ShapeParams& base_shape,
                              const ShapeParams& shape) {
  MOCAP_ASSIGN_OR_RETURN(const BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  return reshaper.Reshape(shape);
}

Result<Points3> ReshapedRestVertices(const BodyModel& base, const ShapeParams& base_shape,
                                     const ShapeParams& shape) {
  MOCAP_ASSIGN_OR_RETURN(const BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  return reshaper.RestVertices(shape);
}

Result<Eigen::MatrixXd> ReshapeJacobian(const BodyModel& base, const ShapeParams& base_shape,
                                        const ShapeParams& shape) {
  MOCAP_ASSIGN_OR_RETURN(const BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  return reshaper.Jacobian(shape);
}

}  // namespace mocap
