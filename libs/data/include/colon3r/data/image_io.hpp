// Image files in the formats the datasets use (DATASETS.md): PNG through libpng, TIFF through
// libtiff, JPEG through libjpeg(-turbo). colon3r::data needs no OpenCV codec module (imgcodecs),
// whose Debian build drags in GDAL, GDCM and OpenEXR; images live in cv::Mat with OpenCV's
// conventions, so they go straight into cv::imgproc.
//
// Channel order is OpenCV's: 3-channel images are BGR, 4-channel BGRA, in memory and in the
// arguments of the encoders (files hold RGB(A) as their formats define).
//
//   PNG   read: 1/2/4/8/16-bit grey, grey + alpha, RGB, RGBA, palette (expanded to BGR, BGRA
//         with a tRNS chunk); 16-bit stays CV_16U. write: CV_8U / CV_16U with 1, 3 or 4 channels.
//   TIFF  read: stripped or tiled, any compression libtiff decodes, contiguous samples, 8/16-bit
//         unsigned or 32-bit float, 1 (min-is-black), 3 or 4 (RGB(A)) samples.
//         write: CV_8U / CV_16U / CV_32F with 1, 3 or 4 channels, uncompressed or deflate.
//   JPEG  read: baseline / progressive, grey or colour (also Motion-JPEG frames without their
//         Huffman tables). write: CV_8UC1 / CV_8UC3.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <string_view>

#include "colon3r/core/status.hpp"

namespace colon3r::data {

// Decoders refuse an image that declares more than this per side or in all (InvalidArgument
// naming the file and the size) before allocating it: a few crafted header bytes must not make
// a reader allocate gigabytes. Endoscope frames are at most 4K (3840 x 2160, 8.3 M pixels).
inline constexpr int64_t kMaxImageSide = 16384;
inline constexpr int64_t kMaxImagePixels = 64 * 1024 * 1024;

enum class ImageFormat { kPng, kTiff, kJpeg };

// The format of a file name by its extension (.png; .tif/.tiff; .jpg/.jpeg; any case);
// InvalidArgument naming `path` for any other.
Result<ImageFormat> ImageFormatOfPath(const std::string& path);

// The format of encoded bytes by their signature; DataLoss naming `where` when none (a corrupt
// or truncated file).
Result<ImageFormat> SniffImageFormat(std::string_view bytes, const std::string& where);

struct ImageEncodeOptions {
  int png_compression = 1;    // zlib level 0..9 (1: fast, as OpenCV's default)
  bool tiff_deflate = false;  // false: uncompressed (what C3VD's tools read everywhere)
  int jpeg_quality = 95;      // 1..100
};

// Decodes `bytes` (format by signature) like cv::imdecode(IMREAD_UNCHANGED). DataLoss naming
// `where` and the decoder's complaint for truncated or corrupt data, InvalidArgument for a
// layout outside the list above.
Result<cv::Mat> DecodeImage(std::string_view bytes, const std::string& where);

// Encodes `image` in `format`; InvalidArgument naming `where` for a type the format cannot hold.
Result<std::string> EncodeImage(const cv::Mat& image, ImageFormat format, const std::string& where,
                                const ImageEncodeOptions& options = {});

// Reads and decodes a file; NotFound when it is missing.
Result<cv::Mat> ReadImage(const std::string& path);

// Encodes by the extension of `path` and writes atomically (temporary file + rename), so a kill
// never leaves a half-written image under the final name.
Status WriteImage(const std::string& path, const cv::Mat& image,
                  const ImageEncodeOptions& options = {});

}  // namespace colon3r::data
