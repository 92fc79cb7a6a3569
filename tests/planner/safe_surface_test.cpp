#include "vitreo/planner/safe_surface.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <tuple>

#include "planner_test_support.hpp"
#include "vitreo/core/geometry.hpp"

namespace vitreo::planner {
namespace {

using testing::AnalyticEye;
using testing::default_grid;
using testing::fitted_model;

// A model with a non-uniform, correlated covariance so that sigma and its derivatives vary.
RetinaModel correlated_model() {
  AnalyticEye eye;
  RetinaModel base = fitted_model(eye, 0.0);
  const SplineGrid& g = base.grid();
  const CovarianceBand layout(g);
  std::vector<double> band(static_cast<size_t>(g.size() * layout.width()), 0.0);
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      const int c = g.index(i, j);
      const double v = 0.02 + 0.015 * std::sin(0.7 * i) * std::cos(0.4 * j);
      band[static_cast<size_t>(c * layout.width())] = v;
      // Neighbour correlation (keeps the matrix diagonally dominant, so positive definite).
      for (int k = 1; k < layout.width(); ++k)
        band[static_cast<size_t>(c * layout.width() + k)] = 0.002;
    }
  }
  return RetinaModel(base.surface(), band, 1e-6);
}

TEST(LineDistanceBound, NeverExceedsTheDistanceToTheLineAndIsCloseNearby) {
  // Oracle: the distance from p to the line through the origin along d, |p|^2 - (p . d)^2.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  int near = 0;
  for (int trial = 0; trial < 200000; ++trial) {
    const Eigen::Vector3d p = (1.0 + 29.0 * std::abs(unit(rng))) *
                              Eigen::Vector3d(unit(rng), unit(rng), unit(rng)).normalized();
    const double phi = 0.5 * M_PI * unit(rng), psi = M_PI * unit(rng);
    const Eigen::Vector3d d = direction(phi, psi);
    const double exact = std::max(0.0, p.squaredNorm() - std::pow(p.dot(d), 2));
    const double bound = LineDistanceBound(p).squared_at_least_mm2(phi, psi);
    ASSERT_GE(bound, 0.0);
    ASSERT_LE(bound, exact * (1.0 + 1e-12) + 1e-12 * p.squaredNorm())
        << "p = " << p.transpose() << " phi " << phi << " psi " << psi;
    // Within 0.5 rad of p's direction (where the search's trials are) it gives away little.
    const double angle = std::acos(std::clamp(p.normalized().dot(d), -1.0, 1.0));
    if (angle < 0.5) {
      ++near;
      EXPECT_GE(bound, 0.9 * exact) << "angle " << angle;
    }
  }
  EXPECT_GT(near, 1000);
}

TEST(SafeSurface, BoundMatchesTheModelForEveryDegree) {
  // The bound is evaluated from per-cell polynomials; the model evaluates the basis directly.
  for (int degree = 1; degree <= 3; ++degree) {
    const SplineGrid g = default_grid(degree);
    Eigen::VectorXd points(g.size());
    for (int i = 0; i < g.size(); ++i) points[i] = 20.0 + 0.3 * std::sin(0.37 * i);
    const CovarianceBand layout(g);
    std::vector<double> band(static_cast<size_t>(g.size() * layout.width()), 0.0);
    for (int c = 0; c < g.size(); ++c) {
      // Diagonally dominant, so positive definite.
      band[static_cast<size_t>(c * layout.width())] = 0.2 + 0.05 * std::cos(0.11 * c);
      for (int k = 1; k < layout.width(); ++k)
        band[static_cast<size_t>(c * layout.width() + k)] = 0.001 * ((c + k) % 3);
    }
    const RetinaModel model(BsplineSurface(g, points), band, 1e-4);
    const SafeSurface dut(model, 3.719, 0.75);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> angle(-1.3, 1.3);
    for (int trial = 0; trial < 300; ++trial) {
      const double phi = angle(rng), psi = angle(rng);
      EXPECT_NEAR(dut.bound_sample(phi, psi).r, model.lower_bound(phi, psi, 3.719), 1e-10)
          << "degree " << degree << " at " << phi << ", " << psi;
    }
  }
}

