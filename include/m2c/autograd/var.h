// Reverse-mode autograd over Tensors (STYLE C1-C4): Var wraps a Tensor with gradient state; an op
// result records a Node {op name, input Vars, backward closure}. Kernels never see Var.
//
// Contracts:
// - A backward closure receives the output gradient and the node's inputs; it ACCUMULATES (+=)
//   into inputs[i]'s grad through grad_ref() (which zero-fills on first touch), grad_slot() (a
//   kernel that writes every element assigns on first touch instead) or accumulate_grad(), and
//   skips inputs whose requires_grad() is false. Closures capture only the
//   Tensors they need — never a Var (the inputs arrive as an argument), so no shared_ptr cycles.
// - backward() sorts the graph iteratively (explicit stack; a 100,000-node chain is fine), runs
//   each node once in reverse topological order, then frees every closure, saved tensor and
//   non-leaf grad unless retain_graph. Leaf grads accumulate across backward() calls until
//   zero_grad().
// - Memory (as PyTorch): a graph edge (a Node's input) does not keep its Var's value alive. When
//   the last user-held Var handle of an op result goes away, its data is released and only the
//   tensors the closures saved remain; inputs arrive at closures with their shape, requires_grad
//   and grad, never their data.
// - NoGradGuard (thread-local) disables recording: ops return plain Vars without nodes.
// - A result requires grad iff grad mode is on and some input requires grad.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "m2c/tensor/tensor.h"

namespace m2c::autograd {

using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

class Var;
struct Node;
using BackwardFn = std::function<void(const Tensor& gout, std::span<const Var> inputs)>;

struct VarImpl {
  Tensor data;  // released (undefined) once only graph edges refer to an op result
  Tensor grad;  // undefined until first touched by backward
  bool requires_grad = false;
  std::shared_ptr<Node> node;  // null for leaves
  bool graph_freed = false;    // an op result whose node backward() already released
  std::string name;
  std::atomic<int32_t> handles{0};  // user-held Var handles (graph edges are not counted)
  Shape released_shape;             // data's shape after its release (for the gradient)
  ~VarImpl();                       // releases long graphs iteratively (no deep recursion)
  const Shape& value_shape() const { return data.defined() ? data.shape() : released_shape; }
};

class Var {
 public:
  Var() = default;  // undefined
  explicit Var(Tensor data, bool requires_grad = false);
  Var(const Var& o) : p_(o.p_) { acquire(); }
  Var(Var&& o) noexcept : p_(std::move(o.p_)), edge_(o.edge_) { o.edge_ = false; }
  Var& operator=(const Var& o) {
    if (this != &o) {
      Var t(o);
      swap(t);
    }
    return *this;
  }
  Var& operator=(Var&& o) noexcept {
    if (this != &o) {
      release();
      p_ = std::move(o.p_);
      edge_ = o.edge_;
      o.edge_ = false;
    }
    return *this;
  }
  ~Var() { release(); }
  void swap(Var& o) noexcept {
    std::swap(p_, o.p_);
    std::swap(edge_, o.edge_);
  }
  // A named leaf that requires grad (a parameter).
  static Var param(Tensor data, std::string name = {});

  bool defined() const { return p_ != nullptr; }
  const Tensor& data() const { return p_->data; }
  Tensor& data() { return p_->data; }
  const Shape& shape() const { return p_->data.shape(); }
  int ndim() const { return p_->data.ndim(); }
  int64_t dim(int i) const { return p_->data.dim(i); }
  int64_t numel() const { return p_->data.numel(); }
  float item() const { return p_->data.item(); }

  // The gradient (undefined if backward never reached this Var).
  const Tensor& grad() const { return p_->grad; }
  bool requires_grad() const { return p_ && p_->requires_grad; }
  void set_requires_grad(bool on);  // leaves only
  bool is_leaf() const { return !p_->node; }
  const std::shared_ptr<Node>& node() const { return p_->node; }
  const std::string& name() const { return p_->name; }
  void set_name(std::string name) { p_->name = std::move(name); }

  // A new leaf sharing this Var's data, with no grad and no history.
  Var detach() const;
  // Backpropagates from this Var. grad_out undefined => this must have numel 1, seed 1.
  // Otherwise grad_out must have this Var's shape.
  void backward(const Tensor& grad_out = {}, bool retain_graph = false) const;
  // Fills the grad with zeros if it exists (keeps its storage).
  void zero_grad() const;

  VarImpl* impl() const { return p_.get(); }
  bool same(const Var& o) const { return p_ == o.p_; }

 private:
  friend struct VarImpl;  // iterative release of long chains
  friend Var make_result(Tensor out, const char* op, std::vector<Var> inputs, BackwardFn backward);
  void acquire() {
    if (p_) p_->handles.fetch_add(1, std::memory_order_relaxed);
  }
  void release() noexcept;
  void make_edge() noexcept;  // turn this handle into an uncounted graph edge

  std::shared_ptr<VarImpl> p_;
  bool edge_ = false;  // held by a Node as an input: does not keep the value alive
};

struct Node {
  const char* op = "";
  std::vector<Var> inputs;
  BackwardFn backward;
};

// Builds an op result. Records a Node only if grad mode is on and some input requires grad;
// otherwise returns a plain Var(out) and drops `backward`. `op` must be a string literal.
Var make_result(Tensor out, const char* op, std::vector<Var> inputs, BackwardFn backward);

// The grad of v, allocated and zero-filled on first touch; for kernels that += into it.
const Tensor& grad_ref(const Var& v);
// The grad of v for a kernel that writes every element: `fresh` when v had no grad yet (then the
// memory is uninitialised and the kernel assigns 0 + v, the bits that adding to zeros gives, -0
// becoming +0; a GEMM with beta 0 does that already, its sums starting from +0), else the kernel
// accumulates into it as into grad_ref(v). Saves grad_ref's zero-fill and the read of the zeros.
struct GradSlot {
  float* data;
  bool fresh;
};
GradSlot grad_slot(const Var& v);
// v.grad += g; g must have v's shape (throws naming both shapes otherwise).
void accumulate_grad(const Var& v, const Tensor& g);

// Grad mode (thread-local; on by default).
bool grad_enabled();
class NoGradGuard {
 public:
  NoGradGuard();
  ~NoGradGuard();
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool prev_;
};

// Number of nodes in the graph below v (iterative; for tests and diagnostics).
int64_t graph_size(const Var& v);

}  // namespace m2c::autograd
