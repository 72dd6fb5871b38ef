#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include <opencv2/imgproc.hpp>

#include "recon/camera/rig.h"
#include "recon/synth/image_effects.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

// An icosphere of radius r centred at c (outward triangles).
TriMesh Sphere(const Vec3& c, double r, int subdivisions) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Vec3> v = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                         {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                    {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                    {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                    {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (Vec3& p : v) p.normalize();
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> nf;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]),
                cc = midpoint(tri[2], tri[0]);
      nf.push_back({tri[0], a, cc});
      nf.push_back({tri[1], b, a});
      nf.push_back({tri[2], cc, b});
      nf.push_back({a, b, cc});
    }
    f = nf;
  }
  TriMesh m;
  m.V.resize(v.size(), 3);
  for (size_t i = 0; i < v.size(); ++i) m.V.row(i) = (c + r * v[i]).transpose();
  m.F.resize(f.size(), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(i) = f[i].transpose();
  return m;
}

Camera FrontCamera() {
  Mat3 K;
  K << 500, 0, 199.5, 0, 500, 149.5, 0, 0, 1;
  return Camera::LookAt("00", 400, 300, K, Vec3(0, -3, 1), Vec3(0, 0, 1));
}

TEST(SceneRenderer, SphereMaskAreaAndDepthMatchGeometry) {
  const Vec3 centre(0, 0, 1);
  const double r = 0.3;
  const TriMesh sphere = Sphere(centre, r, 4);
  const Camera cam = FrontCamera();
  RenderOptions ro;
  ro.render_depth = true;
  ro.render_labels = true;
  auto renderer = SceneRenderer::Create({cam}, sphere, {}, ro);
  ASSERT_TRUE(renderer.ok()) << renderer.status().ToString();
  std::vector<RenderedView> views;
  ASSERT_TRUE((*renderer)->Render(sphere.V, 1.0, &views).ok());
  ASSERT_EQ(views.size(), 1u);
  // The silhouette of a sphere at distance d is a disc of angular radius asin(r / d):
  // area = pi (f tan(asin(r/d)))^2 in pixels, for a sphere on the optical axis.
  const double d = 3.0;
  const double radius_px = 500 * std::tan(std::asin(r / d));
  const double expected = kPi * radius_px * radius_px;
  const double area = cv::countNonZero(views[0].mask);
  // The icosphere (4 subdivisions) is inscribed: its silhouette is ~0.3% smaller; 1.5% covers
  // that and the pixel sampling of the outline.
  EXPECT_NEAR(area, expected, 0.015 * expected);
  // Depth at the centre pixel: the sphere's near point, d - r (within the faceting, 2 mm).
  EXPECT_NEAR(views[0].depth.at<float>(149, 199), d - r, 2e-3);
  EXPECT_EQ(views[0].labels.at<uint8_t>(149, 199), 1);
  EXPECT_EQ(views[0].depth.at<float>(5, 5), 0.0f);
  // Outside the silhouette the image is the background plate.
  EXPECT_EQ(views[0].colour.at<cv::Vec3b>(5, 5), (*renderer)->Plate(0).at<cv::Vec3b>(5, 5));
  EXPECT_NE(views[0].colour.at<cv::Vec3b>(149, 199), (*renderer)->Plate(0).at<cv::Vec3b>(149, 199));
}

TEST(SceneRenderer, ShadowDarkensTheFloorUnderTheSubjectOnly) {
  const Vec3 centre(0, 0, 0.4);
  const TriMesh sphere = Sphere(centre, 0.3, 3);
  Mat3 K;
  K << 300, 0, 199.5, 0, 300, 149.5, 0, 0, 1;
  const Camera cam = Camera::LookAt("00", 400, 300, K, Vec3(0, -3, 2.5), Vec3(0, 0, 0));
  RenderOptions ro;
  ro.shadows = true;
  ro.light_direction = Vec3(0, 0, 1);  // straight down: the shadow is a disc under the sphere
  auto renderer = SceneRenderer::Create({cam}, sphere, {}, ro);
  ASSERT_TRUE(renderer.ok());
  std::vector<RenderedView> views;
  ASSERT_TRUE((*renderer)->Render(sphere.V, 1.0, &views).ok());
  // A floor point just outside the sphere's silhouette but inside its shadow disc, and one far
  // away: darker than the plate, and equal to it.
  auto pixel_of = [&](const Vec3& p) {
    Eigen::Vector2d px;
    EXPECT_TRUE(cam.Project(p, &px));
    return cv::Point(static_cast<int>(std::lround(px.x())), static_cast<int>(std::lround(px.y())));
  };
  const cv::Point side = pixel_of(Vec3(0.27, 0.0, 0.0));
  const cv::Point far = pixel_of(Vec3(1.2, 0.8, 0.0));
  ASSERT_EQ(views[0].mask.at<uint8_t>(side), 0) << "the test point must be visible floor";
  auto brightness = [](const cv::Vec3b& c) { return c[0] + c[1] + c[2]; };
  EXPECT_LT(brightness(views[0].colour.at<cv::Vec3b>(side)),
            0.8 * brightness((*renderer)->Plate(0).at<cv::Vec3b>(side)));
  EXPECT_EQ(views[0].colour.at<cv::Vec3b>(far), (*renderer)->Plate(0).at<cv::Vec3b>(far));
}

