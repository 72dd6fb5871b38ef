// Silhouettes (survey §2.1): the person separated from a static background by differencing
// against a clean plate, or against a background model learned from the capture itself, then
// cleaned by smoothing, opening and closing, connected components and hole filling into one
// binary mask per view.
//
// Differencing separates chromaticity from brightness, after Horprasert et al.'s brightness and
// chromaticity distortion: the pixel's colour I is compared with the line through the plate's
// colour P; alpha = I.P / P.P is the brightness distortion and |I - alpha P| the chromatic one.
// A pixel near that line with alpha in [shadow_min_ratio, 1] is background: a shadow darkens
// every channel by a similar factor and is not the person. A global change of the light is not
// either: its gain is estimated robustly (the median brightness ratio of the frame to the plate)
// and divided out first.
#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "model/status.h"

namespace mocap {

struct SilhouetteOptions {
  // Differencing against a plate. Distances are in grey levels of the 8-bit image, so that they
  // compare with the sensor noise: with additive noise of sigma per channel, the chromatic
  // distortion of a background pixel exceeds 4 sigma with probability exp(-8) = 0.03%.
  double blur_sigma = 0.0;         // Gaussian pre-blur of image and plate (px), 0 = none; default 0
  double chroma_threshold = 10.0;  // chromatic distortion |I - alpha P| (the distance of the
                                   // pixel's colour from the line through the plate's colour,
                                   // grey levels) above which a pixel is foreground, default 10
                                   // (3.3 sigma of noise 3: 0.4% speckle, removed by the
                                   // component filter)
  double shadow_min_ratio = 0.5;   // brightness distortion alpha = I.P / P.P below which a pixel
                                   // is foreground, not shadow (dimensionless), default 0.5:
                                   // shadows down to half the plate's brightness; dark clothes
                                   // over a light floor are darker than that
  double highlight_max_ratio = 1.05;  // alpha above which a pixel may be foreground, default 1.05
  double highlight_threshold = 12.0;  // ... if also (alpha - 1) |P| exceeds this (grey levels):
                                      // the background never gets brighter than the gain, 12
  bool compensate_gain = true;   // estimate and divide out a global gain of image vs plate, true
  double max_gain_change = 0.5;  // |gain - 1| allowed before the estimate is an error, default 0.5

  // Post-processing (CleanMask), shared by the plate and the learned-model paths. The smoothing
  // and morphology default to off: on subjects 80-100 px tall (320 px views) every one of them
  // measured worse than the component filter alone, since a radius of one pixel already closes
  // the gaps between the legs and erases forearms two pixels wide. Larger views may want them.
  int median_size = 0;   // side of the median filter that removes speckle (px, odd), 0 = none; 0
  int open_radius = 0;   // radius of the elliptic opening that removes speckle (px), 0 = none; 0
  int close_radius = 0;  // radius of the elliptic closing that bridges cracks (px), 0 = none; 0
  double component_fraction = 0.05;  // keep components with area >= this fraction of the largest
                                     // (dimensionless, in (0, 1]; 1 = the largest only); low
                                     // enough to keep a hand cut off at the wrist, 0.05
  int min_component_area = 20;  // components smaller than this are dropped in any case (px), 20
  // Smaller components (at least min_component_area) are kept too when they lie within this
  // distance of a kept one (px), 0 = never; default 12: a forearm whose colour matches the floor
  // at the elbow is cut off by a gap of some pixels, while noise and ghosts lie far away.
  int attach_distance = 12;
  // Components far from the body: those of less than far_fraction of the largest's area are kept
  // (by component_fraction) only when they lie within far_distance of one that large (px), 0 =
  // no such rule; default 0. A learned background leaves blobs of a third of the person's size
  // where the light on a glossy floor changes, hundreds of pixels from the person, while the
  // pieces that the differencing cuts off a body lie close to the rest of it.
  int far_distance = 0;
  double far_fraction = 0.5;        // see far_distance (dimensionless, in (0, 1]); default 0.5
  bool fill_holes = true;           // fill background regions not connected to the border, true
  double max_hole_fraction = 0.05;  // fill only holes up to this fraction of the mask's area,
                                    // leaving true gaps such as an arm on the hip; 1 = all; 0.05
  // The larger image side (px) for which the sizes above (blur_sigma, median_size, open_radius,
  // close_radius, attach_distance, far_distance, and min_component_area as an area) are given:
  // every image scales them by its own larger side over this one, so that one set of options cleans
  // a 320 px and a 1920 px view alike; 0 = no scaling, the sizes are the image's own pixels;
  // default 0.
  double size_reference = 0.0;
  // Sub-pixel boundary refinement (RefineBoundary), after the clean-up, when a background colour
  // is known (a plate, or a learned model's background image): pixels within this distance of
  // the mask's contour are re-decided by their coverage (px); 0 = off; default 0. For lossy
  // frames: JPEG and video store colour at half resolution, so that the raw decision grows the
  // person by about a pixel all round (3% of IoU on a 1024 px view); 2 px then recovers it
  // (SilhouetteStageOptions::lossy_refine_band). On lossless frames the raw boundary is exact
  // and the refinement, misled by shading across the body's edge, measured slightly worse.
  int refine_band = 0;
  // The person's and the background's colours must differ by at least this for a pixel to be
  // re-decided (grey levels); nearer colours give no usable coverage; default 12.
  double refine_min_contrast = 12.0;

