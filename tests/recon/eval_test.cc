// Tests of `mocap eval`'s comparison of a result folder with a synthetic capture's truth: the
// truth is a small capture rendered by the test, the results are that truth with known
// perturbations, so every metric has a value computed by hand.
#include "recon/eval/eval.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "model/body_template.h"
#include "model/canonical_skeleton.h"
#include "model/gltf_io.h"
#include "recon/export/motion_export.h"
#include "recon/synth/synth_capture.h"
#include "tests/support/expect_error.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

constexpr int kFrames = 6;

Json ReadJson(const fs::path& p) {
  std::ifstream f(p);
  return Json::parse(f);
}

void WriteJson(const fs::path& p, const Json& j) {
  std::ofstream f(p);
  f << j.dump(1);
}

// A frame of the result's track in report.json.
struct TrackEntry {
  int index = 0;
  bool valid = true;
  Eigen::VectorXd q;
  std::vector<int> contacts;
};

class Eval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    capture_ = new fs::path(testing::ScratchDir("eval_truth_capture"));
    SynthOptions o;
    o.out_dir = *capture_;
    o.num_frames = kFrames;
    o.rig.num_cameras = 4;
    o.rig.width = o.rig.height = 160;
    o.rig.focal_length_px = 430.0 * 160 / 1024;  // the default field of view
    o.write_truth_meshes = true;                 // for the surface distance
    auto summary = WriteSyntheticCapture(o);
    ASSERT_TRUE(summary.ok()) << summary.status().ToString();
    // The subject of a template capture: the template of the default shape.
    auto body = MakeTemplateBody();
    ASSERT_TRUE(body.ok()) << body.status().ToString();
    body_ = new BodyModel(std::move(body).value());
    auto truth = ReadJointsJson(*capture_ / "truth" / "joints.json");
    ASSERT_TRUE(truth.ok()) << truth.status().ToString();
    truth_ = new JointsFile(std::move(truth).value());
    const Json poses = ReadJson(*capture_ / "truth" / "poses.json");
    poses_ = new std::vector<Eigen::VectorXd>();
    for (const Json& f : poses["frames"]) {
      const std::vector<double> q = f["q"].get<std::vector<double>>();
      poses_->push_back(Eigen::Map<const Eigen::VectorXd>(q.data(), q.size()));
    }
    ASSERT_EQ(poses_->size(), static_cast<size_t>(kFrames));
  }
  static void TearDownTestSuite() {
    delete capture_;
    delete body_;
    delete truth_;
    delete poses_;
  }

  static const fs::path& capture() { return *capture_; }
  static const BodyModel& body() { return *body_; }
  static const JointsFile& truth() { return *truth_; }
  static const std::vector<Eigen::VectorXd>& poses() { return *poses_; }

  // The truth's track: every frame valid, the true poses, no contacts.
  static std::vector<TrackEntry> TrueTrack() {
    std::vector<TrackEntry> track;
    for (int k = 0; k < kFrames; ++k) track.push_back({k, true, poses()[k], {}});
    return track;
  }

  // A result folder: joints.json, and, when given, report.json's track (with contacts when
  // `with_contacts`) and body.glb.
  static fs::path MakeResult(const std::string& name, const JointsFile& joints,
                             const std::vector<TrackEntry>* track, bool with_contacts = false,
                             bool with_body = true) {
    const fs::path dir = testing::ScratchDir(name);
    EXPECT_TRUE(WriteJointsJson(joints, dir / "joints.json").ok());
    if (track != nullptr) {
      Json frames = Json::array();
      for (const TrackEntry& e : *track) {
        Json f = {{"index", e.index},
                  {"valid", e.valid},
                  {"key_frame", false},
                  {"q", std::vector<double>(e.q.data(), e.q.data() + e.q.size())},
                  {"view_iou", Json::array()}};
        if (with_contacts) f["contacts"] = e.contacts;
        frames.push_back(f);
      }
      WriteJson(dir / "report.json",
                {{"format", "mocap.report/1"},
                 {"stages", Json::array()},
                 {"track", {{"dof_names", body().skeleton.DofNames()}, {"frames", frames}}}});
    }
    if (with_body) {
      EXPECT_TRUE(WriteGlb(body(), dir / "body.glb").ok());
    }
    return dir;
  }

  static fs::path* capture_;
  static BodyModel* body_;
  static JointsFile* truth_;
  static std::vector<Eigen::VectorXd>* poses_;
};
fs::path* Eval::capture_ = nullptr;
BodyModel* Eval::body_ = nullptr;
JointsFile* Eval::truth_ = nullptr;
std::vector<Eigen::VectorXd>* Eval::poses_ = nullptr;

int CanonicalIndex(const std::string& name) {
  const std::vector<std::string>& names = CanonicalJointNames();
  return static_cast<int>(std::find(names.begin(), names.end(), name) - names.begin());
}

