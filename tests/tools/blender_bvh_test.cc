// Blender imports our motion.bvh as we mean it: tools/blender/check_bvh.py, run by Blender,
// compares bone count, frame count and a joint's world position with what our own reader
// says. Skips when blender is not on PATH (Debian package `blender`,
// tools/debian-packages-optional.txt).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "model/bvh.h"
#include "model/canonical_skeleton.h"
#include "recon/export/motion_export.h"
#include "tests/support/random_pose.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using ::mocap::testing::FindOnPath;
using ::mocap::testing::ShellQuote;

struct BlenderRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

class BlenderBvh : public ::testing::Test {
 protected:
  void SetUp() override {
    blender_ = FindOnPath("blender");
    if (blender_.empty()) {
      GTEST_SKIP() << "blender is not on PATH; install the Debian package `blender` (see "
                      "tools/debian-packages-optional.txt) to run the Blender import test";
    }
    const char* src = std::getenv("MOCAP_SOURCE_DIR");
    if (src == nullptr || *src == '\0')
      GTEST_SKIP() << "MOCAP_SOURCE_DIR is not set (run via ctest)";
    script_ = fs::path(src) / "tools" / "blender" / "check_bvh.py";
    ASSERT_TRUE(fs::exists(script_)) << script_;
  }

  BlenderRun Check(const fs::path& bvh, const fs::path& expect) {
    const std::string cmd = ShellQuote(blender_.string()) +
                            " -b --factory-startup --python-exit-code 2 --python " +
                            ShellQuote(script_.string()) + " -- " + ShellQuote(bvh.string()) + " " +
                            ShellQuote(expect.string()) + " 2>&1";
    BlenderRun run;
    FILE* pipe = popen(cmd.c_str(), "r");
    if (pipe == nullptr) return run;
    char buf[4096];
    size_t n;
    while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) run.output.append(buf, n);
    const int status = pclose(pipe);
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return run;
  }

  fs::path blender_;
  fs::path script_;
};

void WriteJson(const fs::path& p, const nlohmann::json& j) {
  std::ofstream f(p);
  f << j.dump(1);
}

TEST_F(BlenderBvh, ImportsOurMotionWithTheJointsWhereOurReaderPutsThem) {
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  std::mt19937 rng(17);
  std::vector<MotionFrame> frames;
  for (int k = 0; k < 10; ++k) {
    MotionFrame f;
    f.index = k;
    f.q = testing::RandomPose(body.skeleton, rng);
    frames.push_back(f);
  }
  const fs::path dir = testing::ScratchDir("blender_bvh");
  const fs::path bvh_path = dir / "motion.bvh";
  ASSERT_TRUE(WriteMotionBvh(body, frames, 30.0, bvh_path).ok());

  // The expectation from our own reader, in our world (Z up, metres).
  auto bvh = ReadBvh(bvh_path);
  ASSERT_TRUE(bvh.ok()) << bvh.status().ToString();
  const std::string joint = "left_wrist";  // the end of the longest chain of the arm
  const int frame = 7;
  const Vec3 p = WorldFromBvhAxes(true) *
                 BvhJointPositions(*bvh, frame).row(bvh->Find(joint)).transpose() / 100.0;
  nlohmann::json expect = {{"bones", bvh->num_joints()},
                           {"frames", bvh->num_frames()},
                           {"joint", joint},
                           {"frame", frame},
                           {"position", {p.x(), p.y(), p.z()}},
                           // Blender evaluates in single precision: ~1e-7 relative over a 2 m
                           // figure is well under 1 mm, and a wrong axis, unit, rotation order
                           // or frame is centimetres off.
                           {"tolerance", 0.001}};
  WriteJson(dir / "expect.json", expect);
  const BlenderRun ok = Check(bvh_path, dir / "expect.json");
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(
      ok.output.find("check_bvh: OK: " + std::to_string(bvh->num_joints()) + " bones, 10 frames"),
      std::string::npos)
      << ok.output;

  // The check must be able to fail: 5 cm off, a frame too many.
  nlohmann::json moved = expect;
  moved["position"][0] = p.x() + 0.05;
  WriteJson(dir / "moved.json", moved);
  const BlenderRun off = Check(bvh_path, dir / "moved.json");
  EXPECT_EQ(off.exit_code, 1) << off.output;
  EXPECT_NE(off.output.find("'left_wrist' at frame 7"), std::string::npos) << off.output;
  EXPECT_NE(off.output.find("50.00 mm apart"), std::string::npos) << off.output;

  nlohmann::json longer = expect;
  longer["frames"] = 11;
  WriteJson(dir / "longer.json", longer);
  const BlenderRun frames_off = Check(bvh_path, dir / "longer.json");
  EXPECT_EQ(frames_off.exit_code, 1) << frames_off.output;
  EXPECT_NE(frames_off.output.find("10 frames, expected 11"), std::string::npos)
      << frames_off.output;

  // A usage problem is not a mismatch.
  const BlenderRun usage = Check(bvh_path, dir / "no_such.json");
  EXPECT_EQ(usage.exit_code, 2) << usage.output;
}

}  // namespace
}  // namespace mocap
