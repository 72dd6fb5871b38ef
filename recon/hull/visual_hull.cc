#include "recon/hull/visual_hull.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include <omp.h>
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

// One view's camera, its mask's signed distance and a summed-area table of its foreground.
struct View {
  const Camera* camera = nullptr;
  // The tables are computed only over `roi`, the foreground's bounding box grown by kRoiMargin
  // pixels (clipped to the image): inside it the distances are exact (all foreground lies in it,
  // and a ring of background surrounds the foreground wherever the image continues). Outside it
  // every pixel is background and the distance to the foreground's bounding box (pixel centres)
  // stands in for the distance to the foreground, a lower bound.
  static constexpr int kRoiMargin = 32;
  int width = 0, height = 0;
  cv::Rect roi;  // empty when the mask has no foreground
  // The region's corner and its width and height less one, as doubles (SignedDistanceAt).
  double roi_x = 0, roi_y = 0, roi_w1 = -1, roi_h1 = -1;
  double box_x0 = 0, box_y0 = 0, box_x1 = -1, box_y1 = -1;  // foreground's pixel-centre box
  // CV_32S, (roi.height + 1) x (roi.width + 1): foreground pixels above and left of each entry.
  cv::Mat fg_sum;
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
  double SignedDist(int x, int y) const {
    return InRoi(x, y) ? signed_dist.at<float>(y - roi.y, x - roi.x) : BoxDistance(x, y) - 0.5;
  }
  // Foreground pixels in the image rectangle [x0, x1] x [y0, y1] (inclusive).
  int64_t ForegroundIn(int x0, int y0, int x1, int y1) const {
    x0 = std::max(x0, roi.x) - roi.x;
    y0 = std::max(y0, roi.y) - roi.y;
    x1 = std::min(x1, roi.x + roi.width - 1) - roi.x;
    y1 = std::min(y1, roi.y + roi.height - 1) - roi.y;
    if (x0 > x1 || y0 > y1) return 0;
    const int* top = fg_sum.ptr<int>(y0);
    const int* bottom = fg_sum.ptr<int>(y1 + 1);
    return static_cast<int64_t>(bottom[x1 + 1]) - bottom[x0] - top[x1 + 1] + top[x0];
  }
  double focal = 1;      // mean focal length (pixels)
  bool pinhole = true;   // no distortion: projection by K alone (the fast path)
  double max_focal = 1;  // max(fx, fy) + |skew|, bounds the norm of K's upper 2 x 2 block
  // Pinhole views: K (R p + T) of lattice point (i, j, k) is lattice0 + i dx + j dy + k dz, an
  // affine function of the lattice index (SetLattice).
  Vec3 lattice0 = Vec3::Zero(), lattice_dx = Vec3::Zero(), lattice_dy = Vec3::Zero(),
       lattice_dz = Vec3::Zero();
  // The terms of that sum per lattice index, 3 per entry: lattice0 + i dx, j dy and k dz, each
  // rounded as in the sum, so that (along_x[i] + along_y[j]) + along_z[k] is it to the last bit.
  std::vector<double> along_x, along_y, along_z;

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
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() < width - 0.5 && px.y() < height - 0.5;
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

// Squared distances along one line: out[p] = min over q of (p - q)^2 + f[q] for the n entries of
// `f` (kNoPixel where a line has no pixel of the kind looked for), by the lower envelope of the
// parabolas (Felzenszwalb and Huttenlocher's one-dimensional transform). The envelope's
// breakpoints are kept as fractions and compared by cross-multiplication, so that it is exact in
// integers and needs no division. `v` is scratch of n entries, `num` and `den` of n + 1.
constexpr int64_t kNoPixel = std::numeric_limits<int64_t>::max() / 4;
void SquaredDistance1D(const int64_t* f, int n, int64_t* out, int* v, int64_t* num, int64_t* den) {
  // The parabola of q falls below that of r (r < q) right of (a_q - a_r) / (2 (q - r)), with
  // a_q = f[q] + q^2. Breakpoint k of the envelope is num[k] / den[k] (den > 0), left of which
  // the parabola v[k - 1] is lowest; breakpoint 0 is -infinity (den 0).
  int k = -1;
  for (int q = 0; q < n; ++q) {
    if (f[q] >= kNoPixel) continue;
    const int64_t aq = f[q] + static_cast<int64_t>(q) * q;
    int64_t sn = 0, sd = 1;
    while (k >= 0) {
      const int r = v[k];
      sn = aq - (f[r] + static_cast<int64_t>(r) * r);
      sd = 2 * static_cast<int64_t>(q - r);
      // Keep r when its breakpoint lies left of the new one: num[k] / den[k] < sn / sd.
      if (den[k] == 0 || num[k] * sd < sn * den[k]) break;
      --k;
    }
    ++k;
    v[k] = q;
    num[k] = k == 0 ? 0 : sn;
    den[k] = k == 0 ? 0 : sd;
  }
  if (k < 0) {
    std::fill(out, out + n, kNoPixel);
    return;
  }
  int j = 0;
  for (int p = 0; p < n; ++p) {
    // Move right while the next breakpoint lies left of p: num / den < p.
    while (j < k && num[j + 1] < p * den[j + 1]) ++j;
    const int64_t d = p - v[j];
    out[p] = d * d + f[v[j]];
  }
}

// The enclosed volume and the area of a closed mesh (SignedVolume and SurfaceArea of
// model/geometry.h), in parallel: the faces in fixed chunks of 16384, whose sums are added in
// chunk order, so that the result does not depend on the threads.
void VolumeAndArea(const TriMesh& mesh, double* volume, double* area) {
  constexpr int kChunk = 16384;
  const int n = mesh.num_faces();
  const int chunks = (n + kChunk - 1) / kChunk;
  std::vector<double> vol(chunks, 0.0), ar(chunks, 0.0);
#pragma omp parallel for schedule(static)
  for (int c = 0; c < chunks; ++c) {
    double v = 0, a = 0;
    for (int f = c * kChunk; f < std::min(n, (c + 1) * kChunk); ++f) {
      const Vec3 p = mesh.V.row(mesh.F(f, 0)), q = mesh.V.row(mesh.F(f, 1)),
                 r = mesh.V.row(mesh.F(f, 2));
      v += p.dot(q.cross(r));
      a += 0.5 * (q - p).cross(r - p).norm();
    }
    vol[c] = v;
    ar[c] = a;
  }
  double v = 0, a = 0;
  for (int c = 0; c < chunks; ++c) {
    v += vol[c];
    a += ar[c];
  }
  *volume = v / 6.0;
  *area = a;
}

}  // namespace

