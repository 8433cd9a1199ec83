// A small, strict command-line parser for the m2c subcommands: every flag is declared with its
// help text; an unknown flag, a missing value or a missing required flag is an m2c::Error that
// names it. `--help` is recognised by the caller through help_requested().
#pragma once

#include <map>
#include <string>
#include <vector>

namespace m2c::apps {

class Args {
 public:
  Args(std::string command, std::string summary);
  // Declares --name taking a value. `metavar` is shown in the usage ("FILE").
  Args& option(const std::string& name, const std::string& metavar, const std::string& help,
               bool required = false, const std::string& default_value = "");
  // Declares --name taking a value that may repeat (--set a=1 --set b=2).
  Args& multi(const std::string& name, const std::string& metavar, const std::string& help);
  // Declares a boolean --name.
  Args& flag(const std::string& name, const std::string& help);

  // Parses; returns false when --help was given (usage() should then be printed).
  bool parse(const std::vector<std::string>& argv);
  std::string usage() const;

  bool has(const std::string& name) const;  // given on the command line (or has a default)
  std::string get(const std::string& name) const;
  int get_int(const std::string& name) const;
  double get_double(const std::string& name) const;
  bool get_flag(const std::string& name) const;
  std::vector<std::string> get_all(const std::string& name) const;

 private:
  struct Spec {
    std::string metavar, help, def;
    bool required = false, is_flag = false, is_multi = false;
  };
  std::string command_, summary_;
  std::vector<std::string> order_;
  std::map<std::string, Spec> specs_;
  std::map<std::string, std::vector<std::string>> values_;
};

}  // namespace m2c::apps
