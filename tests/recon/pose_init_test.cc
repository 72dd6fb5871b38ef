// Pose from nothing: the template body placed anywhere in the capture volume, at any heading,
// in poses of the built-in motion, found from its hull and silhouettes with no initial guess.
#include "recon/fit/pose_init.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "model/body_template.h"
#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "recon/camera/rig.h"
#include "recon/fit/fit_stage.h"
#include "recon/hull/visual_hull.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/synth/procedural_motion.h"
#include "recon/track/track_stage.h"
#include "tests/support/subjects.h"

namespace mocap {
namespace {

constexpr int kSize = 512;

struct Frame {
  std::vector<cv::Mat> masks;
  HullResult hull;
  std::unique_ptr<RayCaster> caster;
  std::unique_ptr<SilhouetteTarget> target;

  // The search's view of this frame (pointers into it).
  PoseInitData Data() const {
    PoseInitData data;
    data.hull = &hull.mesh;
    data.hull_caster = caster.get();
    data.target = target.get();
    return data;
  }
};

class PoseInitTest : public ::testing::Test {
 public:
  static void SetUpTestSuite() {
    auto body = MakeTemplateBody();
    ASSERT_TRUE(body.ok()) << body.status().ToString();
    body_ = new BodyModel(std::move(body).value());
    RingRigOptions ro;
    ro.width = kSize;
    ro.height = kSize;
    ro.focal_length_px = 430.0 * kSize / 1024.0;
    cameras_ = new std::vector<Camera>(MakeRingRig(ro));
    ProceduralMotionOptions po;
    po.num_frames = 90;
    auto motion = MakeProceduralMotion(body_->skeleton, po);
    ASSERT_TRUE(motion.ok()) << motion.status().ToString();
    poses_ = new std::vector<Eigen::VectorXd>(std::move(motion).value());
  }
  static void TearDownTestSuite() {
    delete poses_;
    delete cameras_;
    delete body_;
  }

  // Masks, hull and silhouette target of the body (or of `subject`) at pose q.
  static Frame MakeFrame(const Eigen::VectorXd& q, const std::vector<Camera>& cameras,
                         const BodyModel* subject = nullptr, double voxel = 0.01) {
    Frame f;
    const TriMesh posed = (subject != nullptr ? *subject : *body_).PosedMesh(q);
    for (const Camera& c : cameras) f.masks.push_back(RasteriseSilhouette(c, posed));
    VisualHullOptions ho;
    ho.voxel_size = voxel;
    ho.surface.target_edge_length = 0;
    auto hull = ComputeVisualHull(cameras, f.masks, ho);
    EXPECT_TRUE(hull.ok()) << hull.status().ToString();
    if (!hull.ok()) return f;
    f.hull = std::move(hull).value();
    auto caster = RayCaster::Create(f.hull.mesh);
    EXPECT_TRUE(caster.ok()) << caster.status().ToString();
    if (caster.ok()) f.caster = std::move(caster).value();
    auto target = SilhouetteTarget::Create(cameras, f.masks);
    EXPECT_TRUE(target.ok()) << target.status().ToString();
    if (target.ok()) f.target = std::make_unique<SilhouetteTarget>(std::move(target).value());
    return f;
  }

  // Index of the skeleton's dof `name` (a test failure and -1 if it has none).
  static int Dof(const std::string& name) {
    const std::vector<std::string> names = body_->skeleton.DofNames();
    const auto it = std::find(names.begin(), names.end(), name);
    EXPECT_NE(it, names.end()) << name;
    return it == names.end() ? -1 : static_cast<int>(it - names.begin());
  }

  // The rest pose with the named dofs set (radians).
  static Eigen::VectorXd PoseWith(const std::vector<std::pair<std::string, double>>& values) {
    Eigen::VectorXd q = body_->RestPose();
    for (const auto& [name, value] : values) {
      if (const int d = Dof(name); d >= 0) q[d] = value;
    }
    return q;
  }

  // Pose q moved to (x, y) = place[0..1] at heading place[2], stood on the floor.
  static Eigen::VectorXd PlacedOnTheFloor(Eigen::VectorXd q, const double place[3]) {
    q[0] = place[0];
    q[1] = place[1];
    q[3] = place[2];
    q[2] = 0;
    q[2] = -body_->PosedVertices(q).col(2).minCoeff();
    return q;
  }

  // Pose q with the named dofs set (radians), clamped to the joints' limits.
  static Eigen::VectorXd Moved(Eigen::VectorXd q,
                               const std::vector<std::pair<std::string, double>>& values) {
    for (const auto& [name, value] : values) {
      if (const int d = Dof(name); d >= 0) q[d] = value;
    }
    return body_->skeleton.Clamp(q);
  }

