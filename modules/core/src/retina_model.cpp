#include "vitreo/core/retina_model.hpp"

#include <cmath>
#include <stdexcept>

namespace vitreo {

CovarianceBand::CovarianceBand(const SplineGrid& grid) : degree_(grid.degree) {
  const int d = degree_;
  slot_of_offset_.assign(static_cast<size_t>((2 * d + 1) * (2 * d + 1)), -1);
  for (int di = 0; di <= d; ++di) {
    for (int dj = -d; dj <= d; ++dj) {
      if (di == 0 && dj < 0) continue;
      slot_of_offset_[static_cast<size_t>((di + d) * (2 * d + 1) + (dj + d))] =
          static_cast<int>(offsets_.size());
      offsets_.emplace_back(di, dj);
    }
  }
  width_ = static_cast<int>(offsets_.size());
}

int CovarianceBand::slot(int a_phi, int a_psi, int b_phi, int b_psi) const {
  int di = b_phi - a_phi, dj = b_psi - a_psi;
  if (di < 0 || (di == 0 && dj < 0)) {
    di = -di;
    dj = -dj;
  }
  if (di > degree_ || dj < -degree_ || dj > degree_) return -1;
  return slot_of_offset_[static_cast<size_t>((di + degree_) * (2 * degree_ + 1) + (dj + degree_))];
}

RetinaModel::RetinaModel(BsplineSurface surface, std::vector<double> band,
                         double representation_variance)
    : surface_(std::move(surface)),
      layout_(surface_.grid()),
      band_(std::move(band)),
      representation_variance_(representation_variance) {
  if (band_.size() != static_cast<size_t>(surface_.grid().size() * layout_.width())) {
    throw std::invalid_argument("retina model: covariance band has the wrong size");
  }
}

std::optional<RetinaModel> RetinaModel::from_message(const vitreo::retina_model_t& msg,
                                                     std::string* error) {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return std::nullopt;
  };
  SplineGrid grid;
  grid.degree = msg.degree;
  grid.phi_min_rad = msg.phi_min_rad;
  grid.psi_min_rad = msg.psi_min_rad;
  grid.spacing_phi_rad = msg.knot_spacing_phi_rad;
  grid.spacing_psi_rad = msg.knot_spacing_psi_rad;
  grid.intervals_phi = msg.num_phi - msg.degree;
  grid.intervals_psi = msg.num_psi - msg.degree;
  if (const std::string problem = grid.validate(); !problem.empty())
    return fail("grid: " + problem);
  if (msg.num_control_points != grid.size() ||
      msg.control_points_mm.size() != static_cast<size_t>(grid.size())) {
    return fail("num_control_points does not match num_phi * num_psi");
  }
  const CovarianceBand layout(grid);
  if (msg.band_width != layout.width() || msg.num_band_values != grid.size() * layout.width() ||
      msg.covariance_band_mm2.size() != static_cast<size_t>(msg.num_band_values)) {
    return fail("covariance band size does not match the grid and degree");
  }
  if (!(msg.representation_variance_mm2 >= 0.0)) return fail("representation_variance_mm2 < 0");
  const auto& band = msg.covariance_band_mm2;
  const int width = layout.width();
  for (int c = 0; c < grid.size(); ++c) {
    if (!(band[static_cast<size_t>(c * width)] >= 0.0)) {
      return fail("negative variance of control point " + std::to_string(c));
    }
  }
  // A covariance beyond the Cauchy-Schwarz bound |P_ab| <= sqrt(P_aa P_bb) is no covariance:
  // the variance along some direction would come out negative, and the bound there would be
  // the mean (variance() floors it at zero).
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const int a = grid.index(i, j);
      const double p_aa = band[static_cast<size_t>(a * width)];
      for (const auto& [di, dj] : layout.offsets()) {
        const int bi = i + di, bj = j + dj;
        if ((di == 0 && dj == 0) || bi < 0 || bj < 0 || bi >= grid.num_phi() ||
            bj >= grid.num_psi()) {
          continue;
        }
        const int b = grid.index(bi, bj);
        const double p_ab = band[static_cast<size_t>(a * width + layout.slot(i, j, bi, bj))];
        const double p_bb = band[static_cast<size_t>(b * width)];
        if (std::abs(p_ab) > std::sqrt(p_aa * p_bb) * (1.0 + 1e-9) + 1e-15) {
          return fail("covariance_band_mm2: the covariance of control points " + std::to_string(a) +
                      " and " + std::to_string(b) +
                      " exceeds the product of their standard deviations");
        }
      }
    }
  }
  Eigen::VectorXd points(grid.size());
  for (int c = 0; c < grid.size(); ++c) points[c] = msg.control_points_mm[static_cast<size_t>(c)];
  return RetinaModel(BsplineSurface(grid, std::move(points)), msg.covariance_band_mm2,
                     msg.representation_variance_mm2);
}

