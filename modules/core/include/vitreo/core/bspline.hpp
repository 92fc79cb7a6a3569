#pragma once
// Tensor-product B-spline surfaces with uniform knots, evaluated in the matrix form.
//
// A surface over the direction angles (phi, psi) [rad] (docs/retina_model.md). Knot interval
// i along phi covers [phi_min + i * h_phi, phi_min + (i + 1) * h_phi] and is shaped by the
// control points i .. i + d, where d is the degree (1 linear, 2 quadratic C1, 3 cubic C2).
// Within an interval with local coordinate t in [0, 1], the d + 1 basis weights are
//   w(t) = M_d [t^d, ..., t, 1]^T,
// with M_d the uniform B-spline basis matrix (the paper's eqs. 5 and 6), and the surface is
//   s(phi, psi) = sum_ab w_a(t_phi) w_b(t_psi) V(i + a, j + b)         (eq. 8).
// A grid with n knot intervals along an axis has n + d control points along it. Control point
// (i, j) has flat index i * num_psi + j.

#include <Eigen/Core>
#include <array>
#include <string>

namespace vitreo {

inline constexpr int kMaxSplineDegree = 3;
inline constexpr int kMaxPatchSize = (kMaxSplineDegree + 1) * (kMaxSplineDegree + 1);

/// Knot spacing in direction angle for a spacing in mm on a sphere of radius R seen from a
/// point on it (the entry point): arc length is 2 R per radian of direction angle.
inline double knot_spacing_rad(double spacing_mm, double sphere_radius_mm) {
  return spacing_mm / (2.0 * sphere_radius_mm);
}

/// Uniform basis weights of one axis at local coordinate t in [0, 1], with their first and
/// second derivatives with respect to t. Entries beyond degree + 1 are zero.
struct AxisWeights {
  std::array<double, kMaxSplineDegree + 1> value{};
  std::array<double, kMaxSplineDegree + 1> d1{};
  std::array<double, kMaxSplineDegree + 1> d2{};
};
AxisWeights uniform_basis_weights(int degree, double t);

/// The knot grid of a surface: degree, domain and number of intervals on each axis.
struct SplineGrid {
  int degree = 2;
  double phi_min_rad = 0.0;
  double psi_min_rad = 0.0;
  double spacing_phi_rad = 0.1;
  double spacing_psi_rad = 0.1;
  int intervals_phi = 1;
  int intervals_psi = 1;

  /// The smallest grid with the given knot spacing whose domain covers [phi_lo, phi_hi] x
  /// [psi_lo, psi_hi], centred on that box. Throws std::invalid_argument on a bad argument.
  static SplineGrid covering(int degree, double phi_lo, double phi_hi, double psi_lo, double psi_hi,
                             double spacing_rad);

  int num_phi() const { return intervals_phi + degree; }
  int num_psi() const { return intervals_psi + degree; }
  int size() const { return num_phi() * num_psi(); }
  int index(int i_phi, int i_psi) const { return i_phi * num_psi() + i_psi; }
  double phi_max_rad() const { return phi_min_rad + intervals_phi * spacing_phi_rad; }
  double psi_max_rad() const { return psi_min_rad + intervals_psi * spacing_psi_rad; }
  bool contains(double phi, double psi) const {
    return phi >= phi_min_rad && phi <= phi_max_rad() && psi >= psi_min_rad && psi <= psi_max_rad();
  }
  /// Empty if valid, otherwise what is wrong.
  std::string validate() const;
  bool operator==(const SplineGrid& other) const;
};

/// The sparse row h of the basis at one point: (d + 1)^2 control point indices and weights,
/// patch-ordered (psi fastest). The point is clamped into the domain first.
struct BasisRow {
  int count = 0;
  int first_phi = 0;  // first control point of the patch along each axis
  int first_psi = 0;
  std::array<int, kMaxPatchSize> index{};
  std::array<double, kMaxPatchSize> weight{};
};

/// A surface value with its derivatives with respect to phi and psi [per rad].
struct SurfaceSample {
  double value = 0.0;
  double d_phi = 0.0, d_psi = 0.0;
  double d_phi_phi = 0.0, d_phi_psi = 0.0, d_psi_psi = 0.0;
};

/// Locates (phi, psi) in the grid: patch origin and local coordinates, clamped to the domain.
struct PatchLocation {
  int i_phi = 0, i_psi = 0;  // knot interval = first control point of the patch
  double t_phi = 0.0, t_psi = 0.0;
};
PatchLocation locate(const SplineGrid& grid, double phi, double psi);

BasisRow basis_row(const SplineGrid& grid, double phi, double psi);

/// A B-spline surface: a grid plus one value per control point.
class BsplineSurface {
 public:
  BsplineSurface(const SplineGrid& grid, Eigen::VectorXd control_points);

  const SplineGrid& grid() const { return grid_; }
  const Eigen::VectorXd& control_points() const { return control_points_; }
  Eigen::VectorXd& mutable_control_points() { return control_points_; }

  double value(double phi, double psi) const;
  /// The value at the point whose basis row this is.
  double value(const BasisRow& row) const;
  SurfaceSample sample(double phi, double psi) const;
  BasisRow basis(double phi, double psi) const { return basis_row(grid_, phi, psi); }

 private:
  SplineGrid grid_;
  Eigen::VectorXd control_points_;
};

}  // namespace vitreo
