#include "recon/fit/silhouette_score.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "recon/raycast/ray_caster.h"

namespace mocap {
namespace {

// Projected vertices farther than this from the image origin (pixels) are treated as not
// projecting: they come from points grazing the camera plane, and their coordinates would
// overflow the rasteriser's fixed-point arithmetic.
constexpr double kMaxPixelCoordinate = 1e6;

// Distances to the nearest observed contour pixel over a whole image (CV_32FC1), computed on
// first use.
struct LazyDistance {
  std::once_flag once;
  cv::Mat map;
};

// One view at one resolution.
struct Level {
  Camera camera;
  int scale = 1;  // full-res pixels per pixel of this level
  cv::Mat mask;   // CV_8UC1, 0 / 255
  // CV_32FC1 over `dist_box`: distance to the nearest contour pixel, computed the first time a
  // contour distance is asked for (an overlap-only score needs none). At full resolution the box
  // is the foreground's box with a margin (kContourMargin), where the model's outline lies for
  // any pose near the observed one; a pixel outside it reads `dist_full`, the whole image's
  // transform, computed the first time one is asked for. Both hold the exact distances.
  std::shared_ptr<LazyDistance> dist_contour;
  cv::Rect dist_box;
  std::shared_ptr<LazyDistance> dist_full;
  std::vector<Eigen::Vector2i> contour;  // every contour pixel (x, y), raster order
  cv::Rect fg_box;                       // bounding box of the foreground, empty when none
};

// Margin (pixels) around the foreground's box of the full-resolution contour distances computed
// up front.
constexpr int kContourMargin = 64;

// Whether pixel (x, y) of a 0 / nonzero mask is foreground with a background 4-neighbour
// (outside the image is background).
inline bool IsContour(const cv::Mat& m, int x, int y) {
  const uint8_t* row = m.ptr<uint8_t>(y);
  if (!row[x]) return false;
  if (x == 0 || x == m.cols - 1 || y == 0 || y == m.rows - 1) return true;
  return !row[x - 1] || !row[x + 1] || !m.ptr<uint8_t>(y - 1)[x] || !m.ptr<uint8_t>(y + 1)[x];
}

// The contour pixels of `mask`, all inside `box` (the foreground's bounding box), raster order.
std::vector<Eigen::Vector2i> ContourPixels(const cv::Mat& mask, const cv::Rect& box) {
  std::vector<Eigen::Vector2i> out;
  for (int y = box.y; y < box.y + box.height; ++y) {
    for (int x = box.x; x < box.x + box.width; ++x) {
      if (IsContour(mask, x, y)) out.emplace_back(x, y);
    }
  }
  return out;
}

// Distance of every pixel to the nearest zero pixel of `sources` (CV_8UC1); `fallback` everywhere
// when there is none (the precise transform's answer would be meaningless then).
cv::Mat DistanceToZeros(const cv::Mat& sources, float fallback) {
  if (cv::countNonZero(sources) == static_cast<int>(sources.total())) {
    return cv::Mat(sources.size(), CV_32FC1, cv::Scalar(fallback));
  }
  cv::Mat dist;
  cv::distanceTransform(sources, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
  return dist;
}

// The search-resolution mask: a coarse pixel is foreground when at least half of its
// scale x scale block (cut off by the image border) is.
cv::Mat DownscaleMask(const cv::Mat& mask, int scale, int width, int height, const cv::Rect& fg) {
  // Blocks outside the foreground's box count no foreground: only the blocks over it are
  // counted, each block's pixels without a division per pixel.
  cv::Mat out(height, width, CV_8UC1, cv::Scalar(0));
  if (fg.empty()) return out;
  const int bx0 = fg.x / scale, bx1 = std::min(width - 1, (fg.x + fg.width - 1) / scale);
  const int by0 = fg.y / scale, by1 = std::min(height - 1, (fg.y + fg.height - 1) / scale);
  std::vector<int> count(width, 0);
  for (int by = by0; by <= by1; ++by) {
    std::fill(count.begin() + bx0, count.begin() + bx1 + 1, 0);
    const int y_lo = by * scale, y_hi = std::min(mask.rows, (by + 1) * scale);
    for (int y = std::max(y_lo, fg.y); y < std::min(y_hi, fg.y + fg.height); ++y) {
      const uint8_t* row = mask.ptr<uint8_t>(y);
      for (int bx = bx0; bx <= bx1; ++bx) {
        const int x_lo = std::max(bx * scale, fg.x);
        const int x_hi = std::min((bx + 1) * scale, fg.x + fg.width);
        int c = 0;
        for (int x = x_lo; x < x_hi; ++x) c += row[x] ? 1 : 0;
        count[bx] += c;
      }
    }
    uint8_t* o = out.ptr<uint8_t>(by);
    for (int bx = bx0; bx <= bx1; ++bx) {
      const int total = (y_hi - y_lo) * (std::min(mask.cols, (bx + 1) * scale) - bx * scale);
      o[bx] = 2 * count[bx] >= total ? 255 : 0;
    }
  }
  return out;
}

// Distances to the contour pixels over `box` of an image of `size` (exact: every contour pixel
// lies inside the box).
cv::Mat ContourDistances(const std::vector<Eigen::Vector2i>& contour, const cv::Size& size,
                         const cv::Rect& box) {
  cv::Mat sources(box.size(), CV_8UC1, cv::Scalar(255));
  for (const Eigen::Vector2i& p : contour) sources.at<uint8_t>(p.y() - box.y, p.x() - box.x) = 0;
  const float diagonal = static_cast<float>(std::hypot(size.width, size.height));
  return DistanceToZeros(sources, diagonal);
}

Level MakeLevel(const Camera& camera, const cv::Mat& mask01, int scale) {
  Level L;
  L.camera = camera;
  L.scale = scale;
  L.mask = mask01;
  L.fg_box = cv::boundingRect(mask01);
  L.contour = ContourPixels(mask01, L.fg_box);
  const cv::Rect image(0, 0, mask01.cols, mask01.rows);
  L.dist_box = image;
  if (scale == 1 && !L.contour.empty()) {
    L.dist_box =
        cv::Rect(L.fg_box.x - kContourMargin, L.fg_box.y - kContourMargin,
                 L.fg_box.width + 2 * kContourMargin, L.fg_box.height + 2 * kContourMargin) &
        image;
  }
  L.dist_contour = std::make_shared<LazyDistance>();
  L.dist_full = std::make_shared<LazyDistance>();
  return L;
}

// The contour distances over the level's dist_box (computed on first use).
const cv::Mat& ContourDistancesInBox(const Level& L) {
  std::call_once(L.dist_contour->once, [&L] {
    L.dist_contour->map = ContourDistances(L.contour, L.mask.size(), L.dist_box);
  });
  return L.dist_contour->map;
}

// Distance from full pixel (x, y) of the level to the nearest contour pixel.
float ContourDistanceOutsideBox(const Level& L, int x, int y) {
  std::call_once(L.dist_full->once, [&L] {
    L.dist_full->map =
        ContourDistances(L.contour, L.mask.size(), cv::Rect(0, 0, L.mask.cols, L.mask.rows));
  });
  return L.dist_full->map.at<float>(y, x);
}

// Bilinear sample of a CV_32FC1 image at (x, y) in its pixel coordinates, clamped to the
// outermost pixel centres; *excess gets the distance from (x, y) to the clamped point.
double Bilinear(const cv::Mat& img, double x, double y, double* excess) {
  const double cx = std::clamp(x, 0.0, img.cols - 1.0);
  const double cy = std::clamp(y, 0.0, img.rows - 1.0);
  *excess = std::hypot(x - cx, y - cy);
  int x0 = static_cast<int>(cx), y0 = static_cast<int>(cy);
  x0 = std::min(x0, img.cols - 2);
  y0 = std::min(y0, img.rows - 2);
  const double fx = cx - x0, fy = cy - y0;
  const float* r0 = img.ptr<float>(y0);
  const float* r1 = img.ptr<float>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) +
         fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

}  // namespace

Status SilhouetteTargetOptions::Validate() const {
  if (search_scale < 1 || search_scale > 16) {
    return InvalidArgument("silhouette target options: search_scale = " +
                           std::to_string(search_scale) + " is not in [1, 16]");
  }
  if (boundary_stride < 1 || boundary_stride > 1000) {
    return InvalidArgument("silhouette target options: boundary_stride = " +
                           std::to_string(boundary_stride) + " is not in [1, 1000]");
  }
  if (!(contour_weight >= 0.0) || !std::isfinite(contour_weight)) {
    return InvalidArgument("silhouette target options: contour_weight = " +
                           FormatNumber(contour_weight) + " is not a finite value >= 0");
  }
  if (renderer != ModelMaskRenderer::kRaster && renderer != ModelMaskRenderer::kEmbree) {
    return InvalidArgument("silhouette target options: unknown renderer");
  }
  return Status::Ok();
}

Camera DownscaleCamera(const Camera& camera, double scale) {
  Camera c = camera;
  c.width = static_cast<int>(std::ceil(camera.width / scale - 1e-9));
  c.height = static_cast<int>(std::ceil(camera.height / scale - 1e-9));
  c.K(0, 0) = camera.K(0, 0) / scale;
  c.K(0, 1) = camera.K(0, 1) / scale;
  c.K(1, 1) = camera.K(1, 1) / scale;
  c.K(0, 2) = (camera.K(0, 2) + 0.5) / scale - 0.5;
  c.K(1, 2) = (camera.K(1, 2) + 0.5) / scale - 0.5;
  return c;
}

// ---------------------------------------------------------------------------------------------
// SilhouetteTarget

struct SilhouetteTarget::Impl {
  struct View {
    Level full;
    Level search;
    // CV_32FC1 (H+2) x (W+2), the image with a one-pixel background border: distances to the
    // foreground and to the background. Computed on first use (DistanceToForeground or
    // DistanceToBackground, once per view): the shape fit needs them, scoring and the pose
    // refinement do not, and they are two thirds of the cost of Create.
    mutable cv::Mat dist_fg;
    mutable cv::Mat dist_bg;
    std::vector<Eigen::Vector2d> boundary;
    double diagonal = 0;  // full-res image diagonal, pixels
  };
  SilhouetteTargetOptions options;
  std::vector<View> views;
  std::unique_ptr<std::once_flag[]> distances_once;  // one per view

