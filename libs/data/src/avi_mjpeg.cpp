#include "avi_mjpeg.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <optional>
#include <utility>

#include "colon3r/core/check.hpp"
#include "colon3r/data/image_io.hpp"

namespace colon3r::data::internal {
namespace {

constexpr uint32_t Fourcc(const char (&s)[5]) {
  return static_cast<uint32_t>(static_cast<unsigned char>(s[0])) |
         static_cast<uint32_t>(static_cast<unsigned char>(s[1])) << 8 |
         static_cast<uint32_t>(static_cast<unsigned char>(s[2])) << 16 |
         static_cast<uint32_t>(static_cast<unsigned char>(s[3])) << 24;
}

constexpr uint32_t kRiff = Fourcc("RIFF");
constexpr uint32_t kAviForm = Fourcc("AVI ");
constexpr uint32_t kAvixForm = Fourcc("AVIX");  // OpenDML continuation of a file > 1 GiB
constexpr uint32_t kList = Fourcc("LIST");
constexpr uint32_t kHdrl = Fourcc("hdrl");
constexpr uint32_t kAvih = Fourcc("avih");
constexpr uint32_t kStrl = Fourcc("strl");
constexpr uint32_t kStrh = Fourcc("strh");
constexpr uint32_t kStrf = Fourcc("strf");
constexpr uint32_t kMovi = Fourcc("movi");
constexpr uint32_t kRec = Fourcc("rec ");
constexpr uint32_t kIdx1 = Fourcc("idx1");
constexpr uint32_t kVids = Fourcc("vids");
constexpr uint32_t kMjpg = Fourcc("MJPG");

constexpr uint32_t kAvifHasIndex = 0x10;
constexpr uint32_t kAviifKeyframe = 0x10;

// The written headers: RIFF(12) + LIST hdrl(12) + avih(8 + 56) + LIST strl(12) + strh(8 + 56) +
// strf(8 + 40) + LIST movi(12).
constexpr uint32_t kAvihBytes = 56;
constexpr uint32_t kStrhBytes = 56;
constexpr uint32_t kStrfBytes = 40;
constexpr uint32_t kStrlListBytes = 4 + 8 + kStrhBytes + 8 + kStrfBytes;
constexpr uint32_t kHdrlListBytes = 4 + 8 + kAvihBytes + 8 + kStrlListBytes;
constexpr uint64_t kMoviFourccOffset = 12 + 8 + kHdrlListBytes + 8;
constexpr uint64_t kHeaderBytes = kMoviFourccOffset + 4;

// Headers larger than this are not AVI headers (OpenDML super indices take a few KiB).
constexpr uint64_t kMaxHdrlBytes = 64ull << 20;

uint32_t U32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) | static_cast<uint32_t>(p[1]) << 8 |
         static_cast<uint32_t>(p[2]) << 16 | static_cast<uint32_t>(p[3]) << 24;
}
uint32_t U32(const std::string& s, size_t at) {
  return U32(reinterpret_cast<const unsigned char*>(s.data()) + at);
}
int32_t I32(const std::string& s, size_t at) { return static_cast<int32_t>(U32(s, at)); }

void PutU16(std::string& out, uint16_t v) {
  out.push_back(static_cast<char>(v & 0xFF));
  out.push_back(static_cast<char>(v >> 8));
}
void PutU32(std::string& out, uint32_t v) {
  for (int shift = 0; shift < 32; shift += 8) out.push_back(static_cast<char>((v >> shift) & 0xFF));
}

// 'abcd' when printable, else 0x hex of the little-endian value.
std::string FourccName(uint32_t cc) {
  std::string s = "'";
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((cc >> (8 * i)) & 0xFF);
    if (c < 0x20 || c > 0x7E) {
      char hex[16];
      std::snprintf(hex, sizeof(hex), "0x%08x", cc);
      return hex;
    }
    s.push_back(c);
  }
  return s + "'";
}

uint32_t UpperFourcc(uint32_t cc) {
  uint32_t out = 0;
  for (int i = 0; i < 4; ++i) {
    uint32_t c = (cc >> (8 * i)) & 0xFF;
    if (c >= 'a' && c <= 'z') c -= 'a' - 'A';
    out |= c << (8 * i);
  }
  return out;
}

// Chunk ids of the frames of video stream `stream`: 'NNdc' (compressed), 'NNdb' (uncompressed;
// some writers label JPEGs so).
std::pair<uint32_t, uint32_t> FrameChunkIds(int stream) {
  const uint32_t digits =
      static_cast<uint32_t>('0' + stream / 10 % 10) | static_cast<uint32_t>('0' + stream % 10) << 8;
  return {digits | static_cast<uint32_t>('d') << 16 | static_cast<uint32_t>('c') << 24,
          digits | static_cast<uint32_t>('d') << 16 | static_cast<uint32_t>('b') << 24};
}

std::string Bytes(uint64_t n) { return std::to_string(n) + " bytes"; }

