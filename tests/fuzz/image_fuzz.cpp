// Fuzz target: PNG, TIFF and JPEG bytes through colon3r::data's decoders (format by signature;
// declared sizes, truncated and corrupt data, palettes, bit depths, tiles, strips).
#include <opencv2/core.hpp>

#include "colon3r/data/image_io.hpp"
#include "fuzz_target.hpp"

COLON3R_FUZZ_TARGET(image) {
  auto image = colon3r::data::DecodeImage(
      std::string_view(reinterpret_cast<const char*>(data), size), "fuzz input");
  if (!image.ok()) return false;
  // Touch every byte, so a buffer shorter than the Mat claims shows under ASan.
  return image->empty() || cv::sum(*image)[0] >= 0;
}

COLON3R_FUZZ_SEEDS(image) {
  using colon3r::data::ImageFormat;
  cv::Mat bgr(12, 16, CV_8UC3), grey16(9, 7, CV_16UC1), depth(8, 10, CV_32FC1),
      bgra(5, 6, CV_8UC4);
  cv::randu(bgr, 0, 255);
  cv::randu(grey16, 0, 65535);
  cv::randu(depth, 0.f, 20.f);
  cv::randu(bgra, 0, 255);
  colon3r::data::ImageEncodeOptions deflate;
  deflate.tiff_deflate = true;
  const struct {
    const char* name;
    const cv::Mat& mat;
    ImageFormat format;
    colon3r::data::ImageEncodeOptions options;
  } cases[] = {
      {"rgb.png", bgr, ImageFormat::kPng, {}},          {"grey16.png", grey16, ImageFormat::kPng, {}},
      {"rgba.png", bgra, ImageFormat::kPng, {}},        {"rgb.jpg", bgr, ImageFormat::kJpeg, {}},
      {"depth.tiff", depth, ImageFormat::kTiff, {}},    {"grey16.tiff", grey16, ImageFormat::kTiff, deflate},
      {"rgb.tiff", bgr, ImageFormat::kTiff, {}},
  };
  std::vector<colon3r::fuzz::Seed> seeds;
  for (const auto& c : cases) {
    auto bytes = colon3r::data::EncodeImage(c.mat, c.format, c.name, c.options);
    if (bytes.ok()) seeds.push_back({c.name, *bytes});
  }
  return seeds;
}
