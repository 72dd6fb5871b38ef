#include "recon/hull/visual_hull.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>

#include "model/iso_surface.h"
#include "model/mesh_cgal.h"

namespace mocap {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One view's camera and the distance transforms of its mask.
struct View {
  const Camera* camera = nullptr;
  // The distance transforms are computed only over `roi`, the foreground's bounding box grown
  // by kRoiMargin pixels (clipped to the image): inside it they are exact (all foreground lies in
  // it, and a ring of background surrounds the foreground wherever the image continues).
  // Outside it every pixel is background and the distance to the foreground's bounding box
  // (pixel centres) stands in for the distance to the foreground, a lower bound.
  static constexpr int kRoiMargin = 32;
  int width = 0, height = 0;
  cv::Rect roi;                                             // empty when the mask has no foreground
  double box_x0 = 0, box_y0 = 0, box_x1 = -1, box_y1 = -1;  // foreground's pixel-centre box
  cv::Mat fg;                                               // CV_8UC1 over roi, 1 = foreground
  cv::Mat dist_bg;            // CV_32F over roi, distance to the nearest background pixel centre
  cv::Mat dist_fg_or_border;  // CV_32F over roi, min(distance to foreground, to image border)
  // CV_32F over roi, signed distance to the silhouette's edge (pixels, positive on background):
  // the edge lies half a pixel short of the nearest pixel centre of the other kind.
  cv::Mat signed_dist;

  bool InRoi(int x, int y) const {
    return x >= roi.x && y >= roi.y && x < roi.x + roi.width && y < roi.y + roi.height;
  }
  double BoxDistance(int x, int y) const {
    if (roi.empty()) return 1e9;
    return std::hypot(std::max({box_x0 - x, x - box_x1, 0.0}),
                      std::max({box_y0 - y, y - box_y1, 0.0}));
  }
  double BorderDistance(int x, int y) const {
    return std::min(std::min(x + 0.5, width - 0.5 - x), std::min(y + 0.5, height - 0.5 - y));
  }
  bool Foreground(int x, int y) const {
    return InRoi(x, y) && fg.at<uint8_t>(y - roi.y, x - roi.x) != 0;
  }
  // Distance (pixels) to the nearest foreground pixel centre or the image's border (lower bound).
  double DistFgOrBorder(int x, int y) const {
    if (InRoi(x, y)) return dist_fg_or_border.at<float>(y - roi.y, x - roi.x);
    return std::min(BoxDistance(x, y), BorderDistance(x, y));
  }
  double DistBg(int x, int y) const {
    return InRoi(x, y) ? dist_bg.at<float>(y - roi.y, x - roi.x) : 0.0;
  }
  double SignedDist(int x, int y) const {
    return InRoi(x, y) ? signed_dist.at<float>(y - roi.y, x - roi.x) : BoxDistance(x, y) - 0.5;
  }
  double focal = 1;      // mean focal length (pixels)
  bool pinhole = true;   // no distortion: projection by K alone (the fast path)
  double max_focal = 1;  // max(fx, fy) + |skew|, bounds the norm of K's upper 2 x 2 block