Result<AviFile> OpenForReading(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) return NotFoundError(path + ": no such file");
    return IoError(path + ": cannot open for reading", err);
  }
  return AviFile(fd);
}

// Positioned reads of one file, with its name for the messages.
class Source {
 public:
  Source(int fd, uint64_t size, const std::string& path) : fd_(fd), size_(size), path_(path) {}

  uint64_t size() const { return size_; }
  const std::string& path() const { return path_; }

  // Up to n bytes at `offset` (fewer at the end of the file).
  Result<std::string> ReadUpTo(uint64_t offset, uint64_t n) const {
    std::string out(static_cast<size_t>(n), '\0');
    size_t done = 0;
    while (done < out.size()) {
      const ssize_t got =
          ::pread(fd_, out.data() + done, out.size() - done, static_cast<off_t>(offset + done));
      if (got < 0) {
        if (errno == EINTR) continue;
        return IoError(path_ + ": cannot read " + Bytes(n) + " at byte " + std::to_string(offset),
                       errno);
      }
      if (got == 0) break;
      done += static_cast<size_t>(got);
    }
    out.resize(done);
    return out;
  }

  // Exactly n bytes at `offset`; DataLoss naming `what` when the file ends first.
  Result<std::string> Read(uint64_t offset, uint64_t n, const std::string& what) const {
    ASSIGN_OR_RETURN(std::string out, ReadUpTo(offset, n));
    if (out.size() < n) {
      return DataLossError(path_ + ": " + what + " at byte " + std::to_string(offset) +
                           ": expected " + Bytes(n) + ", the file ends after " + Bytes(out.size()) +
                           " (truncated)");
    }
    return out;
  }

 private:
  int fd_;
  uint64_t size_;
  const std::string& path_;
};

struct Chunk {
  uint32_t id = 0;
  uint32_t size = 0;
  uint64_t offset = 0;  // of the 8-byte header
  uint64_t data() const { return offset + 8; }
  uint64_t end() const { return data() + size; }
  uint64_t padded_end() const { return end() + (size & 1); }
};

std::string Describe(const Chunk& c) {
  return "chunk " + FourccName(c.id) + " at byte " + std::to_string(c.offset);
}

// The part of 'hdrl' the reader needs.
struct VideoHeaders {
  bool found = false;
  int stream = -1;  // index of the first 'vids' stream
  uint32_t handler = 0;
  uint32_t compression = 0;  // strf biCompression; 0 when there is no strf
  bool has_strf = false;
  uint32_t scale = 0;
  uint32_t rate = 0;
  int64_t width = 0;
  int64_t height = 0;
  uint32_t avih_us_per_frame = 0;
  int64_t avih_width = 0;
  int64_t avih_height = 0;

  uint32_t codec() const { return has_strf && compression != 0 ? compression : handler; }
  bool is_mjpeg() const { return UpperFourcc(codec()) == kMjpg; }
};

// Sub-chunks of an in-memory list body `body` (which starts at file offset `base`).
template <typename Visit>
Status ForEachSubChunk(const Source& src, const std::string& body, uint64_t base,
                       const std::string& in_what, Visit visit) {
  size_t pos = 0;
  while (pos + 8 <= body.size()) {
    Chunk c{U32(body, pos), U32(body, pos + 4), base + pos};
    if (pos + 8 + static_cast<uint64_t>(c.size) > body.size()) {
      return DataLossError(src.path() + ": " + Describe(c) + " declares " + Bytes(c.size) +
                           ", only " + Bytes(body.size() - pos - 8) + " remain in " + in_what);
    }
    RETURN_IF_ERROR(visit(c, body.substr(pos + 8, c.size)));
    pos += 8 + c.size + (c.size & 1);
  }
  return OkStatus();
}

Status ParseStrl(const Source& src, const std::string& body, uint64_t base, int stream,
                 VideoHeaders* video) {
  const std::string where = "LIST 'strl' of stream " + std::to_string(stream);
  bool is_video = false;
  return ForEachSubChunk(src, body, base, where, [&](const Chunk& c, const std::string& data) {
    if (c.id == kStrh) {
      if (data.size() < 36) {
        return DataLossError(src.path() + ": " + Describe(c) + " of stream " +
                             std::to_string(stream) + " has " + Bytes(data.size()) +
                             ", expected at least 36 (AVIStreamHeader)");
      }
      is_video = U32(data, 0) == kVids && !video->found;
      if (is_video) {
        video->found = true;
        video->stream = stream;
        video->handler = U32(data, 4);
        video->scale = U32(data, 20);
        video->rate = U32(data, 24);
      }
    } else if (c.id == kStrf && is_video) {
      if (data.size() < 20) {
        return DataLossError(src.path() + ": " + Describe(c) + " of video stream " +
                             std::to_string(stream) + " has " + Bytes(data.size()) +
                             ", expected at least 20 (BITMAPINFOHEADER)");
      }
      video->has_strf = true;
      video->width = I32(data, 4);
      video->height = std::abs(static_cast<int64_t>(I32(data, 8)));  // < 0: top-down
      video->compression = U32(data, 16);
    }
    return OkStatus();  // 'strn', 'strd', 'vprp', OpenDML 'indx'
  });
}

