#include "recon/track/image_motion.h"

#include <omp.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core/check.hpp>
#include <opencv2/imgproc.hpp>

#include "recon/raycast/ray_caster.h"

namespace mocap {

namespace {

std::string Num(double v) { return FormatNumber(v); }

int ResolveThreads(int threads) {
  return threads > 0 ? threads : std::max(1, omp_get_max_threads());
}

// A camera's gain is estimated from at least this many visible samples; with fewer it is 1.
constexpr int kMinGainSamples = 20;
// Nor where the previous image's (weighted) mean over them is darker than this (grey levels):
// the ratio would be mostly noise.
constexpr double kMinGainIntensity = 10.0;

// The model rendered on a grid of pixels (x0 + i stride, y0 + j stride), i < nx, j < ny.
struct GridRender {
  int x0 = 0, y0 = 0, nx = 0, ny = 0, stride = 1;
  std::vector<RayHit> hits;  // nx * ny, row-major
  // 1 where a cell lies within the margin of the model's outline or an occlusion boundary (or
  // is off the model), CV_8UC1 ny by nx.
  cv::Mat near_boundary;

  bool Near(int cell) const { return near_boundary.data[cell] != 0; }
  // Whether any of the four cells around a pixel is near a boundary (or off the grid): a pixel
  // between four cells that are not is at least as far from the boundaries as they are.
  bool NearAround(const Eigen::Vector2d& px) const {
    const double gx = (px.x() - x0) / stride, gy = (px.y() - y0) / stride;
    if (!(gx >= 0 && gy >= 0 && gx <= nx - 1 && gy <= ny - 1)) return true;
    const int i0 = static_cast<int>(gx), j0 = static_cast<int>(gy);
    for (int j = j0; j <= std::min(j0 + 1, ny - 1); ++j) {
      for (int i = i0; i <= std::min(i0 + 1, nx - 1); ++i) {
        if (Near(j * nx + i)) return true;
      }
    }
    return false;
  }
};

// Ray casts through every grid pixel (unit world directions `dirs`, from `centre`), and the cells
// near the outline or an occlusion boundary: off the model, or either side of a depth step above
// `jump` between 4-neighbours, dilated by `radius` cells (outside the grid counts as off the
// model). Rays that miss the model cost little next to those that hit it, so the whole box is
// cast rather than first finding the model's footprint.
void RenderGrid(const RayCaster& caster, const Camera& camera, const Vec3& centre,
                const std::vector<Eigen::Vector3f>& dirs, double jump, int radius,
                GridRender* grid) {
  const int n = grid->nx * grid->ny;
  grid->hits.resize(n);
  std::array<Ray, 16> rays;
  const Eigen::Vector3f origin = centre.cast<float>();
  for (int first = 0; first < n; first += 16) {
    const int count = std::min(16, n - first);
    for (int k = 0; k < count; ++k) {
      rays[k].origin = origin;
      rays[k].direction = dirs[first + k];
      rays[k].tnear = 0.0f;
      rays[k].tfar = std::numeric_limits<float>::infinity();
    }
    caster.IntersectPacket(rays.data(), count, grid->hits.data() + first);
  }
  // Camera-frame depth: t times the z of the unit direction in the camera frame.
  const Eigen::Vector3f axis = camera.OpticalAxis().cast<float>();
  std::vector<float> depth(n, 0.0f);
  for (int c = 0; c < n; ++c) {
    if (grid->hits[c].hit()) depth[c] = grid->hits[c].t * axis.dot(dirs[c]);
  }
  cv::Mat flags = cv::Mat::zeros(grid->ny, grid->nx, CV_8UC1);
  for (int j = 0; j < grid->ny; ++j) {
    uint8_t* row = flags.ptr<uint8_t>(j);
    uint8_t* below = j + 1 < grid->ny ? flags.ptr<uint8_t>(j + 1) : nullptr;
    for (int i = 0; i < grid->nx; ++i) {
      const int c = j * grid->nx + i;
      if (!grid->hits[c].hit()) {
        row[i] = 1;
        continue;
      }
      if (i + 1 < grid->nx && grid->hits[c + 1].hit() && std::abs(depth[c + 1] - depth[c]) > jump) {
        row[i] = row[i + 1] = 1;
      }
      if (below && grid->hits[c + grid->nx].hit() &&
          std::abs(depth[c + grid->nx] - depth[c]) > jump) {
        row[i] = below[i] = 1;
      }
    }
  }
  if (radius > 0) {
    const cv::Mat kernel = cv::Mat::ones(2 * radius + 1, 2 * radius + 1, CV_8UC1);
    cv::dilate(flags, grid->near_boundary, kernel, cv::Point(-1, -1), 1, cv::BORDER_CONSTANT,
               cv::Scalar(1));
  } else {
    grid->near_boundary = flags;
  }
}

// Bilinear value of a CV_32FC1 image at (x, y), pixel centres at integers; false outside
// [0, cols - 1] x [0, rows - 1].
bool Bilinear(const cv::Mat& image, double x, double y, double* value) {
  if (!(x >= 0 && y >= 0 && x <= image.cols - 1 && y <= image.rows - 1)) return false;
  // The cell's lower corner; on the last row or column the cell is the one before it.
  const int ix = std::max(std::min(static_cast<int>(x), image.cols - 2), 0);
  const int iy = std::max(std::min(static_cast<int>(y), image.rows - 2), 0);
  const int ix1 = std::min(ix + 1, image.cols - 1), iy1 = std::min(iy + 1, image.rows - 1);
  const double fx = x - ix, fy = y - iy;
  const float* r0 = image.ptr<float>(iy);
  const float* r1 = image.ptr<float>(iy1);
  *value = (1 - fy) * ((1 - fx) * r0[ix] + fx * r0[ix1]) + fy * ((1 - fx) * r1[ix] + fx * r1[ix1]);
  return true;
}

// Bilinear value and central-difference gradient (per px) at (x, y); false where any of the five
// samples falls outside the image.
bool ValueAndGradient(const cv::Mat& image, double x, double y, double* value,
                      Eigen::Vector2d* gradient) {
  double xp, xm, yp, ym;
  if (!Bilinear(image, x, y, value) || !Bilinear(image, x + 1, y, &xp) ||
      !Bilinear(image, x - 1, y, &xm) || !Bilinear(image, x, y + 1, &yp) ||
      !Bilinear(image, x, y - 1, &ym)) {
    return false;
  }
  *gradient = Eigen::Vector2d(0.5 * (xp - xm), 0.5 * (yp - ym));
  return true;
}

// The grey, blurred, CV_32FC1 crop `rect` of a CV_8UC3 (BGR) or CV_8UC1 image. Converted to
// floating point before the grey conversion and the blur, so that neither rounds to integers.
Status GreyCrop(const cv::Mat& image, const cv::Rect& rect, double sigma, cv::Mat* out) {
  try {
    cv::Mat crop;
    image(rect).convertTo(crop, CV_32F);
    if (crop.channels() == 3) {
      cv::cvtColor(crop, *out, cv::COLOR_BGR2GRAY);
    } else {
      *out = crop;
    }
    if (sigma > 0) {
      cv::GaussianBlur(*out, *out, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
    }
  } catch (const cv::Exception& e) {
    return Internal(std::string("OpenCV: ") + e.what());
  }
  return Status::Ok();
}

// Barycentric (1 - u - v, u, v) of a hit.
Vec3 HitBarycentric(const RayHit& h) {
  return Vec3(1.0 - static_cast<double>(h.u) - static_cast<double>(h.v), h.u, h.v);
}

Vec3 SurfacePoint(const Points3& V, const Faces3& F, int f, const Vec3& b) {
  return b[0] * V.row(F(f, 0)).transpose() + b[1] * V.row(F(f, 1)).transpose() +
         b[2] * V.row(F(f, 2)).transpose();
}

// Unit face normals, #F by 3 (zero for degenerate faces).
Points3 FaceNormals(const Points3& V, const Faces3& F) {
  Points3 N(F.rows(), 3);
  for (int f = 0; f < F.rows(); ++f) {
    const Vec3 a = V.row(F(f, 0)).transpose();
    const Vec3 n = (V.row(F(f, 1)).transpose() - a).cross(V.row(F(f, 2)).transpose() - a);
    const double len = n.norm();
    N.row(f) = (len > 0 ? Vec3(n / len) : Vec3::Zero()).transpose();
  }
  return N;
}

// One candidate sample of a camera, between the tests.
struct Candidate {
  int face = -1;
  Vec3 b = Vec3::Zero();
  Vec3 p0 = Vec3::Zero(), p1 = Vec3::Zero();
  Eigen::Vector2d x0 = Eigen::Vector2d::Zero(), x1 = Eigen::Vector2d::Zero();
  double i_prev = 0, i_cur = 0;
  Eigen::Vector2d g_prev = Eigen::Vector2d::Zero(), g_cur = Eigen::Vector2d::Zero();
  bool textured = false;  // |g| >= min_gradient
};

// The gradient g of the linearisation, with the previous image scaled by `gain`.
Eigen::Vector2d Gradient(const Candidate& k, double gain, bool symmetric) {
  return symmetric ? Eigen::Vector2d(0.5 * (k.g_cur + gain * k.g_prev)) : k.g_cur;
}

// One camera's output.
struct ViewOutput {
  std::vector<SurfaceConstraint> constraints;
  std::vector<ImageMotionSample> samples;
  std::vector<double> n_squared;  // |n|^2 per constraint, for the weights
  ImageMotionViewStats stats;
  Status status;
};

std::string CameraName(const std::vector<Camera>& cameras, size_t i) {
  return "camera '" + cameras[i].name + "' (index " + std::to_string(i) + ")";
}

Status CheckImage(const cv::Mat& image, const Camera& camera, const std::string& where,
                  const char* which) {
  if (image.empty()) return InvalidArgument(where + ": the " + which + " image is empty");
  if (image.type() != CV_8UC3 && image.type() != CV_8UC1) {
    return InvalidArgument(where + ": the " + which + " image has type " +
                           cv::typeToString(image.type()) + ", expected CV_8UC3 or CV_8UC1");
  }
  if (image.cols != camera.width || image.rows != camera.height) {
    return InvalidArgument(where + ": the " + which + " image is " + std::to_string(image.cols) +
                           "x" + std::to_string(image.rows) + ", the calibration's " +
                           std::to_string(camera.width) + "x" + std::to_string(camera.height));
  }
  return Status::Ok();
}

Status CheckPose(const Eigen::VectorXd& q, int dofs, const char* name) {
  if (q.size() != dofs) {
    return InvalidArgument(std::string("image motion: ") + name + " has " +
                           std::to_string(q.size()) + " entries, the skeleton has " +
                           std::to_string(dofs) + " dofs");
  }
  if (!q.allFinite())
    return InvalidArgument(std::string("image motion: ") + name + " is not finite");
  return Status::Ok();
}

}  // namespace

Status ImageMotionOptions::Validate() const {
  const auto bad = [](const std::string& field, double v, const std::string& why) {
    return InvalidArgument("image motion options: " + field + " = " + Num(v) + ": " + why);
  };
  if (stride < 1) return bad("stride", stride, "must be >= 1");
  if (!std::isfinite(blur_sigma) || blur_sigma < 0) {
    return bad("blur_sigma", blur_sigma, "must be finite and >= 0 (px)");
  }
  if (!std::isfinite(min_gradient) || min_gradient < 0) {
    return bad("min_gradient", min_gradient, "must be finite and >= 0 (grey levels per px)");
  }
  if (!std::isfinite(max_temporal_difference) || max_temporal_difference <= 0) {
    return bad("max_temporal_difference", max_temporal_difference,
               "must be finite and > 0 (grey levels)");
  }
  if (!std::isfinite(depth_tolerance) || depth_tolerance <= 0) {
    return bad("depth_tolerance", depth_tolerance, "must be finite and > 0 (m)");
  }
  if (!std::isfinite(border_margin) || border_margin < 0) {
    return bad("border_margin", border_margin, "must be finite and >= 0 (px)");
  }
  if (!std::isfinite(occlusion_depth_jump) || occlusion_depth_jump <= 0) {
    return bad("occlusion_depth_jump", occlusion_depth_jump, "must be finite and > 0 (m)");
  }
  if (!(min_view_cosine >= 0 && min_view_cosine < 1)) {
    return bad("min_view_cosine", min_view_cosine, "must be in [0, 1)");
  }
  if (!std::isfinite(max_weight) || max_weight < 1) {
    return bad("max_weight", max_weight, "must be finite and >= 1");
  }
  if (threads < 0) return bad("threads", threads, "must be >= 0");
  return Status::Ok();
}

struct ImageMotionBuilder::Impl {
  BodyModel model;
  std::unique_ptr<RayCaster> previous_caster;  // the model at q_prev
  std::unique_ptr<RayCaster> current_caster;   // the model at q_cur

