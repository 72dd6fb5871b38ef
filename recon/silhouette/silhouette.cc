#include "recon/silhouette/silhouette.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define MOCAP_FOREGROUND_AVX2 1
#endif

#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

namespace mocap {
namespace {

std::string SizeString(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows);
}

std::string TypeString(const cv::Mat& m) { return cv::typeToString(m.type()); }

Status CheckColourImage(const cv::Mat& m, const std::string& what) {
  if (m.empty()) return InvalidArgument(what + " is empty");
  if (m.type() != CV_8UC3) {
    return InvalidArgument(what + " has type " + TypeString(m) + ", expected CV_8UC3 (BGR)");
  }
  return Status::Ok();
}

// CleanMask, and the bounding box of its result (empty when it is).
cv::Mat CleanMaskWithBox(const cv::Mat& raw, const SilhouetteOptions& given, cv::Rect* box);
// Whether RefineBoundary changes anything for these inputs (refine_band > 0, types and sizes).
bool RefinesBoundary(const cv::Mat& mask, const cv::Mat& image, const cv::Mat& background,
                     const SilhouetteOptions& options);
void RefineBoundaryInPlace(cv::Mat& mask, const cv::Rect& box, const cv::Mat& image,
                           const cv::Mat& background, double gain,
                           const SilhouetteOptions& options);

// Images whose buffers are recycled process-wide: a released buffer is kept for the next image
// of its size class instead of going back to the heap. The masks of a frame are then computed
// in memory that earlier frames mapped already; fresh memory costs a page fault per 4 KB, which
// on a megabyte per view costs more than the work done on it. Buffers of size classes a quarter
// of a power of two apart serve images of varying sizes (the crops around the person); at most
// kMaxIdleBytes are kept idle, the rest is freed.
class RecyclingAllocator final : public cv::MatAllocator {
 public:
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag, cv::UMatUsageFlags) const override {
    size_t total = CV_ELEM_SIZE(type);
    for (int i = dims - 1; i >= 0; --i) {
      if (step != nullptr) {
        if (data != nullptr && step[i] != cv::Mat::AUTO_STEP) {
          total = step[i];
        } else {
          step[i] = total;
        }
      }
      total *= sizes[i];
    }
    auto* u = new cv::UMatData(this);
    if (data != nullptr) {
      u->data = u->origdata = static_cast<uchar*>(data);
      u->flags |= cv::UMatData::USER_ALLOCATED;
      u->size = total;
      return u;
    }
    const size_t capacity = SizeClass(total);
    uchar* buffer = Take(capacity);
    if (buffer == nullptr) buffer = static_cast<uchar*>(cv::fastMalloc(capacity));
    u->data = u->origdata = buffer;
    u->size = capacity;
    return u;
  }

  bool allocate(cv::UMatData* u, cv::AccessFlag, cv::UMatUsageFlags) const override {
    return u != nullptr;
  }

  void deallocate(cv::UMatData* u) const override {
    if (u == nullptr) return;
    if (!(u->flags & cv::UMatData::USER_ALLOCATED) && !Keep(u->origdata, u->size)) {
      cv::fastFree(u->origdata);
    }
    delete u;
  }

 private:
  static constexpr size_t kMaxIdleBytes = size_t{96} << 20;
  static constexpr size_t kMinBytes = size_t{64} << 10;  // smaller buffers: the heap's business

  // The smallest of 2^k, 1.25 2^k, 1.5 2^k, 1.75 2^k that holds `bytes`, or `bytes` when small.
  static size_t SizeClass(size_t bytes) {
    if (bytes < kMinBytes) return bytes;
    size_t power = kMinBytes;
    while (power * 2 <= bytes) power *= 2;
    for (size_t quarters = 4; quarters <= 8; ++quarters) {
      if (power / 4 * quarters >= bytes) return power / 4 * quarters;
    }
    return power * 2;
  }

  uchar* Take(size_t capacity) const {
    if (capacity < kMinBytes) return nullptr;
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = idle_.find(capacity);
    if (it == idle_.end() || it->second.empty()) return nullptr;
    uchar* buffer = it->second.back();
    it->second.pop_back();
    idle_bytes_ -= capacity;
    return buffer;
  }

  bool Keep(uchar* buffer, size_t capacity) const {
    if (capacity < kMinBytes) return false;
    std::lock_guard<std::mutex> lock(mutex_);
    if (idle_bytes_ + capacity > kMaxIdleBytes) return false;
    idle_[capacity].push_back(buffer);
    idle_bytes_ += capacity;
    return true;
  }

  mutable std::mutex mutex_;
  mutable std::map<size_t, std::vector<uchar*>> idle_;  // guarded by mutex_
  mutable size_t idle_bytes_ = 0;                       // guarded by mutex_
};

// A `size` image of `type` with a recycled buffer, its contents undefined. OpenCV functions
// given it as their output write into it (the same size and type need no new buffer).
cv::Mat Recycled(cv::Size size, int type) {
  // Never destroyed: images may outlive every static object.
  static RecyclingAllocator* const allocator = new RecyclingAllocator();
  cv::Mat m;
  m.allocator = allocator;
  m.create(size, type);
  return m;
}

cv::Mat Blurred(const cv::Mat& m, double sigma) {
  if (sigma <= 0) return m;
  cv::Mat out = Recycled(m.size(), m.type());
  cv::GaussianBlur(m, out, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  return out;
}

cv::Mat Ellipse(int radius) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
}

// The frame divided by a gain (saturating), or the frame itself for a gain of 1.
cv::Mat DivideGain(const cv::Mat& frame, double gain) {
  if (gain == 1.0) return frame;
  cv::Mat out;
  frame.convertTo(out, -1, 1.0 / gain);
  return out;
}

// ---------------------------------------------------------------------------------------------
// CleanMask works on the runs of foreground pixels rather than on whole images: the person
// covers a small part of a view, so that labelling, distances and holes cost in proportion to
// the runs (a few per row of the person, one per speck) instead of to the pixels. The results
// are those of the image operations they replace (OpenCV's labelling, its 3x3 chamfer distance
// transform, labelling of the background), pixel for pixel.

// Pixels [x0, x1) of row y.
struct Run {
  int y, x0, x1;
};

// The runs of a binary image in row order: row y's are runs[row[y]] to runs[row[y + 1] - 1],
// in increasing x.
struct RunImage {
  std::vector<Run> runs;
  std::vector<int> row;  // rows + 1 entries
};

// Whether an 8-byte word has a zero byte.
inline bool HasZeroByte(uint64_t v) {
  return ((v - 0x0101010101010101ull) & ~v & 0x8080808080808080ull) != 0;
}

// The runs of nonzero pixels of `m` (CV_8UC1).
void FindRuns(const cv::Mat& m, RunImage* out) {
  out->runs.clear();
  out->row.assign(m.rows + 1, 0);
  const int w = m.cols;
  for (int y = 0; y < m.rows; ++y) {
    out->row[y] = static_cast<int>(out->runs.size());
    const uint8_t* p = m.ptr<uint8_t>(y);
    int x = 0;
    while (x < w) {
      // Background 8 pixels at a time: most of a view is empty.
      for (uint64_t v; x + 8 <= w; x += 8) {
        std::memcpy(&v, p + x, 8);
        if (v != 0) break;
      }
      while (x < w && p[x] == 0) ++x;
      if (x == w) break;
      const int x0 = x;
      for (uint64_t v; x + 8 <= w; x += 8) {
        std::memcpy(&v, p + x, 8);
        if (HasZeroByte(v)) break;
      }
      while (x < w && p[x] != 0) ++x;
      out->runs.push_back({y, x0, x});
    }
  }
  out->row[m.rows] = static_cast<int>(out->runs.size());
}

class DisjointSets {
 public:
  void Reset(int n) {
    parent_.resize(n);
    for (int i = 0; i < n; ++i) parent_[i] = i;
  }
  int Find(int i) {
    while (parent_[i] != i) {
      parent_[i] = parent_[parent_[i]];
      i = parent_[i];
    }
    return i;
  }
  // The smaller index becomes the root, so that a set's root is its first run.
  void Union(int a, int b) {
    a = Find(a);
    b = Find(b);
    if (a < b) {
      parent_[b] = a;
    } else if (b < a) {
      parent_[a] = b;
    }
  }

 private:
  std::vector<int> parent_;
};