Status ParseHdrl(const Source& src, const Chunk& hdrl, VideoHeaders* video) {
  if (hdrl.size > kMaxHdrlBytes) {
    return DataLossError(src.path() + ": LIST 'hdrl' at byte " + std::to_string(hdrl.offset) +
                         " declares " + Bytes(hdrl.size) + ", expected at most " +
                         Bytes(kMaxHdrlBytes));
  }
  ASSIGN_OR_RETURN(const std::string body, src.Read(hdrl.data() + 4, hdrl.size - 4, "LIST 'hdrl'"));
  int streams = 0;
  RETURN_IF_ERROR(ForEachSubChunk(
      src, body, hdrl.data() + 4, "LIST 'hdrl'", [&](const Chunk& c, const std::string& data) {
        if (c.id == kAvih) {
          if (data.size() < 40) {
            return DataLossError(src.path() + ": " + Describe(c) + " has " + Bytes(data.size()) +
                                 ", expected 56 (MainAVIHeader)");
          }
          video->avih_us_per_frame = U32(data, 0);
          video->avih_width = U32(data, 32);
          video->avih_height = U32(data, 36);
        } else if (c.id == kList && data.size() >= 4 && U32(data, 0) == kStrl) {
          RETURN_IF_ERROR(ParseStrl(src, data.substr(4), c.data() + 4, streams, video));
          ++streams;
        }
        return OkStatus();  // LIST 'odml', JUNK
      }));
  if (!video->found) {
    return DataLossError(src.path() + ": LIST 'hdrl' at byte " + std::to_string(hdrl.offset) +
                         " declares " + std::to_string(streams) +
                         " stream(s), none of type 'vids': expected a video stream");
  }
  return OkStatus();
}

// A LIST 'movi': the frames of the video stream live in it.
struct MoviList {
  uint64_t fourcc_offset = 0;  // of 'movi': idx1 offsets count from here
  uint64_t end = 0;            // end of its data as far as the file holds it
  uint64_t declared_end = 0;   // end of its data as its size says
};

struct Layout {
  VideoHeaders video;
  std::vector<MoviList> movi;
  std::optional<Chunk> idx1;
  uint64_t riff_declared_end = 0;
};

// Walks the top-level chunks of RIFF 'AVI ' (and of following RIFF 'AVIX'). With `headers_only`,
// stops after 'hdrl'.
Result<Layout> ParseLayout(const Source& src, bool headers_only) {
  ASSIGN_OR_RETURN(const std::string head, src.ReadUpTo(0, 12));
  if (head.size() < 4 || U32(head, 0) != kRiff) {
    return DataLossError(
        src.path() + ": not an AVI file: expected 'RIFF' at byte 0, got " +
        (head.size() < 4 ? "a file of " + Bytes(head.size()) : FourccName(U32(head, 0))));
  }
  if (head.size() < 12) {
    return DataLossError(src.path() + ": RIFF header: expected 12 bytes, the file has " +
                         Bytes(head.size()) + " (truncated)");
  }
  if (U32(head, 8) != kAviForm) {
    return DataLossError(src.path() + ": RIFF form is " + FourccName(U32(head, 8)) +
                         ", expected 'AVI '");
  }
  Layout layout;
  layout.riff_declared_end = 8 + static_cast<uint64_t>(U32(head, 4));
  bool have_hdrl = false;
  uint64_t riff_offset = 0;
  uint64_t riff_end = std::min(layout.riff_declared_end, src.size());
  uint64_t pos = 12;
  while (true) {
    while (pos + 8 <= riff_end) {
      const std::string in_what =
          riff_end == src.size() ? "the file" : "RIFF at byte " + std::to_string(riff_offset);
      ASSIGN_OR_RETURN(const std::string h, src.Read(pos, 8, "chunk header"));
      Chunk c{U32(h, 0), U32(h, 4), pos};
      uint32_t list_type = 0;
      if (c.id == kList) {
        if (c.size < 4) {
          return DataLossError(src.path() + ": LIST at byte " + std::to_string(pos) + " declares " +
                               Bytes(c.size) + ", expected at least 4 (its type)");
        }
        ASSIGN_OR_RETURN(const std::string t, src.Read(c.data(), 4, "LIST type"));
        list_type = U32(t, 0);
      }
      if (list_type == kMovi) {
        if (!have_hdrl) {
          return DataLossError(src.path() + ": LIST 'movi' at byte " + std::to_string(pos) +
                               " comes before LIST 'hdrl': expected the headers first");
        }
        // A cut 'movi' is scanned so that the error can name the frame it ends in.
        layout.movi.push_back({c.data(), std::min(c.end(), riff_end), c.end()});
        pos = std::min(c.padded_end(), riff_end);
        continue;
      }
      if (c.end() > riff_end) {
        const std::string name =
            c.id == kList ? "LIST " + FourccName(list_type) + " at byte " + std::to_string(pos)
                          : Describe(c);
        return DataLossError(src.path() + ": " + name + " declares " + Bytes(c.size) + ", only " +
                             Bytes(riff_end - c.data()) + " remain in " + in_what +
                             (riff_end == src.size() ? " (truncated)" : ""));
      }
      if (list_type == kHdrl && !have_hdrl) {
        RETURN_IF_ERROR(ParseHdrl(src, c, &layout.video));
        have_hdrl = true;
        if (headers_only) return layout;
      } else if (c.id == kIdx1 && riff_offset == 0) {
        layout.idx1 = c;
      }
      pos = c.padded_end();  // JUNK, LIST 'INFO', LIST 'odml', OpenDML 'indx', ...
    }
    // OpenDML files continue in RIFF 'AVIX' lists holding more 'movi'.
    pos = riff_end + (riff_end & 1);
    if (riff_end < layout.riff_declared_end || pos + 12 > src.size()) break;
    ASSIGN_OR_RETURN(const std::string next, src.Read(pos, 12, "RIFF header"));
    if (U32(next, 0) != kRiff || U32(next, 8) != kAvixForm) break;  // trailing bytes
    riff_offset = pos;
    riff_end = std::min(pos + 8 + U32(next, 4), src.size());
    pos += 12;
  }
  if (!have_hdrl) {
    return DataLossError(src.path() + ": no LIST 'hdrl' in RIFF 'AVI ': expected the AVI headers");
  }
  if (layout.movi.empty()) {
    return DataLossError(src.path() + ": no LIST 'movi' in RIFF 'AVI ': expected the frames");
  }
  return layout;
}

