// AIST++ layout readers (REFERENCE.md §7) and Bailando's preprocessed JSON (§1.3):
//   ROOT/motions/<seq>.pkl      {smpl_loss, smpl_poses (N,72) or (N,24,3), smpl_scaling (1,) or
//                               (), smpl_trans (N,3)}
//   ROOT/splits/crossmodal_{train,val,test}.txt, ROOT/ignore_list.txt (or ROOT/splits/...)
//   MUSIC/<music_id>.wav        (AIST++'s all_musics folder)
// Name lists are one name per line; lines are stripped of whitespace (one AIST++ line has
// trailing blanks), empty lines skipped, and a ".json" / ".pkl" suffix dropped (Bailando's copy of
// the ignore list has ".json" on every line).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "m2c/io/ndarray.h"
#include "m2c/io/pickle.h"

namespace m2c::data {

struct AistMotion {
  int64_t frames = 0;
  std::vector<double> poses;  // (T, 72)
  std::vector<double> trans;  // (T, 3), scaled world
  double scaling = 1.0;
  double loss = 0.0;          // smpl_loss (0 if absent)
};

// Validates a loaded pickle as an AIST++ motion. Errors name `name` and the key/shape: "'x.pkl':
// smpl_poses has shape (20, 69), expected (N, 72) or (N, 24, 3)"; NaN poses are rejected with the
// frame.
AistMotion parse_aist_motion(const io::PyValue& v, const std::string& name);
AistMotion read_aist_motion(const std::string& path);
// SMPL FK of the motion (transl = trans / scaling): joints (T, 24, 3), float64.
std::vector<double> aist_motion_joints(const AistMotion& m);

// Sequence name fields: "gBR_sBM_cAll_d04_mBR0_ch01" -> music "mBR0", genre "BR".
std::string music_id_of(const std::string& seq);
std::string genre_of(const std::string& seq);

std::vector<std::string> read_name_list(const std::string& path);

struct AistSplits {
  std::vector<std::string> train_all, val, test, ignore;
  // train = crossmodal_train minus ignore; test_set = test + val (Bailando's 40); both in order.
  std::vector<std::string> train() const;
  std::vector<std::string> test_set() const;
};
// Reads ROOT/splits/crossmodal_{train,val,test}.txt and the ignore list (ROOT/ignore_list.txt,
// else ROOT/splits/ignore_list.txt, else empty with a warning). A missing split file is an error.
AistSplits read_aist_splits(const std::string& root);

// Bailando's preprocessed JSON: {"id": ..., "music_array": T x C, "dance_array": T x 72}
// (dance_array absent in the 7.5 fps music folder). Arrays come back float32, C order.
struct BailandoJson {
  std::string id;
  io::NdArray music;  // (T, C), empty shape when absent
  io::NdArray dance;  // (T, 72), empty shape when absent
};
BailandoJson read_bailando_json(const std::string& path);

}  // namespace m2c::data
