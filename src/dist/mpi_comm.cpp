// The MPI Comm (built only with M2C_HAVE_MPI): MPI_COMM_WORLD, in-place MPI_Allreduce in chunks
// of at most 2^30 elements (MPI counts are int), MPI_Bcast, MPI_Barrier, MPI_Abort.
#if M2C_HAVE_MPI
#define OMPI_SKIP_MPICXX 1  // the C API only (the deprecated C++ bindings need libmpi_cxx)
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>

#include "m2c/base/error.h"
#include "m2c/dist/comm.h"

namespace m2c::dist {

namespace {

void check_mpi(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char msg[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, msg, &len);
  M2C_FAIL("MPI ", what, " failed: ", std::string(msg, static_cast<size_t>(len)));
}

constexpr size_t kChunk = size_t{1} << 30;

class MpiComm final : public Comm {
 public:
  MpiComm() {
    int inited = 0;
    MPI_Initialized(&inited);
    if (!inited) {
      int provided = 0;
      check_mpi(MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
      std::atexit([] {
        int fin = 0;
        MPI_Finalized(&fin);
        if (!fin) MPI_Finalize();
      });
    }
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  std::string backend() const override { return "mpi"; }
  int rank() const override { return rank_; }
  int size() const override { return size_; }
  void allreduce_sum(std::span<float> buf) override { reduce(buf.data(), buf.size(), MPI_FLOAT); }
  void allreduce_sum(std::span<double> buf) override { reduce(buf.data(), buf.size(), MPI_DOUBLE); }
  void broadcast(std::span<std::byte> buf, int root) override {
    M2C_CHECK(root >= 0 && root < size_, "broadcast: root ", root, " is not a rank of ", size_);
    for (size_t i = 0; i < buf.size(); i += kChunk) {
      const int n = static_cast<int>(std::min(kChunk, buf.size() - i));
      check_mpi(MPI_Bcast(buf.data() + i, n, MPI_BYTE, root, MPI_COMM_WORLD), "MPI_Bcast");
    }
  }
  void barrier() override { check_mpi(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier"); }
  [[noreturn]] void abort(int code) override {
    std::fflush(stderr);
    MPI_Abort(MPI_COMM_WORLD, code);
    std::_Exit(code);
  }

 private:
  template <class T>
  void reduce(T* p, size_t n, MPI_Datatype type) {
    for (size_t i = 0; i < n; i += kChunk) {
      const int c = static_cast<int>(std::min(kChunk, n - i));
      check_mpi(MPI_Allreduce(MPI_IN_PLACE, p + i, c, type, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
    }
  }
  int rank_ = 0, size_ = 1;
};

}  // namespace

Comm& mpi_world() {
  static MpiComm w;
  return w;
}

std::string mpi_library_version() {
  char buf[MPI_MAX_LIBRARY_VERSION_STRING] = {};
  int len = 0, major = 0, minor = 0;
  MPI_Get_library_version(buf, &len);
  MPI_Get_version(&major, &minor);
  std::string v(buf, static_cast<size_t>(std::max(0, len)));
  v = v.substr(0, v.find('\n'));
  while (!v.empty() && (v.back() == ' ' || v.back() == '\0')) v.pop_back();
  return str_cat(v, "; MPI ", major, ".", minor);
}

}  // namespace m2c::dist
#endif  // M2C_HAVE_MPI
