// Fuzz target: a Motion-JPEG AVI (RIFF chunks, LIST headers, stream formats, idx1 index or a
// 'movi' scan, frame chunks) opened and its first frames decoded, as ReadVideo does.
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "avi_mjpeg.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/data/video.hpp"
#include "fuzz_target.hpp"

namespace {
constexpr int64_t kMaxDecodedFrames = 4;
}  // namespace

COLON3R_FUZZ_TARGET(avi) {
  const std::string path = colon3r::fuzz::ScratchFile(
      std::string_view(reinterpret_cast<const char*>(data), size), ".avi");
  auto reader = colon3r::data::internal::MjpegAviReader::Open(path);
  if (!reader.ok()) return false;
  bool ok = true;
  for (int64_t k = 0; k < std::min(reader->frame_count(), kMaxDecodedFrames); ++k) {
    ok = reader->ReadFrame(k).ok() && ok;
  }
  return ok;
}

COLON3R_FUZZ_SEEDS(avi) {
  colon3r::data::Sequence seq;
  seq.name = "seed";
  for (int k = 0; k < 3; ++k) {
    cv::Mat frame(24, 32, CV_8UC3, cv::Scalar(40 * k, 100, 200 - 40 * k));
    seq.rgb.push_back(frame);
  }
  seq.camera.width = 32;
  seq.camera.height = 24;
  colon3r::data::VideoWriteOptions options;
  options.write_ground_truth = false;
  const std::string dir = colon3r::fuzz::ScratchFile("", ".seed-avi");
  std::remove(dir.c_str());
  if (!colon3r::data::WriteVideo(seq, dir, options).ok()) return {};
  std::ifstream in(dir + "/" + colon3r::data::kVideoFileName, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  (void)colon3r::RemoveTree(dir);
  return {{"three-frames.avi", s.str()}};
}
