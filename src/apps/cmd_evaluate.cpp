// `m2c evaluate`: Bailando's metrics (FID_k, FID_g, Div_k, Div_g, BAS) of a folder of generated
// motions against a folder of GT motions (DESIGN §2, §6). Prints a table; --json writes the
// numbers (keys fid_k fid_g div_k div_g bas n_pred n_gt, + gt_div_k gt_div_g, warnings).
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/eval/evaluate.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"

namespace m2c::apps {

int cmd_evaluate(const std::vector<std::string>& argv) {
  eval::EvalConfig cfg;
  Args args(
      "evaluate",
      "Bailando-protocol dance metrics. Reads every *.npy in --pred and --gt: joint positions "
      "(T, 72) or (T, 24, 3), float32/float64, 60 fps, metres, y-up, or Bailando's "
      "<seq>.pkl.npy outputs (a pickled dict with 'pred_position'). Pred is cropped to "
      "crop_frames for FID/Div; GT is used at full length; both get the first-frame root "
      "subtracted. With --music DIR (one <stem>.npy (T, 438) 60 fps feature, or Bailando's "
      "<stem>.json, per pred file), the Beat Align Score uses its beat column 53 on the "
      "full-length pred. GT features are cached by file content in <gt>/.m2c_feature_cache.\n\n"
      "config keys (--set key=value):\n" +
          io::config_help(cfg));
  args.option("pred", "DIR", "folder of generated motions", true)
      .option("gt", "DIR", "folder of ground-truth motions", true)
      .option("music", "DIR", "per-pred music features for BAS (omit: no BAS)")
      .option("json", "OUT", "write the metrics as JSON to OUT")
      .flag("per-seq", "also list each pred sequence's BAS and feature distance to the GT mean")
      .option("cache", "DIR", "GT feature cache folder (default <gt>/.m2c_feature_cache)")
      .flag("no-cache", "neither read nor write the GT feature cache")
      .option("threads", "N", "threads (default: OpenMP's)")
      .multi("set", "KEY=VALUE", "override an evaluation config key (see above)");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  io::Json j = io::to_json(cfg);
  for (const auto& s : args.get_all("set")) io::apply_override(j, s);
  io::from_json(cfg, j, "evaluate");
  if (args.has("cache")) cfg.cache_dir = args.get("cache");
  if (args.get_flag("no-cache")) cfg.use_cache = false;
  if (args.has("threads")) {
    const int n = args.get_int("threads");
    M2C_CHECK(n >= 1, "evaluate: --threads must be >= 1, got ", n);
    set_num_threads(n);
  }
  const bool per_seq = args.get_flag("per-seq");
  const eval::EvalResult r = eval::evaluate_dirs(args.get("pred"), args.get("gt"),
                                                 args.has("music") ? args.get("music") : "", cfg);
  std::fputs(eval::result_table(r, per_seq).c_str(), stdout);
  std::printf("(%.2f s; GT features: %lld cached, %lld computed)\n", r.seconds,
              static_cast<long long>(r.cache_hits), static_cast<long long>(r.cache_misses));
  if (args.has("json")) {
    io::atomic_write_text(args.get("json"), eval::result_json(r, per_seq).dump(1) + "\n");
  }
  return 0;
}

}  // namespace m2c::apps
