#include "model/makehuman.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "model/joint_map.h"
#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

// ---------------------------------------------------------------------------------------------
// Independent helpers: what the tests compare the loader against.

// Generalised winding number of a closed triangle mesh about p: 1 inside, 0 outside (the sum of
// the triangles' signed solid angles over 4 pi, Van Oosterom & Strackee 1983).
double WindingNumber(const TriMesh& mesh, const Vec3& p) {
  double sum = 0;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    const Vec3 a = mesh.V.row(mesh.F(f, 0)).transpose() - p;
    const Vec3 b = mesh.V.row(mesh.F(f, 1)).transpose() - p;
    const Vec3 c = mesh.V.row(mesh.F(f, 2)).transpose() - p;
    const double la = a.norm(), lb = b.norm(), lc = c.norm();
    const double num = a.dot(b.cross(c));
    const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
    sum += 2.0 * std::atan2(num, den);
  }
  return sum / (4.0 * kPi);
}

bool Inside(const TriMesh& mesh, const Vec3& p) { return WindingNumber(mesh, p) > 0.5; }

// base.obj read the simple way: vertices and the vertex set of each group.
struct SimpleObj {
  std::vector<Vec3> v;
  std::map<std::string, std::set<int>> groups;
};

SimpleObj ReadSimpleObj(const fs::path& path) {
  SimpleObj obj;
  std::ifstream in(path);
  std::string line, group;
  while (std::getline(in, line)) {
    std::istringstream ss(line);
    std::string tag;
    ss >> tag;
    if (tag == "v") {
      Vec3 p;
      ss >> p.x() >> p.y() >> p.z();
      obj.v.push_back(p);
    } else if (tag == "g") {
      ss >> group;
    } else if (tag == "f") {
      std::string t;
      while (ss >> t) obj.groups[group].insert(std::stoi(t.substr(0, t.find('/'))) - 1);
    }
  }
  return obj;
}

Json ReadJsonFile(const fs::path& path) {
  std::ifstream in(path);
  return Json::parse(in);
}

// ---------------------------------------------------------------------------------------------
// The shared MakeHuman data.

class MakeHumanData : public ::testing::Test {
 protected:
  void SetUp() override {
    MOCAP_REQUIRE_SHARED_FILE(base, "makehuman/base.obj");
    dir_ = base.parent_path();
    if (!body_) {
      MakeHumanOptions o;
      o.data_dir = dir_.string();
      Result<MakeHumanBody> r = LoadMakeHumanBody(o);
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      body_ = std::make_unique<MakeHumanBody>(std::move(r).value());
    }
  }
  const BodyModel& model() const { return body_->model; }
  Vec3 JointAt(const std::string& bone) const {
    const int j = model().skeleton.Find(bone);
    EXPECT_GE(j, 0) << bone;
    return model().skeleton.RestPosition(j);
  }

  fs::path dir_;
  static std::unique_ptr<MakeHumanBody> body_;
};
std::unique_ptr<MakeHumanBody> MakeHumanData::body_;

TEST_F(MakeHumanData, LoadsTheBodyGroupWithTheRigsBones) {
  EXPECT_TRUE(model().Validate().ok()) << model().Validate().ToString();
  EXPECT_EQ(model().rest_mesh.num_vertices(), 13380);
  // 13,378 quads, each split in two.
  EXPECT_EQ(model().rest_mesh.num_faces(), 2 * 13378);
  EXPECT_EQ(model().skeleton.num_joints(), 31);
  EXPECT_EQ(model().skeleton.joint(0).name, "Hips");
  EXPECT_EQ(model().skeleton.joint(0).type, JointType::kFree);
  EXPECT_EQ(model().skeleton.joint(model().skeleton.Find("LeftForeArm")).type, JointType::kBall);
  EXPECT_EQ(model().skeleton.joint(model().skeleton.Find("LeftForeArm")).parent,
            model().skeleton.Find("LeftArm"));
  EXPECT_EQ(model().skeleton.joint(model().skeleton.Find("Neck1")).parent,
            model().skeleton.Find("Neck"));
  // Leaf bones: Head, and per side the toe, the thumb and the finger; and the head's centre.
  EXPECT_EQ(model().skeleton.sites().size(), 8u);
  EXPECT_GE(model().skeleton.FindSite("Head_tail"), 0);
  EXPECT_GE(model().skeleton.FindSite("Head_centre"), 0);
  EXPECT_GE(model().skeleton.FindSite("LeftToeBase_tail"), 0);
  EXPECT_TRUE(body_->applied_targets.empty());
  // The body group is the first 13,380 vertices of base.obj.
  ASSERT_EQ(body_->source_vertex.size(), 13380u);
  EXPECT_EQ(body_->source_vertex.front(), 0);
  EXPECT_EQ(body_->source_vertex.back(), 13379);
}

