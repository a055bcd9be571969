#include "colon3r/core/file_util.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <ftw.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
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

// Removes `path`.tmp.<pid> files of writers that no longer run (killed mid-write), on file
// systems without O_TMPFILE.
void RemoveStaleTemporaries(const std::string& path) {
  const std::string dir = DirectoryOf(path);
  const size_t slash = path.find_last_of('/');
  const std::string prefix =
      (slash == std::string::npos ? path : path.substr(slash + 1)) + ".tmp.";
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) return;
  while (const dirent* e = ::readdir(d)) {
    const std::string name = e->d_name;
    if (name.compare(0, prefix.size(), prefix) != 0) continue;
    char* end = nullptr;
    const long pid = std::strtol(name.c_str() + prefix.size(), &end, 10);
    if (end == name.c_str() + prefix.size() || *end != '\0' || pid <= 0) continue;
    if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) {
      ::unlink((dir + "/" + name).c_str());
    }
  }
  ::closedir(d);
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
  // An unnamed file in the target's folder (O_TMPFILE), given the temporary name only once it is
  // complete: a writer killed while writing leaves nothing behind (the kernel frees the unnamed
  // file), only one killed in the microseconds between link and rename leaves `temp`. Folders
  // whose file system has no O_TMPFILE get a named temporary file from the start.
  bool unnamed = true;
  int fd = ::open(DirectoryOf(path).c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0666);
  if (fd < 0) {
    unnamed = false;
    RemoveStaleTemporaries(path);
    fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  }
  if (fd < 0) return IoError(temp + ": cannot create", errno);
  FileWriter writer(fd, path);
  Status status = produce(writer);
  if (status.ok() && ::fsync(fd) != 0) status = IoError(path + ": fsync failed", errno);
  if (status.ok() && unnamed) {
    const std::string self = "/proc/self/fd/" + std::to_string(fd);
    ::unlink(temp.c_str());  // a leftover of a writer of this pid killed before its rename
    if (::linkat(AT_FDCWD, self.c_str(), AT_FDCWD, temp.c_str(), AT_SYMLINK_FOLLOW) != 0) {
      status = IoError(path + ": cannot name the written file " + temp, errno);
    }
  }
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

Status ApplyFileCreationMask() {
  const char* text = std::getenv("COLON3R_UMASK");
  unsigned long mask = 077;
  if (text != nullptr && *text != '\0') {
    char* end = nullptr;
    mask = std::strtoul(text, &end, 8);
    if (*end != '\0' || mask > 0777) {
      return InvalidArgumentError(std::string("COLON3R_UMASK = \"") + text +
                                  "\": expected an octal file-creation mask such as 077 or 022");
    }
  }
  ::umask(static_cast<mode_t>(mask));
  return OkStatus();
}

}  // namespace colon3r
