// Whole-file reads and crash-safe writes. atomic_write() writes to "<path>.tmp.<pid>", fsyncs and
// renames over <path>, so a killed process never leaves a torn file at <path> (only its temp
// file, which remove_stale_temps() collects).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace m2c::io {

// Throws m2c::Error("cannot open '<path>': <strerror>") with a HINT.
std::vector<uint8_t> read_file(const std::string& path);
std::string read_text_file(const std::string& path);
void atomic_write(const std::string& path, std::span<const uint8_t> bytes);
void atomic_write_text(const std::string& path, const std::string& text);
bool file_exists(const std::string& path);
// Creates the directory and its parents; a no-op when it exists.
void make_dirs(const std::string& path);
// Makes `at` a symbolic link to the absolute path of `target`, atomically: a new link made at
// "<at>.tmp.<pid>" is renamed over `at`, so a reader (another process listing or opening `at`)
// finds the old entry or the new link, never no file, and two processes linking the same `at`
// at once both succeed. A no-op when `at` already is that link.
void replace_symlink(const std::string& target, const std::string& at);

// An exclusive advisory lock (flock) on `path` (created if missing, never removed), held until
// destruction or the process's end, a crash included; the holder's pid is written into the file.
// Taken while another process (or another FileLock of this one) holds it: throws m2c::Error
// "<what> is in use by process <pid>" with a HINT.
class FileLock {
 public:
  FileLock(const std::string& path, const std::string& what);
  ~FileLock();
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_ = -1;
};

// Removes the atomic_write temp files "<name>.tmp.<pid>" directly in `dir` whose writer is gone:
// no process has that pid (kill(pid, 0) fails with ESRCH), or it is this process (a pid reused
// from an earlier one; this process has no write in progress when it calls this). Temp files
// of a running process are left and listed. A missing dir is no error.
struct StaleTemps {
  int64_t removed = 0, bytes = 0;  // files removed and their total size
  std::vector<std::pair<std::string, int64_t>> live;  // (path, pid) of the ones left
};
StaleTemps remove_stale_temps(const std::string& dir);

}  // namespace m2c::io
