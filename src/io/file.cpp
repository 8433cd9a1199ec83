// File helpers: read_file, atomic_write (temp file + fsync + rename), make_dirs, and the removal
// of the temp files of killed writers.
#include "m2c/io/file.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>

#include "m2c/base/error.h"
#include "m2c/base/log.h"

namespace m2c::io {

std::vector<uint8_t> read_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    throw Error(str_cat("cannot open '", path, "': ", std::strerror(errno)),
                "check that the path exists and is readable");
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    M2C_FAIL("'", path, "' is not a regular file");
  }
  std::vector<uint8_t> out(static_cast<size_t>(st.st_size));
  size_t off = 0;
  while (off < out.size()) {
    const ssize_t r = ::read(fd, out.data() + off, out.size() - off);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      const int e = errno;
      ::close(fd);
      M2C_FAIL("read error on '", path,
               "': ", r == 0 ? "file shrank while reading" : std::strerror(e));
    }
    off += static_cast<size_t>(r);
  }
  ::close(fd);
  return out;
}

std::string read_text_file(const std::string& path) {
  auto b = read_file(path);
  return std::string(b.begin(), b.end());
}

bool file_exists(const std::string& path) {
  std::error_code ec;
  return std::filesystem::is_regular_file(path, ec);
}

void make_dirs(const std::string& path) {
  if (path.empty()) return;
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) throw Error(str_cat("cannot create directory '", path, "': ", ec.message()));
}

void atomic_write(const std::string& path, std::span<const uint8_t> bytes) {
  const std::string tmp = str_cat(path, ".tmp.", ::getpid());
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    throw Error(str_cat("cannot write '", path, "': ", std::strerror(errno)),
                "check that the directory exists and is writable");
  }
  size_t off = 0;
  while (off < bytes.size()) {
    ssize_t n = ::write(fd, bytes.data() + off, bytes.size() - off);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw Error(str_cat("write to '", path, "' failed: ", std::strerror(e)));
    }
    off += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw Error(str_cat("write to '", path, "' failed: ", std::strerror(e)));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw Error(str_cat("cannot rename '", tmp, "' to '", path, "': ", std::strerror(e)));
  }
}

void replace_symlink(const std::string& target, const std::string& at) {
  namespace fs = std::filesystem;
  const fs::path t = fs::absolute(target);
  std::error_code ec;
  if (fs::is_symlink(at, ec) && fs::read_symlink(at, ec) == t && !ec) return;
  static std::mutex mu;  // the temp name is per process: one link made at a time in it
  const std::lock_guard<std::mutex> lock(mu);
  const std::string tmp = str_cat(at, ".tmp.", ::getpid());
  fs::remove(tmp, ec);
  fs::create_symlink(t, tmp, ec);
  if (ec) throw Error(str_cat("cannot create the link '", tmp, "' to '", t.string(), "': ", ec.message()));
  if (::rename(tmp.c_str(), at.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw Error(str_cat("cannot rename '", tmp, "' to '", at, "': ", std::strerror(e)),
                "is '" + at + "' a directory?");
  }
}

FileLock::FileLock(const std::string& path, const std::string& what) {
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(str_cat("cannot open the lock file '", path, "': ", std::strerror(errno)));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    char buf[32] = {};
    const ssize_t n = ::pread(fd_, buf, sizeof buf - 1, 0);
    ::close(fd_);
    fd_ = -1;
    if (e != EWOULDBLOCK) throw Error(str_cat("cannot lock '", path, "': ", std::strerror(e)));
    const std::string pid = n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string("?");
    throw Error(str_cat(what, " is in use by process ", pid.substr(0, pid.find_first_of("\n ")), " (lock '", path, "')"),
                "wait until that process ends, or use another folder");
  }
  const std::string pid = str_cat(::getpid(), "\n");
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size()))
    log_warn("cannot write the pid into the lock file '", path, "'");
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

StaleTemps remove_stale_temps(const std::string& dir) {
  StaleTemps out;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return out;
  const pid_t self = ::getpid();
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const size_t at = name.rfind(".tmp.");
    if (at == std::string::npos || at == 0 || !e.is_regular_file(ec)) continue;
    const std::string digits = name.substr(at + 5);
    if (digits.empty() || digits.size() > 9 ||
        digits.find_first_not_of("0123456789") != std::string::npos)
      continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    if (pid <= 0) continue;  // kill(0 or -1, ...) would address process groups
    const bool gone = pid == self || (::kill(pid, 0) != 0 && errno == ESRCH);
    if (!gone) {
      out.live.emplace_back(e.path().string(), pid);
      continue;
    }
    std::error_code size_ec;
    const auto size = e.file_size(size_ec);
    if (std::filesystem::remove(e.path(), ec)) {
      ++out.removed;
      if (!size_ec) out.bytes += static_cast<int64_t>(size);
    }
  }
  return out;
}

void atomic_write_text(const std::string& path, const std::string& text) {
  atomic_write(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()),
                                              text.size()));
}

}  // namespace m2c::io