TEST_F(Eval, TheTruthItselfScoresZero) {
  // The result written from the true poses by the exporter, as the pipeline would.
  std::vector<MotionFrame> frames;
  for (int k = 0; k < kFrames; ++k) frames.push_back({k, true, poses()[k]});
  auto joints = MotionJoints(body(), frames, 30.0);
  ASSERT_TRUE(joints.ok()) << joints.status().ToString();
  const std::vector<TrackEntry> track = TrueTrack();
  const fs::path made = MakeResult("eval_exact", *joints, &track);
  EvalOptions o;
  o.iou_frame_step = 1;
  // The capture folder itself is accepted for the truth.
  auto r = EvaluateResult(made, capture(), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->truth_dir, capture() / "truth");
  EXPECT_EQ(r->frames, kFrames);
  EXPECT_EQ(r->joint_names, CanonicalJointNames());
  // The same forward kinematics on both sides, printed with every digit: 1e-6 mm is rounding.
  EXPECT_LT(r->mpjpe_mm, 1e-6);
  EXPECT_LT(r->mpjpe_offset_removed_mm, 1e-6);
  EXPECT_LT(r->pa_mpjpe_mm, 1e-6);
  ASSERT_TRUE(r->accel_error_mm.has_value());
  EXPECT_LT(*r->accel_error_mm, 1e-6);
  EXPECT_EQ(r->valid_frames, kFrames);
  EXPECT_DOUBLE_EQ(r->valid_share, 1.0);
  EXPECT_EQ(r->valid_frames_off, 0);
  ASSERT_TRUE(r->joint_angles.has_value());
  EXPECT_EQ(r->joint_angles->frames, kFrames);
  EXPECT_LT(r->joint_angles->mean_error_deg_all, 1e-9);
  // The renderer of the capture and the scorer both sample pixel centres of the same posed
  // surface; body.glb stores it in float (1e-7 m), so only pixels whose centre lies on an edge
  // can differ: at 160 x 160 px the measured IoU is 0.999 on average and 0.992 at worst (of 4
  // views x 6 frames); 0.97 allows a few more edge pixels per view.
  ASSERT_TRUE(r->silhouettes.has_value());
  EXPECT_EQ(r->silhouettes->frames.size(), static_cast<size_t>(kFrames));
  EXPECT_EQ(r->silhouettes->cameras.size(), 4u);
  EXPECT_GT(r->silhouettes->min_iou_all, 0.97);
  // The same posed surface on both sides, stored in float (body.glb) and in the truth's PLY:
  // every distance is rounding, far below a hundredth of a millimetre.
  ASSERT_TRUE(r->surface.has_value());
  EXPECT_EQ(r->surface->frames.size(), static_cast<size_t>(kFrames));
  EXPECT_LT(r->surface->max_mm, 0.01);
  EXPECT_LT(r->surface->mean_mm, 0.01);
  EXPECT_LT(std::abs(r->surface->lowest_point_error_mm), 0.01);
}

TEST_F(Eval, AConstantOffsetOnOneJointIsRemovedByTheOffsetMetric) {
  JointsFile result = truth();
  const int elbow = CanonicalIndex("left_elbow");
  for (JointsFile::Frame& f : result.frames) f.joints(elbow, 0) += 0.020;
  const fs::path dir = MakeResult("eval_offset", result, nullptr, false, false);
  auto r = EvaluateResult(dir, capture() / "truth");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const int nj = static_cast<int>(CanonicalJointNames().size());
  // 20 mm on one of J joints: MPJPE 20 / J mm in every frame. Tolerances: double rounding.
  EXPECT_NEAR(r->mpjpe_mm, 20.0 / nj, 1e-6);
  EXPECT_NEAR(r->joint_mpjpe_mm[elbow], 20.0, 1e-6);
  EXPECT_NEAR(r->joint_mpjpe_mm[CanonicalIndex("right_elbow")], 0.0, 1e-6);
  EXPECT_NEAR(r->joint_offset_mm(elbow, 0), 20.0, 1e-6);
  EXPECT_NEAR(r->joint_offset_mm(elbow, 1), 0.0, 1e-6);
  EXPECT_LT(r->mpjpe_offset_removed_mm, 1e-6);
  // Constant in time: no acceleration error. A lone joint moved is not a similarity: PA > 0
  // (and it may exceed the MPJPE: the least-squares alignment spreads one joint's error over
  // all of them, which lowers the squared error but can raise the mean distance).
  EXPECT_LT(*r->accel_error_mm, 1e-6);
  EXPECT_GT(r->pa_mpjpe_mm, 0.1);
  // Without report.json: no angles, no silhouettes, each with a note.
  EXPECT_FALSE(r->joint_angles.has_value());
  EXPECT_FALSE(r->silhouettes.has_value());
  EXPECT_FALSE(r->notes.empty());
}