// Joins the runs up to `rows` rows apart whose x ranges, widened by `gap` pixels, overlap, and
// the runs of one row less than `gap` pixels apart. rows = gap = 1 joins 8-connected runs,
// rows = 1 and gap = 0 4-connected ones, rows = gap = L the runs with pixels at a chessboard
// distance of at most L.
void LinkRuns(const RunImage& r, int rows, int gap, DisjointSets* sets) {
  const int height = static_cast<int>(r.row.size()) - 1;
  for (int y = 0; y < height; ++y) {
    const int begin = r.row[y], end = r.row[y + 1];
    for (int i = begin + 1; i < end; ++i) {
      if (r.runs[i].x0 < r.runs[i - 1].x1 + gap) sets->Union(i - 1, i);
    }
    for (int dy = 1; dy <= rows && dy <= y; ++dy) {
      int j = r.row[y - dy];
      const int j_end = r.row[y - dy + 1];
      for (int i = begin; i < end && j < j_end; ++i) {
        const Run& a = r.runs[i];
        while (j < j_end && r.runs[j].x1 + gap <= a.x0) ++j;
        for (int k = j; k < j_end && r.runs[k].x0 < a.x1 + gap; ++k) sets->Union(i, k);
      }
    }
  }
}

// Labels the sets of runs 0 .. n-1 in the order of their first runs; returns n.
int LabelSets(int num_runs, DisjointSets* sets, std::vector<int>* label) {
  label->resize(num_runs);
  int n = 0;
  for (int i = 0; i < num_runs; ++i) {
    const int root = sets->Find(i);
    (*label)[i] = root == i ? n++ : (*label)[root];
  }
  return n;
}

// Buffers of CleanMask, kept per thread from call to call.
struct CleanBuffers {
  RunImage input, fg, bg;
  DisjointSets sets;
  std::vector<int> label;
  std::vector<int> area;
  std::vector<uint8_t> flag;
  std::vector<int> kept_row;  // kept runs of each row: kept_runs[kept_row[y]] ..
  std::vector<int> kept_runs;
  std::vector<int> nearest;
  std::vector<cv::Rect> boxes;
  std::vector<cv::Rect> regions;
};

CleanBuffers& Buffers() {
  thread_local CleanBuffers buffers;
  return buffers;
}

// CleanMask's smoothing and morphology (median, opening, closing) of `mask` (CV_8UC1 0/255),
// in place, over the whole of `mask`.
void SmoothAndMorph(cv::Mat& mask, const SilhouetteOptions& options) {
  if (options.median_size > 0) cv::medianBlur(mask, mask, options.median_size);
  if (options.open_radius > 0) {
    cv::morphologyEx(mask, mask, cv::MORPH_OPEN, Ellipse(options.open_radius));
  }
  if (options.close_radius > 0) {
    // Pad so that the closing does not glue the mask to the image border.
    const int r = options.close_radius;
    cv::Mat padded;
    cv::copyMakeBorder(mask, padded, r, r, r, r, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::morphologyEx(padded, padded, cv::MORPH_CLOSE, Ellipse(r));
    mask = padded(cv::Rect(r, r, mask.cols, mask.rows)).clone();
  }
}

cv::Rect Grown(const cv::Rect& r, int by, const cv::Rect& bounds) {
  return cv::Rect(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by) & bounds;
}

// SmoothAndMorph of `binary > 0` (binary CV_8UC1), computed only where its result can be
// nonzero. The filters are local: a pixel of the result depends on the input within a
// chessboard distance of reach = h + 2 open_radius + 2 close_radius (h the median's radius),
// and is nonzero only within h + close_radius of input foreground that survives the first of
// the filters. So the input foreground is grouped into clusters (pixels at most 2h apart, at
// least 8-connected: every median window sees one cluster at most); a cluster too small for
// the median (fewer pixels than half its window, counting the copies of pixels on the image
// border that the median's replicated border adds) or, without a median, for the opening's
// erosion (fewer pixels than the kernel has within the image) leaves nothing; around each other
// cluster the filters run on a crop of the input grown by `reach`, where, away from the crop's
// cut edges, they give the whole image's values (at the image's own edges the crop's border
// rules are the image's).
cv::Mat SmoothedAndMorphed(const cv::Mat& binary, const SilhouetteOptions& options,
                           CleanBuffers& b) {
  const cv::Rect image(0, 0, binary.cols, binary.rows);
  const int h = options.median_size / 2, ro = options.open_radius, rc = options.close_radius;
  const int reach = h + 2 * ro + 2 * rc;
  auto whole = [&] {
    cv::Mat m = binary > 0;
    SmoothAndMorph(m, options);
    return m;
  };
  FindRuns(binary, &b.input);
  const int nr = static_cast<int>(b.input.runs.size());
  const int link = std::max(1, 2 * h);
  b.sets.Reset(nr);
  LinkRuns(b.input, link, link, &b.sets);
  const int n = LabelSets(nr, &b.sets, &b.label);
  b.area.assign(n, 0);
  b.boxes.assign(n, cv::Rect());
  for (int i = 0; i < nr; ++i) {
    const Run& r = b.input.runs[i];
    const int c = b.label[i];
    b.area[c] += r.x1 - r.x0;
    b.boxes[c] |= cv::Rect(r.x0, r.y, r.x1 - r.x0, 1);
  }
  // The fewest pixels a cluster needs for the first filter to leave anything.
  int open_min = 0;
  if (ro > 0 && binary.cols >= 2 * ro + 1 && binary.rows >= 2 * ro + 1) {
    // The erosion treats the outside as foreground; at least a quarter of the kernel (with its
    // axes) lies inside the image wherever its centre is.
    const cv::Mat kernel = Ellipse(ro);
    open_min = cv::countNonZero(kernel(cv::Rect(ro, ro, ro + 1, ro + 1)));
  }
  std::vector<cv::Rect>& regions = b.regions;
  regions.clear();
  for (int c = 0; c < n; ++c) {
    const cv::Rect& box = b.boxes[c];
    bool alive = true;
    if (h > 0) {
      // A pixel on the border appears up to h + 1 times along that axis in a replicated
      // window, up to 2h + 1 times along an axis one pixel long.
      auto copies = [h](int begin, int end, int length) -> long {
        if (length == 1) return 2 * h + 1;
        return begin == 0 || end == length ? h + 1 : 1;
      };
      const int side = options.median_size;
      alive = b.area[c] * copies(box.x, box.br().x, binary.cols) *
                  copies(box.y, box.br().y, binary.rows) >=
              (side * side + 1) / 2;
    } else if (open_min > 0) {
      alive = b.area[c] >= open_min;
    }
    if (alive) regions.push_back(Grown(box, h + rc, image));
  }
  // Regions whose crops overlap are merged, so that no pixel is computed twice.
  constexpr size_t kMaxRegions = 256;
  if (regions.size() > kMaxRegions) return whole();
  for (bool merged = true; merged;) {
    merged = false;
    for (size_t i = 0; i < regions.size(); ++i) {
      for (size_t j = i + 1; j < regions.size(); ++j) {
        if ((Grown(regions[i], reach, image) & Grown(regions[j], reach, image)).empty()) continue;
        regions[i] |= regions[j];
        regions[j] = regions.back();
        regions.pop_back();
        merged = true;
        --j;
      }
    }
  }
  long crop_area = 0;
  for (const cv::Rect& r : regions) crop_area += Grown(r, reach, image).area();
  if (2 * crop_area > image.area()) return whole();
  cv::Mat out = Recycled(binary.size(), CV_8UC1);
  out.setTo(0);
  for (const cv::Rect& r : regions) {
    const cv::Rect crop = Grown(r, reach, image);
    cv::Mat m = binary(crop) > 0;
    SmoothAndMorph(m, options);
    m(r - crop.tl()).copyTo(out(r));
  }
  return out;
}

// The chamfer distance of OpenCV's 3x3 distance transform for DIST_L2 (a = 0.955 per step
// along an axis, b = 1.3693 per diagonal step), in its fixed-point units of 2^-16: between
// pixels dx, dy apart, b min(dx, dy) + a (max - min). The transform computes exactly the
// smallest of these over the zero pixels, in integers.
constexpr int kChamferShift = 16;
inline int ChamferAxis() { return cvRound(0.955f * (1 << kChamferShift)); }
inline int ChamferDiagonal() { return cvRound(1.3693f * (1 << kChamferShift)); }

// ---------------------------------------------------------------------------------------------
// Plate differencing, 16 pixels at a time where the CPU has 128-bit vectors. The vector code
// does the scalar code's float operations in the same order (IEEE arithmetic, no fused
// multiply-adds), so that both give the same bits.

// The thresholds of RawForegroundFromPlate's per-pixel decision.
struct PixelTest {
  float inv_gain;    // 1 / the gain divided out
  float cd2_max;     // chroma_threshold^2
  float lo, hi;      // shadow_min_ratio, highlight_max_ratio
  float bright_max;  // highlight_threshold
};

// Whether the pixel of colour `i` (BGR) is foreground against the plate colour `b`.
inline bool ForegroundPixel(const uint8_t* i, const uint8_t* b, const PixelTest& t) {
  std::array<float, 3> c, p;
  float cp = 0, pp = 0;
  for (int ch = 0; ch < 3; ++ch) {
    c[ch] = i[ch] * t.inv_gain;
    // A black plate pixel has no chromaticity; one grey level keeps alpha defined.
    p[ch] = std::max(1.0f, static_cast<float>(b[ch]));
    cp += c[ch] * p[ch];
    pp += p[ch] * p[ch];
  }
  // Brightness distortion: the scale of the plate colour closest to the pixel's.
  const float alpha = cp / pp;
  // Chromatic distortion: the distance of the pixel's colour from alpha times the plate.
  float cd2 = 0;
  for (int ch = 0; ch < 3; ++ch) {
    const float d = c[ch] - alpha * p[ch];
    cd2 += d * d;
  }
  const bool chromatic = cd2 > t.cd2_max;
  const bool too_dark = alpha < t.lo;
  const bool too_bright = alpha > t.hi && (alpha - 1.0f) * std::sqrt(pp) > t.bright_max;
  return chromatic || too_dark || too_bright;
}

#if CV_SIMD128
// The 16 bytes of `v` as four vectors of 4 floats.
inline void ToFloats(const cv::v_uint8x16& v, cv::v_float32x4 out[4]) {
  cv::v_uint16x8 lo, hi;
  cv::v_expand(v, lo, hi);
  cv::v_uint32x4 a, b, c, d;
  cv::v_expand(lo, a, b);
  cv::v_expand(hi, c, d);
  out[0] = cv::v_cvt_f32(cv::v_reinterpret_as_s32(a));
  out[1] = cv::v_cvt_f32(cv::v_reinterpret_as_s32(b));
  out[2] = cv::v_cvt_f32(cv::v_reinterpret_as_s32(c));
  out[3] = cv::v_cvt_f32(cv::v_reinterpret_as_s32(d));
}
#endif

#if MOCAP_FOREGROUND_AVX2
// The blue, green and red bytes of 8 BGR pixels (24 bytes at `p`, none read beyond) as 8 floats
// each.
__attribute__((target("avx2"))) inline void LoadBgr8(const uint8_t* p, __m256 out[3]) {
  const __m128i lo = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  const __m128i hi = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(p + 16));
  // Bytes 0-15 of the pixels are in `lo`, 16-23 in `hi`; channel c of pixel i is byte 3 i + c.
  static const int8_t kLo[3][16] = {{0, 3, 6, 9, 12, 15, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
                                    {1, 4, 7, 10, 13, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1},
                                    {2, 5, 8, 11, 14, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1}};
  static const int8_t kHi[3][16] = {{-1, -1, -1, -1, -1, -1, 2, 5, -1, -1, -1, -1, -1, -1, -1, -1},
                                    {-1, -1, -1, -1, -1, 0, 3, 6, -1, -1, -1, -1, -1, -1, -1, -1},
                                    {-1, -1, -1, -1, -1, 1, 4, 7, -1, -1, -1, -1, -1, -1, -1, -1}};
  for (int c = 0; c < 3; ++c) {
    const __m128i bytes = _mm_or_si128(
        _mm_shuffle_epi8(lo, _mm_loadu_si128(reinterpret_cast<const __m128i*>(kLo[c]))),
        _mm_shuffle_epi8(hi, _mm_loadu_si128(reinterpret_cast<const __m128i*>(kHi[c]))));
    out[c] = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(bytes));
  }
}

