#include "recon/hull/visual_hull.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>

#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "model/mesh_cgal.h"
#include "recon/camera/rig.h"
#include "recon/hull/hull_stage.h"
#include "recon/raycast/ray_caster.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

// The voxel size of these tests: 1 cm. At 512 x 512 with the default field of view (focal
// 215 px) a pixel covers about 1.4 cm at the rig's 3 m radius, so the images, not the lattice,
// limit the accuracy, while the hull and the dense reference carving of the 2 m x 2 m x 2.2 m
// volume (8.8 million points) still run in a few seconds on two cores. The requirements' own
// scale, 5 mm cells on 1024 x 1024 masks, has a test of its own (AtFiveMillimetresOnFullSizeMasks);
// its speed is measured in tools/benchmarks/hull_benchmark.cc.
constexpr double kVoxel = 0.01;

// 8 cameras of `size` x `size` (default 512) around the template body, posed mid-stride with
// the arms raised.
struct Scene {
  std::vector<Camera> cameras;
  TriMesh truth;  // the posed body
  std::vector<cv::Mat> masks;
};

const Scene& GetScene(int size = 512) {
  static std::map<int, const Scene*> scenes;
  auto& scene = scenes[size];
  if (scene != nullptr) return *scene;
  scene = [size] {
    auto* s = new Scene;
    auto body = MakeTemplateBody();
    if (!body.ok()) {
      ADD_FAILURE() << body.status().ToString();
      return s;
    }
    RingRigOptions ro;
    ro.width = ro.height = size;
    ro.focal_length_px = 430.0 * size / 1024;  // the default field of view
    s->cameras = MakeRingRig(ro);
    ProceduralMotionOptions po;
    po.num_frames = 40;
    po.circle_radius = 0.3;  // stays well inside the 2 m x 2 m test volume
    auto poses = MakeProceduralMotion(body->skeleton, po);
    if (!poses.ok()) {
      ADD_FAILURE() << poses.status().ToString();
      return s;
    }
    s->truth = body->rest_mesh;
    s->truth.V = body->PosedVertices((*poses)[35]);  // arms near the top of the gesture
    auto renderer =
        SceneRenderer::Create(s->cameras, body->rest_mesh, body->part_labels, RenderOptions());
    if (!renderer.ok()) {
      ADD_FAILURE() << renderer.status().ToString();
      return s;
    }
    std::vector<RenderedView> views;
    const Status st = (*renderer)->Render(s->truth.V, 1.0, &views);
    if (!st.ok()) ADD_FAILURE() << st.ToString();
    for (const RenderedView& v : views) s->masks.push_back(v.mask);
    return s;
  }();
  return *scene;
}

VisualHullOptions TestOptions(double voxel = kVoxel) {
  VisualHullOptions o;
  o.working_volume = Eigen::AlignedBox3d(Vec3(-1, -1, 0), Vec3(1, 1, 2.2));
  o.voxel_size = voxel;
  o.top_block_cells = 16;
  return o;
}

// Inside test by ray parity: hits along a fixed oblique ray, counted one surface at a time.
bool InsideByParity(const RayCaster& rc, const Vec3& p) {
  Ray ray;
  ray.origin = p.cast<float>();
  ray.direction = Eigen::Vector3f(0.31f, 0.47f, 0.83f).normalized();
  int hits = 0;
  for (int guard = 0; guard < 1000; ++guard) {
    const RayHit h = rc.Intersect1(ray);
    if (!h.hit()) break;
    ++hits;
    ray.tnear = h.t + 1e-5f;
  }
  return hits % 2 == 1;
}

// Share of the truth's vertices inside the hull or within one cell of its surface.
double ContainedFraction(const TriMesh& hull, const TriMesh& truth, double cell = kVoxel) {
  auto rc = RayCaster::Create(hull);
  if (!rc.ok()) {
    ADD_FAILURE() << rc.status().ToString();
    return 0;
  }
  int inside = 0;
  for (int i = 0; i < truth.num_vertices(); ++i) {
    const Vec3 p = truth.V.row(i).transpose();
    if ((*rc)->Closest(p, cell).face >= 0 || InsideByParity(**rc, p)) ++inside;
  }
  return static_cast<double>(inside) / truth.num_vertices();
}