  Status Validate() const;
};

// `options` with its sizes in the pixels of an image of `size` (see size_reference), rounded down
// and kept within the bounds of Validate(); a closing radius under 2 px becomes 0 (one pixel
// closes the gaps between the legs of a small view); size_reference is 0 in the result.
// Unchanged when size_reference is 0.
SilhouetteOptions ScaledToImage(const SilhouetteOptions& options, cv::Size size);

// The gain g of `image` relative to `plate` (both CV_8UC3 of one size): the median over pixels of
// (B+G+R of image) / (B+G+R of plate), skipping dark and saturated pixels. A subject covering
// less than half the usable pixels does not move the median. The pixels are those of every
// GainRowStep(size)-th row from the first: at least kGainSamplePixels of them, all rows of an
// image of fewer than twice that (an eighth of the rows of a 1024 x 1024 view, which estimates
// the median of a whole image to about 1e-3; a pixel of the histogram costs four times as much
// as a pixel of the differencing). Returns 1 when fewer than 100 pixels are usable.
inline constexpr int kGainSamplePixels = 1 << 17;
int GainRowStep(cv::Size size);
double EstimateGain(const cv::Mat& image, const cv::Mat& plate);

// The silhouette of `image` (CV_8UC3) against the clean plate of the same camera (CV_8UC3, same
// size): CV_8UC1, 255 = person, 0 = background. Errors name both sizes or types on mismatch.
Result<cv::Mat> SilhouetteFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                    const SilhouetteOptions& options);

// The raw per-pixel foreground decision (before CleanMask) of SilhouetteFromPlate; `gain` gets
// the gain that was divided out (1 without compensation) when not null.
Result<cv::Mat> RawForegroundFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                       const SilhouetteOptions& options, double* gain = nullptr);

// Cleans a raw mask (CV_8UC1, >0 = foreground; colour masks are converted): median, opening,
// closing, connected components, holes. Returns a CV_8UC1 0/255 mask of the same size; an empty
// Mat for empty input or options that do not validate.
cv::Mat CleanMask(const cv::Mat& raw, const SilhouetteOptions& options);

// Re-decides the pixels of `mask` (CV_8UC1 0/255) within options.refine_band of its contour by
// their coverage: a pixel's colour I is modelled as a blend beta F + (1 - beta) B of the
// person's colour F (the mean colour of the mask's pixels at least refine_band + 1 inside, in a
// window around the pixel) and the background's B (`background` times its local shading: the
// ratio of image to background brightness over the pixels at least refine_band + 1 outside in
// that window, clamped to [shadow_min_ratio, max(highlight_max_ratio, gain)]; `gain` where there
// are none), so that a shadow beside the person is not blended in; the pixel is
// foreground when beta >= 1/2, i.e. when its centre is more likely inside than out. Pixels where
// |F - B| < refine_min_contrast, or without inner pixels near them, keep their decision. Returns
// the refined mask; the input unchanged for refine_band = 0.
cv::Mat RefineBoundary(const cv::Mat& mask, const cv::Mat& image, const cv::Mat& background,
                       double gain, const SilhouetteOptions& options);

// Intersection over union of two masks (>0 = inside) of one size; 1 when both are empty, 0 when
// the sizes differ.
double MaskIoU(const cv::Mat& a, const cv::Mat& b);

// The cleaning of masks from a learned background (BackgroundModelOptions::clean): sizes for a
// 1920 px view (size_reference), scaled to each view. A learned background is noisier than a
// clean plate, and video frames noisier than rendered ones: a pre-blur of 2 px and a median of 5
// px remove the speckle of the compression, an opening of 3 px the specks left, and a closing
// of 10 px (about 2 cm on a person 900 px tall) bridges the cracks where clothes match the floor;
// holes up to 30% of the mask are filled (the torso's inside where the person stood longest).
// On the Pose2Sim demo a closing of 20 or 30 px merged the parts of more hulls but grew the
// others beyond a person's volume. Components under half the largest's area are kept only
// within 150 px (8% of the view) of one that large: on the demo, the blobs that light changes
// leave on the floor were 27-42% of the person at 229-695 px from it, while the body's pieces
// cut off by the differencing lay within 91 px.
SilhouetteOptions LearnedModelCleaning();