  // Pixel of a world point and its camera-frame depth; false when not in front of the camera.
  bool Project(const Vec3& p, Eigen::Vector2d* px, double* depth) const {
    const Vec3 pc = camera->CamFromWorld(p);
    *depth = pc.z();
    if (pc.z() <= Camera::kMinDepth) return false;
    if (!pinhole) return camera->Project(p, px);
    const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
    const Mat3& K = camera->K;
    *px = Eigen::Vector2d(K(0, 0) * x + K(0, 1) * y + K(0, 2), K(1, 1) * y + K(1, 2));
    return true;
  }
  bool InImage(const Eigen::Vector2d& px) const {
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() < camera->width - 0.5 &&
           px.y() < camera->height - 0.5;
  }
};

Status CheckInputs(const std::vector<Camera>& cameras, const std::vector<cv::Mat>& masks) {
  if (cameras.empty()) return InvalidArgument("visual hull: no cameras");
  if (masks.size() != cameras.size()) {
    return InvalidArgument("visual hull: " + std::to_string(masks.size()) + " masks for " +
                           std::to_string(cameras.size()) + " cameras");
  }
  for (size_t c = 0; c < cameras.size(); ++c) {
    const Camera& cam = cameras[c];
    MOCAP_RETURN_IF_ERROR(cam.Validate());
    const cv::Mat& m = masks[c];
    const std::string who = "visual hull: mask of camera " + cam.name;
    if (m.empty()) return InvalidArgument(who + " is empty");
    if (m.type() != CV_8UC1) return InvalidArgument(who + " is not CV_8UC1");
    if (m.cols != cam.width || m.rows != cam.height) {
      return InvalidArgument(who + " is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                             ", the camera's image is " + std::to_string(cam.width) + "x" +
                             std::to_string(cam.height));
    }
  }
  return Status::Ok();
}

Result<std::vector<View>> MakeViews(const std::vector<Camera>& cameras,
                                    const std::vector<cv::Mat>& masks) {
  const int n = static_cast<int>(cameras.size());
  std::vector<View> views(n);
  std::vector<std::string> errors(n);
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < n; ++c) {
    View& v = views[c];
    v.camera = &cameras[c];
    v.focal = 0.5 * (cameras[c].K(0, 0) + cameras[c].K(1, 1));
    v.pinhole = (cameras[c].dist.array() == 0.0).all();
    v.max_focal = std::max(cameras[c].K(0, 0), cameras[c].K(1, 1)) + std::abs(cameras[c].K(0, 1));
    try {
      v.width = cameras[c].width;
      v.height = cameras[c].height;
      const cv::Mat fg_full = masks[c] > 0;  // 255 on foreground
      const cv::Rect box = cv::boundingRect(fg_full);
      if (box.width > 0 && box.height > 0) {
        v.box_x0 = box.x;
        v.box_y0 = box.y;
        v.box_x1 = box.x + box.width - 1;
        v.box_y1 = box.y + box.height - 1;
        const int m = View::kRoiMargin;
        v.roi = cv::Rect(box.x - m, box.y - m, box.width + 2 * m, box.height + 2 * m) &
                cv::Rect(0, 0, v.width, v.height);
        const cv::Mat fg = fg_full(v.roi).clone();
        const cv::Mat bg = fg == 0;
        v.fg = fg / 255;
        // distanceTransform measures, for every nonzero pixel, the distance to the nearest zero.
        cv::Mat dist_fg;
        cv::distanceTransform(bg, dist_fg, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
        cv::distanceTransform(fg, v.dist_bg, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
        v.dist_fg_or_border.create(v.roi.size(), CV_32F);
        v.signed_dist.create(v.roi.size(), CV_32F);
        for (int y = 0; y < v.roi.height; ++y) {
          const uint8_t* f = v.fg.ptr<uint8_t>(y);
          const float* dfg = dist_fg.ptr<float>(y);
          const float* dbg = v.dist_bg.ptr<float>(y);
          float* dfb = v.dist_fg_or_border.ptr<float>(y);
          float* sd = v.signed_dist.ptr<float>(y);
          for (int x = 0; x < v.roi.width; ++x) {
            dfb[x] =
                std::min(dfg[x], static_cast<float>(v.BorderDistance(x + v.roi.x, y + v.roi.y)));
            sd[x] = f[x] ? 0.5f - dbg[x] : dfg[x] - 0.5f;
          }
        }
      }
    } catch (const cv::Exception& e) {
      errors[c] = "visual hull: distance transform of camera " + cameras[c].name + ": " + e.what();
    }
  }
  for (const std::string& e : errors) {
    if (!e.empty()) return Internal(e);
  }
  return views;
}

// The nearest pixel of a projected point, if the point is in the image.
inline bool NearestPixel(const Camera& cam, const Eigen::Vector2d& px, int* x, int* y) {
  if (!cam.InImage(px)) return false;
  *x = std::min(cam.width - 1, std::max(0, static_cast<int>(std::lround(px.x()))));
  *y = std::min(cam.height - 1, std::max(0, static_cast<int>(std::lround(px.y()))));
  return true;
}

// The signed distance (pixels) at a projected point inside the image, bilinear between the
// four nearest pixel centres (clamped at the image's border).
inline double SignedDistanceAt(const View& v, const Eigen::Vector2d& px) {
  const int w = v.width, h = v.height;
  const double x = std::min(std::max(px.x(), 0.0), w - 1.0);
  const double y = std::min(std::max(px.y(), 0.0), h - 1.0);
  const int x0 = std::max(0, std::min(static_cast<int>(x), w - 2));
  const int y0 = std::max(0, std::min(static_cast<int>(y), h - 2));
  const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
  const double ax = x - x0, ay = y - y0;
  if (v.InRoi(x0, y0) && v.InRoi(x1, y1)) {  // the common case: one lookup of the rows
    const float* r0 = v.signed_dist.ptr<float>(y0 - v.roi.y);
    const float* r1 = v.signed_dist.ptr<float>(y1 - v.roi.y);
    const int c0 = x0 - v.roi.x, c1 = x1 - v.roi.x;
    return (1 - ay) * ((1 - ax) * r0[c0] + ax * r0[c1]) + ay * ((1 - ax) * r1[c0] + ax * r1[c1]);
  }
  return (1 - ay) * ((1 - ax) * v.SignedDist(x0, y0) + ax * v.SignedDist(x1, y0)) +
         ay * ((1 - ax) * v.SignedDist(x0, y1) + ax * v.SignedDist(x1, y1));
}

// The silhouette field (metres, negative inside) at a point; see the header. `inside_value`
// (minus the lattice spacing) stands for points that too few views see to be carved, and its
// negation for points seen by fewer than min_views views.
double FieldAt(const std::vector<View>& views, int tolerance, int min_views, double inside_value,
               const Vec3& p) {
  double sd[64];
  double* values = sd;
  std::vector<double> heap;
  if (views.size() > 64) {
    heap.resize(views.size());
    values = heap.data();
  }
  int seen = 0;
  for (const View& v : views) {
    Eigen::Vector2d px;
    double depth;
    if (!v.Project(p, &px, &depth) || !v.InImage(px)) continue;
    values[seen++] = SignedDistanceAt(v, px) * depth / v.focal;
  }
  if (seen < min_views) return -inside_value;
  if (seen <= tolerance) return inside_value;
  if (tolerance == 0) return *std::max_element(values, values + seen);  // the strict hull
  std::nth_element(values, values + tolerance, values + seen, std::greater<double>());
  return values[tolerance];
}

// Whether a lattice point is occupied: at least min_views views see it and at most `tolerance`
// of them put it on background (the sign of the field above, without its conversion to metres).
bool OccupiedAt(const std::vector<View>& views, int tolerance, int min_views, const Vec3& p) {
  int carving = 0, seen = 0;
  for (const View& v : views) {
    Eigen::Vector2d px;
    double depth;
    if (!v.Project(p, &px, &depth) || !v.InImage(px)) continue;
    ++seen;
    if (SignedDistanceAt(v, px) >= 0 && ++carving > tolerance) return false;
  }
  return seen >= min_views;
}

// What one view says about every lattice point in a sphere.
enum class Verdict {
  kOutside,  // all seen and on background: carved
  kInside,   // all seen and on foreground
  kUnseen,   // none seen
  kKept,     // none carved (each on foreground or unseen), whether seen is not known
  kUnknown,  // neither
};

// Classifies a sphere (centre, radius in metres) against one view's silhouette cone and image.
Verdict ClassifySphere(const View& v, const Vec3& centre, double radius) {
  const Camera& cam = *v.camera;
  Eigen::Vector2d px;
  double z;
  // Wholly behind the camera's plane: no point of it projects.
  if (cam.CamFromWorld(centre).z() + radius <= Camera::kMinDepth) return Verdict::kUnseen;
  // Too close to (or behind) the camera's plane for the footprint bound below.
  if (!v.Project(centre, &px, &z) || z - radius <= 0.25 * z) return Verdict::kUnknown;
  // The footprint's radius: a bound on the projection Jacobian's largest singular value at the
  // centre times the radius, grown by (z / (z - r))^2 for the change of 1/z (and of the off-axis
  // slope) across the sphere and 5% for the change of the distortion; plus 2.5 pixels because the
  // transforms are read at the centre's nearest pixel (0.71 px away at most) while a point's signed
  // distance interpolates its four nearest pixel centres (1.42 px from it at most).
  double sigma;
  if (v.pinhole) {
    // J = K2 [1/z 0 -x/z^2; 0 1/z -y/z^2] R: |K2| <= max_focal, |[I -q]| = sqrt(1 + |q|^2).
    const Vec3 pc = cam.CamFromWorld(centre);
    sigma = v.max_focal / z * std::sqrt(1.0 + (pc.x() * pc.x() + pc.y() * pc.y()) / (z * z));
  } else {
    const Eigen::Matrix<double, 2, 3> J = cam.ProjectionJacobian(centre);
    const Eigen::Matrix2d JJt = J * J.transpose();
    const double tr = JJt.trace(), det = JJt.determinant();
    sigma = std::sqrt(0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det)));
  }
  const double grow = z / (z - radius);
  const double r_px = sigma * radius * grow * grow * 1.05 + 2.5;
  int x, y;
  if (!NearestPixel(cam, px, &x, &y)) {
    // Centre outside the image: unseen entirely when the footprint stays out of it.
    const double dx = std::max({-0.5 - px.x(), px.x() - (cam.width - 0.5), 0.0});
    const double dy = std::max({-0.5 - px.y(), px.y() - (cam.height - 0.5), 0.0});
    return std::hypot(dx, dy) > r_px ? Verdict::kUnseen : Verdict::kUnknown;
  }
  if (v.DistFgOrBorder(x, y) > r_px) return Verdict::kOutside;
  if (v.DistBg(x, y) > r_px) {
    return v.BorderDistance(x, y) > r_px ? Verdict::kInside : Verdict::kKept;
  }
  return Verdict::kUnknown;
}

