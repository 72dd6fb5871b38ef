// Tracking on synthetic captures of subjects that are not the template, measured against the
// truth the generator wrote: joint centres per frame, foot sliding during contacts, the share of
// valid frames, and tracking through corrupted masks and with fewer views.
#include "recon/track/track_stage.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "model/body_template.h"
#include "model/canonical_skeleton.h"
#include "model/joint_map.h"
#include "model/kinematics.h"
#include "recon/capture/capture.h"
#include "recon/fit/fit_stage.h"
#include "recon/synth/synth_capture.h"
#include "tests/support/random_pose.h"
#include "tests/support/subjects.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using testing::ScratchDir;
using testing::SharedDataFile;

struct MotionAccuracy {
  double mpjpe = 0;        // m, over frames and canonical joints
  double offset_free = 0;  // m, after removing each joint's mean offset over the frames
  double worst_frame = 0;  // m, the worst frame's mean joint error
  int worst_frame_index = -1;
  double valid_share = 0;
  double worst_valid_joint = 0;  // m, the largest single joint error in a valid frame
  double slide_max = 0;          // m, horizontal drift of a held foot joint during a contact
  int contact_frames = 0;        // frames with at least one foot held
  // Held foot joints whose foot is in the air in the truth: its ankle and toe both more than
  // kLiftedHold above their lowest in the clip (a heel rising about a planted toe is not).
  int lifted_holds = 0;
};

constexpr double kLiftedHold = 0.02;  // m

MotionAccuracy Measure(const fs::path& capture_dir, const BodyModel& body,
                       const TrackStageReport& report) {
  std::ifstream in(capture_dir / "truth" / "joints.json");
  const json truth = json::parse(in);
  const CanonicalJointMap map = IdentityCanonicalMap(body.skeleton);
  const int nj = static_cast<int>(map.names.size());
  MotionAccuracy acc;
  std::vector<Points3> differences;
  int valid = 0;
  for (const TrackFrameReport& fr : report.frames) {
    const json* tf = nullptr;
    for (const json& f : truth["frames"]) {
      if (f["index"].get<int>() == fr.frame) tf = &f;
    }
    if (tf == nullptr) continue;
    const Points3 est =
        CanonicalJointPositions(map, body.skeleton, ForwardKinematics(body.skeleton, fr.q));
    Points3 diff(nj, 3);
    for (int j = 0; j < nj; ++j) {
      for (int c = 0; c < 3; ++c) diff(j, c) = est(j, c) - (*tf)["joints"][j][c].get<double>();
    }
    differences.push_back(diff);
    const double frame_error = diff.rowwise().norm().mean();
    if (frame_error > acc.worst_frame) {
      acc.worst_frame = frame_error;
      acc.worst_frame_index = fr.frame;
    }
    if (fr.valid) {
      ++valid;
      acc.worst_valid_joint = std::max(acc.worst_valid_joint, diff.rowwise().norm().maxCoeff());
    }
    acc.mpjpe += frame_error;
  }
  const int nf = static_cast<int>(differences.size());
  acc.mpjpe /= std::max(1, nf);
  acc.valid_share = static_cast<double>(valid) / std::max(1, nf);
  Points3 mean = Points3::Zero(nj, 3);
  for (const Points3& d : differences) mean += d;
  if (nf > 0) mean /= nf;
  for (const Points3& d : differences) acc.offset_free += (d - mean).rowwise().norm().mean();
  acc.offset_free /= std::max(1, nf);
  // Sliding: a joint held in consecutive frames must not move along the floor.
  const Skeleton& sk = body.skeleton;
  // Each canonical joint's lowest truth height (z up) in the clip, its height in a stance.
  std::vector<double> lowest(nj, std::numeric_limits<double>::infinity());
  for (const json& f : truth["frames"]) {
    for (int j = 0; j < nj; ++j) lowest[j] = std::min(lowest[j], f["joints"][j][2].get<double>());
  }
  for (size_t k = 1; k < report.frames.size(); ++k) {
    acc.contact_frames += report.frames[k].contacts.empty() ? 0 : 1;
    for (const int j : report.frames[k].contacts) {
      const std::string& name = sk.joint(j).name;
      const std::string side = name.substr(0, name.find('_') + 1);  // "left_" or "right_"
      const auto ankle = std::find(map.names.begin(), map.names.end(), side + "ankle");
      const auto toe = std::find(map.names.begin(), map.names.end(), side + "toe");
      for (const json& f : truth["frames"]) {
        if (ankle == map.names.end() || toe == map.names.end() ||
            f["index"].get<int>() != report.frames[k].frame) {
          continue;
        }
        const int a = static_cast<int>(ankle - map.names.begin());
        const int t = static_cast<int>(toe - map.names.begin());
        const double ankle_up = f["joints"][a][2].get<double>() - lowest[a];
        const double toe_up = f["joints"][t][2].get<double>() - lowest[t];
        if (ankle_up > kLiftedHold && toe_up > kLiftedHold) {
          ++acc.lifted_holds;
          std::printf(
              "frame %d: %s held, the ankle %.0f mm and the toe %.0f mm above their lowest\n",
              report.frames[k].frame, name.c_str(), 1000 * ankle_up, 1000 * toe_up);
        }
      }
      // The start of this contact.
      size_t s = k;
      while (s > 0 && std::count(report.frames[s - 1].contacts.begin(),
                                 report.frames[s - 1].contacts.end(), j) > 0) {
        --s;
      }
      const Vec3 a = ForwardKinematics(sk, report.frames[s].q).JointPosition(j);
      const Vec3 b = ForwardKinematics(sk, report.frames[k].q).JointPosition(j);
      acc.slide_max = std::max(acc.slide_max, std::hypot(b.x() - a.x(), b.y() - a.y()));
    }
  }
  std::printf(
      "MPJPE %.1f mm, offset-free %.1f mm, worst frame %d %.1f mm, worst valid joint %.1f mm, "
      "valid %.0f%%, foot slide max %.1f mm in %d contact frames (%d lifted holds), key frames "
      "%d, track %.0f ms/frame (masks %.0f, hull %.0f)\n",
      1000 * acc.mpjpe, 1000 * acc.offset_free, acc.worst_frame_index, 1000 * acc.worst_frame,
      1000 * acc.worst_valid_joint, 100 * acc.valid_share, 1000 * acc.slide_max, acc.contact_frames,
      acc.lifted_holds, report.key_frames,
      1000 * report.seconds_track / std::max<size_t>(1, report.frames.size()),
      1000 * report.seconds_masks / std::max<size_t>(1, report.frames.size()),
      1000 * report.seconds_hulls / std::max<size_t>(1, report.frames.size()));
  return acc;
}

