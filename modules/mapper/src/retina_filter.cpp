#include "vitreo/mapper/retina_filter.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>

#include "vitreo/core/retina_model.hpp"

namespace vitreo {

std::string GaussianPrior::validate(int n) const {
  if (mean_mm.size() != n)
    return "prior mean has " + std::to_string(mean_mm.size()) + " entries, expected " +
           std::to_string(n);
  if (diagonal_mm2.size() != n) return "prior diagonal has the wrong size";
  if (modes_mm.cols() > 0 && modes_mm.rows() != n)
    return "prior modes have the wrong number of rows";
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(mean_mm[i])) return "prior mean is not finite";
    if (!(diagonal_mm2[i] > 0.0) || !std::isfinite(diagonal_mm2[i])) {
      return "prior diagonal must be positive and finite";
    }
  }
  if (!modes_mm.allFinite()) return "prior modes are not finite";
  return "";
}

RetinaFilter::RetinaFilter(const SplineGrid& grid, const FilterOptions& options)
    : grid_(grid), options_(options) {
  if (const std::string problem = grid.validate(); !problem.empty()) {
    throw std::invalid_argument("retina filter: grid: " + problem);
  }
  if (!(options.measurement_variance_mm2 > 0.0)) {
    throw std::invalid_argument("retina filter: measurement variance must be positive");
  }
  if (!(options.process_noise_mm2_per_s >= 0.0) || !(options.gate_extra_variance_mm2 >= 0.0)) {
    throw std::invalid_argument("retina filter: process noise and gate variance must be >= 0");
  }
  const int patch = (grid.degree + 1) * (grid.degree + 1);
  if (options.batch_capacity < patch) {
    throw std::invalid_argument("retina filter: batch capacity below one patch");
  }
  process_noise_ = options.process_noise_mm2_per_s > 0.0;
  capacity_ = std::min(options.batch_capacity, grid.size());
  const CovarianceBand layout(grid);
  band_width_ = layout.width();
  offsets_ = layout.offsets();
  const int n = grid.size();
  mean_ = Eigen::VectorXd::Zero(n);
  band_.assign(static_cast<size_t>(n) * static_cast<size_t>(band_width_), 0.0);
  batch_index_.assign(static_cast<size_t>(capacity_), -1);
  slot_of_.assign(static_cast<size_t>(n), -1);
  const int c = capacity_;
  pb_ = Eigen::MatrixXd::Zero(c, c);
  xb_ = Eigen::VectorXd::Zero(c);
  pt_ = Eigen::MatrixXd::Zero(c, c);
  xt_ = Eigen::VectorXd::Zero(c);
  ma_ = Eigen::MatrixXd::Zero(c, c);
  ca_ = Eigen::VectorXd::Zero(c);
  if (process_noise_) {
    mb_ = Eigen::MatrixXd::Zero(c, c);
    mc_ = Eigen::MatrixXd::Zero(c, c);
    cb_ = Eigen::VectorXd::Zero(c);
  }
  dlambda_ = Eigen::MatrixXd::Zero(c, c);
  q_ = Eigen::VectorXd::Zero(c);
  ph_ = Eigen::VectorXd::Zero(c);
  ga_ = Eigen::VectorXd::Zero(c);
  gb_ = Eigen::VectorXd::Zero(c);
  tmp_a_ = Eigen::VectorXd::Zero(c);
  tmp_b_ = Eigen::VectorXd::Zero(c);
}

void RetinaFilter::init_band_from_prior(const GaussianPrior& prior) {
  const SplineGrid& g = grid_;
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      const int c = g.index(i, j);
      for (int k = 0; k < band_width_; ++k) {
        const int ii = i + offsets_[static_cast<size_t>(k)].first;
        const int jj = j + offsets_[static_cast<size_t>(k)].second;
        double v = 0.0;
        if (ii >= 0 && ii < g.num_phi() && jj >= 0 && jj < g.num_psi()) {
          v = prior.covariance(c, g.index(ii, jj));
        }
        band_[static_cast<size_t>(c) * static_cast<size_t>(band_width_) + static_cast<size_t>(k)] =
            v;
      }
    }
  }
}

void RetinaFilter::begin_batch(double t_s) {
  for (int k = 0; k < t_; ++k)
    slot_of_[static_cast<size_t>(batch_index_[static_cast<size_t>(k)])] = -1;
  const int t = t_;
  if (t > 0) {
    ma_.topLeftCorner(t, t).setZero();
    ca_.head(t).setZero();
    if (process_noise_) {
      mb_.topLeftCorner(t, t).setZero();
      mc_.topLeftCorner(t, t).setZero();
      cb_.head(t).setZero();
    }
    if (accumulate_information_) {
      dlambda_.topLeftCorner(t, t).setZero();
    }
  }
  t_ = 0;
  base_time_s_ = t_s;
  last_time_s_ = std::max(last_time_s_, t_s);
}

namespace {
// A point may enter a batch only while the batch has reduced its variance by less than this
// share; otherwise the batch is folded first (admit).
constexpr double kMinEntryVarianceShare = 1e-2;
}  // namespace

