#include "colon3r/data/image_io.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <tiffio.h>
#include <zlib.h>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r::data {
namespace {

using ::colon3r::testing::StatusIs;
using ::colon3r::testing::TempDir;
using ::testing::AllOf;
using ::testing::HasSubstr;

cv::Mat RandomImage(int rows, int cols, int type, uint32_t seed) {
  cv::Mat image(rows, cols, type);
  std::mt19937 rng(seed);
  if (image.depth() == CV_32F) {
    std::uniform_real_distribution<float> u(-100.0f, 100.0f);
    for (auto it = image.begin<float>(); it != image.end<float>(); ++it) *it = u(rng);
    return image;
  }
  const size_t bytes = image.total() * image.elemSize();
  for (size_t k = 0; k < bytes; ++k) image.data[k] = static_cast<uint8_t>(rng());
  return image;
}

double MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF); }

// ---- An independent PNG writer (zlib + CRC by hand), to check byte and channel order on disk.

void AppendU32(std::string* out, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8)
    out->push_back(static_cast<char>((v >> shift) & 0xff));
}

void AppendChunk(std::string* out, const std::string& type, const std::string& data) {
  AppendU32(out, static_cast<uint32_t>(data.size()));
  const std::string body = type + data;
  out->append(body);
  AppendU32(out, static_cast<uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(body.data()),
                                             static_cast<uInt>(body.size()))));
}

// rows: the raw scanlines (without filter bytes) as the PNG stores them.
std::string HandMadePng(uint32_t width, uint32_t height, uint8_t bit_depth, uint8_t color_type,
                        const std::vector<std::string>& rows,
                        const std::vector<std::pair<std::string, std::string>>& extra = {}) {
  std::string out("\x89PNG\r\n\x1a\n", 8);
  std::string ihdr;
  AppendU32(&ihdr, width);
  AppendU32(&ihdr, height);
  ihdr += static_cast<char>(bit_depth);
  ihdr += static_cast<char>(color_type);
  ihdr += std::string(3, '\0');
  AppendChunk(&out, "IHDR", ihdr);
  for (const auto& [type, data] : extra) AppendChunk(&out, type, data);
  std::string raw;
  for (const auto& r : rows) raw += '\0' + r;
  uLongf size = compressBound(static_cast<uLong>(raw.size()));
  std::string z(size, '\0');
  compress(reinterpret_cast<Bytef*>(z.data()), &size, reinterpret_cast<const Bytef*>(raw.data()),
           static_cast<uLong>(raw.size()));
  z.resize(size);
  AppendChunk(&out, "IDAT", z);
  AppendChunk(&out, "IEND", "");
  return out;
}

std::string Bytes(std::initializer_list<int> values) {
  std::string s;
  for (int v : values) s.push_back(static_cast<char>(v));
  return s;
}

// ---- An independent minimal TIFF writer: one strip, uncompressed, either byte order.

std::string HandMadeTiff(bool big_endian, uint32_t width, uint32_t height, uint16_t samples,
                         uint16_t bits, uint16_t photometric, const std::string& pixels) {
  std::string out;
  auto u16 = [&](uint16_t v) {
    if (big_endian) {
      out.push_back(static_cast<char>(v >> 8));
      out.push_back(static_cast<char>(v & 0xff));
    } else {
      out.push_back(static_cast<char>(v & 0xff));
      out.push_back(static_cast<char>(v >> 8));
    }
  };
  auto u32 = [&](uint32_t v) {
    if (big_endian) {
      u16(static_cast<uint16_t>(v >> 16));
      u16(static_cast<uint16_t>(v & 0xffff));
    } else {
      u16(static_cast<uint16_t>(v & 0xffff));
      u16(static_cast<uint16_t>(v >> 16));
    }
  };
  out += big_endian ? "MM" : "II";
  u16(42);
  const uint32_t pixel_offset = 8;
  const uint32_t ifd_offset =
      pixel_offset + static_cast<uint32_t>(pixels.size()) + (pixels.size() & 1);
  const uint32_t bits_offset =
      ifd_offset + 2 + 10 * 12 + 4;  // BitsPerSample array when samples > 1
  u32(ifd_offset);
  out += pixels;
  if (pixels.size() & 1) out.push_back('\0');
  struct Entry {
    uint16_t tag, type;
    uint32_t count, value;
  };
  const std::vector<Entry> entries = {
      {256, 4, 1, width},
      {257, 4, 1, height},
      {258, 3, samples, samples == 1 ? bits : bits_offset},
      {259, 3, 1, 1},
      {262, 3, 1, photometric},
      {273, 4, 1, pixel_offset},
      {277, 3, 1, samples},
      {278, 4, 1, height},
      {279, 4, 1, static_cast<uint32_t>(pixels.size())},
      {284, 3, 1, 1},
  };
  u16(static_cast<uint16_t>(entries.size()));
  for (const Entry& e : entries) {
    u16(e.tag);
    u16(e.type);
    u32(e.count);
    if (e.type == 3 && e.count == 1) {  // a SHORT is left-justified in the 4-byte value
      u16(static_cast<uint16_t>(e.value));
      u16(0);
    } else {
      u32(e.value);
    }
  }
  u32(0);
  for (uint16_t s = 0; s < samples && samples > 1; ++s) u16(bits);
  return out;
}

