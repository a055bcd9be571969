// The native Motion-JPEG AVI codec (libs/data/src/avi_mjpeg.hpp): the files it writes, the files
// of other writers it reads (built here byte by byte), and the errors for broken ones.
#include "avi_mjpeg.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#if COLON3R_HAVE_VIDEOIO
#include <opencv2/videoio.hpp>
#endif

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "colon3r/data/image_io.hpp"
#include "colon3r/data/video.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::data::internal {
namespace {

namespace fs = std::filesystem;
using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

// A smooth BGR image (JPEG keeps smooth content well), different for every `f`.
cv::Mat SmoothBgr(int w, int h, int f) {
  cv::Mat bgr(h, w, CV_8UC3);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {  // every channel stays within [30, 253] for f < 8
      bgr.at<cv::Vec3b>(v, u) = cv::Vec3b(static_cast<uchar>(40 + 150 * u / w + 9 * f),
                                          static_cast<uchar>(30 + 150 * v / h),
                                          static_cast<uchar>(200 - 80 * (u + v) / (w + h) - 5 * f));
    }
  }
  return bgr;
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

uint32_t Le32(const std::string& s, size_t at) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data()) + at;
  return static_cast<uint32_t>(p[0]) | static_cast<uint32_t>(p[1]) << 8 |
         static_cast<uint32_t>(p[2]) << 16 | static_cast<uint32_t>(p[3]) << 24;
}

void SetLe32(std::string& s, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>((v >> (8 * i)) & 0xFF);
}

std::string U32le(uint32_t v) {
  std::string s(4, '\0');
  SetLe32(s, 0, v);
  return s;
}

std::string U16le(uint16_t v) {
  return std::string{static_cast<char>(v & 0xFF), static_cast<char>(v >> 8)};
}

// RIFF building blocks for hand-made files (sizes little-endian, odd chunks padded).
std::string Chunk(const std::string& id, const std::string& data) {
  std::string out = id + U32le(static_cast<uint32_t>(data.size())) + data;
  if (data.size() % 2 == 1) out.push_back('\0');
  return out;
}
std::string List(const std::string& type, const std::string& body) {
  return Chunk("LIST", type + body);
}
std::string Riff(const std::string& form, const std::string& body) {
  return "RIFF" + U32le(static_cast<uint32_t>(4 + body.size())) + form + body;
}
std::string Avih(int w, int h, int frames) {
  std::string s = U32le(40000) + U32le(0) + U32le(0) + U32le(0x10) + U32le(frames) + U32le(0) +
                  U32le(2) + U32le(0) + U32le(w) + U32le(h);
  return s + std::string(16, '\0');
}
std::string Strh(const std::string& type, const std::string& handler, uint32_t scale, uint32_t rate,
                 uint32_t length) {
  std::string s = type + handler + U32le(0) + U16le(0) + U16le(0) + U32le(0) + U32le(scale) +
                  U32le(rate) + U32le(0) + U32le(length) + U32le(0) + U32le(0xFFFFFFFF) + U32le(0);
  return s + U16le(0) + U16le(0) + U16le(0) + U16le(0);
}
std::string Bih(int w, int h, const std::string& compression) {
  return U32le(40) + U32le(w) + U32le(h) + U16le(1) + U16le(24) + compression + U32le(w * h * 3) +
         std::string(16, '\0');
}
std::string Idx1Entry(const std::string& id, uint32_t flags, uint32_t offset, uint32_t size) {
  return id + U32le(flags) + U32le(offset) + U32le(size);
}

// A JPEG of `image` with an odd byte count (so its chunk needs a padding byte).
std::string OddJpeg(const cv::Mat& image) {
  for (int quality = 95; quality > 50; --quality) {
    ImageEncodeOptions options;
    options.jpeg_quality = quality;
    auto jpeg = EncodeImage(image, ImageFormat::kJpeg, "test", options);
    if (jpeg.ok() && jpeg->size() % 2 == 1) return *jpeg;
  }
  ADD_FAILURE() << "no odd-sized JPEG between quality 95 and 51";
  return "";
}

