// m2c_bench train-step (DESIGN §8, fixed contract): S timed training steps (zero_grad, forward,
// backward, Adam) of a model after a warm-up, with the shapes of ../shared/bench/torch_*.py for
// that size, printed as one JSON line. --compare-torch runs the matching PyTorch script in the
// same invocation ("tuned" environment of ../shared/bench/README.md) and adds its median, its
// peak RSS and the ratios (torch / ours: > 1 means m2c is faster / smaller). --rounds R repeats
// (m2c, PyTorch passive, PyTorch active) R times, interleaved, so a drift of the machine's speed
// hits both sides alike; the speed ratio reported is the median of the per-round ratios, and
// every round's numbers are listed. --precision bf16 times train.precision bf16 (bf16 products,
// weights converted once per step) against PyTorch under --autocast bf16. --contend N keeps N
// busy-loop processes running beside both (a shared machine's load, issue 20).
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/models/registry.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"
#include "m2c/train/estimate.h"

namespace m2c::bench {

using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

namespace {

struct Setup {
  models::ModelConfig cfg;
  int batch = 0;
  int frames = 0;
  optim::AdamConfig adam;
  std::string torch_args;  // arguments of the PyTorch script
  std::string torch_script;
};

Setup make_setup(const std::string& model, const std::string& size) {
  Setup s;
  s.adam.beta1 = 0.5;
  s.adam.beta2 = 0.999;
  const int si = size == "tiny" ? 0 : size == "small" ? 1 : 2;
  if (model == "gpt") {
    s.cfg.type = "smgpt";
    auto& g = s.cfg.smgpt;
    const int layers[3] = {2, 4, 6}, heads[3] = {4, 8, 12}, width[3] = {128, 256, 768}, batch[3] = {16, 32, 32};
    g.n_layer_base = g.n_layer_head = layers[si];
    g.n_head = heads[si];
    g.n_embd = width[si];
    s.batch = batch[si];
    s.frames = g.block_size;
    s.adam.kind = "adamw";
    s.adam.lr = 3e-4;
    s.torch_script = "torch_gpt_step.py";
    s.torch_args = "--config " + size;
  } else if (model == "pose_vqvae") {
    s.cfg.type = "pose_vqvae";
    const int width[3] = {64, 128, 512}, batch[3] = {8, 32, 32};
    s.cfg.pose_vqvae.width = s.cfg.pose_vqvae.emb_width = width[si];
    s.batch = batch[si];
    s.frames = 240;
    s.adam.lr = 3e-5;
    s.torch_script = "torch_vqvae_step.py";
    s.torch_args = "--model sep --size " + size;
  } else {
    M2C_CHECK(model == "m2c", "train-step: --model must be gpt, pose_vqvae or m2c, got '", model, "'");
    s.cfg.type = "m2c";
    const int width[3] = {64, 256, 512};
    s.cfg.m2c.width = width[si];
    s.batch = 32;
    s.frames = 30;
    s.adam.lr = 3e-4;
    s.torch_script = "torch_vqvae_step.py";
    s.torch_args = "--model m2c --size " + size;
  }
  return s;
}

// Runs the PyTorch script; returns its JSON line (null on failure).
// The PyTorch scripts live in the workplace folder beside the clone, not in the project: the
// comparison is optional and the only thing that reads that folder.
std::string torch_script_dir() { return std::string(M2C_SOURCE_DIR) + "/../shared/bench/"; }

nlohmann::json run_torch(const Setup& s, int threads, int steps, int batch_override,
                          const char* wait_policy, bool bf16) {
  const std::string dir = torch_script_dir();
  std::ostringstream cmd;
  cmd << "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE -u GOMP_SPINCOUNT OMP_NUM_THREADS=" << threads
      << " OPENBLAS_NUM_THREADS=" << threads << " OMP_WAIT_POLICY=" << wait_policy;
  const char* tc = "/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4";
  if (FILE* f = std::fopen(tc, "rb")) {
    std::fclose(f);
    cmd << " LD_PRELOAD=" << tc;
  }
  cmd << " /usr/bin/python3 " << dir << s.torch_script << " " << s.torch_args << " --threads " << threads
      << " --steps " << steps;
  if (batch_override > 0 && s.torch_script == "torch_gpt_step.py") cmd << " --batch " << batch_override;
  if (bf16) cmd << " --autocast bf16";
  cmd << " 2>/dev/null";
  FILE* p = popen(cmd.str().c_str(), "r");
  if (!p) return nullptr;
  std::string out;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  if (pclose(p) != 0) return nullptr;
  const size_t at = out.rfind('{');
  if (at == std::string::npos) return nullptr;
  try {
    return nlohmann::json::parse(out.substr(at));
  } catch (const std::exception&) {
    return nullptr;
  }
}

}  // namespace

int bench_train_step(const std::vector<std::string>& argv) {
  apps::Args a("train-step", "time training steps of a model (forward, backward, Adam)");
  a.option("model", "gpt|pose_vqvae|m2c", "model", true)
      .option("size", "tiny|small|full", "shape preset of ../shared/bench/README.md", true)
      .option("batch", "B", "batch (default: the preset's)", false, "0")
      .option("threads", "N", "threads", false, "2")
      .option("steps", "S", "timed steps", false, "10")
      .option("warmup", "W", "untimed warm-up steps", false, "2")
      .option("seed", "N", "init and data seed", false, "0")
      .option("rounds", "R", "interleaved rounds of m2c and PyTorch (with --compare-torch)", false, "1")
      .option("precision", "fp32|bf16",
              "products in fp32, or bf16 with fp32 sums (train.precision); PyTorch then runs under "
              "bf16 autocast", false, "fp32")
      .option("contend", "N",
              "N busy-loop processes run beside the whole benchmark, m2c's and PyTorch's steps alike "
              "(0: a quiet machine)", false, "0")
      .flag("compare-torch", "also run the PyTorch script (tuned environment) and print the ratios");
  if (!a.parse(argv)) {
    std::printf("%s", a.usage().c_str());
    return 0;
  }
  const std::string model = a.get("model"), size = a.get("size");
  M2C_CHECK(size == "tiny" || size == "small" || size == "full", "train-step: --size must be tiny, small or full");
  Setup s = make_setup(model, size);
  if (a.get_int("batch") > 0) s.batch = a.get_int("batch");
  const int threads = a.get_int("threads"), steps = a.get_int("steps"), warmup = a.get_int("warmup");
  const int rounds = a.get_int("rounds");
  M2C_CHECK(threads >= 1 && steps >= 1 && warmup >= 0 && rounds >= 1,
            "train-step: bad --threads/--steps/--warmup/--rounds");
  const int contend = a.get_int("contend");
  const Contenders busy(contend);  // before any OpenMP region: it forks
  set_num_threads(threads);
  const std::string precision = a.get("precision");
  const bool bf16 = ops::precision_from_name(precision, "train-step: --precision") == tensor::Precision::bf16;
  M2C_CHECK(!bf16 || tensor::bf16_gemm_available(),
            "train-step: --precision bf16 needs AVX512_BF16, which this CPU lacks");
  const ops::PrecisionScope precision_scope(bf16 ? tensor::Precision::bf16 : tensor::Precision::fp32);

  Rng rng(static_cast<uint64_t>(a.get_int("seed")));
  models::Model m = models::create_model(s.cfg, rng);
  m.train();
  const nn::ParamList ps = m.params();
  optim::Adam opt(nn::trainable(ps), s.adam);
  // fixed random batch
  const train::RandomBatch batch = train::random_batch(s.cfg, s.batch, s.frames, rng);
  auto one_step = [&]() {
    std::optional<ops::Bf16WeightCache> wcache;  // as the trainer: weights converted once per step
    if (bf16) wcache.emplace();
    opt.zero_grad();
    train::random_batch_losses(m, batch, rng).total.backward();
    wcache.reset();
    opt.step();
  };
  for (int i = 0; i < warmup; ++i) one_step();
  auto time_m2c = [&] {
    std::vector<double> times;
    for (int i = 0; i < steps; ++i) {
      const double t0 = now_s();
      one_step();
      times.push_back(now_s() - t0);
    }
    return 1e3 * median(times);
  };
  const bool compare = a.get_flag("compare-torch");
  nlohmann::json r;
  r["model"] = model;
  r["size"] = size;
  r["batch"] = s.batch;
  r["threads"] = threads;
  r["contend"] = contend;
  r["precision"] = precision;
  r["params"] = nn::param_count(ps);
  r["steps"] = steps;
  r["omp_wait_policy"] = std::getenv("OMP_WAIT_POLICY") ? std::getenv("OMP_WAIT_POLICY") : "default";
  r["gomp_spincount"] = std::getenv("GOMP_SPINCOUNT") ? std::getenv("GOMP_SPINCOUNT") : "default";
  if (compare) {
    M2C_CHECK(std::filesystem::is_regular_file(torch_script_dir() + s.torch_script),
              "--compare-torch needs the PyTorch scripts of ../shared/bench beside the source tree ('",
              torch_script_dir(), s.torch_script, "' is missing); they are not part of the project: "
              "run without --compare-torch for m2c's own figures");
    if (const std::string w = blas_anchor_warning(); !w.empty()) r["anchor_warning"] = w;
  }
  // PyTorch "tuned" (../shared/bench/README.md) waits passively; some models run faster with
  // spinning workers, so both are run and the faster one is each round's anchor.
  std::vector<double> ms, torch_ms, ratios;
  nlohmann::json per_round = nlohmann::json::array(), torch_last;
  for (int round = 0; round < (compare ? rounds : 1); ++round) {
    ms.push_back(time_m2c());
    if (!compare) break;
    nlohmann::json rr;
    rr["ms"] = ms.back();
    nlohmann::json best;
    for (const char* w : {"PASSIVE", "ACTIVE"}) {
      const nlohmann::json t = run_torch(s, threads, steps, a.get_int("batch"), w, bf16);
      if (t.is_null() || !t.contains("ms_median")) continue;
      rr[std::string("torch_ms_") + (w[0] == 'P' ? "passive" : "active")] = t["ms_median"];
      if (best.is_null() || t["ms_median"].get<double>() < best["ms_median"].get<double>()) best = t;
    }
    if (!best.is_null()) {
      torch_ms.push_back(best["ms_median"].get<double>());
      ratios.push_back(torch_ms.back() / ms.back());
      rr["speed_ratio"] = ratios.back();
      torch_last = best;
    }
    per_round.push_back(rr);
  }
  r["ms_per_step_median"] = median(ms);
  r["peak_rss_mb"] = peak_rss_mb();
  if (compare) {
    if (torch_last.is_null()) {
      r["torch"] = "unavailable (python3-torch missing or the script failed)";
    } else {
      r["torch_ms_per_step_median"] = median(torch_ms);
      r["torch_peak_rss_mb"] = torch_last["maxrss_mib"];
      r["torch_params"] = torch_last["params"];
      r["speed_ratio_torch_over_m2c"] = median(ratios);
      r["rss_ratio_torch_over_m2c"] = torch_last["maxrss_mib"].get<double>() / r["peak_rss_mb"].get<double>();
      if (rounds > 1) r["rounds"] = per_round;
    }
  }
  std::printf("%s\n", r.dump().c_str());
  return 0;
}

}  // namespace m2c::bench