  // The limb searches' subject: pose 30 of the motion at (0.2, -0.1), heading 1.3 rad.
  static Eigen::VectorXd LimbSearchPose() {
    Eigen::VectorXd q = (*poses_)[30];
    q[0] = 0.2;
    q[1] = -0.1;
    q[3] = 1.3;
    return q;
  }

  // The arm tests' subject: the limb searches' pose with the right arm hanging bent at the
  // side, the hand in front of the belly.
  static Eigen::VectorXd ArmHangingBentPose() {
    return Moved(LimbSearchPose(), {{"right_shoulder.abduction", -0.96},
                                    {"right_shoulder.flexion", 0.43},
                                    {"right_shoulder.twist", 0.38},
                                    {"right_elbow.flexion", 1.17}});
  }

  // Another body than the one searched (as a personalised model is never the subject exactly):
  // broader, heavier, with shorter upper arms of the given girth.
  static Result<BodyModel> OtherBody(double upper_arm_girth) {
    ShapeParams other;
    other.stature = 1.70;
    other.chest_girth = 1.2;
    other.waist_girth = 1.2;
    other.thigh_girth = 1.2;
    other.upper_arm_girth = upper_arm_girth;
    other.upper_arm_length = 0.9;
    return MakeTemplateBody(other);
  }

  // Pose `truth` with the right arm overhead as the fit had it, refined there on `fit` as the
  // fit's pose was.
  static Result<PoseRefineResult> ArmFittedOverhead(const Eigen::VectorXd& truth,
                                                    const PoseFitData& fit, PoseRefiner* refiner) {
    return refiner->Refine(Moved(truth, {{"right_shoulder.abduction", 2.11},
                                         {"right_shoulder.flexion", 2.42},
                                         {"right_shoulder.twist", -0.15},
                                         {"right_elbow.flexion", 0.49}}),
                           fit, PoseInitOptions().full);
  }

  // Distance between one joint's positions at two poses (m).
  static double JointDistance(const Eigen::VectorXd& a, const Eigen::VectorXd& b,
                              const std::string& joint) {
    const Skeleton& sk = body_->skeleton;
    const int j = sk.Find(joint);
    EXPECT_GE(j, 0) << joint;
    if (j < 0) return std::numeric_limits<double>::infinity();
    return (ForwardKinematics(sk, a).JointPositions().row(j) -
            ForwardKinematics(sk, b).JointPositions().row(j))
        .norm();
  }

  // Mean distance between the joints of two poses (m).
  static double JointError(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
    const Points3 ja = ForwardKinematics(body_->skeleton, a).JointPositions();
    const Points3 jb = ForwardKinematics(body_->skeleton, b).JointPositions();
    return (ja - jb).rowwise().norm().mean();
  }

