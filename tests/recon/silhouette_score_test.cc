#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "model/kinematics.h"
#include "recon/camera/rig.h"
#include "recon/fit/overlay.h"
#include "recon/fit/silhouette_score.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/synth/renderer.h"

namespace mocap {
namespace {

Camera SmallCamera(const std::string& name, int width, int height) {
  Mat3 K;
  K << 300, 0, (width - 1) / 2.0, 0, 300, (height - 1) / 2.0, 0, 0, 1;
  return Camera::LookAt(name, width, height, K, Vec3(0, -3, 1), Vec3(0, 0, 1));
}

// ---------------------------------------------------------------------------------------------
// Options, inputs and errors

TEST(SilhouetteTargetOptions, ValidateNamesTheField) {
  EXPECT_TRUE(SilhouetteTargetOptions().Validate().ok());
  SilhouetteTargetOptions o;
  o.search_scale = 0;
  EXPECT_NE(o.Validate().message().find("search_scale"), std::string::npos);
  o.search_scale = 17;
  EXPECT_FALSE(o.Validate().ok());
  o = SilhouetteTargetOptions();
  o.boundary_stride = 0;
  EXPECT_NE(o.Validate().message().find("boundary_stride"), std::string::npos);
  o = SilhouetteTargetOptions();
  o.contour_weight = -1;
  EXPECT_NE(o.Validate().message().find("contour_weight"), std::string::npos);
  o.contour_weight = std::nan("");
  EXPECT_FALSE(o.Validate().ok());
}

TEST(SilhouetteTarget, ErrorsNameTheCamera) {
  const Camera a = SmallCamera("01", 64, 48), b = SmallCamera("03", 1024, 1024);
  const cv::Mat ok_a = cv::Mat::zeros(48, 64, CV_8UC1);
  const cv::Mat wrong_size = cv::Mat::zeros(480, 640, CV_8UC1);

  auto r = SilhouetteTarget::Create({a, b}, {ok_a, wrong_size});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("camera 03"), std::string::npos) << r.status().ToString();
  EXPECT_NE(r.status().message().find("640x480"), std::string::npos) << r.status().ToString();
  EXPECT_NE(r.status().message().find("1024x1024"), std::string::npos) << r.status().ToString();

  r = SilhouetteTarget::Create({a, b}, {ok_a});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("2 cameras but 1 masks"), std::string::npos);

  r = SilhouetteTarget::Create({a}, {cv::Mat::zeros(48, 64, CV_8UC3)});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera 01"), std::string::npos) << r.status().ToString();
  EXPECT_NE(r.status().message().find("CV_8UC1"), std::string::npos) << r.status().ToString();

  r = SilhouetteTarget::Create({a}, {cv::Mat()});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera 01"), std::string::npos);

  Camera bad = a;
  bad.K(0, 0) = -1;
  r = SilhouetteTarget::Create({bad}, {ok_a});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("camera 01"), std::string::npos);

  r = SilhouetteTarget::Create({}, {});
  EXPECT_FALSE(r.ok());

  SilhouetteTargetOptions o;
  o.search_scale = 0;
  r = SilhouetteTarget::Create({a}, {ok_a}, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("search_scale"), std::string::npos);
}

// ---------------------------------------------------------------------------------------------
// Distance transforms and contour pixels

// A disc of pixel centres within `radius` of `centre`.
cv::Mat Disc(int width, int height, const Eigen::Vector2d& centre, double radius) {
  cv::Mat m = cv::Mat::zeros(height, width, CV_8UC1);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      if ((Eigen::Vector2d(x, y) - centre).norm() <= radius) m.at<uint8_t>(y, x) = 1;
    }
  }
  return m;
}

