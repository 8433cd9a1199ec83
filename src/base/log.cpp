// Log lines and the progress bar. The bar is drawn with '\r' on a TTY; elsewhere plain lines.
#include "m2c/base/log.h"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <mutex>

namespace m2c {

namespace {
std::atomic<int> g_level{static_cast<int>(LogLevel::kInfo)};
std::mutex g_mu;
// Progress bars alive: while more than one is (stages training side by side), none redraws its
// line in place, or the bars would overwrite each other; each prints plain lines instead.
std::atomic<int> g_live_bars{0};
bool g_line_open = false;  // guarded by g_mu: a bar's line drawn in place, without its newline
}  // namespace

void set_log_level(LogLevel level) { g_level = static_cast<int>(level); }
LogLevel log_level() { return static_cast<LogLevel>(g_level.load()); }

void log_line(LogLevel level, const std::string& msg) {
  if (static_cast<int>(level) < g_level.load()) return;
  static const char* kTags[] = {"debug", "info", "warn", "error", ""};
  std::lock_guard<std::mutex> lock(g_mu);
  if (g_line_open) std::fprintf(stderr, "\n");  // below a bar's line, not on it
  g_line_open = false;
  std::fprintf(stderr, "[%s] %s\n", kTags[static_cast<int>(level)], msg.c_str());
  std::fflush(stderr);
}

std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  if (s < 60) {
    std::snprintf(buf, sizeof buf, "%.1fs", s);
  } else if (s < 3600) {
    std::snprintf(buf, sizeof buf, "%dm%02ds", int(s) / 60, int(s) % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%dh%02dm", int(s) / 3600, (int(s) % 3600) / 60);
  }
  return buf;
}

Progress::Progress(std::string label, int64_t total, double plain_interval_s)
    : label_(std::move(label)), total_(total), plain_interval_s_(plain_interval_s),
      tty_(isatty(STDERR_FILENO) == 1), start_(std::chrono::steady_clock::now()), last_draw_(start_) {
  ++g_live_bars;
}

Progress::~Progress() {
  --g_live_bars;
  std::lock_guard<std::mutex> lock(g_mu);
  if (!finished_ && g_line_open && log_level() <= LogLevel::kInfo) {
    std::fprintf(stderr, "\n");
    g_line_open = false;
  }
}

bool Progress::in_place() const { return tty_ && g_live_bars.load() == 1; }

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(int64_t done, const std::string& status) {
  done_ = done;
  status_ = status;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  if (since < (in_place() ? 0.2 : plain_interval_s_)) return;
  last_draw_ = now;
  draw(false);
}

void Progress::finish(const std::string& status) {
  if (!status.empty()) status_ = status;
  done_ = total_;
  finished_ = true;
  draw(true);
}

void Progress::draw(bool final_line) {
  if (log_level() > LogLevel::kInfo) return;
  const double el = elapsed_s();
  const double frac = total_ > 0 ? std::min(1.0, double(done_) / double(total_)) : 1.0;
  const double eta = frac > 0 ? el * (1 - frac) / frac : NAN;
  std::lock_guard<std::mutex> lock(g_mu);
  if (in_place()) {
    const int width = 24;
    const int fill = int(frac * width + 0.5);
    std::string bar(fill, '#');
    bar.append(width - fill, '.');
    std::fprintf(stderr, "\r%s [%s] %lld/%lld %s<%s %s\x1b[K", label_.c_str(), bar.c_str(),
                 (long long)done_, (long long)total_, format_duration(el).c_str(),
                 final_line ? "0s" : format_duration(eta).c_str(), status_.c_str());
    if (final_line) std::fprintf(stderr, "\n");
    g_line_open = !final_line;
  } else {
    if (g_line_open) std::fprintf(stderr, "\n");  // end the other bar's line first
    g_line_open = false;
    std::fprintf(stderr, "[%s] %lld/%lld (%.0f%%) elapsed %s eta %s %s\n", label_.c_str(),
                 (long long)done_, (long long)total_, 100 * frac, format_duration(el).c_str(),
                 final_line ? "0s" : format_duration(eta).c_str(), status_.c_str());
  }
  std::fflush(stderr);
}

}  // namespace m2c
