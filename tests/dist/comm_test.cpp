// The single-process Comm, the launcher detection and shard ranges (no MPI launcher needed).
#include <gtest/gtest.h>

#include <cstdlib>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/dist/comm.h"

namespace m2c::dist {
namespace {

TEST(LocalComm, IsRankZeroOfOneAndCollectivesAreIdentity) {
  LocalComm c;
  EXPECT_EQ(c.rank(), 0);
  EXPECT_EQ(c.size(), 1);
  EXPECT_TRUE(c.is_root());
  std::vector<float> f = {1.5f, -2.f, 3.25f};
  std::vector<double> d = {0.1, 1e300, -7.0};
  c.allreduce_sum(f);
  c.allreduce_sum(d);
  EXPECT_EQ(f, (std::vector<float>{1.5f, -2.f, 3.25f}));
  EXPECT_EQ(d, (std::vector<double>{0.1, 1e300, -7.0}));
  std::string s = "abc";
  broadcast_string(c, s, 0);
  EXPECT_EQ(s, "abc");
  EXPECT_THROW(c.broadcast({}, 1), Error);
  c.barrier();
}

TEST(World, IsLocalWithoutALauncher) {
  // ctest does not run this binary under mpirun.
  ASSERT_EQ(launcher_world_size(), 0) << "run this test without mpirun";
  EXPECT_EQ(world().backend(), "local");
  EXPECT_EQ(world().size(), 1);
  EXPECT_EQ(&world(), &world());
}

TEST(World, LauncherSizeFromTheEnvironment) {
  ASSERT_EQ(launcher_world_size(), 0);
  setenv("OMPI_COMM_WORLD_SIZE", "4", 1);
  EXPECT_EQ(launcher_world_size(), 4);
  unsetenv("OMPI_COMM_WORLD_SIZE");
  setenv("PMI_SIZE", "3", 1);
  EXPECT_EQ(launcher_world_size(), 3);
  unsetenv("PMI_SIZE");
  EXPECT_EQ(launcher_world_size(), 0);
}

TEST(ShardRange, CoversTheBatchContiguouslyAndBalanced) {
  for (int size = 1; size <= 5; ++size)
    for (int64_t n = 0; n <= 13; ++n) {
      int64_t next = 0, lo = n, hi = 0;
      for (int r = 0; r < size; ++r) {
        const Range s = shard_range(n, r, size);
        EXPECT_EQ(s.begin, next) << n << " items, rank " << r << " of " << size;
        EXPECT_GE(s.size(), 0);
        next = s.end;
        lo = std::min(lo, s.size());
        hi = std::max(hi, s.size());
      }
      EXPECT_EQ(next, n);
      EXPECT_LE(hi - lo, 1) << n << " items over " << size;
      if (n > 0) {
        EXPECT_GT(shard_range(n, 0, size).size(), 0);
      }
    }
  EXPECT_EQ(shard_range(5, 0, 2).size(), 3);
  EXPECT_EQ(shard_range(5, 1, 2).begin, 3);
  EXPECT_EQ(shard_range(1, 1, 2).size(), 0);
  EXPECT_THROW(shard_range(4, 2, 2), Error);
  EXPECT_THROW(shard_range(-1, 0, 1), Error);
}

}  // namespace
}  // namespace m2c::dist
