// `m2c features --audio FILE --preset bailando60|bailando7.5 --out OUT.npy [--components OUT.json]`
// (DESIGN.md §2): decode (wav/flac/ogg), mono mixdown, resample to the preset's rate, and write
// Bailando's (T, 438) float32 music feature; optionally every component, the tempo, the beat
// frames and the tuning as JSON.
#include <cstdio>
#include <string>
#include <vector>

#include "m2c/apps/args.h"
#include "m2c/audio/features.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::apps {

namespace {

template <class M>
io::Json rows_json(const M& m) {
  io::Json out = io::Json::array();
  for (int64_t r = 0; r < m.rows; ++r) {
    io::Json row = io::Json::array();
    for (int64_t c = 0; c < m.cols; ++c) row.push_back(m(r, c));
    out.push_back(std::move(row));
  }
  return out;
}

}  // namespace

int cmd_features(const std::vector<std::string>& argv) {
  Args args("features",
            "Bailando's 438-d music feature of an audio file, as librosa 0.8.1 computes it.\n"
            "Columns: [mfcc 0:20 | mfcc_delta 20:40 | chroma 40:52 | onset_env 52 | onset_beat 53 | "
            "tempogram 54:438]; one row per frame (hop 512: 60 fps for bailando60, 7.5 fps for bailando7.5).");
  args.option("audio", "FILE", "input audio: WAV, FLAC or OGG/Vorbis, any rate and channel count", true)
      .option("preset", "NAME", "bailando60 (30720 Hz, 7 CQT octaves) or bailando7.5 (3840 Hz, 5 octaves); "
              "see configs/features_bailando.json", true)
      .option("out", "OUT.npy", "(T, 438) float32 .npy output", true)
      .option("components", "OUT.json", "also write each component, tempo, beats and tuning as JSON");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  const audio::FeatureConfig cfg = audio::feature_preset(args.get("preset"));
  const std::string path = args.get("audio");
  const audio::Features f = audio::extract_features_file(path, cfg);
  const std::vector<float> data = f.concat();
  io::write_npy_f32(args.get("out"), {f.n_frames, f.dims()}, data.data());
  if (args.has("components")) {
    io::Json j = io::Json::object();
    j["audio"] = path;
    j["preset"] = cfg.name;
    j["config"] = io::to_json(cfg);
    j["sr"] = cfg.sr;
    j["hop_length"] = cfg.stft.hop_length;
    j["n_frames"] = f.n_frames;
    j["layout"] = "mfcc 0:20 | mfcc_delta 20:40 | chroma_cqt 40:52 | onset_env 52 | onset_beat 53 | tempogram 54:438";
    j["tempo"] = f.tempo;
    j["beat_frames"] = f.beat_frames;
    j["tuning"] = f.tuning;
    j["mfcc"] = rows_json(f.mfcc);
    j["mfcc_delta"] = rows_json(f.mfcc_delta);
    j["chroma_cqt"] = rows_json(f.chroma);
    j["onset_env"] = f.onset_env;
    j["onset_beat"] = f.onset_beat;
    j["tempogram"] = rows_json(f.tempogram);
    io::atomic_write_text(args.get("components"), j.dump() + "\n");
  }
  std::printf("features: %lld frames x %lld dims (%s, %.4g fps), tempo %.2f bpm, %zu beats, tuning %.2f -> %s\n",
              static_cast<long long>(f.n_frames), static_cast<long long>(f.dims()), cfg.name.c_str(),
              cfg.sr / cfg.stft.hop_length, f.tempo, f.beat_frames.size(), f.tuning, args.get("out").c_str());
  return 0;
}

}  // namespace m2c::apps
