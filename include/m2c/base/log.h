// Logging and progress for long work (DESIGN §3): a bar with ETA on a terminal, plain lines
// (at most one every few seconds) otherwise. Everything goes to stderr; stdout is for results.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include "m2c/base/error.h"

namespace m2c {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarn = 2, kError = 3, kQuiet = 4 };
void set_log_level(LogLevel level);
LogLevel log_level();
void log_line(LogLevel level, const std::string& msg);

template <class... A>
void log_info(const A&... a) { if (log_level() <= LogLevel::kInfo) log_line(LogLevel::kInfo, str_cat(a...)); }
template <class... A>
void log_warn(const A&... a) { if (log_level() <= LogLevel::kWarn) log_line(LogLevel::kWarn, str_cat(a...)); }
template <class... A>
void log_debug(const A&... a) { if (log_level() <= LogLevel::kDebug) log_line(LogLevel::kDebug, str_cat(a...)); }

// A progress display for `total` units of work named `label`. update() is cheap to call often:
// it redraws at most every 0.2 s on a terminal (its line in place, while no other bar is alive)
// and otherwise prints a plain line every `plain_interval_s` (two stages training side by side
// each print their lines).
class Progress {
 public:
  Progress(std::string label, int64_t total, double plain_interval_s = 5.0);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Sets the number of finished units and an optional status text ("loss 0.123").
  void update(int64_t done, const std::string& status = {});
  // Final line (always printed unless the log level is quiet).
  void finish(const std::string& status = {});
  double elapsed_s() const;

 private:
  void draw(bool final_line);
  bool in_place() const;  // redraw one line with '\r': on a TTY while no other bar is alive
  std::string label_;
  int64_t total_, done_ = 0;
  std::string status_;
  double plain_interval_s_;
  bool tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

// "1h02m", "3m05s", "12.3s".
std::string format_duration(double seconds);

}  // namespace m2c