TEST(SceneRenderer, GainScalesTheWholeImage) {
  const TriMesh sphere = Sphere(Vec3(0, 0, 1), 0.3, 2);
  auto renderer = SceneRenderer::Create({FrontCamera()}, sphere, {}, RenderOptions());
  ASSERT_TRUE(renderer.ok());
  std::vector<RenderedView> a, b;
  ASSERT_TRUE((*renderer)->Render(sphere.V, 1.0, &a).ok());
  ASSERT_TRUE((*renderer)->Render(sphere.V, 0.8, &b).ok());
  const double ma = cv::mean(a[0].colour)[1], mb = cv::mean(b[0].colour)[1];
  EXPECT_NEAR(mb / ma, 0.8, 0.01);
  EXPECT_EQ(cv::countNonZero(a[0].mask != b[0].mask), 0) << "masks do not depend on the light";
}

TEST(SceneRenderer, RejectsWrongVertexCountAndBadOptions) {
  const TriMesh sphere = Sphere(Vec3(0, 0, 1), 0.3, 1);
  auto renderer = SceneRenderer::Create({FrontCamera()}, sphere, {}, RenderOptions());
  ASSERT_TRUE(renderer.ok());
  std::vector<RenderedView> views;
  EXPECT_FALSE((*renderer)->Render(sphere.V.topRows(5), 1.0, &views).ok());
  RenderOptions bad;
  bad.light_direction = Vec3(0, 0, -1);
  EXPECT_FALSE(SceneRenderer::Create({FrontCamera()}, sphere, {}, bad).ok());
  EXPECT_FALSE(SceneRenderer::Create({FrontCamera()}, sphere, {1, 2}, RenderOptions()).ok());
}

TEST(ImageEffects, MaskNoiseChangesTheOutlineByAboutTheJitter) {
  cv::Mat mask = cv::Mat::zeros(200, 200, CV_8UC1);
  cv::circle(mask, cv::Point(100, 100), 60, cv::Scalar(255), cv::FILLED);
  MaskNoiseOptions o;
  o.boundary_jitter = 2.0;
  const cv::Mat noisy = AddMaskNoise(mask, o, 3);
  const int changed = cv::countNonZero(noisy != mask);
  // The outline is 2 pi 60 = 377 px long; a shift of up to 2 px changes some hundreds of pixels,
  // and nothing far from the outline changes.
  EXPECT_GT(changed, 50);
  EXPECT_LT(changed, 2 * 377 * 2);
  EXPECT_EQ(noisy.at<uint8_t>(100, 100), 255);
  EXPECT_EQ(noisy.at<uint8_t>(5, 5), 0);
  o = MaskNoiseOptions();
  o.holes = 3;
  EXPECT_LT(cv::countNonZero(AddMaskNoise(mask, o, 4)), cv::countNonZero(mask));
  EXPECT_EQ(cv::countNonZero(AddMaskNoise(mask, MaskNoiseOptions(), 5) != mask), 0);
}

TEST(ImageEffects, ACorruptedMaskLosesItsLowerThirdAndGainsABlob) {
  // A standing person's box, 1024 px wide image: 200 x 600 px.
  cv::Mat mask = cv::Mat::zeros(800, 1024, CV_8UC1);
  mask(cv::Rect(400, 100, 200, 600)).setTo(255);
  mask.at<uint8_t>(5, 5) = 255;  // speckle far from the person does not widen their box
  const cv::Mat bad = CorruptMask(mask);
  EXPECT_EQ(bad.at<uint8_t>(5, 5), 255);
  EXPECT_EQ(cv::countNonZero(bad(cv::Rect(400, 500, 200, 200))), 0) << "the lower third stays";
  EXPECT_EQ(cv::countNonZero(bad(cv::Rect(400, 100, 200, 400)) != 255), 0) << "the rest changed";
  // The blob: 60 px right of the box, at half its height, radius 35 px.
  EXPECT_EQ(bad.at<uint8_t>(400, 660), 255);
  EXPECT_EQ(bad.at<uint8_t>(400, 700), 0);
  EXPECT_EQ(cv::countNonZero(bad(cv::Rect(620, 0, 404, 800))),
            cv::countNonZero(bad(cv::Rect(620, 360, 80, 80))));
  EXPECT_EQ(cv::countNonZero(CorruptMask(cv::Mat::zeros(50, 60, CV_8UC1))), 0)
      << "empty stays empty";
}

TEST(ImageEffects, ImageNoiseHasTheAskedSigmaAndDiffersBetweenSeeds) {
  const cv::Mat grey(240, 320, CV_8UC3, cv::Scalar::all(128));
  cv::Mat a = grey.clone(), b = grey.clone(), c = grey.clone();
  AddImageNoise(&a, 4.0, 1);
  AddImageNoise(&b, 4.0, 2);
  AddImageNoise(&c, 4.0, 1);
  cv::Mat diff;
  a.convertTo(diff, CV_32FC3);
  diff -= cv::Scalar::all(128);
  cv::Scalar mean, stddev;
  cv::meanStdDev(diff.reshape(1), mean, stddev);
  // 230k samples of N(0, 4) rounded to integers: mean within 0.1, sigma within 5%.
  EXPECT_NEAR(mean[0], 0.0, 0.1);
  EXPECT_NEAR(stddev[0], 4.0, 0.2);
  EXPECT_GT(cv::norm(a, b, cv::NORM_L1), 0.5 * a.total()) << "different seeds, different noise";
  EXPECT_EQ(cv::norm(a, c, cv::NORM_L1), 0.0) << "the same seed repeats";
}

}  // namespace
}  // namespace mocap