TEST(SilhouetteTarget, DistanceTransformsOfADisc) {
  const int w = 200, h = 160;
  const Eigen::Vector2d c(90.3, 70.6);
  const double R = 40;
  const cv::Mat disc = Disc(w, h, c, R);
  auto target = SilhouetteTarget::Create({SmallCamera("00", w, h)}, {disc});
  ASSERT_TRUE(target.ok()) << target.status().ToString();
  // The distance to a pixel-sampled disc is that to the true circle up to the sampling of its
  // edge: the nearest pixel centre inside lies within one pixel diagonal (1.41 px) of the circle
  // point nearest the query, and never outside the circle. Bilinear interpolation between pixel
  // centres of a 1-Lipschitz function adds at most 0.5 px more. Measured worst case: 0.61 px.
  const double kTolerance = 1.0;
  double worst = 0;
  for (int k = 0; k < 24; ++k) {
    const double angle = 2 * kPi * k / 24 + 0.1;
    const Eigen::Vector2d dir(std::cos(angle), std::sin(angle));
    for (double r : {R + 3.3, R + 12.7, R + 25.1}) {
      const Eigen::Vector2d p = c + r * dir;
      if (p.x() < 0 || p.y() < 0 || p.x() > w - 1 || p.y() > h - 1) continue;
      const double d = target->DistanceToForeground(0, p);
      EXPECT_GE(d, r - R - 1e-4) << "never nearer than the circle";
      EXPECT_NEAR(d, r - R, kTolerance) << p.transpose();
      EXPECT_NEAR(target->DistanceToBackground(0, p), 0.0, 1e-12);
      worst = std::max(worst, std::abs(d - (r - R)));
    }
    for (double r : {0.0, 11.9, 27.4, R - 3.6}) {
      const Eigen::Vector2d p = c + r * dir;
      const double d = target->DistanceToBackground(0, p);
      EXPECT_NEAR(d, R - r, kTolerance) << p.transpose();
      EXPECT_NEAR(target->DistanceToForeground(0, p), 0.0, 1e-12);
      worst = std::max(worst, std::abs(d - (R - r)));
    }
  }
  RecordProperty("worst_disc_distance_error_px", std::to_string(worst));
  // Outside the image is background; the distance to the disc adds the way to the image.
  EXPECT_EQ(target->DistanceToBackground(0, Eigen::Vector2d(-5, 70)), 0.0);
  EXPECT_NEAR(target->DistanceToForeground(0, Eigen::Vector2d(-5, 70.6)), c.x() - R + 5,
              kTolerance);

  // Contour pixels: exactly the foreground pixels with a background 4-neighbour, in raster
  // order, every boundary_stride-th.
  std::vector<Eigen::Vector2d> expected;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      if (!disc.at<uint8_t>(y, x)) continue;
      if (!disc.at<uint8_t>(y, x - 1) || !disc.at<uint8_t>(y, x + 1) ||
          !disc.at<uint8_t>(y - 1, x) || !disc.at<uint8_t>(y + 1, x)) {
        expected.emplace_back(x, y);
      }
    }
  }
  const auto& boundary = target->BoundaryPixels(0);  // default stride 4
  ASSERT_EQ(boundary.size(), (expected.size() + 3) / 4);
  for (size_t i = 0; i < boundary.size(); ++i) EXPECT_EQ(boundary[i], expected[4 * i]);
  for (const auto& p : boundary) {
    EXPECT_LE((p - c).norm(), R);
    EXPECT_GT((p - c).norm(), R - 1.5);
  }
}

TEST(SilhouetteTarget, DistancesAreExactEuclideanAndBilinear) {
  const int w = 100, h = 80;
  cv::Mat m = cv::Mat::zeros(h, w, CV_8UC1);
  m.at<uint8_t>(40, 50) = 255;
  auto target = SilhouetteTarget::Create({SmallCamera("00", w, h)}, {m});
  ASSERT_TRUE(target.ok());
  // Float distance images: 1e-5 relative.
  EXPECT_NEAR(target->DistanceToForeground(0, Eigen::Vector2d(53, 44)), 5.0, 1e-4);
  EXPECT_NEAR(target->DistanceToForeground(0, Eigen::Vector2d(50, 40)), 0.0, 1e-6);
  // Halfway between (53, 44) at 5 and (54, 44) at sqrt(32).
  EXPECT_NEAR(target->DistanceToForeground(0, Eigen::Vector2d(53.5, 44)),
              0.5 * (5.0 + std::sqrt(32.0)), 1e-4);
  EXPECT_NEAR(target->DistanceToBackground(0, Eigen::Vector2d(50, 40)), 1.0, 1e-4);
  // Background reaches to the image border and beyond: the nearest background of a pixel in the
  // corner is the outside.
  cv::Mat full(h, w, CV_8UC1, cv::Scalar(255));
  auto all = SilhouetteTarget::Create({SmallCamera("00", w, h)}, {full});
  ASSERT_TRUE(all.ok());
  EXPECT_NEAR(all->DistanceToBackground(0, Eigen::Vector2d(0, 0)), 1.0, 1e-4);
  EXPECT_NEAR(all->DistanceToBackground(0, Eigen::Vector2d(9, 40)), 10.0, 1e-4);
  EXPECT_NEAR(all->DistanceToBackground(0, Eigen::Vector2d(50, 40)), 40.0, 1e-4);
  // No foreground at all: the diagonal everywhere.
  auto none = SilhouetteTarget::Create({SmallCamera("00", w, h)}, {cv::Mat::zeros(h, w, CV_8UC1)});
  ASSERT_TRUE(none.ok());
  EXPECT_NEAR(none->DistanceToForeground(0, Eigen::Vector2d(50, 40)), std::hypot(w, h), 1e-3);
  EXPECT_TRUE(none->BoundaryPixels(0).empty());
}

// The search-resolution mask, from its definition: a coarse pixel is foreground when at least
// half of its block (cut off by the image border) is.
cv::Mat ReferenceDownscale(const cv::Mat& mask, int scale) {
  const int w = (mask.cols + scale - 1) / scale, h = (mask.rows + scale - 1) / scale;
  cv::Mat out(h, w, CV_8UC1);
  for (int by = 0; by < h; ++by) {
    for (int bx = 0; bx < w; ++bx) {
      int count = 0, total = 0;
      for (int y = by * scale; y < std::min(mask.rows, (by + 1) * scale); ++y) {
        for (int x = bx * scale; x < std::min(mask.cols, (bx + 1) * scale); ++x) {
          count += mask.at<uint8_t>(y, x) ? 1 : 0;
          ++total;
        }
      }
      out.at<uint8_t>(by, bx) = 2 * count >= total ? 255 : 0;
    }
  }
  return out;
}

