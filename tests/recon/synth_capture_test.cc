#include <gtest/gtest.h>

#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "model/body_template.h"
#include "model/canonical_skeleton.h"
#include "model/gltf_io.h"
#include "model/mesh_io.h"
#include "recon/camera/calibration_io.h"
#include "recon/synth/capture_check.h"
#include "recon/synth/synth_capture.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

// The walker stays on the floor: the lowest truth vertex of each of the first `frames` frames
// within 3 cm of z = 0.
void ExpectOnTheFloor(const fs::path& out, int frames, const std::string& what) {
  for (int f = 0; f < frames; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "truth/meshes/%06d.ply", f);
    auto mesh = ReadMesh(out / name);
    ASSERT_TRUE(mesh.ok()) << what << ": " << mesh.status().ToString();
    EXPECT_NEAR(mesh->V.col(2).minCoeff(), 0.0, 0.03) << what << " frame " << f;
  }
}

SynthOptions SmallCapture(const fs::path& out) {
  SynthOptions o;
  o.out_dir = out;
  o.num_frames = 3;
  o.rig.num_cameras = 4;
  o.rig.width = o.rig.height = 320;
  o.rig.focal_length_px = 430.0 * 320 / 1024;  // the default field of view
  return o;
}

nlohmann::json ReadJson(const fs::path& p) {
  std::ifstream f(p);
  nlohmann::json j;
  f >> j;
  return j;
}

TEST(SynthCapture, WritesTheCaptureLayoutAndPassesItsOwnCheck) {
  const fs::path out = testing::ScratchDir("synth_layout");
  auto summary = WriteSyntheticCapture(SmallCapture(out));
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->num_frames, 3);
  EXPECT_EQ(summary->num_cameras, 4);
  for (const char* f : {"intri.yml", "extri.yml", "capture.json", "truth/joints.json",
                        "truth/poses.json", "truth/subject.json", "truth/meshes/000002.ply",
                        "images/00/000000.jpg", "masks/03/000002.png", "background/01.png",
                        "truth/masks/02/000001.png", "truth/cameras/intri.yml"}) {
    EXPECT_TRUE(fs::exists(out / f)) << f;
  }
  // The calibration opens in OpenCV's own reader with the EasyMocap keys.
  cv::FileStorage intri((out / "intri.yml").string(), cv::FileStorage::READ);
  ASSERT_TRUE(intri.isOpened());
  std::vector<std::string> names;
  intri["names"] >> names;
  ASSERT_EQ(names.size(), 4u);
  cv::Mat K;
  intri["K_" + names[0]] >> K;
  EXPECT_EQ(K.rows, 3);
  EXPECT_NEAR(K.at<double>(0, 0), 430.0 * 320 / 1024, 1e-9);
  cv::FileStorage extri((out / "extri.yml").string(), cv::FileStorage::READ);
  cv::Mat R, T;
  extri["R_" + names[1]] >> R;
  extri["T_" + names[1]] >> T;
  EXPECT_EQ(R.total(), 3u);
  EXPECT_EQ(T.total(), 3u);
  // joints.json in the design's format with the canonical joints.
  const nlohmann::json joints = ReadJson(out / "truth/joints.json");
  EXPECT_EQ(joints["format"], "mocap.joints/1");
  EXPECT_EQ(joints["joint_names"].get<std::vector<std::string>>(), CanonicalJointNames());
  ASSERT_EQ(joints["frames"].size(), 3u);
  EXPECT_EQ(joints["frames"][2]["joints"].size(), CanonicalJointNames().size());
  // Images have the calibration's size.
  const cv::Mat img = cv::imread((out / "images/00/000000.jpg").string());
  EXPECT_EQ(img.cols, 320);
  EXPECT_EQ(img.rows, 320);

  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok()) << check.status().ToString();
  EXPECT_TRUE(check->passed);
  for (const auto& p : check->problems) ADD_FAILURE() << p;
  // Rendering and the check's rasteriser sample the same pixel centres: they may differ only
  // on pixels whose centre lies within float rounding of an edge.
  EXPECT_GT(check->min_mesh_iou, 0.995);
  EXPECT_EQ(check->vertices_inside_fraction, 1.0);
  EXPECT_EQ(check->joints_inside_fraction, 1.0);
  EXPECT_LT(check->max_calibration_rotation_error, 1e-9);
}

