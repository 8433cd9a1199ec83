// m2c_bench gemm: times tensor::gemm (C = A B, row-major, float32) at one shape and thread count
// and prints {"bench":"gemm","m":..,"k":..,"n":..,"threads":..,"gflops":..,"ms_median":..}.
// --ta / --tb time the transposed variants (as used by backward passes). --suite times 1024^3
// and the GPT shapes instead (one JSON line each). --compare-openblas times the same product in
// numpy (OpenBLAS, its AVX-512 kernels free, same thread count) in the same invocation and adds
// its GFLOP/s and the ratio.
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

namespace {

struct Shape {
  int64_t m, n, k;
  bool ta, tb;
};

// The --suite shapes: 1024^3 in the three layouts, then the GPT linears at batch 32 x 87 tokens
// (y = x W^T: B transposed) of the small (C 256) and full (C 768) models, and the full model's
// backward products (dX = dY W, dW = dY^T X).
const Shape kSuite[] = {{1024, 1024, 1024, false, false}, {1024, 1024, 1024, true, false},
                        {1024, 1024, 1024, false, true},  {2784, 256, 256, false, true},
                        {2784, 2304, 768, false, true},   {2784, 3072, 768, false, true},
                        {2784, 768, 3072, false, true},   {2784, 768, 3072, false, false},
                        {768, 3072, 2784, true, false}};

// Times one shape and prints its JSON line.
void time_shape(const Shape& s, bool serial, int reps_arg, bool compare) {
  const int64_t M = s.m, N = s.n, K = s.k;
  const bool ta = s.ta, tb = s.tb;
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
  int reps = reps_arg;
  if (reps <= 0) reps = std::max(5, std::min(200, static_cast<int>(1.0 / std::max(one, 1e-6))));
  std::vector<double> ms;
  for (int r = 0; r < reps; ++r) {
    const double t = now_s();
    run();
    ms.push_back(1e3 * (now_s() - t));
  }
  const double med = median(ms);
  const double gflops = 2.0 * M * N * K / (med * 1e-3) / 1e9;
  std::printf(
      "{\"bench\":\"gemm\",\"m\":%ld,\"k\":%ld,\"n\":%ld,\"threads\":%d,\"ta\":%d,"
      "\"tb\":%d,\"gflops\":%.1f,\"ms_median\":%.4f",
      static_cast<long>(M), static_cast<long>(K), static_cast<long>(N), num_threads(), ta ? 1 : 0,
      tb ? 1 : 0, gflops, med);
  if (compare) {
    // numpy passes a transposed view to BLAS as a transpose flag, so the variants match.
    char cmd[1024];
    std::snprintf(cmd, sizeof cmd,
                  "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=%d "
                  "OMP_NUM_THREADS=%d /usr/bin/python3 -c \"import numpy as np,time\n"
                  "M,N,K,ta,tb,R=%ld,%ld,%ld,%d,%d,%d\n"
                  "r=np.random.default_rng(1)\n"
                  "A=r.standard_normal((K,M) if ta else (M,K),dtype=np.float32)\n"
                  "B=r.standard_normal((N,K) if tb else (K,N),dtype=np.float32)\n"
                  "a=A.T if ta else A\nb=B.T if tb else B\nc=a@b\nts=[]\n"
                  "for i in range(R):\n t=time.perf_counter();c=a@b;ts.append(time.perf_counter()-t)\n"
                  "ts.sort();print(1e3*ts[len(ts)//2])\" 2>/dev/null",
                  num_threads(), num_threads(), static_cast<long>(M), static_cast<long>(N),
                  static_cast<long>(K), ta ? 1 : 0, tb ? 1 : 0, reps);
    double ob_ms = 0;
    if (FILE* p = popen(cmd, "r")) {
      if (std::fscanf(p, "%lf", &ob_ms) != 1) ob_ms = 0;
      pclose(p);
    }
    if (const std::string w = blas_anchor_warning(); !w.empty())
      std::printf(",\"anchor_warning\":\"%s\"", w.c_str());
    if (ob_ms > 0) {
      const double ob = 2.0 * M * N * K / (ob_ms * 1e-3) / 1e9;
      std::printf(",\"openblas_gflops\":%.1f,\"ratio_m2c_over_openblas\":%.3f", ob, gflops / ob);
    } else {
      std::printf(",\"openblas\":\"unavailable (python3-numpy missing or failed)\"");
    }
  }
  std::printf("}\n");
  std::fflush(stdout);
}

}  // namespace

int bench_gemm(const std::vector<std::string>& argv) {
  apps::Args args("m2c_bench gemm", "time one sgemm shape");
  args.option("m", "M", "rows of C", false, "1024")
      .option("k", "K", "inner dimension", false, "1024")
      .option("n", "N", "columns of C", false, "1024")
      .option("threads", "T", "OpenMP threads (0 = default)", false, "0")
      .option("reps", "R", "timed repetitions (0 = about 1 s worth)", false, "0")
      .flag("ta", "A is given transposed (K, M)")
      .flag("tb", "B is given transposed (N, K)")
      .flag("serial", "time gemm_serial (the calling thread only) instead")
      .flag("suite", "time 1024^3 and the GPT shapes (ignores --m --k --n --ta --tb)")
      .flag("compare-openblas", "also time numpy's matmul (OpenBLAS) on the same shape");
  if (!args.parse(argv)) {
    std::printf("%s", args.usage().c_str());
    return 0;
  }
  set_num_threads(args.get_int("threads"));
  const bool serial = args.get_flag("serial"), compare = args.get_flag("compare-openblas");
  const int reps = args.get_int("reps");
  if (args.get_flag("suite")) {
    for (const Shape& s : kSuite) time_shape(s, serial, reps, compare);
    return 0;
  }
  time_shape({args.get_int("m"), args.get_int("n"), args.get_int("k"), args.get_flag("ta"),
              args.get_flag("tb")},
             serial, reps, compare);
  return 0;
}

}  // namespace m2c::bench
