// OpenMP thread-count control; a serial fallback when built without OpenMP.
#include "m2c/base/parallel.h"

#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <mutex>
#include <sstream>
#include <utility>
#include <vector>

#ifdef M2C_HAVE_OPENMP
#include <omp.h>
#endif

namespace m2c {

namespace {

// Set on each thread of run_pair's region whose share is more than one thread: it may start a
// team of its own (one level down) although it is inside a parallel region.
thread_local bool t_pair_team_root = false;

std::optional<std::string> read_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) return std::nullopt;
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

int affinity_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof set, &set) != 0) return 1;
  return std::max(1, CPU_COUNT(&set));
}

// The tightest CPU quota of this process's cgroup and its ancestors (v2), or of its v1 cpu
// controller's cgroup.
std::optional<double> cgroup_quota() {
  const auto self = read_file("/proc/self/cgroup");
  if (!self) return std::nullopt;
  std::optional<double> best;
  auto take = [&](std::optional<double> q) {
    if (q && (!best || *q < *best)) best = q;
  };
  std::istringstream lines(*self);
  for (std::string line; std::getline(lines, line);) {
    // "hierarchy-id:controllers:path"
    const size_t a = line.find(':'), b = a == std::string::npos ? a : line.find(':', a + 1);
    if (b == std::string::npos) continue;
    const std::string ctrl = line.substr(a + 1, b - a - 1), path = line.substr(b + 1);
    if (line.compare(0, a, "0") == 0 && ctrl.empty()) {  // v2: walk up to the root
      for (std::string p = path;; p = p.substr(0, p.find_last_of('/'))) {
        if (const auto t = read_file("/sys/fs/cgroup" + p + "/cpu.max"))
          take(detail::parse_cpu_max(*t));
        if (p.empty() || p == "/") break;
      }
      continue;
    }
    std::istringstream cs(ctrl);
    bool cpu = false;
    for (std::string c; std::getline(cs, c, ',');) cpu = cpu || c == "cpu";
    if (!cpu) continue;
    for (const char* mount : {"/sys/fs/cgroup/cpu", "/sys/fs/cgroup/cpu,cpuacct"}) {
      const std::string dir = std::string(mount) + (path == "/" ? "" : path);
      const auto q = read_file(dir + "/cpu.cfs_quota_us"),
                 per = read_file(dir + "/cpu.cfs_period_us");
      if (q && per) {
        take(detail::parse_cfs_quota(*q, *per));
        break;
      }
    }
  }
  return best;
}

}  // namespace

std::optional<double> detail::parse_cpu_max(const std::string& text) {
  std::istringstream in(text);
  std::string quota;
  double period = 0;
  if (!(in >> quota >> period) || quota == "max" || period <= 0) return std::nullopt;
  char* end = nullptr;
  const double q = std::strtod(quota.c_str(), &end);
  if (end == quota.c_str() || q <= 0) return std::nullopt;
  return q / period;
}

std::optional<double> detail::parse_cfs_quota(const std::string& quota_us,
                                              const std::string& period_us) {
  char* end = nullptr;
  const double q = std::strtod(quota_us.c_str(), &end);
  if (end == quota_us.c_str() || q <= 0) return std::nullopt;  // -1: no limit
  const double p = std::strtod(period_us.c_str(), &end);
  if (end == period_us.c_str() || p <= 0) return std::nullopt;
  return q / p;
}

CpuBudget cpu_budget() {
  CpuBudget b;
  b.affinity = affinity_cpus();
  b.quota = cgroup_quota();
  b.threads = b.affinity;
  if (b.quota) b.threads = std::min(b.threads, std::max(1, static_cast<int>(std::floor(*b.quota))));
  return b;
}

void bound_openmp_spin(char** argv) {
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  const char* spin = std::getenv("GOMP_SPINCOUNT");
  if ((policy && *policy) || (spin && *spin) || !argv || !argv[0]) return;
  if (setenv("GOMP_SPINCOUNT", kSpinCount, 1) != 0) return;
  execv("/proc/self/exe", argv);
  unsetenv("GOMP_SPINCOUNT");  // exec failed: run as is
}

void use_cpu_budget() {
  const char* env = std::getenv("OMP_NUM_THREADS");
  if (env && *env) return;
  set_num_threads(cpu_budget().threads);
}

int num_threads() {
#ifdef M2C_HAVE_OPENMP
  return omp_get_max_threads();
#else
  return 1;
#endif
}

void set_num_threads(int n) {
#ifdef M2C_HAVE_OPENMP
  if (n > 0) omp_set_num_threads(n);
#else
  (void)n;
#endif
}

bool in_parallel_region() {
#ifdef M2C_HAVE_OPENMP
  if (t_pair_team_root && omp_get_active_level() == 1) return false;
  return omp_in_parallel() != 0;
#else
  return false;
#endif
}

namespace {
std::mutex g_request_mu;
std::vector<std::pair<std::thread::id, int>> g_requests;  // guarded by g_request_mu
std::atomic<bool> g_any_request{false};
}  // namespace

void request_threads(std::thread::id id, int n) {
  std::lock_guard<std::mutex> lock(g_request_mu);
  auto it = std::find_if(g_requests.begin(), g_requests.end(), [&](const auto& r) { return r.first == id; });
  if (it != g_requests.end()) it->second = n;
  else g_requests.emplace_back(id, n);
  g_any_request.store(true, std::memory_order_release);
}

void apply_thread_request() {
  if (!g_any_request.load(std::memory_order_acquire)) return;
  int n = 0;
  {
    std::lock_guard<std::mutex> lock(g_request_mu);
    const std::thread::id me = std::this_thread::get_id();
    auto it = std::find_if(g_requests.begin(), g_requests.end(), [&](const auto& r) { return r.first == me; });
    if (it == g_requests.end()) return;
    n = it->second;
    g_requests.erase(it);
    g_any_request.store(!g_requests.empty(), std::memory_order_release);
  }
  set_num_threads(n);
}

void run_pair(const std::function<void()>& a, const std::function<void()>& b) {
#ifdef M2C_HAVE_OPENMP
  const int nt = num_threads();
  if (nt < 2 || in_parallel_region()) {
    a();
    b();
    return;
  }
  const int share[2] = {nt / 2, nt - nt / 2};
  const int levels = omp_get_max_active_levels();
  const bool nested = share[1] > 1 && levels < 2;
  if (nested) omp_set_max_active_levels(2);
  std::exception_ptr err[2];
  const std::function<void()>* work[2] = {&a, &b};
  auto run = [&](int i) {
    try {
      (*work[i])();
    } catch (...) {
      err[i] = std::current_exception();
    }
  };
#pragma omp parallel num_threads(2)
  {
    const int i = omp_get_thread_num();
    if (omp_get_num_threads() < 2) {  // the runtime gave one thread: it does both
      run(0);
      run(1);
    } else {
      omp_set_num_threads(share[i]);  // this thread's nested regions (its own ICV)
      t_pair_team_root = share[i] > 1;
      run(i);
      t_pair_team_root = false;
    }
  }
  if (nested) omp_set_max_active_levels(levels);
  for (const auto& e : err)
    if (e) std::rethrow_exception(e);
#else
  a();
  b();
#endif
}

}  // namespace m2c