TEST_F(MakeHumanData, SurfaceIsAClosedOrientedTwoManifoldWithPositiveVolume) {
  const TriMesh& m = model().rest_mesh;
  std::map<std::pair<int, int>, int> directed;
  for (int f = 0; f < m.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) ++directed[{m.F(f, k), m.F(f, (k + 1) % 3)}];
  }
  int bad = 0, edges = 0;
  for (const auto& [e, n] : directed) {
    // Closed and consistently oriented: each directed edge once, and its reverse once, so every
    // undirected edge is in exactly two triangles.
    const auto rev = directed.find({e.second, e.first});
    if (n != 1 || rev == directed.end() || rev->second != 1) ++bad;
    if (e.first < e.second) ++edges;
  }
  EXPECT_EQ(bad, 0);
  // Euler characteristic of a sphere.
  EXPECT_EQ(m.num_vertices() - edges + m.num_faces(), 2);
  // Body density is about 1 kg/l: 40-100 litres is an adult of 40-100 kg.
  const double volume = SignedVolume(m);
  std::cout << "MakeHuman body: volume " << volume << " m^3, area " << SurfaceArea(m) << " m^2\n";
  EXPECT_GT(volume, 0.04);
  EXPECT_LT(volume, 0.10);
}

TEST_F(MakeHumanData, StandsOnTheFloorAtItsStature) {
  const Points3& V = model().rest_mesh.V;
  EXPECT_NEAR(V.col(2).minCoeff(), 0.0, 1e-12);
  const double stature = V.col(2).maxCoeff() - V.col(2).minCoeff();
  std::cout << "MakeHuman body: stature " << stature << " m, floor offset " << body_->floor_offset
            << " m\n";
  // base.obj is documented as 1.666 m tall; 2 mm allows for rounding of that figure.
  EXPECT_NEAR(stature, 1.666, 0.002);
  // Left-right symmetric about x = 0.
  EXPECT_NEAR(V.col(0).maxCoeff(), -V.col(0).minCoeff(), 1e-3);
}

TEST_F(MakeHumanData, FacesMinusYWithItsLeftAtPlusX) {
  for (const char* side : {"Left", "Right"}) {
    const std::string s = side;
    EXPECT_LT(JointAt(s + "ToeBase").y(), JointAt(s + "Foot").y() - 0.08) << side;
  }
  EXPECT_GT(JointAt("LeftUpLeg").x(), 0.05);
  EXPECT_GT(JointAt("LeftArm").x(), 0.1);
  EXPECT_GT(JointAt("LeftHand").x(), 0.3);
  EXPECT_LT(JointAt("RightHand").x(), -0.3);
  // The face is at the front: the head's most forward vertex is the nose tip, on the midline
  // and in front of the head bone.
  const BodyModel& m = model();
  const int head_part = static_cast<int>(
      std::find(m.part_names.begin(), m.part_names.end(), "head") - m.part_names.begin());
  ASSERT_LT(head_part, static_cast<int>(m.part_names.size()));
  int front = -1;
  for (int v = 0; v < m.rest_mesh.num_vertices(); ++v) {
    if (m.part_labels[v] != head_part) continue;
    if (front < 0 || m.rest_mesh.V(v, 1) < m.rest_mesh.V(front, 1)) front = v;
  }
  ASSERT_GE(front, 0);
  EXPECT_NEAR(m.rest_mesh.V(front, 0), 0.0, 0.01);
  EXPECT_LT(m.rest_mesh.V(front, 1), JointAt("Head").y() - 0.08);
}

TEST_F(MakeHumanData, WeightsAndPartsAreValid) {
  const BodyModel& m = model();
  const Status s = m.weights.Validate(m.rest_mesh.num_vertices(), m.skeleton.num_joints());
  EXPECT_TRUE(s.ok()) << s.ToString();
  const std::set<std::string> expected = {
      "pelvis",         "abdomen",         "chest",          "neck",
      "head",           "left_clavicle",   "left_upper_arm", "left_forearm",
      "left_hand",      "left_thigh",      "left_shank",     "left_foot",
      "right_clavicle", "right_upper_arm", "right_forearm",  "right_hand",
      "right_thigh",    "right_shank",     "right_foot"};
  EXPECT_EQ(std::set<std::string>(m.part_names.begin(), m.part_names.end()), expected);
  // Each labelled part lies where its name says.
  std::map<std::string, Vec3> centroid;
  std::map<std::string, int> count;
  for (int v = 0; v < m.rest_mesh.num_vertices(); ++v) {
    const std::string& part = m.part_names[m.part_labels[v]];
    centroid.emplace(part, Vec3::Zero()).first->second += m.rest_mesh.V.row(v).transpose();
    ++count[part];
  }
  for (auto& [part, c] : centroid) c /= count[part];
  EXPECT_GT(centroid["left_hand"].x(), 0.3);
  EXPECT_LT(centroid["right_foot"].x(), -0.05);
  EXPECT_LT(centroid["left_foot"].z(), 0.1);
  EXPECT_GT(centroid["head"].z(), 1.45);
  EXPECT_GT(centroid["chest"].z(), centroid["abdomen"].z());
  EXPECT_GT(centroid["abdomen"].z(), centroid["pelvis"].z());
}

