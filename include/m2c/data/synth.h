// The synthetic corpus (DESIGN.md §5): songs synthesized per genre and dances built from
// per-genre moves on the song's beats, written in AIST++ layout so the rest of m2c
// reads it exactly like AIST++:
//   DIR/all_musics/m<G><k>.wav          mono 16-bit PCM at 30720 Hz (libsndfile)
//   DIR/motions/<seq>.pkl               {smpl_loss, smpl_poses (N,72) f32, smpl_scaling (1,) f32,
//                                        smpl_trans (N,3) f32} in numpy's pickle format
//   DIR/splits/crossmodal_{train,val,test}.txt, DIR/ignore_list.txt
//   DIR/synth_info.json                 "synthetic": true, per-song tempo and beat frames,
//                                        per-sequence genre/dancer/choreography, the config
// Sequence names follow AIST++: g<G>_sBM_cAll_d<DD>_m<G><k>_ch<CC>.
//
// How a dance is made (synth.cpp, synth_moves.cpp, synth_rig.cpp): a choreography per (song,
// choreo) is a sequence of moves from the genre's repertoire (toprock, kicks, squats, floor
// touches, jumps, turns, arm waves, locks, side travel, ...), 4 or 8 beats each. A move gives one
// key pose per beat in a small set of pose controls (root height/tilt, trunk bend, foot targets,
// arm directions, elbows); travel and turns are part of the move (steps along the body's own
// axes, root yaw), so the legs and the facing show where the root goes. A rig maps controls to
// SMPL angles (two-bone leg IK: planted feet stay put, squats bend the knees, jumps lift the
// feet). Dancers (per genre) differ in amplitude, stance, arm carriage, bounce, step length,
// timing, facing, easing and smooth noise; smpl_scaling differs too (it only scales smpl_trans).
//
// How beats are made to line up: the pose moves from key to key with an easing whose speed is
// zero on the beat (a trapezoid speed profile with smoothstep ramps, optionally still around the
// beat for "hits"), so every joint's speed has its minima on the beats; a foot that steps is
// lifted on a sin^2 arc between the beats. Key to key, the motion is C2 in the controls.
// Deterministic per seed: every random draw comes from an Rng keyed by (seed, song, dancer, ...).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace m2c::data {

struct SynthConfig {
  std::vector<std::string> genres = {"BR", "PO", "LO", "HO"};
  int songs_per_genre = 6;
  double seconds = 20.0;
  int dancers_per_genre = 3;
  int choreos_per_song = 6;
  int sample_rate = 30720;
  int fps = 60;
  double dancer_noise = 0.02;       // rad, smooth per-dancer wobble
  double dancer_amp_spread = 0.2;   // per-dancer amplitude factor in [1 - s, 1 + s]
  int dancer_max_lag_frames = 1;    // per-dancer timing offset in frames
  double floor_height = 0.0;        // y of the lowest foot joint (metres)
  int ignore_count = 1;             // train sequences listed in ignore_list.txt
  template <class V>
  void fields(V& v) {
    v(genres, "genres", "{BR,PO,LO,HO}", "genre codes (AIST++ style) to synthesize");
    v(songs_per_genre, "songs_per_genre", "[2,6]", "songs per genre (the last one is held out)");
    v(seconds, "seconds", "[5,600]", "song and dance length in seconds");
    v(dancers_per_genre, "dancers_per_genre", "[2,9]", "dancers per genre");
    v(choreos_per_song, "choreos_per_song", "[2,9]", "choreographies per song");
    v(sample_rate, "sample_rate", "[8000,96000]", "wav sample rate (Bailando's 60 fps rate is 30720)");
    v(fps, "fps", "{60}", "motion frame rate");
    v(dancer_noise, "dancer_noise", "[0,0.2]", "per-dancer smooth joint noise (rad)");
    v(dancer_amp_spread, "dancer_amp_spread", "[0,0.5]", "per-dancer amplitude spread");
    v(dancer_max_lag_frames, "dancer_max_lag_frames", "[0,5]", "per-dancer timing offset bound (frames)");
    v(floor_height, "floor_height", "", "height of the lowest foot joint (m)");
    v(ignore_count, "ignore_count", "[0,100]", "train sequences put in ignore_list.txt");
  }
};

// Per-genre knobs (tempo range, patterns, timbres, move set); fixed tables in synth.cpp.
struct GenreStyle;
const GenreStyle& genre_style(const std::string& code);  // throws for an unknown code

struct SynthSong {
  std::string id;     // "mBR0"
  std::string genre;  // "BR"
  double bpm = 0;
  double first_beat_s = 0;
  std::vector<float> samples;         // mono, [-1, 1]
  std::vector<int64_t> beat_frames;   // beats as 60 fps frames (rounded)
};

struct SynthDance {
  std::string name;  // AIST++ sequence name
  std::string genre, music_id;
  int dancer = 0, choreo = 0;
  int64_t frames = 0;
  std::vector<double> poses;  // (T, 72) axis-angle
  std::vector<double> trans;  // (T, 3), scaled world: (root - pelvis rest) * scaling
  double scaling = 1.0;
  std::vector<std::pair<int, std::string>> moves;  // the choreography: (first beat, move name)
};

// One song (genre index g, song index k) and one dance of it, deterministic in (seed, ...).
SynthSong synth_song(const SynthConfig& cfg, const std::string& genre, int song, uint64_t seed);
SynthDance synth_dance(const SynthConfig& cfg, const SynthSong& song, int dancer, int choreo,
                       uint64_t seed);

struct SynthSummary {
  int songs = 0, sequences = 0, train = 0, val = 0, test = 0, ignored = 0;
  double seconds_taken = 0;
};
// Writes the whole corpus under `dir` (created; existing files of the same names replaced).
SynthSummary write_synth_corpus(const std::string& dir, const SynthConfig& cfg, uint64_t seed);

// AIST++-style names.
std::string synth_music_id(const std::string& genre, int song);
std::string synth_sequence_name(const std::string& genre, int dancer_id, int song, int choreo);
// The AIST++ dancer number of the i-th dancer of a genre (BR d04-06, PO d10-12, LO d13-15,
// HO d19-21).
int synth_dancer_id(const std::string& genre, int dancer);

// Writes mono float samples as 16-bit PCM WAV with libsndfile (atomic rename).
void write_wav_pcm16(const std::string& path, const std::vector<float>& samples, int sample_rate);

}  // namespace m2c::data