void SignedDistanceOfMask(const cv::Mat& fg, cv::Mat* signed_dist) {
  const int w = fg.cols, h = fg.rows;
  signed_dist->create(h, w, CV_32F);
  // Per pixel, the squared distance along its column to the nearest pixel of the other kind:
  // down the columns, then up, each pass keeping the last row of each kind seen per column.
  std::vector<int64_t> column(static_cast<size_t>(w) * h, kNoPixel);
  std::vector<int> last_fg(w), last_bg(w);
  auto scan = [&](int first, int end, int step) {
    std::fill(last_fg.begin(), last_fg.end(), -1);
    std::fill(last_bg.begin(), last_bg.end(), -1);
    for (int y = first; y != end; y += step) {
      const uint8_t* row = fg.ptr<uint8_t>(y);
      int64_t* c = &column[static_cast<size_t>(y) * w];
      for (int x = 0; x < w; ++x) {
        const bool f = row[x] != 0;
        (f ? last_fg : last_bg)[x] = y;
        const int other = f ? last_bg[x] : last_fg[x];
        if (other >= 0) c[x] = std::min(c[x], static_cast<int64_t>(other - y) * (other - y));
      }
    }
  };
  scan(0, h, 1);
  scan(h - 1, -1, -1);
  // Along the rows, once for the foreground pixels (to the background) and once for the
  // background ones.
  const float none =
      static_cast<float>(std::sqrt(static_cast<double>(w) * w + static_cast<double>(h) * h) + 1);
  std::vector<int64_t> f_to_bg(w), f_to_fg(w), d_bg(w), d_fg(w);
  std::vector<int> v(w);
  std::vector<int64_t> num(w + 1), den(w + 1);
  for (int y = 0; y < h; ++y) {
    const uint8_t* row = fg.ptr<uint8_t>(y);
    const int64_t* c = &column[static_cast<size_t>(y) * w];
    // The distances to background are needed at the row's foreground pixels only, from its first
    // (x0) to its last (x1): a background pixel left of x0 - 1 (or right of x1 + 1) is farther
    // from each of them than that one, and its value is as small (0), so the row's transform
    // over [x0 - 1, x1 + 1] gives them exactly.
    int x0 = 0, x1 = w - 1;
    while (x0 < w && row[x0] == 0) ++x0;
    while (x1 >= x0 && row[x1] == 0) --x1;
    // f_to_bg[q]: the squared column distance from q to background, where q's column reaches
    // background at all: for a background pixel it is 0 (itself). Likewise f_to_fg.
    for (int x = 0; x < w; ++x) {
      const bool f = row[x] != 0;
      f_to_bg[x] = f ? c[x] : 0;
      f_to_fg[x] = f ? 0 : c[x];
    }
    if (x0 <= x1) {
      const int lo = std::max(0, x0 - 1), hi = std::min(w - 1, x1 + 1);
      SquaredDistance1D(f_to_bg.data() + lo, hi - lo + 1, d_bg.data() + lo, v.data(), num.data(),
                        den.data());
    }
    SquaredDistance1D(f_to_fg.data(), w, d_fg.data(), v.data(), num.data(), den.data());
    float* sd = signed_dist->ptr<float>(y);
    for (int x = 0; x < w; ++x) {
      const bool f = row[x] != 0;
      const int64_t d2 = f ? d_bg[x] : d_fg[x];
      const float d = d2 >= kNoPixel ? none : std::sqrt(static_cast<float>(d2));
      sd[x] = f ? 0.5f - d : d - 0.5f;
    }
  }
}