TEST(SilhouetteTarget, SearchMasksFollowTheirDefinition) {
  std::mt19937 rng(11);
  // Sizes that are and are not multiples of the scale; blobs anywhere, at the borders too.
  for (const auto& [w, h] : {std::pair{256, 192}, std::pair{203, 157}, std::pair{64, 61}}) {
    for (int scale : {2, 3, 4, 5}) {
      for (int trial = 0; trial < 4; ++trial) {
        cv::Mat mask(h, w, CV_8UC1, cv::Scalar(0));
        std::uniform_int_distribution<int> px(-10, w + 10), py(-10, h + 10), pr(1, 30);
        for (int b = 0; b < 1 + trial * 3; ++b) {
          cv::circle(mask, {px(rng), py(rng)}, pr(rng), cv::Scalar(255), cv::FILLED);
        }
        if (trial == 3) mask.setTo(cv::Scalar(0));  // no foreground at all
        SilhouetteTargetOptions o;
        o.search_scale = scale;
        auto target = SilhouetteTarget::Create({SmallCamera("c", w, h)}, {mask}, o);
        ASSERT_TRUE(target.ok()) << target.status().ToString();
        const cv::Mat expected = ReferenceDownscale(mask, scale);
        const cv::Mat& got = target->search_mask(0);
        ASSERT_EQ(got.size(), expected.size()) << w << "x" << h << " scale " << scale;
        EXPECT_EQ(cv::countNonZero(got != expected), 0)
            << w << "x" << h << " scale " << scale << " trial " << trial;
      }
    }
  }
}

TEST(DownscaleCamera, CoarsePixelCentresAreBlockCentres) {
  const Camera cam = SmallCamera("00", 1021, 767);
  const Camera small = DownscaleCamera(cam, 4);
  EXPECT_EQ(small.width, 256);  // ceil(1021 / 4)
  EXPECT_EQ(small.height, 192);
  const Vec3 p(0.21, 0.1, 1.3);
  Eigen::Vector2d a, b;
  ASSERT_TRUE(cam.Project(p, &a));
  ASSERT_TRUE(small.Project(p, &b));
  // Full-res pixel centres 0..3 make coarse pixel 0, whose centre is full-res 1.5.
  EXPECT_LT((a - (4 * b + Eigen::Vector2d(1.5, 1.5))).norm(), 1e-9);
}

// A closed UV sphere (outward triangles).
TriMesh UvSphere(const Vec3& centre, double radius, int rings, int segments) {
  TriMesh m;
  m.V.resize(2 + (rings - 1) * segments, 3);
  m.V.row(0) = (centre + Vec3(0, 0, radius)).transpose();
  for (int i = 1; i < rings; ++i) {
    const double theta = kPi * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2 * kPi * j / segments;
      const Vec3 p(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                   std::cos(theta));
      m.V.row(1 + (i - 1) * segments + j) = (centre + radius * p).transpose();
    }
  }
  const int south = m.num_vertices() - 1;
  m.V.row(south) = (centre - Vec3(0, 0, radius)).transpose();
  std::vector<Eigen::Vector3i> f;
  auto at = [&](int i, int j) { return 1 + (i - 1) * segments + (j % segments); };
  for (int j = 0; j < segments; ++j) f.emplace_back(0, at(1, j), at(1, j + 1));
  for (int i = 1; i < rings - 1; ++i) {
    for (int j = 0; j < segments; ++j) {
      f.emplace_back(at(i, j), at(i + 1, j), at(i + 1, j + 1));
      f.emplace_back(at(i, j), at(i + 1, j + 1), at(i, j + 1));
    }
  }
  for (int j = 0; j < segments; ++j) f.emplace_back(south, at(rings - 1, j + 1), at(rings - 1, j));
  m.F.resize(f.size(), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(i) = f[i].transpose();
  return m;
}

// A sphere seen straight on against a disc mask of another radius: the contours are concentric
// circles, so the symmetric contour distance is the difference of the radii and the IoU the
// squared ratio of the radii.
TEST(ScoreMesh, ConcentricCirclesGiveTheirDistance) {
  const int w = 200, h = 160;
  const Camera cam = SmallCamera("00", w, h);
  const TriMesh sphere = UvSphere(Vec3(0, 0, 1), 0.3, 32, 64);
  const double r_model = 300 * std::tan(std::asin(0.3 / 3.0));  // 30.15 px
  for (double dr : {-6.0, 0.0, 4.0, 10.0}) {
    const double r_mask = r_model + dr;
    const cv::Mat disc = Disc(w, h, Eigen::Vector2d(99.5, 79.5), r_mask);
    SilhouetteTargetOptions o;
    o.search_scale = 2;
    auto target = SilhouetteTarget::Create({cam}, {disc}, o);
    ASSERT_TRUE(target.ok());
    const double iou = std::pow(std::min(r_model, r_mask) / std::max(r_model, r_mask), 2);
    // Full resolution: both contours are pixel samplings of circles, each within ~0.5 px of
    // its circle; 0.6 px covers that. The areas of discs of 25-40 px radius are within 1%.
    const SilhouetteScore full = ScoreMesh(*target, sphere, ScoreResolution::kFull);
    EXPECT_NEAR(full.view_contour_distance[0], std::abs(dr), 0.6) << dr;
    EXPECT_NEAR(full.view_iou[0], iou, 0.02) << dr;
    // Half resolution: contours within a coarse pixel (2 px) of the circles.
    const SilhouetteScore half = ScoreMesh(*target, sphere, ScoreResolution::kSearch);
    EXPECT_NEAR(half.view_contour_distance[0], std::abs(dr), 1.2) << dr;
    EXPECT_NEAR(half.view_iou[0], iou, 0.04) << dr;
    EXPECT_NEAR(full.cost, 1 - full.view_iou[0] + 0.01 * full.view_contour_distance[0], 1e-12);
  }
}

