// Tests of the result folder's motion files (joints.json, motion.bvh, motion.glb) and of the
// atomic writes behind them.
#include "recon/export/motion_export.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <tiny_gltf.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "model/body_template.h"
#include "model/bvh.h"
#include "model/canonical_skeleton.h"
#include "model/gltf_io.h"
#include "model/kinematics.h"
#include "recon/export/atomic_file.h"
#include "tests/support/expect_error.h"
#include "tests/support/random_pose.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using ::mocap::testing::FindOnPath;
using ::mocap::testing::ShellQuote;

std::string ReadFile(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

void WriteText(const fs::path& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary);
  f << text;
}

// Files in `dir` whose name holds ".tmp": left-over temporaries.
std::vector<std::string> Temporaries(const fs::path& dir) {
  std::vector<std::string> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp") != std::string::npos) found.push_back(name);
  }
  return found;
}

// The canonical skeleton with one more joint that is not canonical (a jaw under the head), so
// that joints.json's "other joints" are exercised.
Skeleton SkeletonWithJaw() {
  Skeleton sk = MakeCanonicalSkeleton();
  Joint jaw;
  jaw.name = "jaw";
  jaw.parent = sk.Find("head");
  jaw.offset = Vec3(0, -0.05, -0.04);
  jaw.type = JointType::kHinge;
  jaw.axes = {Vec3::UnitX()};
  jaw.lower = {-0.1};
  jaw.upper = {0.5};
  jaw.dof_names = {"open"};
  sk.AddJoint(jaw);
  return sk;
}

// Frames with random poses at the given capture indices; every third frame is invalid.
std::vector<MotionFrame> RandomFrames(const Skeleton& sk, const std::vector<int>& indices,
                                      unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<MotionFrame> frames;
  for (size_t k = 0; k < indices.size(); ++k) {
    MotionFrame f;
    f.index = indices[k];
    f.valid = k % 3 != 1;
    f.q = testing::RandomPose(sk, rng);
    frames.push_back(f);
  }
  return frames;
}

