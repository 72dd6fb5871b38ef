#include "model/mesh_io.h"

#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <random>
#include <utility>

#include "tests/support/test_data.h"

namespace mocap {
namespace {

namespace fs = std::filesystem;

// A closed octahedron with irrational-looking coordinates, so that precision loss shows.
TriMesh Octahedron() {
  TriMesh m;
  m.V.resize(6, 3);
  m.V << 0.123456789012345, 0.0, 0.0,  //
      -0.987654321098765, 0.0, 0.0,    //
      0.0, 1.23456789012345, 0.0,      //
      0.0, -0.3141592653589793, 0.0,   //
      0.0, 0.0, 2.718281828459045,     //
      0.0, 0.0, -1.4142135623730951;
  m.F.resize(8, 3);
  m.F << 0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4,  //
      2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5;
  return m;
}

// True if two faces list the same vertices in the same cyclic order.
bool SameCycle(const Eigen::RowVector3i& a, const Eigen::RowVector3i& b) {
  for (int s = 0; s < 3; ++s) {
    if (a[0] == b[s] && a[1] == b[(s + 1) % 3] && a[2] == b[(s + 2) % 3]) return true;
  }
  return false;
}

void ExpectSameMesh(const TriMesh& expected, const TriMesh& got, double tol,
                    const std::string& what) {
  ASSERT_EQ(got.num_vertices(), expected.num_vertices()) << what;
  ASSERT_EQ(got.num_faces(), expected.num_faces()) << what;
  EXPECT_LE((got.V - expected.V).cwiseAbs().maxCoeff(), tol) << what;
  for (int f = 0; f < expected.num_faces(); ++f) {
    EXPECT_TRUE(SameCycle(expected.F.row(f), got.F.row(f))) << what << ": face " << f;
  }
}

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

TEST(MeshIo, ObjRoundTripKeepsCountsPositionsAndFaces) {
  const fs::path dir = testing::ScratchDir("mesh_io_obj");
  const TriMesh m = Octahedron();
  ASSERT_TRUE(WriteMesh(m, dir / "oct.obj").ok());
  const Result<TriMesh> r = ReadMesh(dir / "oct.obj");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  // OpenMesh's writers store single-precision floats: the round trip is exact to float
  // rounding, |x| * 2^-24 <= 2.72 * 6e-8 = 1.6e-7.
  ExpectSameMesh(m, *r, 2e-7, "obj");
}

TEST(MeshIo, PlyRoundTripAsciiAndBinary) {
  const fs::path dir = testing::ScratchDir("mesh_io_ply");
  const TriMesh m = Octahedron();
  for (bool binary : {false, true}) {
    MeshWriteOptions opt;
    opt.binary = binary;
    const fs::path path = dir / (binary ? "oct_bin.ply" : "oct_ascii.ply");
    ASSERT_TRUE(WriteMesh(m, path, opt).ok()) << path;
    std::ifstream in(path, std::ios::binary);
    std::string magic, format_line;
    std::getline(in, magic);
    std::getline(in, format_line);
    EXPECT_EQ(format_line.rfind(binary ? "format binary_little_endian" : "format ascii", 0), 0u)
        << format_line;
    const Result<TriMesh> r = ReadMesh(path);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    // Binary PLY stores 32-bit floats, ASCII the 9 digits of the same floats: relative rounding
    // 2^-24, so |x| <= 2.72 gives <= 1.6e-7.
    ExpectSameMesh(m, *r, 2e-7, path.string());
  }
}

TEST(MeshIo, OffRoundTrip) {
  const fs::path dir = testing::ScratchDir("mesh_io_off");
  const TriMesh m = Octahedron();
  ASSERT_TRUE(WriteMesh(m, dir / "oct.off").ok());
  const Result<TriMesh> r = ReadMesh(dir / "oct.off");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  // Float rounding as above.
  ExpectSameMesh(m, *r, 2e-7, "off");
}

TEST(MeshIo, WritesNormalsAndColoursToPly) {
  const fs::path dir = testing::ScratchDir("mesh_io_attributes");
  const TriMesh m = Octahedron();
  MeshWriteOptions opt;
  opt.binary = false;
  opt.vertex_normals = VertexNormals(m);
  opt.vertex_colors = Rgb8::Constant(m.num_vertices(), 3, 200);
  ASSERT_TRUE(WriteMesh(m, dir / "oct.ply", opt).ok());
  std::ifstream in(dir / "oct.ply");
  std::string header, line;
  while (std::getline(in, line) && line != "end_header") header += line + "\n";
  EXPECT_NE(header.find("property float nx"), std::string::npos) << header;
  EXPECT_NE(header.find("property uchar red"), std::string::npos) << header;
  const Result<TriMesh> r = ReadMesh(dir / "oct.ply");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ExpectSameMesh(m, *r, 2e-7, "ply with attributes");
  // OBJ has no vertex colours.
  EXPECT_EQ(WriteMesh(m, dir / "oct.obj", opt).code(), StatusCode::kInvalidArgument);
  opt.vertex_normals.resize(2, 3);
  EXPECT_FALSE(WriteMesh(m, dir / "oct2.ply", opt).ok());
}

TEST(MeshIo, PolygonsAreTriangulatedOnRead) {
  const fs::path dir = testing::ScratchDir("mesh_io_quads");
  // A unit cube of six quads.
  WriteText(dir / "cube.obj",
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
            "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n");
  const Result<TriMesh> r = ReadMesh(dir / "cube.obj");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->num_vertices(), 8);
  EXPECT_EQ(r->num_faces(), 12);
  // Outward quads give outward triangles: the enclosed volume is +1.
  EXPECT_NEAR(SignedVolume(*r), 1.0, 1e-6);
}

TEST(MeshIo, ErrorsNameTheFile) {
  const fs::path dir = testing::ScratchDir("mesh_io_errors");
  const Result<TriMesh> missing = ReadMesh(dir / "missing.ply");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("missing.ply"), std::string::npos);