// ---------------------------------------------------------------------------------------------
// Scoring a template body seen by the default ring of 8 cameras (1024 x 1024)

class BodyScoreTest : public testing::Test {
 protected:
  struct Scene {
    BodyModel body;
    std::vector<Camera> cameras;
    Eigen::VectorXd truth;
    std::vector<cv::Mat> masks;  // rendered by Embree ray casting (SceneRenderer)
  };

  static void SetUpTestSuite() {
    auto body = MakeTemplateBody();
    ASSERT_TRUE(body.ok()) << body.status().ToString();
    scene_ = new Scene;
    scene_->body = std::move(body).value();
    scene_->cameras = MakeRingRig(RingRigOptions());
    Eigen::VectorXd q = scene_->body.RestPose();
    const Skeleton& sk = scene_->body.skeleton;
    // A pose with bent limbs, so that the contours have concave parts.
    q[3] = Deg(20);  // yaw
    q[sk.dof_offset(sk.Find("left_elbow"))] = Deg(60);
    q[sk.dof_offset(sk.Find("right_shoulder")) + 1] = Deg(40);
    q[sk.dof_offset(sk.Find("left_knee"))] = Deg(30);
    scene_->truth = q;
    auto renderer = SceneRenderer::Create(scene_->cameras, scene_->body.rest_mesh,
                                          scene_->body.part_labels, RenderOptions());
    ASSERT_TRUE(renderer.ok()) << renderer.status().ToString();
    std::vector<RenderedView> views;
    ASSERT_TRUE((*renderer)->Render(scene_->body.PosedVertices(q), 1.0, &views).ok());
    for (const RenderedView& v : views) scene_->masks.push_back(v.mask);
  }
  static void TearDownTestSuite() {
    delete scene_;
    scene_ = nullptr;
  }

  static SilhouetteTarget Target(const SilhouetteTargetOptions& o = {}) {
    auto t = SilhouetteTarget::Create(scene_->cameras, scene_->masks, o);
    EXPECT_TRUE(t.ok()) << t.status().ToString();
    return std::move(t).value();
  }
  static TriMesh Posed(const Eigen::VectorXd& q) { return scene_->body.PosedMesh(q); }
  static Eigen::VectorXd Shifted(double dx) {
    Eigen::VectorXd q = scene_->truth;
    q[0] += dx;
    return q;
  }
  static Eigen::VectorXd Yawed(double degrees) {
    Eigen::VectorXd q = scene_->truth;
    q[3] += Deg(degrees);
    return q;
  }

  static Scene* scene_;
};
BodyScoreTest::Scene* BodyScoreTest::scene_ = nullptr;

TEST_F(BodyScoreTest, TruthPoseExplainsTheMasks) {
  const SilhouetteTarget target = Target();
  const TriMesh mesh = Posed(scene_->truth);
  // Full resolution: the masks and the model masks sample the same mesh at the same pixel
  // centres (Embree rays there, the rasteriser here), so they differ only where a centre lies
  // within float rounding of a triangle edge. Measured: at most 4 of ~6000 pixels differ
  // (IoU > 0.9993), distances below 0.0001 px.
  const SilhouetteScore full = ScoreMesh(target, mesh, ScoreResolution::kFull);
  ASSERT_EQ(full.view_iou.size(), 8u);
  for (int v = 0; v < 8; ++v) {
    EXPECT_GT(full.view_iou[v], 0.999) << "view " << v;
    EXPECT_LT(full.view_contour_distance[v], 0.05) << "view " << v;
  }
  EXPECT_GT(full.min_iou, 0.999);
  EXPECT_LT(full.cost, 0.002);
  // Search resolution (4x coarser): the observed masks are reduced by block majority, the model
  // is sampled at block centres; limbs 8-12 coarse pixels wide lose or gain a pixel along their
  // edges. Measured: IoU >= 0.971, distance <= 0.32 full-res px.
  const SilhouetteScore search = ScoreMesh(target, mesh, ScoreResolution::kSearch);
  for (int v = 0; v < 8; ++v) {
    EXPECT_GT(search.view_iou[v], 0.94) << "view " << v;
    EXPECT_LT(search.view_contour_distance[v], 0.8) << "view " << v;
  }
  RecordProperty("truth_search_mean_iou", std::to_string(search.mean_iou));
  RecordProperty("truth_search_mean_contour_px", std::to_string(search.mean_contour_distance));
}

