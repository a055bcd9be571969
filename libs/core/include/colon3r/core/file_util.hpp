// Files that survive a kill: writes go to a temporary file beside the target, are fsync'ed and
// renamed over it, so a reader sees either the old or the new content, never a torn one.
#pragma once

#include <functional>
#include <string>
#include <string_view>

#include "colon3r/core/status.hpp"

namespace colon3r {

// A sink for WriteFileAtomically's callback; each Write is appended to the temporary file.
class FileWriter {
 public:
  explicit FileWriter(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  Status Write(const void* data, size_t size);
  Status Write(std::string_view bytes) { return Write(bytes.data(), bytes.size()); }
  // Bytes written so far.
  size_t offset() const { return offset_; }

 private:
  int fd_;
  std::string path_;
  size_t offset_ = 0;
};

// Creates or replaces `path` atomically with what `produce` writes. On any error (from the
// callback or the OS) the temporary file is removed and `path` is left untouched.
Status WriteFileAtomically(const std::string& path,
                           const std::function<Status(FileWriter&)>& produce);
Status WriteFileAtomically(const std::string& path, std::string_view content);

// Files Colon3R writes hold patient frames, predictions and maps, so by default only their owner
// may read them: sets the process's file-creation mask from COLON3R_UMASK (octal, e.g. "027" or
// "022"; unset: "077", files 0600 and directories 0700). InvalidArgument naming the variable for
// text that is not an octal mask. The CLI and every service call it first thing in main; the
// writers create files with mode 0666 and directories with 0777, so the mask decides.
Status ApplyFileCreationMask();

// Reads a whole file.
Result<std::string> ReadFileToString(const std::string& path);

// Deletes `path` and everything below it (symbolic links are removed, not followed); OK when it
// does not exist; IoError naming the entry that cannot be removed. Use it instead of
// std::filesystem::remove_all: the libtorch.so of LibTorch 2.x wheels exports its own
// std::filesystem::remove_all, which the dynamic linker binds first and which crashes.
Status RemoveTree(const std::string& path);

}  // namespace colon3r
