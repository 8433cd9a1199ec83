// The synthetic corpus (m2c synth, DESIGN §5, issue 3): layout and splits, pickles that load
// back in numpy's format, no NaN, determinism per seed, joint angles in range and feet on the
// floor, beat alignment (BAS of each dance with its own song's beats vs another song's), and a
// nearest-centroid genre classifier on simple motion features that beats chance.
#include <gtest/gtest.h>
#include <sndfile.h>

#include <algorithm>
#include <chrono>
#include <set>
#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "common/test_util.h"
#include "m2c/base/error.h"
#include "m2c/data/aist.h"
#include "m2c/data/synth.h"
#include "m2c/eval/bas.h"
#include "m2c/io/file.h"
#include "m2c/io/pickle.h"
#include "m2c/motion/skeleton.h"

namespace m2c::data {
namespace {

using Json = nlohmann::json;
using m2c::testing::scratch_dir;

// One default corpus (4 genres x 3 songs x 20 s, 3 dancers, 3 choreographies), seed 7.
class SynthCorpus : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(scratch_dir("synth"));
    const auto t0 = std::chrono::steady_clock::now();
    summary_ = write_synth_corpus(*dir_, SynthConfig{}, 7);
    seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    info_ = new Json(Json::parse(io::read_text_file(*dir_ + "/synth_info.json")));
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete info_;
  }
  static std::string* dir_;
  static Json* info_;
  static SynthSummary summary_;
  static double seconds_;
};
std::string* SynthCorpus::dir_ = nullptr;
Json* SynthCorpus::info_ = nullptr;
SynthSummary SynthCorpus::summary_;
double SynthCorpus::seconds_ = 0;

TEST_F(SynthCorpus, LayoutSplitsAndTiming) {
  std::printf("[synth] default corpus written in %.2f s (limit 60 s)\n", seconds_);
  EXPECT_LT(seconds_, 60.0);
  EXPECT_EQ(summary_.songs, 12);
  EXPECT_EQ(summary_.sequences, 108);
  EXPECT_TRUE((*info_)["synthetic"].get<bool>());
  const AistSplits s = read_aist_splits(*dir_);
  EXPECT_EQ(s.train_all.size(), 72u);
  EXPECT_EQ(s.test.size(), 8u);
  EXPECT_EQ(s.val.size(), 8u);
  ASSERT_EQ(s.ignore.size(), 1u);
  EXPECT_EQ(s.train().size(), 71u);  // the ignored name (written with trailing blanks) is removed
  // Crossmodal like AIST++: no test/val song appears in train.
  std::set<std::string> train_music;
  for (const auto& n : s.train_all) train_music.insert(music_id_of(n));
  for (const auto& n : s.test_set()) EXPECT_EQ(train_music.count(music_id_of(n)), 0u) << n;
  // Every listed sequence has its motion and its wav; wavs are mono 16-bit at 30720 Hz.
  for (const auto& list : {s.train_all, s.val, s.test})
    for (const auto& n : list) {
      EXPECT_TRUE(io::file_exists(*dir_ + "/motions/" + n + ".pkl")) << n;
      EXPECT_TRUE(io::file_exists(*dir_ + "/all_musics/" + music_id_of(n) + ".wav")) << n;
    }
  SF_INFO inf{};
  SNDFILE* f = sf_open((*dir_ + "/all_musics/mHO1.wav").c_str(), SFM_READ, &inf);
  ASSERT_NE(f, nullptr);
  sf_close(f);
  EXPECT_EQ(inf.samplerate, 30720);
  EXPECT_EQ(inf.channels, 1);
  EXPECT_EQ(inf.format, SF_FORMAT_WAV | SF_FORMAT_PCM_16);
  EXPECT_EQ(inf.frames, 20 * 30720);
}

TEST_F(SynthCorpus, PicklesLoadBackInNumpyFormatWithoutNaN) {
  for (const auto& q : (*info_)["sequences"]) {
    const std::string path = *dir_ + "/motions/" + q["name"].get<std::string>() + ".pkl";
    const io::PyValue v = io::read_pickle(path);
    EXPECT_EQ(v.keys(), (std::vector<std::string>{"smpl_loss", "smpl_poses", "smpl_scaling", "smpl_trans"}));
    EXPECT_EQ(v.at("smpl_loss").kind(), io::PyValue::Kind::kFloat);
    EXPECT_EQ(v.at("smpl_poses").as_array().dtype, io::DType::kF32);
    const AistMotion m = parse_aist_motion(v, path);  // checks shapes and finiteness
    EXPECT_EQ(m.frames, 1200);
    const auto j = aist_motion_joints(m);
    for (double x : j) ASSERT_TRUE(std::isfinite(x)) << path;
  }
  // The bytes use only the opcodes/globals numpy's protocol-4 pickles use (the writer's output
  // format is pinned to a numpy-verified file in tests/io/pickle_test.cpp).
  const auto bytes = io::read_file(*dir_ + "/motions/gPO_sBM_cAll_d11_mPO0_ch02.pkl");
  const std::string s(bytes.begin(), bytes.end());
  EXPECT_EQ(bytes[0], 0x80);
  EXPECT_EQ(bytes[1], 4);
  EXPECT_NE(s.find("numpy.core.multiarray"), std::string::npos);
  EXPECT_NE(s.find("_reconstruct"), std::string::npos);
}

