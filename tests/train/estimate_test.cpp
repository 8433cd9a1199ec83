// m2c train --estimate (train/estimate.h): the projection's arithmetic on a run with its data,
// the random-batch fallback without it, and that nothing is written.
#include <gtest/gtest.h>

#include <filesystem>

#include "m2c/train/estimate.h"
#include "synth_runs.h"

namespace m2c::train {
namespace {

TEST(Estimate, RealDataProjectsTheWholeRunAndWritesNothing) {
  RunConfig c = run_config_from_json(testing::micro_config("pose_vqvae", {}));
  c.train.epochs = 7;
  c.train.keep_every = 3;
  EstimateOptions o;
  o.warmup = 1;
  o.steps = 2;
  const RunEstimate e = estimate_run(c, o);
  EXPECT_TRUE(e.real_data) << e.data_note;
  const std::unique_ptr<Task> task = make_task(c, false);
  EXPECT_EQ(e.items, task->train_size());
  EXPECT_EQ(e.steps_per_epoch, batches_per_epoch(e.items, c.train.batch_size, c.train.drop_last));
  EXPECT_EQ(e.total_steps, 7 * e.steps_per_epoch);
  EXPECT_GT(e.ms_per_step, 0);
  EXPECT_NEAR(e.wall_seconds, 1e-3 * e.ms_per_step * e.total_steps, 1e-9 * e.wall_seconds);
  EXPECT_EQ(e.checkpoint_files, 1 + 3);  // checkpoint.safetensors + epochs 1, 3, 6
  EXPECT_DOUBLE_EQ(e.checkpoint_bytes, 12.0 * e.params);
  EXPECT_GT(e.peak_rss_bytes, 1e6);
  EXPECT_NE(e.text().find("projected wall"), std::string::npos);
  EXPECT_EQ(e.json()["total_steps"].get<int64_t>(), e.total_steps);
  c.train.max_steps = 5;
  EXPECT_EQ(estimate_run(c, o).total_steps, 5);
}

TEST(Estimate, WithoutDataRandomBatchesAndTheGivenEpoch) {
  io::Json j = testing::micro_config("pose_vqvae", {});
  j["data"]["cache"] = testing::scratch_dir("estimate_no_cache") + "/absent";
  RunConfig c = run_config_from_json(j);
  EstimateOptions o;
  o.warmup = 0;
  o.steps = 1;
  o.items = 1000;
  const RunEstimate e = estimate_run(c, o);
  EXPECT_FALSE(e.real_data);
  EXPECT_NE(e.data_note.find("random batches"), std::string::npos) << e.data_note;
  EXPECT_EQ(e.items, 1000);
  EXPECT_EQ(e.steps_per_epoch, (1000 + c.train.batch_size - 1) / c.train.batch_size);
  EXPECT_FALSE(std::filesystem::exists(j["data"]["cache"].get<std::string>()));
  o.items = 0;  // AIST++'s train split
  EXPECT_EQ(estimate_run(c, o).items, aistpp_train_items(c));
  EXPECT_EQ(aistpp_train_items(c), 447 * 32);
  c.model.pose_vqvae.stage = 2;
  EXPECT_EQ(aistpp_train_items(c), 8400 * 8);
  c.train.precision = "fp16";
  EXPECT_THROW(estimate_run(c, o), Error);
}

}  // namespace
}  // namespace m2c::train
