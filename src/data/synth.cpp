// The synthetic corpus: per-genre song synthesis (drums, bass, chords, timbre on a tempo grid)
// and per-genre dances (move primitives shaped by cos(pi * beat) so joint-speed minima fall on
// the beats), written in AIST++ layout. See synth.h for the layout and the beat construction.
#include "m2c/data/synth.h"

#include <sndfile.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"
#include "m2c/io/pickle.h"
#include "m2c/motion/skeleton.h"

namespace m2c::data {

namespace {

enum Wave { kSine, kTriangle, kSquare, kSaw, kOrgan };

struct Comp {
  int joint, axis;
  double amp;
};
struct Move {
  const char* name;
  std::vector<Comp> comps;
  double root_sway;  // metres along x, same shaping as the joints
};

}  // namespace

struct GenreStyle {
  const char* code;
  double bpm_lo, bpm_hi;
  const char* kick;   // 16 steps per bar
  const char* snare;
  const char* hat;
  const char* clap;
  const char* bass;   // 8 steps per bar: x root, o octave, . rest
  int chords[4][4];   // semitones over the key per bar (-1 = none)
  Wave bass_wave, pad_wave;
  bool stabs;         // chords as short off-beat stabs instead of held pads
  double shape;       // F(c) = tanh(shape c) / tanh(shape); 0 = identity
  std::vector<Move> moves;
  double step_len;    // root travel per beat (m)
};

namespace {

// Move palette (joint, axis, amplitude in rad). Signs encode which side moves with which.
const Move kBounce{"bounce", {{4, 0, 0.3}, {5, 0, 0.3}, {1, 0, -0.15}, {2, 0, -0.15}}, 0.0};
const Move kSway{"sway", {{0, 2, 0.12}, {3, 2, -0.08}, {9, 2, -0.06}, {12, 2, -0.05}}, 0.05};
const Move kArmPump{"arm_pump", {{16, 2, 0.5}, {17, 2, 0.5}, {18, 1, -0.4}, {19, 1, 0.4}}, 0.0};
const Move kTwist{"twist", {{0, 1, 0.35}, {3, 1, -0.15}, {6, 1, -0.1}, {12, 1, -0.1}}, 0.0};
const Move kKickL{"kick_l", {{1, 0, -0.35}, {4, 0, 0.3}, {16, 2, 0.2}}, 0.02};
const Move kKickR{"kick_r", {{2, 0, -0.35}, {5, 0, 0.3}, {17, 2, -0.2}}, -0.02};
const Move kPunch{"punch", {{16, 1, 0.6}, {17, 1, 0.6}, {18, 1, -0.6}, {19, 1, 0.6}}, 0.0};
const Move kNod{"nod", {{12, 0, 0.15}, {15, 0, 0.15}, {9, 0, 0.08}}, 0.0};
const Move kLockArms{"lock_arms", {{16, 2, 0.9}, {17, 2, -0.9}, {20, 0, 0.5}, {21, 0, 0.5}}, 0.0};
const Move kWave{"wave",
                 {{13, 2, 0.15}, {16, 2, 0.4}, {18, 2, 0.5}, {20, 2, 0.4},
                  {14, 2, 0.15}, {17, 2, 0.4}, {19, 2, 0.5}, {21, 2, 0.4}},
                 0.03};
const Move kToprock{"toprock", {{1, 1, 0.3}, {2, 1, 0.3}, {0, 1, -0.2}, {4, 0, 0.2}, {5, 0, 0.2}}, 0.04};
const Move kJack{"jack", {{3, 0, 0.2}, {6, 0, 0.15}, {9, 0, 0.1}, {4, 0, 0.25}, {5, 0, 0.25}}, 0.0};
const Move kShuffle{"shuffle", {{1, 2, 0.2}, {2, 2, 0.2}, {7, 1, 0.3}, {8, 1, 0.3}}, 0.05};

const std::vector<GenreStyle>& styles() {
  static const std::vector<GenreStyle> kStyles = {
      {"BR", 96, 104, "x.....x...x.....", "....x.......x...", "x.x.x.x.x.x.x.x.", "................",
       "x..x..x.", {{0, 3, 7, -1}, {8, 12, 15, -1}, {3, 7, 10, -1}, {10, 14, 17, -1}}, kSaw, kSaw,
       false, 2.0, {kToprock, kArmPump, kKickL, kKickR, kPunch, kBounce}, 0.06},
      {"PO", 112, 118, "x.......x.......", "....x.......x...", "x.x.x.x.x.x.x.x.", "....x.......x...",
       "x.x.x.x.", {{0, 4, 7, -1}, {7, 11, 14, -1}, {9, 12, 16, -1}, {5, 9, 12, -1}}, kTriangle,
       kSine, false, 0.5, {kWave, kSway, kNod, kArmPump, kBounce}, 0.04},
      {"LO", 104, 110, "x......x..x.....", "....x..x....x...", "..x...x...x...x.", "................",
       "x..xo.x.", {{0, 4, 7, 10}, {5, 9, 12, 15}, {0, 4, 7, 10}, {7, 11, 14, 17}}, kSquare, kSquare,
       true, 3.0, {kLockArms, kPunch, kNod, kKickL, kTwist}, 0.05},
      {"HO", 122, 128, "x...x...x...x...", "................", "x.x.x.x.x.x.x.x.", "....x.......x...",
       ".x.x.x.x", {{0, 3, 7, 10}, {5, 8, 12, 15}, {8, 12, 15, -1}, {7, 10, 14, 17}}, kSine, kOrgan,
       false, 1.0, {kJack, kShuffle, kBounce, kSway, kTwist}, 0.08},
  };
  return kStyles;
}

// Per-joint bound on each axis-angle component (rad): within human range.
const double kJointLimit[motion::kNumJoints] = {
    3.2,  // root: facing (yaw) may be anything; tilts stay small by construction
    1.2, 1.2, 0.6, 2.0, 2.0, 0.6, 0.6, 0.6, 0.6, 0.5, 0.5,
    0.6, 0.5, 0.5, 0.6, 1.8, 1.8, 2.2, 2.2, 1.0, 1.0, 0.5, 0.5};

uint64_t key(uint64_t seed, uint64_t a, uint64_t b = 0, uint64_t c = 0, uint64_t d = 0) {
  uint64_t h = mix64(seed + 0x9e3779b97f4a7c15ull);
  for (uint64_t v : {a, b, c, d}) h = mix64(h ^ (v + 0x632be59bd9b4e019ull));
  return h;
}

uint64_t genre_code(const std::string& g) {
  uint64_t h = 0;
  for (char c : g) h = h * 131 + static_cast<uint8_t>(c);
  return h;
}

double wave(Wave w, double phase) {  // phase in cycles
  const double p = phase - std::floor(phase);
  switch (w) {
    case kSine: return std::sin(2 * M_PI * p);
    case kTriangle: return p < 0.5 ? 4 * p - 1 : 3 - 4 * p;
    case kSquare: return p < 0.5 ? 0.6 : -0.6;
    case kSaw: return 0.7 * (2 * p - 1);
    case kOrgan:
      return 0.6 * std::sin(2 * M_PI * p) + 0.3 * std::sin(4 * M_PI * p) + 0.15 * std::sin(6 * M_PI * p);
  }
  return 0;
}

double midi_hz(double m) { return 440.0 * std::pow(2.0, (m - 69.0) / 12.0); }

class Mixer {
 public:
  Mixer(std::vector<float>& out, int sr, Rng& rng) : out_(out), sr_(sr), rng_(rng) {}
  // Adds fn(t_local) for t in [0, dur) starting at t0 seconds.
  template <class F>
  void add(double t0, double dur, F fn) {
    const int64_t i0 = static_cast<int64_t>(std::ceil(t0 * sr_));
    const int64_t n = static_cast<int64_t>(dur * sr_);
    for (int64_t i = std::max<int64_t>(0, i0); i < i0 + n && i < static_cast<int64_t>(out_.size()); ++i)
      out_[i] += static_cast<float>(fn(static_cast<double>(i) / sr_ - t0));
  }
  void kick(double t0, double gain) {
    double phase = 0, last = 0;
    add(t0, 0.3, [&](double t) {
      const double f = 48 + 100 * std::exp(-t / 0.03);
      phase += f * (t - last);
      last = t;
      return gain * std::sin(2 * M_PI * phase) * std::exp(-t / 0.12);
    });
  }
  void snare(double t0, double gain) {
    add(t0, 0.2, [&](double t) {
      const double n = 2 * rng_.uniform() - 1;
      return gain * (0.55 * n * std::exp(-t / 0.05) + 0.45 * std::sin(2 * M_PI * 190 * t) * std::exp(-t / 0.04));
    });
  }
  void hat(double t0, double gain) {
    double prev = 0;
    add(t0, 0.06, [&](double t) {
      const double n = 2 * rng_.uniform() - 1, hp = n - prev;
      prev = n;
      return gain * 0.5 * hp * std::exp(-t / 0.012);
    });
  }
  void clap(double t0, double gain) {
    add(t0, 0.15, [&](double t) {
      const double n = 2 * rng_.uniform() - 1;
      double env = std::exp(-t / 0.06);
      for (double b : {0.0, 0.011, 0.022}) env += (t >= b ? std::exp(-(t - b) / 0.006) : 0.0);
      return gain * 0.3 * n * env;
    });
  }
  void note(double t0, double dur, double hz, Wave w, double gain, double attack, double decay) {
    add(t0, dur, [&](double t) {
      const double env = std::min(1.0, t / attack) * std::exp(-t / decay) *
                         std::min(1.0, (dur - t) / 0.01);
      return gain * env * wave(w, hz * t);
    });
  }

