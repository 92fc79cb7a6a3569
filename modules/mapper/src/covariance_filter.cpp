#include "vitreo/mapper/covariance_filter.hpp"

#include <stdexcept>

#include "blocked_products.hpp"

namespace vitreo {

DenseCovarianceFilter::DenseCovarianceFilter(const SplineGrid& grid, const FilterOptions& options,
                                             const GaussianPrior& prior)
    : RetinaFilter(grid, options) {
  const int n = grid.size();
  p_ = Eigen::MatrixXd::Zero(n, n);
  y_ = Eigen::MatrixXd::Zero(n, capacity_);
  z_ = Eigen::MatrixXd::Zero(n, capacity_);
  reset(prior, 0.0);
}

void DenseCovarianceFilter::reset(const GaussianPrior& prior, double t_s) {
  const int n = grid_.size();
  if (const std::string problem = prior.validate(n); !problem.empty()) {
    throw std::invalid_argument("covariance filter: " + problem);
  }
  // Column by column rather than as one product: for large grids Eigen's product kernel takes
  // its blocks from the heap, and a movement reset runs inside the per-scan update. (As fast.)
  const auto& modes = prior.modes_mm;
  for (int j = 0; j < n; ++j) {
    auto column = p_.col(j).tail(n - j);
    column.setZero();
    for (int m = 0; m < prior.num_modes(); ++m) column += modes(j, m) * modes.col(m).tail(n - j);
  }
  p_.diagonal() += prior.diagonal_mm2;
  mean_ = prior.mean_mm;
  last_time_s_ = t_s;
  begin_batch(t_s);
  refresh_band();
}

void DenseCovarianceFilter::base_entries(int index, int slot, double* base_cov_row, double* diag,
                                         double* mean) {
  for (int k = 0; k < slot; ++k) base_cov_row[k] = p(index, batch_index(k));
  *diag = p_(index, index);
  *mean = mean_[index];
}

void DenseCovarianceFilter::fold(double t_s) {
  const int t = t_;
  const int n = grid_.size();
  if (t > 0) {
    auto y = y_.leftCols(t);
    for (int a = 0; a < t; ++a) {
      const int ia = batch_index(a);
      for (int i = 0; i < n; ++i) y(i, a) = p(i, ia);
    }
    mean_.noalias() += y * ca_.head(t);
    // The products in pieces (blocked_products.hpp): whole, Eigen takes their packed blocks
    // from the heap at N ~ 1400, and a fold may run inside the per-scan update.
    auto z = z_.leftCols(t);
    blocked::assign_product(z, y, ma_.topLeftCorner(t, t));
    blocked::subtract_lower_product(p_, z, y);
    if (process_noise_) {
      for (int a = 0; a < t; ++a) mean_[batch_index(a)] += cb_[a];
      // Cross terms Y M_b I_T^T + I_T M_b^T Y^T, then I_T M_c I_T^T.
      blocked::assign_product(z, y, mb_.topLeftCorner(t, t));
      for (int a = 0; a < t; ++a) {
        const int ia = batch_index(a);
        for (int i = 0; i < n; ++i) {
          const double v = i == ia ? 2.0 * z(i, a) : z(i, a);
          if (i >= ia) {
            p_(i, ia) -= v;
          } else {
            p_(ia, i) -= v;
          }
        }
      }
      for (int a = 0; a < t; ++a) {
        for (int b = 0; b < t; ++b) {
          const int ia = batch_index(a), ib = batch_index(b);
          if (ia >= ib) p_(ia, ib) -= mc_(a, b);
        }
      }
    }
  }
  if (process_noise_) {
    p_.diagonal().array() += (t_s - base_time_s_) * options_.process_noise_mm2_per_s;
  }
  // Among T the local filter is exact and free of the cancellation in P_b - W M W^T.
  for (int a = 0; a < t; ++a) {
    const int ia = batch_index(a);
    mean_[ia] = xt_[a];
    for (int b = 0; b < t; ++b) {
      const int ib = batch_index(b);
      if (ia >= ib) p_(ia, ib) = pt_(a, b);
    }
  }
  refresh_band();
}

void DenseCovarianceFilter::refresh_band() {
  const SplineGrid& g = grid_;
  const size_t bw = static_cast<size_t>(band_width_);
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      const int c = g.index(i, j);
      for (size_t k = 0; k < bw; ++k) {
        const int ii = i + offsets_[k].first, jj = j + offsets_[k].second;
        double v = 0.0;
        if (ii >= 0 && jj >= 0 && ii < g.num_phi() && jj < g.num_psi()) v = p(c, g.index(ii, jj));
        band_[static_cast<size_t>(c) * bw + k] = v;
      }
    }
  }
}

}  // namespace vitreo