TEST(SynthCapture, CheckCatchesAWrongCameraConvention) {
  const fs::path out = testing::ScratchDir("synth_wrong_convention");
  ASSERT_TRUE(WriteSyntheticCapture(SmallCapture(out)).ok());
  // Replace the true calibration by one with R transposed (the camera-to-world mistake).
  auto cams = ReadCaptureCalibration(out / "truth" / "cameras");
  ASSERT_TRUE(cams.ok());
  for (Camera& c : *cams) {
    const Vec3 centre = c.Centre();
    c.R.transposeInPlace();
    c.T = -c.R * centre;
  }
  ASSERT_TRUE(WriteEasyMocapCalibration(*cams, out / "truth/cameras/intri.yml",
                                        out / "truth/cameras/extri.yml")
                  .ok());
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok());
  EXPECT_FALSE(check->passed);
  EXPECT_FALSE(check->problems.empty());
}

// Truth surfaces of every n-th frame only: written for frames 0, n, 2n, ..., recorded in
// subject.json, and the check looks at those frames; without meshes it cannot check at all.
TEST(SynthCapture, TruthMeshesOfEveryNthFrame) {
  const fs::path out = testing::ScratchDir("synth_mesh_step");
  SynthOptions o = SmallCapture(out);
  o.num_frames = 5;
  o.truth_mesh_step = 2;
  ASSERT_TRUE(WriteSyntheticCapture(o).ok());
  for (int f = 0; f < 5; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "truth/meshes/%06d.ply", f);
    EXPECT_EQ(fs::exists(out / name), f % 2 == 0) << name;
  }
  EXPECT_EQ(ReadJson(out / "truth/subject.json")["truth_mesh_step"], 2);
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok()) << check.status().ToString();
  EXPECT_TRUE(check->passed);

  const fs::path none = testing::ScratchDir("synth_no_meshes");
  o = SmallCapture(none);
  o.write_truth_meshes = false;
  ASSERT_TRUE(WriteSyntheticCapture(o).ok());
  EXPECT_FALSE(fs::exists(none / "truth/meshes"));
  EXPECT_EQ(ReadJson(none / "truth/subject.json")["truth_mesh_step"], 0);
  auto unchecked = CheckSyntheticCapture(none);
  ASSERT_FALSE(unchecked.ok());
  EXPECT_NE(unchecked.status().message().find("without truth meshes"), std::string::npos)
      << unchecked.status().ToString();

  o = SmallCapture(testing::ScratchDir("synth_bad_mesh_step"));
  o.truth_mesh_step = 0;
  auto bad = WriteSyntheticCapture(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("truth_mesh_step"), std::string::npos);
}

TEST(SynthCapture, RealismDegradesWhatItShouldAndKeepsTheTruthExact) {
  const fs::path out = testing::ScratchDir("synth_realism");
  SynthOptions o = SmallCapture(out);
  o.EnableRealism();
  o.calibration_rotation_error = 0.5;
  o.calibration_translation_error = 0.01;
  ASSERT_TRUE(WriteSyntheticCapture(o).ok());
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok());
  EXPECT_TRUE(check->passed) << "the truth stays exact under every imperfection";
  // The written calibration is off by about the sigmas (per-axis sigma 0.5 deg, 1 cm).
  EXPECT_GT(check->max_calibration_rotation_error, 0.1);
  EXPECT_LT(check->max_calibration_rotation_error, 3.0);
  EXPECT_GT(check->max_calibration_centre_error, 0.002);
  EXPECT_LT(check->max_calibration_centre_error, 0.5);
  // The capture's masks are noisy copies of the exact ones.
  const cv::Mat noisy = cv::imread((out / "masks/00/000001.png").string(), cv::IMREAD_GRAYSCALE);
  const cv::Mat exact =
      cv::imread((out / "truth/masks/00/000001.png").string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(noisy.empty());
  ASSERT_FALSE(exact.empty());
  const int differ = cv::countNonZero(noisy != exact);
  EXPECT_GT(differ, 10);
  EXPECT_LT(differ, 0.5 * cv::countNonZero(exact));
}

