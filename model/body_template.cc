#include "model/body_template.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "model/iso_surface.h"
#include "model/mesh_cgal.h"

namespace mocap {

namespace {

using P = ShapeProportions;

// Field value standing for "far outside" where a primitive is not evaluated.
constexpr double kFar = 1e9;

// Polynomial smooth minimum of blend radius k: equal to min(a, b) where |a - b| >= k, and up to
// k/4 below it where they are equal.
double SmoothMin(double a, double b, double k) {
  const double h = std::max(k - std::abs(a - b), 0.0) / k;
  return std::min(a, b) - 0.25 * k * h * h;
}

double SmoothMax(double a, double b, double k) { return -SmoothMin(-a, -b, k); }

// Radius of a circle of the given circumference.
double GirthRadius(double girth) { return girth / (2 * kPi); }

// Semi-axis a of the ellipse with semi-axes (a, aspect * a) whose perimeter is `girth`
// (Ramanujan's approximation).
double EllipseSemiAxis(double girth, double aspect) {
  const double r = aspect;
  return girth / (kPi * (3 * (1 + r) - std::sqrt((3 + r) * (1 + 3 * r))));
}

// Signed-distance-like value of an ellipse (semi-axes a, b) at (x, y): exact on the curve, with
// unit gradient there (first order in the distance).
double EllipseDistance(double x, double y, double a, double b) {
  const double k0 = std::hypot(x / a, y / b);
  const double k1 = std::hypot(x / (a * a), y / (b * b));
  if (k1 < 1e-12) return -std::min(a, b);
  return k0 * (k0 - 1) / k1;
}

double EllipsoidDistance(const Vec3& q, const Vec3& r) {
  const double k0 = q.cwiseQuotient(r).norm();
  const double k1 = q.cwiseQuotient(r.cwiseProduct(r)).norm();
  if (k1 < 1e-12) return -r.minCoeff();
  return k0 * (k0 - 1) / k1;
}

// A piecewise-cubic, shape-preserving (Fritsch-Carlson) interpolant with zero end slopes.
class MonotoneCurve {
 public:
  MonotoneCurve() = default;
  MonotoneCurve(std::vector<double> x, std::vector<double> y) : x_(std::move(x)), y_(std::move(y)) {
    const size_t n = x_.size();
    m_.assign(n, 0.0);
    for (size_t i = 1; i + 1 < n; ++i) {
      const double d0 = (y_[i] - y_[i - 1]) / (x_[i] - x_[i - 1]);
      const double d1 = (y_[i + 1] - y_[i]) / (x_[i + 1] - x_[i]);
      if (d0 * d1 <= 0) continue;
      const double w0 = 2 * (x_[i + 1] - x_[i]) + (x_[i] - x_[i - 1]);
      const double w1 = (x_[i + 1] - x_[i]) + 2 * (x_[i] - x_[i - 1]);
      m_[i] = (w0 + w1) / (w0 / d0 + w1 / d1);
    }
  }
  double operator()(double x) const {
    if (x <= x_.front()) return y_.front();
    if (x >= x_.back()) return y_.back();
    const size_t i = std::upper_bound(x_.begin(), x_.end(), x) - x_.begin() - 1;
    const double h = x_[i + 1] - x_[i], t = (x - x_[i]) / h;
    const double t2 = t * t, t3 = t2 * t;
    return (2 * t3 - 3 * t2 + 1) * y_[i] + (t3 - 2 * t2 + t) * h * m_[i] +
           (-2 * t3 + 3 * t2) * y_[i + 1] + (t3 - t2) * h * m_[i + 1];
  }

 private:
  std::vector<double> x_, y_, m_;
};

// The trunk: elliptical cross-sections (semi-axes a across, b front to back, centred at
// (0, yc)) interpolated over height between levels, closed by half-ellipsoids below the lowest
// and above the highest level.
struct Loft {
  double z_lo = 0, z_hi = 0;
  MonotoneCurve a, b, yc;
  Vec3 bottom_centre, bottom_radii, top_centre, top_radii;

  double Eval(const Vec3& p) const {
    const double z = std::clamp(p.z(), z_lo, z_hi);
    double d = EllipseDistance(p.x(), p.y() - yc(z), a(z), b(z));
    d = std::max({d, z_lo - p.z(), p.z() - z_hi});
    d = std::min(d, EllipsoidDistance(p - bottom_centre, bottom_radii));
    d = std::min(d, EllipsoidDistance(p - top_centre, top_radii));
    return d;
  }
};

struct Primitive {
  enum class Kind { kRoundCone, kEllipsoid, kLoft };
  Kind kind = Kind::kEllipsoid;
  int bone = -1;  // the joint that moves it; -1 for the trunk, whose bones change with height
  // Round cone: the convex hull of spheres (a, ra) and (a + length * u, rb), squashed by
  // `flatten` along n (perpendicular to u); m = u x n.
  Vec3 a = Vec3::Zero(), u = Vec3::UnitZ(), n = Vec3::UnitX(), m = Vec3::UnitY();
  double length = 0, ra = 0, rb = 0, flatten = 1;
  // Ellipsoid with world-aligned semi-axes.
  Vec3 centre = Vec3::Zero(), radii = Vec3::Ones();
  // Samples outside this box are not evaluated (their value counts as kFar).
  Eigen::AlignedBox3d box;

