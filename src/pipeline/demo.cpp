// `m2c demo`: the whole pipeline on the SYNTHETIC corpus with the tiny configs, resumable stage by
// stage, ending in report.md, SVG figures (paper Fig. 3 and Fig. 5, training curves) and
// viewer.html.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <filesystem>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/data/cache.h"
#include "m2c/data/genre.h"
#include "m2c/generate/generate.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/models/m2c_vqvae.h"
#include "m2c/models/pose_vqvae.h"
#include "m2c/motion/representation.h"
#include "m2c/motion/skeleton.h"
#include "m2c/pipeline/pipeline.h"
#include "m2c/pipeline/svg.h"
#include "m2c/pipeline/viewer.h"
#include "m2c/train/run.h"

namespace m2c::pipeline {
namespace fs = std::filesystem;
namespace {

std::string q(const std::string& s) { return io::Json(s).dump(); }  // a JSON string literal for --set

// Stage timing for the "[demo] stage i/n" lines: expected relative costs (measured on 2 cores)
// scaled by the speed observed on the stages run so far.
struct StageClock {
  std::vector<std::pair<std::string, double>> plan;
  size_t next = 0;
  double done_weight = 0, done_seconds = 0;
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now(), ts = t0;
  void begin() {
    double rest = 0;
    for (size_t i = next; i < plan.size(); ++i) rest += plan[i].second;
    const double rate = done_weight > 0 ? done_seconds / done_weight : 1.0;
    log_info("[demo] stage ", next + 1, "/", plan.size(), " ", plan[next].first, " (elapsed ",
             format_duration(elapsed()), ", eta ", format_duration(rest * rate), ")");
    ts = std::chrono::steady_clock::now();
  }
  void end(bool reused) {
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
    if (!reused) {
      done_weight += plan[next].second;
      done_seconds += s;
    }
    ++next;
  }
  double elapsed() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); }
};

std::vector<float> read_joints(const std::string& path, int64_t* T) {
  const io::NdArray a = io::read_npy(path);
  M2C_CHECK((a.ndim() == 3 && a.shape[1] == 24 && a.shape[2] == 3) || (a.ndim() == 2 && a.shape[1] == 72),
            "'", path, "': expected (T, 24, 3) joints, got ", a.shape_str());
  *T = a.shape[0];
  return a.to_f32();
}

std::vector<float> read_feat(const std::string& path, int64_t* T) {
  const io::NdArray a = io::read_npy(path);
  M2C_CHECK(a.ndim() == 2 && a.shape[1] == 438, "'", path, "': expected (T, 438), got ", a.shape_str());
  *T = a.shape[0];
  return a.to_f32();
}

// A run's metrics.jsonl as training-curve series: the loss per logged step, and the val loss
// per epoch (the val rows) at the step it was logged.
struct RunCurves {
  Series loss{"train loss", {}, {}}, val{"val loss", {}, {}};
  double last_kl = NAN;    // the train rows' "kl" at the last step that logged one (SM-GPT)
  double last_z_sd = NAN;  // and their "z_sd", the posterior's mean sigma of z
  io::Json last_val;     // the last val row (its val_* terms), null when the run never validated
  std::vector<Series> plotted() const {  // the val series only where the run validated
    return val.x.empty() ? std::vector<Series>{loss} : std::vector<Series>{loss, val};
  }
};
RunCurves read_curves(const std::string& run_dir) {
  RunCurves c;
  Series &loss = c.loss, &val = c.val;
  std::istringstream is(io::read_text_file(train::metrics_path(run_dir)));
  std::string line;
  while (std::getline(is, line)) {
    if (line.empty()) continue;
    const io::Json j = io::parse_json_text(line, train::metrics_path(run_dir));
    if (!j.contains("step")) continue;
    const double step = j["step"].get<double>();
    if (j.contains("loss") && j["loss"].is_number()) {
      loss.x.push_back(step);
      loss.y.push_back(j["loss"].get<double>());
    }
    if (j.contains("kl") && j["kl"].is_number()) c.last_kl = j["kl"].get<double>();
    if (j.contains("z_sd") && j["z_sd"].is_number()) c.last_z_sd = j["z_sd"].get<double>();
    if (j.contains("val_loss") && j["val_loss"].is_number()) {
      c.last_val = j;
      val.x.push_back(step);
      val.y.push_back(j["val_loss"].get<double>());
    }
  }
  return c;
}

// Decodes uniformly random pose codes (T7 + 1 per stream, like a generated dance) for every
// sequence into out_dir: the "random pose codes decoded" row.
void random_codes_row(const std::string& pose_run, const data::Cache& cache, const std::vector<std::string>& seqs,
                      const std::string& out_dir, uint64_t seed) {
  train::RunConfig pc;
  const models::Model pose = train::load_trained_model(pose_run, "pose_vqvae", &pc);
  const int64_t K = pc.model.pose_vqvae.l_bins;
  const motion::RootMode mode = pc.model.pose_vqvae.stage == 2 ? motion::RootMode::kVelocity : motion::RootMode::kZero;
  io::make_dirs(out_dir);
  Rng rng(seed ^ 0x52414e444f4dull);
  for (const auto& s : seqs) {
    int64_t T7 = 0;
    read_feat(cache.music_path(cache.music_of(s), "bailando7.5"), &T7);
    const int64_t L = T7 + 1;
    std::vector<int64_t> up(static_cast<size_t>(L)), down(static_cast<size_t>(L));
    for (int64_t i = 0; i < L; ++i) {
      up[static_cast<size_t>(i)] = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(K)));
      down[static_cast<size_t>(i)] = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(K)));
    }
    const models::PoseCodes codes{tensor::IndexTensor({1, L}, up), tensor::IndexTensor({1, L}, down)};
    const tensor::Tensor rep = pose.pose_vqvae->decode(codes);  // (1, 8 L, 72)
    const int64_t T = rep.shape()[1];
    const std::vector<double> r(rep.data(), rep.data() + T * 72);
    const std::vector<double> j = motion::decode_motion(r, T, mode);
    const std::vector<float> jf(j.begin(), j.end());
    io::write_npy_f32(out_dir + "/" + s + ".npy", {T, 24, 3}, jf.data());
  }
}

