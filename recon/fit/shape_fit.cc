#include "recon/fit/shape_fit.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <string>
#include <utility>

#include <Eigen/Cholesky>
#include <opencv2/imgproc.hpp>

#include "model/kinematics.h"
#include "model/mesh_laplacian.h"
#include "model/shape_deform.h"
#include "model/skinning.h"
#include "recon/fit/pose_init.h"

namespace mocap {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// Bounds of the shape vector during the fit: stature (m), then multipliers.
constexpr double kStatureRange[2] = {1.2, 2.3};
constexpr double kMultiplierRange[2] = {0.6, 1.6};

Eigen::VectorXd ClampShape(Eigen::VectorXd x) {
  x[0] = std::clamp(x[0], kStatureRange[0], kStatureRange[1]);
  for (int i = 1; i < x.size(); ++i) {
    x[i] = std::clamp(x[i], kMultiplierRange[0], kMultiplierRange[1]);
  }
  return x;
}

Eigen::VectorXd ToEigen(const ShapeParams& s) {
  const std::vector<double> v = s.ToVector();
  return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<int>(v.size()));
}

ShapeParams FromEigen(const Eigen::VectorXd& x) {
  auto s = ShapeParams::FromVector(std::vector<double>(x.data(), x.data() + x.size()));
  return s.ok() ? *s : ShapeParams();
}

Points3 FaceNormals(const TriMesh& mesh) {
  Points3 n(mesh.F.rows(), 3);
  for (int f = 0; f < mesh.F.rows(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0)), b = mesh.V.row(mesh.F(f, 1)),
               c = mesh.V.row(mesh.F(f, 2));
    Vec3 nf = (b - a).cross(c - a);
    const double len = nf.norm();
    n.row(f) = (len > 0 ? Vec3(nf / len) : Vec3(Vec3::UnitZ())).transpose();
  }
  return n;
}

