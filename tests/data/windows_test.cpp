// Training windows from a prepared (tiny, synthetic) cache: counts follow the window rules of
// REFERENCE §1.5 (with the aligned length min(dance, 60 fps music)), contents equal the
// representation of the cached joints, and the GPT quirk flag changes the start bound.
#include <gtest/gtest.h>

#include <filesystem>

#include "common/test_util.h"
#include "m2c/data/synth.h"
#include "m2c/data/windows.h"
#include "m2c/io/npy.h"

namespace m2c::data {
namespace {

TEST(Windows, FromPreparedCache) {
  const std::string src = m2c::testing::scratch_dir("win_src"), cache_dir = src + "_cache";
  SynthConfig sc;
  sc.genres = {"PO"};
  sc.songs_per_genre = 2;
  sc.seconds = 12;
  sc.dancers_per_genre = 2;
  sc.choreos_per_song = 2;
  write_synth_corpus(src, sc, 2);
  ASSERT_TRUE(prepare_aistpp(src, "", cache_dir, PrepareConfig{}).failed.empty());
  const Cache c(cache_dir);
  const auto train = c.split("train");
  ASSERT_EQ(train.size(), 3u);  // 4 on song 0, one ignored

  motion::WindowConfig wc;  // 240 / 40
  const MotionWindows v = vqvae_windows(c, "train", wc, motion::RootMode::kZero);
  // 720 dance frames, 1 + 12*30720/512 = 721 music frames: L = 720, starts 0..480 step 40.
  EXPECT_EQ(v.count, 3 * 13);
  ASSERT_EQ(v.data.size(), static_cast<size_t>(v.count * 240 * 72));
  const io::NdArray j = io::read_npy(c.joints_path(v.seq[5]));
  const auto rep = motion::encode_motion(j.to_f64(), j.shape[0], motion::RootMode::kZero);
  for (int64_t k = 0; k < 240 * 72; ++k)
    ASSERT_EQ(v.data[5 * 240 * 72 + k], static_cast<float>(rep[v.start[5] * 72 + k]));

  motion::GptWindowConfig gc;
  const GptWindows g = gpt_train_windows(c, "train", gc, motion::RootMode::kVelocity);
  // 7.5 fps: 1 + 12*3840/512 = 91 frames. Quirk: i in range(0, 91, 8) = 0..88, full when
  // i/8 + 30 <= 91 and i + 240 <= 720: all 12.
  EXPECT_EQ(g.count, 3 * 12);
  EXPECT_EQ(g.music_dims, 438);
  gc.reference_start_bound = false;
  const GptWindows g2 = gpt_train_windows(c, "train", gc, motion::RootMode::kVelocity);
  // Fixed: i up to 480 (i + 240 <= 720; 480/8 + 30 = 90 <= 91): 61 windows.
  EXPECT_EQ(g2.count, 3 * 61);
  const io::NdArray m = io::read_npy(c.music_path(c.music_of(g2.seq[7]), "bailando7.5"));
  const auto mf = m.to_f32();
  for (int64_t k = 0; k < 30 * 438; ++k)
    ASSERT_EQ(g2.music[7 * 30 * 438 + k], mf[g2.at[7].music_start * 438 + k]);
  std::filesystem::remove_all(src);
  std::filesystem::remove_all(cache_dir);
}

}  // namespace
}  // namespace m2c::data
