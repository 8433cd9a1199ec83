// The single-process Comm, the choice of the world, and shard ranges.
#include "m2c/dist/comm.h"

#include <algorithm>
#include <cstdlib>
#include <vector>

#include "m2c/base/error.h"

namespace m2c::dist {

#if M2C_HAVE_MPI
Comm& mpi_world();  // mpi_comm.cpp
#endif

void LocalComm::broadcast(std::span<std::byte>, int root) {
  M2C_CHECK(root == 0, "broadcast: root ", root, " is not a rank of a 1-process world");
}

void LocalComm::abort(int code) { std::exit(code); }

bool built_with_mpi() {
#if M2C_HAVE_MPI
  return true;
#else
  return false;
#endif
}

#if !M2C_HAVE_MPI
std::string mpi_library_version() { return ""; }
#endif

int launcher_world_size() {
  for (const char* var : {"OMPI_COMM_WORLD_SIZE", "PMIX_SIZE", "PMI_SIZE", "MPI_LOCALNRANKS"}) {
    const char* v = std::getenv(var);
    if (v && *v) {
      const int n = std::atoi(v);
      if (n > 0) return n;
    }
  }
  // Open MPI's launcher always sets OMPI_COMM_WORLD_SIZE; PMIx alone may only set the rank.
  if (std::getenv("PMIX_RANK") || std::getenv("PMI_RANK")) return 1;
  return 0;
}

Comm& world() {
  static Comm* w = []() -> Comm* {
    const int n = launcher_world_size();
#if M2C_HAVE_MPI
    if (n > 0) return &mpi_world();
#else
    M2C_CHECK(n <= 1, "launched by mpirun with ", n, " processes, but this m2c was built without MPI "
              "(install libopenmpi-dev and re-run cmake with -DM2C_MPI=ON)");
#endif
    static LocalComm local;
    return &local;
  }();
  return *w;
}

void broadcast_string(Comm& comm, std::string& s, int root) {
  int64_t n = static_cast<int64_t>(s.size());
  comm.broadcast(std::as_writable_bytes(std::span<int64_t>(&n, 1)), root);
  s.resize(static_cast<size_t>(n));
  comm.broadcast(std::as_writable_bytes(std::span<char>(s.data(), s.size())), root);
}

Range shard_range(int64_t n, int rank, int size) {
  M2C_CHECK(size >= 1 && rank >= 0 && rank < size && n >= 0, "shard_range: rank ", rank, " of ", size,
            " for ", n, " items is invalid");
  const int64_t base = n / size, rem = n % size;
  Range r;
  r.begin = rank * base + std::min<int64_t>(rank, rem);
  r.end = r.begin + base + (rank < rem ? 1 : 0);
  return r;
}

}  // namespace m2c::dist
