// Formatting of m2c::Error messages: "<basename>:<line>: <message>".
#include "m2c/base/error.h"

#include <cstring>

namespace m2c::detail {

void throw_check(const char* file, int line, const std::string& msg) {
  const char* base = std::strrchr(file, '/');
  base = base ? base + 1 : file;
  throw Error(str_cat(msg, " [", base, ":", line, "]"));
}

}  // namespace m2c::detail
