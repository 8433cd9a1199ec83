// `m2c generate --run RUN_DIR --audio FILE --out OUT.npy [--seed N]`: a dance for a song from a
// trained smgpt run, (T, 24, 3) float32 joints at 60 fps (DESIGN §2, REFERENCE §3.4);
// `--export FILE` also writes it as BVH / SMPL parameters (cmd_export.cpp).
#include <cstdio>
#include <sstream>

#include "m2c/apps/args.h"
#include "m2c/apps/export_cli.h"
#include "m2c/generate/generate.h"
#include "m2c/io/npy.h"
#include "m2c/ops/ops.h"

namespace m2c::apps {

int cmd_generate(const std::vector<std::string>& argv) {
  Args args("generate", "Generate a dance for a song with a trained smgpt run.");
  args.option("run", "RUN_DIR", "smgpt run directory (config.json + checkpoint.safetensors)", true)
      .option("audio", "FILE", "song (wav/flac/ogg); features computed with the run's preset")
      .option("music-features", "F.npy", "precomputed (T, 438) 7.5 fps features instead of --audio")
      .option("out", "OUT.npy", "output joints (T, 24, 3) float32 at 60 fps", true)
      .option("seed", "N", "random seed (residual sampling, random seed codes)", false, "0")
      .option("seed-codes", "UP,DOWN", "first pose codes (default: Bailando's 423,12)")
      .flag("random-seed-codes", "draw the first pose codes at random from --seed")
      .option("gt-joints", "F.npy", "GT dance (T, 24, 3): its first codes seed the generation")
      .option("temperature", "T", "0: greedy argmax (Bailando); > 0: sample softmax(logits / T)",
              false, "0")
      .option("codes", "OUT.npy", "also write the generated codes, int64 (2, L): row 0 up, row 1 down (as m2c encode; m2c decode reads it)")
      .option("step-logits", "OUT.npy",
              "also write each sampling step's last-position logits (T7, vocab_up + vocab_down) "
              "float32 [up | down]")
      .option("export", "FILE", "also export the dance: .bvh, .pkl or .npz (as m2c export does)")
      .option("precision", "P", "fp32, or bf16: the networks' products take bf16 inputs (fp32 sums)",
              false, "fp32");
  declare_export_options(args, "export-");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  M2C_CHECK(args.has("audio") != args.has("music-features"),
            "generate: give exactly one of --audio and --music-features");
  const int n_seed_sources = args.has("seed-codes") + args.has("gt-joints") +
                             args.get_flag("random-seed-codes");
  M2C_CHECK(n_seed_sources <= 1, "generate: --seed-codes, --gt-joints and --random-seed-codes exclude each other");
  motion::ExportOptions eo = export_options(args, "export-");
  if (args.has("export")) motion::export_format(args.get("export"));  // fail before generating
  const int seed = args.get_int("seed");
  M2C_CHECK(seed >= 0, "generate: --seed must be >= 0, got ", seed);
  generate::GenerateOptions o;
  o.seed = static_cast<uint64_t>(seed);
  o.temperature = static_cast<float>(args.get_double("temperature"));
  o.keep_step_logits = args.has("step-logits");
  M2C_CHECK(o.temperature >= 0, "generate: --temperature must be >= 0");
  // Without AVX512_BF16, bf16 runs the fp32 kernel (tensor::gemm says so once).
  o.precision = ops::precision_from_name(args.get("precision"), "generate: --precision");
  generate::Generator gen(args.get("run"));
  if (args.has("seed-codes")) {
    std::istringstream is(args.get("seed-codes"));
    char comma = 0;
    long long u = -1, d = -1;
    M2C_CHECK((is >> u >> comma >> d) && comma == ',' && is.peek() == EOF,
              "generate: --seed-codes must be UP,DOWN (two integers), got '", args.get("seed-codes"), "'");
    o.seed_mode = "given";
    o.seed_up = u;
    o.seed_down = d;
  } else if (args.get_flag("random-seed-codes")) {
    o.seed_mode = "random";
  } else if (args.has("gt-joints")) {
    io::NdArray a = io::read_npy(args.get("gt-joints"));
    M2C_CHECK((a.ndim() == 3 && a.shape[1] == 24 && a.shape[2] == 3) || (a.ndim() == 2 && a.shape[1] == 72),
              "'", args.get("gt-joints"), "': expected (T, 24, 3) or (T, 72) joints, got ", a.shape_str());
    auto [u, d] = gen.gt_seed(a.to_f32(), a.shape[0]);
    o.seed_mode = "given";
    o.seed_up = u;
    o.seed_down = d;
  }
  int64_t T7 = 0;
  const std::vector<float> music =
      args.has("audio") ? generate::music_features_from_audio(args.get("audio"), gen.preset(), &T7)
                        : generate::music_features_from_npy(args.get("music-features"), gen.n_feat(), &T7);
  const generate::Dance d = gen.generate(music, T7, o);
  io::write_npy_f32(args.get("out"), {d.frames, 24, 3}, d.joints.data());
  if (args.has("step-logits")) {
    const int64_t steps = static_cast<int64_t>(d.up.size()) - 1;
    const int64_t V = gen.config().model.smgpt.vocab_up + gen.config().model.smgpt.vocab_down;
    M2C_CHECK(static_cast<int64_t>(d.step_logits.size()) == steps * V, "generate: internal: ",
              d.step_logits.size(), " step logits for ", steps, " steps of ", V);
    io::write_npy_f32(args.get("step-logits"), {steps, V}, d.step_logits.data());
  }
  if (args.has("codes")) generate::write_codes(args.get("codes"), d.up, d.down);
  if (args.has("export")) {
    eo.music = args.has("audio") ? args.get("audio") : args.get("music-features");
    const std::vector<double> j(d.joints.begin(), d.joints.end());
    const motion::ExportResult r = motion::export_dance(j, d.frames, args.get("export"), eo);
    std::printf("%s\n", motion::export_summary(args.get("export"), r, eo).c_str());
  }
  std::printf("%s: %lld frames (%.2f s at 60 fps) from %lld music frames, seed codes %lld,%lld\n",
              args.get("out").c_str(), static_cast<long long>(d.frames), d.frames / 60.0,
              static_cast<long long>(T7), static_cast<long long>(d.up[0]),
              static_cast<long long>(d.down[0]));
  return 0;
}

}  // namespace m2c::apps