Status CheckMjpeg(const Source& src, const VideoHeaders& video) {
  if (video.is_mjpeg()) return OkStatus();
  return FailedPreconditionError(
      src.path() + ": video stream " + std::to_string(video.stream) + " is " +
      FourccName(video.codec()) + " (strh handler " + FourccName(video.handler) +
      (video.has_strf ? ", strf biCompression " + FourccName(video.compression) : "") +
      "), expected Motion-JPEG 'MJPG', the only codec read without OpenCV videoio");
}

// Frame chunks of `stream` in [begin, end) of a 'movi' (or 'rec ' inside it), in file order.
Status ScanMovi(const Source& src, uint64_t begin, uint64_t end, const std::string& in_what,
                std::pair<uint32_t, uint32_t> ids, int depth, std::vector<AviFrameChunk>* frames) {
  uint64_t pos = begin;
  while (pos + 8 <= end) {
    ASSIGN_OR_RETURN(const std::string h, src.Read(pos, 8, "chunk header in " + in_what));
    const Chunk c{U32(h, 0), U32(h, 4), pos};
    const bool is_frame = c.id == ids.first || c.id == ids.second;
    if (c.end() > end) {
      const std::string name =
          is_frame ? "frame " + std::to_string(frames->size()) + " (" + Describe(c) + ")"
                   : Describe(c);
      return DataLossError(src.path() + ": " + name + " declares " + Bytes(c.size) + ", only " +
                           Bytes(end - c.data()) + " remain in " + in_what +
                           (end == src.size() ? " (truncated file)" : ""));
    }
    if (is_frame) {
      if (c.size == 0 && !frames->empty()) {
        frames->push_back(frames->back());  // an empty chunk repeats the previous frame
      } else {
        frames->push_back({c.offset, c.size, c.id});
      }
    } else if (c.id == kList && c.size >= 4 && depth < 4) {
      ASSIGN_OR_RETURN(const std::string t, src.Read(c.data(), 4, "LIST type"));
      if (U32(t, 0) == kRec) {
        RETURN_IF_ERROR(ScanMovi(src, c.data() + 4, c.end(),
                                 "LIST 'rec ' at byte " + std::to_string(c.offset), ids, depth + 1,
                                 frames));
      }
    }
    pos = c.padded_end();  // audio '01wb', OpenDML 'ix00', JUNK
  }
  return OkStatus();
}

// Whether `ckid` of `size` bytes starts at `offset` inside [.., end).
bool ChunkAt(const Source& src, uint64_t offset, uint64_t end, uint32_t ckid, uint32_t size) {
  if (offset + 8 + static_cast<uint64_t>(size) > end) return false;
  const auto h = src.ReadUpTo(offset, 8);
  return h.ok() && h->size() == 8 && U32(*h, 0) == ckid && U32(*h, 4) == size;
}