TEST(JointsJson, RoundTripKeepsNamesFramesAndPositions) {
  BodyModel body;
  body.skeleton = SkeletonWithJaw();
  const std::vector<MotionFrame> frames = RandomFrames(body.skeleton, {0, 2, 4, 7, 8}, 3);
  const fs::path path = testing::ScratchDir("joints_round_trip") / "joints.json";
  const Status written = WriteJointsJson(body, frames, 25.0, path);
  ASSERT_TRUE(written.ok()) << written.ToString();
  auto read = ReadJointsJson(path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();

  std::vector<std::string> expected_names = CanonicalJointNames();
  expected_names.push_back("jaw");
  EXPECT_EQ(read->joint_names, expected_names);
  EXPECT_EQ(read->fps, 25.0);
  EXPECT_EQ(read->up, "z");
  ASSERT_EQ(read->frames.size(), frames.size());
  for (size_t k = 0; k < frames.size(); ++k) {
    EXPECT_EQ(read->frames[k].index, frames[k].index);
    EXPECT_EQ(read->frames[k].valid, frames[k].valid);
    // The positions are forward kinematics of each named joint. JSON holds doubles with every
    // digit (round trip exact), so 1e-9 m leaves room only for the text conversion.
    const KinematicState state = ForwardKinematics(body.skeleton, frames[k].q);
    for (size_t j = 0; j < expected_names.size(); ++j) {
      const Vec3 truth = state.JointPosition(body.skeleton.Find(expected_names[j]));
      const Vec3 got = read->frames[k].joints.row(static_cast<int>(j)).transpose();
      EXPECT_LT((got - truth).norm(), 1e-9) << expected_names[j] << " in frame " << k;
    }
  }
  // The file is the design's format.
  const nlohmann::json j = nlohmann::json::parse(ReadFile(path));
  EXPECT_EQ(j["format"], "mocap.joints/1");
  EXPECT_EQ(j["units"], "m");
  EXPECT_EQ(j["frames"][3]["index"], 7);
  EXPECT_EQ(j["frames"][1]["valid"], false);
  EXPECT_TRUE(Temporaries(path.parent_path()).empty());
}

TEST(JointsJson, AFileWrittenFromAJointsFileReadsBackTheSame) {
  JointsFile file;
  file.joint_names = {"a", "b"};
  file.fps = 60;
  file.up = "y";
  JointsFile::Frame f;
  f.index = 4;
  f.valid = false;
  f.joints.resize(2, 3);
  f.joints << 0.1, 0.2, 1.0 / 3.0,  //
      -1e-7, 2.5, 1e3;
  file.frames.push_back(f);
  const fs::path path = testing::ScratchDir("joints_file") / "joints.json";
  ASSERT_TRUE(WriteJointsJson(file, path).ok());
  auto read = ReadJointsJson(path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ(read->joint_names, file.joint_names);
  EXPECT_EQ(read->up, "y");
  EXPECT_EQ(read->fps, 60);
  ASSERT_EQ(read->frames.size(), 1u);
  EXPECT_EQ(read->frames[0].index, 4);
  EXPECT_FALSE(read->frames[0].valid);
  EXPECT_EQ(read->frames[0].joints, f.joints);  // shortest round-trip printing: exact
  EXPECT_EQ(read->Find("b"), 1);
  EXPECT_EQ(read->Find("c"), -1);
}

TEST(JointsJson, ReadErrorsNameTheFileAndTheField) {
  const fs::path dir = testing::ScratchDir("joints_errors");
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  const fs::path good = dir / "good.json";
  ASSERT_TRUE(WriteJointsJson(body, RandomFrames(body.skeleton, {0, 1, 2}, 5), 30, good).ok());
  const nlohmann::json base = nlohmann::json::parse(ReadFile(good));

  auto expect = [&](const std::string& name, const nlohmann::json& j,
                    const std::vector<std::string>& parts) {
    const fs::path p = dir / name;
    WriteText(p, j.dump());
    auto r = ReadJointsJson(p);
    testing::ExpectError(r.status(), parts, name);
    EXPECT_NE(r.status().message().find(p.string()), std::string::npos) << name;
  };
  nlohmann::json j = base;
  j["frames"][1]["joints"].erase(0);
  expect("wrong_count.json", j, {"frames[1].joints", "20 joints", "joint_names has 21"});
  j = base;
  j["format"] = "mocap.joints/2";
  expect("format.json", j, {"format", "mocap.joints/2"});
  j = base;
  j["frames"][2]["joints"][3] = {1.0, 2.0};
  expect("short_point.json", j, {"frames[2].joints[3]", "[x, y, z]"});
  j = base;
  j["frames"][2]["index"] = 1;
  expect("order.json", j, {"frames[2].index 1", "does not follow"});
  j = base;
  j["joint_names"][4] = "pelvis";
  expect("duplicate.json", j, {"joint_names[4]", "twice"});
  j = base;
  j.erase("fps");
  expect("no_fps.json", j, {"fps: missing"});
  j = base;
  j["frames"][0]["valid"] = 1;
  expect("valid.json", j, {"frames[0].valid"});

  WriteText(dir / "broken.json", "{\"format\": \"mocap.joints/1\", \"frames\": [");
  testing::ExpectError(ReadJointsJson(dir / "broken.json").status(), {"broken.json", "JSON"},
                       "truncated file");
  auto missing = ReadJointsJson(dir / "missing.json");
  testing::ExpectError(missing.status(), {"missing.json", "not found"}, "missing file");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
}

TEST(JointsJson, WriteErrorsNameTheProblem) {
  const fs::path dir = testing::ScratchDir("joints_write_errors");
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  std::vector<MotionFrame> frames = RandomFrames(body.skeleton, {0, 1, 2}, 6);
  frames[2].index = 1;
  testing::ExpectError(WriteJointsJson(body, frames, 30, dir / "a.json"),
                       {"a.json", "frame 2", "does not follow"}, "index order");
  frames = RandomFrames(body.skeleton, {0, 1}, 6);
  frames[1].q.conservativeResize(5);
  testing::ExpectError(WriteJointsJson(body, frames, 30, dir / "b.json"), {"frame 1", "5 entries"},
                       "pose size");
  testing::ExpectError(WriteJointsJson(body, RandomFrames(body.skeleton, {0}, 6), 0, dir / "c"),
                       {"fps"}, "fps");
  // A skeleton without the canonical names cannot give joints.json its joints.
  BodyModel renamed = body;
  renamed.skeleton.mutable_joint(renamed.skeleton.Find("left_elbow")).name = "elbow_l";
  testing::ExpectError(
      WriteJointsJson(renamed, RandomFrames(renamed.skeleton, {0}, 6), 30, dir / "d.json"),
      {"d.json", "no joint 'left_elbow'"}, "canonical name missing");
  EXPECT_FALSE(fs::exists(dir / "a.json"));
  EXPECT_TRUE(Temporaries(dir).empty());
}

TEST(MotionBvh, ReadsBackAsForwardKinematicsInYUpCentimetres) {
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  // A frame step of 2 at 30 fps: the BVH's frame time is 2/30 s.
  const std::vector<MotionFrame> frames = RandomFrames(body.skeleton, {10, 12, 14, 16, 18, 20}, 11);
  const fs::path path = testing::ScratchDir("motion_bvh") / "motion.bvh";
  const Status written = WriteMotionBvh(body, frames, 30.0, path);
  ASSERT_TRUE(written.ok()) << written.ToString();
  EXPECT_TRUE(Temporaries(path.parent_path()).empty());
  auto bvh = ReadBvh(path);
  ASSERT_TRUE(bvh.ok()) << bvh.status().ToString();
  ASSERT_EQ(bvh->num_frames(), static_cast<int>(frames.size()));
  EXPECT_NEAR(bvh->frame_time, 2.0 / 30.0, 1e-12);
  ASSERT_EQ(bvh->num_joints(), body.skeleton.num_joints());
  // The file is Y up in centimetres: at rest the head centre is (0.935 - 0.560) * 175 cm =
  // 65.6 cm above the pelvis along Y (ShapeProportions), level with it along Z.
  const Points3 rest = BvhRestPositions(*bvh);
  const Vec3 head_from_pelvis =
      (rest.row(bvh->Find("head")) - rest.row(bvh->Find("pelvis"))).transpose();
  EXPECT_NEAR(head_from_pelvis.y(), 65.625, 0.5);
  EXPECT_NEAR(head_from_pelvis.z(), 0.0, 5.0);

  const Mat3 world_from_file = WorldFromBvhAxes(/*y_up_to_z_up=*/true);
  double worst = 0;
  for (int k = 0; k < bvh->num_frames(); ++k) {
    const Points3 p = BvhJointPositions(*bvh, k);
    const KinematicState state = ForwardKinematics(body.skeleton, frames[k].q);
    for (int j = 0; j < bvh->num_joints(); ++j) {
      const int sj = body.skeleton.Find(bvh->joints[j].name);
      ASSERT_GE(sj, 0) << bvh->joints[j].name;
      const Vec3 world = world_from_file * p.row(j).transpose() / 100.0;
      worst = std::max(worst, (world - state.JointPosition(sj)).norm());
    }
  }
  // 1 mm: the file's 8 decimals in centimetres and degrees leave errors of about 1e-7 m over
  // the longest chain, so this tolerance catches any wrong axis, unit or order with room.
  EXPECT_LT(worst, 1e-3);
}

TEST(MotionBvh, FramesWithAVaryingStepKeepTheDuration) {
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  const std::vector<MotionFrame> frames = RandomFrames(body.skeleton, {0, 1, 3, 6}, 2);
  // Three steps over 6 frames at 30 fps: keys every 2/30 s, 0.2 s in all as in the capture.
  EXPECT_NEAR(MotionKeyRate(frames, 30.0), 15.0, 1e-12);
  EXPECT_EQ(MotionKeyRate({frames[0]}, 30.0), 30.0);
  const fs::path path = testing::ScratchDir("motion_bvh_step") / "motion.bvh";
  ASSERT_TRUE(WriteMotionBvh(body, frames, 30.0, path).ok());
  auto bvh = ReadBvh(path);
  ASSERT_TRUE(bvh.ok());
  EXPECT_NEAR(bvh->frame_time * (bvh->num_frames() - 1), 6.0 / 30.0, 1e-12);
  testing::ExpectError(WriteMotionBvh(body, {}, 30.0, path), {"motion.bvh", "no frames"},
                       "no frames");
}

// The glTF files need a real body: the template, built once.
class MotionGlb : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto body = MakeTemplateBody();
    ASSERT_TRUE(body.ok()) << body.status().ToString();
    body_ = new BodyModel(std::move(body).value());
  }
  static void TearDownTestSuite() {
    delete body_;
    body_ = nullptr;
  }
  static const BodyModel& body() { return *body_; }
  static BodyModel* body_;
};
BodyModel* MotionGlb::body_ = nullptr;

