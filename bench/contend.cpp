// Busy-loop neighbours for the contended figures of issue 20: N child processes that each spin on
// a core until the benchmark ends (they are killed by the destructor, and by the kernel if the
// benchmark dies first: PR_SET_PDEATHSIG).
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>

#include "bench.h"
#include "m2c/base/error.h"

namespace m2c::bench {

Contenders::Contenders(int n) {
  M2C_CHECK(n >= 0, "--contend must be >= 0, got ", n);
  const pid_t parent = getpid();
  for (int i = 0; i < n; ++i) {
    std::fflush(nullptr);
    const pid_t pid = fork();
    M2C_CHECK(pid >= 0, "--contend: fork failed");
    if (pid == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(0);  // the parent is already gone
      volatile unsigned long x = 0;
      for (;;) x = x + 1;
    }
    pids_.push_back(pid);
  }
}

Contenders::~Contenders() {
  for (const pid_t pid : pids_) kill(pid, SIGKILL);
  for (const pid_t pid : pids_) waitpid(pid, nullptr, 0);
}

}  // namespace m2c::bench
