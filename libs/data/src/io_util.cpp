#include "io_util.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "colon3r/core/file_util.hpp"

namespace colon3r::data::internal {

namespace fs = std::filesystem;

std::string AsciiLower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) {
    s.remove_prefix(1);
  }
  while (!s.empty() &&
         (s.back() == ' ' || s.back() == '\t' || s.back() == '\r' || s.back() == '\n')) {
    s.remove_suffix(1);
  }
  return s;
}

std::vector<std::string_view> SplitFields(std::string_view line, std::string_view separators) {
  std::vector<std::string_view> fields;
  size_t start = 0;
  while (start <= line.size()) {
    const size_t end = line.find_first_of(separators, start);
    const std::string_view field = Trim(
        line.substr(start, end == std::string_view::npos ? std::string_view::npos : end - start));
    if (!field.empty()) fields.push_back(field);
    if (end == std::string_view::npos) break;
    start = end + 1;
  }
  return fields;
}

Result<double> ParseDouble(std::string_view text, const std::string& where) {
  const std::string_view t = Trim(text);
  std::string_view body = t;
  if (!body.empty() && body.front() == '+') body.remove_prefix(1);
  double value = 0;
  const auto [ptr, ec] = std::from_chars(body.data(), body.data() + body.size(), value);
  if (body.empty() || ec != std::errc() || ptr != body.data() + body.size() ||
      !std::isfinite(value)) {
    return DataLossError(where + ": expected a finite number, got '" + std::string(t) + "'");
  }
  return value;
}

Result<int64_t> ParseInt(std::string_view text, const std::string& where) {
  const std::string_view t = Trim(text);
  int64_t value = 0;
  const auto [ptr, ec] = std::from_chars(t.data(), t.data() + t.size(), value);
  if (t.empty() || ec != std::errc() || ptr != t.data() + t.size()) {
    return DataLossError(where + ": expected an integer, got '" + std::string(t) + "'");
  }
  return value;
}

std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.push_back(std::move(line));
    start = end + 1;
  }
  while (!lines.empty() && Trim(lines.back()).empty()) lines.pop_back();
  return lines;
}

std::string FormatDouble(double value, int digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*g", digits, value);
  return buffer;
}

Result<std::vector<IndexedFile>> ListIndexedFiles(const std::string& dir, const std::string& prefix,
                                                  const std::string& suffix) {
  std::vector<IndexedFile> files;
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) return NotFoundError(dir + ": cannot list directory: " + ec.message());
  std::map<int64_t, std::string> seen;
  for (const auto& entry : it) {
    const std::string name = entry.path().filename().string();
    if (name.size() <= prefix.size() + suffix.size()) continue;
    if (name.compare(0, prefix.size(), prefix) != 0) continue;
    if (name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    const std::string digits =
        name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
    if (digits.empty() ||
        !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      continue;
    }
    const int64_t index = std::stoll(digits);
    if (auto [pos, inserted] = seen.emplace(index, name); !inserted) {
      return DataLossError(dir + ": frame index " + std::to_string(index) + " appears twice ('" +
                           pos->second + "' and '" + name + "')");
    }
    files.push_back({index, entry.path().string()});
  }
  std::sort(files.begin(), files.end(),
            [](const IndexedFile& a, const IndexedFile& b) { return a.index < b.index; });
  return files;
}