// Intersection over union of the hull's rendered silhouette with each reference mask.
std::vector<double> ReprojectionIoU(const TriMesh& hull, const std::vector<Camera>& cameras,
                                    const std::vector<cv::Mat>& reference) {
  auto renderer = SceneRenderer::Create(cameras, hull, {}, RenderOptions());
  if (!renderer.ok()) {
    ADD_FAILURE() << renderer.status().ToString();
    return {};
  }
  std::vector<RenderedView> views;
  const Status st = (*renderer)->Render(hull.V, 1.0, &views);
  if (!st.ok()) ADD_FAILURE() << st.ToString();
  std::vector<double> iou;
  for (size_t c = 0; c < views.size(); ++c) {
    const cv::Mat a = views[c].mask > 0, b = reference[c] > 0;
    const double inter = cv::countNonZero(a & b), uni = cv::countNonZero(a | b);
    iou.push_back(uni > 0 ? inter / uni : 0);
  }
  return iou;
}

// The masks with camera 0's lower 40% of the figure (the legs) erased.
std::vector<cv::Mat> WithLegsErased(const std::vector<cv::Mat>& masks) {
  std::vector<cv::Mat> corrupted = masks;
  corrupted[0] = masks[0].clone();
  const cv::Rect box = cv::boundingRect(corrupted[0]);
  const int cut = box.y + static_cast<int>(0.6 * box.height);
  corrupted[0](cv::Rect(0, cut, corrupted[0].cols, corrupted[0].rows - cut)).setTo(0);
  return corrupted;
}

void ExpectCleanSurface(const TriMesh& mesh) {
  ASSERT_GT(mesh.num_faces(), 0);
  EXPECT_TRUE(IsClosed(mesh));
  EXPECT_TRUE(IsTwoManifold(mesh));
  EXPECT_TRUE(IsOutwardOriented(mesh));
}

TEST(VisualHull, ContainsTheTruthAndReprojectsOntoTheMasks) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  auto hull = ComputeVisualHull(s.cameras, s.masks, TestOptions());
  ASSERT_TRUE(hull.ok()) << hull.status().ToString();
  ExpectCleanSurface(hull->mesh);
  // The hull of 8 views is a loose outer bound of the body: more volume, never much less.
  const double truth_volume = SignedVolume(s.truth);
  EXPECT_GT(hull->volume, truth_volume);
  EXPECT_LT(hull->volume, 2.0 * truth_volume);
  EXPECT_NEAR(hull->area, SurfaceArea(hull->mesh), 1e-12);
  // Requirement: >= 99.5% of the truth inside (the lattice may shave up to a cell off the hull).
  const double contained = ContainedFraction(hull->mesh, s.truth);
  EXPECT_GE(contained, 0.995);
  // Requirement: the hull's silhouettes agree with the masks, IoU >= 0.98 in every view.
  const std::vector<double> iou = ReprojectionIoU(hull->mesh, s.cameras, s.masks);
  ASSERT_EQ(iou.size(), 8u);
  for (size_t c = 0; c < iou.size(); ++c) EXPECT_GE(iou[c], 0.98) << "camera " << c;
  // Work grows with the surface: far fewer tests than lattice points.
  int64_t tested = 0;
  for (int64_t n : hull->cells_tested) tested += n;
  const int64_t points = static_cast<int64_t>(hull->dims[0]) * hull->dims[1] * hull->dims[2];
  EXPECT_LT(tested, points / 10);
  RecordProperty("contained", std::to_string(contained));
  std::printf(
      "hull at %.3f m: contained %.4f, IoU min %.4f, volume %.4f m^3 (truth %.4f), "
      "%lld occupied, %lld tests for %lld points, carve %.1f ms, total %.1f ms\n",
      kVoxel, contained, *std::min_element(iou.begin(), iou.end()), hull->volume, truth_volume,
      static_cast<long long>(hull->occupied_cells), static_cast<long long>(tested),
      static_cast<long long>(points), 1e3 * hull->timings.carve, 1e3 * hull->timings.total);
}