  static BodyModel* body_;
  static std::vector<Camera>* cameras_;
  static std::vector<Eigen::VectorXd>* poses_;
};

BodyModel* PoseInitTest::body_ = nullptr;
std::vector<Camera>* PoseInitTest::cameras_ = nullptr;
std::vector<Eigen::VectorXd>* PoseInitTest::poses_ = nullptr;

TEST_F(PoseInitTest, MirrorPoseIsAnInvolutionAndMirrorsTheJoints) {
  std::mt19937 rng(3);
  const Skeleton& sk = body_->skeleton;
  const Eigen::VectorXd q = (*poses_)[17];
  const Eigen::VectorXd m = MirrorPose(sk, q);
  EXPECT_LT((MirrorPose(sk, m) - q).cwiseAbs().maxCoeff(), 1e-12);
  // In the root's heading frame, every left joint of the mirror is the right joint of the
  // original reflected in the sagittal plane.
  const Points3 jq = ForwardKinematics(sk, q).JointPositions();
  const Points3 jm = ForwardKinematics(sk, m).JointPositions();
  const double yaw = q[3];
  const Eigen::Matrix3d to_body = Eigen::AngleAxisd(-yaw, Vec3::UnitZ()).toRotationMatrix();
  const Vec3 root = jq.row(0).transpose();
  double worst = 0;
  for (int j = 0; j < sk.num_joints(); ++j) {
    std::string name = sk.joint(j).name;
    std::string other = name;
    if (name.rfind("left_", 0) == 0) other = "right_" + name.substr(5);
    if (name.rfind("right_", 0) == 0) other = "left_" + name.substr(6);
    const int o = sk.Find(other);
    ASSERT_GE(o, 0);
    Vec3 a = to_body * (jm.row(j).transpose() - root);
    Vec3 b = to_body * (jq.row(o).transpose() - root);
    b.x() = -b.x();
    worst = std::max(worst, (a - b).norm());
  }
  // Exact up to the skeleton's own asymmetry, which is none (the rest is symmetric).
  EXPECT_LT(worst, 1e-9);
}

// Runs `trials` random placements (x, y within 0.5 m of the centre, any heading, a random frame of
// the motion) seen by `cameras`; returns how many were found within `tolerance` (m, mean joint
// error), searching with `options`; adds the full refinements run to *full_refinements when
// given.
int CountConverged(const BodyModel& body, const std::vector<Eigen::VectorXd>& poses,
                   const std::vector<Camera>& cameras, int trials, double tolerance, uint32_t seed,
                   const char* label, const PoseInitOptions& options = PoseInitOptions(),
                   int* full_refinements = nullptr);

TEST_F(PoseInitTest, FindsThePoseFromRandomPlacementsAndHeadings) {
  // The requirement: from 20 random placements and headings, at least 19 converge. The same body
  // as the one rendered: a found pose is within a few millimetres at every joint; 25 mm (the
  // fitting requirement for other subjects) marks convergence.
  EXPECT_GE(CountConverged(*body_, *poses_, *cameras_, 20, 0.025, 11, "8 views"), 19);
}

// The requirement is for subjects that are not the template: the far-from-default template of the
// accuracy benchmark and fit_stage_test (short, with heavy thighs and chest, short upper arms and
// long shanks), at 20 random placements and headings, searched as the fit searches its frames:
// on the template at the stature the hull shows (fit_stage.cc). The joints are compared with
// the subject's own; its proportions alone put a found pose's joints some 10-20 mm from them.
TEST_F(PoseInitTest, FindsAnotherSubjectFromRandomPlacementsAndHeadings) {
  const ShapeParams far = testing::FarFromDefaultShape();
  auto subject = MakeTemplateBody(far);
  ASSERT_TRUE(subject.ok()) << subject.status().ToString();
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> place(-0.5, 0.5), turn(-kPi, kPi);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(poses_->size()) - 1);
  const int trials = 20;
  int converged = 0;
  double total_error = 0;
  for (int t = 0; t < trials; ++t) {
    Eigen::VectorXd truth = (*poses_)[pick(rng)];
    truth[0] = place(rng);
    truth[1] = place(rng);
    truth[3] = turn(rng);
    truth[2] = 0;
    truth[2] = -subject->PosedVertices(truth).col(2).minCoeff();  // standing on the floor
    const Frame frame = MakeFrame(truth, *cameras_, &*subject);
    ASSERT_NE(frame.caster, nullptr);
    ASSERT_NE(frame.target, nullptr);
    ShapeParams estimated;
    estimated.stature = frame.hull.mesh.V.col(2).maxCoeff();  // the floor is z = 0
    auto searched = MakeTemplateBody(estimated);
    ASSERT_TRUE(searched.ok()) << searched.status().ToString();
    auto found = InitialisePose(*searched, frame.Data());
    ASSERT_TRUE(found.ok()) << found.status().ToString();
    const Points3 a = ForwardKinematics(searched->skeleton, found->q).JointPositions();
    const Points3 b = ForwardKinematics(subject->skeleton, truth).JointPositions();
    const double error = (a - b).rowwise().norm().mean();
    total_error += error;
    std::printf(
        "far subject trial %d: stature %.3f m (truth %.2f), joint error %.1f mm, IoU mean %.3f, "
        "%.2f s\n",
        t, estimated.stature, far.stature, 1000 * error, found->score.mean_iou, found->seconds);
    if (error < 0.025) ++converged;
  }
  std::printf("far subject: converged %d of %d, mean error %.1f mm\n", converged, trials,
              1000 * total_error / trials);
  EXPECT_GE(converged, 19);
}

TEST_F(PoseInitTest, ScreenedFinalistsFindThePoseWithFewerFullRefinements) {
  // Tracking's key frames: no limb search, and only the finalists and mirror images that score
  // nearly as well as the best after a brief refinement refined fully, each pose once. They must
  // converge as the full search does (at least 9 of 10 placements), with fewer than the four
  // full refinements (two finalists and their mirrors) the full search runs at every frame.
  PoseInitOptions options;
  options.search_limbs = false;
  options.screen_finalists = true;
  int full = 0;
  const int trials = 10;
  EXPECT_GE(
      CountConverged(*body_, *poses_, *cameras_, trials, 0.025, 29, "screened", options, &full), 9);
  std::printf("screened: %d full refinements in %d frames\n", full, trials);
  EXPECT_GE(full, trials);
  EXPECT_LT(full, 4 * trials * 3 / 4);
}

TEST_F(PoseInitTest, KeyFrameSearchAsTrackingRunsItFindsThePose) {
  // The search as tracking's key frames run it (TrackStageOptions::init: 12 headings, no limb
  // search, screened finalists, brief refinements without a line search and with tracking's
  // sparser samples). It must converge as the full search does: at least 9 of 10 placements.
  const PoseInitOptions options = TrackStageOptions().init;
  EXPECT_GE(CountConverged(*body_, *poses_, *cameras_, 10, 0.025, 31, "key frames", options), 9);
}

TEST_F(PoseInitTest, FourViewsInsteadOfEight) {
  // Every other camera of the ring; the requirement for four views is a joint error <= 40 mm.
  std::vector<Camera> four;
  for (size_t c = 0; c < cameras_->size(); c += 2) four.push_back((*cameras_)[c]);
  EXPECT_GE(CountConverged(*body_, *poses_, four, 6, 0.040, 23, "4 views"), 5);
}

int CountConverged(const BodyModel& body, const std::vector<Eigen::VectorXd>& poses,
                   const std::vector<Camera>& cameras, int trials, double tolerance, uint32_t seed,
                   const char* label, const PoseInitOptions& options, int* full_refinements) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> place(-0.5, 0.5), turn(-kPi, kPi);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(poses.size()) - 1);
  int converged = 0;
  double total_seconds = 0, total_error = 0;
  for (int t = 0; t < trials; ++t) {
    Eigen::VectorXd truth = poses[pick(rng)];
    // A new place and heading about the world's vertical through the root.
    truth[0] = place(rng);
    truth[1] = place(rng);
    truth[3] = turn(rng);
    const Frame frame = PoseInitTest::MakeFrame(truth, cameras);
    if (frame.caster == nullptr || frame.target == nullptr) {
      ADD_FAILURE() << "no hull";
      continue;
    }
    auto found = InitialisePose(body, frame.Data(), options);
    if (!found.ok()) {
      ADD_FAILURE() << found.status().ToString();
      continue;
    }
    if (full_refinements != nullptr) *full_refinements += static_cast<int>(found->finalists.size());
    const double error = PoseInitTest::JointError(found->q, truth);
    total_seconds += found->seconds;
    total_error += error;
    std::printf("%s trial %d: joint error %.1f mm, IoU min %.3f mean %.3f, from %s, %.2f s\n",
                label, t, 1000 * error, found->score.min_iou, found->score.mean_iou,
                found->source.c_str(), found->seconds);
    if (error < tolerance) ++converged;
  }
  std::printf("%s: converged %d of %d, mean error %.1f mm, mean %.2f s a frame\n", label, converged,
              trials, 1000 * total_error / trials, total_seconds / trials);
  return converged;
}

