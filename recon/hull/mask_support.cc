#include "recon/hull/mask_support.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <opencv2/imgproc.hpp>

#include "recon/raycast/mesh_raster.h"

namespace mocap {

namespace {

// The masks match the cameras: one CV_8UC1 of the camera's size each.
Status CheckMasks(const std::vector<Camera>& cameras, const std::vector<cv::Mat>& masks,
                  const std::string& who) {
  if (cameras.size() != masks.size()) {
    return InvalidArgument(who + ": " + std::to_string(cameras.size()) + " cameras but " +
                           std::to_string(masks.size()) + " masks");
  }
  for (size_t v = 0; v < cameras.size(); ++v) {
    const cv::Mat& m = masks[v];
    if (m.type() != CV_8UC1) {
      return InvalidArgument(who + ": " + CameraLabel(cameras, v) + ": mask type " +
                             cv::typeToString(m.type()) + " is not CV_8UC1");
    }
    if (m.cols != cameras[v].width || m.rows != cameras[v].height) {
      return InvalidArgument(
          who + ": " + CameraLabel(cameras, v) + ": mask size " + std::to_string(m.cols) + "x" +
          std::to_string(m.rows) + " does not match the calibration's " +
          std::to_string(cameras[v].width) + "x" + std::to_string(cameras[v].height));
    }
  }
  return Status::Ok();
}

}  // namespace

Status MaskSupportOptions::Validate() const {
  if (min_vertices < 1) {
    return InvalidArgument("mask support: min_vertices = " + std::to_string(min_vertices) +
                           " must be >= 1");
  }
  return Status::Ok();
}

Result<MaskSupportResult> KeepHullSupportedParts(const std::vector<Camera>& cameras,
                                                 const std::vector<cv::Mat>& masks,
                                                 const TriMesh& hull,
                                                 const MaskSupportOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  MOCAP_RETURN_IF_ERROR(CheckMasks(cameras, masks, "mask support"));
  const int n = static_cast<int>(cameras.size());
  MaskSupportResult out;
  out.masks.resize(n);
  out.parts_dropped.assign(n, 0);
  out.pixels_dropped.assign(n, 0);
  if (hull.num_vertices() == 0) {
    for (int v = 0; v < n; ++v) out.masks[v] = masks[v];
    return out;
  }
  std::vector<std::string> errors(n);
#pragma omp parallel for schedule(dynamic, 1)
  for (int v = 0; v < n; ++v) {
    try {
      const cv::Mat& m = masks[v];
      const cv::Rect box = cv::boundingRect(m);
      if (box.empty()) {
        out.masks[v] = m;
        continue;
      }
      // Parts of the mask inside its foreground's box (labels 1..parts).
      cv::Mat labels;
      const int parts = cv::connectedComponents(m(box), labels, 8, CV_32S) - 1;
      std::vector<int> support(parts + 1, 0);
      for (int i = 0; i < hull.num_vertices(); ++i) {
        Eigen::Vector2d px;
        if (!cameras[v].Project(hull.V.row(i).transpose(), &px)) continue;
        const int x = static_cast<int>(std::lround(px.x())) - box.x;
        const int y = static_cast<int>(std::lround(px.y())) - box.y;
        if (x < 0 || y < 0 || x >= box.width || y >= box.height) continue;
        ++support[labels.at<int>(y, x)];
      }
      std::vector<uint8_t> keep(parts + 1, 0);
      for (int p = 1; p <= parts; ++p) {
        keep[p] = support[p] >= options.min_vertices;
        if (!keep[p]) ++out.parts_dropped[v];
      }
      if (out.parts_dropped[v] == 0) {
        out.masks[v] = m;
        continue;
      }
      cv::Mat kept = m.clone();
      cv::Mat roi = kept(box);
      int dropped = 0;
      for (int y = 0; y < box.height; ++y) {
        const int* l = labels.ptr<int>(y);
        uint8_t* o = roi.ptr<uint8_t>(y);
        for (int x = 0; x < box.width; ++x) {
          if (l[x] > 0 && !keep[l[x]]) {
            o[x] = 0;
            ++dropped;
          }
        }
      }
      out.pixels_dropped[v] = dropped;
      out.masks[v] = kept;
    } catch (const cv::Exception& e) {
      errors[v] = CameraLabel(cameras, v) + ": " + e.what();
    }
  }
  for (const std::string& e : errors) {
    if (!e.empty()) return Internal("mask support: " + e);
  }
  return out;
}

namespace {

// The colour histogram bin of a BGR pixel.
inline int ColourBin(const uint8_t* bgr, int bins) {
  const int b = bgr[0] * bins / 256, g = bgr[1] * bins / 256, r = bgr[2] * bins / 256;
  return (b * bins + g) * bins + r;
}

// A histogram spread over each bin's 3 x 3 x 3 neighbours, so that a colour a bin away from the
// samples (compression, shading) still counts; the bins at the border spread over fewer.
std::vector<double> SpreadHistogram(std::vector<double> h, int bins) {
  const int stride[3] = {bins * bins, bins, 1};
  std::vector<double> next(h.size());
  for (int axis = 0; axis < 3; ++axis) {
    for (int i = 0; i < static_cast<int>(h.size()); ++i) {
      const int c = (i / stride[axis]) % bins;
      double sum = h[i];
      if (c > 0) sum += h[i - stride[axis]];
      if (c + 1 < bins) sum += h[i + stride[axis]];
      next[i] = sum;
    }
    h.swap(next);
  }
  return h;
}

// The mask's holes filled: what the background reached from outside the box does not reach.
cv::Mat FillHoles(const cv::Mat& m, const cv::Rect& box) {
  const cv::Rect roi(box.x - 1, box.y - 1, box.width + 2, box.height + 2);
  cv::Mat padded = cv::Mat::zeros(roi.size(), CV_8UC1);
  const cv::Rect inside = roi & cv::Rect(0, 0, m.cols, m.rows);
  m(inside).copyTo(padded(inside - roi.tl()));
  cv::floodFill(padded, cv::Point(0, 0), cv::Scalar(128));
  cv::Mat out = cv::Mat::zeros(m.size(), CV_8UC1);
  cv::Mat filled = padded != 128;
  filled(inside - roi.tl()).copyTo(out(inside));
  return out;
}

// The mask's outline: closed by `close` of its box's larger side and its holes filled. The
// closing is done at a resolution where its radius is about 8 px (a large ellipse costs time
// with its area), on a conservative reduction: a reduced pixel is the person's if any of its
// pixels is, so the outline holds the mask.
cv::Mat Outline(const cv::Mat& m, const cv::Rect& box, double close) {
  const double r = close * std::max(box.width, box.height);
  const int f = std::max(1, static_cast<int>(r / 8));
  const int rs = static_cast<int>(std::ceil(r / f));
  // A margin of the radius and a reduced pixel around the box, so that the closing sees the
  // person whole and the fill starts outside.
  const int margin = (rs + 2) * f;
  const cv::Rect roi(box.x - margin, box.y - margin, box.width + 2 * margin,
                     box.height + 2 * margin);
  const cv::Size small((roi.width + f - 1) / f, (roi.height + f - 1) / f);
  cv::Mat reduced = cv::Mat::zeros(small, CV_8UC1);
  for (int y = std::max(0, roi.y); y < std::min(m.rows, roi.y + roi.height); ++y) {
    const uint8_t* row = m.ptr<uint8_t>(y);
    uint8_t* out = reduced.ptr<uint8_t>((y - roi.y) / f);
    for (int x = std::max(0, roi.x); x < std::min(m.cols, roi.x + roi.width); ++x) {
      if (row[x]) out[(x - roi.x) / f] = 255;
    }
  }
  if (rs > 0) {
    cv::morphologyEx(
        reduced, reduced, cv::MORPH_CLOSE,
        cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * rs + 1, 2 * rs + 1)));
  }
  const cv::Mat filled = FillHoles(reduced, cv::Rect(0, 0, reduced.cols, reduced.rows));
  cv::Mat out = cv::Mat::zeros(m.size(), CV_8UC1);
  for (int y = std::max(0, roi.y); y < std::min(m.rows, roi.y + roi.height); ++y) {
    const uint8_t* in = filled.ptr<uint8_t>((y - roi.y) / f);
    uint8_t* row = out.ptr<uint8_t>(y);
    for (int x = std::max(0, roi.x); x < std::min(m.cols, roi.x + roi.width); ++x) {
      row[x] = in[(x - roi.x) / f];
    }
  }
  return out;
}