TEST_F(BodyScoreTest, OffsetPosesScoreMonotonicallyWorse) {
  const SilhouetteTarget target = Target();
  for (ScoreResolution res : {ScoreResolution::kFull, ScoreResolution::kSearch}) {
    SCOPED_TRACE(res == ScoreResolution::kFull ? "full" : "search");
    SilhouetteScore previous = ScoreMesh(target, Posed(scene_->truth), res);
    for (double dx : {0.01, 0.02, 0.04, 0.08, 0.16, 0.32}) {
      const SilhouetteScore s = ScoreMesh(target, Posed(Shifted(dx)), res);
      EXPECT_GT(s.cost, previous.cost) << "shift " << dx;
      EXPECT_LT(s.mean_iou, previous.mean_iou) << "shift " << dx;
      EXPECT_GT(s.mean_contour_distance, previous.mean_contour_distance) << "shift " << dx;
      previous = s;
    }
    previous = ScoreMesh(target, Posed(scene_->truth), res);
    for (double deg : {2.0, 5.0, 10.0, 20.0, 40.0}) {
      const SilhouetteScore s = ScoreMesh(target, Posed(Yawed(deg)), res);
      EXPECT_GT(s.cost, previous.cost) << "yaw " << deg;
      EXPECT_LT(s.mean_iou, previous.mean_iou) << "yaw " << deg;
      previous = s;
    }
    // A limb alone: the left arm raised away from where it is.
    const Skeleton& sk = scene_->body.skeleton;
    previous = ScoreMesh(target, Posed(scene_->truth), res);
    for (double deg : {5.0, 10.0, 20.0, 40.0}) {
      Eigen::VectorXd q = scene_->truth;
      q[sk.dof_offset(sk.Find("left_shoulder"))] += Deg(deg);
      const SilhouetteScore s = ScoreMesh(target, Posed(q), res);
      EXPECT_GT(s.cost, previous.cost) << "abduction " << deg;
      EXPECT_LT(s.mean_iou, previous.mean_iou) << "abduction " << deg;
      previous = s;
    }
  }
}

TEST_F(BodyScoreTest, SearchAndFullResolutionAgree) {
  const SilhouetteTarget target = Target();
  std::vector<Eigen::VectorXd> poses = {scene_->truth, Shifted(0.03), Shifted(0.1), Yawed(8),
                                        Yawed(-25)};
  double worst_iou = 0, worst_distance = 0;
  for (const Eigen::VectorXd& q : poses) {
    const TriMesh mesh = Posed(q);
    const SilhouetteScore full = ScoreMesh(target, mesh, ScoreResolution::kFull);
    const SilhouetteScore search = ScoreMesh(target, mesh, ScoreResolution::kSearch);
    for (int v = 0; v < 8; ++v) {
      worst_iou = std::max(worst_iou, std::abs(full.view_iou[v] - search.view_iou[v]));
      worst_distance = std::max(worst_distance, std::abs(full.view_contour_distance[v] -
                                                         search.view_contour_distance[v]));
    }
    // Means over 8 views average out the per-view sampling.
    EXPECT_NEAR(search.mean_iou, full.mean_iou, 0.04);
    EXPECT_NEAR(search.mean_contour_distance, full.mean_contour_distance, 0.75);
  }
  // Per view: a 4x coarser pixel grid moves each contour by up to half a coarse pixel (2 full-res
  // px), and the body's limbs are only 2 to 4 coarse pixels wide. Measured: IoU 0.029, distance
  // 0.32 px; the bounds leave twice that.
  EXPECT_LT(worst_iou, 0.06);
  EXPECT_LT(worst_distance, 1.0);
  RecordProperty("worst_view_iou_difference", std::to_string(worst_iou));
  RecordProperty("worst_view_distance_difference_px", std::to_string(worst_distance));
}

// The overlap-only score gives ScoreMesh's IoUs exactly, with no contour distances, whether it
// comes before the contour distances are made (a fresh target) or after.
TEST_F(BodyScoreTest, OverlapOnlyScoreGivesTheSameIoU) {
  for (ScoreResolution res : {ScoreResolution::kFull, ScoreResolution::kSearch}) {
    for (const Eigen::VectorXd& q : {scene_->truth, Shifted(0.05), Yawed(-25)}) {
      const TriMesh mesh = Posed(q);
      const SilhouetteTarget fresh = Target();
      const SilhouetteScore first = ScoreMeshOverlap(fresh, mesh, res);
      const SilhouetteScore full = ScoreMesh(fresh, mesh, res);
      const SilhouetteScore after = ScoreMeshOverlap(fresh, mesh, res);
      ASSERT_EQ(first.view_iou.size(), 8u);
      EXPECT_EQ(first.view_iou, full.view_iou);
      EXPECT_EQ(after.view_iou, full.view_iou);
      EXPECT_EQ(first.mean_iou, full.mean_iou);
      EXPECT_EQ(first.min_iou, full.min_iou);
      EXPECT_TRUE(first.view_contour_distance.empty());
      EXPECT_EQ(first.mean_contour_distance, 0.0);
      EXPECT_EQ(first.cost, 1.0 - first.mean_iou);
      EXPECT_GT(full.mean_contour_distance, 0.0);
    }
  }
}

