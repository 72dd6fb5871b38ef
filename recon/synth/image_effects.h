// Imperfections that make synthetic captures realistic: sensor noise and imperfect masks.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace mocap {

// Adds zero-mean Gaussian noise of `sigma` grey levels to every channel of a CV_8UC3 image.
void AddImageNoise(cv::Mat* bgr, double sigma, uint32_t seed);

struct MaskNoiseOptions {
  double boundary_jitter = 0;  // amplitude of a smooth random shift of the outline (px), default 0
  double speckle = 0;          // fraction of pixels flipped at random, default 0
  int holes = 0;               // number of small holes punched inside the subject, default 0
  double hole_radius = 4;      // radius of each hole (px), default 4

  bool any() const { return boundary_jitter > 0 || speckle > 0 || holes > 0; }
};

// A degraded copy of a 0/255 CV_8UC1 mask.
cv::Mat AddMaskNoise(const cv::Mat& mask, const MaskNoiseOptions& options, uint32_t seed);

// A grossly wrong copy of a 0/255 CV_8UC1 mask, as a failed segmentation gives: the lower third
// of the subject's bounding box (its largest connected part's) erased (a leg or two lost) and a false blob beside them (radius
// 35 px, 60 px right of the box, at 1024 px wide; scaled with the width). An empty mask stays
// empty.
cv::Mat CorruptMask(const cv::Mat& mask);

}  // namespace mocap
