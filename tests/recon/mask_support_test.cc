#include "recon/hull/mask_support.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "recon/camera/rig.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/silhouette/silhouette.h"
#include "recon/synth/procedural_motion.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

// The surface points of a box on a 5 cm grid (a stand-in for a hull: only vertices matter).
TriMesh BoxPoints(const Vec3& lo, const Vec3& hi) {
  std::vector<Vec3> points;
  const double step = 0.05;
  for (double x = lo.x(); x <= hi.x() + 1e-9; x += step) {
    for (double y = lo.y(); y <= hi.y() + 1e-9; y += step) {
      for (double z = lo.z(); z <= hi.z() + 1e-9; z += step) {
        const bool surface = x - lo.x() < 1e-9 || hi.x() - x < step || y - lo.y() < 1e-9 ||
                             hi.y() - y < step || z - lo.z() < 1e-9 || hi.z() - z < step;
        if (surface) points.emplace_back(x, y, z);
      }
    }
  }
  TriMesh m;
  m.V.resize(static_cast<int>(points.size()), 3);
  for (size_t i = 0; i < points.size(); ++i) m.V.row(static_cast<int>(i)) = points[i].transpose();
  return m;
}

// The box's silhouette: the convex hull of its projected corners.
cv::Mat BoxMask(const Camera& cam, const Vec3& lo, const Vec3& hi) {
  std::vector<cv::Point> corners;
  for (int i = 0; i < 8; ++i) {
    const Vec3 p((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(), (i & 4) ? hi.z() : lo.z());
    Eigen::Vector2d px;
    EXPECT_TRUE(cam.Project(p, &px));
    corners.emplace_back(static_cast<int>(std::lround(px.x())),
                         static_cast<int>(std::lround(px.y())));
  }
  std::vector<cv::Point> hull;
  cv::convexHull(corners, hull);
  cv::Mat m = cv::Mat::zeros(cam.height, cam.width, CV_8UC1);
  cv::fillConvexPoly(m, hull, cv::Scalar(255));
  return m;
}

struct Scene {
  std::vector<Camera> cameras;
  Vec3 lo = Vec3(-0.2, -0.15, 0.2), hi = Vec3(0.2, 0.15, 1.6);
  TriMesh hull;
  std::vector<cv::Mat> body;  // the box's masks
};

Scene MakeScene() {
  Scene s;
  RingRigOptions ro;
  ro.num_cameras = 4;
  ro.width = ro.height = 256;
  ro.focal_length_px = 110;
  s.cameras = MakeRingRig(ro);
  s.hull = BoxPoints(s.lo, s.hi);
  for (const Camera& c : s.cameras) s.body.push_back(BoxMask(c, s.lo, s.hi));
  return s;
}

TEST(MaskSupport, DropsPartsNoHullVertexProjectsIntoAndKeepsTheRest) {
  const Scene s = MakeScene();
  std::vector<cv::Mat> masks;
  std::vector<int> blob_area;
  for (const cv::Mat& b : s.body) {
    cv::Mat m = b.clone();
    cv::circle(m, {14, 14}, 9, cv::Scalar(255), cv::FILLED);    // a reflection in a corner
    ASSERT_EQ(cv::countNonZero(b(cv::Rect(0, 0, 30, 30))), 0);  // apart from the box
    blob_area.push_back(cv::countNonZero(m) - cv::countNonZero(b));
    masks.push_back(m);
  }
  auto r = KeepHullSupportedParts(s.cameras, masks, s.hull);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  for (size_t v = 0; v < masks.size(); ++v) {
    EXPECT_EQ(r->parts_dropped[v], 1) << v;
    EXPECT_EQ(r->pixels_dropped[v], blob_area[v]) << v;
    cv::Mat diff;
    cv::absdiff(r->masks[v], s.body[v], diff);
    EXPECT_EQ(cv::countNonZero(diff), 0) << v;  // the box's part is untouched
  }
}

TEST(MaskSupport, KeepsAPartTouchingTheBodyAndLeavesMasksWithoutAHull) {
  const Scene s = MakeScene();
  std::vector<cv::Mat> masks;
  for (const cv::Mat& b : s.body) {
    cv::Mat m = b.clone();
    const cv::Rect box = cv::boundingRect(b);
    // A blob joined to the body (a shadow at the feet): one part with it, so it stays.
    cv::circle(m, {box.x + box.width / 2, box.br().y + 4}, 8, cv::Scalar(255), cv::FILLED);
    masks.push_back(m);
  }
  auto r = KeepHullSupportedParts(s.cameras, masks, s.hull);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  for (size_t v = 0; v < masks.size(); ++v) {
    EXPECT_EQ(r->parts_dropped[v], 0) << v;
    EXPECT_EQ(cv::countNonZero(r->masks[v] != masks[v]), 0) << v;
  }
  auto none = KeepHullSupportedParts(s.cameras, masks, TriMesh());
  ASSERT_TRUE(none.ok());
  for (size_t v = 0; v < masks.size(); ++v) EXPECT_EQ(none->parts_dropped[v], 0);
}

TEST(MaskSupport, BadInputsNameTheCameraAndField) {
  const Scene s = MakeScene();
  std::vector<cv::Mat> masks = s.body;
  masks[2] = cv::Mat::zeros(100, 120, CV_8UC1);
  auto r = KeepHullSupportedParts(s.cameras, masks, s.hull);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera " + s.cameras[2].name), std::string::npos)
      << r.status().message();
  EXPECT_NE(r.status().message().find("120x100"), std::string::npos) << r.status().message();
  masks = s.body;
  masks[1] = cv::Mat::zeros(256, 256, CV_32FC1);
  r = KeepHullSupportedParts(s.cameras, masks, s.hull);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("CV_8UC1"), std::string::npos) << r.status().message();
  masks.pop_back();
  EXPECT_FALSE(KeepHullSupportedParts(s.cameras, masks, s.hull).ok());
  MaskSupportOptions o;
  o.min_vertices = 0;
  r = KeepHullSupportedParts(s.cameras, s.body, s.hull, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("min_vertices"), std::string::npos);
}