TEST(ImageIo, PngRoundTripsEveryDepthAndChannelCountExactly) {
  TempDir tmp;
  uint32_t seed = 1;
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_16UC4}) {
    const cv::Mat image = RandomImage(13, 17, type, seed++);
    const std::string path = tmp.File("image" + std::to_string(type) + ".png");
    ASSERT_OK(WriteImage(path, image));
    ASSERT_OK_AND_ASSIGN(const cv::Mat back, ReadImage(path));
    EXPECT_EQ(back.type(), type);
    EXPECT_EQ(MaxAbsDiff(back, image), 0.0) << "type " << type;
  }
}

TEST(ImageIo, TiffRoundTripsEveryDepthAndChannelCountExactly) {
  TempDir tmp;
  uint32_t seed = 11;
  for (bool deflate : {false, true}) {
    for (int type : {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_32FC1, CV_32FC3}) {
      const cv::Mat image = RandomImage(29, 31, type, seed++);
      const std::string path = tmp.File("image" + std::to_string(type) + ".tiff");
      ImageEncodeOptions options;
      options.tiff_deflate = deflate;
      ASSERT_OK(WriteImage(path, image, options));
      ASSERT_OK_AND_ASSIGN(const cv::Mat back, ReadImage(path));
      EXPECT_EQ(back.type(), type);
      EXPECT_EQ(MaxAbsDiff(back, image), 0.0) << "type " << type << " deflate " << deflate;
    }
  }
}

TEST(ImageIo, JpegRoundTripIsCloseForSmoothImages) {
  cv::Mat colour(48, 64, CV_8UC3);
  cv::Mat grey(48, 64, CV_8UC1);
  for (int r = 0; r < colour.rows; ++r) {
    for (int c = 0; c < colour.cols; ++c) {
      colour.at<cv::Vec3b>(r, c) =
          cv::Vec3b(static_cast<uint8_t>(3 * c), static_cast<uint8_t>(4 * r),
                    static_cast<uint8_t>(100 + r + c));
      grey.at<uint8_t>(r, c) = static_cast<uint8_t>(2 * r + c);
    }
  }
  for (const cv::Mat& image : {colour, grey}) {
    ASSERT_OK_AND_ASSIGN(const std::string bytes, EncodeImage(image, ImageFormat::kJpeg, "x.jpg"));
    ASSERT_OK_AND_ASSIGN(const cv::Mat back, DecodeImage(bytes, "x.jpg"));
    ASSERT_EQ(back.type(), image.type());
    cv::Mat diff;
    cv::absdiff(back, image, diff);
    EXPECT_LT(cv::mean(diff)[0], 2.0);
  }
}