std::vector<float> AccessorFloats(const tinygltf::Model& m, int accessor) {
  const tinygltf::Accessor& a = m.accessors[accessor];
  const tinygltf::BufferView& v = m.bufferViews[a.bufferView];
  const int n = tinygltf::GetNumComponentsInType(a.type);
  const size_t stride = v.byteStride > 0 ? v.byteStride : n * sizeof(float);
  std::vector<float> out;
  const unsigned char* base = m.buffers[v.buffer].data.data() + v.byteOffset + a.byteOffset;
  for (size_t i = 0; i < a.count; ++i) {
    for (int c = 0; c < n; ++c) {
      float x;
      std::memcpy(&x, base + i * stride + c * sizeof(float), sizeof(float));
      out.push_back(x);
    }
  }
  return out;
}

TEST_F(MotionGlb, HoldsTheBodyAndOneKeyPerFrame) {
  std::vector<MotionFrame> frames;
  std::mt19937 rng(4);
  for (int k = 0; k < 8; ++k) {
    MotionFrame f;
    f.index = 3 * k;  // a frame step of 3
    f.q = testing::RandomPose(body().skeleton, rng);
    frames.push_back(f);
  }
  const fs::path path = testing::ScratchDir("motion_glb") / "motion.glb";
  const Status written = WriteMotionGlb(body(), frames, 30.0, path);
  ASSERT_TRUE(written.ok()) << written.ToString();
  EXPECT_TRUE(Temporaries(path.parent_path()).empty());

  auto read = ReadGltfBody(path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ(read->skeleton.num_joints(), body().skeleton.num_joints());
  EXPECT_EQ(read->skeleton.DofNames(), body().skeleton.DofNames());
  EXPECT_EQ(read->rest_mesh.num_vertices(), body().rest_mesh.num_vertices());

  tinygltf::TinyGLTF loader;
  tinygltf::Model m;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&m, &err, &warn, path.string())) << err;
  ASSERT_EQ(m.animations.size(), 1u);
  const tinygltf::Animation& anim = m.animations[0];
  EXPECT_EQ(anim.name, "motion");
  const std::vector<float> times = AccessorFloats(m, anim.samplers[0].input);
  ASSERT_EQ(times.size(), frames.size());
  // Keys at (index - first) / fps: every 0.1 s here (float precision, 1e-6 s).
  for (size_t k = 0; k < times.size(); ++k) EXPECT_NEAR(times[k], 0.1 * k, 1e-6) << k;
  // The root's translation key of the last frame is its pose in glTF axes (float, 1e-6 m).
  for (const tinygltf::AnimationChannel& ch : anim.channels) {
    if (ch.target_node != 0 || ch.target_path != "translation") continue;
    const std::vector<float> t = AccessorFloats(m, anim.samplers[ch.sampler].output);
    ASSERT_EQ(t.size(), 3 * frames.size());
    const Vec3 expected =
        GltfFromWorld() * (body().skeleton.joint(0).offset + frames.back().q.head<3>());
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(t[3 * (frames.size() - 1) + c], expected[c], 1e-6);
  }
}