  WriteText(dir / "mesh.stl", "solid x\nendsolid x\n");
  const Result<TriMesh> unknown = ReadMesh(dir / "mesh.stl");
  EXPECT_EQ(unknown.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(unknown.status().message().find("mesh.stl"), std::string::npos);
  EXPECT_FALSE(WriteMesh(Octahedron(), dir / "mesh.stl").ok());

  WriteText(dir / "empty.obj", "");
  const Result<TriMesh> empty = ReadMesh(dir / "empty.obj");
  EXPECT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("empty.obj"), std::string::npos);

  WriteText(dir / "points.obj", "# only vertices\nv 0 0 0\nv 1 0 0\nv 0 1 0\n");
  const Result<TriMesh> points = ReadMesh(dir / "points.obj");
  EXPECT_FALSE(points.ok());
  EXPECT_NE(points.status().message().find("no faces"), std::string::npos)
      << points.status().ToString();

  WriteText(dir / "garbage.ply", "ply\nformat ascii 1.0\nelement vertex 3\nthis is not a header\n");
  const Result<TriMesh> garbage = ReadMesh(dir / "garbage.ply");
  EXPECT_FALSE(garbage.ok());
  EXPECT_NE(garbage.status().message().find("garbage.ply"), std::string::npos);

  EXPECT_FALSE(ReadMesh(dir).ok()) << "a directory is not a mesh file";
  EXPECT_FALSE(WriteMesh(Octahedron(), dir / "no_such_dir" / "x.ply").ok());
}