TEST(ImageIo, PngOnDiskIsRgbBigEndianAndReadsAsBgrHostOrder) {
  TempDir tmp;
  // One RGB 8-bit pixel (red) and one RGB 16-bit pixel (0x1234, 0x5678, 0x9abc).
  ASSERT_OK(
      WriteFileAtomically(tmp.File("red.png"), HandMadePng(1, 1, 8, 2, {Bytes({255, 0, 0})})));
  ASSERT_OK_AND_ASSIGN(const cv::Mat red, ReadImage(tmp.File("red.png")));
  ASSERT_EQ(red.type(), CV_8UC3);
  EXPECT_EQ(red.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255));
  ASSERT_OK(
      WriteFileAtomically(tmp.File("deep.png"),
                          HandMadePng(1, 1, 16, 2, {Bytes({0x12, 0x34, 0x56, 0x78, 0x9a, 0xbc})})));
  ASSERT_OK_AND_ASSIGN(const cv::Mat deep, ReadImage(tmp.File("deep.png")));
  ASSERT_EQ(deep.type(), CV_16UC3);
  EXPECT_EQ(deep.at<cv::Vec3w>(0, 0), cv::Vec3w(0x9abc, 0x5678, 0x1234));
  // And what we write decodes to the same bytes as the hand-made file.
  ASSERT_OK_AND_ASSIGN(const std::string ours, EncodeImage(deep, ImageFormat::kPng, "deep.png"));
  ASSERT_OK_AND_ASSIGN(const cv::Mat again, DecodeImage(ours, "deep.png"));
  EXPECT_EQ(again.at<cv::Vec3w>(0, 0), cv::Vec3w(0x9abc, 0x5678, 0x1234));
}

TEST(ImageIo, PngPaletteGreyAlphaAndLowBitDepthsExpand) {
  // Palette of two colours with transparency on the second: BGRA.
  const std::string palette =
      HandMadePng(2, 1, 8, 3, {Bytes({0, 1})},
                  {{"PLTE", Bytes({10, 20, 30, 200, 100, 50})}, {"tRNS", Bytes({255, 7})}});
  ASSERT_OK_AND_ASSIGN(const cv::Mat p, DecodeImage(palette, "palette.png"));
  ASSERT_EQ(p.type(), CV_8UC4);
  EXPECT_EQ(p.at<cv::Vec4b>(0, 0), cv::Vec4b(30, 20, 10, 255));
  EXPECT_EQ(p.at<cv::Vec4b>(0, 1), cv::Vec4b(50, 100, 200, 7));
  // Grey + alpha: BGRA.
  ASSERT_OK_AND_ASSIGN(const cv::Mat ga,
                       DecodeImage(HandMadePng(1, 1, 8, 4, {Bytes({90, 40})}), "ga.png"));
  ASSERT_EQ(ga.type(), CV_8UC4);
  EXPECT_EQ(ga.at<cv::Vec4b>(0, 0), cv::Vec4b(90, 90, 90, 40));
  // 1-bit grey: 0 / 255.
  ASSERT_OK_AND_ASSIGN(const cv::Mat bits,
                       DecodeImage(HandMadePng(3, 1, 1, 0, {Bytes({0xa0})}), "bits.png"));
  ASSERT_EQ(bits.type(), CV_8UC1);
  EXPECT_EQ(bits.at<uint8_t>(0, 0), 255);
  EXPECT_EQ(bits.at<uint8_t>(0, 1), 0);
  EXPECT_EQ(bits.at<uint8_t>(0, 2), 255);
}

TEST(ImageIo, TiffOfEitherByteOrderReadsInHostOrderAsBgr) {
  for (bool big_endian : {false, true}) {
    // 2x1 RGB, 16 bits: (0x0102, 0x0304, 0x0506), (0xa0b0, 0xc0d0, 0xe0f0).
    std::string pixels;
    for (uint16_t v : {0x0102, 0x0304, 0x0506, 0xa0b0, 0xc0d0, 0xe0f0}) {
      if (big_endian) {
        pixels += static_cast<char>(v >> 8);
        pixels += static_cast<char>(v & 0xff);
      } else {
        pixels += static_cast<char>(v & 0xff);
        pixels += static_cast<char>(v >> 8);
      }
    }
    const std::string where = big_endian ? "be.tiff" : "le.tiff";
    ASSERT_OK_AND_ASSIGN(const cv::Mat image,
                         DecodeImage(HandMadeTiff(big_endian, 2, 1, 3, 16, 2, pixels), where));
    ASSERT_EQ(image.type(), CV_16UC3) << where;
    EXPECT_EQ(image.at<cv::Vec3w>(0, 0), cv::Vec3w(0x0506, 0x0304, 0x0102)) << where;
    EXPECT_EQ(image.at<cv::Vec3w>(0, 1), cv::Vec3w(0xe0f0, 0xc0d0, 0xa0b0)) << where;
  }
  // 16-bit grey as C3VD's depth maps.
  ASSERT_OK_AND_ASSIGN(
      const cv::Mat grey,
      DecodeImage(HandMadeTiff(false, 1, 1, 1, 16, 1, Bytes({0xff, 0xfe})), "d.tiff"));
  ASSERT_EQ(grey.type(), CV_16UC1);
  EXPECT_EQ(grey.at<uint16_t>(0, 0), 0xfeff);
}