TEST_F(SynthCorpus, AnglesInRangeAndFeetOnTheFloor) {
  double max_abs_nonroot = 0, worst_floor = 0, max_knee = -1e9, min_knee = 1e9;
  for (const auto& q : (*info_)["sequences"]) {
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + q["name"].get<std::string>() + ".pkl");
    for (int64_t t = 0; t < m.frames; ++t) {
      for (int k = 3; k < 72; ++k) max_abs_nonroot = std::max(max_abs_nonroot, std::fabs(m.poses[t * 72 + k]));
      for (int k : {4 * 3, 5 * 3}) {
        max_knee = std::max(max_knee, m.poses[t * 72 + k]);
        min_knee = std::min(min_knee, m.poses[t * 72 + k]);
      }
    }
    const auto j = aist_motion_joints(m);
    for (int64_t t = 0; t < m.frames; ++t) {
      double lowest = 1e9;
      for (int f : {7, 8, 10, 11}) lowest = std::min(lowest, j[(t * 24 + f) * 3 + 1]);
      worst_floor = std::max(worst_floor, std::fabs(lowest - 0.0));
    }
  }
  std::printf("[synth] max |joint angle component| %.3f rad, knee flexion [%.3f, %.3f], "
              "max |lowest foot - floor| %.2e m\n", max_abs_nonroot, min_knee, max_knee, worst_floor);
  EXPECT_LE(max_abs_nonroot, 2.2 + 1e-6);  // elbow bound, the largest of the limits
  EXPECT_GE(min_knee, -0.2);               // knees never bend backwards more than noise
  EXPECT_LE(max_knee, 2.0 + 1e-6);
  EXPECT_LT(worst_floor, 1e-4);            // float32 storage of trans and poses
}

TEST(Synth, DeterministicPerSeed) {
  const SynthConfig cfg;
  const SynthSong a = synth_song(cfg, "LO", 1, 11), b = synth_song(cfg, "LO", 1, 11);
  EXPECT_EQ(a.samples, b.samples);
  EXPECT_EQ(a.bpm, b.bpm);
  const SynthSong c = synth_song(cfg, "LO", 1, 12);
  EXPECT_NE(a.samples, c.samples);
  const SynthDance d1 = synth_dance(cfg, a, 2, 1, 11), d2 = synth_dance(cfg, b, 2, 1, 11);
  EXPECT_EQ(d1.poses, d2.poses);
  EXPECT_EQ(d1.trans, d2.trans);
  EXPECT_NE(synth_dance(cfg, c, 2, 1, 12).poses, d1.poses);
  // Whole corpora: identical bytes for the same seed (small config to keep it quick).
  SynthConfig small;
  small.genres = {"BR", "HO"};
  small.songs_per_genre = 2;
  small.seconds = 6;
  small.dancers_per_genre = 2;
  small.choreos_per_song = 2;
  const std::string d_a = scratch_dir("synth_a"), d_b = scratch_dir("synth_b");
  write_synth_corpus(d_a, small, 3);
  write_synth_corpus(d_b, small, 3);
  int files = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(d_a)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = std::filesystem::relative(e.path(), d_a).string();
    EXPECT_TRUE(io::read_file(e.path().string()) == io::read_file(d_b + "/" + rel)) << rel;
    ++files;
  }
  EXPECT_EQ(files, 4 + 16 + 4 + 1);  // wavs, pickles, split/ignore lists, info
  std::filesystem::remove_all(d_a);
  std::filesystem::remove_all(d_b);
}

// BAS of a dance against a list of music beat frames (REFERENCE §4.6 through the eval layer).
double bas_of(const std::vector<double>& joints, int64_t T, const std::vector<int64_t>& beats) {
  const auto speed = eval::joint_speed_curve<double>(joints.data(), T);
  const auto smooth = eval::gaussian_filter1d<double>(speed, 5.0);
  const auto motion_beats = eval::strict_local_minima<double>(smooth);
  std::vector<int64_t> mb;
  for (int64_t b : beats)
    if (b < T - 1) mb.push_back(b);
  return eval::beat_align_score(mb, motion_beats, 3.0);
}

