// Local pose refinement (Yamamoto's survey, §3.3 and §4): from an initial pose q0, the pose of a
// body model that best fits one frame's data, by iterated correspondences and nonlinear least
// squares with the analytic Jacobians of the kinematic chain (delta p = J(q) delta q).
//
// Each outer iteration (pass) poses the model, finds correspondences by ray casting, and solves
// for the pose with the correspondences held fixed (Levenberg-Marquardt, Ceres, sparse normal
// equations: each group of correspondences moves only the joints of its chain). The cost is
//
//   E(q) = 1/2 sum_t w_t / N_t sum_i rho(r_ti(q)^2)    data terms t with N_t correspondences
//        + 1/2 w_prior sum_{j not root} (q_j - mu_j)^2  prior (mu = 0 or a given mean)
//        + 1/2 w_temporal |q (-) q_ref|^2               temporal term, with a reference
//        + 1/2 w_anchor / N_a sum_a (n_a . p_a(q) - d_a)^2  anchors (PointAnchor), if any
//        + 1/2 w_motion / W sum_i w_i rho_m((n_i . p_i(q) - d_i)^2)  image motion, if any
//
// with rho Cauchy's loss at robust_scale (metres), so that data weights act on mean squared
// residuals in m^2 and do not change with the sampling strides. The prior and temporal terms
// cover the dofs being solved (not the fixed ones). The data residuals, all in metres:
//   model to hull   sampled model vertices p_v, paired by rays along the vertex normal (both
//                   directions, nearest hit) with the hull, else the hull's closest point h:
//                   r = n_h . (p_v(q) - h), n_h the hull's face normal (point to plane).
//   hull to model   sampled hull vertices h, paired with the posed model's closest point c on
//                   triangle f: r = n_f . (p_v(q) - h), v the vertex of f nearest to c (at the
//                   pose of the pass, n_f . p_v = n_f . c: the point-to-plane distance of h).
//   silhouette      the ray (o, d) through each mask boundary pixel, paired with the visible
//                   contour vertex of the model (normal nearly perpendicular to its viewing ray)
//                   nearest to it in the image: r = m . (p_v(q) - o), m the vertex normal made
//                   perpendicular to d. |r| is the vertex's distance from the ray across the
//                   contour; the vertex may slide along the contour and the ray.
//   image motion    surface points p_i (a face of the model and barycentrics) held to planes
//                   n_i . p = d_i, the linearised brightness-constancy equations of pixel samples
//                   (recon/track/image_motion.h), with relative weights w_i (W = sum_i w_i) and
//                   Cauchy's loss rho_m at image_motion_robust_scale. Unlike the correspondences
//                   above they are given, and fixed for the whole call.
// Correspondences whose normals disagree by more than max_normal_angle, or which are further than
// max_correspondence_distance, are dropped. Joint limits are bounds of the solver; `fixed_dofs`
// are held at q0. Vertex Jacobians are those of linear blend skinning (SkinnedVertexJacobian);
// for dual-quaternion models they approximate the exact ones.
//
// Root rotation: the pose vector stores the root's three angles about its axes (skeleton.h).
// When the root is a free joint with three orthonormal axes and unbounded angles, each pass
// solves for a rotation vector w (world frame, about the root joint) with R = exp(w) R0, and
// converts back to the angles nearest to the previous ones, so that refinement passes through
// the angles' singular configurations (gimbal lock) without trouble. Otherwise the angles are
// solved for directly. The temporal term compares root rotations by the angle of R R_ref^T.
//
// Cost: a pass is a few milliseconds of correspondence search (Embree ray casts and closest-point
// queries) plus Levenberg-Marquardt iterations of ~1 ms each for ~3,000 correspondences on a
// 48-dof skeleton (tests/recon/pose_refine_test.cc prints the measured times).
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "model/body_model.h"
#include "model/geometry.h"
#include "model/status.h"
#include "recon/camera/camera.h"
#include "recon/raycast/ray_caster.h"

