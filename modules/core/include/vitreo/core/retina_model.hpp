#pragma once
// The retina model as every subscriber sees it: the B-spline surface r(phi, psi) and the
// covariance among control points that share a patch, decoded from RETINA_MODEL. From these
// alone the mean, the standard deviation and the confidence bounds are exact anywhere:
//   var r(phi, psi) = h P h^T + representation variance,
// where h is the sparse basis row; every pair of control points in h shares a patch, so the
// band holds every entry of P that the product needs.

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "vitreo/core/bspline.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/retina_model_t.hpp"

namespace vitreo {

/// Layout of the banded covariance in retina_model_t: for control point c, the entries
/// P(c, c + (di, dj)) for 0 <= di <= d, -d <= dj <= d, excluding di = 0, dj < 0.
class CovarianceBand {
 public:
  explicit CovarianceBand(const SplineGrid& grid);

  int width() const { return width_; }  // 2 d^2 + 2 d + 1
  /// Slot of P(a, b) for two control points that share a patch (either order), or -1.
  int slot(int a_phi, int a_psi, int b_phi, int b_psi) const;
  /// Offsets (di, dj) of the band slots, in order.
  const std::vector<std::pair<int, int>>& offsets() const { return offsets_; }

 private:
  int degree_;
  int width_;
  std::vector<std::pair<int, int>> offsets_;
  std::vector<int> slot_of_offset_;  // (di + d) * (2d + 1) + (dj + d) -> slot, or -1
};

class RetinaModel {
 public:
  /// Builds the model from a message, checking that every size and value is consistent.
  /// Returns nullopt and sets *error (naming the field) if not.
  static std::optional<RetinaModel> from_message(const vitreo::retina_model_t& msg,
                                                 std::string* error);
  RetinaModel(BsplineSurface surface, std::vector<double> band, double representation_variance);

  const BsplineSurface& surface() const { return surface_; }
  const SplineGrid& grid() const { return surface_.grid(); }
  const CovarianceBand& band_layout() const { return layout_; }
  const std::vector<double>& band() const { return band_; }
  double representation_variance_mm2() const { return representation_variance_; }
  /// P(a, b) [mm^2] for two control points that share a patch (either order). The band stores
  /// it at the one that comes first in (phi, psi) order.
  double covariance_mm2(int a_phi, int a_psi, int b_phi, int b_psi) const {
    const SplineGrid& g = grid();
    const bool a_first = (b_phi > a_phi) || (b_phi == a_phi && b_psi >= a_psi);
    const int owner = a_first ? g.index(a_phi, a_psi) : g.index(b_phi, b_psi);
    return band_[static_cast<size_t>(owner * layout_.width() +
                                     layout_.slot(a_phi, a_psi, b_phi, b_psi))];
  }

  double mean(double phi, double psi) const { return surface_.value(phi, psi); }
  /// h P h^T + representation variance at (phi, psi) [mm^2].
  double variance(double phi, double psi) const;
  double sigma(double phi, double psi) const;
  /// r - k sigma with k = sigma_multiplier(confidence, side) (the bound the safety code uses
  /// is the one-sided lower bound).
  double lower_bound(double phi, double psi, double k_sigma) const;
  double upper_bound(double phi, double psi, double k_sigma) const;

  /// Fills msg's geometry, control points and band (identity fields are left to the caller).
  void fill_message(vitreo::retina_model_t* msg) const;

 private:
  BsplineSurface surface_;
  CovarianceBand layout_;
  std::vector<double> band_;
  double representation_variance_;
};

/// Fills msg's geometry, control points (grid.size() of them), band and representation
/// variance; identity fields (utime, seq, ...) are left to the caller.
void fill_model_message(const SplineGrid& grid, const double* control_points_mm, int band_width,
                        const std::vector<double>& band_mm2, double representation_variance_mm2,
                        vitreo::retina_model_t* msg);

}  // namespace vitreo