// ForegroundRow's pixels x0, x0 + 8, ... while 8 remain, 8 at a time in AVX2, with the scalar
// test's operations in its order (no fused multiply-adds), so bit for bit the same; returns the
// first pixel not done.
__attribute__((target("avx2"))) int ForegroundRowAvx2(const uint8_t* image, const uint8_t* plate,
                                                      int width, const PixelTest& t, uint8_t* out) {
  const __m256 inv_gain = _mm256_set1_ps(t.inv_gain), one = _mm256_set1_ps(1.0f);
  const __m256 cd2_max = _mm256_set1_ps(t.cd2_max), lo = _mm256_set1_ps(t.lo);
  const __m256 hi = _mm256_set1_ps(t.hi), bright_max = _mm256_set1_ps(t.bright_max);
  int x = 0;
  for (; x + 8 <= width; x += 8) {
    __m256 fi[3], fp[3];
    LoadBgr8(image + 3 * x, fi);
    LoadBgr8(plate + 3 * x, fp);
    const __m256 c0 = _mm256_mul_ps(fi[0], inv_gain), c1 = _mm256_mul_ps(fi[1], inv_gain),
                 c2 = _mm256_mul_ps(fi[2], inv_gain);
    const __m256 p0 = _mm256_max_ps(one, fp[0]), p1 = _mm256_max_ps(one, fp[1]),
                 p2 = _mm256_max_ps(one, fp[2]);
    const __m256 cp = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(c0, p0), _mm256_mul_ps(c1, p1)),
                                    _mm256_mul_ps(c2, p2));
    const __m256 pp = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(p0, p0), _mm256_mul_ps(p1, p1)),
                                    _mm256_mul_ps(p2, p2));
    const __m256 alpha = _mm256_div_ps(cp, pp);
    const __m256 d0 = _mm256_sub_ps(c0, _mm256_mul_ps(alpha, p0));
    const __m256 d1 = _mm256_sub_ps(c1, _mm256_mul_ps(alpha, p1));
    const __m256 d2 = _mm256_sub_ps(c2, _mm256_mul_ps(alpha, p2));
    const __m256 cd2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(d0, d0), _mm256_mul_ps(d1, d1)),
                                     _mm256_mul_ps(d2, d2));
    __m256 yes =
        _mm256_or_ps(_mm256_cmp_ps(cd2, cd2_max, _CMP_GT_OQ), _mm256_cmp_ps(alpha, lo, _CMP_LT_OQ));
    const __m256 bright = _mm256_cmp_ps(alpha, hi, _CMP_GT_OQ);
    // The square root only where some pixel is brighter than the highlight ratio: seldom.
    if (_mm256_movemask_ps(bright) != 0) {
      const __m256 excess = _mm256_mul_ps(_mm256_sub_ps(alpha, one), _mm256_sqrt_ps(pp));
      yes = _mm256_or_ps(yes, _mm256_and_ps(bright, _mm256_cmp_ps(excess, bright_max, _CMP_GT_OQ)));
    }
    // All-ones lanes pack to 255, zero lanes to 0.
    const __m256i lanes = _mm256_castps_si256(yes);
    const __m128i words =
        _mm_packs_epi32(_mm256_castsi256_si128(lanes), _mm256_extracti128_si256(lanes, 1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(out + x), _mm_packs_epi16(words, words));
  }
  return x;
}

bool HasAvx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}
#endif

// One row of RawForegroundFromPlate: `image` and `plate` BGR, `out` 255 = foreground.
void ForegroundRow(const uint8_t* image, const uint8_t* plate, int width, const PixelTest& t,
                   uint8_t* out) {
  int x = 0;
#if MOCAP_FOREGROUND_AVX2
  // Fewer than 8 pixels are left after it, so the 16-pixel loop below does nothing and the
  // scalar loop at the end takes the rest.
  if (HasAvx2()) x = ForegroundRowAvx2(image, plate, width, t, out);
#endif
#if CV_SIMD128
  const cv::v_float32x4 inv_gain = cv::v_setall_f32(t.inv_gain), one = cv::v_setall_f32(1.0f);
  const cv::v_float32x4 cd2_max = cv::v_setall_f32(t.cd2_max), lo = cv::v_setall_f32(t.lo);
  const cv::v_float32x4 hi = cv::v_setall_f32(t.hi), bright_max = cv::v_setall_f32(t.bright_max);
  for (; x + 16 <= width; x += 16) {
    cv::v_uint8x16 i8[3], p8[3];
    cv::v_load_deinterleave(image + 3 * x, i8[0], i8[1], i8[2]);
    cv::v_load_deinterleave(plate + 3 * x, p8[0], p8[1], p8[2]);
    cv::v_float32x4 fi[3][4], fp[3][4];
    for (int ch = 0; ch < 3; ++ch) {
      ToFloats(i8[ch], fi[ch]);
      ToFloats(p8[ch], fp[ch]);
    }
    cv::v_int32x4 fg[4];
    for (int q = 0; q < 4; ++q) {
      const cv::v_float32x4 c0 = fi[0][q] * inv_gain, c1 = fi[1][q] * inv_gain,
                            c2 = fi[2][q] * inv_gain;
      const cv::v_float32x4 p0 = cv::v_max(one, fp[0][q]), p1 = cv::v_max(one, fp[1][q]),
                            p2 = cv::v_max(one, fp[2][q]);
      const cv::v_float32x4 cp = (c0 * p0 + c1 * p1) + c2 * p2;
      const cv::v_float32x4 pp = (p0 * p0 + p1 * p1) + p2 * p2;
      const cv::v_float32x4 alpha = cp / pp;
      const cv::v_float32x4 d0 = c0 - alpha * p0, d1 = c1 - alpha * p1, d2 = c2 - alpha * p2;
      const cv::v_float32x4 cd2 = (d0 * d0 + d1 * d1) + d2 * d2;
      cv::v_float32x4 yes = (cd2 > cd2_max) | (alpha < lo);
      const cv::v_float32x4 bright = alpha > hi;
      // The square root only where some pixel is brighter than the highlight ratio: seldom.
      if (cv::v_check_any(bright)) {
        yes = yes | (bright & ((alpha - one) * cv::v_sqrt(pp) > bright_max));
      }
      fg[q] = cv::v_reinterpret_as_s32(yes);
    }
    // All-ones lanes pack to 255, zero lanes to 0.
    const cv::v_int8x16 bytes = cv::v_pack(cv::v_pack(fg[0], fg[1]), cv::v_pack(fg[2], fg[3]));
    cv::v_store(out + x, cv::v_reinterpret_as_u8(bytes));
  }
#endif
  for (; x < width; ++x) out[x] = ForegroundPixel(image + 3 * x, plate + 3 * x, t) ? 255 : 0;
}