 private:
  std::vector<float>& out_;
  int sr_;
  Rng& rng_;
};

// Shaping curve of a genre: odd, F(+-1) = +-1, so F(cos(pi b)) is flat on every beat.
double shaped(double c, double k) { return k <= 0 ? c : std::tanh(k * c) / std::tanh(k); }

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

}  // namespace

const GenreStyle& genre_style(const std::string& code) {
  for (const auto& s : styles())
    if (code == s.code) return s;
  M2C_FAIL("unknown synthetic genre '", code, "' (known: BR, PO, LO, HO)");
}

std::string synth_music_id(const std::string& genre, int song) { return str_cat("m", genre, song); }

int synth_dancer_id(const std::string& genre, int dancer) {
  static const std::map<std::string, int> kFirst = {{"BR", 4}, {"PO", 10}, {"LO", 13}, {"HO", 19}};
  auto it = kFirst.find(genre);
  M2C_CHECK(it != kFirst.end(), "unknown synthetic genre '", genre, "'");
  return it->second + dancer;
}

std::string synth_sequence_name(const std::string& genre, int dancer_id, int song, int choreo) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "g%s_sBM_cAll_d%02d_m%s%d_ch%02d", genre.c_str(), dancer_id,
                genre.c_str(), song, choreo + 1);
  return buf;
}

