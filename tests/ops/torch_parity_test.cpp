// Parity with PyTorch: outputs and input gradients of the ops on fixed inputs, against goldens
// from tools/gen_ops_goldens.py (torch in float64, stored as float32; tests/data/ops/README.md).
// Tolerance: 1e-4 relative + 1e-5 absolute for every case (float32 kernels vs a float64
// reference on O(1) values; the absolute part covers entries that are ~0).
#include <gtest/gtest.h>

#include <functional>
#include <map>

#include "common/test_util.h"
#include "m2c/io/npy.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;

Tensor load(const std::string& c, const std::string& name) {
  return tensor::from_ndarray(io::read_npy(m2c::testing::test_data_file("ops/" + c + "." + name + ".npy")));
}
IndexTensor load_idx(const std::string& c, const std::string& name) {
  return tensor::index_from_ndarray(
      io::read_npy(m2c::testing::test_data_file("ops/" + c + "." + name + ".npy")));
}

std::vector<double> dvec(const Tensor& t) {
  const std::vector<float> v = t.to_vector();
  return {v.begin(), v.end()};
}

// Loads inputs `names` of case c, runs f, backprops dy, compares out and grad_<name>.
void check_case(const std::string& c, const std::vector<std::string>& names,
                const std::function<Var(In)>& f) {
  constexpr double kAtol = 1e-5, kRtol = 1e-4;
  std::vector<Var> in;
  for (const auto& n : names) in.push_back(Var::param(load(c, n)));
  Var y = f(in);
  const Tensor want = load(c, "out");
  ASSERT_EQ(y.numel(), want.numel()) << c;
  EXPECT_TRUE(m2c::testing::all_close(dvec(y.data()), dvec(want), kAtol, kRtol, c + " out"));
  Tensor dy = load(c, "dy").reshape(y.shape());
  y.backward(dy);
  for (size_t i = 0; i < names.size(); ++i)
    EXPECT_TRUE(m2c::testing::all_close(dvec(in[i].grad()), dvec(load(c, "grad_" + names[i])),
                                        kAtol, kRtol, c + " grad_" + names[i]));
}

TEST(TorchParity, Convolutions) {
  check_case("conv1d_k4s2p1", {"x", "w", "b"},
             [](In x) { return conv1d(x[0], x[1], x[2], {2, 1, 1}); });
  check_case("conv1d_k3d3p3", {"x", "w", "b"},
             [](In x) { return conv1d(x[0], x[1], x[2], {1, 3, 3}); });
  check_case("convt1d_k4s2p1", {"x", "w", "b"},
             [](In x) { return conv_transpose1d(x[0], x[1], x[2], {2, 1, 0, 1}); });
}

TEST(TorchParity, NormsActivationsSoftmax) {
  check_case("layer_norm", {"x", "w", "b"},
             [](In x) { return layer_norm(x[0], x[1], x[2], 1e-5f); });
  check_case("gelu", {"x"}, [](In x) { return gelu(x[0]); });
  check_case("softmax", {"x"}, [](In x) { return softmax(x[0]); });
  check_case("log_softmax", {"x"}, [](In x) { return log_softmax(x[0]); });
  check_case("linear", {"x", "w", "b"}, [](In x) { return linear(x[0], x[1], x[2]); });
}

TEST(TorchParity, Losses) {
  const IndexTensor t = load_idx("cross_entropy", "t");
  check_case("cross_entropy", {"x"}, [t](In x) { return cross_entropy(x[0], t, -100); });
  check_case("mse", {"a", "b"}, [](In x) { return mse_loss(x[0], x[1]); });
  check_case("l1", {"a", "b"}, [](In x) { return l1_loss(x[0], x[1]); });
}

TEST(TorchParity, EmbeddingAndAttention) {
  const IndexTensor ids = load_idx("embedding", "i");
  check_case("embedding", {"w"}, [ids](In x) { return embedding(x[0], ids); });
  const Tensor mask = block_causal_mask(4, 3);
  check_case("attention_block_causal", {"q", "k", "v"}, [mask](In x) {
    AttentionParams p;
    p.n_head = 4;
    return attention(x[0], x[1], x[2], mask, p);
  });
}

}  // namespace
}  // namespace m2c::ops
