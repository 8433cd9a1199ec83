// FFTW plan cache and per-thread real FFT buffers (see fft.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/fft.h"

#include <fftw3.h>

#include <map>
#include <mutex>
#include <utility>

#include "m2c/base/error.h"

namespace m2c::audio {

namespace {

// Owns all FFTW plans. Planning happens only here, under mu_.
class FftwPlanCache {
 public:
  static FftwPlanCache& global() {
    static FftwPlanCache cache;
    return cache;
  }
  // kind 0 = r2c, 1 = c2r, 2 = forward c2c.
  fftw_plan get(int kind, int n) {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = plans_.find({kind, n});
    if (it != plans_.end()) return it->second;
    if (kind == 2) {
      fftw_complex* a = fftw_alloc_complex(static_cast<size_t>(n));
      fftw_complex* b = fftw_alloc_complex(static_cast<size_t>(n));
      fftw_plan p = fftw_plan_dft_1d(n, a, b, FFTW_FORWARD, FFTW_ESTIMATE);
      fftw_free(a);
      fftw_free(b);
      M2C_CHECK(p != nullptr, "fftw: cannot create a c2c plan of size ", n);
      plans_.emplace(std::make_pair(kind, n), p);
      return p;
    }
    // Plan on fftw_malloc'd arrays so the plan's alignment matches every RealFft buffer.
    double* t = fftw_alloc_real(static_cast<size_t>(n));
    fftw_complex* f = fftw_alloc_complex(static_cast<size_t>(n / 2 + 1));
    fftw_plan p = kind == 0 ? fftw_plan_dft_r2c_1d(n, t, f, FFTW_ESTIMATE)
                            : fftw_plan_dft_c2r_1d(n, f, t, FFTW_ESTIMATE | FFTW_DESTROY_INPUT);
    fftw_free(t);
    fftw_free(f);
    M2C_CHECK(p != nullptr, "fftw: cannot create a ", kind == 0 ? "r2c" : "c2r", " plan of size ", n);
    plans_.emplace(std::make_pair(kind, n), p);
    return p;
  }
  int count() {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<int>(plans_.size());
  }
  ~FftwPlanCache() {
    for (auto& kv : plans_) fftw_destroy_plan(kv.second);
  }

 private:
  std::mutex mu_;
  std::map<std::pair<int, int>, fftw_plan> plans_;
};

}  // namespace

RealFft::RealFft(int n) : n_(n) {
  M2C_CHECK(n >= 1, "RealFft: size must be >= 1, got ", n);
  time_ = fftw_alloc_real(static_cast<size_t>(n));
  freq_ = reinterpret_cast<std::complex<double>*>(fftw_alloc_complex(static_cast<size_t>(n / 2 + 1)));
  M2C_CHECK(time_ && freq_, "RealFft: out of memory for size ", n);
  fwd_ = FftwPlanCache::global().get(0, n);
  inv_ = FftwPlanCache::global().get(1, n);
}

RealFft::~RealFft() {
  fftw_free(time_);
  fftw_free(freq_);
}

void RealFft::forward() {
  fftw_execute_dft_r2c(static_cast<fftw_plan>(fwd_), time_, reinterpret_cast<fftw_complex*>(freq_));
}

void RealFft::inverse() {
  // numpy's irfft discards the imaginary part of the DC and Nyquist bins.
  freq_[0].imag(0.0);
  if (n_ % 2 == 0) freq_[n_ / 2].imag(0.0);
  fftw_execute_dft_c2r(static_cast<fftw_plan>(inv_), reinterpret_cast<fftw_complex*>(freq_), time_);
}

ComplexFft::ComplexFft(int n) : n_(n) {
  M2C_CHECK(n >= 1, "ComplexFft: size must be >= 1, got ", n);
  in_ = reinterpret_cast<std::complex<double>*>(fftw_alloc_complex(static_cast<size_t>(n)));
  out_ = reinterpret_cast<std::complex<double>*>(fftw_alloc_complex(static_cast<size_t>(n)));
  M2C_CHECK(in_ && out_, "ComplexFft: out of memory for size ", n);
  plan_ = FftwPlanCache::global().get(2, n);
}

ComplexFft::~ComplexFft() {
  fftw_free(in_);
  fftw_free(out_);
}

void ComplexFft::forward() {
  fftw_execute_dft(static_cast<fftw_plan>(plan_), reinterpret_cast<fftw_complex*>(in_),
                   reinterpret_cast<fftw_complex*>(out_));
}

ComplexFft& thread_complex_fft(int n) {
  thread_local std::map<int, std::unique_ptr<ComplexFft>> ffts;
  auto& p = ffts[n];
  if (!p) p = std::make_unique<ComplexFft>(n);
  return *p;
}

RealFft& thread_real_fft(int n) {
  thread_local std::map<int, std::unique_ptr<RealFft>> ffts;
  auto& p = ffts[n];
  if (!p) p = std::make_unique<RealFft>(n);
  return *p;
}

int fftw_plan_count() { return FftwPlanCache::global().count(); }

}  // namespace m2c::audio