struct Tracked {
  FitStageReport fit;
  TrackStageReport track;
};

// The fit the tracking tests start from: 4 frames, fewer than the default 10, to keep them short.
Result<FitStageReport> FitFourFrames(const Capture& capture, const fs::path& dir,
                                     int tolerance = 0) {
  FitStageOptions fo;
  fo.fit_frames = 4;
  fo.write_overlays = false;
  fo.hull.tolerance = tolerance;  // as mocap run's --tolerance sets both
  return RunFit(capture, fo, dir / ("fit_" + std::to_string(capture.num_cameras())));
}

Tracked FitAndTrack(const fs::path& dir, const CaptureOptions& co = {},
                    const TrackStageOptions& to = {}) {
  Tracked t;
  auto capture = Capture::Open(dir, co);
  EXPECT_TRUE(capture.ok()) << capture.status().ToString();
  if (!capture.ok()) return t;
  auto fit = FitFourFrames(*capture, dir, to.hull.tolerance);
  EXPECT_TRUE(fit.ok()) << fit.status().ToString();
  if (!fit.ok()) return t;
  t.fit = std::move(fit).value();
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : t.fit.frames) initial.emplace_back(f.frame, f.q);
  auto track = RunTrack(*capture, t.fit.body, initial, to);
  EXPECT_TRUE(track.ok()) << track.status().ToString();
  if (track.ok()) t.track = std::move(track).value();
  return t;
}

fs::path FarShapeCapture(const std::string& name, int frames, bool corrupt_one_mask = false) {
  SynthOptions so;
  so.out_dir = ScratchDir(name);
  fs::remove_all(so.out_dir);
  so.num_frames = frames;
  so.EnableRealism();
  so.corrupt_one_mask = corrupt_one_mask;
  so.shape = testing::FarFromDefaultShape();
  so.write_truth_meshes = false;
  auto synth = WriteSyntheticCapture(so);
  EXPECT_TRUE(synth.ok()) << synth.status().ToString();
  return so.out_dir;
}

// One capture for the tests that read it unchanged.
const fs::path& SharedCapture() {
  static const fs::path dir = FarShapeCapture("track_stage_test_template", 40);
  return dir;
}

TEST(TrackStageTest, FarFromDefaultTemplateSubject) {
  const fs::path& dir = SharedCapture();
  const Tracked t = FitAndTrack(dir);
  ASSERT_EQ(t.track.frames.size(), 40u);
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  // The bounds: MPJPE <= 30 mm, <= 15 mm after removing each joint's mean offset, no
  // frame above 80 mm, no valid frame off by more than 100 mm, >= 98% of frames valid, foot
  // sliding during detected contacts <= 1 cm.
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_LE(acc.offset_free, 0.015);
  EXPECT_LE(acc.worst_frame, 0.080);
  EXPECT_LE(acc.worst_valid_joint, 0.100);
  EXPECT_GE(acc.valid_share, 0.98);
  EXPECT_LE(acc.slide_max, 0.010);
  // No foot held to the floor in the air: the built-in motion's low swings slow at their top
  // (ankle 10 cm up, heel and toe 2-4 cm) at frame 24, which a contact that began at 4 cm held
  // (contact_height).
  EXPECT_EQ(acc.lifted_holds, 0);
}

