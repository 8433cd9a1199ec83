// `m2c_bench features --audio FILE --preset P [--runs N] [--threads N] [--song-seconds S]`: the
// full 438-d extraction (decode excluded, as in ../shared/bench/README.md's librosa figures),
// median over N runs after one warm-up, then the same on a synthetic S-second song (default 240 s:
// the clip tiled) at the preset's rate. Prints one JSON line (medians, minima, process CPU time
// and the song's minor page faults per run); the librosa anchors are 1.136 s (12 s at 30720 Hz)
// and 0.138 s (12 s at 3840 Hz). --profile times each stage as extract_features calls them
// (wall and CPU minima, stderr). On a shared machine compare CPU minima of interleaved runs.
#include <sys/resource.h>
#include <ctime>

#include <algorithm>
#include <memory>
#include <cstdio>
#include <utility>
#include <string>
#include <vector>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/audio/features.h"
#include "m2c/base/parallel.h"

namespace m2c::bench {

namespace {

// Process CPU seconds (all threads): on a shared machine wall time includes other users' work.
double cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Times each stage of extract_features separately (minimum over `runs`), printed to stderr.
void profile_stages(const std::vector<float>& y, const audio::FeatureConfig& c, int runs) {
  using namespace audio;
  struct Stage {
    std::string name;
    double wall_ms, cpu_ms;
  };
  std::vector<Stage> best;
  auto timed = [&](const std::string& name, auto&& fn) {
    const double t0 = now_s(), c0 = cpu_s();
    fn();
    const double dt = (now_s() - t0) * 1e3, dc = (cpu_s() - c0) * 1e3;
    for (auto& b : best)
      if (b.name == name) {
        b.wall_ms = std::min(b.wall_ms, dt);
        b.cpu_ms = std::min(b.cpu_ms, dc);
        return;
      }
    best.push_back({name, dt, dc});
  };
  for (int r = 0; r < runs; ++r) {
    MatF mel;
    HpssSignals hp;
    double tuning = 0;
    MatF q;
    OnsetResult on;
    // The calls extract_features makes, in its order.
    const std::shared_ptr<const Filterbank> fb = cached_mel_filterbank(c.sr, c.stft.n_fft, c.mel);
    if (streams_stft(static_cast<int64_t>(y.size()), c)) {
      timed("stft+mel+hpss", [&] {
        HpssMel hm = hpss_with_melspec(y, c.stft, c.hpss, *fb);
        mel = std::move(hm.melspec);
        hp = std::move(hm.signals);
      });
      timed("db+mfcc+delta", [&] { delta(mfcc(power_to_db(mel, c.db), c.mfcc), c.delta); });
    } else {
      MatCF d;
      timed("stft", [&] { d = stft(y, c.stft); });
      timed("mel+db+mfcc+delta", [&] {
        mel = apply_filterbank_power(*fb, d);
        delta(mfcc(power_to_db(mel, c.db), c.mfcc), c.delta);
      });
      timed("hpss", [&] { hp = hpss(y, c.stft, c.hpss, &d); });
    }
    timed("tuning", [&] { tuning = estimate_tuning_stft(hp.harmonic, c.stft, c.sr, c.tuning_est); });
    timed("cqt", [&] { q = cqt_magnitude(hp.harmonic, c.sr, tuning, c.cqt); });
    timed("chroma", [&] { chroma_from_cqt(q, c.cqt.bins_per_octave, c.cqt.fmin, c.chroma); });
    timed("onset", [&] { on = onset_strength(hp.percussive, c.sr, c.onset); });
    timed("tempogram", [&] { tempogram(on.env, c.tempogram); });
    timed("beat_track", [&] { beat_track(on.env, c.sr, c.beat); });
  }
  double total = 0, total_cpu = 0;
  std::fprintf(stderr, "  %-20s %8s    %8s\n", "stage", "wall", "cpu (all threads)");
  for (const auto& b : best) {
    std::fprintf(stderr, "  %-20s %8.2f ms %8.2f ms\n", b.name.c_str(), b.wall_ms, b.cpu_ms);
    total += b.wall_ms;
    total_cpu += b.cpu_ms;
  }
  std::fprintf(stderr, "  %-20s %8.2f ms %8.2f ms\n", "sum of minima", total, total_cpu);
}

// Minor page faults of the process so far (fresh pages of large allocations).
double minor_faults() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_minflt);
}

}  // namespace