// Poses the walking motion never takes, where the highest extremity is not the head or a foot
// is as high as a hand: a hand raised above the head, a knee raised to the hip, a leg kicked
// forwards; and a kneel, far below the standing height. Each at three places and headings must
// be found like the motion's poses.
TEST_F(PoseInitTest, FindsAHandAboveTheHeadARaisedKneeAKickAndAKneel) {
  const std::vector<std::pair<const char*, Eigen::VectorXd>> poses = {
      {"hand above the head",
       PoseWith({{"right_shoulder.abduction", 2.2}, {"left_shoulder.abduction", -0.65}})},
      {"raised knee", PoseWith({{"left_hip.flexion", 1.6},
                                {"left_knee.flexion", 1.9},
                                {"left_shoulder.abduction", -0.6},
                                {"right_shoulder.abduction", -0.6}})},
      {"kick", PoseWith({{"right_hip.flexion", 1.3},
                         {"right_knee.flexion", 0.2},
                         {"left_shoulder.abduction", -0.4},
                         {"right_shoulder.abduction", -0.4},
                         {"left_shoulder.flexion", 0.5}})},
      {"kneeling on the left knee", PoseWith({{"left_hip.flexion", 0.35},
                                              {"left_knee.flexion", 1.9},
                                              {"left_ankle.dorsiflexion", -0.4},
                                              {"right_hip.flexion", 1.25},
                                              {"right_knee.flexion", 1.4},
                                              {"spine.flexion", 0.3},
                                              {"left_shoulder.abduction", -0.5},
                                              {"right_shoulder.abduction", -0.3},
                                              {"right_shoulder.flexion", 0.6}})},
  };
  const double places[3][3] = {{0.3, -0.2, 0.4}, {-0.4, 0.1, 2.3}, {0.1, 0.4, -1.9}};
  for (const auto& [label, rest_q] : poses) {
    for (const auto& place : places) {
      const Eigen::VectorXd truth = PlacedOnTheFloor(rest_q, place);
      const Frame frame = MakeFrame(truth, *cameras_);
      ASSERT_NE(frame.caster, nullptr);
      ASSERT_NE(frame.target, nullptr);
      const PoseInitData data = frame.Data();
      auto found = InitialisePose(*body_, data);
      ASSERT_TRUE(found.ok()) << found.status().ToString();
      const double error = JointError(found->q, truth);
      std::printf("%s at heading %.1f: joint error %.1f mm, IoU mean %.3f, from %s\n", label,
                  place[2], 1000 * error, found->score.mean_iou, found->source.c_str());
      EXPECT_LT(error, 0.025) << label << " at heading " << place[2];
    }
  }
}

