// The CLI contract common to every subcommand (DESIGN §2): --help exits 0, bad input exits 1
// with a one-line "error: ..." on stderr; `m2c info` names the build, MPI and library versions.
#include <gtest/gtest.h>

#include "common/test_util.h"
#include "m2c/apps/commands.h"
#include "m2c/audio/versions.h"
#include "m2c/dist/comm.h"

using m2c::testing::run_m2c;

TEST(Cli, MainHelpAndUnknownCommand) {
  auto r = run_m2c({"--help"});
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("usage: m2c"), std::string::npos);
  r = run_m2c({"no-such-command"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("error: unknown command 'no-such-command'", 0), 0u) << r.err;
}

TEST(Cli, EverySubcommandHasHelpAndRejectsUnknownFlags) {
  for (const auto& c : m2c::apps::commands()) {
    auto r = run_m2c({c.name, "--help"});
    EXPECT_EQ(r.exit_code, 0) << c.name << ": " << r.err;
    EXPECT_NE(r.out.find(std::string("usage: m2c ") + c.name), std::string::npos) << c.name;
    r = run_m2c({c.name, "--no-such-flag", "x"});
    EXPECT_EQ(r.exit_code, 1) << c.name;
    EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << c.name << ": " << r.err;
    // One line of error (an optional HINT line may follow).
    const auto first_nl = r.err.find('\n');
    ASSERT_NE(first_nl, std::string::npos) << c.name;
    const std::string rest = r.err.substr(first_nl + 1);
    EXPECT_TRUE(rest.empty() || rest.rfind("HINT: ", 0) == 0) << c.name << ": " << r.err;
  }
}

TEST(Cli, InfoNamesTheBuildMpiAndLibraryVersions) {
  auto r = run_m2c({"info"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("m2c ", 0), 0u) << r.out;
  for (const char* line : {"build type: ", "threads: ", "eigen: ", "openmp: ", "mpi: "})
    EXPECT_NE(r.out.find(std::string("\n") + line), std::string::npos) << line << " in\n" << r.out;
  EXPECT_NE(r.out.find(m2c::dist::built_with_mpi() ? "\nmpi: on (" + m2c::dist::mpi_library_version() + ")\n"
                                                    : std::string("\nmpi: off\n")),
            std::string::npos)
      << r.out;
  if (m2c::dist::built_with_mpi()) {
    EXPECT_NE(r.out.find("; MPI "), std::string::npos) << r.out;
  }
  for (const auto& [lib, version] : m2c::audio::library_versions()) {
    EXPECT_FALSE(version.empty()) << lib;
    EXPECT_NE(r.out.find("\n" + lib + ": " + version + "\n"), std::string::npos) << lib << " in\n" << r.out;
  }
  EXPECT_NE(r.out.find("\nlibsndfile: libsndfile-"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\nfftw: fftw-3"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\nlibsamplerate: libsamplerate-"), std::string::npos) << r.out;
}
