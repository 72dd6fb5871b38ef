// Tests of the glTF body files. Built twice: as model_gltf_io_test (format tests) and, with
// MOCAP_GLTF_VALIDATOR_TEST, as model_gltf_validator_test (the Khronos validator, which needs
// `npm ci --prefix tools/gltf-validator` and node on PATH).
#include "model/gltf_io.h"

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>
#include <string>

#include "model/canonical_skeleton.h"
#include "model/kinematics.h"
#include "tests/support/test_data.h"

#if MOCAP_GLTF_VALIDATOR_TEST
#include <sys/wait.h>

#include <nlohmann/json.hpp>
#endif

#include "tests/support/random_pose.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using ::mocap::testing::FindOnPath;
using ::mocap::testing::ShellQuote;

// Appends a box around the segment a -> b (half width `w`) with outward faces.
void AddBox(const Vec3& a, const Vec3& b, double w, std::vector<Vec3>* v,
            std::vector<Eigen::Vector3i>* f) {
  Vec3 d = b - a;
  if (d.norm() < 1e-9) d = Vec3(0, 0, 2 * w);
  const Vec3 any = std::abs(d.normalized().z()) < 0.9 ? Vec3::UnitZ() : Vec3::UnitX();
  const Vec3 u = d.cross(any).normalized() * w;
  const Vec3 s = d.normalized().cross(u).normalized() * w;
  const int base = static_cast<int>(v->size());
  // Corner (i, j, k): i along the segment, j along u, k along s.
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 2; ++j) {
      for (int k = 0; k < 2; ++k) v->push_back(a + i * d + (2 * j - 1) * u + (2 * k - 1) * s);
    }
  }
  // Unit-cube quads (outward for a right-handed frame) by corner index i*4 + j*2 + k.
  const int quads[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1},
                           {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  const bool flip = d.dot(u.cross(s)) < 0;
  for (const auto& q : quads) {
    Eigen::Vector3i t1(base + q[0], base + q[1], base + q[2]);
    Eigen::Vector3i t2(base + q[0], base + q[2], base + q[3]);
    if (flip) {
      std::swap(t1[1], t1[2]);
      std::swap(t2[1], t2[2]);
    }
    f->push_back(t1);
    f->push_back(t2);
  }
}

// The canonical skeleton with a box around every bone: the near end rigidly on the parent
// joint, the far end blended over up to four joints, one part per box.
BodyModel MakeTestBody() {
  BodyModel body;
  body.skeleton = MakeCanonicalSkeleton();
  const Skeleton& sk = body.skeleton;
  std::vector<Vec3> v;
  std::vector<Eigen::Vector3i> f;
  std::vector<std::array<int, 4>> joints;
  std::vector<std::array<double, 4>> weights;
  for (int j = 1; j < sk.num_joints(); ++j) {
    const int p = sk.joint(j).parent;
    AddBox(sk.RestPosition(p), sk.RestPosition(j), 0.02, &v, &f);
    body.part_names.push_back(sk.joint(p).name + "_to_" + sk.joint(j).name);
    for (int c = 0; c < 8; ++c) {
      body.part_labels.push_back(static_cast<int>(body.part_names.size()) - 1);
      const int gp = sk.joint(p).parent;
      if (c < 4) {
        joints.push_back({p, -1, -1, -1});
        weights.push_back({1, 0, 0, 0});
      } else if (gp >= 0 && gp != 0 && c % 2 == 0) {
        joints.push_back({p, j, gp, 0});
        weights.push_back({0.5, 0.25, 0.15, 0.1});
      } else {
        joints.push_back({p, j, -1, -1});
        weights.push_back({0.7, 0.3, 0, 0});
      }
    }
  }
  body.rest_mesh.V.resize(static_cast<int>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i) body.rest_mesh.V.row(static_cast<int>(i)) = v[i];
  body.rest_mesh.F.resize(static_cast<int>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) body.rest_mesh.F.row(static_cast<int>(i)) = f[i];
  body.weights.joints.resize(static_cast<int>(v.size()), kMaxInfluences);
  body.weights.weights.resize(static_cast<int>(v.size()), kMaxInfluences);
  for (size_t i = 0; i < v.size(); ++i) {
    for (int k = 0; k < kMaxInfluences; ++k) {
      body.weights.joints(static_cast<int>(i), k) = joints[i][k];
      body.weights.weights(static_cast<int>(i), k) = weights[i][k];
    }
  }
  return body;
}

using testing::RandomPose;

tinygltf::Model LoadRaw(const fs::path& path) {
  tinygltf::TinyGLTF loader;
  tinygltf::Model model;
  std::string err, warn;
  EXPECT_TRUE(loader.LoadBinaryFromFile(&model, &err, &warn, path.string())) << err;
  return model;
}

void SaveRaw(const tinygltf::Model& model, const fs::path& path) {
  tinygltf::TinyGLTF writer;
  ASSERT_TRUE(writer.WriteGltfSceneToFile(&model, path.string(), true, true, false, true));
}

#if !MOCAP_GLTF_VALIDATOR_TEST

