// Priors and the representation variance against closed forms and sampled truths.
#include "vitreo/mapper/priors.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/retina_model.hpp"

namespace vitreo {
namespace {

const double kK2 = 3.8905918864131;  // two-sided 99.99 %

// The reachable domain of the default robot at a coarser spacing (fast tests).
SplineGrid domain(int degree, double spacing_mm) {
  return SplineGrid::covering(degree, -1.35, 1.35, -1.35, 1.35,
                              knot_spacing_rad(spacing_mm, 10.74));
}

std::vector<double> band_of(const SplineGrid& g, const GaussianPrior& p) {
  const CovarianceBand layout(g);
  std::vector<double> band(static_cast<size_t>(g.size() * layout.width()), 0.0);
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      for (int k = 0; k < layout.width(); ++k) {
        const int ii = i + layout.offsets()[static_cast<size_t>(k)].first;
        const int jj = j + layout.offsets()[static_cast<size_t>(k)].second;
        if (ii < 0 || jj < 0 || ii >= g.num_phi() || jj >= g.num_psi()) continue;
        band[static_cast<size_t>(g.index(i, j) * layout.width() + k)] =
            p.covariance(g.index(i, j), g.index(ii, jj));
      }
    }
  }
  return band;
}

TEST(BasisEnergy, MatchesClosedFormsAtKnotsAndPatchCentres) {
  // Degree 1: (1-t)^2 + t^2 in [1/2, 1]; degree 2: [1/2, 19/32] at t = 0, 1/2; degree 3:
  // [1060/2304, 1/2] at t = 1/2, 0. The surface's range is the square of the axis' range.
  EXPECT_NEAR(basis_energy(1).min, 0.25, 1e-12);
  EXPECT_NEAR(basis_energy(1).max, 1.0, 1e-12);
  EXPECT_NEAR(basis_energy(2).min, 0.25, 1e-12);
  EXPECT_NEAR(basis_energy(2).max, (19.0 / 32) * (19.0 / 32), 1e-12);
  EXPECT_NEAR(basis_energy(3).min, (1060.0 / 2304) * (1060.0 / 2304), 1e-12);
  EXPECT_NEAR(basis_energy(3).max, 0.25, 1e-12);
}

TEST(PaperPrior, DerivedVarianceCoversTheGlobeEverywhereAndExplainsThePapers21_3) {
  const double r = 10.74;
  // The paper's 21.3 is what the patch centre (the largest sum h^2) needs...
  const double at_centre = (r / kK2) * (r / kK2) / basis_energy(2).max;
  EXPECT_NEAR(at_centre, 21.3, 0.4);
  // ... but at the knots the band of 21.3 only reaches 9.0 mm.
  EXPECT_LT(kK2 * std::sqrt(21.3 * basis_energy(2).min), 9.0);
  for (int degree = 1; degree <= 3; ++degree) {
    const SplineGrid g = domain(degree, 3.0);
    const GaussianPrior p = paper_prior(g, r, kK2);
    EXPECT_NEAR(p.diagonal_mm2[0], (r / kK2) * (r / kK2) / basis_energy(degree).min, 1e-12);
    const RetinaModel model(BsplineSurface(g, p.mean_mm), band_of(g, p), 0.0);
    std::mt19937_64 rng(degree);
    std::uniform_real_distribution<double> phi(g.phi_min_rad, g.phi_max_rad());
    std::uniform_real_distribution<double> psi(g.psi_min_rad, g.psi_max_rad());
    double tightest = 1e9;
    for (int k = 0; k < 5000; ++k) {
      const double a = phi(rng), b = psi(rng);
      // Every point of a globe of radius r through the entry lies at 0 <= range <= 2 r.
      EXPECT_LE(model.lower_bound(a, b, kK2), 1e-9);
      EXPECT_GE(model.upper_bound(a, b, kK2), 2.0 * r - 1e-9);
      tightest = std::min(tightest, kK2 * model.sigma(a, b) - r);
    }
    EXPECT_LT(tightest, 0.2) << "the derived prior is not needlessly wide";
  }
}