struct BackgroundModelOptions {
  // kQuietMedian: a plate estimated from the learned frames (EstimateQuietPlate), then
  // differencing as against a clean plate (SilhouetteFromPlate with `clean`). A Gaussian mixture
  // takes the colour seen most often as the background, which fails where the person dwells: a
  // person walking on the spot covers the torso's pixels in most frames. Where a pixel's
  // neighbourhood is still, though, it shows the background, so that the frames with the least
  // local motion at a pixel give its background even when the person is there most of the time.
  enum class Method { kMog2, kKnn, kQuietMedian };
  Method method = Method::kQuietMedian;  // OpenCV's Gaussian mixture (MOG2), KNN, or the quiet
                                         // median; default MOG2
  int history = 200;  // frames the model remembers (frames); best set to the number of frames
                      // that will be learned; default 200
  double mog2_var_threshold = 16.0;  // MOG2 varThreshold (squared Mahalanobis distance), 16
  // MOG2 backgroundRatio: the weight share the background components must reach. A person who
  // covers a pixel in a fraction f of the learned frames stays foreground there while
  // 1 - f >= this; OpenCV's 0.9 absorbs a person seen at a pixel in 10% of the frames. 0.5.
  double mog2_background_ratio = 0.5;
  // KNN dist2Threshold (grey levels^2): two samples of noise sigma 3 per channel are at a squared
  // distance of 54 on average; OpenCV's 400 misses people close to the background. Default 64.
  double knn_dist2_threshold = 64.0;
  bool detect_shadows = true;     // let the model mark shadows, which become background, true
  double shadow_threshold = 0.4;  // darkest brightness ratio counted as shadow (the model's
                                  // shadow threshold tau), default 0.4
  bool compensate_gain = true;    // divide each frame by its gain against the first learned frame
                                  // (masks: against the learned background), so that lighting
                                  // drift is neither learned nor detected, true
  // kQuietMedian: the share of the learned frames, those with the least local motion at a pixel,
  // whose median is that pixel's background (dimensionless, in (0, 1]); default 0.1: a person
  // who stands still at a pixel for less than a tenth of the frames is not learned there
  // (measured on the Pose2Sim demo: 0.1 gave smaller hulls than 0.2 and 0.35).
  double quiet_fraction = 0.1;
  // kQuietMedian: side of the window over which the local motion is summed, as a fraction of the
  // image's larger side (dimensionless, in (0, 0.5]); default 0.03 (58 px of a 1920 px view): a
  // window wider than a limb sees the motion at the body's edges when the inside of a limb of
  // uniform colour moves without changing its pixels.
  double quiet_window = 0.03;
  // Pre-blur and post-processing (CleanMask) of the masks; default LearnedModelCleaning().
  SilhouetteOptions clean = LearnedModelCleaning();

  Status Validate() const;
};

// A background plate estimated from frames of one camera (CV_8UC3, one size, in time order,
// gain-normalised by the caller), for captures without clean plates: per pixel, the median of the
// max(1, round(quiet_fraction n)) frames in which the motion in a window around the pixel is
// least. The motion of frame t is the larger colour difference to the frames before and after it
// (in the order given), measured at a reduced resolution (the larger side about 480 px), which
// also chooses the frames per cell of that resolution. Needs at least 2 frames.
Result<cv::Mat> EstimateQuietPlate(const std::vector<cv::Mat>& frames,
                                   const BackgroundModelOptions& options);

// A background model of one camera, for captures without clean plates: fed frames of that camera
// (e.g. a subsample over the whole capture, so that a moving person is seldom at any pixel), it
// then gives masks of any frame.
class BackgroundModel {
 public:
  static Result<std::unique_ptr<BackgroundModel>> Create(const BackgroundModelOptions& options);
  ~BackgroundModel();

  // Updates the model with one frame (CV_8UC3; every frame the size of the first). The quiet
  // median keeps the frames (in the order learned, which should be time order) until Finish().
  Status Learn(const cv::Mat& frame);
  // Ends the learning: the quiet median estimates its plate and releases the frames (Learn is
  // then an error); nothing for the other methods. Mask() and BackgroundImage() call it.
  Status Finish();
  // The silhouette of `frame` (CV_8UC3) without updating the model: CV_8UC1 0/255, cleaned.
  Result<cv::Mat> Mask(const cv::Mat& frame);
  // The model's background image (CV_8UC3), at the gain of the first learned frame.
  Result<cv::Mat> BackgroundImage() const;
  int frames_learned() const;

 private:
  struct Impl;
  explicit BackgroundModel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocap
