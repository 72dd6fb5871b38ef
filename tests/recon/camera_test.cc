#include "recon/camera/camera.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "tests/support/expect_error.h"

namespace mocap {
namespace {

using Vec2 = Eigen::Vector2d;
using Dist = Eigen::Matrix<double, 5, 1>;

Mat3 RandomRotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  return q.normalized().toRotationMatrix();
}

// A random camera; `distortion_scale` scales the ranges of a moderate real lens:
// k1 in +-0.3, k2 in +-0.1, p1, p2 in +-0.005, k3 in +-0.05.
Camera RandomCamera(std::mt19937& rng, double distortion_scale) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Camera cam;
  cam.name = "07";
  cam.width = 1280;
  cam.height = 960;
  cam.K << 800.0 + 300.0 * u(rng), 0.0, 640.0 + 30.0 * u(rng),  //
      0.0, 800.0 + 300.0 * u(rng), 480.0 + 30.0 * u(rng),       //
      0.0, 0.0, 1.0;
  cam.dist << 0.3 * u(rng), 0.1 * u(rng), 0.005 * u(rng), 0.005 * u(rng), 0.05 * u(rng);
  cam.dist *= distortion_scale;
  cam.R = RandomRotation(rng);
  cam.T = Vec3(u(rng), u(rng), u(rng)) * 2.0;
  return cam;
}

// A world point whose normalised camera coordinates lie in [-s, s]^2, at depth 0.5..10 m.
Vec3 RandomPointInView(const Camera& cam, std::mt19937& rng, double s) {
  std::uniform_real_distribution<double> u(-s, s), depth(0.5, 10.0);
  const double z = depth(rng);
  const Vec3 in_cam(u(rng) * z, u(rng) * z, z);
  return cam.R.transpose() * (in_cam - cam.T);
}

double DistanceToRay(const Vec3& p, const Vec3& origin, const Vec3& unit_direction) {
  return (p - origin).cross(unit_direction).norm();
}

TEST(Camera, ProjectMatchesOpenCvProjectPoints) {
  std::mt19937 rng(1);
  for (int trial = 0; trial < 50; ++trial) {
    const Camera cam = RandomCamera(rng, trial == 0 ? 0.0 : 1.0);
    std::vector<cv::Point3d> object;
    std::vector<Vec3> points;
    for (int i = 0; i < 40; ++i) {
      points.push_back(RandomPointInView(cam, rng, 0.8));
      object.emplace_back(points.back().x(), points.back().y(), points.back().z());
    }
    cv::Mat R(3, 3, CV_64F), rvec, K(3, 3, CV_64F), dist(1, 5, CV_64F);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        R.at<double>(r, c) = cam.R(r, c);
        K.at<double>(r, c) = cam.K(r, c);
      }
    }
    for (int k = 0; k < 5; ++k) dist.at<double>(0, k) = cam.dist[k];
    cv::Rodrigues(R, rvec);
    const cv::Mat tvec = (cv::Mat_<double>(3, 1) << cam.T.x(), cam.T.y(), cam.T.z());
    std::vector<cv::Point2d> expected;
    cv::projectPoints(object, rvec, tvec, K, dist, expected);
    for (size_t i = 0; i < points.size(); ++i) {
      Vec2 px;
      ASSERT_TRUE(cam.Project(points[i], &px));
      // Both are double-precision evaluations of the same polynomial (OpenCV via a Rodrigues
      // round trip of R, ~1e-15 relative): 1e-6 px leaves ample room and still catches any
      // wrong coefficient or sign, which moves pixels by far more.
      EXPECT_NEAR(px.x(), expected[i].x, 1e-6) << "trial " << trial << " point " << i;
      EXPECT_NEAR(px.y(), expected[i].y, 1e-6) << "trial " << trial << " point " << i;
    }
  }
}