TEST(ImageIo, ReadsTiledAndLzwCompressedTiffsWrittenByLibtiff) {
  TempDir tmp;
  const cv::Mat image = RandomImage(40, 50, CV_16UC1, 99);
  const std::string path = tmp.File("tiled.tif");
  TIFF* tiff = TIFFOpen(path.c_str(), "w");
  ASSERT_NE(tiff, nullptr);
  TIFFSetField(tiff, TIFFTAG_IMAGEWIDTH, 50u);
  TIFFSetField(tiff, TIFFTAG_IMAGELENGTH, 40u);
  TIFFSetField(tiff, TIFFTAG_BITSPERSAMPLE, 16);
  TIFFSetField(tiff, TIFFTAG_SAMPLESPERPIXEL, 1);
  TIFFSetField(tiff, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
  TIFFSetField(tiff, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
  TIFFSetField(tiff, TIFFTAG_COMPRESSION, COMPRESSION_LZW);
  TIFFSetField(tiff, TIFFTAG_TILEWIDTH, 16u);
  TIFFSetField(tiff, TIFFTAG_TILELENGTH, 16u);
  std::vector<uint16_t> tile(16 * 16);
  for (int y = 0; y < 40; y += 16) {
    for (int x = 0; x < 50; x += 16) {
      std::fill(tile.begin(), tile.end(), 0);
      for (int r = 0; r < 16 && y + r < 40; ++r) {
        for (int c = 0; c < 16 && x + c < 50; ++c)
          tile[r * 16 + c] = image.at<uint16_t>(y + r, x + c);
      }
      ASSERT_GE(TIFFWriteTile(tiff, tile.data(), static_cast<uint32_t>(x), static_cast<uint32_t>(y),
                              0, 0),
                0);
    }
  }
  TIFFClose(tiff);
  ASSERT_OK_AND_ASSIGN(const cv::Mat back, ReadImage(path));
  ASSERT_EQ(back.type(), CV_16UC1);
  EXPECT_EQ(MaxAbsDiff(back, image), 0.0);
}

TEST(ImageIo, BrokenFilesFailNamingTheFile) {
  TempDir tmp;
  const cv::Mat image = RandomImage(32, 32, CV_8UC3, 5);
  for (const char* name : {"cut.png", "cut.tiff", "cut.jpg"}) {
    ASSERT_OK_AND_ASSIGN(const ImageFormat format, ImageFormatOfPath(name));
    ASSERT_OK_AND_ASSIGN(const std::string bytes, EncodeImage(image, format, name));
    const std::string path = tmp.File(name);
    ASSERT_OK(WriteFileAtomically(path, bytes.substr(0, bytes.size() / 2)));
    EXPECT_THAT(ReadImage(path), StatusIs(StatusCode::kDataLoss, HasSubstr(path))) << name;
  }
  ASSERT_OK(WriteFileAtomically(tmp.File("text.png"), "not an image at all"));
  EXPECT_THAT(ReadImage(tmp.File("text.png")),
              StatusIs(StatusCode::kDataLoss,
                       AllOf(HasSubstr("text.png"), HasSubstr("not a PNG, TIFF or JPEG"))));
  ASSERT_OK(WriteFileAtomically(tmp.File("short.png"), std::string("\x89PNG\r", 5)));
  EXPECT_THAT(ReadImage(tmp.File("short.png")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("cut inside the signature")));
  ASSERT_OK(WriteFileAtomically(tmp.File("empty.png"), ""));
  EXPECT_THAT(ReadImage(tmp.File("empty.png")),
              StatusIs(StatusCode::kDataLoss, HasSubstr("empty file")));
  EXPECT_THAT(ReadImage(tmp.File("missing.png")),
              StatusIs(StatusCode::kNotFound, HasSubstr("missing.png")));
}

TEST(ImageIo, UnsupportedTypesAndExtensionsAreRejectedWithoutTouchingTheFile) {
  TempDir tmp;
  const std::string path = tmp.File("keep.png");
  const cv::Mat good = RandomImage(4, 4, CV_8UC1, 3);
  ASSERT_OK(WriteImage(path, good));
  EXPECT_THAT(WriteImage(path, cv::Mat(4, 4, CV_32FC1, cv::Scalar(1.0))),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("keep.png"), HasSubstr("32-bit float"))));
  ASSERT_OK_AND_ASSIGN(const cv::Mat still, ReadImage(path));
  EXPECT_EQ(MaxAbsDiff(still, good), 0.0);
  EXPECT_THAT(WriteImage(tmp.File("x.jpg"), cv::Mat(4, 4, CV_16UC3, cv::Scalar::all(1))),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("JPEG holds 8-bit")));
  EXPECT_THAT(WriteImage(tmp.File("x.bmp"), good),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("unknown image extension '.bmp'")));
  EXPECT_THAT(EncodeImage(cv::Mat(), ImageFormat::kPng, "e.png"),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("empty image")));
}

