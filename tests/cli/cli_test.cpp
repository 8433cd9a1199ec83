// The CLI contract common to every subcommand (DESIGN §2): --help exits 0, bad input exits 1
// with a one-line "error: ..." on stderr.
#include <gtest/gtest.h>

#include "common/test_util.h"
#include "m2c/apps/commands.h"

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