// Truncated and malformed files give errors (and return: OpenMesh's PLY reader alone would loop
// on a header without end_header).
TEST(MeshIo, TruncatedFilesFail) {
  const fs::path dir = testing::ScratchDir("mesh_io_truncated");
  const TriMesh m = Octahedron();
  ASSERT_TRUE(WriteMesh(m, dir / "whole.ply").ok());
  std::ifstream in(dir / "whole.ply", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t header_end = bytes.find("end_header\n") + 11;
  ASSERT_GT(bytes.size(), header_end + 20);
  for (const size_t cut : {size_t{20}, header_end - 3, header_end + 10, bytes.size() - 5}) {
    const fs::path path = dir / ("cut_" + std::to_string(cut) + ".ply");
    WriteText(path, bytes.substr(0, cut));
    const Result<TriMesh> r = ReadMesh(path);
    EXPECT_FALSE(r.ok()) << "cut at " << cut << " of " << bytes.size();
    if (!r.ok()) {
      EXPECT_NE(r.status().message().find(path.filename().string()), std::string::npos);
    }
  }
  WriteText(dir / "cut.off", "OFF\n6 8 0\n0 0 0\n1 0 0\n");
  EXPECT_FALSE(ReadMesh(dir / "cut.off").ok());
  WriteText(dir / "cut_ascii.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n0 0 0\n1 0 0\n");
  EXPECT_FALSE(ReadMesh(dir / "cut_ascii.ply").ok());
}

TEST(MeshIo, NonManifoldFacesAreReported) {
  const fs::path dir = testing::ScratchDir("mesh_io_nonmanifold");
  // Three triangles on one edge (0, 1): a "complex edge" the half-edge reader cannot hold.
  WriteText(dir / "fin.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\n"
            "f 1 2 3\nf 2 1 4\nf 1 2 5\n");
  const Result<TriMesh> r = ReadMesh(dir / "fin.obj");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("fin.obj"), std::string::npos);
  EXPECT_NE(r.status().message().find("1 of 3 faces"), std::string::npos) << r.status().ToString();

  // A face that repeats a vertex.
  WriteText(dir / "repeat.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 2\n");
  EXPECT_FALSE(ReadMesh(dir / "repeat.obj").ok());

  // The same fin cannot be written either.
  TriMesh fin;
  fin.V.resize(5, 3);
  fin.V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1;
  fin.F.resize(3, 3);
  fin.F << 0, 1, 2, 1, 0, 3, 0, 1, 4;
  const Status w = WriteMesh(fin, dir / "fin.ply");
  EXPECT_EQ(w.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(w.message().find("face 2"), std::string::npos) << w.ToString();
}

TEST(ReadObjGroup, ReadsOneGroupAndMapsVertices) {
  const fs::path dir = testing::ScratchDir("mesh_io_group");
  // Two groups; group "b" uses vertices 3..6 (1-based) and a relative index.
  WriteText(dir / "two.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 6 5 5\nv 5 6 5\nv 6 6 5\n"
            "g a\nf 1 2 3\n"
            "g b shared\nf 4/1 5/2 7/3 6/4\nf -4 -3 -2\n"
            "g a\nf 3 2 1\n");
  std::vector<int> original;
  const Result<TriMesh> b = ReadObjGroup(dir / "two.obj", "b", &original);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->num_vertices(), 4);
  EXPECT_EQ(b->num_faces(), 3);  // a quad (two triangles) and a triangle
  EXPECT_EQ(original, (std::vector<int>{3, 4, 5, 6}));
  EXPECT_DOUBLE_EQ(b->V(0, 0), 5.0);
  EXPECT_DOUBLE_EQ(b->V(3, 1), 6.0);
  // The relative face -4 -3 -2 is vertices 4 5 6 (1-based) = 3 4 5 (0-based) = kept 0 1 2.
  EXPECT_EQ(b->F.row(2), Eigen::RowVector3i(0, 1, 2));
  // A face belongs to every group named on its g line.
  const Result<TriMesh> shared = ReadObjGroup(dir / "two.obj", "shared");
  ASSERT_TRUE(shared.ok());
  EXPECT_EQ(shared->num_faces(), 3);
  // Group a comes back after b: both of its faces.
  const Result<TriMesh> a = ReadObjGroup(dir / "two.obj", "a");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->num_faces(), 2);
  EXPECT_EQ(a->num_vertices(), 3);

  const Result<TriMesh> none = ReadObjGroup(dir / "two.obj", "body");
  EXPECT_EQ(none.status().code(), StatusCode::kNotFound);
  EXPECT_NE(none.status().message().find("groups: a, b, shared"), std::string::npos)
      << none.status().ToString();

  WriteText(dir / "bad.obj", "v 0 0 0\nv 1 0 0\ng x\nf 1 2 9\n");
  const Result<TriMesh> bad = ReadObjGroup(dir / "bad.obj", "x");
  EXPECT_EQ(bad.status().code(), StatusCode::kDataLoss);
  WriteText(dir / "bad2.obj", "v 0 0 0\nv 1 0 0\ng x\nf 1 2 z\n");
  const Result<TriMesh> bad2 = ReadObjGroup(dir / "bad2.obj", "x");
  EXPECT_NE(bad2.status().message().find("bad2.obj:4"), std::string::npos)
      << bad2.status().ToString();
}