  double Eval(const Vec3& p, const Loft& loft) const {
    switch (kind) {
      case Kind::kEllipsoid:
        return EllipsoidDistance(p - centre, radii);
      case Kind::kLoft:
        return loft.Eval(p);
      case Kind::kRoundCone:
        break;
    }
    const Vec3 q = p - a;
    const double t = q.dot(u);
    const double s = std::hypot(q.dot(n) / flatten, q.dot(m));
    if (length <= std::abs(ra - rb)) {
      return ra >= rb ? std::hypot(t, s) - ra : std::hypot(t - length, s) - rb;
    }
    const double sin_a = (ra - rb) / length, cos_a = std::sqrt(1 - sin_a * sin_a);
    const double tau = t * cos_a - s * sin_a;
    if (tau < 0) return std::hypot(t, s) - ra;
    if (tau > length * cos_a) return std::hypot(t - length, s) - rb;
    return t * sin_a + s * cos_a - ra;
  }
};

// The body's implicit field: primitives, pairwise smooth blends, and the floor.
class BodyField {
 public:
  struct Blend {
    int i, j;
    double k;
  };

  int AddRoundCone(int bone, const Vec3& a, const Vec3& b, double ra, double rb,
                   const Vec3& flatten_axis = Vec3::Zero(), double flatten = 1.0) {
    Primitive pr;
    pr.kind = Primitive::Kind::kRoundCone;
    pr.bone = bone;
    pr.a = a;
    pr.length = (b - a).norm();
    pr.u = pr.length > 0 ? Vec3((b - a) / pr.length) : Vec3::UnitZ();
    Vec3 n = flatten_axis - flatten_axis.dot(pr.u) * pr.u;
    if (n.norm() < 1e-9) {
      n = pr.u.unitOrthogonal();
      flatten = 1.0;
    }
    pr.n = n.normalized();
    pr.m = pr.u.cross(pr.n);
    pr.ra = ra;
    pr.rb = rb;
    pr.flatten = flatten;
    const double r = std::max(ra, rb);
    pr.box.extend(a - Vec3::Constant(r));
    pr.box.extend(a + Vec3::Constant(r));
    pr.box.extend(b - Vec3::Constant(r));
    pr.box.extend(b + Vec3::Constant(r));
    prims_.push_back(pr);
    return static_cast<int>(prims_.size()) - 1;
  }

  int AddEllipsoid(int bone, const Vec3& centre, const Vec3& radii) {
    Primitive pr;
    pr.kind = Primitive::Kind::kEllipsoid;
    pr.bone = bone;
    pr.centre = centre;
    pr.radii = radii;
    pr.box.extend(centre - radii);
    pr.box.extend(centre + radii);
    prims_.push_back(pr);
    return static_cast<int>(prims_.size()) - 1;
  }

  int AddLoft(Loft loft, const Eigen::AlignedBox3d& box) {
    loft_ = std::move(loft);
    Primitive pr;
    pr.kind = Primitive::Kind::kLoft;
    pr.box = box;
    prims_.push_back(pr);
    return static_cast<int>(prims_.size()) - 1;
  }

  void AddBlend(int i, int j, double k) { blends_.push_back({i, j, k}); }
  void SetFloorBlend(double k) { floor_blend_ = k; }

  // Grows every box by `margin`, which must exceed the largest blend radius (plus a grid cell)
  // by enough that skipping a primitive outside its box never changes the field near the
  // surface (the ellipsoids' distances are approximate away from their surfaces).
  void Finish(double margin) {
    for (Primitive& pr : prims_) {
      pr.box.min() -= Vec3::Constant(margin);
      pr.box.max() += Vec3::Constant(margin);
    }
  }

  int size() const { return static_cast<int>(prims_.size()); }
  const Primitive& primitive(int i) const { return prims_[i]; }
  double max_blend() const {
    double k = floor_blend_;
    for (const Blend& b : blends_) k = std::max(k, b.k);
    return k;
  }
  Eigen::AlignedBox3d Bounds() const {
    Eigen::AlignedBox3d box;
    for (const Primitive& pr : prims_) box.extend(pr.box);
    return box;
  }

  // The value of primitive i at p, or kFar outside its box.
  double PrimitiveValue(int i, const Vec3& p) const {
    return prims_[i].box.contains(p) ? prims_[i].Eval(p, loft_) : kFar;
  }