// Frames from 'idx1'; nullopt when it indexes no frame of the stream or does not match the
// chunks (the caller then scans 'movi').
Result<std::optional<std::vector<AviFrameChunk>>> FramesFromIdx1(
    const Source& src, const Chunk& idx1, const MoviList& movi, std::pair<uint32_t, uint32_t> ids) {
  ASSIGN_OR_RETURN(const std::string body, src.Read(idx1.data(), idx1.size, "chunk 'idx1'"));
  struct Entry {
    uint32_t ckid, offset, size;
  };
  std::vector<Entry> entries;
  for (size_t at = 0; at + 16 <= body.size(); at += 16) {
    const uint32_t ckid = U32(body, at);
    if (ckid == ids.first || ckid == ids.second) {
      entries.push_back({ckid, U32(body, at + 8), U32(body, at + 12)});
    }
  }
  if (entries.empty()) return std::optional<std::vector<AviFrameChunk>>();
  // Offsets are relative to the 'movi' fourcc by the specification; a few writers store absolute
  // file offsets. The first entry tells which.
  const uint64_t movi_end = movi.end;
  std::optional<uint64_t> base;
  for (const uint64_t candidate : {movi.fourcc_offset, uint64_t{0}}) {
    const Entry& e = entries.front();
    if (ChunkAt(src, candidate + e.offset, movi_end, e.ckid, e.size)) {
      base = candidate;
      break;
    }
  }
  if (!base) return std::optional<std::vector<AviFrameChunk>>();
  std::vector<AviFrameChunk> frames;
  frames.reserve(entries.size());
  for (const Entry& e : entries) {
    const uint64_t offset = *base + e.offset;
    if (offset < movi.fourcc_offset + 4 || offset + 8 + static_cast<uint64_t>(e.size) > movi_end) {
      return std::optional<std::vector<AviFrameChunk>>();
    }
    if (e.size == 0 && !frames.empty()) {
      frames.push_back(frames.back());
    } else {
      frames.push_back({offset, e.size, e.ckid});
    }
  }
  const AviFrameChunk& last = frames.back();
  if (!ChunkAt(src, last.offset, movi_end, last.ckid, last.size)) {
    return std::optional<std::vector<AviFrameChunk>>();
  }
  return std::optional<std::vector<AviFrameChunk>>(std::move(frames));
}

Result<uint64_t> FileSize(int fd, const std::string& path) {
  struct stat st {};
  if (::fstat(fd, &st) != 0) return IoError(path + ": cannot stat", errno);
  if (!S_ISREG(st.st_mode)) return DataLossError(path + ": not a regular file");
  return static_cast<uint64_t>(st.st_size);
}

Status WriteAll(int fd, const char* data, size_t n, const std::string& what) {
  while (n > 0) {
    const ssize_t put = ::write(fd, data, n);
    if (put < 0) {
      if (errno == EINTR) continue;
      return IoError(what + ": write failed", errno);
    }
    data += put;
    n -= static_cast<size_t>(put);
  }
  return OkStatus();
}

}  // namespace

AviFile& AviFile::operator=(AviFile&& other) noexcept {
  if (this != &other) {
    Close();
    fd_ = other.Release();
  }
  return *this;
}

int AviFile::Close() {
  if (fd_ < 0) return 0;
  const int rc = ::close(fd_);
  fd_ = -1;
  return rc;
}

// ---------------------------------------------------------------------------------------------
// Writer

Result<MjpegAviWriter> MjpegAviWriter::Create(const std::string& path, int width, int height,
                                              double fps, int jpeg_quality,
                                              uint64_t max_file_bytes) {
  if (width < 1 || width > 32767 || height < 1 || height > 32767) {
    return InvalidArgumentError(path + ": frame width " + std::to_string(width) + ", height " +
                                std::to_string(height) + ", expected 1..32767 pixels each");
  }
  if (!std::isfinite(fps) || !(fps > 0) || fps > 1e6 || std::llround(fps * 1000) < 1) {
    return InvalidArgumentError(path + ": fps = " + std::to_string(fps) +
                                ", expected 0.0005 <= fps <= 1e6");
  }
  if (jpeg_quality < 1 || jpeg_quality > 100) {
    return InvalidArgumentError(path + ": jpeg_quality = " + std::to_string(jpeg_quality) +
                                ", expected 1..100");
  }
  if (max_file_bytes > kAviMaxFileBytes || max_file_bytes < kHeaderBytes + 8) {
    return InvalidArgumentError(path + ": max_file_bytes = " + std::to_string(max_file_bytes) +
                                ", expected " + std::to_string(kHeaderBytes + 8) + ".." +
                                std::to_string(kAviMaxFileBytes));
  }
  MjpegAviWriter writer;
  writer.path_ = path;
  writer.width_ = width;
  writer.height_ = height;
  writer.fps_ = fps;
  writer.jpeg_quality_ = jpeg_quality;
  writer.max_file_bytes_ = max_file_bytes;
  uint64_t rate = static_cast<uint64_t>(std::llround(fps * 1000));
  uint64_t scale = 1000;
  const uint64_t g = std::gcd(rate, scale);
  writer.rate_ = static_cast<uint32_t>(rate / g);
  writer.scale_ = static_cast<uint32_t>(scale / g);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) return IoError(path + ": cannot create", errno);
  writer.file_ = AviFile(fd);
  RETURN_IF_ERROR(writer.Append(writer.Headers(0, 4), path + " headers"));
  return writer;
}