// An arm where no hypothesis of the search puts it, further from it than the refinement's
// correspondences reach: across the chest (without the limb search, step 5, found 61 and 63 mm
// off); and hands on the hips, which the other steps already find, where the limb search must
// not make things worse. The search without step 5 is printed for comparison.
TEST_F(PoseInitTest, TheLimbSearchFindsLimbsNoHypothesisReached) {
  const std::vector<std::pair<const char*, Eigen::VectorXd>> poses = {
      {"an arm across the chest", PoseWith({{"right_shoulder.flexion", 1.3},
                                            {"right_shoulder.abduction", -0.2},
                                            {"right_shoulder.twist", 0.6},
                                            {"right_elbow.flexion", 1.9},
                                            {"left_shoulder.abduction", -0.6}})},
      {"hands on the hips", PoseWith({{"left_shoulder.abduction", -0.2},
                                      {"left_shoulder.flexion", -0.3},
                                      {"left_elbow.flexion", 1.6},
                                      {"right_shoulder.abduction", -0.2},
                                      {"right_shoulder.flexion", -0.3},
                                      {"right_elbow.flexion", 1.6}})},
  };
  const double places[2][3] = {{0.2, -0.3, 0.9}, {-0.3, 0.2, -2.4}};
  for (const auto& [label, rest_q] : poses) {
    for (const auto& place : places) {
      const Eigen::VectorXd truth = PlacedOnTheFloor(rest_q, place);
      const Frame frame = MakeFrame(truth, *cameras_);
      ASSERT_NE(frame.caster, nullptr);
      ASSERT_NE(frame.target, nullptr);
      const PoseInitData data = frame.Data();
      PoseInitOptions without;
      without.search_limbs = false;
      auto plain = InitialisePose(*body_, data, without);
      ASSERT_TRUE(plain.ok()) << plain.status().ToString();
      auto found = InitialisePose(*body_, data);
      ASSERT_TRUE(found.ok()) << found.status().ToString();
      const double error = JointError(found->q, truth);
      std::printf(
          "%s at heading %.1f: joint error %.1f mm (without the limb search %.1f mm), IoU mean "
          "%.3f, from %s\n",
          label, place[2], 1000 * error, 1000 * JointError(plain->q, truth), found->score.mean_iou,
          found->source.c_str());
      EXPECT_LT(error, 0.025) << label << " at heading " << place[2];
      // The search only ever keeps a better pose.
      EXPECT_LE(found->score.cost, plain->score.cost + 1e-3) << label;
    }
  }
}