  // The distance images of view v, computed once, whichever thread asks first.
  const View& WithDistances(int v) const {
    const View& view = views[v];
    std::call_once(distances_once[v], [&view] {
      cv::Mat padded_fg;  // foreground with a background border
      cv::copyMakeBorder(view.full.mask, padded_fg, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
      view.dist_fg = DistanceToZeros(padded_fg == 0, static_cast<float>(view.diagonal));
      view.dist_bg = DistanceToZeros(padded_fg, 0.0f);
    });
    return view;
  }
};

const SilhouetteTarget::Impl& TargetImpl(const SilhouetteTarget& target) { return *target.impl_; }

SilhouetteTarget::SilhouetteTarget(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}

Result<SilhouetteTarget> SilhouetteTarget::Create(const std::vector<Camera>& cameras,
                                                  const std::vector<cv::Mat>& masks,
                                                  const SilhouetteTargetOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  if (cameras.empty()) return InvalidArgument("silhouette target: no cameras");
  if (cameras.size() != masks.size()) {
    return InvalidArgument("silhouette target: " + std::to_string(cameras.size()) +
                           " cameras but " + std::to_string(masks.size()) + " masks");
  }
  for (size_t v = 0; v < cameras.size(); ++v) {
    MOCAP_RETURN_IF_ERROR(cameras[v].Validate());
    const cv::Mat& m = masks[v];
    if (m.empty()) return InvalidArgument(CameraLabel(cameras, v) + ": the mask is empty");
    if (m.type() != CV_8UC1) {
      return InvalidArgument(CameraLabel(cameras, v) + ": mask type " + cv::typeToString(m.type()) +
                             " is not CV_8UC1 (8-bit, one channel)");
    }
    if (m.cols != cameras[v].width || m.rows != cameras[v].height) {
      return InvalidArgument(CameraLabel(cameras, v) + ": mask size " + std::to_string(m.cols) +
                             "x" + std::to_string(m.rows) + " does not match the calibration's " +
                             std::to_string(cameras[v].width) + "x" +
                             std::to_string(cameras[v].height));
    }
  }

  auto impl = std::make_shared<Impl>();
  impl->options = options;
  impl->views.resize(cameras.size());
  impl->distances_once = std::make_unique<std::once_flag[]>(cameras.size());
  std::vector<std::string> errors(cameras.size());
  const int n = static_cast<int>(cameras.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (int v = 0; v < n; ++v) {
    try {
      Impl::View& view = impl->views[v];
      const Camera& cam = cameras[v];
      cv::Mat mask01 = masks[v] != 0;  // 0 / 255
      view.diagonal = std::hypot(cam.width, cam.height);
      view.full = MakeLevel(cam, mask01, 1);
      if (options.search_scale == 1) {
        view.search = view.full;
      } else {
        const Camera small = DownscaleCamera(cam, options.search_scale);
        view.search = MakeLevel(small,
                                DownscaleMask(mask01, options.search_scale, small.width,
                                              small.height, view.full.fg_box),
                                options.search_scale);
      }
      const auto& contour = view.full.contour;
      for (size_t i = 0; i < contour.size(); i += options.boundary_stride) {
        view.boundary.push_back(contour[i].cast<double>());
      }
    } catch (const cv::Exception& e) {
      errors[v] = CameraLabel(cameras, v) + ": " + e.what();
    }
  }
  for (const std::string& e : errors) {
    if (!e.empty()) return Internal("silhouette target: " + e);
  }
  return SilhouetteTarget(std::move(impl));
}

int SilhouetteTarget::num_views() const { return static_cast<int>(impl_->views.size()); }
const SilhouetteTargetOptions& SilhouetteTarget::options() const { return impl_->options; }
const Camera& SilhouetteTarget::camera(int v) const { return impl_->views[v].full.camera; }
const cv::Mat& SilhouetteTarget::mask(int v) const { return impl_->views[v].full.mask; }
const Camera& SilhouetteTarget::search_camera(int v) const { return impl_->views[v].search.camera; }
const cv::Mat& SilhouetteTarget::search_mask(int v) const { return impl_->views[v].search.mask; }

double SilhouetteTarget::DistanceToForeground(int v, const Eigen::Vector2d& px) const {
  double excess = 0;
  const double d = Bilinear(impl_->WithDistances(v).dist_fg, px.x() + 1.0, px.y() + 1.0, &excess);
  return d + excess;
}

double SilhouetteTarget::DistanceToBackground(int v, const Eigen::Vector2d& px) const {
  double excess = 0;
  const double d = Bilinear(impl_->WithDistances(v).dist_bg, px.x() + 1.0, px.y() + 1.0, &excess);
  return excess > 0 ? 0.0 : d;
}

const std::vector<Eigen::Vector2d>& SilhouetteTarget::BoundaryPixels(int v) const {
  return impl_->views[v].boundary;
}

// ---------------------------------------------------------------------------------------------
// Scoring

namespace {

// The undirected edges of a mesh and the faces on each, for filling silhouettes from their
// contours. A face on edge (v0, v1) has sign +1 where it runs v0 -> v1 and -1 where it runs
// v1 -> v0. Edges with two faces of opposite signs (every edge of a closed, consistently
// oriented mesh) are `pairs`: face f0 runs v0 -> v1, f1 the other way. Other edges (boundary,
// non-manifold or inconsistently oriented) are listed with all their faces.
struct EdgeTopology {
  struct Pair {
    int v0, v1, f0, f1;
  };
  Faces3 faces;  // the mesh's F, to recognise the same topology again
  std::vector<Pair> pairs;
  // Other edges: vertices, and faces offset[k] .. offset[k + 1] - 1 with their signs.
  std::vector<int> other_v0, other_v1, other_offset, other_face;
  std::vector<int8_t> other_sign;
};

void BuildEdgeTopology(const Faces3& F, EdgeTopology* topo) {
  struct HalfEdge {
    int a, b, face;
    int8_t sign;
  };
  std::vector<HalfEdge> half;
  half.reserve(3 * F.rows());
  for (int f = 0; f < F.rows(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int i = F(f, k), j = F(f, (k + 1) % 3);
      if (i == j) continue;  // a collapsed edge bounds nothing
      half.push_back(i < j ? HalfEdge{i, j, f, 1} : HalfEdge{j, i, f, -1});
    }
  }
  std::sort(half.begin(), half.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.a != y.a ? x.a < y.a : x.b != y.b ? x.b < y.b : x.face < y.face;
  });
  *topo = EdgeTopology();
  topo->faces = F;
  topo->other_offset.push_back(0);
  for (size_t i = 0; i < half.size();) {
    size_t j = i + 1;
    while (j < half.size() && half[j].a == half[i].a && half[j].b == half[i].b) ++j;
    if (j - i == 2 && half[i].sign != half[i + 1].sign) {
      const HalfEdge& forward = half[i].sign > 0 ? half[i] : half[i + 1];
      const HalfEdge& backward = half[i].sign > 0 ? half[i + 1] : half[i];
      topo->pairs.push_back({half[i].a, half[i].b, forward.face, backward.face});
    } else {
      topo->other_v0.push_back(half[i].a);
      topo->other_v1.push_back(half[i].b);
      for (size_t k = i; k < j; ++k) {
        topo->other_face.push_back(half[k].face);
        topo->other_sign.push_back(half[k].sign);
      }
      topo->other_offset.push_back(static_cast<int>(topo->other_face.size()));
    }
    i = j;
  }
}

}  // namespace

struct SilhouetteScratch::Impl {
  // Vertices of the current level in 1/256 pixels; px = kNotProjected where a vertex does not
  // project.
  std::vector<int32_t> px, py;
  bool all_projected = false;
  std::vector<uint8_t> front;    // per face: projects, and faces the camera
  EdgeTopology topology;         // of the last mesh (kRaster with culling)
  std::vector<int32_t> winding;  // per pixel of the current level: winding-number steps
  std::vector<int> faces;        // faces to draw (kRaster without culling)
  // Model masks, one per resolution, kept all zero between views (only the drawn box is
  // cleared after use, not the whole image).
  cv::Mat model[2];
  // Model contour pixels over the comparison box, their squared distance transform and its
  // working space.
  std::vector<uint8_t> sources;
  std::vector<int32_t> column, squared;
  std::vector<int> hull;
  std::vector<double> bounds;
  std::vector<Eigen::Vector2i> model_contour;
  // kEmbree: a scene of the last mesh's topology, refitted for new vertex positions.
  std::unique_ptr<RayCaster> caster;
  Faces3 caster_faces;
  std::vector<Ray> rays;
  std::vector<int> ray_pixel;  // y * width + x of each ray
  std::vector<RayHit> hits;
};

SilhouetteScratch::SilhouetteScratch() : impl_(std::make_unique<Impl>()) {}
SilhouetteScratch::~SilhouetteScratch() = default;
SilhouetteScratch::Impl& ScratchImpl(SilhouetteScratch* scratch) { return *scratch->impl_; }

namespace {

using ScratchData = SilhouetteScratch::Impl;

// Projected vertices are snapped to a fixed-point grid of 1/256 pixel, so that the rasteriser's
// inner loops are integer arithmetic (exact edge tests, no floor/ceil): the silhouette then
// differs from exact pixel-centre sampling only at centres within 1/256 px of an edge. With
// |coordinates| < 1e6 px < 2^20 the edge functions stay below 2^58 in 64 bits.
constexpr int kSubpixelBits = 8;
constexpr double kSubpixelScale = 1 << kSubpixelBits;
constexpr int32_t kSubpixelRound = (1 << kSubpixelBits) - 1;
constexpr int32_t kNotProjected = INT32_MIN;

// floor(a / b) for b > 0.
inline int64_t FloorDiv(int64_t a, int64_t b) {
  const int64_t q = a / b;
  return (a % b != 0 && a < 0) ? q - 1 : q;
}

inline bool SameTopology(const Faces3& cached, const TriMesh& mesh) {
  return cached.rows() == mesh.F.rows() &&
         std::memcmp(cached.data(), mesh.F.data(), sizeof(int) * mesh.F.size()) == 0;
}

// Projects the mesh's vertices into the level (the model of Camera::Project, fixed-point
// output); returns the integer box of pixel centres that the projected vertices span, clipped to
// the image (empty when none).
cv::Rect ProjectVertices(const Level& L, const TriMesh& mesh, ScratchData* s) {
  const int nv = mesh.num_vertices();
  s->px.resize(nv);
  s->py.resize(nv);
  const Camera& c = L.camera;
  const double r00 = c.R(0, 0), r01 = c.R(0, 1), r02 = c.R(0, 2), t0 = c.T[0];
  const double r10 = c.R(1, 0), r11 = c.R(1, 1), r12 = c.R(1, 2), t1 = c.T[1];
  const double r20 = c.R(2, 0), r21 = c.R(2, 1), r22 = c.R(2, 2), t2 = c.T[2];
  const double fx = c.K(0, 0), skew = c.K(0, 1), cx = c.K(0, 2), fy = c.K(1, 1), cy = c.K(1, 2);
  const double k1 = c.dist[0], k2 = c.dist[1], p1 = c.dist[2], p2 = c.dist[3], k3 = c.dist[4];
  const bool distorted = !(c.dist.array() == 0.0).all();
  int32_t x_lo = INT32_MAX, x_hi = INT32_MIN, y_lo = INT32_MAX, y_hi = INT32_MIN;
  int projected = 0;
  const double* V = mesh.V.data();
  for (int i = 0; i < nv; ++i) {
    const double* p = V + 3 * i;
    const double z = r20 * p[0] + r21 * p[1] + r22 * p[2] + t2;
    const double iz = 1.0 / z;
    double x = (r00 * p[0] + r01 * p[1] + r02 * p[2] + t0) * iz;
    double y = (r10 * p[0] + r11 * p[1] + r12 * p[2] + t1) * iz;
    if (distorted) {
      const double r2 = x * x + y * y;
      const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
      const double xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
      y = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
      x = xd;
    }
    const double u = fx * x + skew * y + cx, v = fy * y + cy;
    // NaN fails every comparison, so it does not project either.
    if (z > Camera::kMinDepth && std::abs(u) < kMaxPixelCoordinate &&
        std::abs(v) < kMaxPixelCoordinate) {
      // Truncation, not rounding: any consistent snapping within 1/256 px will do.
      const int32_t X = static_cast<int32_t>(u * kSubpixelScale);
      const int32_t Y = static_cast<int32_t>(v * kSubpixelScale);
      s->px[i] = X;
      s->py[i] = Y;
      x_lo = std::min(x_lo, X);
      x_hi = std::max(x_hi, X);
      y_lo = std::min(y_lo, Y);
      y_hi = std::max(y_hi, Y);
      ++projected;
    } else {
      s->px[i] = kNotProjected;
      s->py[i] = kNotProjected;
    }
  }
  s->all_projected = projected == nv;
  if (x_lo > x_hi) return cv::Rect();
  // Pixels from floor(min) to ceil(max) hold every pixel centre inside a projected face, and
  // the first centre right of every edge crossing.
  const int x0 = std::max(0, x_lo >> kSubpixelBits);
  const int x1 = std::min(L.mask.cols - 1, (x_hi + kSubpixelRound) >> kSubpixelBits);
  const int y0 = std::max(0, y_lo >> kSubpixelBits);
  const int y1 = std::min(L.mask.rows - 1, (y_hi + kSubpixelRound) >> kSubpixelBits);
  if (x0 > x1 || y0 > y1) return cv::Rect();
  return cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
}

// Doubled signed area of face f in fixed point; negative when it faces the camera (with +Y down
// in the image, a face counter-clockwise seen from outside turns clockwise there).
inline int64_t FaceArea2(const int* F, const int32_t* px, const int32_t* py, int f) {
  const int a = F[3 * f], b = F[3 * f + 1], c = F[3 * f + 2];
  return (static_cast<int64_t>(px[b]) - px[a]) * (static_cast<int64_t>(py[c]) - py[a]) -
         (static_cast<int64_t>(py[b]) - py[a]) * (static_cast<int64_t>(px[c]) - px[a]);
}

inline bool FaceProjects(const int* F, const int32_t* px, int f) {
  return (px[F[3 * f]] != kNotProjected) & (px[F[3 * f + 1]] != kNotProjected) &
         (px[F[3 * f + 2]] != kNotProjected);
}

// The silhouette of the camera-facing faces, filled from its contour. The faces facing the
// camera form a 2-chain whose boundary is the set of edges where the net count of facing faces
// (signed by the direction in which they run along the edge) is not zero: between a facing and
// a turned-away face on a closed mesh, the silhouette's outline and the outlines of
// self-occlusions. The number of facing faces over a pixel centre is the winding number of that
// boundary around it, so the centres that facing faces cover are those of nonzero winding: for
// each contour edge, the rows it crosses (half-open in y) step the winding at the first pixel
// centre right of the crossing, and a prefix sum along each row gives the winding. Facing faces
// all wind the same way, so the winding is their count and never cancels. The work is one
// branch-light pass over the faces and the edges and then only the contour, instead of a
// bounding box and edge tests per face, most of which cover no pixel centre at the search
// resolution (fit_benchmark: about 3 times faster).
void FillFromContour(const TriMesh& mesh, const cv::Rect& box, ScratchData* s, cv::Mat* m) {
  const int nf = mesh.num_faces();
  const int* F = mesh.F.data();
  const int32_t* px = s->px.data();
  const int32_t* py = s->py.data();
  s->front.resize(nf);
  if (s->all_projected) {
    for (int f = 0; f < nf; ++f) s->front[f] = FaceArea2(F, px, py, f) < 0;
  } else {
    for (int f = 0; f < nf; ++f) {
      s->front[f] = FaceProjects(F, px, f) && FaceArea2(F, px, py, f) < 0;
    }
  }
  const EdgeTopology& topo = s->topology;
  const int width = m->cols, height = m->rows;
  if (s->winding.size() != static_cast<size_t>(width) * height) {
    s->winding.assign(static_cast<size_t>(width) * height, 0);
  }
  int32_t* winding = s->winding.data();
  // Edge a -> b, `count` times in the chain.
  auto add_crossings = [&](int a, int b, int count) {
    // Going down the image the chain steps the winding by +count, going up by -count (any
    // consistent sign will do: only zero or not matters).
    if (py[a] == py[b]) return;  // horizontal: crosses no row
    if (py[a] > py[b]) {
      std::swap(a, b);
      count = -count;
    }
    const int64_t ax = px[a], ay = py[a], dx = static_cast<int64_t>(px[b]) - ax,
                  dy = static_cast<int64_t>(py[b]) - ay;
    // Rows whose centre y * 256 lies in [ay, by).
    const int r0 = std::max(0, static_cast<int>((ay + kSubpixelRound) >> kSubpixelBits));
    const int r1 =
        std::min(height - 1, static_cast<int>((py[b] + kSubpixelRound) >> kSubpixelBits) - 1);
    for (int r = r0; r <= r1; ++r) {
      const int64_t cross =
          ax + FloorDiv(((static_cast<int64_t>(r) << kSubpixelBits) - ay) * dx, dy);
      // First centre strictly right of the crossing: x * 256 >= floor(crossing) + 1.
      const int64_t first = (cross + (1 << kSubpixelBits)) >> kSubpixelBits;
      if (first >= width) continue;
      winding[static_cast<size_t>(r) * width + std::max<int64_t>(0, first)] += count;
    }
  };
  const uint8_t* front = s->front.data();
  // A pair is on the contour when exactly one of its faces faces the camera: count +1 if it is
  // f0 (running v0 -> v1), -1 if f1.
  for (const EdgeTopology::Pair& e : topo.pairs) {
    if (front[e.f0] != front[e.f1]) add_crossings(e.v0, e.v1, front[e.f0] ? 1 : -1);
  }
  for (size_t k = 0; k + 1 < topo.other_offset.size(); ++k) {
    int count = 0;
    for (int i = topo.other_offset[k]; i < topo.other_offset[k + 1]; ++i) {
      count += topo.other_sign[i] * front[topo.other_face[i]];
    }
    if (count != 0) add_crossings(topo.other_v0[k], topo.other_v1[k], count);
  }
  // Crossings lie within the projected vertices' box (and one past its right end).
  const int x_end = std::min(width - 1, box.x + box.width);
  for (int r = box.y; r < box.y + box.height; ++r) {
    int32_t* w = winding + static_cast<size_t>(r) * width;
    uint8_t* row = m->ptr<uint8_t>(r);
    int32_t sum = 0;
    for (int x = box.x; x <= x_end; ++x) {
      sum += w[x];
      w[x] = 0;
      row[x] = sum != 0 ? 255 : 0;
    }
  }
}

// Sets the pixels of `m` whose centres lie in triangle (a, b, c), fixed-point coordinates
// (inclusive edges, the rule of RasteriseTriangle), within the pixel box [x0, x1] x [y0, y1] of
// centres inside its bounding box. `area2` is the doubled signed area, nonzero.
inline void FillTriangle(int32_t ax, int32_t ay, int32_t bx, int32_t by, int32_t cx, int32_t cy,
                         int64_t area2, int x0, int x1, int y0, int y1, cv::Mat* m) {
  x0 = std::max(x0, 0);
  y0 = std::max(y0, 0);
  x1 = std::min(x1, m->cols - 1);
  y1 = std::min(y1, m->rows - 1);
  const int64_t s = area2 > 0 ? 1 : -1;
  // Edge functions e(p) = (q - p0) x (p - p0) of the three edges, stepped along rows.
  const int64_t e0x = -static_cast<int64_t>(by - ay) * s, e0y = static_cast<int64_t>(bx - ax) * s;
  const int64_t e1x = -static_cast<int64_t>(cy - by) * s, e1y = static_cast<int64_t>(cx - bx) * s;
  const int64_t e2x = -static_cast<int64_t>(ay - cy) * s, e2y = static_cast<int64_t>(ax - cx) * s;
  const int64_t step0 = e0x * (1 << kSubpixelBits), step1 = e1x * (1 << kSubpixelBits),
                step2 = e2x * (1 << kSubpixelBits);
  for (int y = y0; y <= y1; ++y) {
    const int64_t py = static_cast<int64_t>(y) << kSubpixelBits;
    const int64_t px = static_cast<int64_t>(x0) << kSubpixelBits;
    int64_t e0 = e0y * (py - ay) + e0x * (px - ax);
    int64_t e1 = e1y * (py - by) + e1x * (px - bx);
    int64_t e2 = e2y * (py - cy) + e2x * (px - cx);
    uint8_t* row = m->ptr<uint8_t>(y);
    for (int x = x0; x <= x1; ++x) {
      if ((e0 | e1 | e2) >= 0) row[x] = 255;  // all three non-negative
      e0 += step0;
      e1 += step1;
      e2 += step2;
    }
  }
}

// Every face with nonzero area, whichever way it faces (for open meshes).
void RasteriseAllFaces(const TriMesh& mesh, ScratchData* s, cv::Mat* m) {
  const int nf = mesh.num_faces();
  const int* F = mesh.F.data();
  const int32_t* px = s->px.data();
  const int32_t* py = s->py.data();
  for (int f = 0; f < nf; ++f) {
    if (!FaceProjects(F, px, f)) continue;
    const int64_t area2 = FaceArea2(F, px, py, f);
    if (area2 == 0) continue;
    const int32_t ax = px[F[3 * f]], bx = px[F[3 * f + 1]], cx = px[F[3 * f + 2]];
    const int32_t ay = py[F[3 * f]], by = py[F[3 * f + 1]], cy = py[F[3 * f + 2]];
    // Pixel centres x * 256 inside the bounding box: ceil(min / 256) .. floor(max / 256).
    const int x0 = (std::min({ax, bx, cx}) + kSubpixelRound) >> kSubpixelBits;
    const int x1 = std::max({ax, bx, cx}) >> kSubpixelBits;
    const int y0 = (std::min({ay, by, cy}) + kSubpixelRound) >> kSubpixelBits;
    const int y1 = std::max({ay, by, cy}) >> kSubpixelBits;
    if (x0 > x1 || y0 > y1) continue;
    FillTriangle(ax, ay, bx, by, cx, cy, area2, x0, x1, y0, y1, m);
  }
}

// Prepares the scratch's Embree scene for the mesh; false if Embree refused it.
bool PrepareCaster(const TriMesh& mesh, ScratchData* s) {
  const bool same_topology = s->caster && s->caster->num_vertices() == mesh.num_vertices() &&
                             SameTopology(s->caster_faces, mesh);
  if (same_topology) return s->caster->UpdateVertices(mesh.V).ok();
  auto caster = RayCaster::Create(mesh);
  if (!caster.ok()) {
    s->caster.reset();
    return false;
  }
  s->caster = std::move(caster).value();
  s->caster_faces = mesh.F;
  return true;
}

void RayCastModel(const Level& L, const cv::Rect& box, ScratchData* s, cv::Mat* m) {
  s->rays.clear();
  s->ray_pixel.clear();
  for (int y = box.y; y < box.y + box.height; ++y) {
    for (int x = box.x; x < box.x + box.width; ++x) {
      Vec3 origin, direction;
      L.camera.PixelRay(Eigen::Vector2d(x, y), &origin, &direction);
      Ray r;
      r.origin = origin.cast<float>();
      r.direction = direction.cast<float>();
      s->rays.push_back(r);
      s->ray_pixel.push_back(y * m->cols + x);
    }
  }
  const int n = static_cast<int>(s->rays.size());
  s->hits.resize(n);
  // Packets in this thread: a search runs its candidates in parallel already.
  for (int first = 0; first < n; first += 16) {
    s->caster->IntersectPacket(s->rays.data() + first, std::min(16, n - first),
                               s->hits.data() + first);
  }
  uint8_t* data = m->data;
  for (int i = 0; i < n; ++i) {
    if (s->hits[i].hit()) data[s->ray_pixel[i]] = 255;
  }
}

// Renders the model mask of one level into the scratch buffer (zero on entry) and returns the
// box outside which it is zero.
cv::Rect RenderLevel(const Level& L, const TriMesh& mesh, const SilhouetteTargetOptions& o,
                     bool have_caster, ScratchData* s, cv::Mat* m) {
  const cv::Rect box = ProjectVertices(L, mesh, s);
  if (box.empty()) return box;
  if (o.renderer == ModelMaskRenderer::kEmbree && have_caster) {
    RayCastModel(L, box, s, m);
  } else if (o.renderer == ModelMaskRenderer::kRaster && o.cull_back_faces) {
    FillFromContour(mesh, box, s, m);
  } else {
    RasteriseAllFaces(mesh, s, m);
  }
  return box;
}

// The edge topology of the mesh for FillFromContour, rebuilt only when the faces change.
void PrepareTopology(const TriMesh& mesh, const SilhouetteTargetOptions& o, ScratchData* s) {
  if (o.renderer != ModelMaskRenderer::kRaster || !o.cull_back_faces) return;
  if (!SameTopology(s->topology.faces, mesh)) BuildEdgeTopology(mesh.F, &s->topology);
}

bool MeshIsUsable(const TriMesh& mesh) {
  return mesh.num_faces() > 0 && mesh.num_vertices() > 0 && mesh.F.minCoeff() >= 0 &&
         mesh.F.maxCoeff() < mesh.num_vertices();
}

cv::Mat& ModelBuffer(const Level& L, ScoreResolution resolution, ScratchData* s) {
  cv::Mat& m = s->model[resolution == ScoreResolution::kFull ? 1 : 0];
  if (m.rows != L.mask.rows || m.cols != L.mask.cols) {
    m = cv::Mat::zeros(L.mask.rows, L.mask.cols, CV_8UC1);
  }
  return m;
}

// Squared Euclidean distance from every pixel of a w x h grid to the nearest pixel with
// s->sources set (at least one is), into s->squared: Felzenszwalb and Huttenlocher's separable
// transform (distances along columns, then the lower envelope of parabolas along rows), exact in
// integers. Written here rather than taken from cv::distanceTransform because it runs for every
// view of every candidate on boxes of a few thousand pixels, where OpenCV's set-up and thread
// dispatch cost more than the transform, and it allocates nothing once the buffers have grown.
void SquaredDistanceTransform(int w, int h, ScratchData* s) {
  const int32_t far = w + h;  // beyond any distance in the box
  s->column.resize(static_cast<size_t>(w) * h);
  int32_t* g = s->column.data();
  const uint8_t* src = s->sources.data();
  for (int x = 0; x < w; ++x) {
    int32_t d = far;
    for (int y = 0; y < h; ++y) {
      d = src[static_cast<size_t>(y) * w + x] ? 0 : std::min(far, d + 1);
      g[static_cast<size_t>(y) * w + x] = d;
    }
    for (int y = h - 2; y >= 0; --y) {
      int32_t& here = g[static_cast<size_t>(y) * w + x];
      here = std::min(here, g[static_cast<size_t>(y + 1) * w + x] + 1);
    }
  }
  s->squared.resize(static_cast<size_t>(w) * h);
  s->hull.resize(w);
  s->bounds.resize(w + 1);
  int* v = s->hull.data();
  double* z = s->bounds.data();
  for (int y = 0; y < h; ++y) {
    const int32_t* gr = g + static_cast<size_t>(y) * w;
    auto f = [gr](int q) { return static_cast<int64_t>(gr[q]) * gr[q]; };
    int k = 0;
    v[0] = 0;
    z[0] = -std::numeric_limits<double>::infinity();
    z[1] = std::numeric_limits<double>::infinity();
    for (int q = 1; q < w; ++q) {
      // Where the parabola of q overtakes the lowest so far; z[0] = -inf ends the loop.
      auto cut = [&](int r) {
        return static_cast<double>((f(q) + static_cast<int64_t>(q) * q) -
                                   (f(r) + static_cast<int64_t>(r) * r)) /
               (2.0 * (q - r));
      };
      double c = cut(v[k]);
      while (c <= z[k]) c = cut(v[--k]);
      ++k;
      v[k] = q;
      z[k] = c;
      z[k + 1] = std::numeric_limits<double>::infinity();
    }
    int32_t* out = s->squared.data() + static_cast<size_t>(y) * w;
    k = 0;
    for (int x = 0; x < w; ++x) {
      while (z[k + 1] < x) ++k;
      const int64_t dx = x - v[k];
      out[x] = static_cast<int32_t>(std::min<int64_t>(dx * dx + f(v[k]), INT32_MAX));
    }
  }
}

// Compares the rendered model mask `m` (zero outside `box`) with the level's mask; without
// `contour_distance` (null), the overlap only.
void CompareLevel(const Level& L, const cv::Rect& box, double diagonal, const cv::Mat& m,
                  ScratchData* s, double* iou, double* contour_distance) {
  const cv::Rect all = box | L.fg_box;
  long inter = 0, uni = 0;
  if (contour_distance == nullptr) {
    for (int y = all.y; y < all.y + all.height; ++y) {
      const uint8_t* mr = m.ptr<uint8_t>(y);
      const uint8_t* tr = L.mask.ptr<uint8_t>(y);
      for (int x = all.x; x < all.x + all.width; ++x) {
        const bool a = mr[x] != 0, b = tr[x] != 0;
        inter += a && b;
        uni += a || b;
      }
    }
    *iou = uni == 0 ? 1.0 : static_cast<double>(inter) / static_cast<double>(uni);
    return;
  }
  const cv::Mat& dist = ContourDistancesInBox(L);
  double to_observed = 0;  // sum over model contour pixels of the distance to the observed one
  s->model_contour.clear();
  for (int y = all.y; y < all.y + all.height; ++y) {
    const uint8_t* mr = m.ptr<uint8_t>(y);
    const uint8_t* tr = L.mask.ptr<uint8_t>(y);
    const bool row_in = y >= L.dist_box.y && y < L.dist_box.y + L.dist_box.height;
    const float* dr = row_in ? dist.ptr<float>(y - L.dist_box.y) : nullptr;
    for (int x = all.x; x < all.x + all.width; ++x) {
      const bool a = mr[x] != 0, b = tr[x] != 0;
      inter += a && b;
      uni += a || b;
      if (a && IsContour(m, x, y)) {
        const bool in = row_in && x >= L.dist_box.x && x < L.dist_box.x + L.dist_box.width;
        to_observed += in ? dr[x - L.dist_box.x] : ContourDistanceOutsideBox(L, x, y);
        s->model_contour.emplace_back(x, y);
      }
    }
  }
  *iou = uni == 0 ? 1.0 : static_cast<double>(inter) / static_cast<double>(uni);

  const bool model_empty = s->model_contour.empty(), observed_empty = L.contour.empty();
  if (model_empty || observed_empty) {
    *contour_distance = model_empty && observed_empty ? 0.0 : diagonal;
    return;
  }
  // Distances to the model's contour: an exact transform over the box that holds both contours.
  const int bw = all.width, bh = all.height;
  s->sources.assign(static_cast<size_t>(bw) * bh, 0);
  for (const Eigen::Vector2i& p : s->model_contour) {
    s->sources[static_cast<size_t>(p.y() - all.y) * bw + (p.x() - all.x)] = 1;
  }
  SquaredDistanceTransform(bw, bh, s);
  double to_model = 0;
  for (const Eigen::Vector2i& p : L.contour) {
    to_model += std::sqrt(
        static_cast<double>(s->squared[static_cast<size_t>(p.y() - all.y) * bw + (p.x() - all.x)]));
  }
  const double mean_to_observed = to_observed / static_cast<double>(s->model_contour.size());
  const double mean_to_model = to_model / static_cast<double>(L.contour.size());
  *contour_distance = 0.5 * L.scale * (mean_to_observed + mean_to_model);
}

}  // namespace

namespace {

SilhouetteScore Score(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                      ScoreResolution resolution, bool contours, SilhouetteScratch* scratch) {
  const SilhouetteTarget::Impl& t = TargetImpl(target);
  ScratchData* s = &ScratchImpl(scratch);
  const int n = target.num_views();
  SilhouetteScore score;
  score.view_iou.resize(n);
  if (contours) score.view_contour_distance.resize(n);
  const bool usable = MeshIsUsable(posed_mesh);
  const bool have_caster =
      usable && t.options.renderer == ModelMaskRenderer::kEmbree && PrepareCaster(posed_mesh, s);
  if (usable) PrepareTopology(posed_mesh, t.options, s);
  for (int v = 0; v < n; ++v) {
    const SilhouetteTarget::Impl::View& view = t.views[v];
    const Level& L = resolution == ScoreResolution::kFull ? view.full : view.search;
    cv::Mat& m = ModelBuffer(L, resolution, s);
    const cv::Rect box =
        usable ? RenderLevel(L, posed_mesh, t.options, have_caster, s, &m) : cv::Rect();
    CompareLevel(L, box, view.diagonal, m, s, &score.view_iou[v],
                 contours ? &score.view_contour_distance[v] : nullptr);
    if (!box.empty()) m(box).setTo(cv::Scalar(0));
  }
  double iou_sum = 0, distance_sum = 0;
  score.min_iou = n > 0 ? 1.0 : 0.0;
  for (int v = 0; v < n; ++v) {
    iou_sum += score.view_iou[v];
    if (contours) distance_sum += score.view_contour_distance[v];
    score.min_iou = std::min(score.min_iou, score.view_iou[v]);
  }
  score.mean_iou = n > 0 ? iou_sum / n : 0.0;
  score.mean_contour_distance = n > 0 ? distance_sum / n : 0.0;
  score.cost = (1.0 - score.mean_iou) + t.options.contour_weight * score.mean_contour_distance;
  return score;
}

}  // namespace

SilhouetteScore ScoreMesh(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                          ScoreResolution resolution, SilhouetteScratch* scratch) {
  return Score(target, posed_mesh, resolution, true, scratch);
}

SilhouetteScore ScoreMeshOverlap(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                                 ScoreResolution resolution) {
  thread_local SilhouetteScratch scratch;
  return Score(target, posed_mesh, resolution, false, &scratch);
}

SilhouetteScore ScoreMesh(const SilhouetteTarget& target, const TriMesh& posed_mesh,
                          ScoreResolution resolution) {
  thread_local SilhouetteScratch scratch;
  return ScoreMesh(target, posed_mesh, resolution, &scratch);
}

cv::Mat RenderModelMask(const SilhouetteTarget& target, int v, const TriMesh& posed_mesh,
                        ScoreResolution resolution) {
  const SilhouetteTarget::Impl& t = TargetImpl(target);
  // The thread's scratch, as ScoreMesh's: the mesh's edge topology and the buffers are kept
  // from call to call (a shape fit renders every view of every frame each iteration).
  thread_local SilhouetteScratch scratch;
  ScratchData* s = &ScratchImpl(&scratch);
  const Level& L = resolution == ScoreResolution::kFull ? t.views[v].full : t.views[v].search;
  cv::Mat& m = ModelBuffer(L, resolution, s);
  if (!MeshIsUsable(posed_mesh)) return cv::Mat::zeros(m.size(), CV_8UC1);
  const bool have_caster =
      t.options.renderer == ModelMaskRenderer::kEmbree && PrepareCaster(posed_mesh, s);
  PrepareTopology(posed_mesh, t.options, s);
  const cv::Rect box = RenderLevel(L, posed_mesh, t.options, have_caster, s, &m);
  cv::Mat out = m.clone();
  if (!box.empty()) m(box).setTo(cv::Scalar(0));  // the buffer stays zero between uses
  return out;
}

}  // namespace mocap
