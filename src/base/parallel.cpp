// OpenMP thread-count control; a serial fallback when built without OpenMP.
#include "m2c/base/parallel.h"

#ifdef M2C_HAVE_OPENMP
#include <omp.h>
#endif

namespace m2c {

int num_threads() {
#ifdef M2C_HAVE_OPENMP
  return omp_get_max_threads();
#else
  return 1;
#endif
}

void set_num_threads(int n) {
#ifdef M2C_HAVE_OPENMP
  if (n > 0) omp_set_num_threads(n);
#else
  (void)n;
#endif
}

bool in_parallel_region() {
#ifdef M2C_HAVE_OPENMP
  return omp_in_parallel() != 0;
#else
  return false;
#endif
}

}  // namespace m2c