// The joints are the rig's placement strategies evaluated on base.obj: the joint cubes'
// centroids (and, for Neck1, the mean of two skin vertices), after the same transform. Both
// sides come from the same numbers, so they agree to rounding: 1e-9 m, far below the 1 mm at
// which a wrong group, a 1-based index or a wrong axis would show.
TEST_F(MakeHumanData, JointsAreTheJointCubeCentroids) {
  const SimpleObj obj = ReadSimpleObj(dir_ / "base.obj");
  const Json rig = ReadJsonFile(dir_ / "rig.cmu_mb.json");
  double z_min = 1e9;
  for (int v : obj.groups.at("body")) z_min = std::min(z_min, 0.1 * obj.v[v].y());
  const Vec3 lift(0, 0, -z_min);
  const Skeleton& sk = model().skeleton;
  int cubes = 0;
  double max_default = 0, sum_default = 0;
  for (auto it = rig.begin(); it != rig.end(); ++it) {
    const Json& head = it.value()["head"];
    Vec3 expected = Vec3::Zero();
    if (head["strategy"] == "CUBE") {
      const std::set<int>& g = obj.groups.at(head["cube_name"].get<std::string>());
      for (int v : g) expected += obj.v[v];
      expected /= static_cast<double>(g.size());
      ++cubes;
    } else {
      ASSERT_EQ(head["strategy"], "MEAN") << it.key();
      for (const Json& v : head["vertex_indices"]) expected += obj.v[v.get<int>()];
      expected /= static_cast<double>(head["vertex_indices"].size());
    }
    expected = 0.1 * Vec3(expected.x(), -expected.z(), expected.y()) + lift;
    const int j = sk.Find(it.key());
    ASSERT_GE(j, 0) << it.key();
    EXPECT_LT((sk.RestPosition(j) - expected).norm(), 1e-9) << it.key();
    // The rig's recorded default position, for the record.
    const Json& d = head["default_position"];
    const Vec3 def = Vec3(d[0].get<double>(), d[1].get<double>(), d[2].get<double>()) + lift;
    EXPECT_LT((body_->rig_default_positions.row(j).transpose() - def).norm(), 1e-12);
    max_default = std::max(max_default, (sk.RestPosition(j) - def).norm());
    sum_default += (sk.RestPosition(j) - def).norm();
  }
  EXPECT_EQ(cubes, 30);
  std::cout << "rig default_position vs joint cubes: mean " << 1000 * sum_default / rig.size()
            << " mm, max " << 1000 * max_default << " mm\n";
  // The documented disagreement (makehuman.h): tens of millimetres, not a frame error.
  EXPECT_GT(max_default, 0.03);
  EXPECT_LT(max_default, 0.06);
}

// Where the rig's default positions and the joint cubes disagree, the cubes are right for this
// mesh: the default ankles and finger joints are outside the skin, the cube ones inside.
TEST_F(MakeHumanData, CubeJointsAreInsideTheSkinWhereDefaultPositionsAreNot) {
  const Skeleton& sk = model().skeleton;
  const TriMesh& mesh = model().rest_mesh;
  for (const char* bone : {"LeftFoot", "RightFoot", "LeftHandFinger1", "RightHandFinger1"}) {
    const int j = sk.Find(bone);
    EXPECT_FALSE(Inside(mesh, body_->rig_default_positions.row(j).transpose())) << bone;
    EXPECT_TRUE(Inside(mesh, sk.RestPosition(j))) << bone;
  }
  int inside = 0;
  for (int j = 0; j < sk.num_joints(); ++j) inside += Inside(mesh, sk.RestPosition(j));
  EXPECT_EQ(inside, sk.num_joints()) << "every joint head lies inside the skin";
}

