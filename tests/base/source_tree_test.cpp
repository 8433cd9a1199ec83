// The source tree is self-contained (issue 16): a clone placed in an empty folder builds and
// passes its tests, so no build step, test, test helper or tool may refer to the workplace folder
// beside the clone (the one the reference outputs were copied from into tests/data/reference).
// Only bench/ (the optional PyTorch comparison, --compare-torch) and prose (*.md) may name it.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;

// Files that build, test or run something: source, build scripts, configs, shell and Python tools.
bool is_checked_file(const fs::path& p) {
  static const std::set<std::string> kExt = {".cpp", ".h",  ".hpp", ".cc",  ".c",    ".txt",
                                             ".cmake", ".py", ".sh",  ".json", ".in"};
  const std::string name = p.filename().string();
  if (name == "run" || name == "CMakeLists.txt") return true;
  return kExt.count(p.extension().string()) > 0;
}

TEST(SourceTree, NothingOutsideBenchRefersToTheFolderBesideTheClone) {
  const fs::path root = M2C_SOURCE_DIR;
  // Built at run time so that this file does not match itself.
  const std::string dotdot = std::string("..") + "/" + "shared";
  const std::vector<std::string> needles = {dotdot + "/", std::string("shared") + "/reference",
                                            std::string("shared") + "/bench", dotdot + "\""};
  std::vector<fs::path> tops = {root / "CMakeLists.txt"};
  for (const char* d : {"src", "include", "tests", "tools", "configs", ".ci", "data"})
    if (fs::exists(root / d)) tops.push_back(root / d);
  std::ostringstream bad;
  int files = 0, hits = 0;
  auto check = [&](const fs::path& p) {
    if (!is_checked_file(p)) return;
    ++files;
    std::ifstream f(p);
    std::string line;
    for (int ln = 1; std::getline(f, line); ++ln)
      for (const auto& n : needles)
        if (line.find(n) != std::string::npos) {
          bad << "  " << fs::relative(p, root).string() << ":" << ln << ": " << line << "\n";
          ++hits;
          break;
        }
  };
  for (const auto& t : tops) {
    if (fs::is_regular_file(t)) {
      check(t);
      continue;
    }
    for (auto it = fs::recursive_directory_iterator(t); it != fs::recursive_directory_iterator(); ++it) {
      // The reference outputs are data (their own JSON names no paths), not code.
      if (it->is_directory() && it->path() == root / "tests" / "data" / "reference") {
        it.disable_recursion_pending();
        continue;
      }
      if (it->is_regular_file()) check(it->path());
    }
  }
  EXPECT_GT(files, 100) << "the walk found too few files under " << root;
  EXPECT_EQ(hits, 0) << hits << " line(s) refer to the folder beside the clone:\n" << bad.str();
}

// Every file a test reads through testing::reference_file lives in the source tree.
TEST(SourceTree, ReferenceCopyIsInTheTree) {
  const fs::path ref = fs::path(M2C_SOURCE_DIR) / "tests" / "data" / "reference";
  for (const char* d : {"audio", "metrics", "pickles"}) EXPECT_TRUE(fs::is_directory(ref / d)) << d;
  EXPECT_TRUE(fs::exists(ref / "README.md"));
}

}  // namespace