SynthSong synth_song(const SynthConfig& cfg, const std::string& genre, int song, uint64_t seed) {
  const GenreStyle& st = genre_style(genre);
  Rng rng(key(seed, 1, genre_code(genre), static_cast<uint64_t>(song)));
  SynthSong s;
  s.id = synth_music_id(genre, song);
  s.genre = genre;
  s.bpm = st.bpm_lo + (st.bpm_hi - st.bpm_lo) * rng.uniform_double();
  s.first_beat_s = 0.4 + 0.2 * rng.uniform_double();
  const int sr = cfg.sample_rate;
  const int64_t n = static_cast<int64_t>(std::llround(cfg.seconds * sr));
  s.samples.assign(static_cast<size_t>(n), 0.0f);
  Mixer mix(s.samples, sr, rng);
  const double spb = 60.0 / s.bpm, step = spb / 4;
  const int key_root = 40 + static_cast<int>(rng.randint(8));  // E2..B2
  const double kick_gain = 0.8 + 0.15 * rng.uniform_double();
  const double extra_kick_p = 0.15 * rng.uniform_double();  // per-song pattern variation
  for (int64_t bar = 0;; ++bar) {
    const double bar_t = s.first_beat_s + bar * 16 * step;
    if (bar_t >= cfg.seconds) break;
    const auto& chord = st.chords[bar % 4];
    for (int k = 0; k < 16; ++k) {
      const double t = bar_t + k * step;
      if (t >= cfg.seconds) break;
      if (st.kick[k] == 'x' || (k % 4 == 2 && rng.uniform_double() < extra_kick_p)) mix.kick(t, kick_gain);
      if (st.snare[k] == 'x') mix.snare(t, 0.5);
      if (st.hat[k] == 'x') mix.hat(t, 0.3);
      if (st.clap[k] == 'x') mix.clap(t, 0.5);
      if (k % 2 == 0) {
        const char b = st.bass[k / 2];
        if (b != '.') {
          const double m = key_root + chord[0] + (b == 'o' ? 12 : 0);
          mix.note(t, 0.9 * 2 * step, midi_hz(m), st.bass_wave, 0.3, 0.005, 0.25);
        }
      }
      if (st.stabs && (k % 4 == 2)) {
        for (int v = 0; v < 4; ++v)
          if (chord[v] >= 0) mix.note(t, 0.12, midi_hz(key_root + 24 + chord[v]), st.pad_wave, 0.06, 0.003, 0.06);
      }
    }
    if (!st.stabs) {
      for (int v = 0; v < 4; ++v)
        if (chord[v] >= 0)
          mix.note(bar_t, 16 * step, midi_hz(key_root + 24 + chord[v]), st.pad_wave, 0.05, 0.05, 1.5);
    }
  }
  float peak = 0;
  for (float x : s.samples) peak = std::max(peak, std::fabs(x));
  if (peak > 0)
    for (float& x : s.samples) x *= 0.9f / peak;
  for (int64_t k = 0;; ++k) {
    const double t = s.first_beat_s + k * spb;
    if (t >= cfg.seconds) break;
    s.beat_frames.push_back(static_cast<int64_t>(std::llround(t * cfg.fps)));
  }
  return s;
}