TEST_F(BodyScoreTest, RasterAndEmbreeMasksAgree) {
  SilhouetteTargetOptions raster_o, embree_o, no_cull_o;
  embree_o.renderer = ModelMaskRenderer::kEmbree;
  no_cull_o.cull_back_faces = false;
  const SilhouetteTarget raster = Target(raster_o), embree = Target(embree_o),
                         no_cull = Target(no_cull_o);
  for (const Eigen::VectorXd& q : {scene_->truth, Shifted(0.05), Yawed(15)}) {
    const TriMesh mesh = Posed(q);
    for (ScoreResolution res : {ScoreResolution::kSearch, ScoreResolution::kFull}) {
      for (int v = 0; v < 8; ++v) {
        const cv::Mat a = RenderModelMask(raster, v, mesh, res);
        const cv::Mat b = RenderModelMask(embree, v, mesh, res);
        const cv::Mat c = RenderModelMask(no_cull, v, mesh, res);
        ASSERT_EQ(a.size(), b.size());
        ASSERT_GT(cv::countNonZero(a), 100);
        // Both sample pixel centres: they may differ only at centres within float rounding of
        // an edge (Embree intersects in float). Measured: at most 4 pixels of 370 (search) or
        // 5900 (full). The silhouette filled from the contour of the camera-facing faces covers
        // the same centres as every face drawn, up to centres exactly on an edge in fixed point.
        // Measured: none differ.
        const int area = cv::countNonZero(a);
        EXPECT_LE(cv::countNonZero(a != b), 0.002 * area + 3) << "view " << v;
        EXPECT_LE(cv::countNonZero(a != c), 2) << "view " << v;
      }
      const SilhouetteScore sa = ScoreMesh(raster, mesh, res), sb = ScoreMesh(embree, mesh, res);
      EXPECT_NEAR(sa.mean_iou, sb.mean_iou, 1e-3);
    }
  }
  // The full-resolution model mask is the mesh rasteriser's silhouette, up to pixel centres
  // within rounding of an edge, which the two rasterisers may decide differently: isolated
  // pixels on the outline. Measured: 2 on the earlier template, 3 on the current one (single
  // outline pixels, 4 or 5 of their 8 neighbours inside), of about 5,900.
  const TriMesh mesh = Posed(scene_->truth);
  const cv::Mat reference = RasteriseSilhouette(scene_->cameras[2], mesh);
  const cv::Mat mine = RenderModelMask(no_cull, 2, mesh, ScoreResolution::kFull);
  EXPECT_LE(cv::countNonZero(reference != mine), 4);
}

TEST_F(BodyScoreTest, ConcurrentCallsGiveTheSequentialResults) {
  for (ModelMaskRenderer renderer : {ModelMaskRenderer::kRaster, ModelMaskRenderer::kEmbree}) {
    SilhouetteTargetOptions o;
    o.renderer = renderer;
    const SilhouetteTarget target = Target(o);
    std::vector<TriMesh> meshes;
    for (int i = 0; i < 12; ++i) meshes.push_back(Posed(i % 2 ? Shifted(0.01 * i) : Yawed(i)));
    std::vector<SilhouetteScore> sequential, parallel(meshes.size());
    for (const TriMesh& m : meshes) sequential.push_back(ScoreMesh(target, m));
#pragma omp parallel for num_threads(4) schedule(dynamic, 1)
    for (int i = 0; i < static_cast<int>(meshes.size()); ++i) {
      parallel[i] = ScoreMesh(target, meshes[i]);
    }
    for (size_t i = 0; i < meshes.size(); ++i) {
      EXPECT_EQ(parallel[i].view_iou, sequential[i].view_iou) << i;
      EXPECT_EQ(parallel[i].view_contour_distance, sequential[i].view_contour_distance) << i;
      EXPECT_EQ(parallel[i].cost, sequential[i].cost) << i;
    }
    // The scores differ between candidates: a scratch mixed up between threads would show.
    EXPECT_NE(sequential[0].cost, sequential[1].cost);
  }
}

TEST_F(BodyScoreTest, MissingOrBrokenModelsScoreWorst) {
  const SilhouetteTarget target = Target();
  const double diagonal = std::hypot(1024, 1024);
  TriMesh far = Posed(scene_->truth);
  far.V.col(2).array() += 50.0;  // far above every camera's view
  TriMesh broken = Posed(scene_->truth);
  broken.F(7, 1) = broken.num_vertices();  // out of range
  for (const TriMesh& mesh : {TriMesh(), far, broken}) {
    for (ScoreResolution res : {ScoreResolution::kSearch, ScoreResolution::kFull}) {
      const SilhouetteScore s = ScoreMesh(target, mesh, res);
      EXPECT_EQ(s.mean_iou, 0.0);
      EXPECT_EQ(s.min_iou, 0.0);
      EXPECT_NEAR(s.mean_contour_distance, diagonal, 1e-9);
      EXPECT_NEAR(s.cost, 1.0 + 0.01 * diagonal, 1e-9);
    }
  }
  // The worst real candidate still scores below a missing model.
  EXPECT_LT(ScoreMesh(target, Posed(Shifted(0.5))).cost, ScoreMesh(target, far).cost);
}