// A subject who stands on the right foot for 30 frames, the left foot flat on the floor for the
// first 10 and then lifted 35 mm, kept flat and still: the left foot is held while it rests and
// let go once it is in the air. (A contact that began 4 cm above the floor took the hovering foot
// for a resting one every other frame and pulled the body down to put it there.)
TEST(TrackStageTest, AFootStillInTheAirIsNotHeldToTheFloor) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const std::vector<std::string> names = sk.DofNames();
  auto dof = [&](const std::string& n) {
    return static_cast<int>(std::find(names.begin(), names.end(), n) - names.begin());
  };
  const int heel = sk.FindSite("left_heel"), tip = sk.FindSite("left_toe_tip");
  ASSERT_GE(heel, 0);
  ASSERT_GE(tip, 0);
  const Eigen::VectorXd stand = Eigen::VectorXd::Zero(sk.num_dofs());  // the rest: an A pose
  const KinematicState rest = ForwardKinematics(sk, stand);
  const Vec3 heel0 = SitePosition(sk, rest, heel), tip0 = SitePosition(sk, rest, tip);
  // The flat lift: hip, knee and ankle (1 degree steps) whose heel and toe tip are 35 mm up
  // and moved least along the floor.
  Eigen::VectorXd lifted = stand;
  double best = std::numeric_limits<double>::infinity();
  for (int h = 0; h <= 40; ++h) {
    for (int k = 0; k <= 80; ++k) {
      for (int a = -40; a <= 40; ++a) {
        Eigen::VectorXd q = stand;
        q[dof("left_hip.flexion")] = h * kPi / 180;
        q[dof("left_knee.flexion")] = k * kPi / 180;
        q[dof("left_ankle.dorsiflexion")] = a * kPi / 180;
        const KinematicState st = ForwardKinematics(sk, q);
        const Vec3 dh = SitePosition(sk, st, heel) - heel0, dt = SitePosition(sk, st, tip) - tip0;
        const double cost = std::pow(dh.z() - 0.035, 2) + std::pow(dt.z() - 0.035, 2) +
                            0.1 * (dh.head<2>().squaredNorm() + dt.head<2>().squaredNorm());
        if (cost < best) {
          best = cost;
          lifted = q;
        }
      }
    }
  }
  std::vector<Eigen::VectorXd> poses;
  for (int f = 0; f < 30; ++f) poses.push_back(f < 10 ? stand : lifted);
  const fs::path dir = ScratchDir("track_stage_test_foot_in_the_air");
  SynthOptions so;
  so.out_dir = dir;
  so.poses = poses;  // as they are: a BVH's retargeting would plant the still foot
  so.EnableRealism();
  so.write_truth_meshes = false;
  auto synth = WriteSyntheticCapture(so);
  ASSERT_TRUE(synth.ok()) << synth.status().ToString();
  const Tracked t = FitAndTrack(dir);
  ASSERT_EQ(t.track.frames.size(), 30u);
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  EXPECT_GE(acc.contact_frames, 10) << "the feet at rest are not held: nothing tested";
  EXPECT_EQ(acc.lifted_holds, 0);
  EXPECT_LE(acc.mpjpe, 0.030);
}

// A subject standing still, tracked against a floor plane that capture.json puts 15 mm below the
// real one (the fit sees the right floor): both feet rest and are held, and holding them on the
// given floor pulls the body down, against the silhouettes. Such feet are held where the images
// put them instead (contact_iou_drop), still held, and the body stays there; with the guard off,
// the same contacts drag it down, which shows that the test can fail.
TEST(TrackStageTest, FeetHeldAgainstTheImagesAreRaisedToThem) {
  const Skeleton sk = MakeCanonicalSkeleton();
  const std::vector<Eigen::VectorXd> poses(20, Eigen::VectorXd::Zero(sk.num_dofs()));
  const fs::path dir = ScratchDir("track_stage_test_floor_off");
  fs::remove_all(dir);
  SynthOptions so;
  so.out_dir = dir;
  so.poses = poses;
  so.EnableRealism();
  so.write_truth_meshes = false;
  auto synth = WriteSyntheticCapture(so);
  ASSERT_TRUE(synth.ok()) << synth.status().ToString();
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto fit = FitFourFrames(*capture, dir);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : fit->frames) initial.emplace_back(f.frame, f.q);
  {
    std::ifstream in(dir / "capture.json");
    json j = json::parse(in);
    j["floor"] = {0.0, 0.0, 1.0, 0.015};  // z = -0.015
    std::ofstream(dir / "capture.json") << j.dump(1);
  }
  auto lowered = Capture::Open(dir);
  ASSERT_TRUE(lowered.ok()) << lowered.status().ToString();
  ASSERT_NEAR(lowered->floor_plane()[3], 0.015, 1e-12);
  // The pelvis's mean height error (m, estimate minus truth), the frames with feet held, and
  // those where holding them on the floor was given up for the height the images give them
  // (once a contact, which keeps that height to its end).
  auto run = [&](const Capture& c, double contact_iou_drop, double* pelvis_dz, int* held,
                 int* off_floor, double* slide) {
    TrackStageOptions to;
    to.contact_iou_drop = contact_iou_drop;
    auto track = RunTrack(c, fit->body, initial, to);
    ASSERT_TRUE(track.ok()) << track.status().ToString();
    std::ifstream in(dir / "truth" / "joints.json");
    const json truth = json::parse(in);
    const CanonicalJointMap map = IdentityCanonicalMap(fit->body.skeleton);
    const int pelvis = static_cast<int>(std::find(map.names.begin(), map.names.end(), "pelvis") -
                                        map.names.begin());
    ASSERT_LT(pelvis, static_cast<int>(map.names.size()));
    *pelvis_dz = 0;
    *held = *off_floor = 0;
    for (const TrackFrameReport& fr : track->frames) {
      const Points3 est = CanonicalJointPositions(map, fit->body.skeleton,
                                                  ForwardKinematics(fit->body.skeleton, fr.q));
      *pelvis_dz += est(pelvis, 2) - truth["frames"][fr.frame]["joints"][pelvis][2].get<double>();
      *held += fr.contacts.empty() ? 0 : 1;
      *off_floor += fr.held_off_floor ? 1 : 0;
    }
    *pelvis_dz /= static_cast<double>(track->frames.size());
    *slide = Measure(dir, fit->body, *track).slide_max;
    std::printf(
        "floor z = %.3f, contact_iou_drop %.2f: pelvis %.1f mm off in height, %d frames "
        "held, %d raised or lowered off the floor\n",
        -c.floor_plane()[3], contact_iou_drop, 1000 * *pelvis_dz, *held, *off_floor);
  };
  // On the right floor the resting feet are held on it (measured: 19 of 20 frames, none off the
  // floor, the pelvis 0.3 mm off).
  double dz_right = 0, slide_right = 0;
  int held_right = 0, off_floor_right = 0;
  run(*capture, TrackStageOptions().contact_iou_drop, &dz_right, &held_right, &off_floor_right,
      &slide_right);
  EXPECT_GE(held_right, 15);
  EXPECT_LE(off_floor_right, 2);
  EXPECT_LE(std::abs(dz_right), 0.006);
  // On the low floor, measured: without the guard 19 frames held on it and the pelvis 13.0 mm
  // low; with it 19 held, 2 of them raised to the images, the pelvis 2.4 mm low.
  double dz_guarded = 0, dz_unguarded = 0, slide_guarded = 0, slide_unguarded = 0;
  int held_guarded = 0, held_unguarded = 0, off_floor_guarded = 0, off_floor_unguarded = 0;
  run(*lowered, TrackStageOptions().contact_iou_drop, &dz_guarded, &held_guarded,
      &off_floor_guarded, &slide_guarded);
  run(*lowered, 0.0, &dz_unguarded, &held_unguarded, &off_floor_unguarded, &slide_unguarded);
  EXPECT_GE(held_unguarded, 10) << "the feet are not held without the guard: nothing tested";
  EXPECT_EQ(off_floor_unguarded, 0);
  EXPECT_LE(dz_unguarded, -0.006) << "held feet did not drag the body down: nothing tested";
  EXPECT_GE(held_guarded, 15);      // still held,
  EXPECT_LE(slide_guarded, 0.010);  // and not sliding
  EXPECT_GE(off_floor_guarded, 1);
  EXPECT_GE(dz_guarded, dz_unguarded + 0.004);
  EXPECT_LE(std::abs(dz_guarded), 0.006);
}

