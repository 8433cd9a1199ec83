// Thread control. One owner of the threads (STYLE C14): m2c's OpenMP loops; Eigen is built with
// EIGEN_DONT_PARALLELIZE and GEMMs split their work through parallel_for over disjoint outputs.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <thread>

namespace m2c {

int num_threads();            // threads OpenMP loops will use
void set_num_threads(int n);  // n <= 0: leave the OpenMP default (OMP_NUM_THREADS or cores)
bool in_parallel_region();

// Hands a thread count to another thread: request_threads(id, n) from any thread; the thread
// `id` takes it (set_num_threads(n)) at its next apply_thread_request(), which the training loop
// calls before every step. For work that runs beside another and takes over its cores when that
// one ends (m2c demo: SM-GPT beside pose VQ-VAE stage 2). Thread counts never change results.
void request_threads(std::thread::id id, int n);
void apply_thread_request();

// Runs two independent pieces of work side by side on two threads of one OpenMP region, the
// first on num_threads() / 2 threads of its own and the second on the rest (a nested team when
// that is more than one; the ops inside a share of one run serially). With fewer than 2 threads,
// or inside a parallel region, a() then b() on this thread. Meant for work whose ops scale badly
// on their own (small tensors): two such streams keep both cores busy. Thread-local state (grad
// mode, precision) is the caller's to carry into the lambdas. An exception thrown by either is
// rethrown here after both have finished (a's first).
void run_pair(const std::function<void()>& a, const std::function<void()>& b);

// The CPUs this process may run on: the CPUs of its affinity mask (sched_getaffinity), capped by
// its cgroup's CPU quota (cgroup v2 cpu.max of its cgroup and every ancestor, or v1
// cpu.cfs_quota_us / cpu.cfs_period_us), rounded down, at least 1.
struct CpuBudget {
  int affinity = 1;             // CPUs in the affinity mask
  std::optional<double> quota;  // the cgroup's limit in CPUs, if it has one
  int threads = 1;              // min(affinity, floor(quota)), >= 1
};
CpuBudget cpu_budget();
// Sets the default thread count to cpu_budget().threads unless OMP_NUM_THREADS is set (a
// --threads option or a config's threads set later still wins). Called by the executables' main.
void use_cpu_budget();

// OpenMP's idle threads spin for a few milliseconds (libgomp's default) before they sleep; on a
// shared machine they then hold the cores that the threads with the work need. When neither
// OMP_WAIT_POLICY nor GOMP_SPINCOUNT is set, this re-executes the program (same argv, pid and
// fds) with GOMP_SPINCOUNT=kSpinCount, a spin of about 30 us (32 ns per pause here), since
// libgomp reads them only at start-up. Call first thing in main; returns if exec fails or
// there is nothing to do.
inline constexpr const char* kSpinCount = "1000";
void bound_openmp_spin(char** argv);

namespace detail {
// cgroup v2 cpu.max ("max 100000" or "<quota> <period>"): the limit in CPUs, none for "max".
std::optional<double> parse_cpu_max(const std::string& text);
// cgroup v1: cpu.cfs_quota_us (-1: none) over cpu.cfs_period_us.
std::optional<double> parse_cfs_quota(const std::string& quota_us, const std::string& period_us);
}  // namespace detail

}  // namespace m2c

// Use before a `for` whose iterations write disjoint outputs.
#ifdef M2C_HAVE_OPENMP
#define M2C_PRAGMA(x) _Pragma(#x)
#define M2C_PARALLEL_FOR M2C_PRAGMA(omp parallel for schedule(static))
#define M2C_PARALLEL_FOR_IF(cond) M2C_PRAGMA(omp parallel for schedule(static) if (cond))
#define M2C_PARALLEL_FOR_DYNAMIC M2C_PRAGMA(omp parallel for schedule(dynamic, 1))
#else
#define M2C_PARALLEL_FOR
#define M2C_PARALLEL_FOR_IF(cond)
#define M2C_PARALLEL_FOR_DYNAMIC
#endif
