#pragma once
// What an A-scan that saw no retina says: the retina lies beyond the end of the OCT's range
// along that ray (a censored measurement), r > c for the free depth c = |OCT origin + range a|.
//
// With the spline value y = h x ~ N(mean, var) (the filter's prediction) and the true range
// r = y + v, v ~ N(0, noise_var) (representation variance plus sensor noise), the likelihood
// of "out of range" is Phi((y - c) / sqrt(noise_var)). The assumed-density update keeps the
// posterior Gaussian with the exact first two moments of prior x likelihood:
//     S = var + noise_var,  z = (mean - c) / sqrt(S),  lambda = phi(z) / Phi(z),
//     E[y]   = mean + var lambda / sqrt(S),
//     Var[y] = var - var^2 lambda (z + lambda) / S,
// and that update is what one Gaussian pseudo-measurement of y (the "site") does to the
// filter, so the filter applies it as an ordinary scan with the site's value and variance.
// docs/retina_model.md, section 9, says when the mapper applies it, and why it is off by
// default (measured: the bound it yields is not calibrated).

namespace vitreo {

struct CensoredSite {
  bool informative = false;   // false: the update would change nothing that matters
  double value_mm = 0.0;      // pseudo-measurement of y
  double variance_mm2 = 0.0;  // its variance
  double posterior_mean_mm = 0.0;
  double posterior_variance_mm2 = 0.0;
};

/// phi(z) / Phi(z) for the standard normal, accurate for every finite z (Mills' continued
/// fraction in the left tail, where phi / Phi cancels).
double inverse_mills_ratio(double z);

/// The site of "r > free_mm" for y ~ N(mean_mm, variance_mm2) and r = y + N(0, noise_variance).
/// Uninformative when the variance would shrink by less than min_variance_reduction (relative).
CensoredSite censored_site(double mean_mm, double variance_mm2, double free_mm,
                           double noise_variance_mm2, double min_variance_reduction = 1e-6);

}  // namespace vitreo
