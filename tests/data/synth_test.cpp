// The synthetic corpus (m2c synth, DESIGN §5, issues 3 and 15): layout and splits, pickles that
// load back in numpy's format, no NaN, determinism per seed, a physically plausible body (joint
// angles in human ranges, hinges bending one way, nothing under the floor, no limbs through each
// other, smooth motion), beat alignment (BAS of each dance with its own song's beats vs another
// song's), the library's nearest-centroid genre classifier beating chance, and the statistics of
// Bailando's evaluation features against real AIST++'s (geometric firing fractions, kinetic
// spread on 5-s windows).
#include <gtest/gtest.h>
#include <sndfile.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <set>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "common/test_util.h"
#include "m2c/base/error.h"
#include "m2c/data/aist.h"
#include "m2c/data/genre.h"
#include "m2c/data/synth.h"
#include "m2c/eval/bas.h"
#include "m2c/eval/features.h"
#include "m2c/io/file.h"
#include "m2c/io/pickle.h"
#include "m2c/motion/skeleton.h"

namespace m2c::data {
namespace {

using Json = nlohmann::json;
using m2c::testing::scratch_dir;

// One default corpus (4 genres x 6 songs x 20 s, 3 dancers, 6 choreographies), seed 7.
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
  EXPECT_EQ(summary_.songs, 24);
  EXPECT_EQ(summary_.sequences, 432);
  EXPECT_TRUE((*info_)["synthetic"].get<bool>());
  const AistSplits s = read_aist_splits(*dir_);
  EXPECT_EQ(s.train_all.size(), 360u);
  EXPECT_EQ(s.test.size(), 8u);
  EXPECT_EQ(s.val.size(), 8u);
  ASSERT_EQ(s.ignore.size(), 1u);
  EXPECT_EQ(s.train().size(), 359u);  // the ignored name (written with trailing blanks) is removed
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

// Distance from point p to the segment [a, b] (3-D).
double segment_distance(const double* p, const double* a, const double* b) {
  double ab[3], ap[3], t = 0, l2 = 0;
  for (int c = 0; c < 3; ++c) {
    ab[c] = b[c] - a[c];
    ap[c] = p[c] - a[c];
    t += ab[c] * ap[c];
    l2 += ab[c] * ab[c];
  }
  t = std::clamp(t / l2, 0.0, 1.0);
  double d2 = 0;
  for (int c = 0; c < 3; ++c) d2 += std::pow(ap[c] - t * ab[c], 2);
  return std::sqrt(d2);
}

double distance(const double* a, const double* b) {
  return std::sqrt(std::pow(a[0] - b[0], 2) + std::pow(a[1] - b[1], 2) + std::pow(a[2] - b[2], 2));
}

TEST_F(SynthCorpus, AnglesInRangeAndFeetOnTheFloor) {
  // Bounds on |axis-angle| per joint (rad), within human ranges: root tilt (facing is free),
  // hips (flexion up to ~125 degrees with the knee bent), spine segments (~30 degrees each),
  // ankles (~55 degrees: flexion with some inversion), neck, collars, head, shoulders (from SMPL's
  // T-pose: arms down or up are ~1.4), and the hinges (knees, elbows: checked per axis below);
  // wrists, hands and toes stay at rest.
  const double kLimit[24] = {0.95, 2.2, 2.2, 0.5,  2.5,  2.5,  0.5, 1.0, 1.0, 0.5, 1e-9, 1e-9,
                             0.5,  0.4, 0.4, 0.75, 2.6,  2.6,  2.4, 2.4, 1e-9, 1e-9, 1e-9, 1e-9};
  std::array<double, 24> worst{};
  double knee_lo = 1e9, knee_hi = -1e9, elbow_lo = 1e9, elbow_hi = -1e9, off_hinge = 0;
  double below_floor = 0, airborne_max = 0, knees = 1e9, ankles = 1e9, wrist_trunk = 1e9;
  double max_speed = 0, max_accel = 0, max_angle_accel = 0;
  int64_t frames = 0, grounded = 0;
  for (const auto& q : (*info_)["sequences"]) {
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + q["name"].get<std::string>() + ".pkl");
    for (int64_t t = 0; t < m.frames; ++t) {
      const double* aa = m.poses.data() + t * 72;
      for (int j = 1; j < 24; ++j)
        worst[j] = std::max(worst[j], std::sqrt(aa[3 * j] * aa[3 * j] +
                                                aa[3 * j + 1] * aa[3 * j + 1] +
                                                aa[3 * j + 2] * aa[3 * j + 2]));
      const auto R0 = motion::axis_angle_to_matrix(aa);
      // The root: the tilt of its up axis.
      worst[0] = std::max(worst[0], std::acos(std::clamp(R0[4], -1.0, 1.0)));
      for (int j : {4, 5}) {
        knee_lo = std::min(knee_lo, aa[3 * j]);
        knee_hi = std::max(knee_hi, aa[3 * j]);
        off_hinge = std::max({off_hinge, std::fabs(aa[3 * j + 1]), std::fabs(aa[3 * j + 2])});
      }
      // Joint angles are C1: bounded second differences (non-root joints stay below pi, so
      // their axis-angles never wrap).
      if (t >= 2)
        for (int k = 3; k < 72; ++k) {
          const double d2 = aa[k] - 2 * aa[k - 72] + aa[k - 144];
          max_angle_accel = std::max(max_angle_accel, 3600 * std::fabs(d2));
        }
      for (int j : {18, 19}) {
        const double flex = j == 18 ? -aa[3 * j + 1] : aa[3 * j + 1];  // -y left, +y right
        elbow_lo = std::min(elbow_lo, flex);
        elbow_hi = std::max(elbow_hi, flex);
        off_hinge = std::max({off_hinge, std::fabs(aa[3 * j]), std::fabs(aa[3 * j + 2])});
      }
    }
    const auto j = aist_motion_joints(m);
    auto P = [&](int64_t t, int k) { return j.data() + (t * 24 + k) * 3; };
    for (int64_t t = 0; t < m.frames; ++t) {
      double lowest = 1e9, lowest_foot = 1e9;
      for (int k = 0; k < 24; ++k) lowest = std::min(lowest, P(t, k)[1]);
      for (int k : {7, 8, 10, 11}) lowest_foot = std::min(lowest_foot, P(t, k)[1]);
      below_floor = std::max(below_floor, -lowest);
      if (std::fabs(lowest_foot) < 1e-4) ++grounded;
      airborne_max = std::max(airborne_max, lowest_foot);
      ++frames;
      knees = std::min(knees, distance(P(t, 4), P(t, 5)));
      ankles = std::min(ankles, distance(P(t, 7), P(t, 8)));
      for (int w : {20, 21})
        wrist_trunk = std::min(wrist_trunk, segment_distance(P(t, w), P(t, 0), P(t, 12)));
      for (int k = 0; k < 24; ++k) {
        if (t >= 1) max_speed = std::max(max_speed, 60 * distance(P(t, k), P(t - 1, k)));
        if (t >= 2) {
          double a2 = 0;
          for (int c = 0; c < 3; ++c)
            a2 += std::pow(P(t, k)[c] - 2 * P(t - 1, k)[c] + P(t - 2, k)[c], 2);
          max_accel = std::max(max_accel, 3600 * std::sqrt(a2));
        }
      }
    }
  }
  std::printf("[synth] max |axis-angle| per joint (rad; root: tilt):");
  for (int k = 0; k < 24; ++k) std::printf(" %d:%.2f", k, worst[k]);
  std::printf("\n[synth] knee flexion [%.3f, %.3f], elbow flexion [%.3f, %.3f], "
              "off-hinge %.1e rad\n",
              knee_lo, knee_hi, elbow_lo, elbow_hi, off_hinge);
  std::printf("[synth] deepest joint below the floor %.2e m; lowest foot joint on the floor "
              "in %.1f%% of frames, at most %.3f m above it (jumps)\n",
              below_floor, 100.0 * grounded / frames, airborne_max);
  std::printf("[synth] closest knees %.3f m, ankles %.3f m, wrist to the trunk line %.3f m; "
              "max joint speed %.2f m/s, acceleration %.1f m/s^2, angular acceleration "
              "%.0f rad/s^2\n",
              knees, ankles, wrist_trunk, max_speed, max_accel, max_angle_accel);
  for (int k = 0; k < 24; ++k) EXPECT_LE(worst[k], kLimit[k] + 1e-6) << "joint " << k;
  EXPECT_GE(knee_lo, -0.12);  // knees: at most the rest skeleton's slight hyperextension
  EXPECT_LE(knee_hi, 2.5);
  EXPECT_GE(elbow_lo, -0.1);  // elbows: never bent backwards beyond noise
  EXPECT_LE(elbow_hi, 2.45);
  EXPECT_LT(off_hinge, 1e-6);  // knees and elbows are hinges
  EXPECT_LT(below_floor, 1e-4);  // nothing under the floor (float32 storage)
  EXPECT_GT(static_cast<double>(grounded) / frames, 0.8);  // airborne only in jumps and hops
  EXPECT_LT(airborne_max, 0.35);  // jumps clear the floor by up to ~30 cm
  EXPECT_GT(knees, 0.1);  // no leg through the other
  EXPECT_GT(ankles, 0.1);
  EXPECT_GT(wrist_trunk, 0.12);  // no hand through the torso
  EXPECT_LT(max_speed, 8.0);   // smooth 60 fps motion: no jumps between frames
  EXPECT_LT(max_accel, 200.0);
  EXPECT_LT(max_angle_accel, 600.0);  // rad/s^2: no snap of a joint between two frames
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

TEST_F(SynthCorpus, NearestCentroidGenreClassifierBeatsChance) {
  const AistSplits s = read_aist_splits(*dir_);
  auto features = [&](const std::string& n) {
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + n + ".pkl");
    const std::vector<double> j = aist_motion_joints(m);
    return genre_features(j.data(), m.frames);
  };
  std::vector<GenreFeatureVec> fs;
  std::vector<std::string> gs;
  for (const auto& n : s.train()) {
    fs.push_back(features(n));
    gs.push_back(genre_of(n));
  }
  GenreClassifier c;
  c.fit(fs, gs);
  int correct = 0, total = 0;
  for (const auto& n : s.test_set()) {
    correct += c.predict(features(n)) == genre_of(n);
    ++total;
  }
  const double acc = static_cast<double>(correct) / total;
  std::printf("[synth] nearest-centroid genre accuracy on test+val: %d/%d = %.3f (chance 0.25)\n",
              correct, total, acc);
  for (size_t g = 0; g < c.genres().size(); ++g)
    std::printf("[synth]   centroid %s: tempo %.1f bpm\n", c.genres()[g].c_str(),
                c.centroids()[g][0] * c.scale()[0]);
  EXPECT_GT(acc, 0.5);
}

// Real AIST++ (five 5-s test slices): the fraction of frames on which each of the 32 geometric
// features fires, in Bailando's order (issue 15).
constexpr double kAistFiring[eval::kManualDim] = {
    0.358, 0.352, 0.002, 0.061, 0,     0,     0.356, 0.374, 0.254, 0.336, 0.333,
    0.384, 0.784, 0.785, 0.281, 0.726, 0.055, 0.048, 0.53,  0.068, 0.073, 0.579,
    0.534, 0.909, 0.934, 0.054, 0.099, 0,     0,     0,     0,     0.713};
// Real AIST++: the median over a group's 24 dimensions of the per-dimension std of the kinetic
// features of 5-s windows (h, v, e).
constexpr double kAistKineticSpread[3] = {0.39, 0.17, 246};

// A GT motion as the evaluator sees it: float32 joints (the cache's dtype) minus the first-frame
// root position (REFERENCE §4.1).
std::vector<float> root_relative(const std::vector<double>& joints, int64_t first, int64_t T) {
  std::vector<float> q(static_cast<size_t>(T) * 72);
  for (size_t i = 0; i < q.size(); ++i) q[i] = static_cast<float>(joints[first * 72 + i]);
  const float r0 = q[0], r1 = q[1], r2 = q[2];
  for (int64_t i = 0; i < T * 24; ++i) {
    q[3 * i + 0] -= r0;
    q[3 * i + 1] -= r1;
    q[3 * i + 2] -= r2;
  }
  return q;
}

TEST_F(SynthCorpus, EvaluationFeatureStatisticsLikeAistpp) {
  const AistSplits s = read_aist_splits(*dir_);
  const std::set<std::string> ignored(s.ignore.begin(), s.ignore.end());
  std::array<int64_t, eval::kManualDim> fired{};
  int64_t frames = 0;
  std::vector<eval::ManualVec> per_seq;
  std::vector<eval::KineticVec> windows;
  const int64_t W = 300;  // 5 s
  for (const auto& q : (*info_)["sequences"]) {
    const std::string name = q["name"];
    if (ignored.count(name)) continue;
    const AistMotion m = read_aist_motion(*dir_ + "/motions/" + name + ".pkl");
    const std::vector<double> j = aist_motion_joints(m);
    const std::vector<float> gt = root_relative(j, 0, m.frames);
    for (uint32_t bits : eval::manual_predicates(gt.data(), m.frames))
      for (int f = 0; f < eval::kManualDim; ++f) fired[f] += (bits >> f) & 1u;
    frames += m.frames - 1;
    per_seq.push_back(eval::manual_features(gt.data(), m.frames));
    // Each window as the evaluator takes a motion (its own first-frame root subtracted).
    for (int64_t w0 = 0; w0 + W <= m.frames; w0 += W) {
      const std::vector<float> win = root_relative(j, w0, W);
      windows.push_back(eval::kinetic_features(win.data(), W));
    }
  }
  std::printf("[synth] geometric features over %zu GT sequences (%lld frames): firing fraction, "
              "AIST++, gap\n", per_seq.size(), static_cast<long long>(frames));
  int varying = 0, worst_f = 0;
  double worst_gap = 0;
  for (int f = 0; f < eval::kManualDim; ++f) {
    const double frac = static_cast<double>(fired[f]) / static_cast<double>(frames);
    const double gap = frac - kAistFiring[f];
    float lo = per_seq[0][f], hi = lo;
    for (const auto& v : per_seq) {
      lo = std::min(lo, v[f]);
      hi = std::max(hi, v[f]);
    }
    varying += hi > lo;
    if (std::fabs(gap) > std::fabs(worst_gap)) {
      worst_gap = gap;
      worst_f = f;
    }
    std::printf("[synth]   %2d  %.3f  %.3f  %+.3f%s\n", f, frac, kAistFiring[f], gap,
                hi > lo ? "" : "  (constant)");
    EXPECT_LE(std::fabs(gap), 0.25) << "geometric feature " << f;
  }
  std::printf("[synth] %d of 32 geometric features vary over the GT set; worst gap %+.3f "
              "(feature %d)\n",
              varying, worst_gap, worst_f);
  EXPECT_GE(varying, 28);

  // Kinetic spread: per-dimension std over all windows, median over each group's 24 dims.
  const char* group[3] = {"h", "v", "e"};
  std::printf("[synth] kinetic features of %zu 5-s windows: median per-dimension std (AIST++)\n",
              windows.size());
  for (int g = 0; g < 3; ++g) {
    std::vector<double> sd;
    for (int joint = 0; joint < 24; ++joint) {
      const int k = joint * 3 + g;
      double mean = 0, var = 0;
      for (const auto& w : windows) mean += w[k];
      mean /= static_cast<double>(windows.size());
      for (const auto& w : windows) var += std::pow(w[k] - mean, 2);
      sd.push_back(std::sqrt(var / static_cast<double>(windows.size())));
    }
    std::sort(sd.begin(), sd.end());
    const double median = (sd[11] + sd[12]) / 2;
    std::printf("[synth]   %s: %.4g (%.4g), ratio %.2f\n", group[g], median, kAistKineticSpread[g],
                median / kAistKineticSpread[g]);
    EXPECT_GE(median, kAistKineticSpread[g] / 2) << group[g];
    EXPECT_LE(median, kAistKineticSpread[g] * 2) << group[g];
  }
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