  // Combines primitive values d (kFar where not evaluated) at height z into the field value.
  double Combine(const double* d, double z) const {
    double f = kFar;
    for (int i = 0; i < size(); ++i) f = std::min(f, d[i]);
    for (const Blend& b : blends_) {
      if (d[b.i] < kFar && d[b.j] < kFar) f = std::min(f, SmoothMin(d[b.i], d[b.j], b.k));
    }
    return SmoothMax(f, -z, floor_blend_);
  }

  double Eval(const Vec3& p) const {
    thread_local std::vector<double> d;
    d.resize(prims_.size());
    for (int i = 0; i < size(); ++i) d[i] = PrimitiveValue(i, p);
    return Combine(d.data(), p.z());
  }

  Vec3 Gradient(const Vec3& p, double eps) const {
    Vec3 g;
    for (int c = 0; c < 3; ++c) {
      Vec3 e = Vec3::Zero();
      e[c] = eps;
      g[c] = (Eval(p + e) - Eval(p - e)) / (2 * eps);
    }
    return g;
  }

  // Newton steps onto the zero set, each at most max_step long.
  Vec3 Project(Vec3 p, double max_step) const {
    for (int it = 0; it < 8; ++it) {
      const double f = Eval(p);
      if (std::abs(f) < 1e-8) break;
      const Vec3 g = Gradient(p, 1e-5);
      const double g2 = g.squaredNorm();
      if (g2 < 1e-12) break;
      Vec3 step = f * g / g2;
      if (step.norm() > max_step) step *= max_step / step.norm();
      p -= step;
    }
    return p;
  }

  // Samples the field on a grid covering every box, evaluating each primitive only inside its
  // box (row by row, so that the box tests are per row, not per sample).
  ScalarGrid Sample(double h) const {
    Eigen::AlignedBox3d bounds = Bounds();
    bounds.min().z() = std::max(bounds.min().z(), -2 * h);  // nothing is below the floor
    const Vec3 origin = bounds.min() - Vec3::Constant(2 * h);
    const Vec3 extent = bounds.max() - origin + Vec3::Constant(2 * h);
    const std::array<int, 3> dims = {static_cast<int>(std::ceil(extent.x() / h)) + 1,
                                     static_cast<int>(std::ceil(extent.y() / h)) + 1,
                                     static_cast<int>(std::ceil(extent.z() / h)) + 1};
    ScalarGrid grid = ScalarGrid::Filled(origin, h, dims, kFar);
    std::vector<double> d(prims_.size(), kFar);
    std::vector<int> active;
    std::vector<std::array<int, 2>> range;
    std::vector<const Blend*> row_blends;
    for (int k = 0; k < dims[2]; ++k) {
      const double z = origin.z() + k * h;
      for (int j = 0; j < dims[1]; ++j) {
        const double y = origin.y() + j * h;
        active.clear();
        range.clear();
        for (int i = 0; i < size(); ++i) {
          const Eigen::AlignedBox3d& b = prims_[i].box;
          if (y < b.min().y() || y > b.max().y() || z < b.min().z() || z > b.max().z()) continue;
          active.push_back(i);
          range.push_back({std::max(0, static_cast<int>(std::ceil((b.min().x() - origin.x()) / h))),
                           std::min(dims[0] - 1,
                                    static_cast<int>(std::floor((b.max().x() - origin.x()) / h)))});
        }
        if (active.empty()) {
          for (int i = 0; i < dims[0]; ++i) grid.at(i, j, k) = SmoothMax(kFar, -z, floor_blend_);
          continue;
        }
        row_blends.clear();
        for (const Blend& b : blends_) {
          if (std::find(active.begin(), active.end(), b.i) != active.end() &&
              std::find(active.begin(), active.end(), b.j) != active.end()) {
            row_blends.push_back(&b);
          }
        }
        for (int i = 0; i < dims[0]; ++i) {
          const Vec3 p(origin.x() + i * h, y, z);
          double f = kFar;
          for (size_t a = 0; a < active.size(); ++a) {
            const int id = active[a];
            d[id] = (i >= range[a][0] && i <= range[a][1]) ? prims_[id].Eval(p, loft_) : kFar;
            f = std::min(f, d[id]);
          }
          for (const Blend* b : row_blends) {
            if (d[b->i] < kFar && d[b->j] < kFar) {
              f = std::min(f, SmoothMin(d[b->i], d[b->j], b->k));
            }
          }
          grid.at(i, j, k) = SmoothMax(f, -z, floor_blend_);
        }
        for (int id : active) d[id] = kFar;
      }
    }
    return grid;
  }

 private:
  std::vector<Primitive> prims_;
  std::vector<Blend> blends_;
  Loft loft_;
  double floor_blend_ = 0.0;
};

// Bones of the trunk by position: pelvis below the spine joint, spine up to the chest joint,
// chest above, with smooth transitions of half-width w around the joints; above the armpits and
// outside the neck, the tops of the shoulders go to the clavicles.
struct TrunkBones {
  int pelvis, spine, chest, left_clavicle, right_clavicle;
  double z_spine, z_chest, w;
  double z_shoulder_top;  // where the clavicles' share starts rising (m)
  double x_neck;          // lateral distance where it starts rising (m)
  double ramp;            // over which both rise (m)

