#pragma once
// Per-pixel background statistics and the foreground test of the visual hull (paper §5.2).
//
// Colour distortion after Horprasert, Harwood & Davis (1999): a pixel's colour I is compared
// with the background's expected colour E in units of its noise σ (per channel). The
// brightness distortion α scales E to fit I best; the chromaticity distortion CD is what is
// left: CD = ‖(I − αE)/σ‖. A shadow or a change of lighting scales the colour (α ≠ 1, small
// CD); a subject changes it (large CD). Foreground: CD above a threshold, or α outside the
// range a shadow or a highlight can explain.
//
// The CD threshold is derived from the learned statistics, not chosen: it is the larger of the
// training frames' own `detection_rate` quantile of CD and the same quantile of the χ
// distribution with 2 degrees of freedom that CD follows under the Gaussian noise model.
#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace pirouette::vision {

struct BackgroundPixel {
  float mean[3];       // E, BGR (0..255)
  float inv_sigma[3];  // 1/σ per channel
};

struct ForegroundThresholds {
  float chroma = 4.0f;          // CD above this: foreground
  float darkest_shadow = 0.3f;  // α below this: too dark to be a shadow (foreground)
  float brightest = 1.0f / 0.3f;  // α above this: too bright to be a highlight (foreground)
};

struct BackgroundOptions {
  double detection_rate = 0.9995;  // share of background pixels the test must accept
  // The darkest a shadow gets, as a share of the lit colour: the ambient light's share (the
  // studio's key/ambient ratio gives 0.39); brightening up to the inverse is allowed too.
  double darkest_shadow = 0.3;
  double min_sigma = 1.0;  // grey levels: 8-bit quantisation, so no pixel is noiseless
};

class BackgroundModel {
 public:
  // From empty-scene frames (CV_8UC3, all the same size; one is enough, more is better).
  static BackgroundModel learn(std::span<const cv::Mat> frames, const BackgroundOptions& options = {});
  // Without empty-scene frames: the per-pixel temporal median of frames in which the subject
  // moves (and its median absolute deviation as the noise). Thresholds from the noise model.
  static BackgroundModel temporalMedian(std::span<const cv::Mat> frames, const BackgroundOptions& options = {});

  int width() const { return width_; }
  int height() const { return height_; }
  const std::vector<BackgroundPixel>& pixels() const { return pixels_; }
  const ForegroundThresholds& thresholds() const { return thresholds_; }

  bool isForeground(int x, int y, const cv::Vec3b& bgr) const {
    return isForeground(pixels_[static_cast<std::size_t>(y) * width_ + x], bgr, thresholds_);
  }
  static bool isForeground(const BackgroundPixel& pixel, const cv::Vec3b& bgr, const ForegroundThresholds& thresholds);
  // The whole image classified (255 = foreground): for pictures and tests. The visual hull
  // classifies only the pixels it looks at.
  cv::Mat classify(const cv::Mat& image) const;

 private:
  // A model of the frames' size with its pixels allocated, after checking frames and options.
  static BackgroundModel sizedFor(std::span<const cv::Mat> frames, const BackgroundOptions& options);

  int width_ = 0, height_ = 0;
  std::vector<BackgroundPixel> pixels_;
  ForegroundThresholds thresholds_;
};

// The `rate` quantile of CD under the Gaussian noise model: the least CD threshold a model
// with that detection rate uses (also what the studio keeps its room colours away from).
float chiQuantile(double rate);

// α and CD of one colour against one pixel's statistics (see the header comment).
void colourDistortion(const BackgroundPixel& pixel, const cv::Vec3b& bgr, float& alpha, float& chroma);

}  // namespace pirouette::vision
