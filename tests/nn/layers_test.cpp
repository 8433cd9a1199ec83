// nn layers against PyTorch goldens (tests/data/nn/layers.safetensors, tools/gen_torch_goldens.py):
// parameters are loaded BY STATE-DICT NAME (strict, so our names are PyTorch's), then the
// output, the input gradient and every parameter gradient of sum(dy * y) are compared.
//
// Tolerance (per name, scale-relative): |got - want| <= 1e-4 |want| + 1e-5 max|want|, i.e. 1e-4
// relative plus an absolute floor at 1e-5 of the tensor's scale for entries that cancel to ~0
// (float32 sums of up to ~200 terms differ in order from torch's). Measured worst errors are
// printed (RecordProperty) and were below 1e-6 of scale when written.
#include <gtest/gtest.h>

#include <cstring>

#include "golden_util.h"
#include "m2c/base/parallel.h"
#include "m2c/nn/layers.h"
#include "m2c/nn/transformer.h"
#include "m2c/ops/ops.h"

namespace m2c::nn {
namespace {

constexpr double kRtol = 1e-4;
constexpr double kAtolScale = 1e-5;

// Per-name exceptions. key.bias of attention: its exact gradient is ZERO (adding q.b_k to every score of
// a row leaves the softmax unchanged), so both sides are float32 round-off (~1e-7) and a
// scale-relative bound is meaningless; we require |got - want| <= 1e-6 absolute instead (the
// other gradients of these cases are O(0.1-1)).
bool exact_zero_grad(const std::string& name) {
  const std::string s = "key.bias";
  return name.size() >= s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0;
}

const io::Safetensors& layers() { return golden::file("layers.safetensors"); }

// Runs forward -> backward(dy) and checks output, grad.input (if x given) and grad.param.*.
template <bool x_is_index = false, class L, class F>
void check_case(const std::string& c, L& layer, F forward) {
  const auto& st = layers();
  ParamList ps = named_params(layer);
  golden::load_case_params(st, c, ps);
  Var x, y;
  if constexpr (x_is_index) {
    y = forward(layer, tensor::index_from_ndarray(golden::nd(st, c + ".input")));
  } else {
    x = Var(golden::tensor(st, c + ".input"), true);
    y = forward(layer, x);
  }
  const Tensor want_y = golden::tensor(st, c + ".output");
  ASSERT_EQ(y.shape(), want_y.shape()) << c;
  EXPECT_TRUE(golden::close(y.data().to_vector(), want_y.to_vector(), kRtol, kAtolScale, c + ".output"));
  y.backward(golden::tensor(st, c + ".dy"));
  double worst = golden::rel_err(y.data().to_vector(), want_y.to_vector());
  if constexpr (!x_is_index) {
    const auto want = golden::tensor(st, c + ".grad.input").to_vector();
    ASSERT_TRUE(x.grad().defined());
    EXPECT_TRUE(golden::close(x.grad().to_vector(), want, kRtol, kAtolScale, c + ".grad.input"));
    worst = std::max(worst, golden::rel_err(x.grad().to_vector(), want));
  }
  for (const auto& p : ps) {
    const auto want = golden::tensor(st, c + ".grad.param." + p.name).to_vector();
    ASSERT_TRUE(p.var.grad().defined()) << c << " " << p.name;
    if (exact_zero_grad(p.name)) {
      EXPECT_TRUE(m2c::testing::all_close(p.var.grad().to_vector(), want, 1e-6, 0.0,
                                          c + ".grad.param." + p.name));
      continue;
    }
    EXPECT_TRUE(golden::close(p.var.grad().to_vector(), want, kRtol, kAtolScale,
                              c + ".grad.param." + p.name));
    worst = std::max(worst, golden::rel_err(p.var.grad().to_vector(), want));
  }
  ::testing::Test::RecordProperty("worst_rel_err_" + c, std::to_string(worst));
  std::printf("[golden] %-14s worst |err|/max|want| = %.2e\n", c.c_str(), worst);
}

TEST(LayersGolden, Linear) {
  Rng rng(1);
  Linear l(5, 4, rng);
  check_case("linear", l, [](Linear& m, const Var& x) { return m.forward(x); });
  Linear nb(5, 4, rng, false);
  EXPECT_FALSE(nb.bias.defined());
  check_case("linear_nobias", nb, [](Linear& m, const Var& x) { return m.forward(x); });
}

TEST(LayersGolden, Embedding) {
  Rng rng(1);
  Embedding e({10, 4}, rng);
  check_case<true>("embedding", e, [](Embedding& m, const IndexTensor& i) { return m.forward(i); });
}

TEST(LayersGolden, LayerNorm) {
  LayerNorm ln(6);
  check_case("layernorm", ln, [](LayerNorm& m, const Var& x) { return m.forward(x); });
}

TEST(LayersGolden, Conv1d) {
  Rng rng(1);
  Conv1d a({3, 4, 3, 2, 1, 2, true}, rng);
  check_case("conv1d_a", a, [](Conv1d& m, const Var& x) { return m.forward(x); });
  Conv1d b({3, 5, 4, 2, 1, 1, true}, rng);
  check_case("conv1d_b", b, [](Conv1d& m, const Var& x) { return m.forward(x); });
  Conv1d c({4, 3, 3, 1, 3, 3, true}, rng);
  check_case("conv1d_c", c, [](Conv1d& m, const Var& x) { return m.forward(x); });
}

TEST(LayersGolden, ConvTranspose1d) {
  Rng rng(1);
  ConvTranspose1d a({3, 4, 4, 2, 1, 0, 1, true}, rng);
  check_case("convt_a", a, [](ConvTranspose1d& m, const Var& x) { return m.forward(x); });
  ConvTranspose1d b({3, 2, 3, 2, 1, 1, 1, false}, rng);
  check_case("convt_b", b, [](ConvTranspose1d& m, const Var& x) { return m.forward(x); });
}

TransformerBlockConfig tiny_cfg() {
  TransformerBlockConfig c;
  c.n_embd = 16;
  c.n_head = 4;
  c.attn_pdrop = 0.1f;  // dropout must be off in eval: the golden has none
  c.resid_pdrop = 0.1f;
  return c;
}

TEST(LayersGolden, AttentionWithTiledBlockCausalMask) {
  Rng rng(1);
  SelfAttention a(tiny_cfg(), rng);
  const Tensor mask = ops::block_causal_mask(4, 3);
  check_case("attention", a, [&](SelfAttention& m, const Var& x) {
    return m.forward(x, mask, ForwardCtx{false, nullptr});
  });
}

TEST(LayersGolden, PreLnBlock) {
  Rng rng(1);
  TransformerBlock b(tiny_cfg(), rng);
  const Tensor mask = ops::block_causal_mask(4, 3);
  check_case("block", b, [&](TransformerBlock& m, const Var& x) {
    return m.forward(x, mask, ForwardCtx{false, nullptr});
  });
}

// Two blocks in a std::vector member, named blocks.0 / blocks.1 as in nn.ModuleList.
struct Stack {
  std::vector<TransformerBlock> blocks;
  void visit_params(const ParamVisitor& v, std::string_view prefix) {
    for (size_t i = 0; i < blocks.size(); ++i) blocks[i].visit_params(v, index_name(prefix, "blocks", i));
  }
};

TEST(LayersGolden, TwoBlockTransformer) {
  Rng rng(1);
  Stack s;
  for (int i = 0; i < 2; ++i) s.blocks.emplace_back(tiny_cfg(), rng);
  const Tensor mask = ops::block_causal_mask(5, 3);
  // The caller's mask is exactly the golden's boolean one.
  const auto allowed = golden::nd(layers(), "transformer2.allowed");
  ASSERT_EQ(allowed.shape, (std::vector<int64_t>{15, 15}));
  const Tensor from_bool = ops::mask_from_bool(allowed.bytes, 15, 15);
  EXPECT_EQ(from_bool.to_vector(), mask.to_vector());
  check_case("transformer2", s, [&](Stack& m, const Var& x) {
    Var h = x;
    for (const auto& b : m.blocks) h = b.forward(h, mask, ForwardCtx{false, nullptr});
    return h;
  });
}

// Forward + backward of a block in training mode (dropout on) is bit-identical with 1 and 2
// threads (STYLE C14): what makes checkpoint resume and golden tests thread-count independent.
TEST(LayersDeterminism, BlockIsThreadCountIndependent) {
  auto run = [](int threads) {
    set_num_threads(threads);
    Rng rng(3);
    TransformerBlockConfig c = tiny_cfg();
    c.n_embd = 64;
    TransformerBlock b(c, rng);
    Var x(Tensor::randn({4, 30, 64}, rng), true);
    Rng drop(9);
    Var y = b.forward(x, ops::block_causal_mask(10, 3), ForwardCtx{true, &drop});
    y.backward(Tensor::randn(y.shape(), rng));
    std::vector<float> out = y.data().to_vector();
    for (float g : x.grad().to_vector()) out.push_back(g);
    for (const auto& p : named_params(b))
      for (float g : p.var.grad().to_vector()) out.push_back(g);
    return out;
  };
  const int saved = num_threads();
  const auto a = run(1), b = run(2);
  set_num_threads(saved);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_TRUE(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

TEST(LayersNames, BlockNamesArePyTorchStateDictNames) {
  Rng rng(1);
  TransformerBlock b(tiny_cfg(), rng);
  std::vector<std::string> names;
  for (const auto& p : named_params(b, "blocks.2")) names.push_back(p.name);
  const std::vector<std::string> want = {
      "blocks.2.ln1.weight",        "blocks.2.ln1.bias",         "blocks.2.ln2.weight",
      "blocks.2.ln2.bias",          "blocks.2.attn.key.weight",  "blocks.2.attn.key.bias",
      "blocks.2.attn.query.weight", "blocks.2.attn.query.bias",  "blocks.2.attn.value.weight",
      "blocks.2.attn.value.bias",   "blocks.2.attn.proj.weight", "blocks.2.attn.proj.bias",
      "blocks.2.mlp.0.weight",      "blocks.2.mlp.0.bias",       "blocks.2.mlp.2.weight",
      "blocks.2.mlp.2.bias"};
  EXPECT_EQ(names, want);
  // 12 C^2 + 13 C parameters (C = 16): the torch module's numel sum from the golden.
  int64_t torch_numel = 0;
  for (const auto& [n, a] : golden::state_dict_of(layers(), "block").tensors) torch_numel += a.numel();
  EXPECT_EQ(param_count(b), torch_numel);
  EXPECT_EQ(param_count(b), 12 * 16 * 16 + 13 * 16);
}

TEST(LayersNames, StrictLoadListsBadNames) {
  Rng rng(1);
  Linear l(5, 4, rng);
  // The layernorm case's state dict has the right names but the wrong shapes for a Linear(5,4).
  try {
    golden::load_case_params(layers(), "layernorm", named_params(l));
    ADD_FAILURE();
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("mis-shaped: [bias file (6,) model (4,), weight file (6,) model (4, 5)]"),
              std::string::npos) << m;
  }
  Linear nb(5, 4, rng, false);
  try {
    golden::load_case_params(layers(), "linear", named_params(nb));
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("1 unexpected: [bias]"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace m2c::nn
