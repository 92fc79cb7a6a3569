#include "vitreo/core/bspline.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace vitreo {
namespace {

// Uniform B-spline basis matrices: row a holds the coefficients of [t^d, ..., t, 1] of the
// weight of control point a of the patch (eqs. 5 and 6; the linear one is 1 - t, t).
constexpr double kM1[2][2] = {{-1.0, 1.0}, {1.0, 0.0}};
constexpr double kM2[3][3] = {{0.5, -1.0, 0.5}, {-1.0, 1.0, 0.5}, {0.5, 0.0, 0.0}};
constexpr double kM3[4][4] = {{-1.0 / 6, 3.0 / 6, -3.0 / 6, 1.0 / 6},
                              {3.0 / 6, -6.0 / 6, 0.0, 4.0 / 6},
                              {-3.0 / 6, 3.0 / 6, 3.0 / 6, 1.0 / 6},
                              {1.0 / 6, 0.0, 0.0, 0.0}};

template <int N>
void apply_matrix(const double (&m)[N][N], double t, AxisWeights* w) {
  // Powers of t in the matrix's column order: t^(N-1), ..., t, 1, and their derivatives.
  double t_power[N];  // t_power[e] = t^e
  t_power[0] = 1.0;
  for (int e = 1; e < N; ++e) t_power[e] = t_power[e - 1] * t;
  double power[N], d1[N], d2[N];
  for (int c = 0; c < N; ++c) {
    const int e = N - 1 - c;
    power[c] = t_power[e];
    d1[c] = e >= 1 ? e * t_power[e - 1] : 0.0;
    d2[c] = e >= 2 ? e * (e - 1) * t_power[e - 2] : 0.0;
  }
  for (int a = 0; a < N; ++a) {
    double v = 0.0, dv = 0.0, ddv = 0.0;
    for (int c = 0; c < N; ++c) {
      v += m[a][c] * power[c];
      dv += m[a][c] * d1[c];
      ddv += m[a][c] * d2[c];
    }
    w->value[static_cast<size_t>(a)] = v;
    w->d1[static_cast<size_t>(a)] = dv;
    w->d2[static_cast<size_t>(a)] = ddv;
  }
}

int clamp_interval(double position, double origin, double spacing, int intervals, double* t) {
  const double u = (position - origin) / spacing;
  int i = static_cast<int>(std::floor(u));
  i = std::clamp(i, 0, intervals - 1);
  *t = std::clamp(u - i, 0.0, 1.0);
  return i;
}

}  // namespace

AxisWeights uniform_basis_weights(int degree, double t) {
  AxisWeights w;
  switch (degree) {
    case 1:
      apply_matrix(kM1, t, &w);
      break;
    case 2:
      apply_matrix(kM2, t, &w);
      break;
    case 3:
      apply_matrix(kM3, t, &w);
      break;
    default:
      throw std::invalid_argument("B-spline degree must be 1, 2 or 3");
  }
  return w;
}

SplineGrid SplineGrid::covering(int degree, double phi_lo, double phi_hi, double psi_lo,
                                double psi_hi, double spacing_rad) {
  if (degree < 1 || degree > kMaxSplineDegree) {
    throw std::invalid_argument("B-spline degree must be 1, 2 or 3");
  }
  if (!(spacing_rad > 0.0) || !(phi_hi > phi_lo) || !(psi_hi > psi_lo)) {
    throw std::invalid_argument("spline grid needs a positive spacing and a non-empty domain");
  }
  SplineGrid grid;
  grid.degree = degree;
  grid.spacing_phi_rad = spacing_rad;
  grid.spacing_psi_rad = spacing_rad;
  grid.intervals_phi =
      std::max(1, static_cast<int>(std::ceil((phi_hi - phi_lo) / spacing_rad - 1e-9)));
  grid.intervals_psi =
      std::max(1, static_cast<int>(std::ceil((psi_hi - psi_lo) / spacing_rad - 1e-9)));
  grid.phi_min_rad = 0.5 * (phi_lo + phi_hi) - 0.5 * grid.intervals_phi * spacing_rad;
  grid.psi_min_rad = 0.5 * (psi_lo + psi_hi) - 0.5 * grid.intervals_psi * spacing_rad;
  return grid;
}

