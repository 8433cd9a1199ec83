// The m2c executable: everything is in m2c::apps::run_cli.
#include "m2c/apps/commands.h"
#include "m2c/base/parallel.h"

int main(int argc, char** argv) {
  m2c::bound_openmp_spin(argv);  // may re-execute this program once, before anything else runs
  return m2c::apps::run_cli(argc, argv);
}
