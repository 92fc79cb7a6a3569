// Long runs of the fast filters against the plain dense Kalman filter:
//  - N = 1024 control points, 10^5 A-scans, q = 0: the oracle takes the scans in blocks of 128
//    (the Kalman filter with a vector measurement: the same equations 14-18, and the same
//    posterior as 128 sequential updates) so that it finishes in seconds;
//  - N = 64, 10^6 A-scans, q = 0 and q > 0, sequential oracle: no drift, symmetric positive
//    definite covariance.
// Agreement required: |delta r| <= 1e-9 mm, relative |delta sigma| <= 1e-6 and the published
// covariance band within 1e-9 mm^2 of the oracle's covariance.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "../mapper/filter_test_support.hpp"
#include "vitreo/mapper/covariance_filter.hpp"
#include "vitreo/mapper/information_filter.hpp"

namespace vitreo {
namespace {

// Sweeps at the tip's pace over the whole grid, wrapping around.
class Sweeps {
 public:
  Sweeps(const SplineGrid& g, double step, uint64_t seed) : g_(g), step_(step), rng_(seed) {
    phi_ = g.phi_min_rad + 1e-6;
    psi_ = g.psi_min_rad + 0.1 * g.spacing_psi_rad;
  }
  testing::Scan next(int64_t k) {
    phi_ += dir_ * step_;
    if (phi_ > g_.phi_max_rad() - 1e-6 || phi_ < g_.phi_min_rad + 1e-6) {
      dir_ = -dir_;
      phi_ = std::clamp(phi_, g_.phi_min_rad + 1e-6, g_.phi_max_rad() - 1e-6);
      psi_ += 0.23 * g_.spacing_psi_rad;
      if (psi_ > g_.psi_max_rad()) psi_ = g_.psi_min_rad + 0.05 * g_.spacing_psi_rad;
    }
    const double z = testing::globe_r(phi_, psi_) + 0.05 * std::sin(7.0 * phi_) + noise_(rng_);
    return {phi_, psi_, z, static_cast<double>(k) / 700.0};
  }

 private:
  SplineGrid g_;
  double step_, phi_, psi_, dir_ = 1.0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_{0.0, 0.0221};
};

// The Kalman filter with a block of m scans as one vector measurement (q = 0).
class BlockKalman {
 public:
  BlockKalman(const GaussianPrior& prior, double r) : x_(prior.mean_mm), r_(r) {
    p_ = prior.modes_mm * prior.modes_mm.transpose();
    p_.diagonal() += prior.diagonal_mm2;
  }
  void update(const std::vector<BasisRow>& rows, const std::vector<double>& z) {
    const int m = static_cast<int>(rows.size()), n = static_cast<int>(x_.size());
    Eigen::MatrixXd pht = Eigen::MatrixXd::Zero(n, m);  // P H^T
    Eigen::VectorXd e(m);
    for (int j = 0; j < m; ++j) {
      double hx = 0.0;
      for (int k = 0; k < rows[static_cast<size_t>(j)].count; ++k) {
        const int i = rows[static_cast<size_t>(j)].index[static_cast<size_t>(k)];
        const double w = rows[static_cast<size_t>(j)].weight[static_cast<size_t>(k)];
        pht.col(j) += w * p_.col(i);
        hx += w * x_[i];
      }
      e[j] = z[static_cast<size_t>(j)] - hx;
    }
    Eigen::MatrixXd s = Eigen::MatrixXd::Identity(m, m) * r_;  // S = H P H^T + R
    for (int j = 0; j < m; ++j) {
      for (int k = 0; k < rows[static_cast<size_t>(j)].count; ++k) {
        s.row(j) += rows[static_cast<size_t>(j)].weight[static_cast<size_t>(k)] *
                    pht.row(rows[static_cast<size_t>(j)].index[static_cast<size_t>(k)]);
      }
    }
    s = 0.5 * (s + s.transpose()).eval();
    const Eigen::LLT<Eigen::MatrixXd> llt(s);
    const Eigen::MatrixXd gain_t = llt.solve(pht.transpose());  // (P H^T S^-1)^T
    x_ += gain_t.transpose() * e;
    // P - P H^T S^-1 H P is symmetric: compute the lower half, mirror it.
    p_.triangularView<Eigen::Lower>() -= pht * gain_t;
    p_ = p_.selfadjointView<Eigen::Lower>();
  }
  const Eigen::VectorXd& mean() const { return x_; }
  Eigen::MatrixXd covariance() const { return p_; }
  double variance_at(const BasisRow& h) const {
    double v = 0.0;
    for (int a = 0; a < h.count; ++a) {
      for (int b = 0; b < h.count; ++b) {
        v += h.weight[static_cast<size_t>(a)] * h.weight[static_cast<size_t>(b)] *
             p_(h.index[static_cast<size_t>(a)], h.index[static_cast<size_t>(b)]);
      }
    }
    return v;
  }