Status WriteAvi(const std::string& path, const std::vector<cv::Mat>& frames, double fps,
                int quality = 95) {
  ASSIGN_OR_RETURN(MjpegAviWriter writer,
                   MjpegAviWriter::Create(path, frames[0].cols, frames[0].rows, fps, quality));
  for (const cv::Mat& f : frames) RETURN_IF_ERROR(writer.Write(f));
  return writer.Finish();
}

std::vector<cv::Mat> SmoothFrames(int n, int w = 48, int h = 32) {
  std::vector<cv::Mat> frames;
  for (int f = 0; f < n; ++f) frames.push_back(SmoothBgr(w, h, f));
  return frames;
}

double MeanAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  const cv::Scalar m = cv::mean(diff);
  return (m[0] + m[1] + m[2]) / 3;
}

bool Identical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

// Offsets of the frame chunks of a file written by MjpegAviWriter (walking 'movi' from byte 224).
std::vector<size_t> WrittenChunkOffsets(const std::string& bytes) {
  std::vector<size_t> offsets;
  size_t pos = 224;
  while (pos + 8 <= bytes.size() && bytes.compare(pos, 4, "00dc") == 0) {
    offsets.push_back(pos);
    const uint32_t size = Le32(bytes, pos + 4);
    pos += 8 + size + size % 2;
  }
  return offsets;
}

TEST(AviMjpeg, WriteReadRoundTripKeepsSizeCountFpsAndPixels) {
  TempDir tmp;
  const std::string path = tmp.File("clip.avi");
  const std::vector<cv::Mat> frames = SmoothFrames(5);
  ASSERT_OK(WriteAvi(path, frames, 29.97));
  EXPECT_TRUE(LooksLikeMjpegAvi(path));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader reader, MjpegAviReader::Open(path));
  EXPECT_EQ(reader.width(), 48);
  EXPECT_EQ(reader.height(), 32);
  EXPECT_EQ(reader.frame_count(), 5);
  EXPECT_NEAR(reader.fps(), 29.97, 1e-9);  // 2997 / 100
  EXPECT_EQ(reader.index_source(), MjpegAviReader::IndexSource::kIdx1);
  for (int k = 0; k < 5; ++k) {
    ASSERT_OK_AND_ASSIGN(const cv::Mat back, reader.ReadFrame(k));
    ASSERT_EQ(back.type(), CV_8UC3);
    ASSERT_EQ(back.size(), frames[k].size());
    // JPEG quality 95 on a smooth image: about one grey level on average.
    EXPECT_LT(MeanAbsDiff(back, frames[k]), 2.0) << "frame " << k;
    EXPECT_LE(cv::norm(back, frames[k], cv::NORM_INF), 16) << "frame " << k;
  }
}

