#include "colon3r/data/image_io.hpp"

// jpeglib.h needs <cstdio> (FILE) first.
// clang-format off
#include <cstdio>
#include <jpeglib.h>
#include <jerror.h>
// clang-format on
#include <png.h>
#include <tiffio.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <csetjmp>
#include <memory>
#include <cstdarg>
#include <cstring>
#include <filesystem>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "io_util.hpp"

namespace colon3r::data {
namespace {

namespace fs = std::filesystem;

std::string Describe(const cv::Mat& image) {
  const char* depth = "?";
  switch (image.depth()) {
    case CV_8U:
      depth = "8-bit unsigned";
      break;
    case CV_8S:
      depth = "8-bit signed";
      break;
    case CV_16U:
      depth = "16-bit unsigned";
      break;
    case CV_16S:
      depth = "16-bit signed";
      break;
    case CV_32S:
      depth = "32-bit signed";
      break;
    case CV_32F:
      depth = "32-bit float";
      break;
    case CV_64F:
      depth = "64-bit float";
      break;
    default:
      break;
  }
  return std::to_string(image.cols) + "x" + std::to_string(image.rows) + " " + depth + " with " +
         std::to_string(image.channels()) + " channel(s)";
}

// Swaps the first and third channel of 3/4-channel images (BGR <-> RGB); others are returned as is.
cv::Mat SwapRedBlue(const cv::Mat& image) {
  cv::Mat out;
  if (image.channels() == 3) {
    cv::cvtColor(image, out, cv::COLOR_BGR2RGB);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, out, cv::COLOR_BGRA2RGBA);
  } else {
    out = image;
  }
  return out;
}

bool ImageSizeAllowed(uint64_t width, uint64_t height) {
  return width <= static_cast<uint64_t>(kMaxImageSide) &&
         height <= static_cast<uint64_t>(kMaxImageSide) &&
         width * height <= static_cast<uint64_t>(kMaxImagePixels);
}

std::string ImageTooLargeMessage(const char* kind, uint64_t width, uint64_t height) {
  return std::string(kind) + " declares " + std::to_string(width) + " x " +
         std::to_string(height) + " pixels, beyond the limit of " +
         std::to_string(kMaxImageSide) + " per side and " + std::to_string(kMaxImagePixels) +
         " in all (kMaxImageSide, kMaxImagePixels: far beyond any endoscope frame)";
}

// ---------------------------------------------------------------------------------------------
// PNG (libpng). Errors longjmp out of libpng; every object that must outlive the jump is created
// before setjmp, and nothing with a destructor is created between setjmp and the libpng calls.

struct PngContext {
  std::string message;
  std::string_view input;
  size_t position = 0;
  std::string* output = nullptr;
};

[[noreturn]] void PngError(png_structp png, png_const_charp message) {
  auto* context = static_cast<PngContext*>(png_get_error_ptr(png));
  if (context != nullptr) context->message = message;
  png_longjmp(png, 1);
}

void PngWarning(png_structp, png_const_charp) {}

void PngRead(png_structp png, png_bytep out, png_size_t count) {
  auto* context = static_cast<PngContext*>(png_get_io_ptr(png));
  if (context->input.size() - context->position < count) png_error(png, "unexpected end of data");
  std::memcpy(out, context->input.data() + context->position, count);
  context->position += count;
}

void PngWrite(png_structp png, png_bytep data, png_size_t count) {
  auto* context = static_cast<PngContext*>(png_get_io_ptr(png));
  context->output->append(reinterpret_cast<const char*>(data), count);
}

void PngFlush(png_structp) {}

// Everything DecodePng changes after setjmp lives behind `state` (heap, set before setjmp): a
// non-volatile local modified between setjmp and longjmp would be indeterminate after the jump.
struct PngDecodeState {
  PngContext context;
  png_structp png = nullptr;
  png_infop info = nullptr;
  cv::Mat image;
  std::vector<png_bytep> rows;
  std::string too_large;  // set when the declared size is beyond kMaxImagePixels
};

Result<cv::Mat> DecodePng(std::string_view bytes, const std::string& where) {
  const std::unique_ptr<PngDecodeState> state = std::make_unique<PngDecodeState>();
  state->context.input = bytes;
  state->png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &state->context, PngError, PngWarning);
  if (state->png == nullptr) return InternalError(where + ": libpng cannot create a reader");
  state->info = png_create_info_struct(state->png);
  if (state->info == nullptr || setjmp(png_jmpbuf(state->png))) {
    png_destroy_read_struct(&state->png, state->info != nullptr ? &state->info : nullptr, nullptr);
    if (!state->too_large.empty()) return InvalidArgumentError(where + ": " + state->too_large);
    return DataLossError(where + ": cannot decode PNG: " +
                         (state->context.message.empty() ? "out of memory" : state->context.message));
  }
  png_structp png = state->png;
  png_infop info = state->info;
  png_set_read_fn(png, &state->context, PngRead);
  png_read_info(png, info);
  const png_uint_32 width = png_get_image_width(png, info);
  const png_uint_32 height = png_get_image_height(png, info);
  if (!ImageSizeAllowed(width, height)) {
    state->too_large = ImageTooLargeMessage("PNG", width, height);
    png_error(png, "image too large");
  }
  const int color_type = png_get_color_type(png, info);
  const int bit_depth = png_get_bit_depth(png, info);
  if (color_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if (color_type == PNG_COLOR_TYPE_GRAY && bit_depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  const bool has_trns = png_get_valid(png, info, PNG_INFO_tRNS) != 0;
  if (has_trns) png_set_tRNS_to_alpha(png);
  // Grey + alpha becomes BGRA, as cv::imread(IMREAD_UNCHANGED) returns it.
  if (color_type == PNG_COLOR_TYPE_GRAY_ALPHA || (color_type == PNG_COLOR_TYPE_GRAY && has_trns)) {
    png_set_gray_to_rgb(png);
  }
  if (bit_depth == 16) png_set_swap(png);  // PNG is big-endian; cv::Mat holds host order
  png_set_bgr(png);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const int channels = png_get_channels(png, info);
  const int depth = png_get_bit_depth(png, info) == 16 ? CV_16U : CV_8U;
  state->image.create(static_cast<int>(height), static_cast<int>(width),
                      CV_MAKETYPE(depth, channels));
  state->rows.resize(height);
  for (png_uint_32 r = 0; r < height; ++r) {
    state->rows[r] = state->image.ptr<png_byte>(static_cast<int>(r));
  }
  png_read_image(png, state->rows.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&state->png, &state->info, nullptr);
  return state->image;
}

Result<std::string> EncodePng(const cv::Mat& input, const std::string& where,
                              const ImageEncodeOptions& options) {
  const int channels = input.channels();
  if ((input.depth() != CV_8U && input.depth() != CV_16U) ||
      (channels != 1 && channels != 3 && channels != 4)) {
    return InvalidArgumentError(where +
                                ": PNG holds 8- or 16-bit images with 1, 3 or 4 channels, "
                                "got " +
                                Describe(input));
  }
  const cv::Mat image = input.isContinuous() ? input : input.clone();
  std::string out;
  PngContext context;
  context.output = &out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &context, PngError, PngWarning);
  if (png == nullptr) return InternalError(where + ": libpng cannot create a writer");
  png_infop info = png_create_info_struct(png);
  std::vector<png_bytep> rows(static_cast<size_t>(image.rows));
  for (int r = 0; r < image.rows; ++r)
    rows[static_cast<size_t>(r)] = const_cast<png_bytep>(image.ptr<png_byte>(r));
  if (info == nullptr || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, info != nullptr ? &info : nullptr);
    return InternalError(where + ": cannot encode PNG: " +
                         (context.message.empty() ? "out of memory" : context.message));
  }
  png_set_write_fn(png, &context, PngWrite, PngFlush);
  png_set_compression_level(png, std::clamp(options.png_compression, 0, 9));
  const int color_type = channels == 1   ? PNG_COLOR_TYPE_GRAY
                         : channels == 3 ? PNG_COLOR_TYPE_RGB
                                         : PNG_COLOR_TYPE_RGB_ALPHA;
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.cols),
               static_cast<png_uint_32>(image.rows), image.depth() == CV_16U ? 16 : 8, color_type,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  if (image.depth() == CV_16U) png_set_swap(png);
  if (channels >= 3) png_set_bgr(png);
  png_write_image(png, rows.data());
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return out;
}