TEST(Camera, PointsBehindOrOnTheImagePlaneDoNotProject) {
  Camera cam = Camera::LookAt("00", 640, 480, Mat3::Identity(), Vec3(0, -3, 1), Vec3(0, 0, 1));
  Vec2 px(-7.0, -7.0);
  EXPECT_FALSE(cam.Project(Vec3(0, -4, 1), &px));   // behind
  EXPECT_FALSE(cam.Project(Vec3(1, -3, 1), &px));   // on the plane z = 0 through the centre
  EXPECT_EQ(px, Vec2(-7.0, -7.0));                  // untouched
  EXPECT_TRUE(cam.Project(Vec3(0, -2.9, 1), &px));  // just in front
}

TEST(Camera, BackProjectionGivesARayThroughThePoint) {
  std::mt19937 rng(2);
  for (const double scale : {0.0, 1.0}) {
    double worst = 0.0;
    for (int trial = 0; trial < 40; ++trial) {
      const Camera cam = RandomCamera(rng, scale);
      for (int i = 0; i < 50; ++i) {
        // |x|, |y| <= 0.5 keeps the distortion of these lenses invertible (its radial derivative
        // stays above 0.38).
        const Vec3 p = RandomPointInView(cam, rng, 0.5);
        Vec2 px;
        ASSERT_TRUE(cam.Project(p, &px));
        Vec3 origin, direction;
        cam.PixelRay(px, &origin, &direction);
        EXPECT_NEAR(direction.norm(), 1.0, 1e-14);
        EXPECT_GT((p - origin).dot(direction), 0.0) << "ray points away from the point";
        worst = std::max(worst, DistanceToRay(p, origin, direction));
      }
    }
    // Zero distortion: K^-1 and a rotation, rounding only (~1e-15 m at 10 m). With distortion the
    // Newton inverse converges to ~1e-16 in normalised coordinates, i.e. ~1e-15 m at 10 m; the
    // contract is 1e-9 m and 1e-6 m.
    if (scale == 0.0) {
      EXPECT_LT(worst, 1e-9) << "zero distortion";
    } else {
      EXPECT_LT(worst, 1e-6) << "with distortion";
    }
  }
}

TEST(Camera, UndistortInvertsDistort) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.55, 0.55);
  double worst = 0.0;
  for (int trial = 0; trial < 100; ++trial) {
    const Camera cam = RandomCamera(rng, 1.0);
    for (int i = 0; i < 50; ++i) {
      const Vec2 x(u(rng), u(rng));
      const Vec2 d = cam.DistortNormalized(x);
      const Vec2 pixel(cam.K(0, 0) * d.x() + cam.K(0, 2), cam.K(1, 1) * d.y() + cam.K(1, 2));
      worst = std::max(worst, (cam.UndistortPixel(pixel) - x).norm());
    }
  }
  // Rounding of the pixel (1e-13 px / 500 px ~ 2e-16) amplified by the inverse Jacobian (< 3):
  // anything above 1e-12 means the iteration stopped early.
  EXPECT_LT(worst, 1e-12);
}

TEST(Camera, UndistortCoversTheWholeImageOfRealLenses) {
  struct Lens {
    int width, height;
    double f;
    Dist dist;
  };
  // Coefficients of the kind real calibrations report: a wide-angle action camera, a mild
  // webcam with tangential terms, a strongly barrel-distorted small sensor.
  auto coefficients = [](double k1, double k2, double p1, double p2, double k3) {
    Dist d;
    d << k1, k2, p1, p2, k3;
    return d;
  };
  const std::vector<Lens> lenses = {
      {1920, 1080, 900.0, coefficients(-0.28, 0.07, 1e-4, -2e-4, 0.0)},
      {1280, 720, 1100.0, coefficients(0.1, -0.25, 2e-3, 1e-3, 0.1)},
      {640, 480, 600.0, coefficients(-0.4, 0.2, 0.0, 0.0, -0.05)},
  };
  for (const Lens& lens : lenses) {
    Camera cam;
    cam.width = lens.width;
    cam.height = lens.height;
    cam.K << lens.f, 0, 0.5 * (lens.width - 1), 0, lens.f, 0.5 * (lens.height - 1), 0, 0, 1;
    cam.dist = lens.dist;
    // Their distortion does not fold inside the image, so they pass validation.
    EXPECT_TRUE(cam.Validate().ok()) << cam.Validate().ToString();
    double worst = 0.0;
    for (double v = -0.5; v <= lens.height; v += lens.height / 20.0) {
      for (double u = -0.5; u <= lens.width; u += lens.width / 20.0) {
        const Vec2 n = cam.UndistortPixel(Vec2(u, v));
        const Vec2 d = cam.DistortNormalized(n);
        const Vec2 back(cam.K(0, 0) * d.x() + cam.K(0, 2), cam.K(1, 1) * d.y() + cam.K(1, 2));
        worst = std::max(worst, (back - Vec2(u, v)).norm());
      }
    }
    // Converged Newton: the re-distorted point is the pixel to rounding (~1e-12 px).
    EXPECT_LT(worst, 1e-9) << "lens " << lens.width << "x" << lens.height << " k1 " << lens.dist[0];
  }
}

