#include "recon/synth/image_effects.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace mocap {

void AddImageNoise(cv::Mat* bgr, double sigma, uint32_t seed) {
  if (sigma <= 0 || bgr->empty()) return;
  // Per-pixel Gaussian draws for every megapixel frame dominate a capture's writing time, so
  // the noise comes from a tile drawn once per (size, sigma) and read at a random offset: each
  // frame still gets different, spatially uncorrelated noise.
  constexpr int kMargin = 97;
  thread_local cv::Mat tile;
  thread_local double tile_sigma = -1;
  const cv::Size need(bgr->cols + kMargin, bgr->rows + kMargin);
  if (tile.size() != need || tile_sigma != sigma) {
    tile.create(need, CV_16SC3);
    cv::RNG rng(0x9e3779b9u);
    rng.fill(tile, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(sigma));
    tile_sigma = sigma;
  }
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> off(0, kMargin - 1);
  const cv::Rect roi(off(rng), off(rng), bgr->cols, bgr->rows);
  cv::add(*bgr, tile(roi), *bgr, cv::noArray(), CV_8UC3);  // saturates to [0, 255]
}

cv::Mat AddMaskNoise(const cv::Mat& mask, const MaskNoiseOptions& o, uint32_t seed) {
  cv::Mat out = mask.clone();
  if (!o.any() || mask.empty()) return out;
  std::mt19937 rng(seed);
  if (o.boundary_jitter > 0) {
    // Signed distance to the outline (positive inside), plus a smooth random field: the outline
    // moves in and out by up to about the jitter amplitude. Only the subject's neighbourhood
    // can change, so the work is done there.
    const cv::Rect box = cv::boundingRect(mask);
    if (box.area() > 0) {
      const int pad = static_cast<int>(std::ceil(o.boundary_jitter)) + 4;
      const cv::Rect roi = (box + cv::Point(-pad, -pad) + cv::Size(2 * pad, 2 * pad)) &
                           cv::Rect(0, 0, mask.cols, mask.rows);
      const cv::Mat sub = mask(roi);
      cv::Mat inside, outside;
      cv::distanceTransform(sub, inside, cv::DIST_L2, 3);
      cv::Mat inv = 255 - sub;
      cv::distanceTransform(inv, outside, cv::DIST_L2, 3);
      cv::Mat sd = inside - outside;
      const int cell = 24;
      cv::Mat coarse(roi.height / cell + 2, roi.width / cell + 2, CV_32FC1);
      std::uniform_real_distribution<float> u(-1.0f, 1.0f);
      for (int y = 0; y < coarse.rows; ++y) {
        for (int x = 0; x < coarse.cols; ++x) coarse.at<float>(y, x) = u(rng);
      }
      cv::Mat field;
      cv::resize(coarse, field, cv::Size(coarse.cols * cell, coarse.rows * cell), 0, 0,
                 cv::INTER_CUBIC);
      field = field(cv::Rect(0, 0, roi.width, roi.height)) * static_cast<float>(o.boundary_jitter);
      cv::Mat moved = sd + field;
      cv::Mat bin = moved > 0;
      bin.copyTo(out(roi));
    }
  }
  if (o.holes > 0) {
    std::vector<cv::Point> inside_pts;
    cv::findNonZero(out, inside_pts);
    if (!inside_pts.empty()) {
      std::uniform_int_distribution<size_t> pick(0, inside_pts.size() - 1);
      for (int h = 0; h < o.holes; ++h) {
        cv::circle(out, inside_pts[pick(rng)], static_cast<int>(std::max(1.0, o.hole_radius)),
                   cv::Scalar(0), cv::FILLED);
      }
    }
  }
  if (o.speckle > 0) {
    // Flip about speckle * #pixels pixels at uniformly random places.
    const double n = static_cast<double>(out.total());
    std::binomial_distribution<long> count(static_cast<long>(n), o.speckle);
    std::uniform_int_distribution<int> px(0, out.cols - 1), py(0, out.rows - 1);
    for (long k = count(rng); k > 0; --k) {
      uint8_t& v = out.at<uint8_t>(py(rng), px(rng));
      v = v ? 0 : 255;
    }
  }
  return out;
}

cv::Mat CorruptMask(const cv::Mat& mask) {
  cv::Mat out = mask.clone();
  // The subject's box: that of the largest connected part (speckle elsewhere does not count).
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  int best = 0;
  for (int i = 1; i < n; ++i) {
    if (best == 0 || stats.at<int>(i, cv::CC_STAT_AREA) > stats.at<int>(best, cv::CC_STAT_AREA)) {
      best = i;
    }
  }
  if (best == 0) return out;
  const cv::Rect box(stats.at<int>(best, cv::CC_STAT_LEFT), stats.at<int>(best, cv::CC_STAT_TOP),
                     stats.at<int>(best, cv::CC_STAT_WIDTH),
                     stats.at<int>(best, cv::CC_STAT_HEIGHT));
  const double scale = mask.cols / 1024.0;
  out(cv::Rect(box.x, box.y + 2 * box.height / 3, box.width, box.height - 2 * box.height / 3))
      .setTo(0);
  const int radius = std::max(1, static_cast<int>(std::lround(35 * scale)));
  const int x = std::min(mask.cols - static_cast<int>(std::lround(40 * scale)),
                         box.br().x + static_cast<int>(std::lround(60 * scale)));
  cv::circle(out, {x, box.y + box.height / 2}, radius, cv::Scalar(255), cv::FILLED);
  return out;
}

}  // namespace mocap