TEST(AviMjpeg, WrittenFileIsStandardAvi10) {
  TempDir tmp;
  const std::string path = tmp.File("clip.avi");
  ASSERT_OK(WriteAvi(path, SmoothFrames(3, 33, 17), 30.0));  // odd sizes
  const std::string b = ReadBytes(path);
  ASSERT_GE(b.size(), 224u);
  EXPECT_EQ(b.substr(0, 4), "RIFF");
  EXPECT_EQ(Le32(b, 4), b.size() - 8);
  EXPECT_EQ(b.substr(8, 4), "AVI ");
  EXPECT_EQ(b.substr(12, 4), "LIST");
  EXPECT_EQ(b.substr(20, 4), "hdrl");
  // avih: 56 bytes, AVIF_HASINDEX, 3 frames, 1 stream, 33x17.
  EXPECT_EQ(b.substr(24, 4), "avih");
  EXPECT_EQ(Le32(b, 28), 56u);
  EXPECT_EQ(Le32(b, 32), 33333u);  // us per frame
  EXPECT_NE(Le32(b, 32 + 12) & 0x10, 0u);
  EXPECT_EQ(Le32(b, 32 + 16), 3u);
  EXPECT_EQ(Le32(b, 32 + 24), 1u);
  EXPECT_EQ(Le32(b, 32 + 32), 33u);
  EXPECT_EQ(Le32(b, 32 + 36), 17u);
  // strh: 'vids' 'MJPG', rate / scale = 30 / 1, length 3.
  EXPECT_EQ(b.substr(88, 4), "LIST");
  EXPECT_EQ(b.substr(96, 4), "strl");
  EXPECT_EQ(b.substr(100, 4), "strh");
  EXPECT_EQ(Le32(b, 104), 56u);
  EXPECT_EQ(b.substr(108, 8), "vidsMJPG");
  EXPECT_EQ(Le32(b, 108 + 20), 1u);
  EXPECT_EQ(Le32(b, 108 + 24), 30u);
  EXPECT_EQ(Le32(b, 108 + 32), 3u);
  // strf: BITMAPINFOHEADER, 24 bits, 'MJPG'.
  EXPECT_EQ(b.substr(164, 4), "strf");
  EXPECT_EQ(Le32(b, 168), 40u);
  EXPECT_EQ(Le32(b, 172), 40u);
  EXPECT_EQ(Le32(b, 176), 33u);
  EXPECT_EQ(Le32(b, 180), 17u);
  EXPECT_EQ(b[172 + 14], 24);
  EXPECT_EQ(b.substr(172 + 16, 4), "MJPG");
  // movi: '00dc' chunks at even offsets, then idx1 with one keyframe entry each, offsets
  // relative to the 'movi' fourcc.
  EXPECT_EQ(b.substr(212, 4), "LIST");
  EXPECT_EQ(b.substr(220, 4), "movi");
  const std::vector<size_t> chunks = WrittenChunkOffsets(b);
  ASSERT_EQ(chunks.size(), 3u);
  const uint32_t last_size = Le32(b, chunks[2] + 4);
  const size_t movi_end = chunks[2] + 8 + last_size + last_size % 2;
  EXPECT_EQ(Le32(b, 216), movi_end - 220);
  ASSERT_EQ(b.substr(movi_end, 4), "idx1");
  EXPECT_EQ(Le32(b, movi_end + 4), 3u * 16);
  EXPECT_EQ(movi_end + 8 + 48, b.size());
  for (size_t i = 0; i < 3; ++i) {
    const size_t e = movi_end + 8 + 16 * i;
    EXPECT_EQ(chunks[i] % 2, 0u);
    EXPECT_EQ(b.substr(e, 4), "00dc");
    EXPECT_EQ(Le32(b, e + 4), 0x10u);  // AVIIF_KEYFRAME
    EXPECT_EQ(Le32(b, e + 8), chunks[i] - 220);
    EXPECT_EQ(Le32(b, e + 12), Le32(b, chunks[i] + 4));
    EXPECT_EQ(static_cast<unsigned char>(b[chunks[i] + 8]), 0xFF);  // JPEG SOI
    EXPECT_EQ(static_cast<unsigned char>(b[chunks[i] + 9]), 0xD8);
  }
}

TEST(AviMjpeg, RandomAccessReadEqualsSequentialRead) {
  TempDir tmp;
  const std::string path = tmp.File("clip.avi");
  ASSERT_OK(WriteAvi(path, SmoothFrames(8), 25.0));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader reader, MjpegAviReader::Open(path));
  std::vector<cv::Mat> sequential;
  for (int64_t k = 0; k < reader.frame_count(); ++k) {
    ASSERT_OK_AND_ASSIGN(cv::Mat frame, reader.ReadFrame(k));
    sequential.push_back(frame);
  }
  ASSERT_EQ(sequential.size(), 8u);
  for (const int64_t k : {5, 2, 7, 0, 5}) {
    ASSERT_OK_AND_ASSIGN(const cv::Mat frame, reader.ReadFrame(k));
    EXPECT_TRUE(Identical(frame, sequential[static_cast<size_t>(k)])) << "frame " << k;
  }
  EXPECT_FALSE(Identical(sequential[0], sequential[1]));
  EXPECT_THAT(reader.ReadFrame(8), StatusIs(StatusCode::kOutOfRange, HasSubstr("frame 8")));
  EXPECT_THAT(reader.ReadFrame(-1), StatusIs(StatusCode::kOutOfRange, HasSubstr("clip.avi")));
}

