// Normalisation, FID and diversity against Bailando's numbers (tests/data/reference/metrics/
// expected.json, from the reference's own feature files) and scipy goldens (tests/data/eval).
#include "m2c/eval/metrics.h"

#include <gtest/gtest.h>

#include <cmath>

#include "eval_test_util.h"
#include "m2c/base/error.h"

namespace m2c::eval {
namespace {

using m2c::testing::reference_file;
using m2c::testing::test_data_file;
using testing::expected;
using testing::load_f32;
using testing::stems;

// The reference feature files stacked in sorted (key) order.
FeatureMatrix reference_features(const std::string& key, const std::string& kind, int dim) {
  FeatureMatrix m{0, dim, {}};
  for (const auto& stem : stems(key)) {
    const auto f = load_f32(reference_file("metrics/features/" + stem + "." + kind + ".npy"));
    EXPECT_EQ(static_cast<int>(f.size()), dim);
    m.data.insert(m.data.end(), f.begin(), f.end());
    ++m.n;
  }
  return m;
}

double rel(double got, double want) { return std::abs(got - want) / std::abs(want); }

TEST(EvalMetrics, NormalizerMatchesReferenceStatistics) {
  for (const auto& [kind, dim] : {std::pair<std::string, int>{"kinetic", 72}, {"manual", 32}}) {
    const Normalizer n = fit_normalizer(reference_features("gt_frames", kind, dim));
    const auto& mean = expected()["gt_mean_" + kind];
    const auto& sd = expected()["gt_std_" + kind];
    for (int c = 0; c < dim; ++c) {
      // float32 statistics against float64 ones computed from the same float32 features.
      EXPECT_LE(rel(n.mean[c], mean[c].get<double>()), 2e-6) << kind << " mean " << c;
      EXPECT_LE(rel(n.std[c], sd[c].get<double>()), 2e-6) << kind << " std " << c;
    }
  }
}

TEST(EvalMetrics, FidAndDiversityMatchBailando) {
  for (const auto& [kind, dim, tag] :
       {std::tuple<std::string, int, std::string>{"kinetic", 72, "k"}, {"manual", 32, "g"}}) {
    const FeatureMatrix gt = reference_features("gt_frames", kind, dim);
    const FeatureMatrix pred = reference_features("pred_frames", kind, dim);
    const Normalizer n = fit_normalizer(gt);
    const FeatureMatrix gn = normalize(gt, n), pn = normalize(pred, n);
    const double fid = frechet_distance(pn, gn);
    const double div = mean_pairwise_distance(pn), gdiv = mean_pairwise_distance(gn);
    const double want_fid = expected()["fid_" + tag].get<double>();
    const double want_div = expected()["div_" + tag].get<double>();
    const double want_gdiv = expected()["gt_div_" + tag].get<double>();
    std::printf(
        "fid_%s %.12g (want %.12g, rel %.2g)  div_%s %.12g (rel %.2g)  gt_div_%s rel %.2g\n",
        tag.c_str(), fid, want_fid, rel(fid, want_fid), tag.c_str(), div, rel(div, want_div),
        tag.c_str(), rel(gdiv, want_gdiv));
    EXPECT_LE(rel(fid, want_fid), 1e-4) << "fid_" << tag;  // issue 4 tolerances
    EXPECT_LE(rel(div, want_div), 1e-5) << "div_" << tag;
    EXPECT_LE(rel(gdiv, want_gdiv), 1e-5) << "gt_div_" << tag;
  }
}

FeatureMatrix golden_matrix(const std::string& rel_path) {
  const io::NdArray a = io::read_npy(test_data_file(rel_path));
  return FeatureMatrix{a.shape[0], static_cast<int>(a.shape[1]), a.to_f32()};
}

TEST(EvalMetrics, FidMatchesScipyIncludingRankDeficientSets) {
  const auto j = nlohmann::json::parse(io::read_text_file(test_data_file("eval/golden.json")));
  int cases = 0;
  for (const auto& [name, c] : j["fid_cases"].items()) {
    const FeatureMatrix a = golden_matrix("eval/fid_" + name + "_a.npy");
    const FeatureMatrix b = golden_matrix("eval/fid_" + name + "_b.npy");
    ASSERT_EQ(a.n, c["n_a"].get<int64_t>());
    const double want = c["fid_real"].get<double>();
    const double got = frechet_distance(a, b);
    EXPECT_LE(rel(got, want), 1e-6) << name << ": got " << got << " want " << want;
    // tr sqrtm(Σa Σb) is symmetric in a and b.
    EXPECT_LE(rel(frechet_distance(b, a), want), 1e-6) << name;
    ++cases;
  }
  EXPECT_EQ(cases, 4);
}

TEST(EvalMetrics, FidProperties) {
  const FeatureMatrix a = golden_matrix("eval/fid_full_rank_a.npy");
  EXPECT_NEAR(frechet_distance(a, a), 0.0, 1e-9);
  FeatureMatrix shifted = a;
  for (int64_t i = 0; i < a.n; ++i) shifted.data[i * a.dim] += 2.0f;  // mean shift of 2 in dim 0
  EXPECT_NEAR(frechet_distance(a, shifted), 4.0, 1e-5);
  FeatureMatrix one{1, a.dim, std::vector<float>(a.row(0), a.row(0) + a.dim)};
  EXPECT_THROW(frechet_distance(one, a), Error);
  FeatureMatrix other{a.n, 4, std::vector<float>(a.n * 4, 0.0f)};
  EXPECT_THROW(frechet_distance(a, other), Error);
}

TEST(EvalMetrics, DiversityByHand) {
  // Points (0,0), (3,4), (6,8): distances 5, 10, 5 -> mean 20/3.
  const FeatureMatrix x{3, 2, {0, 0, 3, 4, 6, 8}};
  EXPECT_NEAR(mean_pairwise_distance(x), 20.0 / 3.0, 1e-6);
  EXPECT_THROW(mean_pairwise_distance(FeatureMatrix{1, 2, {1, 2}}), Error);
  const auto norms = row_norms(x);
  EXPECT_DOUBLE_EQ(norms[1], 5.0);
}

TEST(EvalMetrics, NormalizeUsesGtStatisticsOnly) {
  const FeatureMatrix gt{4, 1, {1, 2, 3, 4}};  // mean 2.5, population std √1.25
  const Normalizer n = fit_normalizer(gt);
  EXPECT_FLOAT_EQ(n.mean[0], 2.5f);
  EXPECT_FLOAT_EQ(n.std[0], std::sqrt(1.25f));
  const FeatureMatrix p = normalize(FeatureMatrix{1, 1, {5}}, n);
  EXPECT_NEAR(p.data[0], 2.5 / std::sqrt(1.25), 1e-6);
  // A constant GT dimension divides by 1e-10 (Bailando), finite, huge.
  const Normalizer c = fit_normalizer(FeatureMatrix{2, 1, {3, 3}});
  EXPECT_EQ(c.std[0], 0.0f);
  const FeatureMatrix q = normalize(FeatureMatrix{1, 1, {3.5f}}, c);
  EXPECT_TRUE(std::isfinite(q.data[0]));
  EXPECT_GT(q.data[0], 1e9f);
}

}  // namespace
}  // namespace m2c::eval