namespace {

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
      const cv::Rect box = cv::boundingRect(masks[c]);  // of the nonzero pixels
      if (box.width > 0 && box.height > 0) {
        v.box_x0 = box.x;
        v.box_y0 = box.y;
        v.box_x1 = box.x + box.width - 1;
        v.box_y1 = box.y + box.height - 1;
        const int m = View::kRoiMargin;
        v.roi = cv::Rect(box.x - m, box.y - m, box.width + 2 * m, box.height + 2 * m) &
                cv::Rect(0, 0, v.width, v.height);
        v.roi_x = v.roi.x;
        v.roi_y = v.roi.y;
        v.roi_w1 = v.roi.width - 1;
        v.roi_h1 = v.roi.height - 1;
        const cv::Mat fg = masks[c](v.roi) > 0;  // 255 on foreground
        cv::integral(fg / 255, v.fg_sum, CV_32S);
        SignedDistanceOfMask(fg, &v.signed_dist);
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

struct Lattice {
  Vec3 min = Vec3::Zero();
  double spacing = 1;
  std::array<int, 3> dims = {0, 0, 0};
  Vec3 Point(int i, int j, int k) const { return min + spacing * Vec3(i + 0.5, j + 0.5, k + 0.5); }
};

// Sets the views' affine projection of the lattice's points (pinhole views only), with its
// per-index terms when `tables` (else the sum is formed for each point, as DenseCarve and the
// exhaustive evaluation do; the two agree to the last bit).
void SetLattice(const Lattice& l, bool tables, std::vector<View>* views) {
  for (View& v : *views) {
    if (!v.pinhole) continue;
    const Camera& cam = *v.camera;
    const Eigen::Matrix3d KR = cam.K * cam.R;
    v.lattice0 = cam.K * cam.CamFromWorld(l.Point(0, 0, 0));
    v.lattice_dx = l.spacing * KR.col(0);
    v.lattice_dy = l.spacing * KR.col(1);
    v.lattice_dz = l.spacing * KR.col(2);
    if (!tables) continue;
    v.along_x.resize(3 * static_cast<size_t>(l.dims[0]));
    v.along_y.resize(3 * static_cast<size_t>(l.dims[1]));
    v.along_z.resize(3 * static_cast<size_t>(l.dims[2]));
    for (int i = 0; i < l.dims[0]; ++i) {
      const Vec3 t = v.lattice0 + static_cast<double>(i) * v.lattice_dx;
      for (int c = 0; c < 3; ++c) v.along_x[3 * i + c] = t[c];
    }
    for (int j = 0; j < l.dims[1]; ++j) {
      const Vec3 t = static_cast<double>(j) * v.lattice_dy;
      for (int c = 0; c < 3; ++c) v.along_y[3 * j + c] = t[c];
    }
    for (int k = 0; k < l.dims[2]; ++k) {
      const Vec3 t = static_cast<double>(k) * v.lattice_dz;
      for (int c = 0; c < 3; ++c) v.along_z[3 * k + c] = t[c];
    }
  }
}

#if defined(__GNUC__)
#define MOCAP_HULL_INLINE inline __attribute__((always_inline))
#else
#define MOCAP_HULL_INLINE inline
#endif

// Pixel and camera-frame depth of lattice point (i, j, k) in a view; false when the point is not
// in front of the camera or not in the image. Every per-point decision of the carving (and of
// DenseCarve) goes through here, so that they all agree to the last bit.
// With the per-index terms (SetLattice) inside the lattice, the full sum elsewhere.
MOCAP_HULL_INLINE bool ProjectLatticePoint(const View& v, const Lattice& l, int i, int j, int k,
                                           Eigen::Vector2d* px, double* depth) {
  if (v.pinhole) {
    double hx, hy, hz;
    if (i >= 0 && j >= 0 && k >= 0 && i < l.dims[0] && j < l.dims[1] && k < l.dims[2] &&
        !v.along_x.empty()) {
      const double* a = &v.along_x[3 * i];
      const double* b = &v.along_y[3 * j];
      const double* c = &v.along_z[3 * k];
      hx = (a[0] + b[0]) + c[0];
      hy = (a[1] + b[1]) + c[1];
      hz = (a[2] + b[2]) + c[2];
    } else {
      const Vec3 h = v.lattice0 + static_cast<double>(i) * v.lattice_dx +
                     static_cast<double>(j) * v.lattice_dy + static_cast<double>(k) * v.lattice_dz;
      hx = h.x();
      hy = h.y();
      hz = h.z();
    }
    if (!(hz > Camera::kMinDepth)) return false;
    const double inv = 1.0 / hz;
    *px = Eigen::Vector2d(hx * inv, hy * inv);
    *depth = hz;
  } else if (!v.Project(l.Point(i, j, k), px, depth)) {
    return false;
  }
  return v.InImage(*px);
}

// The signed distance (pixels) at a projected point inside the image, bilinear between the
// four nearest pixel centres (clamped at the image's border).
MOCAP_HULL_INLINE double SignedDistanceAt(const View& v, const Eigen::Vector2d& px) {
  // The common case first: all four pixels in the region of interest, no clamping. The offsets
  // from the region's corner are exact (an integer subtracted from a smaller-or-equal double),
  // so this gives exactly what the general case below gives.
  const double fx = px.x() - v.roi_x, fy = px.y() - v.roi_y;
  if (fx >= 0 && fy >= 0 && fx < v.roi_w1 && fy < v.roi_h1) {
    const int cx = static_cast<int>(fx), cy = static_cast<int>(fy);
    const double ax = fx - cx, ay = fy - cy;
    const float* r0 = v.signed_dist.ptr<float>(cy);
    const float* r1 = v.signed_dist.ptr<float>(cy + 1);
    return (1 - ay) * ((1 - ax) * r0[cx] + ax * r0[cx + 1]) +
           ay * ((1 - ax) * r1[cx] + ax * r1[cx + 1]);
  }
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

// The silhouette field (metres, negative inside) at lattice point (i, j, k); see the header.
// `inside_value` (minus the lattice spacing) stands for points that too few views see to be
// carved, and its negation for points seen by fewer than min_views views. (Stopping at the
// first view that carves a point would save little: most points evaluated one by one are corners
// of the surface's cubes, whose field values the surface needs anyway.)
double FieldAt(const std::vector<View>& views, const Lattice& l, int tolerance, int min_views,
               double inside_value, int i, int j, int k) {
  if (tolerance == 0) {  // the strict hull: the largest value, no list of them
    int seen = 0;
    double largest = -std::numeric_limits<double>::infinity();
    for (const View& v : views) {
      Eigen::Vector2d px;
      double depth;
      if (!ProjectLatticePoint(v, l, i, j, k, &px, &depth)) continue;
      largest = std::max(largest, SignedDistanceAt(v, px) * depth / v.focal);
      ++seen;
    }
    if (seen < min_views) return -inside_value;
    if (seen == 0) return inside_value;
    return largest;
  }
  double sd[64];
  double* values = sd;
  std::vector<double> heap;
  if (views.size() > 64) {
    heap.resize(views.size());
    values = heap.data();
  }
  int seen = 0;
  double largest = -std::numeric_limits<double>::infinity();
  for (const View& v : views) {
    Eigen::Vector2d px;
    double depth;
    if (!ProjectLatticePoint(v, l, i, j, k, &px, &depth)) continue;
    const double value = SignedDistanceAt(v, px) * depth / v.focal;
    values[seen++] = value;
    largest = std::max(largest, value);
  }
  if (seen < min_views) return -inside_value;
  if (seen <= tolerance) return inside_value;
  if (tolerance == 0) return largest;  // the strict hull
  std::nth_element(values, values + tolerance, values + seen, std::greater<double>());
  return values[tolerance];
}

// The projection `px` of a sphere's centre (camera-frame position `pc`) and a radius `r_px`
// (pixels) within which every point of the sphere projects; false when the sphere comes too close
// to (or behind) the camera's plane for the bound, or the centre does not project.
bool SphereFootprint(const View& v, const Vec3& centre, const Vec3& pc, double radius,
                     Eigen::Vector2d* px, double* r_px) {
  const Camera& cam = *v.camera;
  const double z = pc.z();
  if (z <= Camera::kMinDepth || z - radius <= 0.25 * z) return false;
  const double inv_z = 1.0 / z;
  if (v.pinhole) {
    const double x = pc.x() * inv_z, y = pc.y() * inv_z;
    const Mat3& K = cam.K;
    *px = Eigen::Vector2d(K(0, 0) * x + K(0, 1) * y + K(0, 2), K(1, 1) * y + K(1, 2));
  } else if (!cam.Project(centre, px)) {
    return false;
  }
  // The footprint's radius: a bound on the projection Jacobian's largest singular value at the
  // centre times the radius, grown by (z / (z - r))^2 for the change of 1/z (and of the off-axis
  // slope) across the sphere and 5% for the change of the distortion, plus a thousandth of a
  // pixel for the rounding of the projections.
  double sigma;
  if (v.pinhole) {
    // J = K2 [1/z 0 -x/z^2; 0 1/z -y/z^2] R: |K2| <= max_focal, |[I -q]| = sqrt(1 + |q|^2),
    // bounded by 1 + |q|^2 / 2 (1% more at the corner of a 60 degree view, and no square root).
    sigma =
        v.max_focal * inv_z * (1.0 + 0.5 * (pc.x() * pc.x() + pc.y() * pc.y()) * (inv_z * inv_z));
  } else {
    const Eigen::Matrix<double, 2, 3> J = cam.ProjectionJacobian(centre);
    const Eigen::Matrix2d JJt = J * J.transpose();
    const double tr = JJt.trace(), det = JJt.determinant();
    sigma = std::sqrt(0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det)));
  }
  const double grow = z / (z - radius);
  *r_px = sigma * radius * grow * grow * 1.05 + 1e-3;
  return true;
}

// Bounds on one view's field value (SignedDistanceAt times depth / focal, as FieldAt forms it) over
// every point within `radius` of `centre`, when the view certainly sees all those points and
// their pixels interpolate inside the region of interest, where the signed distance is exact;
// false otherwise (no bounds). Between pixel centres of either kind the exact signed distance
// changes by at most 1 a pixel, so its bilinear interpolation changes by at most sqrt(2) per pixel
// of the projection's displacement, which SphereFootprint's radius bounds; the
// camera-frame depth changes by at most the radius. Slack covers the single-precision table and
// the rounding of the products.
bool ViewFieldBounds(const View& v, const Vec3& centre, double radius, double* lo, double* hi) {
  if (!v.pinhole || v.roi.empty()) return false;
  const Vec3 pc = v.camera->CamFromWorld(centre);
  const double z = pc.z();
  Eigen::Vector2d px;
  double r_px;
  if (z - radius <= Camera::kMinDepth || !SphereFootprint(v, centre, pc, radius, &px, &r_px)) {
    return false;
  }
  const double xa = px.x() - r_px, xb = px.x() + r_px, ya = px.y() - r_px, yb = px.y() + r_px;
  // Every point seen (InImage), and SignedDistanceAt's common case for every pixel position in the
  // footprint: the four pixels it blends all inside the region of interest.
  if (!(xa >= -0.5 && ya >= -0.5 && xb < v.width - 0.5 && yb < v.height - 0.5)) return false;
  if (!(xa - v.roi.x >= 0 && ya - v.roi.y >= 0 && xb - v.roi.x < v.roi.width - 1 &&
        yb - v.roi.y < v.roi.height - 1)) {
    return false;
  }
  const double sd = SignedDistanceAt(v, px);
  const double spread = 1.4143 * r_px * (1 + 1e-5) + 1e-4 * (1 + std::abs(sd));
  const double s0 = sd - spread, s1 = sd + spread;
  const double z0 = z - radius, z1 = z + radius;
  const double a = s0 * z0, b = s0 * z1, c = s1 * z0, d = s1 * z1;
  const double inv_focal = 1.0 / v.focal;
  const double slack = 1e-9 * (std::abs(a) + std::abs(b) + std::abs(c) + std::abs(d)) + 1e-12;
  *lo = (std::min(std::min(a, b), std::min(c, d)) - slack) * inv_focal;
  *hi = (std::max(std::max(a, b), std::max(c, d)) + slack) * inv_focal;
  return true;
}

// FieldAt at up to kFieldBatch lattice points at once, `values[p]` for `points[p]`: view after
// view over all the points, which project close together, so that the tables' cache lines are
// shared and the work of different points overlaps. The values are exactly FieldAt's. For the
// strict hull only the largest per-view value counts, and a division costs as much as the rest of
// a view's work: each view's value is first estimated with the focal length's reciprocal (within
// 4 units in the last place of the exact quotient), and the exact quotient is taken only for the
// views whose estimate comes within 1e-12 (relative) of the largest estimate, which always
// include the view of the exact maximum. Before that, the views that cannot be among the
// (tolerance + 1) largest at any of the points are left out (ViewFieldBounds over the sphere
// around the points): near the hull's surface most views see the points well inside their
// silhouettes, and only the one or two whose outlines make that part of the surface decide it
// (on hull_benchmark's masks, 62% of the views of the carving's single points are left out).
constexpr int kFieldBatch = 64;
void FieldBatch(const std::vector<View>& views, const Lattice& l, int tolerance, int min_views,
                double inside_value, const std::array<int, 3>* points, int num_points,
                double* values) {
  const int n = static_cast<int>(views.size());
  if (n > 64 || num_points > kFieldBatch) {
    for (int p = 0; p < num_points; ++p) {
      values[p] = FieldAt(views, l, tolerance, min_views, inside_value, points[p][0], points[p][1],
                          points[p][2]);
    }
    return;
  }
  // Views that cannot decide any of the points: the value there is certainly below the
  // (tolerance + 1)-th largest, which removing them leaves as it is (ViewFieldBounds, over the
  // sphere around the points' box). They certainly see every point, and count as seeing it.
  bool skip[64] = {};
  int num_skipped = 0;
  // Per view, an upper bound of its value at every point (+infinity where it has none).
  double upper[64];
  std::fill(upper, upper + n, std::numeric_limits<double>::infinity());
  if (num_points > 0) {
    std::array<int, 3> box_lo = points[0], box_hi = points[0];
    for (int p = 1; p < num_points; ++p) {
      for (int a = 0; a < 3; ++a) {
        box_lo[a] = std::min(box_lo[a], points[p][a]);
        box_hi[a] = std::max(box_hi[a], points[p][a]);
      }
    }
    const Vec3 centre = l.min + l.spacing * Vec3(0.5 * (box_lo[0] + box_hi[0]) + 0.5,
                                                 0.5 * (box_lo[1] + box_hi[1]) + 0.5,
                                                 0.5 * (box_lo[2] + box_hi[2]) + 0.5);
    const double radius =
        0.5 * l.spacing *
            Vec3(box_hi[0] - box_lo[0], box_hi[1] - box_lo[1], box_hi[2] - box_lo[2]).norm() *
            (1 + 1e-9) +
        1e-9 * l.spacing;
    double lows[64];
    int num_bounded = 0;
    for (int vi = 0; vi < n; ++vi) {
      double lo, hi;
      if (ViewFieldBounds(views[vi], centre, radius, &lo, &hi)) {
        lows[num_bounded++] = lo;
        upper[vi] = hi;
      }
    }
    if (num_bounded > tolerance) {
      double floor_value;
      if (tolerance == 0) {
        floor_value = *std::max_element(lows, lows + num_bounded);
      } else {
        std::nth_element(lows, lows + tolerance, lows + num_bounded, std::greater<double>());
        floor_value = lows[tolerance];
      }
      for (int vi = 0; vi < n; ++vi) {
        if (upper[vi] < floor_value) {  // never for a view without bounds (+infinity)
          skip[vi] = true;
          ++num_skipped;
        }
      }
    }
  }
  // The views evaluated: in view order, or for the strict hull by decreasing upper bound, so
  // that the view that decides a point usually comes first and the views whose bound lies below
  // the value found there are left out at that point (they can be neither its maximum nor
  // unseen). The estimate's margin keeps that exact: it lies below the view's exact value.
  int active[64];
  int m = 0;  // their number
  for (int vi = 0; vi < n; ++vi) {
    if (!skip[vi]) active[m++] = vi;
  }
  if (tolerance == 0) {
    for (int a = 1; a < m; ++a) {  // insertion sort: a handful of views, ties in view order
      const int vi = active[a];
      int b = a;
      for (; b > 0 && upper[active[b - 1]] < upper[vi]; --b) active[b] = active[b - 1];
      active[b] = vi;
    }
  }
  int seen[kFieldBatch];
  int stored[kFieldBatch];
  double largest[kFieldBatch];
  // Per point and evaluated view (point-major, m per point): signed distance times depth, and for
  // the strict hull its estimated quotient (-infinity where the view does not see the point). With
  // a tolerance the first entries of a point hold its views' exact values in view order instead.
  thread_local std::vector<double> products, estimates;
  products.resize(static_cast<size_t>(kFieldBatch) * 64);
  estimates.resize(static_cast<size_t>(kFieldBatch) * 64);
  // The storage's addresses, once: through the thread-local vectors themselves, every store
  // below would look them up again.
  double* const product = products.data();
  double* const estimate = estimates.data();
  for (int p = 0; p < num_points; ++p) {
    seen[p] = num_skipped;
    stored[p] = 0;
    largest[p] = -std::numeric_limits<double>::infinity();
  }
  constexpr double kUnseen = -std::numeric_limits<double>::infinity();
  for (int a = 0; a < m; ++a) {
    const View& v = views[active[a]];
    const double inv_focal = 1.0 / v.focal;
    const double bound = upper[active[a]];
    for (int p = 0; p < num_points; ++p) {
      const size_t at = static_cast<size_t>(p) * m + a;
      if (tolerance == 0 && bound < largest[p] - (1e-12 * std::abs(largest[p]) + 1e-300)) {
        estimate[at] = kUnseen;  // below the maximum; seen, as its bound says
        ++seen[p];
        continue;
      }
      Eigen::Vector2d px;
      double depth;
      if (!ProjectLatticePoint(v, l, points[p][0], points[p][1], points[p][2], &px, &depth)) {
        estimate[at] = kUnseen;
        continue;
      }
      const double x = SignedDistanceAt(v, px) * depth;
      if (tolerance == 0) {
        product[at] = x;
        const double e = x * inv_focal;
        estimate[at] = e;
        largest[p] = std::max(largest[p], e);
      } else {
        product[static_cast<size_t>(p) * m + stored[p]++] = x / v.focal;
      }
      ++seen[p];
    }
  }
  for (int p = 0; p < num_points; ++p) {
    if (seen[p] < min_views) {
      values[p] = -inside_value;
    } else if (seen[p] <= tolerance) {
      values[p] = inside_value;
    } else if (tolerance == 0) {
      const double top = largest[p];
      const double threshold = top - (1e-12 * std::abs(top) + 1e-300);
      double best = kUnseen;
      const size_t row = static_cast<size_t>(p) * m;
      for (int a = 0; a < m; ++a) {
        if (estimate[row + a] >= threshold) {
          best = std::max(best, product[row + a] / views[active[a]].focal);
        }
      }
      values[p] = best;
    } else {
      double* first = &product[static_cast<size_t>(p) * m];
      std::nth_element(first, first + tolerance, first + stored[p], std::greater<double>());
      values[p] = first[tolerance];
    }
  }
}

// Whether lattice point (i, j, k) is occupied: at least min_views views see it and at most
// `tolerance` of them put it on background (the sign of the field above).
bool OccupiedAt(const std::vector<View>& views, const Lattice& l, int tolerance, int min_views,
                int i, int j, int k) {
  int carving = 0, seen = 0;
  for (const View& v : views) {
    Eigen::Vector2d px;
    double depth;
    if (!ProjectLatticePoint(v, l, i, j, k, &px, &depth)) continue;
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
  const Vec3 pc = v.camera->CamFromWorld(centre);
  // Wholly behind the camera's plane: no point of it projects.
  if (pc.z() + radius <= Camera::kMinDepth) return Verdict::kUnseen;
  Eigen::Vector2d px;
  double r_px;
  if (!SphereFootprint(v, centre, pc, radius, &px, &r_px)) return Verdict::kUnknown;
  // Every point of the sphere projects into the square [xa, xb] x [ya, yb].
  const double xa = px.x() - r_px, xb = px.x() + r_px, ya = px.y() - r_px, yb = px.y() + r_px;
  const double w = v.width, h = v.height;
  if (xb < -0.5 || yb < -0.5 || xa >= w - 0.5 || ya >= h - 0.5) return Verdict::kUnseen;
  const bool all_seen = xa >= -0.5 && ya >= -0.5 && xb < w - 0.5 && yb < h - 0.5;
  // The pixels whose signed distances SignedDistanceAt interpolates for a pixel position in the
  // square: the lower corner's column runs from that of xa to that of xb (it is monotonic in
  // the position), the upper one is one more, both clamped to the image as there.
  auto lower = [](double a, int n) {
    return std::max(0, std::min(static_cast<int>(std::min(std::max(a, 0.0), n - 1.0)), n - 2));
  };
  const int x0 = lower(xa, v.width), x1 = std::min(lower(xb, v.width) + 1, v.width - 1);
  const int y0 = lower(ya, v.height), y1 = std::min(lower(yb, v.height) + 1, v.height - 1);
  // A bilinear blend of background pixels (signed distance >= 0.5) is carved, one of
  // foreground pixels (<= -0.5) is not.
  const int64_t fg = v.roi.empty() ? 0 : v.ForegroundIn(x0, y0, x1, y1);
  if (fg == 0) return all_seen ? Verdict::kOutside : Verdict::kUnknown;
  if (fg == static_cast<int64_t>(x1 - x0 + 1) * (y1 - y0 + 1)) {
    return all_seen ? Verdict::kInside : Verdict::kKept;
  }
  return Verdict::kUnknown;
}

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
  struct Sample {  // a lattice point decided on its own: occupied when value < 0
    std::array<int, 3> ijk;
    double value;  // the field there
  };
  std::vector<Cube> inside;     // blocks whose every lattice point is occupied
  std::vector<Sample> samples;  // lattice points evaluated one by one
  std::vector<int64_t> tested;  // per level
  int first_view = 0;           // the view to test first (the one that carved the last block)
};

class Carver {
 public:
  Carver(const std::vector<View>& views, const Lattice& lattice, int tolerance, int min_views,
         bool exhaustive, bool inherit)
      : views_(views),
        l_(lattice),
        tolerance_(tolerance),
        min_views_(min_views),
        exhaustive_(exhaustive),
        inherit_(inherit && views.size() <= 64) {}

