#include "vision/background.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::vision {
namespace {

void checkFrames(std::span<const cv::Mat> frames) {
  if (frames.empty()) throw Error("background model: no frames");
  for (const cv::Mat& frame : frames) {
    if (frame.type() != CV_8UC3) throw Error("background model: frames must be 8-bit colour");
    if (frame.size() != frames.front().size())
      throw Error(fmt::format("background model: frame of {}x{} among frames of {}x{}", frame.cols, frame.rows,
                              frames.front().cols, frames.front().rows));
  }
}

ForegroundThresholds thresholdsFor(float chroma, const BackgroundOptions& options) {
  ForegroundThresholds thresholds;
  thresholds.chroma = chroma;
  thresholds.darkest_shadow = static_cast<float>(options.darkest_shadow);
  thresholds.brightest = static_cast<float>(1.0 / options.darkest_shadow);
  return thresholds;
}

void checkOptions(const BackgroundOptions& options) {
  if (!(options.detection_rate > 0.5 && options.detection_rate < 1.0)) throw Error("background: detection rate is 0.5..1");
  if (!(options.darkest_shadow > 0.0 && options.darkest_shadow < 1.0)) throw Error("background: darkest shadow is 0..1");
  if (!(options.min_sigma > 0.0)) throw Error("background: min sigma must be positive");
}

}  // namespace

// CD² ~ χ² with 2 degrees of freedom (three channels, one fitted scale), whose quantile has the
// closed form −2 ln(1 − rate).
float chiQuantile(double rate) { return static_cast<float>(std::sqrt(-2.0 * std::log1p(-rate))); }

BackgroundModel BackgroundModel::sizedFor(std::span<const cv::Mat> frames, const BackgroundOptions& options) {
  checkFrames(frames);
  checkOptions(options);
  BackgroundModel model;
  model.width_ = frames.front().cols;
  model.height_ = frames.front().rows;
  model.pixels_.resize(static_cast<std::size_t>(model.width_) * model.height_);
  return model;
}

void colourDistortion(const BackgroundPixel& pixel, const cv::Vec3b& bgr, float& alpha, float& chroma) {
  float numerator = 0.0f, denominator = 0.0f;
  for (int c = 0; c < 3; ++c) {
    const float e = pixel.mean[c] * pixel.inv_sigma[c];
    numerator += static_cast<float>(bgr[c]) * pixel.inv_sigma[c] * e;
    denominator += e * e;
  }
  // A black background pixel has no brightness to scale: compare the colour as it is.
  alpha = denominator > 1e-6f ? numerator / denominator : 1.0f;
  float sum = 0.0f;
  for (int c = 0; c < 3; ++c) {
    const float d = (static_cast<float>(bgr[c]) - alpha * pixel.mean[c]) * pixel.inv_sigma[c];
    sum += d * d;
  }
  chroma = std::sqrt(sum);
}

bool BackgroundModel::isForeground(const BackgroundPixel& pixel, const cv::Vec3b& bgr, const ForegroundThresholds& thresholds) {
  float alpha, chroma;
  colourDistortion(pixel, bgr, alpha, chroma);
  return chroma > thresholds.chroma || alpha < thresholds.darkest_shadow || alpha > thresholds.brightest;
}

