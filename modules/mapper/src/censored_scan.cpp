#include "vitreo/mapper/censored_scan.hpp"

#include <cmath>

namespace vitreo {

namespace {

// lambda = phi(z) / Phi(z) and z + lambda, without cancellation in the left tail. There, with
// x = -z, lambda = x + 1 / t and t = x + 2 / (x + 3 / (x + ...)) (the continued fraction of
// Mills' ratio), so z + lambda = 1 / t exactly.
void mills(double z, double* lambda, double* z_plus_lambda) {
  if (z > -6.0) {
    const double pdf = std::exp(-0.5 * z * z) / std::sqrt(2.0 * M_PI);
    const double cdf = 0.5 * std::erfc(-z / std::sqrt(2.0));
    *lambda = pdf / cdf;
    *z_plus_lambda = z + *lambda;
    return;
  }
  const double x = -z;
  double t = x;
  for (int k = 80; k >= 2; --k) t = x + k / t;
  *lambda = x + 1.0 / t;
  *z_plus_lambda = 1.0 / t;
}

}  // namespace

double inverse_mills_ratio(double z) {
  double lambda = 0.0, unused = 0.0;
  mills(z, &lambda, &unused);
  return lambda;
}

CensoredSite censored_site(double mean_mm, double variance_mm2, double free_mm,
                           double noise_variance_mm2, double min_variance_reduction) {
  CensoredSite site;
  const double s = variance_mm2 + noise_variance_mm2;
  if (!(variance_mm2 > 0.0) || !(s > 0.0)) return site;
  const double sqrt_s = std::sqrt(s);
  const double z = (mean_mm - free_mm) / sqrt_s;
  double lambda = 0.0, z_plus_lambda = 0.0;
  mills(z, &lambda, &z_plus_lambda);
  // Relative variance reduction var lambda (z + lambda) / S, in (0, 1).
  const double reduction = variance_mm2 * lambda * z_plus_lambda / s;
  if (!(reduction > min_variance_reduction) || !(reduction < 1.0)) return site;
  site.posterior_mean_mm = mean_mm + variance_mm2 * lambda / sqrt_s;
  site.posterior_variance_mm2 = variance_mm2 * (1.0 - reduction);
  // A Gaussian measurement (value, v) of y gives variance var v / (var + v) and mean
  // mean + var / (var + v) (value - mean): solve both for the site.
  site.variance_mm2 = variance_mm2 * (1.0 - reduction) / reduction;
  site.value_mm = mean_mm + (site.posterior_mean_mm - mean_mm) *
                                (variance_mm2 + site.variance_mm2) / variance_mm2;
  site.informative = std::isfinite(site.value_mm) && std::isfinite(site.variance_mm2);
  return site;
}

}  // namespace vitreo