TEST_F(MotionGlb, AFailedWriteKeepsTheOldFileAndLeavesNoTemporary) {
  const fs::path dir = testing::ScratchDir("motion_glb_fail");
  const fs::path path = dir / "motion.glb";
  WriteText(path, "old contents");
  std::vector<MotionFrame> frames(2);
  frames[0].q = body().RestPose();
  frames[1].index = 1;
  frames[1].q = body().RestPose();
  frames[1].q[5] = std::nan("");
  testing::ExpectError(WriteMotionGlb(body(), frames, 30.0, path),
                       {"motion.glb", "frame 1", "not finite"}, "NaN pose");
  EXPECT_EQ(ReadFile(path), "old contents");
  EXPECT_TRUE(Temporaries(dir).empty());
  // An invalid body fails inside WriteGlb, after its temporary is named: the error names the
  // destination, and the temporary is gone.
  BodyModel broken = body();
  broken.rest_mesh.F(0, 0) = broken.rest_mesh.num_vertices() + 5;
  frames[1].q = body().RestPose();
  const Status s = WriteMotionGlb(broken, frames, 30.0, path);
  testing::ExpectError(s, {path.string()}, "broken body");
  EXPECT_EQ(s.message().find(".tmp-"), std::string::npos) << s.message();
  EXPECT_EQ(ReadFile(path), "old contents");
  EXPECT_TRUE(Temporaries(dir).empty());
}

