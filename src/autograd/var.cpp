// The autograd engine: Var, result recording, grad accumulation, iterative backward, NoGradGuard.
#include "m2c/autograd/var.h"

#include <unordered_set>
#include <utility>

#include "m2c/base/error.h"

namespace m2c::autograd {

namespace {
thread_local bool g_grad_enabled = true;
}  // namespace

bool grad_enabled() { return g_grad_enabled; }
NoGradGuard::NoGradGuard() : prev_(g_grad_enabled) { g_grad_enabled = false; }
NoGradGuard::~NoGradGuard() { g_grad_enabled = prev_; }

// Destroying the head of a long chain would recurse VarImpl -> Node -> Var -> VarImpl ... once per
// node and overflow the stack. Instead, a node we solely own has its closure dropped and the
// nodes of the inputs we solely own moved onto an explicit stack before it dies.
VarImpl::~VarImpl() {
  if (!node) return;
  std::vector<std::shared_ptr<Node>> stack;
  stack.push_back(std::move(node));
  while (!stack.empty()) {
    std::shared_ptr<Node> n = std::move(stack.back());
    stack.pop_back();
    if (n.use_count() != 1) continue;  // shared with another owner: just drop our reference
    n->backward = nullptr;
    for (Var& in : n->inputs) {
      if (in.p_ && in.p_.use_count() == 1 && in.p_->node) stack.push_back(std::move(in.p_->node));
    }
  }  // each n dies here with inputs that no longer own nodes: no recursion
}

Var::Var(Tensor data, bool requires_grad) : p_(std::make_shared<VarImpl>()) {
  p_->data = std::move(data);
  p_->requires_grad = requires_grad;
  p_->handles.store(1, std::memory_order_relaxed);
}

// The last user handle of an op result that graph edges still refer to: its value is no longer
// reachable by anyone but the graph, which never reads it (closures keep what they saved).
void Var::release() noexcept {
  if (!p_ || edge_) return;
  if (p_->handles.fetch_sub(1, std::memory_order_acq_rel) == 1 && p_->node && p_.use_count() > 1 &&
      p_->data.defined()) {
    p_->released_shape = p_->data.shape();
    p_->data = Tensor();
  }
}

void Var::make_edge() noexcept {
  if (!p_ || edge_) return;
  release();
  edge_ = true;
}

Var Var::param(Tensor data, std::string name) {
  Var v(std::move(data), true);
  v.p_->name = std::move(name);
  return v;
}

void Var::set_requires_grad(bool on) {
  M2C_CHECK(p_, "set_requires_grad: undefined Var");
  M2C_CHECK(!p_->node, "set_requires_grad: only leaves can change requires_grad (op result of '",
            p_->node->op, "')");
  p_->requires_grad = on;
}

Var Var::detach() const {
  M2C_CHECK(p_, "detach: undefined Var");
  return Var(p_->data, false);
}

void Var::zero_grad() const {
  if (p_ && p_->grad.defined()) p_->grad.fill(0.f);
}

const Tensor& grad_ref(const Var& v) {
  VarImpl* p = v.impl();
  if (!p->grad.defined()) p->grad = Tensor::zeros(p->value_shape());
  return p->grad;
}

GradSlot grad_slot(const Var& v) {
  VarImpl* p = v.impl();
  if (p->grad.defined()) return {p->grad.data(), false};
  p->grad = Tensor::empty(p->value_shape());
  return {p->grad.data(), true};
}

void accumulate_grad(const Var& v, const Tensor& g) {
  VarImpl* p = v.impl();
  M2C_CHECK(g.shape() == p->value_shape(), "accumulate_grad: gradient shape ", g.shape().str(),
            " does not match value shape ", p->value_shape().str(), p->name.empty() ? "" : " of '",
            p->name, p->name.empty() ? "" : "'");
  if (!p->grad.defined()) {
    p->grad = g.clone();  // == zero-fill + add
  } else {
    p->grad.add_(g);
  }
}

Var make_result(Tensor out, const char* op, std::vector<Var> inputs, BackwardFn backward) {
  bool any = false;
  if (g_grad_enabled) {
    for (const Var& in : inputs) any = any || in.requires_grad();
  }
  Var r(std::move(out), any);
  if (any) {
    auto node = std::make_shared<Node>();
    node->op = op;
    node->inputs = std::move(inputs);
    for (Var& in : node->inputs) in.make_edge();
    node->backward = std::move(backward);
    r.impl()->node = std::move(node);
  }
  return r;
}

void Var::backward(const Tensor& grad_out, bool retain_graph) const {
  M2C_CHECK(p_, "backward: undefined Var");
  M2C_CHECK(p_->requires_grad, "backward: this Var does not require grad (no graph recorded)");
  Tensor seed;
  if (!grad_out.defined()) {
    M2C_CHECK(p_->data.numel() == 1,
              "backward: implicit gradient needs a single-element output, "
              "got shape ",
              p_->data.shape().str());
    seed = Tensor::ones(p_->data.shape());
  } else {
    M2C_CHECK(grad_out.shape() == p_->data.shape(), "backward: grad_out shape ",
              grad_out.shape().str(), " vs output shape ", p_->data.shape().str());
    seed = grad_out;
  }

  // Iterative post-order DFS over non-leaf Vars: `order` ends in topological order (inputs
  // before consumers). Each Var is visited once.
  std::vector<Var> order;
  std::unordered_set<const VarImpl*> visited;
  std::vector<std::pair<VarImpl*, size_t>> stack;
  if (p_->node) {
    stack.emplace_back(p_.get(), 0);
    visited.insert(p_.get());
  }
  std::vector<Var> handle_stack;  // Var handles parallel to `stack`, moved to `order` at post-visit
  handle_stack.push_back(*this);
  while (!stack.empty()) {
    auto& [v, idx] = stack.back();
    Node& n = *v->node;
    if (idx < n.inputs.size()) {
      const Var& in = n.inputs[idx++];
      VarImpl* c = in.p_.get();
      M2C_CHECK(!(c && c->graph_freed && c->requires_grad), "backward: an input of '", n.op,
                "' is the result of a graph that an earlier "
                "backward() already freed (pass retain_graph = true to the first call)");
      if (c && c->node && c->requires_grad && visited.insert(c).second) {
        stack.emplace_back(c, 0);
        handle_stack.push_back(in);
      }
    } else {
      order.push_back(std::move(handle_stack.back()));
      handle_stack.pop_back();
      stack.pop_back();
    }
  }

  accumulate_grad(*this, seed);
  for (size_t i = order.size(); i-- > 0;) {
    VarImpl* v = order[i].p_.get();
    std::shared_ptr<Node> node = v->node;
    if (v->grad.defined() && node->backward) {
      node->backward(v->grad, std::span<const Var>(node->inputs));
    }
    v->grad = Tensor();  // non-leaf grads are not kept
    if (!retain_graph) {
      v->node.reset();
      v->graph_freed = true;
    }
    order[i] = Var();  // release what only the graph needed
  }
}

int64_t graph_size(const Var& v) {
  if (!v.defined() || !v.node()) return 0;
  std::unordered_set<const Node*> seen;
  std::vector<const Node*> stack{v.node().get()};
  seen.insert(v.node().get());
  while (!stack.empty()) {
    const Node* n = stack.back();
    stack.pop_back();
    for (const Var& in : n->inputs) {
      const Node* c = in.defined() ? in.node().get() : nullptr;
      if (c && seen.insert(c).second) stack.push_back(c);
    }
  }
  return static_cast<int64_t>(seen.size());
}

}  // namespace m2c::autograd
