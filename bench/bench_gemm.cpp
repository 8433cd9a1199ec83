// m2c_bench gemm: times tensor::gemm (C = A B, row-major, float32) at one shape and thread count
// and prints {"bench":"gemm","m":..,"k":..,"n":..,"threads":..,"gflops":..,"ms_median":..}.
// --ta / --tb time the transposed variants (as used by backward passes).
#include <cstdio>
#include <string>
#include <vector>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/tensor/gemm.h"
#include "m2c/tensor/tensor.h"

namespace m2c::bench {

int bench_gemm(const std::vector<std::string>& argv) {
  apps::Args args("m2c_bench gemm", "time one sgemm shape");
  args.option("m", "M", "rows of C", false, "1024")
      .option("k", "K", "inner dimension", false, "1024")
      .option("n", "N", "columns of C", false, "1024")
      .option("threads", "T", "OpenMP threads (0 = default)", false, "0")
      .option("reps", "R", "timed repetitions (0 = about 1 s worth)", false, "0")
      .flag("ta", "A is given transposed (K, M)")
      .flag("tb", "B is given transposed (N, K)")
      .flag("serial", "time gemm_serial (the calling thread only) instead");
  if (!args.parse(argv)) {
    std::printf("%s", args.usage().c_str());
    return 0;
  }
  const int64_t M = args.get_int("m"), K = args.get_int("k"), N = args.get_int("n");
  set_num_threads(args.get_int("threads"));
  const bool ta = args.get_flag("ta"), tb = args.get_flag("tb"), serial = args.get_flag("serial");
  Rng rng(1);
  tensor::Tensor A = tensor::Tensor::randn({M, K}, rng), B = tensor::Tensor::randn({K, N}, rng);
  tensor::Tensor C = tensor::Tensor::zeros({M, N});
  auto run = [&] {
    (serial ? tensor::gemm_serial : tensor::gemm)(ta, tb, M, N, K, 1.f, A.data(), ta ? M : K,
                                                  B.data(), tb ? K : N, 0.f, C.data(), N);
  };
  run();  // warm-up
  const double t0 = now_s();
  run();
  const double one = now_s() - t0;
  int reps = args.get_int("reps");
  if (reps <= 0) reps = std::max(5, std::min(200, static_cast<int>(1.0 / std::max(one, 1e-6))));
  std::vector<double> ms;
  for (int r = 0; r < reps; ++r) {
    const double s = now_s();
    run();
    ms.push_back(1e3 * (now_s() - s));
  }
  const double med = median(ms);
  const double gflops = 2.0 * M * N * K / (med * 1e-3) / 1e9;
  std::printf(
      "{\"bench\":\"gemm\",\"m\":%ld,\"k\":%ld,\"n\":%ld,\"threads\":%d,\"ta\":%d,"
      "\"tb\":%d,\"gflops\":%.1f,\"ms_median\":%.4f}\n",
      static_cast<long>(M), static_cast<long>(K), static_cast<long>(N), num_threads(), ta ? 1 : 0,
      tb ? 1 : 0, gflops, med);
  return 0;
}

}  // namespace m2c::bench