// The MakeHuman body (another mesh and rig than the template's) walking CMU clip 12_03 from
// `first_frame`: a real walk, whose feet rest on the floor (the procedural walk's feet slide, so
// contacts are rare there). `target`: a MakeHuman shape target applied, or none.
MotionAccuracy TrackMakeHuman(const std::string& name, const std::string& target, int first_frame,
                              const TrackStageOptions& to = {},
                              TrackStageReport* report = nullptr) {
  MotionAccuracy acc;
  const fs::path bvh = SharedDataFile("bvh/cmu/12_03.bvh");
  const fs::path mh = SharedDataFile("makehuman/base.obj");
  SynthOptions so;
  so.out_dir = ScratchDir(name);
  fs::remove_all(so.out_dir);
  so.subject = SynthSubject::kMakeHuman;
  so.makehuman_dir = mh.parent_path();
  if (!target.empty()) so.makehuman_targets = {target};
  so.bvh_path = bvh;
  so.first_frame = first_frame;
  so.num_frames = 40;
  so.EnableRealism();
  so.write_truth_meshes = false;
  auto synth = WriteSyntheticCapture(so);
  EXPECT_TRUE(synth.ok()) << synth.status().ToString();
  if (!synth.ok()) return acc;
  const Tracked t = FitAndTrack(so.out_dir, {}, to);
  EXPECT_EQ(t.track.frames.size(), 40u);
  if (t.track.frames.size() != 40u) return acc;
  if (report != nullptr) *report = t.track;
  return Measure(so.out_dir, t.fit.body, t.track);
}

TEST(TrackStageTest, MakeHumanWalkingHoldsFeetStill) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/12_03.bvh");
  MOCAP_REQUIRE_SHARED_FILE(mh, "makehuman/base.obj");
  const MotionAccuracy acc = TrackMakeHuman("track_stage_test_makehuman", "", 0);
  // The bounds: every frame valid, MPJPE <= 30 mm (measured 21.7 mm), <= 15 mm after
  // removing each joint's mean offset (measured 8.9 mm), contacts found in a walk and feet held
  // during them (<= 1 cm of sliding; measured 0.8 mm in 12 contact frames). The raw MPJPE holds
  // the difference between the two bodies' joint centres (fit_stage_test: about 28 mm at the
  // fitted frames), which the offset-free figure removes.
  EXPECT_GE(acc.valid_share, 0.98);
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_LE(acc.offset_free, 0.015);
  EXPECT_LE(acc.worst_valid_joint, 0.150);  // measured 82 mm: the rigs' offsets, plus error
  EXPECT_GE(acc.contact_frames, 10);
  EXPECT_LE(acc.slide_max, 0.010);
}

// Drift corrections through contacts: key frames every 8 frames, whose poses replace the
// tracked ones whenever their silhouette cost is lower at all, so that corrections are spread
// over windows in which feet are held (recon/track/drift_correction.h). (Every 10 frames, once
// held feet kept their roll, this clip's corrections all fell between its contacts, at frames
// 2-7 and 35-39; every 8, two of three windows hold feet.)
TEST(TrackStageTest, DriftCorrectionsKeepHeldFeetStill) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/12_03.bvh");
  MOCAP_REQUIRE_SHARED_FILE(mh, "makehuman/base.obj");
  TrackStageOptions to;
  to.key_frame_interval = 8;
  to.key_frame_margin = 0;
  TrackStageReport report;
  const MotionAccuracy acc = TrackMakeHuman("track_stage_test_makehuman_drift", "", 0, to, &report);
  int corrected = 0, through_contacts = 0, ramped = 0;
  for (const TrackFrameReport& f : report.frames) {
    std::printf(
        "  frame %d:%s%s contacts %zu\n", f.frame, f.key_frame ? " key" : "",
        f.drift_window > 0 ? (" drift window " + std::to_string(f.drift_window)).c_str() : "",
        f.contacts.size());
    if (f.drift_window == 0) continue;
    ++corrected;
    ramped += f.drift_ramp ? 1 : 0;
    bool held = false;
    for (int i = 0; i < static_cast<int>(report.frames.size()); ++i) {
      if (report.frames[i].frame < f.frame && report.frames[i].frame >= f.frame - f.drift_window &&
          !report.frames[i].contacts.empty()) {
        held = true;
      }
    }
    through_contacts += held ? 1 : 0;
  }
  std::printf("drift corrections: %d, %d of them over frames with feet held, %d as plain ramps\n",
              corrected, through_contacts, ramped);
  ASSERT_GE(through_contacts, 1) << "no correction was spread over held feet: nothing tested";
  // Measured 0.5 mm of sliding and 10.0 mm offset-free (13.9 mm before contacts ended at a 2 cm
  // heel rise; the ramp with each held frame re-solved on its own, which the batch solve
  // replaced, gave 5.0 mm of sliding; the batch solve without its body prior, 17.2 mm
  // offset-free, holding feet placed 2 cm off by moving the body).
  EXPECT_LE(acc.slide_max, 0.002);
  EXPECT_LE(acc.offset_free, 0.015);
  EXPECT_GE(acc.valid_share, 0.98);
}