// The limb search alone, as tracking calls it: from the right pose with one arm or leg moved
// far (beyond the refinement's reach), it brings the limb back; from the right pose itself it
// changes nothing that matters.
TEST_F(PoseInitTest, SearchLimbsBringsBackALimbMovedFarFromItsPlace) {
  const Eigen::VectorXd truth = LimbSearchPose();
  const Frame frame = MakeFrame(truth, *cameras_);
  ASSERT_NE(frame.caster, nullptr);
  ASSERT_NE(frame.target, nullptr);
  const PoseFitData fit = MakePoseFitData(&frame.hull.mesh, frame.caster.get(), *frame.target);
  auto refiner = PoseRefiner::Create(*body_);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  const PoseInitOptions init;
  const std::vector<std::pair<const char*, std::vector<std::pair<std::string, double>>>> moves = {
      {"left arm raised", {{"left_shoulder.abduction", 2.0}, {"left_elbow.flexion", 1.0}}},
      {"right arm forwards", {{"right_shoulder.flexion", 1.6}}},
      {"left leg kicked forwards", {{"left_hip.flexion", 1.2}, {"left_knee.flexion", 0.2}}},
  };
  for (const auto& [label, values] : moves) {
    const Eigen::VectorXd q = Moved(truth, values);
    const double before = JointError(q, truth);
    auto r = SearchLimbs(*body_, *frame.target, fit, q, -1.0, init.limb_margin, init.full, 0,
                         refiner->get());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const double after = JointError(r->q, truth);
    std::printf("%s: joint error %.1f mm -> %.1f mm, cost %.4f -> %.4f, %d poses scored\n", label,
                1000 * before, 1000 * after, r->cost_before, r->cost, r->scored);
    EXPECT_GT(before, 0.04) << label;  // far: the move is not a small one
    EXPECT_TRUE(r->moved) << label;
    EXPECT_LT(r->cost, r->cost_before) << label;
    EXPECT_LT(after, 0.015) << label;
  }
  // From the right pose: whatever it keeps is as good.
  auto same = SearchLimbs(*body_, *frame.target, fit, truth, -1.0, init.limb_margin, init.full, 0,
                          refiner->get());
  ASSERT_TRUE(same.ok()) << same.status().ToString();
  EXPECT_LT(JointError(same->q, truth), 0.01);
  // Bad inputs are errors, not crashes.
  EXPECT_FALSE(
      SearchLimbs(*body_, *frame.target, fit, truth, -1.0, init.limb_margin, init.full, 0, nullptr)
          .ok());
  EXPECT_FALSE(SearchLimbs(*body_, *frame.target, fit, truth.head(5), -1.0, init.limb_margin,
                           init.full, 0, refiner->get())
                   .ok());
  EXPECT_FALSE(
      SearchLimbs(*body_, *frame.target, fit, truth, -1.0, -0.5, init.full, 0, refiner->get())
          .ok());
}

// A forearm folded up in front of the chest while the pose has the arm hanging: a crouch with
// the right elbow at 138 degrees, the upper arm forwards and turned in (the pose of CMU clip
// 131_01 at frame 90 of the accuracy benchmark's capture, which tracking lost). The forearm
// lies against the body in most views, and only a swing tried with the elbow folded finds it.
TEST_F(PoseInitTest, SearchLimbsFindsAForearmFoldedToTheChest) {
  const Skeleton& sk = body_->skeleton;
  const std::vector<double> crouch = {
      0.2,     -0.1,    -0.4058, -7.6212, -3.1141, -9.3266, 0.6072,  -0.1902, 0.4382,  0.0219,
      -0.0607, 0.0965,  0.1337,  -0.1716, -0.5732, 0.2051,  -0.0070, -0.1572, 0.0090,  -0.0084,
      -0.9599, -1.1542, -1.0954, 0.5602,  -0.2576, 0.2082,  -0.0507, 0.0489,  -0.9599, 1.0146,
      0.9914,  2.4008,  -0.2325, 0.5913,  0.5120,  0.3103,  -0.3170, 2.0901,  -0.4889, 0.4363,
      1.0472,  1.5478,  -0.0434, -0.0295, 1.5695,  -0.0061, 0.3241,  0.0453};
  ASSERT_EQ(static_cast<int>(crouch.size()), sk.num_dofs());
  const Eigen::VectorXd truth =
      sk.Clamp(Eigen::Map<const Eigen::VectorXd>(crouch.data(), crouch.size()));
  const Frame frame = MakeFrame(truth, *cameras_);
  ASSERT_NE(frame.caster, nullptr);
  ASSERT_NE(frame.target, nullptr);
  const PoseFitData fit = MakePoseFitData(&frame.hull.mesh, frame.caster.get(), *frame.target);
  auto refiner = PoseRefiner::Create(*body_);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  // The arm as tracking had it there.
  const Eigen::VectorXd hanging = Moved(truth, {{"right_shoulder.abduction", -0.506},
                                                {"right_shoulder.flexion", -0.005},
                                                {"right_shoulder.twist", 0.404},
                                                {"right_elbow.flexion", 0.436}});
  const PoseInitOptions init;
  auto r = SearchLimbs(*body_, *frame.target, fit, hanging, -1.0, init.limb_margin, init.full, 0,
                       refiner->get());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  auto wrist_error = [&](const Eigen::VectorXd& q) {
    return JointDistance(q, truth, "right_wrist");
  };
  std::printf(
      "folded forearm: wrist %.0f mm -> %.0f mm off, joints %.1f -> %.1f mm, cost %.4f -> %.4f "
      "(truth %.4f), %d poses\n",
      1000 * wrist_error(hanging), 1000 * wrist_error(r->q), 1000 * JointError(hanging, truth),
      1000 * JointError(r->q, truth), r->cost_before, r->cost,
      ScoreMesh(*frame.target, body_->PosedMesh(truth)).cost, r->scored);
  EXPECT_GT(wrist_error(hanging), 0.4);
  EXPECT_TRUE(r->moved);
  EXPECT_LT(r->cost, r->cost_before);
  // Near, not on it: the refinement from the grid's folded arm ends with the upper arm about
  // 25 degrees from the truth's (wrist 62 mm off; 85 mm with only the second stage's bends, on
  // these clean masks). The accuracy benchmark's noisy capture of this pose is where the first
  // stage's fold decides (recon/fit/pose_init.cc, Limbs).
  EXPECT_LT(wrist_error(r->q), 0.1);
}