  // The part label of a surface point: its face's vertex of largest weight, as rendered.
  int Label(int face, const Vec3& b) const {
    if (model.part_labels.empty()) return 0;
    int k = 0;
    if (b[1] > b[k]) k = 1;
    if (b[2] > b[k]) k = 2;
    return model.part_labels[model.rest_mesh.F(face, k)];
  }

  void ProcessCamera(const Camera& camera, const cv::Mat& previous_image,
                     const cv::Mat& current_image, const Points3& V0, const Points3& V1,
                     const Points3& N0, const Points3& N1, const ImageMotionOptions& options,
                     ViewOutput* out) const;
};

void ImageMotionBuilder::Impl::ProcessCamera(const Camera& camera, const cv::Mat& previous_image,
                                             const cv::Mat& current_image, const Points3& V0,
                                             const Points3& V1, const Points3& N0,
                                             const Points3& N1, const ImageMotionOptions& options,
                                             ViewOutput* out) const {
  const Faces3& F = model.rest_mesh.F;
  const int s = options.stride;
  const int radius = static_cast<int>(std::ceil(options.border_margin / s - 1e-9));

  // The pixels the model covers at either pose, padded by the margin and a grid cell.
  double bx0 = std::numeric_limits<double>::infinity(), by0 = bx0, bx1 = -bx0, by1 = -bx0;
  bool whole = false;  // a vertex behind the camera: no bound from the projections
  for (const Points3* V : {&V0, &V1}) {
    for (int v = 0; v < V->rows() && !whole; ++v) {
      Eigen::Vector2d px;
      if (!camera.Project(V->row(v).transpose(), &px)) {
        whole = true;
        break;
      }
      bx0 = std::min(bx0, px.x()), bx1 = std::max(bx1, px.x());
      by0 = std::min(by0, px.y()), by1 = std::max(by1, px.y());
    }
  }
  // With lens distortion, vertices far outside the field of view may project inside: the box
  // is only a bound of the region to render, so it is clipped to the image.
  const double pad = (radius + 2.0) * s + 2.0;
  if (whole) {
    bx0 = 0, by0 = 0, bx1 = camera.width - 1, by1 = camera.height - 1;
  } else {
    bx0 = std::max(bx0 - pad, 0.0), by0 = std::max(by0 - pad, 0.0);
    bx1 = std::min(bx1 + pad, camera.width - 1.0), by1 = std::min(by1 + pad, camera.height - 1.0);
  }
  if (bx1 < bx0 || by1 < by0) return;  // the model is outside the image
  // Grid cells at multiples of the stride, so that the samples do not depend on the box.
  GridRender grid;
  grid.stride = s;
  grid.x0 = static_cast<int>(std::ceil(bx0 / s)) * s;
  grid.y0 = static_cast<int>(std::ceil(by0 / s)) * s;
  grid.nx = grid.x0 <= bx1 ? static_cast<int>(std::floor((bx1 - grid.x0) / s)) + 1 : 0;
  grid.ny = grid.y0 <= by1 ? static_cast<int>(std::floor((by1 - grid.y0) / s)) + 1 : 0;
  if (grid.nx == 0 || grid.ny == 0) return;
  const int cells = grid.nx * grid.ny;

  std::vector<Eigen::Vector3f> dirs(cells);
  for (int j = 0; j < grid.ny; ++j) {
    for (int i = 0; i < grid.nx; ++i) {
      Vec3 o, d;
      camera.PixelRay(Eigen::Vector2d(grid.x0 + i * s, grid.y0 + j * s), &o, &d);
      dirs[j * grid.nx + i] = d.cast<float>();
    }
  }
  const Vec3 centre = camera.Centre();
  GridRender prev = grid;
  RenderGrid(*current_caster, camera, centre, dirs, options.occlusion_depth_jump, radius, &grid);
  RenderGrid(*previous_caster, camera, centre, dirs, options.occlusion_depth_jump, radius, &prev);

  // Intensities: grey, blurred crops of both images around the grid.
  const int blur_pad = static_cast<int>(std::ceil(3 * options.blur_sigma)) + 2;
  const int cx0 = std::max(grid.x0 - blur_pad, 0), cy0 = std::max(grid.y0 - blur_pad, 0);
  const int cx1 = std::min(grid.x0 + (grid.nx - 1) * s + blur_pad, camera.width - 1);
  const int cy1 = std::min(grid.y0 + (grid.ny - 1) * s + blur_pad, camera.height - 1);
  const cv::Rect rect(cx0, cy0, cx1 - cx0 + 1, cy1 - cy0 + 1);
  cv::Mat cur, prv;
  out->status = GreyCrop(current_image, rect, options.blur_sigma, &cur);
  if (out->status.ok()) out->status = GreyCrop(previous_image, rect, options.blur_sigma, &prv);
  if (!out->status.ok()) return;

  // Samples at q_cur, away from its boundaries, not grazing; then the tests at q_prev that need
  // no ray; then the gradient.
  std::vector<Candidate> candidates;
  ImageMotionViewStats& st = out->stats;
  for (int c = 0; c < cells; ++c) {
    const RayHit& h = grid.hits[c];
    if (!h.hit()) continue;
    ++st.on_body;
    if (grid.Near(c)) continue;
    Candidate k;
    k.face = h.face;
    k.b = HitBarycentric(h);
    const Vec3 d = dirs[c].cast<double>();
    if (-N1.row(k.face).dot(d) < options.min_view_cosine) continue;
    k.p1 = SurfacePoint(V1, F, k.face, k.b);
    k.p0 = SurfacePoint(V0, F, k.face, k.b);
    if (!camera.Project(k.p1, &k.x1) || !camera.Project(k.p0, &k.x0)) continue;
    if (prev.NearAround(k.x0)) continue;
    const Vec3 d0 = (k.p0 - centre).normalized();
    if (-N0.row(k.face).dot(d0) < options.min_view_cosine) continue;
    if (!ValueAndGradient(cur, k.x1.x() - cx0, k.x1.y() - cy0, &k.i_cur, &k.g_cur) ||
        !ValueAndGradient(prv, k.x0.x() - cx0, k.x0.y() - cy0, &k.i_prev, &k.g_prev)) {
      continue;
    }
    ++st.interior;
    k.textured = Gradient(k, 1.0, options.symmetric_gradient).norm() >= options.min_gradient;
    if (k.textured) ++st.textured;
    candidates.push_back(k);
  }

  // Visibility at q_prev: the first hit towards p0 is p0's own surface. Untextured samples too:
  // they serve the gain estimate.
  const int nc = static_cast<int>(candidates.size());
  std::vector<char> visible(nc, 0);
  std::array<Ray, 16> rays;
  std::array<RayHit, 16> hits;
  std::array<double, 16> dist;
  for (int first = 0; first < nc; first += 16) {
    const int count = std::min(16, nc - first);
    for (int k = 0; k < count; ++k) {
      const Vec3 d = candidates[first + k].p0 - centre;
      dist[k] = d.norm();
      rays[k].origin = centre.cast<float>();
      rays[k].direction = (d / dist[k]).cast<float>();
      rays[k].tnear = 0.0f;
      rays[k].tfar = static_cast<float>(dist[k] + 2 * options.depth_tolerance);
    }
    previous_caster->IntersectPacket(rays.data(), count, hits.data());
    for (int k = 0; k < count; ++k) {
      const RayHit& h = hits[k];
      const Candidate& cand = candidates[first + k];
      if (!h.hit() || std::abs(h.t - dist[k]) > options.depth_tolerance) continue;
      if (h.face != cand.face && Label(h.face, HitBarycentric(h)) != Label(cand.face, cand.b)) {
        continue;
      }
      visible[first + k] = 1;
      if (cand.textured) ++st.visible;
    }
  }

  // The camera's gain between the frames, from the samples too smooth to carry motion
  // (|g| < min_gradient): the ratio of their mean intensities. Textured samples change with the
  // motion, and a ratio over them was biased by up to 3% in equal light. Where there are too few
  // smooth samples, every visible one counts, weighted by 1 / (1 + |g|^2) (g in grey levels per
  // px).
  double gain = 1.0;
  if (options.compensate_gain) {
    for (int pass = 0; pass < 2; ++pass) {
      double sum_cur = 0, sum_prev = 0, sum_w = 0;
      int count = 0;
      for (int k = 0; k < nc; ++k) {
        if (!visible[k] || (pass == 0 && candidates[k].textured)) continue;
        const double w =
            pass == 0 ? 1.0 : 1.0 / (1.0 + Gradient(candidates[k], 1.0, true).squaredNorm());
        sum_cur += w * candidates[k].i_cur;
        sum_prev += w * candidates[k].i_prev;
        sum_w += w;
        ++count;
      }
      if (count >= kMinGainSamples && sum_prev >= kMinGainIntensity * sum_w) {
        gain = std::clamp(sum_cur / sum_prev, 0.5, 2.0);
        break;
      }
    }
  }
  st.gain = gain;

  for (int k = 0; k < nc; ++k) {
    if (!visible[k] || !candidates[k].textured) continue;
    const Candidate& cand = candidates[k];
    const double e = cand.i_cur - gain * cand.i_prev;
    if (std::abs(e) > options.max_temporal_difference) continue;
    const Eigen::Vector2d g = Gradient(cand, gain, options.symmetric_gradient);
    const Eigen::Vector3d n = camera.ProjectionJacobian(cand.p1).transpose() * g;
    const double len = n.norm();
    if (!(len > 1e-9) || !std::isfinite(len)) continue;
    SurfaceConstraint sc;
    sc.face = cand.face;
    sc.barycentric = cand.b;
    sc.normal = n / len;
    sc.offset = sc.normal.dot(cand.p1) - e / len;
    out->constraints.push_back(sc);
    ImageMotionSample sample;
    sample.pixel = cand.x1;
    sample.previous_pixel = cand.x0;
    sample.temporal_difference = e;
    sample.gradient = g;
    out->samples.push_back(sample);
    out->n_squared.push_back(len * len);
    ++st.kept;
  }
}

ImageMotionBuilder::ImageMotionBuilder(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ImageMotionBuilder::~ImageMotionBuilder() = default;

Result<std::unique_ptr<ImageMotionBuilder>> ImageMotionBuilder::Create(const BodyModel& model) {
  MOCAP_RETURN_IF_ERROR(model.Validate().WithContext("image motion: body model"));
  auto impl = std::make_unique<Impl>();
  impl->model = model;
  MOCAP_ASSIGN_OR_RETURN(impl->previous_caster, RayCaster::Create(model.rest_mesh));
  MOCAP_ASSIGN_OR_RETURN(impl->current_caster, RayCaster::Create(model.rest_mesh));
  return std::unique_ptr<ImageMotionBuilder>(new ImageMotionBuilder(std::move(impl)));
}

Result<ImageMotionConstraints> ImageMotionBuilder::Build(
    const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q_cur, const std::vector<Camera>& cameras,
    const std::vector<cv::Mat>& previous_images, const std::vector<cv::Mat>& current_images,
    const ImageMotionOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  Impl& m = *impl_;
  const int dofs = m.model.skeleton.num_dofs();
  MOCAP_RETURN_IF_ERROR(CheckPose(q_prev, dofs, "q_prev"));
  MOCAP_RETURN_IF_ERROR(CheckPose(q_cur, dofs, "q_cur"));
  if (previous_images.size() != cameras.size() || current_images.size() != cameras.size()) {
    return InvalidArgument("image motion: " + std::to_string(previous_images.size()) +
                           " previous and " + std::to_string(current_images.size()) +
                           " current images for " + std::to_string(cameras.size()) +
                           " cameras (one of each per camera)");
  }
  for (size_t i = 0; i < cameras.size(); ++i) {
    const std::string where = "image motion: " + CameraName(cameras, i);
    const Status st = cameras[i].Validate();
    if (!st.ok()) return st.WithContext(where);
    MOCAP_RETURN_IF_ERROR(CheckImage(previous_images[i], cameras[i], where, "previous"));
    MOCAP_RETURN_IF_ERROR(CheckImage(current_images[i], cameras[i], where, "current"));
  }

  const Faces3& F = m.model.rest_mesh.F;
  const Points3 V0 = m.model.PosedVertices(q_prev);
  const Points3 V1 = m.model.PosedVertices(q_cur);
  MOCAP_RETURN_IF_ERROR(m.previous_caster->UpdateVertices(V0));
  MOCAP_RETURN_IF_ERROR(m.current_caster->UpdateVertices(V1));
  const Points3 N0 = FaceNormals(V0, F), N1 = FaceNormals(V1, F);

  const int nc = static_cast<int>(cameras.size());
  std::vector<ViewOutput> views(nc);
  const int threads = std::min(ResolveThreads(options.threads), std::max(nc, 1));
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
  for (int i = 0; i < nc; ++i) {
    // Nothing may leave the parallel region by an exception (OpenCV's, or memory).
    try {
      m.ProcessCamera(cameras[i], previous_images[i], current_images[i], V0, V1, N0, N1, options,
                      &views[i]);
    } catch (const std::exception& e) {
      views[i].status = Internal(e.what());
    }
  }

  ImageMotionConstraints out;
  for (int i = 0; i < nc; ++i) {
    if (!views[i].status.ok()) {
      return views[i].status.WithContext("image motion: " + CameraName(cameras, i));
    }
  }
  // Weights: |n|^2 relative to the median over every camera, capped.
  std::vector<double> all;
  for (const ViewOutput& v : views) all.insert(all.end(), v.n_squared.begin(), v.n_squared.end());
  double median = 1.0;
  if (!all.empty()) {
    std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
    median = all[all.size() / 2];
  }
  for (int i = 0; i < nc; ++i) {
    ViewOutput& v = views[i];
    for (size_t k = 0; k < v.constraints.size(); ++k) {
      v.constraints[k].weight = std::min(v.n_squared[k] / median, options.max_weight);
      v.samples[k].camera = i;
      out.constraints.push_back(v.constraints[k]);
      out.samples.push_back(v.samples[k]);
    }
    out.views.push_back(v.stats);
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

Result<ImageMotionConstraints> BuildImageMotionConstraints(
    const BodyModel& model, const Eigen::VectorXd& q_prev, const Eigen::VectorXd& q_cur,
    const std::vector<Camera>& cameras, const std::vector<cv::Mat>& previous_images,
    const std::vector<cv::Mat>& current_images, const ImageMotionOptions& options) {
  MOCAP_ASSIGN_OR_RETURN(std::unique_ptr<ImageMotionBuilder> builder,
                         ImageMotionBuilder::Create(model));
  return builder->Build(q_prev, q_cur, cameras, previous_images, current_images, options);
}

}  // namespace mocap
