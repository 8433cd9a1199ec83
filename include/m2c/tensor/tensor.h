// Tensor: the float32 value handle of m2c (STYLE C1). A Tensor is shared_ptr<Storage> + Shape +
// offset; always contiguous row-major. Copies are shallow (they share storage, like a
// shared_ptr); clone() copies the data. Views exist only where an op needs them: reshape() and
// slicing along dim 0 (slice0/select0) share storage with their source.
//
// Storage comes from a size-bucketed free-list pool (STYLE C13) reused across training steps and
// grown on demand; pool_stats() reports bytes in use and the peak. Nothing sizes memory up front.
//
// IndexTensor is the int64 companion for integer data (embedding indices, cross-entropy targets,
// VQ codes): a shape + shared int64 buffer, no views, no pool.
//
// Constness: like shared_ptr, a const Tensor handle still gives a mutable float* through data();
// const means "this handle is not re-pointed", not "the numbers are frozen".
#pragma once

#include <array>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "m2c/base/rng.h"
#include "m2c/io/ndarray.h"

namespace m2c::tensor {

// A small inline list of dimension sizes (up to kMaxDims). Empty = 0-d scalar (numel 1).
class Shape {
 public:
  static constexpr int kMaxDims = 8;
  Shape() = default;
  Shape(std::initializer_list<int64_t> dims);
  explicit Shape(const std::vector<int64_t>& dims);

  int size() const { return n_; }  // number of dimensions
  bool empty() const { return n_ == 0; }
  int64_t operator[](int i) const { return d_[i]; }
  int64_t& operator[](int i) { return d_[i]; }
  // Size of dim i; negative i counts from the end. Throws on out-of-range.
  int64_t dim(int i) const;
  // Normalises a possibly negative axis for this rank; throws naming `op` when out of range.
  int axis(int i, const char* op) const;
  int64_t numel() const;
  void push_back(int64_t v);
  const int64_t* begin() const { return d_.data(); }
  const int64_t* end() const { return d_.data() + n_; }
  std::vector<int64_t> vec() const { return {begin(), end()}; }
  std::string str() const;  // "(2, 3, 4)"; "()" for 0-d
  bool operator==(const Shape& o) const;
  bool operator!=(const Shape& o) const { return !(*this == o); }

 private:
  std::array<int64_t, kMaxDims> d_{};
  int n_ = 0;
};

// Raw pooled float buffer. Returned to the pool on destruction.
class Storage {
 public:
  explicit Storage(int64_t n_floats);  // uninitialised, 64-byte aligned
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  float* data() const { return data_; }
  int64_t capacity() const { return capacity_; }  // floats

 private:
  float* data_ = nullptr;
  int64_t capacity_ = 0;
  size_t bytes_ = 0;  // bucket size
};

class Tensor {
 public:
  Tensor() = default;  // undefined: no storage
  // Factories (all return fresh contiguous storage from the pool).
  static Tensor empty(const Shape& shape);  // uninitialised
  static Tensor zeros(const Shape& shape);
  static Tensor ones(const Shape& shape);
  static Tensor full(const Shape& shape, float value);
  static Tensor scalar(float value);  // 0-d
  // requires values.size() == shape.numel().
  static Tensor from_vector(const Shape& shape, const std::vector<float>& values);
  static Tensor from_data(const Shape& shape, const float* values);  // copies numel floats
  static Tensor randn(const Shape& shape, Rng& rng, float mean = 0.f, float stddev = 1.f);
  static Tensor uniform(const Shape& shape, Rng& rng, float lo, float hi);
  static Tensor arange(int64_t n);  // 0..n-1 as floats, shape (n)

  bool defined() const { return storage_ != nullptr; }
  const Shape& shape() const { return shape_; }
  int ndim() const { return shape_.size(); }
  int64_t dim(int i) const { return shape_.dim(i); }
  int64_t numel() const { return shape_.numel(); }
  // Pointer to element 0 (storage + offset); numel() contiguous floats. nullptr if undefined.
  float* data() const { return ptr_; }
  const std::shared_ptr<Storage>& storage() const { return storage_; }
  int64_t offset() const { return offset_; }

  // View with a new shape of the same numel; one dim may be -1 (inferred).
  Tensor reshape(const Shape& shape) const;
  // View of rows [begin, end) along dim 0 (end exclusive; requires ndim >= 1).
  Tensor slice0(int64_t begin, int64_t end) const;
  // View of row i along dim 0, with that dim removed.
  Tensor select0(int64_t i) const;

  Tensor clone() const;                     // deep copy
  void fill(float value) const;             // in place
  void copy_from(const Tensor& src) const;  // same numel required (shapes may differ)
  void add_(const Tensor& src) const;       // this += src, same shape required
  std::vector<float> to_vector() const;
  float item() const;  // requires numel() == 1
  // Element at a multi-index (bounds-checked; for tests and small code, not kernels).
  float at(std::initializer_list<int64_t> idx) const;

 private:
  std::shared_ptr<Storage> storage_;
  float* ptr_ = nullptr;  // storage_->data() + offset_, cached
  Shape shape_;
  int64_t offset_ = 0;
};

// int64 tensor for indices (embedding ids, CE targets, VQ codes). Contiguous, owns its buffer.
class IndexTensor {
 public:
  IndexTensor() = default;
  explicit IndexTensor(const Shape& shape, int64_t fill = 0);
  IndexTensor(const Shape& shape, std::vector<int64_t> values);  // requires sizes match
  bool defined() const { return data_ != nullptr; }
  const Shape& shape() const { return shape_; }
  int64_t numel() const { return shape_.numel(); }
  int64_t* data() const { return data_ ? data_->data() : nullptr; }
  const std::vector<int64_t>& values() const { return *data_; }
  IndexTensor reshape(const Shape& shape) const;  // shares the buffer

 private:
  std::shared_ptr<std::vector<int64_t>> data_;
  Shape shape_;
};

// Conversions with io::NdArray (so .npy / safetensors arrays become Tensors). from_ndarray
// converts any numeric dtype to float32; index_from_ndarray requires an integer dtype.
Tensor from_ndarray(const io::NdArray& a);
io::NdArray to_ndarray(const Tensor& t);
IndexTensor index_from_ndarray(const io::NdArray& a);
io::NdArray to_ndarray(const IndexTensor& t);

// Throws m2c::Error "<op>: shape mismatch <what_a> (..) vs <what_b> (..)" unless a == b.
void check_same_shape(const Shape& a, const Shape& b, const char* op);

// ---- Storage pool statistics (STYLE C13) ----
struct PoolStats {
  int64_t bytes_in_use = 0;       // held by live Storages (bucket sizes)
  int64_t peak_bytes_in_use = 0;  // max of bytes_in_use since the last reset_pool_peak()
  int64_t bytes_cached = 0;       // on the free lists, ready for reuse
  int64_t n_alloc = 0;            // fresh allocations from the system
  int64_t n_reuse = 0;            // allocations served from a free list
};
PoolStats pool_stats();
void reset_pool_peak();     // peak := current in-use bytes (call at the start of a step)
void release_pool_cache();  // return all cached blocks to the system
// The bucket size in bytes a request of `bytes` is rounded up to (<= 12.5% waste above 4 KiB).
size_t pool_bucket_bytes(size_t bytes);

}  // namespace m2c::tensor