// The requirements at their own scale: 5 mm cells and 8 views of 1024 x 1024. The strict hull
// holds the truth and reprojects onto the masks; with camera 0's legs erased and k = 1, the same
// figures hold within 1% (absolute), the dropped view's IoU aside (see the test below).
TEST(VisualHull, AtFiveMillimetresOnFullSizeMasks) {
  constexpr double kFine = 0.005;
  const Scene& s = GetScene(1024);
  ASSERT_EQ(s.masks.size(), 8u);
  ASSERT_EQ(s.masks[0].cols, 1024);
  const VisualHullOptions o = TestOptions(kFine);
  auto clean = ComputeVisualHull(s.cameras, s.masks, o);
  ASSERT_TRUE(clean.ok()) << clean.status().ToString();
  ExpectCleanSurface(clean->mesh);
  const double clean_contained = ContainedFraction(clean->mesh, s.truth, kFine);
  EXPECT_GE(clean_contained, 0.995);
  const std::vector<double> clean_iou = ReprojectionIoU(clean->mesh, s.cameras, s.masks);
  ASSERT_EQ(clean_iou.size(), 8u);
  for (size_t c = 0; c < clean_iou.size(); ++c) EXPECT_GE(clean_iou[c], 0.98) << "camera " << c;

  const std::vector<cv::Mat> corrupted = WithLegsErased(s.masks);
  ASSERT_GT(cv::boundingRect(corrupted[0]).height, 100);
  VisualHullOptions tolerant_options = o;
  tolerant_options.tolerance = 1;
  auto tolerant = ComputeVisualHull(s.cameras, corrupted, tolerant_options);
  ASSERT_TRUE(tolerant.ok()) << tolerant.status().ToString();
  ExpectCleanSurface(tolerant->mesh);
  EXPECT_EQ(tolerant->rejected_views, std::vector<int>{0});
  const double contained = ContainedFraction(tolerant->mesh, s.truth, kFine);
  EXPECT_GE(contained, clean_contained - 0.01);
  const std::vector<double> iou = ReprojectionIoU(tolerant->mesh, s.cameras, s.masks);
  ASSERT_EQ(iou.size(), 8u);
  for (size_t c = 1; c < iou.size(); ++c) {
    EXPECT_GE(iou[c], clean_iou[c] - 0.01) << "camera " << c;
  }
  std::printf(
      "hull at %.3f m, 1024 px: contained %.4f, IoU min %.4f, %d faces, %.1f ms; k = 1 with "
      "camera 0 corrupted: contained %.4f, IoU min over kept %.4f\n",
      kFine, clean_contained, *std::min_element(clean_iou.begin(), clean_iou.end()),
      clean->mesh.num_faces(), 1e3 * clean->timings.total, contained,
      *std::min_element(iou.begin() + 1, iou.end()));
}

TEST(VisualHull, HierarchyOccupiesExactlyTheDenseCarving) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  for (int tolerance : {0, 1}) {
    VisualHullOptions o = TestOptions();
    o.tolerance = tolerance;
    o.reject_outlier_views = false;    // plain voting, as DenseCarve does
    o.surface.target_edge_length = 0;  // only the carving matters here
    auto hull = ComputeVisualHull(s.cameras, s.masks, o);
    auto dense = DenseCarve(s.cameras, s.masks, o);
    ASSERT_TRUE(hull.ok()) << hull.status().ToString();
    ASSERT_TRUE(dense.ok()) << dense.status().ToString();
    EXPECT_EQ(hull->dims, dense->dims);
    // The footprint bounds are conservative, so both decide every lattice point alike.
    EXPECT_EQ(hull->occupied_cells, dense->occupied_cells) << "tolerance " << tolerance;
    EXPECT_GT(dense->occupied_cells, 10000);
    int64_t n = 0;
    for (uint8_t v : dense->occupied) n += v;
    EXPECT_EQ(n, dense->occupied_cells);
    // Deterministic whatever the threads do: a second run gives the same surface, bit for bit.
    auto again = ComputeVisualHull(s.cameras, s.masks, o);
    ASSERT_TRUE(again.ok());
    EXPECT_TRUE(again->mesh.V == hull->mesh.V);
    EXPECT_TRUE(again->mesh.F == hull->mesh.F);
  }
}

// A volume much larger than the rig's common view (the cameras stand on a 3 m circle): its
// outer parts are seen by few cameras or none, where min_views decides. 2.5 cm cells keep the
// dense reference (6 million points) fast.
VisualHullOptions WideOptions() {
  VisualHullOptions o;
  o.working_volume = Eigen::AlignedBox3d(Vec3(-3, -3, 0), Vec3(3, 3, 2.6));
  o.voxel_size = 0.025;
  o.top_block_cells = 16;
  o.reject_outlier_views = false;    // plain voting, as DenseCarve does
  o.surface.target_edge_length = 0;  // only the carving matters here
  o.surface.keep_most_agreed = false;
  o.surface.min_component_volume_fraction = 0;
  return o;
}