TEST(AtomicFile, ReplacesWholeAndLeavesNoTemporary) {
  const fs::path dir = testing::ScratchDir("atomic_replace");
  const fs::path path = dir / "a.txt";
  ASSERT_TRUE(WriteFileAtomically(path, "first").ok());
  EXPECT_EQ(ReadFile(path), "first");
  ASSERT_TRUE(WriteFileAtomically(path, std::string(100000, 'x')).ok());
  EXPECT_EQ(ReadFile(path), std::string(100000, 'x'));
  ASSERT_TRUE(WriteFileAtomically(path, "").ok());
  EXPECT_EQ(ReadFile(path), "");
  EXPECT_TRUE(Temporaries(dir).empty());
  // Temporaries are unique within the process and sit next to the destination.
  const fs::path t1 = TemporaryPathFor(path), t2 = TemporaryPathFor(path);
  EXPECT_NE(t1, t2);
  EXPECT_EQ(t1.parent_path(), dir);
  EXPECT_EQ(t1.string().rfind(path.string() + ".tmp-" + std::to_string(getpid()) + "-", 0), 0u);
}

TEST(AtomicFile, AWriteThatFailsMidwayKeepsTheOldFile) {
  const fs::path dir = testing::ScratchDir("atomic_midway");
  const fs::path path = dir / "a.txt";
  ASSERT_TRUE(WriteFileAtomically(path, "old").ok());
  // A file size limit makes write() fail part way (EFBIG) whoever runs the test, root included.
  struct rlimit saved;
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &saved), 0);
  void (*old_handler)(int) = signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = saved;
  small.rlim_cur = 4096;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  const Status s = WriteFileAtomically(path, std::string(1 << 20, 'y'));
  setrlimit(RLIMIT_FSIZE, &saved);
  signal(SIGXFSZ, old_handler);
  testing::ExpectError(s, {path.string(), "write failed"}, "size limit");
  EXPECT_EQ(ReadFile(path), "old");
  EXPECT_TRUE(Temporaries(dir).empty());
}