// One view's repair: see RestoreAgreedPixels. `projection` is the tolerant hull's silhouette.
cv::Mat RepairView(const cv::Mat& image, const cv::Mat& mask, const cv::Mat& projection,
                   const MaskRepairOptions& o, int* restored, int* disputed) {
  *restored = 0;
  *disputed = 0;
  const cv::Mat m = mask > 0;
  cv::Mat d = projection & ~m;
  const cv::Rect mbox = cv::boundingRect(m);
  if (mbox.empty()) return mask;
  if (o.outline_close > 0) d &= Outline(m, mbox, o.outline_close);
  if (o.open_radius > 0) {
    const int s = 2 * o.open_radius + 1;
    cv::morphologyEx(d, d, cv::MORPH_OPEN,
                     cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(s, s)));
  }
  *disputed = cv::countNonZero(d);
  const int area = cv::countNonZero(m);
  if (*disputed == 0 || area == 0) return mask;
  // The region the colours are learned in: the person's box, grown by a quarter of its size.
  cv::Rect box = cv::boundingRect(projection | m);
  const int grow = std::max(box.width, box.height) / 4;
  box = cv::Rect(box.x - grow, box.y - grow, box.width + 2 * grow, box.height + 2 * grow) &
        cv::Rect(0, 0, m.cols, m.rows);
  // Agreed person: in the mask and the projection, 2 px in; agreed background: 2 open radii
  // (at least 8 px) away from both.
  cv::Mat person, near;
  cv::erode((m & projection)(box), person,
            cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
  const int r = std::max(8, 2 * o.open_radius);
  cv::dilate((projection | m)(box), near,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1)));
  cv::Mat colour;
  cv::blur(image(box), colour, cv::Size(3, 3));
  const int bins = o.bins, nb = bins * bins * bins;
  std::vector<double> hf(nb, 0.0), hb(nb, 0.0);
  double nf = 0, nbg = 0;
  for (int y = 0; y < box.height; ++y) {
    const uint8_t* c = colour.ptr<uint8_t>(y);
    const uint8_t* p = person.ptr<uint8_t>(y);
    const uint8_t* n = near.ptr<uint8_t>(y);
    for (int x = 0; x < box.width; ++x) {
      if (p[x]) {
        hf[ColourBin(c + 3 * x, bins)] += 1;
        nf += 1;
      } else if (!n[x]) {
        hb[ColourBin(c + 3 * x, bins)] += 1;
        nbg += 1;
      }
    }
  }
  constexpr double kMinSamples = 100;
  if (nf < kMinSamples || nbg < kMinSamples) return mask;
  hf = SpreadHistogram(hf, bins);
  hb = SpreadHistogram(hb, bins);
  // Likelihoods with half a sample's prior in every bin, so that an empty bin is not infinitely
  // unlikely.
  const double pf = 27 * nf + 0.5 * nb, pb = 27 * nbg + 0.5 * nb;
  cv::Mat candidate = cv::Mat::zeros(m.size(), CV_8UC1);
  // Each disputed region against the background near it too: a ghost between an arm and the
  // body shows the background just beyond the arm, which the whole box's histogram may hold too
  // rarely to reject it. A pixel must be likelier the person's than both backgrounds'.
  cv::Mat regions, region_stats, region_centroids;
  const cv::Mat dbox = d(box);
  const int nr =
      cv::connectedComponentsWithStats(dbox, regions, region_stats, region_centroids, 8, CV_32S);
  const double min_area = o.min_part_fraction * area;
  std::vector<double> hl(nb);
  for (int q = 1; q < nr; ++q) {
    if (region_stats.at<int>(q, cv::CC_STAT_AREA) < min_area) continue;  // never kept
    const cv::Rect rb(
        region_stats.at<int>(q, cv::CC_STAT_LEFT), region_stats.at<int>(q, cv::CC_STAT_TOP),
        region_stats.at<int>(q, cv::CC_STAT_WIDTH), region_stats.at<int>(q, cv::CC_STAT_HEIGHT));
    const int g = std::max(rb.width, rb.height) / 2 + 4 * r;
    const cv::Rect win = cv::Rect(rb.x - g, rb.y - g, rb.width + 2 * g, rb.height + 2 * g) &
                         cv::Rect(0, 0, box.width, box.height);
    std::fill(hl.begin(), hl.end(), 0.0);
    double nl = 0;
    for (int y = win.y; y < win.y + win.height; ++y) {
      const uint8_t* c = colour.ptr<uint8_t>(y);
      const uint8_t* n = near.ptr<uint8_t>(y);
      for (int x = win.x; x < win.x + win.width; ++x) {
        if (n[x]) continue;
        hl[ColourBin(c + 3 * x, bins)] += 1;
        nl += 1;
      }
    }
    const bool local = nl >= kMinSamples;
    if (local) hl = SpreadHistogram(hl, bins);
    const double pl = 27 * nl + 0.5 * nb;
    for (int y = rb.y; y < rb.y + rb.height; ++y) {
      const uint8_t* c = colour.ptr<uint8_t>(y);
      const int* l = regions.ptr<int>(y);
      uint8_t* out = candidate.ptr<uint8_t>(box.y + y) + box.x;
      for (int x = rb.x; x < rb.x + rb.width; ++x) {
        if (l[x] != q) continue;
        const int bin = ColourBin(c + 3 * x, bins);
        double lb = (hb[bin] + 0.5) / pb;
        if (local) lb = std::max(lb, (hl[bin] + 0.5) / pl);
        const double lf = (hf[bin] + 0.5) / pf;
        if (lf >= o.min_likelihood_ratio * lb) out[x] = 255;
      }
    }
  }
  // Parts that touch the mask and are large enough.
  cv::Mat labels, stats, centroids;
  const int parts =
      cv::connectedComponentsWithStats(candidate, labels, stats, centroids, 8, CV_32S);
  if (parts <= 1) return mask;
  cv::Mat grown;
  cv::dilate(m, grown, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
  std::vector<uint8_t> touches(parts, 0);
  for (int y = box.y; y < box.y + box.height; ++y) {
    const int* l = labels.ptr<int>(y);
    const uint8_t* g = grown.ptr<uint8_t>(y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      if (l[x] > 0 && g[x]) touches[l[x]] = 1;
    }
  }
  std::vector<uint8_t> keep(parts, 0);
  bool any = false;
  for (int p = 1; p < parts; ++p) {
    keep[p] = touches[p] && stats.at<int>(p, cv::CC_STAT_AREA) >= min_area;
    any = any || keep[p];
  }
  if (!any) return mask;
  cv::Mat out = m.clone();
  for (int y = box.y; y < box.y + box.height; ++y) {
    const int* l = labels.ptr<int>(y);
    uint8_t* o8 = out.ptr<uint8_t>(y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      if (l[x] > 0 && keep[l[x]]) {
        o8[x] = 255;
        ++*restored;
      }
    }
  }
  // The holes this leaves inside the restored parts, wholly in disputed pixels: the person's
  // colours that the background's explain as well (a shadowed fold, a mark on the skin).
  const cv::Mat holes = FillHoles(out, mbox | cv::boundingRect(out)) & ~out;
  const int nh = cv::connectedComponents(holes, labels, 8, CV_32S);
  if (nh > 1) {
    std::vector<uint8_t> fill(nh, 1);
    for (int y = 0; y < out.rows; ++y) {
      const int* l = labels.ptr<int>(y);
      const uint8_t* dd = d.ptr<uint8_t>(y);
      for (int x = 0; x < out.cols; ++x) {
        if (l[x] > 0 && !dd[x]) fill[l[x]] = 0;
      }
    }
    for (int y = 0; y < out.rows; ++y) {
      const int* l = labels.ptr<int>(y);
      uint8_t* o8 = out.ptr<uint8_t>(y);
      for (int x = 0; x < out.cols; ++x) {
        if (l[x] > 0 && fill[l[x]]) {
          o8[x] = 255;
          ++*restored;
        }
      }
    }
  }
  return out;
}

}  // namespace

