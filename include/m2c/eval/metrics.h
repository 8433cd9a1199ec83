// Set-level metrics of Bailando's `metrics_new.py` (REFERENCE.md §4.5): normalisation by the GT
// mean and population std (float32, as numpy does it on float32 features), FID with ddof-1
// covariances and tr sqrtm(Σ1 Σ2) from a symmetric eigendecomposition (never a general complex
// sqrtm), and diversity as the mean pairwise Euclidean distance.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace m2c::eval {

// n rows of dim features, row-major.
struct FeatureMatrix {
  int64_t n = 0;
  int dim = 0;
  std::vector<float> data;  // (n, dim)
  const float* row(int64_t i) const { return data.data() + i * dim; }
};

struct Normalizer {
  std::vector<float> mean, std;  // (dim): GT mean and population std, float32 arithmetic
};

// Statistics over the rows of `gt` (numpy's axis-0 float32 reductions: a sequential float32 sum
// in row order). Requires gt.n >= 1.
Normalizer fit_normalizer(const FeatureMatrix& gt);
// (x - mean) / (std + 1e-10), in float32.
FeatureMatrix normalize(const FeatureMatrix& x, const Normalizer& norm);

// Fréchet distance between the Gaussians fitted to a and b (rows = samples): ‖μa − μb‖² +
// tr Σa + tr Σb − 2 tr sqrtm(Σa Σb), Σ = sample covariance (ddof 1), in double. The trace of the
// square root is Σ √λ of a symmetric PSD matrix with the same non-zero eigenvalues as Σa Σb:
// Fa^T Σb Fa with Σa = Fa Fa^T (Fa = centred rows / √(n−1)) when a has at most dim samples, the
// same with a and b swapped when b has, else Σa^½ Σb Σa^½; negative eigenvalues clamp to 0.
// Requires a.n >= 2, b.n >= 2, equal dims.
double frechet_distance(const FeatureMatrix& a, const FeatureMatrix& b);

// Σ_{i<j} ‖x_i − x_j‖ / (n(n−1)/2) (Bailando's `calculate_avg_distance`): each distance of the
// float32 rows is rounded to float32 as numpy's is; the sum is accumulated in double (Bailando's
// float32 sum depends on its file order). Requires n >= 2.
double mean_pairwise_distance(const FeatureMatrix& x);

// ‖x_i‖ per row (double): with normalised features, the distance to the GT mean.
std::vector<double> row_norms(const FeatureMatrix& x);

}  // namespace m2c::eval