// A joint placed differently in the body (here the head, 20 mm towards the subject's right)
// while the subject turns (60 degrees a frame about the vertical): the world-frame mean offset
// of the turning error is near zero and removes nothing, the body-frame one removes all of it.
TEST_F(Eval, ABodyFrameOffsetIsRemovedWhicheverWayTheSubjectFaces) {
  JointsFile turned = truth();
  JointsFile result = truth();
  const int head = CanonicalIndex("head");
  const int left_hip = CanonicalIndex("left_hip"), right_hip = CanonicalIndex("right_hip");
  for (size_t k = 0; k < turned.frames.size(); ++k) {
    const Mat3 R = AxisAngle(Vec3::UnitZ(), Deg(60.0 * static_cast<double>(k)));
    Points3& t = turned.frames[k].joints;
    for (int j = 0; j < t.rows(); ++j) t.row(j) = (R * t.row(j).transpose()).transpose();
    result.frames[k].joints = t;
    const Vec3 right = (t.row(right_hip) - t.row(left_hip)).transpose().normalized();
    result.frames[k].joints.row(head) += 0.020 * right.transpose();
  }
  const fs::path truth_dir = testing::ScratchDir("eval_turned_truth");
  ASSERT_TRUE(WriteJointsJson(turned, truth_dir / "joints.json").ok());
  const fs::path dir = MakeResult("eval_body_offset", result, nullptr, false, false);
  auto r = EvaluateResult(dir, truth_dir);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const int nj = static_cast<int>(CanonicalJointNames().size());
  EXPECT_NEAR(r->mpjpe_mm, 20.0 / nj, 1e-6);
  // Six frames a full turn apart: the world-frame offsets cancel, and the error stays.
  EXPECT_GT(r->mpjpe_offset_removed_mm, 0.9 * 20.0 / nj);
  ASSERT_TRUE(r->mpjpe_body_offset_removed_mm.has_value());
  EXPECT_LT(*r->mpjpe_body_offset_removed_mm, 1e-6);
  ASSERT_TRUE(r->joint_body_offset_mm.has_value());
  EXPECT_NEAR((*r->joint_body_offset_mm)(head, 0), 20.0, 1e-6);  // right
  EXPECT_NEAR((*r->joint_body_offset_mm)(head, 1), 0.0, 1e-6);   // forward
  EXPECT_NEAR((*r->joint_body_offset_mm)(head, 2), 0.0, 1e-6);   // up
  EXPECT_NEAR(r->joint_body_offset_mm->row(left_hip).norm(), 0.0, 1e-6);
  // Written to eval.json per joint and overall.
  ASSERT_TRUE(WriteEvalJson(*r, dir / "eval.json").ok());
  const Json j = ReadJson(dir / "eval.json");
  EXPECT_NEAR(j["per_joint"]["head"]["mean_body_offset_mm"][0].get<double>(), 20.0, 1e-6);
  EXPECT_LT(j["mpjpe_body_offset_removed_mm"].get<double>(), 1e-6);
}

// The truth's feet rest through the clip: the ankles and the right toe still, the left toe
// rolling forward 3 mm a frame. The estimate follows the rolling toe exactly and lets the right
// toe slide 5 mm a frame from frame 2: only that slide counts, whatever the result's contacts.
TEST_F(Eval, StanceSlidingIsMeasuredWhereTheTruthsFeetRest) {
  JointsFile resting = truth();
  const int left_ankle = CanonicalIndex("left_ankle"), right_ankle = CanonicalIndex("right_ankle");
  const int left_toe = CanonicalIndex("left_toe"), right_toe = CanonicalIndex("right_toe");
  const JointsFile::Frame first = resting.frames[0];
  for (size_t k = 0; k < resting.frames.size(); ++k) {
    Points3& t = resting.frames[k].joints;
    for (int j : {left_ankle, right_ankle, right_toe}) t.row(j) = first.joints.row(j);
    t.row(left_toe) = first.joints.row(left_toe);
    t(left_toe, 0) += 0.003 * static_cast<double>(k);
  }
  JointsFile result = resting;
  for (size_t k = 2; k < result.frames.size(); ++k) {
    result.frames[k].joints(right_toe, 0) += 0.005 * static_cast<double>(k - 1);
  }
  const fs::path truth_dir = testing::ScratchDir("eval_resting_truth");
  ASSERT_TRUE(WriteJointsJson(resting, truth_dir / "joints.json").ok());
  const fs::path dir = MakeResult("eval_stance", result, nullptr, false, false);
  auto r = EvaluateResult(dir, truth_dir);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->stance_sliding.has_value());
  const EvalReport::FootSliding& s = *r->stance_sliding;
  EXPECT_EQ(s.contacts_from, "truth");
  EXPECT_EQ(s.joints.size(), 4u);
  // One run per joint from the second frame (the first has no speed), kFrames - 1 frames each;
  // the drifts after each run's first frame: the right toe's 5, 10, 15, 20 mm, the others' 0.
  EXPECT_EQ(s.contacts, 4);
  EXPECT_EQ(s.contact_frames, 4 * (kFrames - 1));
  EXPECT_NEAR(s.max_drift_mm, 20.0, 1e-6);
  EXPECT_NEAR(s.mean_drift_mm, 50.0 / (4 * (kFrames - 2)), 1e-6);
  ASSERT_TRUE(WriteEvalJson(*r, dir / "eval.json").ok());
  EXPECT_NEAR(ReadJson(dir / "eval.json")["stance_sliding"]["max_drift_mm"].get<double>(), 20.0,
              1e-6);
}

