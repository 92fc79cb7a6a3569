#include "vitreo/mapper/information_filter.hpp"

#include <stdexcept>

#include "blocked_products.hpp"

namespace vitreo {

InformationFilter::InformationFilter(const SplineGrid& grid, const FilterOptions& options,
                                     const GaussianPrior& prior, int max_modes,
                                     SupernodalCholesky::Ordering ordering)
    : RetinaFilter(grid, options) {
  if (process_noise_) {
    throw std::invalid_argument(
        "information filter: process noise makes the information matrix dense; use the "
        "covariance filter");
  }
  accumulate_information_ = true;
  n_control_ = grid.size();
  num_modes_ = max_modes < 0 ? prior.num_modes() : max_modes;
  if (prior.num_modes() > num_modes_) {
    throw std::invalid_argument("information filter: prior has more modes than max_modes");
  }
  const int n = n_control_ + num_modes_;
  // Pattern (lower triangle by column): control points sharing a patch, then the border.
  std::vector<std::vector<int>> pattern(static_cast<size_t>(n));
  const int d = grid.degree;
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const int c = grid.index(i, j);
      auto& col = pattern[static_cast<size_t>(c)];
      for (int di = -d; di <= d; ++di) {
        for (int dj = -d; dj <= d; ++dj) {
          const int ii = i + di, jj = j + dj;
          if (ii < 0 || jj < 0 || ii >= grid.num_phi() || jj >= grid.num_psi()) continue;
          const int o = grid.index(ii, jj);
          if (o >= c) col.push_back(o);
        }
      }
      for (int m = 0; m < num_modes_; ++m) col.push_back(n_control_ + m);
    }
  }
  for (int m = 0; m < num_modes_; ++m) {
    for (int m2 = m; m2 < num_modes_; ++m2) {
      pattern[static_cast<size_t>(n_control_ + m)].push_back(n_control_ + m2);
    }
  }
  chol_ = std::make_unique<SupernodalCholesky>(n, pattern, ordering);
  // A fold's backward solve has up to capacity right-hand sides, and may run inside the
  // per-scan update (a batch overflows, admit refuses a point): its workspace is sized now.
  chol_->reserve_right_hand_sides(capacity_);
  forward_.assign(static_cast<size_t>(n) * static_cast<size_t>(capacity_), 0.0);
  paths_.assign(static_cast<size_t>(capacity_) * static_cast<size_t>(chol_->num_supernodes()), 0);
  path_size_.assign(static_cast<size_t>(capacity_), 0);
  y_rows_.assign(static_cast<size_t>(n) * static_cast<size_t>(capacity_), 0.0);
  w_rows_.assign(static_cast<size_t>(n) * static_cast<size_t>(capacity_), 0.0);
  band_neighbor_.assign(static_cast<size_t>(n_control_) * static_cast<size_t>(band_width_), -1);
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      for (int k = 0; k < band_width_; ++k) {
        const int ii = i + offsets_[static_cast<size_t>(k)].first;
        const int jj = j + offsets_[static_cast<size_t>(k)].second;
        if (ii >= 0 && jj >= 0 && ii < grid.num_phi() && jj < grid.num_psi()) {
          band_neighbor_[static_cast<size_t>(grid.index(i, j)) * static_cast<size_t>(band_width_) +
                         static_cast<size_t>(k)] = grid.index(ii, jj);
        }
      }
    }
  }
  reset(prior, 0.0);
}

void InformationFilter::reset(const GaussianPrior& prior, double t_s) {
  if (const std::string problem = prior.validate(n_control_); !problem.empty()) {
    throw std::invalid_argument("information filter: " + problem);
  }
  if (prior.num_modes() > num_modes_) {
    throw std::invalid_argument("information filter: prior has more modes than the filter");
  }
  // Any batch is discarded by begin_batch below; its forward solves are cleared when their
  // slots are filled again (base_entries).
  std::vector<double>& v = chol_->values();
  std::fill(v.begin(), v.end(), 0.0);
  // Written straight into the factor's values, without Eigen temporaries: a movement reset
  // runs inside the per-scan update, which must not allocate.
  const int k = prior.num_modes();
  const Eigen::VectorXd& d = prior.diagonal_mm2;
  for (int c = 0; c < n_control_; ++c) {
    v[static_cast<size_t>(chol_->slot(c, c))] = 1.0 / d[c];
    for (int m = 0; m < k; ++m) {
      v[static_cast<size_t>(chol_->slot(c, n_control_ + m))] = -prior.modes_mm(c, m) / d[c];
    }
  }
  // The border: I + U^T D^-1 U (identity in the padded modes).
  for (int a = 0; a < num_modes_; ++a) {
    for (int b = a; b < num_modes_; ++b) {
      double sum = a == b ? 1.0 : 0.0;
      if (a < k && b < k) {
        for (int c = 0; c < n_control_; ++c) {
          sum += prior.modes_mm(c, a) * prior.modes_mm(c, b) / d[c];
        }
      }
      v[static_cast<size_t>(chol_->slot(n_control_ + a, n_control_ + b))] = sum;
    }
  }
  if (!chol_->factorize())
    throw std::logic_error("information filter: prior not positive definite");
  mean_ = prior.mean_mm;
  init_band_from_prior(prior);
  last_time_s_ = t_s;
  begin_batch(t_s);
}

