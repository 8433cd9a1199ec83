// .npy round trips, numpy-written files from tests/data/reference, and corrupt-file errors.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "common/test_util.h"
#include "m2c/base/error.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::io {

using m2c::testing::reference_file;
using m2c::testing::scratch_dir;

TEST(Npy, RoundTripFloat32) {
  const std::string dir = scratch_dir("npy");
  std::vector<float> v(2 * 3 * 4);
  for (size_t i = 0; i < v.size(); ++i) v[i] = 0.5f * float(i) - 3.0f;
  write_npy_f32(dir + "/a.npy", {2, 3, 4}, v.data());
  NdArray a = read_npy(dir + "/a.npy");
  EXPECT_EQ(a.dtype, DType::kF32);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3, 4}));
  EXPECT_EQ(a.to_f32(), v);
  // The header is 64-byte aligned as numpy writes it.
  const auto bytes = read_file(dir + "/a.npy");
  EXPECT_EQ((bytes.size() - v.size() * 4) % 64, 0u);
}

TEST(Npy, OneAndZeroDimShapes) {
  const std::string dir = scratch_dir("npy");
  float x = 2.5f;
  write_npy_f32(dir + "/s.npy", {}, &x);
  EXPECT_EQ(read_npy(dir + "/s.npy").to_f32(), std::vector<float>{2.5f});
  std::vector<float> v = {1, 2, 3};
  write_npy_f32(dir + "/v.npy", {3}, v.data());
  const auto bytes = read_file(dir + "/v.npy");
  const std::string header(bytes.begin() + 10, bytes.end());
  EXPECT_NE(header.find("'shape': (3,)"), std::string::npos) << header;
  EXPECT_EQ(read_npy(dir + "/v.npy").shape, std::vector<int64_t>{3});
}

TEST(Npy, ReadsNumpyWrittenReferenceFiles) {
  // Bailando's 438-d feature as numpy saved it (float32, 2-D).
  NdArray a = read_npy(reference_file("audio/synth_clicks_120bpm.sr3840.feat438.npy"));
  ASSERT_EQ(a.ndim(), 2);
  EXPECT_EQ(a.shape[1], 438);
  EXPECT_GT(a.shape[0], 10);
  // A (72,) kinetic feature.
  NdArray k = read_npy(reference_file("metrics/features/pred_00_groove.kinetic.npy"));
  EXPECT_EQ(k.shape, std::vector<int64_t>{72});
  for (float f : k.to_f32()) EXPECT_TRUE(std::isfinite(f));
}

static std::vector<uint8_t> make_npy(const std::string& header_dict, size_t data_bytes,
                                     int major = 1) {
  std::string h = header_dict;
  const size_t pre = major == 1 ? 10 : 12;
  h.append((64 - (pre + h.size() + 1) % 64) % 64, ' ');
  h += '\n';
  std::vector<uint8_t> out = {0x93, 'N', 'U', 'M', 'P', 'Y', uint8_t(major), 0};
  out.push_back(h.size() & 0xff);
  out.push_back((h.size() >> 8) & 0xff);
  if (major != 1) {
    out.push_back(0);
    out.push_back(0);
  }
  out.insert(out.end(), h.begin(), h.end());
  out.resize(out.size() + data_bytes, 0);
  return out;
}

TEST(Npy, FortranOrderBigEndianAndVersion2) {
  // 2x3 float64 Fortran order: memory holds columns.
  auto b = make_npy("{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }", 48);
  const size_t off = b.size() - 48;
  const double col[6] = {0, 3, 1, 4, 2, 5};  // a[i][j] = 3*i + j stored column-major
  std::memcpy(b.data() + off, col, 48);
  NdArray a = parse_npy(b, "f.npy");
  EXPECT_EQ(a.to_f64(), (std::vector<double>{0, 1, 2, 3, 4, 5}));

  auto be = make_npy("{'descr': '>i4', 'fortran_order': False, 'shape': (2,), }", 8, 2);
  const size_t o2 = be.size() - 8;
  const uint8_t vals[8] = {0, 0, 0, 7, 0xff, 0xff, 0xff, 0xfe};
  std::memcpy(be.data() + o2, vals, 8);
  EXPECT_EQ(parse_npy(be, "be.npy").to_i64(), (std::vector<int64_t>{7, -2}));
}

TEST(Npy, CorruptFilesGiveOneLineErrorsNamingTheFile) {
  auto expect_error = [](const std::vector<uint8_t>& b, const std::string& needle) {
    try {
      parse_npy(b, "bad.npy");
      ADD_FAILURE() << "no error for case '" << needle << "'";
    } catch (const Error& e) {
      const std::string w = e.what();
      EXPECT_NE(w.find("bad.npy"), std::string::npos) << w;
      EXPECT_NE(w.find(needle), std::string::npos) << w;
      EXPECT_EQ(w.find('\n'), std::string::npos) << w;
    }
  };
  expect_error({'n', 'o', 'p', 'e', 0, 0, 0, 0, 0, 0, 0}, "bad magic");
  auto ok = make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4), }", 64);
  std::vector<uint8_t> trunc(ok.begin(), ok.end() - 10);
  expect_error(trunc, "truncated");
  std::vector<uint8_t> trunc_header(ok.begin(), ok.begin() + 30);
  expect_error(trunc_header, "truncated");
  expect_error(make_npy("{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }", 8),
               "unsupported dtype");
  expect_error(make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1,), 'x': 1}", 4),
               "unknown key");
  expect_error(make_npy("{'descr': '<f4', 'shape': (1,), }", 4), "missing");
  expect_error(make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999, 99999999999), }", 4),
               "too large");
}

TEST(Npy, MissingFileErrorHasHint) {
  try {
    read_npy("/nonexistent/x.npy");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/x.npy"), std::string::npos);
    EXPECT_FALSE(e.hint().empty());
  }
}

TEST(File, AtomicWriteLeavesNoTempFile) {
  const std::string dir = scratch_dir("file");
  atomic_write_text(dir + "/x.txt", "hello");
  atomic_write_text(dir + "/x.txt", "world");
  EXPECT_EQ(read_text_file(dir + "/x.txt"), "world");
  int n = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) (void)e, ++n;
  EXPECT_EQ(n, 1);
  EXPECT_THROW(atomic_write_text(dir + "/no/such/dir/x.txt", "a"), Error);
}

}  // namespace m2c::io