namespace mocap {

// The silhouette boundary of one view: pixels where the subject's outline passes.
struct SilhouetteRays {
  Camera camera;
  std::vector<Eigen::Vector2d> boundary_pixels;  // pixel coordinates (centres at integers)
};

// Boundary pixels of a mask (nonzero = foreground; any single-channel depth): foreground pixels
// with a background 4-neighbour inside the image, every `stride`-th of them in row-major order
// (stride < 1 counts as 1). The image border is not a boundary: a subject cut by the border has
// no outline there.
std::vector<Eigen::Vector2d> MaskBoundaryPixels(const cv::Mat& mask, int stride);

// A model vertex held to a plane: the residual n . p_v(q) - offset (metres), in plain least
// squares (no robust loss). Three anchors with orthogonal normals hold a vertex to a point; one
// holds it to a plane (a foot on the floor: n^T p = d, Yamamoto's survey §4.2).
struct PointAnchor {
  int vertex = -1;                                    // model vertex index
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // unit
  double offset = 0;                                  // n . (a point of the plane), metres
};

// A point of the model's surface held to a plane: the residual n . p(q) - offset (metres), with
// p(q) = sum_k barycentric_k p_{F(face, k)}(q) the barycentric combination of three skinned
// vertices of the rest mesh's face. The image-motion term's constraints (a pixel's linearised
// brightness constancy: recon/track/image_motion.h), in a robust loss.
struct SurfaceConstraint {
  int face = -1;  // face index of the model's rest mesh
  // Weights of the face's three vertices, in F's order, summing to 1.
  Eigen::Vector3d barycentric = Eigen::Vector3d::Constant(1.0 / 3.0);
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // unit
  double offset = 0;                                  // n . (a point of the plane), metres
  double weight = 1;                                  // relative weight in the term, > 0
};

struct PoseFitData;

// What of a frame's data no pose changes: the hull's face and vertex normals, and per view the
// camera centre and the unit directions of the rays through the boundary pixels. Refine finds
// them at each call unless the data carry them (PoseFitData::geometry); a caller that refines
// one frame several times (the pose search's hypotheses, tracking's solves) prepares them once.
struct FitGeometry {
  const TriMesh* hull = nullptr;                     // the hull they were found for
  Points3 hull_face_normals;                         // #F by 3
  Points3 hull_vertex_normals;                       // #V by 3
  std::vector<Vec3> centres;                         // per view
  std::vector<std::vector<Eigen::Vector2d>> pixels;  // per view: the boundary pixels
  std::vector<std::vector<Vec3>> directions;         // per view, per boundary pixel
  // OK when prepared from data's hull and silhouettes (the same hull with as many faces and
  // vertices, as many views with the same camera centres and the same boundary pixels); else an
  // error saying what differs.
  Status Matches(const PoseFitData& data) const;
};

// One frame's data. Pointers are borrowed and must outlive the call.
struct PoseFitData {
  const TriMesh* hull = nullptr;            // the frame's visual hull (may be null)
  const RayCaster* hull_caster = nullptr;   // Embree scene of *hull (built by caller, reused)
  std::vector<SilhouetteRays> silhouettes;  // may be empty
  const Eigen::VectorXd* temporal_reference = nullptr;  // e.g. the predicted pose (tracking)
  const Eigen::VectorXd* prior_mean = nullptr;          // mean of the prior; null: the rest pose
  std::vector<PointAnchor> anchors;  // environment constraints, e.g. feet on the floor
  // Image-motion constraints (may be empty), fixed for the call: Refine does not re-find them
  // per pass.
  std::vector<SurfaceConstraint> image_motion;
  // Optional: PrepareFitGeometry(*this), shared by the calls that refine against this frame.
  std::shared_ptr<const FitGeometry> geometry;
};

// The geometry of data's hull and silhouettes (see FitGeometry).
std::shared_ptr<const FitGeometry> PrepareFitGeometry(const PoseFitData& data);

struct PoseRefineOptions {
  int outer_iterations = 6;           // correspondence passes, >= 1; default 6
  int solver_iterations = 15;         // Levenberg-Marquardt iterations per pass, >= 1; default 15
  double model_to_hull_weight = 1.0;  // weight of the model-to-hull term (per m^2), default 1
  double hull_to_model_weight = 1.0;  // weight of the hull-to-model term (per m^2), default 1
  double silhouette_weight = 1.0;     // weight of the silhouette term (per m^2), default 1
  double anchor_weight = 1.0;         // weight of the anchor term (per m^2), default 1
  // Weight of the image-motion term (per m^2, on the weighted mean squared residual), used only
  // when the data carry image-motion constraints; default 1.
  double image_motion_weight = 1.0;
  // Cauchy loss scale of the image-motion term (m); 0 = plain least squares; default 0.004.
  double image_motion_robust_scale = 0.004;
  // Weight of the prior on the non-root dofs (per rad^2), default 1e-5: a 0.3 rad deviation
  // costs as much as a 1 mm mean residual over a whole data term.
  double prior_weight = 1e-5;
  // Weight of the temporal term (per m^2 and rad^2), used only with a temporal reference;
  // default 1e-4.
  double temporal_weight = 1e-4;
  double robust_scale = 0.02;  // Cauchy loss scale (m); 0 = plain least squares; default 0.02
  double max_correspondence_distance = 0.15;  // pairs further apart are dropped (m), default 0.15
  double max_normal_angle = 1.05;  // pairs with normals further apart are dropped (rad), ~60 deg
  // A model vertex is on the contour of a view when |cos| of the angle between its normal and its
  // viewing ray is below this, in (0, 1]; default 0.3.
  double contour_cosine = 0.3;
  int model_vertex_stride = 4;  // every n-th model vertex in the model-to-hull term, default 4
  // Every n-th hull vertex in the hull-to-model term, default 32 (a 1 cm hull of an adult has
  // ~80k vertices: ~2,500 samples).
  int hull_vertex_stride = 32;
  // Stop when no joint moved more than this in a pass (m), default 5e-4.
  double convergence_tolerance = 5e-4;
  // Find the correspondences once more at the result, so that its residuals (final_residuals,
  // final_cost and the rms figures) are measured as at any pose; default true. False spares that
  // search (one of outer_iterations + 1) for callers that only need the pose: the figures are
  // then those of the last pass's correspondences at the result. The pose is the same either way.
  bool final_search = true;
  // A projected line search along each Levenberg-Marquardt step (Ceres' default with bounds),
  // default true. It evaluates every residual and its Jacobian once more per iteration, mostly
  // at the point the step's cost is evaluated at anyway, and a step it shortens is rare: false
  // makes each iteration about a third cheaper, for callers that start near the solution
  // (tracking) and run many solves.
  bool line_search = true;
  // Per dof: true = held at its initial value. Empty (default) = none; else one per dof.
  std::vector<bool> fixed_dofs;
  // Threads of the correspondence searches, 0 = all cores, default 0. The solver itself runs on
  // the calling thread (its evaluations are too short to share). 1 spawns no threads: the
  // choice for callers that refine several frames in parallel, or on a loaded machine.
  int threads = 0;