TEST(VisualHull, HierarchyOccupiesExactlyTheDenseCarvingWithMinViews) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  // The subject's masks, and masks that are all foreground (every point that some view sees is
  // inside it), where the requirement alone shapes the hull and the image borders decide.
  std::vector<cv::Mat> full;
  for (const cv::Mat& m : s.masks) full.push_back(cv::Mat(m.size(), CV_8UC1, cv::Scalar(255)));
  std::vector<int64_t> occupied;
  const std::vector<cv::Mat>* const mask_sets[] = {&s.masks, &full};
  for (const std::vector<cv::Mat>* masks : mask_sets) {
    for (int min_views : {0, 6, 8}) {
      for (int tolerance : {0, 1}) {
        VisualHullOptions o = WideOptions();
        if (masks == &full) o.voxel_size = 0.05;  // most of the volume is occupied: coarser
        o.min_views = min_views;
        o.tolerance = tolerance;
        auto hull = ComputeVisualHull(s.cameras, *masks, o);
        auto dense = DenseCarve(s.cameras, *masks, o);
        ASSERT_TRUE(hull.ok()) << hull.status().ToString();
        ASSERT_TRUE(dense.ok()) << dense.status().ToString();
        // The unseen and seen bounds of the blocks are conservative too: the same decision at
        // every lattice point, so the same count (and the same components, which cover them all).
        EXPECT_EQ(hull->occupied_cells, dense->occupied_cells)
            << "min_views " << min_views << " tolerance " << tolerance;
        int64_t in_components = 0;
        for (const HullComponent& c : hull->components) in_components += c.cells;
        EXPECT_EQ(in_components, hull->occupied_cells);
        occupied.push_back(dense->occupied_cells);
      }
    }
  }
  // On the subject's masks every point that few views see is carved by one of them anyway
  // (4909 points either way). On full masks the requirement alone decides: every point of the
  // volume without it, then fewer and fewer with 6 and 8 views.
  EXPECT_GT(occupied[0], 1000);
  EXPECT_EQ(occupied[6], 120LL * 120 * 52);
  EXPECT_LT(occupied[8], occupied[6]);
  EXPECT_LT(occupied[10], occupied[8]);
  EXPECT_GT(occupied[10], 10000);
}

// Draws the silhouette of a sphere (centre, radius in metres) into a mask: the convex hull of
// the projections of points on it.
void DrawSphere(const Camera& cam, const Vec3& centre, double radius, cv::Mat* mask) {
  std::vector<cv::Point> pts;
  for (int a = 0; a < 24; ++a) {
    for (int b = 0; b <= 12; ++b) {
      const double th = 2 * M_PI * a / 24, ph = M_PI * b / 12;
      const Vec3 p = centre + radius * Vec3(std::sin(ph) * std::cos(th),
                                            std::sin(ph) * std::sin(th), std::cos(ph));
      Eigen::Vector2d px;
      if (cam.Project(p, &px)) pts.emplace_back(std::lround(px.x()), std::lround(px.y()));
    }
  }
  std::vector<cv::Point> hull;
  cv::convexHull(pts, hull);
  cv::fillConvexPoly(*mask, hull, cv::Scalar(255));
}

TEST(VisualHull, KeepsTheComponentThatTheMostViewsAgreeOn) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  // A ghost: a ball in a corner of the volume, away from the subject, on the masks of 6 of the
  // 8 cameras. With tolerance 2 it survives the carving, but only 6 views agree with it.
  const Vec3 ball(0.75, 0.75, 1.9);
  std::vector<cv::Mat> masks = s.masks;
  for (int c = 2; c < 8; ++c) {
    masks[c] = s.masks[c].clone();
    DrawSphere(s.cameras[c], ball, 0.1, &masks[c]);
  }
  VisualHullOptions o = TestOptions();
  o.tolerance = 2;
  o.reject_outlier_views = false;
  o.surface.min_component_volume_fraction = 0.01;  // the ball holds 4% of the body's volume
  auto hull = ComputeVisualHull(s.cameras, masks, o);
  ASSERT_TRUE(hull.ok()) << hull.status().ToString();
  // Closed and 2-manifold; not checked for outward orientation, since a tolerant hull may hold
  // a cavity (points that more than `tolerance` views carve, enclosed by points that fewer do),
  // whose surface rightly faces inwards.
  ASSERT_GT(hull->mesh.num_faces(), 0);
  EXPECT_TRUE(IsClosed(hull->mesh));
  EXPECT_TRUE(IsTwoManifold(hull->mesh));
  const HullComponent* ghost = nullptr;
  const HullComponent* body = nullptr;
  for (const HullComponent& c : hull->components) {
    if (c.box.contains(ball)) ghost = &c;
    if (c.box.contains(Vec3(s.truth.V.colwise().mean().transpose()))) body = &c;
  }
  ASSERT_NE(ghost, nullptr);
  ASSERT_NE(body, nullptr);
  EXPECT_EQ(ghost->views_agreeing, 6);
  EXPECT_FALSE(ghost->kept);
  EXPECT_EQ(body->views_agreeing, 8);
  EXPECT_TRUE(body->kept);
  // The ball's hull is its 6 cones (from 4 to 5 times the ball's 4.2 L at this rig).
  EXPECT_GT(ghost->volume, 4.0 / 3.0 * M_PI * 0.1 * 0.1 * 0.1);
  // No vertex of the surface is near the ball; its volume alone (above 1% of the body's) would
  // have kept it.
  auto near_ball = [&](const TriMesh& mesh) {
    int n = 0;
    for (int i = 0; i < mesh.num_vertices(); ++i) {
      n += ghost->box.contains(Vec3(mesh.V.row(i).transpose())) ? 1 : 0;
    }
    return n;
  };
  EXPECT_EQ(near_ball(hull->mesh), 0);
  o.surface.keep_most_agreed = false;
  auto both = ComputeVisualHull(s.cameras, masks, o);
  ASSERT_TRUE(both.ok()) << both.status().ToString();
  EXPECT_GT(near_ball(both->mesh), 100);
}