namespace {

// The variance at the point whose basis row this is (a bound needs the row for the mean too).
double row_variance(const RetinaModel& model, const BasisRow& row) {
  const int n = model.grid().degree + 1;
  double v = 0.0;
  for (int a = 0; a < row.count; ++a) {
    const int a_phi = row.first_phi + a / n, a_psi = row.first_psi + a % n;
    const double wa = row.weight[static_cast<size_t>(a)];
    if (wa == 0.0) continue;  // at a knot a cubic's row is 9 of 16: a third of the pairs
    for (int b = a; b < row.count; ++b) {
      const int b_phi = row.first_phi + b / n, b_psi = row.first_psi + b % n;
      v += (a == b ? 1.0 : 2.0) * wa * row.weight[static_cast<size_t>(b)] *
           model.covariance_mm2(a_phi, a_psi, b_phi, b_psi);
    }
  }
  return std::max(0.0, v) + model.representation_variance_mm2();
}

// mean + sigmas * sigma from one basis row (sigmas < 0 for a lower bound; the same arithmetic
// as mean - k sigma).
double mean_plus_sigmas(const RetinaModel& model, double phi, double psi, double sigmas) {
  const BasisRow row = basis_row(model.grid(), phi, psi);
  return model.surface().value(row) + sigmas * std::sqrt(row_variance(model, row));
}

}  // namespace

double RetinaModel::variance(double phi, double psi) const {
  return row_variance(*this, basis_row(grid(), phi, psi));
}

double RetinaModel::sigma(double phi, double psi) const { return std::sqrt(variance(phi, psi)); }

double RetinaModel::lower_bound(double phi, double psi, double k_sigma) const {
  return mean_plus_sigmas(*this, phi, psi, -k_sigma);
}

double RetinaModel::upper_bound(double phi, double psi, double k_sigma) const {
  return mean_plus_sigmas(*this, phi, psi, k_sigma);
}

void fill_model_message(const SplineGrid& g, const double* control_points_mm, int band_width,
                        const std::vector<double>& band_mm2, double representation_variance_mm2,
                        vitreo::retina_model_t* msg) {
  msg->degree = static_cast<int8_t>(g.degree);
  msg->phi_min_rad = g.phi_min_rad;
  msg->psi_min_rad = g.psi_min_rad;
  msg->knot_spacing_phi_rad = g.spacing_phi_rad;
  msg->knot_spacing_psi_rad = g.spacing_psi_rad;
  msg->num_phi = g.num_phi();
  msg->num_psi = g.num_psi();
  msg->num_control_points = g.size();
  msg->control_points_mm.assign(control_points_mm, control_points_mm + g.size());
  msg->band_width = band_width;
  msg->num_band_values = static_cast<int32_t>(band_mm2.size());
  msg->covariance_band_mm2.assign(band_mm2.begin(), band_mm2.end());
  msg->representation_variance_mm2 = representation_variance_mm2;
}

void RetinaModel::fill_message(vitreo::retina_model_t* msg) const {
  fill_model_message(grid(), surface_.control_points().data(), layout_.width(), band_,
                     representation_variance_, msg);
}

}  // namespace vitreo
