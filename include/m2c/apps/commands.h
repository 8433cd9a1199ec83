// The m2c subcommands. Each lives in src/apps/cmd_<name>.cpp and is listed once in
// src/apps/commands.cpp. run() receives the arguments after the subcommand name, returns the
// exit code, and may throw m2c::Error (printed as "error: ..." by main, exit 1).
#pragma once

#include <string>
#include <vector>

namespace m2c::apps {

struct Command {
  const char* name;
  const char* summary;
  int (*run)(const std::vector<std::string>& args);
};

const std::vector<Command>& commands();
std::string main_usage();
// The whole CLI: dispatch, --help, --version, error printing. Returns the exit code.
int run_cli(int argc, char** argv);

}  // namespace m2c::apps
