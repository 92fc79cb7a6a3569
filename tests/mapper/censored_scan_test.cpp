// The censored scan's site against numerical integration of prior x likelihood.
#include "vitreo/mapper/censored_scan.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace vitreo {
namespace {

double normal_cdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

// Mean and variance of N(mean, var) x Phi((y - c) / sqrt(noise)) by the trapezoid rule over
// +-12 sigma on 200,001 points.
void integrated_moments(double mean, double var, double c, double noise, double* m, double* v) {
  const double sd = std::sqrt(var);
  const int n = 200001;
  const double lo = mean - 12.0 * sd, step = 24.0 * sd / (n - 1);
  double w0 = 0.0, w1 = 0.0, w2 = 0.0;
  for (int i = 0; i < n; ++i) {
    const double y = lo + i * step;
    const double u = (y - mean) / sd;
    const double w = std::exp(-0.5 * u * u) * normal_cdf((y - c) / std::sqrt(noise)) *
                     (i == 0 || i == n - 1 ? 0.5 : 1.0);
    w0 += w;
    w1 += w * y;
    w2 += w * y * y;
  }
  *m = w1 / w0;
  *v = w2 / w0 - *m * *m;
}

TEST(CensoredSite, MatchesTheIntegratedMomentsAndIsAnOrdinaryGaussianMeasurement) {
  // Free depth from far below the mean (little news) to far beyond it (strong news).
  for (const double var : {0.04, 1.0, 6.0}) {
    for (const double z : {-3.0, -1.0, -0.77, 0.0, 1.0, 2.5}) {
      const double noise = 0.0025;
      const double mean = 10.0, c = mean + z * std::sqrt(var + noise);
      const CensoredSite site = censored_site(mean, var, c, noise);
      ASSERT_TRUE(site.informative) << var << " " << z;
      double m = 0.0, v = 0.0;
      integrated_moments(mean, var, c, noise, &m, &v);
      EXPECT_NEAR(site.posterior_mean_mm, m, 1e-6 * std::sqrt(var)) << var << " " << z;
      EXPECT_NEAR(site.posterior_variance_mm2, v, 1e-6 * var) << var << " " << z;
      // The site, applied as a Kalman measurement, gives exactly those moments.
      const double gain = var / (var + site.variance_mm2);
      EXPECT_NEAR(mean + gain * (site.value_mm - mean), site.posterior_mean_mm, 1e-9);
      EXPECT_NEAR(var * (1.0 - gain), site.posterior_variance_mm2, 1e-12);
      // Free space beyond the mean can only push the retina outward and narrow its band.
      EXPECT_GT(site.posterior_mean_mm, mean);
      EXPECT_LT(site.posterior_variance_mm2, var);
    }
  }
}

TEST(CensoredSite, ALowerBoundNeverPassesTheFreeDepthInOneUpdate) {
  // The exact posterior's 99.99 % one-sided lower bound lies at or beyond the free depth; the
  // Gaussian's must not overshoot it (it would claim free space that was never seen).
  int informative = 0;
  for (double z = -3.5; z <= 8.0; z += 0.25) {  // from the prior's own bound (-3.719) on
    const double var = 1.0, mean = 0.0, c = z;
    const CensoredSite site = censored_site(mean, var, c, 1e-6);
    if (!site.informative) continue;
    ++informative;
    EXPECT_LT(site.posterior_mean_mm - 3.719 * std::sqrt(site.posterior_variance_mm2), c) << z;
  }
  EXPECT_GE(informative, 20) << "too few free depths were news for the test to mean anything";
}

TEST(CensoredSite, FarBehindTheBandIsNoNews) {
  EXPECT_FALSE(censored_site(10.0, 1.0, 10.0 - 8.0, 0.0025).informative);
  EXPECT_FALSE(censored_site(10.0, 0.0, 11.0, 0.0025).informative);  // no prior variance
}

TEST(CensoredSite, InverseMillsRatioIsAccurateInBothTails) {
  for (const double z : {-37.0, -20.0, -9.0, -6.01, -5.99, -3.0, 0.0, 3.0, 30.0}) {
    // phi(z) / Phi(z) in long double where it is representable, else its asymptote -z.
    const long double lz = z;
    const long double pdf = std::exp(-0.5L * lz * lz) / std::sqrt(2.0L * 3.14159265358979323846L);
    const long double cdf = 0.5L * std::erfc(-lz / std::sqrt(2.0L));
    const double expected = static_cast<double>(pdf / cdf);
    EXPECT_NEAR(inverse_mills_ratio(z), expected, 1e-12 * std::max(1.0, std::abs(expected))) << z;
  }
}

}  // namespace
}  // namespace vitreo