TEST(AviMjpeg, TruncatedFileFailsNamingFileAndFrame) {
  TempDir tmp;
  const std::string path = tmp.File("clip.avi");
  ASSERT_OK(WriteAvi(path, SmoothFrames(4), 30.0));
  const std::string bytes = ReadBytes(path);
  const std::vector<size_t> chunks = WrittenChunkOffsets(bytes);
  ASSERT_EQ(chunks.size(), 4u);
  WriteBytes(tmp.File("cut.avi"), bytes.substr(0, chunks[2] + 8 + Le32(bytes, chunks[2] + 4) / 2));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("cut.avi")),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("cut.avi"), HasSubstr("frame 2"), HasSubstr("truncated"))));
  EXPECT_THAT(ReadVideo(tmp.File("cut.avi")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("cut.avi")));
  EXPECT_THAT(CountVideoFrames(tmp.File("cut.avi")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("cut.avi")));
  // Cut between two chunks: 'movi' is short of its declared size.
  WriteBytes(tmp.File("cut_at_chunk.avi"), bytes.substr(0, chunks[3]));
  EXPECT_THAT(
      MjpegAviReader::Open(tmp.File("cut_at_chunk.avi")),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("cut_at_chunk.avi"),
                                            HasSubstr("after frame 2"), HasSubstr("truncated"))));
  // Cut inside the headers.
  WriteBytes(tmp.File("cut_header.avi"), bytes.substr(0, 100));
  EXPECT_THAT(
      MjpegAviReader::Open(tmp.File("cut_header.avi")),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("cut_header.avi"), HasSubstr("'hdrl'"))));
}

TEST(AviMjpeg, NonAviFilesFailClearly) {
  TempDir tmp;
  WriteBytes(tmp.File("text.avi"), "this is not a video");
  EXPECT_THAT(
      MjpegAviReader::Open(tmp.File("text.avi")),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("text.avi"), HasSubstr("not an AVI file"),
                                            HasSubstr("expected 'RIFF'"))));
  WriteBytes(tmp.File("empty.avi"), "");
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("empty.avi")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("empty.avi")));
  WriteBytes(tmp.File("sound.wav"), Riff("WAVE", Chunk("fmt ", std::string(16, '\0'))));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("sound.wav")),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("sound.wav"), HasSubstr("'WAVE', expected 'AVI '"))));
  // Audio only: no video stream.
  WriteBytes(
      tmp.File("audio.avi"),
      Riff("AVI ", List("hdrl", Chunk("avih", Avih(0, 0, 0)) +
                                    List("strl", Chunk("strh", Strh("auds", std::string(4, '\0'), 1,
                                                                    8000, 0)))) +
                       List("movi", "")));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("audio.avi")),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("audio.avi"), HasSubstr("expected a video stream"))));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("missing.avi")),
              StatusIs(StatusCode::kNotFound, HasSubstr("missing.avi")));
  for (const char* name : {"text.avi", "empty.avi", "sound.wav", "missing.avi"}) {
    EXPECT_FALSE(LooksLikeMjpegAvi(tmp.File(name))) << name;
  }
}

// A hand-made AVI of 2 video frames with `handler` / `compression`.
std::string TwoFrameAvi(const std::string& handler, const std::string& compression,
                        const std::string& frame0, const std::string& frame1, int w, int h) {
  const std::string hdrl =
      List("hdrl", Chunk("avih", Avih(w, h, 2)) +
                       List("strl", Chunk("strh", Strh("vids", handler, 1, 25, 2)) +
                                        Chunk("strf", Bih(w, h, compression))));
  return Riff("AVI ", hdrl + List("movi", Chunk("00dc", frame0) + Chunk("00dc", frame1)));
}