struct Lattice {
  Vec3 min = Vec3::Zero();
  double spacing = 1;
  std::array<int, 3> dims = {0, 0, 0};
  Vec3 Point(int i, int j, int k) const { return min + spacing * Vec3(i + 0.5, j + 0.5, k + 0.5); }
};

Result<Lattice> MakeLattice(const std::vector<Camera>& cameras, const VisualHullOptions& o) {
  Lattice l;
  Eigen::AlignedBox3d box = o.working_volume;
  if (box.isEmpty()) {
    if (o.min_views > 0) {
      MOCAP_ASSIGN_OR_RETURN(box, SharedFieldOfView(cameras, o.min_views));
    } else {
      MOCAP_ASSIGN_OR_RETURN(box, CommonFieldOfView(cameras));
    }
  }
  l.min = box.min();
  l.spacing = o.voxel_size;
  for (int a = 0; a < 3; ++a) {
    const double n = std::ceil(box.sizes()[a] / o.voxel_size - 1e-9);
    if (!(n >= 1) || n > (1 << 20)) {
      return InvalidArgument("visual hull: working_volume has " + std::to_string(n) +
                             " cells along axis " + std::to_string(a));
    }
    l.dims[a] = static_cast<int>(n);
  }
  const double total = static_cast<double>(l.dims[0]) * l.dims[1] * l.dims[2];
  if (total > 4e9) {
    return InvalidArgument("visual hull: working_volume / voxel_size gives " +
                           std::to_string(total) + " cells (more than 4e9)");
  }
  return l;
}

// What carving one coarsest block produced.
struct BlockOutput {
  struct Cube {
    std::array<int, 3> lo;  // first lattice point
    int size;               // lattice points per side
  };
  struct Sample {
    std::array<int, 3> ijk;
    double value;
  };
  std::vector<Cube> inside;     // blocks whose every lattice point is occupied
  std::vector<Sample> samples;  // lattice points evaluated one by one
  std::vector<int64_t> tested;  // per level
};

class Carver {
 public:
  Carver(const std::vector<View>& views, const Lattice& lattice, int tolerance, int min_views)
      : views_(views), l_(lattice), tolerance_(tolerance), min_views_(min_views) {}

  double inside_value() const { return -l_.spacing; }

  // Carves the cube of `size` lattice points per side whose first point is `lo`, at `level`.
  void Carve(const std::array<int, 3>& lo, int size, int level, BlockOutput* out) const {
    if (size == 1) {
      ++out->tested[level];
      out->samples.push_back({lo, FieldAt(views_, tolerance_, min_views_, inside_value(),
                                          l_.Point(lo[0], lo[1], lo[2]))});
      return;
    }
    ++out->tested[level];
    const Vec3 centre =
        l_.min + l_.spacing * Vec3(lo[0] + 0.5 * size, lo[1] + 0.5 * size, lo[2] + 0.5 * size);
    // The sphere through the outermost lattice points is enough: only they are tested.
    const double radius = 0.5 * std::sqrt(3.0) * l_.spacing * (size - 1);
    // may_carve: views that carve some point (certainly or not); seen: views that certainly see
    // every point; unseen: views that certainly see none.
    const int n = static_cast<int>(views_.size());
    int outside = 0, may_carve = 0, seen = 0, unseen = 0;
    for (const View& v : views_) {
      switch (ClassifySphere(v, centre, radius)) {
        case Verdict::kOutside:
          ++outside;
          ++may_carve;
          ++seen;
          break;
        case Verdict::kInside:
          ++seen;
          break;
        case Verdict::kUnseen:
          ++unseen;
          break;
        case Verdict::kKept:
          break;
        case Verdict::kUnknown:
          ++may_carve;
          break;
      }
      // Carved away, or no point can be seen by enough views.
      if (outside > tolerance_ || n - unseen < min_views_) return;
    }
    if (may_carve <= tolerance_ && seen >= min_views_) {
      out->inside.push_back({lo, size});
      return;
    }
    const int half = size / 2;
    for (int dz = 0; dz < 2; ++dz) {
      for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
          const std::array<int, 3> c = {lo[0] + dx * half, lo[1] + dy * half, lo[2] + dz * half};
          if (c[0] >= l_.dims[0] || c[1] >= l_.dims[1] || c[2] >= l_.dims[2]) continue;
          Carve(c, half, level + 1, out);
        }
      }
    }
  }

 private:
  const std::vector<View>& views_;
  const Lattice& l_;
  int tolerance_;
  int min_views_;
};

int Log2(int n) {
  int l = 0;
  while ((1 << l) < n) ++l;
  return l;
}

struct CarveOutput {
  std::vector<BlockOutput> blocks;  // per coarsest block, in block order
  std::vector<int64_t> tested;      // blocks tested per level
  int64_t occupied = 0;             // occupied lattice points
  std::array<int, 3> occ_lo = {0, 0, 0}, occ_hi = {-1, -1, -1};  // their box, inclusive
};

// Carves the lattice, one coarsest block per task; the outputs are merged in block order, so
// the result does not depend on the threads.
CarveOutput CarveAll(const std::vector<View>& views, const Lattice& lattice, int tolerance,
                     int min_views, int block) {
  const int levels = Log2(block) + 1;
  const Carver carver(views, lattice, tolerance, min_views);
  std::array<int, 3> nb;
  for (int a = 0; a < 3; ++a) nb[a] = (lattice.dims[a] + block - 1) / block;
  const int num_blocks = nb[0] * nb[1] * nb[2];
  CarveOutput out;
  out.blocks.resize(num_blocks);
#pragma omp parallel for schedule(dynamic)
  for (int b = 0; b < num_blocks; ++b) {
    const std::array<int, 3> lo = {(b % nb[0]) * block, ((b / nb[0]) % nb[1]) * block,
                                   (b / (nb[0] * nb[1])) * block};
    out.blocks[b].tested.assign(levels, 0);
    carver.Carve(lo, block, 0, &out.blocks[b]);
  }
  out.tested.assign(levels, 0);
  out.occ_lo = lattice.dims;
  auto grow_box = [&](const std::array<int, 3>& lo, int size) {
    for (int a = 0; a < 3; ++a) {
      out.occ_lo[a] = std::min(out.occ_lo[a], lo[a]);
      out.occ_hi[a] = std::max(out.occ_hi[a], std::min(lo[a] + size, lattice.dims[a]) - 1);
    }
  };
  for (const BlockOutput& o : out.blocks) {
    for (int l = 0; l < levels; ++l) out.tested[l] += o.tested[l];
    for (const BlockOutput::Cube& c : o.inside) {
      int64_t n = 1;
      for (int a = 0; a < 3; ++a) n *= std::min(c.size, lattice.dims[a] - c.lo[a]);
      out.occupied += n;
      grow_box(c.lo, c.size);
    }
    for (const BlockOutput::Sample& s : o.samples) {
      if (s.value < 0) {
        ++out.occupied;
        grow_box(s.ijk, 1);
      }
    }
  }
  return out;
}

// The views (at most `tolerance`, the worst first) that put far more of the tolerant hull on
// background than the others do: more than 4 times the median view's share and more than 5% of
// the hull. A view with a wrong mask (a limb missing) carves a large coherent part of the hull;
// a consistent view only carves the thin rim that every tolerant hull has. The shares are
// estimated at the occupied single lattice points and at the centres of occupied blocks,
// weighted by the block's points.
std::vector<int> OutlierViews(const std::vector<View>& views, const Lattice& lattice,
                              const CarveOutput& carved, int tolerance) {
  const int n = static_cast<int>(views.size());
  std::vector<double> against(n, 0.0);
  auto vote = [&](const Vec3& p, double weight) {
    for (int v = 0; v < n; ++v) {
      Eigen::Vector2d px;
      double depth;
      if (!views[v].Project(p, &px, &depth) || !views[v].InImage(px)) continue;
      if (SignedDistanceAt(views[v], px) >= 0) against[v] += weight;
    }
  };
  for (const BlockOutput& o : carved.blocks) {
    for (const BlockOutput::Cube& c : o.inside) {
      double w = 1;
      for (int a = 0; a < 3; ++a) w *= std::min(c.size, lattice.dims[a] - c.lo[a]);
      vote(lattice.min + lattice.spacing * Vec3(c.lo[0] + 0.5 * c.size, c.lo[1] + 0.5 * c.size,
                                                c.lo[2] + 0.5 * c.size),
           w);
    }
    for (const BlockOutput::Sample& s : o.samples) {
      if (s.value < 0) vote(lattice.Point(s.ijk[0], s.ijk[1], s.ijk[2]), 1.0);
    }
  }
  std::vector<double> sorted = against;
  std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.end());
  const double median = sorted[n / 2];
  const double threshold = std::max(4.0 * median, 0.05 * static_cast<double>(carved.occupied));
  std::vector<int> order(n);
  for (int v = 0; v < n; ++v) order[v] = v;
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return against[a] > against[b]; });
  std::vector<int> outliers;
  for (int v : order) {
    if (static_cast<int>(outliers.size()) >= tolerance || against[v] <= threshold) break;
    outliers.push_back(v);
  }
  std::sort(outliers.begin(), outliers.end());
  return outliers;
}

// A run of consecutive inside samples along x: samples (i0..i1, j, k) of the grid.
struct Run {
  int i0, i1;
  int row;  // j + dims[1] * k
};

// The connected components of the inside samples (value < 0) of `grid`, whose boundary samples
// are outside: the 14 neighbours along the edges of the Kuhn tetrahedra of marching tetrahedra
// (offsets with every coordinate in {0, 1}, and their negatives), so that each component is
// exactly one surface of ExtractIsoSurface. The samples are grouped into runs along x, and runs
// of neighbouring rows joined by union-find: sample i of row (j, k) touches samples i and i + 1
// of rows (j + 1, k), (j, k + 1) and (j + 1, k + 1). `runs` gets the runs in scan order and
// `run_component` each run's component, numbered from 0 in order of the components' first run;
// returns the components' sample counts.
std::vector<int64_t> LabelComponents(const ScalarGrid& grid, std::vector<Run>* runs,
                                     std::vector<int>* run_component) {
  const int nx = grid.dims[0], ny = grid.dims[1], nz = grid.dims[2];
  const int rows = ny * nz;
  runs->clear();
  std::vector<int> row_start(rows + 1, 0);
  for (int r = 0; r < rows; ++r) {
    row_start[r] = static_cast<int>(runs->size());
    const double* v = grid.values.data() + static_cast<size_t>(r) * nx;
    int i = 0;
    while (i < nx) {
      while (i < nx && !(v[i] < 0)) ++i;
      if (i == nx) break;
      const int i0 = i;
      while (i < nx && v[i] < 0) ++i;
      runs->push_back({i0, i - 1, r});
    }
  }
  row_start[rows] = static_cast<int>(runs->size());
  const int n = static_cast<int>(runs->size());
  std::vector<int> parent(n);
  for (int r = 0; r < n; ++r) parent[r] = r;
  auto find = [&](int a) {
    while (parent[a] != a) {
      parent[a] = parent[parent[a]];
      a = parent[a];
    }
    return a;
  };
  auto join = [&](int a, int b) {
    a = find(a);
    b = find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);  // the earlier run is the root
  };
  for (int k = 0; k < nz; ++k) {
    for (int j = 0; j < ny; ++j) {
      const int r = j + ny * k;
      const int next[3][2] = {{j + 1, k}, {j, k + 1}, {j + 1, k + 1}};
      for (const auto& nb : next) {
        if (nb[0] >= ny || nb[1] >= nz) continue;
        const int r2 = nb[0] + ny * nb[1];
        // Two sorted lists of disjoint runs: A touches B when B starts at most one past A's end
        // and ends at or after A's start.
        int a = row_start[r], b = row_start[r2];
        while (a < row_start[r + 1] && b < row_start[r2 + 1]) {
          const Run& ra = (*runs)[a];
          const Run& rb = (*runs)[b];
          if (rb.i0 <= ra.i1 + 1 && rb.i1 >= ra.i0) join(a, b);
          // Advance the run that ends first (A counts as ending one later).
          if (ra.i1 + 1 < rb.i1) {
            ++a;
          } else {
            ++b;
          }
        }
      }
    }
  }
  run_component->assign(n, -1);
  std::vector<int64_t> counts;
  for (int r = 0; r < n; ++r) {
    const int root = find(r);
    if ((*run_component)[root] < 0) {
      (*run_component)[root] = static_cast<int>(counts.size());
      counts.push_back(0);
    }
    const int c = (*run_component)[root];
    (*run_component)[r] = c;
    counts[c] += (*runs)[r].i1 - (*runs)[r].i0 + 1;
  }
  return counts;
}

Status CheckMinViews(const std::vector<Camera>& cameras, const VisualHullOptions& o) {
  if (o.min_views > static_cast<int>(cameras.size())) {
    return InvalidArgument("VisualHullOptions.min_views " + std::to_string(o.min_views) +
                           " exceeds the " + std::to_string(cameras.size()) + " cameras");
  }
  return Status::Ok();
}

// Labels the components of the grid's inside samples, measures how many views agree with each
// (most of an evenly spread sample of at most kAgreementSamples of its points seen by the view
// and on its foreground), records them in result->components and sets the samples of the
// components dropped (see HullSurfaceOptions) to outside.
void FilterComponents(const std::vector<View>& views, const Lattice& lattice,
                      const HullSurfaceOptions& so, ScalarGrid* grid, HullResult* result) {
  constexpr int64_t kAgreementSamples = 2000;
  std::vector<Run> runs;
  std::vector<int> run_component;
  const std::vector<int64_t> counts = LabelComponents(*grid, &runs, &run_component);
  const int nc = static_cast<int>(counts.size());
  const int nx = grid->dims[0], ny = grid->dims[1];
  std::vector<int64_t> stride(nc), seen_so_far(nc, 0);
  std::vector<std::vector<Vec3>> samples(nc);
  std::vector<std::array<int, 6>> box(
      nc, {std::numeric_limits<int>::max(), std::numeric_limits<int>::max(),
           std::numeric_limits<int>::max(), -1, -1, -1});
  for (int c = 0; c < nc; ++c) stride[c] = (counts[c] + kAgreementSamples - 1) / kAgreementSamples;
  for (size_t r = 0; r < runs.size(); ++r) {
    const Run& run = runs[r];
    const int c = run_component[r];
    const int j = run.row % ny, k = run.row / ny;
    std::array<int, 6>& b = box[c];
    b = {std::min(b[0], run.i0), std::min(b[1], j), std::min(b[2], k),
         std::max(b[3], run.i1), std::max(b[4], j), std::max(b[5], k)};
    // Every stride-th sample of the component in scan order.
    const int64_t len = run.i1 - run.i0 + 1;
    for (int64_t t = (stride[c] - seen_so_far[c] % stride[c]) % stride[c]; t < len;
         t += stride[c]) {
      samples[c].push_back(grid->Position(run.i0 + static_cast<int>(t), j, k));
    }
    seen_so_far[c] += len;
  }
  std::vector<int> agreeing(nc, 0);
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < nc; ++c) {
    for (const View& v : views) {
      int64_t on_foreground = 0;
      for (const Vec3& p : samples[c]) {
        Eigen::Vector2d px;
        double depth;
        if (v.Project(p, &px, &depth) && v.InImage(px) && SignedDistanceAt(v, px) < 0) {
          ++on_foreground;
        }
      }
      if (2 * on_foreground > static_cast<int64_t>(samples[c].size())) ++agreeing[c];
    }
  }
  // Largest first; ties keep the order of the first sample, so the result is deterministic.
  std::vector<int> order(nc);
  for (int c = 0; c < nc; ++c) order[c] = c;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return counts[a] > counts[b]; });
  int best_agreement = 0;
  for (int c = 0; c < nc; ++c) best_agreement = std::max(best_agreement, agreeing[c]);
  int64_t largest = 0;
  for (int c : order) {
    if (!so.keep_most_agreed || agreeing[c] == best_agreement) {
      largest = std::max(largest, counts[c]);
    }
  }
  std::vector<uint8_t> keep(nc, 0);
  const double cell = lattice.spacing * lattice.spacing * lattice.spacing;
  for (int c : order) {
    keep[c] = (!so.keep_most_agreed || agreeing[c] == best_agreement) &&
              static_cast<double>(counts[c]) >=
                  so.min_component_volume_fraction * static_cast<double>(largest);
    HullComponent hc;
    hc.cells = counts[c];
    hc.volume = static_cast<double>(counts[c]) * cell;
    hc.views_agreeing = agreeing[c];
    const std::array<int, 6>& b = box[c];
    hc.box = Eigen::AlignedBox3d(
        grid->Position(b[0], b[1], b[2]) - Vec3::Constant(0.5 * lattice.spacing),
        grid->Position(b[3], b[4], b[5]) + Vec3::Constant(0.5 * lattice.spacing));
    hc.kept = keep[c] != 0;
    result->components.push_back(hc);
  }
  const double outside = lattice.spacing;
  for (size_t r = 0; r < runs.size(); ++r) {
    if (keep[run_component[r]]) continue;
    double* row = grid->values.data() + static_cast<size_t>(runs[r].row) * nx;
    std::fill(row + runs[r].i0, row + runs[r].i1 + 1, outside);
  }
}

}  // namespace

Status HullSurfaceOptions::Validate() const {
  if (!(target_edge_length >= 0) || !std::isfinite(target_edge_length)) {
    return InvalidArgument("HullSurfaceOptions.target_edge_length must be finite and >= 0");
  }
  if (target_edge_length > 0 && remesh_iterations < 1) {
    return InvalidArgument("HullSurfaceOptions.remesh_iterations must be >= 1 when remeshing");
  }
  if (!(min_component_volume_fraction >= 0 && min_component_volume_fraction <= 1)) {
    return InvalidArgument("HullSurfaceOptions.min_component_volume_fraction must be in [0, 1]");
  }
  return Status::Ok();
}

Status VisualHullOptions::Validate() const {
  if (!working_volume.isEmpty()) {
    if (!working_volume.min().allFinite() || !working_volume.max().allFinite() ||
        (working_volume.sizes().array() <= 0).any()) {
      return InvalidArgument("VisualHullOptions.working_volume must be finite with positive sides");
    }
  }
  if (!(voxel_size >= 0.001 && voxel_size <= 0.5)) {
    return InvalidArgument("VisualHullOptions.voxel_size must be in [0.001, 0.5] m");
  }
  if (tolerance < 0) return InvalidArgument("VisualHullOptions.tolerance must be >= 0");
  if (min_views < 0) return InvalidArgument("VisualHullOptions.min_views must be >= 0");
  if (top_block_cells < 2 || top_block_cells > 256 ||
      (top_block_cells & (top_block_cells - 1)) != 0) {
    return InvalidArgument("VisualHullOptions.top_block_cells must be a power of two in [2, 256]");
  }
  return surface.Validate().WithContext("VisualHullOptions.surface");
}

Result<Eigen::AlignedBox3d> CommonFieldOfView(const std::vector<Camera>& cameras) {
  if (cameras.empty()) return InvalidArgument("CommonFieldOfView: no cameras");
  Vec3 centroid = Vec3::Zero();
  double top = 0;
  for (const Camera& c : cameras) {
    MOCAP_RETURN_IF_ERROR(c.Validate());
    centroid += c.Centre();
    top = std::max(top, c.Centre().z());
  }
  centroid /= static_cast<double>(cameras.size());
  if (!(top > 0.01)) return InvalidArgument("CommonFieldOfView: every camera is below the floor");
  auto seen = [&](double half, double height) {
    for (int corner = 0; corner < 8; ++corner) {
      const Vec3 p(centroid.x() + ((corner & 1) ? half : -half),
                   centroid.y() + ((corner & 2) ? half : -half), (corner & 4) ? height : 0.0);
      for (const Camera& c : cameras) {
        Eigen::Vector2d px;
        if (!c.Project(p, &px) || !c.InImage(px)) return false;
      }
    }
    return true;
  };
  // Camera spread bounds the footprint: no camera sees a box that contains it.
  double spread = 0.01;
  for (const Camera& c : cameras) {
    spread = std::max(spread, (c.Centre() - centroid).head<2>().norm());
  }
  double best_volume = 0;
  Eigen::AlignedBox3d best;
  const int kHeights = 100;
  for (int h = 1; h <= kHeights; ++h) {
    const double height = top * h / kHeights;
    if (!seen(0.005, height)) continue;
    double lo = 0.005, hi = spread;
    if (seen(hi, height)) lo = hi;
    for (int it = 0; it < 40 && hi - lo > 1e-4; ++it) {
      const double mid = 0.5 * (lo + hi);
      (seen(mid, height) ? lo : hi) = mid;
    }
    const double volume = 4 * lo * lo * height;
    if (volume > best_volume) {
      best_volume = volume;
      best = Eigen::AlignedBox3d(Vec3(centroid.x() - lo, centroid.y() - lo, 0.0),
                                 Vec3(centroid.x() + lo, centroid.y() + lo, height));
    }
  }
  if (best_volume <= 0 || best.sizes().minCoeff() < 0.01) {
    return FailedPrecondition("CommonFieldOfView: the cameras see no common box on the floor");
  }
  return best;
}

