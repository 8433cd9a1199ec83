// FFTW-backed real FFTs in double precision (numpy's pocketfft computes in double, so librosa's
// spectra are double FFTs rounded to complex64 afterwards).
//
// FftwPlanCache owns every plan of the process: plans are created once per (kind, n) under one
// mutex with FFTW_ESTIMATE (so they never depend on timing), and destroyed at exit (RAII). FFTW's
// only thread-safe routine is fftw_execute*, so threads never plan: each thread gets its own
// aligned buffers through thread_real_fft(n) and executes the shared plan on them with the
// new-array interface.
#pragma once

#include <complex>
#include <memory>

namespace m2c::audio {

// One real FFT size with its own fftw_malloc'd buffers. Not shareable between threads.
class RealFft {
 public:
  explicit RealFft(int n);
  ~RealFft();
  RealFft(const RealFft&) = delete;
  RealFft& operator=(const RealFft&) = delete;

  int n() const { return n_; }
  double* time() { return time_; }                 // n real samples
  std::complex<double>* freq() { return freq_; }   // n/2 + 1 bins
  // time -> freq (unnormalised, e^{-i}); time is kept.
  void forward();
  // freq -> time (unnormalised: the result is n times numpy's irfft); freq is destroyed.
  // The imaginary parts of bin 0 and (for even n) bin n/2 are ignored, as in numpy's irfft.
  void inverse();

 private:
  int n_;
  double* time_ = nullptr;
  std::complex<double>* freq_ = nullptr;
  void* fwd_ = nullptr;
  void* inv_ = nullptr;
};

// One complex FFT size (forward, e^{-i}, unnormalised) with its own buffers.
class ComplexFft {
 public:
  explicit ComplexFft(int n);
  ~ComplexFft();
  ComplexFft(const ComplexFft&) = delete;
  ComplexFft& operator=(const ComplexFft&) = delete;
  int n() const { return n_; }
  std::complex<double>* in() { return in_; }
  std::complex<double>* out() { return out_; }
  void forward();

 private:
  int n_;
  std::complex<double>* in_ = nullptr;
  std::complex<double>* out_ = nullptr;
  void* plan_ = nullptr;
};

// This thread's RealFft of size n (created on first use, kept for the thread's lifetime).
RealFft& thread_real_fft(int n);
ComplexFft& thread_complex_fft(int n);

// Number of distinct plans created so far (for tests of the cache).
int fftw_plan_count();

}  // namespace m2c::audio
