// Slow: the default synthetic corpus through `prepare` with the real 438-d music features, then
// the beat-align score exactly as the evaluation protocol computes it (music beats = column 53 of
// the 60 fps feature, i.e. librosa-0.8.1-style beat tracking of the synthesized wav): each dance
// with its own song vs with another song; and the tracked tempo vs the synthesized one.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "common/test_util.h"
#include "m2c/data/cache.h"
#include "m2c/data/synth.h"
#include "m2c/eval/bas.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::data {
namespace {

TEST(SynthSlow, BeatAlignWithExtractedMusicFeatures) {
  const std::string src = m2c::testing::scratch_dir("synth_slow"), cache = src + "_cache";
  write_synth_corpus(src, SynthConfig{}, 7);
  PrepareConfig cfg;
  cfg.presets = {"bailando60"};
  const PrepareReport r = prepare_aistpp(src, "", cache, cfg);
  ASSERT_TRUE(r.failed.empty());
  const Cache c(cache);
  const auto info = nlohmann::json::parse(io::read_text_file(src + "/synth_info.json"));
  std::vector<std::string> ids;
  for (const auto& s : info["songs"]) {
    ids.push_back(s["id"]);
    const double tracked = c.manifest()["music"][s["id"].get<std::string>()]["features"]["bailando60"]["tempo"];
    const double bpm = s["bpm"];
    std::printf("[synth-slow] %s: synthesized %.2f bpm, tracked %.2f bpm\n", ids.back().c_str(), bpm, tracked);
    const double ratio = tracked / bpm;
    EXPECT_TRUE(std::fabs(ratio - 1) < 0.04 || std::fabs(ratio - 0.5) < 0.02 || std::fabs(ratio - 2) < 0.08)
        << ids.back() << " " << tracked << " vs " << bpm;
  }
  double own = 0, other = 0;
  int n = 0;
  eval::BasConfig bc;
  for (const auto& seq : c.split("gt")) {
    const io::NdArray j = io::read_npy(c.joints_path(seq));
    eval::Motion m;
    m.frames = j.shape[0];
    m.f32 = j.to_f32();
    const std::string music = c.music_of(seq);
    const size_t at = std::find(ids.begin(), ids.end(), music) - ids.begin();
    const std::string wrong = ids[(at + 1) % ids.size()];
    own += eval::motion_bas(m, io::read_npy(c.music_path(music, "bailando60")), bc, seq).score;
    other += eval::motion_bas(m, io::read_npy(c.music_path(wrong, "bailando60")), bc, seq).score;
    ++n;
  }
  own /= n;
  other /= n;
  std::printf("[synth-slow] BAS (synthetic corpus, %d dances, extracted beats): own song %.4f, other song %.4f\n",
              n, own, other);
  EXPECT_GT(own, other + 0.2);
  std::filesystem::remove_all(src);
  std::filesystem::remove_all(cache);
}

}  // namespace
}  // namespace m2c::data
