// The MPI Comm with 2 and 3 ranks: this binary relaunches its own DISABLED_ worker tests under
// mpirun (gtest lists them but never runs them outside mpirun) and checks every rank passed.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "dist/mpi_launch.h"
#include "m2c/base/error.h"
#include "m2c/dist/comm.h"

namespace m2c::dist {
namespace {

using testing::run_mpi;
using testing::self_exe;

int count_of(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

void run_workers(int ranks) {
  const auto r = run_mpi(ranks, {self_exe(), "--gtest_also_run_disabled_tests",
                                 "--gtest_filter=CommWorker.DISABLED_*", "--gtest_color=no"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(count_of(r.output, "[  PASSED  ] 2 tests."), ranks) << r.output;
  EXPECT_EQ(count_of(r.output, "[  FAILED  ]"), 0) << r.output;
}

TEST(CommMpi, TwoRanksPassTheWorkerTests) { run_workers(2); }
TEST(CommMpi, ThreeRanksPassTheWorkerTests) { run_workers(3); }

// ---- run by each rank under mpirun ----

TEST(CommWorker, DISABLED_Collectives) {
  Comm& w = world();
  ASSERT_EQ(w.backend(), "mpi");
  const int n = w.size(), r = w.rank();
  ASSERT_EQ(n, launcher_world_size());
  ASSERT_GE(n, 2);
  // Exactly representable sums: sum_r (r + 1) i + 0.25 = i n (n + 1) / 2 + n / 4.
  std::vector<float> f(1000);
  std::vector<double> d(3'000'001);
  for (size_t i = 0; i < f.size(); ++i) f[i] = static_cast<float>((r + 1) * static_cast<int>(i)) + 0.25f;
  for (size_t i = 0; i < d.size(); ++i) d[i] = static_cast<double>(r + 1) * static_cast<double>(i) - 0.5;
  w.allreduce_sum(f);
  w.allreduce_sum(d);
  const double tri = n * (n + 1) / 2.0;
  for (size_t i = 0; i < f.size(); ++i) ASSERT_EQ(f[i], static_cast<float>(tri * i + 0.25 * n)) << i;
  for (size_t i = 0; i < d.size(); ++i) ASSERT_EQ(d[i], tri * static_cast<double>(i) - 0.5 * n) << i;
  // Inexact sums are the same bits on every rank (compared to rank 0's by broadcast).
  std::vector<float> g(257);
  for (size_t i = 0; i < g.size(); ++i) g[i] = 0.1f * static_cast<float>(r + 1) / static_cast<float>(i + 3);
  w.allreduce_sum(g);
  std::vector<float> g0 = g;
  w.broadcast(std::as_writable_bytes(std::span<float>(g0)), 0);
  EXPECT_EQ(std::memcmp(g.data(), g0.data(), g.size() * sizeof(float)), 0);
  // Broadcast from the last rank; strings.
  std::vector<int32_t> b = {r, r, r};
  w.broadcast(std::as_writable_bytes(std::span<int32_t>(b)), n - 1);
  EXPECT_EQ(b, (std::vector<int32_t>{n - 1, n - 1, n - 1}));
  std::string s = r == 0 ? std::string("from rank zero") : std::string("x");
  broadcast_string(w, s, 0);
  EXPECT_EQ(s, "from rank zero");
  EXPECT_THROW(w.broadcast({}, n), Error);
  w.barrier();
}

TEST(CommWorker, DISABLED_ShardsOfABatchAreDisjointAcrossRanks) {
  Comm& w = world();
  // Each rank marks its shard of a 7-item batch; the sum marks every item exactly once.
  std::vector<double> mark(7, 0.0);
  const Range s = shard_range(7, w.rank(), w.size());
  for (int64_t i = s.begin; i < s.end; ++i) mark[static_cast<size_t>(i)] += 1.0;
  w.allreduce_sum(mark);
  for (double m : mark) EXPECT_EQ(m, 1.0);
}

}  // namespace
}  // namespace m2c::dist
