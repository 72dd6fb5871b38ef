#include "recon/camera/rig.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <string>
#include <vector>

namespace mocap {
namespace {

std::vector<Vec3> Corners(const Eigen::AlignedBox3d& box) {
  std::vector<Vec3> corners;
  for (int i = 0; i < 8; ++i)
    corners.push_back(box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(i)));
  return corners;
}

// Rotation angle of R_a R_b^T, radians.
double AngleBetween(const Mat3& a, const Mat3& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle();
}

TEST(RingRig, DefaultsValidateAndNameEveryCamera) {
  const RingRigOptions options;
  ASSERT_TRUE(options.Validate().ok()) << options.Validate().ToString();
  const std::vector<Camera> rig = MakeRingRig(options);
  ASSERT_EQ(rig.size(), 8u);
  std::set<std::string> names;
  for (size_t i = 0; i < rig.size(); ++i) {
    EXPECT_TRUE(rig[i].Validate().ok()) << rig[i].Validate().ToString();
    names.insert(rig[i].name);
    EXPECT_EQ(rig[i].width, 1024);
    EXPECT_EQ(rig[i].height, 1024);
    EXPECT_EQ(rig[i].K(0, 0), 430.0);
    EXPECT_EQ(rig[i].K(0, 2), 511.5);
  }
  EXPECT_EQ(names.size(), rig.size());
  EXPECT_EQ(rig[0].name, "00");
  EXPECT_EQ(rig[7].name, "07");

  RingRigOptions many;
  many.num_cameras = 120;
  const std::vector<Camera> big = MakeRingRig(many);
  ASSERT_EQ(big.size(), 120u);
  EXPECT_EQ(big[7].name, "007");
  EXPECT_EQ(big[119].name, "119");
}

TEST(RingRig, EveryCameraSeesTheWholeWorkingVolume) {
  const std::vector<Camera> rig = MakeRingRig(RingRigOptions());
  const Eigen::AlignedBox3d volume = DefaultWorkingVolume();
  EXPECT_LT((volume.sizes() - Vec3(3.0, 3.0, 2.2)).norm(), 1e-12);
  EXPECT_LT(volume.center().head<2>().norm(), 1e-12);
  double smallest_margin = 1e9;
  for (const Camera& cam : rig) {
    for (const Vec3& corner : Corners(volume)) {
      Eigen::Vector2d px;
      ASSERT_TRUE(cam.Project(corner, &px))
          << "camera " << cam.name << " corner " << corner.transpose();
      EXPECT_TRUE(cam.InImage(px))
          << "camera " << cam.name << " corner " << corner.transpose() << " at " << px.transpose();
      const double margin = std::min(
          {px.x() + 0.5, px.y() + 0.5, cam.width - 0.5 - px.x(), cam.height - 0.5 - px.y()});
      smallest_margin = std::min(smallest_margin, margin);
    }
  }
  // rig.h documents at least 45 pixels to spare (computed: 511.5 - 430 * 1.0768 = 48.5).
  EXPECT_GE(smallest_margin, 45.0);
  EXPECT_LT(smallest_margin, 60.0) << "the documented worst case is no longer the worst";
}

TEST(RingRig, CamerasStandOnTheRingAndLookAtTheTarget) {
  RingRigOptions options;
  options.target = Vec3(0.2, -0.1, 1.0);
  options.azimuth_offset = 0.3;
  const std::vector<Camera> rig = MakeRingRig(options);
  ASSERT_EQ(rig.size(), 8u);
  for (size_t i = 0; i < rig.size(); ++i) {
    const Camera& cam = rig[i];
    const Vec3 c = cam.Centre();
    EXPECT_NEAR(c.head<2>().norm(), options.radius, 1e-12) << cam.name;
    EXPECT_NEAR(c.z(), i % 2 == 0 ? options.min_height : options.max_height, 1e-12) << cam.name;
    EXPECT_NEAR(std::remainder(std::atan2(c.y(), c.x()) - (0.3 + 2 * kPi * i / 8.0), 2 * kPi), 0.0,
                1e-12);
    EXPECT_LT((cam.OpticalAxis() - (options.target - c).normalized()).norm(), 1e-12) << cam.name;
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.Project(options.target, &px));
    EXPECT_LT((px - Eigen::Vector2d(511.5, 511.5)).norm(), 1e-9) << cam.name;
    // Up in the world is up in the image: the camera's x axis is horizontal.
    EXPECT_NEAR(cam.R.row(0).z(), 0.0, 1e-12) << cam.name;
    EXPECT_GT(cam.R.row(1).dot(-Vec3::UnitZ()), 0.0) << cam.name;
  }
}