// EstimateGain's histogram of brightness ratios, 1024 bins per unit ratio in [0, 4).
constexpr int kGainBins = 4096;
constexpr double kGainMaxRatio = 4.0;

// The bin of a pixel of brightness `sum_image` (B+G+R) over a plate's `sum_plate` (>= 30):
// floor(ratio / 4 * 4096) of the ratio in double precision, which is floor(1024 sum_image /
// sum_plate): a ratio of integers below 766 is never within a rounding error of a multiple of
// 1/1024 without being one.
inline int GainBin(int sum_image, int sum_plate) {
  const double ratio = sum_image / static_cast<double>(sum_plate);
  return std::min(kGainBins - 1, static_cast<int>(ratio / kGainMaxRatio * kGainBins));
}

// EstimateGain's histograms: 4 copies, so that a run of pixels in one bin does not wait on one
// counter, each with a last bin that counts the pixels not used.
constexpr int kGainCopyBins = kGainBins + 1;

// Adds the pixels of one row to `histograms` (see kGainCopyBins).
void GainRow(const uint8_t* image, const uint8_t* plate, int width, int* histograms) {
  int x = 0;
#if CV_SIMD128
  const cv::v_uint8x16 saturated = cv::v_setall_u8(250);
  const cv::v_uint16x8 dark = cv::v_setall_u16(30);
  const cv::v_float32x4 scale = cv::v_setall_f32(1024.0f);
  const cv::v_int32x4 last = cv::v_setall_s32(kGainBins - 1);
  const cv::v_int32x4 unused = cv::v_setall_s32(kGainBins);
  alignas(16) int bins[16];
  for (; x + 16 <= width; x += 16) {
    cv::v_uint8x16 a[3], b[3];
    cv::v_load_deinterleave(image + 3 * x, a[0], a[1], a[2]);
    cv::v_load_deinterleave(plate + 3 * x, b[0], b[1], b[2]);
    const cv::v_uint8x16 brightest =
        cv::v_max(cv::v_max(cv::v_max(a[0], a[1]), cv::v_max(a[2], b[0])), cv::v_max(b[1], b[2]));
    cv::v_uint16x8 sa[2], sb[2], t0, t1;
    cv::v_expand(a[0], sa[0], sa[1]);
    cv::v_expand(b[0], sb[0], sb[1]);
    for (int ch = 1; ch < 3; ++ch) {
      cv::v_expand(a[ch], t0, t1);
      sa[0] += t0;
      sa[1] += t1;
      cv::v_expand(b[ch], t0, t1);
      sb[0] += t0;
      sb[1] += t1;
    }
    const cv::v_uint8x16 ok =
        (brightest < saturated) &
        cv::v_reinterpret_as_u8(cv::v_pack(cv::v_reinterpret_as_s16(sb[0] >= dark),
                                           cv::v_reinterpret_as_s16(sb[1] >= dark)));
    // The lanes' masks, widened to 32 bits: 0 or -1.
    cv::v_int16x8 ok16[2];
    cv::v_expand(cv::v_reinterpret_as_s8(ok), ok16[0], ok16[1]);
    for (int half = 0; half < 2; ++half) {
      cv::v_int32x4 ok32[2];
      cv::v_expand(ok16[half], ok32[0], ok32[1]);
      cv::v_uint32x4 wa[2], wb[2];
      cv::v_expand(sa[half], wa[0], wa[1]);
      cv::v_expand(sb[half], wb[0], wb[1]);
      for (int q = 0; q < 2; ++q) {
        // floor(1024 a / b) from the float quotient, which can round up to the next integer
        // only: the products are below 2^24, so exact, and tell when it did.
        const cv::v_float32x4 fa = cv::v_cvt_f32(cv::v_reinterpret_as_s32(wa[q])) * scale;
        const cv::v_float32x4 fb = cv::v_cvt_f32(cv::v_reinterpret_as_s32(wb[q]));
        cv::v_int32x4 bin = cv::v_trunc(fa / fb);
        bin += cv::v_reinterpret_as_s32(cv::v_cvt_f32(bin) * fb > fa);  // -1 where it did
        bin = cv::v_select(ok32[q], cv::v_min(bin, last), unused);
        cv::v_store_aligned(bins + 8 * half + 4 * q, bin);
      }
    }
    for (int i = 0; i < 16; i += 4) {
      ++histograms[bins[i]];
      ++histograms[kGainCopyBins + bins[i + 1]];
      ++histograms[2 * kGainCopyBins + bins[i + 2]];
      ++histograms[3 * kGainCopyBins + bins[i + 3]];
    }
  }
#endif
  for (; x < width; ++x) {
    const uint8_t* a = image + 3 * x;
    const uint8_t* b = plate + 3 * x;
    // Dark plate pixels give noisy ratios; saturated ones clip the gain.
    const int sp = b[0] + b[1] + b[2];
    const bool used = sp >= 30 && std::max({a[0], a[1], a[2], b[0], b[1], b[2]}) < 250;
    ++histograms[(x & 3) * kGainCopyBins + (used ? GainBin(a[0] + a[1] + a[2], sp) : kGainBins)];
  }
}

}  // namespace

Status SilhouetteOptions::Validate() const {
  if (!(blur_sigma >= 0 && blur_sigma <= 20)) {
    return InvalidArgument("silhouette: blur_sigma must be in [0, 20] px");
  }
  if (!(chroma_threshold > 0 && chroma_threshold <= 442)) {
    return InvalidArgument("silhouette: chroma_threshold must be in (0, 442] grey levels");
  }
  if (!(shadow_min_ratio >= 0 && shadow_min_ratio < 1)) {
    return InvalidArgument("silhouette: shadow_min_ratio must be in [0, 1)");
  }
  if (!(highlight_max_ratio >= 1 && highlight_max_ratio <= 10)) {
    return InvalidArgument("silhouette: highlight_max_ratio must be in [1, 10]");
  }
  if (!(highlight_threshold >= 0 && highlight_threshold <= 442)) {
    return InvalidArgument("silhouette: highlight_threshold must be in [0, 442] grey levels");
  }
  if (!(max_gain_change > 0 && max_gain_change < 1)) {
    return InvalidArgument("silhouette: max_gain_change must be in (0, 1)");
  }
  if (median_size < 0 || median_size > 15 || (median_size > 0 && median_size % 2 == 0)) {
    return InvalidArgument("silhouette: median_size must be 0 or odd in [1, 15] px");
  }
  if (open_radius < 0 || open_radius > 50) {
    return InvalidArgument("silhouette: open_radius must be in [0, 50] px");
  }
  if (close_radius < 0 || close_radius > 50) {
    return InvalidArgument("silhouette: close_radius must be in [0, 50] px");
  }
  if (!(component_fraction > 0 && component_fraction <= 1)) {
    return InvalidArgument("silhouette: component_fraction must be in (0, 1]");
  }
  if (attach_distance < 0 || attach_distance > 100) {
    return InvalidArgument("silhouette: attach_distance must be in [0, 100] px");
  }
  if (far_distance < 0 || far_distance > 1000) {
    return InvalidArgument("silhouette: far_distance must be in [0, 1000] px");
  }
  if (!(far_fraction > 0 && far_fraction <= 1)) {
    return InvalidArgument("silhouette: far_fraction must be in (0, 1]");
  }
  if (min_component_area < 0) {
    return InvalidArgument("silhouette: min_component_area must be >= 0 px");
  }
  if (!(max_hole_fraction >= 0 && max_hole_fraction <= 1)) {
    return InvalidArgument("silhouette: max_hole_fraction must be in [0, 1]");
  }
  if (refine_band < 0 || refine_band > 10) {
    return InvalidArgument("silhouette: refine_band must be in [0, 10] px");
  }
  if (!(refine_min_contrast >= 0 && refine_min_contrast <= 442)) {
    return InvalidArgument("silhouette: refine_min_contrast must be in [0, 442] grey levels");
  }
  if (!(size_reference >= 0 && size_reference <= 100000)) {
    return InvalidArgument("silhouette: size_reference must be in [0, 100000] px");
  }
  return Status::Ok();
}

