// `m2c info`: the build configuration, so a user can check SIMD and threads before a long run.
#include <Eigen/Core>
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/base/parallel.h"

namespace m2c::apps {

int cmd_info(const std::vector<std::string>& argv) {
  Args args("info", "Print the build configuration.");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  std::printf("m2c %s\n", M2C_VERSION);
  std::printf("threads: %d (OMP_NUM_THREADS / --threads)\n", num_threads());
  std::printf("eigen: %d.%d.%d, SIMD: %s\n", EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
              EIGEN_MINOR_VERSION, Eigen::SimdInstructionSetsInUse());
#ifdef M2C_HAVE_OPENMP
  std::printf("openmp: on\n");
#else
  std::printf("openmp: off\n");
#endif
  return 0;
}

}  // namespace m2c::apps