SynthDance synth_dance(const SynthConfig& cfg, const SynthSong& song, int dancer, int choreo,
                       uint64_t seed) {
  const GenreStyle& st = genre_style(song.genre);
  const uint64_t g = genre_code(song.genre);
  const int song_idx = song.id.back() - '0';
  SynthDance d;
  d.genre = song.genre;
  d.music_id = song.id;
  d.dancer = dancer;
  d.choreo = choreo;
  d.name = synth_sequence_name(song.genre, synth_dancer_id(song.genre, dancer), song_idx, choreo);
  const int64_t T = static_cast<int64_t>(std::floor(cfg.seconds * cfg.fps));
  d.frames = T;

  // The choreography (shared by the dancers of this song and choreo): segments of 4 or 8 beats.
  Rng crng(key(seed, 2, g, static_cast<uint64_t>(song_idx), static_cast<uint64_t>(choreo)));
  const double spb = 60.0 / song.bpm;
  const int n_beats = static_cast<int>((cfg.seconds - song.first_beat_s) / spb) + 2;
  struct Segment {
    int start, move;
    double amp;
  };
  std::vector<Segment> segs = {{-1000000, -1, 0.0}};  // before the first beat: neutral
  int last = -1;
  for (int b = 0; b < n_beats;) {
    int m = static_cast<int>(crng.randint(st.moves.size()));
    if (m == last) m = (m + 1) % static_cast<int>(st.moves.size());
    segs.push_back({b, m, 0.8 + 0.4 * crng.uniform_double()});
    last = m;
    b += crng.randint(2) ? 8 : 4;
  }

  // The dancer's style.
  Rng drng(key(seed, 3, g, static_cast<uint64_t>(dancer)));
  const double amp_d = 1.0 + cfg.dancer_amp_spread * (2 * drng.uniform_double() - 1);
  const int lag = cfg.dancer_max_lag_frames > 0
                      ? static_cast<int>(drng.randint(2 * cfg.dancer_max_lag_frames + 1)) - cfg.dancer_max_lag_frames
                      : 0;
  d.scaling = 90.0 + 10.0 * drng.uniform_double();
  const double yaw = 0.6 * (2 * drng.uniform_double() - 1);
  double comp_style[motion::kNumJoints][3];
  double noise_f[motion::kNumJoints][3][2], noise_p[motion::kNumJoints][3][2];
  for (int j = 0; j < motion::kNumJoints; ++j)
    for (int a = 0; a < 3; ++a) {
      comp_style[j][a] = 1.0 + 0.1 * (2 * drng.uniform_double() - 1);
      for (int k = 0; k < 2; ++k) {
        noise_f[j][a][k] = 0.2 + 0.5 * drng.uniform_double();
        noise_p[j][a][k] = 2 * M_PI * drng.uniform_double();
      }
    }
  // Per-sequence randomness (this dancer doing this choreo): the root's path.
  Rng prng(key(seed, 4, g, static_cast<uint64_t>(song_idx), static_cast<uint64_t>(choreo * 16 + dancer)));
  std::vector<std::array<double, 2>> path(static_cast<size_t>(n_beats) + 2);
  path[0] = {0.0, 0.0};
  for (size_t k = 1; k < path.size(); ++k) {
    const double ang = 2 * M_PI * prng.uniform_double();
    for (int c = 0; c < 2; ++c) {
      const double dir = c == 0 ? std::cos(ang) : std::sin(ang);
      path[k][c] = 0.85 * path[k - 1][c] + st.step_len * dir;  // bounded random walk
    }
  }

  // Neutral pose: slight knee bend, arms down.
  double base[72] = {};
  base[0 * 3 + 1] = yaw;
  base[1 * 3 + 0] = base[2 * 3 + 0] = -0.2;
  base[4 * 3 + 0] = base[5 * 3 + 0] = 0.35;
  base[3 * 3 + 0] = 0.05;
  base[16 * 3 + 2] = -1.1;
  base[17 * 3 + 2] = 1.1;
  base[18 * 3 + 1] = -0.3;
  base[19 * 3 + 1] = 0.3;

  d.poses.assign(static_cast<size_t>(T) * 72, 0.0);
  std::vector<double> root_xz(static_cast<size_t>(T) * 2);
  size_t seg = 0;
  for (int64_t f = 0; f < T; ++f) {
    const double t = static_cast<double>(f + lag) / cfg.fps;
    const double b = (t - song.first_beat_s) / spb;
    while (seg + 1 < segs.size() && b >= segs[seg + 1].start - 0.75) ++seg;
    // Cross-fade between the previous and the current segment in [start - 0.75, start - 0.25]:
    // the weights are flat on every beat, so beats keep zero joint velocity.
    double w_cur = 1.0;
    if (seg > 0) w_cur = smoothstep((b - (segs[seg].start - 0.75)) / 0.5);
    const double shape = shaped(std::cos(M_PI * b), st.shape);
    double* p = d.poses.data() + f * 72;
    for (int k = 0; k < 72; ++k) p[k] = base[k];
    double sway = 0.0;
    for (int which = 0; which < 2; ++which) {
      const size_t si = which == 0 ? seg : seg - 1;
      if (which == 1 && seg == 0) break;
      const double w = which == 0 ? w_cur : 1.0 - w_cur;
      const Segment& sg = segs[si];
      if (sg.move < 0 || w <= 0) continue;
      const Move& mv = st.moves[static_cast<size_t>(sg.move)];
      for (const Comp& c : mv.comps)
        p[c.joint * 3 + c.axis] += w * sg.amp * amp_d * comp_style[c.joint][c.axis] * c.amp * shape;
      sway += w * sg.amp * amp_d * mv.root_sway * shape;
    }
    for (int j = 1; j < motion::kNumJoints; ++j)
      for (int a = 0; a < 3; ++a) {
        double nz = 0;
        for (int k = 0; k < 2; ++k) nz += std::sin(2 * M_PI * noise_f[j][a][k] * t + noise_p[j][a][k]);
        p[j * 3 + a] += cfg.dancer_noise * 0.5 * nz;
      }
    for (int j = 0; j < motion::kNumJoints; ++j)
      for (int a = 0; a < 3; ++a) p[j * 3 + a] = std::clamp(p[j * 3 + a], -kJointLimit[j], kJointLimit[j]);
    // Root: one step per beat (progress u - sin(2 pi u) / 2 pi has zero speed on the beats).
    const double bb = std::max(0.0, b);
    const size_t k0 = std::min(static_cast<size_t>(bb), path.size() - 2);
    const double u = bb - static_cast<double>(k0);
    const double s = std::clamp(u - std::sin(2 * M_PI * u) / (2 * M_PI), 0.0, 1.0);
    root_xz[f * 2 + 0] = path[k0][0] + (path[k0 + 1][0] - path[k0][0]) * s + sway;
    root_xz[f * 2 + 1] = path[k0][1] + (path[k0 + 1][1] - path[k0][1]) * s;
  }
  // Feet on the floor: FK without translation, then lift so the lowest foot joint is at floor.
  const std::vector<double> j0 = motion::forward_kinematics(d.poses, {}, T, 1.0);
  d.trans.assign(static_cast<size_t>(T) * 3, 0.0);
  for (int64_t f = 0; f < T; ++f) {
    double lowest = 1e9;
    for (int j : {7, 8, 10, 11}) lowest = std::min(lowest, j0[(f * 24 + j) * 3 + 1]);
    const double y = cfg.floor_height - lowest;
    d.trans[f * 3 + 0] = root_xz[f * 2 + 0] * d.scaling;
    d.trans[f * 3 + 1] = y * d.scaling;
    d.trans[f * 3 + 2] = root_xz[f * 2 + 1] * d.scaling;
  }
  return d;
}

