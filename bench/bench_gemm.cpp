// m2c_bench gemm: times tensor::gemm (C = A B, row-major, float32 in and out) at one shape and
// thread count and prints {"bench":"gemm","m":..,"k":..,"n":..,"threads":..,"gflops":..,
// "ms_median":..}. --ta / --tb time the transposed variants (as used by backward passes).
// --dtype bf16 times Precision::bf16 (inputs rounded to bf16 while packed, fp32 sums);
// --stored-bf16 gives it A and B already stored as bf16 (converted once, untimed). --suite
// times 1024^3 and the GPT shapes instead (one JSON line each). --compare-openblas times the
// same product in numpy (OpenBLAS, its AVX-512 kernels free, same thread count) in the same
// invocation and adds its GFLOP/s and the ratio; --compare-torch does so for torch.matmul in
// the same dtype (bf16: oneDNN's kernels) with torch.set_num_threads(threads).
#include <cstdio>
#include <string>
#include <vector>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/base/error.h"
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

struct Options {
  bool serial = false, compare_openblas = false, compare_torch = false, stored_bf16 = false;
  tensor::Precision prec = tensor::Precision::fp32;
  int reps = 0;
};

// Median milliseconds of `reps` runs of torch.matmul on the shape in `dtype`, 0 if unavailable.
double torch_ms(const Shape& s, const char* dtype, int reps) {
  char cmd[1400];
  std::snprintf(cmd, sizeof cmd,
                "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE -u GOMP_SPINCOUNT OMP_NUM_THREADS=%d "
                "/usr/bin/python3 -c \"import torch,time\n"
                "torch.set_num_threads(%d)\n"
                "M,N,K,ta,tb,R=%ld,%ld,%ld,%d,%d,%d\n"
                "g=torch.Generator().manual_seed(1)\n"
                "A=torch.randn((K,M) if ta else (M,K),generator=g).to(torch.%s)\n"
                "B=torch.randn((N,K) if tb else (K,N),generator=g).to(torch.%s)\n"
                "a=A.t() if ta else A\nb=B.t() if tb else B\n"
                "for i in range(3): c=torch.matmul(a,b)\nts=[]\n"
                "for i in range(R):\n t=time.perf_counter();c=torch.matmul(a,b);"
                "ts.append(time.perf_counter()-t)\n"
                "ts.sort();print(1e3*ts[len(ts)//2])\" 2>/dev/null",
                num_threads(), num_threads(), static_cast<long>(s.m), static_cast<long>(s.n),
                static_cast<long>(s.k), s.ta ? 1 : 0, s.tb ? 1 : 0, reps, dtype, dtype);
  double ms = 0;
  if (FILE* p = popen(cmd, "r")) {
    if (std::fscanf(p, "%lf", &ms) != 1) ms = 0;
    pclose(p);
  }
  return ms;
}

