// The heavy parts of the planner's test support, compiled once for every test that uses them.

#include "planner_test_support.hpp"

#include "vitreo/core/lens_cone.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>
#include <tuple>
#include <vector>

namespace vitreo::planner::testing {

namespace {

// The index of the first point of `points` at or after which (up to the next point) a rule is
// broken, and why; -1 if none is.
std::pair<long, std::string> first_broken(const std::vector<Eigen::Vector3d>& points,
                                          const AnalyticEye& eye,
                                          const ProcedureConfig& procedure) {
  constexpr double kStepMm = 0.05;  // between two points, for the rules' sake
  const LensCone cone(procedure.lens, procedure.instrument_radius_mm);
  auto problem = [&](const Eigen::Vector3d& p) -> std::string {
    std::ostringstream why;
    const double tip_mm = eye.distance_inside(p) - procedure.instrument_radius_mm;
    if (!(tip_mm >= procedure.safety_margin_mm)) {
      why << "the tip sphere is " << tip_mm << " mm from the true retina";
    } else if (cone.blocks(p)) {
      why << "the instrument's ray meets the lens";
    } else if (!(p.norm() >= procedure.trocar_end_depth_mm)) {
      why << "the tip is " << p.norm() << " mm deep, in the trocar";
    }
    return why.str();
  };
  for (size_t i = 0; i < points.size(); ++i) {
    if (std::string why = problem(points[i]); !why.empty()) return {static_cast<long>(i), why};
    if (i + 1 == points.size()) break;
    const Eigen::Vector3d step = points[i + 1] - points[i];
    const int pieces = std::max(1, static_cast<int>(std::ceil(step.norm() / kStepMm)));
    for (int k = 1; k < pieces; ++k) {
      if (std::string why = problem(points[i] + (static_cast<double>(k) / pieces) * step);
          !why.empty()) {
        return {static_cast<long>(i), why + " (between this point and the next)"};
      }
    }
  }
  return {-1, ""};
}

// The verdict on `points`; a failure names the first point, and its layer and kind if `path`
// (whose points these are) is given.
::testing::AssertionResult truth_verdict(const std::vector<Eigen::Vector3d>& points,
                                         const AnalyticEye& eye, const ProcedureConfig& procedure,
                                         const TipPath* path) {
  if (points.empty()) return ::testing::AssertionFailure() << "no points to check";
  const auto [i, why] = first_broken(points, eye, procedure);
  if (i < 0) return ::testing::AssertionSuccess();
  const size_t at = static_cast<size_t>(i);
  ::testing::AssertionResult result = ::testing::AssertionFailure()
                                      << "point " << i << " of " << points.size() << " at ("
                                      << points[at].transpose() << "): " << why;
  if (path != nullptr) {
    result << " (layer " << (*path)[at].layer << ", kind " << static_cast<int>((*path)[at].kind)
           << ")";
  }
  return result;
}

}  // namespace

::testing::AssertionResult keeps_truth(const std::vector<Eigen::Vector3d>& points,
                                       const AnalyticEye& eye, const ProcedureConfig& procedure) {
  return truth_verdict(points, eye, procedure, nullptr);
}

::testing::AssertionResult keeps_truth(const TipPath& path, const AnalyticEye& eye,
                                       const ProcedureConfig& procedure) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(path.size());
  for (const PathPoint& p : path.points()) points.push_back(p.p);
  return truth_verdict(points, eye, procedure, &path);
}

double AnalyticEye::distance_inside(const Eigen::Vector3d& p) const {
  if ((semi_axes.array() == semi_axes.x()).all()) {
    return semi_axes.x() - (p - centre).norm();
  }
  // Dense search over the ellipsoid's parameter sphere, then local refinement.
  double best = 1e9;
  double bu = 0.0, bv = 0.0;
  auto point = [&](double u, double v) {
    return Eigen::Vector3d(centre.x() + semi_axes.x() * std::cos(v) * std::cos(u),
                           centre.y() + semi_axes.y() * std::cos(v) * std::sin(u),
                           centre.z() + semi_axes.z() * std::sin(v));
  };
  for (int i = 0; i < 360; ++i) {
    for (int j = -90; j <= 90; ++j) {
      const double u = i * M_PI / 180.0, v = j * M_PI / 180.0;
      const double d = (point(u, v) - p).norm();
      if (d < best) {
        best = d;
        bu = u;
        bv = v;
      }
    }
  }
  double step = M_PI / 180.0;
  for (int it = 0; it < 60; ++it) {
    bool improved = false;
    for (int k = 0; k < 8; ++k) {
      const double u = bu + step * std::cos(k * M_PI / 4), v = bv + step * std::sin(k * M_PI / 4);
      const double d = (point(u, v) - p).norm();
      if (d < best) {
        best = d;
        bu = u;
        bv = v;
        improved = true;
      }
    }
    if (!improved) step *= 0.5;
  }
  const Eigen::Vector3d q = (p - centre).cwiseQuotient(semi_axes);
  return q.squaredNorm() <= 1.0 ? best : -best;
}