SilhouetteOptions LearnedModelCleaning() {
  SilhouetteOptions o;
  o.size_reference = 1920.0;
  o.blur_sigma = 2.0;
  o.median_size = 5;
  o.open_radius = 3;
  o.close_radius = 10;
  o.max_hole_fraction = 0.3;
  o.far_distance = 150;
  return o;
}

SilhouetteOptions ScaledToImage(const SilhouetteOptions& options, cv::Size size) {
  SilhouetteOptions o = options;
  if (options.size_reference <= 0 || size.width <= 0 || size.height <= 0) return o;
  const double f = std::max(size.width, size.height) / options.size_reference;
  auto scaled = [f](int px, int max) {
    // Rounded down: a radius of one pixel is not small on a small view.
    return std::clamp(static_cast<int>(std::floor(px * f + 1e-9)), 0, max);
  };
  o.blur_sigma = std::min(20.0, options.blur_sigma * f);
  if (options.median_size > 0) {
    // The median's radius scales; its side stays odd.
    const int radius = static_cast<int>(std::floor((options.median_size - 1) / 2 * f + 1e-9));
    o.median_size = std::min(15, 2 * radius + 1);
    if (o.median_size == 1) o.median_size = 0;
  }
  o.open_radius = scaled(options.open_radius, 50);
  o.close_radius = scaled(options.close_radius, 50);
  // A closing of one pixel already bridges the gaps between the legs of a person 100 px tall
  // (measured on 320 px views: IoU 0.91 against 0.96 without), so that a scaled closing that
  // small is none.
  if (o.close_radius < 2) o.close_radius = 0;
  o.attach_distance = scaled(options.attach_distance, 100);
  // At least one pixel: a scaled rule stays a rule.
  if (options.far_distance > 0) o.far_distance = std::max(1, scaled(options.far_distance, 1000));
  o.min_component_area = static_cast<int>(std::lround(options.min_component_area * f * f));
  o.size_reference = 0.0;
  return o;
}

int GainRowStep(cv::Size size) {
  return std::max(
      1, static_cast<int>(static_cast<int64_t>(size.width) * size.height / kGainSamplePixels));
}

double EstimateGain(const cv::Mat& image, const cv::Mat& plate) {
  if (image.empty() || image.type() != CV_8UC3 || plate.type() != CV_8UC3 ||
      image.size() != plate.size()) {
    return 1.0;
  }
  // A histogram of the ratios in [0, 4) at a resolution of 1/1024: the median to that precision
  // in one pass, without sorting a million values.
  thread_local std::vector<int> histograms;
  histograms.assign(4 * kGainCopyBins, 0);
  const int step = GainRowStep(image.size());
  for (int y = 0; y < image.rows; y += step) {
    GainRow(image.ptr<uint8_t>(y), plate.ptr<uint8_t>(y), image.cols, histograms.data());
  }
  std::vector<int> histogram(kGainBins, 0);
  int count = 0;
  for (int bin = 0; bin < kGainBins; ++bin) {
    for (int copy = 0; copy < 4; ++copy) histogram[bin] += histograms[copy * kGainCopyBins + bin];
    count += histogram[bin];
  }
  if (count < 100) return 1.0;
  const double half = 0.5 * count;
  int cumulative = 0;
  for (int bin = 0; bin < kGainBins; ++bin) {
    if (cumulative + histogram[bin] >= half) {
      const double within = (half - cumulative) / std::max(1, histogram[bin]);
      return (bin + within) * kGainMaxRatio / kGainBins;
    }
    cumulative += histogram[bin];
  }
  return 1.0;
}

namespace {

Status CheckImageAndPlate(const cv::Mat& image, const cv::Mat& plate) {
  MOCAP_RETURN_IF_ERROR(CheckColourImage(image, "image"));
  MOCAP_RETURN_IF_ERROR(CheckColourImage(plate, "plate"));
  if (image.size() != plate.size()) {
    return InvalidArgument("image size " + SizeString(image) + " does not match plate size " +
                           SizeString(plate));
  }
  return Status::Ok();
}

// RawForegroundFromPlate of a frame and a plate both blurred by options.blur_sigma already,
// `options` scaled to the image, the inputs checked. May throw cv::Exception.
Result<cv::Mat> RawForegroundOfBlurred(const cv::Mat& img, const cv::Mat& bg,
                                       const SilhouetteOptions& options, double* gain_out) {
  double gain = 1.0;
  if (options.compensate_gain) {
    gain = EstimateGain(img, bg);
    if (std::abs(gain - 1.0) > options.max_gain_change) {
      return InvalidArgument("image brightness is " + std::to_string(gain) +
                             " times the plate's, beyond the allowed change of " +
                             std::to_string(options.max_gain_change) +
                             ": is it the plate of this camera?");
    }
  }
  if (gain_out != nullptr) *gain_out = gain;
  PixelTest test;
  test.inv_gain = static_cast<float>(1.0 / gain);
  test.cd2_max = static_cast<float>(options.chroma_threshold * options.chroma_threshold);
  test.lo = static_cast<float>(options.shadow_min_ratio);
  test.hi = static_cast<float>(options.highlight_max_ratio);
  test.bright_max = static_cast<float>(options.highlight_threshold);
  cv::Mat raw = Recycled(img.size(), CV_8UC1);
  cv::parallel_for_(cv::Range(0, img.rows), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y) {
      ForegroundRow(img.ptr<uint8_t>(y), bg.ptr<uint8_t>(y), img.cols, test, raw.ptr<uint8_t>(y));
    }
  });
  return raw;
}

// SilhouetteFromPlate with the plate's blur done (`blurred_plate`: `plate` blurred by
// options.blur_sigma, the same Mat when that is 0), `options` scaled to the image.
Result<cv::Mat> SilhouetteOfPlate(const cv::Mat& image, const cv::Mat& plate,
                                  const cv::Mat& blurred_plate, const SilhouetteOptions& options) {
  MOCAP_RETURN_IF_ERROR(CheckImageAndPlate(image, plate));
  try {
    double gain = 1.0;
    MOCAP_ASSIGN_OR_RETURN(
        const cv::Mat raw,
        RawForegroundOfBlurred(Blurred(image, options.blur_sigma), blurred_plate, options, &gain));
    cv::Rect box;
    cv::Mat mask = CleanMaskWithBox(raw, options, &box);
    // RefineBoundary(mask, ...) without a copy of the mask, which is ours.
    if (RefinesBoundary(mask, image, plate, options) && box.area() > 0) {
      RefineBoundaryInPlace(mask, box, image, plate, gain, options);
    }
    return mask;
  } catch (const cv::Exception& e) {
    return Internal(std::string("silhouette: OpenCV: ") + e.what());
  }
}

}  // namespace

Result<cv::Mat> RawForegroundFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                       const SilhouetteOptions& given, double* gain_out) {
  MOCAP_RETURN_IF_ERROR(given.Validate());
  const SilhouetteOptions options = ScaledToImage(given, image.size());
  MOCAP_RETURN_IF_ERROR(CheckImageAndPlate(image, plate));
  try {
    return RawForegroundOfBlurred(Blurred(image, options.blur_sigma),
                                  Blurred(plate, options.blur_sigma), options, gain_out);
  } catch (const cv::Exception& e) {
    return Internal(std::string("silhouette: OpenCV: ") + e.what());
  }
}

Result<cv::Mat> SilhouetteFromPlate(const cv::Mat& image, const cv::Mat& plate,
                                    const SilhouetteOptions& given) {
  MOCAP_RETURN_IF_ERROR(given.Validate());
  const SilhouetteOptions options = ScaledToImage(given, image.size());
  MOCAP_RETURN_IF_ERROR(CheckImageAndPlate(image, plate));
  try {
    return SilhouetteOfPlate(image, plate, Blurred(plate, options.blur_sigma), options);
  } catch (const cv::Exception& e) {
    return Internal(std::string("silhouette: OpenCV: ") + e.what());
  }
}