bool RetinaFilter::fits(const BasisRow& h) const {
  int missing = 0;
  for (int k = 0; k < h.count; ++k) {
    if (slot_of_[static_cast<size_t>(h.index[static_cast<size_t>(k)])] < 0) ++missing;
  }
  return t_ + missing <= capacity_;
}

bool RetinaFilter::admit(const BasisRow& h) {
  const int t_before = t_;
  for (int k = 0; k < h.count; ++k) {
    const int index = h.index[static_cast<size_t>(k)];
    if (slot_of_[static_cast<size_t>(index)] >= 0) continue;
    const int slot = t_;
    double diag = 0.0, mean = 0.0;
    // M, c and the information blocks are zero on a new slot already (cleared at batch start).
    base_entries(index, slot, tmp_a_.data(), &diag, &mean);
    auto y = tmp_a_.head(slot);  // P_b(index, T)
    for (int j = 0; j < slot; ++j) pb_(slot, j) = pb_(j, slot) = y[j];
    pb_(slot, slot) = diag;
    xb_[slot] = mean;
    // The new point's posterior given the batch so far, from the low-rank form: its row of W is
    // [P_b(index, T), 0] (its random-walk increment is independent of the batch's scans).
    //   P(index, T_a) = P_b(index, T_a) - y (M_a P_b(T, T_a) + M_b(:, a)),
    //   P(index, index) = P_b(index, index) + tau q - y M_a y^T,   x(index) = x_b + y c_a.
    const double unreduced =
        diag +
        (process_noise_ ? (last_time_s_ - base_time_s_) * options_.process_noise_mm2_per_s : 0.0);
    double var = unreduced;
    double x = mean;
    if (slot > 0) {
      auto v = tmp_b_.head(slot);
      v.noalias() = ma_.topLeftCorner(slot, slot) * y;  // M_a y^T (M_a symmetric)
      var -= v.dot(y);
      x += y.dot(ca_.head(slot));
      auto cross = ph_.head(slot);
      cross.noalias() = y - pb_.topLeftCorner(slot, slot) * v;
      if (process_noise_) cross.noalias() -= mb_.topLeftCorner(slot, slot).transpose() * y;
      for (int j = 0; j < slot; ++j) pt_(slot, j) = pt_(j, slot) = cross[j];
    }
    pt_(slot, slot) = var;
    xt_[slot] = x;
    batch_index_[static_cast<size_t>(slot)] = index;
    slot_of_[static_cast<size_t>(index)] = slot;
    ++t_;
    // The batch has already told this point most of what it knows (through correlation: the
    // prior's modes couple every point), so var = diag - y M y^T is a difference of nearly
    // equal numbers and the point's row of P_T carries too few digits (it once made P_T
    // indefinite and the mean run off). Take back what this call admitted: the caller folds
    // and admits again from the exact base.
    if (slot > 0 && var < kMinEntryVarianceShare * unreduced) {
      for (int r = t_before; r < t_; ++r)
        slot_of_[static_cast<size_t>(batch_index_[static_cast<size_t>(r)])] = -1;
      t_ = t_before;
      return false;
    }
  }
  return true;
}

void RetinaFilter::admit_or_fold(const BasisRow& h, double t_s) {
  if (admit(h)) return;
  flush(std::max(t_s, last_time_s_));
  admit(h);  // into an empty batch: every entry from the base, exactly
}

ScanInnovation RetinaFilter::update(const BasisRow& h, double z_mm, double t_s, double gate_nis) {
  return update(h, z_mm, t_s, gate_nis, options_.measurement_variance_mm2);
}