int bench_features(const std::vector<std::string>& argv) {
  apps::Args args("features", "Time the 438-d Bailando feature extraction.");
  args.option("audio", "FILE", "input audio (wav/flac/ogg)", true)
      .option("preset", "NAME", "bailando60 or bailando7.5", false, "bailando60")
      .option("runs", "N", "timed runs (median reported)", false, "5")
      .option("threads", "N", "OpenMP threads (0 = default)", false, "0")
      .option("song-seconds", "S", "length of the long-song timing (0 = skip)", false, "240")
      .flag("profile", "also print the minimum time of each stage over the runs (stderr)");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  if (args.get_int("threads") > 0) set_num_threads(args.get_int("threads"));
  const audio::FeatureConfig cfg = audio::feature_preset(args.get("preset"));
  audio::DecodeConfig dc = cfg.decode;
  dc.target_sr = cfg.sr;
  const audio::Audio a = audio::load_audio(args.get("audio"), dc);
  const int runs = std::max(1, args.get_int("runs"));
  audio::extract_features(a.samples, cfg);  // warm-up (plans, caches)
  std::vector<double> times, cpu;
  int64_t frames = 0;
  for (int i = 0; i < runs; ++i) {
    const double t0 = now_s(), c0 = cpu_s();
    const audio::Features f = audio::extract_features(a.samples, cfg);
    times.push_back(now_s() - t0);
    cpu.push_back(cpu_s() - c0);
    frames = f.n_frames;
  }
  const double clip_ms = median(times) * 1e3;
  if (args.get_flag("profile")) {
    std::fprintf(stderr, "stages of the %.0f-s clip (minimum of %d runs):\n", static_cast<double>(a.samples.size()) / cfg.sr,
                 runs);
    profile_stages(a.samples, cfg, runs);
  }
  const double clip_s = static_cast<double>(a.samples.size()) / cfg.sr;
  const double librosa_s = cfg.sr == 30720.0 ? 1.136 * clip_s / 12.0 : 0.138 * clip_s / 12.0;
  double song_ms = 0, song_cpu_ms = 0, song_faults = 0, song_cpu_min_ms = 0;
  const double song_s = args.get_double("song-seconds");
  if (song_s > 0) {
    std::vector<float> song(static_cast<size_t>(song_s * cfg.sr));
    for (size_t i = 0; i < song.size(); ++i) song[i] = a.samples[i % a.samples.size()];
    std::vector<double> st, sc, sf;
    for (int i = 0; i < std::min(runs, 3); ++i) {
      const double t0 = now_s(), c0 = cpu_s(), f0 = minor_faults();
      audio::extract_features(song, cfg);
      st.push_back(now_s() - t0);
      sc.push_back(cpu_s() - c0);
      sf.push_back(minor_faults() - f0);
    }
    song_ms = median(st) * 1e3;
    song_cpu_ms = median(sc) * 1e3;
    song_faults = median(sf);
    song_cpu_min_ms = *std::min_element(sc.begin(), sc.end()) * 1e3;
    if (args.get_flag("profile")) {
      std::fprintf(stderr, "stages of the %.0f-s song (one run):\n", song_s);
      profile_stages(song, cfg, 1);
    }
  }
  std::printf(
      "{\"bench\":\"features\",\"preset\":\"%s\",\"threads\":%d,\"clip_seconds\":%.3f,\"frames\":%lld,"
      "\"runs\":%d,\"ms_median\":%.2f,\"cpu_ms_median\":%.2f,\"ms_min\":%.2f,\"cpu_ms_min\":%.2f,\"librosa_ms_scaled\":%.1f,"
      "\"speedup_vs_librosa\":%.1f,\"song_seconds\":%.0f,\"song_ms_median\":%.1f,\"song_cpu_ms_median\":%.1f,"
      "\"song_cpu_ms_min\":%.1f,\"song_minor_faults_median\":%.0f,\"peak_rss_mb\":%.1f}\n",
      cfg.name.c_str(), num_threads(), clip_s, static_cast<long long>(frames), runs, clip_ms, median(cpu) * 1e3,
      *std::min_element(times.begin(), times.end()) * 1e3, *std::min_element(cpu.begin(), cpu.end()) * 1e3,
      librosa_s * 1e3, librosa_s * 1e3 / clip_ms, song_s, song_ms, song_cpu_ms, song_cpu_min_ms, song_faults, peak_rss_mb());
  return 0;
}

}  // namespace m2c::bench