// A few header bytes must not make a decoder allocate gigabytes: a real small file of each
// format with its declared size patched to 60000 x 60000 (3.6 G pixels) is refused by name
// before any allocation.
void PutBigEndian32(std::string& bytes, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) bytes[at + i] = static_cast<char>((v >> (24 - 8 * i)) & 0xff);
}

TEST(ImageIo, DeclaredSizesBeyondTheLimitAreRefusedBeforeAllocating) {
  const cv::Mat small(4, 4, CV_8UC3, cv::Scalar(10, 20, 30));
  // PNG: IHDR data (width, height) at bytes 16..23, its CRC at 29..32 over bytes 12..28.
  ASSERT_OK_AND_ASSIGN(std::string png, EncodeImage(small, ImageFormat::kPng, "x.png"));
  PutBigEndian32(png, 16, 60000);
  PutBigEndian32(png, 20, 60000);
  PutBigEndian32(png, 29,
                 static_cast<uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(png.data() + 12), 17)));
  EXPECT_THAT(DecodeImage(png, "huge.png").status(),
              StatusIs(StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("huge.png"), HasSubstr("60000 x 60000"),
                             HasSubstr("kMaxImagePixels"))));
  // JPEG: the SOF0 segment (FF C0, length, precision) holds height then width.
  ASSERT_OK_AND_ASSIGN(std::string jpg, EncodeImage(small, ImageFormat::kJpeg, "x.jpg"));
  const size_t sof = jpg.find("\xff\xc0");
  ASSERT_NE(sof, std::string::npos);
  jpg[sof + 5] = jpg[sof + 7] = static_cast<char>(0xea);  // 0xea60 = 60000
  jpg[sof + 6] = jpg[sof + 8] = static_cast<char>(0x60);
  EXPECT_THAT(DecodeImage(jpg, "huge.jpg").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("JPEG declares 60000 x 60000")));
  // TIFF (little-endian): the ImageWidth / ImageLength entries (tags 256 / 257, count 1).
  ASSERT_OK_AND_ASSIGN(std::string tif, EncodeImage(small, ImageFormat::kTiff, "x.tif"));
  ASSERT_EQ(tif.substr(0, 2), "II");
  int patched = 0;
  for (const uint16_t tag : {uint16_t{256}, uint16_t{257}}) {
    for (size_t i = 8; i + 12 <= tif.size(); i += 2) {
      if (static_cast<uint8_t>(tif[i]) == (tag & 0xff) && static_cast<uint8_t>(tif[i + 1]) == 1 &&
          (tif[i + 2] == 3 || tif[i + 2] == 4) && tif[i + 3] == 0 && tif[i + 4] == 1 &&
          tif[i + 5] == 0 && tif[i + 6] == 0 && tif[i + 7] == 0) {
        tif[i + 8] = static_cast<char>(0x60);
        tif[i + 9] = static_cast<char>(0xea);
        ++patched;
        break;
      }
    }
  }
  ASSERT_EQ(patched, 2);
  EXPECT_THAT(DecodeImage(tif, "huge.tif").status(),
              StatusIs(StatusCode::kInvalidArgument, HasSubstr("TIFF declares 60000 x 60000")));
  static_assert(3840 * 2160 <= kMaxImagePixels && 3840 <= kMaxImageSide, "4K frames must read");
}

}  // namespace
}  // namespace colon3r::data
