// Joint-position motions as the evaluation reads them (DESIGN §2 `evaluate`): (T, 24, 3) SMPL
// joints in metres, y-up, 60 fps, from `.npy` arrays shaped (T, 72) or (T, 24, 3) (float32 or
// float64) or from Bailando's `<seq>.pkl.npy` outputs (an .npy of dtype object holding a pickled
// dict with `pred_position`). The values keep their dtype: Bailando's metric code does its
// arithmetic in the array's own precision, and the features mirror that (REFERENCE.md §4).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "m2c/io/ndarray.h"

namespace m2c::eval {

constexpr int kJoints = 24;

// A validated motion: frames >= kMinFrames, every value finite. Exactly one of f32 / f64 holds
// the (T, 24, 3) C-ordered positions, as stored in the file (absolute, not root-relative).
struct Motion {
  int64_t frames = 0;
  bool is_f64 = false;
  std::vector<float> f32;
  std::vector<double> f64;
};

// The kinetic features need a central acceleration window, hence 3 frames at least.
constexpr int64_t kMinFrames = 3;

// Validates and copies an array: shape (T, 72) or (T, 24, 3), dtype float32/float64, T >= 3,
// all values finite. Errors name `name` and what is wrong ("'x.npy': non-finite joint value nan
// at frame 12, joint 3, axis 1").
Motion motion_from_array(const io::NdArray& a, const std::string& name);

// True when the bytes are an .npy whose dtype is object ('|O'), i.e. a pickle after the header.
bool npy_is_object(std::span<const uint8_t> bytes);
// Parses a file's bytes: a plain .npy array, or an object .npy (Bailando `<seq>.pkl.npy`) whose
// pickled dict holds `pred_position`.
Motion parse_motion(std::span<const uint8_t> bytes, const std::string& name);
Motion load_motion(const std::string& path);

// "<dir>/gBR_x.pkl.npy" -> "gBR_x"; "a/b.npy" -> "b" (the suffix ".pkl.npy" or ".npy" removed).
std::string motion_stem(const std::string& path);
// Every regular file named *.npy directly inside `dir`, sorted by name. Throws when the
// directory is missing or holds none.
std::vector<std::string> list_npy_files(const std::string& dir, const std::string& what);

// Fast whole-file read (POSIX read into a sized buffer).


// A read-only memory map of a whole file (no copy: the GT pass hashes 1,363 files per run).
class MappedFile {
 public:
  explicit MappedFile(const std::string& path);  // throws naming the path
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  std::span<const uint8_t> bytes() const { return {data_, size_}; }

 private:
  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
};

}  // namespace m2c::eval
