#include "model/body_template.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "model/kinematics.h"
#include "model/mesh_cgal.h"

namespace mocap {
namespace {

using P = ShapeProportions;

// Closed curves where the mesh crosses the horizontal plane z = height.
struct Slice {
  std::vector<std::vector<Vec3>> loops;
};

Slice SliceAt(const TriMesh& m, double height) {
  // Each crossing face gives a segment between two crossed edges; edges are keyed by their
  // vertex pair, and segments chain through shared edges into loops.
  auto key = [](int a, int b) { return (int64_t(std::min(a, b)) << 32) | int64_t(std::max(a, b)); };
  std::map<int64_t, Vec3> point;
  std::map<int64_t, std::vector<int64_t>> next;
  for (int f = 0; f < m.num_faces(); ++f) {
    std::vector<int64_t> crossed;
    for (int k = 0; k < 3; ++k) {
      const int a = m.F(f, k), b = m.F(f, (k + 1) % 3);
      const double za = m.V(a, 2) - height, zb = m.V(b, 2) - height;
      if ((za < 0) == (zb < 0)) continue;
      const double t = za / (za - zb);
      const int64_t e = key(a, b);
      point[e] = Vec3(m.V.row(a)) + t * (Vec3(m.V.row(b)) - Vec3(m.V.row(a)));
      crossed.push_back(e);
    }
    if (crossed.size() == 2) {
      next[crossed[0]].push_back(crossed[1]);
      next[crossed[1]].push_back(crossed[0]);
    }
  }
  Slice s;
  std::set<int64_t> seen;
  for (const auto& [start, unused] : next) {
    if (seen.count(start)) continue;
    std::vector<Vec3> loop;
    int64_t prev = -1, cur = start;
    while (!seen.count(cur)) {
      seen.insert(cur);
      loop.push_back(point[cur]);
      const std::vector<int64_t>& n = next[cur];
      const int64_t nxt = (n[0] != prev) ? n[0] : n[1];
      prev = cur;
      cur = nxt;
    }
    s.loops.push_back(loop);
  }
  return s;
}

double Perimeter(const std::vector<Vec3>& loop) {
  double p = 0;
  for (size_t i = 0; i < loop.size(); ++i) p += (loop[(i + 1) % loop.size()] - loop[i]).norm();
  return p;
}

// The loop that winds around the vertical axis through (0, y_axis): the trunk's cross-section.
const std::vector<Vec3>* TrunkLoop(const Slice& s, double y_axis) {
  for (const auto& loop : s.loops) {
    double winding = 0;
    for (size_t i = 0; i < loop.size(); ++i) {
      const Vec3& a = loop[i];
      const Vec3& b = loop[(i + 1) % loop.size()];
      double d = std::atan2(b.y() - y_axis, b.x()) - std::atan2(a.y() - y_axis, a.x());
      if (d > kPi) d -= 2 * kPi;
      if (d < -kPi) d += 2 * kPi;
      winding += d;
    }
    if (std::abs(winding) > kPi) return &loop;
  }
  return nullptr;
}

// The moderate pose of the flip test: elbows and knees flexed 90 degrees, shoulders abducted
// (raised sideways) 60 degrees.
Eigen::VectorXd ModeratePose(const Skeleton& sk) {
  Eigen::VectorXd q = Eigen::VectorXd::Zero(sk.num_dofs());
  auto dof = [&](const std::string& joint, const std::string& name) {
    const int j = sk.Find(joint);
    const Joint& jt = sk.joint(j);
    for (size_t k = 0; k < jt.dof_names.size(); ++k) {
      if (jt.dof_names[k] == name) return sk.dof_offset(j) + static_cast<int>(k);
    }
    ADD_FAILURE() << joint << " has no dof " << name;
    return 0;
  };
  for (const std::string side : {"left_", "right_"}) {
    q[dof(side + "elbow", "flexion")] = Deg(90);
    q[dof(side + "knee", "flexion")] = Deg(90);
    q[dof(side + "shoulder", "abduction")] = Deg(60);
  }
  return q;
}

// Fraction of triangles that flip under pose q. Triangle t's dominant bone b is the joint with
// the largest weight summed over its three vertices; t flips if its skinned normal points
// against its rest normal carried rigidly by b (a turn of more than 90 degrees relative to
// where the bone alone would take it).
double FlippedFraction(const BodyModel& body, const Eigen::VectorXd& q) {
  const KinematicState st = ForwardKinematics(body.skeleton, q);
  const std::vector<Isometry3> xf = SkinningTransforms(body.skeleton, st);
  const Points3 posed = body.PosedVertices(q);
  const TriMesh& m = body.rest_mesh;
  const Eigen::MatrixXd dense = body.weights.ToDense(body.skeleton.num_joints());
  int flipped = 0;
  for (int f = 0; f < m.num_faces(); ++f) {
    const Eigen::RowVectorXd w = dense.row(m.F(f, 0)) + dense.row(m.F(f, 1)) + dense.row(m.F(f, 2));
    Eigen::Index b = 0;
    w.maxCoeff(&b);
    auto normal = [&](const Points3& V) {
      const Vec3 a = V.row(m.F(f, 0)), c = V.row(m.F(f, 1)), d = V.row(m.F(f, 2));
      return Vec3((c - a).cross(d - a));
    };
    const Vec3 expected = xf[b].linear() * normal(m.V);
    if (normal(posed).dot(expected) < 0) ++flipped;
  }
  return static_cast<double>(flipped) / m.num_faces();
}

struct Case {
  std::string name;
  ShapeParams shape;
};

std::vector<Case> Cases() {
  std::vector<Case> cases;
  cases.push_back({"default", ShapeParams()});
  ShapeParams heavy;  // short, every girth 30% above average
  heavy.stature = 1.55;
  for (double* g :
       {&heavy.chest_girth, &heavy.waist_girth, &heavy.hip_girth, &heavy.neck_girth,
        &heavy.upper_arm_girth, &heavy.forearm_girth, &heavy.thigh_girth, &heavy.calf_girth}) {
    *g = 1.3;
  }
  cases.push_back({"short_heavy", heavy});
  ShapeParams tall;  // tall, long-legged and thin
  tall.stature = 1.95;
  tall.thigh_length = 1.12;
  tall.shank_length = 1.12;
  for (double* g :
       {&tall.chest_girth, &tall.waist_girth, &tall.hip_girth, &tall.neck_girth,
        &tall.upper_arm_girth, &tall.forearm_girth, &tall.thigh_girth, &tall.calf_girth}) {
    *g = 0.8;
  }
  cases.push_back({"tall_thin", tall});
  return cases;
}

class TemplateBodyTest : public ::testing::TestWithParam<Case> {
 protected:
  static const BodyModel& Body(const Case& c) {
    static std::map<std::string, BodyModel> cache;
    auto it = cache.find(c.name);
    if (it == cache.end()) {
      const auto t0 = std::chrono::steady_clock::now();
      Result<BodyModel> body = MakeTemplateBody(c.shape);
      const double seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      EXPECT_TRUE(body.ok()) << body.status().ToString();
      if (!body.ok()) {
        static const BodyModel empty;
        return empty;
      }
      std::printf("[ template %s ] %d vertices, %d faces, built in %.2f s\n", c.name.c_str(),
                  body->rest_mesh.num_vertices(), body->rest_mesh.num_faces(), seconds);
      it = cache.emplace(c.name, std::move(body).value()).first;
    }
    return it->second;
  }
};

TEST_P(TemplateBodyTest, IsOneClosedGenusZeroManifoldWithoutSelfIntersection) {
  const BodyModel& body = Body(GetParam());
  const TriMesh& m = body.rest_mesh;
  ASSERT_GT(m.num_faces(), 0);
  EXPECT_TRUE(IsClosed(m));
  EXPECT_TRUE(IsTwoManifold(m));
  EXPECT_EQ(EulerCharacteristic(m), 2);
  EXPECT_EQ(CountConnectedComponents(m), 1);
  EXPECT_GT(SignedVolume(m), 0);
  EXPECT_TRUE(IsOutwardOriented(m));
  EXPECT_FALSE(DoesSelfIntersect(m));
  EXPECT_GE(m.num_vertices(), 3000);
  EXPECT_LE(m.num_vertices(), 15000);
}

// The head joint is the head's centre, as the MakeHuman body's Head_centre site is (the centroid
// of the solid above the chin), so that the two bodies' canonical heads mean the same point.
TEST_P(TemplateBodyTest, HeadJointIsTheCentroidOfTheHead) {
  const BodyModel& body = Body(GetParam());
  ASSERT_GT(body.rest_mesh.num_faces(), 0);
  const int head_part = static_cast<int>(
      std::find(body.part_names.begin(), body.part_names.end(), "head") - body.part_names.begin());
  ASSERT_LT(head_part, static_cast<int>(body.part_names.size()));
  double chin = 1e9;
  for (int v = 0; v < body.rest_mesh.num_vertices(); ++v) {
    if (body.part_labels[v] == head_part) chin = std::min(chin, body.rest_mesh.V(v, 2));
  }
  const SolidMoments head = SolidMomentsAbove(body.rest_mesh, chin);
  const Vec3 joint = body.skeleton.RestPosition(body.skeleton.Find("head"));
  // Within 1 cm, a twentieth of the head's height.
  EXPECT_LT((joint - head.centroid).norm(), 0.01)
      << "joint " << joint.transpose() << ", centroid " << head.centroid.transpose();
}

TEST_P(TemplateBodyTest, WeightsAndLabelsAreValid) {
  const BodyModel& body = Body(GetParam());
  ASSERT_TRUE(body.Validate().ok()) << body.Validate().ToString();
  const int nj = body.skeleton.num_joints();
  ASSERT_TRUE(body.weights.Validate(body.rest_mesh.num_vertices(), nj).ok());
  for (int v = 0; v < body.rest_mesh.num_vertices(); ++v) {
    double sum = 0;
    int used = 0;
    for (int k = 0; k < kMaxInfluences; ++k) {
      ASSERT_GE(body.weights.weights(v, k), 0.0);
      sum += body.weights.weights(v, k);
      used += body.weights.joints(v, k) >= 0;
    }
    ASSERT_LE(used, 4);
    ASSERT_NEAR(sum, 1.0, 1e-9) << "vertex " << v;
  }
  EXPECT_EQ(body.part_names, TemplatePartNames());
  ASSERT_EQ(static_cast<int>(body.part_labels.size()), body.rest_mesh.num_vertices());
  std::vector<int> count(body.part_names.size(), 0);
  for (int l : body.part_labels) ++count[l];
  for (size_t p = 0; p < count.size(); ++p) {
    EXPECT_GT(count[p], 0) << "part " << body.part_names[p] << " has no vertex";
  }
  // Parts sit where their joints are: e.g. the head's vertices above the neck joint, the left
  // hand's at +x beyond the wrist's... checked on the mean of each part against its joint.
  const Skeleton& sk = body.skeleton;
  std::vector<Vec3> mean(count.size(), Vec3::Zero());
  for (int v = 0; v < body.rest_mesh.num_vertices(); ++v) {
    mean[body.part_labels[v]] += Vec3(body.rest_mesh.V.row(v));
  }
  for (size_t p = 0; p < count.size(); ++p) mean[p] /= std::max(count[p], 1);
  const double H = GetParam().shape.stature;
  EXPECT_GT(mean[sk.Find("head")].z(), sk.RestPosition(sk.Find("neck")).z() + 0.05 * H);
  for (const std::string side : {"left_", "right_"}) {
    const double sx = side == "left_" ? 1 : -1;
    const int hand = sk.Find(side + "wrist"), foot = sk.Find(side + "ankle");
    EXPECT_GT(sx * mean[hand].x(), sx * sk.RestPosition(hand).x()) << side << "hand";
    EXPECT_LT(mean[foot].z(), 0.06 * H) << side << "foot";
    EXPECT_GT(sx * mean[sk.Find(side + "hip")].x(), 0) << side << "thigh";
  }
}

TEST_P(TemplateBodyTest, RestPoseSkinningIsTheIdentity) {
  const BodyModel& body = Body(GetParam());
  for (SkinningMethod method : {SkinningMethod::kLinear, SkinningMethod::kDualQuaternion}) {
    BodyModel b = body;
    b.skinning = method;
    const Points3 posed = b.PosedVertices(b.RestPose());
    EXPECT_LT((posed - b.rest_mesh.V).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST_P(TemplateBodyTest, ProportionsFollowTheSkeletonAndShape) {
  const BodyModel& body = Body(GetParam());
  const ShapeParams& s = GetParam().shape;
  const double H = s.stature;
  const Skeleton& sk = body.skeleton;
  const TriMesh& m = body.rest_mesh;
  // Height: the top of the head is the head_top site (the remeshed surface stays on the field's
  // zero set, so within a fraction of an edge length; 1% is the stated requirement).
  const double top = sk.SiteRestPosition(sk.FindSite("head_top")).z();
  EXPECT_NEAR(m.V.col(2).maxCoeff(), top, 0.01 * top);
  // Standing on the floor: the sole is at z = 0 (the floor is part of the field).
  EXPECT_NEAR(m.V.col(2).minCoeff(), 0.0, 0.002 * H);
  // Arm span and foot length: the hand tips and the toe tips are the extremes in x and -y.
  const double tip_x = sk.SiteRestPosition(sk.FindSite("left_hand_tip")).x();
  EXPECT_NEAR(m.V.col(0).maxCoeff(), tip_x, 0.01 * H);
  EXPECT_NEAR(m.V.col(0).minCoeff(), -tip_x, 0.01 * H);
  const double toe_y = sk.SiteRestPosition(sk.FindSite("left_toe_tip")).y();
  EXPECT_NEAR(m.V.col(1).minCoeff(), toe_y, 0.01 * H);
  // Depth (toes to buttocks) between 0.17 H and 0.25 H for any of these shapes.
  const double depth = m.V.col(1).maxCoeff() - m.V.col(1).minCoeff();
  EXPECT_GT(depth, 0.17 * H);
  EXPECT_LT(depth, 0.25 * H);

  // Girths: the trunk's cross-section at chest and waist height has the perimeter of
  // ShapeProportions x the multiplier (measured within 0.2%: the remeshed polygon's chords fall
  // short by ~0.1%). 2% is ten times that, and far below the 20-30% by which the test shapes'
  // girths differ from the default, so a multiplier applied wrongly or not at all fails. At the
  // hip joints' height the thighs' tops bulge through the hips of thin shapes (7% for
  // tall_thin), hence 10% there.
  // The girths' levels are proportions of the trunk, above the pelvis joint.
  const double z_pelvis = sk.RestPosition(sk.Find("pelvis")).z();
  const double torso = H * s.torso_length;
  const double z_hip = sk.RestPosition(sk.Find("left_hip")).z();
  const Slice chest = SliceAt(m, z_pelvis + (P::kChestLevel - P::kPelvisHeight) * torso);
  const Slice waist = SliceAt(m, z_pelvis + (P::kWaistLevel - P::kPelvisHeight) * torso);
  const Slice hips = SliceAt(m, z_hip);
  const std::vector<Vec3>* chest_loop = TrunkLoop(chest, 0.0);
  const std::vector<Vec3>* waist_loop = TrunkLoop(waist, 0.0);
  const std::vector<Vec3>* hip_loop = TrunkLoop(hips, 0.0);
  ASSERT_NE(chest_loop, nullptr);
  ASSERT_NE(waist_loop, nullptr);
  ASSERT_NE(hip_loop, nullptr);
  const double chest_girth = P::kChestGirth * H * s.chest_girth;
  const double waist_girth = P::kWaistGirth * H * s.waist_girth;
  const double hip_girth = P::kHipGirth * H * s.hip_girth;
  EXPECT_NEAR(Perimeter(*chest_loop), chest_girth, 0.02 * chest_girth);
  EXPECT_NEAR(Perimeter(*waist_loop), waist_girth, 0.02 * waist_girth);
  EXPECT_NEAR(Perimeter(*hip_loop), hip_girth, 0.10 * hip_girth);

  // No webbing: at elbow height the arms are separate from the trunk (3 loops), at the hands'
  // height the hands are separate from the hips (3 loops), at mid-thigh the legs are apart (2).
  const double z_elbow = sk.RestPosition(sk.Find("left_elbow")).z();
  EXPECT_EQ(SliceAt(m, z_elbow).loops.size(), 3u);
  const double z_hand = 0.5 * (sk.RestPosition(sk.Find("left_wrist")).z() +
                               sk.SiteRestPosition(sk.FindSite("left_hand_tip")).z());
  EXPECT_EQ(SliceAt(m, z_hand).loops.size(), 3u);
  const double z_thigh =
      0.5 * (sk.RestPosition(sk.Find("left_hip")).z() + sk.RestPosition(sk.Find("left_knee")).z());
  EXPECT_EQ(SliceAt(m, z_thigh).loops.size(), 2u);
  // Just below the armpit the arm has left the trunk.
  const double z_armpit = sk.RestPosition(sk.Find("left_shoulder")).z() - 0.09 * H;
  EXPECT_EQ(SliceAt(m, z_armpit).loops.size(), 3u);
}

TEST_P(TemplateBodyTest, ModeratePoseFlipsFewTriangles) {
  const BodyModel& body = Body(GetParam());
  const Eigen::VectorXd q = ModeratePose(body.skeleton);
  const double flipped = FlippedFraction(body, q);
  std::printf("[ template %s ] moderate pose flips %.3f%% of triangles\n", GetParam().name.c_str(),
              100 * flipped);
  EXPECT_LT(flipped, 0.005);
  EXPECT_EQ(FlippedFraction(body, body.RestPose()), 0.0);
  // The measure does see folds: with rigid parts (every vertex bound to its part's joint alone)
  // the creases of the same pose fold over (about 0.8% of the triangles).
  BodyModel rigid = body;
  Eigen::MatrixXd one_hot =
      Eigen::MatrixXd::Zero(body.rest_mesh.num_vertices(), body.skeleton.num_joints());
  for (int v = 0; v < body.rest_mesh.num_vertices(); ++v) one_hot(v, body.part_labels[v]) = 1;
  rigid.weights = SkinWeights::FromDense(one_hot);
  EXPECT_GT(FlippedFraction(rigid, q), 0.004);
}

INSTANTIATE_TEST_SUITE_P(Shapes, TemplateBodyTest, ::testing::ValuesIn(Cases()),
                         [](const ::testing::TestParamInfo<Case>& info) {
                           return info.param.name;
                         });

TEST(TemplateBody, RandomShapesNearTheAverageAreValid) {
  // Every multiplier drawn in [0.75, 1.3] and the stature in [1.5, 2.0] m, fixed seed: the
  // header's promise (one closed genus-0 piece, no self-intersection) for shapes other than the
  // three above, and every part present.
  std::mt19937 rng(20240601);
  std::uniform_real_distribution<double> multiplier(0.75, 1.3), stature(1.5, 2.0);
  TemplateOptions options;
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<double> v = ShapeParams().ToVector();
    v[0] = stature(rng);
    for (size_t k = 1; k < v.size(); ++k) v[k] = multiplier(rng);
    const Result<ShapeParams> shape = ShapeParams::FromVector(v);
    ASSERT_TRUE(shape.ok());
    const Result<BodyModel> body = MakeTemplateBody(*shape, options);
    ASSERT_TRUE(body.ok()) << "trial " << trial << ": " << body.status().ToString();
    const TriMesh& m = body->rest_mesh;
    EXPECT_EQ(EulerCharacteristic(m), 2) << "trial " << trial;
    EXPECT_EQ(CountConnectedComponents(m), 1) << "trial " << trial;
    EXPECT_TRUE(IsOutwardOriented(m)) << "trial " << trial;
    EXPECT_FALSE(DoesSelfIntersect(m)) << "trial " << trial;
    std::set<int> parts(body->part_labels.begin(), body->part_labels.end());
    EXPECT_EQ(parts.size(), TemplatePartNames().size()) << "trial " << trial;
  }
}

TEST(TemplateBody, PartNamesFollowTheJointOrder) {
  const std::vector<std::string>& parts = TemplatePartNames();
  ASSERT_EQ(parts.size(), CanonicalJointNames().size());
  EXPECT_EQ(parts[0], "pelvis");
  EXPECT_EQ(parts[4], "head");
  const std::vector<std::string>& joints = CanonicalJointNames();
  const std::map<std::string, std::string> expected = {{"left_elbow", "left_forearm"},
                                                       {"right_knee", "right_shank"},
                                                       {"left_clavicle", "left_shoulder"},
                                                       {"right_toe", "right_toes"},
                                                       {"chest", "torso_upper"}};
  for (size_t j = 0; j < joints.size(); ++j) {
    const auto it = expected.find(joints[j]);
    if (it != expected.end()) {
      EXPECT_EQ(parts[j], it->second) << joints[j];
    }
  }
}

TEST(TemplateBody, RejectsInvalidOptionsAndShapes) {
  TemplateOptions o;
  o.target_edge_length = 0;
  EXPECT_EQ(MakeTemplateBody(ShapeParams(), o).status().code(), StatusCode::kInvalidArgument);
  o = TemplateOptions();
  o.grid_spacing = 0.05;
  EXPECT_FALSE(o.Validate().ok());
  o = TemplateOptions();
  o.remesh_iterations = 0;
  EXPECT_FALSE(o.Validate().ok());
  EXPECT_TRUE(TemplateOptions().Validate().ok());
  ShapeParams s;
  s.chest_girth = 3.0;
  const Result<BodyModel> r = MakeTemplateBody(s);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("chest_girth"), std::string::npos) << r.status().message();
}

TEST(TemplateBody, HipGirthChangesTheSurface) {
  // Coarser meshes keep this fast; the surface must still be valid.
  TemplateOptions coarse;
  coarse.target_edge_length = 0.03;
  const Result<BodyModel> a = MakeTemplateBody(ShapeParams(), coarse);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(EulerCharacteristic(a->rest_mesh), 2);
  ShapeParams wide;
  wide.hip_girth = 1.25;
  const Result<BodyModel> b = MakeTemplateBody(wide, coarse);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  // Wider hips: more volume, same height.
  EXPECT_GT(SignedVolume(b->rest_mesh), 1.03 * SignedVolume(a->rest_mesh));
  EXPECT_NEAR(b->rest_mesh.V.col(2).maxCoeff(), a->rest_mesh.V.col(2).maxCoeff(), 0.005);
}

}  // namespace
}  // namespace mocap