std::string SplineGrid::validate() const {
  if (degree < 1 || degree > kMaxSplineDegree) return "degree must be 1, 2 or 3";
  if (!(spacing_phi_rad > 0.0) || !(spacing_psi_rad > 0.0) || !std::isfinite(spacing_phi_rad) ||
      !std::isfinite(spacing_psi_rad)) {
    return "knot spacing must be positive and finite";
  }
  if (!std::isfinite(phi_min_rad) || !std::isfinite(psi_min_rad)) return "domain must be finite";
  if (intervals_phi < 1 || intervals_psi < 1) return "at least one knot interval per axis";
  if (intervals_phi > 10000 || intervals_psi > 10000) return "too many knot intervals";
  return "";
}

bool SplineGrid::operator==(const SplineGrid& o) const {
  return degree == o.degree && phi_min_rad == o.phi_min_rad && psi_min_rad == o.psi_min_rad &&
         spacing_phi_rad == o.spacing_phi_rad && spacing_psi_rad == o.spacing_psi_rad &&
         intervals_phi == o.intervals_phi && intervals_psi == o.intervals_psi;
}

PatchLocation locate(const SplineGrid& grid, double phi, double psi) {
  PatchLocation at;
  at.i_phi =
      clamp_interval(phi, grid.phi_min_rad, grid.spacing_phi_rad, grid.intervals_phi, &at.t_phi);
  at.i_psi =
      clamp_interval(psi, grid.psi_min_rad, grid.spacing_psi_rad, grid.intervals_psi, &at.t_psi);
  return at;
}

BasisRow basis_row(const SplineGrid& grid, double phi, double psi) {
  const PatchLocation at = locate(grid, phi, psi);
  const AxisWeights wp = uniform_basis_weights(grid.degree, at.t_phi);
  const AxisWeights ws = uniform_basis_weights(grid.degree, at.t_psi);
  const int n = grid.degree + 1;
  BasisRow row;
  row.count = n * n;
  row.first_phi = at.i_phi;
  row.first_psi = at.i_psi;
  int k = 0;
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b < n; ++b, ++k) {
      row.index[static_cast<size_t>(k)] = grid.index(at.i_phi + a, at.i_psi + b);
      row.weight[static_cast<size_t>(k)] =
          wp.value[static_cast<size_t>(a)] * ws.value[static_cast<size_t>(b)];
    }
  }
  return row;
}

BsplineSurface::BsplineSurface(const SplineGrid& grid, Eigen::VectorXd control_points)
    : grid_(grid), control_points_(std::move(control_points)) {
  const std::string problem = grid_.validate();
  if (!problem.empty()) throw std::invalid_argument("spline grid: " + problem);
  if (control_points_.size() != grid_.size()) {
    throw std::invalid_argument("spline surface: expected " + std::to_string(grid_.size()) +
                                " control points, got " + std::to_string(control_points_.size()));
  }
}

double BsplineSurface::value(double phi, double psi) const {
  return value(basis_row(grid_, phi, psi));
}

double BsplineSurface::value(const BasisRow& row) const {
  double v = 0.0;
  for (int k = 0; k < row.count; ++k) {
    v += row.weight[static_cast<size_t>(k)] * control_points_[row.index[static_cast<size_t>(k)]];
  }
  return v;
}

SurfaceSample BsplineSurface::sample(double phi, double psi) const {
  const PatchLocation at = locate(grid_, phi, psi);
  const AxisWeights wp = uniform_basis_weights(grid_.degree, at.t_phi);
  const AxisWeights ws = uniform_basis_weights(grid_.degree, at.t_psi);
  const double inv_hp = 1.0 / grid_.spacing_phi_rad;
  const double inv_hs = 1.0 / grid_.spacing_psi_rad;
  const int n = grid_.degree + 1;
  SurfaceSample s;
  for (int a = 0; a < n; ++a) {
    const auto ua = static_cast<size_t>(a);
    for (int b = 0; b < n; ++b) {
      const auto ub = static_cast<size_t>(b);
      const double v = control_points_[grid_.index(at.i_phi + a, at.i_psi + b)];
      s.value += wp.value[ua] * ws.value[ub] * v;
      s.d_phi += wp.d1[ua] * ws.value[ub] * v;
      s.d_psi += wp.value[ua] * ws.d1[ub] * v;
      s.d_phi_phi += wp.d2[ua] * ws.value[ub] * v;
      s.d_phi_psi += wp.d1[ua] * ws.d1[ub] * v;
      s.d_psi_psi += wp.value[ua] * ws.d2[ub] * v;
    }
  }
  s.d_phi *= inv_hp;
  s.d_psi *= inv_hs;
  s.d_phi_phi *= inv_hp * inv_hp;
  s.d_phi_psi *= inv_hp * inv_hs;
  s.d_psi_psi *= inv_hs * inv_hs;
  return s;
}

}  // namespace vitreo