TEST(VisualHull, SharedFieldOfViewHoldsTheSubjectAndGrowsWithFewerViews) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.cameras.size(), 8u);
  auto all = SharedFieldOfView(s.cameras, 8);
  auto same = SharedFieldOfView(s.cameras, 0);
  auto some = SharedFieldOfView(s.cameras, 4);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_TRUE(same.ok() && some.ok());
  EXPECT_TRUE(all->isApprox(*same));
  EXPECT_EQ(all->min().z(), 0.0);
  EXPECT_EQ(all->max().z(), kSharedFieldTop);
  EXPECT_TRUE(some->contains(*all));
  EXPECT_GT(some->sizes().x(), all->sizes().x() + 0.1);
  // The floor's centre column is seen by all: the ring's centre.
  for (const Camera& c : s.cameras) {
    for (double z : {0.0, 1.0, 2.2}) {
      Eigen::Vector2d px;
      EXPECT_TRUE(c.Project(Vec3(0, 0, z), &px) && c.InImage(px)) << c.name;
    }
  }
  // It holds the subject (soles a few millimetres into the floor).
  const Eigen::AlignedBox3d slack(all->min() - Vec3::Constant(0.01), all->max());
  for (int i = 0; i < s.truth.num_vertices(); ++i) {
    ASSERT_TRUE(slack.contains(Vec3(s.truth.V.row(i).transpose()))) << "vertex " << i;
  }
  // The stage's choice for this ring: all 8 views, as the strict intersection always did.
  auto chosen = ChooseMinViews(s.cameras);
  ASSERT_TRUE(chosen.ok()) << chosen.status().ToString();
  EXPECT_EQ(*chosen, 8);
  std::printf("shared field of 8 views: %.2f x %.2f m, of 4: %.2f x %.2f m\n", all->sizes().x(),
              all->sizes().y(), some->sizes().x(), some->sizes().y());
  EXPECT_FALSE(SharedFieldOfView(s.cameras, 9).ok());
  EXPECT_FALSE(SharedFieldOfView({}, 1).ok());
}

