// The content-keyed GT feature cache (see feature_cache.h).
#include "m2c/eval/feature_cache.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/eval/motion.h"
#include "m2c/io/file.h"

namespace m2c::eval {

namespace {

constexpr uint64_t kP1 = 0x9E3779B185EBCA87ULL, kP2 = 0xC2B2AE3D27D4EB4FULL,
                   kP3 = 0x165667B19E3779F9ULL;
inline uint64_t rotl(uint64_t x, int r) { return (x << r) | (x >> (64 - r)); }
inline uint64_t load64(const uint8_t* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}
inline uint64_t mix(uint64_t h) {
  h ^= h >> 33;
  h *= kP2;
  h ^= h >> 29;
  h *= kP3;
  h ^= h >> 32;
  return h;
}

constexpr char kMagic[8] = {'M', '2', 'C', 'E', 'V', 'F', 'C', '2'};
// Record: key u64, file_bytes u64, frames i64, 72 + 32 float32.
constexpr size_t kRecordBytes = 8 + 8 + 8 + 4 * (kKineticDim + kManualDim);
constexpr size_t kHeaderBytes = 8 + 4 + 4 + 8;
// After the records: u64 stamp count, then (path_hash, dev, ino, size, mtime_ns, ctime_ns, key).
constexpr size_t kStampBytes = 7 * 8;

}  // namespace

uint64_t content_hash(std::span<const uint8_t> bytes, uint64_t seed) {
  const uint8_t* p = bytes.data();
  const size_t n = bytes.size();
  uint64_t l0 = seed + kP1 + kP2, l1 = seed + kP2, l2 = seed, l3 = seed - kP1;
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    l0 = rotl(l0 + load64(p + i) * kP2, 31) * kP1;
    l1 = rotl(l1 + load64(p + i + 8) * kP2, 31) * kP1;
    l2 = rotl(l2 + load64(p + i + 16) * kP2, 31) * kP1;
    l3 = rotl(l3 + load64(p + i + 24) * kP2, 31) * kP1;
  }
  uint64_t h = rotl(l0, 1) + rotl(l1, 7) + rotl(l2, 12) + rotl(l3, 18);
  for (; i + 8 <= n; i += 8) h = rotl(h ^ (load64(p + i) * kP2), 27) * kP1 + kP3;
  for (; i < n; ++i) h = rotl(h ^ (p[i] * kP1), 11) * kP2;
  return mix(h ^ static_cast<uint64_t>(n));
}

uint64_t FeatureCache::key_of(std::span<const uint8_t> bytes) {
  return content_hash(bytes, 0x6d3263ULL * 1000003ULL + kFeatureVersion);
}

FeatureCache::FeatureCache(std::string dir) : dir_(std::move(dir)) {
  if (dir_.empty()) return;
  path_ = (std::filesystem::path(dir_) / str_cat("features_v", kFeatureVersion, ".bin")).string();
  if (!io::file_exists(path_)) return;
  std::vector<uint8_t> b;
  try {
    b = io::read_file(path_);
  } catch (const Error& e) {
    load_note_ = e.what();
    return;
  }
  uint32_t version = 0, rec = 0;
  uint64_t count = 0;
  if (b.size() < kHeaderBytes || std::memcmp(b.data(), kMagic, 8) != 0) {
    load_note_ = str_cat("'", path_, "' is not an m2c feature cache; it will be rebuilt");
    return;
  }
  std::memcpy(&version, b.data() + 8, 4);
  std::memcpy(&rec, b.data() + 12, 4);
  std::memcpy(&count, b.data() + 16, 8);
  const size_t records_end = kHeaderBytes + count * kRecordBytes;
  uint64_t n_stamps = 0;
  if (b.size() >= records_end + 8) std::memcpy(&n_stamps, b.data() + records_end, 8);
  if (version != kFeatureVersion || rec != kRecordBytes || b.size() < records_end + 8 ||
      b.size() != records_end + 8 + n_stamps * kStampBytes) {
    load_note_ =
        str_cat("'", path_, "' has version ", version, " / ", b.size(), " bytes, expected version ",
                kFeatureVersion, " with ", count, " records; it will be rebuilt");
    return;
  }
  const uint8_t* p = b.data() + kHeaderBytes;
  for (uint64_t r = 0; r < count; ++r, p += kRecordBytes) {
    uint64_t key;
    CachedFeatures f;
    std::memcpy(&key, p, 8);
    std::memcpy(&f.file_bytes, p + 8, 8);
    std::memcpy(&f.frames, p + 16, 8);
    std::memcpy(f.features.kinetic.data(), p + 24, 4 * kKineticDim);
    std::memcpy(f.features.manual.data(), p + 24 + 4 * kKineticDim, 4 * kManualDim);
    entries_[key] = f;
  }
  p += 8;
  for (uint64_t r = 0; r < n_stamps; ++r, p += kStampBytes) {
    FileStamp st;
    uint64_t key;
    std::memcpy(&st.path_hash, p, 8);
    std::memcpy(&st.dev, p + 8, 8);
    std::memcpy(&st.ino, p + 16, 8);
    std::memcpy(&st.size, p + 24, 8);
    std::memcpy(&st.mtime_ns, p + 32, 8);
    std::memcpy(&st.ctime_ns, p + 40, 8);
    std::memcpy(&key, p + 48, 8);
    stamps_[st.path_hash] = {st, key};
  }
}

