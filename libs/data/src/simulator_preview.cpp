// WriteContactSheet: RGB row over a TURBO-coloured depth row, labelled, written atomically.
#include "colon3r/data/simulator_preview.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <limits>
#include <vector>

#include "colon3r/data/image_io.hpp"

namespace colon3r::data {
namespace {

constexpr int kMaxColumns = 8;
constexpr int kMaxTileWidth = 320;

void Label(cv::Mat* tile, const std::string& text) {
  const double scale = std::max(0.3, tile->cols / 400.0);
  const int thickness = std::max(1, static_cast<int>(scale * 1.5));
  const cv::Point at(4, static_cast<int>(14 * scale) + 2);
  cv::putText(*tile, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0),
              thickness + 2, cv::LINE_AA);
  cv::putText(*tile, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255),
              thickness, cv::LINE_AA);
}

std::string Format(const char* fmt, double a, double b) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), fmt, a, b);
  return buf;
}

}  // namespace

Status WriteContactSheet(const Sequence& sequence, const std::string& png_path) {
  const size_t n = sequence.size();
  if (n == 0) return InvalidArgumentError("WriteContactSheet: sequence has no frames");
  std::vector<size_t> picks;
  const size_t columns = std::min<size_t>(n, kMaxColumns);
  for (size_t i = 0; i < columns; ++i) {
    picks.push_back(columns == 1 ? 0 : i * (n - 1) / (columns - 1));
  }
  for (size_t i : picks) {
    const cv::Mat& rgb = sequence.rgb[i];
    if (rgb.type() != CV_8UC3 || rgb.size() != sequence.rgb[0].size()) {
      return InvalidArgumentError("WriteContactSheet: frame " + std::to_string(i) +
                                  " must be CV_8UC3 of the first frame's size");
    }
    if (sequence.has_depth() &&
        (sequence.depth_cm.size() != n || sequence.depth_cm[i].type() != CV_32FC1 ||
         sequence.depth_cm[i].size() != rgb.size())) {
      return InvalidArgumentError("WriteContactSheet: depth of frame " + std::to_string(i) +
                                  " must be CV_32FC1 of the frame's size");
    }
  }
  // One depth range for the whole sheet so that tiles compare.
  double lo = std::numeric_limits<double>::infinity(), hi = 0;
  if (sequence.has_depth()) {
    for (size_t i : picks) {
      const cv::Mat& d = sequence.depth_cm[i];
      for (int v = 0; v < d.rows; ++v) {
        const float* row = d.ptr<float>(v);
        for (int u = 0; u < d.cols; ++u) {
          if (row[u] > 0) {
            lo = std::min(lo, static_cast<double>(row[u]));
            hi = std::max(hi, static_cast<double>(row[u]));
          }
        }
      }
    }
  }
  const bool have_range = hi > 0 && hi >= lo;
  if (have_range && hi - lo < 1e-6) hi = lo + 1e-6;

  const cv::Size src = sequence.rgb[0].size();
  const double scale = std::min(1.0, static_cast<double>(kMaxTileWidth) / src.width);
  const cv::Size tile(std::max(1, static_cast<int>(src.width * scale)),
                      std::max(1, static_cast<int>(src.height * scale)));
  cv::Mat sheet(2 * tile.height, static_cast<int>(picks.size()) * tile.width, CV_8UC3,
                cv::Scalar(0, 0, 0));
  for (size_t c = 0; c < picks.size(); ++c) {
    const size_t i = picks[c];
    cv::Mat bgr;
    cv::cvtColor(sequence.rgb[i], bgr, cv::COLOR_RGB2BGR);
    cv::Mat top = sheet(cv::Rect(static_cast<int>(c) * tile.width, 0, tile.width, tile.height));
    cv::resize(bgr, top, tile, 0, 0, cv::INTER_AREA);
    const double t = i < sequence.timestamps_s.size() ? sequence.timestamps_s[i] : 0.0;
    Label(&top, "#" + std::to_string(i) + Format(" t=%.2fs", t, 0));
    cv::Mat bottom =
        sheet(cv::Rect(static_cast<int>(c) * tile.width, tile.height, tile.width, tile.height));
    if (sequence.has_depth() && have_range) {
      const cv::Mat& d = sequence.depth_cm[i];
      cv::Mat scaled;
      d.convertTo(scaled, CV_8UC1, 255.0 / (hi - lo), -255.0 * lo / (hi - lo));
      cv::Mat colored;
      cv::applyColorMap(scaled, colored, cv::COLORMAP_TURBO);
      colored.setTo(cv::Scalar(0, 0, 0), d <= 0);
      cv::resize(colored, bottom, tile, 0, 0, cv::INTER_NEAREST);
      Label(&bottom, Format("depth %.1f-%.1f cm", lo, hi));
    } else {
      Label(&bottom, "no depth");
    }
  }
  return WriteImage(png_path, sheet);
}

}  // namespace colon3r::data
