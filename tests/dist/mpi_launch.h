// Test helper of the *_mpitest binaries: runs `mpirun -np N <command>` with the flags a root
// shell in a network-less container needs (--allow-run-as-root, --oversubscribe, shared-memory
// transport only, no core binding so OpenMP threads are not pinned to one core), one OpenMP
// thread per rank unless given. The launcher path is compiled in (M2C_MPIEXEC, CMake's
// MPIEXEC_EXECUTABLE); a missing launcher throws, failing the test (never skipped).
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/test_util.h"

namespace m2c::testing {

inline std::string mpiexec_path() {
#ifdef M2C_MPIEXEC
  const std::string p = M2C_MPIEXEC;
#else
  const std::string p;
#endif
  if (p.empty() || p.find("NOTFOUND") != std::string::npos || access(p.c_str(), X_OK) != 0)
    throw std::runtime_error(std::string("mpirun not found (M2C_MPIEXEC='") + p +
                             "'): install openmpi-bin and re-run cmake; MPI tests cannot run");
  return p;
}

inline std::string quote_arg(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// The path of the running executable (for tests that relaunch themselves under mpirun).
inline std::string self_exe() {
  std::vector<char> buf(4096);
  const ssize_t n = readlink("/proc/self/exe", buf.data(), buf.size() - 1);
  if (n <= 0) throw std::runtime_error("cannot read /proc/self/exe");
  return std::string(buf.data(), static_cast<size_t>(n));
}

struct LaunchResult {
  int exit_code = -1;
  std::string output;  // stdout + stderr of every rank
};

inline LaunchResult run_command(const std::string& cmd) {
  const std::string dir = scratch_dir("launch");
  std::string full = cmd;
  full += " </dev/null >";
  full += dir;
  full += "/out 2>&1";
  const int status = std::system(full.c_str());
  LaunchResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  std::ifstream f(dir + "/out", std::ios::binary);
  r.output.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  return r;
}

inline std::string mpirun_prefix(int ranks, int threads_per_rank = 1) {
  std::string cmd = quote_arg(mpiexec_path());
  cmd += " --allow-run-as-root --oversubscribe --bind-to none";
  cmd += " --mca btl self,vader --mca btl_vader_single_copy_mechanism none";
  cmd += " -x OMP_NUM_THREADS=";
  cmd += std::to_string(threads_per_rank);
  cmd += " -np ";
  cmd += std::to_string(ranks);
  return cmd;
}

inline LaunchResult run_mpi(int ranks, const std::vector<std::string>& argv, int threads_per_rank = 1) {
  std::string cmd = mpirun_prefix(ranks, threads_per_rank);
  for (const auto& a : argv) {
    cmd += ' ';
    cmd += quote_arg(a);
  }
  return run_command(cmd);
}

}  // namespace m2c::testing