FileStamp file_stamp(const std::string& path) {
  struct stat s {};
  if (::stat(path.c_str(), &s) != 0) {
    throw Error(str_cat("cannot stat '", path, "': ", std::strerror(errno)),
                "check that the path exists and is readable");
  }
  FileStamp st;
  const std::string abs = std::filesystem::absolute(path).lexically_normal().string();
  st.path_hash =
      content_hash({reinterpret_cast<const uint8_t*>(abs.data()), abs.size()}, 0x7061746868ULL);
  st.dev = static_cast<uint64_t>(s.st_dev);
  st.ino = static_cast<uint64_t>(s.st_ino);
  st.size = static_cast<uint64_t>(s.st_size);
  st.mtime_ns = int64_t{s.st_mtim.tv_sec} * 1000000000 + s.st_mtim.tv_nsec;
  st.ctime_ns = int64_t{s.st_ctim.tv_sec} * 1000000000 + s.st_ctim.tv_nsec;
  return st;
}

uint64_t FeatureCache::key_for_stamp(const FileStamp& st) const {
  auto it = stamps_.find(st.path_hash);
  return it != stamps_.end() && it->second.first == st ? it->second.second : 0;
}

void FeatureCache::remember_stamp(const FileStamp& st, uint64_t key) {
  auto& slot = stamps_[st.path_hash];
  if (slot.first == st && slot.second == key) return;
  slot = {st, key};
  dirty_ = true;
}

const CachedFeatures* FeatureCache::find(uint64_t key, uint64_t file_bytes) const {
  auto it = entries_.find(key);
  if (it == entries_.end() || it->second.file_bytes != file_bytes) return nullptr;
  return &it->second;
}

void FeatureCache::put(uint64_t key, const CachedFeatures& f) {
  entries_[key] = f;
  dirty_ = true;
}

bool FeatureCache::save(std::string* why) {
  if (!enabled() || !dirty_) return true;
  std::vector<uint8_t> b(kHeaderBytes + entries_.size() * kRecordBytes + 8 +
                         stamps_.size() * kStampBytes);
  const uint32_t version = kFeatureVersion, rec = kRecordBytes;
  const uint64_t count = entries_.size();
  std::memcpy(b.data(), kMagic, 8);
  std::memcpy(b.data() + 8, &version, 4);
  std::memcpy(b.data() + 12, &rec, 4);
  std::memcpy(b.data() + 16, &count, 8);
  uint8_t* p = b.data() + kHeaderBytes;
  for (const auto& [key, f] : entries_) {
    std::memcpy(p, &key, 8);
    std::memcpy(p + 8, &f.file_bytes, 8);
    std::memcpy(p + 16, &f.frames, 8);
    std::memcpy(p + 24, f.features.kinetic.data(), 4 * kKineticDim);
    std::memcpy(p + 24 + 4 * kKineticDim, f.features.manual.data(), 4 * kManualDim);
    p += kRecordBytes;
  }
  const uint64_t n_stamps = stamps_.size();
  std::memcpy(p, &n_stamps, 8);
  p += 8;
  for (const auto& [ph, entry] : stamps_) {
    const FileStamp& st = entry.first;
    std::memcpy(p, &st.path_hash, 8);
    std::memcpy(p + 8, &st.dev, 8);
    std::memcpy(p + 16, &st.ino, 8);
    std::memcpy(p + 24, &st.size, 8);
    std::memcpy(p + 32, &st.mtime_ns, 8);
    std::memcpy(p + 40, &st.ctime_ns, 8);
    std::memcpy(p + 48, &entry.second, 8);
    p += kStampBytes;
  }
  try {
    io::make_dirs(dir_);
    io::atomic_write(path_, b);
  } catch (const Error& e) {
    if (why) *why = e.what();
    return false;
  }
  dirty_ = false;
  return true;
}

}  // namespace m2c::eval