TEST(VisualHull, ToleranceOneSurvivesAViewWithAnErasedLimb) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  const VisualHullOptions clean_options = TestOptions();
  auto clean = ComputeVisualHull(s.cameras, s.masks, clean_options);
  ASSERT_TRUE(clean.ok()) << clean.status().ToString();
  const double clean_contained = ContainedFraction(clean->mesh, s.truth);
  const std::vector<double> clean_iou = ReprojectionIoU(clean->mesh, s.cameras, s.masks);

  const std::vector<cv::Mat> corrupted = WithLegsErased(s.masks);
  ASSERT_GT(cv::boundingRect(corrupted[0]).height, 30);

  // The strict intersection loses the legs: the corruption is real.
  auto strict = ComputeVisualHull(s.cameras, corrupted, clean_options);
  ASSERT_TRUE(strict.ok()) << strict.status().ToString();
  EXPECT_LT(ContainedFraction(strict->mesh, s.truth), 0.9);

  VisualHullOptions tolerant_options = clean_options;
  tolerant_options.tolerance = 1;
  auto tolerant = ComputeVisualHull(s.cameras, corrupted, tolerant_options);
  ASSERT_TRUE(tolerant.ok()) << tolerant.status().ToString();
  ExpectCleanSurface(tolerant->mesh);
  EXPECT_EQ(tolerant->rejected_views, std::vector<int>{0});
  // Requirement: the clean figures hold within 1% (absolute) with k = 1, against the true masks,
  // in the 7 views kept. The dropped view is left out of the IoU: there the hull is the
  // intersection of the other 7 cones, looser than its own silhouette by construction (0.94).
  const double contained = ContainedFraction(tolerant->mesh, s.truth);
  EXPECT_GE(contained, clean_contained - 0.01);
  EXPECT_GE(contained, 0.995 - 0.01);
  const std::vector<double> iou = ReprojectionIoU(tolerant->mesh, s.cameras, s.masks);
  ASSERT_EQ(iou.size(), 8u);
  for (size_t c = 1; c < iou.size(); ++c) {
    EXPECT_GE(iou[c], clean_iou[c] - 0.01) << "camera " << c;
    EXPECT_GE(iou[c], 0.98 - 0.01) << "camera " << c;
  }
  // Plain voting (no view dropped) keeps the truth too, but its hull is looser in every view.
  VisualHullOptions voting_options = tolerant_options;
  voting_options.reject_outlier_views = false;
  voting_options.surface.target_edge_length = 0;  // the raw surface is enough for these checks
  auto voting = ComputeVisualHull(s.cameras, corrupted, voting_options);
  ASSERT_TRUE(voting.ok()) << voting.status().ToString();
  EXPECT_TRUE(voting->rejected_views.empty());
  EXPECT_GE(ContainedFraction(voting->mesh, s.truth), 0.995 - 0.01);
  EXPECT_GT(voting->volume, tolerant->volume);
  // A clean capture loses no view to the rejection.
  VisualHullOptions raw_tolerant_options = tolerant_options;
  raw_tolerant_options.surface.target_edge_length = 0;
  auto clean_tolerant = ComputeVisualHull(s.cameras, s.masks, raw_tolerant_options);
  ASSERT_TRUE(clean_tolerant.ok()) << clean_tolerant.status().ToString();
  EXPECT_TRUE(clean_tolerant->rejected_views.empty());
  const std::vector<double> kept_iou(iou.begin() + 1, iou.end());
  std::printf(
      "k = 1 with camera 0 corrupted: contained %.4f (clean %.4f), IoU min over kept %.4f "
      "(clean %.4f)\n",
      contained, clean_contained, *std::min_element(kept_iou.begin(), kept_iou.end()),
      *std::min_element(clean_iou.begin(), clean_iou.end()));
}

// The fast evaluation (batched views, verdicts inherited from the parent block, the surface's
// missing corners filled layer by layer) against the reference that evaluates every point on its
// own: the same occupied points and bit for bit the same mesh. No tolerance: the results are
// deterministic computations of the same values in the same rounding, so any difference at all
// is a fault.
void ExpectSameAsReference(const std::vector<Camera>& cameras, const std::vector<cv::Mat>& masks,
                           VisualHullOptions o, const char* what) {
  SCOPED_TRACE(what);
  o.exhaustive_evaluation = true;
  auto reference = ComputeVisualHull(cameras, masks, o);
  ASSERT_TRUE(reference.ok()) << reference.status().ToString();
  o.exhaustive_evaluation = false;
  auto fast = ComputeVisualHull(cameras, masks, o);
  ASSERT_TRUE(fast.ok()) << fast.status().ToString();
  ASSERT_GT(reference->mesh.num_faces(), 0);
  EXPECT_EQ(fast->occupied_cells, reference->occupied_cells);
  EXPECT_EQ(fast->dims, reference->dims);
  EXPECT_EQ(fast->rejected_views, reference->rejected_views);
  ASSERT_EQ(fast->components.size(), reference->components.size());
  for (size_t c = 0; c < fast->components.size(); ++c) {
    EXPECT_EQ(fast->components[c].cells, reference->components[c].cells);
    EXPECT_EQ(fast->components[c].views_agreeing, reference->components[c].views_agreeing);
    EXPECT_EQ(fast->components[c].kept, reference->components[c].kept);
  }
  ASSERT_EQ(fast->mesh.num_vertices(), reference->mesh.num_vertices());
  ASSERT_EQ(fast->mesh.num_faces(), reference->mesh.num_faces());
  // Exact comparison of the coordinates (== on doubles) and of the faces' indices.
  EXPECT_TRUE((fast->mesh.V.array() == reference->mesh.V.array()).all());
  EXPECT_TRUE((fast->mesh.F.array() == reference->mesh.F.array()).all());
  EXPECT_EQ(fast->volume, reference->volume);
}

