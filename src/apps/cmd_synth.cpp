// `m2c synth`: write the synthetic demo corpus in AIST++ layout (DESIGN §5).
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/base/log.h"
#include "m2c/data/synth.h"
#include "m2c/io/config.h"

namespace m2c::apps {

int cmd_synth(const std::vector<std::string>& argv) {
  Args args("synth",
            "Write the SYNTHETIC corpus (songs per genre + dances on their beats) in AIST++ layout:\n"
            "all_musics/*.wav, motions/*.pkl, splits/crossmodal_*.txt, ignore_list.txt, synth_info.json.");
  args.option("out", "DIR", "output directory (created)", true)
      .option("seed", "N", "random seed (the corpus is deterministic per seed)", false, "0")
      .option("config", "FILE", "JSON SynthConfig (keys below)")
      .multi("set", "KEY=VALUE", "override a config key, e.g. --set seconds=10");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    std::fputs("\nconfig keys:\n", stdout);
    std::fputs(io::config_help(data::SynthConfig{}).c_str(), stdout);
    return 0;
  }
  io::Json j = args.has("config") ? io::load_config_file(args.get("config")) : io::Json::object();
  for (const auto& s : args.get_all("set")) io::apply_override(j, s);
  data::SynthConfig cfg;
  io::from_json(cfg, j, "synth");
  const std::string seed_s = args.get("seed");
  uint64_t seed = 0;
  bool ok = !seed_s.empty() && seed_s.size() <= 19;
  for (char ch : seed_s) ok = ok && ch >= '0' && ch <= '9';
  M2C_CHECK(ok, "--seed '", seed_s, "' is not a non-negative integer");
  seed = std::stoull(seed_s);
  const data::SynthSummary s = data::write_synth_corpus(args.get("out"), cfg, seed);
  std::printf("synthetic corpus (seed %llu) in %s: %d songs, %d sequences (train %d, val %d, test %d, "
              "ignored %d), %.1f s\n",
              static_cast<unsigned long long>(seed), args.get("out").c_str(), s.songs, s.sequences,
              s.train, s.val, s.test, s.ignored, s.seconds_taken);
  return 0;
}

}  // namespace m2c::apps
