#include "recon/synth/renderer.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <opencv2/imgproc.hpp>

#include "recon/raycast/ray_caster.h"

namespace mocap {

namespace {

// Smooth 3D value noise in [0, 1]: hashed lattice values, trilinear with a smoothstep.
double LatticeValue(int64_t x, int64_t y, int64_t z) {
  uint64_t h = static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
               static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full ^
               static_cast<uint64_t>(z) * 0x165667B19E3779F9ull;
  h ^= h >> 31;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 29;
  return static_cast<double>(h & 0xFFFFFF) / static_cast<double>(0xFFFFFF);
}

double ValueNoise(const Vec3& p) {
  const Vec3 f(std::floor(p.x()), std::floor(p.y()), std::floor(p.z()));
  const Vec3 r = p - f;
  const Vec3 s = r.array() * r.array() * (3.0 - 2.0 * r.array());
  const auto ix = static_cast<int64_t>(f.x()), iy = static_cast<int64_t>(f.y()),
             iz = static_cast<int64_t>(f.z());
  double acc = 0;
  for (int c = 0; c < 8; ++c) {
    const int dx = c & 1, dy = (c >> 1) & 1, dz = (c >> 2) & 1;
    const double w = (dx ? s.x() : 1 - s.x()) * (dy ? s.y() : 1 - s.y()) * (dz ? s.z() : 1 - s.z());
    acc += w * LatticeValue(ix + dx, iy + dy, iz + dz);
  }
  return acc;
}

// Muted clothing and skin colours (RGB in [0, 1]) for body parts, cycled.
const Vec3 kPartColours[] = {
    {0.80, 0.62, 0.52}, {0.25, 0.35, 0.60}, {0.55, 0.25, 0.25}, {0.30, 0.50, 0.35},
    {0.65, 0.55, 0.30}, {0.45, 0.30, 0.55}, {0.30, 0.55, 0.60}, {0.70, 0.40, 0.30},
    {0.40, 0.40, 0.45}, {0.60, 0.45, 0.60}, {0.35, 0.45, 0.25}, {0.75, 0.70, 0.60},
};

cv::Vec3b ToBgr(const Vec3& rgb) {
  auto c = [](double v) { return static_cast<uint8_t>(std::clamp(v * 255.0 + 0.5, 0.0, 255.0)); };
  return cv::Vec3b(c(rgb.z()), c(rgb.y()), c(rgb.x()));
}

}  // namespace

Status RenderOptions::Validate() const {
  if (!light_direction.allFinite() || light_direction.norm() < 1e-9 || light_direction.z() <= 0) {
    return InvalidArgument("render options: light_direction must point upwards (z > 0)");
  }
  if (!(ambient >= 0 && ambient <= 1))
    return InvalidArgument("render options: ambient must be in [0, 1]");
  if (!(shadow_strength >= 0 && shadow_strength <= 1)) {
    return InvalidArgument("render options: shadow_strength must be in [0, 1]");
  }
  if (!(shadow_softness >= 0))
    return InvalidArgument("render options: shadow_softness must be >= 0");
  if (!(floor_extent > 0) || !(wall_radius > 0)) {
    return InvalidArgument("render options: floor_extent and wall_radius must be > 0");
  }
  return Status::Ok();
}

struct SceneRenderer::Impl {
  std::vector<Camera> cameras;
  RenderOptions options;
  Vec3 light;
  std::unique_ptr<RayCaster> caster;
  TriMesh rest;
  std::vector<int> labels;
  std::vector<std::vector<Eigen::Vector3f>> directions;  // per camera, per pixel, unit, world
  std::vector<Vec3> centres;
  std::vector<cv::Mat> plates;

  // Shadow map on the floor: factor in [1 - strength, 1] on a square grid.
  cv::Mat shadow;  // CV_32FC1
  double shadow_x0 = 0, shadow_y0 = 0, shadow_cell = 0.01;
  bool have_shadow = false;