TEST_F(Eval, ASimilarityOfAllJointsLeavesNoProcrustesError) {
  JointsFile result = truth();
  const Mat3 R = AxisAngle(Vec3(0.2, 0.3, 1.0).normalized(), Deg(30));
  const Vec3 t(0.10, 0.20, -0.05);
  for (JointsFile::Frame& f : result.frames) {
    for (int j = 0; j < f.joints.rows(); ++j) {
      f.joints.row(j) = (1.1 * R * f.joints.row(j).transpose() + t).transpose();
    }
  }
  const fs::path dir = MakeResult("eval_similarity", result, nullptr, false, false);
  auto r = EvaluateResult(dir, capture() / "truth");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_GT(r->mpjpe_mm, 50.0);
  EXPECT_LT(r->pa_mpjpe_mm, 1e-6);  // an exact similarity: Umeyama recovers it to rounding
}

TEST_F(Eval, InvalidAndOffFramesAreCountedAndTheSpikeShowsInTheAcceleration) {
  JointsFile result = truth();
  result.frames[1].valid = false;
  result.frames[3].valid = false;
  // Frame 4 (valid) is 150 mm off in x at every joint.
  for (int j = 0; j < result.frames[4].joints.rows(); ++j) result.frames[4].joints(j, 0) += 0.15;
  const fs::path dir = MakeResult("eval_invalid", result, nullptr, false, false);
  auto r = EvaluateResult(dir, capture() / "truth");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->valid_frames, kFrames - 2);
  EXPECT_NEAR(r->valid_share, (kFrames - 2.0) / kFrames, 1e-12);
  EXPECT_EQ(r->valid_frames_off, 1);
  EXPECT_EQ(r->worst_frame, 4);
  EXPECT_NEAR(r->worst_frame_mpjpe_mm, 150.0, 1e-6);
  EXPECT_NEAR(r->mpjpe_mm, 150.0 / kFrames, 1e-6);
  EXPECT_NEAR(r->mpjpe_valid_mm, 150.0 / (kFrames - 2), 1e-6);
  // Triples centred on frames 1..4: the spike adds 150 mm to the second difference at frame 3
  // and -300 mm at frame 4, so the mean is (150 + 300) / 4 mm/frame^2.
  ASSERT_TRUE(r->accel_error_mm.has_value());
  EXPECT_NEAR(*r->accel_error_mm, 450.0 / 4, 1e-6);
  // Offsets removed: frame 4 keeps 150 - 25 mm, the others 25 mm (mean offset 150/6 mm).
  EXPECT_NEAR(r->mpjpe_offset_removed_mm, (125.0 + 5 * 25.0) / kFrames, 1e-6);
  // A spike that is one rigid translation of the frame is a similarity: PA-MPJPE stays 0.
  EXPECT_LT(r->pa_mpjpe_mm, 1e-6);
  // Per frame: the spike at frame 4 alone, the invalid frames marked.
  ASSERT_EQ(r->per_frame.size(), static_cast<size_t>(kFrames));
  for (int k = 0; k < kFrames; ++k) {
    SCOPED_TRACE(k);
    EXPECT_EQ(r->per_frame[k].index, result.frames[k].index);
    EXPECT_EQ(r->per_frame[k].valid, k != 1 && k != 3);
    EXPECT_NEAR(r->per_frame[k].mpjpe_mm, k == 4 ? 150.0 : 0.0, 1e-6);
    EXPECT_NEAR(r->per_frame[k].offset_removed_mm, k == 4 ? 125.0 : 25.0, 1e-6);
  }
}

TEST_F(Eval, TheWorstSecondIsTheWindowOfLargestMeanError) {
  JointsFile result = truth();
  ASSERT_EQ(kFrames, 6);
  result.fps = 2;  // a second is two frames
  // Frames 2 and 3 are 40 and 100 mm off, frame 5 is 120 mm off: frames 2-3 (70 mm) beat 4-5
  // (60 mm), though frame 5 is the worst frame.
  const double off[kFrames] = {0, 0, 0.04, 0.10, 0, 0.12};
  for (int k = 0; k < kFrames; ++k) {
    for (int j = 0; j < result.frames[k].joints.rows(); ++j)
      result.frames[k].joints(j, 2) += off[k];
  }
  const fs::path dir = MakeResult("eval_worst_second", result, nullptr, false, false);
  auto r = EvaluateResult(dir, capture() / "truth");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->worst_frame, result.frames[5].index);
  EXPECT_EQ(r->worst_second_first, result.frames[2].index);
  EXPECT_EQ(r->worst_second_last, result.frames[3].index);
  EXPECT_NEAR(r->worst_second_mpjpe_mm, 70.0, 1e-6);
  // At the truth's 30 fps the window is the whole clip of 6 frames.
  result.fps = 30;
  const fs::path whole = MakeResult("eval_worst_second_whole", result, nullptr, false, false);
  auto w = EvaluateResult(whole, capture() / "truth");
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  EXPECT_EQ(w->worst_second_first, result.frames.front().index);
  EXPECT_EQ(w->worst_second_last, result.frames.back().index);
  EXPECT_NEAR(w->worst_second_mpjpe_mm, 260.0 / kFrames, 1e-6);
}