TEST(Camera, UndistortAgreesWithOpenCv) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    const Camera cam = RandomCamera(rng, 1.0);
    // Pixels of normalised points in [-0.5, 0.5]^2, where these random lenses are invertible
    // (further out some random coefficient sets fold over, and the two methods may then settle
    // on different preimages or none).
    std::uniform_real_distribution<double> u(-0.5, 0.5);
    std::vector<cv::Point2d> pixels;
    for (int i = 0; i < 30; ++i) {
      const Vec2 d = cam.DistortNormalized(Vec2(u(rng), u(rng)));
      pixels.emplace_back(cam.K(0, 0) * d.x() + cam.K(0, 2), cam.K(1, 1) * d.y() + cam.K(1, 2));
    }
    cv::Mat K(3, 3, CV_64F), dist(1, 5, CV_64F);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) K.at<double>(r, c) = cam.K(r, c);
    }
    for (int k = 0; k < 5; ++k) dist.at<double>(0, k) = cam.dist[k];
    std::vector<cv::Point2d> expected;
    cv::undistortPoints(
        pixels, expected, K, dist, cv::noArray(), cv::noArray(),
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 500, 1e-15));
    for (size_t i = 0; i < pixels.size(); ++i) {
      const Vec2 n = cam.UndistortPixel(Vec2(pixels[i].x, pixels[i].y));
      // OpenCV's fixed-point iteration, run to convergence, reaches the same inverse; 1e-9 in
      // normalised coordinates is 1e-6 px, far below any real disagreement.
      EXPECT_NEAR(n.x(), expected[i].x, 1e-9) << "trial " << trial;
      EXPECT_NEAR(n.y(), expected[i].y, 1e-9) << "trial " << trial;
    }
  }
}

TEST(Camera, ProjectionJacobianMatchesCentralDifferences) {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 50; ++trial) {
    Camera cam = RandomCamera(rng, trial % 5 == 0 ? 0.0 : 1.0);
    cam.K(0, 1) = trial % 2 == 0 ? 0.0 : 2.5;  // a skewed K too
    for (int i = 0; i < 10; ++i) {
      const Vec3 p = RandomPointInView(cam, rng, 0.8);
      const Eigen::Matrix<double, 2, 3> J = cam.ProjectionJacobian(p);
      Eigen::Matrix<double, 2, 3> Jn;
      const double h = 1e-5;  // metres
      for (int k = 0; k < 3; ++k) {
        Vec2 plus, minus;
        ASSERT_TRUE(cam.Project(p + h * Vec3::Unit(k), &plus));
        ASSERT_TRUE(cam.Project(p - h * Vec3::Unit(k), &minus));
        Jn.col(k) = (plus - minus) / (2.0 * h);
      }
      // Truncation ~h^2 * f / z^3 ~ 1e-7 px/m at 0.5 m, rounding ~1e-13 px / h = 1e-8 px/m,
      // against entries of 100..2000 px/m: a relative 1e-6 is loose for both and tight for
      // any error in the formula.
      EXPECT_LT((J - Jn).norm(), 1e-6 * Jn.norm()) << "trial " << trial << "\n" << J << "\n" << Jn;
    }
  }
}

