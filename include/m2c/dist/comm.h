// Collective communication for data-parallel training (issue #8): the `Comm` a training run talks
// to, with a single-process implementation that is always built and an MPI one (Open MPI) built
// only when the build has MPI (CMake M2C_MPI, define M2C_HAVE_MPI).
//
// Contract of every collective: each process of the world calls it in the same order with
// buffers of the same length; it returns when the result is in the caller's buffer. Sums are
// in place (MPI_IN_PLACE) and every process receives the same bits (the reduction of Open MPI's
// allreduce is the same on all ranks for a given size; the trainer relies on it to keep
// replicas identical and checks it at every checkpoint write).
//
// world() picks the implementation once per process: MPI when built with MPI and launched by
// mpirun/mpiexec (detected from the launcher's environment), else the single-process one; a
// process launched by a multi-process mpirun in a build without MPI is an error (N copies would
// otherwise train side by side into the same run directory).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

namespace m2c::dist {

class Comm {
 public:
  virtual ~Comm() = default;
  virtual std::string backend() const = 0;  // "local" | "mpi"
  virtual int rank() const = 0;
  virtual int size() const = 0;
  // buf <- sum over processes of buf (element-wise, in place).
  virtual void allreduce_sum(std::span<float> buf) = 0;
  virtual void allreduce_sum(std::span<double> buf) = 0;
  // buf <- root's buf on every process.
  virtual void broadcast(std::span<std::byte> buf, int root) = 0;
  virtual void barrier() = 0;
  // Ends every process of the world with `code` (MPI_Abort); used when one rank fails while the
  // others may be waiting in a collective.
  [[noreturn]] virtual void abort(int code) = 0;
  bool is_root() const { return rank() == 0; }
};

// The single-process world: rank 0 of 1, every collective is the identity.
class LocalComm final : public Comm {
 public:
  std::string backend() const override { return "local"; }
  int rank() const override { return 0; }
  int size() const override { return 1; }
  void allreduce_sum(std::span<float>) override {}
  void allreduce_sum(std::span<double>) override {}
  void broadcast(std::span<std::byte>, int root) override;
  void barrier() override {}
  [[noreturn]] void abort(int code) override;
};

// The process's world (see the file comment). The first call under mpirun initialises MPI
// (MPI_Init_thread, MPI_THREAD_FUNNELED: only the main thread communicates; OpenMP threads
// inside a rank are fine); MPI_Finalize runs at exit.
Comm& world();
// True when this build has the MPI implementation.
bool built_with_mpi();
// The MPI library's version (MPI_Get_library_version, first line) and the standard it implements
// ("...; MPI 3.1"); "" without MPI. Callable before MPI is initialised.
std::string mpi_library_version();
// Number of processes the launcher started, from its environment (OMPI_COMM_WORLD_SIZE,
// PMI_SIZE, PMIX_SIZE...); 0 when not launched by an MPI launcher.
int launcher_world_size();

// Root's string to every process (length first, then bytes).
void broadcast_string(Comm& comm, std::string& s, int root);

// A contiguous shard [begin, end) of n items for `rank` of `size`: balanced, the first n % size
// ranks get one more item, so rank 0's shard is never empty when n > 0.
struct Range {
  int64_t begin = 0, end = 0;
  int64_t size() const { return end - begin; }
};
Range shard_range(int64_t n, int rank, int size);

}  // namespace m2c::dist