TEST_F(Eval, JointAnglesCompareEachJointsRotations) {
  std::vector<TrackEntry> track = TrueTrack();
  const Skeleton& sk = body().skeleton;
  const int shoulder = sk.Find("left_shoulder");
  const int knee = sk.Find("left_knee");
  ASSERT_EQ(sk.dof_count(shoulder), 3);
  for (TrackEntry& e : track) {
    e.q[sk.dof_offset(shoulder)] += Deg(12);
    e.q[sk.dof_offset(knee)] -= Deg(4);
    e.q[0] += 0.5;  // a root translation is not an angle
  }
  const fs::path dir = MakeResult("eval_angles", truth(), &track, false, false);
  auto r = EvaluateResult(dir, capture());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->joint_angles.has_value());
  const auto& a = *r->joint_angles;
  auto angle_of = [&](const std::string& name) {
    const auto it = std::find(a.joints.begin(), a.joints.end(), name);
    EXPECT_NE(it, a.joints.end()) << name;
    return it == a.joints.end() ? -1.0 : a.mean_error_deg[it - a.joints.begin()];
  };
  // 12 degrees on one of the shoulder's 3 rotations; 4 degrees on the knee's only one (if the
  // knee has more, the mean shrinks accordingly). Tolerance: double rounding of radians.
  EXPECT_NEAR(angle_of("left_shoulder"), 12.0 / 3, 1e-6);
  EXPECT_NEAR(angle_of("left_knee"), 4.0 / sk.dof_count(knee), 1e-6);
  EXPECT_NEAR(angle_of("right_shoulder"), 0.0, 1e-9);
  EXPECT_NEAR(angle_of("pelvis"), 0.0, 1e-9);
  int rotations = 0;
  for (const std::string& d : sk.DofNames()) {
    const std::string t = d.substr(d.rfind('.') + 1);
    rotations += (t == "tx" || t == "ty" || t == "tz") ? 0 : 1;
  }
  EXPECT_EQ(rotations, sk.num_dofs() - 3);
  EXPECT_NEAR(a.mean_error_deg_all, 16.0 / rotations, 1e-6);
  // A wrap-around difference is small: +359 degrees on a root rotation counts as 1.
  for (TrackEntry& e : track) e.q = poses()[e.index];
  for (TrackEntry& e : track) e.q[3] += Deg(359);
  const fs::path wrapped = MakeResult("eval_angles_wrap", truth(), &track, false, false);
  auto w = EvaluateResult(wrapped, capture());
  ASSERT_TRUE(w.ok());
  EXPECT_NEAR(w->joint_angles->mean_error_deg_all, 1.0 / rotations, 1e-6);
}

TEST_F(Eval, JointAnglesAreAbsentForAnotherSkeleton) {
  const std::vector<TrackEntry> track = TrueTrack();
  const fs::path dir = MakeResult("eval_angles_other", truth(), &track, false, false);
  Json report = ReadJson(dir / "report.json");
  report["track"]["dof_names"][7] = "someone_else.flexion";
  WriteJson(dir / "report.json", report);
  auto r = EvaluateResult(dir, capture());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_FALSE(r->joint_angles.has_value());
  bool noted = false;
  for (const std::string& n : r->notes) noted |= n.find("joint angles are absent") == 0;
  EXPECT_TRUE(noted);
}

// The body posed 20 mm higher than the truth in every frame: its lowest point (a sole) is 20 mm
// above the truth's, which the surface distance alone does not say.
TEST_F(Eval, ARaisedBodyShowsAsItsLowestPointsError) {
  std::vector<TrackEntry> track = TrueTrack();
  for (TrackEntry& e : track) e.q[2] += 0.020;  // the root's height
  const fs::path dir = MakeResult("eval_raised", truth(), &track);
  EvalOptions o;
  o.iou_frame_step = 2;
  auto r = EvaluateResult(dir, capture(), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->surface.has_value());
  EXPECT_NEAR(r->surface->lowest_point_error_mm, 20.0, 0.01);  // body.glb holds floats
  ASSERT_TRUE(WriteEvalJson(*r, dir / "eval.json").ok());
  EXPECT_NEAR(ReadJson(dir / "eval.json")["surface"]["lowest_point_error_mm"].get<double>(), 20.0,
              0.01);
}

