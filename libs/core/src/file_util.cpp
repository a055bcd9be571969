#include "colon3r/core/file_util.hpp"

#include <fcntl.h>
#include <ftw.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

namespace colon3r {
namespace {

std::string DirectoryOf(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

}  // namespace

Status FileWriter::Write(const void* data, size_t size) {
  const char* bytes = static_cast<const char*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd_, bytes, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      return IoError(path_ + ": write failed at byte " + std::to_string(offset_), errno);
    }
    bytes += n;
    size -= static_cast<size_t>(n);
    offset_ += static_cast<size_t>(n);
  }
  return OkStatus();
}

Status WriteFileAtomically(const std::string& path,
                           const std::function<Status(FileWriter&)>& produce) {
  const std::string temp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return IoError(temp + ": cannot create", errno);
  FileWriter writer(fd, path);
  Status status = produce(writer);
  if (status.ok() && ::fsync(fd) != 0) status = IoError(path + ": fsync failed", errno);
  if (::close(fd) != 0 && status.ok()) status = IoError(path + ": close failed", errno);
  if (status.ok() && ::rename(temp.c_str(), path.c_str()) != 0) {
    status = IoError(path + ": cannot rename " + temp + " over it", errno);
  }
  if (!status.ok()) {
    ::unlink(temp.c_str());
    return status;
  }
  // Make the rename itself durable.
  const int dir = ::open(DirectoryOf(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
  return OkStatus();
}

Status WriteFileAtomically(const std::string& path, std::string_view content) {
  return WriteFileAtomically(path, [content](FileWriter& w) { return w.Write(content); });
}

Result<std::string> ReadFileToString(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(path + ": cannot open");
  std::ostringstream out;
  out << in.rdbuf();
  if (in.bad()) return IoError(path + ": read failed");
  return out.str();
}

namespace {
int RemoveEntry(const char* path, const struct stat* /*st*/, int /*flag*/, struct FTW* /*ftw*/) {
  return std::remove(path) == 0 ? 0 : errno;
}
}  // namespace

Status RemoveTree(const std::string& path) {
  struct stat st;
  if (::lstat(path.c_str(), &st) != 0) {
    if (errno == ENOENT) return OkStatus();
    return IoError("cannot stat '" + path + "': " + std::strerror(errno));
  }
  const int rc = ::nftw(path.c_str(), RemoveEntry, 16, FTW_DEPTH | FTW_PHYS);
  if (rc != 0) {
    return IoError("cannot remove '" + path + "': " + std::strerror(rc > 0 ? rc : errno));
  }
  return OkStatus();
}

}  // namespace colon3r
