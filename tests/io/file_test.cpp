// replace_symlink: the link it makes, its no-op on an existing one, and its atomicity against a
// second process replacing the same link while this one reads and replaces it (parallel
// `m2c ablate` processes on one --out relink the same evaluation folders).
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "common/test_util.h"
#include "m2c/base/error.h"
#include "m2c/io/file.h"

namespace fs = std::filesystem;

namespace m2c::io {
namespace {

// A fresh scratch folder `tag` with the files a.txt ("a") and b.txt ("b") and link.npy -> a.txt.
std::string linked_folder(const std::string& tag) {
  const std::string d = m2c::testing::scratch_dir(tag);
  fs::remove_all(d);
  make_dirs(d);
  atomic_write_text(d + "/a.txt", "a");
  atomic_write_text(d + "/b.txt", "b");
  replace_symlink(d + "/a.txt", d + "/link.npy");
  return d;
}

TEST(ReplaceSymlink, LinksToTheAbsoluteTargetAndKeepsAnExistingLink) {
  const std::string d = linked_folder("replace_symlink"), at = d + "/link.npy";
  ASSERT_TRUE(fs::is_symlink(at));
  EXPECT_EQ(fs::read_symlink(at), fs::absolute(d + "/a.txt"));
  EXPECT_EQ(read_text_file(at), "a");
  struct stat before {}, after {};
  ASSERT_EQ(::lstat(at.c_str(), &before), 0);
  replace_symlink(d + "/a.txt", at);  // the same link: left as it is
  ASSERT_EQ(::lstat(at.c_str(), &after), 0);
  EXPECT_EQ(before.st_ino, after.st_ino);
  replace_symlink(d + "/b.txt", at);  // another target: replaced
  EXPECT_EQ(read_text_file(at), "b");
  atomic_write_text(d + "/plain.npy", "x");  // a regular file is replaced by the link too
  replace_symlink(d + "/a.txt", d + "/plain.npy");
  EXPECT_TRUE(fs::is_symlink(d + "/plain.npy"));
  make_dirs(d + "/dir.npy");
  EXPECT_THROW(replace_symlink(d + "/a.txt", d + "/dir.npy"), m2c::Error);
  for (const auto& e : fs::directory_iterator(d))  // no temp link is left behind
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
}

TEST(ReplaceSymlink, TwoProcessesRelinkingNeverLeaveItMissing) {
  const std::string d = linked_folder("replace_symlink_race"), at = d + "/link.npy";
  constexpr int kRounds = 4000;
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // the other process: relinks between the two targets
    int rc = 0;
    try {
      for (int i = 0; i < kRounds; ++i) replace_symlink(d + (i % 2 ? "/a.txt" : "/b.txt"), at);
    } catch (...) {
      rc = 1;
    }
    ::_exit(rc);
  }
  int missing = 0, failed = 0, status = 0;
  for (int i = 0; ::waitpid(child, &status, WNOHANG) == 0; ++i) {
    std::error_code ec;
    if (!fs::exists(at, ec)) ++missing;  // follows the link: both targets exist
    if (i % 4 == 0) {
      try {
        replace_symlink(d + (i % 8 ? "/a.txt" : "/b.txt"), at);
      } catch (const std::exception&) {
        ++failed;
      }
    }
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the other process's replace_symlink threw";
  EXPECT_EQ(missing, 0) << "a reader found no file at the link";
  EXPECT_EQ(failed, 0) << "this process's replace_symlink threw";
  EXPECT_TRUE(fs::is_symlink(at));
}

TEST(FileLock, OneHolderAtATimeReleasedAtItsEndOrItsProcesssEnd) {
  const std::string d = m2c::testing::scratch_dir("file_lock");
  fs::remove_all(d);
  make_dirs(d);
  const std::string path = d + "/.lock";
  {
    const FileLock a(path, "the folder");
    try {
      const FileLock b(path, "the folder");
      ADD_FAILURE() << "a second lock was taken";
    } catch (const m2c::Error& e) {
      EXPECT_NE(std::string(e.what()).find("the folder is in use by process " + std::to_string(::getpid())),
                std::string::npos)
          << e.what();
    }
  }
  { const FileLock again(path, "the folder"); }  // released by the first one's end
  // Held by another process that then dies without unlocking: free again.
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      new FileLock(path, "the folder");  // never destroyed: the process's end releases it
    } catch (...) {
      ::_exit(1);
    }
    const char c = 1;
    if (::write(ready[1], &c, 1) != 1) ::_exit(2);
    ::usleep(300000);
    ::_exit(0);
  }
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  EXPECT_THROW(FileLock(path, "the folder"), m2c::Error);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_NO_THROW(FileLock(path, "the folder"));
  ::close(ready[0]);
  ::close(ready[1]);
}

}  // namespace
}  // namespace m2c::io
