// NdArray helpers: dtype tables, conversion, byte order and memory order fixes.
#include "m2c/io/ndarray.h"

#include <cstring>

#include "m2c/base/error.h"

namespace m2c::io {

int64_t dtype_size(DType t) {
  switch (t) {
    case DType::kBool: case DType::kI8: case DType::kU8: return 1;
    case DType::kI16: case DType::kU16: case DType::kF16: case DType::kBF16: return 2;
    case DType::kI32: case DType::kU32: case DType::kF32: return 4;
    case DType::kI64: case DType::kU64: case DType::kF64: return 8;
  }
  return 0;
}

const char* dtype_name(DType t) {
  switch (t) {
    case DType::kBool: return "bool";
    case DType::kI8: return "int8";
    case DType::kU8: return "uint8";
    case DType::kI16: return "int16";
    case DType::kU16: return "uint16";
    case DType::kI32: return "int32";
    case DType::kU32: return "uint32";
    case DType::kI64: return "int64";
    case DType::kU64: return "uint64";
    case DType::kF16: return "float16";
    case DType::kF32: return "float32";
    case DType::kF64: return "float64";
    case DType::kBF16: return "bfloat16";
  }
  return "?";
}

DType dtype_from_descr(const std::string& d, bool* big_endian) {
  M2C_CHECK(d.size() >= 3, "unsupported dtype descr '", d, "'");
  const char order = d[0];
  M2C_CHECK(order == '<' || order == '>' || order == '|' || order == '=',
            "unsupported dtype descr '", d, "'");
  *big_endian = order == '>';
  const std::string k = d.substr(1);
  if (k == "b1") return DType::kBool;
  if (k == "i1") return DType::kI8;
  if (k == "u1") return DType::kU8;
  if (k == "i2") return DType::kI16;
  if (k == "u2") return DType::kU16;
  if (k == "i4") return DType::kI32;
  if (k == "u4") return DType::kU32;
  if (k == "i8") return DType::kI64;
  if (k == "u8") return DType::kU64;
  if (k == "f2") return DType::kF16;
  if (k == "f4") return DType::kF32;
  if (k == "f8") return DType::kF64;
  M2C_FAIL("unsupported dtype '", d, "' (supported: bool, int8-64, uint8-64, float16/32/64)");
}

std::string dtype_descr(DType t) {
  switch (t) {
    case DType::kBool: return "|b1";
    case DType::kI8: return "|i1";
    case DType::kU8: return "|u1";
    case DType::kI16: return "<i2";
    case DType::kU16: return "<u2";
    case DType::kI32: return "<i4";
    case DType::kU32: return "<u4";
    case DType::kI64: return "<i8";
    case DType::kU64: return "<u8";
    case DType::kF16: return "<f2";
    case DType::kF32: return "<f4";
    case DType::kF64: return "<f8";
    case DType::kBF16: M2C_FAIL("bfloat16 has no numpy dtype (convert it to float32 first)");
  }
  return "?";
}

std::string shape_str(const std::vector<int64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

int64_t NdArray::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

std::string NdArray::shape_str() const { return io::shape_str(shape); }

static float half_to_float(uint16_t h) {
  const uint32_t sign = (h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1f, mant = h & 0x3ff, bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal
      exp = 127 - 15 + 1;
      while (!(mant & 0x400)) { mant <<= 1; --exp; }
      mant &= 0x3ff;
      bits = sign | (exp << 23) | (mant << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else {
    bits = sign | ((exp - 15 + 127) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

template <class Out>
static std::vector<Out> convert(const NdArray& a) {
  const int64_t n = a.numel();
  M2C_CHECK(static_cast<int64_t>(a.bytes.size()) == n * dtype_size(a.dtype),
            "NdArray: byte size does not match shape ", a.shape_str());
  std::vector<Out> out(static_cast<size_t>(n));
  const uint8_t* p = a.bytes.data();
  auto load = [&](auto tag) {
    using T = decltype(tag);
    for (int64_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      out[i] = static_cast<Out>(v);
    }
  };
  switch (a.dtype) {
    case DType::kBool: load(uint8_t{}); for (auto& v : out) v = v != 0 ? Out(1) : Out(0); break;
    case DType::kI8: load(int8_t{}); break;
    case DType::kU8: load(uint8_t{}); break;
    case DType::kI16: load(int16_t{}); break;
    case DType::kU16: load(uint16_t{}); break;
    case DType::kI32: load(int32_t{}); break;
    case DType::kU32: load(uint32_t{}); break;
    case DType::kI64: load(int64_t{}); break;
    case DType::kU64: load(uint64_t{}); break;
    case DType::kF32: load(float{}); break;
    case DType::kF64: load(double{}); break;
    case DType::kF16:
      for (int64_t i = 0; i < n; ++i) {
        uint16_t h;
        std::memcpy(&h, p + i * 2, 2);
        out[i] = static_cast<Out>(half_to_float(h));
      }
      break;
    case DType::kBF16:  // exact: a bfloat16 is the upper 16 bits of a float32
      for (int64_t i = 0; i < n; ++i) {
        uint16_t h;
        std::memcpy(&h, p + i * 2, 2);
        const uint32_t bits = static_cast<uint32_t>(h) << 16;
        float f;
        std::memcpy(&f, &bits, 4);
        out[i] = static_cast<Out>(f);
      }
      break;
  }
  return out;
}

std::vector<float> NdArray::to_f32() const { return convert<float>(*this); }
std::vector<double> NdArray::to_f64() const { return convert<double>(*this); }
std::vector<int64_t> NdArray::to_i64() const { return convert<int64_t>(*this); }

namespace {
NdArray make_array(DType t, std::vector<int64_t> shape, const void* data) {
  NdArray a;
  a.dtype = t;
  a.shape = std::move(shape);
  a.bytes.resize(static_cast<size_t>(a.numel() * dtype_size(t)));
  if (!a.bytes.empty()) std::memcpy(a.bytes.data(), data, a.bytes.size());
  return a;
}
}  // namespace

NdArray make_f32(std::vector<int64_t> shape, const float* data) { return make_array(DType::kF32, std::move(shape), data); }
NdArray make_f64(std::vector<int64_t> shape, const double* data) { return make_array(DType::kF64, std::move(shape), data); }
NdArray make_i64(std::vector<int64_t> shape, const int64_t* data) { return make_array(DType::kI64, std::move(shape), data); }

void byteswap(NdArray& a) {
  const int64_t es = dtype_size(a.dtype);
  if (es == 1) return;
  for (size_t i = 0; i + es <= a.bytes.size(); i += es) {
    for (int64_t j = 0; j < es / 2; ++j) std::swap(a.bytes[i + j], a.bytes[i + es - 1 - j]);
  }
}

void fortran_to_c_order(NdArray& a) {
  const int nd = a.ndim();
  if (nd < 2) return;
  const int64_t es = dtype_size(a.dtype), n = a.numel();
  std::vector<uint8_t> out(a.bytes.size());
  // Fortran strides (in elements): stride[0] = 1, stride[k] = stride[k-1] * shape[k-1].
  std::vector<int64_t> fstride(nd), idx(nd, 0);
  fstride[0] = 1;
  for (int k = 1; k < nd; ++k) fstride[k] = fstride[k - 1] * a.shape[k - 1];
  for (int64_t c = 0; c < n; ++c) {
    int64_t f = 0;
    for (int k = 0; k < nd; ++k) f += idx[k] * fstride[k];
    std::memcpy(out.data() + c * es, a.bytes.data() + f * es, es);
    for (int k = nd - 1; k >= 0; --k) {  // advance the C-order multi-index
      if (++idx[k] < a.shape[k]) break;
      idx[k] = 0;
    }
  }
  a.bytes = std::move(out);
}

}  // namespace m2c::io
