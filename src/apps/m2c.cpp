// The m2c executable: everything is in m2c::apps::run_cli.
#include "m2c/apps/commands.h"

int main(int argc, char** argv) { return m2c::apps::run_cli(argc, argv); }
