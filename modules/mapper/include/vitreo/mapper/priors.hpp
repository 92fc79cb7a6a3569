#pragma once
// Priors of the retina filter and the representation variance (docs/retina_model.md derives
// every formula here).
//
// (a) The paper's diagonal prior. With P0 = p I the prior variance at (phi, psi) is p sum h^2,
//     and sum h^2 depends on where in a patch the point lies. The paper asks the band to hold a
//     10.74 mm globe with no data: seen from the entry point every point of a globe of radius R
//     lies at 0 <= r <= 2 R, so with the mean at R the band must reach +-R everywhere:
//         k2 sqrt(p min sum h^2) >= R   =>   p = (R / k2)^2 / min sum h^2.
//     min sum h^2 is 1/4 at the knots for degree 2 (so p = 30.5 mm^2); the paper's 21.3 is what
//     the patch centre (the maximum, 0.3525) needs.
// (b) The anatomical prior. Eyes are drawn from a population (ellipsoid semi-axes, where the
//     entry lies on the globe, the insertion axis' misalignment, the entry's offset from the
//     ellipsoid); each gives r(phi, psi) in the RCM frame, fitted by the spline; the fits' mean
//     is the prior mean and their principal components (inflated) the modes U; what the modes
//     leave out, plus local departures (fovea, disc, staphyloma, deviations: near and far
//     sigma), is the diagonal D. P0 = D + U U^T.

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>

#include "vitreo/core/bspline.hpp"
#include "vitreo/core/config/mapper_config.hpp"
#include "vitreo/mapper/retina_filter.hpp"

namespace vitreo {

class SupernodalCholesky;

/// Range of sum_ab h_ab^2 over the points of a patch (degree 1..3), found on a fine grid and
/// exact at the extremes (the knots and the patch centre).
struct BasisEnergy {
  double min = 0.0;
  double max = 0.0;
};
BasisEnergy basis_energy(int degree);

/// The paper's prior variance p for degree and radius, with k2 the two-sided sigma multiplier.
double paper_prior_variance_mm2(int degree, double radius_mm, double k_two_sided);
/// The paper's prior: mean radius_mm at every control point, P0 = p I.
GaussianPrior paper_prior(const SplineGrid& grid, double radius_mm, double k_two_sided);

/// Least-squares projection of functions r(phi, psi) onto the spline: (d + 1)^2 samples per
/// knot interval, the normal matrix factorised once. A non-finite sample is an error
/// (std::invalid_argument naming it).
class SplineProjector {
 public:
  explicit SplineProjector(const SplineGrid& grid);
  ~SplineProjector();
  const SplineGrid& grid() const { return grid_; }
  int num_samples() const { return static_cast<int>(phi_.size()); }
  double sample_phi(int k) const { return phi_[static_cast<size_t>(k)]; }
  double sample_psi(int k) const { return psi_[static_cast<size_t>(k)]; }
  /// Control points of the fit to values at the samples (values.size() == num_samples()).
  Eigen::VectorXd fit(const Eigen::VectorXd& values) const;
  Eigen::VectorXd fit(const std::function<double(double, double)>& r) const;

 private:
  SplineGrid grid_;
  std::vector<double> phi_, psi_;
  std::vector<BasisRow> rows_;
  std::unique_ptr<SupernodalCholesky> normal_;
};

/// One eye of the population in the RCM frame: an ellipsoid x^T A x = 1 about centre c.
struct PopulationEye {
  Eigen::Matrix3d shape = Eigen::Matrix3d::Identity();  // A (RCM frame)
  Eigen::Vector3d centre_mm = Eigen::Vector3d::Zero();
  /// Exit distance from the origin along the unit direction d (a smooth continuation where the
  /// ray grazes or misses).
  double range_mm(const Eigen::Vector3d& d) const;
};
/// The nominal eye of the population (every quantity at its mean, no misalignment).
PopulationEye nominal_population_eye(const AnatomicalPriorConfig& config);
/// Draws `count` eyes (deterministic for a seed).
std::vector<PopulationEye> sample_population(const AnatomicalPriorConfig& config, int count,
                                             uint64_t seed);

struct AnatomicalPriorReport {
  Eigen::VectorXd mode_sigma_mm;       // spread of each kept mode (its largest control point)
  double explained_fraction = 0.0;     // of the population variance, by the kept modes
  double max_residual_sigma_mm = 0.0;  // what the modes leave out (into the diagonal)
};
GaussianPrior anatomical_prior(const SplineGrid& grid, const AnatomicalPriorConfig& config,
                               uint64_t seed, AnatomicalPriorReport* report = nullptr);

/// The widening of a prior for a patient movement, centred on the given surface: mean = mean_mm
/// (the mapper passes the population prior's mean, not the current control points: its movement
/// reset restarts from that prior plus these modes and this diagonal), modes = a rigid shift of
/// the eye with sd shift_sigma_mm along each RCM axis (the range change of a shifted globe fitted
/// to mean_mm, 2 d . delta - (c . delta) / (d . c)), diagonal = local_sigma^2 / min sum h^2.
GaussianPrior shifted_surface_prior(const SplineGrid& grid, const Eigen::VectorXd& mean_mm,
                                    double shift_sigma_mm, double local_sigma_mm);

/// Worst least-squares approximation error of the configured anatomy at this spacing and degree
/// (flat local fit, features at several offsets from the knots), times the margin [mm].
double representation_error_mm(const RepresentationConfig& config, int degree, double spacing_mm);
/// The representation variance: (error / k2)^2 [mm^2].
double representation_variance_mm2(const RepresentationConfig& config, int degree,
                                   double spacing_mm, double k_two_sided);

}  // namespace vitreo