TEST(AtomicFile, AMissingFolderIsAnErrorNamingThePath) {
  const fs::path dir = testing::ScratchDir("atomic_missing");
  const fs::path path = dir / "no" / "such" / "a.txt";
  testing::ExpectError(WriteFileAtomically(path, "x"), {path.string()}, "missing folder");
  EXPECT_TRUE(Temporaries(dir).empty());
  // ReplaceAtomically of a temporary that is not there, and of one in another folder.
  testing::ExpectError(ReplaceAtomically(dir / "gone.tmp", dir / "a.txt"), {"a.txt"},
                       "missing temporary");
  fs::create_directories(dir / "sub");
  WriteText(dir / "sub" / "t", "x");
  testing::ExpectError(ReplaceAtomically(dir / "sub" / "t", dir / "a.txt"),
                       {"a.txt", "same folder"}, "other folder");
  EXPECT_FALSE(fs::exists(dir / "sub" / "t"));
  EXPECT_FALSE(fs::exists(dir / "a.txt"));
}

TEST(AtomicFile, AFolderThatIsNotWritableKeepsTheOldFile) {
  if (geteuid() == 0) {
    GTEST_SKIP() << "running as root, which may write into any folder; the size-limit test "
                    "covers a failing write";
  }
  const fs::path dir = testing::ScratchDir("atomic_read_only");
  const fs::path path = dir / "a.txt";
  ASSERT_TRUE(WriteFileAtomically(path, "old").ok());
  ASSERT_EQ(chmod(dir.c_str(), 0555), 0);
  const Status s = WriteFileAtomically(path, "new");
  chmod(dir.c_str(), 0755);
  testing::ExpectError(s, {path.string(), "cannot be written"}, "read-only folder");
  EXPECT_EQ(s.code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(ReadFile(path), "old");
  EXPECT_TRUE(Temporaries(dir).empty());
}

// --- The Khronos glTF validator on motion.glb (skips when node or the package is absent). ---

TEST_F(MotionGlb, PassesTheKhronosValidator) {
  const fs::path node = FindOnPath("node");
  if (node.empty()) GTEST_SKIP() << "node is not on PATH; install Node.js to run the validator";
  const char* src = std::getenv("MOCAP_SOURCE_DIR");
  if (src == nullptr || *src == '\0') GTEST_SKIP() << "MOCAP_SOURCE_DIR is not set (run via ctest)";
  const fs::path tool = fs::path(src) / "tools" / "gltf-validator";
  if (!fs::exists(tool / "node_modules" / "gltf-validator" / "package.json")) {
    GTEST_SKIP() << "the glTF validator is not installed; run npm ci --prefix tools/gltf-validator";
  }
  std::vector<MotionFrame> frames;
  std::mt19937 rng(8);
  for (int k = 0; k < 12; ++k) {
    MotionFrame f;
    f.index = 2 * k;
    f.q = testing::RandomPose(body().skeleton, rng);
    frames.push_back(f);
  }
  const fs::path path = testing::ScratchDir("motion_glb_validator") / "motion.glb";
  ASSERT_TRUE(WriteMotionGlb(body(), frames, 30.0, path).ok());
  const std::string cmd = ShellQuote(node.string()) + " " +
                          ShellQuote((tool / "validate.mjs").string()) + " " +
                          ShellQuote(path.string());
  FILE* pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string out;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) out.append(buf, n);
  const int status = pclose(pipe);
  const nlohmann::json report = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
  ASSERT_FALSE(report.is_discarded()) << "no JSON report: " << out;
  std::string listed;
  for (const auto& m : report["issues"]["messages"]) {
    listed +=
        "\n  " + m.value("code", "") + " " + m.value("pointer", "") + ": " + m.value("message", "");
  }
  EXPECT_EQ(report["issues"]["numErrors"].get<int>(), 0) << listed;
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << listed;
  // The validator sees the animation: one, with a channel per joint rotation and the root's
  // translation.
  EXPECT_EQ(report["info"]["animationCount"].get<int>(), 1) << report["info"].dump();
}

}  // namespace
}  // namespace mocap