// The float elements of a tightly packed float accessor.
std::vector<float> Floats(const tinygltf::Model& m, int accessor) {
  const tinygltf::Accessor& a = m.accessors[accessor];
  EXPECT_EQ(a.componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
  const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
  EXPECT_EQ(view.byteStride, 0u);
  const size_t n = a.count * tinygltf::GetNumComponentsInType(a.type);
  std::vector<float> out(n);
  std::memcpy(out.data(), m.buffers[view.buffer].data.data() + view.byteOffset + a.byteOffset,
              n * sizeof(float));
  return out;
}

TEST(GltfIo, AxisConversionIsZUpToYUp) {
  const Mat3 a = GltfFromWorld();
  EXPECT_TRUE((a * Vec3(1, 2, 3)).isApprox(Vec3(1, 3, -2)));
  EXPECT_NEAR(a.determinant(), 1.0, 1e-15);  // a rotation, not a reflection
  EXPECT_TRUE((a * a.transpose()).isIdentity(1e-15));
}

TEST(GltfIo, WriteReadRoundTripGivesTheSameModel) {
  const BodyModel body = MakeTestBody();
  ASSERT_TRUE(body.Validate().ok()) << body.Validate().ToString();
  const fs::path dir = testing::ScratchDir("gltf_round_trip");
  const fs::path path = dir / "body.glb";
  ASSERT_TRUE(WriteGlb(body, path).ok());
  const Result<BodyModel> r = ReadGltfBody(path);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const BodyModel& got = *r;

  // Vertices pass through 32-bit floats: |x| < 2 m gives rounding below 2 * 2^-24 = 1.2e-7,
  // so 1e-6 leaves margin and still catches any axis or offset error (millimetres or more).
  ASSERT_EQ(got.rest_mesh.num_vertices(), body.rest_mesh.num_vertices());
  EXPECT_LT((got.rest_mesh.V - body.rest_mesh.V).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_EQ(got.rest_mesh.F, body.rest_mesh.F);
  // Weights are floats too (rounding 6e-8 relative).
  EXPECT_LT((got.weights.ToDense(21) - body.weights.ToDense(21)).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_EQ(got.part_labels, body.part_labels);
  EXPECT_EQ(got.part_names, body.part_names);
  EXPECT_EQ(got.skinning, body.skinning);

  const Skeleton& a = body.skeleton;
  const Skeleton& b = got.skeleton;
  ASSERT_EQ(b.num_joints(), a.num_joints());
  ASSERT_EQ(b.num_dofs(), a.num_dofs());
  for (int j = 0; j < a.num_joints(); ++j) {
    const Joint& x = a.joint(j);
    const Joint& y = b.joint(j);
    EXPECT_EQ(y.name, x.name);
    EXPECT_EQ(y.parent, x.parent);
    EXPECT_EQ(y.type, x.type) << x.name;
    // Offsets come from the node translations, written as JSON doubles: 1e-6 is loose.
    EXPECT_LT((y.offset - x.offset).norm(), 1e-6) << x.name;
    ASSERT_EQ(y.axes.size(), x.axes.size());
    for (size_t k = 0; k < x.axes.size(); ++k) {
      EXPECT_LT((y.axes[k] - x.axes[k]).norm(), 1e-12) << x.name;
      EXPECT_EQ(y.lower[k], x.lower[k]) << x.name;  // infinities included
      EXPECT_EQ(y.upper[k], x.upper[k]) << x.name;
      EXPECT_EQ(y.dof_names[k], x.dof_names[k]);
    }
  }
  ASSERT_EQ(b.sites().size(), a.sites().size());
  for (size_t s = 0; s < a.sites().size(); ++s) {
    EXPECT_EQ(b.sites()[s].name, a.sites()[s].name);
    EXPECT_EQ(b.sites()[s].joint, a.sites()[s].joint);
    EXPECT_LT((b.sites()[s].offset - a.sites()[s].offset).norm(), 1e-12);
  }

  // Forward kinematics and skinning at random poses agree (both in our Z-up frame).
  std::mt19937 rng(3);
  for (int trial = 0; trial < 10; ++trial) {
    const Eigen::VectorXd q = RandomPose(a, rng);
    const Points3 ja = ForwardKinematics(a, q).JointPositions();
    const Points3 jb = ForwardKinematics(b, q).JointPositions();
    EXPECT_LT((ja - jb).cwiseAbs().maxCoeff(), 1e-6) << "trial " << trial;
    EXPECT_LT((body.PosedVertices(q) - got.PosedVertices(q)).cwiseAbs().maxCoeff(), 1e-6)
        << "trial " << trial;
  }
}

// The reader puts parents first whatever the skin's joint order, and reads .gltf as well.
TEST(GltfIo, ShuffledSkinJointsAndAsciiGltfReadTheSame) {
  const BodyModel body = MakeTestBody();
  const int nj = body.skeleton.num_joints();
  const fs::path dir = testing::ScratchDir("gltf_shuffled");
  ASSERT_TRUE(WriteGlb(body, dir / "body.glb").ok());
  tinygltf::Model m = LoadRaw(dir / "body.glb");
  // New skin slot s holds old joint perm[s]; the root is not first.
  std::vector<int> perm(nj);
  for (int s = 0; s < nj; ++s) perm[s] = nj - 1 - s;
  std::vector<int> slot_of(nj);
  for (int s = 0; s < nj; ++s) slot_of[perm[s]] = s;
  tinygltf::Skin& skin = m.skins[0];
  skin.joints.assign(perm.begin(), perm.end());  // node j is old joint j
  skin.skeleton = -1;
  auto bytes_of = [&](int accessor) {
    const tinygltf::Accessor& a = m.accessors[accessor];
    const tinygltf::BufferView& v = m.bufferViews[a.bufferView];
    return m.buffers[0].data.data() + v.byteOffset + a.byteOffset;
  };
  {
    float* ibm = reinterpret_cast<float*>(bytes_of(skin.inverseBindMatrices));
    const std::vector<float> old(ibm, ibm + 16 * nj);
    for (int s = 0; s < nj; ++s) std::memcpy(ibm + 16 * s, &old[16 * perm[s]], 16 * sizeof(float));
  }
  {
    const int acc = m.meshes[0].primitives[0].attributes.at("JOINTS_0");
    uint16_t* joints = reinterpret_cast<uint16_t*>(bytes_of(acc));
    for (size_t i = 0; i < 4 * m.accessors[acc].count; ++i) joints[i] = slot_of[joints[i]];
  }
  SaveRaw(m, dir / "shuffled.glb");
  tinygltf::TinyGLTF writer;
  ASSERT_TRUE(
      writer.WriteGltfSceneToFile(&m, (dir / "shuffled.gltf").string(), true, true, true, false));
  for (const char* name : {"shuffled.glb", "shuffled.gltf"}) {
    const Result<BodyModel> r = ReadGltfBody(dir / name);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    // Depth-first from the root is the canonical order, so the extras apply again.
    for (int j = 0; j < nj; ++j) {
      EXPECT_EQ(r->skeleton.joint(j).name, body.skeleton.joint(j).name) << name;
      EXPECT_EQ(r->skeleton.joint(j).type, body.skeleton.joint(j).type) << name;
      EXPECT_LT((r->skeleton.joint(j).offset - body.skeleton.joint(j).offset).norm(), 1e-6);
    }
    // Float data, as in the round trip: 1e-6.
    EXPECT_LT((r->weights.ToDense(nj) - body.weights.ToDense(nj)).cwiseAbs().maxCoeff(), 1e-6)
        << name;
    std::mt19937 rng(4);
    const Eigen::VectorXd q = RandomPose(body.skeleton, rng);
    EXPECT_LT((r->PosedVertices(q) - body.PosedVertices(q)).cwiseAbs().maxCoeff(), 1e-6) << name;
  }
}

TEST(GltfIo, FileHasTheDocumentedLayout) {
  const BodyModel body = MakeTestBody();
  const fs::path path = testing::ScratchDir("gltf_layout") / "body.glb";
  ASSERT_TRUE(WriteGlb(body, path).ok());
  const tinygltf::Model m = LoadRaw(path);
  ASSERT_EQ(m.skins.size(), 1u);
  ASSERT_EQ(m.meshes.size(), 1u);
  const tinygltf::Primitive& prim = m.meshes[0].primitives.at(0);
  for (const char* attr : {"POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0", "_PART"}) {
    EXPECT_EQ(prim.attributes.count(attr), 1u) << attr;
  }
  EXPECT_EQ(m.accessors[prim.attributes.at("JOINTS_0")].componentType,
            TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT);
  EXPECT_EQ(m.accessors[prim.attributes.at("WEIGHTS_0")].componentType,
            TINYGLTF_COMPONENT_TYPE_FLOAT);
  // Y up: the head is high in glTF's Y; the subject faces -Y in our frame, +Z in glTF.
  const int head = body.skeleton.Find("head");
  const int toe = body.skeleton.Find("left_toe");
  const int ankle = body.skeleton.Find("left_ankle");
  // Global positions from the node hierarchy (translations only).
  std::vector<Eigen::Vector3d> global(body.skeleton.num_joints());
  for (int j = 0; j < body.skeleton.num_joints(); ++j) {
    const auto& t = m.nodes[j].translation;
    ASSERT_EQ(t.size(), 3u);
    EXPECT_TRUE(m.nodes[j].rotation.empty());
    const int p = body.skeleton.joint(j).parent;
    global[j] = Eigen::Vector3d(t[0], t[1], t[2]) + (p < 0 ? Eigen::Vector3d::Zero() : global[p]);
  }
  EXPECT_NEAR(global[head].y(), body.skeleton.RestPosition(head).z(), 1e-12);
  EXPECT_GT(global[toe].z(), global[ankle].z());  // the toe is in front: +Z in glTF
  // Inverse bind matrices undo the rest positions.
  const std::vector<float> ibm = Floats(m, m.skins[0].inverseBindMatrices);
  for (int j = 0; j < body.skeleton.num_joints(); ++j) {
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(ibm[16 * j + 12 + c], -global[j][c], 1e-6);
  }
}

// Applies glTF skinning to the file's vertices at animation frame `frame`, from nothing but the
// file: node TRS (animated where a channel targets them), inverse bind matrices, JOINTS_0,
// WEIGHTS_0. Returns glTF-frame positions.
Points3 SkinFromFile(const tinygltf::Model& m, int frame) {
  const int nn = static_cast<int>(m.nodes.size());
  std::vector<Eigen::Vector3d> t(nn, Eigen::Vector3d::Zero());
  std::vector<Eigen::Quaterniond> r(nn, Eigen::Quaterniond::Identity());
  for (int i = 0; i < nn; ++i) {
    if (m.nodes[i].translation.size() == 3) {
      t[i] = Eigen::Vector3d(m.nodes[i].translation[0], m.nodes[i].translation[1],
                             m.nodes[i].translation[2]);
    }
  }
  const tinygltf::Animation& anim = m.animations.at(0);
  for (const tinygltf::AnimationChannel& ch : anim.channels) {
    const std::vector<float> out = Floats(m, anim.samplers[ch.sampler].output);
    if (ch.target_path == "translation") {
      t[ch.target_node] = Eigen::Vector3d(out[3 * frame], out[3 * frame + 1], out[3 * frame + 2]);
    } else if (ch.target_path == "rotation") {
      r[ch.target_node] = Eigen::Quaterniond(out[4 * frame + 3], out[4 * frame], out[4 * frame + 1],
                                             out[4 * frame + 2]);
    }
  }
  std::vector<int> parent(nn, -1);
  for (int i = 0; i < nn; ++i) {
    for (int c : m.nodes[i].children) parent[c] = i;
  }
  std::vector<Eigen::Isometry3d> global(nn);
  std::vector<bool> done(nn, false);
  std::function<void(int)> compute = [&](int i) {
    if (done[i]) return;
    Eigen::Isometry3d local = Eigen::Isometry3d::Identity();
    local.translation() = t[i];
    local.linear() = r[i].normalized().toRotationMatrix();
    if (parent[i] >= 0) compute(parent[i]);
    global[i] = parent[i] >= 0 ? global[parent[i]] * local : local;
    done[i] = true;
  };
  for (int i = 0; i < nn; ++i) compute(i);
  const tinygltf::Skin& skin = m.skins[0];
  const std::vector<float> ibm = Floats(m, skin.inverseBindMatrices);
  const tinygltf::Primitive& prim = m.meshes[0].primitives[0];
  const std::vector<float> pos = Floats(m, prim.attributes.at("POSITION"));
  const std::vector<float> w = Floats(m, prim.attributes.at("WEIGHTS_0"));
  const tinygltf::Accessor& ja = m.accessors[prim.attributes.at("JOINTS_0")];
  const tinygltf::BufferView& jv = m.bufferViews[ja.bufferView];
  std::vector<uint16_t> joints(4 * ja.count);
  std::memcpy(joints.data(), m.buffers[0].data.data() + jv.byteOffset + ja.byteOffset,
              joints.size() * 2);
  const int nv = static_cast<int>(pos.size() / 3);
  Points3 out(nv, 3);
  for (int v = 0; v < nv; ++v) {
    const Eigen::Vector3d p(pos[3 * v], pos[3 * v + 1], pos[3 * v + 2]);
    Eigen::Vector3d s = Eigen::Vector3d::Zero();
    for (int k = 0; k < 4; ++k) {
      const int j = joints[4 * v + k];
      Eigen::Matrix4d ib;
      for (int e = 0; e < 16; ++e) ib(e % 4, e / 4) = ibm[16 * j + e];
      const Eigen::Matrix4d jm = global[skin.joints[j]].matrix() * ib;
      s += w[4 * v + k] * (jm * p.homogeneous()).head<3>();
    }
    out.row(v) = s.transpose();
  }
  return out;
}

TEST(GltfIo, AnimationKeysArePoseRotations) {
  const BodyModel body = MakeTestBody();
  const Skeleton& sk = body.skeleton;
  std::mt19937 rng(5);
  std::vector<Eigen::VectorXd> poses;
  for (int k = 0; k < 6; ++k) poses.push_back(RandomPose(sk, rng));
  GltfWriteOptions opt;
  opt.poses = &poses;
  opt.fps = 25.0;
  const fs::path path = testing::ScratchDir("gltf_animation") / "motion.glb";
  ASSERT_TRUE(WriteGlb(body, path, opt).ok());
  const tinygltf::Model m = LoadRaw(path);
  ASSERT_EQ(m.animations.size(), 1u);
  const tinygltf::Animation& anim = m.animations[0];
  EXPECT_EQ(anim.name, "motion");
  EXPECT_EQ(static_cast<int>(anim.channels.size()), sk.num_joints() + 1);
  const Mat3 a = GltfFromWorld();
  int rotations = 0;
  for (const tinygltf::AnimationChannel& ch : anim.channels) {
    const tinygltf::AnimationSampler& sampler = anim.samplers[ch.sampler];
    EXPECT_EQ(sampler.interpolation, "LINEAR");
    const std::vector<float> times = Floats(m, sampler.input);
    ASSERT_EQ(times.size(), poses.size());
    for (size_t k = 0; k < poses.size(); ++k) EXPECT_NEAR(times[k], k / 25.0, 1e-6);
    const std::vector<float> out = Floats(m, sampler.output);
    const int j = ch.target_node;
    for (size_t k = 0; k < poses.size(); ++k) {
      const Eigen::VectorXd& q = poses[k];
      if (ch.target_path == "rotation") {
        // The pose's local rotation of joint j, built here from the axes and angles.
        Mat3 local = Mat3::Identity();
        int d = sk.dof_offset(j) + (sk.joint(j).type == JointType::kFree ? 3 : 0);
        for (const Vec3& axis : sk.joint(j).axes) local = local * AxisAngle(axis, q[d++]);
        const Eigen::Quaterniond key(out[4 * k + 3], out[4 * k], out[4 * k + 1], out[4 * k + 2]);
        // Float quaternions: component rounding 6e-8, so the matrix agrees to ~1e-7.
        EXPECT_LT((a.transpose() * key.toRotationMatrix() * a - local).norm(), 1e-6)
            << sk.joint(j).name << " frame " << k;
        EXPECT_NEAR(key.norm(), 1.0, 1e-6);
      } else {
        ASSERT_EQ(ch.target_path, "translation");
        ASSERT_EQ(j, 0);
        const Vec3 t(out[3 * k], out[3 * k + 1], out[3 * k + 2]);
        EXPECT_LT((a.transpose() * t - (sk.joint(0).offset + q.head<3>())).norm(), 1e-6);
      }
    }
    rotations += ch.target_path == "rotation";
  }
  EXPECT_EQ(rotations, sk.num_joints());

  // The whole file skinned the glTF way reproduces our posed surface at every frame
  // (float data: positions, weights and matrices round to ~1e-7; 1e-5 m is still far below
  // any real error, which would be centimetres).
  for (size_t k = 0; k < poses.size(); ++k) {
    const Points3 from_file = SkinFromFile(m, static_cast<int>(k));
    const Points3 ours = body.PosedVertices(poses[k]) * a.transpose();
    EXPECT_LT((from_file - ours).cwiseAbs().maxCoeff(), 1e-5) << "frame " << k;
  }
}

TEST(GltfIo, WithoutOurExtrasJointsAreBallJointsOnBindAxes) {
  const BodyModel body = MakeTestBody();
  const fs::path dir = testing::ScratchDir("gltf_no_extras");
  ASSERT_TRUE(WriteGlb(body, dir / "body.glb").ok());
  tinygltf::Model m = LoadRaw(dir / "body.glb");
  m.nodes.back().extras = tinygltf::Value();
  SaveRaw(m, dir / "plain.glb");
  const Result<BodyModel> r = ReadGltfBody(dir / "plain.glb");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const Skeleton& sk = r->skeleton;
  ASSERT_EQ(sk.num_joints(), body.skeleton.num_joints());
  EXPECT_EQ(sk.joint(0).type, JointType::kFree);
  EXPECT_TRUE(sk.sites().empty());
  for (int j = 0; j < sk.num_joints(); ++j) {
    EXPECT_EQ(sk.joint(j).name, body.skeleton.joint(j).name);
    EXPECT_LT((sk.joint(j).offset - body.skeleton.joint(j).offset).norm(), 1e-6);
    if (j > 0) {
      EXPECT_EQ(sk.joint(j).type, JointType::kBall);
      EXPECT_DOUBLE_EQ(sk.joint(j).upper[0], kPi);
    }
    // Unrotated bind frames: glTF's local X, Y, Z are our X, Z (up) and -Y.
    EXPECT_LT((sk.joint(j).axes[0] - Vec3::UnitX()).norm(), 1e-9);
    EXPECT_LT((sk.joint(j).axes[1] - Vec3::UnitZ()).norm(), 1e-9);
    EXPECT_LT((sk.joint(j).axes[2] + Vec3::UnitY()).norm(), 1e-9);
  }
  EXPECT_LT((r->rest_mesh.V - body.rest_mesh.V).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_EQ(r->part_labels, body.part_labels);
  ASSERT_EQ(r->part_names.size(), body.part_names.size());
  EXPECT_EQ(r->part_names[0], "part_0");
}

// A file as another tool would write it: an "Armature" node (Z-up to Y-up rotation and
// centimetre scale) above a chain of three joints whose bind frames are rotated, and a mesh in
// the armature's space.
TEST(GltfIo, RotatedBindFramesAreBakedIntoWorldAxes) {
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.buffers.emplace_back();
  auto add_floats = [&](const std::vector<float>& f, int type) {
    std::vector<unsigned char>& data = m.buffers[0].data;
    while (data.size() % 4) data.push_back(0);
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = data.size();
    view.byteLength = f.size() * 4;
    const auto* p = reinterpret_cast<const unsigned char*>(f.data());
    data.insert(data.end(), p, p + f.size() * 4);
    m.bufferViews.push_back(view);
    tinygltf::Accessor acc;
    acc.bufferView = static_cast<int>(m.bufferViews.size()) - 1;
    acc.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
    acc.type = type;
    acc.count = f.size() / tinygltf::GetNumComponentsInType(type);
    if (type == TINYGLTF_TYPE_VEC3) {
      acc.minValues = {-1e9, -1e9, -1e9};
      acc.maxValues = {1e9, 1e9, 1e9};
    }
    m.accessors.push_back(acc);
    return static_cast<int>(m.accessors.size()) - 1;
  };
  auto quat = [](const Vec3& axis, double angle) {
    const Eigen::Quaterniond q(Eigen::AngleAxisd(angle, axis.normalized()));
    return std::vector<double>{q.x(), q.y(), q.z(), q.w()};
  };
  // Nodes: 0 armature, 1 hips, 2 thigh, 3 shin, 4 mesh.
  m.nodes.resize(5);
  m.nodes[0].name = "Armature";
  m.nodes[0].rotation = quat(Vec3::UnitX(), -kPi / 2);
  m.nodes[0].scale = {0.01, 0.01, 0.01};
  m.nodes[0].children = {1};
  m.nodes[1].name = "hips";
  m.nodes[1].translation = {0, 0, 95};
  m.nodes[1].rotation = quat(Vec3(0.3, -0.2, 1), 0.7);
  m.nodes[1].children = {2};
  m.nodes[2].name = "thigh";
  m.nodes[2].translation = {10, -3, 2};
  m.nodes[2].rotation = quat(Vec3(1, 0.5, 0), 2.5);
  m.nodes[2].children = {3};
  m.nodes[3].name = "shin";
  m.nodes[3].translation = {0, 42, 0};
  m.nodes[3].rotation = quat(Vec3(0, 0, 1), 0.4);
  m.nodes[4].name = "mesh";
  m.nodes[4].mesh = 0;
  m.nodes[4].skin = 0;
  m.scenes.push_back({});
  m.scenes[0].nodes = {0, 4};
  auto local = [&](int i) {
    const tinygltf::Node& n = m.nodes[i];
    Eigen::Affine3d a = Eigen::Affine3d::Identity();
    if (n.translation.size() == 3) {
      a.translate(Eigen::Vector3d(n.translation[0], n.translation[1], n.translation[2]));
    }
    if (n.rotation.size() == 4) {
      a.rotate(Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]));
    }
    if (n.scale.size() == 3) a.scale(Eigen::Vector3d(n.scale[0], n.scale[1], n.scale[2]));
    return a;
  };
  const Eigen::Affine3d g0 = local(0), g1 = g0 * local(1), g2 = g1 * local(2), g3 = g2 * local(3);
  const Eigen::Affine3d g[3] = {g1, g2, g3};
  // The mesh lives in the armature's space (centimetres, Z up): a point near each joint, each
  // rigidly on its joint, and one triangle per pair.
  std::vector<float> pos, weights;
  std::vector<uint16_t> joints;
  for (int j = 0; j < 3; ++j) {
    for (int c = 0; c < 3; ++c) {
      const Eigen::Vector3d p =
          g0.inverse() * (g[j] * Eigen::Vector3d(3.0 * (c == 0), 3.0 * (c == 1), 3.0 * (c == 2)));
      for (int e = 0; e < 3; ++e) pos.push_back(static_cast<float>(p[e]));
      for (int k = 0; k < 4; ++k) {
        joints.push_back(k == 0 ? j : 0);
        weights.push_back(k == 0 ? 1.0f : 0.0f);
      }
    }
  }
  std::vector<float> ibm;
  for (const Eigen::Affine3d& gj : g) {
    const Eigen::Matrix4d ib = (gj.inverse() * g0).matrix();
    for (int e = 0; e < 16; ++e) ibm.push_back(static_cast<float>(ib(e % 4, e / 4)));
  }
  tinygltf::Primitive prim;
  prim.mode = TINYGLTF_MODE_TRIANGLES;
  prim.attributes["POSITION"] = add_floats(pos, TINYGLTF_TYPE_VEC3);
  prim.attributes["WEIGHTS_0"] = add_floats(weights, TINYGLTF_TYPE_VEC4);
  {
    std::vector<unsigned char>& data = m.buffers[0].data;
    tinygltf::BufferView view;
    view.buffer = 0;
    view.byteOffset = data.size();
    view.byteLength = joints.size() * 2;
    const auto* p = reinterpret_cast<const unsigned char*>(joints.data());
    data.insert(data.end(), p, p + joints.size() * 2);
    m.bufferViews.push_back(view);
    tinygltf::Accessor acc;
    acc.bufferView = static_cast<int>(m.bufferViews.size()) - 1;
    acc.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT;
    acc.type = TINYGLTF_TYPE_VEC4;
    acc.count = joints.size() / 4;
    m.accessors.push_back(acc);
    prim.attributes["JOINTS_0"] = static_cast<int>(m.accessors.size()) - 1;
  }
  m.meshes.emplace_back();
  m.meshes[0].primitives.push_back(prim);  // no indices: consecutive triples
  tinygltf::Skin skin;
  skin.joints = {1, 2, 3};
  skin.inverseBindMatrices = add_floats(ibm, TINYGLTF_TYPE_MAT4);
  m.skins.push_back(skin);
  const fs::path path = testing::ScratchDir("gltf_rotated_bind") / "rig.glb";
  SaveRaw(m, path);

  const Result<BodyModel> r = ReadGltfBody(path);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const BodyModel& body = *r;
  const Mat3 at = GltfFromWorld().transpose();
  ASSERT_EQ(body.skeleton.num_joints(), 3);
  EXPECT_EQ(body.skeleton.joint(2).name, "shin");
  EXPECT_EQ(body.skeleton.joint(2).parent, 1);
  // Rest positions are the bind positions in metres, Z up: the hips at 0.95 m height.
  for (int j = 0; j < 3; ++j) {
    const Vec3 expected = at * g[j].translation();
    EXPECT_LT((body.skeleton.RestPosition(j) - expected).norm(), 1e-9) << j;
  }
  EXPECT_NEAR(body.skeleton.RestPosition(0).z(), 0.95, 1e-9);
  // Axes: the world directions of each bind frame's X, Y, Z.
  for (int j = 0; j < 3; ++j) {
    const Mat3 frame = at * g[j].linear();
    for (int k = 0; k < 3; ++k) {
      EXPECT_LT((body.skeleton.joint(j).axes[k] - frame.col(k).normalized()).norm(), 1e-9);
    }
  }
  // Vertices in metres (floats in centimetres: rounding ~1e-5 cm = 1e-7 m).
  ASSERT_EQ(body.rest_mesh.num_vertices(), 9);
  EXPECT_EQ(body.rest_mesh.num_faces(), 3);
  for (int v = 0; v < 9; ++v) {
    const Eigen::Vector3d p(pos[3 * v], pos[3 * v + 1], pos[3 * v + 2]);
    EXPECT_LT((body.rest_mesh.V.row(v).transpose() - at * (g0 * p)).norm(), 1e-6);
  }
  // Rotating the thigh about its first axis in our model equals rotating its glTF node about
  // its local X: the shin's points follow the same way.
  const double angle = 0.8;
  Eigen::VectorXd q = body.RestPose();
  q[body.skeleton.dof_offset(1)] = angle;
  const Points3 posed = body.PosedVertices(q);
  const Eigen::Affine3d g2p = g1 * local(2) * Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitX());
  const Eigen::Affine3d g3p = g2p * local(3);
  const Eigen::Affine3d moved[3] = {g1, g2p, g3p};
  for (int v = 0; v < 9; ++v) {
    const int j = v / 3;
    const Eigen::Vector3d p(pos[3 * v], pos[3 * v + 1], pos[3 * v + 2]);
    const Eigen::Vector3d expected = moved[j] * (g[j].inverse() * (g0 * p));
    EXPECT_LT((posed.row(v).transpose() - at * expected).norm(), 1e-6) << "vertex " << v;
  }
}

TEST(GltfIo, ReadErrorsNameTheFileAndWhatIsMissing) {
  const BodyModel body = MakeTestBody();
  const fs::path dir = testing::ScratchDir("gltf_errors");
  ASSERT_TRUE(WriteGlb(body, dir / "body.glb").ok());
  const tinygltf::Model good = LoadRaw(dir / "body.glb");
  auto expect_error = [&](const fs::path& path, const std::string& phrase) {
    const Result<BodyModel> r = ReadGltfBody(path);
    ASSERT_FALSE(r.ok()) << path;
    EXPECT_NE(r.status().message().find(path.filename().string()), std::string::npos)
        << r.status().ToString();
    EXPECT_NE(r.status().message().find(phrase), std::string::npos) << r.status().ToString();
  };
  expect_error(dir / "missing.glb", "no such file");
  {
    std::ofstream(dir / "text.glb") << "this is not glTF";
    expect_error(dir / "text.glb", "cannot be read as glTF");
  }
  {
    tinygltf::Model m = good;
    m.skins.clear();
    m.nodes.back().skin = -1;
    SaveRaw(m, dir / "no_skin.glb");
    expect_error(dir / "no_skin.glb", "no skin");
  }
  {
    tinygltf::Model m = good;
    m.meshes[0].primitives[0].attributes.erase("JOINTS_0");
    SaveRaw(m, dir / "no_joints.glb");
    expect_error(dir / "no_joints.glb", "no JOINTS_0");
  }
  {
    tinygltf::Model m = good;
    m.accessors[m.meshes[0].primitives[0].attributes.at("WEIGHTS_0")].count -= 8;
    SaveRaw(m, dir / "short_weights.glb");
    expect_error(dir / "short_weights.glb", "but POSITION has");
  }
  {
    tinygltf::Model m = good;
    m.nodes.back().skin = -1;
    SaveRaw(m, dir / "unskinned.glb");
    expect_error(dir / "unskinned.glb", "no node draws a triangle mesh with skin 0");
  }
  {
    tinygltf::Model m = good;
    m.accessors[m.skins[0].inverseBindMatrices].count = 3;
    SaveRaw(m, dir / "short_ibm.glb");
    expect_error(dir / "short_ibm.glb", "inverseBindMatrices");
  }
}

TEST(GltfIo, WriteRejectsBadInput) {
  const BodyModel body = MakeTestBody();
  const fs::path dir = testing::ScratchDir("gltf_write_errors");
  std::vector<Eigen::VectorXd> poses = {Eigen::VectorXd::Zero(5)};
  GltfWriteOptions opt;
  opt.poses = &poses;
  const Status s = WriteGlb(body, dir / "bad.glb", opt);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("frame 0"), std::string::npos) << s.ToString();
  opt.poses = nullptr;
  opt.fps = 0;
  EXPECT_FALSE(WriteGlb(body, dir / "bad.glb", opt).ok());
  EXPECT_FALSE(WriteGlb(body, dir / "no_such_dir" / "x.glb").ok());
  BodyModel broken = body;
  broken.weights.weights(0, 0) = 0.5;  // row no longer sums to one
  EXPECT_FALSE(WriteGlb(broken, dir / "broken.glb").ok());
}

