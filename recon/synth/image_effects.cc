#include "recon/synth/image_effects.h"

#include <random>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace mocap {

void AddImageNoise(cv::Mat* bgr, double sigma, uint32_t seed) {
  if (sigma <= 0 || bgr->empty()) return;
  cv::Mat noise(bgr->size(), CV_32FC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(sigma));
  cv::Mat f;
  bgr->convertTo(f, CV_32FC3);
  f += noise;
  f.convertTo(*bgr, CV_8UC3);  // saturates to [0, 255]
}

cv::Mat AddMaskNoise(const cv::Mat& mask, const MaskNoiseOptions& o, uint32_t seed) {
  cv::Mat out = mask.clone();
  if (!o.any() || mask.empty()) return out;
  std::mt19937 rng(seed);
  if (o.boundary_jitter > 0) {
    // Signed distance to the outline (positive inside), plus a smooth random field: the outline
    // moves in and out by up to about the jitter amplitude.
    cv::Mat inside, outside;
    cv::distanceTransform(mask, inside, cv::DIST_L2, 3);
    cv::Mat inv = 255 - mask;
    cv::distanceTransform(inv, outside, cv::DIST_L2, 3);
    cv::Mat sd = inside - outside;
    const int cell = 24;
    cv::Mat coarse(mask.rows / cell + 2, mask.cols / cell + 2, CV_32FC1);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    for (int y = 0; y < coarse.rows; ++y) {
      for (int x = 0; x < coarse.cols; ++x) coarse.at<float>(y, x) = u(rng);
    }
    cv::Mat field;
    cv::resize(coarse, field, cv::Size(coarse.cols * cell, coarse.rows * cell), 0, 0,
               cv::INTER_CUBIC);
    field = field(cv::Rect(0, 0, mask.cols, mask.rows)) * static_cast<float>(o.boundary_jitter);
    cv::Mat moved = sd + field;
    cv::Mat bin = moved > 0;
    bin.copyTo(out);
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
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int y = 0; y < out.rows; ++y) {
      uint8_t* row = out.ptr<uint8_t>(y);
      for (int x = 0; x < out.cols; ++x) {
        if (u(rng) < o.speckle) row[x] = row[x] ? 0 : 255;
      }
    }
  }
  return out;
}

}  // namespace mocap