TEST(SafeSurface, BoundDerivativesMatchFiniteDifferences) {
  const RetinaModel model = correlated_model();
  const SafeSurface dut(model, 3.719, 0.75);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> angle(-1.2, 1.2);
  for (int trial = 0; trial < 200; ++trial) {
    const double phi = angle(rng), psi = angle(rng);
    const BoundSample b = dut.bound_sample(phi, psi);
    // r_lb itself against the model's own mean and sigma.
    EXPECT_NEAR(b.r, model.lower_bound(phi, psi, 3.719), 1e-10);
    const double h = 1e-6;
    const BoundSample bp = dut.bound_sample(phi + h, psi), bm = dut.bound_sample(phi - h, psi);
    const BoundSample sp = dut.bound_sample(phi, psi + h), sm = dut.bound_sample(phi, psi - h);
    // Skip samples that straddle a knot line (the second derivatives jump there).
    const PatchLocation at = locate(model.grid(), phi, psi);
    if (at.t_phi < 1e-3 || at.t_phi > 1 - 1e-3 || at.t_psi < 1e-3 || at.t_psi > 1 - 1e-3) continue;
    EXPECT_NEAR(b.r_phi, (bp.r - bm.r) / (2 * h), 1e-5);
    EXPECT_NEAR(b.r_psi, (sp.r - sm.r) / (2 * h), 1e-5);
    EXPECT_NEAR(b.r_phi_phi, (bp.r_phi - bm.r_phi) / (2 * h), 1e-3);
    EXPECT_NEAR(b.r_phi_psi, (sp.r_phi - sm.r_phi) / (2 * h), 1e-3);
    EXPECT_NEAR(b.r_psi_psi, (sp.r_psi - sm.r_psi) / (2 * h), 1e-3);
  }
}

// Oracle: the distance to S by dense sampling of the whole domain (0.01 rad), then of shrinking
// windows around the three best coarse samples.
double dense_distance(const SafeSurface& s, const Eigen::Vector3d& p) {
  const SplineGrid& g = s.grid();
  auto dist = [&](double phi, double psi) {
    phi = std::clamp(phi, g.phi_min_rad, g.phi_max_rad());
    psi = std::clamp(psi, g.psi_min_rad, g.psi_max_rad());
    return (s.bound_radius_mm(phi, psi) * direction(phi, psi) - p).norm();
  };
  std::vector<std::tuple<double, double, double>> coarse;
  for (double phi = g.phi_min_rad; phi <= g.phi_max_rad(); phi += 0.01) {
    for (double psi = g.psi_min_rad; psi <= g.psi_max_rad(); psi += 0.01) {
      coarse.emplace_back(dist(phi, psi), phi, psi);
    }
  }
  std::partial_sort(coarse.begin(), coarse.begin() + 3, coarse.end());
  double best = 1e9;
  for (int c = 0; c < 3; ++c) {
    double bp = std::get<1>(coarse[static_cast<size_t>(c)]),
           bs = std::get<2>(coarse[static_cast<size_t>(c)]);
    double local = std::get<0>(coarse[static_cast<size_t>(c)]);
    double half = 0.02;
    for (int level = 0; level < 12; ++level) {
      const double cp = bp, cs = bs;
      for (int i = -10; i <= 10; ++i) {
        for (int j = -10; j <= 10; ++j) {
          const double d = dist(cp + half * i / 10, cs + half * j / 10);
          if (d < local) {
            local = d;
            bp = std::clamp(cp + half * i / 10, g.phi_min_rad, g.phi_max_rad());
            bs = std::clamp(cs + half * j / 10, g.psi_min_rad, g.psi_max_rad());
          }
        }
      }
      half *= 0.3;
    }
    best = std::min(best, local);
  }
  return best;
}

TEST(SafeSurface, ClosestPointMatchesDenseSampling) {
  const RetinaModel model = correlated_model();
  const SafeSurface dut(model, 3.719, 0.75);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> angle(-1.2, 1.2), gap(0.05, 2.5);
  int compared = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const double phi = angle(rng), psi = angle(rng);
    const double r = dut.bound_radius_mm(phi, psi);
    const Eigen::Vector3d p = (r - gap(rng)) * direction(phi, psi);
    const ClosestPoint c = dut.closest(p);
    if (c.on_fan) continue;
    ++compared;
    const double oracle = dense_distance(dut, p);
    EXPECT_NEAR(c.distance_mm, oracle, 1e-6) << "p = " << p.transpose();
    EXPECT_LE(c.distance_mm, oracle + 1e-9);
  }
  EXPECT_GE(compared, 20) << "too few points had their closest point on the spline itself";
}