Status ValidateSequence(const Sequence& seq) {
  const size_t n = seq.size();
  if (n == 0) return InvalidArgumentError("sequence '" + seq.name + "' has no frames");
  const int width = seq.camera.width > 0 ? seq.camera.width : seq.rgb[0].cols;
  const int height = seq.camera.height > 0 ? seq.camera.height : seq.rgb[0].rows;
  auto check = [&](const std::vector<cv::Mat>& mats, const char* field, int type,
                   const char* type_name) -> Status {
    if (mats.empty()) return OkStatus();
    if (mats.size() != n) {
      return InvalidArgumentError("sequence '" + seq.name + "': " + field + " has " +
                                  std::to_string(mats.size()) + " frames, rgb has " +
                                  std::to_string(n));
    }
    for (size_t i = 0; i < n; ++i) {
      const cv::Mat& m = mats[i];
      if (m.type() != type || m.cols != width || m.rows != height) {
        return InvalidArgumentError("sequence '" + seq.name + "': " + field + "[" +
                                    std::to_string(i) + "] is " + std::to_string(m.cols) + "x" +
                                    std::to_string(m.rows) + " type " + std::to_string(m.type()) +
                                    ", expected " + std::to_string(width) + "x" +
                                    std::to_string(height) + " " + type_name);
      }
    }
    return OkStatus();
  };
  RETURN_IF_ERROR(check(seq.rgb, "rgb", CV_8UC3, "CV_8UC3"));
  RETURN_IF_ERROR(check(seq.depth_cm, "depth_cm", CV_32FC1, "CV_32FC1"));
  RETURN_IF_ERROR(check(seq.normals, "normals", CV_32FC3, "CV_32FC3"));
  RETURN_IF_ERROR(check(seq.valid, "valid", CV_8UC1, "CV_8UC1"));
  RETURN_IF_ERROR(check(seq.specular, "specular", CV_8UC1, "CV_8UC1"));
  if (!seq.world_to_camera.empty()) {
    if (seq.world_to_camera.size() != n) {
      return InvalidArgumentError("sequence '" + seq.name + "': world_to_camera has " +
                                  std::to_string(seq.world_to_camera.size()) + " poses, rgb has " +
                                  std::to_string(n) + " frames");
    }
    for (size_t i = 0; i < n; ++i) {
      if (!seq.world_to_camera[i].allFinite()) {
        return InvalidArgumentError("sequence '" + seq.name + "': world_to_camera[" +
                                    std::to_string(i) + "] is not finite");
      }
    }
  }
  if (!seq.timestamps_s.empty() && seq.timestamps_s.size() != n) {
    return InvalidArgumentError("sequence '" + seq.name + "': timestamps_s has " +
                                std::to_string(seq.timestamps_s.size()) + " entries, rgb has " +
                                std::to_string(n) + " frames");
  }
  return OkStatus();
}

cv::Mat RgbToBgr(const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

cv::Mat BgrToRgb(const cv::Mat& bgr) {
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

Result<cv::Mat> ToRgb8(const cv::Mat& image, const std::string& where) {
  cv::Mat eight;
  if (image.depth() == CV_8U) {
    eight = image;
  } else if (image.depth() == CV_16U) {
    eight.create(image.rows, image.cols, CV_8UC(image.channels()));
    const int n = image.cols * image.channels();
    for (int r = 0; r < image.rows; ++r) {
      const uint16_t* in = image.ptr<uint16_t>(r);
      uint8_t* out = eight.ptr<uint8_t>(r);
      for (int k = 0; k < n; ++k) out[k] = static_cast<uint8_t>(in[k] >> 8);
    }
  } else {
    return DataLossError(where + ": expected an 8- or 16-bit image, got OpenCV depth " +
                         std::to_string(image.depth()));
  }
  cv::Mat rgb;
  switch (eight.channels()) {
    case 1:
      cv::cvtColor(eight, rgb, cv::COLOR_GRAY2RGB);
      break;
    case 3:
      cv::cvtColor(eight, rgb, cv::COLOR_BGR2RGB);
      break;
    case 4:
      cv::cvtColor(eight, rgb, cv::COLOR_BGRA2RGB);
      break;
    default:
      return DataLossError(where + ": expected 1, 3 or 4 channels, got " +
                           std::to_string(eight.channels()));
  }
  return rgb;
}

cv::Mat MaskedDepth(const Sequence& seq, size_t frame) {
  cv::Mat depth = seq.depth_cm[frame].clone();
  // NaN / negative / inf are invalid too.
  cv::Mat bad = (depth != depth) | (depth <= 0) | (depth == std::numeric_limits<float>::infinity());
  if (!seq.valid.empty()) bad |= (seq.valid[frame] == 0);
  depth.setTo(0.0f, bad);
  return depth;
}

Result<std::pair<int64_t, int64_t>> ResolveRange(int64_t start, int64_t count, int64_t total,
                                                 const std::string& where) {
  if (start < 0 || (start >= total && !(start == 0 && total == 0))) {
    return OutOfRangeError(where + ": start frame " + std::to_string(start) + " outside [0, " +
                           std::to_string(total) + ")");
  }
  const int64_t end = count < 0 ? total : std::min(total, start + count);
  return std::make_pair(start, end - start);
}

Status MakeDirectories(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return IoError(dir + ": cannot create directory: " + ec.message());
  return OkStatus();
}

}  // namespace colon3r::data::internal
