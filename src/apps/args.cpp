// Strict flag parsing for the m2c subcommands.
#include "m2c/apps/args.h"

#include <sstream>

#include "m2c/base/error.h"

namespace m2c::apps {

Args::Args(std::string command, std::string summary)
    : command_(std::move(command)), summary_(std::move(summary)) {}

Args& Args::option(const std::string& name, const std::string& metavar, const std::string& help,
                   bool required, const std::string& default_value) {
  order_.push_back(name);
  specs_[name] = Spec{metavar, help, default_value, required, false, false};
  return *this;
}

Args& Args::multi(const std::string& name, const std::string& metavar, const std::string& help) {
  order_.push_back(name);
  specs_[name] = Spec{metavar, help, "", false, false, true};
  return *this;
}

Args& Args::flag(const std::string& name, const std::string& help) {
  order_.push_back(name);
  specs_[name] = Spec{"", help, "", false, true, false};
  return *this;
}

bool Args::parse(const std::vector<std::string>& argv) {
  for (size_t i = 0; i < argv.size(); ++i) {
    std::string a = argv[i];
    if (a == "--help" || a == "-h") return false;
    M2C_CHECK(a.rfind("--", 0) == 0, command_, ": unexpected argument '", a, "' (see --help)");
    std::string name = a.substr(2), value;
    bool inline_value = false;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      inline_value = true;
    }
    auto it = specs_.find(name);
    M2C_CHECK(it != specs_.end(), command_, ": unknown option '--", name, "' (see --help)");
    if (it->second.is_flag) {
      M2C_CHECK(!inline_value, command_, ": --", name, " takes no value");
      values_[name] = {"1"};
      continue;
    }
    if (!inline_value) {
      M2C_CHECK(i + 1 < argv.size(), command_, ": --", name, " needs a value (",
                it->second.metavar, ")");
      value = argv[++i];
    }
    if (it->second.is_multi) {
      values_[name].push_back(value);
    } else {
      M2C_CHECK(!values_.count(name), command_, ": --", name, " given twice");
      values_[name] = {value};
    }
  }
  for (const auto& n : order_) {
    const Spec& s = specs_.at(n);
    M2C_CHECK(!s.required || values_.count(n), command_, ": missing required option --", n,
              " ", s.metavar, " (see --help)");
  }
  return true;
}

std::string Args::usage() const {
  std::ostringstream os;
  os << "usage: m2c " << command_;
  for (const auto& n : order_) {
    const Spec& s = specs_.at(n);
    std::string f = "--" + n + (s.is_flag ? "" : " " + s.metavar);
    os << " " << (s.required ? f : "[" + f + "]");
    if (s.is_multi) os << "...";
  }
  os << "\n\n" << summary_ << "\n\noptions:\n";
  for (const auto& n : order_) {
    const Spec& s = specs_.at(n);
    os << "  --" << n << (s.is_flag ? "" : " " + s.metavar) << "\n      " << s.help;
    if (!s.def.empty()) os << " (default: " << s.def << ")";
    os << "\n";
  }
  os << "  --help\n      show this help\n";
  return os.str();
}

bool Args::has(const std::string& name) const {
  return values_.count(name) || (specs_.count(name) && !specs_.at(name).def.empty());
}

std::string Args::get(const std::string& name) const {
  auto it = values_.find(name);
  if (it != values_.end()) return it->second.back();
  auto s = specs_.find(name);
  M2C_CHECK(s != specs_.end(), "Args::get: undeclared option '", name, "'");
  return s->second.def;
}

int Args::get_int(const std::string& name) const {
  const std::string v = get(name);
  try {
    size_t used = 0;
    const long long x = std::stoll(v, &used);
    if (used == v.size() && x >= INT32_MIN && x <= INT32_MAX) return static_cast<int>(x);
  } catch (...) {
  }
  M2C_FAIL(command_, ": --", name, " expects an integer, got '", v, "'");
}

double Args::get_double(const std::string& name) const {
  const std::string v = get(name);
  try {
    size_t used = 0;
    const double x = std::stod(v, &used);
    if (used == v.size()) return x;
  } catch (...) {
  }
  M2C_FAIL(command_, ": --", name, " expects a number, got '", v, "'");
}

bool Args::get_flag(const std::string& name) const { return values_.count(name) > 0; }

std::vector<std::string> Args::get_all(const std::string& name) const {
  auto it = values_.find(name);
  return it == values_.end() ? std::vector<std::string>{} : it->second;
}

}  // namespace m2c::apps