  double inside_value() const { return -l_.spacing; }

  // Carves the cube of `size` lattice points per side whose first point is `lo`, at `level`.
  // `parent`: null, or per view what it said of the enclosing block, whose sphere holds this
  // block's; a verdict other than kUnknown holds for every point of this block too and is taken
  // as it is (the carving stays exact; only which blocks are split further changes).
  void Carve(const std::array<int, 3>& lo, int size, int level, BlockOutput* out,
             const Verdict* parent = nullptr) const {
    if (size == 1) {
      ++out->tested[level];
      out->samples.push_back(
          {lo, FieldAt(views_, l_, tolerance_, min_views_, inside_value(), lo[0], lo[1], lo[2])});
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
    // Neighbouring blocks are mostly carved by the same view: start with the one that carved
    // the last block. The outcome does not depend on the order, only the work does.
    Verdict verdicts[64];
    for (int m = 0; m < n; ++m) {
      const int vi = (out->first_view + m) % n;
      const Verdict verdict = parent != nullptr && parent[vi] != Verdict::kUnknown
                                  ? parent[vi]
                                  : ClassifySphere(views_[vi], centre, radius);
      if (inherit_) verdicts[vi] = verdict;
      switch (verdict) {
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
      if (outside > tolerance_ || n - unseen < min_views_) {
        out->first_view = vi;
        return;
      }
    }
    if (may_carve <= tolerance_ && seen >= min_views_) {
      out->inside.push_back({lo, size});
      return;
    }
    const int half = size / 2;
    if (half == 1 && !exhaustive_) {
      BatchPoints(lo, level, out);
      return;
    }
    for (int dz = 0; dz < 2; ++dz) {
      for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
          const std::array<int, 3> c = {lo[0] + dx * half, lo[1] + dy * half, lo[2] + dz * half};
          if (c[0] >= l_.dims[0] || c[1] >= l_.dims[1] || c[2] >= l_.dims[2]) continue;
          Carve(c, half, level + 1, out, inherit_ ? verdicts : nullptr);
        }
      }
    }
  }

