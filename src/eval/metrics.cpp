// Normalisation, FID and diversity of Bailando's metrics_new.py (see metrics.h).
#include "m2c/eval/metrics.h"

// GCC 12 reports a false -Wmaybe-uninitialized inside Eigen's AVX-512 reductions.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "float_mirror.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::eval {

Normalizer fit_normalizer(const FeatureMatrix& gt) {
  M2C_CHECK(gt.n >= 1, "normalizer: no GT features");
  const int D = gt.dim;
  Normalizer s;
  s.mean.assign(D, 0.0f);
  s.std.assign(D, 0.0f);
  // numpy: mean = float32 sequential sum over rows / n; var = Σ (x - mean)² / n, sqrt; all f32.
  for (int64_t i = 0; i < gt.n; ++i) {
    const float* r = gt.row(i);
    for (int c = 0; c < D; ++c) s.mean[c] += r[c];
  }
  const float n = static_cast<float>(gt.n);
  for (int c = 0; c < D; ++c) s.mean[c] /= n;
  std::vector<float> var(D, 0.0f);
  for (int64_t i = 0; i < gt.n; ++i) {
    const float* r = gt.row(i);
    for (int c = 0; c < D; ++c) {
      float x = r[c] - s.mean[c];
      var[c] += detail::rounded(x * x);
    }
  }
  for (int c = 0; c < D; ++c) s.std[c] = std::sqrt(var[c] / n);
  return s;
}

FeatureMatrix normalize(const FeatureMatrix& x, const Normalizer& norm) {
  M2C_CHECK(static_cast<int>(norm.mean.size()) == x.dim, "normalize: features of dim ", x.dim,
            " against statistics of dim ", norm.mean.size());
  FeatureMatrix y = x;
  const float eps = static_cast<float>(1e-10);
  for (int64_t i = 0; i < x.n; ++i) {
    for (int c = 0; c < x.dim; ++c) {
      y.data[i * x.dim + c] = (x.row(i)[c] - norm.mean[c]) / (norm.std[c] + eps);
    }
  }
  return y;
}

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

Mat to_matrix(const FeatureMatrix& x) {
  Mat m(x.n, x.dim);
  for (int64_t i = 0; i < x.n; ++i) {
    for (int c = 0; c < x.dim; ++c) m(i, c) = x.row(i)[c];
  }
  return m;
}

// Sum of √λ over the eigenvalues of a symmetric PSD matrix (negatives clamped to 0).
double trace_sqrt_psd(const Mat& m) {
  const Mat sym = 0.5 * (m + m.transpose());
  Eigen::SelfAdjointEigenSolver<Mat> es(sym, Eigen::EigenvaluesOnly);
  M2C_CHECK(es.info() == Eigen::Success, "FID: eigendecomposition failed");
  double t = 0;
  for (Eigen::Index i = 0; i < es.eigenvalues().size(); ++i)
    t += std::sqrt(std::max(0.0, es.eigenvalues()(i)));
  return t;
}

}  // namespace

double frechet_distance(const FeatureMatrix& a, const FeatureMatrix& b) {
  M2C_CHECK(a.dim == b.dim, "FID: feature dims differ (", a.dim, " vs ", b.dim, ")");
  M2C_CHECK(a.n >= 2 && b.n >= 2, "FID: needs at least 2 samples per set (got ", a.n, " and ", b.n,
            "): the sample covariance is undefined");
  const int D = a.dim;
  const Mat A = to_matrix(a), B = to_matrix(b);
  const Vec mu_a = A.colwise().mean().transpose(), mu_b = B.colwise().mean().transpose();
  // Fa, Fb: (D, n) centred samples / √(n−1), so Σ = F Fᵀ (np.cov, ddof 1).
  const Mat Fa = (A.rowwise() - mu_a.transpose()).transpose() / std::sqrt(double(a.n - 1));
  const Mat Fb = (B.rowwise() - mu_b.transpose()).transpose() / std::sqrt(double(b.n - 1));
  const double tr_a = Fa.squaredNorm(), tr_b = Fb.squaredNorm();
  double tr_sqrt = 0;
  if (a.n <= D && a.n <= b.n) {
    const Mat G = Fb.transpose() * Fa;            // (nb, na)
    tr_sqrt = trace_sqrt_psd(G.transpose() * G);  // Faᵀ Σb Fa, (na, na)
  } else if (b.n <= D) {
    const Mat G = Fa.transpose() * Fb;            // (na, nb)
    tr_sqrt = trace_sqrt_psd(G.transpose() * G);  // Fbᵀ Σa Fb, (nb, nb)
  } else {
    const Mat Sa = Fa * Fa.transpose(), Sb = Fb * Fb.transpose();
    Eigen::SelfAdjointEigenSolver<Mat> es(Sa);
    M2C_CHECK(es.info() == Eigen::Success, "FID: eigendecomposition failed");
    const Vec s = es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
    const Mat root = es.eigenvectors() * s.asDiagonal() * es.eigenvectors().transpose();
    tr_sqrt = trace_sqrt_psd(root * Sb * root);  // Σa^½ Σb Σa^½, (D, D)
  }
  const double fid = (mu_a - mu_b).squaredNorm() + tr_a + tr_b - 2.0 * tr_sqrt;
  M2C_CHECK(std::isfinite(fid), "FID is not finite (", fid, "): non-finite features?");
  return fid;
}

double mean_pairwise_distance(const FeatureMatrix& x) {
  M2C_CHECK(x.n >= 2, "diversity: needs at least 2 samples (got ", x.n, ")");
  const int64_t n = x.n;
  const int D = x.dim;
  // Row i's distances to rows j > i land at offset(i) in pair order, computed in parallel, each
  // rounded to float32 like numpy's norm of a float32 difference. The sum runs in (i, j) order
  // in double: Bailando accumulates in float32 in os.listdir order, which no port can know, and
  // a float32 sum in another order lands ~1e-6 away (double: ~3e-8 on the reference set).
  std::vector<int64_t> offset(n + 1, 0);
  for (int64_t i = 0; i < n; ++i) offset[i + 1] = offset[i] + (n - 1 - i);
  std::vector<float> dist(static_cast<size_t>(offset[n]));
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t i = 0; i < n; ++i) {
    const float* xi = x.row(i);
    for (int64_t j = i + 1; j < n; ++j) {
      const float* xj = x.row(j);
      double s = 0;
      for (int c = 0; c < D; ++c) {
        const double d = static_cast<double>(xi[c] - xj[c]);  // float32 difference
        s += d * d;
      }
      dist[offset[i] + (j - i - 1)] = static_cast<float>(std::sqrt(s));
    }
  }
  double total = 0.0;
  for (float d : dist) total += d;
  return static_cast<double>(total) / ((static_cast<double>(n) * n - n) / 2.0);
}

std::vector<double> row_norms(const FeatureMatrix& x) {
  std::vector<double> out(x.n);
  for (int64_t i = 0; i < x.n; ++i) {
    double s = 0;
    for (int c = 0; c < x.dim; ++c) s += double(x.row(i)[c]) * x.row(i)[c];
    out[i] = std::sqrt(s);
  }
  return out;
}

}  // namespace m2c::eval
