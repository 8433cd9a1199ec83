// The one gradient check used by every op and layer test (STYLE C6; after dlib's test_layer,
// ggml's eval_grad and gemma's TestGradient). Header-only so nn / models tests can use it.
//
// gradcheck(f, inputs, opts):
// - scalarises with a random upstream dy: L = <dy, f(x)>, so one backward gives the whole VJP;
// - prefills every input grad with a sentinel and subtracts it afterwards (proves backward
//   accumulates with += and catches unassigned entries);
// - central differences in double with dlib's relative step eps = max(min_eps, rel_eps |x|),
//   using the step actually representable in float;
// - an entry fails only if BOTH its absolute error > atol and its relative error > rtol; the mean
//   error over all checked entries (sum |a - n| / sum |n|) must also be <= mean_rtol;
// - at most max_elems indices per input are checked (a random sample beyond that);
// - opts.skip(input, flat_index, value) skips entries near kinks (relu at 0, max ties, ...);
// - the failure message names the op, input, flat index, expected (numeric) vs got (analytic).
// Inputs that do not require grad are not checked. f must be deterministic.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/base/rng.h"

namespace m2c::testing {

struct GradcheckOptions {
  double rel_eps = 1e-2, min_eps = 1e-3, rtol = 5e-2, atol = 6e-3, mean_rtol = 3e-3;
  int64_t max_elems = 4000;
  int trials = 3;
  uint64_t seed = 0;
  std::string op = "op";  // named in failure messages
  // Return true to skip checking input `input`'s element `index` whose value is `x`.
  std::function<bool(int input, int64_t index, float x)> skip;
};

inline ::testing::AssertionResult gradcheck(
    const std::function<autograd::Var(std::span<const autograd::Var>)>& f,
    std::vector<autograd::Var> inputs, GradcheckOptions opts = {}) {
  using autograd::Var;
  using tensor::Tensor;
  constexpr float kSentinel = 0.375f;
  std::ostringstream fails;
  int n_fail = 0;
  for (int trial = 0; trial < opts.trials; ++trial) {
    Rng rng(opts.seed * 1000003 + trial);
    Tensor dy;
    {
      autograd::NoGradGuard ng;
      const Var y0 = f(inputs);
      dy = Tensor::randn(y0.shape(), rng);
    }
    auto loss = [&]() {
      autograd::NoGradGuard ng;
      const Var y = f(inputs);
      const float* yp = y.data().data();
      const float* dp = dy.data();
      double s = 0;
      for (int64_t i = 0; i < y.numel(); ++i) s += static_cast<double>(yp[i]) * dp[i];
      return s;
    };
    // Analytic VJP, on top of the sentinel.
    for (Var& v : inputs) {
      if (!v.requires_grad()) continue;
      v.impl()->grad = Tensor::full(v.shape(), kSentinel);
    }
    {
      const Var y = f(inputs);
      if (!y.requires_grad())
        return ::testing::AssertionFailure()
               << "gradcheck[" << opts.op << "]: output does not require grad";
      y.backward(dy);
    }
    double sum_err = 0, sum_ref = 0;
    for (size_t i = 0; i < inputs.size(); ++i) {
      Var& v = inputs[i];
      if (!v.requires_grad()) continue;
      const int64_t n = v.numel();
      std::vector<int64_t> idx;
      if (n <= opts.max_elems) {
        for (int64_t j = 0; j < n; ++j) idx.push_back(j);
      } else {
        for (int64_t j = 0; j < opts.max_elems; ++j)
          idx.push_back(static_cast<int64_t>(rng.randint(static_cast<uint64_t>(n))));
      }
      float* x = v.data().data();
      const float* g = v.grad().data();
      for (int64_t j : idx) {
        const float x0 = x[j];
        if (opts.skip && opts.skip(static_cast<int>(i), j, x0)) continue;
        const double eps = std::max(opts.min_eps, opts.rel_eps * std::fabs(x0));
        const float xp = static_cast<float>(x0 + eps), xm = static_cast<float>(x0 - eps);
        x[j] = xp;
        const double lp = loss();
        x[j] = xm;
        const double lm = loss();
        x[j] = x0;
        const double num = (lp - lm) / (static_cast<double>(xp) - xm);
        const double ana = static_cast<double>(g[j]) - kSentinel;
        const double abs_err = std::fabs(ana - num);
        const double rel_err = abs_err / std::max({std::fabs(ana), std::fabs(num), 1e-30});
        sum_err += abs_err;
        sum_ref += std::fabs(num);
        if (abs_err > opts.atol && rel_err > opts.rtol) {
          if (n_fail < 8)
            fails << "\n  gradcheck[" << opts.op << "] trial " << trial << ": input " << i
                  << " flat index " << j << " (x = " << x0 << "): expected (numeric) " << num
                  << " vs got (analytic) " << ana << " (abs err " << abs_err << ", rel err "
                  << rel_err << ")";
          ++n_fail;
        }
      }
    }
    const double mean_err = sum_err / std::max(sum_ref, 1e-12);
    if (sum_ref > 0 && mean_err > opts.mean_rtol && sum_err > opts.atol) {
      fails << "\n  gradcheck[" << opts.op << "] trial " << trial << ": mean relative error "
            << mean_err << " > mean_rtol " << opts.mean_rtol;
      ++n_fail;
    }
  }
  if (n_fail)
    return ::testing::AssertionFailure() << n_fail << " gradient mismatches" << fails.str();
  return ::testing::AssertionSuccess();
}

}  // namespace m2c::testing