TEST_F(MakeHumanData, CanonicalJointsLieInsideTheBody) {
  const Result<CanonicalJointMap> map = MakeHumanCanonicalMap(model().skeleton);
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  const KinematicState rest = ForwardKinematics(model().skeleton, model().RestPose());
  const Points3 p = CanonicalJointPositions(*map, model().skeleton, rest);
  const TriMesh& mesh = model().rest_mesh;
  const Vec3 lo = mesh.V.colwise().minCoeff().transpose();
  const Vec3 hi = mesh.V.colwise().maxCoeff().transpose();
  for (int i = 0; i < p.rows(); ++i) {
    const Vec3 q = p.row(i).transpose();
    const std::string& name = map->names[i];
    EXPECT_TRUE((q.array() > lo.array()).all() && (q.array() < hi.array()).all()) << name;
    const double w = WindingNumber(mesh, q);
    std::cout << "  " << name << " (" << q.transpose() << ") winding " << w << "\n";
    // Every canonical joint centre is inside the skin, the limb joints included.
    EXPECT_GT(w, 0.5) << name;
  }
  auto at = [&](const std::string& name) {
    const int i = static_cast<int>(std::find(map->names.begin(), map->names.end(), name) -
                                   map->names.begin());
    return Vec3(p.row(i).transpose());
  };
  // Anatomical order and sides.
  EXPECT_LT(at("pelvis").z(), at("spine").z());
  EXPECT_LT(at("spine").z(), at("chest").z());
  EXPECT_LT(at("chest").z(), at("neck").z());
  EXPECT_LT(at("neck").z(), at("head").z());
  for (const char* j : {"clavicle", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe"}) {
    const Vec3 l = at(std::string("left_") + j), r = at(std::string("right_") + j);
    EXPECT_GT(l.x(), 0.0) << j;
    // The base mesh is left-right symmetric to 0.1 mm.
    EXPECT_LT((l - Vec3(-r.x(), r.y(), r.z())).norm(), 1e-4) << j;
  }
  EXPECT_LT(at("left_knee").z(), at("left_hip").z());
  EXPECT_LT(at("left_ankle").z(), at("left_knee").z());
  EXPECT_LT(at("left_toe").y(), at("left_ankle").y());
}

// The head's centre is the centroid of the solid above the chin, inside the head part's box,
// well in front of and below the midpoint of the Head bone (skull base to crown).
TEST_F(MakeHumanData, HeadCentreIsTheCentroidOfTheHead) {
  const BodyModel& m = model();
  const Skeleton& sk = m.skeleton;
  const int head_part = static_cast<int>(
      std::find(m.part_names.begin(), m.part_names.end(), "head") - m.part_names.begin());
  ASSERT_LT(head_part, static_cast<int>(m.part_names.size()));
  Vec3 lo = Vec3::Constant(1e9), hi = Vec3::Constant(-1e9);
  for (int v = 0; v < m.rest_mesh.num_vertices(); ++v) {
    if (m.part_labels[v] != head_part) continue;
    lo = lo.cwiseMin(m.rest_mesh.V.row(v).transpose());
    hi = hi.cwiseMax(m.rest_mesh.V.row(v).transpose());
  }
  const int site = sk.FindSite("Head_centre");
  ASSERT_GE(site, 0);
  const KinematicState rest = ForwardKinematics(sk, m.RestPose());
  const Vec3 centre = SitePosition(sk, rest, site);
  const SolidMoments head = SolidMomentsAbove(m.rest_mesh, lo.z());
  EXPECT_LT((centre - head.centroid).norm(), 1e-12);
  // An adult head holds 3 to 5 litres.
  EXPECT_GT(head.volume, 0.003);
  EXPECT_LT(head.volume, 0.005);
  EXPECT_TRUE((centre.array() > lo.array()).all() && (centre.array() < hi.array()).all())
      << centre.transpose() << " outside " << lo.transpose() << " .. " << hi.transpose();
  EXPECT_NEAR(centre.x(), 0.0, 1e-3);
  const Vec3 mid = 0.5 * (rest.JointPosition(sk.Find("Head")) +
                          SitePosition(sk, rest, sk.FindSite("Head_tail")));
  std::cout << "  head centre " << centre.transpose() << ", Head bone midpoint " << mid.transpose()
            << ", volume " << 1000 * head.volume << " L\n";
  EXPECT_LT(centre.y(), mid.y() - 0.02);  // the face is at -y
  EXPECT_LT(centre.z(), mid.z() - 0.02);
}

TEST_F(MakeHumanData, RestPoseSkinningIsTheIdentityAndBonesMoveTheirVertices) {
  const BodyModel& m = model();
  const Points3 rest = m.PosedVertices(m.RestPose());
  EXPECT_LT((rest - m.rest_mesh.V).cwiseAbs().maxCoeff(), 1e-12);

  // Bending the left elbow 90 degrees about X moves the left hand and leaves the right one (its
  // stray 0.06% weight on LeftHandFinger1 is below min_weight).
  Eigen::VectorXd q = m.RestPose();
  q[m.skeleton.dof_offset(m.skeleton.Find("LeftForeArm"))] = Deg(90);
  const Points3 posed = m.PosedVertices(q);
  const int left_hand = static_cast<int>(
      std::find(m.part_names.begin(), m.part_names.end(), "left_hand") - m.part_names.begin());
  const int right_hand = static_cast<int>(
      std::find(m.part_names.begin(), m.part_names.end(), "right_hand") - m.part_names.begin());
  double left_move = 1e9, right_move = 0;
  for (int v = 0; v < m.rest_mesh.num_vertices(); ++v) {
    const double d = (posed.row(v) - m.rest_mesh.V.row(v)).norm();
    if (m.part_labels[v] == left_hand) left_move = std::min(left_move, d);
    if (m.part_labels[v] == right_hand) right_move = std::max(right_move, d);
  }
  EXPECT_GT(left_move, 0.05);
  EXPECT_LT(right_move, 1e-12);  // identity transforms, up to rounding
}

TEST_F(MakeHumanData, TargetChangesTheSurfaceAndTheJointsFollow) {
  MakeHumanOptions o;
  o.data_dir = dir_.string();
  o.targets = {{"targets/caucasian-male-young.target", 1.0}};
  const Result<MakeHumanBody> shaped = LoadMakeHumanBody(o);
  ASSERT_TRUE(shaped.ok()) << shaped.status().ToString();
  EXPECT_EQ(shaped->applied_targets, std::vector<std::string>{"caucasian-male-young"});
  const BodyModel& a = model();
  const BodyModel& b = shaped->model;
  ASSERT_EQ(a.rest_mesh.num_vertices(), b.rest_mesh.num_vertices());
  EXPECT_EQ(a.rest_mesh.F, b.rest_mesh.F);
  const double surface_move = (a.rest_mesh.V - b.rest_mesh.V).rowwise().norm().maxCoeff();
  const double joint_move =
      (a.skeleton.RestPositions() - b.skeleton.RestPositions()).rowwise().norm().maxCoeff();
  std::cout << "caucasian-male-young: surface moves up to " << 1000 * surface_move
            << " mm, joints up to " << 1000 * joint_move << " mm, stature "
            << b.rest_mesh.V.col(2).maxCoeff() << " m\n";
  EXPECT_GT(surface_move, 0.01);
  EXPECT_GT(joint_move, 0.005);
  EXPECT_NEAR(b.rest_mesh.V.col(2).minCoeff(), 0.0, 1e-12);
  EXPECT_TRUE(b.Validate().ok());

  // Weight 0 leaves the body exactly as it was.
  o.targets = {{"targets/caucasian-male-young.target", 0.0}};
  const Result<MakeHumanBody> zero = LoadMakeHumanBody(o);
  ASSERT_TRUE(zero.ok()) << zero.status().ToString();
  EXPECT_EQ((zero->model.rest_mesh.V - a.rest_mesh.V).cwiseAbs().maxCoeff(), 0.0);
}

// ---------------------------------------------------------------------------------------------
// A small generated data folder: a box-shaped "body", two joint cubes, a helper triangle.

// The files of a generated data folder (test-only: json's special members may throw).
struct Fixture {  // NOLINT(bugprone-exception-escape)
  std::string obj;
  Json rig;
  Json weights;
  std::map<std::string, std::string> extra_files;
};

std::string CubeObj(const Vec3& c, double h, int first_index) {
  std::ostringstream s;
  for (int k = 0; k < 8; ++k) {
    s << "v " << c.x() + ((k & 1) ? h : -h) << " " << c.y() + ((k & 2) ? h : -h) << " "
      << c.z() + ((k & 4) ? h : -h) << "\n";
  }
  // Vertex k has x, y, z from its bits 0, 1, 2; the six faces, outward.
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 4, 6, 2},
                           {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}};
  for (const auto& f : faces) {
    s << "f";
    for (int k : f) s << " " << first_index + k;
    s << "\n";
  }
  return s.str();
}