TEST(Camera, DistortionJacobianMatchesCentralDifferences) {
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  for (int trial = 0; trial < 50; ++trial) {
    const Camera cam = RandomCamera(rng, 1.0);
    const Vec2 x(u(rng), u(rng));
    Eigen::Matrix2d Jn;
    const double h = 1e-6;
    for (int k = 0; k < 2; ++k) {
      Vec2 e = Vec2::Zero();
      e[k] = h;
      Jn.col(k) = (cam.DistortNormalized(x + e) - cam.DistortNormalized(x - e)) / (2.0 * h);
    }
    // Entries are O(1); truncation ~h^2, rounding ~1e-16 / h = 1e-10.
    EXPECT_LT((cam.DistortionJacobian(x) - Jn).norm(), 1e-8) << "trial " << trial;
  }
}

TEST(Camera, LookAtFollowsTheOpenCvAxes) {
  const Vec3 eye(3.0, -1.0, 2.0), target(0.0, 0.5, 0.9);
  Mat3 K;
  K << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
  const Camera cam = Camera::LookAt("05", 640, 480, K, eye, target);
  ASSERT_TRUE(cam.Validate().ok()) << cam.Validate().ToString();
  EXPECT_LT((cam.Centre() - eye).norm(), 1e-12);
  EXPECT_LT((cam.OpticalAxis() - (target - eye).normalized()).norm(), 1e-12);
  Vec2 px;
  ASSERT_TRUE(cam.Project(target, &px));
  EXPECT_LT((px - Vec2(319.5, 239.5)).norm(), 1e-9);
  // World up is image up (smaller v); the camera's right is +x in the image.
  Vec2 above;
  ASSERT_TRUE(cam.Project(target + Vec3(0, 0, 0.3), &above));
  EXPECT_LT(above.y(), px.y() - 10.0);
  EXPECT_NEAR(above.x(), px.x(), 1e-6);
  const Vec3 right = (target - eye).cross(Vec3::UnitZ()).normalized();
  Vec2 to_the_right;
  ASSERT_TRUE(cam.Project(target + 0.3 * right, &to_the_right));
  EXPECT_GT(to_the_right.x(), px.x() + 10.0);
}

TEST(Camera, LookAtStraightDownStillGivesARotation) {
  Mat3 K;
  K << 50, 0, 49.5, 0, 50, 49.5, 0, 0, 1;
  // Up (+Z) is parallel to the viewing direction: another axis takes its place.
  const Camera cam = Camera::LookAt("top", 100, 100, K, Vec3(0, 0, 5), Vec3(0, 0, 0));
  ASSERT_TRUE(cam.Validate().ok()) << cam.Validate().ToString();
  EXPECT_LT((cam.OpticalAxis() - Vec3(0, 0, -1)).norm(), 1e-12);
}

TEST(Camera, PrincipalPointRayIsTheOpticalAxis) {
  std::mt19937 rng(8);
  const Camera cam = RandomCamera(rng, 0.0);
  Vec3 origin, direction;
  cam.PixelRay(Vec2(cam.K(0, 2), cam.K(1, 2)), &origin, &direction);
  EXPECT_LT((origin - cam.Centre()).norm(), 1e-12);
  EXPECT_LT((direction - cam.OpticalAxis()).norm(), 1e-12);
}

TEST(Camera, InImageUsesPixelCentresAtIntegers) {
  Camera cam;
  cam.width = 640;
  cam.height = 480;
  EXPECT_TRUE(cam.InImage(Vec2(0.0, 0.0)));
  EXPECT_TRUE(cam.InImage(Vec2(-0.5, -0.5)));
  EXPECT_FALSE(cam.InImage(Vec2(-0.51, 10.0)));
  EXPECT_TRUE(cam.InImage(Vec2(639.49, 479.49)));
  EXPECT_FALSE(cam.InImage(Vec2(639.5, 10.0)));
  EXPECT_FALSE(cam.InImage(Vec2(10.0, 479.5)));
  EXPECT_FALSE(cam.InImage(Vec2(std::nan(""), 10.0)));
}