TEST_F(SynthCorpus, BeatAlignOwnSongVersusOtherSong) {
  std::map<std::string, std::vector<int64_t>> beats;
  std::vector<std::string> ids;
  for (const auto& s : (*info_)["songs"]) {
    beats[s["id"]] = s["beat_frames"].get<std::vector<int64_t>>();
    ids.push_back(s["id"]);
  }
  double own = 0, other = 0;
  int n = 0;
  for (const auto& q : (*info_)["sequences"]) {
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + q["name"].get<std::string>() + ".pkl");
    const auto j = aist_motion_joints(m);
    const std::string music = q["music"];
    // "Another song": the next song in the list (a different tempo, often another genre).
    const size_t at = std::find(ids.begin(), ids.end(), music) - ids.begin();
    const std::string wrong = ids[(at + 1) % ids.size()];
    own += bas_of(j, m.frames, beats[music]);
    other += bas_of(j, m.frames, beats[wrong]);
    ++n;
  }
  own /= n;
  other /= n;
  std::printf("[synth] BAS (synthetic corpus, %d dances, song beat grid): own song %.4f, other song %.4f\n",
              n, own, other);
  EXPECT_GT(own, 0.6);
  EXPECT_GT(own, other + 0.25);
}

// Simple motion features: the dominant period of the joint-speed curve (autocorrelation peak,
// in frames), the mean speed of the lower body, the upper body and the root.
std::vector<double> motion_features(const std::vector<double>& j, int64_t T) {
  const auto speed = eval::joint_speed_curve<double>(j.data(), T);
  double mean = 0;
  for (double v : speed) mean += v;
  mean /= speed.size();
  int best_lag = 0;
  double best = -1e300;
  for (int lag = 20; lag <= 90; ++lag) {
    double ac = 0;
    for (size_t t = 0; t + lag < speed.size(); ++t) ac += (speed[t] - mean) * (speed[t + lag] - mean);
    if (ac > best) { best = ac; best_lag = lag; }
  }
  auto part_speed = [&](std::initializer_list<int> ids) {
    double s = 0;
    for (int64_t t = 0; t + 1 < T; ++t)
      for (int i : ids) {
        double d2 = 0;
        for (int c = 0; c < 3; ++c) {
          const double d = j[((t + 1) * 24 + i) * 3 + c] - j[(t * 24 + i) * 3 + c];
          d2 += d * d;
        }
        s += std::sqrt(d2);
      }
    return s / ((T - 1) * static_cast<double>(ids.size()));
  };
  return {best_lag / 30.0, 100 * part_speed({1, 2, 4, 5, 7, 8}),
          100 * part_speed({16, 17, 18, 19, 20, 21}), 100 * part_speed({0})};
}

TEST_F(SynthCorpus, NearestCentroidGenreClassifierBeatsChance) {
  const AistSplits s = read_aist_splits(*dir_);
  std::map<std::string, std::vector<double>> sum;
  std::map<std::string, int> count;
  auto feats = [&](const std::string& n) {
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + n + ".pkl");
    return motion_features(aist_motion_joints(m), m.frames);
  };
  for (const auto& n : s.train()) {
    const auto f = feats(n);
    auto& acc = sum[genre_of(n)];
    acc.resize(f.size(), 0.0);
    for (size_t k = 0; k < f.size(); ++k) acc[k] += f[k];
    ++count[genre_of(n)];
  }
  int correct = 0, total = 0;
  for (const auto& n : s.test_set()) {
    const auto f = feats(n);
    std::string best;
    double best_d = 1e300;
    for (const auto& [g, acc] : sum) {
      double d = 0;
      for (size_t k = 0; k < f.size(); ++k) {
        const double c = acc[k] / count[g];
        d += (f[k] - c) * (f[k] - c);
      }
      if (d < best_d) { best_d = d; best = g; }
    }
    correct += best == genre_of(n);
    ++total;
  }
  const double acc = static_cast<double>(correct) / total;
  std::printf("[synth] nearest-centroid genre accuracy on test+val: %d/%d = %.3f (chance 0.25)\n",
              correct, total, acc);
  EXPECT_GT(acc, 0.5);
}

TEST(Synth, BadConfigIsNamed) {
  SynthConfig c;
  c.genres = {"XX"};
  try {
    write_synth_corpus(scratch_dir("synth_bad"), c, 0);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown synthetic genre 'XX'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace m2c::data