// Body: the box x in [-1, 1], y (up) in [-2, 2], z in [-0.5, 0.5] decimetres sheared by
// x += 0.6 z (a parallelepiped of the same 8 dm^3), so that the top face's diagonals differ:
// 4-6 is long, 5-7 short (0-based).
Fixture MakeFixture(bool reverse_winding = false) {
  Fixture fx;
  std::ostringstream s;
  s << "# generated\n";
  const double body[8][3] = {{-1.3, -2, -0.5}, {0.7, -2, -0.5}, {1.3, -2, 0.5}, {-0.7, -2, 0.5},
                             {-1.3, 2, -0.5},  {0.7, 2, -0.5},  {1.3, 2, 0.5},  {-0.7, 2, 0.5}};
  for (const auto& v : body) s << "v " << v[0] << " " << v[1] << " " << v[2] << "\n";
  s << "g body\n";
  std::vector<std::vector<int>> quads = {{0, 1, 2, 3}, {4, 7, 6, 5}, {0, 4, 5, 1},
                                         {1, 5, 6, 2}, {2, 6, 7, 3}, {3, 7, 4, 0}};
  for (auto q : quads) {
    if (reverse_winding) std::reverse(q.begin(), q.end());
    // Mixed reference styles: "v/vt" and "v//vn".
    s << "f " << q[0] + 1 << "/1 " << q[1] + 1 << "//2 " << q[2] + 1 << " " << q[3] + 1 << "\n";
  }
  s << "g joint-root\n" << CubeObj(Vec3(0, -1, 0), 0.05, 9);
  s << "g joint-child\n" << CubeObj(Vec3(0.5, 1, 0.2), 0.05, 17);
  s << "v 5 5 5\nv 6 5 5\nv 5 6 5\ng helper-tights\nf -3 -2 -1\n";
  fx.obj = s.str();
  fx.rig = Json::parse(R"({
    "Root": {"parent": "",
             "head": {"strategy": "CUBE", "cube_name": "joint-root", "default_position": [0, 0, 0.1]},
             "tail": {"strategy": "CUBE", "cube_name": "joint-child", "default_position": [0, 0, 0.2]}},
    "Child": {"parent": "Root",
              "head": {"strategy": "CUBE", "cube_name": "joint-child", "default_position": [0, 0, 0.2]},
              "tail": {"strategy": "MEAN", "vertex_indices": [6, 7], "default_position": [0, 0, 0.3]}},
    "Side": {"parent": "Root",
             "head": {"strategy": "VERTEX", "vertex_index": 2, "default_position": [0.1, 0, 0]},
             "tail": {"strategy": "XYZ", "vertex_indices": [0, 5, 6], "default_position": [0.1, 0, 0]}},
    "Fallback": {"parent": "Child",
                 "head": {"default_position": [0.01, 0.02, 0.03]},
                 "tail": {"default_position": [0.01, 0.02, 0.13]}}
  })");
  fx.weights = Json::parse(R"({"weights": {
    "Root": [[0, 0.3], [1, 1], [2, 1], [3, 1], [4, 1], [5, 1], [6, 1], [7, 1], [24, 1]],
    "Child": [[0, 0.3], [4, 0.5]],
    "Side": [[5, 2.0], [1, 0.005]]
  }})");
  return fx;
}