// ---------------------------------------------------------------------------------------------
// JPEG (libjpeg / libjpeg-turbo).

struct JpegError {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {};
  bool truncated = false;
};

[[noreturn]] void JpegErrorExit(j_common_ptr cinfo) {
  auto* error = reinterpret_cast<JpegError*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, error->message);
  std::longjmp(error->jump, 1);
}

// Warnings are silent, except that data ending before the image does is an error (libjpeg would
// pad the rest of the picture with grey).
void JpegEmitMessage(j_common_ptr cinfo, int level) {
  auto* error = reinterpret_cast<JpegError*>(cinfo->err);
  if (level < 0 && cinfo->err->msg_code == JWRN_JPEG_EOF) error->truncated = true;
}

// As for PNG: what DecodeJpeg changes after setjmp (the decompressor, the image) is on the heap.
struct JpegDecodeState {
  jpeg_decompress_struct cinfo;
  JpegError error;
  cv::Mat image;
};

Result<cv::Mat> DecodeJpeg(std::string_view bytes, const std::string& where) {
  const std::unique_ptr<JpegDecodeState> state = std::make_unique<JpegDecodeState>();
  jpeg_decompress_struct* cinfo = &state->cinfo;
  JpegError* error = &state->error;
  cinfo->err = jpeg_std_error(&error->manager);
  error->manager.error_exit = JpegErrorExit;
  error->manager.emit_message = JpegEmitMessage;
  if (setjmp(error->jump)) {
    jpeg_destroy_decompress(cinfo);
    return DataLossError(where + ": cannot decode JPEG: " + error->message);
  }
  jpeg_create_decompress(cinfo);
  jpeg_mem_src(cinfo, reinterpret_cast<const unsigned char*>(bytes.data()),
               static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(cinfo, TRUE);
  if (!ImageSizeAllowed(cinfo->image_width, cinfo->image_height)) {
    const std::string message =
        ImageTooLargeMessage("JPEG", cinfo->image_width, cinfo->image_height);
    jpeg_destroy_decompress(cinfo);
    return InvalidArgumentError(where + ": " + message);
  }
  if (cinfo->num_components == 1) {
    cinfo->out_color_space = JCS_GRAYSCALE;
  } else if (cinfo->jpeg_color_space == JCS_YCbCr || cinfo->jpeg_color_space == JCS_RGB) {
    cinfo->out_color_space = JCS_EXT_BGR;
  } else {
    const int space = static_cast<int>(cinfo->jpeg_color_space);
    jpeg_destroy_decompress(cinfo);
    return InvalidArgumentError(where + ": JPEG colour space " + std::to_string(space) +
                                " (CMYK / YCCK) is not supported; expected grey or colour");
  }
  jpeg_start_decompress(cinfo);
  state->image.create(static_cast<int>(cinfo->output_height),
                      static_cast<int>(cinfo->output_width), CV_8UC(cinfo->output_components));
  while (cinfo->output_scanline < cinfo->output_height) {
    JSAMPROW row = state->image.ptr<JSAMPLE>(static_cast<int>(cinfo->output_scanline));
    jpeg_read_scanlines(cinfo, &row, 1);
  }
  jpeg_finish_decompress(cinfo);
  jpeg_destroy_decompress(cinfo);
  if (error->truncated) return DataLossError(where + ": cannot decode JPEG: the data ends early");
  return state->image;
}

Result<std::string> EncodeJpeg(const cv::Mat& image, const std::string& where,
                               const ImageEncodeOptions& options) {
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    return InvalidArgumentError(where + ": JPEG holds 8-bit images with 1 or 3 channels, got " +
                                Describe(image));
  }
  jpeg_compress_struct cinfo;
  JpegError error;
  cinfo.err = jpeg_std_error(&error.manager);
  error.manager.error_exit = JpegErrorExit;
  error.manager.emit_message = JpegEmitMessage;
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  if (setjmp(error.jump)) {
    jpeg_destroy_compress(&cinfo);
    std::free(buffer);
    return InternalError(where + ": cannot encode JPEG: " + error.message);
  }
  jpeg_create_compress(&cinfo);
  jpeg_mem_dest(&cinfo, &buffer, &size);
  cinfo.image_width = static_cast<JDIMENSION>(image.cols);
  cinfo.image_height = static_cast<JDIMENSION>(image.rows);
  cinfo.input_components = image.channels();
  cinfo.in_color_space = image.channels() == 1 ? JCS_GRAYSCALE : JCS_EXT_BGR;
  jpeg_set_defaults(&cinfo);
  jpeg_set_quality(&cinfo, std::clamp(options.jpeg_quality, 1, 100), TRUE);
  jpeg_start_compress(&cinfo, TRUE);
  while (cinfo.next_scanline < cinfo.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(image.ptr<JSAMPLE>(static_cast<int>(cinfo.next_scanline)));
    jpeg_write_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_compress(&cinfo);
  std::string out(reinterpret_cast<const char*>(buffer), size);
  jpeg_destroy_compress(&cinfo);
  std::free(buffer);
  return out;
}

// ---------------------------------------------------------------------------------------------
// TIFF (libtiff), through an in-memory client with per-handle error handlers (libtiff >= 4.5).

struct TiffContext {
  std::string_view input;         // reading
  std::string* output = nullptr;  // writing
  uint64_t position = 0;
  std::string message;
};

tmsize_t TiffReadProc(thandle_t handle, void* data, tmsize_t size) {
  auto* c = static_cast<TiffContext*>(handle);
  const uint64_t total = c->output != nullptr ? c->output->size() : c->input.size();
  const char* base = c->output != nullptr ? c->output->data() : c->input.data();
  if (c->position >= total || size <= 0) return 0;
  const uint64_t n = std::min<uint64_t>(static_cast<uint64_t>(size), total - c->position);
  std::memcpy(data, base + c->position, n);
  c->position += n;
  return static_cast<tmsize_t>(n);
}

tmsize_t TiffWriteProc(thandle_t handle, void* data, tmsize_t size) {
  auto* c = static_cast<TiffContext*>(handle);
  if (c->output == nullptr || size < 0) return -1;
  const uint64_t end = c->position + static_cast<uint64_t>(size);
  if (end > c->output->size()) c->output->resize(end);
  std::memcpy(c->output->data() + c->position, data, static_cast<size_t>(size));
  c->position = end;
  return size;
}

toff_t TiffSeekProc(thandle_t handle, toff_t offset, int whence) {
  auto* c = static_cast<TiffContext*>(handle);
  const uint64_t total = c->output != nullptr ? c->output->size() : c->input.size();
  uint64_t base = 0;
  if (whence == SEEK_CUR) base = c->position;
  if (whence == SEEK_END) base = total;
  c->position = base + offset;
  return c->position;
}

int TiffCloseProc(thandle_t) { return 0; }

toff_t TiffSizeProc(thandle_t handle) {
  auto* c = static_cast<TiffContext*>(handle);
  return c->output != nullptr ? c->output->size() : c->input.size();
}

int TiffMapProc(thandle_t, void**, toff_t*) { return 0; }
void TiffUnmapProc(thandle_t, void*, toff_t) {}

int TiffErrorHandler(TIFF*, void* user_data, const char* module, const char* format, va_list args) {
  auto* c = static_cast<TiffContext*>(user_data);
  char text[512];
  std::vsnprintf(text, sizeof(text), format, args);
  if (c->message.empty())
    c->message = std::string(module != nullptr ? module : "libtiff") + ": " + text;
  return 1;
}

int TiffWarningHandler(TIFF*, void*, const char*, const char*, va_list) { return 1; }

// A TIFF handle that closes itself.
struct TiffHandle {
  TIFF* tiff = nullptr;
  ~TiffHandle() {
    if (tiff != nullptr) TIFFClose(tiff);
  }
};

TIFF* OpenTiff(TiffContext* context, const std::string& where, const char* mode) {
  TIFFOpenOptions* options = TIFFOpenOptionsAlloc();
  TIFFOpenOptionsSetErrorHandlerExtR(options, TiffErrorHandler, context);
  TIFFOpenOptionsSetWarningHandlerExtR(options, TiffWarningHandler, context);
  TIFF* tiff =
      TIFFClientOpenExt(where.c_str(), mode, context, TiffReadProc, TiffWriteProc, TiffSeekProc,
                        TiffCloseProc, TiffSizeProc, TiffMapProc, TiffUnmapProc, options);
  TIFFOpenOptionsFree(options);
  return tiff;
}

Result<cv::Mat> DecodeTiff(std::string_view bytes, const std::string& where) {
  TiffContext context;
  context.input = bytes;
  TiffHandle handle;
  handle.tiff = OpenTiff(&context, where, "rm");
  auto fail = [&](const std::string& what) {
    return DataLossError(where + ": cannot decode TIFF: " + what +
                         (context.message.empty() ? "" : " (" + context.message + ")"));
  };
  if (handle.tiff == nullptr) return fail("not a readable TIFF");
  TIFF* tiff = handle.tiff;
  uint32_t width = 0, height = 0;
  uint16_t bits = 0, samples = 0, format = SAMPLEFORMAT_UINT, planar = PLANARCONFIG_CONTIG;
  uint16_t photometric = 0;
  if (TIFFGetField(tiff, TIFFTAG_IMAGEWIDTH, &width) != 1 ||
      TIFFGetField(tiff, TIFFTAG_IMAGELENGTH, &height) != 1 || width == 0 || height == 0) {
    return fail("no image size");
  }
  if (!ImageSizeAllowed(width, height)) {
    return InvalidArgumentError(where + ": " + ImageTooLargeMessage("TIFF", width, height));
  }
  TIFFGetFieldDefaulted(tiff, TIFFTAG_BITSPERSAMPLE, &bits);
  TIFFGetFieldDefaulted(tiff, TIFFTAG_SAMPLESPERPIXEL, &samples);
  TIFFGetFieldDefaulted(tiff, TIFFTAG_SAMPLEFORMAT, &format);
  TIFFGetFieldDefaulted(tiff, TIFFTAG_PLANARCONFIG, &planar);
  if (TIFFGetField(tiff, TIFFTAG_PHOTOMETRIC, &photometric) != 1) {
    photometric = samples >= 3 ? PHOTOMETRIC_RGB : PHOTOMETRIC_MINISBLACK;
  }
  int depth = -1;
  if (bits == 8 && format == SAMPLEFORMAT_UINT) depth = CV_8U;
  if (bits == 16 && format == SAMPLEFORMAT_UINT) depth = CV_16U;
  if (bits == 32 && format == SAMPLEFORMAT_IEEEFP) depth = CV_32F;
  const bool layout_ok = (samples == 1 && photometric == PHOTOMETRIC_MINISBLACK) ||
                         ((samples == 3 || samples == 4) && photometric == PHOTOMETRIC_RGB);
  if (depth < 0 || !layout_ok || (planar != PLANARCONFIG_CONTIG && samples > 1)) {
    return InvalidArgumentError(
        where + ": TIFF with " + std::to_string(samples) + " sample(s) of " + std::to_string(bits) +
        " bits (sample format " + std::to_string(format) + ", photometric " +
        std::to_string(photometric) + ", planar " + std::to_string(planar) +
        ") is not supported; expected 8/16-bit unsigned or 32-bit float, grey (min-is-black) or "
        "RGB(A), contiguous samples");
  }
  cv::Mat image(static_cast<int>(height), static_cast<int>(width), CV_MAKETYPE(depth, samples));
  const size_t row_bytes = image.cols * image.elemSize();
  if (TIFFIsTiled(tiff)) {
    uint32_t tile_w = 0, tile_h = 0;
    TIFFGetField(tiff, TIFFTAG_TILEWIDTH, &tile_w);
    TIFFGetField(tiff, TIFFTAG_TILELENGTH, &tile_h);
    const tmsize_t tile_bytes = TIFFTileSize(tiff);
    if (tile_w == 0 || tile_h == 0 || tile_bytes <= 0) return fail("bad tile size");
    std::vector<uint8_t> tile(static_cast<size_t>(tile_bytes));
    const size_t pixel = image.elemSize();
    for (uint32_t y = 0; y < height; y += tile_h) {
      for (uint32_t x = 0; x < width; x += tile_w) {
        if (TIFFReadTile(tiff, tile.data(), x, y, 0, 0) < 0) {
          return fail("tile at (" + std::to_string(x) + ", " + std::to_string(y) + ")");
        }
        const uint32_t w = std::min(tile_w, width - x), h = std::min(tile_h, height - y);
        for (uint32_t r = 0; r < h; ++r) {
          std::memcpy(image.ptr<uint8_t>(static_cast<int>(y + r)) + x * pixel,
                      tile.data() + r * tile_w * pixel, w * pixel);
        }
      }
    }
  } else {
    uint32_t rows_per_strip = height;
    TIFFGetFieldDefaulted(tiff, TIFFTAG_ROWSPERSTRIP, &rows_per_strip);
    rows_per_strip = std::clamp<uint32_t>(rows_per_strip, 1, height);
    const tmsize_t strip_bytes = TIFFStripSize(tiff);
    if (strip_bytes <= 0) return fail("bad strip size");
    std::vector<uint8_t> strip(static_cast<size_t>(strip_bytes));
    for (uint32_t y = 0, s = 0; y < height; y += rows_per_strip, ++s) {
      const uint32_t rows = std::min(rows_per_strip, height - y);
      const tmsize_t got = TIFFReadEncodedStrip(tiff, s, strip.data(), strip_bytes);
      if (got < static_cast<tmsize_t>(rows * row_bytes)) {
        return fail("strip " + std::to_string(s) + " (rows " + std::to_string(y) + "-" +
                    std::to_string(y + rows - 1) + ") is truncated or corrupt");
      }
      for (uint32_t r = 0; r < rows; ++r) {
        std::memcpy(image.ptr<uint8_t>(static_cast<int>(y + r)), strip.data() + r * row_bytes,
                    row_bytes);
      }
    }
  }
  return SwapRedBlue(image);
}

Result<std::string> EncodeTiff(const cv::Mat& input, const std::string& where,
                               const ImageEncodeOptions& options) {
  const int channels = input.channels();
  if ((input.depth() != CV_8U && input.depth() != CV_16U && input.depth() != CV_32F) ||
      (channels != 1 && channels != 3 && channels != 4)) {
    return InvalidArgumentError(where +
                                ": TIFF is written for 8/16-bit unsigned or 32-bit float "
                                "images with 1, 3 or 4 channels, got " +
                                Describe(input));
  }
  const cv::Mat image = SwapRedBlue(input);
  std::string out;
  TiffContext context;
  context.output = &out;
  {
    TiffHandle handle;
    handle.tiff = OpenTiff(&context, where, "w");
    if (handle.tiff == nullptr) return InternalError(where + ": libtiff cannot create a writer");
    TIFF* tiff = handle.tiff;
    const uint16_t bits = static_cast<uint16_t>(8 * image.elemSize1());
    TIFFSetField(tiff, TIFFTAG_IMAGEWIDTH, static_cast<uint32_t>(image.cols));
    TIFFSetField(tiff, TIFFTAG_IMAGELENGTH, static_cast<uint32_t>(image.rows));
    TIFFSetField(tiff, TIFFTAG_BITSPERSAMPLE, bits);
    TIFFSetField(tiff, TIFFTAG_SAMPLESPERPIXEL, static_cast<uint16_t>(channels));
    TIFFSetField(tiff, TIFFTAG_SAMPLEFORMAT,
                 image.depth() == CV_32F ? SAMPLEFORMAT_IEEEFP : SAMPLEFORMAT_UINT);
    TIFFSetField(tiff, TIFFTAG_PHOTOMETRIC,
                 channels == 1 ? PHOTOMETRIC_MINISBLACK : PHOTOMETRIC_RGB);
    TIFFSetField(tiff, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    if (channels == 4) {
      const uint16_t extra = EXTRASAMPLE_UNASSALPHA;
      TIFFSetField(tiff, TIFFTAG_EXTRASAMPLES, 1, &extra);
    }
    TIFFSetField(tiff, TIFFTAG_COMPRESSION,
                 options.tiff_deflate ? COMPRESSION_ADOBE_DEFLATE : COMPRESSION_NONE);
    if (options.tiff_deflate && image.depth() != CV_32F) {
      TIFFSetField(tiff, TIFFTAG_PREDICTOR, PREDICTOR_HORIZONTAL);
    }
    TIFFSetField(tiff, TIFFTAG_ROWSPERSTRIP, TIFFDefaultStripSize(tiff, 0));
    // libtiff's predictor differences the row in place: hand it a copy, never the caller's data.
    std::vector<uint8_t> row(image.cols * image.elemSize());
    for (int r = 0; r < image.rows; ++r) {
      std::memcpy(row.data(), image.ptr<uint8_t>(r), row.size());
      if (TIFFWriteScanline(tiff, row.data(), static_cast<uint32_t>(r), 0) < 0) {
        return InternalError(where + ": cannot encode TIFF row " + std::to_string(r) + ": " +
                             context.message);
      }
    }
    if (TIFFWriteDirectory(tiff) != 1) {
      return InternalError(where + ": cannot encode TIFF: " + context.message);
    }
  }
  if (!context.message.empty())
    return InternalError(where + ": cannot encode TIFF: " + context.message);
  return out;
}

}  // namespace

Result<ImageFormat> ImageFormatOfPath(const std::string& path) {
  const std::string ext = internal::AsciiLower(fs::path(path).extension().string());
  if (ext == ".png") return ImageFormat::kPng;
  if (ext == ".tif" || ext == ".tiff") return ImageFormat::kTiff;
  if (ext == ".jpg" || ext == ".jpeg") return ImageFormat::kJpeg;
  return InvalidArgumentError(path + ": unknown image extension '" + ext +
                              "', expected .png, .tif, .tiff, .jpg or .jpeg");
}

Result<ImageFormat> SniffImageFormat(std::string_view bytes, const std::string& where) {
  auto starts = [&](std::string_view prefix) { return bytes.substr(0, prefix.size()) == prefix; };
  if (starts(std::string_view("\x89PNG\r\n\x1a\n", 8))) return ImageFormat::kPng;
  if (starts(std::string_view("\xff\xd8\xff", 3))) return ImageFormat::kJpeg;
  if (starts(std::string_view("II*\0", 4)) || starts(std::string_view("MM\0*", 4)) ||
      starts(std::string_view("II+\0", 4)) || starts(std::string_view("MM\0+", 4))) {
    return ImageFormat::kTiff;
  }
  if (bytes.empty()) return DataLossError(where + ": empty file, expected an image");
  for (std::string_view signature :
       {std::string_view("\x89PNG\r\n\x1a\n", 8), std::string_view("\xff\xd8\xff", 3)}) {
    if (bytes.size() < signature.size() && signature.substr(0, bytes.size()) == bytes) {
      return DataLossError(where + ": truncated image (" + std::to_string(bytes.size()) +
                           " bytes, cut inside the signature)");
    }
  }
  return DataLossError(where + ": not a PNG, TIFF or JPEG file (unknown signature)");
}

Result<cv::Mat> DecodeImage(std::string_view bytes, const std::string& where) {
  ASSIGN_OR_RETURN(const ImageFormat format, SniffImageFormat(bytes, where));
  switch (format) {
    case ImageFormat::kPng:
      return DecodePng(bytes, where);
    case ImageFormat::kTiff:
      return DecodeTiff(bytes, where);
    case ImageFormat::kJpeg:
      return DecodeJpeg(bytes, where);
  }
  return InternalError(where + ": unknown image format");
}

Result<std::string> EncodeImage(const cv::Mat& image, ImageFormat format, const std::string& where,
                                const ImageEncodeOptions& options) {
  if (image.empty()) return InvalidArgumentError(where + ": cannot encode an empty image");
  switch (format) {
    case ImageFormat::kPng:
      return EncodePng(image, where, options);
    case ImageFormat::kTiff:
      return EncodeTiff(image, where, options);
    case ImageFormat::kJpeg:
      return EncodeJpeg(image, where, options);
  }
  return InternalError(where + ": unknown image format");
}

Result<cv::Mat> ReadImage(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return NotFoundError(path + ": no such file");
  ASSIGN_OR_RETURN(const std::string bytes, ReadFileToString(path));
  return DecodeImage(bytes, path);
}

Status WriteImage(const std::string& path, const cv::Mat& image,
                  const ImageEncodeOptions& options) {
  ASSIGN_OR_RETURN(const ImageFormat format, ImageFormatOfPath(path));
  ASSIGN_OR_RETURN(const std::string bytes, EncodeImage(image, format, path, options));
  return WriteFileAtomically(path, bytes);
}

}  // namespace colon3r::data