// Pixels on the outline of a mask (foreground with a background 4-neighbour), widened by one
// pixel each way.
cv::Mat OutlineBand(const cv::Mat& mask) {
  cv::Mat fg = mask > 0, eroded, band;
  cv::erode(fg, eroded, cv::Mat(), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  band = fg & ~eroded;
  cv::dilate(band, band, cv::Mat());
  return band;
}

// Signed distance of a pixel position from the observed outline in view v (full-res pixels,
// positive outside the mask).
double SignedMaskDistance(const SilhouetteTarget& t, int v, const Eigen::Vector2d& px) {
  return t.DistanceToForeground(v, px) - t.DistanceToBackground(v, px);
}

// The residual terms of one Gauss-Newton iteration, with their vertices fixed.
struct SilhouettePair {
  int frame, view, vertex;
};
// A model vertex outside its frame's hull, with the hull's tangent plane at its closest point
// (point and outward normal), held through an iteration: the iteration's steps are small, and
// holding the plane spares a closest-point query per pair at every evaluation.
struct HullPair {
  int frame, vertex;
  Vec3 point, normal;
};

struct Problem {
  const std::vector<ShapeFitFrame>* frames = nullptr;
  std::vector<Eigen::VectorXd> poses;
  const BodyReshaper* reshaper = nullptr;
  const BodyModel* base = nullptr;
  std::vector<Points3> hull_face_normals;
  const ShapeFitOptions* options = nullptr;
  Eigen::VectorXd x0;            // the prior's centre
  Eigen::VectorXd prior_widths;  // ShapePriorWidths()
  int threads = 1;

  // The posed vertices of every frame for shape vector x (displacement `d` added at rest).
  Result<std::vector<Points3>> Posed(const Eigen::VectorXd& x, const Points3* d) const {
    const ShapeParams shape = FromEigen(x);
    MOCAP_ASSIGN_OR_RETURN(Points3 rest, reshaper->RestVertices(shape));
    if (d != nullptr) rest += *d;
    const Skeleton skeleton = MakeCanonicalSkeleton(shape);
    std::vector<Points3> posed(poses.size());
    for (size_t f = 0; f < poses.size(); ++f) {
      const KinematicState state = ForwardKinematics(skeleton, poses[f]);
      posed[f] = Skin(base->skinning, rest, base->weights, SkinningTransforms(skeleton, state));
    }
    return posed;
  }

  void Pairs(const std::vector<Points3>& posed, std::vector<SilhouettePair>* sil,
             std::vector<HullPair>* hull) const {
    sil->clear();
    hull->clear();
    const ShapeFitOptions& o = *options;
    std::vector<std::vector<SilhouettePair>> sil_f(posed.size());
    std::vector<std::vector<HullPair>> hull_f(posed.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic)
    for (int f = 0; f < static_cast<int>(posed.size()); ++f) {
      const ShapeFitFrame& frame = (*frames)[f];
      TriMesh mesh;
      mesh.V = posed[f];
      mesh.F = base->rest_mesh.F;
      const Points3 normals = VertexNormals(mesh);
      for (int v = 0; v < frame.target->num_views(); ++v) {
        const Camera& cam = frame.target->camera(v);
        const cv::Mat band =
            OutlineBand(RenderModelMask(*frame.target, v, mesh, ScoreResolution::kFull));
        const Vec3 centre = cam.Centre();
        for (int i = 0; i < mesh.V.rows(); i += o.vertex_stride) {
          const Vec3 p = mesh.V.row(i).transpose();
          const Vec3 ray = (p - centre).normalized();
          if (std::abs(ray.dot(normals.row(i).transpose())) > o.contour_cosine) continue;
          Eigen::Vector2d px;
          if (!cam.Project(p, &px) || !cam.InImage(px)) continue;
          const int x = static_cast<int>(std::lround(px.x())),
                    y = static_cast<int>(std::lround(px.y()));
          if (x < 0 || y < 0 || x >= band.cols || y >= band.rows || !band.at<uint8_t>(y, x)) {
            continue;
          }
          const double depth = cam.CamFromWorld(p).z();
          const double r = SignedMaskDistance(*frame.target, v, px) * depth / cam.K(0, 0);
          if (std::abs(r) > o.max_silhouette_residual) continue;
          sil_f[f].push_back({f, v, i});
        }
      }
      if (o.inside_hull_weight > 0) {
        for (int i = 0; i < mesh.V.rows(); i += o.vertex_stride) {
          const Vec3 p = mesh.V.row(i).transpose();
          const ClosestPoint c = frame.hull_caster->Closest(p, 0.2);
          if (c.face < 0) continue;
          const Vec3 n = hull_face_normals[f].row(c.face).transpose();
          const double s = (p - c.point).dot(n);
          if (s > o.inside_hull_tolerance) hull_f[f].push_back({f, i, c.point, n});
        }
      }
    }
    for (size_t f = 0; f < posed.size(); ++f) {
      sil->insert(sil->end(), sil_f[f].begin(), sil_f[f].end());
      hull->insert(hull->end(), hull_f[f].begin(), hull_f[f].end());
    }
  }

  // Residual vector for shape x with the pairs held.
  Result<Eigen::VectorXd> Residuals(const Eigen::VectorXd& x,
                                    const std::vector<SilhouettePair>& sil,
                                    const std::vector<HullPair>& hull) const {
    MOCAP_ASSIGN_OR_RETURN(const std::vector<Points3> posed, Posed(x, nullptr));
    const ShapeFitOptions& o = *options;
    Eigen::VectorXd r(sil.size() + hull.size() + x.size());
    const double ws = 1.0 / std::sqrt(std::max<size_t>(1, sil.size()));
    const double wh = std::sqrt(o.inside_hull_weight) / std::sqrt(std::max<size_t>(1, hull.size()));
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int k = 0; k < static_cast<int>(sil.size()); ++k) {
      const SilhouettePair& s = sil[k];
      const SilhouetteTarget& t = *(*frames)[s.frame].target;
      const Camera& cam = t.camera(s.view);
      const Vec3 p = posed[s.frame].row(s.vertex).transpose();
      Eigen::Vector2d px;
      double value = 0;
      if (cam.Project(p, &px)) {
        value = SignedMaskDistance(t, s.view, px) * cam.CamFromWorld(p).z() / cam.K(0, 0);
      }
      r[k] = ws * value;
    }
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int k = 0; k < static_cast<int>(hull.size()); ++k) {
      const HullPair& h = hull[k];
      const Vec3 p = posed[h.frame].row(h.vertex).transpose();
      const double s = (p - h.point).dot(h.normal);
      r[sil.size() + k] = wh * std::max(0.0, s - o.inside_hull_tolerance);
    }
    r.tail(x.size()) = std::sqrt(o.shape_prior_weight) * (x - x0).cwiseQuotient(prior_widths);
    return r;
  }
};

