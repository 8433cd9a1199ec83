// xoshiro256** (Blackman & Vigna) seeded through splitmix64; Box-Muller normals in double.
#include "m2c/base/rng.h"

#include <cmath>

#include "m2c/base/error.h"

namespace m2c {

uint64_t mix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

void Rng::reseed(uint64_t seed) {
  uint64_t x = seed;
  for (auto& w : s_) {
    x += 0x9e3779b97f4a7c15ULL;
    w = mix64(x);
  }
  has_cached_ = false;
  cached_ = 0.0;
}

static inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

uint64_t Rng::next_u64() {
  const uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

float Rng::uniform() { return static_cast<float>(next_u64() >> 40) * 0x1.0p-24f; }

double Rng::uniform_double() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

uint64_t Rng::randint(uint64_t n) {
  M2C_CHECK(n > 0, "Rng::randint: n must be positive");
  // Rejection sampling for an unbiased result.
  const uint64_t limit = UINT64_MAX - UINT64_MAX % n;
  uint64_t r;
  do {
    r = next_u64();
  } while (r >= limit);
  return r % n;
}

double Rng::normal() {
  if (has_cached_) {
    has_cached_ = false;
    return cached_;
  }
  double u1;
  do {
    u1 = uniform_double();
  } while (u1 <= 0.0);
  const double u2 = uniform_double();
  const double r = std::sqrt(-2.0 * std::log(u1));
  const double a = 2.0 * M_PI * u2;
  cached_ = r * std::sin(a);
  has_cached_ = true;
  return r * std::cos(a);
}

void Rng::set_state(const State& st) {
  M2C_CHECK(st.s[0] | st.s[1] | st.s[2] | st.s[3], "Rng::set_state: all-zero xoshiro state");
  s_ = st.s;
  cached_ = st.cached;
  has_cached_ = st.has_cached;
}

float counter_uniform(uint64_t key, uint64_t index) {
  const uint64_t h = mix64(key ^ mix64(index));
  return static_cast<float>(h >> 40) * 0x1.0p-24f;
}

}  // namespace m2c