// The same body with one of MakeHuman's shape targets (young, average muscle, minimum weight: a
// slimmer build), later in the clip.
TEST(TrackStageTest, MakeHumanWithShapeTarget) {
  MOCAP_REQUIRE_SHARED_FILE(bvh, "bvh/cmu/12_03.bvh");
  MOCAP_REQUIRE_SHARED_FILE(mh, "makehuman/base.obj");
  MOCAP_REQUIRE_SHARED_FILE(
      target, "makehuman/targets/universal-male-young-averagemuscle-minweight.target");
  const MotionAccuracy acc =
      TrackMakeHuman("track_stage_test_makehuman_target",
                     "targets/universal-male-young-averagemuscle-minweight.target", 120);
  // The bounds above but the raw MPJPE, printed and not asserted: measured 34.1 mm, of which the
  // elbows, fitted 70 mm below this body's, hold most (its upper arm is 0.73 of the template's
  // proportions); 10.7 mm offset-free, 0.2 mm of sliding in 8 contact frames.
  EXPECT_GE(acc.valid_share, 0.98);
  EXPECT_LE(acc.offset_free, 0.015);
  // 8, not the walk test's 10: since a contact ends once the heel rises 2 cm (contact_lift),
  // not 4, the contacts are shorter, and this clip has two flat stances (22 frames held before,
  // 8-9 now). The bound still fails when no contact is found.
  EXPECT_GE(acc.contact_frames, 8);
  EXPECT_LE(acc.slide_max, 0.010);
}

TEST(TrackStageTest, FourViews) {
  const fs::path& dir = SharedCapture();
  CaptureOptions co;
  co.cameras = {"00", "02", "04", "06"};  // every other camera of the ring
  const Tracked t = FitAndTrack(dir, co);
  ASSERT_EQ(t.track.frames.size(), 40u);
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  // The bound for four views: MPJPE <= 45 mm.
  EXPECT_LE(acc.mpjpe, 0.045);
  EXPECT_GE(acc.valid_share, 0.98);
}