#else  // MOCAP_GLTF_VALIDATOR_TEST

// Runs tools/gltf-validator/validate.mjs on a file; skips when node or the package is absent.
// NOLINTNEXTLINE(bugprone-exception-escape): the json member's constructor cannot throw here.
struct ValidatorRun {
  int exit_code = -1;
  nlohmann::json report;
};

class GltfValidator : public ::testing::Test {
 protected:
  void SetUp() override {
    node_ = FindOnPath("node");
    if (node_.empty()) GTEST_SKIP() << "node is not on PATH; install Node.js to run the validator";
    const char* src = std::getenv("MOCAP_SOURCE_DIR");
    if (src == nullptr || *src == '\0')
      GTEST_SKIP() << "MOCAP_SOURCE_DIR is not set (run via ctest)";
    script_ = fs::path(src) / "tools" / "gltf-validator" / "validate.mjs";
    const fs::path package =
        fs::path(src) / "tools" / "gltf-validator" / "node_modules" / "gltf-validator";
    if (!fs::exists(script_) || !fs::exists(package / "package.json")) {
      GTEST_SKIP() << "the glTF validator is not installed; run the set-up: "
                      "npm ci --prefix tools/gltf-validator";
    }
  }

  ValidatorRun Validate(const fs::path& file) {
    ValidatorRun run;
    const std::string cmd = ShellQuote(node_.string()) + " " + ShellQuote(script_.string()) + " " +
                            ShellQuote(file.string());
    FILE* pipe = popen(cmd.c_str(), "r");
    if (pipe == nullptr) return run;
    std::string out;
    char buf[4096];
    size_t n;
    while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) out.append(buf, n);
    const int status = pclose(pipe);
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    run.report = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
    return run;
  }

  void ExpectValid(const fs::path& file) {
    const ValidatorRun run = Validate(file);
    ASSERT_FALSE(run.report.is_discarded()) << "no JSON report for " << file;
    const nlohmann::json& issues = run.report["issues"];
    std::string listed;
    for (const auto& m : issues["messages"]) {
      listed += "\n  " + std::to_string(m.value("severity", -1)) + " " + m.value("code", "") + " " +
                m.value("pointer", "") + ": " + m.value("message", "");
    }
    EXPECT_EQ(issues["numErrors"].get<int>(), 0) << file << listed;
    EXPECT_EQ(run.exit_code, 0) << file << listed;
    // Warnings are not failures, but are shown so that they are seen.
    if (issues["numWarnings"].get<int>() > 0) {
      std::cout << file.filename() << ": " << issues["numWarnings"] << " warnings" << listed
                << "\n";
    }
  }

  fs::path node_;
  fs::path script_;
};