// Encodes each GT test dance with the pose VQ-VAE and decodes it again: the "GT codes decoded"
// row, the quality ceiling the GPT can reach with this VQ-VAE; and the two halves of its error:
// the decoded body on the GT root path, and the GT body on the decoded root path. R^2 of the
// decoded root-relative joints (per body half, against each coordinate's mean over the test set).
struct Reconstruction {
  std::string whole, body_gt_root, gt_body_root;  // prediction folders
  double r2_up = 0, r2_down = 0;
  std::vector<PoseTokens> codes;  // the GT dances' codes
  std::vector<std::vector<double>> gt_root, dec_root;  // per dance, (Tm, 3): the GT and decoded root paths
};
Reconstruction reconstruction_rows(const std::string& pose_run, const data::Cache& cache,
                                   const std::vector<std::string>& seqs, const std::string& rows_dir) {
  train::RunConfig pc;
  const models::Model pose = train::load_trained_model(pose_run, "pose_vqvae", &pc);
  const motion::RootMode mode = pc.model.pose_vqvae.stage == 2 ? motion::RootMode::kVelocity : motion::RootMode::kZero;
  const int64_t hop = pc.model.pose_vqvae.hop();
  Reconstruction rec{rows_dir + "/gt_codes_decoded", rows_dir + "/decoded_body_gt_root",
                     rows_dir + "/gt_body_decoded_root", 0, 0, {}, {}, {}};
  for (const auto* d : {&rec.whole, &rec.body_gt_root, &rec.gt_body_root}) io::make_dirs(*d);
  // Sums per (joint, axis) of the root-relative coordinates: x, x^2 of GT and (x - x^)^2.
  std::vector<double> sx(72, 0), sxx(72, 0), see(72, 0);
  int64_t n = 0;
  for (const auto& s : seqs) {
    int64_t T = 0;
    const std::vector<float> jf = read_joints(cache.joints_path(s), &T);
    const std::vector<double> gt(jf.begin(), jf.end());
    std::vector<double> rep = motion::encode_motion(gt, T, mode);
    const int64_t Tp = motion::padded_length(T, hop);
    rep = motion::pad_with_last(rep, T, 72, Tp);
    const std::vector<float> rf(rep.begin(), rep.end());
    const models::PoseCodes codes = pose.pose_vqvae->encode(tensor::Tensor::from_data({1, Tp, 72}, rf.data()));
    rec.codes.push_back({codes.up.values(), codes.down.values()});
    const tensor::Tensor dec = pose.pose_vqvae->decode(codes);  // (1, Tp, 72)
    const int64_t Td = dec.shape()[1];
    const std::vector<double> r(dec.data(), dec.data() + Td * 72);
    const std::vector<double> j = motion::decode_motion(r, Td, mode);
    const std::vector<float> out(j.begin(), j.end());
    io::write_npy_f32(rec.whole + "/" + s + ".npy", {Td, 24, 3}, out.data());
    // The mixed rows over the frames both have; the GT root path starts where the GT starts.
    const int64_t Tm = std::min(T, Td);
    std::vector<float> body_gt_root(static_cast<size_t>(Tm * 72)), gt_body_root(static_cast<size_t>(Tm * 72));
    for (int64_t t = 0; t < Tm; ++t)
      for (int k = 0; k < 72; ++k) {
        const size_t i = static_cast<size_t>(t * 72 + k), root = static_cast<size_t>(t * 72 + k % 3);
        body_gt_root[i] = static_cast<float>(j[i] - j[root] + gt[root]);
        gt_body_root[i] = static_cast<float>(gt[i] - gt[root] + j[root]);
        const double x = gt[i] - gt[root], e = x - (j[i] - j[root]);
        sx[static_cast<size_t>(k)] += x;
        sxx[static_cast<size_t>(k)] += x * x;
        see[static_cast<size_t>(k)] += e * e;
      }
    n += Tm;
    std::vector<double>&gr = rec.gt_root.emplace_back(static_cast<size_t>(Tm * 3)), &dr = rec.dec_root.emplace_back(static_cast<size_t>(Tm * 3));
    for (int64_t t = 0; t < Tm; ++t)
      for (int a = 0; a < 3; ++a) {
        gr[static_cast<size_t>(t * 3 + a)] = gt[static_cast<size_t>(t * 72 + a)];
        dr[static_cast<size_t>(t * 3 + a)] = j[static_cast<size_t>(t * 72 + a)];
      }
    io::write_npy_f32(rec.body_gt_root + "/" + s + ".npy", {Tm, 24, 3}, body_gt_root.data());
    io::write_npy_f32(rec.gt_body_root + "/" + s + ".npy", {Tm, 24, 3}, gt_body_root.data());
  }
  auto r2 = [&](std::span<const int> joints) {
    double res = 0, tot = 0;
    for (int jt : joints) {
      if (jt == 0) continue;  // the root itself is 0 root-relative
      for (int a = 0; a < 3; ++a) {
        const size_t k = static_cast<size_t>(3 * jt + a);
        res += see[k];
        tot += sxx[k] - sx[k] * sx[k] / static_cast<double>(std::max<int64_t>(n, 1));
      }
    }
    return tot > 0 ? 1.0 - res / tot : 0.0;
  };
  rec.r2_up = r2(motion::kUpJoints);
  rec.r2_down = r2(motion::kDownJoints);
  return rec;
}

// Share of `seqs` whose dance (pred_dir/<seq>.npy, or the GT joints when pred_dir is empty) the
// classifier puts in the genre of the sequence's song.
double genre_accuracy(const data::GenreClassifier& gc, const data::Cache& cache, const std::vector<std::string>& seqs,
                      const std::string& pred_dir) {
  int64_t right = 0;
  for (const auto& s : seqs) {
    int64_t T = 0;
    const std::vector<float> j = read_joints(pred_dir.empty() ? cache.joints_path(s) : pred_dir + "/" + s + ".npy", &T);
    right += gc.predict(j.data(), T) == cache.genre_of(s);
  }
  return seqs.empty() ? NAN : static_cast<double>(right) / static_cast<double>(seqs.size());
}

}  // namespace

double val_drop_per_epoch(const std::vector<double>& v) {
  const size_t n = std::min<size_t>(5, v.size());
  if (n < 2) return NAN;
  double mx = 0, my = 0;
  for (size_t i = 0; i < n; ++i) {
    mx += static_cast<double>(i);
    my += v[v.size() - n + i];
  }
  mx /= static_cast<double>(n);
  my /= static_cast<double>(n);
  double sxy = 0, sxx = 0;
  for (size_t i = 0; i < n; ++i) {
    const double dx = static_cast<double>(i) - mx;
    sxy += dx * (v[v.size() - n + i] - my);
    sxx += dx * dx;
  }
  return -(sxy / sxx) / std::fabs(my);
}

MotionStats motion_stats(const std::vector<std::string>& files) {
  MotionStats m;
  std::vector<std::vector<float>> d;
  int64_t T = std::numeric_limits<int64_t>::max();
  for (const auto& f : files) {
    int64_t t = 0;
    d.push_back(read_joints(f, &t));
    T = std::min(T, t);
  }
  m.dances = static_cast<int64_t>(d.size());
  if (d.empty() || T < 2) return m;
  m.frames = T;
  // Root-relative joints 1..23 of dance k at frame t, axis a.
  auto rel = [&](size_t k, int64_t t, int j, int a) {
    const float* p = d[k].data() + t * 72;
    return static_cast<double>(p[j * 3 + a]) - static_cast<double>(p[a]);
  };
  double sd = 0, eh = 0, ev = 0;
  for (size_t k = 0; k < d.size(); ++k) {
    for (int j = 1; j < 24; ++j)
      for (int a = 0; a < 3; ++a) {
        double s1 = 0, s2 = 0;
        for (int64_t t = 0; t < T; ++t) {
          const double x = rel(k, t, j, a);
          s1 += x;
          s2 += x * x;
        }
        const double mean = s1 / static_cast<double>(T);
        sd += std::sqrt(std::max(0.0, s2 / static_cast<double>(T) - mean * mean));
      }
    const float* first = d[k].data();
    const float* last = d[k].data() + (T - 1) * 72;
    eh += std::hypot(last[0] - first[0], last[2] - first[2]);
    ev += std::fabs(last[1] - first[1]);
  }
  const double n = static_cast<double>(d.size());
  m.body_std = sd / (n * 69.0);
  m.root_end_h = eh / n;
  m.root_end_v = ev / n;
  if (d.size() >= 2) {
    double pd = 0;
    int64_t pairs = 0;
    for (size_t k = 0; k < d.size(); ++k)
      for (size_t l = k + 1; l < d.size(); ++l, ++pairs) {
        double s = 0;
        for (int64_t t = 0; t < T; ++t)
          for (int j = 1; j < 24; ++j)
            for (int a = 0; a < 3; ++a) s += std::fabs(rel(k, t, j, a) - rel(l, t, j, a));
        pd += s / static_cast<double>(T * 69);
      }
    m.pair_diff = pd / static_cast<double>(pairs);
  }
  return m;
}