TEST(SynthCapture, RejectsBadOptionsBeforeWritingAnything) {
  const fs::path out = testing::ScratchDir("synth_bad") / "capture";
  SynthOptions o = SmallCapture(out);
  o.image_format = "gif";
  auto r = WriteSyntheticCapture(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("image_format"), std::string::npos);
  o = SmallCapture(out);
  o.bvh_path = out / "missing.bvh";
  r = WriteSyntheticCapture(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("missing.bvh"), std::string::npos);
  o = SmallCapture(out);
  o.shape.thigh_length = 5.0;
  EXPECT_FALSE(WriteSyntheticCapture(o).ok());
  // Poses of another skeleton, and poses with a BVH file besides.
  o = SmallCapture(out);
  o.poses = {Eigen::VectorXd::Zero(MakeCanonicalSkeleton().num_dofs()), Eigen::VectorXd::Zero(7)};
  r = WriteSyntheticCapture(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("pose 1 has 7 values"), std::string::npos)
      << r.status().ToString();
  o.poses.pop_back();
  o.bvh_path = out / "walk.bvh";
  r = WriteSyntheticCapture(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("not both"), std::string::npos) << r.status().ToString();
  EXPECT_FALSE(fs::exists(out / "images"));
}

// Poses given as they are: rendered and written as the truth unchanged, num_frames taking the
// first of them.
TEST(SynthCapture, GivenPosesAreRenderedAsTheyAre) {
  const fs::path out = testing::ScratchDir("synth_poses") / "capture";
  SynthOptions o = SmallCapture(out);
  const Skeleton sk = MakeCanonicalSkeleton();
  for (int f = 0; f < 4; ++f) {
    Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
    q[0] = 0.1 * f;  // the root's x
    q[2] = 0.03;     // hovering 3 cm above the floor: no retargeting puts it back down
    o.poses.push_back(q);
  }
  o.num_frames = 3;
  auto r = WriteSyntheticCapture(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->num_frames, 3);
  const nlohmann::json poses = ReadJson(out / "truth" / "poses.json");
  ASSERT_EQ(poses["frames"].size(), 3u);
  for (int f = 0; f < 3; ++f) {
    const nlohmann::json& q = poses["frames"][f]["q"];
    ASSERT_EQ(q.size(), static_cast<size_t>(sk.num_dofs()));
    for (int i = 0; i < sk.num_dofs(); ++i) {
      EXPECT_NEAR(q[i].get<double>(), o.poses[f][i], 1e-9) << "frame " << f << " dof " << i;
    }
  }
  EXPECT_EQ(ReadJson(out / "truth" / "subject.json")["motion"]["kind"], "poses");
}

TEST(SynthCapture, MakeHumanBodyDrivenByACmuClip) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/12_03.bvh");
  MOCAP_REQUIRE_SHARED_FILE(mh, "makehuman/base.obj");
  const fs::path out = testing::ScratchDir("synth_makehuman");
  SynthOptions o = SmallCapture(out);
  o.subject = SynthSubject::kMakeHuman;
  o.makehuman_dir = mh.parent_path();
  o.bvh_path = bvh;
  o.num_frames = 4;
  auto summary = WriteSyntheticCapture(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->subject, "makehuman");
  EXPECT_EQ(summary->num_vertices, 13380);
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok()) << check.status().ToString();
  EXPECT_TRUE(check->passed);
  for (const auto& p : check->problems) ADD_FAILURE() << p;
  EXPECT_GT(check->min_mesh_iou, 0.995);
  ExpectOnTheFloor(out, 4, "12_03");
}

