// Per-sequence GT feature cache keyed by content: the key is a 64-bit hash of the file's bytes
// seeded with kFeatureVersion, so an edited file, a renamed copy or a new feature definition can
// never return stale features. One binary file `<dir>/features_v<version>.bin` holds every entry
// (magic, version, count, then fixed-size records); it is rewritten atomically when new entries
// were added. A corrupt or foreign file is ignored (and replaced on save).
//
// So that a warm run need not re-read every GT file to hash it, the cache also remembers each
// file's content key under its stat stamp (path, device, inode, size, mtime and ctime in ns), as
// git's index does: a file whose stamp is unchanged reuses its key, any write to it changes its
// ctime and forces a re-hash. `trust_stamps = false` always hashes.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <unordered_map>

#include "m2c/eval/features.h"

namespace m2c::eval {

// A fast non-cryptographic 64-bit hash of `bytes` (4 multiply-rotate lanes over 8-byte words,
// then the tail and the length), seeded.
uint64_t content_hash(std::span<const uint8_t> bytes, uint64_t seed);

// What stat() says about a file; equal stamps mean an unchanged file.
struct FileStamp {
  uint64_t path_hash = 0, dev = 0, ino = 0, size = 0;
  int64_t mtime_ns = 0, ctime_ns = 0;
  bool operator==(const FileStamp&) const = default;
};
FileStamp file_stamp(const std::string& path);  // throws naming the path

struct CachedFeatures {
  uint64_t file_bytes = 0;  // size of the hashed file (a second check against collisions)
  int64_t frames = 0;
  SeqFeatures features;
};

class FeatureCache {
 public:
  // Loads `<dir>/features_v<version>.bin` if present. An empty dir disables the cache.
  explicit FeatureCache(std::string dir);

  bool enabled() const { return !dir_.empty(); }
  const std::string& path() const { return path_; }
  // Key of a file's bytes (content_hash seeded with the feature version).
  static uint64_t key_of(std::span<const uint8_t> bytes);
  // Thread-safe for concurrent readers (no put() in between).
  const CachedFeatures* find(uint64_t key, uint64_t file_bytes) const;
  void put(uint64_t key, const CachedFeatures& f);
  // The content key recorded for a stamp, or 0 when unknown (thread-safe for readers).
  uint64_t key_for_stamp(const FileStamp& st) const;
  void remember_stamp(const FileStamp& st, uint64_t key);
  size_t size() const { return entries_.size(); }
  // Writes the file when entries were added; returns false (and leaves `*why` set) when the
  // directory cannot be written, so the caller can warn and go on.
  bool save(std::string* why);
  // Why the existing file was ignored on load ("" when it was read or absent).
  const std::string& load_note() const { return load_note_; }

 private:
  std::string dir_, path_, load_note_;
  std::unordered_map<uint64_t, CachedFeatures> entries_;
  std::unordered_map<uint64_t, std::pair<FileStamp, uint64_t>> stamps_;  // by path hash
  bool dirty_ = false;
};

}  // namespace m2c::eval