namespace {

cv::Mat CleanMaskWithBox(const cv::Mat& raw, const SilhouetteOptions& given, cv::Rect* box) {
  *box = cv::Rect();
  if (raw.empty() || !given.Validate().ok()) return cv::Mat();
  const SilhouetteOptions options = ScaledToImage(given, raw.size());
  if (raw.channels() != 1 && raw.channels() != 3 && raw.channels() != 4) return cv::Mat();
  // `binary`: CV_8UC1, foreground where nonzero.
  cv::Mat binary = raw;
  if (raw.channels() != 1) {
    cv::Mat grey;
    cv::cvtColor(raw, grey, raw.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    binary = grey > 0;
  } else if (raw.depth() != CV_8U) {
    binary = raw > 0;
  }
  const cv::Size size = binary.size();
  CleanBuffers& b = Buffers();
  if (options.median_size > 0 || options.open_radius > 0 || options.close_radius > 0) {
    FindRuns(SmoothedAndMorphed(binary, options, b), &b.fg);
  } else {
    FindRuns(binary, &b.fg);
  }
  const std::vector<Run>& runs = b.fg.runs;
  const int nr = static_cast<int>(runs.size());

  // Connected components (8-connected): keep those within component_fraction of the largest.
  b.sets.Reset(nr);
  LinkRuns(b.fg, 1, 1, &b.sets);
  const int n = LabelSets(nr, &b.sets, &b.label);
  std::vector<int>& area = b.area;
  area.assign(n, 0);
  for (int i = 0; i < nr; ++i) area[b.label[i]] += runs[i].x1 - runs[i].x0;
  int largest = 0;
  for (int c = 0; c < n; ++c) largest = std::max(largest, area[c]);
  const double keep_area = std::max(static_cast<double>(options.min_component_area),
                                    options.component_fraction * largest);
  // With far_distance, only components of at least far_fraction of the largest are kept
  // wherever they are; those between keep_area and that must lie within far_distance of them.
  const double core_area =
      options.far_distance > 0 ? std::max(keep_area, options.far_fraction * largest) : keep_area;
  std::vector<uint8_t>& keep = b.flag;
  keep.assign(n, 0);
  int kept_area = 0;
  for (int c = 0; c < n; ++c) {
    if (area[c] >= core_area) {
      keep[c] = 1;
      kept_area += area[c];
    }
  }
  // Keeps the components not kept yet with min_area <= area < max_area whose distance to the
  // kept components is at most max_distance: the distance transform of the kept components,
  // OpenCV's DIST_L2 with a 3x3 mask, at the candidate's nearest pixel, i.e. the smallest
  // chamfer distance between its runs and the kept runs. The chamfer distance is at least
  // `axis` per pixel of chessboard distance, which bounds the rows to look at.
  auto keep_near = [&](int max_distance, double min_area, double max_area) {
    bool any = false;
    for (int c = 0; c < n && !any; ++c) any = !keep[c] && area[c] >= min_area && area[c] < max_area;
    if (!any || max_distance <= 0 || kept_area == 0) return;
    auto candidate = [&](int c) { return !keep[c] && area[c] >= min_area && area[c] < max_area; };
    const int axis = ChamferAxis(), diagonal = ChamferDiagonal();
    const float scale = 1.f / (1 << kChamferShift);
    const int rows_apart =
        static_cast<int>((static_cast<long>(max_distance) << kChamferShift) / axis);
    b.kept_row.assign(size.height + 1, 0);
    b.kept_runs.clear();
    for (int y = 0; y < size.height; ++y) {
      b.kept_row[y] = static_cast<int>(b.kept_runs.size());
      for (int i = b.fg.row[y]; i < b.fg.row[y + 1]; ++i) {
        if (keep[b.label[i]]) b.kept_runs.push_back(i);
      }
    }
    b.kept_row[size.height] = static_cast<int>(b.kept_runs.size());
    std::vector<int>& nearest = b.nearest;
    nearest.assign(n, std::numeric_limits<int>::max());
    for (int i = 0; i < nr; ++i) {
      const int c = b.label[i];
      if (!candidate(c)) continue;
      const Run& a = runs[i];
      const int y0 = std::max(0, a.y - rows_apart),
                y1 = std::min(size.height - 1, a.y + rows_apart);
      for (int y = y0; y <= y1; ++y) {
        const int dy = std::abs(y - a.y);
        if (static_cast<long>(axis) * dy >= nearest[c]) continue;
        const int* first = b.kept_runs.data() + b.kept_row[y];
        const int* last = b.kept_runs.data() + b.kept_row[y + 1];
        // The kept runs of the row nearest to `a` along x: the first that does not end before
        // it, and the one before that.
        const int* k = std::partition_point(first, last, [&](int j) { return runs[j].x1 <= a.x0; });
        for (const int* j : {k - 1, k}) {
          if (j < first || j >= last) continue;
          const Run& r = runs[*j];
          const int dx = std::max({0, r.x0 - (a.x1 - 1), a.x0 - (r.x1 - 1)});
          const int lo = std::min(dx, dy), hi = std::max(dx, dy);
          nearest[c] = std::min(nearest[c], diagonal * lo + axis * (hi - lo));
        }
      }
    }
    // Decided after all distances are known: the kept set is the one measured against.
    for (int c = 0; c < n; ++c) {
      if (!candidate(c)) continue;
      if (nearest[c] == std::numeric_limits<int>::max()) continue;  // nothing kept near
      // As the transform gives it: a float in pixels.
      const float distance = static_cast<float>(nearest[c] * scale);
      if (distance <= max_distance) {
        keep[c] = 1;
        kept_area += area[c];
      }
    }
  };
  if (core_area > keep_area) keep_near(options.far_distance, keep_area, core_area);
  // Smaller components (and far ones that were not kept) near the kept ones.
  keep_near(options.attach_distance, options.min_component_area, core_area);
  cv::Mat out = Recycled(size, CV_8UC1);
  out.setTo(0);
  int bx0 = size.width, by0 = size.height, bx1 = 0, by1 = 0;  // the kept runs' bounding box
  for (int i = 0; i < nr; ++i) {
    if (!keep[b.label[i]]) continue;
    const Run& r = runs[i];
    std::memset(out.ptr<uint8_t>(r.y) + r.x0, 255, r.x1 - r.x0);
    bx0 = std::min(bx0, r.x0);
    bx1 = std::max(bx1, r.x1);
    by0 = std::min(by0, r.y);
    by1 = std::max(by1, r.y + 1);
  }

  // Holes: background components (4-connected, the dual of 8-connected foreground) that do not
  // touch the border, i.e. what a flood fill from the border does not reach. They lie inside
  // the kept pixels' bounding box: every background pixel outside it sees the border along a
  // row or column. So the background is labelled in that box grown by one pixel (and clipped to
  // the image), where a component that reaches the box's edge reaches the image's border.
  if (options.fill_holes && kept_area > 0) {
    const int cx0 = std::max(0, bx0 - 1), cx1 = std::min(size.width, bx1 + 1);
    const int cy0 = std::max(0, by0 - 1), cy1 = std::min(size.height, by1 + 1);
    RunImage& bg = b.bg;
    bg.runs.clear();
    bg.row.assign(cy1 - cy0 + 1, 0);
    for (int y = cy0; y < cy1; ++y) {
      bg.row[y - cy0] = static_cast<int>(bg.runs.size());
      int x = cx0;
      for (int i = b.fg.row[y]; i < b.fg.row[y + 1]; ++i) {
        if (!keep[b.label[i]]) continue;
        if (runs[i].x0 > x) bg.runs.push_back({y, x, runs[i].x0});
        x = runs[i].x1;
      }
      if (x < cx1) bg.runs.push_back({y, x, cx1});
    }
    bg.row[cy1 - cy0] = static_cast<int>(bg.runs.size());
    const int nbr = static_cast<int>(bg.runs.size());
    b.sets.Reset(nbr);
    LinkRuns(bg, 1, 0, &b.sets);
    const int nb = LabelSets(nbr, &b.sets, &b.label);
    area.assign(nb, 0);
    std::vector<uint8_t>& touches = b.flag;
    touches.assign(nb, 0);
    for (int i = 0; i < nbr; ++i) {
      const Run& r = bg.runs[i];
      const int c = b.label[i];
      area[c] += r.x1 - r.x0;
      if (r.y == cy0 || r.y == cy1 - 1 || r.x0 == cx0 || r.x1 == cx1) touches[c] = 1;
    }
    const double max_hole = options.max_hole_fraction * kept_area;
    for (int i = 0; i < nbr; ++i) {
      const int c = b.label[i];
      if (touches[c] || area[c] > max_hole) continue;
      const Run& r = bg.runs[i];
      std::memset(out.ptr<uint8_t>(r.y) + r.x0, 255, r.x1 - r.x0);
    }
  }
  if (kept_area > 0) *box = cv::Rect(bx0, by0, bx1 - bx0, by1 - by0);
  return out;
}

}  // namespace

cv::Mat CleanMask(const cv::Mat& raw, const SilhouetteOptions& given) {
  cv::Rect box;
  return CleanMaskWithBox(raw, given, &box);
}

namespace {

// RefineBoundary of `mask` in place, `box` its bounding box (not empty), the inputs checked.
// Every image of the work is recycled (see RecyclingAllocator), its values computed by the
// same operations as ever.
void RefineBoundaryInPlace(cv::Mat& mask, const cv::Rect& box, const cv::Mat& image,
                           const cv::Mat& background, double gain,
                           const SilhouetteOptions& options) {
  const int band = options.refine_band;
  // Work inside the mask's bounding box grown by the band and the colour window.
  const int window = band + 3;  // half side of the window that averages the person's colour
  const int pad = band + window + 1;
  const cv::Rect roi = Grown(box, pad, cv::Rect(0, 0, mask.cols, mask.rows));
  const cv::Size size = roi.size();
  cv::Mat m = Recycled(size, CV_8UC1);
  cv::compare(mask(roi), 0, m, cv::CMP_GT);
  cv::Mat inner = Recycled(size, CV_8UC1), dilated = Recycled(size, CV_8UC1);
  cv::Mat outer = Recycled(size, CV_8UC1), grown = Recycled(size, CV_8UC1);
  cv::Mat shrunk = Recycled(size, CV_8UC1);
  cv::erode(m, inner, Ellipse(band + 1), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  cv::dilate(m, dilated, Ellipse(band + 1));
  cv::compare(dilated, 0, outer, cv::CMP_EQ);
  cv::erode(m, shrunk, Ellipse(band), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  cv::dilate(m, grown, Ellipse(band));
  // Box sums over the window around each pixel: the inner pixels' colour and count (the
  // person's colour), and the outer pixels' brightness in the image and in the background (the
  // local shading of the background: a shadow next to the person darkens it).
  const cv::Size win(2 * window + 1, 2 * window + 1);
  auto box_sum = [&](const cv::Mat& in) {
    cv::Mat sum = Recycled(in.size(), in.type());
    cv::boxFilter(in, sum, -1, win, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
    return sum;
  };
  cv::Mat inner_f = Recycled(size, CV_32FC1), outer_f = Recycled(size, CV_32FC1);
  cv::Mat colour_f = Recycled(size, CV_32FC3), bg_f = Recycled(size, CV_32FC3);
  cv::Mat grey_img = Recycled(size, CV_32FC1), grey_bg = Recycled(size, CV_32FC1);
  inner.convertTo(inner_f, CV_32F, 1.0 / 255.0);
  outer.convertTo(outer_f, CV_32F, 1.0 / 255.0);
  image(roi).convertTo(colour_f, CV_32FC3);
  background(roi).convertTo(bg_f, CV_32FC3);
  cv::transform(colour_f, grey_img, cv::Matx13f(1, 1, 1));
  cv::transform(bg_f, grey_bg, cv::Matx13f(1, 1, 1));
  cv::Mat inner3 = Recycled(size, CV_32FC3);
  cv::merge(std::vector<cv::Mat>{inner_f, inner_f, inner_f}, inner3);
  cv::Mat product3 = Recycled(size, CV_32FC3), product = Recycled(size, CV_32FC1);
  cv::multiply(colour_f, inner3, product3);
  const cv::Mat sum_colour = box_sum(product3);
  const cv::Mat sum_count = box_sum(inner_f);
  cv::multiply(grey_img, outer_f, product);
  const cv::Mat sum_outer_img = box_sum(product);
  cv::multiply(grey_bg, outer_f, product);
  const cv::Mat sum_outer_bg = box_sum(product);

  const float lo = static_cast<float>(options.shadow_min_ratio);
  const float hi = static_cast<float>(std::max(options.highlight_max_ratio, gain));
  const float min_contrast2 =
      static_cast<float>(options.refine_min_contrast * options.refine_min_contrast);
  // The decisions read the sums only, never the mask, so that they are made in place.
  for (int y = 0; y < roi.height; ++y) {
    const uint8_t* pg = grown.ptr<uint8_t>(y);
    const uint8_t* ps = shrunk.ptr<uint8_t>(y);
    const cv::Vec3f* pc = sum_colour.ptr<cv::Vec3f>(y);
    const float* pn = sum_count.ptr<float>(y);
    const float* poi = sum_outer_img.ptr<float>(y);
    const float* pob = sum_outer_bg.ptr<float>(y);
    const cv::Vec3b* pi = image.ptr<cv::Vec3b>(y + roi.y) + roi.x;
    const cv::Vec3b* pb = background.ptr<cv::Vec3b>(y + roi.y) + roi.x;
    uint8_t* po = mask.ptr<uint8_t>(y + roi.y) + roi.x;
    for (int x = 0; x < roi.width; ++x) {
      if (pg[x] == 0 || ps[x] != 0) continue;  // not within the band of the contour
      if (pn[x] < 0.5f) continue;              // no inner pixel near: keep the decision
      // The background's shading here: the global gain, or the local ratio of image to
      // background brightness outside the person, within the shadow and highlight bounds.
      float shade = static_cast<float>(gain);
      if (pob[x] > 30.0f) shade = std::clamp(poi[x] / pob[x], lo, hi);
      float fb2 = 0, ib_fb = 0;
      for (int ch = 0; ch < 3; ++ch) {
        const float f = pc[x][ch] / pn[x];
        const float b = shade * pb[x][ch];
        fb2 += (f - b) * (f - b);
        ib_fb += (pi[x][ch] - b) * (f - b);
      }
      if (fb2 < min_contrast2) continue;  // person and background alike here
      po[x] = ib_fb >= 0.5f * fb2 ? 255 : 0;
    }
  }
}

bool RefinesBoundary(const cv::Mat& mask, const cv::Mat& image, const cv::Mat& background,
                     const SilhouetteOptions& options) {
  return options.refine_band > 0 && !mask.empty() && mask.type() == CV_8UC1 &&
         image.type() == CV_8UC3 && background.type() == CV_8UC3 && image.size() == mask.size() &&
         background.size() == mask.size();
}

}  // namespace

cv::Mat RefineBoundary(const cv::Mat& mask, const cv::Mat& image, const cv::Mat& background,
                       double gain, const SilhouetteOptions& options) {
  if (!RefinesBoundary(mask, image, background, options)) return mask;
  const cv::Rect box = cv::boundingRect(mask);
  if (box.area() == 0) return mask;
  cv::Mat out = Recycled(mask.size(), CV_8UC1);
  mask.copyTo(out);
  RefineBoundaryInPlace(out, box, image, background, gain, options);
  return out;
}

double MaskIoU(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size()) return 0.0;
  if (a.empty()) return 1.0;
  const cv::Mat ia = a > 0, ib = b > 0;
  const double inter = cv::countNonZero(ia & ib);
  const double uni = cv::countNonZero(ia | ib);
  return uni == 0 ? 1.0 : inter / uni;
}

// ----------------------------------------------------------------------------------------------

Status BackgroundModelOptions::Validate() const {
  if (history < 1 || history > 100000) {
    return InvalidArgument("background model: history must be in [1, 100000] frames");
  }
  if (!(mog2_var_threshold > 0)) {
    return InvalidArgument("background model: mog2_var_threshold must be > 0");
  }
  if (!(mog2_background_ratio > 0 && mog2_background_ratio <= 1)) {
    return InvalidArgument("background model: mog2_background_ratio must be in (0, 1]");
  }
  if (!(knn_dist2_threshold > 0)) {
    return InvalidArgument("background model: knn_dist2_threshold must be > 0");
  }
  if (!(shadow_threshold > 0 && shadow_threshold < 1)) {
    return InvalidArgument("background model: shadow_threshold must be in (0, 1)");
  }
  if (!(quiet_fraction > 0 && quiet_fraction <= 1)) {
    return InvalidArgument("background model: quiet_fraction must be in (0, 1]");
  }
  if (!(quiet_window > 0 && quiet_window <= 0.5)) {
    return InvalidArgument("background model: quiet_window must be in (0, 0.5]");
  }
  return clean.Validate().WithContext("background model");
}

Result<cv::Mat> EstimateQuietPlate(const std::vector<cv::Mat>& frames,
                                   const BackgroundModelOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  const int n = static_cast<int>(frames.size());
  if (n < 2)
    return InvalidArgument("quiet plate: needs at least 2 frames, got " + std::to_string(n));
  for (int t = 0; t < n; ++t) {
    MOCAP_RETURN_IF_ERROR(CheckColourImage(frames[t], "quiet plate: frame " + std::to_string(t)));
    if (frames[t].size() != frames[0].size()) {
      return InvalidArgument("quiet plate: frame " + std::to_string(t) + " has size " +
                             SizeString(frames[t]) + ", frame 0 " + SizeString(frames[0]));
    }
  }
  try {
    const cv::Size full = frames[0].size();
    // The motion is measured and the frames chosen at about 480 px: enough for windows of tens
    // of pixels, and it keeps n small images instead of n large ones.
    const double scale = std::min(1.0, 480.0 / std::max(full.width, full.height));
    const cv::Size low(std::max(1, static_cast<int>(std::lround(full.width * scale))),
                       std::max(1, static_cast<int>(std::lround(full.height * scale))));
    std::vector<cv::Mat> small(n);
    for (int t = 0; t < n; ++t) {
      cv::Mat s;
      if (low == full) {
        s = frames[t];
      } else {
        cv::resize(frames[t], s, low, 0, 0, cv::INTER_AREA);
      }
      s.convertTo(small[t], CV_32FC3);
    }
    const int window = std::max(1, static_cast<int>(std::lround(options.quiet_window *
                                                                std::max(low.width, low.height)))) |
                       1;
    std::vector<cv::Mat> motion(n);
    for (int t = 0; t < n; ++t) {
      cv::Mat m(low, CV_32F, cv::Scalar(0));
      for (const int u : {t - 1, t + 1}) {
        if (u < 0 || u >= n) continue;
        cv::Mat diff, sum;
        cv::absdiff(small[t], small[u], diff);
        cv::transform(diff, sum, cv::Matx13f(1, 1, 1));
        m = cv::max(m, sum);
      }
      cv::boxFilter(m, motion[t], -1, cv::Size(window, window), cv::Point(-1, -1), true,
                    cv::BORDER_REPLICATE);
    }
    small.clear();
    // Per low-resolution cell, the s quietest frames.
    const int s = std::clamp(static_cast<int>(std::lround(options.quiet_fraction * n)), 1, n);
    const int cells = low.area();
    std::vector<int> chosen(static_cast<size_t>(cells) * s);
    cv::parallel_for_(cv::Range(0, low.height), [&](const cv::Range& rows) {
      std::vector<std::pair<float, int>> order(n);
      for (int y = rows.start; y < rows.end; ++y) {
        for (int x = 0; x < low.width; ++x) {
          for (int t = 0; t < n; ++t) order[t] = {motion[t].at<float>(y, x), t};
          std::partial_sort(order.begin(), order.begin() + s, order.end());
          int* out = &chosen[(static_cast<size_t>(y) * low.width + x) * s];
          for (int i = 0; i < s; ++i) out[i] = order[i].second;
        }
      }
    });
    // The full-resolution plate: per pixel and channel, the median over its cell's frames.
    cv::Mat plate(full, CV_8UC3);
    cv::parallel_for_(cv::Range(0, full.height), [&](const cv::Range& rows) {
      std::vector<uint8_t> values(s);
      for (int y = rows.start; y < rows.end; ++y) {
        const int ly = std::min(low.height - 1, static_cast<int>(y * scale));
        cv::Vec3b* out = plate.ptr<cv::Vec3b>(y);
        for (int x = 0; x < full.width; ++x) {
          const int lx = std::min(low.width - 1, static_cast<int>(x * scale));
          const int* cell = &chosen[(static_cast<size_t>(ly) * low.width + lx) * s];
          for (int ch = 0; ch < 3; ++ch) {
            for (int i = 0; i < s; ++i) values[i] = frames[cell[i]].ptr<cv::Vec3b>(y)[x][ch];
            std::nth_element(values.begin(), values.begin() + s / 2, values.end());
            out[x][ch] = values[s / 2];
          }
        }
      }
    });
    return plate;
  } catch (const cv::Exception& e) {
    return Internal(std::string("quiet plate: OpenCV: ") + e.what());
  }
}

struct BackgroundModel::Impl {
  BackgroundModelOptions options;
  cv::Ptr<cv::BackgroundSubtractor> subtractor;  // MOG2 or KNN
  std::vector<cv::Mat> kept;  // kQuietMedian: the learned frames, normalised, until Finish()
  cv::Mat plate;              // kQuietMedian: the estimated plate, after Finish()
  cv::Mat blurred_plate;      // kQuietMedian: the plate with clean's pre-blur, after Finish()
  cv::Mat reference;          // the first learned frame, blurred: the gain reference
  int frames = 0;

  bool quiet() const { return options.method == BackgroundModelOptions::Method::kQuietMedian; }

  // Estimates the quiet median's plate once and releases the frames; OK for other methods.
  Status FinishQuiet() {
    if (!quiet() || !plate.empty()) return Status::Ok();
    if (frames == 0) return FailedPrecondition("background model: no frames learned");
    cv::Mat estimate;
    if (kept.size() == 1) {
      estimate = kept[0];  // one frame has no motion to measure: it is the plate
    } else {
      MOCAP_ASSIGN_OR_RETURN(estimate, EstimateQuietPlate(kept, options));
    }
    // Every mask compares a frame with the plate blurred alike: blurred once here.
    try {
      blurred_plate = Blurred(estimate, ScaledToImage(options.clean, estimate.size()).blur_sigma);
    } catch (const cv::Exception& e) {
      return Internal(std::string("background model: OpenCV: ") + e.what());
    }
    plate = estimate;
    kept.clear();
    kept.shrink_to_fit();
    return Status::Ok();
  }

  // The frame blurred and brought to the reference's gain.
  cv::Mat Normalised(const cv::Mat& frame, const cv::Mat& gain_reference) const {
    cv::Mat f = Blurred(frame, ScaledToImage(options.clean, frame.size()).blur_sigma);
    if (options.compensate_gain && !gain_reference.empty()) {
      f = DivideGain(f, EstimateGain(f, gain_reference));
    }
    return f;
  }

  Status Check(const cv::Mat& frame) const {
    MOCAP_RETURN_IF_ERROR(CheckColourImage(frame, "frame"));
    if (!reference.empty() && frame.size() != reference.size()) {
      return InvalidArgument("frame size " + SizeString(frame) +
                             " does not match the model's size " + SizeString(reference));
    }
    return Status::Ok();
  }
};

BackgroundModel::BackgroundModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
BackgroundModel::~BackgroundModel() = default;

Result<std::unique_ptr<BackgroundModel>> BackgroundModel::Create(
    const BackgroundModelOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  try {
    if (options.method == BackgroundModelOptions::Method::kMog2) {
      auto mog2 = cv::createBackgroundSubtractorMOG2(options.history, options.mog2_var_threshold,
                                                     options.detect_shadows);
      mog2->setShadowThreshold(options.shadow_threshold);
      mog2->setBackgroundRatio(options.mog2_background_ratio);
      impl->subtractor = mog2;
    } else if (options.method == BackgroundModelOptions::Method::kKnn) {
      auto knn = cv::createBackgroundSubtractorKNN(options.history, options.knn_dist2_threshold,
                                                   options.detect_shadows);
      knn->setShadowThreshold(options.shadow_threshold);
      impl->subtractor = knn;
    }
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
  return std::unique_ptr<BackgroundModel>(new BackgroundModel(std::move(impl)));
}

Status BackgroundModel::Learn(const cv::Mat& frame) {
  MOCAP_RETURN_IF_ERROR(impl_->Check(frame).WithContext("background model"));
  try {
    if (impl_->reference.empty()) {
      impl_->reference =
          impl_->quiet()
              ? frame.clone()
              : Blurred(frame, ScaledToImage(impl_->options.clean, frame.size()).blur_sigma);
    }
    if (impl_->quiet()) {
      if (!impl_->plate.empty()) {
        return FailedPrecondition("background model: Learn after Finish");
      }
      // Kept sharp: the plate is compared with sharp frames, SilhouetteFromPlate blurs both.
      const double gain =
          impl_->options.compensate_gain ? EstimateGain(frame, impl_->reference) : 1.0;
      impl_->kept.push_back(gain == 1.0 ? frame.clone() : DivideGain(frame, gain));
    } else {
      const cv::Mat f = impl_->Normalised(frame, impl_->reference);
      cv::Mat fg;
      impl_->subtractor->apply(f, fg, -1);  // learning rate 1 / min(frames, history)
    }
    ++impl_->frames;
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
  return Status::Ok();
}

Status BackgroundModel::Finish() { return impl_->FinishQuiet(); }

Result<cv::Mat> BackgroundModel::Mask(const cv::Mat& frame) {
  if (impl_->frames == 0) {
    return FailedPrecondition("background model: no frames learned before asking for a mask");
  }
  MOCAP_RETURN_IF_ERROR(impl_->Check(frame).WithContext("background model"));
  if (impl_->quiet()) {
    MOCAP_RETURN_IF_ERROR(Finish());
    // SilhouetteFromPlate(frame, plate, clean) with the plate's blur done once.
    return SilhouetteOfPlate(frame, impl_->plate, impl_->blurred_plate,
                             ScaledToImage(impl_->options.clean, frame.size()));
  }
  try {
    cv::Mat background;
    impl_->subtractor->getBackgroundImage(background);
    if (background.type() != CV_8UC3) {
      return Internal("background model: the model gives no colour background image");
    }
    // The gain against the learned background, which holds no person, rather than against the
    // first frame, which does.
    const cv::Mat f = impl_->Normalised(frame, background);
    cv::Mat fg;
    impl_->subtractor->apply(f, fg, 0.0);  // rate 0: the model is not changed
    // 255 = foreground, 127 = shadow, 0 = background.
    return RefineBoundary(CleanMask(fg > 200, impl_->options.clean), f, background, 1.0,
                          impl_->options.clean);
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
}

Result<cv::Mat> BackgroundModel::BackgroundImage() const {
  if (impl_->frames == 0) return FailedPrecondition("background model: no frames learned");
  if (impl_->quiet()) {
    // The plate is estimated once, on first use; the model's state is not otherwise visible.
    MOCAP_RETURN_IF_ERROR(impl_->FinishQuiet());
    return impl_->plate.clone();
  }
  try {
    cv::Mat background;
    impl_->subtractor->getBackgroundImage(background);
    return background;
  } catch (const cv::Exception& e) {
    return Internal(std::string("background model: OpenCV: ") + e.what());
  }
}

int BackgroundModel::frames_learned() const { return impl_->frames; }

}  // namespace mocap