Result<Eigen::AlignedBox3d> SharedFieldOfView(const std::vector<Camera>& cameras, int min_views) {
  if (cameras.empty()) return InvalidArgument("SharedFieldOfView: no cameras");
  const int n = static_cast<int>(cameras.size());
  if (min_views < 0 || min_views > n) {
    return InvalidArgument("SharedFieldOfView: min_views " + std::to_string(min_views) +
                           " is not in [0, " + std::to_string(n) + "]");
  }
  const int need = min_views == 0 ? n : min_views;
  Vec3 centroid = Vec3::Zero();
  for (const Camera& c : cameras) {
    MOCAP_RETURN_IF_ERROR(c.Validate());
    centroid += c.Centre();
  }
  centroid /= static_cast<double>(n);
  // Camera spread bounds the region: beyond the farthest camera a floor column is behind some.
  double spread = 0.01;
  for (const Camera& c : cameras) {
    spread = std::max(spread, (c.Centre() - centroid).head<2>().norm());
  }
  constexpr int kSteps = 50;    // columns per spread, each side of the centroid
  constexpr int kHeights = 23;  // samples from 0 to kSharedFieldTop, every 0.1 m
  const double step = spread / kSteps;
  const int side = 2 * kSteps + 1;
  std::vector<uint8_t> covered(static_cast<size_t>(side) * side, 0);
#pragma omp parallel for schedule(static)
  for (int a = 0; a < side; ++a) {
    for (int b = 0; b < side; ++b) {
      const double x = centroid.x() + (a - kSteps) * step, y = centroid.y() + (b - kSteps) * step;
      bool ok = true;
      for (int h = 0; h < kHeights && ok; ++h) {
        const Vec3 p(x, y, kSharedFieldTop * h / (kHeights - 1));
        int seen = 0;
        for (const Camera& c : cameras) {
          Eigen::Vector2d px;
          if (c.Project(p, &px) && c.InImage(px)) ++seen;
        }
        ok = seen >= need;
      }
      covered[static_cast<size_t>(a) * side + b] = ok ? 1 : 0;
    }
  }
  Eigen::AlignedBox3d box;
  for (int a = 0; a < side; ++a) {
    for (int b = 0; b < side; ++b) {
      if (!covered[static_cast<size_t>(a) * side + b]) continue;
      const double x = centroid.x() + (a - kSteps) * step, y = centroid.y() + (b - kSteps) * step;
      box.extend(Vec3(x - 0.5 * step, y - 0.5 * step, 0.0));
      box.extend(Vec3(x + 0.5 * step, y + 0.5 * step, kSharedFieldTop));
    }
  }
  if (box.isEmpty()) {
    return FailedPrecondition("SharedFieldOfView: no floor column up to " +
                              std::to_string(kSharedFieldTop) + " m is seen by " +
                              std::to_string(need) + " of the " + std::to_string(n) + " cameras");
  }
  return box;
}

