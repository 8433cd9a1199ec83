// `m2c train --config FILE [--set key.path=value ...] [--out RUN_DIR] [--resume]`: trains the
// model type named by the config (pose_vqvae, m2c, smgpt) into a run directory (DESIGN §2);
// `--estimate` times a few steps and projects the whole run instead (train/estimate.h).
#include <cstdio>
#include <filesystem>

#include "m2c/apps/args.h"
#include "m2c/io/file.h"
#include "m2c/train/estimate.h"
#include "m2c/train/run.h"

namespace m2c::apps {

int cmd_train(const std::vector<std::string>& argv) {
  Args args("train", "Train a model (pose_vqvae, m2c, smgpt) described by a run config.");
  args.option("config", "FILE", "run config (JSON; \"extends\" allowed)", true)
      .multi("set", "KEY=VALUE", "override a config key, e.g. --set train.epochs=10 (repeatable)")
      .option("out", "RUN_DIR", "run directory (default: runs/<config dir>/<config name>, e.g. runs/tiny/m2c)")
      .flag("resume", "continue bit-identically from RUN_DIR/checkpoint.safetensors")
      .flag("print-config", "print the resolved config and exit")
      .flag("estimate", "time a few training steps and print the projected steps, wall time, memory and "
                        "checkpoint disk of the whole run; writes no run")
      .option("estimate-steps", "N", "timed steps of --estimate (after 2 warm-up steps)", false, "5")
      .option("estimate-items", "N",
              "train items per epoch of --estimate when the config's data is absent (default: AIST++'s)",
              false, "0")
      .option("estimate-json", "OUT.json", "also write the --estimate figures as JSON")
      .flag("help-config", "list every data/train/model key of the config's model type and exit");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  const std::string path = args.get("config");
  const train::RunConfig cfg = train::load_run_config(path, args.get_all("set"));
  if (args.get_flag("help-config")) {
    std::fputs(train::run_config_help(cfg.type()).c_str(), stdout);
    return 0;
  }
  if (args.get_flag("print-config")) {
    std::printf("%s\n", train::run_config_to_json(cfg).dump(2).c_str());
    return 0;
  }
  if (args.get_flag("estimate")) {
    train::EstimateOptions eo;
    eo.steps = args.get_int("estimate-steps");
    eo.items = args.get_int("estimate-items");
    const train::RunEstimate e = train::estimate_run(cfg, eo);
    std::fputs(e.text().c_str(), stdout);
    if (args.has("estimate-json")) io::atomic_write_text(args.get("estimate-json"), e.json().dump(2) + "\n");
    return 0;
  }
  const std::filesystem::path cp(path);
  const std::string parent = cp.parent_path().filename().string();
  const std::string out = args.has("out") ? args.get("out")
                          : parent.empty() || parent == "."
                              ? "runs/" + cp.stem().string()
                              : "runs/" + parent + "/" + cp.stem().string();
  const train::TrainRunResult r = train::train_run(cfg, out, args.get_flag("resume"));
  if (r.loop.already_complete) {
    std::printf("run %s: %s is complete (%lld steps, %lld epochs); nothing to train\n", r.run_dir.c_str(),
                cfg.type().c_str(), static_cast<long long>(r.loop.steps), static_cast<long long>(r.loop.epoch));
    return 0;
  }
  std::printf("run %s: %s, %lld steps, %lld epochs, loss %.6g", r.run_dir.c_str(), cfg.type().c_str(),
              static_cast<long long>(r.loop.steps), static_cast<long long>(r.loop.epoch),
              r.loop.last_loss);
  if (r.loop.last_val_loss >= 0) std::printf(", val loss %.6g", r.loop.last_val_loss);
  std::printf("%s (%.1f s)\n", r.loop.stopped_early ? " (stopped at max_steps)" : "", r.loop.seconds);
  return 0;
}

}  // namespace m2c::apps
