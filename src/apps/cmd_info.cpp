// `m2c info`: the build configuration, so a user can check SIMD and threads before a long run and
// a bug report carries the build type, MPI and the library versions.
#include <Eigen/Core>
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/audio/versions.h"
#include "m2c/base/parallel.h"
#include "m2c/dist/comm.h"

namespace m2c::apps {

int cmd_info(const std::vector<std::string>& argv) {
  Args args("info", "Print the build configuration.");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  std::printf("m2c %s\n", M2C_VERSION);
#if defined(__clang__)
  const char* compiler = "clang " __clang_version__;
#elif defined(__GNUC__)
  const char* compiler = "GCC " __VERSION__;
#else
  const char* compiler = "unknown";
#endif
  const char* build_type = M2C_BUILD_TYPE;
  std::printf("build type: %s, compiler: %s\n", *build_type ? build_type : "(none)", compiler);
  const CpuBudget cpus = cpu_budget();
  std::printf("threads: %d (default: the CPUs this process may use: %d in its affinity mask", num_threads(),
              cpus.affinity);
  if (cpus.quota)
    std::printf(", cgroup quota %.2f CPUs", *cpus.quota);
  else
    std::printf(", no cgroup CPU quota");
  std::printf(" -> %d; OMP_NUM_THREADS or --threads override it)\n", cpus.threads);
  std::printf("eigen: %d.%d.%d, SIMD: %s\n", EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
              EIGEN_MINOR_VERSION, Eigen::SimdInstructionSetsInUse());
#ifdef M2C_HAVE_OPENMP
  std::printf("openmp: on\n");
#else
  std::printf("openmp: off\n");
#endif
  if (dist::built_with_mpi()) {
    std::printf("mpi: on (%s)\n", dist::mpi_library_version().c_str());
  } else {
    std::printf("mpi: off\n");
  }
  for (const auto& [lib, version] : audio::library_versions()) std::printf("%s: %s\n", lib.c_str(), version.c_str());
  return 0;
}

}  // namespace m2c::apps