// An arm fitted overhead while it hangs bent at the side (the pose from nothing of the accuracy
// benchmark's MakeHuman 131_01 capture at fit frames 139 and 158: the wrist 500-580 mm off),
// searched with and without the arms' refined starts (SearchLimbs' refined_starts): both must
// bring it down, the refined starts must run only when asked for, and a negative count is an
// error. On these masks (another body than the one searched, but no noise) the grid alone finds
// the arm too; on the noisy MakeHuman capture it does not, and the refined starts decide there
// (fit_stage_test, MakeHumanFitFramesKeepNoArmOnTheWrongSide).
TEST_F(PoseInitTest, RefinedStartsBringDownAnArmFittedOverhead) {
  const Eigen::VectorXd truth = ArmHangingBentPose();
  auto subject = OtherBody(1.25);
  ASSERT_TRUE(subject.ok()) << subject.status().ToString();
  const Frame frame = MakeFrame(truth, *cameras_, &*subject);
  ASSERT_NE(frame.caster, nullptr);
  ASSERT_NE(frame.target, nullptr);
  const PoseFitData fit = MakePoseFitData(&frame.hull.mesh, frame.caster.get(), *frame.target);
  auto refiner = PoseRefiner::Create(*body_);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  const PoseInitOptions init;
  const int refined_starts = FitStageOptions().limb_research_starts;  // as the fit's second search
  ASSERT_GT(refined_starts, 0);
  auto overhead = ArmFittedOverhead(truth, fit, refiner->get());
  ASSERT_TRUE(overhead.ok()) << overhead.status().ToString();
  auto wrist_error = [&](const Eigen::VectorXd& q) {
    return JointDistance(q, truth, "right_wrist");
  };
  double wrist_after[2] = {0, 0};
  for (const int starts : {0, refined_starts}) {
    auto r = SearchLimbs(*body_, *frame.target, fit, overhead->q, -1.0, init.limb_margin, init.full,
                         0, refiner->get(), starts);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    wrist_after[starts > 0] = wrist_error(r->q);
    std::printf(
        "refined starts %d: wrist %.0f mm -> %.0f mm off, cost %.4f -> %.4f (truth %.4f), %d "
        "poses, %d refined starts\n",
        starts, 1000 * wrist_error(overhead->q), 1000 * wrist_error(r->q), r->cost_before, r->cost,
        ScoreMesh(*frame.target, body_->PosedMesh(truth)).cost, r->scored, r->starts_refined);
    EXPECT_EQ(r->starts_refined > 0, starts > 0);
  }
  EXPECT_GT(wrist_error(overhead->q), 0.3);
  EXPECT_LT(wrist_after[0], 0.05);
  EXPECT_LT(wrist_after[1], 0.05);
  // A negative count is an error.
  EXPECT_FALSE(SearchLimbs(*body_, *frame.target, fit, truth, -1.0, init.limb_margin, init.full, 0,
                           refiner->get(), -1)
                   .ok());
}

