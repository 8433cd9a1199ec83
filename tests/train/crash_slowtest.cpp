// Crash-safe training (issue 7): `m2c train` on a micro pose VQ-VAE config and a tiny synthetic
// cache is SIGKILLed at random moments (seeded, so the run is reproducible) and as soon as a
// checkpoint write has begun (its temp file "checkpoint.safetensors.tmp.<pid>" appears), then
// resumed with --resume (or restarted when no checkpoint exists yet) until it finishes. After
// every kill each checkpoint*.safetensors on disk must load with its CRC verified (never torn),
// and every finished run must hold bit-identical tensors (weights, Adam moments, RNG state, step)
// to an uninterrupted run, and every kept checkpoint_e<N>.safetensors of it, byte for byte; the
// temp files the kills left are gone. A checkpoint damaged on disk is refused by --resume (CRC /
// size).
//
// The m2c binary: $M2C_BIN, else $M2C_BUILD_DIR/m2c (ctest sets M2C_BUILD_DIR for layer tests).
// $M2C_CRASH_SEED changes the kill schedule (default 20261212).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <fcntl.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <thread>

#include "common/test_util.h"
#include "m2c/base/rng.h"
#include "m2c/io/file.h"
#include "m2c/io/safetensors.h"
#include "synth_runs.h"

namespace m2c::train {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::string m2c_bin() {
  if (const char* b = std::getenv("M2C_BIN")) return b;
  const char* d = std::getenv("M2C_BUILD_DIR");
  if (!d) throw Error("crash test: set M2C_BIN or M2C_BUILD_DIR (the build dir holding m2c)");
  const std::string p = std::string(d) + "/m2c";
  if (!io::file_exists(p)) throw Error(str_cat("crash test: '", p, "' does not exist: build the m2c target"));
  return p;
}

struct Child {
  pid_t pid = -1;
};

Child spawn_train(const std::string& config, const std::string& out, bool resume, const std::string& log) {
  std::vector<std::string> args = {m2c_bin(), "train", "--config", config, "--out", out};
  if (resume) args.push_back("--resume");
  const pid_t pid = ::fork();
  if (pid < 0) throw Error("crash test: fork failed");
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return {pid};
}

// Waits for the child; returns its exit code (or 128 + signal).
int wait_child(const Child& c) {
  int status = 0;
  while (::waitpid(c.pid, &status, 0) < 0) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

bool exited(const Child& c, int* code) {
  int status = 0;
  const pid_t r = ::waitpid(c.pid, &status, WNOHANG);
  if (r != c.pid) return false;
  *code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return true;
}

// Every checkpoint*.safetensors in `dir` parses (CRC verified); returns how many there are.
int verify_checkpoints(const std::string& dir, const std::string& when) {
  int n = 0;
  if (!fs::exists(dir)) return 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("checkpoint", 0) != 0 || name.size() < 12 ||
        name.substr(name.size() - 12) != ".safetensors")
      continue;
    try {
      const io::Safetensors st = io::read_safetensors(e.path().string());
      EXPECT_TRUE(st.metadata.count(io::kSafetensorsCrcKey)) << when << ": " << name << " has no checksum";
      ++n;
    } catch (const Error& err) {
      ADD_FAILURE() << when << ": torn or corrupt checkpoint " << name << ": " << err.what();
    }
  }
  return n;
}

// Temp files of atomic writes in `dir` ("<name>.tmp.<pid>"); `checkpoints_only`: of checkpoint*.
std::set<std::string> temps_in(const std::string& dir, bool checkpoints_only) {
  std::set<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp.") != std::string::npos && (!checkpoints_only || name.rfind("checkpoint", 0) == 0))
      out.insert(e.path().string());
  }
  return out;
}

bool has_checkpoint_temp(const std::string& dir) { return !temps_in(dir, true).empty(); }

// The bytes of every kept checkpoint_e<N>.safetensors in `dir`, by name.
std::map<std::string, std::vector<uint8_t>> kept_snapshots(const std::string& dir) {
  std::map<std::string, std::vector<uint8_t>> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("checkpoint_e", 0) == 0 && name.ends_with(".safetensors"))
      out[name] = io::read_file(e.path().string());
  }
  return out;
}