double distinct_ngrams(const std::vector<PoseTokens>& seqs, int n) {
  M2C_CHECK(n >= 1, "distinct_ngrams: n must be >= 1, got ", n);
  double sum = 0;
  int64_t counted = 0;
  for (const auto& [up, down] : seqs) {
    M2C_CHECK(up.size() == down.size(), "distinct_ngrams: ", up.size(), " up and ", down.size(), " down codes");
    const auto L = static_cast<int64_t>(up.size());
    if (L < n) continue;
    std::set<std::vector<int64_t>> grams;
    for (int64_t t = 0; t + n <= L; ++t) {
      std::vector<int64_t> g;
      for (int64_t k = t; k < t + n; ++k) {
        g.push_back(up[static_cast<size_t>(k)]);
        g.push_back(down[static_cast<size_t>(k)]);
      }
      grams.insert(std::move(g));
    }
    sum += static_cast<double>(grams.size()) / static_cast<double>(L - n + 1);
    ++counted;
  }
  return counted ? sum / static_cast<double>(counted) : NAN;
}

std::vector<MoveRootError> root_error_by_move(const std::vector<Choreography>& dances,
                                              const std::vector<std::vector<double>>& gt_root,
                                              const std::vector<std::vector<double>>& dec_root) {
  M2C_CHECK(gt_root.size() == dances.size() && dec_root.size() == dances.size(), "root_error_by_move: ",
            dances.size(), " choreographies, ", gt_root.size(), " GT and ", dec_root.size(), " decoded root paths");
  std::map<std::string, MoveRootError> by;  // sums over the segments until the end
  for (size_t i = 0; i < dances.size(); ++i) {
    const Choreography& c = dances[i];
    const std::vector<double>&g = gt_root[i], &d = dec_root[i];
    M2C_CHECK(g.size() % 3 == 0 && d.size() % 3 == 0, "root_error_by_move: a root path is not (T, 3)");
    const auto T = static_cast<int64_t>(std::min(g.size(), d.size()) / 3);
    const auto nb = static_cast<int64_t>(c.beat_frames.size());
    auto beat_frame = [&](int64_t b) {  // frame of beat b, clamped to the dance
      if (b < 0) return int64_t{0};
      return std::clamp(b < nb ? c.beat_frames[static_cast<size_t>(b)] : T - 1, int64_t{0}, T - 1);
    };
    for (size_t k = 0; k < c.moves.size(); ++k) {
      const int64_t b0 = c.moves[k].first;
      M2C_CHECK(k == 0 || b0 > c.moves[k - 1].first, "root_error_by_move: the moves' beats do not ascend");
      const int64_t f0 = beat_frame(b0 - 1), f1 = k + 1 < c.moves.size() ? beat_frame(c.moves[k + 1].first - 1) : T - 1;
      if (f1 <= f0) continue;
      double e[3], gd[3];
      for (int a = 0; a < 3; ++a) {
        const size_t i0 = static_cast<size_t>(3 * f0 + a), i1 = static_cast<size_t>(3 * f1 + a);
        gd[a] = g[i1] - g[i0];
        e[a] = (d[i1] - d[i0]) - gd[a];
      }
      MoveRootError& m = by[c.moves[k].second];
      m.move = c.moves[k].second;
      ++m.segments;
      m.gt_travel_h += std::hypot(gd[0], gd[2]);
      m.error_h += std::hypot(e[0], e[2]);
      m.error_v += e[1];
    }
  }
  double total_h = 0;
  for (const auto& [name, m] : by) total_h += m.error_h;
  std::vector<MoveRootError> out;
  for (auto& [name, m] : by) {
    m.share_h = total_h > 0 ? m.error_h / total_h : 0.0;
    const auto n = static_cast<double>(m.segments);
    m.gt_travel_h /= n;
    m.error_h /= n;
    m.error_v /= n;
    out.push_back(m);
  }
  std::stable_sort(out.begin(), out.end(), [](const MoveRootError& a, const MoveRootError& b) { return a.share_h > b.share_h; });
  return out;
}

namespace {

// The choreography of each of `seqs` from a synthetic corpus's synth_info.json (per sequence its
// song and moves; per song its beat frames).
std::vector<Choreography> synth_choreographies(const std::string& info_path, const std::vector<std::string>& seqs) {
  const io::Json info = io::parse_json_text(io::read_text_file(info_path), info_path);
  std::map<std::string, std::vector<int64_t>> beats;
  for (const auto& s : info.at("songs")) beats[s.at("id").get<std::string>()] = s.at("beat_frames").get<std::vector<int64_t>>();
  std::map<std::string, Choreography> by_seq;
  for (const auto& q : info.at("sequences")) {
    Choreography c;
    const std::string music = q.at("music").get<std::string>();
    M2C_CHECK(beats.count(music), "'", info_path, "': sequence ", q.at("name").get<std::string>(), " names song '", music,
              "', which it does not list");
    c.beat_frames = beats.at(music);
    for (const auto& m : q.at("moves")) c.moves.emplace_back(m.at("beat").get<int64_t>(), m.at("move").get<std::string>());
    by_seq[q.at("name").get<std::string>()] = std::move(c);
  }
  std::vector<Choreography> out;
  for (const auto& s : seqs) {
    const auto it = by_seq.find(s);
    M2C_CHECK(it != by_seq.end(), "'", info_path, "' has no choreography of sequence ", s);
    out.push_back(it->second);
  }
  return out;
}

io::Json root_by_move_json(const std::vector<MoveRootError>& v) {
  io::Json a = io::Json::array();
  for (const auto& m : v)
    a.push_back({{"move", m.move}, {"segments", m.segments}, {"gt_travel_h", m.gt_travel_h},
                 {"error_h", m.error_h}, {"error_v", m.error_v}, {"share_h", m.share_h}});
  return a;
}

io::Json motion_json(const MotionStats& m) {
  return {{"dances", m.dances},       {"frames", m.frames},         {"body_std", m.body_std},
          {"root_end_h", m.root_end_h}, {"root_end_v", m.root_end_v}, {"pair_diff", m.pair_diff}};
}

// The files <dir>/<seq>.npy of a row folder.
std::vector<std::string> row_files(const std::string& dir, const std::vector<std::string>& seqs) {
  std::vector<std::string> f;
  for (const auto& s : seqs) f.push_back(dir + "/" + s + ".npy");
  return f;
}

void link_row(const std::string& out_dir, const std::vector<std::pair<std::string, std::string>>& name_target) {
  io::make_dirs(out_dir);
  for (const auto& [name, target] : name_target) io::replace_symlink(target, out_dir + "/" + name + ".npy");
}

std::vector<std::string> metric_cells(const MetricSet& m) {
  return {fmt(m.fid_k), fmt(m.fid_g), fmt(m.div_k), fmt(m.div_g), m.bas ? fmt(*m.bas, 4) : "-"};
}

}  // namespace