void write_wav_pcm16(const std::string& path, const std::vector<float>& samples, int sample_rate) {
  SF_INFO info{};
  info.samplerate = sample_rate;
  info.channels = 1;
  info.format = SF_FORMAT_WAV | SF_FORMAT_PCM_16;
  const std::string tmp = str_cat(path, ".tmp.", ::getpid());
  SNDFILE* f = sf_open(tmp.c_str(), SFM_WRITE, &info);
  M2C_CHECK(f, "cannot write '", path, "': ", sf_strerror(nullptr));
  sf_command(f, SFC_SET_CLIPPING, nullptr, SF_TRUE);
  const sf_count_t n = sf_write_float(f, samples.data(), static_cast<sf_count_t>(samples.size()));
  const int rc = sf_close(f);
  M2C_CHECK(n == static_cast<sf_count_t>(samples.size()) && rc == 0, "cannot write '", path,
            "': short write");
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  M2C_CHECK(!ec, "cannot rename '", tmp, "' to '", path, "': ", ec.message());
}

static io::PyValue motion_pickle_value(const SynthDance& d, double loss) {
  io::PyDict dict;
  dict.set("smpl_loss", io::PyValue(loss));
  std::vector<float> poses(d.poses.begin(), d.poses.end()), trans(d.trans.begin(), d.trans.end());
  dict.set("smpl_poses", io::make_f32({d.frames, 72}, poses.data()));
  const float sc = static_cast<float>(d.scaling);
  dict.set("smpl_scaling", io::make_f32({1}, &sc));
  dict.set("smpl_trans", io::make_f32({d.frames, 3}, trans.data()));
  return io::PyValue(std::move(dict));
}