// The same arm fitted overhead, on 12 bodies and hulls near that test's: upper-arm girths 1.15 to
// 1.3 and hull cells of 9, 10 and 11 mm. Refined from the truth, the arm scores 0.090-0.106 in
// every one, below the 0.126-0.137 of the poses the search kept where it failed: the search, not
// the silhouettes, loses the arm. The grid's near ties refined as well (SearchLimbs) bring it
// down in 7 of the 12; without them 2 of the 12 came down, the test above being one.
TEST_F(PoseInitTest, NearTiesBringDownAnArmFittedOverheadOnNearbyBodies) {
  const Eigen::VectorXd truth = ArmHangingBentPose();
  auto refiner = PoseRefiner::Create(*body_);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  const PoseInitOptions init;
  int down = 0, tried = 0, with_ties = 0;
  for (const double girth : {1.15, 1.2, 1.25, 1.3}) {
    auto subject = OtherBody(girth);
    ASSERT_TRUE(subject.ok()) << subject.status().ToString();
    for (const double voxel : {0.009, 0.01, 0.011}) {
      const Frame f = MakeFrame(truth, *cameras_, &*subject, voxel);
      ASSERT_NE(f.caster, nullptr);
      ASSERT_NE(f.target, nullptr);
      const PoseFitData fit = MakePoseFitData(&f.hull.mesh, f.caster.get(), *f.target);
      auto overhead = ArmFittedOverhead(truth, fit, refiner->get());
      ASSERT_TRUE(overhead.ok()) << overhead.status().ToString();
      auto r = SearchLimbs(*body_, *f.target, fit, overhead->q, -1.0, init.limb_margin, init.full,
                           0, refiner->get());
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      const double before = JointDistance(overhead->q, truth, "right_wrist");
      const double after = JointDistance(r->q, truth, "right_wrist");
      std::printf(
          "upper-arm girth %.2f, cells %.0f mm: wrist %.0f -> %.0f mm off, cost %.4f, %d "
          "near ties refined\n",
          girth, 1000 * voxel, 1000 * before, 1000 * after, r->cost, r->alternatives_refined);
      EXPECT_GT(before, 0.3);
      ++tried;
      if (after < 0.05) ++down;
      if (r->alternatives_refined > 0) ++with_ties;
    }
  }
  std::printf("arm brought down in %d of %d, near ties refined in %d\n", down, tried, with_ties);
  EXPECT_GE(down, 7);
  EXPECT_GT(with_ties, 0);
}

// As tracking calls it: the frame's data carry the prediction as the temporal reference, and the
// prediction is the pose that lost the limb. The searched limb is refined on the data alone, so
// the reference does not pull it back.
TEST_F(PoseInitTest, SearchLimbsFromTrackingIsNotHeldByThePrediction) {
  const Eigen::VectorXd truth = LimbSearchPose();
  const Frame frame = MakeFrame(truth, *cameras_);
  ASSERT_NE(frame.caster, nullptr);
  ASSERT_NE(frame.target, nullptr);
  auto refiner = PoseRefiner::Create(*body_);
  ASSERT_TRUE(refiner.ok()) << refiner.status().ToString();
  // Tracking's solve, lengthened as it is for the limb search (recon/track/track_stage.cc).
  const TrackStageOptions track;
  PoseRefineOptions refine = track.refine;
  refine.outer_iterations = std::max(refine.outer_iterations, track.rescue_passes);
  refine.solver_iterations = std::max(refine.solver_iterations, 15);
  ASSERT_GT(refine.temporal_weight, 0);
  const std::vector<std::pair<const char*, std::vector<std::pair<std::string, double>>>> moves = {
      {"right arm forwards", {{"right_shoulder.flexion", 1.6}}},
      {"left arm raised", {{"left_shoulder.abduction", 2.0}, {"left_elbow.flexion", 1.0}}},
  };
  for (const auto& [label, values] : moves) {
    const Eigen::VectorXd lost = Moved(truth, values);
    PoseFitData fit = MakePoseFitData(&frame.hull.mesh, frame.caster.get(), *frame.target);
    fit.temporal_reference = &lost;
    auto r = SearchLimbs(*body_, *frame.target, fit, lost, -1.0, track.init.limb_margin, refine, 0,
                         refiner->get());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const double before = JointError(lost, truth), after = JointError(r->q, truth);
    std::printf("%s, predicted there: joint error %.1f mm -> %.1f mm\n", label, 1000 * before,
                1000 * after);
    EXPECT_GT(before, 0.04) << label;
    EXPECT_TRUE(r->moved) << label;
    EXPECT_LT(after, 0.015) << label;
  }
}

TEST_F(PoseInitTest, MissingInputsAreErrors) {
  PoseInitData data;
  auto r = InitialisePose(*body_, data);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("hull"), std::string::npos) << r.status().ToString();
  PoseInitOptions bad;
  bad.headings = 0;
  const Frame frame = MakeFrame((*poses_)[0], *cameras_);
  r = InitialisePose(*body_, frame.Data(), bad);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("headings"), std::string::npos) << r.status().ToString();
}

}  // namespace
}  // namespace mocap