Eigen::VectorXd fit_control_points(const SplineGrid& grid,
                                   const std::function<double(double, double)>& f,
                                   int samples_per_interval) {
  auto collocation = [&](double lo, double spacing, int intervals, std::vector<double>* at) {
    const int n = intervals + grid.degree;
    const int m = intervals * samples_per_interval + 1;
    Eigen::MatrixXd a = Eigen::MatrixXd::Zero(m, n);
    for (int s = 0; s < m; ++s) {
      const double x = lo + spacing * intervals * s / (m - 1);
      at->push_back(x);
      int i = std::min(intervals - 1, static_cast<int>(std::floor((x - lo) / spacing)));
      const double t = std::clamp((x - lo) / spacing - i, 0.0, 1.0);
      const AxisWeights w = uniform_basis_weights(grid.degree, t);
      for (int k = 0; k <= grid.degree; ++k) a(s, i + k) = w.value[static_cast<size_t>(k)];
    }
    return a;
  };
  std::vector<double> phis, psis;
  const Eigen::MatrixXd ap =
      collocation(grid.phi_min_rad, grid.spacing_phi_rad, grid.intervals_phi, &phis);
  const Eigen::MatrixXd as =
      collocation(grid.psi_min_rad, grid.spacing_psi_rad, grid.intervals_psi, &psis);
  Eigen::MatrixXd values(phis.size(), psis.size());
  for (size_t i = 0; i < phis.size(); ++i) {
    for (size_t j = 0; j < psis.size(); ++j)
      values(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = f(phis[i], psis[j]);
  }
  // C = A_phi^+ F (A_psi^+)^T
  const Eigen::MatrixXd pp = ap.colPivHouseholderQr().solve(values);
  const Eigen::MatrixXd c = as.colPivHouseholderQr().solve(pp.transpose()).transpose();
  Eigen::VectorXd out(grid.size());
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) out[grid.index(i, j)] = c(i, j);
  }
  return out;
}

RetinaModel fitted_model(const AnalyticEye& eye, double variance_mm2, const SplineGrid& grid) {
  Eigen::VectorXd points =
      fit_control_points(grid, [&](double phi, double psi) { return eye.r(phi, psi); });
  const CovarianceBand layout(grid);
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), 0.0);
  for (int c = 0; c < grid.size(); ++c)
    band[static_cast<size_t>(c * layout.width())] = variance_mm2;
  return RetinaModel(BsplineSurface(grid, std::move(points)), std::move(band), 0.0);
}

GridCover grid_cover(const TipPath& path, double radius, const Eigen::Vector3d& lo,
                     const Eigen::Vector3d& hi, double step,
                     const std::function<bool(const Eigen::Vector3d&)>& inside) {
  // Buckets of the vertices, one radius wide: a covering vertex lies in a neighbouring bucket.
  using Key = std::tuple<int, int, int>;
  auto key = [radius](const Eigen::Vector3d& p, int i, int j, int k) {
    return Key{static_cast<int>(std::floor(p.x() / radius)) + i,
               static_cast<int>(std::floor(p.y() / radius)) + j,
               static_cast<int>(std::floor(p.z() / radius)) + k};
  };
  std::map<Key, std::vector<Eigen::Vector3d>> buckets;
  for (const PathPoint& p : path.points()) buckets[key(p.p, 0, 0, 0)].push_back(p.p);
  auto hit = [&](const Eigen::Vector3d& q) {
    for (int i = -1; i <= 1; ++i)
      for (int j = -1; j <= 1; ++j)
        for (int k = -1; k <= 1; ++k) {
          const auto it = buckets.find(key(q, i, j, k));
          if (it == buckets.end()) continue;
          for (const Eigen::Vector3d& p : it->second) {
            if ((p - q).norm() <= radius) return true;
          }
        }
    return false;
  };
  GridCover cover;
  for (double x = lo.x(); x < hi.x(); x += step)
    for (double y = lo.y(); y < hi.y(); y += step)
      for (double z = lo.z(); z < hi.z(); z += step) {
        const Eigen::Vector3d q(x, y, z);
        if (!inside(q)) continue;
        ++cover.inside;
        if (hit(q)) ++cover.covered;
      }
  return cover;
}

}  // namespace vitreo::planner::testing