TEST(VisualHull, FastEvaluationGivesTheReferenceResult) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  ExpectSameAsReference(s.cameras, s.masks, TestOptions(), "strict, 16-cell blocks");

  VisualHullOptions small_blocks = TestOptions();
  small_blocks.top_block_cells = 4;
  small_blocks.voxel_size = 0.013;  // the lattice ends inside the last blocks
  ExpectSameAsReference(s.cameras, s.masks, small_blocks, "strict, 4-cell blocks, 1.3 cm");

  VisualHullOptions voting = TestOptions();
  voting.tolerance = 1;
  voting.min_views = 6;
  voting.reject_outlier_views = false;
  ExpectSameAsReference(s.cameras, s.masks, voting, "tolerance 1, min_views 6");

  // A view with its legs erased: the tolerant carving drops it as an outlier and carves again.
  std::vector<cv::Mat> corrupted = s.masks;
  corrupted[0] = s.masks[0].clone();
  const cv::Rect box = cv::boundingRect(corrupted[0]);
  ASSERT_GT(box.height, 50);
  const int cut = box.y + static_cast<int>(0.6 * box.height);
  corrupted[0](cv::Rect(0, cut, corrupted[0].cols, corrupted[0].rows - cut)).setTo(0);
  VisualHullOptions outliers = TestOptions();
  outliers.tolerance = 1;
  ExpectSameAsReference(s.cameras, corrupted, outliers, "tolerance 1, an outlier view");

  // Distorted cameras take the general projection, not the lattice's affine terms.
  std::vector<Camera> distorted = s.cameras;
  for (size_t c = 0; c < distorted.size(); c += 2) distorted[c].dist(0) = 0.02;
  ExpectSameAsReference(distorted, s.masks, TestOptions(), "half of the views distorted");

  // Frame after frame on the same thread (the kept storage): a second call gives the same.
  ExpectSameAsReference(s.cameras, s.masks, TestOptions(), "strict, again");
}

// The signed distances the carving interpolates are the exact Euclidean distances that OpenCV's
// precise transform gives (within float rounding of the square root), on random masks of blobs
// and speckle at sizes with odd and single rows and columns, and on masks of one kind only
// (the distance there is the mask's diagonal plus one pixel).
TEST(VisualHull, SignedDistanceIsTheExactEuclideanDistance) {
  std::mt19937 rng(17);
  auto uniform = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
  int compared = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const cv::Size size(uniform(1, 160), uniform(1, 120));
    cv::Mat fg = cv::Mat::zeros(size, CV_8UC1);
    for (int b = uniform(0, 4); b > 0; --b) {
      cv::ellipse(fg, cv::Point(uniform(0, size.width), uniform(0, size.height)),
                  cv::Size(uniform(1, 40), uniform(1, 40)), uniform(0, 180), 0, 360, 255,
                  cv::FILLED);
    }
    for (int p = uniform(0, 30); p > 0; --p) {
      fg.at<uint8_t>(uniform(0, size.height - 1), uniform(0, size.width - 1)) ^= 255;
    }
    if (trial == 0) fg.setTo(255);
    if (trial == 1) fg.setTo(0);
    cv::Mat got;
    SignedDistanceOfMask(fg, &got);
    ASSERT_EQ(got.size(), size);
    ASSERT_EQ(got.type(), CV_32F);
    const int fg_count = cv::countNonZero(fg);
    const float none =
        static_cast<float>(std::sqrt(static_cast<double>(size.width) * size.width +
                                     static_cast<double>(size.height) * size.height) +
                           1);
    if (fg_count == 0 || fg_count == size.area()) {
      for (int y = 0; y < size.height; ++y) {
        for (int x = 0; x < size.width; ++x) {
          EXPECT_FLOAT_EQ(got.at<float>(y, x), fg_count == 0 ? none - 0.5f : 0.5f - none);
        }
      }
      continue;
    }
    cv::Mat to_fg, to_bg;
    cv::distanceTransform(fg == 0, to_fg, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
    cv::distanceTransform(fg, to_bg, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) {
        const bool f = fg.at<uint8_t>(y, x) != 0;
        const float want = f ? 0.5f - to_bg.at<float>(y, x) : to_fg.at<float>(y, x) - 0.5f;
        ASSERT_NEAR(got.at<float>(y, x), want, 1e-4f * std::max(1.0f, std::abs(want)))
            << "trial " << trial << " pixel " << x << ", " << y << " of " << size;
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 100000);
}

TEST(VisualHull, EmptyMasksGiveAnEmptyHull) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  std::vector<cv::Mat> empty;
  for (const cv::Mat& m : s.masks) empty.push_back(cv::Mat::zeros(m.size(), CV_8UC1));
  auto hull = ComputeVisualHull(s.cameras, empty, TestOptions());
  ASSERT_TRUE(hull.ok()) << hull.status().ToString();
  EXPECT_EQ(hull->occupied_cells, 0);
  EXPECT_EQ(hull->mesh.num_faces(), 0);
  // Everything is carved at the coarsest level.
  ASSERT_GE(hull->cells_tested.size(), 2u);
  EXPECT_EQ(hull->cells_tested[1], 0);
}

