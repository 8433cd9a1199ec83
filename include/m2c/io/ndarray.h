// NdArray: a typed, C-ordered block of bytes with a shape, the interchange type of the readers
// (.npy, numpy pickles, safetensors) before data becomes a Tensor or a plain vector.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace m2c::io {

// kBF16 (bfloat16: the upper half of a float32) has no numpy descr; torch and safetensors have it.
enum class DType { kBool, kI8, kU8, kI16, kU16, kI32, kU32, kI64, kU64, kF16, kF32, kF64, kBF16 };

int64_t dtype_size(DType t);
const char* dtype_name(DType t);  // numpy-style: "float32", "int64", ..., "bfloat16"
// Parses a numpy descr ("<f4", "|u1", ">i8", "<f8"); sets *big_endian. Throws on others.
DType dtype_from_descr(const std::string& descr, bool* big_endian);
std::string dtype_descr(DType t);  // little-endian descr, e.g. "<f4"; throws for kBF16

struct NdArray {
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;  // empty = 0-d scalar (numel 1)
  std::vector<uint8_t> bytes;  // C order, little-endian, numel * dtype_size

  int64_t numel() const;
  int ndim() const { return static_cast<int>(shape.size()); }
  std::string shape_str() const;  // "(T, 24, 3)" style: "(120, 24, 3)"
  // Element-wise conversion of any numeric dtype.
  std::vector<float> to_f32() const;
  std::vector<double> to_f64() const;
  std::vector<int64_t> to_i64() const;
};

NdArray make_f32(std::vector<int64_t> shape, const float* data);
NdArray make_f64(std::vector<int64_t> shape, const double* data);
NdArray make_i64(std::vector<int64_t> shape, const int64_t* data);

// Reorders a Fortran-ordered buffer (column-major, as stored) into C order in place.
void fortran_to_c_order(NdArray& a);
// Swaps the byte order of every element in place.
void byteswap(NdArray& a);

std::string shape_str(const std::vector<int64_t>& shape);

}  // namespace m2c::io
