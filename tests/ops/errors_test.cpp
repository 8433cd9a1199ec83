// Bad shapes raise m2c::Error whose message names the op and both shapes.
#include <gtest/gtest.h>

#include "m2c/base/error.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

// Expects f to throw m2c::Error whose message contains every one of `parts`.
void expect_error(const std::function<void()>& f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no error; expected one mentioning " << parts[0];
  } catch (const Error& e) {
    const std::string msg = e.what();
    for (const auto& p : parts)
      EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  }
}

Var z(const Shape& s) { return Var(Tensor::zeros(s)); }

TEST(Errors, ShapeMismatchesNameOpAndShapes) {
  expect_error([] { add(z({2, 3}), z({4, 3})); }, {"add", "(2, 3)", "(4, 3)"});
  expect_error([] { mul(z({2, 3}), z({2})); }, {"mul", "(2, 3)", "(2)"});
  expect_error([] { matmul(z({2, 3}), z({4, 5})); }, {"matmul", "(2, 3)", "(4, 5)"});
  expect_error([] { matmul(z({2, 2, 3}), z({3, 3, 5})); }, {"matmul", "(2, 2, 3)", "(3, 3, 5)"});
  expect_error([] { linear(z({2, 3}), z({4, 5}), Var()); }, {"linear", "(2, 3)", "(4, 5)"});
  expect_error([] { mse_loss(z({2, 3}), z({3, 2})); }, {"mse_loss", "(2, 3)", "(3, 2)"});
  expect_error([] { l1_loss(z({2}), z({3})); }, {"l1_loss", "(2)", "(3)"});
  expect_error([] { layer_norm(z({2, 8}), z({7}), Var()); }, {"layer_norm", "(7)", "(2, 8)"});
  expect_error([] { concat({z({2, 3}), z({3, 4})}, 0); }, {"concat", "(2, 3)", "(3, 4)"});
  expect_error(
      [] {
        conv1d(z({1, 3, 10}), z({4, 2, 3}), Var());
      },
      {"conv1d", "(1, 3, 10)", "(4, 2, 3)"});
  expect_error(
      [] {
        conv_transpose1d(z({1, 3, 10}), z({2, 4, 3}), Var());
      },
      {"conv_transpose1d", "(1, 3, 10)", "(2, 4, 3)"});
  expect_error(  // (C, N, T): the channel axis is 0
      [] {
        conv1d(z({1, 3, 10}), z({4, 3, 3}), Var(), {1, 0, 1, ConvLayout::kCNT});
      },
      {"conv1d", "(1, 3, 10)", "1 channels", "(4, 3, 3)"});
  expect_error(
      [] {
        attention(z({1, 4, 8}), z({1, 5, 8}), z({1, 4, 8}), Tensor(), {});
      },
      {"attention", "(1, 5, 8)", "(1, 4, 8)"});
  expect_error(
      [] {
        attention(z({1, 4, 8}), z({1, 4, 8}), z({1, 4, 8}), Tensor::zeros({4, 5}), {});
      },
      {"attention", "(4, 5)", "(4, 4)"});
  expect_error(
      [] {
        cross_entropy(z({3, 5}), IndexTensor({4}, 0));
      },
      {"cross_entropy", "(3, 5)", "(4)"});
  expect_error(
      [] {
        cross_entropy(z({2, 5}), IndexTensor({2}, {1, 5}));
      },
      {"cross_entropy", "5", "[0, 5)"});
  expect_error(
      [] {
        embedding(z({4, 3}), IndexTensor({2}, {1, 4}));
      },
      {"embedding", "4", "(4, 3)"});
  expect_error([] { vector_quantize(z({3, 4}), Tensor::zeros({8, 5})); }, {"(3, 4)", "(8, 5)"});
  expect_error([] { reshape(z({2, 3}), {4, 2}); }, {"reshape", "(2, 3)", "(4, 2)"});
  expect_error([] { slice(z({2, 3}), 1, 2, 5); }, {"slice", "(2, 3)"});
  expect_error([] { sum(z({2, 3}), 2); }, {"sum", "axis 2", "(2, 3)"});
  expect_error([] { permute(z({2, 3}), {0, 0}); }, {"permute", "(2, 3)"});
}

}  // namespace
}  // namespace m2c::ops