void InformationFilter::base_entries(int index, int slot, double* base_cov_row, double* diag,
                                     double* mean) {
  const size_t n = static_cast<size_t>(chol_->size());
  const size_t ns = static_cast<size_t>(chol_->num_supernodes());
  double* u = forward_.data() + static_cast<size_t>(slot) * n;
  int* path = paths_.data() + static_cast<size_t>(slot) * ns;
  // forward_unit needs u zero: clear what the slot's last solve left on its path. Clearing
  // here rather than at the fold also covers slots that admit took back (filled, then refused
  // and beyond t_): their stale solves once entered the next batch's P_b(T, T) and Y.
  chol_->clear_forward(u, path, path_size_[static_cast<size_t>(slot)]);
  chol_->forward_unit(index, u, path, &path_size_[static_cast<size_t>(slot)]);
  const int len = path_size_[static_cast<size_t>(slot)];
  for (int k = 0; k < slot; ++k) {
    base_cov_row[k] =
        chol_->dot_on_path(u, forward_.data() + static_cast<size_t>(k) * n, path, len);
  }
  *diag = chol_->dot_on_path(u, u, path, len);
  *mean = mean_[index];
}

void InformationFilter::fold(double /*t_s*/) {
  const int t = t_;
  if (t == 0) return;
  const int n = chol_->size();
  // Y = P_b(:, T) from the stored forward solves, by rows (pivot order).
  double* yr = y_rows_.data();
  for (int p = 0; p < n; ++p) {
    for (int a = 0; a < t; ++a) {
      yr[static_cast<size_t>(p) * static_cast<size_t>(t) + static_cast<size_t>(a)] =
          forward_[static_cast<size_t>(a) * static_cast<size_t>(n) + static_cast<size_t>(p)];
    }
  }
  chol_->backward_rows(yr, t);
  using RowMap = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
  const RowMap y(yr, n, t);
  // band(P) -= band(Y M Y^T).
  RowMap w(w_rows_.data(), n, t);
  blocked::assign_product(w, y, ma_.topLeftCorner(t, t));  // in pieces: no heap blocks
  // Among T the local filter's covariance is exact and free of the cancellation in
  // P_b - Y M Y^T (the batch may shrink those variances by orders of magnitude).
  const size_t bw = static_cast<size_t>(band_width_);
  for (int c = 0; c < n_control_; ++c) {
    const int* nb = band_neighbor_.data() + static_cast<size_t>(c) * bw;
    double* out = band_.data() + static_cast<size_t>(c) * bw;
    const int sc = slot_of_[static_cast<size_t>(c)];
    const auto wc = w.row(chol_->pivot_of(c));
    for (size_t k = 0; k < bw; ++k) {
      if (nb[k] < 0) continue;
      const int sn = slot_of_[static_cast<size_t>(nb[k])];
      out[k] = sc >= 0 && sn >= 0 ? pt_(sc, sn) : out[k] - wc.dot(y.row(chol_->pivot_of(nb[k])));
    }
  }
  // The mean likewise: x_T from the local filter, x_b + Y c elsewhere.
  for (int c = 0; c < n_control_; ++c) mean_[c] += y.row(chol_->pivot_of(c)).dot(ca_.head(t));
  for (int a = 0; a < t; ++a) mean_[batch_index(a)] = xt_[a];
  // Lambda += the batch's information; refactorise what it touched.
  std::vector<double>& v = chol_->values();
  for (int a = 0; a < t; ++a) {
    const int ia = batch_index(a);
    for (int b = a; b < t; ++b) {
      const double add = dlambda_(a, b);
      if (add == 0.0) continue;
      const int s = chol_->slot(ia, batch_index(b));
      if (s < 0) throw std::logic_error("information filter: scan information outside the pattern");
      v[static_cast<size_t>(s)] += add;
    }
    chol_->mark_changed(ia);
  }
  if (!chol_->refactorize_changed()) {
    throw FilterBreakdown("information filter: information matrix lost positive definiteness");
  }
}

}  // namespace vitreo
