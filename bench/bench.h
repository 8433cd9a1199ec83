// m2c_bench: speed benchmarks (DESIGN §8). Each benchmark is bench/bench_<name>.cpp defining
// `int bench_<name>(const std::vector<std::string>& args)`, listed once in bench/m2c_bench.cpp.
// A benchmark prints one JSON line on stdout with its measurements.
#pragma once

#include <string>
#include <vector>

namespace m2c::bench {

// Peak resident set size of this process in MiB (from getrusage).
double peak_rss_mb();
// Median of a list of timings.
double median(std::vector<double> v);
// Wall-clock seconds since an arbitrary epoch (steady clock).
double now_s();
// Empty when numpy/PyTorch will run on OpenBLAS (the anchor of ../shared/bench/README.md); else
// a warning naming the BLAS that libblas.so.3 resolves to (e.g. Debian's reference BLAS, which
// makes the anchors 10-50x slower) and the package that fixes it.
std::string blas_anchor_warning();

}  // namespace m2c::bench
