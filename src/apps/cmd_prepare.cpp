// `m2c prepare`: AIST++ (motions + splits + wavs) or Bailando's preprocessed JSON to the cache
// (DESIGN §4). Sequences that cannot be prepared are reported by name; the rest are kept.
#include <cstdio>

#include "m2c/apps/args.h"
#include "m2c/base/error.h"
#include "m2c/data/cache.h"
#include "m2c/io/config.h"

namespace m2c::apps {

int cmd_prepare(const std::vector<std::string>& argv) {
  Args args("prepare",
            "Prepare the cache: CACHE/motions/<seq>.joints.npy (SMPL FK, 60 fps), "
            "CACHE/music/<id>.<preset>.npy (438-d features, each song once), CACHE/manifest.json.");
  args.option("aistpp", "DIR", "AIST++ folder (motions/*.pkl, splits/, ignore_list.txt)")
      .option("music", "DIR", "folder of <music_id>.wav (default: DIR/all_musics)")
      .option("bailando-json", "DIR", "Bailando's data/ folder (aistpp_train_wav, aistpp_test_full_wav, "
              "aistpp_music_feat_7.5fps) instead of --aistpp")
      .option("out", "CACHE", "cache folder (created; valid entries of an earlier run are reused)", true)
      .option("config", "FILE", "JSON PrepareConfig (keys below)")
      .multi("set", "KEY=VALUE", "override a config key, e.g. --set music=false")
      .flag("strict", "exit 1 when any sequence or song could not be prepared");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    std::fputs("\nconfig keys:\n", stdout);
    std::fputs(io::config_help(data::PrepareConfig{}).c_str(), stdout);
    return 0;
  }
  M2C_CHECK(args.has("aistpp") != args.has("bailando-json"),
            "give exactly one of --aistpp DIR or --bailando-json DIR");
  M2C_CHECK(!(args.has("music") && args.has("bailando-json")), "--music goes with --aistpp only");
  io::Json j = args.has("config") ? io::load_config_file(args.get("config")) : io::Json::object();
  for (const auto& s : args.get_all("set")) io::apply_override(j, s);
  data::PrepareConfig cfg;
  io::from_json(cfg, j, "prepare");
  const std::string out = args.get("out");
  const data::PrepareReport r =
      args.has("aistpp")
          ? data::prepare_aistpp(args.get("aistpp"), args.has("music") ? args.get("music") : "", out, cfg)
          : data::prepare_bailando_json(args.get("bailando-json"), out, cfg);
  for (const auto& [name, why] : r.failed) std::fprintf(stderr, "skipped %s: %s\n", name.c_str(), why.c_str());
  std::printf("cache %s: %d sequences (%d reused), %d songs (%d reused), %zu skipped, %.1f s\n",
              out.c_str(), r.sequences, r.sequences_reused, r.songs, r.songs_reused, r.failed.size(),
              r.seconds);
  M2C_CHECK(r.sequences > 0, "no sequence could be prepared (", r.failed.size(), " skipped; see above)");
  if (args.get_flag("strict") && !r.failed.empty()) {
    std::fprintf(stderr, "error: %zu sequences or songs could not be prepared (--strict)\n", r.failed.size());
    return 1;
  }
  return 0;
}

}  // namespace m2c::apps
