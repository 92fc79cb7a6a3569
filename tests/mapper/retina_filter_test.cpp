// Both fast filters against the plain dense Kalman filter: every scan's innovation and its
// variance (hence every gate decision), and after each flush the mean and the covariance band.
#include <gtest/gtest.h>

#include <memory>

#include "filter_test_support.hpp"
#include "vitreo/mapper/covariance_filter.hpp"
#include "vitreo/mapper/information_filter.hpp"

namespace vitreo {
namespace {

using testing::compare;
using testing::DenseKalman;
using testing::Scan;

enum class Kind { kInformation, kCovariance };

std::unique_ptr<RetinaFilter> make_filter(Kind kind, const SplineGrid& g, const FilterOptions& o,
                                          const GaussianPrior& prior) {
  if (kind == Kind::kInformation) return std::make_unique<InformationFilter>(g, o, prior);
  return std::make_unique<DenseCovarianceFilter>(g, o, prior);
}

struct Case {
  Kind kind;
  int degree;
  int modes;
  double q;      // process noise [mm^2/s]
  int capacity;  // batch capacity
  bool random;   // random scan positions instead of sweeps
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << (c.kind == Kind::kInformation ? "information" : "covariance") << " degree " << c.degree
      << " modes " << c.modes << " q " << c.q << " capacity " << c.capacity
      << (c.random ? " random" : " sweeps");
}

class FilterMatchesOracle : public ::testing::TestWithParam<Case> {};

TEST_P(FilterMatchesOracle, ScanByScanAndAfterEachFlush) {
  const Case c = GetParam();
  const SplineGrid g = testing::small_grid(c.degree, 9, 8);
  const GaussianPrior prior = testing::test_prior(g, 2.0, c.modes, 3);
  FilterOptions options;
  options.process_noise_mm2_per_s = c.q;
  options.batch_capacity = c.capacity;
  auto filter = make_filter(c.kind, g, options, prior);
  DenseKalman oracle(prior, options.measurement_variance_mm2, c.q);
  const std::vector<Scan> scans =
      c.random ? testing::random_scans(g, 3000, 17) : testing::sweep_scans(g, 6000, 2e-3, 0.01, 17);
  const double gate = 25.0;
  int gated = 0;
  for (size_t k = 0; k < scans.size(); ++k) {
    const Scan& s = scans[k];
    const BasisRow h = basis_row(g, s.phi, s.psi);
    const ScanInnovation fast = filter->update(h, s.z, s.t, gate);
    const ScanInnovation slow = oracle.update(h, s.z, s.t, gate);
    ASSERT_EQ(fast.accepted, slow.accepted)
        << "scan " << k << " nis " << fast.nis << " vs " << slow.nis;
    ASSERT_NEAR(fast.innovation_mm, slow.innovation_mm, 1e-9) << "scan " << k;
    ASSERT_NEAR(fast.variance_mm2, slow.variance_mm2, 1e-9 * slow.variance_mm2) << "scan " << k;
    gated += !fast.accepted;
    if (k % 997 == 996) {
      filter->flush(s.t);
      oracle.predict_to(s.t);
      const testing::Agreement a = compare(*filter, oracle, 200, k);
      EXPECT_LT(a.max_abs_mean_mm, 1e-9) << "after scan " << k;
      EXPECT_LT(a.max_rel_sigma, 1e-7) << "after scan " << k;
      EXPECT_LT(a.max_abs_band_mm2, 1e-9) << "after scan " << k;
    }
  }
  if (!c.random) {
    EXPECT_GT(gated, 20);  // the spurious readings were caught
  }
  filter->flush(scans.back().t + 0.5);
  oracle.predict_to(scans.back().t + 0.5);
  const testing::Agreement a = compare(*filter, oracle, 500, 99);
  EXPECT_LT(a.max_abs_mean_mm, 1e-9);
  EXPECT_LT(a.max_rel_sigma, 1e-7);
  EXPECT_GT(filter->folds(), 3);
}

// predict() may have to fold (its points overflow the batch, or admit refuses one) but must not
// move the filter's time: the scans that follow, at times before the prediction's, are filtered
// exactly as if the predictions had never been asked for.
TEST_P(FilterMatchesOracle, PredictMatchesWithoutChangingTheState) {
  const Case c = GetParam();
  const SplineGrid g = testing::small_grid(c.degree, 7, 6);
  const GaussianPrior prior = testing::test_prior(g, 1.0, c.modes, 5);
  FilterOptions options;
  options.process_noise_mm2_per_s = c.q;
  options.batch_capacity = c.capacity;
  auto filter = make_filter(c.kind, g, options, prior);
  DenseKalman oracle(prior, options.measurement_variance_mm2, c.q);
  const std::vector<Scan> scans = testing::sweep_scans(g, 1000, 3e-3, 0.0, 4);
  const size_t before_predicts = 500;
  for (size_t k = 0; k < before_predicts; ++k) {
    const Scan& s = scans[k];
    const BasisRow h = basis_row(g, s.phi, s.psi);
    filter->update(h, s.z, s.t, 0.0);
    oracle.update(h, s.z, s.t, 0.0);
  }
  // 0.25 s ahead of the last scan, across the whole grid (more points than a small batch holds).
  const double t = scans[before_predicts - 1].t + 0.25;
  DenseKalman ahead = oracle;
  ahead.predict_to(t);
  for (int k = 0; k < 40; ++k) {
    const BasisRow h = basis_row(g, g.phi_min_rad + 0.02 * k, g.psi_max_rad() - 0.015 * k);
    double mean = 0.0, var = 0.0;
    filter->predict(h, t, &mean, &var);
    EXPECT_NEAR(mean, ahead.mean_at(h), 1e-9);
    EXPECT_NEAR(var, ahead.variance_at(h), 1e-9 * ahead.variance_at(h));
  }
  // The scans go on from where they were (the first 175 before the prediction's time).
  for (size_t k = before_predicts; k < scans.size(); ++k) {
    const Scan& s = scans[k];
    const BasisRow h = basis_row(g, s.phi, s.psi);
    const ScanInnovation fast = filter->update(h, s.z, s.t, 0.0);
    const ScanInnovation slow = oracle.update(h, s.z, s.t, 0.0);
    ASSERT_NEAR(fast.innovation_mm, slow.innovation_mm, 1e-9) << "scan " << k;
    ASSERT_NEAR(fast.variance_mm2, slow.variance_mm2, 1e-9 * slow.variance_mm2) << "scan " << k;
  }
  filter->flush(scans.back().t);
  oracle.predict_to(scans.back().t);
  const testing::Agreement a = compare(*filter, oracle, 200, 5);
  EXPECT_LT(a.max_abs_mean_mm, 1e-9);
  EXPECT_LT(a.max_rel_sigma, 1e-7);
  EXPECT_LT(a.max_abs_band_mm2, 1e-9);
}

INSTANTIATE_TEST_SUITE_P(Forms, FilterMatchesOracle,
                         ::testing::Values(Case{Kind::kInformation, 1, 0, 0.0, 64, false},
                                           Case{Kind::kInformation, 2, 0, 0.0, 64, false},
                                           Case{Kind::kInformation, 3, 0, 0.0, 64, false},
                                           Case{Kind::kInformation, 2, 4, 0.0, 64, false},
                                           Case{Kind::kInformation, 2, 4, 0.0, 9, false},
                                           Case{Kind::kInformation, 3, 2, 0.0, 40, true},
                                           Case{Kind::kCovariance, 2, 0, 0.0, 64, false},
                                           Case{Kind::kCovariance, 2, 3, 1e-4, 64, false},
                                           Case{Kind::kCovariance, 3, 0, 1e-3, 16, false},
                                           Case{Kind::kCovariance, 1, 2, 1e-3, 32, true}));

// Strong global modes over a small local variance: once a batch has pinned the modes, points
// entering it have lost most of their variance, admit refuses them and the batch is folded
// first. The refused points' forward solves must not linger in their slots: the next batch
// reuses those slots, and a stale solve there corrupted P_b(T, T) and Y (on the eye presets the
// mean became NaN).
TEST(InformationFilter, MatchesTheOracleAfterABatchRefusesAPoint) {
  const SplineGrid g = testing::small_grid(2, 12, 10);
  const GaussianPrior prior = testing::test_prior(g, 0.002, 3, 7);
  const FilterOptions options;
  InformationFilter filter(g, options, prior);
  DenseKalman oracle(prior, options.measurement_variance_mm2, 0.0);
  const std::vector<Scan> scans = testing::sweep_scans(g, 4000, 2e-3, 0.0, 5);
  int refusals = 0;
  for (size_t k = 0; k < scans.size(); ++k) {
    const Scan& s = scans[k];
    const BasisRow h = basis_row(g, s.phi, s.psi);
    const int before = filter.batch_size();
    const int64_t folds_before = filter.folds();
    const ScanInnovation fast = filter.update(h, s.z, s.t, 0.0);
    const ScanInnovation slow = oracle.update(h, s.z, s.t, 0.0);
    // A fold although the scan's points would have fitted: admit refused one.
    if (filter.folds() > folds_before && before + h.count <= options.batch_capacity) ++refusals;
    ASSERT_NEAR(fast.innovation_mm, slow.innovation_mm, 1e-9) << "scan " << k;
    ASSERT_NEAR(fast.variance_mm2, slow.variance_mm2, 1e-9 * slow.variance_mm2) << "scan " << k;
  }
  EXPECT_GE(refusals, 1);
  filter.flush(scans.back().t);
  const testing::Agreement a = compare(filter, oracle, 200, 3);
  EXPECT_LT(a.max_abs_mean_mm, 1e-9);
  EXPECT_LT(a.max_rel_sigma, 1e-7);
  EXPECT_LT(a.max_abs_band_mm2, 1e-9);
}

TEST(InformationFilter, RejectsProcessNoise) {
  const SplineGrid g = testing::small_grid(2, 4, 4);
  FilterOptions options;
  options.process_noise_mm2_per_s = 1e-4;
  EXPECT_THROW(InformationFilter(g, options, testing::test_prior(g, 1.0, 0, 1)),
               std::invalid_argument);
}

TEST(InformationFilter, ResetReturnsToThePrior) {
  const SplineGrid g = testing::small_grid(2, 6, 6);
  const GaussianPrior prior = testing::test_prior(g, 1.5, 3, 2);
  InformationFilter filter(g, FilterOptions{}, prior);
  const std::vector<double> band0 = filter.covariance_band();
  for (const Scan& s : testing::sweep_scans(g, 800, 3e-3, 0.0, 1)) {
    filter.update(basis_row(g, s.phi, s.psi), s.z, s.t, 0.0);
  }
  filter.flush(2.0);
  EXPECT_GT((filter.control_points() - prior.mean_mm).cwiseAbs().maxCoeff(), 0.05);
  filter.reset(prior, 2.0);
  EXPECT_LT((filter.control_points() - prior.mean_mm).cwiseAbs().maxCoeff(), 1e-12);
  for (size_t k = 0; k < band0.size(); ++k)
    EXPECT_NEAR(filter.covariance_band()[k], band0[k], 1e-12);
}

}  // namespace
}  // namespace vitreo