// Per-vertex rest-pose displacement targets from one body and its poses.
Result<Points3> DisplacementField(const Problem& problem, const Eigen::VectorXd& x,
                                  const Points3& current, const ShapeFitOptions& o) {
  MOCAP_ASSIGN_OR_RETURN(const std::vector<Points3> posed, problem.Posed(x, &current));
  const BodyModel& base = *problem.base;
  const int nv = static_cast<int>(base.rest_mesh.V.rows());
  MOCAP_ASSIGN_OR_RETURN(Points3 rest, problem.reshaper->RestVertices(FromEigen(x)));
  rest += current;
  TriMesh rest_mesh;
  rest_mesh.V = rest;
  rest_mesh.F = base.rest_mesh.F;
  const Points3 rest_normals = VertexNormals(rest_mesh);
  Points3 sum = Points3::Zero(nv, 3);
  Eigen::VectorXd count = Eigen::VectorXd::Zero(nv);
  std::vector<SilhouettePair> sil;
  std::vector<HullPair> hull;
  ShapeFitOptions dense = o;
  dense.vertex_stride = 1;
  Problem p = problem;
  p.options = &dense;
  // Pairs at this displacement: Pairs() poses nothing itself, so hand it the displaced poses.
  p.Pairs(posed, &sil, &hull);
  for (const SilhouettePair& s : sil) {
    const SilhouetteTarget& t = *(*problem.frames)[s.frame].target;
    const Camera& cam = t.camera(s.view);
    const Vec3 q = posed[s.frame].row(s.vertex).transpose();
    Eigen::Vector2d px;
    if (!cam.Project(q, &px)) continue;
    const double r = SignedMaskDistance(t, s.view, px) * cam.CamFromWorld(q).z() / cam.K(0, 0);
    sum.row(s.vertex) -= r * rest_normals.row(s.vertex);
    count[s.vertex] += 1;
  }
  for (const HullPair& h : hull) {
    const Vec3 q = posed[h.frame].row(h.vertex).transpose();
    const ClosestPoint c = (*problem.frames)[h.frame].hull_caster->Closest(q, 0.3);
    if (c.face < 0) continue;
    const double s = (q - c.point).dot(problem.hull_face_normals[h.frame].row(c.face).transpose());
    if (s <= o.inside_hull_tolerance) continue;
    sum.row(h.vertex) -= (s - o.inside_hull_tolerance) * rest_normals.row(h.vertex);
    count[h.vertex] += 1;
  }
  Points3 targets = current;
  Eigen::VectorXd weights = Eigen::VectorXd::Zero(nv);
  int with_target = 0;
  for (int i = 0; i < nv; ++i) {
    if (count[i] > 0) {
      targets.row(i) = current.row(i) + sum.row(i) / count[i];
      weights[i] = std::min(count[i], 4.0);
      ++with_target;
    }
  }
  if (with_target == 0) return current;
  // Vertices without a target keep their displacement weakly, so that the field is unique.
  for (int i = 0; i < nv; ++i) {
    if (weights[i] == 0) weights[i] = 0.05;
  }
  MOCAP_ASSIGN_OR_RETURN(Points3 field, SmoothDisplacementField(rest_mesh, targets, weights,
                                                                o.displacement_smoothness));
  for (int i = 0; i < nv; ++i) {
    const double n = field.row(i).norm();
    if (n > o.max_displacement) field.row(i) *= o.max_displacement / n;
  }
  return field;
}

}  // namespace