TEST_F(GltfValidator, StaticBodyHasNoErrors) {
  const fs::path path = testing::ScratchDir("gltf_validator_static") / "body.glb";
  ASSERT_TRUE(WriteGlb(MakeTestBody(), path).ok());
  ExpectValid(path);
}

TEST_F(GltfValidator, AnimatedBodyHasNoErrors) {
  const BodyModel body = MakeTestBody();
  std::mt19937 rng(9);
  std::vector<Eigen::VectorXd> poses;
  for (int k = 0; k < 30; ++k) poses.push_back(RandomPose(body.skeleton, rng));
  GltfWriteOptions opt;
  opt.poses = &poses;
  const fs::path path = testing::ScratchDir("gltf_validator_animated") / "motion.glb";
  ASSERT_TRUE(WriteGlb(body, path, opt).ok());
  ExpectValid(path);
}

// The validator itself must be able to fail: a file with a broken accessor is reported.
TEST_F(GltfValidator, ReportsErrorsInABrokenFile) {
  const fs::path dir = testing::ScratchDir("gltf_validator_broken");
  ASSERT_TRUE(WriteGlb(MakeTestBody(), dir / "body.glb").ok());
  tinygltf::Model m = LoadRaw(dir / "body.glb");
  m.accessors[m.meshes[0].primitives[0].attributes.at("POSITION")].count += 1000;
  SaveRaw(m, dir / "broken.glb");
  const ValidatorRun run = Validate(dir / "broken.glb");
  ASSERT_FALSE(run.report.is_discarded());
  EXPECT_GT(run.report["issues"]["numErrors"].get<int>(), 0);
  EXPECT_EQ(run.exit_code, 1);
}

#endif  // MOCAP_GLTF_VALIDATOR_TEST

}  // namespace
}  // namespace mocap
