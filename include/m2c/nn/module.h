// The parameter visitor and the minimal Module of m2c's layers (STYLE C8, C9).
//
// A layer is a plain struct: a Config, named Var members, forward(), and
//   void visit_params(const ParamVisitor& v, std::string_view prefix);
// which calls v(join_name(prefix, "<member>"), member) for each parameter and recurses into child
// layers with join_name(prefix, "<child>"). Names are exactly PyTorch's state-dict names
// ("blocks.2.attn.query.weight"). Buffers that belong in a state dict (e.g. an EMA codebook) are
// visited too, as Vars with requires_grad() false: optimizers and clipping skip them, checkpoints
// save them. This ONE enumeration drives zero_grad, optimizer state, grad-norm clipping,
// checkpoint save/load, param_count and golden-test lookup.
//
// Randomness and train/eval: layers that need them (Dropout, attention, blocks) take a
// ForwardCtx {training, rng}; the top-level model derives from Module (a train()/eval() flag,
// nothing else) and builds the ctx. All randomness goes through the explicit Rng (STYLE C14).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/base/error.h"
#include "m2c/base/rng.h"

namespace m2c::nn {

using autograd::Var;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

// name: full dotted name; v: the parameter (a handle: keep it, never re-point it).
using ParamVisitor = std::function<void(const std::string& name, Var& v)>;

// "a.b" + "c" -> "a.b.c"; "" + "c" -> "c".
std::string join_name(std::string_view prefix, std::string_view name);
// The prefix of element i of a std::vector<Layer> member: join_name(prefix, "blocks") + ".i".
std::string index_name(std::string_view prefix, std::string_view member, size_t i);

// Per-forward settings for layers with train/eval behaviour. rng is required when training with
// dropout > 0 (each dropout call draws one key from it).
struct ForwardCtx {
  bool training = false;
  Rng* rng = nullptr;
  // Global index of the batch's first sample when the batch is a data-parallel shard (dist):
  // dropout counters are offset by it, so a shard drops what the whole batch would.
  int64_t sample0 = 0;
};

// The optional base of a top-level model: a train()/eval() flag, never a container.
class Module {
 public:
  void train(bool on = true) { training_ = on; }
  void eval() { training_ = false; }
  bool training() const { return training_; }
  ForwardCtx ctx(Rng& rng) const { return {training_, &rng}; }

 private:
  bool training_ = true;
};

struct NamedParam {
  std::string name;
  Var var;
};
using ParamList = std::vector<NamedParam>;

// Every (name, Var) of m in visiting order; throws on a duplicate name.
template <class M>
ParamList named_params(M& m, std::string_view prefix = "");
// Just the trainable ones (requires_grad).
ParamList trainable(const ParamList& ps);
// Number of scalars (trainable only by default).
int64_t param_count(const ParamList& ps, bool trainable_only = true);
// Zero-fills every existing grad (keeps its storage; STYLE C3).
void zero_grad(const ParamList& ps);
// name -> shape, for strict loads.
std::map<std::string, std::vector<int64_t>> param_shapes(const ParamList& ps);

template <class M>
int64_t param_count(M& m) { return param_count(named_params(m)); }
template <class M>
void zero_grad(M& m) { zero_grad(named_params(m)); }

// ---- PyTorch's default initialisations (distribution equality with torch, drawn from Rng) ----
// U(lo, hi) in place.
void init_uniform_(const Var& v, float lo, float hi, Rng& rng);
void init_normal_(const Var& v, float mean, float stddev, Rng& rng);
void init_constant_(const Var& v, float value);
// kaiming_uniform_(a = sqrt 5) = U(-1/sqrt(fan_in), 1/sqrt(fan_in)), also PyTorch's bias bound.
float default_bound(int64_t fan_in);
// A new trainable leaf of `shape` drawn U(-bound, bound).
Var uniform_param(const Shape& shape, float bound, Rng& rng);

template <class M>
ParamList named_params(M& m, std::string_view prefix) {
  ParamList out;
  std::map<std::string, int> seen;
  m.visit_params(
      [&](const std::string& name, Var& v) {
        M2C_CHECK(v.defined(), "named_params: parameter '", name, "' is undefined");
        M2C_CHECK(seen.emplace(name, 1).second, "named_params: duplicate parameter name '", name, "'");
        out.push_back({name, v});
      },
      prefix);
  return out;
}

}  // namespace m2c::nn
