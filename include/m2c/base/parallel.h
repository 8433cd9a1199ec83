// Thread control. One owner of the threads (STYLE C14): m2c's OpenMP loops; Eigen is built with
// EIGEN_DONT_PARALLELIZE and GEMMs split their work through parallel_for over disjoint outputs.
#pragma once

#include <cstdint>

namespace m2c {

int num_threads();            // threads OpenMP loops will use
void set_num_threads(int n);  // n <= 0: leave the OpenMP default (OMP_NUM_THREADS or cores)
bool in_parallel_region();

}  // namespace m2c

// Use before a `for` whose iterations write disjoint outputs.
#ifdef M2C_HAVE_OPENMP
#define M2C_PRAGMA(x) _Pragma(#x)
#define M2C_PARALLEL_FOR M2C_PRAGMA(omp parallel for schedule(static))
#define M2C_PARALLEL_FOR_IF(cond) M2C_PRAGMA(omp parallel for schedule(static) if (cond))
#define M2C_PARALLEL_FOR_DYNAMIC M2C_PRAGMA(omp parallel for schedule(dynamic, 1))
#else
#define M2C_PARALLEL_FOR
#define M2C_PARALLEL_FOR_IF(cond)
#define M2C_PARALLEL_FOR_DYNAMIC
#endif
