// Pictures and point files of the reports (private to colon3r::report): colour-mapped
// depth strips, point-cloud snapshots from a virtual camera and PLY (colon3r::mapping's), PNG
// writers. Images are OpenCV BGR CV_8UC3 unless stated otherwise.
#pragma once

#include <ATen/ATen.h>
#include <opencv2/core.hpp>

#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/mapping/point_cloud_render.hpp"
#include "colon3r/metrics/report.hpp"

namespace colon3r::report {

// [3,H,W] float RGB in [0,1] -> CV_8UC3 BGR.
cv::Mat ImageToBgr(const at::Tensor& image);

// `values` [H,W] (any floating dtype) mapped with `colormap` (cv::COLORMAP_*) linearly over
// [lo, hi] (clamped); pixels where `mask` [H,W] bool is false, or the value is not finite, black.
cv::Mat ColorMap(const at::Tensor& values, const at::Tensor& mask, double lo, double hi,
                 int colormap);

// A white label with a black outline in the top-left corner of `tile`.
void Label(cv::Mat* tile, const std::string& text);

// The q-th percentile (numpy's linear rule) of the finite entries of `values` where `mask` is
// true (mask undefined = all); NaN when there is none. For colour ranges, not for metrics.
double MaskedPercentile(const at::Tensor& values, const at::Tensor& mask, double q);

// The point-cloud snapshot and the PLY writer are colon3r::mapping's (the map renders and writes
// its clouds with the same code).
using mapping::RenderPointCloud;
using mapping::WritePly;

// Plain text (no outline) with its baseline-left corner at `origin`, FONT_HERSHEY_SIMPLEX.
void Text(cv::Mat* image, const std::string& text, cv::Point origin, double scale,
          const cv::Scalar& color = cv::Scalar(235, 235, 235));

// A vertical colour bar `height` pixels high: a `bar_width`-pixel strip of `colormap` with `hi`
// at the top and `lo` at the bottom, and `ticks` (>= 2) evenly spaced labelled ticks to its right,
// on `background`; the image is `width` pixels wide.
cv::Mat ColorBar(int height, int width, int bar_width, double lo, double hi, int colormap,
                 int ticks, const cv::Scalar& background);

// `value` with `precision` decimals; "nan", "inf", "-inf" for non-finite values.
using metrics::FormatNumber;

// `text` with & < > " ' replaced by their HTML entities.
std::string HtmlEscape(const std::string& text);

// Creates `path` and its parents; IoError naming the path when that fails.
Status MakeDirs(const std::string& path);

// PNG-encodes `image` and writes it atomically. Internal when encoding fails, IoError naming the
// path when writing does.
Status WritePng(const cv::Mat& image, const std::string& path);

}  // namespace colon3r::report
