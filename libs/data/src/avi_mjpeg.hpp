// Motion-JPEG in an AVI 1.0 RIFF container, read and written without OpenCV's videoio: the
// "video.avi" of the Colon3R video layout (video.hpp). Frames are JPEGs encoded and decoded by
// image_io.hpp, in OpenCV's BGR channel order.
//
// Written layout (little-endian, every chunk padded to an even size):
//
//   RIFF 'AVI '
//     LIST 'hdrl'
//       'avih'  MainAVIHeader, 56 bytes, AVIF_HASINDEX
//       LIST 'strl'
//         'strh'  AVIStreamHeader, 56 bytes: 'vids' 'MJPG', dwRate / dwScale = fps
//         'strf'  BITMAPINFOHEADER, 40 bytes: biCompression 'MJPG', biBitCount 24
//     LIST 'movi'
//       '00dc'  one JPEG per frame
//     'idx1'  one AVIIF_KEYFRAME entry per frame, offsets relative to the 'movi' fourcc
//
// The reader also takes files of other writers (OpenCV's MJPG writer, FFmpeg, capture cards):
// JUNK chunks, LIST 'rec ' groups, OpenDML 'indx' / 'odml' / 'ix##' chunks (ignored), RIFF 'AVIX'
// extensions, other streams (audio '01wb', ignored), 'NNdc' and 'NNdb' chunks of the video stream
// NN, and files without (or with an inconsistent) 'idx1', which it indexes by scanning 'movi'.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r::data::internal {

// AVI 1.0 keeps sizes and offsets in 32 bits: a file is at most 4 GiB - 1 bytes.
inline constexpr uint64_t kAviMaxFileBytes = 0xFFFFFFFFull;

// An open file descriptor, closed by the destructor; movable.
class AviFile {
 public:
  AviFile() = default;
  explicit AviFile(int fd) : fd_(fd) {}
  AviFile(AviFile&& other) noexcept : fd_(other.Release()) {}
  AviFile& operator=(AviFile&& other) noexcept;
  AviFile(const AviFile&) = delete;
  AviFile& operator=(const AviFile&) = delete;
  ~AviFile() { Close(); }

  int fd() const { return fd_; }
  int Release() {
    const int fd = fd_;
    fd_ = -1;
    return fd;
  }
  // close(2)'s result; 0 when nothing was open.
  int Close();

 private:
  int fd_ = -1;
};

// Where one frame lies in the file.
struct AviFrameChunk {
  uint64_t offset = 0;  // absolute byte offset of the chunk header
  uint32_t size = 0;    // chunk data size (the JPEG), without the padding byte
  uint32_t ckid = 0;    // chunk fourcc, little-endian ('00dc', '00db')
};

// Writes an MJPG AVI frame by frame. Not thread-safe. The file is complete only after Finish();
// a writer destroyed before that leaves a file without index and with placeholder sizes (callers
// write to a temporary name and rename after Finish, see WriteVideo).
class MjpegAviWriter {
 public:
  // Creates (truncates) `path` for frames of width x height pixels (1..32767 each: AVI's frame
  // rectangle is 16-bit signed) at `fps` frames per second (0.0005 <= fps <= 1e6, stored as
  // dwRate / dwScale = round(fps * 1000) / 1000, reduced), JPEG quality 1..100. A file that would
  // exceed `max_file_bytes` (at most kAviMaxFileBytes; smaller values are for tests) is refused
  // by Write. InvalidArgument naming the parameter, IoError naming `path`.
  static Result<MjpegAviWriter> Create(const std::string& path, int width, int height, double fps,
                                       int jpeg_quality = 95,
                                       uint64_t max_file_bytes = kAviMaxFileBytes);

  // Encodes and appends one frame: CV_8UC3 BGR of the size given to Create. InvalidArgument
  // naming the path and frame index for another type or size, OutOfRange when the file would
  // exceed the size limit (nothing is written then), IoError when the OS refuses the write,
  // FailedPrecondition after Finish or after an IoError (the file is then unusable).
  Status Write(const cv::Mat& bgr);