Result<MaskRepairResult> RestoreAgreedPixels(const std::vector<Camera>& cameras,
                                             const std::vector<cv::Mat>& images,
                                             const std::vector<cv::Mat>& masks,
                                             const std::vector<bool>& repairable,
                                             const VisualHullOptions& hull_base,
                                             const MaskRepairOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate().WithContext("mask repair"));
  MOCAP_RETURN_IF_ERROR(CheckMasks(cameras, masks, "mask repair"));
  const int n = static_cast<int>(cameras.size());
  if (images.size() != cameras.size() || repairable.size() != cameras.size()) {
    return InvalidArgument("mask repair: " + std::to_string(n) + " cameras but " +
                           std::to_string(images.size()) + " images and " +
                           std::to_string(repairable.size()) + " repairable flags");
  }
  for (int v = 0; v < n; ++v) {
    if (!repairable[v]) continue;
    const cv::Mat& im = images[v];
    if (im.type() != CV_8UC3 || im.size() != masks[v].size()) {
      return InvalidArgument("mask repair: " + CameraLabel(cameras, v) + ": image " +
                             std::to_string(im.cols) + "x" + std::to_string(im.rows) + " of type " +
                             cv::typeToString(im.type()) + ", expected CV_8UC3 of the mask's " +
                             std::to_string(masks[v].cols) + "x" + std::to_string(masks[v].rows));
    }
  }
  MaskRepairResult out;
  out.masks = masks;
  out.pixels_restored.assign(n, 0);
  out.pixels_disputed.assign(n, 0);
  if (n < 3 || std::none_of(repairable.begin(), repairable.end(), [](bool b) { return b; })) {
    return out;
  }
  VisualHullOptions h = hull_base;
  h.voxel_size = options.voxel_size;
  h.tolerance = std::min(options.tolerance, n - 1);
  h.surface = HullSurfaceOptions();
  h.exhaustive_evaluation = false;
  auto carved = ComputeVisualHull(cameras, masks, h);
  if (!carved.ok()) return carved.status().WithContext("mask repair");
  HullResult hull = std::move(carved).value();
  if (hull.mesh.num_faces() == 0) return out;
  std::vector<std::string> errors(n);
#pragma omp parallel for schedule(dynamic, 1)
  for (int v = 0; v < n; ++v) {
    if (!repairable[v]) continue;
    try {
      const cv::Mat projection = RasteriseClosedSilhouette(cameras[v], hull.mesh);
      out.masks[v] = RepairView(images[v], masks[v], projection, options, &out.pixels_restored[v],
                                &out.pixels_disputed[v]);
    } catch (const cv::Exception& e) {
      errors[v] = CameraLabel(cameras, v) + ": " + e.what();
    }
  }
  for (const std::string& e : errors) {
    if (!e.empty()) return Internal("mask repair: " + e);
  }
  out.hull = std::move(hull.mesh);
  return out;
}

}  // namespace mocap
