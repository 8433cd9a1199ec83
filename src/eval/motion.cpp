// Reading and validating joint-position motions for the evaluation (see motion.h).
#include "m2c/eval/motion.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "m2c/base/error.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/io/pickle.h"

namespace m2c::eval {

namespace fs = std::filesystem;

namespace {

template <class R>
void check_finite(const std::vector<R>& v, const std::string& name) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) {
      const size_t frame = i / (kJoints * 3), joint = (i / 3) % kJoints, axis = i % 3;
      M2C_FAIL("'", name, "': non-finite joint value ", v[i], " at frame ", frame, ", joint ",
               joint, ", axis ", axis);
    }
  }
}

}  // namespace

Motion motion_from_array(const io::NdArray& a, const std::string& name) {
  M2C_CHECK(a.dtype == io::DType::kF32 || a.dtype == io::DType::kF64, "'", name, "': dtype ",
            io::dtype_name(a.dtype), ", expected float32 or float64 joint positions");
  const bool flat = a.ndim() == 2 && a.shape[1] == kJoints * 3;
  const bool joints = a.ndim() == 3 && a.shape[1] == kJoints && a.shape[2] == 3;
  M2C_CHECK(flat || joints, "'", name, "': shape ", a.shape_str(),
            ", expected (T, 72) or (T, 24, 3) joint positions");
  Motion m;
  m.frames = a.shape[0];
  M2C_CHECK(m.frames >= kMinFrames, "'", name, "': ", m.frames,
            " frames, the features need at least ", kMinFrames);
  m.is_f64 = a.dtype == io::DType::kF64;
  const size_t n = static_cast<size_t>(m.frames) * kJoints * 3;
  M2C_CHECK(a.bytes.size() == n * io::dtype_size(a.dtype), "'", name, "': ", a.bytes.size(),
            " data bytes for shape ", a.shape_str());
  if (m.is_f64) {
    m.f64.resize(n);
    std::memcpy(m.f64.data(), a.bytes.data(), n * sizeof(double));
    check_finite(m.f64, name);
  } else {
    m.f32.resize(n);
    std::memcpy(m.f32.data(), a.bytes.data(), n * sizeof(float));
    check_finite(m.f32, name);
  }
  return m;
}

bool npy_is_object(std::span<const uint8_t> bytes) {
  static const uint8_t kMagic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (bytes.size() < 10 || std::memcmp(bytes.data(), kMagic, 6) != 0) return false;
  const int major = bytes[6];
  size_t hlen = 0, start = 0;
  if (major == 1) {
    hlen = bytes[8] | (size_t{bytes[9]} << 8);
    start = 10;
  } else {
    if (bytes.size() < 12) return false;
    hlen =
        bytes[8] | (size_t{bytes[9]} << 8) | (size_t{bytes[10]} << 16) | (size_t{bytes[11]} << 24);
    start = 12;
  }
  if (start + hlen > bytes.size()) return false;
  const std::string header(reinterpret_cast<const char*>(bytes.data() + start), hlen);
  const size_t key = header.find("'descr'");
  if (key == std::string::npos) return false;
  const size_t q1 = header.find('\'', key + 7);
  if (q1 == std::string::npos) return false;
  const size_t q2 = header.find('\'', q1 + 1);
  if (q2 == std::string::npos || q2 == q1 + 1) return false;
  return header[q2 - 1] == 'O';
}

Motion parse_motion(std::span<const uint8_t> bytes, const std::string& name) {
  if (npy_is_object(bytes)) {
    const io::PyValue v = io::load_pickle(bytes, name);
    M2C_CHECK(v.is_dict(), "'", name, "': object .npy holds a ", v.type_name(),
              ", expected Bailando's dict with 'pred_position'");
    const io::PyValue* pos = v.find("pred_position");
    M2C_CHECK(pos != nullptr, "'", name, "': pickled dict has no key 'pred_position'");
    M2C_CHECK(pos->is_array(), "'", name, "': 'pred_position' is a ", pos->type_name(),
              ", expected an array");
    return motion_from_array(pos->as_array(), name);
  }
  return motion_from_array(io::parse_npy(bytes, name), name);
}

Motion load_motion(const std::string& path) { return parse_motion(io::read_file(path), path); }

std::string motion_stem(const std::string& path) {
  std::string base = fs::path(path).filename().string();
  for (const char* suffix : {".pkl.npy", ".npy"}) {
    const std::string s(suffix);
    if (base.size() > s.size() && base.compare(base.size() - s.size(), s.size(), s) == 0) {
      return base.substr(0, base.size() - s.size());
    }
  }
  return base;
}

std::vector<std::string> list_npy_files(const std::string& dir, const std::string& what) {
  std::error_code ec;
  M2C_CHECK(fs::is_directory(dir, ec), what, " folder '", dir, "' does not exist");
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string fname = e.path().filename().string();
    if (fname.size() <= 4 || fname.compare(fname.size() - 4, 4, ".npy") != 0) continue;
    if (!e.is_regular_file(ec)) continue;
    out.push_back(e.path().string());
  }
  M2C_CHECK(!ec, "cannot list ", what, " folder '", dir, "': ", ec.message());
  M2C_CHECK(!out.empty(), what, " folder '", dir, "' holds no *.npy files");
  std::sort(out.begin(), out.end());
  return out;
}

MappedFile::MappedFile(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    throw Error(str_cat("cannot open '", path, "': ", std::strerror(errno)),
                "check that the path exists and is readable");
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    M2C_FAIL("'", path, "' is not a regular file");
  }
  size_ = static_cast<size_t>(st.st_size);
  if (size_ > 0) {
    void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
    if (p == MAP_FAILED) {
      const int e = errno;
      ::close(fd);
      M2C_FAIL("cannot map '", path, "': ", std::strerror(e));
    }
    data_ = static_cast<const uint8_t*>(p);
  }
  ::close(fd);
}

MappedFile::~MappedFile() {
  if (data_) ::munmap(const_cast<uint8_t*>(data_), size_);
}

}  // namespace m2c::eval