TEST(VisualHull, DefaultVolumeIsSeenByEveryCameraAndHoldsTheSubject) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.cameras.size(), 8u);
  auto box = CommonFieldOfView(s.cameras);
  ASSERT_TRUE(box.ok()) << box.status().ToString();
  EXPECT_NEAR(box->min().z(), 0.0, 1e-12);
  for (int corner = 0; corner < 8; ++corner) {
    const Vec3 p = box->corner(static_cast<Eigen::AlignedBox3d::CornerType>(corner));
    for (const Camera& c : s.cameras) {
      Eigen::Vector2d px;
      ASSERT_TRUE(c.Project(p, &px));
      EXPECT_TRUE(c.InImage(px)) << "corner " << corner << " camera " << c.name;
    }
  }
  // Maximal: 5% larger sideways, some corner leaves some image.
  const Vec3 centre = box->center();
  const Vec3 half = 0.5 * box->sizes();
  bool all_seen = true;
  for (int corner = 0; corner < 8; ++corner) {
    const Vec3 p(centre.x() + ((corner & 1) ? 1.05 : -1.05) * half.x(),
                 centre.y() + ((corner & 2) ? 1.05 : -1.05) * half.y(),
                 (corner & 4) ? box->max().z() : 0.0);
    for (const Camera& c : s.cameras) {
      Eigen::Vector2d px;
      all_seen = all_seen && c.Project(p, &px) && c.InImage(px);
    }
  }
  EXPECT_FALSE(all_seen);
  // The subject stands inside it (its soles may sink a few millimetres into the floor).
  const Eigen::AlignedBox3d slack(box->min() - Vec3::Constant(0.01), box->max());
  for (int i = 0; i < s.truth.num_vertices(); ++i) {
    ASSERT_TRUE(slack.contains(Vec3(s.truth.V.row(i).transpose()))) << "vertex " << i;
  }
}

TEST(VisualHull, RejectsBadInputsNamingThem) {
  const Scene& s = GetScene();
  ASSERT_EQ(s.masks.size(), 8u);
  std::vector<cv::Mat> masks = s.masks;
  masks[3] = cv::Mat::zeros(100, 100, CV_8UC1);
  auto r = ComputeVisualHull(s.cameras, masks, TestOptions());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera 03"), std::string::npos) << r.status().ToString();
  masks.pop_back();
  EXPECT_FALSE(ComputeVisualHull(s.cameras, masks, TestOptions()).ok());

  VisualHullOptions o = TestOptions();
  o.voxel_size = 0;
  EXPECT_FALSE(o.Validate().ok());
  o = TestOptions();
  o.tolerance = -1;
  EXPECT_FALSE(o.Validate().ok());
  o = TestOptions();
  o.min_views = -1;
  EXPECT_NE(o.Validate().message().find("min_views"), std::string::npos);
  o.min_views = 9;  // valid on its own, but more than the 8 cameras
  ASSERT_TRUE(o.Validate().ok());
  r = ComputeVisualHull(s.cameras, s.masks, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("min_views"), std::string::npos) << r.status().ToString();
  o = TestOptions();
  o.top_block_cells = 24;
  EXPECT_NE(o.Validate().message().find("top_block_cells"), std::string::npos);
  o = TestOptions();
  o.surface.min_component_volume_fraction = 2;
  EXPECT_NE(o.Validate().message().find("surface"), std::string::npos);
  EXPECT_TRUE(TestOptions().Validate().ok());
}

}  // namespace
}  // namespace mocap