DemoResult run_demo(const std::string& out_arg, const DemoConfig& cfg) {
  if (cfg.threads > 0) set_num_threads(cfg.threads);
  const std::string out = fs::absolute(out_arg).lexically_normal().string();
  io::make_dirs(out);
  const std::string corpus = out + "/corpus", cache_dir = out + "/cache", runs = out + "/runs",
                    figs = out + "/figures";  // corpus and cache: make_synth_data's folders
  const std::string cdir = resolve_config_path(cfg.config_dir);
  StageClock clock;
  clock.plan = {{"synthesize + prepare", 5},
                {"pose VQ-VAE stage 1", 160},
                {"pose VQ-VAE stage 2, M2C and SM-GPT", 606},
                {"generate test songs", 10},
                {"evaluate", 2},
                {"report", 2}};  // seconds of the default demo, 2026-12-25
  DemoResult res;

  // 1-2. synthesize, prepare (the same folders and keys as `m2c ablate` on the synthetic corpus)
  clock.begin();
  const SynthData sd = make_synth_data(out, cfg.synth, cfg.synth_seed);
  clock.end(sd.synth_reused && sd.prepare_reused);
  const std::string& k_prep = sd.key;

  // 3-6. training
  const std::string cache_set = "data.cache=" + q(cache_dir);
  auto epochs = [](int e) { return e > 0 ? std::vector<std::string>{"train.epochs=" + std::to_string(e)}
                                         : std::vector<std::string>{}; };
  auto with = [](std::vector<std::string> a, const std::vector<std::string>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  clock.begin();
  const StageRun pose = run_train_stage(
      {"pose VQ-VAE stage 1", cdir + "/pose_vqvae.json", runs + "/pose_vqvae",
       with(with({cache_set}, epochs(cfg.epochs_pose)), cfg.pose_set)},
      k_prep);
  clock.end(pose.reused);
  const std::string& pose_run = pose.run_dir;
  const TrainStage root_stage{"pose VQ-VAE stage 2", cdir + "/pose_vqvae_root.json", runs + "/pose_vqvae_root",
                              with({cache_set, "train.init_from=" + q(pose_run)},
                                   with(epochs(cfg.epochs_root), cfg.root_set))};
  const TrainStage m2c_stage{"M2C", cdir + "/m2c.json", runs + "/m2c",
                             with(with({cache_set}, epochs(cfg.epochs_m2c)), cfg.m2c_set)};
  auto gpt_stage = [&](const std::string& root_run, const std::string& m2c_run) {
    return TrainStage{"SM-GPT", cdir + "/smgpt.json", runs + "/smgpt",
                      with({cache_set, "data.pose_vqvae_run=" + q(root_run), "data.m2c_run=" + q(m2c_run)},
                           with(epochs(cfg.epochs_gpt), cfg.gpt_set))};
  };
  StageRun root, m2cs, gpt;
  const int nt = num_threads();
  clock.begin();
  if (nt >= 2 && finished_stage_run(root_stage, pose.key).empty()) {
    // Stage 2 trains the root decoder with stage 1's encoder and codebook frozen, so SM-GPT's
    // pose codes are stage 1's: stage 2 trains on one thread (its ops gain nothing from a
    // second at this size) while M2C and then SM-GPT train on the others, and SM-GPT takes that
    // thread when stage 2 ends. The runs are those of one stage after another, bit for bit.
    const std::thread::id main_id = std::this_thread::get_id();
    std::exception_ptr lane_error;
    set_num_threads(nt - 1);
    std::thread lane([&] {
      try {
        set_num_threads(1);
        root = run_train_stage(root_stage, pose.key);
      } catch (...) {
        lane_error = std::current_exception();
      }
      request_threads(main_id, nt);
    });
    try {
      m2cs = run_train_stage(m2c_stage, k_prep);
      TrainStage gs = gpt_stage(root_stage.run_dir, m2cs.run_dir);
      gs.options.pose_codes_run = pose_run;
      gpt = run_train_stage(gs, train_stage_key(root_stage, pose.key) + m2cs.key);
    } catch (...) {
      lane.join();
      set_num_threads(nt);
      throw;
    }
    lane.join();
    set_num_threads(nt);
    if (lane_error) std::rethrow_exception(lane_error);
    check_same_encoder(pose_run, root.run_dir);
  } else {
    root = run_train_stage(root_stage, pose.key);
    m2cs = run_train_stage(m2c_stage, k_prep);
    gpt = run_train_stage(gpt_stage(root.run_dir, m2cs.run_dir), root.key + m2cs.key);
  }
  clock.end(root.reused && m2cs.reused && gpt.reused);
  const std::string& root_run = root.run_dir;
  const std::string& m2c_run = m2cs.run_dir;
  const std::string& gpt_run = gpt.run_dir;
  const std::string& k_gpt = gpt.key;

  // 7. generate
  clock.begin();
  const std::string gen_dir = out + "/generated";
  const std::vector<std::string> test =
      generate_split(gpt_run, cache_dir, "test_set", gen_dir, static_cast<uint64_t>(cfg.gen_seed), k_gpt);
  const std::string sampled_dir = out + "/generated_sampled";
  const bool sampled = cfg.sampled_temperature > 0;
  if (sampled)
    generate_split(gpt_run, cache_dir, "test_set", sampled_dir, static_cast<uint64_t>(cfg.gen_seed), k_gpt,
                   cfg.sampled_temperature);
  clock.end(false);

  // 8. evaluate: the model and the three reference rows, by the same evaluator
  clock.begin();
  const data::Cache cache(cache_dir);
  const std::string ev = out + "/eval";
  const EvalDirs dirs = make_eval_dirs(cache_dir, ev);
  std::vector<std::pair<std::string, std::string>> gt_rows, mis_rows;
  for (size_t i = 0; i < test.size(); ++i) {
    gt_rows.push_back({test[i], cache.joints_path(test[i])});
    // GT of another test sequence whose song differs, paired with this sequence's music.
    for (size_t k = 1; k <= test.size(); ++k) {
      const std::string& o = test[(i + k) % test.size()];
      if (cache.music_of(o) != cache.music_of(test[i])) {
        mis_rows.push_back({test[i], cache.joints_path(o)});
        break;
      }
    }
  }
  M2C_CHECK(mis_rows.size() == test.size(), "demo: the test set has a single song; no mismatched pairs");
  link_row(ev + "/rows/gt_test", gt_rows);
  link_row(ev + "/rows/mismatched", mis_rows);
  random_codes_row(root_run, cache, test, ev + "/rows/random_codes", static_cast<uint64_t>(cfg.gen_seed));
  res.model = evaluate_pred_dir(gen_dir, dirs);
  res.gt = evaluate_pred_dir(ev + "/rows/gt_test", dirs);
  res.random = evaluate_pred_dir(ev + "/rows/random_codes", dirs);
  res.mismatched = evaluate_pred_dir(ev + "/rows/mismatched", dirs);
  const Reconstruction rec = reconstruction_rows(root_run, cache, test, ev + "/rows");
  res.reconstruction = evaluate_pred_dir(rec.whole, dirs);
  res.recon_body_gt_root = evaluate_pred_dir(rec.body_gt_root, dirs);
  res.recon_gt_body_root = evaluate_pred_dir(rec.gt_body_root, dirs);
  res.recon_r2_up = rec.r2_up;
  res.recon_r2_down = rec.r2_down;
  res.recon_root_by_move = root_error_by_move(synth_choreographies(corpus + "/synth_info.json", test), rec.gt_root, rec.dec_root);
  {
    const data::GenreClassifier gc = fit_genre_classifier(cache);
    res.genre_accuracy = genre_accuracy(gc, cache, test, gen_dir);
    res.gt_genre_accuracy = genre_accuracy(gc, cache, test, "");
    if (sampled) res.sampled_genre_accuracy = genre_accuracy(gc, cache, test, sampled_dir);
  }
  if (sampled) {
    res.sampled = evaluate_pred_dir(sampled_dir, dirs);
    res.sampled_motion = motion_stats(row_files(sampled_dir, test));
  }
  res.gt_motion = motion_stats(row_files(ev + "/rows/gt_test", test));
  res.model_motion = motion_stats(row_files(gen_dir, test));
  res.recon_motion = motion_stats(row_files(rec.whole, test));
  auto generated_codes = [&](const std::string& dir) {
    std::vector<PoseTokens> c;
    for (const auto& s : test) c.push_back(generate::read_codes(generated_codes_path(dir, s)));
    return c;
  };
  res.gt_distinct4 = distinct_ngrams(rec.codes, 4);
  res.model_distinct4 = distinct_ngrams(generated_codes(gen_dir), 4);
  if (sampled) res.sampled_distinct4 = distinct_ngrams(generated_codes(sampled_dir), 4);
  // The trained stages: report name, figure name, and their curves (read once).
  struct Trained {
    std::string name, fig;
    RunCurves curves;
  };
  const std::vector<Trained> trained = {{"pose VQ-VAE stage 1", "pose_vqvae", read_curves(pose_run)},
                                        {"pose VQ-VAE stage 2", "pose_vqvae_root", read_curves(root_run)},
                                        {"M2C", "m2c", read_curves(m2c_run)},
                                        {"SM-GPT", "smgpt", read_curves(gpt_run)}};
  for (const Trained& t : trained) {
    const std::vector<double>& v = t.curves.val.y;
    StageConvergence c{t.name, static_cast<int64_t>(v.size())};
    if (!v.empty()) c.last_val = v.back();
    c.last_drop = val_drop_per_epoch(v);
    res.stages.push_back(c);
  }
  res.gpt_last_kl = trained.back().curves.last_kl;
  res.gpt_last_z_sd = trained.back().curves.last_z_sd;
  {  // the M2C codes' usage on the held-out songs (the last validation)
    const io::Json& mv = trained[2].curves.last_val;
    const auto term = [&](const char* k) {
      return mv.is_object() && mv.contains(k) && mv[k].is_number() ? mv[k].get<double>() : NAN;
    };
    res.m2c_val_perplexity = {term("val_perplexity1"), term("val_perplexity2")};
    res.m2c_val_dead = {term("val_dead1"), term("val_dead2")};
  }
  io::atomic_write_text(ev + "/metrics.json",
                        io::Json{{"synthetic", true},
                                 {"model", metric_set_json(res.model)},
                                 {"gt_test", metric_set_json(res.gt)},
                                 {"random_codes", metric_set_json(res.random)},
                                 {"mismatched_gt", metric_set_json(res.mismatched)},
                                 {"gt_codes_decoded", metric_set_json(res.reconstruction)},
                                 {"decoded_body_gt_root", metric_set_json(res.recon_body_gt_root)},
                                 {"gt_body_decoded_root", metric_set_json(res.recon_gt_body_root)},
                                 {"reconstruction_r2", {{"up", res.recon_r2_up}, {"down", res.recon_r2_down}}},
                                 {"reconstruction_root_by_move", root_by_move_json(res.recon_root_by_move)},
                                 {"genre_accuracy", {{"generated", res.genre_accuracy}, {"gt_test", res.gt_genre_accuracy}}},
                                 {"motion", {{"gt_test", motion_json(res.gt_motion)},
                                             {"model", motion_json(res.model_motion)},
                                             {"gt_codes_decoded", motion_json(res.recon_motion)}}},
                                 {"smgpt_last_kl", res.gpt_last_kl},
                                 {"smgpt_last_z_sd", res.gpt_last_z_sd},
                                 {"m2c_val_codes", {{"perplexity", {res.m2c_val_perplexity[0], res.m2c_val_perplexity[1]}},
                                                    {"dead", {res.m2c_val_dead[0], res.m2c_val_dead[1]}}}},
                                 {"sampled", sampled ? io::Json{{"temperature", cfg.sampled_temperature},
                                                                {"metrics", metric_set_json(res.sampled)},
                                                                {"motion", motion_json(res.sampled_motion)},
                                                                {"genre_accuracy", res.sampled_genre_accuracy}}
                                                     : io::Json(nullptr)}}
                                .dump(2) + "\n");
  clock.end(false);

  // 9. report: figures, viewer, report.md
  clock.begin();
  io::make_dirs(figs);
  // Fig. 3: per-coefficient MFCC mean of every song before / after the new norm (train stats).
  std::vector<std::string> songs, train_songs;
  {
    std::set<std::string> seen, seen_t;
    for (const auto& s : cache.split("gt"))
      if (seen.insert(cache.music_of(s)).second) songs.push_back(cache.music_of(s));
    for (const auto& s : cache.split("train"))
      if (seen_t.insert(cache.music_of(s)).second) train_songs.push_back(cache.music_of(s));
  }
  std::vector<tensor::Tensor> train_feats;
  for (const auto& m : train_songs) {
    int64_t T = 0;
    const std::vector<float> f = read_feat(cache.music_path(m, "bailando7.5"), &T);
    train_feats.push_back(tensor::Tensor::from_data({T, 438}, f.data()));
  }
  const models::NormStats ns = models::compute_norm_stats(train_feats);
  std::vector<double> before(20, 0), after(20, 0);
  int64_t nframes = 0;
  for (const auto& m : songs) {
    int64_t T = 0;
    const std::vector<float> f = read_feat(cache.music_path(m, "bailando7.5"), &T);
    for (int64_t t = 0; t < T; ++t)
      for (int c = 0; c < 20; ++c) {
        const double v = f[static_cast<size_t>(t * 438 + c)];
        before[static_cast<size_t>(c)] += v;
        after[static_cast<size_t>(c)] += (v - ns.mean.data()[c]) / ns.std.data()[c];
      }
    nframes += T;
  }
  std::vector<double> coef(20);
  for (int c = 0; c < 20; ++c) {
    coef[static_cast<size_t>(c)] = c;
    before[static_cast<size_t>(c)] /= static_cast<double>(nframes);
    after[static_cast<size_t>(c)] /= static_cast<double>(nframes);
  }
  io::atomic_write_text(figs + "/fig3_mfcc_before.svg",
                        svg_line_plot({{"raw MFCC mean", coef, before}},
                                      {"Fig. 3 (SYNTHETIC): MFCC mean per coefficient, before the new norm",
                                       "MFCC coefficient", "mean over all frames"}));
  io::atomic_write_text(figs + "/fig3_mfcc_after.svg",
                        svg_line_plot({{"z-scored MFCC mean", coef, after}},
                                      {"Fig. 3 (SYNTHETIC): MFCC mean per coefficient, after the new norm",
                                       "MFCC coefficient", "mean over all frames (train-split stats)"}));
  // Fig. 5: code-frequency distribution of C1 and C2 per genre over the test songs.
  const models::Model m2c = train::load_trained_model(m2c_run, "m2c");
  const int K = m2c.m2c->config().n_codes;
  res.m2c_codes = K;
  std::map<std::string, std::vector<double>> c1, c2;
  {
    std::set<std::string> seen;
    for (const auto& s : test) {
      const std::string mid = cache.music_of(s);
      if (!seen.insert(mid).second) continue;
      int64_t T = 0;
      const std::vector<float> f = read_feat(cache.music_path(mid, "bailando7.5"), &T);
      const tensor::IndexTensor codes = m2c.m2c->extract_codes(tensor::Tensor::from_data({T, 438}, f.data()));
      auto& a = c1[cache.genre_of(s)];
      auto& b = c2[cache.genre_of(s)];
      a.resize(static_cast<size_t>(K), 0.0);
      b.resize(static_cast<size_t>(K), 0.0);
      for (int64_t t = 0; t < T; ++t) {
        a[static_cast<size_t>(codes.data()[2 * t])] += 1;
        b[static_cast<size_t>(codes.data()[2 * t + 1])] += 1;
      }
    }
  }
  std::vector<std::string> genres, code_names;
  std::vector<std::vector<double>> bars1, bars2;
  for (const auto& [g, v] : c1) {
    genres.push_back(g);
    bars1.push_back(v);
    bars2.push_back(c2[g]);
  }
  for (int k = 0; k < K; ++k) code_names.push_back("code " + std::to_string(k));
  io::atomic_write_text(figs + "/fig5_codes_c1.svg",
                        svg_stacked_bars(genres, bars1, code_names, true,
                                         {"Fig. 5 (SYNTHETIC): share of each C1 code per genre (test songs)", "genre",
                                          "share of frames"}));
  io::atomic_write_text(figs + "/fig5_codes_c2.svg",
                        svg_stacked_bars(genres, bars2, code_names, true,
                                         {"Fig. 5 (SYNTHETIC): share of each C2 code per genre (test songs)", "genre",
                                          "share of frames"}));
  for (const Trained& t : trained) {
    PlotOptions o{"training curve (SYNTHETIC): " + t.fig, "step", "loss"};
    o.log_y = true;
    io::atomic_write_text(figs + "/curve_" + t.fig + ".svg", svg_line_plot(t.curves.plotted(), o));
  }
  // viewer.html
  ViewerInput vi;
  vi.fps_out = cfg.viewer_fps;
  for (size_t i = 0; i < test.size() && static_cast<int>(i) < cfg.viewer_clips; ++i) {
    ViewerClip c;
    c.name = test[i];
    c.genre = cache.genre_of(test[i]);
    c.audio_key = cache.music_of(test[i]);
    c.pred = read_joints(gen_dir + "/" + test[i] + ".npy", &c.pred_frames);
    c.gt = read_joints(cache.joints_path(test[i]), &c.gt_frames);
    vi.audio[c.audio_key] = corpus + "/all_musics/" + c.audio_key + ".wav";
    vi.clips.push_back(std::move(c));
  }
  write_viewer(out + "/viewer.html", vi);

  // report.md
  res.seconds = clock.elapsed();
  const std::vector<std::string> hdr = {"set (SYNTHETIC corpus)", "FID_k ↓", "FID_g ↓", "Div_k ↑",
                                        "Div_g ↑",                "BAS ↑",   "GT geom. const."};
  Table rows;
  auto row = [&](const std::string& name, const MetricSet& m) {
    std::vector<std::string> r = {name};
    for (auto& c : metric_cells(m)) r.push_back(c);
    r.push_back(m.constant_gt_geometric >= 0 ? std::to_string(m.constant_gt_geometric) + " / 32" : "-");
    rows.push_back(r);
  };
  row("GT test dances", res.gt);
  row("GT dances of other songs + test music", res.mismatched);
  row("M2C + SM-GPT (trained, tiny)", res.model);
  row("random pose codes, decoded", res.random);
  row("(diagnostic) GT dances encoded + decoded by the pose VQ-VAE", res.reconstruction);
  row("(diagnostic) decoded body on the GT root path", res.recon_body_gt_root);
  row("(diagnostic) GT body on the decoded root path", res.recon_gt_body_root);
  const std::string sampled_name =
      "(diagnostic) M2C + SM-GPT sampled at temperature " + fmt(cfg.sampled_temperature, 2) + " (not Bailando's greedy decoding)";
  if (sampled) row(sampled_name, res.sampled);
  std::ostringstream md;
  md << "# m2c demo report — SYNTHETIC corpus\n\n"
     << "**Every number in this report comes from the SYNTHETIC corpus** (`m2c synth`, seed " << cfg.synth_seed
     << ", " << cfg.synth.genres.size() << " genres × " << cfg.synth.songs_per_genre << " songs of " << cfg.synth.seconds
     << " s), not from AIST++; they are not comparable with the paper's numbers.\n\n"
     << "Configs: `" << cfg.config_dir << "`; " << test.size() << " test sequences (test + val), GT set: "
     << cache.split("gt").size() << " sequences. Wall time of this run: " << format_duration(res.seconds)
     << " (stages reused from an earlier run are not re-timed).\n\n";
  // Training: did each stage converge?
  Table st;
  bool all_converged = true;
  for (const auto& c : res.stages) {
    all_converged = all_converged && c.converged();
    st.push_back({c.name, std::to_string(c.epochs), std::isfinite(c.last_val) ? fmt(c.last_val, 4) : "-",
                  std::isfinite(c.last_drop) ? fmt(100.0 * c.last_drop, 2) + " %" : "-",
                  c.converged() ? "yes" : "**no**"});
  }
  md << "## Training (did each stage finish?)\n\n"
     << "A stage counts as finished when its validation loss falls less than 2 % per epoch at the end (the "
        "least-squares slope through its last 5 epochs, relative to their mean; a rising loss counts as finished).\n\n"
     << markdown_table({"stage", "epochs", "last val loss", "fall per epoch (last 5)", "converged"}, st) << "\n"
     << (all_converged ? "Every stage converged by this rule.\n\n"
                       : "**Not every stage converged**: the numbers of the stages marked *no* (and of every stage "
                         "after them) are those of an unfinished model.\n\n");
  md << "## Evaluation (Bailando protocol, same evaluator for every row; SYNTHETIC)\n\n"
     << markdown_table(hdr, rows) << "\n"
     << "*GT geom. const.*: geometric features (of 32) that are constant over the GT set; the protocol divides "
        "them by std + 1e-10, so a corpus with constant features cannot measure them and FID_g explodes.\n\n"
     << "Reconstruction R² of the decoded root-relative joints on the test set: upper body " << fmt(res.recon_r2_up, 3)
     << ", lower body " << fmt(res.recon_r2_down, 3) << ".\n\n"
     << "Genre accuracy (the corpus's nearest-centroid classifier, fit on the train split; chance "
     << fmt(1.0 / static_cast<double>(std::max<size_t>(1, cfg.synth.genres.size())), 2)
     << "): generated dances " << fmt(res.genre_accuracy, 3) << ", GT test dances " << fmt(res.gt_genre_accuracy, 3);
  if (sampled) md << ", dances sampled at temperature " << fmt(cfg.sampled_temperature, 2) << " " << fmt(res.sampled_genre_accuracy, 3);
  md << ".\n\n";
  // What the dances look like: whether bodies move, where roots go, whether songs get one dance.
  {
    Table mt;
    auto mrow = [&](const std::string& name, const MotionStats& m, double distinct4) {
      mt.push_back({name, fmt(m.body_std, 4), fmt(m.body_std / res.gt_motion.body_std, 2), fmt(m.root_end_h, 3),
                    fmt(m.root_end_v, 3), fmt(m.pair_diff, 4), fmt(distinct4, 3)});
    };
    mrow("GT test dances", res.gt_motion, res.gt_distinct4);
    mrow("M2C + SM-GPT (trained, tiny)", res.model_motion, res.model_distinct4);
    mrow("(diagnostic) GT encoded + decoded", res.recon_motion, res.gt_distinct4);
    if (sampled)
      mrow("(diagnostic) SM-GPT sampled at temperature " + fmt(cfg.sampled_temperature, 2), res.sampled_motion,
           res.sampled_distinct4);
    md << "## What the dances look like (SYNTHETIC, metres, first " << res.gt_motion.frames << " frames)\n\n"
       << markdown_table({"set", "body motion (std)", "× GT", "root end, horizontal", "root end, vertical",
                          "difference between dances", "distinct 4-grams of codes"},
                         mt)
       << "\n*body motion*: mean temporal std of the root-relative joints; *root end*: mean distance of the last "
          "root from the first; *difference between dances*: mean absolute difference of the root-relative joints "
          "of two dances of the test set (0: every song gets the same dance); *distinct 4-grams of codes*: per "
          "dance, the distinct 4-grams of its (up, down) pose-code pairs over all its 4-grams (1: nothing repeats; "
          "a dance that loops a cycle of p codes has about p / L), the GT's from its encoding. The kinetic feature *e* of the "
          "protocol grows with the distance of every joint from the first root (Bailando's precedence bug, kept), "
          "so a root that drifts by tens of centimetres moves FID_k far more than the body does.\n\n";
    if (std::isfinite(res.gpt_last_kl))
      md << "SM-GPT's KL term at its last step: " << fmt(res.gpt_last_kl, 6)
         << (res.gpt_last_kl < 1e-2 ? " (posterior collapse: the residual-sampling latent carries almost nothing, so "
                                       "greedy decoding is close to deterministic)"
                                     : "")
         << (std::isfinite(res.gpt_last_z_sd)
                 ? str_cat("; the posterior's sigma of z, which is added to the music entry, is ",
                           fmt(res.gpt_last_z_sd, 4))
                 : std::string())
         << ".\n\n";
    if (std::isfinite(res.m2c_val_perplexity[0]) && std::isfinite(res.m2c_val_perplexity[1]))
      md << "M2C's codes on the held-out songs (its last validation): perplexity " << fmt(res.m2c_val_perplexity[0], 2)
         << " / " << fmt(res.m2c_val_perplexity[1], 2) << " of " << res.m2c_codes << " codes per codebook, "
         << fmt(res.m2c_val_dead[0], 1) << " / " << fmt(res.m2c_val_dead[1], 1)
         << " unused per batch; what SM-GPT hears of a song is this sequence of code pairs. At Bailando's 7.5 fps "
            "preset, feature columns 52-437 (onset, beat, tempogram) are zero, as in the reference, so beats reach "
            "M2C only through the MFCC and chroma.\n\n";
  }
  // Where the root decoder goes wrong: the decoded root path of the GT's own codes, per move.
  if (!res.recon_root_by_move.empty()) {
    Table rt;
    int64_t segments = 0;
    for (const auto& m : res.recon_root_by_move) segments += m.segments;
    for (const auto& m : res.recon_root_by_move)
      rt.push_back({m.move, std::to_string(m.segments), fmt(m.gt_travel_h, 3), fmt(m.error_h, 3), fmt(m.error_v, 3),
                    fmt(100.0 * m.share_h, 1) + " %"});
    double top_share = 0;
    int64_t top_segments = 0;
    std::string top_names;
    const size_t n_top = std::min<size_t>(3, res.recon_root_by_move.size());
    for (size_t k = 0; k < n_top; ++k) {
      const MoveRootError& m = res.recon_root_by_move[k];
      top_share += m.share_h;
      top_segments += m.segments;
      top_names += (k ? (k + 1 == n_top ? " and " : ", ") : "") + m.move;
    }
    md << "## Where the decoded root path goes wrong (SYNTHETIC, GT test dances encoded + decoded, per move)\n\n"
       << markdown_table({"move", "segments", "GT horizontal travel (m)", "decoded error, horizontal (m)",
                          "decoded error, vertical (m, signed)", "share of the horizontal error"},
                         rt)
       << "\nEach move of the test choreographies (from `corpus/synth_info.json`) spans the frames from the beat before "
          "its first beat to the beat before the next move; per segment, the error is the decoded root's displacement "
          "minus the GT root's (means over the segments). "
       << top_names << " carry " << fmt(100.0 * top_share, 0) << " % of the horizontal error in "
       << fmt(100.0 * static_cast<double>(top_segments) / static_cast<double>(std::max<int64_t>(1, segments)), 0)
       << " % of the segments. Stage 2's root decoder reads the root's motion from the lower-body codes alone; "
          "these errors are what it adds, move by move, to a dance's drift (a segment's net GT travel is small for "
          "moves that go out and back).\n\n";
  }
  // The targets of issue 15, against the trivial baseline and GT first.
  struct Target {
    std::string what;
    double got, bound;
    bool upper;  // got must be <= bound (else >=)
    bool met() const { return std::isfinite(got) && (upper ? got <= bound : got >= bound); }
  };
  const MetricSet& base = res.mismatched;
  const double base_bas = base.bas.value_or(NAN);
  const Target recon_fid_k{"reconstruction FID_k ≤ 1.5 × other-songs baseline", res.reconstruction.fid_k,
                           1.5 * base.fid_k, true};
  // The five targets of a generated row.
  auto generated_targets = [&](const MetricSet& m, double genre_acc) {
    return std::vector<Target>{
        {"generated FID_k ≤ 3 × other-songs baseline", m.fid_k, 3 * base.fid_k, true},
        {"generated FID_g ≤ 3 × other-songs baseline", m.fid_g, 3 * base.fid_g, true},
        {"generated Div_k ≥ 0.8 × GT's", m.div_k, 0.8 * res.gt.div_k, false},
        {"generated BAS ≥ other-songs baseline + 0.2", m.bas.value_or(NAN), base_bas + 0.2, false},
        {"generated genre accuracy ≥ 0.6", genre_acc, 0.6, false}};
  };
  std::vector<Target> targets = {
      recon_fid_k,
      {"reconstruction FID_g ≤ 1.5 × other-songs baseline", res.reconstruction.fid_g, 1.5 * base.fid_g, true}};
  for (const Target& t : generated_targets(res.model, res.genre_accuracy)) targets.push_back(t);
  const Target& genre = targets.back();
  Table tt;
  int met = 0;
  for (const auto& t : targets) {
    const bool ok = t.met();
    met += ok;
    const std::string by = !std::isfinite(t.got) ? "-"
                           : ok             ? "met"
                           : t.upper        ? "missed: " + fmt(t.got / t.bound, 2) + " × the bound"
                                            : "missed by " + fmt(t.bound - t.got, 3);
    tt.push_back({t.what, fmt(t.got, 3), fmt(t.bound, 3), by});
  }
  md << "## The trained model against its own data (SYNTHETIC)\n\n"
     << "The first comparison is with the trivial baseline (GT dances of other songs on the test music) and with GT "
        "itself; random codes come last.\n\n"
     << markdown_table({"target", "value", "bound", "result"}, tt) << "\n"
     << met << " of " << targets.size() << " targets met.";
  if (!recon_fid_k.met()) {
    md << " The pose VQ-VAE's reconstruction misses its own target; its decoder limits every generated dance";
    const double body = res.recon_body_gt_root.fid_k, root = res.recon_gt_body_root.fid_k;
    if (std::isfinite(body) && std::isfinite(root) && body <= recon_fid_k.bound && root > recon_fid_k.bound)
      md << ". The root path carries the miss: the decoded body on the GT root path gives FID_k " << fmt(body, 1)
         << " (within the bound), the GT body on the decoded root path " << fmt(root, 1)
         << " (see where the decoded root path goes wrong, above).";
    else
      md << " (see the two diagnostic rows for whether the body or the root path carries the error).";
  }
  if (std::isfinite(genre.got) && !genre.met())
    md << " A low generated-genre accuracy means the GPT does not follow the music's genre.";
  const MotionStats &gm = res.gt_motion, &mm = res.model_motion;
  if (mm.body_std < 0.5 * gm.body_std)
    md << " The generated bodies move " << fmt(100.0 * mm.body_std / gm.body_std, 0)
       << " % as much as GT's (a GPT stuck on a few codes decodes to a nearly still pose).";
  if (mm.root_end_v > 2 * gm.root_end_v || mm.root_end_h > 2 * gm.root_end_h) {
    const MotionStats& rm = res.recon_motion;
    md << " The generated roots end " << fmt(mm.root_end_h, 2) << " m / " << fmt(mm.root_end_v, 2)
       << " m (horizontal / vertical) from where they start, GT's " << fmt(gm.root_end_h, 2) << " m / "
       << fmt(gm.root_end_v, 2) << " m";
    if (rm.root_end_h <= 1.5 * gm.root_end_h && rm.root_end_v <= 1.5 * gm.root_end_v)
      md << "; decoded from the GT's own codes they end " << fmt(rm.root_end_h, 2) << " m / " << fmt(rm.root_end_v, 2)
         << " m, so the drift comes from the code sequence the GPT chose, not from a biased root decoder";
    else
      md << ", and " << fmt(rm.root_end_h, 2) << " m / " << fmt(rm.root_end_v, 2)
         << " m decoded from the GT's own codes: the root decoder's velocity is biased and integrates to a drift";
    md << ".";
  }
  if (res.model_distinct4 < 0.9 * res.gt_distinct4)
    md << " Greedy decoding repeats itself: " << fmt(100.0 * res.model_distinct4, 0)
       << " % of the generated dances' code 4-grams are distinct, " << fmt(100.0 * res.gt_distinct4, 0)
       << " % of the GT's (a loop of a few codes is a step cycle danced over and over; a looped travel step carries "
          "the dancer away, and the loop's poses skew the geometric features).";
  if (res.model.div_k > 1.5 * res.gt.div_k)
    md << " Its Div_k (" << fmt(res.model.div_k) << ", GT's " << fmt(res.gt.div_k)
       << ") is spread from the drifting roots, not varied dancing.";
  if (mm.pair_diff < 0.5 * gm.pair_diff)
    md << " Different test songs get nearly the same dance (difference " << fmt(mm.pair_diff, 3) << " m vs GT's "
       << fmt(gm.pair_diff, 3) << " m).";
  if (sampled) {
    int sampled_met = 0;
    const std::vector<Target> st5 = generated_targets(res.sampled, res.sampled_genre_accuracy);
    for (const Target& t : st5) sampled_met += t.met();
    md << " Sampled at temperature " << fmt(cfg.sampled_temperature, 2) << " instead of greedy, the same GPT meets "
       << sampled_met << " of the " << st5.size() << " generated targets (FID_k " << fmt(res.sampled.fid_k) << ", FID_g "
       << fmt(res.sampled.fid_g) << ", Div_k " << fmt(res.sampled.div_k) << ", BAS "
       << (res.sampled.bas ? fmt(*res.sampled.bas, 4) : "-") << ", genre accuracy " << fmt(res.sampled_genre_accuracy, 3)
       << "); the targets above are those of Bailando's greedy decoding.";
  }
  md << "\n\n";
  const bool beats_fid = res.model.fid_k < res.random.fid_k;
  const bool beats_bas = res.model.bas && res.random.bas && *res.model.bas > *res.random.bas;
  md << "Against random pose codes: FID_k " << fmt(res.model.fid_k) << " vs " << fmt(res.random.fid_k) << ", BAS "
     << (res.model.bas ? fmt(*res.model.bas, 4) : "-") << " vs " << (res.random.bas ? fmt(*res.random.bas, 4) : "-")
     << " (" << (beats_fid && beats_bas ? "better on both" : "NOT better on both") << ")."
     << "\n\n## Figures (SYNTHETIC)\n\n"
     << "- Paper Fig. 3, MFCC mean per coefficient before / after the new norm (all songs, train-split stats): "
        "![](figures/fig3_mfcc_before.svg) ![](figures/fig3_mfcc_after.svg)\n"
     << "- Paper Fig. 5, code frequency of C1 / C2 per genre (test songs): ![](figures/fig5_codes_c1.svg) "
        "![](figures/fig5_codes_c2.svg)\n"
     << "- Training curves: ![](figures/curve_pose_vqvae.svg) ![](figures/curve_pose_vqvae_root.svg) "
        "![](figures/curve_m2c.svg) ![](figures/curve_smgpt.svg)\n\n"
     << "## Viewer\n\n`viewer.html` plays " << vi.clips.size()
     << " generated dances beside their ground truth with the music (open it in a browser; no network needed).\n\n"
     << "## Files\n\n`corpus/` (SYNTHETIC AIST++ layout), `cache/`, `runs/{pose_vqvae,pose_vqvae_root,m2c,smgpt}/`, "
        "`generated/<seq>.npy` (T, 24, 3), `eval/metrics.json`, `figures/*.svg`.\n";
  res.report_path = out + "/report.md";
  io::atomic_write_text(res.report_path, md.str());
  clock.end(false);
  log_info("[demo] done in ", format_duration(clock.elapsed()), ": ", res.report_path);
  return res;
}

}  // namespace m2c::pipeline