TEST(SynthCapture, DistortedLensesStillAgreeWithTheTruth) {
  // The renderer casts each pixel's undistorted ray; the check projects with the distortion
  // polynomial: agreement means the two directions of the lens model match.
  const fs::path out = testing::ScratchDir("synth_distorted");
  SynthOptions o = SmallCapture(out);
  o.rig.distortion << -0.12, 0.03, 0.001, -0.0005, 0.0;
  o.num_frames = 2;
  ASSERT_TRUE(WriteSyntheticCapture(o).ok());
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok()) << check.status().ToString();
  EXPECT_TRUE(check->passed);
  EXPECT_GT(check->min_mesh_iou, 0.99);
}

TEST(SynthCapture, GltfSubjectRendersLikeTheModelItWasWrittenFrom) {
  const fs::path out = testing::ScratchDir("synth_gltf");
  auto body = MakeTemplateBody();
  ASSERT_TRUE(body.ok());
  const fs::path glb = out / "subject.glb";
  ASSERT_TRUE(WriteGlb(*body, glb).ok());
  SynthOptions o = SmallCapture(out / "capture");
  o.subject = SynthSubject::kGltf;
  o.gltf_path = glb;
  o.num_frames = 2;
  auto summary = WriteSyntheticCapture(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_EQ(summary->subject, "gltf");
  EXPECT_EQ(summary->num_vertices, body->rest_mesh.num_vertices());
  auto check = CheckSyntheticCapture(out / "capture");
  ASSERT_TRUE(check.ok());
  EXPECT_TRUE(check->passed);
  // The same motion on the template itself gives the same truth joints (1e-5 m: the file keeps
  // floats).
  SynthOptions t = SmallCapture(out / "template");
  t.num_frames = 2;
  ASSERT_TRUE(WriteSyntheticCapture(t).ok());
  const nlohmann::json a = ReadJson(out / "capture/truth/joints.json");
  const nlohmann::json b = ReadJson(out / "template/truth/joints.json");
  for (int f = 0; f < 2; ++f) {
    for (size_t j = 0; j < CanonicalJointNames().size(); ++j) {
      for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(a["frames"][f]["joints"][j][k].get<double>(),
                    b["frames"][f]["joints"][j][k].get<double>(), 1e-5);
      }
    }
  }
}

TEST(SynthCapture, TemplateDrivenByABvhFileOfAnotherNaming) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/02_02.bvh");
  const fs::path out = testing::ScratchDir("synth_template_bvh");
  SynthOptions o = SmallCapture(out);
  o.bvh_path = bvh;
  o.num_frames = 3;
  auto summary = WriteSyntheticCapture(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  const nlohmann::json subject = ReadJson(out / "truth/subject.json");
  EXPECT_EQ(subject["motion"]["kind"], "bvh");
  // 120 fps resampled to 30: every fourth source frame.
  EXPECT_EQ(subject["motion"]["source_frames"].get<std::vector<int>>(),
            (std::vector<int>{0, 4, 8}));
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok());
  EXPECT_TRUE(check->passed);
}

TEST(SynthCapture, CentredPathStaysOnTheRingsAxis) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/12_03.bvh");
  const fs::path out = testing::ScratchDir("synth_centred_path");
  SynthOptions o = SmallCapture(out);
  o.bvh_path = bvh;
  o.num_frames = 6;
  o.centre_path = true;
  auto summary = WriteSyntheticCapture(o);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  const nlohmann::json poses = ReadJson(out / "truth/poses.json");
  double lo[2] = {1e9, 1e9}, hi[2] = {-1e9, -1e9};
  for (const nlohmann::json& f : poses["frames"]) {
    for (int a = 0; a < 2; ++a) {
      lo[a] = std::min(lo[a], f["q"][a].get<double>());
      hi[a] = std::max(hi[a], f["q"][a].get<double>());
    }
  }
  for (int a = 0; a < 2; ++a) EXPECT_NEAR(lo[a] + hi[a], 0.0, 1e-9) << "axis " << a;
  // 12_03 walks away from the origin: the shift is not nothing.
  const nlohmann::json subject = ReadJson(out / "truth/subject.json");
  const auto shift = subject["motion"]["path_shift_m"].get<std::vector<double>>();
  ASSERT_EQ(shift.size(), 2u);
  EXPECT_GT(std::hypot(shift[0], shift[1]), 0.05);
  auto check = CheckSyntheticCapture(out);
  ASSERT_TRUE(check.ok());
  EXPECT_TRUE(check->passed);
}