  // Counts >= 1, weights finite and >= 0, distances > 0 (robust_scale >= 0), angles in
  // (0, pi], contour_cosine in (0, 1], threads >= 0.
  Status Validate() const;
};

// The data terms' residuals at one pose, with correspondences found at that pose.
struct PoseFitResiduals {
  double cost = 0;               // E(q), as above
  double model_to_hull_rms = 0;  // point-to-plane residuals (m); 0 without pairs
  double hull_to_model_rms = 0;  // point-to-plane residuals (m); 0 without pairs
  double silhouette_rms = 0;     // distances of contour vertices from the rays (m)
  double anchor_rms = 0;         // anchored vertices' distances from their planes (m)
  int model_to_hull_pairs = 0;   // correspondences found for each term
  int hull_to_model_pairs = 0;
  int silhouette_pairs = 0;
  int anchors = 0;
  double image_motion_rms = 0;  // image-motion constraints' plane distances (m), unweighted
  int image_motion_pairs = 0;   // image-motion constraints used (0 when the weight is 0)
};

// One data term's residual vector as the solver evaluates it (weights and robust loss applied:
// 1/2 |residuals|^2 is the term's cost), and its Jacobian with respect to the solver's variables.
struct TermLinearisation {
  Eigen::VectorXd residuals;  // #constraints
  // #constraints by #dofs: column d is d residuals / d q_d, zero for dofs held fixed; except,
  // when root_rotation_vector, the root's three rotation columns, which are the derivatives with
  // respect to a rotation vector w (world frame, about the root joint) with R = exp(w) R(q) at
  // w = 0: the variables the solver uses for the root's rotation.
  Eigen::MatrixXd jacobian;
  bool root_rotation_vector = false;
};

struct PoseRefineResult {
  Eigen::VectorXd q;             // the refined pose (skeleton layout), within the joint limits
  double initial_cost = 0;       // E at q0 (clamped into the limits), correspondences found there
  double final_cost = 0;         // E at q, correspondences found at q (see final_search)
  double model_to_hull_rms = 0;  // at q (m)
  double hull_to_model_rms = 0;  // at q (m)
  double silhouette_rms = 0;     // at q: distances of contour vertices from the rays (m)
  PoseFitResiduals initial_residuals;  // every term at q0
  PoseFitResiduals final_residuals;    // every term at q
  int iterations = 0;                  // correspondence passes run
  int solver_iterations = 0;           // Levenberg-Marquardt iterations, summed over the passes
  bool converged = false;              // a pass moved no joint by more than convergence_tolerance
  double seconds = 0;                  // wall-clock time of the call
  double correspondence_seconds = 0;   // of which finding correspondences
  int correspondence_searches = 0;     // correspondence searches made (passes, plus the final one)
  double solver_seconds = 0;           // of which solving (Ceres)
};

// Refines poses of one body model; keeps the Embree scene of the posed model between calls
// (refit, not rebuilt), for callers that refine many frames. Not thread-safe: one refiner per
// thread (they may share the data, which they only read).
class PoseRefiner {
 public:
  // Copies the model; fails if it does not validate.
  static Result<std::unique_ptr<PoseRefiner>> Create(const BodyModel& model);
  ~PoseRefiner();
  PoseRefiner(const PoseRefiner&) = delete;
  PoseRefiner& operator=(const PoseRefiner&) = delete;