TEST(AviMjpeg, OtherCodecsAreRefusedNamingTheCodec) {
  TempDir tmp;
  WriteBytes(tmp.File("h264.avi"),
             TwoFrameAvi("H264", "H264", std::string(10, 'x'), std::string(11, 'y'), 48, 32));
  EXPECT_FALSE(LooksLikeMjpegAvi(tmp.File("h264.avi")));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("h264.avi")),
              StatusIs(StatusCode::kFailedPrecondition,
                       AllOf(HasSubstr("h264.avi"), HasSubstr("'H264'"), HasSubstr("'MJPG'"))));
  WriteBytes(tmp.File("xvid.avi"),
             TwoFrameAvi("xvid", "XVID", std::string(10, 'x'), std::string(11, 'y'), 48, 32));
  EXPECT_THAT(MjpegAviReader::Open(tmp.File("xvid.avi")),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("'XVID'")));
#if !COLON3R_HAVE_VIDEOIO
  EXPECT_THAT(ReadVideo(tmp.File("h264.avi")),
              StatusIs(StatusCode::kFailedPrecondition,
                       AllOf(HasSubstr("h264.avi"), HasSubstr("'H264'"), HasSubstr("videoio"),
                             HasSubstr("image folder"))));
#endif
}

TEST(AviMjpeg, FileWithoutIdx1IsIndexedByScanningMovi) {
  TempDir tmp;
  const std::string path = tmp.File("clip.avi");
  ASSERT_OK(WriteAvi(path, SmoothFrames(4), 30.0));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader indexed, MjpegAviReader::Open(path));
  std::string bytes = ReadBytes(path);
  const std::vector<size_t> chunks = WrittenChunkOffsets(bytes);
  ASSERT_EQ(chunks.size(), 4u);
  const size_t movi_end = 220 + Le32(bytes, 216);
  ASSERT_EQ(bytes.substr(movi_end, 4), "idx1");
  // Drop idx1 (and AVIF_HASINDEX), as a writer killed before its index would have left it.
  std::string no_index = bytes.substr(0, movi_end);
  SetLe32(no_index, 4, static_cast<uint32_t>(no_index.size() - 8));
  SetLe32(no_index, 32 + 12, 0);
  WriteBytes(tmp.File("no_index.avi"), no_index);
  // An idx1 pointing nowhere is not trusted either.
  std::string bad_index = bytes;
  for (size_t e = movi_end + 8; e + 16 <= bad_index.size(); e += 16) {
    SetLe32(bad_index, e + 8, 0x00FFFF00);
  }
  WriteBytes(tmp.File("bad_index.avi"), bad_index);
  for (const char* name : {"no_index.avi", "bad_index.avi"}) {
    SCOPED_TRACE(name);
    ASSERT_OK_AND_ASSIGN(const MjpegAviReader scanned, MjpegAviReader::Open(tmp.File(name)));
    EXPECT_EQ(scanned.index_source(), MjpegAviReader::IndexSource::kMoviScan);
    ASSERT_EQ(scanned.frame_count(), 4);
    EXPECT_EQ(scanned.fps(), 30.0);
    for (int64_t k = 0; k < 4; ++k) {
      ASSERT_OK_AND_ASSIGN(const cv::Mat a, scanned.ReadFrame(k));
      ASSERT_OK_AND_ASSIGN(const cv::Mat b, indexed.ReadFrame(k));
      EXPECT_TRUE(Identical(a, b)) << "frame " << k;
    }
  }
}