  static double SmoothStep(double x) {
    x = std::clamp(x, 0.0, 1.0);
    return x * x * (3 - 2 * x);
  }
  // (bone, fraction) pairs at p, fractions summing to 1.
  std::array<std::pair<int, double>, 4> Mix(const Vec3& p) const {
    const double s1 = SmoothStep((p.z() - (z_spine - w)) / (2 * w));
    const double s2 = SmoothStep((p.z() - (z_chest - w)) / (2 * w));
    const double clav = s2 * SmoothStep((p.z() - z_shoulder_top) / ramp) *
                        SmoothStep((std::abs(p.x()) - x_neck) / ramp);
    return {{{pelvis, 1 - s1},
             {spine, s1 - s2},
             {chest, s2 - clav},
             {p.x() >= 0 ? left_clavicle : right_clavicle, clav}}};
  }
};

struct Template {
  BodyField field;
  TrunkBones trunk;
};

// Builds the field for a skeleton and shape. Dimensions are fractions of stature H unless they
// come from the skeleton's joints and sites.
Template BuildField(const Skeleton& sk, const ShapeParams& s) {
  const double H = s.stature;
  auto J = [&](const std::string& name) { return sk.RestPosition(sk.Find(name)); };
  auto S = [&](const std::string& name) { return sk.SiteRestPosition(sk.FindSite(name)); };
  auto bone = [&](const std::string& name) { return sk.Find(name); };
  Template t;
  BodyField& f = t.field;

  // ---- Trunk ----
  const double z_hip = J("left_hip").z();
  const double z_pelvis = J("pelvis").z(), z_spine = J("spine").z(), z_chest = J("chest").z();
  const double z_neck = J("neck").z(), z_shoulder = J("left_shoulder").z();
  const double hip_a = EllipseSemiAxis(P::kHipGirth * H * s.hip_girth, 0.72);
  const double waist_a = EllipseSemiAxis(P::kWaistGirth * H * s.waist_girth, 0.66);
  const double chest_a = EllipseSemiAxis(P::kChestGirth * H * s.chest_girth, 0.74);
  const double hip_b = 0.72 * hip_a, waist_b = 0.66 * waist_a, chest_b = 0.74 * chest_a;
  // The surface's levels are fixed proportions of the trunk, apart from the joints (which sit
  // higher, at the spine's bends).
  const double torso = H * s.torso_length;
  const double z_waist = z_pelvis + (P::kWaistLevel - P::kPelvisHeight) * torso;
  const double z_chest_level = z_pelvis + (P::kChestLevel - P::kPelvisHeight) * torso;
  // The loft ends at the armpits; above, a half-ellipsoid domes the upper chest and back up to
  // the base of the neck, and the shoulder-top capsules and deltoids make the shoulder line.
  const double z_top = z_chest_level + 0.55 * (z_shoulder - z_chest_level);
  // At the armpits the trunk is at least 90% as wide as the gleno-humeral centres, so that wide
  // shoulders stay joined to it below the shoulder-top capsules rather than leaving a tunnel.
  const double shoulder_x = J("left_shoulder").x();
  const double top_a = std::max(0.98 * chest_a, 0.9 * shoulder_x), top_b = 0.96 * chest_b;
  Loft loft;
  loft.z_lo = z_hip;
  loft.z_hi = z_top;
  const std::vector<double> zs = {z_hip, z_waist, z_chest_level, z_top};
  loft.a = MonotoneCurve(zs, {hip_a, waist_a, chest_a, top_a});
  loft.b = MonotoneCurve(zs, {hip_b, waist_b, chest_b, top_b});
  loft.yc = MonotoneCurve(zs, {0.010 * H, 0.002 * H, -0.008 * H, -0.006 * H});
  // The buttocks end at the crotch, 0.06 H below the hip joints (inseam ~0.47 H).
  const double crotch_depth = 0.06 * H;
  loft.bottom_centre = Vec3(0, 0.010 * H, z_hip);
  loft.bottom_radii = Vec3(hip_a, hip_b, crotch_depth);
  const double z_cap = z_neck + 0.005 * H;
  loft.top_centre = Vec3(0, -0.006 * H, z_top);
  loft.top_radii = Vec3(top_a, top_b, std::max(z_cap - z_top, 0.02 * H));
  Eigen::AlignedBox3d trunk_box;
  const double wide = std::max({hip_a, waist_a, chest_a, top_a});
  const double deep = std::max({hip_b, waist_b, chest_b, top_b}) + 0.012 * H;
  trunk_box.extend(Vec3(-wide, -deep, z_hip - crotch_depth));
  trunk_box.extend(Vec3(wide, deep, z_top + loft.top_radii.z()));
  const int trunk = f.AddLoft(loft, trunk_box);
  t.trunk.pelvis = bone("pelvis");
  t.trunk.spine = bone("spine");
  t.trunk.chest = bone("chest");
  t.trunk.left_clavicle = bone("left_clavicle");
  t.trunk.right_clavicle = bone("right_clavicle");
  t.trunk.z_spine = z_spine;
  t.trunk.z_chest = z_chest;
  t.trunk.w = 0.03 * H;
  t.trunk.z_shoulder_top = z_top + 0.01 * H;
  t.trunk.ramp = 0.03 * H;

  // ---- Neck and head ----
  const Vec3 head = J("head");
  const double hs = s.head_size * H;
  const double neck_r = GirthRadius(P::kNeckGirth * H * s.neck_girth);
  t.trunk.x_neck = neck_r + 0.01 * H;
  const int neck = f.AddRoundCone(bone("neck"), Vec3(0, 0.004 * H, z_neck - 0.02 * H),
                                  Vec3(0, 0.002 * H, head.z() - 0.025 * hs), neck_r, 0.95 * neck_r);
  // Head: the cranium reaches head_top (0.065 H above the head joint); the face and jaw, lower
  // and forwards, end at the chin (0.068 H below it); a nose marks the front.
  const int cranium = f.AddEllipsoid(bone("head"), head + Vec3(0, 0.008, 0.012) * hs,
                                     Vec3(0.0445, 0.0555, 0.053) * hs);
  // A big head on a short neck would bring the chin down onto the chest, closing a tunnel under
  // it: the face's height is limited to keep the chin 0.025 H above the chest's top.
  const double face_z = std::clamp((head.z() - z_neck - 0.03 * H) / (0.068 * hs), 0.3, 1.0);
  const int jaw = f.AddEllipsoid(bone("head"), head + Vec3(0, -0.022, -0.034 * face_z) * hs,
                                 Vec3(0.034, 0.030, 0.034 * face_z) * hs);
  const int nose = f.AddEllipsoid(bone("head"), head + Vec3(0, -0.048, -0.014) * hs,
                                  Vec3(0.008, 0.012, 0.015) * hs);
  f.AddBlend(trunk, neck, 0.02 * H);
  f.AddBlend(neck, cranium, 0.015 * H);
  f.AddBlend(neck, jaw, 0.008 * H);
  f.AddBlend(cranium, jaw, 0.02 * hs);
  f.AddBlend(nose, jaw, 0.008 * hs);
  f.AddBlend(nose, cranium, 0.008 * hs);

  // ---- Arms ----
  const double ua_r = GirthRadius(P::kUpperArmGirth * H * s.upper_arm_girth);
  const double fa_r = GirthRadius(P::kForearmGirth * H * s.forearm_girth);
  const double wr_r = GirthRadius(P::kWristGirth * H * s.forearm_girth);
  const double el_r = 0.88 * 0.5 * (ua_r + fa_r);
  const double hand = H * s.hand_length;
  for (int side = 0; side < 2; ++side) {
    const double sx = side == 0 ? 1.0 : -1.0;
    const std::string p = side == 0 ? "left_" : "right_";
    const Vec3 sh = J(p + "shoulder"), el = J(p + "elbow"), wr = J(p + "wrist");
    const Vec3 tip = S(p + "hand_tip");
    const Vec3 u = (tip - wr).normalized();
    // The palm faces down and in, perpendicular to the arm in the frontal plane.
    const Vec3 palm(-sx * std::sin(kRestArmAngle), 0, -std::cos(kRestArmAngle));
    const Vec3 lateral(sx, 0, 0);
    const int clav =
        f.AddRoundCone(bone(p + "clavicle"), Vec3(sx * 0.035 * H, 0.008 * H, z_neck - 0.012 * H),
                       sh + Vec3(0, 0.002 * H, 0.008 * H), 0.028 * H, 0.024 * H);
    const int deltoid =
        f.AddEllipsoid(bone(p + "shoulder"), sh + 0.006 * H * lateral - Vec3(0, 0, 0.004 * H),
                       Vec3(1.05, 1.1, 1.05) * 1.05 * ua_r);
    const int upper = f.AddRoundCone(bone(p + "shoulder"), sh, el, 0.95 * ua_r, el_r);
    const Vec3 fa_max = el + 0.28 * (wr - el);
    const int fore1 = f.AddRoundCone(bone(p + "elbow"), el, fa_max, el_r, fa_r);
    const int fore2 = f.AddRoundCone(bone(p + "elbow"), fa_max, wr, fa_r, wr_r, palm, 0.8);
    const Vec3 knuckles = wr + 0.5 * P::kHand * hand * u;
    const double tip_r = 0.016 * hand;
    const int palm_part = f.AddRoundCone(bone(p + "wrist"), wr + 0.05 * P::kHand * hand * u,
                                         knuckles, 0.020 * hand, 0.024 * hand, palm, 0.45);
    const int fingers = f.AddRoundCone(bone(p + "wrist"), knuckles, tip - tip_r * u, 0.024 * hand,
                                       tip_r, palm, 0.5);
    f.AddBlend(trunk, clav, 0.015 * H);
    f.AddBlend(neck, clav, 0.012 * H);
    f.AddBlend(clav, deltoid, 0.012 * H);
    f.AddBlend(trunk, deltoid, 0.012 * H);
    f.AddBlend(deltoid, upper, 0.015 * H);
    f.AddBlend(trunk, upper, 0.012 * H);
    f.AddBlend(upper, fore1, 0.008 * H);
    f.AddBlend(fore1, fore2, 0.01 * H);
    f.AddBlend(fore2, palm_part, 0.008 * H);
    f.AddBlend(palm_part, fingers, 0.01 * H);
  }

  // ---- Legs ----
  const double th_r = GirthRadius(P::kThighGirth * H * s.thigh_girth);
  const double kn_r = GirthRadius(P::kKneeGirth * H * 0.5 * (s.thigh_girth + s.calf_girth));
  const double ca_r = GirthRadius(P::kCalfGirth * H * s.calf_girth);
  const double an_r = GirthRadius(P::kAnkleGirth * H * s.calf_girth);
  const double foot = H * s.foot_length;
  for (int side = 0; side < 2; ++side) {
    const double sx = side == 0 ? 1.0 : -1.0;
    const std::string p = side == 0 ? "left_" : "right_";
    const Vec3 hip = J(p + "hip"), knee = J(p + "knee"), ankle = J(p + "ankle");
    const Vec3 toe = J(p + "toe"), heel_site = S(p + "heel"), tip_site = S(p + "toe_tip");
    // The legs must not touch each other below the crotch: where a leg's inner surface would
    // come within 0.006 H of the midline (thick thighs on narrow hips), its capsules' centres move
    // outwards until it does not.
    const double gap = 0.006 * H;
    auto outwards = [&](const Vec3& centre, double r) -> Vec3 {
      return centre + Vec3(sx * std::max(0.0, gap + r - std::abs(centre.x())), 0, 0);
    };
    // The thigh's top moves as its axis at crotch height must.
    const double frac = crotch_depth / (hip.z() - knee.z());
    const Vec3 crotch_axis = hip + frac * (knee - hip);
    const Vec3 thigh_top = hip + (outwards(crotch_axis, th_r + frac * (kn_r - th_r)) - crotch_axis);
    const Vec3 knee_c = outwards(knee, kn_r);
    const Vec3 calf = outwards(knee + 0.3 * (ankle - knee) + Vec3(0, 0.008 * H, 0), ca_r);
    const Vec3 ankle_c = outwards(ankle, an_r);
    const int thigh = f.AddRoundCone(bone(p + "hip"), thigh_top, knee_c, th_r, kn_r);
    const int shank1 = f.AddRoundCone(bone(p + "knee"), knee_c, calf, kn_r, ca_r);
    const int shank2 = f.AddRoundCone(bone(p + "knee"), calf, ankle_c, ca_r, an_r);
    // Foot: heel pad, ankle-to-heel, midfoot, instep and toes; the floor flattens the sole.
    const double heel_r = 0.019 * foot;
    const Vec3 heel_c(ankle.x(), heel_site.y() - heel_r, 0.8 * heel_r);
    const int heel = f.AddEllipsoid(bone(p + "ankle"), heel_c, Vec3(0.95, 1.0, 1.0) * heel_r);
    const int achilles = f.AddRoundCone(bone(p + "ankle"), ankle, heel_c, an_r, 0.9 * heel_r);
    const double ball_r = 0.5 * P::kFootWidth * foot;
    const Vec3 ball_c(toe.x() + sx * 0.003 * foot, toe.y(), 0.011 * foot);
    const Vec3 mid_c(ankle.x(), heel_c.y() - 0.25 * P::kFootLength * foot, 0.013 * foot);
    // The midfoot stops short of the ball so that the toes' capsule alone covers the toes.
    const int midfoot = f.AddRoundCone(bone(p + "ankle"), mid_c, ball_c + Vec3(0, 0.6 * ball_r, 0),
                                       0.022 * foot, ball_r, Vec3::UnitZ(), 0.55);
    const int instep =
        f.AddRoundCone(bone(p + "ankle"), ankle, ball_c + Vec3(0, 0.3 * ball_r, 0.006 * foot),
                       0.9 * an_r, 0.012 * foot);
    // The floor cuts a third off the toes' tip: a shallower cut would leave a thin wedge that the
    // remeshing folds.
    const double toe_r = 0.021 * foot;
    const Vec3 toe_end(tip_site.x() + sx * 0.004 * foot, tip_site.y() + toe_r, 0.007 * foot);
    const int toes = f.AddRoundCone(bone(p + "toe"), ball_c + Vec3(0, 0.3 * ball_r, 0), toe_end,
                                    ball_r, toe_r, Vec3::UnitZ(), 0.5);
    f.AddBlend(trunk, thigh, 0.012 * H);
    f.AddBlend(thigh, shank1, 0.01 * H);
    f.AddBlend(shank1, shank2, 0.012 * H);
    f.AddBlend(shank2, achilles, 0.01 * H);
    f.AddBlend(shank2, instep, 0.01 * H);
    f.AddBlend(achilles, heel, 0.01 * H);
    f.AddBlend(achilles, instep, 0.01 * H);
    f.AddBlend(achilles, midfoot, 0.01 * H);
    f.AddBlend(heel, midfoot, 0.015 * H);
    f.AddBlend(midfoot, instep, 0.015 * H);
    f.AddBlend(midfoot, toes, 0.012 * H);
    f.AddBlend(instep, toes, 0.01 * H);
  }
  f.SetFloorBlend(0.005 * H);
  return t;
}

// Each bone's share of the primitives' influences at every vertex, #V by #joints, rows summing
// to 1: a primitive's influence exp(-(d/sigma)^2) falls off with the distance d outside it.
Eigen::MatrixXd PrimitiveInfluences(const Template& t, const TriMesh& mesh, int num_joints,
                                    double sigma) {
  const BodyField& f = t.field;
  const int nv = mesh.num_vertices();
  Eigen::MatrixXd w = Eigen::MatrixXd::Zero(nv, num_joints);
  for (int v = 0; v < nv; ++v) {
    const Vec3 p = mesh.V.row(v);
    int nearest = 0;
    double nearest_d = kFar;
    for (int i = 0; i < f.size(); ++i) {
      const double d = f.PrimitiveValue(i, p);
      if (d < nearest_d) {
        nearest_d = d;
        nearest = i;
      }
      if (d >= kFar) continue;
      const double x = std::max(d, 0.0) / sigma;
      const double influence = std::exp(-x * x);
      const int b = f.primitive(i).bone;
      if (b >= 0) {
        w(v, b) += influence;
      } else {
        for (const auto& [bone, fraction] : t.trunk.Mix(p)) w(v, bone) += influence * fraction;
      }
    }
    const double sum = w.row(v).sum();
    if (sum > 1e-12) {
      w.row(v) /= sum;
    } else {
      // Farther than ~6 sigma from every primitive: follow the nearest one alone.
      const int b = f.primitive(nearest).bone;
      if (b >= 0) {
        w(v, b) = 1.0;
      } else {
        for (const auto& [bone, fraction] : t.trunk.Mix(p)) w(v, bone) += fraction;
      }
    }
  }
  return w;
}

// Uniform Laplacian smoothing over the mesh's edges: each pass moves every row half-way to the
// mean of its neighbours' rows (rows keep summing to 1).
Eigen::MatrixXd SmoothOverMesh(const TriMesh& mesh, Eigen::MatrixXd w, int iterations) {
  const int nv = mesh.num_vertices();
  std::vector<std::vector<int>> neighbours(nv);
  for (int fi = 0; fi < mesh.num_faces(); ++fi) {
    for (int k = 0; k < 3; ++k) {
      neighbours[mesh.F(fi, k)].push_back(mesh.F(fi, (k + 1) % 3));
      neighbours[mesh.F(fi, k)].push_back(mesh.F(fi, (k + 2) % 3));
    }
  }
  for (auto& nb : neighbours) {
    std::sort(nb.begin(), nb.end());
    nb.erase(std::unique(nb.begin(), nb.end()), nb.end());
  }
  Eigen::MatrixXd next(nv, w.cols());
  for (int it = 0; it < iterations; ++it) {
    for (int v = 0; v < nv; ++v) {
      if (neighbours[v].empty()) {
        next.row(v) = w.row(v);
        continue;
      }
      Eigen::RowVectorXd mean = Eigen::RowVectorXd::Zero(w.cols());
      for (int n : neighbours[v]) mean += w.row(n);
      mean /= static_cast<double>(neighbours[v].size());
      next.row(v) = 0.5 * w.row(v) + 0.5 * mean;
    }
    w.swap(next);
  }
  return w;
}

}  // namespace

Status TemplateOptions::Validate() const {
  if (!(target_edge_length >= 0.005 && target_edge_length <= 0.1)) {
    return InvalidArgument("template options: target_edge_length " +
                           std::to_string(target_edge_length) + " m is outside [0.005, 0.1]");
  }
  if (!(grid_spacing >= 0.004 && grid_spacing <= 0.015)) {
    return InvalidArgument("template options: grid_spacing " + std::to_string(grid_spacing) +
                           " m is outside [0.004, 0.015]");
  }
  if (grid_spacing > target_edge_length) {
    return InvalidArgument("template options: grid_spacing " + std::to_string(grid_spacing) +
                           " m exceeds target_edge_length " + std::to_string(target_edge_length));
  }
  if (remesh_iterations < 1 || remesh_iterations > 20) {
    return InvalidArgument("template options: remesh_iterations " +
                           std::to_string(remesh_iterations) + " is outside [1, 20]");
  }
  if (weight_smoothing_iterations < 0 || weight_smoothing_iterations > 500) {
    return InvalidArgument("template options: weight_smoothing_iterations " +
                           std::to_string(weight_smoothing_iterations) + " is outside [0, 500]");
  }
  return Status::Ok();
}

const std::vector<std::string>& TemplatePartNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n = {"pelvis", "torso_lower", "torso_upper", "neck", "head"};
    for (const char* side : {"left_", "right_"}) {
      for (const char* part : {"shoulder", "upper_arm", "forearm", "hand"}) {
        n.push_back(std::string(side) + part);
      }
    }
    for (const char* side : {"left_", "right_"}) {
      for (const char* part : {"thigh", "shank", "foot", "toes"}) {
        n.push_back(std::string(side) + part);
      }
    }
    return n;
  }();
  return names;
}