std::vector<double> ShapePriorWidths() {
  const std::vector<std::string> names = ShapeParams::Names();
  std::vector<double> widths;
  for (const std::string& name : names) {
    if (name == "stature") {
      widths.push_back(0.03);
    } else if (name.find("girth") != std::string::npos) {
      widths.push_back(0.15);
    } else {
      widths.push_back(0.05);
    }
  }
  return widths;
}

Status ShapeFitOptions::Validate() const {
  if (rounds < 1) return InvalidArgument("shape fit: rounds must be >= 1");
  if (!(shape_tolerance >= 0)) return InvalidArgument("shape fit: shape_tolerance must be >= 0");
  if (!(max_round_rise >= 0)) return InvalidArgument("shape fit: max_round_rise must be >= 0");
  if (later_round_passes < 1) return InvalidArgument("shape fit: later_round_passes must be >= 1");
  if (gauss_newton_iterations < 1) {
    return InvalidArgument("shape fit: gauss_newton_iterations must be >= 1");
  }
  if (!(shape_prior_weight >= 0) || !(inside_hull_weight >= 0) || !(inside_hull_tolerance >= 0)) {
    return InvalidArgument("shape fit: weights and the hull tolerance must be >= 0");
  }
  if (vertex_stride < 1) return InvalidArgument("shape fit: vertex_stride must be >= 1");
  if (!(contour_cosine > 0 && contour_cosine <= 1)) {
    return InvalidArgument("shape fit: contour_cosine must be in (0, 1]");
  }
  if (!(max_silhouette_residual > 0)) {
    return InvalidArgument("shape fit: max_silhouette_residual must be > 0 m");
  }
  if (!(displacement_smoothness >= 0)) {
    return InvalidArgument("shape fit: displacement_smoothness must be >= 0");
  }
  if (!(max_displacement > 0)) return InvalidArgument("shape fit: max_displacement must be > 0 m");
  if (threads < 0) return InvalidArgument("shape fit: threads must be >= 0");
  MOCAP_RETURN_IF_ERROR(refine.Validate().WithContext("shape fit: pose refinement"));
  return regressor.Validate().WithContext("shape fit: joint regressor");
}