fs::path WriteFixture(const std::string& name, const Fixture& fx) {
  fs::path dir = testing::ScratchDir("makehuman_" + name);
  std::ofstream(dir / "base.obj") << fx.obj;
  std::ofstream(dir / "rig.test.json") << fx.rig.dump(2);
  std::ofstream(dir / "weights.test.json") << fx.weights.dump(2);
  for (const auto& [file, text] : fx.extra_files) std::ofstream(dir / file) << text;
  return dir;
}

MakeHumanOptions FixtureOptions(const fs::path& dir) {
  MakeHumanOptions o;
  o.data_dir = dir.string();
  o.rig = "test";
  return o;
}

Vec3 Conv(double x, double y, double z) { return MakeHumanToZUp(Vec3(x, y, z)); }

TEST(MakeHumanFixture, LoadsAGeneratedBody) {
  for (bool reverse : {false, true}) {
    const fs::path dir = WriteFixture(reverse ? "reversed" : "plain", MakeFixture(reverse));
    const Result<MakeHumanBody> r = LoadMakeHumanBody(FixtureOptions(dir));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const BodyModel& m = r->model;
    // Only the body's 8 vertices are kept, and they stand on the floor: y = -2 dm is z = 0.
    ASSERT_EQ(m.rest_mesh.num_vertices(), 8);
    ASSERT_EQ(m.rest_mesh.num_faces(), 12);
    EXPECT_NEAR(r->floor_offset, 0.2, 1e-12);
    EXPECT_NEAR(m.rest_mesh.V.col(2).minCoeff(), 0.0, 1e-12);
    const Vec3 lift(0, 0, 0.2);
    EXPECT_LT((m.rest_mesh.V.row(6).transpose() - (Conv(1.3, 2, 0.5) + lift)).norm(), 1e-12);
    // Outward whichever way the file winds its faces: the sheared box keeps its 2x4x1 dm volume.
    EXPECT_NEAR(SignedVolume(m.rest_mesh), 0.2 * 0.4 * 0.1, 1e-12) << reverse;
    // The top quad is split along its short diagonal 5-7: some triangle has both, none has 4-6.
    bool short_diag = false, long_diag = false;
    for (int f = 0; f < m.rest_mesh.num_faces(); ++f) {
      std::set<int> t = {m.rest_mesh.F(f, 0), m.rest_mesh.F(f, 1), m.rest_mesh.F(f, 2)};
      short_diag |= t.count(5) && t.count(7);
      long_diag |= t.count(4) && t.count(6);
    }
    EXPECT_TRUE(short_diag);
    EXPECT_FALSE(long_diag);

    // Bones parents first, children in name order; every strategy evaluated.
    const Skeleton& sk = m.skeleton;
    ASSERT_EQ(sk.num_joints(), 4);
    EXPECT_EQ(sk.joint(0).name, "Root");
    EXPECT_EQ(sk.joint(1).name, "Child");
    EXPECT_EQ(sk.joint(2).name, "Fallback");
    EXPECT_EQ(sk.joint(3).name, "Side");
    EXPECT_LT((sk.RestPosition(0) - (Conv(0, -1, 0) + lift)).norm(), 1e-12);
    EXPECT_LT((sk.RestPosition(1) - (Conv(0.5, 1, 0.2) + lift)).norm(), 1e-12);
    EXPECT_LT((sk.RestPosition(2) - (Vec3(0.01, 0.02, 0.03) + lift)).norm(), 1e-12);
    EXPECT_LT((sk.RestPosition(3) - (Conv(1.3, -2, 0.5) + lift)).norm(), 1e-12);
    EXPECT_TRUE(sk.Validate().ok()) << sk.Validate().ToString();
    // Sites at the leaves' tails: Fallback (default position) and Side (XYZ of 0, 5, 6).
    ASSERT_EQ(sk.sites().size(), 2u);
    const int side_tail = sk.FindSite("Side_tail");
    ASSERT_GE(side_tail, 0);
    const Vec3 xyz(Conv(-1.3, -2, -0.5).x(), Conv(0.7, 2, -0.5).y(), Conv(1.3, 2, 0.5).z());
    EXPECT_LT((sk.SiteRestPosition(side_tail) - (xyz + lift)).norm(), 1e-12);
    EXPECT_LT((sk.SiteRestPosition(sk.FindSite("Fallback_tail")) - Vec3(0.01, 0.02, 0.33)).norm(),
              1e-12);
    EXPECT_LT((r->rig_default_positions.row(0).transpose() - Vec3(0, 0, 0.3)).norm(), 1e-12);

    // Weights renormalised; the helper vertex's weight is dropped.
    EXPECT_TRUE(m.weights.Validate(8, 4).ok());
    const Eigen::MatrixXd w = m.weights.ToDense(4);
    EXPECT_NEAR(w(0, 0), 0.5, 1e-12);
    EXPECT_NEAR(w(0, 1), 0.5, 1e-12);
    EXPECT_NEAR(w(4, 1), 1.0 / 3.0, 1e-12);
    EXPECT_NEAR(w(5, 3), 2.0 / 3.0, 1e-12);
    EXPECT_EQ(m.part_names[m.part_labels[5]], "Side");
    EXPECT_EQ(m.part_names[m.part_labels[1]], "Root");
    // Side's 0.005 on vertex 1 is below min_weight (1% of the vertex's 1.005): dropped.
    EXPECT_EQ(w(1, 0), 1.0);
    EXPECT_EQ(w(1, 3), 0.0);
  }
  // With min_weight 0 it stays.
  MakeHumanOptions o = FixtureOptions(WriteFixture("all_weights", MakeFixture()));
  o.min_weight = 0;
  const Result<MakeHumanBody> r = LoadMakeHumanBody(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_NEAR(r->model.weights.ToDense(4)(1, 3), 0.005 / 1.005, 1e-12);
}

TEST(MakeHumanFixture, AppliesTargetsWithWeights) {
  Fixture fx = MakeFixture();
  fx.extra_files["bulge.target"] = "# a comment\n6 0.5 0 0\n\n25 1 1 1\n";
  const fs::path dir = WriteFixture("target", fx);
  MakeHumanOptions o = FixtureOptions(dir);
  o.targets = {{"bulge.target", 0.5}, {(dir / "bulge.target").string(), 0.5}};
  const Result<MakeHumanBody> r = LoadMakeHumanBody(o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->applied_targets, (std::vector<std::string>{"bulge", "bulge"}));
  // Twice half of +0.5 dm along x: vertex 6 moves 5 cm towards +X.
  EXPECT_LT(
      (r->model.rest_mesh.V.row(6).transpose() - (Conv(1.8, 2, 0.5) + Vec3(0, 0, 0.2))).norm(),
      1e-12);
}

// The error's message must name the file and say what is wrong.
void ExpectError(const MakeHumanOptions& o, StatusCode code,
                 const std::vector<std::string>& fragments) {
  const Result<MakeHumanBody> r = LoadMakeHumanBody(o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), code) << r.status().ToString();
  for (const std::string& f : fragments) {
    EXPECT_NE(r.status().message().find(f), std::string::npos)
        << "'" << f << "' not in: " << r.status().ToString();
  }
}

