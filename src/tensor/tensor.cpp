// Shape, Tensor, IndexTensor and the NdArray conversions. Storage and its pool: pool.cpp.
#include "m2c/tensor/tensor.h"

#include <cmath>
#include <cstring>

#include "m2c/base/error.h"

namespace m2c::tensor {

// ---- Shape ----

Shape::Shape(std::initializer_list<int64_t> dims) {
  M2C_CHECK(static_cast<int>(dims.size()) <= kMaxDims, "Shape: at most ", kMaxDims, " dims, got ",
            dims.size());
  for (int64_t v : dims) d_[n_++] = v;
}

Shape::Shape(const std::vector<int64_t>& dims) {
  M2C_CHECK(static_cast<int>(dims.size()) <= kMaxDims, "Shape: at most ", kMaxDims, " dims, got ",
            dims.size());
  for (int64_t v : dims) d_[n_++] = v;
}

int64_t Shape::dim(int i) const {
  const int a = i < 0 ? i + n_ : i;
  M2C_CHECK(a >= 0 && a < n_, "Shape::dim: index ", i, " out of range for shape ", str());
  return d_[a];
}

int Shape::axis(int i, const char* op) const {
  const int a = i < 0 ? i + n_ : i;
  M2C_CHECK(a >= 0 && a < n_, op, ": axis ", i, " out of range for shape ", str());
  return a;
}

int64_t Shape::numel() const {
  int64_t n = 1;
  for (int i = 0; i < n_; ++i) n *= d_[i];
  return n;
}

void Shape::push_back(int64_t v) {
  M2C_CHECK(n_ < kMaxDims, "Shape: at most ", kMaxDims, " dims");
  d_[n_++] = v;
}

std::string Shape::str() const {
  std::string s = "(";
  for (int i = 0; i < n_; ++i) {
    if (i) s += ", ";
    s += std::to_string(d_[i]);
  }
  return s + ")";
}

bool Shape::operator==(const Shape& o) const {
  if (n_ != o.n_) return false;
  for (int i = 0; i < n_; ++i)
    if (d_[i] != o.d_[i]) return false;
  return true;
}

void check_same_shape(const Shape& a, const Shape& b, const char* op) {
  M2C_CHECK(a == b, op, ": shape mismatch ", a.str(), " vs ", b.str());
}

// ---- Tensor ----

static void check_dims(const Shape& s, const char* what) {
  for (int i = 0; i < s.size(); ++i)
    M2C_CHECK(s[i] >= 0, what, ": negative dimension in shape ", s.str());
}

Tensor Tensor::empty(const Shape& shape) {
  check_dims(shape, "Tensor::empty");
  Tensor t;
  t.storage_ = std::make_shared<Storage>(shape.numel());
  t.ptr_ = t.storage_->data();
  t.shape_ = shape;
  return t;
}

Tensor Tensor::zeros(const Shape& shape) { return full(shape, 0.f); }
Tensor Tensor::ones(const Shape& shape) { return full(shape, 1.f); }

Tensor Tensor::full(const Shape& shape, float value) {
  Tensor t = empty(shape);
  t.fill(value);
  return t;
}

Tensor Tensor::scalar(float value) { return full(Shape{}, value); }

Tensor Tensor::from_vector(const Shape& shape, const std::vector<float>& values) {
  M2C_CHECK(static_cast<int64_t>(values.size()) == shape.numel(),
            "Tensor::from_vector: ", values.size(), " values for shape ", shape.str());
  return from_data(shape, values.data());
}

Tensor Tensor::from_data(const Shape& shape, const float* values) {
  Tensor t = empty(shape);
  if (t.numel()) std::memcpy(t.data(), values, sizeof(float) * t.numel());
  return t;
}

Tensor Tensor::randn(const Shape& shape, Rng& rng, float mean, float stddev) {
  Tensor t = empty(shape);
  float* p = t.data();
  for (int64_t i = 0; i < t.numel(); ++i) p[i] = static_cast<float>(mean + stddev * rng.normal());
  return t;
}

Tensor Tensor::uniform(const Shape& shape, Rng& rng, float lo, float hi) {
  Tensor t = empty(shape);
  float* p = t.data();
  for (int64_t i = 0; i < t.numel(); ++i)
    p[i] = static_cast<float>(lo + (static_cast<double>(hi) - lo) * rng.uniform_double());
  return t;
}

Tensor Tensor::arange(int64_t n) {
  Tensor t = empty(Shape{n});
  for (int64_t i = 0; i < n; ++i) t.data()[i] = static_cast<float>(i);
  return t;
}

Tensor Tensor::reshape(const Shape& shape) const {
  M2C_CHECK(defined(), "reshape: undefined tensor");
  Shape s = shape;
  int infer = -1;
  int64_t known = 1;
  for (int i = 0; i < s.size(); ++i) {
    if (s[i] == -1) {
      M2C_CHECK(infer < 0, "reshape: more than one -1 in ", shape.str());
      infer = i;
    } else {
      M2C_CHECK(s[i] >= 0, "reshape: bad dimension in ", shape.str());
      known *= s[i];
    }
  }
  if (infer >= 0) {
    M2C_CHECK(known > 0 && numel() % known == 0, "reshape: cannot reshape ", shape_.str(), " to ",
              shape.str());
    s[infer] = numel() / known;
  }
  M2C_CHECK(s.numel() == numel(), "reshape: cannot reshape ", shape_.str(), " to ", shape.str());
  Tensor t = *this;
  t.shape_ = s;
  return t;
}

Tensor Tensor::slice0(int64_t begin, int64_t end) const {
  M2C_CHECK(defined() && ndim() >= 1, "slice0: needs a tensor with ndim >= 1, got ", shape_.str());
  M2C_CHECK(0 <= begin && begin <= end && end <= shape_[0], "slice0: range [", begin, ", ", end,
            ") out of bounds for shape ", shape_.str());
  const int64_t row = shape_[0] ? numel() / shape_[0] : 0;
  Tensor t = *this;
  t.shape_[0] = end - begin;
  t.offset_ = offset_ + begin * row;
  t.ptr_ = ptr_ + begin * row;
  return t;
}

Tensor Tensor::select0(int64_t i) const {
  M2C_CHECK(defined() && ndim() >= 1, "select0: needs a tensor with ndim >= 1, got ", shape_.str());
  M2C_CHECK(0 <= i && i < shape_[0], "select0: index ", i, " out of bounds for shape ",
            shape_.str());
  const int64_t row = numel() / shape_[0];
  Shape s;
  for (int d = 1; d < ndim(); ++d) s.push_back(shape_[d]);
  Tensor t = *this;
  t.shape_ = s;
  t.offset_ = offset_ + i * row;
  t.ptr_ = ptr_ + i * row;
  return t;
}

Tensor Tensor::clone() const {
  if (!defined()) return {};
  return from_data(shape_, data());
}

void Tensor::fill(float value) const {
  float* p = data();
  const int64_t n = numel();
  for (int64_t i = 0; i < n; ++i) p[i] = value;
}

void Tensor::copy_from(const Tensor& src) const {
  M2C_CHECK(src.numel() == numel(), "copy_from: ", src.shape().str(), " into ", shape_.str());
  if (numel() && src.data() != data()) std::memmove(data(), src.data(), sizeof(float) * numel());
}

void Tensor::add_(const Tensor& src) const {
  check_same_shape(shape_, src.shape(), "add_");
  float* p = data();
  const float* s = src.data();
  const int64_t n = numel();
  for (int64_t i = 0; i < n; ++i) p[i] += s[i];
}

std::vector<float> Tensor::to_vector() const {
  if (!defined()) return {};
  return std::vector<float>(data(), data() + numel());
}

float Tensor::item() const {
  M2C_CHECK(defined() && numel() == 1, "item: needs exactly one element, got shape ", shape_.str());
  return data()[0];
}

float Tensor::at(std::initializer_list<int64_t> idx) const {
  M2C_CHECK(static_cast<int>(idx.size()) == ndim(), "at: ", idx.size(), " indices for shape ",
            shape_.str());
  int64_t flat = 0;
  int d = 0;
  for (int64_t i : idx) {
    M2C_CHECK(0 <= i && i < shape_[d], "at: index ", i, " out of range in dim ", d, " of ",
              shape_.str());
    flat = flat * shape_[d] + i;
    ++d;
  }
  return data()[flat];
}

// ---- IndexTensor ----

IndexTensor::IndexTensor(const Shape& shape, int64_t fill)
    : data_(std::make_shared<std::vector<int64_t>>(shape.numel(), fill)), shape_(shape) {}

IndexTensor::IndexTensor(const Shape& shape, std::vector<int64_t> values)
    : data_(std::make_shared<std::vector<int64_t>>(std::move(values))), shape_(shape) {
  M2C_CHECK(static_cast<int64_t>(data_->size()) == shape.numel(), "IndexTensor: ", data_->size(),
            " values for shape ", shape.str());
}

IndexTensor IndexTensor::reshape(const Shape& shape) const {
  M2C_CHECK(shape.numel() == numel(), "IndexTensor::reshape: cannot reshape ", shape_.str(), " to ",
            shape.str());
  IndexTensor t = *this;
  t.shape_ = shape;
  return t;
}

// ---- NdArray conversions ----

Tensor from_ndarray(const io::NdArray& a) {
  const std::vector<float> v = a.to_f32();
  return Tensor::from_vector(Shape(a.shape), v);
}

io::NdArray to_ndarray(const Tensor& t) {
  M2C_CHECK(t.defined(), "to_ndarray: undefined tensor");
  return io::make_f32(t.shape().vec(), t.data());
}

IndexTensor index_from_ndarray(const io::NdArray& a) {
  using io::DType;
  const bool is_int = a.dtype == DType::kI8 || a.dtype == DType::kU8 || a.dtype == DType::kI16 ||
                      a.dtype == DType::kU16 || a.dtype == DType::kI32 || a.dtype == DType::kU32 ||
                      a.dtype == DType::kI64 || a.dtype == DType::kU64 || a.dtype == DType::kBool;
  M2C_CHECK(is_int, "index_from_ndarray: needs an integer array, got ", io::dtype_name(a.dtype));
  return IndexTensor(Shape(a.shape), a.to_i64());
}

io::NdArray to_ndarray(const IndexTensor& t) {
  io::NdArray a;
  a.dtype = io::DType::kI64;
  a.shape = t.shape().vec();
  a.bytes.resize(sizeof(int64_t) * t.numel());
  if (t.numel()) std::memcpy(a.bytes.data(), t.data(), a.bytes.size());
  return a;
}

}  // namespace m2c::tensor
