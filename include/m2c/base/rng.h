// Explicit, serialisable random numbers (STYLE C14): every random draw in m2c goes through an
// Rng& that was seeded from a config. xoshiro256** for sequential streams; counter_uniform() is a
// stateless hash for work split over threads (dropout masks), so results do not depend on the
// thread count.
#pragma once

#include <array>
#include <cstdint>

namespace m2c {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0) { reseed(seed); }
  void reseed(uint64_t seed);

  uint64_t next_u64();
  // Uniform in [0, 1) with 24 random bits (exactly representable as float).
  float uniform();
  // Uniform in [0, 1) with 53 random bits.
  double uniform_double();
  // Uniform integer in [0, n). requires n > 0.
  uint64_t randint(uint64_t n);
  // Standard normal (Box-Muller in double, one value cached).
  double normal();

  // The full state, for checkpoints: 4 words of xoshiro + the cached normal.
  struct State {
    std::array<uint64_t, 4> s{};
    double cached = 0.0;
    bool has_cached = false;
  };
  State state() const { return {s_, cached_, has_cached_}; }
  void set_state(const State& st);

 private:
  std::array<uint64_t, 4> s_{};
  double cached_ = 0.0;
  bool has_cached_ = false;
};

// A stateless uniform in [0, 1) from (key, index): the same value whatever thread computes it.
float counter_uniform(uint64_t key, uint64_t index);

// splitmix64 finaliser: a good 64-bit mix, used to derive keys and seeds.
uint64_t mix64(uint64_t x);

}  // namespace m2c