TEST_F(Eval, SilhouettesDropWhenThePoseIsOff) {
  std::vector<TrackEntry> track = TrueTrack();
  for (TrackEntry& e : track) e.q[0] += 0.15;  // 15 cm sideways: about half a body width
  const fs::path dir = MakeResult("eval_iou_off", truth(), &track);
  EvalOptions o;
  o.iou_frame_step = 2;
  auto r = EvaluateResult(dir, capture(), o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->silhouettes.has_value());
  EXPECT_EQ(r->silhouettes->frames, (std::vector<int>{0, 2, 4}));
  // Moved by about half its width, the body overlaps itself by well under 80% in every view.
  EXPECT_LT(r->silhouettes->mean_iou_all, 0.8);
  EXPECT_GT(r->silhouettes->mean_iou_all, 0.05);
  for (size_t c = 0; c < r->silhouettes->cameras.size(); ++c) {
    EXPECT_LE(r->silhouettes->min_iou[c], r->silhouettes->mean_iou[c]);
  }
  // The surface 15 cm off sideways: no point of either surface is farther than 15 cm from the
  // other, and most of the front and back lie well within it.
  ASSERT_TRUE(r->surface.has_value());
  EXPECT_EQ(r->surface->frames, (std::vector<int>{0, 2, 4}));
  EXPECT_GT(r->surface->mean_mm, 20.0);
  EXPECT_LE(r->surface->max_mm, 150.0 + 1e-3);                   // body.glb holds floats
  EXPECT_LT(std::abs(r->surface->lowest_point_error_mm), 0.01);  // moved sideways only
  EXPECT_LE(r->surface->mean_mm, r->surface->p95_mm);
  EXPECT_LE(r->surface->p95_mm, r->surface->max_mm);
  o.iou_frame_step = 0;
  auto skipped = EvaluateResult(dir, capture(), o);
  ASSERT_TRUE(skipped.ok());
  EXPECT_FALSE(skipped->silhouettes.has_value());
  EXPECT_FALSE(skipped->surface.has_value());
}

// A square [0, 1] x [0, 1] in the plane z = 0, as n x n cells of two triangles over x in
// [x0, x1] (the rest of the square in other pieces): the cells' corners on a regular grid.
TriMesh GridPatch(double x0, double x1, int nx, int ny, double slope) {
  TriMesh m;
  m.V.resize((nx + 1) * (ny + 1), 3);
  for (int j = 0; j <= ny; ++j) {
    for (int i = 0; i <= nx; ++i) {
      const double x = x0 + (x1 - x0) * i / nx, y = static_cast<double>(j) / ny;
      m.V.row(j * (nx + 1) + i) << x, y, slope * x;
    }
  }
  m.F.resize(2 * nx * ny, 3);
  int f = 0;
  for (int j = 0; j < ny; ++j) {
    for (int i = 0; i < nx; ++i) {
      const int a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
      m.F.row(f++) << a, b, d;
      m.F.row(f++) << a, d, c;
    }
  }
  return m;
}

TriMesh Join(const TriMesh& a, const TriMesh& b) {
  TriMesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  return m;
}

// The flat unit square against a ramp z = s x over it: the flat square's points lie x s /
// sqrt(1 + s^2) from the ramp, the ramp's x s from the square, so over area the means are
// s / (2 sqrt(1 + s^2)) and s / 2, and the largest distance is s (the ramp's high edge). The
// flat square is tessellated 40 times more densely on its left half, where the distances are
// small: counted per vertex, its mean would be about half the true one. A distance linear over
// each triangle is integrated exactly by a third of each triangle's area at its corners, so the
// means match to rounding.
TEST(SurfaceDistance, IsMeasuredOverAreaNotVertices) {
  const double s = 0.1;
  const TriMesh flat = Join(GridPatch(0.0, 0.5, 40, 40, 0), GridPatch(0.5, 1.0, 1, 1, 0));
  const TriMesh ramp = GridPatch(0.0, 1.0, 10, 10, s);
  SurfaceDistanceAccumulator acc;
  ASSERT_TRUE(acc.Add(flat, ramp).ok());
  const SurfaceDistance d = acc.Summary();
  EXPECT_EQ(d.pairs, 1);
  EXPECT_NEAR(d.a_to_b_mean, s / (2 * std::sqrt(1 + s * s)), 1e-9);
  EXPECT_NEAR(d.b_to_a_mean, s / 2, 1e-9);
  EXPECT_NEAR(d.mean, 0.5 * (d.a_to_b_mean + d.b_to_a_mean), 1e-12);
  EXPECT_NEAR(d.max, s, 1e-9);
  // The 95th percentile of the pooled distances: with both directions nearly uniform on
  // [0, s] (the flat side's on [0, s / sqrt(1 + s^2)]), about 0.95 s; the ramp's grid of 11
  // columns samples it in steps of s / 10.
  EXPECT_GT(d.p95, 0.85 * s);
  EXPECT_LE(d.p95, s + 1e-9);
}

TEST(SurfaceDistance, PoolsPairsWithEqualWeight) {
  const TriMesh floor = GridPatch(0.0, 1.0, 4, 4, 0);
  TriMesh near = floor, far = floor;
  near.V.col(2).array() += 0.01;
  far.V.col(2).array() += 0.03;
  SurfaceDistanceAccumulator acc;
  ASSERT_TRUE(acc.Add(floor, near).ok());
  ASSERT_TRUE(acc.Add(far, floor).ok());
  const SurfaceDistance d = acc.Summary();
  EXPECT_EQ(d.pairs, 2);
  EXPECT_NEAR(d.mean, 0.02, 1e-9);
  EXPECT_NEAR(d.a_to_b_mean, 0.02, 1e-9);
  EXPECT_NEAR(d.p95, 0.03, 1e-9);
  EXPECT_NEAR(d.max, 0.03, 1e-9);
  EXPECT_EQ(SurfaceDistanceAccumulator().Summary().pairs, 0);
}