std::string MjpegAviWriter::Headers(uint32_t riff_size, uint32_t movi_size) const {
  const uint32_t frames = static_cast<uint32_t>(index_.size());
  const uint32_t w = static_cast<uint32_t>(width_), h = static_cast<uint32_t>(height_);
  const double bytes_per_s = std::ceil(static_cast<double>(max_chunk_bytes_) * fps_);
  const uint32_t max_bytes_per_s =
      bytes_per_s >= 4294967295.0 ? 0xFFFFFFFFu : static_cast<uint32_t>(bytes_per_s);
  const uint32_t suggested_buffer = max_chunk_bytes_ + 8;
  std::string out;
  out.reserve(kHeaderBytes);
  PutU32(out, kRiff);
  PutU32(out, riff_size);
  PutU32(out, kAviForm);
  PutU32(out, kList);
  PutU32(out, kHdrlListBytes);
  PutU32(out, kHdrl);
  // MainAVIHeader
  PutU32(out, kAvih);
  PutU32(out, kAvihBytes);
  PutU32(out, static_cast<uint32_t>(std::min(4294967295.0, std::round(1e6 / fps_))));
  PutU32(out, max_bytes_per_s);
  PutU32(out, 0);  // dwPaddingGranularity
  PutU32(out, kAvifHasIndex);
  PutU32(out, frames);  // dwTotalFrames
  PutU32(out, 0);       // dwInitialFrames
  PutU32(out, 1);       // dwStreams
  PutU32(out, suggested_buffer);
  PutU32(out, w);
  PutU32(out, h);
  for (int i = 0; i < 4; ++i) PutU32(out, 0);  // dwReserved
  // AVIStreamHeader
  PutU32(out, kList);
  PutU32(out, kStrlListBytes);
  PutU32(out, kStrl);
  PutU32(out, kStrh);
  PutU32(out, kStrhBytes);
  PutU32(out, kVids);
  PutU32(out, kMjpg);  // fccHandler
  PutU32(out, 0);      // dwFlags
  PutU16(out, 0);      // wPriority
  PutU16(out, 0);      // wLanguage
  PutU32(out, 0);      // dwInitialFrames
  PutU32(out, scale_);
  PutU32(out, rate_);
  PutU32(out, 0);       // dwStart
  PutU32(out, frames);  // dwLength
  PutU32(out, suggested_buffer);
  PutU32(out, 0xFFFFFFFFu);  // dwQuality: default
  PutU32(out, 0);            // dwSampleSize: varies per frame
  PutU16(out, 0);            // rcFrame left, top, right, bottom
  PutU16(out, 0);
  PutU16(out, static_cast<uint16_t>(w));
  PutU16(out, static_cast<uint16_t>(h));
  // BITMAPINFOHEADER
  PutU32(out, kStrf);
  PutU32(out, kStrfBytes);
  PutU32(out, kStrfBytes);  // biSize
  PutU32(out, w);
  PutU32(out, h);
  PutU16(out, 1);   // biPlanes
  PutU16(out, 24);  // biBitCount
  PutU32(out, kMjpg);
  PutU32(out, w * h * 3);                      // biSizeImage
  for (int i = 0; i < 4; ++i) PutU32(out, 0);  // pixels per metre, colours used / important
  PutU32(out, kList);
  PutU32(out, movi_size);
  PutU32(out, kMovi);
  COLON3R_CHECK(out.size() == kHeaderBytes) << "AVI headers of " << out.size() << " bytes";
  return out;
}

Status MjpegAviWriter::Append(const std::string& bytes, const std::string& what) {
  const Status status = WriteAll(file_.fd(), bytes.data(), bytes.size(), what);
  if (!status.ok()) {
    failed_ = true;
    return status;
  }
  offset_ += bytes.size();
  return OkStatus();
}