TEST(ScoreMesh, EmptyMasksAndEmptyModelAgree) {
  const Camera cam = SmallCamera("00", 64, 48);
  auto target = SilhouetteTarget::Create({cam}, {cv::Mat::zeros(48, 64, CV_8UC1)});
  ASSERT_TRUE(target.ok());
  const SilhouetteScore s = ScoreMesh(*target, TriMesh());
  EXPECT_EQ(s.mean_iou, 1.0);
  EXPECT_EQ(s.mean_contour_distance, 0.0);
  EXPECT_EQ(s.cost, 0.0);
}

// Overlapping triangles, some facing the camera and some turned away, none sharing an edge: the
// contour fill must give the union of the facing ones, whatever overlaps whatever.
TEST(ScoreMesh, ContourFillOfATriangleSoup) {
  const Camera cam = SmallCamera("00", 160, 120);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-0.5, 0.5), depth(-0.3, 0.3);
  TriMesh soup, facing;
  soup.V.resize(3 * 60, 3);
  soup.F.resize(60, 3);
  std::vector<int> facing_faces;
  for (int f = 0; f < 60; ++f) {
    Vec3 p[3];
    const Vec3 centre(pos(rng), depth(rng), 1.0 + pos(rng));
    for (Vec3& q : p) q = centre + 0.3 * Vec3(pos(rng), pos(rng), pos(rng));
    const Vec3 n = (p[1] - p[0]).cross(p[2] - p[0]);
    const bool towards = n.dot(cam.Centre() - p[0]) > 0;
    const bool want_facing = f % 3 != 0;
    if (towards != want_facing) std::swap(p[1], p[2]);
    for (int k = 0; k < 3; ++k) soup.V.row(3 * f + k) = p[k].transpose();
    soup.F.row(f) << 3 * f, 3 * f + 1, 3 * f + 2;
    if (want_facing) facing_faces.push_back(f);
  }
  facing.V = soup.V;
  facing.F.resize(facing_faces.size(), 3);
  for (size_t i = 0; i < facing_faces.size(); ++i) facing.F.row(i) = soup.F.row(facing_faces[i]);

  const cv::Mat blank = cv::Mat::zeros(120, 160, CV_8UC1);
  SilhouetteTargetOptions cull, all;
  cull.search_scale = 1;
  all.search_scale = 1;
  all.cull_back_faces = false;
  auto tc = SilhouetteTarget::Create({cam}, {blank}, cull);
  auto ta = SilhouetteTarget::Create({cam}, {blank}, all);
  ASSERT_TRUE(tc.ok() && ta.ok());
  const cv::Mat filled = RenderModelMask(*tc, 0, soup, ScoreResolution::kFull);
  const cv::Mat reference = RasteriseSilhouette(cam, facing);
  ASSERT_GT(cv::countNonZero(reference), 2000);
  // Identical up to pixel centres within 1/256 px of an edge (fixed-point snapping): 3 allowed.
  EXPECT_LE(cv::countNonZero(filled != reference), 3);
  // Without culling every face is drawn.
  const cv::Mat drawn = RenderModelMask(*ta, 0, soup, ScoreResolution::kFull);
  EXPECT_LE(cv::countNonZero(drawn != RasteriseSilhouette(cam, soup)), 3);
  EXPECT_GT(cv::countNonZero(drawn), cv::countNonZero(filled) + 100);
}

// ---------------------------------------------------------------------------------------------
// Overlays

cv::Vec3b Bgr(const cv::Scalar& s) {
  return cv::Vec3b(static_cast<uint8_t>(s[0]), static_cast<uint8_t>(s[1]),
                   static_cast<uint8_t>(s[2]));
}