 private:
  Eigen::VectorXd x_;
  Eigen::MatrixXd p_;
  double r_;
};

TEST(MapperOracleSoak, InformationFilterMatchesAfter1e5ScansAtN1024) {
  const SplineGrid g = testing::small_grid(2, 30, 30);  // 32 x 32 control points
  ASSERT_EQ(g.size(), 1024);
  const GaussianPrior prior = testing::test_prior(g, 2.0, 6, 4);
  FilterOptions options;
  InformationFilter fast(g, options, prior);
  BlockKalman oracle(prior, options.measurement_variance_mm2);
  Sweeps sweeps(g, 7e-4, 9);
  std::vector<BasisRow> rows;
  std::vector<double> z;
  for (int64_t k = 0; k < 100000; ++k) {
    const testing::Scan s = sweeps.next(k);
    const BasisRow h = basis_row(g, s.phi, s.psi);
    fast.update(h, s.z, s.t, 0.0);
    rows.push_back(h);
    z.push_back(s.z);
    if (rows.size() == 128) {
      oracle.update(rows, z);
      rows.clear();
      z.clear();
    }
  }
  if (!rows.empty()) oracle.update(rows, z);
  fast.flush(200.0);
  const testing::Agreement a = testing::compare(fast, oracle, 2000, 3);
  std::printf(
      "N = 1024 after 1e5 scans: |dr| %.3g mm, relative dsigma %.3g, |dband| %.3g mm^2, folds "
      "%lld\n",
      a.max_abs_mean_mm, a.max_rel_sigma, a.max_abs_band_mm2, static_cast<long long>(fast.folds()));
  EXPECT_LE(a.max_abs_mean_mm, 1e-9);
  EXPECT_LE(a.max_rel_sigma, 1e-6);
  EXPECT_LE(a.max_abs_band_mm2, 1e-9);
}

template <typename Filter>
void soak_1e6(double q) {
  const SplineGrid g = testing::small_grid(2, 6, 6);  // 8 x 8 control points
  const GaussianPrior prior = testing::test_prior(g, 2.0, 3, 6);
  FilterOptions options;
  options.process_noise_mm2_per_s = q;
  options.batch_capacity = 16;  // fold often: about 1100 folds in the run
  Filter fast(g, options, prior);
  testing::DenseKalman oracle(prior, options.measurement_variance_mm2, q);
  Sweeps sweeps(g, 7e-4, 13);
  testing::Agreement worst;
  int64_t accepted = 0;
  for (int64_t k = 0; k < 1000000; ++k) {
    const testing::Scan s = sweeps.next(k);
    const BasisRow h = basis_row(g, s.phi, s.psi);
    const ScanInnovation a = fast.update(h, s.z, s.t, 25.0);
    const ScanInnovation b = oracle.update(h, s.z, s.t, 25.0);
    ASSERT_EQ(a.accepted, b.accepted) << k;
    accepted += a.accepted ? 1 : 0;
    if (k % 200000 == 199999) {
      fast.flush(s.t);
      oracle.predict_to(s.t);
      const testing::Agreement now = testing::compare(fast, oracle, 500, static_cast<uint64_t>(k));
      worst.max_abs_mean_mm = std::max(worst.max_abs_mean_mm, now.max_abs_mean_mm);
      worst.max_rel_sigma = std::max(worst.max_rel_sigma, now.max_rel_sigma);
      worst.max_abs_band_mm2 = std::max(worst.max_abs_band_mm2, now.max_abs_band_mm2);
    }
  }
  std::printf(
      "N = 64, q = %g, 1e6 scans, %lld accepted, %lld folds: |dr| %.3g mm, relative "
      "dsigma %.3g, |dband| %.3g mm^2\n",
      q, static_cast<long long>(accepted), static_cast<long long>(fast.folds()),
      worst.max_abs_mean_mm, worst.max_rel_sigma, worst.max_abs_band_mm2);
  EXPECT_LE(worst.max_abs_mean_mm, 1e-9);
  EXPECT_LE(worst.max_rel_sigma, 1e-6);
  EXPECT_LE(worst.max_abs_band_mm2, 1e-9);
  // The premise: the filters agree on scans they took, not on a prior both kept. The scans are
  // the model's own surface plus its noise, which the gate (NIS 25) rejects with probability
  // 6e-7; and the run must fold often, since the folds are what could drift.
  EXPECT_GT(accepted, 999000);
  EXPECT_GT(fast.folds(), 1000);
}

TEST(MapperOracleSoak, NoDriftOver1e6ScansInformationForm) { soak_1e6<InformationFilter>(0.0); }

TEST(MapperOracleSoak, NoDriftOver1e6ScansCovarianceFormWithProcessNoise) {
  soak_1e6<DenseCovarianceFilter>(1e-6);
  // The covariance form's base stays symmetric positive definite.
  const SplineGrid g = testing::small_grid(2, 6, 6);
  FilterOptions options;
  options.process_noise_mm2_per_s = 1e-6;
  DenseCovarianceFilter f(g, options, testing::test_prior(g, 2.0, 3, 6));
  Sweeps sweeps(g, 7e-4, 13);
  for (int64_t k = 0; k < 200000; ++k) {
    const testing::Scan s = sweeps.next(k);
    f.update(basis_row(g, s.phi, s.psi), s.z, s.t, 25.0);
  }
  f.flush(400.0);
  const Eigen::MatrixXd p = f.covariance_lower().selfadjointView<Eigen::Lower>();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(p);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
}

}  // namespace
}  // namespace vitreo