// Times one shape and prints its JSON line.
void time_shape(const Shape& s, const Options& o) {
  const int64_t M = s.m, N = s.n, K = s.k;
  const bool ta = s.ta, tb = s.tb;
  const bool serial = o.serial, compare = o.compare_openblas;
  Rng rng(1);
  tensor::Tensor A = tensor::Tensor::randn({M, K}, rng), B = tensor::Tensor::randn({K, N}, rng);
  tensor::Tensor C = tensor::Tensor::zeros({M, N});
  std::vector<uint16_t> A16, B16;
  if (o.stored_bf16) {
    A16.resize(static_cast<size_t>(M * K));
    B16.resize(static_cast<size_t>(K * N));
    tensor::to_bf16(A.data(), A16.data(), M * K);
    tensor::to_bf16(B.data(), B16.data(), K * N);
  }
  const tensor::GemmIn a = o.stored_bf16 ? tensor::GemmIn(A16.data()) : tensor::GemmIn(A.data());
  const tensor::GemmIn b = o.stored_bf16 ? tensor::GemmIn(B16.data()) : tensor::GemmIn(B.data());
  auto run = [&] {
    (serial ? tensor::gemm_serial : tensor::gemm)(ta, tb, M, N, K, 1.f, a, ta ? M : K, b,
                                                  tb ? K : N, 0.f, C.data(), N, o.prec);
  };
  run();  // warm-up
  const double t0 = now_s();
  run();
  const double one = now_s() - t0;
  int reps = o.reps;
  if (reps <= 0) reps = std::max(5, std::min(200, static_cast<int>(1.0 / std::max(one, 1e-6))));
  std::vector<double> ms;
  for (int r = 0; r < reps; ++r) {
    const double t = now_s();
    run();
    ms.push_back(1e3 * (now_s() - t));
  }
  const double med = median(ms);
  const double gflops = 2.0 * M * N * K / (med * 1e-3) / 1e9;
  const bool bf16 = o.prec == tensor::Precision::bf16;
  std::printf(
      "{\"bench\":\"gemm\",\"m\":%ld,\"k\":%ld,\"n\":%ld,\"threads\":%d,\"ta\":%d,"
      "\"tb\":%d,\"dtype\":\"%s\",\"gflops\":%.1f,\"ms_median\":%.4f",
      static_cast<long>(M), static_cast<long>(K), static_cast<long>(N), serial ? 1 : num_threads(),
      ta ? 1 : 0, tb ? 1 : 0, bf16 ? "bf16" : "fp32", gflops, med);
  if (bf16)
    std::printf(",\"bf16_kernel\":%s,\"stored_bf16\":%d",
                tensor::bf16_gemm_available() ? "true" : "false", o.stored_bf16 ? 1 : 0);
  // torch's fp32 matmul runs on the same BLAS as numpy (its bf16 one on oneDNN's own kernels)
  if (compare || (o.compare_torch && !bf16))
    if (const std::string w = blas_anchor_warning(); !w.empty())
      std::printf(",\"anchor_warning\":\"%s\"", w.c_str());
  if (compare) {
    // numpy passes a transposed view to BLAS as a transpose flag, so the variants match.
    char cmd[1024];
    std::snprintf(cmd, sizeof cmd,
                  "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE -u GOMP_SPINCOUNT OPENBLAS_NUM_THREADS=%d "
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
    if (ob_ms > 0) {
      const double ob = 2.0 * M * N * K / (ob_ms * 1e-3) / 1e9;
      std::printf(",\"openblas_gflops\":%.1f,\"ratio_m2c_over_openblas\":%.3f", ob, gflops / ob);
    } else {
      std::printf(",\"openblas\":\"unavailable (python3-numpy missing or failed)\"");
    }
  }
  if (o.compare_torch) {
    const double t_ms = torch_ms(s, bf16 ? "bfloat16" : "float32", reps);
    if (t_ms > 0) {
      const double tg = 2.0 * M * N * K / (t_ms * 1e-3) / 1e9;
      std::printf(",\"torch_dtype\":\"%s\",\"torch_gflops\":%.1f,\"ratio_m2c_over_torch\":%.3f",
                  bf16 ? "bf16" : "fp32", tg, gflops / tg);
    } else {
      std::printf(",\"torch\":\"unavailable (python3-torch missing or failed)\"");
    }
  }
  std::printf("}\n");
  std::fflush(stdout);
}

}  // namespace

int bench_gemm(const std::vector<std::string>& argv) {
  apps::Args args("m2c_bench gemm", "time one GEMM shape (fp32, or bf16 with --dtype bf16)");
  args.option("m", "M", "rows of C", false, "1024")
      .option("k", "K", "inner dimension", false, "1024")
      .option("n", "N", "columns of C", false, "1024")
      .option("threads", "T", "OpenMP threads (0 = default)", false, "0")
      .option("reps", "R", "timed repetitions (0 = about 1 s worth)", false, "0")
      .flag("ta", "A is given transposed (K, M)")
      .flag("tb", "B is given transposed (N, K)")
      .flag("serial", "time gemm_serial (the calling thread only) instead")
      .flag("suite", "time 1024^3 and the GPT shapes (ignores --m --k --n --ta --tb)")
      .option("dtype", "D", "fp32 or bf16 (Precision::bf16: bf16 inputs, fp32 sums)", false, "fp32")
      .flag("stored-bf16", "pass A and B already stored as bf16 (converted once, untimed)")
      .flag("compare-openblas", "also time numpy's matmul (OpenBLAS) on the same shape")
      .flag("compare-torch", "also time torch.matmul in the same dtype on the same shape");
  if (!args.parse(argv)) {
    std::printf("%s", args.usage().c_str());
    return 0;
  }
  set_num_threads(args.get_int("threads"));
  Options o;
  o.serial = args.get_flag("serial");
  o.compare_openblas = args.get_flag("compare-openblas");
  o.compare_torch = args.get_flag("compare-torch");
  o.stored_bf16 = args.get_flag("stored-bf16");
  o.reps = args.get_int("reps");
  const std::string dtype = args.get("dtype");
  M2C_CHECK(dtype == "fp32" || dtype == "bf16", "gemm: --dtype must be fp32 or bf16, not '", dtype,
            "'");
  o.prec = dtype == "bf16" ? tensor::Precision::bf16 : tensor::Precision::fp32;
  M2C_CHECK(!o.stored_bf16 || o.prec == tensor::Precision::bf16,
            "gemm: --stored-bf16 needs --dtype bf16");
  if (args.get_flag("suite")) {
    for (const Shape& s : kSuite) time_shape(s, o);
    return 0;
  }
  time_shape({args.get_int("m"), args.get_int("n"), args.get_int("k"), args.get_flag("ta"),
              args.get_flag("tb")},
             o);
  return 0;
}

}  // namespace m2c::bench