Result<BodyModel> MakeTemplateBody(const ShapeParams& shape, const TemplateOptions& options) {
  MOCAP_RETURN_IF_ERROR(shape.Validate().WithContext("template body"));
  MOCAP_RETURN_IF_ERROR(options.Validate().WithContext("template body"));
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton(shape);
  MOCAP_RETURN_IF_ERROR(body.skeleton.Validate().WithContext("template body"));
  const int nj = body.skeleton.num_joints();
  if (nj != static_cast<int>(TemplatePartNames().size())) {
    return Internal("template body: the skeleton has " + std::to_string(nj) +
                    " joints but there are " + std::to_string(TemplatePartNames().size()) +
                    " parts");
  }

  Template t = BuildField(body.skeleton, shape);
  const double h = options.grid_spacing;
  t.field.Finish(2 * t.field.max_blend() + 3 * h);
  const ScalarGrid grid = t.field.Sample(h);
  const TriMesh raw = ExtractIsoSurface(grid, 0.0);
  if (raw.num_faces() == 0) return Internal("template body: the implicit surface is empty");

  const double edge = options.target_edge_length;
  const BodyField& field = t.field;
  const SurfaceProjection project = [&field, edge](const Vec3& p) {
    return field.Project(p, 0.5 * edge);
  };
  // The iso-surface has ~20 times the final vertex count: collapse most of its edges cheaply
  // before the (much slower per operation) isotropic remeshing.
  MOCAP_ASSIGN_OR_RETURN(const TriMesh coarse, CollapseShortEdges(raw, 0.6 * edge, 1.2 * edge));
  MOCAP_ASSIGN_OR_RETURN(TriMesh mesh,
                         IsotropicRemesh(coarse, edge, options.remesh_iterations, project));

  // Shapes far from human proportions can make limbs touch the trunk or each other (a tunnel)
  // or come apart; such a surface is not a usable template.
  auto fail = [&](const std::string& what) {
    return Internal("template body: shape with stature " + std::to_string(shape.stature) +
                    " m: " + what + "; the shape is too far from human proportions");
  };
  if (!IsClosed(mesh) || !IsTwoManifold(mesh)) return fail("the surface is not a closed manifold");
  const int components = CountConnectedComponents(mesh);
  if (components != 1) return fail("the surface has " + std::to_string(components) + " pieces");
  const int euler = EulerCharacteristic(mesh);
  if (euler != 2) {
    return fail("the surface has " + std::to_string((2 - euler) / 2) +
                " tunnels where limbs touch (Euler characteristic " + std::to_string(euler) + ")");
  }
  if (SignedVolume(mesh) <= 0) return fail("the surface faces inwards");
  body.rest_mesh = std::move(mesh);

  const Eigen::MatrixXd influence =
      PrimitiveInfluences(t, body.rest_mesh, nj, 0.01 * shape.stature);
  body.weights = SkinWeights::FromDense(
      SmoothOverMesh(body.rest_mesh, influence, options.weight_smoothing_iterations));
  // Parts follow the unsmoothed influences, so that each part is the surface of its bone's
  // primitives, small ones (toes) included.
  body.part_names = TemplatePartNames();
  body.part_labels.resize(body.rest_mesh.num_vertices());
  for (int v = 0; v < body.rest_mesh.num_vertices(); ++v) {
    Eigen::Index best = 0;
    influence.row(v).maxCoeff(&best);
    body.part_labels[v] = static_cast<int>(best);
  }
  body.skinning = SkinningMethod::kLinear;
  MOCAP_RETURN_IF_ERROR(body.Validate().WithContext("template body"));
  return body;
}

}  // namespace mocap