// The MakeHuman rig is named like the MotionBuilder files; the DAZ (02_02) and 3dsMax (131_01)
// files reach it through the canonical joints, every leg and arm joint mapped.
TEST(SynthCapture, MakeHumanDrivenByBvhFilesOfOtherNamings) {
  MOCAP_REQUIRE_SHARED_FILE(mh, "makehuman/base.obj");
  for (const std::string clip : {"02_02", "131_01"}) {
    MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/" + clip + ".bvh");
    const fs::path out = testing::ScratchDir("synth_makehuman_" + clip);
    SynthOptions o = SmallCapture(out);
    o.subject = SynthSubject::kMakeHuman;
    o.makehuman_dir = mh.parent_path();
    o.bvh_path = bvh;
    // From two thirds of a second in: 02_02's first source frames stand lower than the rest of
    // the clip (its frame 0 puts a MakeHuman foot 5.5 cm, the template's 2 cm, below the floor
    // that the clip's median places; a re-solve of that frame warm-started from the next gives
    // the same). Source frames 80-92 hold a stance whose foot pointed sideways before the toe
    // tips were mapped.
    o.first_frame = 80;
    o.num_frames = 4;
    auto summary = WriteSyntheticCapture(o);
    ASSERT_TRUE(summary.ok()) << clip << ": " << summary.status().ToString();
    const nlohmann::json subject = ReadJson(out / "truth/subject.json");
    // Measured 2.4 mm (02_02) and 1.0 mm (131_01): the mapped joints follow the source's.
    EXPECT_LT(subject["motion"]["mean_retarget_residual_m"].get<double>(), 0.01) << clip;
    auto check = CheckSyntheticCapture(out);
    ASSERT_TRUE(check.ok());
    EXPECT_TRUE(check->passed) << clip;
    ExpectOnTheFloor(out, 4, clip);
    // Feet on the floor point ahead: for a foot whose toe joint is within 6 cm of the floor and
    // ankle within 12 cm (flat, not rolling over its toes), the
    // angle about the vertical between it (ankle to toe) and the pelvis's forward direction
    // (square to the hips' axis) is within 45 degrees. Without the toe tips mapped, the DAZ
    // clip's feet pointed anywhere (-95 to 168 degrees). A swinging foot points down, and its
    // direction along the floor says little.
    const nlohmann::json joints = ReadJson(out / "truth/joints.json");
    const auto names = joints["joint_names"].get<std::vector<std::string>>();
    auto index = [&](const std::string& n) {
      return static_cast<int>(std::find(names.begin(), names.end(), n) - names.begin());
    };
    int planted = 0;
    for (const nlohmann::json& f : joints["frames"]) {
      auto at = [&](const std::string& n) {
        const nlohmann::json& p = f["joints"][index(n)];
        return Eigen::Vector2d(p[0].get<double>(), p[1].get<double>());
      };
      const Eigen::Vector2d hips = at("right_hip") - at("left_hip");
      const Eigen::Vector2d forward(-hips.y(), hips.x());
      for (const std::string side : {"left_", "right_"}) {
        if (f["joints"][index(side + "toe")][2].get<double>() > 0.06 ||
            f["joints"][index(side + "ankle")][2].get<double>() > 0.12) {
          continue;
        }
        ++planted;
        const Eigen::Vector2d foot = at(side + "toe") - at(side + "ankle");
        const double angle =
            std::atan2(foot.x() * forward.y() - foot.y() * forward.x(), foot.dot(forward)) * 180 /
            M_PI;
        std::printf("%s frame %d %sfoot %.0f deg\n", clip.c_str(), f["index"].get<int>(),
                    side.c_str(), angle);
        EXPECT_LE(std::abs(angle), 45.0) << clip << " frame " << f["index"] << " " << side;
      }
    }
    EXPECT_GE(planted, 3) << clip << ": no foot on the floor to check";
  }
}

}  // namespace
}  // namespace mocap