TEST(DrawFitOverlay, DrawsOutlineSkeletonAndMaskContour) {
  const Camera cam = SmallCamera("00", 200, 160);
  const TriMesh sphere = UvSphere(Vec3(0, 0, 1), 0.3, 24, 48);
  // Joints on the sphere's centre line, in front of it (towards the camera at y = -3).
  Points3 joints(3, 3);
  joints << 0.0, -0.5, 1.15,  //
      0.0, -0.5, 0.85,        //
      0.05, -0.5, 1.0;
  const std::vector<std::pair<int, int>> bones = {{0, 1}, {0, 7}, {-1, 2}};  // two out of range
  // The observed mask: a rectangle around the sphere's projection.
  cv::Mat mask = cv::Mat::zeros(160, 200, CV_8UC1);
  mask(cv::Rect(30, 20, 140, 120)).setTo(255);
  const cv::Mat image(160, 200, CV_8UC3, cv::Scalar(40, 40, 40));
  const OverlayOptions o;
  const cv::Mat out = DrawFitOverlay(image, cam, sphere, joints, bones, mask, o);
  ASSERT_EQ(out.type(), CV_8UC3);
  ASSERT_EQ(out.size(), image.size());
  const cv::Vec3b grey(40, 40, 40);

  // Joint dots at the projected joints.
  for (int j = 0; j < 3; ++j) {
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.Project(joints.row(j).transpose(), &px));
    EXPECT_EQ(out.at<cv::Vec3b>(static_cast<int>(std::lround(px.y())),
                                static_cast<int>(std::lround(px.x()))),
              Bgr(o.joint_colour))
        << "joint " << j;
  }
  // The bone between joints 0 and 1: its middle, away from the dots.
  Eigen::Vector2d a, b;
  ASSERT_TRUE(cam.Project(joints.row(0).transpose(), &a));
  ASSERT_TRUE(cam.Project(joints.row(1).transpose(), &b));
  const Eigen::Vector2d mid = 0.5 * (a + b);
  EXPECT_EQ(out.at<cv::Vec3b>(static_cast<int>(std::lround(mid.y())),
                              static_cast<int>(std::lround(mid.x()))),
            Bgr(o.bone_colour));
  // Mask contour: the rectangle's border rows and columns, away from everything else.
  EXPECT_EQ(out.at<cv::Vec3b>(20, 100), Bgr(o.mask_colour));
  EXPECT_EQ(out.at<cv::Vec3b>(139, 100), Bgr(o.mask_colour));
  EXPECT_EQ(out.at<cv::Vec3b>(80, 30), Bgr(o.mask_colour));
  EXPECT_EQ(out.at<cv::Vec3b>(80, 169), Bgr(o.mask_colour));
  // Model outline: the silhouette's contour pixels are drawn in the model colour, and every
  // model-coloured pixel lies on that contour.
  const cv::Mat sil = RasteriseSilhouette(cam, sphere);
  int contour = 0, drawn = 0;
  for (int y = 1; y < sil.rows - 1; ++y) {
    for (int x = 1; x < sil.cols - 1; ++x) {
      const bool on_contour =
          sil.at<uint8_t>(y, x) && (!sil.at<uint8_t>(y, x - 1) || !sil.at<uint8_t>(y, x + 1) ||
                                    !sil.at<uint8_t>(y - 1, x) || !sil.at<uint8_t>(y + 1, x));
      const bool green = out.at<cv::Vec3b>(y, x) == Bgr(o.model_colour);
      contour += on_contour;
      drawn += on_contour && green;
      if (green) {
        EXPECT_TRUE(on_contour) << x << ", " << y;
      }
    }
  }
  ASSERT_GT(contour, 100);
  // Joint dots and the bone do not reach the outline (they lie inside the sphere's image).
  EXPECT_EQ(drawn, contour);
  // Inside the sphere away from the skeleton, and outside the rectangle: untouched.
  Eigen::Vector2d centre;
  ASSERT_TRUE(cam.Project(Vec3(-0.15, 0, 1), &centre));
  EXPECT_EQ(out.at<cv::Vec3b>(static_cast<int>(centre.y()), static_cast<int>(centre.x())), grey);
  EXPECT_EQ(out.at<cv::Vec3b>(5, 5), grey);
  EXPECT_EQ(out.at<cv::Vec3b>(150, 190), grey);
  // The input is not modified.
  EXPECT_EQ(cv::countNonZero(image.reshape(1) != 40), 0);
}

TEST(DrawFitOverlay, GrayThumbnailsAndBadInput) {
  const Camera cam = SmallCamera("00", 200, 160);
  const TriMesh sphere = UvSphere(Vec3(0, 0, 1), 0.3, 12, 24);
  Points3 joints(1, 3);
  joints << 0.0, -0.5, 1.0;
  // A half-size gray image: drawn in colour, with the camera scaled to it.
  const cv::Mat thumb(80, 100, CV_8UC1, cv::Scalar(0));
  const cv::Mat out = DrawFitOverlay(thumb, cam, sphere, joints, {});
  ASSERT_EQ(out.type(), CV_8UC3);
  ASSERT_EQ(out.size(), thumb.size());
  Eigen::Vector2d px;
  ASSERT_TRUE(cam.Project(joints.row(0).transpose(), &px));
  const Eigen::Vector2d half = (px + Eigen::Vector2d(0.5, 0.5)) / 2 - Eigen::Vector2d(0.5, 0.5);
  EXPECT_EQ(out.at<cv::Vec3b>(static_cast<int>(std::lround(half.y())),
                              static_cast<int>(std::lround(half.x()))),
            Bgr(OverlayOptions().joint_colour));
  // The sphere's outline is about half as long as at full size.
  cv::Mat green;
  cv::inRange(out, cv::Scalar(0, 255, 0), cv::Scalar(0, 255, 0), green);
  const double r_px = 300 * std::tan(std::asin(0.3 / 3.0)) / 2;  // apparent radius, thumbnail
  EXPECT_NEAR(cv::countNonZero(green), 2 * kPi * r_px, 0.35 * 2 * kPi * r_px);

  EXPECT_TRUE(DrawFitOverlay(cv::Mat(), cam, sphere, joints, {}).empty());
  EXPECT_TRUE(DrawFitOverlay(cv::Mat(80, 100, CV_32FC1), cam, sphere, joints, {}).empty());
  OverlayOptions bad;
  bad.line_thickness = 0;
  EXPECT_FALSE(bad.Validate().ok());
  EXPECT_TRUE(DrawFitOverlay(thumb, cam, sphere, joints, {}, cv::Mat(), bad).empty());
  // A mesh with a broken face draws no outline, but the rest.
  TriMesh broken = sphere;
  broken.F(0, 0) = 10000;
  const cv::Mat no_outline = DrawFitOverlay(thumb, cam, broken, joints, {});
  cv::inRange(no_outline, cv::Scalar(0, 255, 0), cv::Scalar(0, 255, 0), green);
  EXPECT_EQ(cv::countNonZero(green), 0);
}

}  // namespace
}  // namespace mocap
