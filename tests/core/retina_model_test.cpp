// The retina model as subscribers see it: the banded covariance gives h P h^T exactly.
#include "vitreo/core/retina_model.hpp"

#include <gtest/gtest.h>

#include <random>

#include "vitreo/core/geometry.hpp"

namespace vitreo {
namespace {

SplineGrid grid(int degree) {
  SplineGrid g;
  g.degree = degree;
  g.phi_min_rad = -0.3;
  g.psi_min_rad = -0.2;
  g.spacing_phi_rad = 0.1;
  g.spacing_psi_rad = 0.08;
  g.intervals_phi = 5;
  g.intervals_psi = 4;
  return g;
}

// A random dense covariance and the message holding its band.
struct Fixture {
  SplineGrid g;
  Eigen::MatrixXd p;
  vitreo::retina_model_t msg{};
};

Fixture make(int degree, uint64_t seed) {
  Fixture f;
  f.g = grid(degree);
  const int n = f.g.size();
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  Eigen::MatrixXd a(n, n);
  for (int i = 0; i < n * n; ++i) a.data()[i] = normal(rng);
  f.p = a * a.transpose() / n + Eigen::MatrixXd::Identity(n, n) * 0.1;
  Eigen::VectorXd cp(n);
  for (int i = 0; i < n; ++i) cp[i] = 20.0 + normal(rng);
  const CovarianceBand layout(f.g);
  std::vector<double> band(static_cast<size_t>(n * layout.width()), 0.0);
  for (int i = 0; i < f.g.num_phi(); ++i) {
    for (int j = 0; j < f.g.num_psi(); ++j) {
      for (int k = 0; k < layout.width(); ++k) {
        const int ii = i + layout.offsets()[static_cast<size_t>(k)].first;
        const int jj = j + layout.offsets()[static_cast<size_t>(k)].second;
        if (ii < 0 || jj < 0 || ii >= f.g.num_phi() || jj >= f.g.num_psi()) continue;
        band[static_cast<size_t>(f.g.index(i, j) * layout.width() + k)] =
            f.p(f.g.index(i, j), f.g.index(ii, jj));
      }
    }
  }
  const RetinaModel model(BsplineSurface(f.g, cp), band, 0.003);
  model.fill_message(&f.msg);
  return f;
}

TEST(CovarianceBand, LayoutAndSlots) {
  for (int d = 1; d <= 3; ++d) {
    const CovarianceBand layout(grid(d));
    EXPECT_EQ(layout.width(), 2 * d * d + 2 * d + 1);
    EXPECT_EQ(layout.offsets().front(), std::make_pair(0, 0));
    // Either order finds the same slot; pairs further than d apart have none.
    EXPECT_EQ(layout.slot(2, 2, 3, 1), layout.slot(3, 1, 2, 2));
    EXPECT_EQ(layout.slot(0, 0, d + 1, 0), -1);
    EXPECT_EQ(layout.slot(0, 0, 0, d + 1), -1);
  }
}

TEST(RetinaModel, VarianceFromTheBandEqualsDenseHPHt) {
  for (int d = 1; d <= 3; ++d) {
    const Fixture f = make(d, 3 + d);
    std::string error;
    const auto model = RetinaModel::from_message(f.msg, &error);
    ASSERT_TRUE(model.has_value()) << error;
    std::mt19937_64 rng(9);
    std::uniform_real_distribution<double> phi(f.g.phi_min_rad, f.g.phi_max_rad());
    std::uniform_real_distribution<double> psi(f.g.psi_min_rad, f.g.psi_max_rad());
    for (int k = 0; k < 300; ++k) {
      const double a = phi(rng), b = psi(rng);
      const BasisRow h = basis_row(f.g, a, b);
      Eigen::VectorXd dense = Eigen::VectorXd::Zero(f.g.size());
      for (int j = 0; j < h.count; ++j)
        dense[h.index[static_cast<size_t>(j)]] = h.weight[static_cast<size_t>(j)];
      const double expected = dense.dot(f.p * dense) + 0.003;
      EXPECT_NEAR(model->variance(a, b), expected, 1e-12);
      const double k1 = sigma_multiplier(0.9999, BoundSide::kOneSided);
      EXPECT_NEAR(model->lower_bound(a, b, k1), model->mean(a, b) - k1 * std::sqrt(expected), 1e-9);
      EXPECT_NEAR(model->upper_bound(a, b, k1), model->mean(a, b) + k1 * std::sqrt(expected), 1e-9);
    }
  }
}

TEST(RetinaModel, FromMessageRejectsInconsistentSizesAndValues) {
  const Fixture f = make(2, 1);
  std::string error;
  auto bad = f.msg;
  bad.num_control_points -= 1;
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  EXPECT_NE(error.find("num_control_points"), std::string::npos);
  bad = f.msg;
  bad.band_width = 5;
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  bad = f.msg;
  bad.representation_variance_mm2 = -1.0;
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  bad = f.msg;
  bad.covariance_band_mm2[0] = -0.1;
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  bad = f.msg;
  bad.degree = 4;
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  // A covariance with a neighbour beyond sqrt(P_aa P_bb): no covariance at all (the variance
  // of a - b would be negative). The fixture's own, a true covariance, passes.
  EXPECT_TRUE(RetinaModel::from_message(f.msg, &error)) << error;
  bad = f.msg;
  const double p00 = f.p(0, 0), p01 = f.p(0, 1), p11 = f.p(1, 1);
  ASSERT_LT(std::abs(p01), std::sqrt(p00 * p11));
  const CovarianceBand layout(f.g);
  bad.covariance_band_mm2[static_cast<size_t>(layout.slot(0, 0, 0, 1))] =
      1.01 * std::sqrt(p00 * p11);
  EXPECT_FALSE(RetinaModel::from_message(bad, &error));
  EXPECT_NE(error.find("covariance_band_mm2"), std::string::npos) << error;
}

TEST(SigmaMultiplier, OneAndTwoSidedNinetyNinePointNineNine) {
  EXPECT_NEAR(sigma_multiplier(0.9999, BoundSide::kOneSided), 3.719, 1e-3);
  EXPECT_NEAR(sigma_multiplier(0.9999, BoundSide::kTwoSided), 3.891, 1e-3);
}

}  // namespace
}  // namespace vitreo
