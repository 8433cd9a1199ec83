// m2c_bench: dispatches to the benchmarks listed here (see bench/bench.h).
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "bench.h"
#include "m2c/base/parallel.h"
#include "m2c/base/error.h"

namespace m2c::bench {

std::string blas_anchor_warning() {
  std::error_code ec;
  const auto real = std::filesystem::canonical("/usr/lib/x86_64-linux-gnu/libblas.so.3", ec);
  if (ec) return "libblas.so.3 not found: numpy/PyTorch anchors unavailable or not OpenBLAS";
  if (real.string().find("openblas") != std::string::npos) return "";
  return "libblas.so.3 is " + real.string() +
         ", not OpenBLAS: the PyTorch/numpy anchor is not the tuned one (apt-get install "
         "libopenblas0-pthread)";
}

struct Bench {
  const char* name;
  const char* summary;
  int (*run)(const std::vector<std::string>&);
};

int bench_gemm(const std::vector<std::string>& args);
int bench_features(const std::vector<std::string>& args);
int bench_eval(const std::vector<std::string>& args);
int bench_train_step(const std::vector<std::string>& args);
int bench_dist(const std::vector<std::string>& args);

// Benchmarks, one per bench/bench_<name>.cpp.
static const std::vector<Bench>& benches() {
  static const std::vector<Bench> kBenches = {
      {"gemm", "GEMM GFLOP/s (fp32 or bf16) at --m --k --n --threads", bench_gemm},
      {"features", "438-d feature extraction ms (--audio FILE --preset P [--runs N])", bench_features},
      {"eval", "evaluate 40 pred vs 1363 GT sequences of 20 s: cold and warm cache s", bench_eval},
      {"train-step", "training step ms + peak RSS (--model gpt|pose_vqvae|m2c --size S [--compare-torch])",
       bench_train_step},
      {"dist", "data-parallel step + allreduce ms per step (--model gpt|pose_vqvae --size S; under mpirun -np N)",
       bench_dist},
  };
  return kBenches;
}

}  // namespace m2c::bench

int main(int argc, char** argv) {
  m2c::bound_openmp_spin(argv);  // as the m2c executable: the figures are what a user gets
  using namespace m2c::bench;
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help") {
    std::printf("usage: m2c_bench <benchmark> [options]\n\nbenchmarks:\n");
    for (const auto& b : benches()) std::printf("  %-12s %s\n", b.name, b.summary);
    return args.empty() ? 1 : 0;
  }
  for (const auto& b : benches()) {
    if (args[0] != b.name) continue;
    try {
      return b.run(std::vector<std::string>(args.begin() + 1, args.end()));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "error: %s\n", e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "error: unknown benchmark '%s'\n", args[0].c_str());
  return 1;
}
