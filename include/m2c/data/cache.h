// The prepared-data cache (`m2c prepare`, DESIGN.md §4; layout fixed):
//   CACHE/manifest.json                      presets, versions, split lists, genre per sequence,
//                                            source paths, failures
//   CACHE/motions/<seq>.joints.npy           (T, 24, 3) float32, 60 fps, SMPL FK
//   CACHE/music/<music_id>.<preset>.npy      (T, 438) float32 per feature preset, each song once
// Sources: an AIST++ folder (motions/*.pkl + splits + wavs) or Bailando's preprocessed JSON
// folders. Every motions/*.pkl is prepared (the FID ground-truth set is every sequence that is not
// ignored); a listed sequence without a motion file, a malformed motion, or a missing/undecodable
// song is reported by name and skipped, the rest is kept. Re-running reuses entries whose source
// (path, size, mtime) and preset are unchanged and whose output still parses with the right shape.
// Songs are processed in parallel, with a progress bar.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "m2c/io/config.h"

namespace m2c::data {

struct PrepareConfig {
  std::vector<std::string> presets = {"bailando60", "bailando7.5"};
  bool reuse = true;
  bool music = true;  // false: motions only (no audio features)
  template <class V>
  void fields(V& v) {
    v(presets, "presets", "{bailando60,bailando7.5}", "music feature presets to compute per song");
    v(reuse, "reuse", "", "reuse valid cache entries from an earlier run");
    v(music, "music", "", "compute music features (false: joints only)");
  }
};

struct PrepareReport {
  int sequences = 0, sequences_reused = 0, songs = 0, songs_reused = 0;
  std::vector<std::pair<std::string, std::string>> failed;  // (sequence or music id, reason)
  double seconds = 0;
};

// AIST++ layout: root/motions/*.pkl, root/splits/..., music_dir/<music_id>.wav (empty music_dir:
// root/all_musics).
PrepareReport prepare_aistpp(const std::string& root, const std::string& music_dir,
                             const std::string& cache, const PrepareConfig& cfg);
// Bailando's JSON: root/aistpp_train_wav/*.json (train), root/aistpp_test_full_wav/*.json (test),
// root/aistpp_music_feat_7.5fps/<music_id>.json (7.5 fps music). Joints come from dance_array,
// the 60 fps feature from music_array (the untruncated test copy when a song has one).
PrepareReport prepare_bailando_json(const std::string& root, const std::string& cache,
                                    const PrepareConfig& cfg);

// Read access for the layers above.
class Cache {
 public:
  explicit Cache(const std::string& dir);  // reads and checks manifest.json
  const std::string& dir() const { return dir_; }
  const io::Json& manifest() const { return m_; }
  // "train" (crossmodal_train minus ignore), "val", "test", "test_set" (test + val), "gt" (every
  // prepared sequence not ignored). Only successfully prepared sequences are listed.
  std::vector<std::string> split(const std::string& which) const;
  std::string joints_path(const std::string& seq) const;
  std::string music_path(const std::string& music_id, const std::string& preset) const;
  std::string music_of(const std::string& seq) const;
  std::string genre_of(const std::string& seq) const;
  bool synthetic() const;

 private:
  std::string dir_;
  io::Json m_;
};

}  // namespace m2c::data
