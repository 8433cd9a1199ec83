// The synthetic corpus: per-genre song synthesis (drums, bass, chords, timbre on a tempo grid)
// and per-genre dances (a choreography of moves from the genre's repertoire, one key pose per
// beat, eased between beats so joint-speed minima fall on the beats; synth_moves.cpp holds the
// moves, synth_rig.cpp maps pose controls to SMPL angles), written in AIST++ layout. See synth.h
// for the layout and the beat construction.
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
#include "synth_moves.h"
#include "synth_rig.h"

namespace m2c::data {

namespace {

enum Wave { kSine, kTriangle, kSquare, kSaw, kOrgan };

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
  // Dance: the repertoire (move, weight), the easing between beat keys (ramp: fraction of the
  // moving part spent accelerating and braking; hold: fraction of the beat spent still, around
  // the beat: "hits"), and the genre's nominal dancer.
  std::vector<std::pair<moves::Move, double>> repertoire;
  double ramp, hold;
  moves::Style dancer;
};

namespace {

using moves::Move;

moves::Style genre_dancer(double stance, double groove, double arm_el, double arm_elbow,
                          double pitch) {
  moves::Style st;
  st.stance = stance;
  st.groove = groove;
  st.arm_el = arm_el;
  st.arm_elbow = arm_elbow;
  st.pitch = pitch;
  return st;
}

const std::vector<GenreStyle>& styles() {
  static const std::vector<GenreStyle> kStyles = {
      {"BR", 96, 104, "x.....x...x.....", "....x.......x...", "x.x.x.x.x.x.x.x.", "................",
       "x..x..x.", {{0, 3, 7, -1}, {8, 12, 15, -1}, {3, 7, 10, -1}, {10, 14, 17, -1}}, kSaw, kSaw,
       false,
       {{Move::kToprock, 3}, {Move::kKick, 2}, {Move::kSquat, 1.5}, {Move::kFloorTouch, 1.5},
        {Move::kPunch, 1}, {Move::kTurn, 1}, {Move::kSpin, 2.5}, {Move::kJump, 1.5},
        {Move::kRunningMan, 1}, {Move::kLunge, 1}, {Move::kStepTouch, 1}},
       0.25, 0.0, genre_dancer(0.12, 0.075, 0.75, 1.2, 0.06)},
      {"PO", 112, 118, "x.......x.......", "....x.......x...", "x.x.x.x.x.x.x.x.", "....x.......x...",
       "x.x.x.x.", {{0, 4, 7, -1}, {7, 11, 14, -1}, {9, 12, 16, -1}, {5, 9, 12, -1}}, kTriangle,
       kSine, false,
       {{Move::kArmWave, 3}, {Move::kArmsUp, 2}, {Move::kLean, 2}, {Move::kBounce, 2},
        {Move::kWalk, 1}, {Move::kStepTouch, 1.5}, {Move::kTurn, 1.5}, {Move::kSpin, 0.5},
        {Move::kKick, 1}, {Move::kLunge, 1}, {Move::kJump, 0.5}},
       0.2, 0.15, genre_dancer(0.11, 0.06, 0.65, 1.0, 0.0)},
      {"LO", 104, 110, "x......x..x.....", "....x..x....x...", "..x...x...x...x.", "................",
       "x..xo.x.", {{0, 4, 7, 10}, {5, 9, 12, 15}, {0, 4, 7, 10}, {7, 11, 14, 17}}, kSquare, kSquare,
       true,
       {{Move::kLockPoint, 3}, {Move::kPunch, 2}, {Move::kKick, 2}, {Move::kKneeLift, 2},
        {Move::kLean, 1}, {Move::kSquat, 1}, {Move::kStepTouch, 1}, {Move::kWalk, 1},
        {Move::kTurn, 1}, {Move::kLunge, 2}, {Move::kJump, 0.5}},
       0.25, 0.1, genre_dancer(0.115, 0.07, 0.7, 1.3, 0.03)},
      {"HO", 122, 128, "x...x...x...x...", "................", "x.x.x.x.x.x.x.x.", "....x.......x...",
       ".x.x.x.x", {{0, 3, 7, 10}, {5, 8, 12, 15}, {8, 12, 15, -1}, {7, 10, 14, 17}}, kSine, kOrgan,
       false,
       {{Move::kJack, 2}, {Move::kSwivel, 1.5}, {Move::kSideTravel, 2.5}, {Move::kRunningMan, 2},
        {Move::kJump, 2}, {Move::kKneeLift, 1}, {Move::kTurn, 1.5}, {Move::kSpin, 2},
        {Move::kStepTouch, 1}, {Move::kWalk, 1}},
       0.3, 0.0, genre_dancer(0.12, 0.09, 0.6, 1.1, 0.04)},
  };
  return kStyles;
}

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

// Easing between two beat keys, u in [0, 1] -> progress in [0, 1]: still for hold/2 at each
// end, then a trapezoid speed profile whose smoothstep ramps take `ramp` of the moving part
// (0.5: a bell). Zero speed and acceleration at both ends, so keys joined on beats are C2.
double ease(double u, double ramp, double hold) {
  const double x = std::clamp((u - hold / 2) / (1 - hold), 0.0, 1.0);
  auto G = [](double y) { return y * y * y - y * y * y * y / 2; };  // integral of smoothstep
  const double r = ramp, total = 1 - r;
  double S;
  if (x < r) S = r * G(x / r);
  else if (x <= 1 - r) S = r / 2 + (x - r);
  else S = total - r * G((1 - x) / r);
  return S / total;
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

namespace {

// One segment of a choreography: a move for args.beats beats.
struct Segment {
  int start = 0;
  moves::Move move{};
  moves::MoveArgs args;
};

// The choreography of (song, choreo): shared by every dancer. Moves are drawn from the genre's
// repertoire by weight (never the same twice in a row) for 4 or 8 beats. A move with a direction
// (travel, turn) takes a random one while the nominal dancer is near the middle of the floor,
// and otherwise the one that ends nearer the middle, so dancers stay on the floor.
std::vector<Segment> choreography(const GenreStyle& st, int n_beats, Rng& rng) {
  double total = 0;
  for (const auto& [m, w] : st.repertoire) total += w;
  std::vector<Segment> plan;
  rig::Frame at{};
  int last = -1;
  std::vector<rig::Pose> keys;
  for (int b = 0; b < n_beats;) {
    int pick = 0;
    for (int tries = 0; tries < 8; ++tries) {
      double x = rng.uniform_double() * total;
      pick = 0;
      while (pick + 1 < static_cast<int>(st.repertoire.size()) && x >= st.repertoire[pick].second) {
        x -= st.repertoire[pick].second;
        ++pick;
      }
      if (pick != last) break;
    }
    last = pick;
    Segment sg;
    sg.start = b;
    sg.move = st.repertoire[static_cast<size_t>(pick)].first;
    sg.args.beats = rng.randint(2) ? 8 : 4;
    sg.args.amp = 0.9 + 0.2 * rng.uniform_double();
    sg.args.mirror = rng.randint(2) == 1;
    sg.args.dir = rng.randint(2) ? 1 : -1;
    sg.args.lead = -0.1 + 0.24 * rng.uniform_double();  // staggered stances, more often right ahead
    sg.args.angle = -0.5 + 0.65 * rng.uniform_double();  // the body angled, more often to the right
    // A turn starts from the stance the dancer is in (the pivot foot does not move first).
    if ((sg.move == Move::kTurn || sg.move == Move::kSpin) && !plan.empty())
      sg.args.lead = plan.back().args.lead;
    rig::Frame end;
    if (moves::move_has_direction(sg.move)) {
      double dist[2];
      for (int k = 0; k < 2; ++k) {
        moves::MoveArgs a = sg.args;
        a.dir = k == 0 ? 1 : -1;
        moves::author(sg.move, st.dancer, a, keys, end);
        const rig::Frame e = moves::compose(at, end);
        dist[k] = std::hypot(e.x, e.z);
      }
      if (std::hypot(at.x, at.z) > 0.5 || std::max(dist[0], dist[1]) > 1.2)
        sg.args.dir = dist[0] <= dist[1] ? 1 : -1;
    }
    moves::author(sg.move, st.dancer, sg.args, keys, end);
    at = moves::compose(at, end);
    plan.push_back(sg);
    b += sg.args.beats;
  }
  return plan;
}

// A dancer's way of moving: the genre's nominal dancer varied per dancer.
moves::Style dancer_style(const GenreStyle& st, const SynthConfig& cfg, Rng& rng) {
  auto sym = [&]() { return 2 * rng.uniform_double() - 1; };
  moves::Style d = st.dancer;
  d.amp = 1.0 + cfg.dancer_amp_spread * sym();
  d.stance += 0.025 * sym();
  d.lead = 0.08 * sym();
  d.toe_out = 0.12 + 0.16 * rng.uniform_double();
  d.groove *= 1.0 + 0.3 * sym();
  d.arm_el += 0.12 * sym();
  d.arm_az = 0.2 + 0.35 * rng.uniform_double();
  d.arm_elbow += 0.2 * sym();
  d.pitch += 0.05 * sym();
  d.step = 1.0 + 0.15 * sym();
  return d;
}

}  // namespace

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

  // The choreography (shared by the dancers of this song and choreo).
  Rng crng(key(seed, 2, g, static_cast<uint64_t>(song_idx), static_cast<uint64_t>(choreo)));
  const double spb = 60.0 / song.bpm;
  const int n_beats = static_cast<int>((cfg.seconds - song.first_beat_s) / spb) + 2;
  const std::vector<Segment> plan = choreography(st, n_beats, crng);
  for (const Segment& sg : plan) d.moves.push_back({sg.start, moves::move_name(sg.move)});

  // The dancer: style, timing, facing, easing, smooth noise.
  Rng drng(key(seed, 3, g, static_cast<uint64_t>(dancer)));
  const moves::Style ds = dancer_style(st, cfg, drng);
  const int lag = cfg.dancer_max_lag_frames > 0
                      ? static_cast<int>(drng.randint(2 * cfg.dancer_max_lag_frames + 1)) - cfg.dancer_max_lag_frames
                      : 0;
  d.scaling = 90.0 + 10.0 * drng.uniform_double();
  const rig::Frame start{0, 0, 0.5 * (2 * drng.uniform_double() - 1)};
  const double ramp = std::clamp(st.ramp + 0.06 * (2 * drng.uniform_double() - 1), 0.2, 0.5);
  const double hold = st.hold;
  // Smooth noise on the upper-body controls (the legs follow the feet): two sinusoids each.
  const int noisy[] = {rig::kBend, rig::kSide,   rig::kTwist, rig::kNod,
                       rig::kHead, rig::kEl,     rig::kEl + 1, rig::kAz,
                       rig::kAz + 1, rig::kElbow, rig::kElbow + 1};
  constexpr int kNoisy = sizeof(noisy) / sizeof(noisy[0]);
  double noise_f[kNoisy][2], noise_p[kNoisy][2];
  for (int i = 0; i < kNoisy; ++i)
    for (int k = 0; k < 2; ++k) {
      noise_f[i][k] = 0.2 + 0.5 * drng.uniform_double();
      noise_p[i][k] = 2 * M_PI * drng.uniform_double();
    }

  // Keys in world, one per beat; keys[0] (beat -1) is the home pose where the dance starts.
  std::vector<rig::Pose> keys = {rig::to_world(moves::home_pose(ds), start)};
  rig::Frame at = start;
  std::vector<rig::Pose> local;
  for (const Segment& sg : plan) {
    rig::Frame end;
    moves::author(sg.move, ds, sg.args, local, end);
    for (const rig::Pose& k : local) keys.push_back(rig::to_world(k, at));
    at = moves::compose(at, end);
  }

  d.poses.assign(static_cast<size_t>(T) * 72, 0.0);
  d.trans.assign(static_cast<size_t>(T) * 3, 0.0);
  const int64_t last_key = static_cast<int64_t>(keys.size()) - 1;
  for (int64_t f = 0; f < T; ++f) {
    const double t = static_cast<double>(f + lag) / cfg.fps;
    const double kb = (t - song.first_beat_s) / spb + 1.0;  // in keys (key 0 = beat -1)
    rig::Pose p;
    std::array<double, 2> arc = {0, 0};
    if (kb <= 0) {
      p = keys[0];
    } else {
      const int64_t k0 = std::min<int64_t>(static_cast<int64_t>(kb), last_key);
      const int64_t k1 = std::min<int64_t>(k0 + 1, last_key);
      const double u = std::clamp(kb - static_cast<double>(k0), 0.0, 1.0);
      p = rig::blend(keys[static_cast<size_t>(k0)], keys[static_cast<size_t>(k1)], u,
                     [&](double x) { return ease(x, ramp, hold); }, &arc);
    }
    for (int i = 0; i < kNoisy; ++i) {
      double nz = 0;
      for (int k = 0; k < 2; ++k) nz += std::sin(2 * M_PI * noise_f[i][k] * t + noise_p[i][k]);
      const double amp = noisy[i] >= rig::kEl ? 2.0 : 1.0;  // arms wobble more than the trunk
      p[noisy[i]] += cfg.dancer_noise * 0.5 * amp * nz;
    }
    const rig::RigOutput r = rig::solve(p, cfg.floor_height, arc);
    for (int k = 0; k < 72; ++k)
      d.poses[static_cast<size_t>(f * 72 + k)] = r.aa[static_cast<size_t>(k)];
    for (int c = 0; c < 3; ++c)
      d.trans[static_cast<size_t>(f * 3 + c)] = (r.root[c] - motion::kPelvisRest[c]) * d.scaling;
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
    std::vector<std::pair<int, std::string>> moves;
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
      seqs[i] = {d.name, d.genre, d.music_id, dancer, choreo, song % S, d.frames, d.moves};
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
  for (const auto& q : seqs) {
    io::Json choreo = io::Json::array();
    for (const auto& [beat, move] : q.moves) choreo.push_back({{"beat", beat}, {"move", move}});
    info["sequences"].push_back({{"name", q.name}, {"genre", q.genre}, {"music", q.music},
                                 {"dancer", q.dancer}, {"choreo", q.choreo}, {"frames", q.frames},
                                 {"moves", choreo}});
  }
  io::atomic_write_text(dir + "/synth_info.json", info.dump(1) + "\n");

  sum.songs = static_cast<int>(songs.size());
  sum.sequences = static_cast<int>(seqs.size());
  sum.seconds_taken =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return sum;
}

}  // namespace m2c::data
