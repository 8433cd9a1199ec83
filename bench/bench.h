// m2c_bench: speed benchmarks (DESIGN §8). Each benchmark is bench/bench_<name>.cpp defining
// `int bench_<name>(const std::vector<std::string>& args)`, listed once in bench/m2c_bench.cpp.
// A benchmark prints one JSON line on stdout with its measurements.
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

#include "m2c/base/measure.h"  // now_s, median, peak_rss_bytes

namespace m2c::bench {

// Peak resident set size of this process in MiB.
inline double peak_rss_mb() { return peak_rss_bytes() / (1024.0 * 1024.0); }
// Empty when numpy/PyTorch will run on OpenBLAS (the anchor of ../shared/bench/README.md); else
// a warning naming the BLAS that libblas.so.3 resolves to (e.g. Debian's reference BLAS, which
// makes the anchors 10-50x slower) and the package that fixes it.
std::string blas_anchor_warning();

// N busy-loop processes (one core's load each) for the lifetime of the object: the "one core
// busy" situation of a shared machine (m2c_bench train-step --contend N). Start it before any
// OpenMP region (fork).
class Contenders {
 public:
  explicit Contenders(int n);
  ~Contenders();
  Contenders(const Contenders&) = delete;
  Contenders& operator=(const Contenders&) = delete;

 private:
  std::vector<pid_t> pids_;
};

}  // namespace m2c::bench