Result<ShapeFitResult> FitShape(const BodyModel& base, const ShapeParams& base_shape,
                                const ShapeParams& initial_shape,
                                const std::vector<ShapeFitFrame>& frames,
                                const ShapeFitOptions& options) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(initial_shape.Validate().WithContext("shape fit: initial shape"));
  if (frames.empty()) return InvalidArgument("shape fit: no frames to fit");
  for (const ShapeFitFrame& f : frames) {
    const std::string where = "shape fit: frame " + std::to_string(f.frame);
    if (f.hull == nullptr || f.hull_caster == nullptr || f.target == nullptr) {
      return InvalidArgument(where + ": needs a hull, its ray caster and silhouettes");
    }
    if (f.q.size() != base.skeleton.num_dofs()) {
      return InvalidArgument(where + ": pose has " + std::to_string(f.q.size()) +
                             " entries, the body has " + std::to_string(base.skeleton.num_dofs()) +
                             " dofs");
    }
  }
  MOCAP_ASSIGN_OR_RETURN(BodyReshaper reshaper, BodyReshaper::Create(base, base_shape));
  const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();

  Problem problem;
  problem.frames = &frames;
  problem.reshaper = &reshaper;
  problem.base = &base;
  problem.options = &options;
  problem.threads = threads;
  for (const ShapeFitFrame& f : frames) {
    problem.poses.push_back(f.q);
    problem.hull_face_normals.push_back(FaceNormals(*f.hull));
  }
  Eigen::VectorXd x = ClampShape(ToEigen(initial_shape));
  problem.x0 = x;
  {
    const std::vector<double> widths = ShapePriorWidths();
    problem.prior_widths = Eigen::Map<const Eigen::VectorXd>(widths.data(), widths.size());
  }

  std::vector<PoseRefineResult> refinements(frames.size());
  // Each frame's refinement data, made once for every round.
  std::vector<PoseFitData> fit_data;
  for (const ShapeFitFrame& f : frames) {
    fit_data.push_back(MakePoseFitData(f.hull, f.hull_caster, *f.target));
  }
  // Refines every frame's pose on `body`: with `passes` > 0, that many correspondence passes at
  // most and no final search, else as options.refine says.
  ShapeFitResult result;
  auto refine_poses = [&](const BodyModel& body, int passes) -> Status {
    const auto t_poses = Clock::now();
    std::vector<std::unique_ptr<PoseRefiner>> refiners(threads);
    for (auto& r : refiners) {
      MOCAP_ASSIGN_OR_RETURN(r, PoseRefiner::Create(body));
    }
    PoseRefineOptions ro = options.refine;
    ro.threads = 1;
    if (passes > 0) {
      ro.outer_iterations = std::min(ro.outer_iterations, passes);
      ro.final_search = false;
    }
    std::vector<Status> errors(frames.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic)
    for (int f = 0; f < static_cast<int>(frames.size()); ++f) {
      auto r = refiners[omp_get_thread_num()]->Refine(problem.poses[f], fit_data[f], ro);
      if (!r.ok()) {
        errors[f] = r.status().WithContext("frame " + std::to_string(frames[f].frame));
        continue;
      }
      problem.poses[f] = r->q;
      refinements[f] = std::move(r).value();
    }
    for (const Status& s : errors) MOCAP_RETURN_IF_ERROR(s.WithContext("shape fit"));
    result.seconds_poses += Seconds(t_poses);
    return Status::Ok();
  };

  std::vector<SilhouettePair> sil;
  std::vector<HullPair> hull;
  for (int round = 0; round < options.rounds; ++round) {
    MOCAP_ASSIGN_OR_RETURN(BodyModel body, reshaper.Reshape(FromEigen(x)));
    MOCAP_RETURN_IF_ERROR(refine_poses(body, round == 0 ? 0 : options.later_round_passes));
    const auto t_shape = Clock::now();
    const Eigen::VectorXd x_round = x;
    for (int it = 0; it < options.gauss_newton_iterations; ++it) {
      MOCAP_ASSIGN_OR_RETURN(const std::vector<Points3> posed, problem.Posed(x, nullptr));
      problem.Pairs(posed, &sil, &hull);
      if (sil.empty()) return FailedPrecondition("shape fit: no model contour meets the masks");
      MOCAP_ASSIGN_OR_RETURN(const Eigen::VectorXd r, problem.Residuals(x, sil, hull));
      Eigen::MatrixXd J(r.size(), x.size());
      for (int k = 0; k < x.size(); ++k) {
        const double h = 1e-3;
        Eigen::VectorXd xp = x, xm = x;
        xp[k] += h;
        xm[k] -= h;
        MOCAP_ASSIGN_OR_RETURN(const Eigen::VectorXd rp, problem.Residuals(xp, sil, hull));
        MOCAP_ASSIGN_OR_RETURN(const Eigen::VectorXd rm, problem.Residuals(xm, sil, hull));
        J.col(k) = (rp - rm) / (2 * h);
      }
      const Eigen::MatrixXd A = J.transpose() * J;
      const Eigen::VectorXd g = J.transpose() * r;
      const double cost = r.squaredNorm();
      double lambda = 1e-3;
      bool accepted = false;
      for (int attempt = 0; attempt < 6 && !accepted; ++attempt) {
        Eigen::MatrixXd Ad = A;
        Ad.diagonal() += lambda * (A.diagonal().array() + 1e-9).matrix();
        const Eigen::VectorXd trial = ClampShape(x - Ad.ldlt().solve(g));
        MOCAP_ASSIGN_OR_RETURN(const Eigen::VectorXd rt, problem.Residuals(trial, sil, hull));
        if (rt.squaredNorm() < cost) {
          x = trial;
          accepted = true;
        } else {
          lambda *= 10;
        }
      }
      if (!accepted) break;
    }
    const double n_sil = std::max<size_t>(1, sil.size());
    MOCAP_ASSIGN_OR_RETURN(const Eigen::VectorXd r_end, problem.Residuals(x, sil, hull));
    result.seconds_shape += Seconds(t_shape);
    result.round_silhouette_rms.push_back(
        std::sqrt(r_end.head(sil.size()).squaredNorm()));  // residuals carry 1/sqrt(N)
    (void)n_sil;
    result.round_shape_steps.push_back((x - x_round).cwiseAbs().maxCoeff());
    // A round that leaves the silhouettes clearly worse than the last one (bad masks or hulls
    // pulling the shape away, as on real video) is undone, and the rounds end.
    const size_t nr = result.round_silhouette_rms.size();
    if (nr >= 2 && result.round_silhouette_rms[nr - 1] >
                       (1 + options.max_round_rise) * result.round_silhouette_rms[nr - 2]) {
      x = x_round;
      result.round_undone = static_cast<int>(nr - 1);
      break;
    }
    if (result.round_shape_steps.back() < options.shape_tolerance) break;
  }
  result.shape = FromEigen(x);

  // The displacement field, in two passes with the poses refined between them.
  MOCAP_ASSIGN_OR_RETURN(Points3 rest, reshaper.RestVertices(result.shape));
  Points3 displacement = Points3::Zero(rest.rows(), 3);
  JointRegressor regressor;
  if (options.joints_from_surface) {
    MOCAP_ASSIGN_OR_RETURN(regressor, LearnJointRegressor(base, base_shape, options.regressor));
  }
  MOCAP_ASSIGN_OR_RETURN(BodyModel body, reshaper.Reshape(result.shape));
  MOCAP_RETURN_IF_ERROR(refine_poses(body, 0));
  if (options.displacement_field) {
    for (int pass = 0; pass < 2; ++pass) {
      const auto t_field = Clock::now();
      MOCAP_ASSIGN_OR_RETURN(displacement, DisplacementField(problem, x, displacement, options));
      result.seconds_displacement += Seconds(t_field);
      if (options.joints_from_surface) {
        MOCAP_ASSIGN_OR_RETURN(body, PersonalisedBody(base, rest + displacement, regressor));
      } else {
        MOCAP_ASSIGN_OR_RETURN(body, reshaper.Reshape(result.shape));
        body.rest_mesh.V = rest + displacement;
      }
      MOCAP_RETURN_IF_ERROR(refine_poses(body, 0));
    }
  }
  result.displacement = displacement;
  result.body = std::move(body);
  for (size_t f = 0; f < frames.size(); ++f) {
    ShapeFitFrameResult fr;
    fr.frame = frames[f].frame;
    fr.q = problem.poses[f];
    fr.score = ScoreMesh(*frames[f].target, result.body.PosedMesh(fr.q), ScoreResolution::kFull);
    fr.refinement = refinements[f];
    result.frames.push_back(std::move(fr));
  }
  result.seconds = Seconds(t0);
  return result;
}

}  // namespace mocap