using testing::ExpectError;

TEST(Camera, ValidateCatchesEachBadCase) {
  Mat3 K;
  K << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
  const Camera good = Camera::LookAt("03", 640, 480, K, Vec3(2, 2, 1.5), Vec3(0, 0, 1));
  ASSERT_TRUE(good.Validate().ok()) << good.Validate().ToString();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();

  struct Case {
    std::string what;
    std::string field;
    void (*edit)(Camera*, double, double);
  };
  const std::vector<Case> cases = {
      {"zero width", "image size", [](Camera* c, double, double) { c->width = 0; }},
      {"negative height", "image size", [](Camera* c, double, double) { c->height = -4; }},
      {"negative fx", "fx", [](Camera* c, double, double) { c->K(0, 0) = -500; }},
      {"zero fy", "fy", [](Camera* c, double, double) { c->K(1, 1) = 0; }},
      {"NaN in K", "K", [](Camera* c, double n, double) { c->K(0, 2) = n; }},
      {"K last row", "K", [](Camera* c, double, double) { c->K(2, 2) = 2.0; }},
      {"K(1,0)", "K", [](Camera* c, double, double) { c->K(1, 0) = 1.0; }},
      {"infinite dist", "dist", [](Camera* c, double, double i) { c->dist[1] = i; }},
      // Coefficients in the wrong units: r (1 - 2 r^2) turns back at r = 0.41, at a distorted
      // radius of 0.27 (136 px), a third of the way to the 640 x 480 image's corners (0.80,
      // 400 px).
      {"distortion folding near the centre", "folds back",
       [](Camera* c, double, double) { c->dist[0] = -2.0; }},
      // A lens's coefficients read in another order, a large k3 where k2 belongs.
      {"coefficients in another order", "folds back",
       [](Camera* c, double, double) { c->dist << -0.3, 0, 0, 0, -20; }},
      {"NaN in R", "R", [](Camera* c, double n, double) { c->R(1, 1) = n; }},
      {"R scaled", "R", [](Camera* c, double, double) { c->R *= 1.00001; }},
      {"R sheared", "R", [](Camera* c, double, double) { c->R(0, 1) += 1e-5; }},
      {"R reflection", "R", [](Camera* c, double, double) { c->R.row(2) *= -1.0; }},
      {"infinite T", "T", [](Camera* c, double, double i) { c->T.y() = -i; }},
  };
  for (const Case& c : cases) {
    Camera bad = good;
    c.edit(&bad, nan, inf);
    ExpectError(bad.Validate(), {"camera 03", c.field}, c.what);
  }
  // A strong barrel distortion whose fold lies beyond the image passes: r (1 - 0.5 r^2 + 0.2
  // r^4) keeps rising past the corners' distorted radius of 0.80. So does one that folds near
  // the corners, which a calibration pattern seldom reaches: r (1 - 0.5 r^2) turns back at a
  // distorted radius of 0.54 (272 px), two thirds of the way to them.
  Camera barrel = good;
  barrel.dist << -0.5, 0.2, 0, 0, 0;
  EXPECT_TRUE(barrel.Validate().ok()) << barrel.Validate().ToString();
  Camera near_corners = good;
  near_corners.dist << -0.5, 0, 0, 0, 0;
  EXPECT_TRUE(near_corners.Validate().ok()) << near_corners.Validate().ToString();
  // Within tolerance: an R that is orthonormal to 1e-9 passes.
  Camera nearly = good;
  nearly.R(0, 1) += 1e-9;
  EXPECT_TRUE(nearly.Validate().ok()) << nearly.Validate().ToString();
}

}  // namespace
}  // namespace mocap
