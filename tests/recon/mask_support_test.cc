#include "recon/hull/mask_support.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "recon/camera/rig.h"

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

}  // namespace
}  // namespace mocap