TEST(SurfaceDistance, BadMeshesAreErrorsAndAddNothing) {
  const TriMesh good = GridPatch(0.0, 1.0, 2, 2, 0);
  SurfaceDistanceAccumulator acc;
  testing::ExpectError(acc.Add(TriMesh(), good), {"first", "empty"}, "empty mesh");
  TriMesh broken = good;
  broken.F(1, 2) = 99;
  testing::ExpectError(acc.Add(good, broken), {"second", "face 1", "99"}, "bad index");
  TriMesh flat = good;
  flat.V.col(0).setZero();  // every triangle degenerate
  testing::ExpectError(acc.Add(flat, good), {"first", "no area"}, "no area");
  EXPECT_EQ(acc.Summary().pairs, 0);
}

TEST_F(Eval, FootSlidingFromTheReportedContacts) {
  std::vector<TrackEntry> track = TrueTrack();
  const int toe = body().skeleton.Find("left_toe");
  for (int k = 0; k < 5; ++k) track[k].contacts = {toe};
  JointsFile result = truth();
  const int c = CanonicalIndex("left_toe");
  const Vec3 start = result.frames[0].joints.row(c).transpose();
  for (int k = 0; k < kFrames; ++k) {
    // 3 mm further along x each frame; vertical motion is not sliding.
    result.frames[k].joints.row(c) = (start + Vec3(0.003 * k, 0, 0.01 * k)).transpose();
  }
  const fs::path dir = MakeResult("eval_sliding", result, &track, /*with_contacts=*/true, false);
  auto r = EvaluateResult(dir, capture());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->foot_sliding.has_value());
  const auto& s = *r->foot_sliding;
  EXPECT_EQ(s.contacts_from, "report");
  EXPECT_EQ(s.joints, std::vector<std::string>{"left_toe"});
  EXPECT_EQ(s.contacts, 1);
  EXPECT_EQ(s.contact_frames, 5);
  // Drift after the first contact frame: 3, 6, 9, 12 mm.
  EXPECT_NEAR(s.mean_drift_mm, 7.5, 1e-6);
  EXPECT_NEAR(s.max_drift_mm, 12.0, 1e-6);
  // track.joint_names, when the report has it, names the contact indices.
  Json report = ReadJson(dir / "report.json");
  std::vector<std::string> names;
  for (const Joint& j : body().skeleton.joints()) names.push_back(j.name);
  names[toe] = "right_toe";
  report["track"]["joint_names"] = names;
  WriteJson(dir / "report.json", report);
  auto renamed = EvaluateResult(dir, capture());
  ASSERT_TRUE(renamed.ok()) << renamed.status().ToString();
  EXPECT_EQ(renamed->foot_sliding->joints, std::vector<std::string>{"right_toe"});
  // Two runs: a gap in the contacts starts a new one from where the foot is then.
  track[2].contacts.clear();
  const fs::path split = MakeResult("eval_sliding_split", result, &track, true, false);
  auto r2 = EvaluateResult(split, capture());
  ASSERT_TRUE(r2.ok());
  EXPECT_EQ(r2->foot_sliding->contacts, 2);
  EXPECT_EQ(r2->foot_sliding->contact_frames, 4);
  EXPECT_NEAR(r2->foot_sliding->mean_drift_mm, 3.0, 1e-6);  // frames 1 and 4, 3 mm each
}

TEST_F(Eval, FootSlidingFromTheEstimateWithoutContacts) {
  JointsFile result = truth();
  // Both toes on the floor (1 cm up) for the whole clip, creeping 1 mm a frame (0.03 m/s at 30
  // fps, under the 0.15 m/s threshold).
  for (const char* name : {"left_toe", "right_toe"}) {
    const int c = CanonicalIndex(name);
    const Vec3 start(result.frames[0].joints(c, 0), result.frames[0].joints(c, 1), 0.01);
    for (int k = 0; k < kFrames; ++k) {
      result.frames[k].joints.row(c) = (start + Vec3(0, 0.001 * k, 0)).transpose();
    }
  }
  const fs::path dir = MakeResult("eval_sliding_estimate", result, nullptr, false, false);
  auto r = EvaluateResult(dir, capture());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(r->foot_sliding.has_value());
  EXPECT_EQ(r->foot_sliding->contacts_from, "estimate");
  EXPECT_EQ(r->foot_sliding->contacts, 2);
  EXPECT_EQ(r->foot_sliding->contact_frames, 2 * kFrames);
  EXPECT_NEAR(r->foot_sliding->mean_drift_mm, 3.0, 1e-6);  // 1..5 mm
  EXPECT_NEAR(r->foot_sliding->max_drift_mm, 5.0, 1e-6);
  // Fast toes are not in contact: 10 cm a frame is 3 m/s.
  for (const char* name : {"left_toe", "right_toe"}) {
    const int c = CanonicalIndex(name);
    for (int k = 0; k < kFrames; ++k) result.frames[k].joints(c, 1) = 0.1 * k;
  }
  const fs::path fast = MakeResult("eval_sliding_fast", result, nullptr, false, false);
  auto r2 = EvaluateResult(fast, capture());
  ASSERT_TRUE(r2.ok());
  EXPECT_FALSE(r2->foot_sliding.has_value());
}

