// Tests of the base layer: error formatting, the RNG's determinism and state round trip.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <thread>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"

namespace m2c {

TEST(Error, CheckThrowsWithMessageAndLocation) {
  try {
    M2C_CHECK(1 + 1 == 3, "shape mismatch: ", 2, " vs ", 3);
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("shape mismatch: 2 vs 3"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("base_test.cpp:"), std::string::npos);
  }
  EXPECT_NO_THROW(M2C_CHECK(true, "never"));
}

TEST(Rng, DeterministicPerSeedAndDistinctAcrossSeeds) {
  Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    EXPECT_NE(x, c.next_u64());
  }
}

TEST(Rng, StateRoundTripResumesTheStream) {
  Rng a(7);
  for (int i = 0; i < 11; ++i) a.normal();  // leaves a cached normal
  const Rng::State st = a.state();
  std::vector<double> want;
  for (int i = 0; i < 20; ++i) want.push_back(a.normal() + a.uniform());
  Rng b(0);
  b.set_state(st);
  for (int i = 0; i < 20; ++i) EXPECT_EQ(b.normal() + b.uniform(), want[i]);
}

TEST(Rng, MomentsOfUniformAndNormal) {
  Rng r(1);
  const int n = 200000;
  double su = 0, sn = 0, sn2 = 0;
  for (int i = 0; i < n; ++i) {
    const float u = r.uniform();
    ASSERT_GE(u, 0.0f);
    ASSERT_LT(u, 1.0f);
    su += u;
    const double z = r.normal();
    sn += z;
    sn2 += z * z;
  }
  EXPECT_NEAR(su / n, 0.5, 0.005);
  EXPECT_NEAR(sn / n, 0.0, 0.01);
  EXPECT_NEAR(sn2 / n, 1.0, 0.01);
}

TEST(Rng, RandintIsInRangeAndCoversIt) {
  Rng r(3);
  std::vector<int> hist(7, 0);
  for (int i = 0; i < 7000; ++i) {
    const uint64_t k = r.randint(7);
    ASSERT_LT(k, 7u);
    ++hist[k];
  }
  for (int h : hist) EXPECT_GT(h, 800);
  EXPECT_THROW(r.randint(0), Error);
}

TEST(Rng, CounterUniformIsAFunctionOfKeyAndIndex) {
  EXPECT_EQ(counter_uniform(5, 100), counter_uniform(5, 100));
  EXPECT_NE(counter_uniform(5, 100), counter_uniform(5, 101));
  EXPECT_NE(counter_uniform(6, 100), counter_uniform(5, 100));
  double s = 0;
  for (int i = 0; i < 100000; ++i) s += counter_uniform(9, i);
  EXPECT_NEAR(s / 100000, 0.5, 0.005);
}

TEST(Log, FormatDuration) {
  EXPECT_EQ(format_duration(12.34), "12.3s");
  EXPECT_EQ(format_duration(185), "3m05s");
  EXPECT_EQ(format_duration(3720), "1h02m");
  EXPECT_EQ(format_duration(NAN), "?");
}

}  // namespace m2c

namespace m2c {
namespace {

TEST(CpuBudget, ParsesCgroupQuotas) {
  EXPECT_FALSE(detail::parse_cpu_max("max 100000\n"));
  EXPECT_DOUBLE_EQ(*detail::parse_cpu_max("150000 100000\n"), 1.5);
  EXPECT_DOUBLE_EQ(*detail::parse_cpu_max("50000 100000"), 0.5);
  EXPECT_FALSE(detail::parse_cpu_max(""));
  EXPECT_FALSE(detail::parse_cpu_max("garbage"));
  EXPECT_FALSE(detail::parse_cfs_quota("-1\n", "100000\n"));
  EXPECT_DOUBLE_EQ(*detail::parse_cfs_quota("200000\n", "100000\n"), 2.0);
  EXPECT_FALSE(detail::parse_cfs_quota("300000", "0"));
}

// The budget never exceeds the affinity mask nor the quota, and is at least 1.
TEST(CpuBudget, IsWithinAffinityAndQuota) {
  const CpuBudget b = cpu_budget();
  EXPECT_GE(b.affinity, 1);
  EXPECT_GE(b.threads, 1);
  EXPECT_LE(b.threads, b.affinity);
  if (b.quota) {
    EXPECT_LE(b.threads, std::max(1.0, std::floor(*b.quota)));
  }
}

}  // namespace
}  // namespace m2c