TEST(SplineProjector, ReproducesPolynomialsOfItsDegree) {
  for (int degree = 1; degree <= 3; ++degree) {
    const SplineGrid g = domain(degree, 4.0);
    const SplineProjector fit(g);
    auto poly = [degree](double x, double y) {
      double v = 2.0 + x - 0.5 * y;
      if (degree >= 2) v += 0.7 * x * x - 0.2 * x * y;
      if (degree >= 3) v += 0.1 * y * y * y;
      return v;
    };
    const BsplineSurface s(g, fit.fit(poly));
    for (int k = 0; k <= 50; ++k) {
      const double x = g.phi_min_rad + k * (g.phi_max_rad() - g.phi_min_rad) / 50;
      const double y = g.psi_max_rad() - k * (g.psi_max_rad() - g.psi_min_rad) / 50;
      EXPECT_NEAR(s.value(x, y), poly(x, y), 1e-9) << degree;
    }
  }
}

// A non-finite sample cannot be fitted: skipping it on the right-hand side only, with its row
// still in the normal matrix, pulled the fit towards 0 there (all samples 10, some NaN: 0.49).
TEST(SplineProjector, RefusesNonFiniteSamplesNamingThem) {
  const SplineGrid g = SplineGrid::covering(2, -0.6, 0.6, -0.6, 0.6, 0.1);
  const SplineProjector fit(g);
  Eigen::VectorXd values = Eigen::VectorXd::Constant(fit.num_samples(), 10.0);
  const BsplineSurface flat(g, fit.fit(values));
  EXPECT_NEAR(flat.value(0.4, 0.4), 10.0, 1e-9);
  int bad = -1;
  for (int k = 0; k < fit.num_samples(); ++k) {
    if (fit.sample_phi(k) > 0.2 && fit.sample_psi(k) > 0.2) {
      values[k] = k % 2 ? std::nan("") : std::numeric_limits<double>::infinity();
      if (bad < 0) bad = k;
    }
  }
  ASSERT_GE(bad, 0);
  try {
    fit.fit(values);
    ADD_FAILURE() << "a non-finite sample was fitted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("sample " + std::to_string(bad)), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(fit.fit([](double phi, double) { return phi > 0.3 ? std::nan("") : 1.0; }),
               std::invalid_argument);
}

TEST(Population, NominalSphereSeenFromItsSurface) {
  AnatomicalPriorConfig c;
  c.horizontal_semi_axis_mm = {10.74, 0.0};
  c.vertical_semi_axis_mm = {10.74, 0.0};
  c.axial_semi_axis_mm = {10.74, 0.0};
  c.limbus_radius_mm = {5.9, 0.0};
  c.behind_limbus_mm = {4.0, 0.0};
  c.misalignment_sd_deg = 0.0;
  c.entry_offset_sd_mm = 0.0;
  for (const PopulationEye& eye : sample_population(c, 5, 3)) {
    for (int k = 0; k < 50; ++k) {
      const double phi = -1.3 + 0.05 * k, psi = 1.2 - 0.045 * k;
      const Eigen::Vector3d d = direction(phi, psi);
      EXPECT_NEAR(eye.range_mm(d), 2.0 * 10.74 * d.z(), 1e-9);  // r = 2 R cos(angle to centre)
    }
  }
  // The lens side is +x: the anterior pole of the nominal eye lies at x > 0.
  const PopulationEye nominal = nominal_population_eye(AnatomicalPriorConfig{});
  EXPECT_GT(nominal.centre_mm.z(), 10.0);
}

// The prior's population comes from the core generator, whose sequence is specified, not from
// std:: distributions, whose values differ between standard libraries: the same seed must give
// the same prior (and so the same bound) on every platform, to the last bits of std::log and
// the trigonometry. The values are this sample's
// (with std::normal_distribution on libstdc++ they were 21.881, 21.137 and 20.602 mm).
TEST(Population, TheSampleOfASeedIsTheSameOnEveryStandardLibrary) {
  const std::vector<PopulationEye> eyes = sample_population(AnatomicalPriorConfig{}, 3, 1);
  const Eigen::Vector3d d = direction(0.1, -0.2);
  EXPECT_NEAR(eyes[0].range_mm(d), 21.069156773360, 1e-9);
  EXPECT_NEAR(eyes[1].range_mm(d), 21.857927091988, 1e-9);
  EXPECT_NEAR(eyes[2].range_mm(d), 21.363426328744, 1e-9);
}