// Another writer's file: JUNK, odd-size chunks and their padding, an audio stream interleaved in
// LIST 'rec ', 'NNdb' chunks, a grey frame, a lower-case handler; with or without an idx1 that
// also lists the audio and the 'rec ' lists.
std::string ForeignAvi(const std::vector<std::string>& jpegs, int w, int h, bool with_idx1) {
  const std::string hdrl =
      List("hdrl",
           Chunk("avih", Avih(w, h, 3)) +
               List("strl", Chunk("strh", Strh("auds", std::string(4, '\0'), 1, 8000, 0)) +
                                Chunk("strf", std::string(18, '\0'))) +
               List("strl", Chunk("strh", Strh("vids", "mjpg", 2, 25, 3)) +
                                Chunk("strf", Bih(w, h, "MJPG")) + Chunk("strn", "video"))) +
      List("odml", Chunk("dmlh", U32le(3)));
  const std::string junk = Chunk("JUNK", "abc");
  const std::string c0 = Chunk("01dc", jpegs[0]);
  const std::string audio0 = Chunk("00wb", "12345");
  const std::string rec = List("rec ", c0 + audio0);
  const std::string c1 = Chunk("01db", jpegs[1]);
  const std::string movi_junk = Chunk("JUNK", "z");
  const std::string c2 = Chunk("01dc", jpegs[2]);
  const std::string movi_body = rec + c1 + movi_junk + c2;
  // idx1 offsets count from the 'movi' fourcc.
  const uint32_t rec_at = 4, c0_at = rec_at + 12,
                 audio_at = c0_at + static_cast<uint32_t>(c0.size()),
                 c1_at = rec_at + static_cast<uint32_t>(rec.size()),
                 c2_at = c1_at + static_cast<uint32_t>(c1.size() + movi_junk.size());
  std::string body = hdrl + junk + List("movi", movi_body);
  if (with_idx1) {
    body +=
        Chunk("idx1", Idx1Entry("rec ", 0, rec_at, static_cast<uint32_t>(rec.size() - 8)) +
                          Idx1Entry("01dc", 0x10, c0_at, static_cast<uint32_t>(jpegs[0].size())) +
                          Idx1Entry("00wb", 0, audio_at, 5) +
                          Idx1Entry("01db", 0x10, c1_at, static_cast<uint32_t>(jpegs[1].size())) +
                          Idx1Entry("01dc", 0x10, c2_at, static_cast<uint32_t>(jpegs[2].size())));
  }
  return Riff("AVI ", body + Chunk("JUNK", std::string(7, '\0')));
}

TEST(AviMjpeg, ReadsForeignLayoutsWithPaddingJunkRecListsAndAudio) {
  TempDir tmp;
  const int w = 40, h = 24;
  cv::Mat grey;
  cv::cvtColor(SmoothBgr(w, h, 1), grey, cv::COLOR_BGR2GRAY);
  const std::vector<std::string> jpegs = {OddJpeg(SmoothBgr(w, h, 0)), OddJpeg(grey),
                                          OddJpeg(SmoothBgr(w, h, 2))};
  for (const std::string& j : jpegs) ASSERT_EQ(j.size() % 2, 1u);
  WriteBytes(tmp.File("scan.avi"), ForeignAvi(jpegs, w, h, false));
  WriteBytes(tmp.File("indexed.avi"), ForeignAvi(jpegs, w, h, true));
  for (const char* name : {"scan.avi", "indexed.avi"}) {
    SCOPED_TRACE(name);
    EXPECT_TRUE(LooksLikeMjpegAvi(tmp.File(name)));
    ASSERT_OK_AND_ASSIGN(const MjpegAviReader reader, MjpegAviReader::Open(tmp.File(name)));
    EXPECT_EQ(reader.index_source(), std::string(name) == "scan.avi"
                                         ? MjpegAviReader::IndexSource::kMoviScan
                                         : MjpegAviReader::IndexSource::kIdx1);
    ASSERT_EQ(reader.frame_count(), 3);
    EXPECT_EQ(reader.width(), w);
    EXPECT_EQ(reader.height(), h);
    EXPECT_EQ(reader.fps(), 12.5);  // 25 / 2
    for (int k = 0; k < 3; ++k) {
      ASSERT_OK_AND_ASSIGN(const std::string bytes, reader.ReadFrameBytes(k));
      EXPECT_EQ(bytes, jpegs[k]) << "frame " << k;
      ASSERT_OK_AND_ASSIGN(const cv::Mat frame, reader.ReadFrame(k));
      ASSERT_EQ(frame.type(), CV_8UC3) << "frame " << k;
      ASSERT_OK_AND_ASSIGN(cv::Mat expected, DecodeImage(jpegs[k], "expected"));
      if (expected.channels() == 1) cv::cvtColor(expected, expected, cv::COLOR_GRAY2BGR);
      EXPECT_TRUE(Identical(frame, expected)) << "frame " << k;
    }
    // The grey frame has three equal channels.
    ASSERT_OK_AND_ASSIGN(const cv::Mat grey_back, reader.ReadFrame(1));
    std::vector<cv::Mat> planes;
    cv::split(grey_back, planes);
    EXPECT_EQ(cv::norm(planes[0], planes[2], cv::NORM_INF), 0);
    EXPECT_LT(MeanAbsDiff(planes[1], grey), 2.0);
  }
}