TEST(SafeSurface, ACappedQueryIsExactWithinItsCapAndALowerBoundBeyond) {
  // Points on both sides of S, from near it to far beyond the cap: within the cap the capped
  // query is the distance; beyond it, at least the cap and never more than the distance (the
  // search is skipped where no seed lies within the cap and the seeds' cover).
  const RetinaModel model = correlated_model();
  const SafeSurface dut(model, 3.719, 0.75);
  constexpr double kCapMm = 1.5;
  std::mt19937 rng(19);  // test data only
  std::uniform_real_distribution<double> angle(-1.1, 1.1), gap(-5.0, 6.0);
  int within = 0, beyond = 0;
  for (int trial = 0; trial < 48; ++trial) {
    const double phi = angle(rng), psi = angle(rng);
    const double r = dut.bound_radius_mm(phi, psi);
    const Eigen::Vector3d p = (r - gap(rng)) * direction(phi, psi);
    const ClosestPoint c = dut.closest(p, kCapMm);
    if (c.on_fan) continue;
    const double oracle = dense_distance(dut, p);
    EXPECT_LE(c.distance_mm, oracle + 1e-9) << "p = " << p.transpose();
    if (oracle < kCapMm - 1e-6) {
      EXPECT_NEAR(c.distance_mm, oracle, 1e-6) << "p = " << p.transpose();
      ++within;
    } else {
      EXPECT_GE(c.distance_mm, kCapMm - 1e-9) << "p = " << p.transpose();
      ++beyond;
    }
  }
  EXPECT_GE(within, 5);
  EXPECT_GE(beyond, 20);
}

TEST(SafeSurface, SignedDistanceMatchesTheSphere) {
  AnalyticEye eye;
  const RetinaModel model = fitted_model(eye, 0.0);
  const SafeSurface dut(model, 3.719, 0.75);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> x(-10.0, 10.0), z(0.5, 21.0);
  int checked = 0;
  for (int trial = 0; trial < 4000 && checked < 300; ++trial) {
    const Eigen::Vector3d p(x(rng), x(rng), z(rng));
    const DirectionDepth dd = to_direction_depth(p);
    // Away from the domain edge the fan cannot be nearer than the sphere.
    if (std::abs(dd.phi) > 1.0 || std::abs(dd.psi) > 1.0) continue;
    const double truth = eye.distance_inside(p);
    if (truth < 0.05 || truth > 3.0) continue;
    // Only where the sphere's nearest point is inside the domain (elsewhere the fan closes S).
    const Eigen::Vector3d nearest = eye.centre + eye.semi_axes.x() * (p - eye.centre).normalized();
    const DirectionDepth nd = to_direction_depth(nearest);
    if (std::abs(nd.phi) > 1.25 || std::abs(nd.psi) > 1.25) continue;
    const ClosestPoint c = dut.closest(p);
    if (c.on_fan) continue;
    const double d = c.distance_mm;
    EXPECT_NEAR(d, truth, 2e-3) << p.transpose();
    ++checked;
  }
  EXPECT_GE(checked, 100);
}

TEST(SafeSurface, FanClosesTheDomainNearTheEntry) {
  AnalyticEye eye;
  const RetinaModel model = fitted_model(eye, 0.0);
  const SafeSurface dut(model, 3.719, 0.75);
  const SplineGrid& g = model.grid();
  // A point just inside the domain edge at phi_max, near the entry: the segment from the entry
  // point to the edge curve passes close to it.
  const double phi_edge = g.phi_max_rad();
  const Eigen::Vector3d p = 3.0 * direction(phi_edge - 0.05, 0.0);
  const ClosestPoint c = dut.closest(p);
  EXPECT_TRUE(c.on_fan);
  // Distance to the segment from 0 to C(phi_max, 0): |p| sin(angle) for the angle 0.05 rad.
  EXPECT_NEAR(c.distance_mm, 3.0 * std::sin(0.05), 1e-6);
  EXPECT_LT(dut.signed_distance_mm(p), 0.2);
  EXPECT_GT(dut.signed_distance_mm(p), 0.0);
}

}  // namespace
}  // namespace vitreo::planner