TEST(RingRig, ValidateRejectsBadOptions) {
  auto check = [](void (*edit)(RingRigOptions*), const std::string& field) {
    RingRigOptions o;
    edit(&o);
    const Status s = o.Validate();
    ASSERT_FALSE(s.ok()) << field;
    EXPECT_NE(s.message().find(field), std::string::npos) << s.message();
    EXPECT_TRUE(MakeRingRig(o).empty()) << field;
  };
  check([](RingRigOptions* o) { o->num_cameras = 0; }, "num_cameras");
  check([](RingRigOptions* o) { o->radius = -1.0; }, "radius");
  check([](RingRigOptions* o) { o->min_height = 3.0; }, "min_height");
  check([](RingRigOptions* o) { o->width = 0; }, "width");
  check([](RingRigOptions* o) { o->focal_length_px = 0.0; }, "focal_length_px");
  check([](RingRigOptions* o) { o->target.x() = std::nan(""); }, "target");
  check([](RingRigOptions* o) { o->distortion[0] = INFINITY; }, "distortion");
}

TEST(PerturbCamera, SigmaZeroIsTheIdentity) {
  for (const Camera& cam : MakeRingRig(RingRigOptions())) {
    const Camera same = PerturbCamera(cam, 0.0, 0.0, 17);
    EXPECT_EQ(same.R, cam.R);
    EXPECT_EQ(same.T, cam.T);
    EXPECT_EQ(same.K, cam.K);
    EXPECT_EQ(same.name, cam.name);
  }
}

TEST(PerturbCamera, ChangesRotationAndTranslationByAboutSigma) {
  const std::vector<Camera> rig = MakeRingRig(RingRigOptions());
  const double sr = 0.004, st = 0.015;
  double sum_angle2 = 0.0, sum_t2 = 0.0;
  int n = 0;
  for (uint32_t seed = 0; seed < 500; ++seed) {
    for (const Camera& cam : rig) {
      const Camera p = PerturbCamera(cam, sr, st, seed * 31u + 7u);
      ASSERT_TRUE(p.Validate().ok()) << p.Validate().ToString();
      EXPECT_EQ(p.K, cam.K);
      EXPECT_EQ(p.dist, cam.dist);
      sum_angle2 += std::pow(AngleBetween(p.R, cam.R), 2);
      sum_t2 += (p.T - cam.T).squaredNorm();
      ++n;
    }
  }
  // Per-axis sigma: E|w|^2 = 3 sr^2. With 4000 draws the estimate of sigma has a relative
  // standard error of 1 / sqrt(2 * 3 * 4000) = 0.6%; 5% is eight of them.
  EXPECT_NEAR(std::sqrt(sum_angle2 / (3.0 * n)), sr, 0.05 * sr);
  EXPECT_NEAR(std::sqrt(sum_t2 / (3.0 * n)), st, 0.05 * st);

  // Deterministic per seed; different seeds differ.
  const Camera a = PerturbCamera(rig[0], sr, st, 5), b = PerturbCamera(rig[0], sr, st, 5);
  const Camera c = PerturbCamera(rig[0], sr, st, 6);
  EXPECT_EQ(a.R, b.R);
  EXPECT_EQ(a.T, b.T);
  EXPECT_GT(AngleBetween(a.R, c.R), 0.0);
  // Rotation only / translation only.
  const Camera r_only = PerturbCamera(rig[0], sr, 0.0, 9);
  EXPECT_EQ(r_only.T, rig[0].T);
  EXPECT_GT(AngleBetween(r_only.R, rig[0].R), 0.0);
  const Camera t_only = PerturbCamera(rig[0], 0.0, st, 9);
  EXPECT_EQ(t_only.R, rig[0].R);
  EXPECT_GT((t_only.T - rig[0].T).norm(), 0.0);
}

}  // namespace
}  // namespace mocap
