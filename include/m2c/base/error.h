// m2c::Error and the checking macros every layer uses.
//
// M2C_CHECK(cond, args...) throws m2c::Error("file:line: <args joined>") when cond is false.
// Executables catch m2c::Error at main, print "error: <what>" on stderr and exit 1; tests use
// EXPECT_THROW. Messages name the thing that is wrong (the op, the file, the key) and both sides
// of a mismatch.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace m2c {

// The one exception type of the project. what() is a one-line message; hint() an optional
// second line with advice (I/O errors), printed as "HINT: ..." by the CLI.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what, std::string hint = {})
      : std::runtime_error(what), hint_(std::move(hint)) {}
  const std::string& hint() const { return hint_; }

 private:
  std::string hint_;
};

// Joins the arguments with operator<< into one string.
template <class... Args>
std::string str_cat(const Args&... args) {
  std::ostringstream os;
  (os << ... << args);
  return os.str();
}

namespace detail {
[[noreturn]] void throw_check(const char* file, int line, const std::string& msg);
}  // namespace detail

}  // namespace m2c

#define M2C_CHECK(cond, ...)                                                    \
  do {                                                                          \
    if (!(cond)) ::m2c::detail::throw_check(__FILE__, __LINE__, ::m2c::str_cat(__VA_ARGS__)); \
  } while (0)

// Unconditional failure with the same formatting.
#define M2C_FAIL(...) ::m2c::detail::throw_check(__FILE__, __LINE__, ::m2c::str_cat(__VA_ARGS__))