TEST(AviMjpeg, UndecodableFramesFailNamingFileAndFrame) {
  TempDir tmp;
  ASSERT_OK_AND_ASSIGN(const std::string good,
                       EncodeImage(SmoothBgr(48, 32, 0), ImageFormat::kJpeg, "good"));
  WriteBytes(tmp.File("cut_jpeg.avi"),
             TwoFrameAvi("MJPG", "MJPG", good, good.substr(0, 40), 48, 32));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader cut, MjpegAviReader::Open(tmp.File("cut_jpeg.avi")));
  EXPECT_OK(cut.ReadFrame(0));
  EXPECT_THAT(cut.ReadFrame(1), StatusIs(StatusCode::kDataLoss,
                                         AllOf(HasSubstr("cut_jpeg.avi"), HasSubstr("frame 1"))));
  EXPECT_THAT(
      ReadVideo(tmp.File("cut_jpeg.avi")),
      StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("cut_jpeg.avi"), HasSubstr("frame 1"))));

  ASSERT_OK_AND_ASSIGN(const std::string png,
                       EncodeImage(SmoothBgr(48, 32, 0), ImageFormat::kPng, "png"));
  WriteBytes(tmp.File("png.avi"), TwoFrameAvi("MJPG", "MJPG", png, good, 48, 32));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader not_jpeg, MjpegAviReader::Open(tmp.File("png.avi")));
  EXPECT_THAT(not_jpeg.ReadFrame(0),
              StatusIs(StatusCode::kDataLoss, AllOf(HasSubstr("png.avi"), HasSubstr("frame 0"),
                                                    HasSubstr("expected a JPEG"))));

  WriteBytes(tmp.File("wrong_size.avi"), TwoFrameAvi("MJPG", "MJPG", good, good, 64, 32));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader wrong,
                       MjpegAviReader::Open(tmp.File("wrong_size.avi")));
  EXPECT_THAT(wrong.ReadFrame(1),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("frame 1"), HasSubstr("48x32"), HasSubstr("64x32"))));
}

TEST(AviMjpeg, WriterChecksFramesParametersAndTheSizeLimit) {
  TempDir tmp;
  EXPECT_THAT(MjpegAviWriter::Create(tmp.File("a.avi"), 0, 10, 30.0),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("width 0")));
  EXPECT_THAT(MjpegAviWriter::Create(tmp.File("a.avi"), 10, 10, 0.0),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("fps")));
  EXPECT_THAT(MjpegAviWriter::Create(tmp.File("a.avi"), 10, 10, 30.0, 101),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("jpeg_quality")));
  EXPECT_THAT(MjpegAviWriter::Create(tmp.File("no/such/dir/a.avi"), 10, 10, 30.0),
              StatusIs(StatusCode::kIoError, HasSubstr("no/such/dir/a.avi")));

  const std::string path = tmp.File("limited.avi");
  const cv::Mat frame = SmoothBgr(48, 32, 0);
  ASSERT_OK_AND_ASSIGN(const std::string jpeg, EncodeImage(frame, ImageFormat::kJpeg, "frame"));
  // Room for the headers and two frames with their index entries, not three.
  const uint64_t limit = 224 + 2 * (8 + jpeg.size() + 1) + 8 + 2 * 16 + 4;
  ASSERT_OK_AND_ASSIGN(MjpegAviWriter writer,
                       MjpegAviWriter::Create(path, 48, 32, 30.0, 95, limit));
  EXPECT_THAT(
      writer.Write(cv::Mat(32, 48, CV_8UC1, cv::Scalar(5))),
      StatusIs(StatusCode::kInvalidArgument, AllOf(HasSubstr("limited.avi frame 0"),
                                                   HasSubstr("CV_8UC1"), HasSubstr("CV_8UC3"))));
  EXPECT_THAT(writer.Write(SmoothBgr(47, 32, 0)),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("47x32")));
  ASSERT_OK(writer.Write(frame));
  ASSERT_OK(writer.Write(frame));
  EXPECT_THAT(writer.Write(frame),
              StatusIs(StatusCode::kOutOfRange,
                       AllOf(HasSubstr("limited.avi frame 2"), HasSubstr("4 GiB"))));
  ASSERT_OK(writer.Finish());
  EXPECT_THAT(writer.Finish(), StatusIs(StatusCode::kFailedPrecondition, HasSubstr("finished")));
  EXPECT_THAT(writer.Write(frame),
              StatusIs(StatusCode::kFailedPrecondition, HasSubstr("finished")));
  EXPECT_LE(fs::file_size(path), limit);
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader reader, MjpegAviReader::Open(path));
  EXPECT_EQ(reader.frame_count(), 2);
}