TEST_F(Eval, WritesEvalJsonAndATable) {
  const std::vector<TrackEntry> track = TrueTrack();
  const fs::path dir = MakeResult("eval_json", truth(), &track, false, false);
  auto r = EvaluateResult(dir, capture());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_TRUE(WriteEvalJson(*r, dir / "eval.json").ok());
  const Json j = ReadJson(dir / "eval.json");
  EXPECT_EQ(j["format"], "mocap.eval/1");
  EXPECT_EQ(j["frames"]["compared"], kFrames);
  EXPECT_EQ(j["per_joint"].size(), CanonicalJointNames().size());
  EXPECT_TRUE(j["per_joint"].contains("left_wrist"));
  EXPECT_TRUE(j["joint_angles"].is_object());
  EXPECT_TRUE(j["silhouettes"].is_null());  // no body.glb in this result
  EXPECT_TRUE(j["accel_error_mm_per_frame2"].is_number());
  ASSERT_EQ(j["per_frame"].size(), static_cast<size_t>(kFrames));
  EXPECT_EQ(j["per_frame"][0]["index"], r->per_frame[0].index);
  EXPECT_TRUE(j["per_frame"][0]["mpjpe_mm"].is_number());
  EXPECT_TRUE(j["per_frame"][0]["valid"].is_boolean());
  EXPECT_TRUE(j["worst_second"]["mpjpe_mm"].is_number());
  EXPECT_FALSE(j["notes"].empty());
  const std::string table = FormatEvalReport(*r);
  for (const char* part :
       {"MPJPE", "PA-MPJPE", "worst second", "left_wrist", "silhouette IoU", "surface", "note:"}) {
    EXPECT_NE(table.find(part), std::string::npos) << part << "\n" << table;
  }
}

TEST_F(Eval, BadInputsAreErrorsNamingTheirFile) {
  const fs::path result = MakeResult("eval_bad", truth(), nullptr, false, false);
  auto missing = EvaluateResult(result, capture() / "nowhere");
  testing::ExpectError(missing.status(), {"truth folder", "nowhere", "not found"}, "no truth");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  const fs::path empty = testing::ScratchDir("eval_bad_empty_truth");
  testing::ExpectError(EvaluateResult(result, empty).status(),
                       {"eval_bad_empty_truth", "joints.json"}, "truth without joints.json");
  testing::ExpectError(EvaluateResult(capture() / "nothing", capture()).status(),
                       {"result folder", "nothing"}, "no result");

  // A frame with a joint missing.
  Json j = ReadJson(result / "joints.json");
  j["frames"][2]["joints"].erase(3);
  const fs::path short_frame = testing::ScratchDir("eval_bad_count");
  WriteJson(short_frame / "joints.json", j);
  testing::ExpectError(
      EvaluateResult(short_frame, capture()).status(),
      {"eval_bad_count/joints.json", "frames[2].joints", "20 joints", "joint_names has 21"},
      "wrong joint count");

  // A canonical joint missing from the result.
  JointsFile renamed = truth();
  renamed.joint_names[CanonicalIndex("neck")] = "collar";
  const fs::path no_neck = MakeResult("eval_bad_names", renamed, nullptr, false, false);
  testing::ExpectError(EvaluateResult(no_neck, capture()).status(),
                       {"eval_bad_names/joints.json", "'neck'"}, "canonical joint missing");

  // No frame in common.
  JointsFile later = truth();
  for (JointsFile::Frame& f : later.frames) f.index += 100;
  const fs::path shifted = MakeResult("eval_bad_frames", later, nullptr, false, false);
  testing::ExpectError(EvaluateResult(shifted, capture()).status(), {"no frame index"},
                       "no common frame");

  // A report.json that is there but broken.
  const std::vector<TrackEntry> track = TrueTrack();
  const fs::path broken = MakeResult("eval_bad_report", truth(), &track, false, false);
  Json report = ReadJson(broken / "report.json");
  report["track"]["frames"][1]["q"].erase(0);
  WriteJson(broken / "report.json", report);
  testing::ExpectError(EvaluateResult(broken, capture()).status(),
                       {"report.json", "track.frames[1].q", "track.dof_names"}, "short q");
  report["format"] = "something/1";
  WriteJson(broken / "report.json", report);
  testing::ExpectError(EvaluateResult(broken, capture()).status(), {"report.json", "format"},
                       "wrong format");

  EvalOptions o;
  o.iou_frame_step = -1;
  testing::ExpectError(EvaluateResult(result, capture(), o).status(), {"iou_frame_step"},
                       "bad option");
}

}  // namespace
}  // namespace mocap