namespace m2c {

// Progress on a terminal (a pty as stderr, without output processing): one bar redraws its line
// in place ('\r'); while two are alive (stages side by side) each prints plain lines, the
// in-place line of the first ended before them, so neither bar overwrites the other.
TEST(Progress, TwoBarsOnATerminalPrintPlainLines) {
  const int master = posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  ASSERT_EQ(grantpt(master), 0);
  ASSERT_EQ(unlockpt(master), 0);
  const int slave = open(ptsname(master), O_RDWR | O_NOCTTY);
  ASSERT_GE(slave, 0);
  termios t;
  ASSERT_EQ(tcgetattr(slave, &t), 0);
  t.c_oflag &= ~static_cast<tcflag_t>(OPOST);  // no "\n" -> "\r\n"
  ASSERT_EQ(tcsetattr(slave, TCSANOW, &t), 0);
  std::fflush(stderr);
  const int saved = dup(STDERR_FILENO);
  ASSERT_EQ(dup2(slave, STDERR_FILENO), STDERR_FILENO);
  auto drain = [&] {
    std::fflush(stderr);
    std::string out;
    char buf[4096];
    fcntl(master, F_SETFL, O_NONBLOCK);
    for (ssize_t n; (n = read(master, buf, sizeof buf)) > 0;) out.append(buf, static_cast<size_t>(n));
    return out;
  };
  std::string alone, both;
  {
    Progress a("alone", 10, 0.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    a.update(3, "x");
    alone = drain();
    Progress b("second", 10, 0.0);
    a.update(4, "y");
    b.update(1, "z");
    b.finish();
    a.finish();
    both = drain();
  }
  dup2(saved, STDERR_FILENO);
  close(saved);
  close(slave);
  close(master);
  EXPECT_NE(alone.find("\ralone ["), std::string::npos) << alone;
  EXPECT_EQ(both.find('\r'), std::string::npos) << both;
  EXPECT_EQ(both.rfind("\n[alone] 4/10", 0), 0u) << both;  // the in-place line ended first
  EXPECT_NE(both.find("[second] 1/10 (10%)"), std::string::npos) << both;
  EXPECT_NE(both.find("[alone] 10/10 (100%)"), std::string::npos) << both;
}

// request_threads: the named thread takes the count at its next apply_thread_request, once; no
// other thread does, and a thread with no request keeps its count.
TEST(RequestThreads, TheNamedThreadTakesItAtItsNextApply) {
  int seen[4] = {0, 0, 0, 0};
  std::thread worker([&] {
    set_num_threads(1);
    apply_thread_request();  // nothing for this thread yet
    seen[0] = num_threads();
    request_threads(std::this_thread::get_id(), 3);
    seen[1] = num_threads();  // not before the apply
    apply_thread_request();
    seen[2] = num_threads();
    set_num_threads(1);
    apply_thread_request();  // taken once
    seen[3] = num_threads();
  });
  worker.join();
  EXPECT_EQ(seen[0], 1);
  EXPECT_EQ(seen[1], 1);
  EXPECT_EQ(seen[2], 3);
  EXPECT_EQ(seen[3], 1);
  const int before = num_threads();
  std::thread other([] {});
  const std::thread::id gone = other.get_id();
  other.join();
  request_threads(gone, before + 1);  // for another thread: this one keeps its count
  apply_thread_request();
  EXPECT_EQ(num_threads(), before);
}

// run_pair: both pieces run, on two threads when there are two (each with a share of one, so
// its own loops see one thread and no parallel region), one after the other inside a parallel
// region or with one thread; the caller's thread count is unchanged; a's exception wins.
TEST(RunPair, RunsBothSideBySideAndRethrows) {
  const int before = num_threads();
  for (int nt : {1, 2}) {
    set_num_threads(nt);
    int ran[2] = {0, 0}, seen_threads[2] = {0, 0};
    bool seen_region[2] = {true, true};
    run_pair(
        [&] {
          ran[0] = 1;
          seen_threads[0] = num_threads();
          seen_region[0] = in_parallel_region();
        },
        [&] {
          ran[1] = 1;
          seen_threads[1] = num_threads();
          seen_region[1] = in_parallel_region();
        });
    SCOPED_TRACE(nt);
    EXPECT_EQ(ran[0] + ran[1], 2);
    EXPECT_EQ(seen_threads[0], 1);
    EXPECT_EQ(seen_threads[1], 1);
    EXPECT_EQ(seen_region[0], nt == 2);  // inside the pair's region: the ops inside run serially
    EXPECT_EQ(num_threads(), nt);
  }
  set_num_threads(2);
  EXPECT_THROW(run_pair([] { throw Error("a failed"); }, [] {}), Error);
  try {
    run_pair([] { throw Error("a failed"); }, [] { throw Error("b failed"); });
    ADD_FAILURE() << "no exception";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("a failed"), std::string::npos) << e.what();
  }
  EXPECT_EQ(num_threads(), 2);
  set_num_threads(before);
}

}  // namespace m2c