Status MjpegAviWriter::Write(const cv::Mat& bgr) {
  const std::string where = path_ + " frame " + std::to_string(index_.size());
  if (finished_ || failed_) {
    return FailedPreconditionError(where + ": the writer is " +
                                   (finished_ ? "finished" : "broken by an earlier error"));
  }
  if (bgr.type() != CV_8UC3 || bgr.cols != width_ || bgr.rows != height_) {
    return InvalidArgumentError(where + ": got a " + std::to_string(bgr.cols) + "x" +
                                std::to_string(bgr.rows) + " " + cv::typeToString(bgr.type()) +
                                " image, expected " + std::to_string(width_) + "x" +
                                std::to_string(height_) + " CV_8UC3 (BGR)");
  }
  ImageEncodeOptions options;
  options.jpeg_quality = jpeg_quality_;
  ASSIGN_OR_RETURN(const std::string jpeg, EncodeImage(bgr, ImageFormat::kJpeg, where, options));
  const uint64_t padded = 8 + jpeg.size() + (jpeg.size() & 1);
  const uint64_t projected = offset_ + padded + 8 + 16 * (index_.size() + 1);  // with idx1
  if (projected > max_file_bytes_) {
    return OutOfRangeError(where + ": the AVI would grow to " + Bytes(projected) +
                           ", more than its limit of " + Bytes(max_file_bytes_) +
                           " (AVI 1.0 files hold at most 4 GiB); write fewer or smaller frames");
  }
  std::string chunk;
  chunk.reserve(static_cast<size_t>(padded));
  PutU32(chunk, FrameChunkIds(0).first);
  PutU32(chunk, static_cast<uint32_t>(jpeg.size()));
  chunk += jpeg;
  if (jpeg.size() & 1) chunk.push_back('\0');
  const uint64_t chunk_offset = offset_;
  RETURN_IF_ERROR(Append(chunk, where));
  index_.push_back({static_cast<uint32_t>(chunk_offset - kMoviFourccOffset),
                    static_cast<uint32_t>(jpeg.size())});
  max_chunk_bytes_ = std::max(max_chunk_bytes_, static_cast<uint32_t>(jpeg.size()));
  return OkStatus();
}

Status MjpegAviWriter::Finish() {
  if (finished_ || failed_) {
    return FailedPreconditionError(path_ + ": Finish on a writer that is " +
                                   (finished_ ? "finished" : "broken by an earlier error"));
  }
  const uint64_t movi_end = offset_;
  std::string idx1;
  idx1.reserve(8 + 16 * index_.size());
  PutU32(idx1, kIdx1);
  PutU32(idx1, static_cast<uint32_t>(16 * index_.size()));
  for (const IndexEntry& e : index_) {
    PutU32(idx1, FrameChunkIds(0).first);
    PutU32(idx1, kAviifKeyframe);
    PutU32(idx1, e.offset);
    PutU32(idx1, e.size);
  }
  RETURN_IF_ERROR(Append(idx1, path_ + " idx1"));
  const std::string headers = Headers(static_cast<uint32_t>(offset_ - 8),
                                      static_cast<uint32_t>(movi_end - kMoviFourccOffset));
  size_t done = 0;
  while (done < headers.size()) {
    const ssize_t put = ::pwrite(file_.fd(), headers.data() + done, headers.size() - done,
                                 static_cast<off_t>(done));
    if (put < 0) {
      if (errno == EINTR) continue;
      failed_ = true;
      return IoError(path_ + ": cannot rewrite the AVI headers", errno);
    }
    done += static_cast<size_t>(put);
  }
  if (::fsync(file_.fd()) != 0) {
    failed_ = true;
    return IoError(path_ + ": fsync failed", errno);
  }
  if (file_.Close() != 0) {
    failed_ = true;
    return IoError(path_ + ": close failed", errno);
  }
  finished_ = true;
  return OkStatus();
}

// ---------------------------------------------------------------------------------------------
// Reader

Result<MjpegAviReader> MjpegAviReader::Open(const std::string& path) {
  MjpegAviReader reader;
  reader.path_ = path;
  ASSIGN_OR_RETURN(reader.file_, OpenForReading(path));
  ASSIGN_OR_RETURN(const uint64_t size, FileSize(reader.file_.fd(), path));
  const Source src(reader.file_.fd(), size, reader.path_);
  ASSIGN_OR_RETURN(const Layout layout, ParseLayout(src, /*headers_only=*/false));
  const VideoHeaders& video = layout.video;
  RETURN_IF_ERROR(CheckMjpeg(src, video));
  const int64_t width = video.width > 0 ? video.width : video.avih_width;
  const int64_t height = video.height > 0 ? video.height : video.avih_height;
  if (width <= 0 || height <= 0 || width > 65535 || height > 65535) {
    return DataLossError(path + ": frame size " + std::to_string(width) + "x" +
                         std::to_string(height) +
                         " in the headers (strf, avih), expected 1..65535 pixels each");
  }
  reader.width_ = static_cast<int>(width);
  reader.height_ = static_cast<int>(height);
  if (video.rate > 0 && video.scale > 0) {
    reader.fps_ = static_cast<double>(video.rate) / video.scale;
  } else if (video.avih_us_per_frame > 0) {
    reader.fps_ = 1e6 / video.avih_us_per_frame;
  }
  const auto ids = FrameChunkIds(video.stream);
  const bool truncated = layout.movi.back().declared_end > layout.movi.back().end;
  if (layout.idx1 && layout.movi.size() == 1 && !truncated) {
    ASSIGN_OR_RETURN(auto frames, FramesFromIdx1(src, *layout.idx1, layout.movi[0], ids));
    if (frames) {
      reader.frames_ = std::move(*frames);
      reader.index_source_ = IndexSource::kIdx1;
      return reader;
    }
  }
  reader.index_source_ = IndexSource::kMoviScan;
  for (const MoviList& movi : layout.movi) {
    RETURN_IF_ERROR(ScanMovi(src, movi.fourcc_offset + 4, movi.end,
                             "LIST 'movi' at byte " + std::to_string(movi.fourcc_offset - 8), ids,
                             0, &reader.frames_));
    if (movi.declared_end > movi.end) {
      return DataLossError(
          path + ": LIST 'movi' at byte " + std::to_string(movi.fourcc_offset - 8) + " declares " +
          Bytes(movi.declared_end - movi.fourcc_offset) + ", the file ends " +
          Bytes(movi.declared_end - movi.end) + " short of it, after frame " +
          std::to_string(static_cast<int64_t>(reader.frames_.size()) - 1) + " (truncated)");
    }
  }
  if (layout.riff_declared_end > size) {
    return DataLossError(path + ": RIFF 'AVI ' declares " + Bytes(layout.riff_declared_end - 8) +
                         ", the file ends " + Bytes(layout.riff_declared_end - size) +
                         " short of it (truncated)");
  }
  return reader;
}

