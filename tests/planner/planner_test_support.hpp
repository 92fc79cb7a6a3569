#pragma once
// Test support for the planner: retina models fitted to analytic eyes, and the analytic truth.
//
// An analytic eye is a sphere (or spheroid) through the entry point. The model is the
// least-squares fit of the B-spline to r(phi, psi) on a dense grid (separable: one 1-D
// collocation matrix per axis), with a uniform control-point variance.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <functional>
#include <vector>

#include <gtest/gtest.h>

#include "vitreo/core/bspline.hpp"
#include "vitreo/core/config/procedure_config.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/planner/tip_path.hpp"

namespace vitreo::planner::testing {

/// Ray-cast distance from the entry point to an ellipsoid (x-c)^T A (x-c) = 1 that contains
/// the entry point on its surface or inside, along d.
struct AnalyticEye {
  Eigen::Vector3d centre{0.0, 0.0, 10.74};
  Eigen::Vector3d semi_axes{10.74, 10.74, 10.74};  // along x, y, z

  double radius_along(const Eigen::Vector3d& d) const {
    // |(t d - c) ./ a|^2 = 1  ->  A t^2 - 2 B t + C = 0, largest root.
    const Eigen::Vector3d da = d.cwiseQuotient(semi_axes);
    const Eigen::Vector3d ca = centre.cwiseQuotient(semi_axes);
    const double a = da.squaredNorm(), b = da.dot(ca), c = ca.squaredNorm() - 1.0;
    const double disc = std::max(0.0, b * b - a * c);
    return std::max(0.0, (b + std::sqrt(disc)) / a);
  }
  double r(double phi, double psi) const { return radius_along(direction(phi, psi)); }
  /// Signed distance of p to the ellipsoid surface, positive inside (exact for a sphere; for a
  /// spheroid a dense search over the surface).
  double distance_inside(const Eigen::Vector3d& p) const;
};

/// What every test of a path asserts on the truth: at each point, and every 0.05 mm between two,
/// the tip sphere keeps the margin from the analytic eye, the instrument's ray stays out of the
/// configured lens's cone (an analytic eye has no lens of its own) and the tip deeper than the
/// trocar's end. Fails naming the first point that does not (for a TipPath, its layer and kind).
::testing::AssertionResult keeps_truth(const std::vector<Eigen::Vector3d>& points,
                                       const AnalyticEye& eye, const ProcedureConfig& procedure);
::testing::AssertionResult keeps_truth(const TipPath& path, const AnalyticEye& eye,
                                       const ProcedureConfig& procedure);

/// The angle [rad] by which the path turns at its interior point i.
inline double turn_rad(const TipPath& path, size_t i) {
  const Eigen::Vector3d u = (path[i].p - path[i - 1].p).normalized();
  const Eigen::Vector3d v = (path[i + 1].p - path[i].p).normalized();
  return std::acos(std::clamp(u.dot(v), -1.0, 1.0));
}

/// The reachable grid of the default configuration: 1 mm knots on the nominal globe over the
/// joint limits +-1.35 rad.
inline SplineGrid default_grid(int degree = 2, double spacing_mm = 1.0) {
  return SplineGrid::covering(degree, -1.35, 1.35, -1.35, 1.35,
                              knot_spacing_rad(spacing_mm, 10.74));
}

/// Least-squares fit of the grid's control points to f on a dense grid of the domain.
Eigen::VectorXd fit_control_points(const SplineGrid& grid,
                                   const std::function<double(double, double)>& f,
                                   int samples_per_interval = 3);

/// A model of the eye with a diagonal control-point variance (band: variance on the diagonal
/// slot, zero elsewhere).
RetinaModel fitted_model(const AnalyticEye& eye, double variance_mm2,
                         const SplineGrid& grid = default_grid());

/// The oracle of coverage: the points of a regular grid for which `inside` holds, and how many
/// of them lie within `radius` of a vertex of the path (the vertices are 0.2 mm apart, so this
/// is conservative for the path itself).
struct GridCover {
  int inside = 0;
  int covered = 0;
  double fraction() const { return inside > 0 ? static_cast<double>(covered) / inside : 0.0; }
};

GridCover grid_cover(const TipPath& path, double radius, const Eigen::Vector3d& lo,
                     const Eigen::Vector3d& hi, double step,
                     const std::function<bool(const Eigen::Vector3d&)>& inside);

}  // namespace vitreo::planner::testing