  Vec3 BackgroundColour(const Vec3& origin, const Vec3& dir) const;
  double ShadowFactor(double x, double y) const;
  void RenderShadowMap(const Points3& V);
};

Vec3 SceneRenderer::Impl::BackgroundColour(const Vec3& o, const Vec3& d) const {
  // Floor z = 0 within the square, else a cylindrical wall, else a plain ceiling.
  if (d.z() < -1e-9) {
    const double t = -o.z() / d.z();
    const Vec3 p = o + t * d;
    if (std::abs(p.x()) <= options.floor_extent && std::abs(p.y()) <= options.floor_extent) {
      const int cx = static_cast<int>(std::floor(p.x() / 0.5));
      const int cy = static_cast<int>(std::floor(p.y() / 0.5));
      const double checker = ((cx + cy) & 1) ? 0.58 : 0.46;
      const double n = 0.75 + 0.25 * ValueNoise(p * 12.0) + 0.1 * (ValueNoise(p * 60.0) - 0.5);
      return Vec3(0.92, 0.88, 0.80) * checker * n;
    }
  }
  // Wall: |(o + t d)_xy| = R.
  const double a = d.x() * d.x() + d.y() * d.y();
  const double b = 2 * (o.x() * d.x() + o.y() * d.y());
  const double c = o.x() * o.x() + o.y() * o.y() - options.wall_radius * options.wall_radius;
  const double disc = b * b - 4 * a * c;
  if (a > 1e-12 && disc >= 0) {
    const double t = (-b + std::sqrt(disc)) / (2 * a);
    const Vec3 p = o + t * d;
    if (t > 0 && p.z() >= 0 && p.z() <= 3.5) {
      const double ang = std::atan2(p.y(), p.x());
      const double stripe = 0.5 + 0.5 * std::sin(ang * 24.0);
      const double n = ValueNoise(Vec3(p.x() * 1.6, p.y() * 1.6, p.z() * 4.0));
      return Vec3(0.55 + 0.15 * stripe, 0.60, 0.52 + 0.2 * n) * (0.7 + 0.3 * n);
    }
  }
  return Vec3(0.75, 0.78, 0.82);
}

double SceneRenderer::Impl::ShadowFactor(double x, double y) const {
  if (!have_shadow) return 1.0;
  const double gx = (x - shadow_x0) / shadow_cell, gy = (y - shadow_y0) / shadow_cell;
  const int ix = static_cast<int>(std::floor(gx)), iy = static_cast<int>(std::floor(gy));
  if (ix < 0 || iy < 0 || ix + 1 >= shadow.cols || iy + 1 >= shadow.rows) return 1.0;
  const double fx = gx - ix, fy = gy - iy;
  const float* r0 = shadow.ptr<float>(iy);
  const float* r1 = shadow.ptr<float>(iy + 1);
  return (1 - fy) * ((1 - fx) * r0[ix] + fx * r0[ix + 1]) +
         fy * ((1 - fx) * r1[ix] + fx * r1[ix + 1]);
}

void SceneRenderer::Impl::RenderShadowMap(const Points3& V) {
  // The floor area that the subject can shade: its footprint pushed away from the light.
  const Eigen::RowVector3d lo = V.colwise().minCoeff(), hi = V.colwise().maxCoeff();
  const double reach = hi.z() / light.z();
  const double margin = 3 * options.shadow_softness + 0.05;
  const double x0 = std::min(lo.x(), lo.x() - reach * light.x()) - margin;
  const double x1 = std::max(hi.x(), hi.x() - reach * light.x()) + margin;
  const double y0 = std::min(lo.y(), lo.y() - reach * light.y()) - margin;
  const double y1 = std::max(hi.y(), hi.y() - reach * light.y()) + margin;
  shadow_cell = 0.01;
  shadow_x0 = x0;
  shadow_y0 = y0;
  const int nx = static_cast<int>(std::ceil((x1 - x0) / shadow_cell)) + 1;
  const int ny = static_cast<int>(std::ceil((y1 - y0) / shadow_cell)) + 1;
  cv::Mat occ(ny, nx, CV_32FC1);
  const Eigen::Vector3f l = light.cast<float>();
#pragma omp parallel for schedule(dynamic, 4)
  for (int iy = 0; iy < ny; ++iy) {
    std::vector<Ray> rays(16);
    std::vector<RayHit> hits(16);
    float* row = occ.ptr<float>(iy);
    for (int ix0 = 0; ix0 < nx; ix0 += 16) {
      const int count = std::min(16, nx - ix0);
      for (int k = 0; k < count; ++k) {
        rays[k].origin = Eigen::Vector3f(static_cast<float>(x0 + (ix0 + k) * shadow_cell),
                                         static_cast<float>(y0 + iy * shadow_cell), 0.0f);
        rays[k].direction = l;
        rays[k].tnear = 1e-4f;
      }
      caster->IntersectPacket(rays.data(), count, hits.data());
      for (int k = 0; k < count; ++k) row[ix0 + k] = hits[k].hit() ? 1.0f : 0.0f;
    }
  }
  if (options.shadow_softness > 0) {
    const double sigma = options.shadow_softness / shadow_cell / 2.0;
    cv::GaussianBlur(occ, occ, cv::Size(0, 0), sigma, sigma, cv::BORDER_CONSTANT);
  }
  shadow = 1.0f - static_cast<float>(options.shadow_strength) * occ;
  have_shadow = true;
}

SceneRenderer::SceneRenderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SceneRenderer::~SceneRenderer() = default;

Result<std::unique_ptr<SceneRenderer>> SceneRenderer::Create(const std::vector<Camera>& cameras,
                                                             const TriMesh& subject_rest,
                                                             const std::vector<int>& part_labels,
                                                             const RenderOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  if (cameras.empty()) return InvalidArgument("renderer: no cameras");
  for (const Camera& c : cameras) MOCAP_RETURN_IF_ERROR(c.Validate());
  if (!part_labels.empty() && static_cast<int>(part_labels.size()) != subject_rest.num_vertices()) {
    return InvalidArgument("renderer: part labels do not match the subject's vertices");
  }
  auto impl = std::make_unique<Impl>();
  MOCAP_ASSIGN_OR_RETURN(impl->caster, RayCaster::Create(subject_rest));
  impl->cameras = cameras;
  impl->options = options;
  impl->light = options.light_direction.normalized();
  impl->rest = subject_rest;
  impl->labels = part_labels;
  for (const Camera& cam : cameras) {
    std::vector<Eigen::Vector3f> dirs(static_cast<size_t>(cam.width) * cam.height);
#pragma omp parallel for schedule(static)
    for (int y = 0; y < cam.height; ++y) {
      Vec3 o, d;
      for (int x = 0; x < cam.width; ++x) {
        cam.PixelRay(Eigen::Vector2d(x, y), &o, &d);
        dirs[static_cast<size_t>(y) * cam.width + x] = d.cast<float>();
      }
    }
    impl->centres.push_back(cam.Centre());
    cv::Mat plate(cam.height, cam.width, CV_8UC3);
    const Vec3 c = cam.Centre();
#pragma omp parallel for schedule(static)
    for (int y = 0; y < cam.height; ++y) {
      for (int x = 0; x < cam.width; ++x) {
        const Vec3 d = dirs[static_cast<size_t>(y) * cam.width + x].cast<double>();
        plate.at<cv::Vec3b>(y, x) = ToBgr(impl->BackgroundColour(c, d));
      }
    }
    impl->plates.push_back(plate);
    impl->directions.push_back(std::move(dirs));
  }
  return std::unique_ptr<SceneRenderer>(new SceneRenderer(std::move(impl)));
}

const cv::Mat& SceneRenderer::Plate(int camera) const { return impl_->plates[camera]; }
int SceneRenderer::num_cameras() const { return static_cast<int>(impl_->cameras.size()); }

Status SceneRenderer::Render(const Points3& V, double gain, std::vector<RenderedView>* views) {
  Impl& m = *impl_;
  if (V.rows() != m.rest.num_vertices()) {
    return InvalidArgument("renderer: posed mesh has " + std::to_string(V.rows()) +
                           " vertices, expected " + std::to_string(m.rest.num_vertices()));
  }
  if (!(gain > 0)) return InvalidArgument("renderer: gain must be > 0");
  MOCAP_RETURN_IF_ERROR(m.caster->UpdateVertices(V));
  const Points3 normals = VertexNormals(TriMesh{V, m.rest.F});
  m.have_shadow = false;
  if (m.options.shadows) m.RenderShadowMap(V);

  // 3D region whose projection needs rays: the subject, plus its shadow on the floor.
  Eigen::RowVector3d lo = V.colwise().minCoeff().array() - 0.02;
  Eigen::RowVector3d hi = V.colwise().maxCoeff().array() + 0.02;
  if (m.have_shadow) {
    lo.x() = std::min(lo.x(), m.shadow_x0);
    lo.y() = std::min(lo.y(), m.shadow_y0);
    hi.x() = std::max(hi.x(), m.shadow_x0 + m.shadow.cols * m.shadow_cell);
    hi.y() = std::max(hi.y(), m.shadow_y0 + m.shadow.rows * m.shadow_cell);
    lo.z() = std::min(lo.z(), 0.0);
  }
  const Eigen::Vector3f light = m.light.cast<float>();
  const float ambient = static_cast<float>(m.options.ambient);

  // The caller's images are reused from frame to frame: no allocation (and no page faults) in
  // the steady state.
  views->resize(m.cameras.size());
  for (size_t ci = 0; ci < m.cameras.size(); ++ci) {
    const Camera& cam = m.cameras[ci];
    RenderedView& view = (*views)[ci];
    if (gain == 1.0) {
      m.plates[ci].copyTo(view.colour);
    } else {
      m.plates[ci].convertTo(view.colour, -1, gain);
    }
    view.mask.create(cam.height, cam.width, CV_8UC1);
    view.mask.setTo(0);
    if (m.options.render_depth) {
      view.depth.create(cam.height, cam.width, CV_32FC1);
      view.depth.setTo(0);
    }
    if (m.options.render_labels) {
      view.labels.create(cam.height, cam.width, CV_8UC1);
      view.labels.setTo(0);
    }
    // Pixel bounding box of the region (the whole image if a corner is behind the camera).
    int x0 = cam.width, y0 = cam.height, x1 = -1, y1 = -1;
    bool whole = false;
    for (int c = 0; c < 8 && !whole; ++c) {
      const Vec3 p((c & 1) ? hi.x() : lo.x(), (c & 2) ? hi.y() : lo.y(), (c & 4) ? hi.z() : lo.z());
      Eigen::Vector2d px;
      if (!cam.Project(p, &px)) {
        whole = true;
        break;
      }
      x0 = std::min(x0, static_cast<int>(std::floor(px.x())) - 2);
      y0 = std::min(y0, static_cast<int>(std::floor(px.y())) - 2);
      x1 = std::max(x1, static_cast<int>(std::ceil(px.x())) + 2);
      y1 = std::max(y1, static_cast<int>(std::ceil(px.y())) + 2);
    }
    if (whole || cam.dist.cwiseAbs().maxCoeff() > 0) {
      // Distortion can bend the box's outline: be conservative.
      if (whole) {
        x0 = 0, y0 = 0, x1 = cam.width - 1, y1 = cam.height - 1;
      } else {
        const int mx = (x1 - x0) / 8 + 8, my = (y1 - y0) / 8 + 8;
        x0 -= mx, x1 += mx, y0 -= my, y1 += my;
      }
    }
    x0 = std::max(x0, 0), y0 = std::max(y0, 0);
    x1 = std::min(x1, cam.width - 1), y1 = std::min(y1, cam.height - 1);
    if (x1 < x0 || y1 < y0) continue;

    const Eigen::Vector3f origin = m.centres[ci].cast<float>();
    const Mat3 R = cam.R;
    const int tiles_x = (x1 - x0 + 4) / 4, tiles_y = (y1 - y0 + 4) / 4;
#pragma omp parallel for schedule(dynamic, 1)
    for (int ty = 0; ty < tiles_y; ++ty) {
      Ray rays[16];
      RayHit hits[16];
      int px[16], py[16];
      for (int tx = 0; tx < tiles_x; ++tx) {
        int count = 0;
        for (int k = 0; k < 16; ++k) {
          const int x = x0 + tx * 4 + (k & 3), y = y0 + ty * 4 + (k >> 2);
          if (x > x1 || y > y1) continue;
          px[count] = x;
          py[count] = y;
          rays[count].origin = origin;
          rays[count].direction = m.directions[ci][static_cast<size_t>(y) * cam.width + x];
          rays[count].tnear = 0.0f;
          rays[count].tfar = std::numeric_limits<float>::infinity();
          ++count;
        }
        if (count == 0) continue;
        m.caster->IntersectPacket(rays, count, hits);
        for (int k = 0; k < count; ++k) {
          const int x = px[k], y = py[k];
          const Eigen::Vector3f& d = rays[k].direction;
          if (!hits[k].hit()) {
            if (m.have_shadow && d.z() < 0) {
              const float t = -origin.z() / d.z();
              const Eigen::Vector3f p = origin + t * d;
              const double s = m.ShadowFactor(p.x(), p.y());
              if (s < 1.0) {
                cv::Vec3b& c = view.colour.at<cv::Vec3b>(y, x);
                for (int ch = 0; ch < 3; ++ch) c[ch] = cv::saturate_cast<uint8_t>(c[ch] * s);
              }
            }
            continue;
          }
          const int f = hits[k].face;
          const float u = hits[k].u, v = hits[k].v, w0 = 1 - u - v;
          const int a = m.rest.F(f, 0), b = m.rest.F(f, 1), c = m.rest.F(f, 2);
          Vec3 n = w0 * normals.row(a) + u * normals.row(b) + v * normals.row(c);
          n.normalize();
          const Vec3 rest_p = w0 * m.rest.V.row(a) + u * m.rest.V.row(b) + v * m.rest.V.row(c);
          const int dominant = (w0 >= u && w0 >= v) ? a : (u >= v ? b : c);
          const int part = m.labels.empty() ? 0 : m.labels[dominant];
          const Vec3& albedo = kPartColours[part % 12];
          const double tex =
              0.72 + 0.2 * ValueNoise(rest_p * 25.0) + 0.08 * ValueNoise(rest_p * 90.0);
          const double lambert = std::max(0.0, n.dot(light.cast<double>()));
          const double shade = ambient + (1 - ambient) * lambert;
          view.colour.at<cv::Vec3b>(y, x) = ToBgr(albedo * (tex * shade * gain));
          view.mask.at<uint8_t>(y, x) = 255;
          if (m.options.render_depth) {
            const Vec3 dir_cam = R * d.cast<double>();
            view.depth.at<float>(y, x) = static_cast<float>(hits[k].t * dir_cam.z());
          }
          if (m.options.render_labels) {
            view.labels.at<uint8_t>(y, x) = static_cast<uint8_t>(std::min(part + 1, 255));
          }
        }
      }
    }
  }
  return Status::Ok();
}

}  // namespace mocap
