// The pipelines a researcher runs (DESIGN §2, issue 6):
//   run_demo:   synthetic corpus -> prepare -> pose VQ-VAE stage 1 -> stage 2 -> M2C -> SM-GPT ->
//               generate the test songs -> evaluate (+ GT / random-codes / mismatched-GT rows)
//               -> report.md, SVG figures, viewer.html. Every stage is resumable (report.h).
//   run_ablate: the variants of a table (three switches m2c, new_norm, res_sampling) over N
//               seeds, sharing the pose VQ-VAE and M2C runs, -> <name>.md / <name>.csv.
// Shared steps (training a stage, generating a split, evaluating a folder) are exposed too.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "m2c/data/synth.h"
#include "m2c/eval/evaluate.h"
#include "m2c/io/config.h"
#include "m2c/pipeline/report.h"
#include "m2c/train/run.h"

namespace m2c::pipeline {

// configs/<x> relative to the working directory, else to the source tree (M2C_SOURCE_DIR).
std::string resolve_config_path(const std::string& path);

// One training stage: `m2c train --config config --set overrides... --out run_dir`. The stage key
// is a digest of the resolved config + the upstream key (the data / upstream stages). Skipped
// when run_dir's marker (run_dir/stage.json) says done with the same key; else when another
// folder beside run_dir (the same runs/ dir, e.g. of an earlier `m2c demo` or another ablation
// table in the same output dir) holds a finished run with that key, that run is reused where it
// is (StageRun::run_dir says which). Else trains into run_dir, resuming a killed run that was
// started with the same key.
struct TrainStage {
  std::string name, config, run_dir;
  std::vector<std::string> overrides;
  train::TrainRunOptions options = {};  // not part of the stage key (they do not change the run)
};
struct StageRun {
  std::string key;      // the stage key
  std::string run_dir;  // the run to use downstream (s.run_dir or a reused sibling)
  bool reused = false;  // finished earlier (not trained now)
};
StageRun run_train_stage(const TrainStage& s, const std::string& upstream_key);
// The stage key of `s` without running anything.
std::string train_stage_key(const TrainStage& s, const std::string& upstream_key);
// A finished run under runs_dir (one level: runs_dir/*/stage.json) with this key, "" if none
// (first in name order when several).
std::string find_finished_run(const std::string& runs_dir, const std::string& key);
// The run that run_train_stage(s, upstream_key) would reuse (s.run_dir or a sibling), "" when
// it would train.
std::string finished_stage_run(const TrainStage& s, const std::string& upstream_key);
// Throws unless every model tensor of stage-1 run `from`'s checkpoint (encoders, codebooks,
// decoders: everything but the training state) is in run `to`'s checkpoint with the same bytes:
// the check behind TrainRunOptions::pose_codes_run (a stage 2 froze what it took from stage 1).
void check_same_encoder(const std::string& from, const std::string& to);

// The synthetic corpus and its cache the way `m2c demo` makes them (out/corpus, out/cache,
// markers out/stages/{synth,prepare}.json), reused when done. `key` is the prepare stage key,
// the upstream key of the training stages (so demo and ablate runs on it have equal keys).
struct SynthData {
  std::string corpus, cache, key;
  bool synth_reused = false, prepare_reused = false;
};
SynthData make_synth_data(const std::string& out_dir, const data::SynthConfig& sc, int64_t seed);

// Generates a dance for every sequence of `split` of the cache with the smgpt run (seeded by the
// GT's first codes) into out_dir/<seq>.npy ((T, 24, 3) float32), and its up/down codes into
// generated_codes_path(out_dir, seq) (generate::write_codes). Skipped when done (marker).
// temperature 0 is Bailando's greedy decoding; > 0 samples softmax(logits / temperature).
std::string generated_codes_path(const std::string& out_dir, const std::string& seq);
std::vector<std::string> generate_split(const std::string& smgpt_run, const std::string& cache_dir,
                                        const std::string& split, const std::string& out_dir, uint64_t seed,
                                        const std::string& upstream_key, double temperature = 0.0);

// The evaluator's folders for a cache: eval_dir/gt (the GT set "gt" as symlinks) and
// eval_dir/music60 (<seq>.npy -> the 60 fps feature of its song for every sequence of the cache).
struct EvalDirs {
  std::string gt, music;
};
EvalDirs make_eval_dirs(const std::string& cache_dir, const std::string& eval_dir);
MetricSet evaluate_pred_dir(const std::string& pred_dir, const EvalDirs& d);

struct DemoConfig {
  data::SynthConfig synth;
  int64_t synth_seed = 0;
  std::string config_dir = "configs/tiny";
  int epochs_pose = 0, epochs_root = 0, epochs_m2c = 0;  // 0: the config's
  int epochs_gpt = 0;
  // Extra "key=value" overrides of each stage's run config (after the epochs above); none by
  // default, so the demo's runs are exactly configs/tiny's (and `m2c ablate` can reuse them).
  std::vector<std::string> pose_set, root_set, m2c_set, gpt_set;
  int64_t gen_seed = 0;
  double sampled_temperature = 1.0;  // the diagnostic row sampled from the GPT (0: no such row)
  int viewer_clips = 8;
  int viewer_fps = 30;
  int threads = 0;  // 0: OMP default
  template <class V>
  void fields(V& v) {
    v(synth, "synth", "", "the synthetic corpus (m2c synth keys)");
    v(synth_seed, "synth_seed", "[0,inf)", "seed of the synthetic corpus");
    v(config_dir, "config_dir", "", "folder of pose_vqvae.json, pose_vqvae_root.json, m2c.json, smgpt.json");
    v(epochs_pose, "epochs_pose", "[0,inf)", "pose VQ-VAE stage 1 epochs (0: the config's)");
    v(epochs_root, "epochs_root", "[0,inf)", "pose VQ-VAE stage 2 epochs (0: the config's)");
    v(epochs_m2c, "epochs_m2c", "[0,inf)", "M2C epochs (0: the config's)");
    v(epochs_gpt, "epochs_gpt", "[0,inf)", "SM-GPT epochs (0: the config's)");
    v(pose_set, "pose_set", "", "overrides of the pose VQ-VAE stage 1 config, e.g. [\"train.optim.lr=3e-4\"]");
    v(root_set, "root_set", "", "overrides of the pose VQ-VAE stage 2 config");
    v(m2c_set, "m2c_set", "", "overrides of the M2C config");
    v(gpt_set, "gpt_set", "", "overrides of the SM-GPT config");
    v(gen_seed, "gen_seed", "[0,inf)", "seed of generation (residual sampling) and the random-codes row");
    v(sampled_temperature, "sampled_temperature", "[0,inf)",
      "temperature of the diagnostic row that samples the GPT instead of Bailando's greedy decoding (0: none)");
    v(viewer_clips, "viewer_clips", "[1,inf)", "generated dances shown in viewer.html");
    v(viewer_fps, "viewer_fps", "{10,12,15,20,30,60}", "frame rate of the viewer's joints");
    v(threads, "threads", "[0,inf)", "OpenMP threads (0: default)");
  }
};

// Whether a training stage ran to convergence: its val loss falls less than 2 % per epoch at the
// end (least-squares slope through the last 5 epochs over their mean; rising counts as done).
// The relative fall of a val-loss curve per epoch at its end: minus the least-squares slope
// through the last (up to 5) values, divided by their mean |.| (one epoch's noise does not
// decide); NAN with fewer than 2 values.
double val_drop_per_epoch(const std::vector<double>& val_losses);

// What a set of dances (T, 24, 3) looks like in metres, over their common first T frames:
//   body_std    how much the body moves: the mean over joints 1..23 and axes of the temporal std
//               of the root-relative joint;
//   root_end_h  where the root ends: the mean over dances of the horizontal (x, z) distance of the
//   root_end_v  last root from the first, and of the vertical one;
//   pair_diff   how alike the dances are: the mean over pairs of dances of the mean absolute
//               difference of their root-relative joints (0 when every dance is the same).
struct MotionStats {
  int64_t dances = 0, frames = 0;
  double body_std = NAN, root_end_h = NAN, root_end_v = NAN, pair_diff = NAN;
};
MotionStats motion_stats(const std::vector<std::string>& joint_files);

// How much a code sequence repeats itself (Li et al. 2016's distinct-n, over the pose tokens):
// for each sequence, the number of distinct n-grams of its (up, down) code pairs over the number
// of its n-grams, averaged over the sequences. 1 when no n-gram comes twice; about p / L for a
// sequence of L tokens that loops with period p. Sequences shorter than n are skipped; NAN if all.
using PoseTokens = std::pair<std::vector<int64_t>, std::vector<int64_t>>;  // up, down
double distinct_ngrams(const std::vector<PoseTokens>& seqs, int n);

// Where a decoded root path goes wrong, per move of a synthetic choreography (the demo's
// diagnostic of the pose VQ-VAE's root decoder). A dance's move starting at beat b spans the
// frames from the song's beat b - 1 (frame 0 for b = 0: the home pose's transition) to the beat
// before the next move's start (the last frame for the last move): the keys of a move are reached
// on its beats, so the motion into its first key is its own. Per segment: the GT root's
// displacement over it and the decoded root's displacement error e = (d[f1] - d[f0]) - (g[f1] - g[f0]).
struct Choreography {
  std::vector<std::pair<int64_t, std::string>> moves;  // (first beat, move), ascending beats
  std::vector<int64_t> beat_frames;                     // the song's beats, in frames
};
struct MoveRootError {
  std::string move;
  int64_t segments = 0;
  double gt_travel_h = 0;  // mean horizontal (x, z) GT displacement over a segment, m
  double error_h = 0;      // mean |e| in x, z, m
  double error_v = 0;      // mean e in y (signed), m
  double share_h = 0;      // this move's part of the summed horizontal error of all moves
};
// gt_root / dec_root: per dance, (T, 3) root positions, row-major; dance i's T is the shorter of
// the two. Sorted by share_h, largest first.
std::vector<MoveRootError> root_error_by_move(const std::vector<Choreography>& dances,
                                              const std::vector<std::vector<double>>& gt_root,
                                              const std::vector<std::vector<double>>& dec_root);

struct StageConvergence {
  std::string name;
  int64_t epochs = 0;            // epochs with a val loss
  double last_val = NAN;         // val loss of the last epoch
  double last_drop = NAN;        // relative fall per epoch at the end, NAN with fewer than 2 epochs
  bool converged() const { return std::isfinite(last_drop) && last_drop < 0.02; }
};

struct DemoResult {
  MetricSet model, gt, random, mismatched;
  MetricSet reconstruction;       // diagnostic: GT test dances through the pose VQ-VAE (its ceiling)
  MetricSet recon_body_gt_root;   // diagnostic: the decoded body on the GT root path
  MetricSet recon_gt_body_root;   // diagnostic: the GT body on the decoded root path
  double recon_r2_up = NAN, recon_r2_down = NAN;  // R^2 of the decoded root-relative joints
  std::vector<MoveRootError> recon_root_by_move;   // diagnostic: the decoded root path per move
  // Generated dances classified by the corpus's nearest-centroid genre classifier (fit on the
  // train split) vs the test song's genre (chance 1 / genres), and the same for the GT test dances.
  double genre_accuracy = NAN, gt_genre_accuracy = NAN;
  // The motion of the GT test dances, the generated ones and the reconstruction (see MotionStats).
  MotionStats gt_motion, model_motion, recon_motion;
  // distinct_ngrams(·, 4) of the GT test dances' codes (encoded), the generated and the sampled ones.
  double gt_distinct4 = NAN, model_distinct4 = NAN, sampled_distinct4 = NAN;
  // Diagnostic: the same GPT sampled at DemoConfig::sampled_temperature instead of greedy.
  MetricSet sampled;
  MotionStats sampled_motion;
  double sampled_genre_accuracy = NAN;
  double gpt_last_kl = NAN;  // SM-GPT's KL term at its last logged step (about 0: posterior collapse)
  double gpt_last_z_sd = NAN;  // and the posterior's mean sigma of z there
  std::array<double, 2> m2c_val_perplexity{NAN, NAN}, m2c_val_dead{NAN, NAN};  // M2C's last validation
  int m2c_codes = 0;                                                        // entries per M2C codebook
  std::vector<StageConvergence> stages;
  double seconds = 0;
  std::string report_path;
};
DemoResult run_demo(const std::string& out_dir, const DemoConfig& cfg);

// One row of an ablation table.
struct AblationVariant {
  std::string name;
  bool m2c = true, new_norm = false, res_sampling = true;
  double paper_fid_k = NAN, paper_fid_g = NAN, paper_div_k = NAN, paper_div_g = NAN;
};
struct AblationConfig {
  std::string name = "table3";
  std::string config_dir = "configs/tiny";
  std::vector<int64_t> seeds = {0, 1, 2};
  std::vector<AblationVariant> variants;
  std::vector<std::string> gpt_set;  // extra overrides for every SM-GPT run
  // An existing pose VQ-VAE run (e.g. Bailando's released SepVQVAER, `m2c import`ed) that every
  // variant uses: stages 1 and 2 are not trained. Empty: both are trained (or reused by key).
  std::string pose_vqvae_run;
  data::SynthConfig synth;           // the synthetic corpus when no cache is given (= the demo's)
  int64_t synth_seed = 0;
};
// {"name", "config_dir", "seeds" or "n_seeds", "gpt_set": [...], "pose_vqvae_run",
//  "synth": {m2c synth keys},
//  "synth_seed", "variants": [{"name", "m2c", "new_norm", "res_sampling",
//  "paper": {"fid_k", "fid_g", "div_k", "div_g"}}]}; strict keys.
AblationConfig ablation_config_from_json(const io::Json& j, const std::string& what);

struct AblationRow {
  AblationVariant v;
  MeanStd fid_k, fid_g, div_k, div_g, bas;
  std::vector<std::string> failures;  // "seed 1: <error>"
};
// Writes out_dir/<name>.md and .csv from the rows (also used by the tests).
void write_ablation_tables(const std::string& out_dir, const AblationConfig& c,
                           const std::vector<AblationRow>& rows, const std::string& note);
// cache_dir empty: the synthetic corpus c.synth (seed c.synth_seed) is made in the demo's folders
// out_dir/{corpus,cache} (make_synth_data), so `m2c demo` and `m2c ablate` on the same --out share
// the corpus and every run with the same key (run_train_stage). A result (out_dir/results/*.json)
// with the same key (GPT run + seed) is reused too, e.g. Table 2's rows after Table 3.
std::vector<AblationRow> run_ablate(const AblationConfig& c, const std::string& cache_dir,
                                    const std::string& out_dir);

}  // namespace m2c::pipeline