// A rendered frame of the template walking, 4 views: colour images and exact masks.
struct RenderedScene {
  std::vector<Camera> cameras;
  std::vector<cv::Mat> images, truth;
};

RenderedScene RenderWalker() {
  RenderedScene s;
  RingRigOptions ro;
  ro.num_cameras = 4;
  s.cameras = MakeRingRig(ro);
  auto body = MakeTemplateBody();
  EXPECT_TRUE(body.ok()) << body.status().ToString();
  ProceduralMotionOptions po;
  po.num_frames = 12;
  auto poses = MakeProceduralMotion(body->skeleton, po);
  EXPECT_TRUE(poses.ok()) << poses.status().ToString();
  auto renderer =
      SceneRenderer::Create(s.cameras, body->rest_mesh, body->part_labels, RenderOptions());
  EXPECT_TRUE(renderer.ok()) << renderer.status().ToString();
  std::vector<RenderedView> views;
  EXPECT_TRUE((*renderer)->Render(body->PosedVertices(poses->back()), 1.0, &views).ok());
  for (const RenderedView& v : views) {
    s.images.push_back(v.colour);
    s.truth.push_back(v.mask);
  }
  return s;
}

// A disc inside the body's thickest part (the torso): centred where the mask is farthest from
// the background, of 0.85 of that distance, so that the hole it leaves is enclosed.
cv::Mat TorsoHole(const cv::Mat& mask) {
  cv::Mat dist;
  cv::distanceTransform(mask, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  double best = 0;
  cv::Point at;
  cv::minMaxLoc(dist, nullptr, &best, nullptr, &at);
  cv::Mat hole = cv::Mat::zeros(mask.size(), CV_8UC1);
  cv::circle(hole, at, static_cast<int>(0.85 * best), cv::Scalar(255), cv::FILLED);
  return hole;
}

VisualHullOptions RepairHullBase() {
  VisualHullOptions h;
  h.working_volume = Eigen::AlignedBox3d(Vec3(-1.2, -1.2, 0), Vec3(1.2, 1.2, 2.2));
  return h;
}

// What a learned background does to a person who stands still: the middle of the body vanishes
// from one view's mask. The other views see it, and the person's colours explain it.
TEST(MaskRepair, GivesBackTheTorsoALearnedBackgroundTookFromOneView) {
  const RenderedScene s = RenderWalker();
  std::vector<cv::Mat> masks = s.truth;
  // Erase a disc inside the torso in view 1.
  masks[1] = masks[1].clone();
  masks[1].setTo(0, TorsoHole(masks[1]));
  const double cut_iou = MaskIoU(masks[1], s.truth[1]);
  ASSERT_LT(cut_iou, 0.95) << "the cut must remove a real part of the person";
  const std::vector<bool> all(4, true);
  auto r = RestoreAgreedPixels(s.cameras, s.images, masks, all, RepairHullBase(), {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const double repaired_iou = MaskIoU(r->masks[1], s.truth[1]);
  std::printf("view 1: IoU %.4f cut, %.4f repaired; %d px restored of %d disputed\n", cut_iou,
              repaired_iou, r->pixels_restored[1], r->pixels_disputed[1]);
  EXPECT_GE(repaired_iou, 0.97);
  EXPECT_GT(r->pixels_restored[1], 0);
  // The views whose masks were right lose nothing and gain little.
  for (int v : {0, 2, 3}) {
    const double iou = MaskIoU(r->masks[v], s.truth[v]);
    std::printf("view %d: IoU %.4f, %d px restored\n", v, iou, r->pixels_restored[v]);
    EXPECT_GE(iou, 0.99) << "view " << v;
    EXPECT_EQ(cv::countNonZero(s.truth[v] & ~r->masks[v]), 0) << "view " << v;
  }
  EXPECT_FALSE(r->hull.V.rows() == 0);

  // A view that is not to be repaired (a plate's) is left as it is.
  std::vector<bool> others = all;
  others[1] = false;
  r = RestoreAgreedPixels(s.cameras, s.images, masks, others, RepairHullBase(), {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(cv::countNonZero(r->masks[1] != masks[1]), 0);
  EXPECT_EQ(r->pixels_restored[1], 0);
}

// The colour test is what keeps the tolerant hull's ghosts out: a hole the size of the person's
// middle, where the image shows the background behind, is not filled.
TEST(MaskRepair, LeavesAHoleWhoseColoursAreTheBackgrounds) {
  RenderedScene s = RenderWalker();
  std::vector<cv::Mat> masks = s.truth;
  masks[1] = masks[1].clone();
  const cv::Mat hole = TorsoHole(masks[1]);
  masks[1].setTo(0, hole);
  // The image shows the background there: the frame rendered without the person.
  auto body = MakeTemplateBody();
  ASSERT_TRUE(body.ok());
  auto renderer =
      SceneRenderer::Create(s.cameras, body->rest_mesh, body->part_labels, RenderOptions());
  ASSERT_TRUE(renderer.ok());
  const cv::Mat plate = (*renderer)->Plate(1);
  plate.copyTo(s.images[1], hole);
  auto r = RestoreAgreedPixels(s.cameras, s.images, masks, std::vector<bool>(4, true),
                               RepairHullBase(), {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const int hole_px = cv::countNonZero(hole);
  const int filled = cv::countNonZero(r->masks[1] & hole);
  std::printf("background hole: %d of %d px filled\n", filled, hole_px);
  EXPECT_LE(filled, hole_px / 20);
}

// The repair projects its hull with the front faces only: the same silhouette as every face.
TEST(MaskRepair, ClosedSilhouetteFromTheFrontFacesIsTheWholeSilhouette) {
  RingRigOptions ro;
  ro.num_cameras = 4;
  const std::vector<Camera> cameras = MakeRingRig(ro);
  auto body = MakeTemplateBody();
  ASSERT_TRUE(body.ok());
  const TriMesh mesh = body->PosedMesh(body->RestPose());
  for (const Camera& cam : cameras) {
    const cv::Mat all = RasteriseSilhouette(cam, mesh);
    const cv::Mat front = RasteriseClosedSilhouette(cam, mesh);
    ASSERT_GT(cv::countNonZero(all), 5000);
    // Pixel centres on an edge shared by a front and a back face may differ.
    EXPECT_LE(cv::countNonZero(all != front), cv::countNonZero(all) / 500) << cam.name;
  }
  // A single triangle across the view of camera 0: drawn when it faces the camera, not when it
  // faces away.
  const Camera& cam = cameras[0];
  const Vec3 towards = (cam.Centre() - Vec3(0, 0, 0.9)).normalized();
  const Vec3 u = towards.unitOrthogonal(), v = towards.cross(u);
  TriMesh triangle;
  triangle.V.resize(3, 3);
  triangle.V.row(0) = (Vec3(0, 0, 0.9) + 0.5 * u).transpose();
  triangle.V.row(1) = (Vec3(0, 0, 0.9) + 0.5 * v).transpose();
  triangle.V.row(2) = (Vec3(0, 0, 0.9) - 0.5 * u - 0.5 * v).transpose();
  triangle.F.resize(1, 3);
  triangle.F << 0, 1, 2;  // normal u x v = towards: facing the camera
  const int drawn = cv::countNonZero(RasteriseSilhouette(cam, triangle));
  ASSERT_GT(drawn, 1000);
  EXPECT_EQ(cv::countNonZero(RasteriseClosedSilhouette(cam, triangle)), drawn);
  triangle.F << 0, 2, 1;
  EXPECT_EQ(cv::countNonZero(RasteriseSilhouette(cam, triangle)), drawn);
  EXPECT_EQ(cv::countNonZero(RasteriseClosedSilhouette(cam, triangle)), 0);
}

TEST(MaskRepair, BadInputsNameTheCameraAndField) {
  const RenderedScene s = RenderWalker();
  std::vector<cv::Mat> images = s.images;
  images[2] = cv::Mat::zeros(100, 120, CV_8UC3);
  const std::vector<bool> all(4, true);
  auto r = RestoreAgreedPixels(s.cameras, images, s.truth, all, RepairHullBase(), {});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera " + s.cameras[2].name), std::string::npos)
      << r.status().message();
  EXPECT_NE(r.status().message().find("image 120x100"), std::string::npos) << r.status().message();
  images.pop_back();
  EXPECT_FALSE(RestoreAgreedPixels(s.cameras, images, s.truth, all, RepairHullBase(), {}).ok());
  std::vector<cv::Mat> masks = s.truth;
  masks[0] = cv::Mat::zeros(1024, 1024, CV_16UC1);
  r = RestoreAgreedPixels(s.cameras, s.images, masks, all, RepairHullBase(), {});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("CV_8UC1"), std::string::npos) << r.status().message();
  MaskRepairOptions o;
  o.min_likelihood_ratio = 1.0;
  r = RestoreAgreedPixels(s.cameras, s.images, s.truth, all, RepairHullBase(), o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("min_likelihood_ratio"), std::string::npos)
      << r.status().message();
  o = MaskRepairOptions();
  o.voxel_size = 0.5;
  r = RestoreAgreedPixels(s.cameras, s.images, s.truth, all, RepairHullBase(), o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("voxel_size"), std::string::npos) << r.status().message();
}

}  // namespace
}  // namespace mocap