  // Appends 'idx1', rewrites the headers with the final RIFF / 'movi' sizes and the frame counts
  // of 'avih' and 'strh', fsyncs and closes. FailedPrecondition when called twice.
  Status Finish();

  int64_t frame_count() const { return static_cast<int64_t>(index_.size()); }
  const std::string& path() const { return path_; }

 private:
  struct IndexEntry {
    uint32_t offset = 0;  // of the chunk header, relative to the 'movi' fourcc
    uint32_t size = 0;    // of the JPEG, without the padding byte
  };

  MjpegAviWriter() = default;
  // The headers through the 'movi' fourcc with the counts and sizes known so far.
  std::string Headers(uint32_t riff_size, uint32_t movi_size) const;
  Status Append(const std::string& bytes, const std::string& what);

  AviFile file_;
  std::string path_;
  int width_ = 0;
  int height_ = 0;
  double fps_ = 0;
  int jpeg_quality_ = 95;
  uint64_t max_file_bytes_ = kAviMaxFileBytes;
  uint64_t offset_ = 0;  // bytes written so far
  uint32_t rate_ = 0;    // dwRate / dwScale = frames per second
  uint32_t scale_ = 1;
  uint32_t max_chunk_bytes_ = 0;
  bool finished_ = false;
  bool failed_ = false;  // a write failed: the file is unusable
  std::vector<IndexEntry> index_;
};

// Random access to the frames of an MJPG AVI. Open reads the headers and the index ('idx1', or a
// scan of the chunk headers in 'movi'); ReadFrame reads and decodes one frame, so a range read
// never decodes the frames it skips. ReadFrame is const and thread-safe (pread(2)).
class MjpegAviReader {
 public:
  // Where the frame index came from.
  enum class IndexSource { kIdx1, kMoviScan };

  // DataLoss naming `path` and the offending chunk (its fourcc and byte offset) for a file that
  // is not RIFF 'AVI ', has no video stream, or whose chunks run past their parent or the end of
  // the file (truncated; the message names the frame a cut 'movi' ends in). FailedPrecondition
  // when the video stream is not Motion-JPEG (e.g. 'H264', 'XVID'). NotFound / IoError when the
  // file cannot be opened or read.
  static Result<MjpegAviReader> Open(const std::string& path);

  const std::string& path() const { return path_; }
  // Frame size from the stream format (BITMAPINFOHEADER), else the main header; pixels.
  int width() const { return width_; }
  int height() const { return height_; }
  // dwRate / dwScale of the video stream header, else 1e6 / avih.dwMicroSecPerFrame; 0 unknown.
  double fps() const { return fps_; }
  int64_t frame_count() const { return static_cast<int64_t>(frames_.size()); }
  IndexSource index_source() const { return index_source_; }

  // The JPEG bytes of frame k (0-based); OutOfRange outside [0, frame_count()), DataLoss naming
  // the frame and chunk when the chunk on disk does not match the index.
  Result<std::string> ReadFrameBytes(int64_t k) const;

  // Frame k decoded to CV_8UC3 BGR (grey JPEGs expanded). DataLoss naming the file, frame and
  // chunk for data that is not a JPEG, fails to decode, or differs in size from the header.
  Result<cv::Mat> ReadFrame(int64_t k) const;

 private:
  MjpegAviReader() = default;

  AviFile file_;
  std::string path_;
  int width_ = 0;
  int height_ = 0;
  double fps_ = 0;
  IndexSource index_source_ = IndexSource::kIdx1;
  std::vector<AviFrameChunk> frames_;
};

// True when `path` is a RIFF 'AVI ' file whose headers declare a Motion-JPEG video stream (reads
// the headers only; a corrupt 'movi' still counts). Decides between the native reader and videoio.
bool LooksLikeMjpegAvi(const std::string& path);

// True when `path` starts with the four bytes "RIFF".
bool StartsWithRiff(const std::string& path);

}  // namespace colon3r::data::internal
