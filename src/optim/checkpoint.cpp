// Checkpoint save/load over safetensors: parameters by state-dict name, optimizer moments and
// steps, step/epoch, RNG streams and extra state under "state.", the config in the metadata.
#include "m2c/optim/checkpoint.h"

#include <cstring>

#include "m2c/base/error.h"

namespace m2c::optim {

namespace {

io::NdArray tensor_to_nd(const Tensor& t) { return io::make_f32(t.shape().vec(), t.data()); }

io::NdArray i64_scalar(int64_t v) {
  io::NdArray a;
  a.dtype = io::DType::kI64;
  a.bytes.resize(8);
  std::memcpy(a.bytes.data(), &v, 8);
  return a;
}

int64_t read_i64_scalar(const io::NdArray& a, const std::string& what) {
  M2C_CHECK(a.numel() == 1 && (a.dtype == io::DType::kI64 || a.dtype == io::DType::kI32),
            what, ": expected an integer scalar, got ", io::dtype_name(a.dtype), " ", a.shape_str());
  return a.to_i64()[0];
}

}  // namespace

io::NdArray rng_to_ndarray(const Rng& rng) {
  const Rng::State s = rng.state();
  uint64_t w[6] = {s.s[0], s.s[1], s.s[2], s.s[3], 0, s.has_cached ? 1u : 0u};
  std::memcpy(&w[4], &s.cached, 8);
  io::NdArray a;
  a.dtype = io::DType::kU64;
  a.shape = {6};
  a.bytes.resize(48);
  std::memcpy(a.bytes.data(), w, 48);
  return a;
}

void rng_from_ndarray(Rng& rng, const io::NdArray& a, const std::string& what) {
  M2C_CHECK(a.dtype == io::DType::kU64 && a.shape == std::vector<int64_t>{6}, what,
            ": expected U64 (6,), got ", io::dtype_name(a.dtype), " ", a.shape_str());
  uint64_t w[6];
  std::memcpy(w, a.bytes.data(), 48);
  Rng::State s;
  for (int i = 0; i < 4; ++i) s.s[i] = w[i];
  std::memcpy(&s.cached, &w[4], 8);
  M2C_CHECK(w[5] <= 1, what, ": bad cached-normal flag ", w[5]);
  s.has_cached = w[5] == 1;
  rng.set_state(s);
}

namespace {

io::Safetensors checkpoint_tensors(const ParamList& params, Adam* opt, const TrainState& ts,
                                   const io::Json& config) {
  io::Safetensors st;
  st.tensors = nn::state_dict(params);
  auto put = [&](const std::string& name, io::NdArray a) {
    M2C_CHECK(st.tensors.emplace(name, std::move(a)).second, "save_checkpoint: duplicate tensor name '",
              name, "'");
  };
  if (opt) {
    opt->visit_state([&](const std::string& n, Tensor& t) { put(n, tensor_to_nd(t)); },
                     [&](const std::string& n, int64_t& c) { put(n, i64_scalar(c)); });
  }
  put("state.step", i64_scalar(ts.step));
  put("state.epoch", i64_scalar(ts.epoch));
  for (const auto& [name, rng] : ts.rngs) {
    M2C_CHECK(rng, "save_checkpoint: rng '", name, "' is null");
    put("state.rng." + name, rng_to_ndarray(*rng));
  }
  for (const auto& [k, a] : ts.extra) put("state." + k, a);
  st.metadata["m2c.format"] = "checkpoint";
  st.metadata["m2c.version"] = M2C_VERSION;
  if (!config.is_null()) st.metadata["config"] = config.dump();
  return st;
}

}  // namespace

void save_checkpoint(const std::string& path, const ParamList& params, Adam* opt,
                     const TrainState& ts, const io::Json& config) {
  io::write_safetensors(path, checkpoint_tensors(params, opt, ts, config));
}

std::vector<uint8_t> checkpoint_bytes(const ParamList& params, Adam* opt, const TrainState& ts,
                                      const io::Json& config) {
  return io::serialize_safetensors(checkpoint_tensors(params, opt, ts, config));
}

io::Json load_checkpoint(const std::string& path, const ParamList& params, Adam* opt,
                         TrainState* ts, const CheckpointLoadOptions& lo) {
  io::Safetensors st = io::read_safetensors(path);
  // Everything the caller's objects expect, by name and shape.
  std::map<std::string, std::vector<int64_t>> want = nn::param_shapes(params);
  std::map<std::string, Tensor*> opt_tensors;
  std::map<std::string, int64_t*> opt_counters;
  if (opt) {
    opt->visit_state(
        [&](const std::string& n, Tensor& t) {
          want[n] = t.shape().vec();
          opt_tensors[n] = &t;
        },
        [&](const std::string& n, int64_t& c) {
          want[n] = {};
          opt_counters[n] = &c;
        });
  }
  if (ts) {
    want["state.step"] = {};
    want["state.epoch"] = {};
    for (const auto& [n, r] : ts->rngs) want["state.rng." + n] = {6};
  }
  io::NameCheckOptions c;
  c.ignore_prefixes = {"state."};  // unclaimed state goes to ts->extra
  if (!lo.strict) {
    c.allow_missing = true;
    c.allow_unexpected = true;
  }
  if (!lo.strict) {
    // Non-strict loads still require the training state they were asked to restore.
    std::map<std::string, std::vector<int64_t>> need;
    for (const auto& [n, s] : want)
      if (n.rfind("state.", 0) == 0) need[n] = s;
    io::NameCheckOptions cs;
    cs.allow_unexpected = true;
    io::check_tensor_names(st.tensors, need, path, cs);
  }
  io::check_tensor_names(st.tensors, want, path, c);

  auto what = [&](const std::string& n) { return str_cat("'", path, "' tensor '", n, "'"); };
  for (const auto& p : params) {
    auto it = st.tensors.find(p.name);
    if (it != st.tensors.end()) nn::copy_into(p.var.data(), it->second, what(p.name));
  }
  for (auto& [n, t] : opt_tensors) nn::copy_into(*t, st.tensors.at(n), what(n));
  for (auto& [n, cnt] : opt_counters) *cnt = read_i64_scalar(st.tensors.at(n), what(n));
  if (ts) {
    ts->step = read_i64_scalar(st.tensors.at("state.step"), what("state.step"));
    ts->epoch = read_i64_scalar(st.tensors.at("state.epoch"), what("state.epoch"));
    for (auto& [n, r] : ts->rngs) {
      M2C_CHECK(r, "load_checkpoint: rng '", n, "' is null");
      rng_from_ndarray(*r, st.tensors.at("state.rng." + n), what("state.rng." + n));
    }
    ts->extra.clear();
    for (auto& [n, a] : st.tensors) {
      if (n.rfind("state.", 0) != 0 || want.count(n)) continue;
      ts->extra.emplace(n.substr(6), std::move(a));
    }
  }
  auto cfg = st.metadata.find("config");
  if (cfg == st.metadata.end()) return io::Json();
  try {
    return io::Json::parse(cfg->second);
  } catch (const io::Json::exception&) {
    throw Error(str_cat("'", path, "': the config in the metadata is not valid JSON"));
  }
}

}  // namespace m2c::optim
