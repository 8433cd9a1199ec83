// The measurements that train --estimate, the trainer's timing and m2c_bench share.
#pragma once

#include <vector>

namespace m2c {

// Seconds on the steady clock (differences only).
double now_s();
// This process's peak resident set so far, in bytes (getrusage's ru_maxrss).
double peak_rss_bytes();
// The median (the mean of the middle two for an even count); 0 for no values.
double median(std::vector<double> v);

}  // namespace m2c