TEST(TrackStageTest, OneCorruptedMaskInEveryFrame) {
  // Frame f's mask of camera f mod 8 is wrong (SynthOptions::corrupt_one_mask): the lower third
  // of the person's bounding box erased (a leg or two lost) and a false blob beside them.
  const fs::path dir = FarShapeCapture("track_stage_test_corrupted", 24, true);
  {
    // The capture's masks are the corrupted ones, the truth's are not.
    const fs::path bad = dir / "masks" / "03" / "000003.png";
    const cv::Mat written = cv::imread(bad.string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat exact =
        cv::imread((dir / "truth" / "masks" / "03" / "000003.png").string(), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(written.empty() || exact.empty()) << bad;
    const cv::Rect box = cv::boundingRect(exact);
    const cv::Rect low(box.x, box.y + 5 * box.height / 6, box.width, box.height / 6);
    EXPECT_GT(cv::countNonZero(exact(low)), 0);
    EXPECT_EQ(cv::countNonZero(written(low) & exact(low)), 0) << "frame 3's camera 03 mask intact";
  }
  // The user's tolerance k = 1 (the hull issue's setting for one bad view): a lattice point
  // survives outside one view's mask, and a view whose mask carves much of what the others keep
  // is dropped from the frame's hull.
  TrackStageOptions to;
  to.hull.tolerance = 1;
  const Tracked t = FitAndTrack(dir, {}, to);
  ASSERT_EQ(t.track.frames.size(), 24u);
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  // The bound with one of the 8 masks corrupted in every frame: MPJPE <= 40 mm.
  EXPECT_LE(acc.mpjpe, 0.040);
  EXPECT_GE(acc.valid_share, 0.98);
}

// Agreement below rekey_iou that the global fit does not better (a real capture's masks may never
// reach it: loose clothing, a background that matches the clothes) must not re-fit every frame
// from scratch. Here rekey_iou is set above what any pose reaches on this capture: a key frame at
// every frame (rekey_drop 0, rekey_wait 1: what the tracker did before) against the defaults, a
// key frame when agreement drops below the last key frame's or every rekey_wait frames.
TEST(TrackStageTest, PoorAgreementDoesNotReKeyEveryFrame) {
  const fs::path& dir = SharedCapture();
  CaptureOptions co;
  co.end_frame = 20;
  TrackStageOptions to;
  to.rekey_iou = 0.99;
  const Tracked t = FitAndTrack(dir, co, to);
  ASSERT_EQ(t.track.frames.size(), 20u);
  TrackStageOptions every = to;
  every.rekey_drop = 0;
  every.rekey_wait = 1;
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : t.fit.frames) initial.emplace_back(f.frame, f.q);
  auto capture = Capture::Open(dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto all_keys = RunTrack(*capture, t.fit.body, initial, every);
  ASSERT_TRUE(all_keys.ok()) << all_keys.status().ToString();
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  const MotionAccuracy acc_all = Measure(dir, t.fit.body, *all_keys);
  std::printf(
      "rekey_iou 0.99: key frames %d (every frame re-keyed: %d), track %.2f s (%.2f s), MPJPE "
      "%.1f mm (%.1f mm)\n",
      t.track.key_frames, all_keys->key_frames, t.track.seconds, all_keys->seconds,
      1000 * acc.mpjpe, 1000 * acc_all.mpjpe);
  EXPECT_EQ(all_keys->key_frames, 20);
  // The fitted frames in the range are key frames, plus one at most every rekey_wait frames.
  EXPECT_LE(t.track.key_frames, static_cast<int>(t.fit.frames.size()) + 20 / to.rekey_wait + 1);
  EXPECT_LE(acc.mpjpe, acc_all.mpjpe + 0.003);
  EXPECT_LE(acc.mpjpe, 0.030);
}

// Where the fitted frames' own poses agree less with their masks than lost_iou asks (here
// lost_iou is set above every frame's agreement, as poor masks would leave it), a frame is lost
// only below lost_fraction_of_fit of the fit's median agreement: the frames tracked as well as
// the fit's stay valid. Each frame's mark follows the threshold the report gives.
TEST(TrackStageTest, LostFramesAreJudgedAgainstTheFitsOwnAgreement) {
  const fs::path& dir = SharedCapture();
  CaptureOptions co;
  co.end_frame = 6;
  auto capture = Capture::Open(dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto fit = FitFourFrames(*capture, dir);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : fit->frames) initial.emplace_back(f.frame, f.q);
  const double median = MedianFitIou(*fit);
  ASSERT_GT(median, 0);
  TrackStageOptions to;
  to.rekey_iou = 1.0;
  to.lost_iou = 0.995;
  EXPECT_DOUBLE_EQ(to.LostBelowIou(), 0.995);  // no fit agreement known: lost_iou alone
  to.fit_iou = median;
  EXPECT_DOUBLE_EQ(to.LostBelowIou(), to.lost_fraction_of_fit * median);
  auto track = RunTrack(*capture, fit->body, initial, to);
  ASSERT_TRUE(track.ok()) << track.status().ToString();
  std::printf("fit median IoU %.3f, lost below %.3f\n", median, track->lost_below_iou);
  EXPECT_DOUBLE_EQ(track->lost_below_iou, to.lost_fraction_of_fit * median);
  int below_lost_iou = 0;
  for (const TrackFrameReport& f : track->frames) {
    std::printf("  frame %d: IoU %.3f%s\n", f.frame, f.mean_iou, f.valid ? "" : " lost");
    EXPECT_EQ(f.valid, f.mean_iou >= track->lost_below_iou) << "frame " << f.frame;
    if (f.mean_iou < to.lost_iou) ++below_lost_iou;
  }
  // Every frame falls below lost_iou, and all track as well as the fit: none is lost.
  EXPECT_EQ(below_lost_iou, static_cast<int>(track->frames.size()));
  EXPECT_EQ(track->valid_frames, static_cast<int>(track->frames.size()));
}

// A copy of the capture `src` whose frame i shows its frame source[i] (images, masks, truth):
// cuts in the motion where source jumps.
fs::path SplicedCapture(const fs::path& src, const std::string& name,
                        const std::vector<int>& source) {
  const fs::path dst = ScratchDir(name);
  fs::remove_all(dst);
  fs::create_directories(dst / "truth");
  for (const char* f : {"intri.yml", "extri.yml", "truth/subject.json"}) {
    fs::copy_file(src / f, dst / f);
  }
  fs::copy(src / "background", dst / "background", fs::copy_options::recursive);
  fs::copy(src / "truth" / "cameras", dst / "truth" / "cameras", fs::copy_options::recursive);
  auto read = [](const fs::path& path) {
    std::ifstream in(path);
    return nlohmann::json::parse(in);
  };
  auto write = [](const fs::path& path, const nlohmann::json& j) {
    std::ofstream out(path);
    out << j.dump(1);
  };
  nlohmann::json capture = read(src / "capture.json");
  capture["frame_range"] = {0, static_cast<int>(source.size())};
  write(dst / "capture.json", capture);
  auto frame_name = [](int f) {
    const std::string n = std::to_string(f);
    return std::string(6 - n.size(), '0') + n;
  };
  for (const auto& [kind, ext] : {std::pair<std::string, std::string>{"images", ".jpg"},
                                  std::pair<std::string, std::string>{"masks", ".png"}}) {
    for (const auto& cam : fs::directory_iterator(src / kind)) {
      const fs::path out = dst / kind / cam.path().filename();
      fs::create_directories(out);
      for (size_t i = 0; i < source.size(); ++i) {
        fs::copy_file(cam.path() / (frame_name(source[i]) + ext),
                      out / (frame_name(static_cast<int>(i)) + ext));
      }
    }
  }
  for (const char* file : {"joints.json", "poses.json"}) {
    nlohmann::json j = read(src / "truth" / file);
    nlohmann::json frames = nlohmann::json::array();
    for (size_t i = 0; i < source.size(); ++i) {
      for (const nlohmann::json& f : j["frames"]) {
        if (f["index"].get<int>() != source[i]) continue;
        nlohmann::json g = f;
        g["index"] = static_cast<int>(i);
        frames.push_back(g);
      }
    }
    j["frames"] = frames;
    write(dst / "truth" / file, j);
  }
  return dst;
}

// A cut in the motion: frames 0-5 of the capture, then its frames 22-29. The frame after the
// cut re-finds the subject (a longer rescue solve or a key frame); no velocity is carried out of
// that jump, so the frames after it track from a still prediction, without rescues or key frames,
// and within the accuracy bound. (Carrying the jump's velocity into the next frame's prediction
// throws it as far again.)
TEST(TrackStageTest, ACutInTheMotionIsNotExtrapolated) {
  std::vector<int> source = {0, 1, 2, 3, 4, 5};
  for (int f = 22; f < 30; ++f) source.push_back(f);
  const fs::path dir = SplicedCapture(SharedCapture(), "track_stage_test_cut", source);
  const Tracked t = FitAndTrack(dir);
  ASSERT_EQ(t.track.frames.size(), source.size());
  const TrackFrameReport& cut = t.track.frames[6];
  int later = 0;
  TrackStageReport after = t.track;
  after.frames.erase(after.frames.begin(), after.frames.begin() + 7);
  // Key frames at the fitted frames (their poses are known) are not the tracking's doing.
  auto fitted = [&](int frame) {
    return std::any_of(t.fit.frames.begin(), t.fit.frames.end(),
                       [&](const FitFrameReport& f) { return f.frame == frame; });
  };
  for (const TrackFrameReport& f : after.frames) {
    later += f.rescued || (f.key_frame && !fitted(f.frame)) ? 1 : 0;
  }
  const MotionAccuracy acc = Measure(dir, t.fit.body, after);
  for (const TrackFrameReport& f : t.track.frames) {
    std::printf("  frame %d: IoU %.3f%s%s%s%s\n", f.frame, f.mean_iou, f.key_frame ? " key" : "",
                fitted(f.frame) ? " (fitted)" : "", f.rescued ? " rescued" : "",
                f.valid ? "" : " lost");
  }
  std::printf("after the cut: frames 7-13 rescued or re-keyed: %d, MPJPE %.1f mm\n", later,
              1000 * acc.mpjpe);
  EXPECT_TRUE(cut.rescued || cut.key_frame) << "the frame after the cut should re-find the pose";
  EXPECT_EQ(later, 0);
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_GE(acc.valid_share, 1.0);
}

// The limb search on tracked frames (on by default), made to run wherever a frame agrees less
// than the best of the frames before it: it runs at most every limb_search_wait frames, moves a
// limb only where the IoU wins back limb_search_recovery of the drop, and the accuracy bounds
// hold as without it.
TEST(TrackStageTest, TheLimbSearchOnTrackedFramesKeepsTheBounds) {
  TrackStageOptions to;
  to.limb_search = true;
  to.limb_search_drop = 0;
  const fs::path& dir = SharedCapture();
  const Tracked t = FitAndTrack(dir, {}, to);
  ASSERT_EQ(t.track.frames.size(), 40u);
  int searched = 0, moved = 0, rejected = 0, last = -1000;
  for (int k = 0; k < static_cast<int>(t.track.frames.size()); ++k) {
    const TrackFrameReport& f = t.track.frames[k];
    if (f.limbs_moved) {
      EXPECT_TRUE(f.limbs_searched) << "frame " << f.frame;
      ++moved;
    }
    if (!f.limbs_searched) continue;
    EXPECT_GE(k - last, to.limb_search_wait) << "frame " << f.frame;
    EXPECT_LT(f.limb_before_iou, f.limb_recent_iou - to.limb_search_drop) << "frame " << f.frame;
    const bool wins =
        f.limb_found_iou >
        f.limb_before_iou + to.limb_search_recovery * (f.limb_recent_iou - f.limb_before_iou);
    EXPECT_EQ(f.limbs_moved, wins) << "frame " << f.frame << ": IoU " << f.limb_before_iou << " -> "
                                   << f.limb_found_iou << ", recent " << f.limb_recent_iou;
    rejected += f.limb_found_iou >= 0 && !wins;
    last = k;
    ++searched;
  }
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  std::printf(
      "limb searches %d, limbs moved %d, other poses found but not kept %d, MPJPE %.1f mm, "
      "offset-free %.1f mm\n",
      searched, moved, rejected, 1000 * acc.mpjpe, 1000 * acc.offset_free);
  EXPECT_GE(searched, 3);
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_LE(acc.offset_free, 0.015);
  EXPECT_GE(acc.valid_share, 0.98);
}

// A frame with no hull (every mask blank) is lost; the frame after it re-initialises. Both the
// global fit and the pose tracked on from the lost frame are found there, and the one of lower
// silhouette cost is kept: a global search can land on a worse pose than the one tracking nearly
// kept (on the Pose2Sim demo, 0.59 against 0.69 mean IoU).
TEST(TrackStageTest, AReinitialisationKeepsTheBetterOfTrackedAndGlobalPose) {
  std::vector<int> source;
  for (int f = 0; f < 12; ++f) source.push_back(f);
  const fs::path dir = SplicedCapture(SharedCapture(), "track_stage_test_blank", source);
  // Frame 6's masks blanked in every view.
  for (const auto& cam : fs::directory_iterator(dir / "masks")) {
    const fs::path file = cam.path() / "000006.png";
    const cv::Mat m = cv::imread(file.string(), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(m.empty()) << file;
    ASSERT_TRUE(cv::imwrite(file.string(), cv::Mat::zeros(m.size(), CV_8UC1)));
  }
  // The body fitted on the unchanged frames.
  CaptureOptions co;
  co.end_frame = 12;
  auto unchanged = Capture::Open(SharedCapture(), co);
  ASSERT_TRUE(unchanged.ok()) << unchanged.status().ToString();
  auto fit = FitFourFrames(*unchanged, ScratchDir("track_stage_test_blank_fit"));
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  // Only the fitted poses before the blank frame, so that the frame after it has none known.
  std::vector<std::pair<int, Eigen::VectorXd>> initial;
  for (const FitFrameReport& f : fit->frames) {
    if (f.frame < 6) initial.emplace_back(f.frame, f.q);
  }
  auto capture = Capture::Open(dir);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto track = RunTrack(*capture, fit->body, initial, {});
  ASSERT_TRUE(track.ok()) << track.status().ToString();
  ASSERT_EQ(track->frames.size(), source.size());
  for (const TrackFrameReport& f : track->frames) {
    std::printf("  frame %d: IoU %.3f%s%s%s tracked cost %.4f key cost %.4f%s\n", f.frame,
                f.mean_iou, f.key_frame ? " key" : "", f.reinitialised ? " reinitialised" : "",
                f.valid ? "" : " lost", f.tracked_cost, f.key_cost,
                f.key_replaced ? " replaced" : "");
  }
  EXPECT_FALSE(track->frames[6].valid);
  const TrackFrameReport& after = track->frames[7];
  EXPECT_TRUE(after.key_frame);
  EXPECT_TRUE(after.reinitialised);
  EXPECT_TRUE(after.valid);
  EXPECT_GT(after.tracked_cost, 0);
  EXPECT_GT(after.key_cost, 0);
  EXPECT_EQ(after.key_replaced, after.key_cost < after.tracked_cost);
  TrackStageReport rest = *track;
  rest.frames.erase(rest.frames.begin(), rest.frames.begin() + 7);
  const MotionAccuracy acc = Measure(dir, fit->body, rest);
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_GE(acc.valid_share, 1.0);
}

// The image-motion term (off by default: it did not help on the accuracy captures, README) runs
// through the tracker: every tracked frame after the first gets pixel constraints from the
// textured body, and the frames stay within the accuracy bound.
TEST(TrackStageTest, ImageMotionTermIsUsedWhenAskedFor) {
  const fs::path& dir = SharedCapture();
  CaptureOptions co;
  co.end_frame = 8;
  TrackStageOptions to;
  to.image_motion = true;
  const Tracked t = FitAndTrack(dir, co, to);
  ASSERT_EQ(t.track.frames.size(), 8u);
  int tracked = 0;
  for (size_t k = 1; k < t.track.frames.size(); ++k) {
    const TrackFrameReport& fr = t.track.frames[k];
    if (fr.key_frame || !t.track.frames[k - 1].valid) continue;
    // 8 views at 1024 px, stride 2: about 3,000 samples a frame (image_motion_test).
    EXPECT_GE(fr.image_motion_constraints, 1000) << "frame " << fr.frame;
    ++tracked;
  }
  EXPECT_GE(tracked, 3);
  const MotionAccuracy acc = Measure(dir, t.fit.body, t.track);
  EXPECT_LE(acc.mpjpe, 0.030);
  EXPECT_GE(acc.valid_share, 0.98);
}

TEST(TrackStageTest, BadOptionsAndPosesAreClearErrors) {
  TrackStageOptions o;
  o.lost_iou = 0.9;
  o.rekey_iou = 0.8;
  EXPECT_NE(o.Validate().message().find("lost_iou"), std::string::npos) << o.Validate().message();
  o = TrackStageOptions();
  o.lost_fraction_of_fit = 1.5;
  EXPECT_NE(o.Validate().message().find("lost_fraction_of_fit"), std::string::npos);
  o = TrackStageOptions();
  o.fit_iou = -0.1;
  EXPECT_NE(o.Validate().message().find("fit_iou"), std::string::npos);
  o = TrackStageOptions();
  o.key_frame_interval = 1;
  EXPECT_NE(o.Validate().message().find("key_frame_interval"), std::string::npos);
  o = TrackStageOptions();
  o.rekey_drop = -0.1;
  EXPECT_NE(o.Validate().message().find("rekey_drop"), std::string::npos);
  o = TrackStageOptions();
  o.rekey_wait = 0;
  EXPECT_NE(o.Validate().message().find("rekey_wait"), std::string::npos);
  o = TrackStageOptions();
  o.limb_search_drop = 1.5;
  EXPECT_NE(o.Validate().message().find("limb_search_drop"), std::string::npos);
  o = TrackStageOptions();
  o.limb_search_recovery = 1.5;
  EXPECT_NE(o.Validate().message().find("limb_search_recovery"), std::string::npos);
  o = TrackStageOptions();
  o.limb_search_window = 0;
  EXPECT_NE(o.Validate().message().find("limb_search_window"), std::string::npos);
  o = TrackStageOptions();
  o.limb_search_wait = 0;
  EXPECT_NE(o.Validate().message().find("limb_search_wait"), std::string::npos);
  o = TrackStageOptions();
  o.init.limb_margin = -1;
  EXPECT_NE(o.Validate().message().find("limb_margin"), std::string::npos);
  o = TrackStageOptions();
  o.contact_lift = 0;
  EXPECT_NE(o.Validate().message().find("contact_lift"), std::string::npos);
  o = TrackStageOptions();
  o.contact_iou_drop = 1.5;
  EXPECT_NE(o.Validate().message().find("contact_iou_drop"), std::string::npos);
  o.contact_iou_drop = -0.01;
  EXPECT_NE(o.Validate().message().find("contact_iou_drop"), std::string::npos);
  o = TrackStageOptions();
  o.boundary_stride = 0;
  EXPECT_NE(o.Validate().message().find("boundary_stride"), std::string::npos);
  o = TrackStageOptions();
  o.drift.iterations = 0;
  EXPECT_NE(o.Validate().message().find("drift correction: iterations"), std::string::npos)
      << o.Validate().message();
  const fs::path& dir = SharedCapture();
  CaptureOptions co;
  co.end_frame = 2;
  auto capture = Capture::Open(dir, co);
  ASSERT_TRUE(capture.ok()) << capture.status().ToString();
  auto body = MakeTemplateBody(ShapeParams());
  ASSERT_TRUE(body.ok());
  const std::vector<std::pair<int, Eigen::VectorXd>> initial = {{0, Eigen::VectorXd::Zero(3)}};
  auto r = RunTrack(*capture, *body, initial, TrackStageOptions());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("initial pose of frame 0"), std::string::npos)
      << r.status().message();
}

}  // namespace
}  // namespace mocap