std::map<std::string, io::NdArray> final_tensors(const std::string& dir) {
  return io::read_safetensors(dir + "/checkpoint.safetensors").tensors;
}

void expect_identical(const std::map<std::string, io::NdArray>& got,
                      const std::map<std::string, io::NdArray>& want, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (const auto& [name, a] : want) {
    auto it = got.find(name);
    ASSERT_NE(it, got.end()) << what << ": missing " << name;
    EXPECT_TRUE(it->second.dtype == a.dtype && it->second.shape == a.shape && it->second.bytes == a.bytes)
        << what << ": tensor " << name << " differs from the uninterrupted run";
  }
}

TEST(CrashSafeTraining, KilledRunsResumeToBitIdenticalWeights) {
  const std::string root = testing::scratch_dir("crash_train");
  const std::string cfg_path = root + "/pose.json";
  {
    // 4 epochs of ~4 batches; a checkpoint every epoch, a kept one at epochs 1 and 2, 4.
    io::Json j = {{"model", {{"type", "pose_vqvae"}, {"width", 16}, {"emb_width", 16}, {"l_bins", 32}, {"depth", 1}}},
                  {"data", {{"cache", testing::synth_cache()}, {"windows", {{"window", 240}, {"stride", 80}}}}},
                  {"train",
                   {{"epochs", 4}, {"batch_size", 4}, {"seed", 5}, {"log_every", 1}, {"keep_every", 2},
                    {"checkpoint_every", 1}, {"val_every", 2}, {"optim", {{"lr", 1e-3}, {"beta1", 0.5}}}}}};
    io::atomic_write_text(cfg_path, j.dump(2));
  }
  // The uninterrupted run, timed (the kill moments are drawn inside its duration).
  const std::string ref = root + "/ref";
  const auto t0 = Clock::now();
  ASSERT_EQ(wait_child(spawn_train(cfg_path, ref, false, root + "/ref.log")), 0)
      << io::read_text_file(root + "/ref.log");
  const double t_full = std::chrono::duration<double>(Clock::now() - t0).count();
  const auto want = final_tensors(ref);
  const auto want_kept = kept_snapshots(ref);
  ASSERT_EQ(want_kept.size(), 3u) << "kept snapshots of epochs 1, 2 and 4";
  ASSERT_GT(verify_checkpoints(ref, "reference"), 1);

  const char* seed_env = std::getenv("M2C_CRASH_SEED");
  Rng rng(seed_env ? std::strtoull(seed_env, nullptr, 10) : 20261212ull);
  // Trials: "random" kills at uniform moments; "write" kills as soon as a checkpoint write began.
  // "early" kills within the first 10% (before the first checkpoint: a fresh restart).
  const std::vector<std::string> trials = {"early", "random", "write", "random", "write", "random", "write"};
  int kills = 0, kills_mid_write = 0, resumes = 0, restarts = 0, kept_compared = 0;
  std::set<std::string> temps_left;
  for (size_t k = 0; k < trials.size(); ++k) {
    const std::string dir = str_cat(root, "/run", k), log = str_cat(root, "/run", k, ".log");
    const bool on_write = trials[k] == "write";
    // Up to 3 kills per trial, then let it finish.
    for (int attempt = 0;; ++attempt) {
      const bool resume = io::file_exists(dir + "/checkpoint.safetensors");
      if (attempt > 0) ++(resume ? resumes : restarts);
      const Child c = spawn_train(cfg_path, dir, resume, log);
      if (attempt >= 3) {
        ASSERT_EQ(wait_child(c), 0) << "trial " << k << " final run\n" << io::read_text_file(log);
        break;
      }
      // A resumed process has less left to do: draw its kill moment from a shorter span.
      const double span = trials[k] == "early" && attempt == 0 ? 0.1 : 0.7 / (attempt + 1);
      const double delay = rng.uniform_double() * t_full * span;
      const int kill_at_write = 1 + static_cast<int>(rng.randint(2));  // 1st or 2nd write of this process
      const auto start = Clock::now();
      int code = 0, writes_seen = 0;
      bool done = false, hit_write = false, in_write = false;
      while (true) {
        if (exited(c, &code)) {
          done = true;
          break;
        }
        const double el = std::chrono::duration<double>(Clock::now() - start).count();
        if (on_write) {
          const bool now_writing = has_checkpoint_temp(dir);
          if (now_writing && !in_write && ++writes_seen == kill_at_write) {
            hit_write = true;
            break;
          }
          in_write = now_writing;
          if (el > 4 * t_full) break;  // never saw the write: kill anyway
          std::this_thread::sleep_for(std::chrono::microseconds(100));
        } else {
          if (el >= delay) break;
          std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
      }
      if (done) {
        ASSERT_EQ(code, 0) << "trial " << k << " attempt " << attempt << "\n" << io::read_text_file(log);
        break;  // finished before the kill moment
      }
      ::kill(c.pid, SIGKILL);
      EXPECT_EQ(wait_child(c), 128 + SIGKILL);
      ++kills;
      if (hit_write && has_checkpoint_temp(dir)) ++kills_mid_write;  // the temp file was left mid-write
      for (const auto& t : temps_in(dir, false)) temps_left.insert(t);
      verify_checkpoints(dir, str_cat("trial ", k, " after kill ", attempt + 1));
    }
    verify_checkpoints(dir, str_cat("trial ", k, " finished"));
    expect_identical(final_tensors(dir), want, str_cat("trial ", k, " (", trials[k], ")"));
    const auto got_kept = kept_snapshots(dir);
    EXPECT_EQ(got_kept.size(), want_kept.size()) << "trial " << k;
    for (const auto& [name, bytes] : want_kept) {
      auto it = got_kept.find(name);
      EXPECT_TRUE(it != got_kept.end()) << "trial " << k << ": " << name << " is missing";
      if (it == got_kept.end()) continue;
      EXPECT_TRUE(it->second == bytes) << "trial " << k << ": " << name << " differs from the uninterrupted run's";
      ++kept_compared;
    }
    EXPECT_TRUE(temps_in(dir, false).empty()) << "trial " << k << ": temp files of killed writes are left";
  }
  // A checkpoint damaged on disk (one flipped data byte, or cut short) is refused by --resume
  // with a clear one-line error naming the file, never loaded.
  for (const std::string how : {"flip", "cut"}) {
    const std::string dir = str_cat(root, "/damaged_", how), log = str_cat(root, "/damaged_", how, ".log");
    fs::create_directories(dir);
    std::vector<uint8_t> bytes = io::read_file(ref + "/checkpoint.safetensors");
    if (how == "flip") {
      bytes[bytes.size() - 5] ^= 0x40;
    } else {
      bytes.resize(bytes.size() - 100);
    }
    io::atomic_write(dir + "/checkpoint.safetensors", bytes);
    fs::copy_file(ref + "/config.json", dir + "/config.json", fs::copy_options::overwrite_existing);
    EXPECT_EQ(wait_child(spawn_train(cfg_path, dir, true, log)), 1) << how;
    const std::string err = io::read_text_file(log);
    EXPECT_NE(err.find(dir + "/checkpoint.safetensors"), std::string::npos) << how << ": " << err;
    EXPECT_NE(err.find(how == "flip" ? "checksum mismatch" : "truncated"), std::string::npos) << how << ": " << err;
  }
  std::printf("[crash] uninterrupted run %.1f s; %d kills (%d during a checkpoint write), %d resumes, "
              "%d fresh restarts; each finished run compared with the uninterrupted one, and %d kept "
              "snapshots byte for byte; %d temp files left by the kills\n",
              t_full, kills, kills_mid_write, resumes, restarts, kept_compared, static_cast<int>(temps_left.size()));
  EXPECT_GE(kills, 8);
  EXPECT_GE(restarts, 1) << "no kill landed before the first checkpoint";
  EXPECT_GE(kills_mid_write, 1) << "no kill landed inside a checkpoint write";
}

}  // namespace
}  // namespace m2c::train