BackgroundModel BackgroundModel::learn(std::span<const cv::Mat> frames, const BackgroundOptions& options) {
  BackgroundModel model = sizedFor(frames, options);
  const std::size_t count = model.pixels_.size();
  const double n = static_cast<double>(frames.size());
  std::vector<double> variances(count * 3);
  for (int y = 0; y < model.height_; ++y)
    for (int x = 0; x < model.width_; ++x) {
      double sum[3] = {0, 0, 0}, squares[3] = {0, 0, 0};
      for (const cv::Mat& frame : frames) {
        const cv::Vec3b& v = frame.at<cv::Vec3b>(y, x);
        for (int c = 0; c < 3; ++c) sum[c] += v[c], squares[c] += double(v[c]) * v[c];
      }
      const std::size_t i = static_cast<std::size_t>(y) * model.width_ + x;
      for (int c = 0; c < 3; ++c) {
        const double mean = sum[c] / n;
        model.pixels_[i].mean[c] = static_cast<float>(mean);
        // Unbiased; with one frame there is no spread to measure (the floors below decide).
        variances[3 * i + c] = frames.size() > 1 ? std::max(0.0, squares[c] - n * mean * mean) / (n - 1) : 0.0;
      }
    }
  // A handful of frames estimates each pixel's σ poorly, and an underestimate turns noise into
  // foreground. Sensor noise is much the same across an image, so no pixel is credited with
  // less than the image's median σ per channel (nor less than 8-bit quantisation).
  double floor_variance[3];
  for (int c = 0; c < 3; ++c) {
    std::vector<double> channel(count);
    for (std::size_t i = 0; i < count; ++i) channel[i] = variances[3 * i + c];
    std::nth_element(channel.begin(), channel.begin() + count / 2, channel.end());
    floor_variance[c] = std::max(channel[count / 2], options.min_sigma * options.min_sigma);
  }
  for (std::size_t i = 0; i < count; ++i)
    for (int c = 0; c < 3; ++c)
      model.pixels_[i].inv_sigma[c] = static_cast<float>(1.0 / std::sqrt(std::max(variances[3 * i + c], floor_variance[c])));
  // The training frames' own CD distribution: a threshold below its quantile would call
  // that share of empty-scene pixels foreground.
  std::vector<float> chromas;
  chromas.reserve(count * frames.size());
  for (const cv::Mat& frame : frames)
    for (int y = 0; y < model.height_; ++y)
      for (int x = 0; x < model.width_; ++x) {
        float alpha, chroma;
        colourDistortion(model.pixels_[static_cast<std::size_t>(y) * model.width_ + x], frame.at<cv::Vec3b>(y, x), alpha, chroma);
        chromas.push_back(chroma);
      }
  const auto at = chromas.begin() + static_cast<std::ptrdiff_t>(options.detection_rate * (chromas.size() - 1));
  std::nth_element(chromas.begin(), at, chromas.end());
  model.thresholds_ = thresholdsFor(std::max(*at, chiQuantile(options.detection_rate)), options);
  return model;
}

BackgroundModel BackgroundModel::temporalMedian(std::span<const cv::Mat> frames, const BackgroundOptions& options) {
  BackgroundModel model = sizedFor(frames, options);
  std::vector<float> values(frames.size()), deviations(frames.size());
  auto median = [](std::vector<float>& v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  for (int y = 0; y < model.height_; ++y)
    for (int x = 0; x < model.width_; ++x) {
      BackgroundPixel& pixel = model.pixels_[static_cast<std::size_t>(y) * model.width_ + x];
      for (int c = 0; c < 3; ++c) {
        for (std::size_t f = 0; f < frames.size(); ++f) values[f] = frames[f].at<cv::Vec3b>(y, x)[c];
        const float centre = median(values);
        for (std::size_t f = 0; f < frames.size(); ++f) deviations[f] = std::abs(values[f] - centre);
        // 1.4826 × MAD estimates σ of Gaussian noise, and is not moved by the subject passing.
        const double sigma = 1.4826 * median(deviations);
        pixel.mean[c] = centre;
        pixel.inv_sigma[c] = static_cast<float>(1.0 / std::max(sigma, options.min_sigma));
      }
    }
  model.thresholds_ = thresholdsFor(chiQuantile(options.detection_rate), options);
  return model;
}

cv::Mat BackgroundModel::classify(const cv::Mat& image) const {
  if (image.type() != CV_8UC3 || image.cols != width_ || image.rows != height_)
    throw Error(fmt::format("background model of {}x{}: cannot classify an image of {}x{}", width_, height_, image.cols, image.rows));
  cv::Mat mask(height_, width_, CV_8UC1);
  for (int y = 0; y < height_; ++y)
    for (int x = 0; x < width_; ++x) mask.at<std::uint8_t>(y, x) = isForeground(x, y, image.at<cv::Vec3b>(y, x)) ? 255 : 0;
  return mask;
}

}  // namespace pirouette::vision