TEST(AviMjpeg, InteroperatesWithOpenCvVideoio) {
#if !COLON3R_HAVE_VIDEOIO
  GTEST_SKIP() << "this build has no OpenCV videoio";
#else
  TempDir tmp;
  const std::vector<cv::Mat> frames = SmoothFrames(6, 64, 48);
  // OpenCV reads ours.
  ASSERT_OK(WriteAvi(tmp.File("ours.avi"), frames, 15.0));
  ASSERT_OK_AND_ASSIGN(const MjpegAviReader ours, MjpegAviReader::Open(tmp.File("ours.avi")));
  cv::VideoCapture capture(tmp.File("ours.avi"));
  ASSERT_TRUE(capture.isOpened());
  EXPECT_NEAR(capture.get(cv::CAP_PROP_FPS), 15.0, 1e-6);
  int n = 0;
  for (cv::Mat bgr; capture.read(bgr) && !bgr.empty(); ++n) {
    ASSERT_LT(n, 6);
    ASSERT_OK_AND_ASSIGN(const cv::Mat native, ours.ReadFrame(n));
    // Another decoder of the same JPEG (FFmpeg's, with its own upsampling and colour conversion).
    EXPECT_LT(MeanAbsDiff(bgr, frames[static_cast<size_t>(n)]), 4.0) << "frame " << n;
    EXPECT_LT(MeanAbsDiff(native, frames[static_cast<size_t>(n)]), 2.0) << "frame " << n;
  }
  EXPECT_EQ(n, 6);
  // We read the MJPG AVIs of OpenCV's own writer (OpenDML 'odml' / JUNK) and of FFmpeg's.
  int backends = 0;
  for (const auto api : {cv::CAP_OPENCV_MJPEG, cv::CAP_FFMPEG}) {
    const std::string path = tmp.File("opencv_" + std::to_string(api) + ".avi");
    cv::VideoWriter writer;
    try {
      writer.open(path, api, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 15.0, cv::Size(64, 48));
    } catch (const cv::Exception&) {
    }
    if (!writer.isOpened()) continue;
    ++backends;
    for (const cv::Mat& f : frames) writer.write(f);
    writer.release();
    SCOPED_TRACE(path);
    EXPECT_TRUE(LooksLikeMjpegAvi(path));
    ASSERT_OK_AND_ASSIGN(const MjpegAviReader theirs, MjpegAviReader::Open(path));
    EXPECT_EQ(theirs.frame_count(), 6);
    EXPECT_EQ(theirs.index_source(), MjpegAviReader::IndexSource::kIdx1);  // both write idx1
    EXPECT_EQ(theirs.width(), 64);
    EXPECT_EQ(theirs.height(), 48);
    EXPECT_NEAR(theirs.fps(), 15.0, 1e-6);
    for (int64_t k = 0; k < theirs.frame_count(); ++k) {
      ASSERT_OK_AND_ASSIGN(const cv::Mat frame, theirs.ReadFrame(k));
      EXPECT_LT(MeanAbsDiff(frame, frames[static_cast<size_t>(k)]), 4.0) << "frame " << k;
    }
  }
  RecordProperty("opencv_writers", backends);
  EXPECT_GE(backends, 1) << "OpenCV's built-in MJPG writer should always open";
#endif
}

}  // namespace
}  // namespace colon3r::data::internal
