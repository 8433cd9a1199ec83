// `m2c demo [--out DIR] [--set key=value ...]`: the whole pipeline on the SYNTHETIC corpus with
// the tiny configs (DESIGN §2): synth, prepare, pose VQ-VAE 1+2, M2C, SM-GPT, generate, evaluate,
// report.md + figures + viewer.html. Re-running reuses finished stages.
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/io/config.h"
#include "m2c/pipeline/pipeline.h"

namespace m2c::apps {

int cmd_demo(const std::vector<std::string>& argv) {
  Args args("demo", "Run the whole pipeline on the SYNTHETIC corpus with configs/tiny and write a report.");
  args.option("out", "DIR", "output directory", false, "data/demo")
      .option("config", "FILE", "JSON DemoConfig (keys below)")
      .multi("set", "KEY=VALUE", "override a demo key, e.g. --set synth.seconds=8 --set epochs_gpt=2");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    std::fputs("\ndemo config keys:\n", stdout);
    std::fputs(io::config_help(pipeline::DemoConfig{}).c_str(), stdout);
    return 0;
  }
  io::Json j = args.has("config") ? io::load_config_file(args.get("config")) : io::Json::object();
  for (const auto& s : args.get_all("set")) io::apply_override(j, s);
  pipeline::DemoConfig cfg;
  io::from_json(cfg, j, "demo");
  const pipeline::DemoResult r = pipeline::run_demo(args.get("out"), cfg);
  auto line = [](const char* name, const pipeline::MetricSet& m) {
    std::printf("  %-40s FID_k %8.2f  FID_g %8.2f  Div_k %6.2f  Div_g %6.2f  BAS %s\n", name, m.fid_k, m.fid_g,
                m.div_k, m.div_g, m.bas ? pipeline::fmt(*m.bas, 4).c_str() : "-");
  };
  std::printf("demo (SYNTHETIC corpus) finished in %.0f s: %s\n", r.seconds, r.report_path.c_str());
  line("GT test dances", r.gt);
  line("GT dances of other songs + test music", r.mismatched);
  line("M2C + SM-GPT (trained)", r.model);
  line("random pose codes, decoded", r.random);
  line("(diagnostic) GT through the pose VQ-VAE", r.reconstruction);
  line("(diagnostic) decoded body, GT root path", r.recon_body_gt_root);
  line("(diagnostic) GT body, decoded root path", r.recon_gt_body_root);
  std::printf("  reconstruction R^2 up %.3f down %.3f; genre accuracy generated %.3f, GT %.3f\n", r.recon_r2_up,
              r.recon_r2_down, r.genre_accuracy, r.gt_genre_accuracy);
  for (const auto& c : r.stages)
    std::printf("  %-22s %3lld epochs, last val loss %.5g, falling %.2f %%/epoch (%s)\n", c.name.c_str(),
                static_cast<long long>(c.epochs), c.last_val, 100.0 * c.last_drop,
                c.converged() ? "converged" : "NOT converged");
  return 0;
}

}  // namespace m2c::apps