ScanInnovation RetinaFilter::update(const BasisRow& h, double z_mm, double t_s, double gate_nis,
                                    double measurement_variance_mm2) {
  ScanInnovation out;
  if (!fits(h)) flush(std::max(t_s, last_time_s_));
  const double now = std::max(t_s, last_time_s_);
  if (process_noise_ && now > last_time_s_ && t_ > 0) {
    pt_.diagonal().head(t_).array() += (now - last_time_s_) * options_.process_noise_mm2_per_s;
  }
  last_time_s_ = now;
  admit_or_fold(h, now);
  const int t = t_;
  const double tau = now - base_time_s_;
  const double r = measurement_variance_mm2;
  int slots[kMaxPatchSize];
  for (int k = 0; k < h.count; ++k)
    slots[k] = slot_of_[static_cast<size_t>(h.index[static_cast<size_t>(k)])];

  // The local filter on T: P_T h^T, S, e.
  auto ph = ph_.head(t);
  ph.setZero();
  double hx = 0.0;
  for (int k = 0; k < h.count; ++k) {
    const double w = h.weight[static_cast<size_t>(k)];
    ph.noalias() += w * pt_.col(slots[k]).head(t);
    hx += w * xt_[slots[k]];
  }
  double hph = 0.0;
  for (int k = 0; k < h.count; ++k) hph += h.weight[static_cast<size_t>(k)] * ph[slots[k]];
  const double s = std::max(hph, 0.0) + r;
  const double e = z_mm - hx;
  out.innovation_mm = e;
  out.variance_mm2 = s;
  out.nis = e * e / (s + options_.gate_extra_variance_mm2);
  if (gate_nis > 0.0 && !(out.nis <= gate_nis)) return out;
  out.accepted = true;
  const double inv_s = 1.0 / s;
  pt_.topLeftCorner(t, t).noalias() -= (inv_s * ph) * ph.transpose();
  xt_.head(t).noalias() += (e * inv_s) * ph;

  // The low-rank form for everything outside T: with r = [P_b(T,T) h; h] and
  // g = [h; tau q h] - M r, M += g g^T / S_w and c += g e / S_w, where S_w = r^T g + R is S as
  // the low-rank form itself gives it (W g = P h^T). S_w equals S exactly, but the form must
  // use its own: with the local filter's S its rounding errors are not damped but grew
  // geometrically (~2x per scan) over a batch whose variances had shrunk, until the points
  // entering the batch made P_T indefinite and a fold turned the mean into NaN.
  auto q = q_.head(t);
  q.setZero();
  for (int k = 0; k < h.count; ++k)
    q.noalias() += h.weight[static_cast<size_t>(k)] * pb_.col(slots[k]).head(t);
  auto ga = ga_.head(t);
  ga.noalias() = -ma_.topLeftCorner(t, t) * q;
  for (int k = 0; k < h.count; ++k) ga[slots[k]] += h.weight[static_cast<size_t>(k)];
  if (process_noise_) {
    auto gb = gb_.head(t);
    gb.noalias() = -mb_.topLeftCorner(t, t).transpose() * q;
    for (int k = 0; k < h.count; ++k) {
      const double w = h.weight[static_cast<size_t>(k)];
      ga.noalias() -= w * mb_.col(slots[k]).head(t);
      gb.noalias() -= w * mc_.col(slots[k]).head(t);
      gb[slots[k]] += tau * options_.process_noise_mm2_per_s * w;
    }
  }
  double s_w = q.dot(ga) + r;
  if (process_noise_) {
    for (int k = 0; k < h.count; ++k) s_w += h.weight[static_cast<size_t>(k)] * gb_[slots[k]];
  }
  const double inv_s_w = 1.0 / s_w;
  if (process_noise_) {
    const auto gb = gb_.head(t);
    mb_.topLeftCorner(t, t).noalias() += (inv_s_w * ga) * gb.transpose();
    mc_.topLeftCorner(t, t).noalias() += (inv_s_w * gb) * gb.transpose();
    cb_.head(t).noalias() += (e * inv_s_w) * gb;
  }
  ma_.topLeftCorner(t, t).noalias() += (inv_s_w * ga) * ga.transpose();
  ca_.head(t).noalias() += (e * inv_s_w) * ga;
  if (accumulate_information_) {
    const double inv_r = 1.0 / r;
    for (int a = 0; a < h.count; ++a) {
      const double wa = h.weight[static_cast<size_t>(a)] * inv_r;
      for (int b = 0; b < h.count; ++b) {
        dlambda_(slots[a], slots[b]) += wa * h.weight[static_cast<size_t>(b)];
      }
    }
  }
  ++scans_accepted_;
  return out;
}

void RetinaFilter::predict(const BasisRow& h, double t_s, double* mean_mm, double* variance_mm2) {
  // A fold here happens at the filter's own time, not at t_s: the prediction must not move the
  // filter's time, or the scans that follow (possibly before t_s) would get process noise for
  // time that had not passed yet. The random walk up to t_s is added to the variance below.
  if (!fits(h)) flush(last_time_s_);
  admit_or_fold(h, last_time_s_);
  const double ahead = std::max(t_s, last_time_s_) - last_time_s_;
  double mean = 0.0, var = 0.0;
  for (int a = 0; a < h.count; ++a) {
    const int sa = slot_of_[static_cast<size_t>(h.index[static_cast<size_t>(a)])];
    const double wa = h.weight[static_cast<size_t>(a)];
    mean += wa * xt_[sa];
    for (int b = 0; b < h.count; ++b) {
      const int sb = slot_of_[static_cast<size_t>(h.index[static_cast<size_t>(b)])];
      var += wa * h.weight[static_cast<size_t>(b)] * pt_(sa, sb);
    }
    if (process_noise_) var += wa * wa * ahead * options_.process_noise_mm2_per_s;
  }
  *mean_mm = mean;
  *variance_mm2 = std::max(var, 0.0);
}

void RetinaFilter::flush(double t_s) {
  const double now = std::max(t_s, last_time_s_);
  if (process_noise_ && t_ > 0 && now > last_time_s_) {
    pt_.diagonal().head(t_).array() += (now - last_time_s_) * options_.process_noise_mm2_per_s;
  }
  last_time_s_ = now;
  if (t_ > 0 || (process_noise_ && now > base_time_s_)) {
    fold(now);
    ++folds_;
  }
  begin_batch(now);
}

}  // namespace vitreo