  const BodyModel& model() const;

  // Refines q0 (size model().skeleton.num_dofs()). Errors name the input at fault: the pose's
  // size or values, the hull without its caster, a camera, an option.
  Result<PoseRefineResult> Refine(const Eigen::VectorXd& q0, const PoseFitData& data,
                                  const PoseRefineOptions& options);

  // The cost and residuals at q, as Refine measures them (for comparing candidate poses).
  Result<PoseFitResiduals> Evaluate(const Eigen::VectorXd& q, const PoseFitData& data,
                                    const PoseRefineOptions& options);

  // The image-motion term linearised at q (not clamped), with the residuals and analytic
  // Jacobians Refine uses: for checking derivatives and for diagnostics. Empty (0 rows) when the
  // data have no image-motion constraints or their weight is 0.
  Result<TermLinearisation> LineariseImageMotion(const Eigen::VectorXd& q, const PoseFitData& data,
                                                 const PoseRefineOptions& options);

 private:
  struct Impl;
  explicit PoseRefiner(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// One-off refinement: PoseRefiner::Create(model) then Refine.
Result<PoseRefineResult> RefinePose(const BodyModel& model, const Eigen::VectorXd& q0,
                                    const PoseFitData& data, const PoseRefineOptions& options);

}  // namespace mocap