TEST(ReadObjGroup, MakeHumanBodyGroupIsClosed) {
  MOCAP_REQUIRE_SHARED_FILE(path, "makehuman/base.obj");
  std::vector<int> original;
  const Result<TriMesh> r = ReadObjGroup(path, "body", &original);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const TriMesh& m = *r;
  EXPECT_EQ(m.num_vertices(), 13380);
  EXPECT_EQ(m.num_faces(), 2 * 13378);  // 13,378 quads
  ASSERT_EQ(static_cast<int>(original.size()), m.num_vertices());
  for (size_t i = 1; i < original.size(); ++i) ASSERT_LT(original[i - 1], original[i]);
  EXPECT_LT(original.back(), 19158);
  // First vertex of the file: v -0.3492 7.3299 1.4076 (decimetres), used by the body group.
  EXPECT_EQ(original.front(), 0);
  EXPECT_DOUBLE_EQ(m.V(0, 0), -0.3492);
  EXPECT_DOUBLE_EQ(m.V(0, 1), 7.3299);

  // Closed: every undirected edge is shared by exactly two faces, and consistently oriented:
  // every directed edge appears once.
  std::map<std::pair<int, int>, int> undirected, directed;
  for (int f = 0; f < m.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int a = m.F(f, k), b = m.F(f, (k + 1) % 3);
      ++undirected[{std::min(a, b), std::max(a, b)}];
      ++directed[{a, b}];
    }
  }
  int bad_edges = 0;
  for (const auto& [edge, count] : undirected) bad_edges += count != 2;
  EXPECT_EQ(bad_edges, 0);
  int repeated = 0;
  for (const auto& [edge, count] : directed) repeated += count != 1;
  EXPECT_EQ(repeated, 0);
  // Euler characteristic of a sphere: V - E + F = 2.
  EXPECT_EQ(m.num_vertices() - static_cast<int>(undirected.size()) + m.num_faces(), 2);
  // 1.666 m tall in decimetres, Y up.
  const double height = m.V.col(1).maxCoeff() - m.V.col(1).minCoeff();
  EXPECT_NEAR(height, 16.66, 0.2);

  // The same surface through OpenMesh: write it and read it back.
  const fs::path dir = testing::ScratchDir("mesh_io_makehuman");
  ASSERT_TRUE(WriteMesh(m, dir / "body.ply").ok());
  const Result<TriMesh> back = ReadMesh(dir / "body.ply");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  // Float storage of coordinates up to ~17 dm: 17 * 2^-24 = 1e-6.
  ExpectSameMesh(m, *back, 1.1e-6, "makehuman body via binary ply");
}

}  // namespace
}  // namespace mocap
