// The autograd engine alone (no ops layer): toy ops built with make_result test accumulation,
// topological order, a 100,000-node chain (sort and destruction without stack overflow), graph
// release, retain_graph, NoGradGuard, detach, requires_grad propagation and zero_grad.
#include <gtest/gtest.h>

#include "m2c/autograd/var.h"
#include "m2c/base/error.h"

namespace m2c::autograd {
namespace {

// y = a * s (element-wise scale), dy/da = s.
Var scale(const Var& a, float s) {
  Tensor out = a.data().clone();
  for (int64_t i = 0; i < out.numel(); ++i) out.data()[i] *= s;
  return make_result(out, "scale", {a}, [s](const Tensor& g, std::span<const Var> in) {
    if (!in[0].requires_grad()) return;
    float* ga = grad_ref(in[0]).data();
    for (int64_t i = 0; i < g.numel(); ++i) ga[i] += s * g.data()[i];
  });
}

// y = a * b (same shapes).
Var times(const Var& a, const Var& b) {
  Tensor out = a.data().clone();
  for (int64_t i = 0; i < out.numel(); ++i) out.data()[i] *= b.data().data()[i];
  const Tensor ta = a.data(), tb = b.data();
  return make_result(out, "times", {a, b}, [ta, tb](const Tensor& g, std::span<const Var> in) {
    for (int k = 0; k < 2; ++k) {
      if (!in[k].requires_grad()) continue;
      float* gx = grad_ref(in[k]).data();
      const float* o = (k == 0 ? tb : ta).data();
      for (int64_t i = 0; i < g.numel(); ++i) gx[i] += g.data()[i] * o[i];
    }
  });
}

TEST(Autograd, LeafGradAndDiamondAccumulates) {
  Var x = Var::param(Tensor::from_vector({2}, {2.f, 3.f}), "x");
  // y = 2x * 3x = 6 x^2 -> dy/dx = 12 x; x is reached along two paths.
  Var y = times(scale(x, 2.f), scale(x, 3.f));
  EXPECT_TRUE(y.requires_grad());
  EXPECT_FALSE(y.is_leaf());
  y.backward(Tensor::ones({2}));
  EXPECT_EQ(x.grad().to_vector(), (std::vector<float>{24.f, 36.f}));
  // A second graph accumulates into the leaf until zero_grad.
  Var y2 = scale(x, 1.f);
  y2.backward(Tensor::ones({2}));
  EXPECT_EQ(x.grad().to_vector(), (std::vector<float>{25.f, 37.f}));
  x.zero_grad();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<float>{0.f, 0.f}));
}

TEST(Autograd, ScalarSeedAndShapeChecks) {
  Var x = Var::param(Tensor::scalar(4.f));
  Var y = scale(x, 0.5f);
  y.backward();
  EXPECT_EQ(x.grad().item(), 0.5f);
  Var v = Var::param(Tensor::ones({3}));
  EXPECT_THROW(scale(v, 1.f).backward(), Error);                   // needs grad_out
  EXPECT_THROW(scale(v, 1.f).backward(Tensor::ones({4})), Error);  // wrong shape
  EXPECT_THROW(accumulate_grad(v, Tensor::ones({2, 2})), Error);
  try {
    accumulate_grad(v, Tensor::ones({2, 2}));
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("(2, 2)"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("(3)"), std::string::npos) << e.what();
  }
}

TEST(Autograd, RequiresGradPropagationAndNoGrad) {
  Var c(Tensor::ones({2}));  // constant
  Var p = Var::param(Tensor::ones({2}));
  EXPECT_FALSE(scale(c, 2.f).requires_grad());
  EXPECT_TRUE(times(c, p).requires_grad());
  {
    NoGradGuard g;
    EXPECT_FALSE(grad_enabled());
    Var y = times(c, p);
    EXPECT_FALSE(y.requires_grad());
    EXPECT_EQ(y.node(), nullptr);
  }
  EXPECT_TRUE(grad_enabled());
  Var y = times(c, p);
  y.backward(Tensor::ones({2}));
  EXPECT_FALSE(c.grad().defined());  // constants get no grad
  EXPECT_TRUE(p.grad().defined());
}

TEST(Autograd, DetachCutsTheGraph) {
  Var x = Var::param(Tensor::from_vector({1}, {3.f}));
  Var d = scale(x, 2.f).detach();
  EXPECT_FALSE(d.requires_grad());
  EXPECT_TRUE(d.is_leaf());
  EXPECT_EQ(d.data().item(), 6.f);
  Var y = times(scale(x, 1.f), d);                  // d acts as a constant
  EXPECT_THROW(y.set_requires_grad(false), Error);  // not a leaf
  y.backward(Tensor::ones({1}));
  EXPECT_EQ(x.grad().item(), 6.f);
}

TEST(Autograd, GraphFreedAfterBackwardUnlessRetained) {
  Var x = Var::param(Tensor::ones({1}));
  Var y = scale(scale(x, 2.f), 3.f);
  EXPECT_EQ(graph_size(y), 2);
  y.backward(Tensor::ones({1}), /*retain_graph=*/true);
  EXPECT_EQ(graph_size(y), 2);
  y.backward(Tensor::ones({1}));
  EXPECT_EQ(x.grad().item(), 12.f);
  EXPECT_EQ(graph_size(y), 0);
  EXPECT_EQ(y.node(), nullptr);
  // Backpropagating again through the freed graph is an error, not a silent no-op.
  EXPECT_THROW(scale(y, 1.f).backward(Tensor::ones({1})), Error);
}

TEST(Autograd, HundredThousandNodeChain) {
  Var x = Var::param(Tensor::ones({1}));
  Var y = x;
  for (int i = 0; i < 100000; ++i) y = scale(y, 1.f);
  EXPECT_EQ(graph_size(y), 100000);
  y.backward(Tensor::ones({1}));
  EXPECT_EQ(x.grad().item(), 1.f);
  // A chain that is never backpropagated must also be destroyed without recursion.
  Var z = x;
  for (int i = 0; i < 200000; ++i) z = scale(z, 1.f);
  z = Var();
  SUCCEED();
}

TEST(Autograd, ClosuresDoNotKeepOutputsAlive) {
  std::weak_ptr<tensor::Storage> out_storage;
  Var x = Var::param(Tensor::ones({4}));
  {
    Var y = scale(x, 2.f);
    out_storage = y.data().storage();
  }
  EXPECT_TRUE(out_storage.expired());  // no cycle through the node
}

}  // namespace
}  // namespace m2c::autograd