TEST(AnatomicalPrior, BandContainsFreshEyesOfThePopulation) {
  const SplineGrid g = domain(2, 2.0);
  const AnatomicalPriorConfig c;
  AnatomicalPriorReport report;
  const GaussianPrior p = anatomical_prior(g, c, 11, &report);
  EXPECT_EQ(p.num_modes(), c.modes);
  EXPECT_GT(report.explained_fraction, 0.95);
  const RetinaModel model(BsplineSurface(g, p.mean_mm), band_of(g, p), 0.0);
  // Eyes the prior never saw (another seed).
  int points = 0, outside = 0;
  for (const PopulationEye& eye : sample_population(c, 40, 12345)) {
    for (int a = 0; a <= 30; ++a) {
      for (int b = 0; b <= 30; ++b) {
        const double phi = g.phi_min_rad + (g.phi_max_rad() - g.phi_min_rad) * a / 30;
        const double psi = g.psi_min_rad + (g.psi_max_rad() - g.psi_min_rad) * b / 30;
        const double truth = eye.range_mm(direction(phi, psi));
        if (!(truth > 0.0)) continue;
        ++points;
        if (std::abs(truth - model.mean(phi, psi)) > kK2 * model.sigma(phi, psi)) ++outside;
      }
    }
  }
  EXPECT_GT(points, 30000);
  EXPECT_LE(outside, points / 10000);
}

TEST(ShiftedSurfacePrior, ModesAreTheRangeChangeOfAShiftedGlobe) {
  const SplineGrid g = domain(2, 2.0);
  const SplineProjector fit(g);
  const Eigen::VectorXd globe =
      fit.fit([](double phi, double psi) { return 21.48 * direction(phi, psi).z(); });
  const GaussianPrior p = shifted_surface_prior(g, globe, 0.5, 0.1);
  EXPECT_EQ(p.num_modes(), 3);
  // Shift along +z by 0.5 mm: the sphere of centre (0, 0, R + 0.5) no longer passes through the
  // entry; along the axis the range grows by 2 dz - dz = 0.5.
  const BsplineSurface mode_z(g, p.modes_mm.col(2));
  EXPECT_NEAR(mode_z.value(0.0, 0.0), 0.5, 0.01);
  // Sideways (+x by 0.5): the range along d changes by 2 d . delta = sin(phi).
  const BsplineSurface mode_x(g, p.modes_mm.col(0));
  EXPECT_NEAR(mode_x.value(0.3, 0.0), std::sin(0.3), 0.01);
  EXPECT_NEAR(p.diagonal_mm2[0] * basis_energy(2).min, 0.01, 1e-12);
}

TEST(Representation, ErrorShrinksWithSpacingAndCoversTheWorstFeature) {
  RepresentationConfig fovea_only;
  fovea_only.cup_depth_mm = fovea_only.disc_rim_height_mm = fovea_only.deviation_amplitude_mm = 0.0;
  fovea_only.margin = 1.0;
  const double e05 = representation_error_mm(fovea_only, 2, 0.5);
  const double e1 = representation_error_mm(fovea_only, 2, 1.0);
  const double e3 = representation_error_mm(fovea_only, 2, 3.0);
  EXPECT_LT(e05, e1);
  EXPECT_LT(e1, e3);
  EXPECT_LT(e05, 0.02);
  EXPECT_LE(e3, 0.25 + 1e-9);  // never more than the pit itself
  // The optic cup (0.4 mm deep, 0.35 mm radius) is below any spacing here: nearly all of it.
  RepresentationConfig full;
  const double all = representation_error_mm(full, 2, 1.0);
  EXPECT_GT(all, full.margin * 0.25);
  EXPECT_NEAR(representation_variance_mm2(full, 2, 1.0, kK2), (all / kK2) * (all / kK2), 1e-15);
}

}  // namespace
}  // namespace vitreo