SynthSummary write_synth_corpus(const std::string& dir, const SynthConfig& cfg, uint64_t seed) {
  const auto t_start = std::chrono::steady_clock::now();
  M2C_CHECK(!cfg.genres.empty(), "synth: no genres");
  for (const auto& g : cfg.genres) genre_style(g);
  M2C_CHECK(cfg.songs_per_genre >= 2, "synth: songs_per_genre must be >= 2 (the last is held out)");
  M2C_CHECK(cfg.dancers_per_genre >= 2 && cfg.choreos_per_song >= 2,
            "synth: need >= 2 dancers and >= 2 choreographies per song");
  io::make_dirs(dir + "/all_musics");
  io::make_dirs(dir + "/motions");
  io::make_dirs(dir + "/splits");

  const int G = static_cast<int>(cfg.genres.size()), S = cfg.songs_per_genre;
  const int D = cfg.dancers_per_genre, C = cfg.choreos_per_song;
  std::vector<SynthSong> songs(static_cast<size_t>(G * S));
  std::vector<std::string> errors(songs.size());
  M2C_PARALLEL_FOR_DYNAMIC
  for (int i = 0; i < G * S; ++i) {
    try {
      songs[i] = synth_song(cfg, cfg.genres[i / S], i % S, seed);
      write_wav_pcm16(str_cat(dir, "/all_musics/", songs[i].id, ".wav"), songs[i].samples, cfg.sample_rate);
      songs[i].samples = {};  // keep memory flat
    } catch (const std::exception& e) {
      errors[i] = e.what();
    }
  }
  for (const auto& e : errors) M2C_CHECK(e.empty(), e);

  struct SeqInfo {
    std::string name, genre, music;
    int dancer, choreo, song;
    int64_t frames;
  };
  const int per_song = D * C;
  std::vector<SeqInfo> seqs(static_cast<size_t>(G * S * per_song));
  errors.assign(seqs.size(), "");
  M2C_PARALLEL_FOR_DYNAMIC
  for (int i = 0; i < static_cast<int>(seqs.size()); ++i) {
    try {
      const int song = i / per_song, dancer = (i % per_song) / C, choreo = i % C;
      const SynthDance d = synth_dance(cfg, songs[song], dancer, choreo, seed);
      Rng lrng(key(seed, 5, static_cast<uint64_t>(i)));
      const double loss = std::round((1.0 + 2.0 * lrng.uniform_double()) * 1e4) / 1e4;
      io::write_pickle(str_cat(dir, "/motions/", d.name, ".pkl"), motion_pickle_value(d, loss));
      seqs[i] = {d.name, d.genre, d.music_id, dancer, choreo, song % S, d.frames};
    } catch (const std::exception& e) {
      errors[i] = e.what();
    }
  }
  for (const auto& e : errors) M2C_CHECK(e.empty(), e);

  // Splits like AIST++'s crossmodal ones: the last song of each genre is held out; on it,
  // test = 2 dancers doing ch02, val = 2 other (dancer, choreo) pairs; the rest of the held-out
  // song is in no split (AIST++ has such sequences too). Train = every other song.
  std::string train, val, test, ignore;
  SynthSummary sum;
  std::vector<std::string> train_names;
  for (const auto& q : seqs) {
    if (q.song < S - 1) {
      train += q.name + "\n";
      train_names.push_back(q.name);
      ++sum.train;
    } else if (q.choreo == 1 && q.dancer < 2) {
      test += q.name + "\n";
      ++sum.test;
    } else if ((q.choreo == 1 && q.dancer == 2) || (q.choreo == (C >= 3 ? 2 : 0) && q.dancer == 0)) {
      val += q.name + "\n";
      ++sum.val;
    }
  }
  // Ignored: evenly spaced train sequences; the first line has trailing whitespace, as one line
  // of AIST++'s own list does.
  for (int k = 0; k < cfg.ignore_count && k < static_cast<int>(train_names.size()); ++k) {
    const size_t at = (static_cast<size_t>(k) * 7919 + 5) % train_names.size();
    ignore += train_names[at] + (k == 0 ? "  \n" : "\n");
    ++sum.ignored;
  }
  io::atomic_write_text(dir + "/splits/crossmodal_train.txt", train);
  io::atomic_write_text(dir + "/splits/crossmodal_val.txt", val);
  io::atomic_write_text(dir + "/splits/crossmodal_test.txt", test);
  io::atomic_write_text(dir + "/ignore_list.txt", ignore);

  io::Json info;
  info["synthetic"] = true;
  info["generator"] = "m2c synth";
  info["note"] = "SYNTHETIC corpus (not AIST++): songs and dances generated by m2c synth";
  info["seed"] = seed;
  info["config"] = io::to_json(cfg);
  info["songs"] = io::Json::array();
  for (const auto& s : songs)
    info["songs"].push_back({{"id", s.id}, {"genre", s.genre}, {"bpm", s.bpm},
                             {"first_beat_s", s.first_beat_s}, {"beat_frames", s.beat_frames}});
  info["sequences"] = io::Json::array();
  for (const auto& q : seqs)
    info["sequences"].push_back({{"name", q.name}, {"genre", q.genre}, {"music", q.music},
                                 {"dancer", q.dancer}, {"choreo", q.choreo}, {"frames", q.frames}});
  io::atomic_write_text(dir + "/synth_info.json", info.dump(1) + "\n");

  sum.songs = static_cast<int>(songs.size());
  sum.sequences = static_cast<int>(seqs.size());
  sum.seconds_taken =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return sum;
}

}  // namespace m2c::data
