// Private helpers of the dataset readers and writers: strict number parsing
// with file/line context, numeric frame-index discovery and Sequence consistency checks.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::data::internal {

// Splits `line` on any of `separators`, dropping empty fields (so "1,  2" and "1 2" both work).
std::vector<std::string_view> SplitFields(std::string_view line, std::string_view separators);

// Parses a finite double / integer occupying all of `text` (surrounding blanks allowed); the
// error reads "<where>: expected a number, got '<text>'".
Result<double> ParseDouble(std::string_view text, const std::string& where);
Result<int64_t> ParseInt(std::string_view text, const std::string& where);

// Lines of a text file, CR stripped. Trailing empty lines are dropped; interior empty lines stay
// (so line numbers in errors are the file's, 1-based = index + 1).
std::vector<std::string> SplitLines(const std::string& text);

std::string_view Trim(std::string_view s);

// `s` with ASCII letters lower-cased (extensions, fourccs, INI keys).
std::string AsciiLower(std::string s);

// "%.*g" of a double with `digits` significant digits (locale-independent).
std::string FormatDouble(double value, int digits = 10);

// A file found by ListIndexedFiles: the integer parsed from its name and its path.
struct IndexedFile {
  int64_t index = 0;
  std::string path;
};

// Files directly in `dir` named <prefix><integer><suffix> (integer of any width, with or
// without zero padding), sorted numerically. Two names with the same integer are an error.
Result<std::vector<IndexedFile>> ListIndexedFiles(const std::string& dir, const std::string& prefix,
                                                  const std::string& suffix);

// Checks the frame vectors of `seq` against each other and the camera: rgb CV_8UC3 of
// camera.width x camera.height (or of the first frame when the camera has no size), depth
// CV_32FC1, normals CV_32FC3, valid/specular CV_8UC1, poses finite, one entry per frame.
Status ValidateSequence(const Sequence& seq);

// RGB <-> BGR (OpenCV's order on disk).
cv::Mat RgbToBgr(const cv::Mat& rgb);
cv::Mat BgrToRgb(const cv::Mat& bgr);

// Any 8/16-bit 1/3/4-channel image (BGR order for 3/4) -> CV_8UC3 RGB; 16-bit is reduced by >> 8.
Result<cv::Mat> ToRgb8(const cv::Mat& image, const std::string& where);

// Depth to write: depth_cm with the invalid pixels of `valid` (when given) set to 0.
cv::Mat MaskedDepth(const Sequence& seq, size_t frame);

// Selects [start, start + count) of `total` frames (count < 0: to the end). OutOfRange when start
// is past the end; the count is clipped.
Result<std::pair<int64_t, int64_t>> ResolveRange(int64_t start, int64_t count, int64_t total,
                                                 const std::string& where);

// Creates `dir` (and parents); IoError naming it on failure.
Status MakeDirectories(const std::string& dir);

}  // namespace colon3r::data::internal
