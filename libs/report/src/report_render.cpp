#include "report_render.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string_view>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/data/image_io.hpp"
#include "colon3r/metrics/pointmap_metrics.hpp"

namespace colon3r::report {

cv::Mat ImageToBgr(const at::Tensor& image) {
  const at::Tensor hwc = (image.detach().to(at::kFloat).clamp(0, 1) * 255.0)
                             .round()
                             .to(at::kByte)
                             .permute({1, 2, 0})
                             .contiguous();
  const cv::Mat rgb(static_cast<int>(hwc.size(0)), static_cast<int>(hwc.size(1)), CV_8UC3,
                    hwc.data_ptr<uint8_t>());
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);  // copies out of the tensor's memory
  return bgr;
}

cv::Mat ColorMap(const at::Tensor& values, const at::Tensor& mask, double lo, double hi,
                 int colormap) {
  const at::Tensor v = values.detach().to(at::kDouble).contiguous();
  const int h = static_cast<int>(v.size(0)), w = static_cast<int>(v.size(1));
  at::Tensor keep = at::isfinite(v);
  if (mask.defined()) keep = keep & mask.to(at::kBool);
  keep = keep.contiguous();
  if (!(hi > lo)) hi = lo + 1e-6;
  const double* vp = v.data_ptr<double>();
  const bool* kp = keep.data_ptr<bool>();
  cv::Mat scaled(h, w, CV_8UC1), black(h, w, CV_8UC1);
  for (int r = 0; r < h; ++r) {
    uint8_t* srow = scaled.ptr<uint8_t>(r);
    uint8_t* brow = black.ptr<uint8_t>(r);
    for (int c = 0; c < w; ++c) {
      const int64_t k = static_cast<int64_t>(r) * w + c;
      const double t = kp[k] ? std::clamp((vp[k] - lo) / (hi - lo), 0.0, 1.0) : 0.0;
      srow[c] = static_cast<uint8_t>(std::lround(255.0 * t));
      brow[c] = kp[k] ? 0 : 255;
    }
  }
  cv::Mat colored;
  cv::applyColorMap(scaled, colored, colormap);
  colored.setTo(cv::Scalar(0, 0, 0), black);
  return colored;
}

void Label(cv::Mat* tile, const std::string& text) {
  const double scale = std::clamp(tile->cols / 480.0, 0.3, 0.8);
  const int thickness = 1;
  int baseline = 0;
  const cv::Size size =
      cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, thickness + 2, &baseline);
  const cv::Point at(3, size.height + 3);
  cv::putText(*tile, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), thickness + 2,
              cv::LINE_AA);
  cv::putText(*tile, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255),
              thickness, cv::LINE_AA);
}

double MaskedPercentile(const at::Tensor& values, const at::Tensor& mask, double q) {
  const at::Tensor v = values.detach().to(at::kDouble).reshape({-1});
  at::Tensor keep = at::isfinite(v);
  if (mask.defined()) keep = keep & mask.to(at::kBool).reshape({-1});
  const at::Tensor selected = v.masked_select(keep).contiguous();
  if (selected.numel() == 0) return std::numeric_limits<double>::quiet_NaN();
  const double* p = selected.data_ptr<double>();
  auto percentile = metrics::Percentile(std::vector<double>(p, p + selected.numel()), q);
  return percentile.ok() ? *percentile : std::numeric_limits<double>::quiet_NaN();
}

void Text(cv::Mat* image, const std::string& text, cv::Point origin, double scale,
          const cv::Scalar& color) {
  cv::putText(*image, text, origin, cv::FONT_HERSHEY_SIMPLEX, scale, color, 1, cv::LINE_AA);
}

cv::Mat ColorBar(int height, int width, int bar_width, double lo, double hi, int colormap,
                 int ticks, const cv::Scalar& background) {
  height = std::max(height, 2);
  bar_width = std::clamp(bar_width, 1, std::max(1, width));
  cv::Mat bar(height, std::max(width, bar_width), CV_8UC3, background);
  cv::Mat ramp(height, 1, CV_8UC1);
  for (int r = 0; r < height; ++r) {
    const double t = static_cast<double>(height - 1 - r) / (height - 1);
    ramp.at<uint8_t>(r) = static_cast<uint8_t>(std::lround(255.0 * t));
  }
  cv::Mat colored;
  cv::applyColorMap(ramp, colored, colormap);
  cv::resize(colored, bar(cv::Rect(0, 0, bar_width, height)), cv::Size(bar_width, height), 0, 0,
             cv::INTER_NEAREST);
  ticks = std::max(ticks, 2);
  const cv::Scalar ink(235, 235, 235);
  for (int k = 0; k < ticks; ++k) {
    const double t = static_cast<double>(k) / (ticks - 1);
    const int y = static_cast<int>(std::lround((height - 1) * (1.0 - t)));
    cv::line(bar, cv::Point(bar_width, y), cv::Point(bar_width + 3, y), ink, 1);
    const int baseline = std::clamp(y + 4, 9, height - 1);
    Text(&bar, FormatNumber(lo + t * (hi - lo), hi - lo >= 10 ? 0 : (hi - lo >= 1 ? 1 : 2)),
         cv::Point(bar_width + 5, baseline), 0.35, ink);
  }
  return bar;
}

std::string HtmlEscape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

Status MakeDirs(const std::string& path) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) return IoError("cannot create folder '" + path + "': " + ec.message());
  return OkStatus();
}

Status WritePng(const cv::Mat& image, const std::string& path) {
  return data::WriteImage(path, image);
}

}  // namespace colon3r::report
