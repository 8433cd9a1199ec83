// tensor::to_bf16_as_packed (issue 18, saved activations in bf16): it rounds exactly as the bf16
// GEMM's packers round an fp32 operand, so a copy made with it, passed as a bf16-stored operand,
// gives the same bits as the fp32 operand itself; the scalar to_bf16 does not (denormals), and
// neither would truncation (ties).
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <vector>

#include "m2c/base/rng.h"
#include "m2c/tensor/gemm.h"

namespace m2c::tensor {
namespace {


// The rule of vcvtne2ps2bf16 (Intel SDM, convert_fp32_to_bfloat16), written out independently:
// zero and denormal -> the signed zero; NaN -> quieted; else add 0x7fff + lsb and truncate.
uint16_t sdm_rule(uint32_t u) {
  if ((u & 0x7f800000u) == 0) return static_cast<uint16_t>((u >> 16) & 0x8000u);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40u);
  return static_cast<uint16_t>((u + 0x7fffu + ((u >> 16) & 1u)) >> 16);
}

// Values where the roundings differ: denormals that the scalar rounding takes up to 2^-126
// (the packer makes them 0), exact ties either way, the overflow to inf, NaN.
std::vector<uint32_t> special_bits() {
  return {0x007fffffu, 0x807fffffu, 0x007f8000u, 0x007fc123u, 0x00000001u, 0x00400000u,
          0x00800000u, 0x00807fffu, 0x00808000u, 0x00818000u, 0x3f808000u, 0x3f818000u,
          0xbf818000u, 0x40418000u, 0x7f7fffffu, 0xff7fffffu, 0x7f800000u, 0x7fc00001u,
          0x7f800001u, 0x00000000u, 0x80000000u, 0x3f800000u};
}

TEST(Bf16AsPacked, FollowsTheInstructionsRule) {
  std::vector<uint32_t> in = special_bits();
  for (uint64_t u = 0; u < (uint64_t{1} << 32); u += 65521) in.push_back(static_cast<uint32_t>(u));
  std::vector<float> x;
  for (uint32_t u : in) x.push_back(std::bit_cast<float>(u));
  std::vector<uint16_t> h(x.size());
  to_bf16_as_packed(x.data(), h.data(), static_cast<int64_t>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_EQ(h[i], sdm_rule(in[i])) << std::hex << in[i];
  // Where it differs from to_bf16: below 2^-126 only.
  EXPECT_EQ(to_bf16(std::bit_cast<float>(0x007fffffu)), 0x0080u);
  EXPECT_EQ(sdm_rule(0x007fffffu), 0x0000u);
  // Tails of every length (the vector loop's masks).
  for (int n = 1; n <= 70; ++n) {
    std::vector<uint16_t> t(static_cast<size_t>(n) + 1, 0xabcd);
    to_bf16_as_packed(x.data() + 3, t.data(), n);
    for (int i = 0; i < n; ++i) ASSERT_EQ(t[i], sdm_rule(in[3 + i])) << n << " " << i;
    ASSERT_EQ(t[n], 0xabcd) << "wrote past the end, n = " << n;
  }
}

// The kernel itself rounds so: C = x (n, 1) @ [1] in bf16 is each value as packed (exact: one
// product by 1 plus zeros; the zero's sign and NaN payloads aside).
TEST(Bf16AsPacked, EqualsWhatTheGemmPacks) {
  if (!bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  std::vector<uint32_t> in = special_bits();
  std::vector<float> x;
  for (uint32_t u : in)
    if ((u & 0x7fffffffu) <= 0x7f800000u) x.push_back(std::bit_cast<float>(u));  // NaNs left out
  const float one = 1.f;
  const int64_t n = static_cast<int64_t>(x.size());
  std::vector<float> c(x.size());
  gemm(false, false, n, 1, 1, 1.f, x.data(), 1, &one, 1, 0.f, c.data(), 1, Precision::bf16);
  std::vector<uint16_t> h(x.size());
  to_bf16_as_packed(x.data(), h.data(), n);
  for (int64_t i = 0; i < n; ++i) EXPECT_EQ(from_bf16(h[i]), c[i]) << std::hex << std::bit_cast<uint32_t>(x[i]);
}

// Random values with ties (low half 0x8000) and denormals mixed in.
std::vector<float> tricky(int64_t n, uint64_t seed) {
  Rng rng(seed);
  const std::vector<uint32_t> sp = special_bits();
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& e : v) {
    uint32_t u = std::bit_cast<uint32_t>(static_cast<float>(rng.normal()));
    const uint64_t r = rng.randint(8);
    if (r < 3) u = (u & 0xffff0000u) | 0x8000u;
    if (r == 3) u = sp[rng.randint(10)];
    e = std::bit_cast<float>(u);
  }
  return v;
}

// A bf16-stored operand made with to_bf16_as_packed gives the fp32 operand's bits, as A or B,
// plain or transposed, and as the im2col source; one made with to_bf16 does not.
TEST(Bf16AsPacked, StoredCopyGivesTheFp32OperandsBits) {
  if (!bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const int64_t M = 37, N = 45, K = 70;
  // A row of op(A) and a column of op(B) all denormals, met by a column / row of magnitude >= 1
  // (C[0, 1], C[1, 0]), so a denormal rounded up to 2^-126 would show.
  std::vector<float> a = tricky(M * K, 1), b = tricky(K * N, 2);
  for (int64_t i = 0; i < M * K; ++i) a[i] = i / K == 0 ? std::bit_cast<float>(0x007fffffu) : i / K == 1 ? 4.f : a[i];
  for (int64_t i = 0; i < K * N; ++i) b[i] = i % N == 0 ? std::bit_cast<float>(0x807f8000u) : i % N == 1 ? -8.f : b[i];
  auto run = [&](bool ta, bool tb, GemmIn A, GemmIn B) {
    std::vector<float> c(static_cast<size_t>(M * N));
    gemm(ta, tb, M, N, K, 1.f, A, ta ? M : K, B, tb ? K : N, 0.f, c.data(), N, Precision::bf16);
    return c;
  };
  auto transposed = [](const std::vector<float>& x, int64_t r, int64_t c) {
    std::vector<float> t(x.size());
    for (int64_t i = 0; i < r; ++i)
      for (int64_t j = 0; j < c; ++j) t[j * r + i] = x[i * c + j];
    return t;
  };
  for (bool ta : {false, true})
    for (bool tb : {false, true}) {
      const std::vector<float> A = ta ? transposed(a, M, K) : a, B = tb ? transposed(b, K, N) : b;
      std::vector<uint16_t> A16(A.size()), B16(B.size()), SA16(A.size()), SB16(B.size());
      to_bf16_as_packed(A.data(), A16.data(), static_cast<int64_t>(A.size()));
      to_bf16_as_packed(B.data(), B16.data(), static_cast<int64_t>(B.size()));
      to_bf16(A.data(), SA16.data(), static_cast<int64_t>(A.size()));
      to_bf16(B.data(), SB16.data(), static_cast<int64_t>(B.size()));
      const std::vector<float> ref = run(ta, tb, A.data(), B.data());
      EXPECT_EQ(0, std::memcmp(ref.data(), run(ta, tb, A16.data(), B.data()).data(), 4 * ref.size()))
          << "A stored, ta " << ta << " tb " << tb;
      EXPECT_EQ(0, std::memcmp(ref.data(), run(ta, tb, A.data(), B16.data()).data(), 4 * ref.size()))
          << "B stored, ta " << ta << " tb " << tb;
      EXPECT_NE(0, std::memcmp(ref.data(), run(ta, tb, SA16.data(), B.data()).data(), 4 * ref.size()))
          << "to_bf16's copy of A should differ (the denormal row), ta " << ta << " tb " << tb;
      EXPECT_NE(0, std::memcmp(ref.data(), run(ta, tb, A.data(), SB16.data()).data(), 4 * ref.size()))
          << "to_bf16's copy of B should differ (the denormal column), ta " << ta << " tb " << tb;
    }
  // The implicit im2col operand over bf16-stored activations: C channels of L frames.
  const int64_t C = 6, T = 20, L = 3 * T, Kt = 3, R = 9;
  std::vector<float> x = tricky(C * L, 3), w = tricky(R * C * Kt, 4), gy = tricky(R * L, 5);
  for (int64_t l = 0; l < L; ++l) x[l] = std::bit_cast<float>(0x007fffffu);  // channel 0
  std::vector<uint16_t> x16(x.size());
  to_bf16_as_packed(x.data(), x16.data(), static_cast<int64_t>(x.size()));
  Im2colOperand im{x.data(), L, T, Kt, 2, 2};
  Im2colOperand im16{nullptr, L, T, Kt, 2, 2, x16.data()};
  for (bool tb : {false, true}) {
    // tb false: y (R, L) = w (R, C Kt) col; tb true: dw (R, C Kt) = gy (R, L) col^T.
    const int64_t n = tb ? C * Kt : L, kd = tb ? L : C * Kt;
    const std::vector<float>& A = tb ? gy : w;
    std::vector<float> c1(static_cast<size_t>(R * n), 0.f), c2 = c1, c3 = c1;
    gemm_im2col(tb, R, n, kd, 1.f, A.data(), kd, im, 0.f, c1.data(), n, Precision::bf16);
    gemm_im2col(tb, R, n, kd, 1.f, A.data(), kd, im16, 0.f, c2.data(), n, Precision::bf16);
    EXPECT_EQ(0, std::memcmp(c1.data(), c2.data(), 4 * c1.size())) << "im2col tb " << tb;
    // The fp32 kernel widens the stored copy: the fp32 product of the bf16 values.
    std::vector<float> xw(x.size());
    from_bf16(x16.data(), xw.data(), static_cast<int64_t>(x.size()));
    Im2colOperand imw{xw.data(), L, T, Kt, 2, 2};
    std::vector<float> c4 = c1;
    gemm_im2col(tb, R, n, kd, 1.f, A.data(), kd, im16, 0.f, c3.data(), n, Precision::fp32);
    gemm_im2col(tb, R, n, kd, 1.f, A.data(), kd, imw, 0.f, c4.data(), n, Precision::fp32);
    EXPECT_EQ(0, std::memcmp(c3.data(), c4.data(), 4 * c3.size())) << "fp32 im2col tb " << tb;
  }
}

}  // namespace
}  // namespace m2c::tensor