 private:
  // The single points of the block of 2 x 2 x 2 at `lo` (level `level`), in the order of the
  // recursion, evaluated together.
  void BatchPoints(const std::array<int, 3>& lo, int level, BlockOutput* out) const {
    std::array<int, 3> points[8];
    int np = 0;
    for (int dz = 0; dz < 2; ++dz) {
      for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
          const std::array<int, 3> c = {lo[0] + dx, lo[1] + dy, lo[2] + dz};
          if (c[0] >= l_.dims[0] || c[1] >= l_.dims[1] || c[2] >= l_.dims[2]) continue;
          points[np++] = c;
        }
      }
    }
    double values[8];
    FieldBatch(views_, l_, tolerance_, min_views_, inside_value(), points, np, values);
    out->tested[level + 1] += np;
    for (int p = 0; p < np; ++p) out->samples.push_back({points[p], values[p]});
  }

  const std::vector<View>& views_;
  const Lattice& l_;
  int tolerance_;
  int min_views_;
  bool exhaustive_;  // single points one at a time (VisualHullOptions::exhaustive_evaluation)
  bool inherit_;     // blocks take their parents' certain verdicts (see Carve)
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
                     int min_views, int block, bool exhaustive, bool inherit) {
  const int levels = Log2(block) + 1;
  const Carver carver(views, lattice, tolerance, min_views, exhaustive, inherit);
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

// The lattice points around the hull: the box of the occupied points grown by one point all
// round, so that the surface closes, with a state per point (the field values, where known, are
// kept beside it in the same layout).
// Point (i, j, k) of the grid is lattice point lo + (i, j, k).
struct HullGrid {
  static constexpr uint8_t kInside = 1;  // occupied (and in a kept component, once filtered)
  static constexpr uint8_t kKnown = 2;   // value holds the field there
  std::array<int, 3> lo = {0, 0, 0};
  std::array<int, 3> dims = {0, 0, 0};
  Vec3 origin = Vec3::Zero();             // position of point (0, 0, 0) (metres)
  double spacing = 1;                     // metres
  std::vector<uint8_t>* state = nullptr;  // dims' product entries, x fastest

  size_t Index(int i, int j, int k) const {
    return static_cast<size_t>(i) + static_cast<size_t>(dims[0]) *
                                        (static_cast<size_t>(j) + static_cast<size_t>(dims[1]) * k);
  }
  Vec3 Position(int i, int j, int k) const { return origin + spacing * Vec3(i, j, k); }
};

// A run of consecutive inside samples along x: samples (i0..i1, j, k) of the grid.
struct Run {
  int i0, i1;
  int row;  // j + dims[1] * k
};

// The connected components of the inside samples (value < 0) of `grid`, whose boundary samples
// are outside: the 6 neighbours along the lattice's edges, the connectivity of marching cubes
// (model/iso_surface.h), so that each component has surfaces of its own. The samples are grouped
// into runs along x, and runs of neighbouring rows joined by union-find: sample i of row (j, k)
// touches sample i of rows (j + 1, k) and (j, k + 1). `runs` gets the runs in scan order and
// `run_component` each run's component, numbered from 0 in order of the components' first run;
// returns the components' sample counts.
std::vector<int64_t> LabelComponents(const HullGrid& grid, std::vector<Run>* runs,
                                     std::vector<int>* run_component) {
  const int nx = grid.dims[0], ny = grid.dims[1], nz = grid.dims[2];
  const int rows = ny * nz;
  // The runs of each chunk of rows in parallel (most of the box is empty, and scanning it is
  // most of the work), then joined in row order: the same list as one pass.
  constexpr int kRowChunk = 1024;
  const int chunks = (rows + kRowChunk - 1) / kRowChunk;
  std::vector<std::vector<Run>> chunk_runs(chunks);
  std::vector<int> row_start(rows + 1, 0);  // first, the runs of each row
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < chunks; ++c) {
    std::vector<Run>& out = chunk_runs[c];
    for (int r = c * kRowChunk; r < std::min(rows, (c + 1) * kRowChunk); ++r) {
      const uint8_t* v = grid.state->data() + static_cast<size_t>(r) * nx;
      const size_t before = out.size();
      int i = 0;
      while (i < nx) {
        // Most of the box is empty: skip it eight points at a time.
        constexpr uint64_t kInsideBits = 0x0101010101010101ull * HullGrid::kInside;
        for (uint64_t word; i + 8 <= nx; i += 8) {
          std::memcpy(&word, v + i, 8);
          if (word & kInsideBits) break;
        }
        while (i < nx && !(v[i] & HullGrid::kInside)) ++i;
        if (i == nx) break;
        const int i0 = i;
        while (i < nx && (v[i] & HullGrid::kInside)) ++i;
        out.push_back({i0, i - 1, r});
      }
      row_start[r] = static_cast<int>(out.size() - before);
    }
  }
  runs->clear();
  size_t total = 0;
  for (const std::vector<Run>& c : chunk_runs) total += c.size();
  runs->reserve(total);
  for (const std::vector<Run>& c : chunk_runs) runs->insert(runs->end(), c.begin(), c.end());
  // Counts to first indices.
  int first = 0;
  for (int r = 0; r < rows; ++r) {
    const int count = row_start[r];
    row_start[r] = first;
    first += count;
  }
  row_start[rows] = first;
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
      const int next[2][2] = {{j + 1, k}, {j, k + 1}};
      for (const auto& nb : next) {
        if (nb[0] >= ny || nb[1] >= nz) continue;
        const int r2 = nb[0] + ny * nb[1];
        // Two sorted lists of disjoint runs: A touches B when they overlap.
        int a = row_start[r], b = row_start[r2];
        while (a < row_start[r + 1] && b < row_start[r2 + 1]) {
          const Run& ra = (*runs)[a];
          const Run& rb = (*runs)[b];
          if (rb.i0 <= ra.i1 && rb.i1 >= ra.i0) join(a, b);
          // Advance the run that ends first.
          if (ra.i1 < rb.i1) {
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
                      const HullSurfaceOptions& so, HullGrid* grid, HullResult* result,
                      std::vector<uint8_t>* row_inside) {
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
  row_inside->assign(static_cast<size_t>(ny) * grid->dims[2], 0);
  for (size_t r = 0; r < runs.size(); ++r) {
    if (keep[run_component[r]]) {
      (*row_inside)[runs[r].row] = 1;
      continue;
    }
    uint8_t* row = grid->state->data() + static_cast<size_t>(runs[r].row) * nx;
    for (int i = runs[r].i0; i <= runs[r].i1; ++i) row[i] &= ~HullGrid::kInside;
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
  SetLattice(lattice, !options.exhaustive_evaluation, &views);
  int tolerance = options.tolerance;
  int min_views = options.min_views;
  result.timings.distance_transforms = Seconds(t);

  // Carving; a tolerant carving may then find the views that disagree with the rest, drop them
  // and carve again strictly with the others.
  t = Clock::now();
  // The outliers are estimated from the blocks and points of the carving, so that carving splits
  // its blocks as the reference does.
  const bool find_outliers = options.reject_outlier_views && options.tolerance > 0;
  CarveOutput carved =
      CarveAll(views, lattice, options.tolerance, min_views, options.top_block_cells,
               options.exhaustive_evaluation, !options.exhaustive_evaluation && !find_outliers);
  if (find_outliers && carved.occupied > 0) {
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
      CarveOutput again = CarveAll(views, lattice, tolerance, min_views, options.top_block_cells,
                                   options.exhaustive_evaluation, !options.exhaustive_evaluation);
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

  // The occupancy of the lattice points around the hull, with one point of margin so that the
  // surface closes, and the field values that the carving computed.
  t = Clock::now();
  // The box of a person at 5 mm holds ~10^7 points; the storage is kept per thread from one call
  // to the next (a capture is carved frame after frame on the same worker), which saves the page
  // faults of a fresh allocation. Only the states are reset; a value counts only where its state
  // says it is known.
  const double kOut = lattice.spacing, kIn = -lattice.spacing;
  thread_local std::vector<uint8_t> thread_state;
  thread_local std::vector<double> thread_value;
  // The calling thread's storage, also inside the parallel loops below.
  std::vector<uint8_t>& grid_state = thread_state;
  std::vector<double>& grid_value = thread_value;
  HullGrid grid;
  for (int a = 0; a < 3; ++a) {
    grid.lo[a] = occ_lo[a] - 1;
    grid.dims[a] = occ_hi[a] - occ_lo[a] + 3;
  }
  grid.origin = lattice.Point(grid.lo[0], grid.lo[1], grid.lo[2]);
  grid.spacing = lattice.spacing;
  const size_t num_points = static_cast<size_t>(grid.dims[0]) * grid.dims[1] * grid.dims[2];
  if (grid_value.capacity() > 4 * num_points + (size_t{1} << 20)) {
    std::vector<double>().swap(grid_value);  // do not hold on to far more than needed
    std::vector<uint8_t>().swap(grid_state);
  }
  if (grid_value.size() < num_points) grid_value.resize(num_points);
  grid_state.resize(num_points);
  grid.state = &grid_state;
  // The states cleared and the blocks' outputs written in parallel: each block's cubes and
  // samples lie inside the block, so no two write the same point.
  constexpr size_t kClearChunk = size_t{1} << 20;
  const int64_t chunks = static_cast<int64_t>((num_points + kClearChunk - 1) / kClearChunk);
#pragma omp parallel for schedule(static)
  for (int64_t c = 0; c < chunks; ++c) {
    const size_t begin = static_cast<size_t>(c) * kClearChunk;
    std::fill(grid_state.begin() + begin,
              grid_state.begin() + std::min(num_points, begin + kClearChunk), uint8_t{0});
  }
#pragma omp parallel for schedule(dynamic, 8)
  for (size_t b = 0; b < outputs.size(); ++b) {
    const BlockOutput& o = outputs[b];
    for (const BlockOutput::Cube& c : o.inside) {
      const int k1 = std::min(c.lo[2] + c.size, lattice.dims[2]);
      const int j1 = std::min(c.lo[1] + c.size, lattice.dims[1]);
      const int i1 = std::min(c.lo[0] + c.size, lattice.dims[0]);
      for (int k = c.lo[2]; k < k1; ++k) {
        for (int j = c.lo[1]; j < j1; ++j) {
          uint8_t* row =
              &grid_state[grid.Index(c.lo[0] - grid.lo[0], j - grid.lo[1], k - grid.lo[2])];
          std::fill(row, row + (i1 - c.lo[0]), HullGrid::kInside);
        }
      }
    }
    for (const BlockOutput::Sample& p : o.samples) {
      const int i = p.ijk[0] - grid.lo[0], j = p.ijk[1] - grid.lo[1], k = p.ijk[2] - grid.lo[2];
      if (i < 0 || j < 0 || k < 0 || i >= grid.dims[0] || j >= grid.dims[1] || k >= grid.dims[2]) {
        continue;  // outside, beyond the margin
      }
      const size_t q = grid.Index(i, j, k);
      grid_state[q] = (p.value < 0 ? HullGrid::kInside : 0) | HullGrid::kKnown;
      grid_value[q] = p.value;
    }
  }
  outputs.clear();
  result.timings.grid = Seconds(t);

  t = Clock::now();
  std::vector<uint8_t> row_inside;  // per row (j + dims[1] * k) of the grid: any point inside
  FilterComponents(views, lattice, options.surface, &grid, &result, &row_inside);
  result.timings.components = Seconds(t);

  // The surface: the cubes of the grid whose corners are not all alike, in scan order; the field
  // at their corners where the carving did not compute it (points decided with a whole block),
  // in parallel; then marching cubes in those cubes only.
  t = Clock::now();
  const int gx = grid.dims[0], gy = grid.dims[1], gz = grid.dims[2];
  std::vector<std::vector<std::array<int, 3>>> layer_cubes(gz - 1);
#pragma omp parallel for schedule(dynamic)
  for (int k = 0; k < gz - 1; ++k) {
    // Eight bytes of padding, so that the words below may read past the row's end.
    std::vector<uint8_t> any(gx + 8, 0), all(gx + 8, 0);
    for (int j = 0; j + 1 < gy; ++j) {
      if (!(row_inside[j + gy * k] | row_inside[j + 1 + gy * k] | row_inside[j + gy * (k + 1)] |
            row_inside[j + 1 + gy * (k + 1)])) {
        continue;
      }
      const uint8_t* r[4] = {&grid_state[grid.Index(0, j, k)], &grid_state[grid.Index(0, j + 1, k)],
                             &grid_state[grid.Index(0, j, k + 1)],
                             &grid_state[grid.Index(0, j + 1, k + 1)]};
      for (int i = 0; i < gx; ++i) {
        any[i] = (r[0][i] | r[1][i] | r[2][i] | r[3][i]) & HullGrid::kInside;
        all[i] = r[0][i] & r[1][i] & r[2][i] & r[3][i] & HullGrid::kInside;
      }
      // Cube i is mixed when (any[i] | any[i + 1]) and not (all[i] & all[i + 1]): eight cubes a
      // word (the flags are 0 or kInside, 1, in the low bit of each byte), in the order of i.
      static_assert(HullGrid::kInside == 1, "the flags are the bytes' low bits");
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
      constexpr uint64_t kLowBits = 0x0101010101010101ull;
      for (int i = 0; i + 1 < gx; i += 8) {
        uint64_t a0, a1, l0, l1;
        std::memcpy(&a0, &any[i], 8);
        std::memcpy(&a1, &any[i + 1], 8);
        std::memcpy(&l0, &all[i], 8);
        std::memcpy(&l1, &all[i + 1], 8);
        uint64_t mixed = (a0 | a1) & ~(l0 & l1) & kLowBits;
        const int left = gx - 1 - i;  // cubes from i to the row's last
        if (left < 8) mixed &= (uint64_t{1} << (8 * left)) - 1;
        while (mixed != 0) {
          const int b = __builtin_ctzll(mixed) / 8;
          layer_cubes[k].push_back({i + b, j, k});
          mixed &= mixed - 1;
        }
      }
#else
      for (int i = 0; i + 1 < gx; ++i) {
        if ((any[i] | any[i + 1]) && !(all[i] & all[i + 1])) layer_cubes[k].push_back({i, j, k});
      }
#endif
    }
  }
  constexpr uint8_t kQueued = 4;  // in a batch, the field not yet there
  if (!options.exhaustive_evaluation) {
    // The cubes of layer k have their corners on the point layers k and k + 1, so the even
    // layers' cubes, and then the odd ones', touch disjoint points: each pass fills the field
    // where it is missing on every thread, with no list and no race.
    for (int parity = 0; parity < 2; ++parity) {
#pragma omp parallel for schedule(dynamic)
      for (int k = parity; k < gz - 1; k += 2) {
        // The missing corners in batches, in the order the cubes meet them.
        std::array<int, 3> points[kFieldBatch];
        size_t where[kFieldBatch];
        double values[kFieldBatch];
        int np = 0;
        auto flush = [&] {
          FieldBatch(views, lattice, tolerance, min_views, kIn, points, np, values);
          for (int p = 0; p < np; ++p) {
            grid_value[where[p]] = values[p];
            grid_state[where[p]] =
                static_cast<uint8_t>((grid_state[where[p]] & ~kQueued) | HullGrid::kKnown);
          }
          np = 0;
        };
        for (const std::array<int, 3>& q : layer_cubes[k]) {
          for (int c = 0; c < 8; ++c) {
            const int i = q[0] + (c & 1), j = q[1] + ((c >> 1) & 1), kk = q[2] + (c >> 2);
            const size_t at = grid.Index(i, j, kk);
            if (grid_state[at] & (HullGrid::kKnown | kQueued)) continue;
            grid_state[at] |= kQueued;
            points[np] = {grid.lo[0] + i, grid.lo[1] + j, grid.lo[2] + kk};
            where[np] = at;
            if (++np == kFieldBatch) flush();
          }
        }
        if (np > 0) flush();
      }
    }
  }
  size_t num_cubes = 0;
  for (const auto& layer : layer_cubes) num_cubes += layer.size();
  std::vector<std::array<int, 3>> cubes;
  cubes.reserve(num_cubes);
  for (const auto& layer : layer_cubes) cubes.insert(cubes.end(), layer.begin(), layer.end());
  layer_cubes.clear();
  if (options.exhaustive_evaluation) {
    // One list of the missing corners, then the field there in parallel.
    std::vector<size_t> missing;
    for (const std::array<int, 3>& q : cubes) {
      for (int c = 0; c < 8; ++c) {
        const size_t at = grid.Index(q[0] + (c & 1), q[1] + ((c >> 1) & 1), q[2] + (c >> 2));
        if (grid_state[at] & (HullGrid::kKnown | kQueued)) continue;
        grid_state[at] |= kQueued;
        missing.push_back(at);
      }
    }
    const int64_t num_missing = static_cast<int64_t>(missing.size());
#pragma omp parallel for schedule(static)
    for (int64_t m = 0; m < num_missing; ++m) {
      const size_t at = missing[m];
      const int i = static_cast<int>(at % gx), j = static_cast<int>((at / gx) % gy),
                k = static_cast<int>(at / (static_cast<size_t>(gx) * gy));
      grid_value[at] = FieldAt(views, lattice, tolerance, min_views, kIn, grid.lo[0] + i,
                               grid.lo[1] + j, grid.lo[2] + k);
      grid_state[at] = static_cast<uint8_t>((grid_state[at] & ~kQueued) | HullGrid::kKnown);
    }
  }
  SampleLattice sample_lattice;
  sample_lattice.origin = grid.origin;
  sample_lattice.spacing = grid.spacing;
  sample_lattice.dims = grid.dims;
  // The state decides the side (a point of a dropped component is outside whatever its field),
  // the field the vertices' places; both agree elsewhere, the carving being exact.
  const SampleFieldFn field = [&](int i, int j, int k) {
    const size_t at = grid.Index(i, j, k);
    const double v = grid_value[at];
    if (grid_state[at] & HullGrid::kInside) return std::min(v, -1e-12 * lattice.spacing);
    return v < 0 ? kOut : v;
  };
  // The field reads shared state only, so the slabs may march on every thread the carving had
  // (one, when called inside a parallel region).
  MOCAP_ASSIGN_OR_RETURN(TriMesh mesh,
                         ExtractIsoSurfaceInCubes(sample_lattice, cubes, field, 0.0, {},
                                                  omp_in_parallel() ? 1 : omp_get_max_threads(),
                                                  IsoSurfaceMethod::kCubes));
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
  VolumeAndArea(result.mesh, &result.volume, &result.area);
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
  MOCAP_ASSIGN_OR_RETURN(std::vector<View> views, MakeViews(cameras, masks));
  SetLattice(l, false, &views);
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
        row[i] = OccupiedAt(views, l, options.tolerance, options.min_views, i, j, k) ? 1 : 0;
        count += row[i];
      }
    }
  }
  r.occupied_cells = count;
  r.seconds = Seconds(t_start);
  return r;
}

}  // namespace mocap
