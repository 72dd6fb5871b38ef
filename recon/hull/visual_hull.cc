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
  return (1 - ay) * ((1 - ax) * v.SignedDist(x0, y0) + ax * v.SignedDist(x1, y0)) +
         ay * ((1 - ax) * v.SignedDist(x0, y1) + ax * v.SignedDist(x1, y1));
}

// The silhouette field (metres, negative inside) at a point; see the header.
double FieldAt(const std::vector<View>& views, int tolerance, double inside_value, const Vec3& p) {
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
  if (seen <= tolerance) return inside_value;
  std::nth_element(values, values + tolerance, values + seen, std::greater<double>());
  return values[tolerance];
}

// Whether a lattice point is occupied: at most `tolerance` seeing views put it on background
// (the sign of the field above, without its conversion to metres).
bool OccupiedAt(const std::vector<View>& views, int tolerance, const Vec3& p) {
  int carving = 0;
  for (const View& v : views) {
    Eigen::Vector2d px;
    double depth;
    if (!v.Project(p, &px, &depth) || !v.InImage(px)) continue;
    if (SignedDistanceAt(v, px) >= 0 && ++carving > tolerance) return false;
  }
  return true;
}

enum class Verdict { kOutside, kInside, kUnknown };

// Whether a sphere (centre, radius in metres) is certainly outside the view's silhouette cone,
// certainly not carved by the view (all of it on foreground or unseen), or neither.
Verdict ClassifySphere(const View& v, const Vec3& centre, double radius) {
  const Camera& cam = *v.camera;
  Eigen::Vector2d px;
  double z;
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
    return std::hypot(dx, dy) > r_px ? Verdict::kInside : Verdict::kUnknown;
  }
  if (v.DistFgOrBorder(x, y) > r_px) return Verdict::kOutside;
  if (v.DistBg(x, y) > r_px) return Verdict::kInside;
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
    MOCAP_ASSIGN_OR_RETURN(box, CommonFieldOfView(cameras));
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
  Carver(const std::vector<View>& views, const Lattice& lattice, int tolerance)
      : views_(views), l_(lattice), tolerance_(tolerance) {}

  double inside_value() const { return -l_.spacing; }

  // Carves the cube of `size` lattice points per side whose first point is `lo`, at `level`.
  void Carve(const std::array<int, 3>& lo, int size, int level, BlockOutput* out) const {
    if (size == 1) {
      ++out->tested[level];
      out->samples.push_back(
          {lo, FieldAt(views_, tolerance_, inside_value(), l_.Point(lo[0], lo[1], lo[2]))});
      return;
    }
    ++out->tested[level];
    const Vec3 centre =
        l_.min + l_.spacing * Vec3(lo[0] + 0.5 * size, lo[1] + 0.5 * size, lo[2] + 0.5 * size);
    // The sphere through the outermost lattice points is enough: only they are tested.
    const double radius = 0.5 * std::sqrt(3.0) * l_.spacing * (size - 1);
    int outside = 0, unknown = 0;
    for (const View& v : views_) {
      switch (ClassifySphere(v, centre, radius)) {
        case Verdict::kOutside:
          ++outside;
          break;
        case Verdict::kUnknown:
          ++unknown;
          break;
        case Verdict::kInside:
          break;
      }
      if (outside > tolerance_) return;  // carved away
    }
    if (outside + unknown <= tolerance_) {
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
                     int block) {
  const int levels = Log2(block) + 1;
  const Carver carver(views, lattice, tolerance);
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

Result<HullResult> ComputeVisualHull(const std::vector<Camera>& cameras,
                                     const std::vector<cv::Mat>& masks,
                                     const VisualHullOptions& options) {
  const auto t_start = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(CheckInputs(cameras, masks));
  MOCAP_ASSIGN_OR_RETURN(const Lattice lattice, MakeLattice(cameras, options));
  HullResult result;
  result.dims = lattice.dims;
  result.working_volume = Eigen::AlignedBox3d(
      lattice.min,
      lattice.min + lattice.spacing * Vec3(lattice.dims[0], lattice.dims[1], lattice.dims[2]));

  auto t = Clock::now();
  MOCAP_ASSIGN_OR_RETURN(std::vector<View> views, MakeViews(cameras, masks));
  int tolerance = options.tolerance;
  result.timings.distance_transforms = Seconds(t);

  // Carving; a tolerant carving may then find the views that disagree with the rest, drop them
  // and carve again strictly with the others.
  t = Clock::now();
  CarveOutput carved = CarveAll(views, lattice, options.tolerance, options.top_block_cells);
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
      tolerance = options.tolerance - static_cast<int>(outliers.size());
      CarveOutput again = CarveAll(views, lattice, tolerance, options.top_block_cells);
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
  const EdgeCrossingFn crossing = [&](const Vec3& a, const Vec3& b, double fa, double fb) {
    if (fa == kIn || fa == kOut) fa = FieldAt(views, tolerance, kIn, a);
    if (fb == kIn || fb == kOut) fb = FieldAt(views, tolerance, kIn, b);
    if ((fa < 0) == (fb < 0) || fa == fb) return 0.5;  // cannot happen with a consistent field
    return fa / (fa - fb);
  };
  TriMesh mesh = ExtractIsoSurface(grid, 0.0, crossing);
  result.timings.extract = Seconds(t);

  t = Clock::now();
  // Clean-up. Remeshing starts with the fast edge collapse, which keeps the components, so that
  // the component filter runs on the reduced mesh; the extracted surface is closed by
  // construction, and only a surface that lost that on the way goes to hole filling.
  const HullSurfaceOptions& so = options.surface;
  const bool remesh = so.target_edge_length > 0 && mesh.num_faces() > 0;
  const double L = so.target_edge_length;
  if (remesh) {
    MOCAP_ASSIGN_OR_RETURN(mesh, CollapseShortEdges(mesh, 0.5 * L, 4.0 / 3.0 * L));
  }
  result.timings.remesh = Seconds(t);
  t = Clock::now();
  if (so.min_component_volume_fraction > 0) {
    mesh = KeepLargestComponents(mesh, so.min_component_volume_fraction);
  }
  if (so.fill_holes && remesh && mesh.num_faces() > 0 && !IsClosed(mesh)) {
    MOCAP_ASSIGN_OR_RETURN(mesh, FillHoles(mesh));
  }
  result.timings.cleanup = Seconds(t);
  t = Clock::now();
  if (remesh) {
    MOCAP_ASSIGN_OR_RETURN(mesh, IsotropicRemesh(mesh, L, so.remesh_iterations));
  }
  result.timings.remesh += Seconds(t);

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
        row[i] = OccupiedAt(views, options.tolerance, l.Point(i, j, k)) ? 1 : 0;
        count += row[i];
      }
    }
  }
  r.occupied_cells = count;
  r.seconds = Seconds(t_start);
  return r;
}

}  // namespace mocap
