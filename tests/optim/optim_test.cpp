// Adam / AdamW, clip_grad_norm and LR schedules against PyTorch (tests/data/nn/optim.safetensors
// and schedules.safetensors, written by tools/gen_torch_goldens.py).
//
// Tolerances, per case:
// - schedules: 1e-12 relative (both are double closed forms; torch's chained updates agree to
//   round-off);
// - clip: total norm 1e-6 relative (torch sums float32 norms, we sum in double);
// - Adam fed torch's own gradients: params 1e-5 relative + 1e-6 of scale (only float32 rounding
//   differs, the update is element-wise);
// - end-to-end (our forward/backward + clip + Adam, 10 steps): params and loss 1e-4 relative,
//   the issue's bound (gradients differ at 1e-7, Adam's m/sqrt(v) amplifies little here).
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <vector>

#include "m2c/base/parallel.h"
#include "m2c/io/config.h"
#include "m2c/nn/layers.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"
#include "nn/golden_util.h"

namespace m2c::optim {
namespace {

namespace golden = m2c::nn::golden;
using nn::Linear;
using nn::ParamList;
using nn::ParamVisitor;
using nn::Var;

const io::Safetensors& optim_file() { return golden::file("optim.safetensors"); }

TEST(Schedules, MultiStepMatchesTorch) {
  const auto& st = golden::file("schedules.safetensors");
  const auto want = golden::nd(st, "multistep.lr").to_f64();
  const auto p = golden::nd(st, "multistep.params").to_f64();
  std::vector<int> ms;
  for (int64_t m : golden::nd(st, "multistep.milestones").to_i64()) ms.push_back(int(m));
  LrScheduleConfig cfg;
  cfg.kind = "multistep";
  cfg.milestones = ms;
  cfg.gamma = p[1];
  for (size_t t = 0; t < want.size(); ++t) {
    EXPECT_NEAR(multistep_lr(p[0], ms, p[1], int64_t(t)), want[t], 1e-12 * want[t]) << t;
    EXPECT_EQ(scheduled_lr(cfg, p[0], int64_t(t)), multistep_lr(p[0], ms, p[1], int64_t(t)));
  }
  EXPECT_THROW(multistep_lr(1.0, {5, 3}, 0.1, 0), Error);
}

TEST(Schedules, WarmupCosineMatchesTorchSequentialLR) {
  const auto& st = golden::file("schedules.safetensors");
  const auto want = golden::nd(st, "warmup_cosine.lr").to_f64();
  const auto p = golden::nd(st, "warmup_cosine.params").to_f64();  // base, sf, warmup, total, eta_min
  LrScheduleConfig cfg;
  cfg.kind = "warmup_cosine";
  cfg.start_factor = p[1];
  cfg.warmup = int(p[2]);
  cfg.total = int(p[3]);
  cfg.eta_min = p[4];
  for (size_t t = 0; t < want.size(); ++t)
    EXPECT_NEAR(scheduled_lr(cfg, p[0], int64_t(t)), want[t], 1e-12 * want[t]) << t;
  EXPECT_EQ(scheduled_lr(cfg, p[0], 1000), p[4]);  // held at eta_min after the end
  cfg.kind = "cosine";
  EXPECT_THROW(scheduled_lr(cfg, 1.0, 0), Error);
}

// The golden MLP 6 -> 8 (tanh) -> 3 with PyTorch names fc1.*, fc2.*.
struct Mlp {
  Linear fc1, fc2;
  explicit Mlp(Rng& rng) : fc1(6, 8, rng), fc2(8, 3, rng) {}
  Var forward(const Var& x) const { return fc2.forward(ops::tanh(fc1.forward(x))); }
  void visit_params(const ParamVisitor& v, std::string_view prefix) {
    fc1.visit_params(v, nn::join_name(prefix, "fc1"));
    fc2.visit_params(v, nn::join_name(prefix, "fc2"));
  }
};

struct Case {
  AdamConfig cfg;
  std::vector<int> milestones;
  double gamma = 0, max_norm = 0;
};

Case load_case(const std::string& name) {
  const auto c = golden::nd(optim_file(), name + ".config").to_f64();
  Case k;
  k.cfg.kind = name;
  k.cfg.lr = c[0];
  k.cfg.beta1 = c[1];
  k.cfg.beta2 = c[2];
  k.cfg.eps = c[3];
  k.cfg.weight_decay = c[4];
  k.gamma = c[5];
  k.max_norm = c[6];
  for (int64_t m : golden::nd(optim_file(), name + ".milestones").to_i64()) k.milestones.push_back(int(m));
  return k;
}

io::Safetensors init_state_dict() {
  io::Safetensors out;
  for (const auto& [n, a] : optim_file().tensors)
    if (n.rfind("init.", 0) == 0) out.tensors[n.substr(5)] = a;
  return out;
}

void run_trajectory(const std::string& name, bool torch_grads) {
  const Case k = load_case(name);
  Rng rng(0);
  Mlp m(rng);
  const ParamList ps = nn::named_params(m);
  nn::load_state_dict(init_state_dict().tensors, "init", ps);
  Adam opt(ps, k.cfg);
  const Var x(golden::tensor(optim_file(), "x"));
  const Var y(golden::tensor(optim_file(), "y"));
  double worst = 0;
  for (int step = 1; step <= 10; ++step) {
    const std::string pre = str_cat(name, ".step", step, ".");
    opt.zero_grad();
    if (torch_grads) {
      for (const auto& p : ps) autograd::grad_ref(p.var).copy_from(golden::tensor(optim_file(), pre + "grad." + p.name));
    } else {
      const Var loss = ops::mse_loss(m.forward(x), y);
      const double want_loss = golden::nd(optim_file(), pre + "loss").to_f64()[0];
      EXPECT_NEAR(loss.item(), want_loss, 1e-4 * std::fabs(want_loss)) << pre;
      loss.backward();
      for (const auto& p : ps)
        EXPECT_TRUE(golden::close(p.var.grad().to_vector(), golden::tensor(optim_file(), pre + "grad." + p.name).to_vector(),
                                  1e-4, 1e-5, pre + "grad." + p.name));
    }
    const double norm = clip_grad_norm(ps, k.max_norm);
    const double want_norm = golden::nd(optim_file(), pre + "grad_norm").to_f64()[0];
    EXPECT_NEAR(norm, want_norm, (torch_grads ? 1e-6 : 1e-4) * want_norm) << pre;
    const double lr = multistep_lr(k.cfg.lr, k.milestones, k.gamma, step - 1);
    EXPECT_NEAR(lr, golden::nd(optim_file(), pre + "lr").to_f64()[0], 1e-15) << pre;
    opt.set_lr(lr);
    opt.step();
    for (const auto& p : ps) {
      const auto want = golden::tensor(optim_file(), pre + "param." + p.name).to_vector();
      const auto got = p.var.data().to_vector();
      const double rtol = torch_grads ? 1e-5 : 1e-4, atol = torch_grads ? 1e-6 : 1e-5;
      EXPECT_TRUE(golden::close(got, want, rtol, atol, pre + "param." + p.name));
      worst = std::max(worst, golden::rel_err(got, want));
    }
  }
  // Final moments, by the optimizer's state names.
  opt.visit_state(
      [&](const std::string& n, Tensor& t) {
        const std::string param = n.substr(6, n.rfind('.') - 6);
        const std::string kind = n.substr(n.rfind('.') + 1);
        const auto want = golden::tensor(optim_file(), str_cat(name, ".final.", kind, ".", param)).to_vector();
        EXPECT_TRUE(golden::close(t.to_vector(), want, torch_grads ? 1e-5 : 1e-4, 1e-5, n));
      },
      [&](const std::string& n, int64_t& c) { EXPECT_EQ(c, 10) << n; });
  std::printf("[golden] %s %s: worst param |err|/max|want| over 10 steps = %.2e\n", name.c_str(),
              torch_grads ? "(torch grads)" : "(end-to-end)", worst);
}

TEST(AdamGolden, AdamWithL2AndClipOnTorchGrads) { run_trajectory("adam", true); }
TEST(AdamGolden, AdamWWithClipOnTorchGrads) { run_trajectory("adamw", true); }
TEST(AdamGolden, AdamEndToEnd) { run_trajectory("adam", false); }
TEST(AdamGolden, AdamWEndToEnd) { run_trajectory("adamw", false); }

// Gradients of the size of eps: the update is lr g / (|g| + eps)-like only with eps OUTSIDE
// the sqrt (inside, it would be ~1e4 times smaller). Tolerance 1e-6 relative (element-wise math).
TEST(AdamGolden, TinyGradientsEpsOutsideSqrt) {
  for (const char* kind : {"adam", "adamw"}) {
    const std::string c = str_cat("tiny_", kind);
    Var w = Var::param(golden::tensor(optim_file(), c + ".init"));
    AdamConfig cfg;
    cfg.kind = kind;
    cfg.lr = 0.1;
    cfg.weight_decay = 0.01;
    Adam opt({{"w", w}}, cfg);
    const Tensor grads = golden::tensor(optim_file(), c + ".grads");
    for (int k = 0; k < 3; ++k) {
      autograd::grad_ref(w).copy_from(grads.select0(k));
      opt.step();
      const auto want = golden::tensor(optim_file(), str_cat(c, ".step", k + 1)).to_vector();
      EXPECT_TRUE(m2c::testing::all_close(w.data().to_vector(), want, 0.0, 1e-6, str_cat(c, " step ", k + 1)));
    }
  }
}

TEST(Adam, StateNamesAndSkipsParamsWithoutGrad) {
  Rng rng(1);
  Mlp m(rng);
  const ParamList ps = nn::named_params(m);
  Adam opt(ps, AdamConfig{});
  std::vector<std::string> names;
  opt.visit_state([&](const std::string& n, Tensor&) { names.push_back(n); },
                  [&](const std::string& n, int64_t&) { names.push_back(n); });
  ASSERT_EQ(names.size(), 12u);
  EXPECT_EQ(names[0], "state.fc1.weight.exp_avg");
  EXPECT_EQ(names[1], "state.fc1.weight.exp_avg_sq");
  EXPECT_EQ(names[2], "state.fc1.weight.step");
  // Only fc2 gets a gradient: fc1 must not move, its step stays 0.
  const auto fc1_before = m.fc1.weight.data().to_vector();
  const auto fc2_before = m.fc2.weight.data().to_vector();
  const Var h(Tensor::randn({4, 8}, rng));
  ops::sum(m.fc2.forward(h)).backward();
  opt.step();
  EXPECT_EQ(m.fc1.weight.data().to_vector(), fc1_before);
  EXPECT_NE(m.fc2.weight.data().to_vector(), fc2_before);
  std::map<std::string, int64_t> steps;
  opt.visit_state([](const std::string&, Tensor&) {},
                  [&](const std::string& n, int64_t& c) { steps[n] = c; });
  EXPECT_EQ(steps["state.fc1.weight.step"], 0);
  EXPECT_EQ(steps["state.fc2.weight.step"], 1);
  // Frozen params (buffers) are not optimised at all.
  m.fc2.bias.set_requires_grad(false);
  EXPECT_EQ(Adam(nn::named_params(m), AdamConfig{}).params().size(), 3u);
  AdamConfig bad;
  bad.kind = "sgd";
  EXPECT_THROW(Adam(ps, bad), Error);
}

// The vectorised update (16 lanes, masked tail, parallel blocks) against its scalar form, bit for
// bit, for every weight-decay mode: lengths around the lane and block sizes, gradients from 1e-30
// to 1e3 (v underflows and overflows its useful range), moments already warm.
TEST(Adam, VectorUpdateEqualsScalarBitForBit) {
  Rng rng(11);
  for (int mode = 0; mode < 3; ++mode) {
    detail::AdamScalars s;
    s.l2 = mode == 1;
    s.dec = mode == 2;
    s.wd = mode ? 0.01f : 0.f;
    s.decay = mode == 2 ? 0.99999f : 1.f;
    s.b1 = 0.5f;
    s.omb1 = 0.5f;
    s.bc2_sqrt = 0.0316f;
    s.neg_step = -3e-4f;
    for (int64_t n : {1, 15, 16, 17, 1000, (1 << 14) + 5, (1 << 16) + 33}) {
      std::vector<float> p(n), g(n), m(n), v(n);
      for (int64_t i = 0; i < n; ++i) {
        p[i] = static_cast<float>(rng.normal());
        g[i] = static_cast<float>(rng.normal() * std::pow(10.0, -30.0 + 33.0 * rng.uniform()));
        m[i] = static_cast<float>(0.1 * rng.normal());
        v[i] = static_cast<float>(std::abs(0.01 * rng.normal()));
      }
      auto p2 = p, m2 = m, v2 = v;
      for (int rep = 0; rep < 2; ++rep) {
        detail::adam_update(p.data(), g.data(), m.data(), v.data(), n, s);
        detail::adam_update_scalar(p2.data(), g.data(), m2.data(), v2.data(), n, s);
      }
      for (int64_t i = 0; i < n; ++i) {
        ASSERT_EQ(std::bit_cast<uint32_t>(p[i]), std::bit_cast<uint32_t>(p2[i]))
            << "mode " << mode << " n " << n << " i " << i;
        ASSERT_EQ(std::bit_cast<uint32_t>(m[i]), std::bit_cast<uint32_t>(m2[i]));
        ASSERT_EQ(std::bit_cast<uint32_t>(v[i]), std::bit_cast<uint32_t>(v2[i]));
      }
    }
  }
}

TEST(Adam, ConfigIsStrict) {
  AdamConfig c;
  io::from_json(c, io::Json::parse(R"({"kind": "adamw", "lr": 3e-4, "beta1": 0.5})"));
  EXPECT_EQ(c.kind, "adamw");
  EXPECT_EQ(c.beta1, 0.5);
  EXPECT_THROW(io::from_json(c, io::Json::parse(R"({"lr": 1e-3, "betas": 1})")), io::ConfigError);
  EXPECT_THROW(io::from_json(c, io::Json::parse(R"({"beta2": 1.0})")), io::ConfigError);
  EXPECT_THROW(io::from_json(c, io::Json::parse(R"({"kind": "sgd"})")), io::ConfigError);
  LrScheduleConfig s;
  EXPECT_THROW(io::from_json(s, io::Json::parse(R"({"kind": "multistep", "milestone": [1]})")),
               io::ConfigError);
}

TEST(Clip, MatchesDefinitionAndIsThreadCountIndependent) {
  Rng rng(5);
  // Two big grads (many 16K chunks) and one small one.
  ParamList ps;
  for (int64_t n : {300000, 70001, 5}) {
    Var v = Var::param(Tensor::zeros({n}));
    autograd::grad_ref(v).copy_from(Tensor::randn({n}, rng, 0.f, 0.01f));
    ps.push_back({str_cat("p", n), v});
  }
  ps.push_back({"nograd", Var::param(Tensor::zeros({3}))});  // undefined grad: skipped
  double ref = 0;
  for (const auto& p : ps)
    if (p.var.grad().defined())
      for (float g : p.var.grad().to_vector()) ref += double(g) * g;
  ref = std::sqrt(ref);
  const int saved = num_threads();
  set_num_threads(1);
  const double n1 = grad_norm(ps);
  set_num_threads(2);
  const double n2 = grad_norm(ps);
  set_num_threads(saved);
  EXPECT_EQ(n1, n2);
  EXPECT_NEAR(n1, ref, 1e-12 * ref);
  // Below max_norm nothing changes; above, grads are scaled to norm max_norm.
  const auto before = ps[2].var.grad().to_vector();
  EXPECT_EQ(clip_grad_norm(ps, 2 * n1), n1);
  EXPECT_EQ(ps[2].var.grad().to_vector(), before);
  EXPECT_EQ(clip_grad_norm(ps, 0.5 * n1), n1);
  EXPECT_NEAR(grad_norm(ps), 0.5 * n1, 1e-6 * n1);
  EXPECT_THROW(clip_grad_norm(ps, 0.0), Error);
}

}  // namespace
}  // namespace m2c::optim