TEST(MakeHumanFixture, ErrorsNameTheFileAndTheFault) {
  {
    const fs::path dir = testing::ScratchDir("makehuman_empty");
    ExpectError(FixtureOptions(dir), StatusCode::kNotFound, {"base.obj", "cannot open"});
  }
  {
    Fixture fx = MakeFixture();
    const fs::path dir = WriteFixture("no_weights", fx);
    fs::remove(dir / "weights.test.json");
    ExpectError(FixtureOptions(dir), StatusCode::kNotFound, {"weights.test.json"});
  }
  {
    const fs::path dir = WriteFixture("bad_json", MakeFixture());
    std::ofstream(dir / "rig.test.json") << "{\"Root\": {";
    ExpectError(FixtureOptions(dir), StatusCode::kInvalidArgument,
                {"rig.test.json", "not valid JSON"});
  }
  {
    Fixture fx = MakeFixture();
    fx.weights["weights"]["Child"].push_back({27, 0.5});  // base.obj has 27 vertices: 0..26
    ExpectError(FixtureOptions(WriteFixture("weight_index", fx)), StatusCode::kOutOfRange,
                {"weights.test.json", "bone 'Child'", "vertex index 27", "out of range"});
  }
  {
    Fixture fx = MakeFixture();
    fx.weights["weights"]["Ghost"] = Json::array({Json::array({0, 1.0})});
    ExpectError(FixtureOptions(WriteFixture("weight_bone", fx)), StatusCode::kInvalidArgument,
                {"weights.test.json", "'Ghost'", "not a bone"});
  }
  {
    Fixture fx = MakeFixture();
    fx.rig["Side"]["parent"] = "Nope";
    ExpectError(FixtureOptions(WriteFixture("parent", fx)), StatusCode::kInvalidArgument,
                {"rig.test.json", "bone 'Side'", "unknown parent bone 'Nope'"});
  }
  {
    Fixture fx = MakeFixture();
    fx.rig["Child"]["parent"] = "Fallback";  // Child <-> Fallback: a cycle
    ExpectError(FixtureOptions(WriteFixture("cycle", fx)), StatusCode::kInvalidArgument,
                {"rig.test.json", "cycle"});
  }
  {
    Fixture fx = MakeFixture();
    fx.rig["Child"]["head"]["cube_name"] = "joint-missing";
    ExpectError(FixtureOptions(WriteFixture("cube", fx)), StatusCode::kNotFound,
                {"rig.test.json", "bone 'Child'", "joint-missing"});
  }
  {
    Fixture fx = MakeFixture();
    fx.rig["Side"]["head"]["vertex_index"] = 99;
    ExpectError(FixtureOptions(WriteFixture("rig_index", fx)), StatusCode::kOutOfRange,
                {"rig.test.json", "bone 'Side'", "99", "out of range"});
  }
  {
    Fixture fx = MakeFixture();
    fx.rig["Side"]["head"]["strategy"] = "GUESS";
    ExpectError(FixtureOptions(WriteFixture("strategy", fx)), StatusCode::kInvalidArgument,
                {"rig.test.json", "unknown strategy 'GUESS'"});
  }
  {
    Fixture fx = MakeFixture();
    fx.weights["weights"]["Root"] = Json::array({Json::array({0, 1.0})});
    fx.weights["weights"].erase("Side");
    ExpectError(FixtureOptions(WriteFixture("unweighted", fx)), StatusCode::kInvalidArgument,
                {"weights.test.json", "vertex 1", "no weight"});
  }
  {
    Fixture fx = MakeFixture();
    fx.obj += "f 1 2 99\n";
    ExpectError(FixtureOptions(WriteFixture("obj_index", fx)), StatusCode::kOutOfRange,
                {"base.obj", "line", "vertex 99", "out of range"});
  }
  {
    Fixture fx = MakeFixture();
    fx.obj += "v 1 2 zebra\n";
    ExpectError(FixtureOptions(WriteFixture("obj_number", fx)), StatusCode::kInvalidArgument,
                {"base.obj", "line"});
  }
  {
    Fixture fx = MakeFixture();
    fx.extra_files["bad.target"] = "6 0.5 0 0\n27 0 0 0\n";
    MakeHumanOptions o = FixtureOptions(WriteFixture("target_index", fx));
    o.targets = {{"bad.target", 1.0}};
    ExpectError(o, StatusCode::kOutOfRange, {"bad.target", "line 2", "27", "out of range"});
    o.targets = {{"absent.target", 1.0}};
    ExpectError(o, StatusCode::kNotFound, {"absent.target"});
  }
}

TEST(MakeHumanOptions, ValidateNamesTheField) {
  MakeHumanOptions o;
  EXPECT_NE(o.Validate().message().find("data_dir"), std::string::npos);
  o.data_dir = "/nowhere";
  EXPECT_TRUE(o.Validate().ok());
  o.targets = {{"a.target", 3.0}};
  EXPECT_NE(o.Validate().message().find("a.target"), std::string::npos);
  o.targets = {{"a.target", std::nan("")}};
  EXPECT_FALSE(o.Validate().ok());
  o.targets = {{"", 1.0}};
  EXPECT_NE(o.Validate().message().find("file is empty"), std::string::npos);
  o.targets.clear();
  o.min_weight = 0.5;
  EXPECT_NE(o.Validate().message().find("min_weight"), std::string::npos);
  o.min_weight = 0.01;
  o.rig.clear();
  EXPECT_NE(o.Validate().message().find("rig"), std::string::npos);
}

}  // namespace
}  // namespace mocap