Result<HullResult> ComputeVisualHull(const std::vector<Camera>& cameras,
                                     const std::vector<cv::Mat>& masks,
                                     const VisualHullOptions& options) {
  const auto t_start = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(CheckInputs(cameras, masks));
  MOCAP_RETURN_IF_ERROR(CheckMinViews(cameras, options));
  MOCAP_ASSIGN_OR_RETURN(const Lattice lattice, MakeLattice(cameras, options));
  HullResult result;
  result.dims = lattice.dims;
  result.working_volume = Eigen::AlignedBox3d(
      lattice.min,
      lattice.min + lattice.spacing * Vec3(lattice.dims[0], lattice.dims[1], lattice.dims[2]));

  auto t = Clock::now();
  MOCAP_ASSIGN_OR_RETURN(std::vector<View> views, MakeViews(cameras, masks));
  int tolerance = options.tolerance;
  int min_views = options.min_views;
  result.timings.distance_transforms = Seconds(t);

  // Carving; a tolerant carving may then find the views that disagree with the rest, drop them
  // and carve again strictly with the others.
  t = Clock::now();
  CarveOutput carved =
      CarveAll(views, lattice, options.tolerance, min_views, options.top_block_cells);
  if (options.reject_outlier_views && options.tolerance > 0 && carved.occupied > 0) {
    const std::vector<int> outliers = OutlierViews(views, lattice, carved, options.tolerance);
    if (!outliers.empty()) {
      std::vector<View> kept;
      for (int v = 0; v < static_cast<int>(views.size()); ++v) {
        if (std::find(outliers.begin(), outliers.end(), v) == outliers.end()) {
          kept.push_back(views[v]);
        } else {
          result.rejected_views.push_back(v);
        }
      }
      views = std::move(kept);
      const int dropped = static_cast<int>(outliers.size());
      tolerance = options.tolerance - dropped;
      min_views = std::max(0, options.min_views - dropped);
      CarveOutput again = CarveAll(views, lattice, tolerance, min_views, options.top_block_cells);
      for (size_t l = 0; l < again.tested.size(); ++l) again.tested[l] += carved.tested[l];
      carved = std::move(again);
    }
  }
  result.cells_tested = carved.tested;
  result.occupied_cells = carved.occupied;
  const std::array<int, 3> occ_lo = carved.occ_lo, occ_hi = carved.occ_hi;
  std::vector<BlockOutput>& outputs = carved.blocks;
  result.timings.carve = Seconds(t);
  if (result.occupied_cells == 0) {
    result.timings.total = Seconds(t_start);
    return result;
  }

  // The field on the lattice points around the hull, with one point of margin so that the
  // surface closes; points decided at a coarse level hold +-spacing, refined on demand below.
  t = Clock::now();
  const double kOut = lattice.spacing, kIn = -lattice.spacing;
  // The grid of a person at 5 mm holds ~10^7 samples; its storage is kept per thread from one
  // call to the next (a capture is carved frame after frame on the same worker), which saves
  // the page faults of a fresh allocation, most of this phase's time otherwise.
  thread_local ScalarGrid grid;
  std::array<int, 3> gdims;
  for (int a = 0; a < 3; ++a) gdims[a] = occ_hi[a] - occ_lo[a] + 3;
  grid.origin = lattice.Point(occ_lo[0] - 1, occ_lo[1] - 1, occ_lo[2] - 1);
  grid.spacing = lattice.spacing;
  grid.dims = gdims;
  const size_t num_samples = static_cast<size_t>(gdims[0]) * gdims[1] * gdims[2];
  if (grid.values.capacity() > 4 * num_samples + (size_t{1} << 20)) {
    std::vector<double>().swap(grid.values);  // do not hold on to far more than needed
  }
  grid.values.assign(num_samples, kOut);
  for (const BlockOutput& o : outputs) {
    for (const BlockOutput::Cube& c : o.inside) {
      const int k1 = std::min(c.lo[2] + c.size, lattice.dims[2]);
      const int j1 = std::min(c.lo[1] + c.size, lattice.dims[1]);
      const int i1 = std::min(c.lo[0] + c.size, lattice.dims[0]);
      for (int k = c.lo[2]; k < k1; ++k) {
        for (int j = c.lo[1]; j < j1; ++j) {
          double* row = &grid.at(c.lo[0] - occ_lo[0] + 1, j - occ_lo[1] + 1, k - occ_lo[2] + 1);
          std::fill(row, row + (i1 - c.lo[0]), kIn);
        }
      }
    }
    for (const BlockOutput::Sample& s : o.samples) {
      const int i = s.ijk[0] - occ_lo[0] + 1, j = s.ijk[1] - occ_lo[1] + 1,
                k = s.ijk[2] - occ_lo[2] + 1;
      if (i >= 0 && j >= 0 && k >= 0 && i < gdims[0] && j < gdims[1] && k < gdims[2]) {
        grid.at(i, j, k) = s.value;
      }
    }
  }
  outputs.clear();
  result.timings.grid = Seconds(t);

  t = Clock::now();
  FilterComponents(views, lattice, options.surface, &grid, &result);
  result.timings.components = Seconds(t);

  t = Clock::now();
  const EdgeCrossingFn crossing = [&](const Vec3& a, const Vec3& b, double fa, double fb) {
    if (fa == kIn || fa == kOut) fa = FieldAt(views, tolerance, min_views, kIn, a);
    if (fb == kIn || fb == kOut) fb = FieldAt(views, tolerance, min_views, kIn, b);
    if ((fa < 0) == (fb < 0) || fa == fb) return 0.5;  // cannot happen with a consistent field
    return fa / (fa - fb);
  };
  TriMesh mesh = ExtractIsoSurface(grid, 0.0, crossing);
  result.timings.extract = Seconds(t);

  // Optional remeshing: the fast edge collapse first, then hole filling should the surface have
  // lost its closure on the way, then isotropic remeshing. The extracted surface is already
  // closed, 2-manifold and holds only the kept components.
  const HullSurfaceOptions& so = options.surface;
  if (so.target_edge_length > 0 && mesh.num_faces() > 0) {
    const double L = so.target_edge_length;
    t = Clock::now();
    MOCAP_ASSIGN_OR_RETURN(mesh, CollapseShortEdges(mesh, 0.5 * L, 4.0 / 3.0 * L));
    result.timings.remesh = Seconds(t);
    t = Clock::now();
    if (so.fill_holes && mesh.num_faces() > 0 && !IsClosed(mesh)) {
      MOCAP_ASSIGN_OR_RETURN(mesh, FillHoles(mesh));
    }
    result.timings.cleanup = Seconds(t);
    t = Clock::now();
    MOCAP_ASSIGN_OR_RETURN(mesh, IsotropicRemesh(mesh, L, so.remesh_iterations));
    result.timings.remesh += Seconds(t);
  }

  result.mesh = std::move(mesh);
  result.volume = SignedVolume(result.mesh);
  result.area = SurfaceArea(result.mesh);
  result.timings.total = Seconds(t_start);
  return result;
}

Result<DenseCarveResult> DenseCarve(const std::vector<Camera>& cameras,
                                    const std::vector<cv::Mat>& masks,
                                    const VisualHullOptions& options) {
  const auto t_start = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(CheckInputs(cameras, masks));
  MOCAP_RETURN_IF_ERROR(CheckMinViews(cameras, options));
  MOCAP_ASSIGN_OR_RETURN(const Lattice l, MakeLattice(cameras, options));
  // The same per-view preparation as the hierarchy (only the foreground flags are read here).
  MOCAP_ASSIGN_OR_RETURN(const std::vector<View> views, MakeViews(cameras, masks));
  DenseCarveResult r;
  r.dims = l.dims;
  const int64_t plane = static_cast<int64_t>(l.dims[0]) * l.dims[1];
  r.occupied.assign(plane * l.dims[2], 0);
  int64_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count)
  for (int k = 0; k < l.dims[2]; ++k) {
    for (int j = 0; j < l.dims[1]; ++j) {
      uint8_t* row = &r.occupied[k * plane + static_cast<int64_t>(j) * l.dims[0]];
      for (int i = 0; i < l.dims[0]; ++i) {
        row[i] = OccupiedAt(views, options.tolerance, options.min_views, l.Point(i, j, k)) ? 1 : 0;
        count += row[i];
      }
    }
  }
  r.occupied_cells = count;
  r.seconds = Seconds(t_start);
  return r;
}

}  // namespace mocap