Result<std::string> MjpegAviReader::ReadFrameBytes(int64_t k) const {
  if (k < 0 || k >= frame_count()) {
    return OutOfRangeError(path_ + ": frame " + std::to_string(k) + " outside [0, " +
                           std::to_string(frame_count()) + ")");
  }
  const AviFrameChunk& f = frames_[static_cast<size_t>(k)];
  const std::string where = path_ + ": frame " + std::to_string(k) + " (chunk " +
                            FourccName(f.ckid) + " at byte " + std::to_string(f.offset) + ")";
  if (f.size == 0) return DataLossError(where + ": empty, expected a JPEG");
  Source src(file_.fd(), 0, path_);
  ASSIGN_OR_RETURN(std::string chunk, src.ReadUpTo(f.offset, 8 + static_cast<uint64_t>(f.size)));
  if (chunk.size() < 8 + static_cast<uint64_t>(f.size)) {
    return DataLossError(where + ": expected " + Bytes(8 + static_cast<uint64_t>(f.size)) +
                         ", the file ends after " + Bytes(chunk.size()) + " (truncated)");
  }
  if (U32(chunk, 0) != f.ckid || U32(chunk, 4) != f.size) {
    return DataLossError(where + ": the file holds " + FourccName(U32(chunk, 0)) + " of " +
                         Bytes(U32(chunk, 4)) + " there, expected " + FourccName(f.ckid) + " of " +
                         Bytes(f.size) + " as indexed");
  }
  return chunk.substr(8);
}

Result<cv::Mat> MjpegAviReader::ReadFrame(int64_t k) const {
  ASSIGN_OR_RETURN(const std::string jpeg, ReadFrameBytes(k));
  const AviFrameChunk& f = frames_[static_cast<size_t>(k)];
  const std::string where = path_ + " frame " + std::to_string(k) + " (chunk " +
                            FourccName(f.ckid) + " at byte " + std::to_string(f.offset) + ")";
  const auto* b = reinterpret_cast<const unsigned char*>(jpeg.data());
  if (jpeg.size() < 4 || b[0] != 0xFF || b[1] != 0xD8) {
    char got[32];
    std::snprintf(got, sizeof(got), "%02X %02X", jpeg.size() > 0 ? b[0] : 0,
                  jpeg.size() > 1 ? b[1] : 0);
    return DataLossError(where + ": expected a JPEG (starts with FF D8), got " + got);
  }
  ASSIGN_OR_RETURN(cv::Mat image, DecodeImage(jpeg, where));
  if (image.type() == CV_8UC1) {
    cv::Mat bgr;
    cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
    image = bgr;
  } else if (image.type() != CV_8UC3) {
    return DataLossError(where + ": decoded to " + cv::typeToString(image.type()) +
                         ", expected 8-bit grey or colour");
  }
  if (image.cols != width_ || image.rows != height_) {
    return DataLossError(where + ": decoded to " + std::to_string(image.cols) + "x" +
                         std::to_string(image.rows) + ", the AVI headers say " +
                         std::to_string(width_) + "x" + std::to_string(height_));
  }
  return image;
}

bool LooksLikeMjpegAvi(const std::string& path) {
  auto file = OpenForReading(path);
  if (!file.ok()) return false;
  const auto size = FileSize(file->fd(), path);
  if (!size.ok()) return false;
  const Source src(file->fd(), *size, path);
  const auto layout = ParseLayout(src, /*headers_only=*/true);
  return layout.ok() && layout->video.is_mjpeg();
}

bool StartsWithRiff(const std::string& path) {
  auto file = OpenForReading(path);
  if (!file.ok()) return false;
  const Source src(file->fd(), 0, path);
  const auto head = src.ReadUpTo(0, 4);
  return head.ok() && head->size() == 4 && U32(*head, 0) == kRiff;
}

}  // namespace colon3r::data::internal
