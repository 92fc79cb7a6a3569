#include "vitreo/mapper/retina_mapper.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "vitreo/core/geometry.hpp"
#include "vitreo/mapper/censored_scan.hpp"
#include "vitreo/mapper/covariance_filter.hpp"
#include "vitreo/mapper/information_filter.hpp"

namespace vitreo {

RetinaMapper::RetinaMapper(const MapperConfig& config, const SplineGrid& grid, double confidence,
                           uint64_t seed)
    : config_(config), grid_(grid), band_width_(CovarianceBand(grid).width()) {
  const double k2 = sigma_multiplier(confidence, BoundSide::kTwoSided);
  representation_variance_ = vitreo::representation_variance_mm2(config.representation, grid.degree,
                                                                 config.knot_spacing_mm, k2);
  gate_nis_ = config.gate_sigma * config.gate_sigma;
  lower_bound_sigmas_ = sigma_multiplier(confidence, BoundSide::kOneSided);
  censored_free_mm_.assign(static_cast<size_t>(grid.intervals_phi) * grid.intervals_psi,
                           -std::numeric_limits<double>::infinity());
  if (config.prior == "paper") {
    prior_ = paper_prior(grid, config.paper_prior_radius_mm, k2);
  } else {
    prior_ = anatomical_prior(grid, config.anatomical, seed);
  }
  // The movement reset's prior: the prior itself widened by a rigid shift of the eye (the entry
  // no longer lies on the globe) and extra local uncertainty. It holds the moved eye whatever
  // the model had learnt, so the model is consistent again at once.
  const GaussianPrior shift = shifted_surface_prior(
      grid, prior_.mean_mm, config.movement_shift_sigma_mm, config.movement_local_sigma_mm);
  reset_prior_ = prior_;
  reset_prior_.modes_mm.resize(grid.size(), prior_.num_modes() + shift.num_modes());
  if (prior_.num_modes() > 0) reset_prior_.modes_mm.leftCols(prior_.num_modes()) = prior_.modes_mm;
  reset_prior_.modes_mm.rightCols(shift.num_modes()) = shift.modes_mm;
  reset_prior_.diagonal_mm2 += shift.diagonal_mm2;
  FilterOptions options;
  options.measurement_variance_mm2 = config.measurement_sigma_mm * config.measurement_sigma_mm;
  options.process_noise_mm2_per_s = config.process_noise_mm2_per_s;
  options.batch_capacity = config.batch_capacity;
  options.gate_extra_variance_mm2 = representation_variance_;
  if (options.process_noise_mm2_per_s > 0.0) {
    if (grid.size() > config.max_dense_control_points) {
      throw std::invalid_argument(
          "mapper.process_noise_mm2_per_s > 0 needs the dense covariance form, limited to "
          "mapper.max_dense_control_points = " +
          std::to_string(config.max_dense_control_points) + " control points; this grid has " +
          std::to_string(grid.size()) +
          " (widen the knots, mapper.knot_spacing_mm or vitreo-fit's --spacing-mm, raise "
          "mapper.max_dense_control_points, or set the process noise to 0)");
    }
    filter_ = std::make_unique<DenseCovarianceFilter>(grid, options, prior_);
  } else {
    filter_ = std::make_unique<InformationFilter>(grid, options, prior_, reset_prior_.num_modes());
  }
  nis_window_.assign(static_cast<size_t>(config.nis_window_scans), 0.0);
  nis_time_s_.assign(static_cast<size_t>(config.nis_window_scans), 0.0);
}

RetinaMapper::~RetinaMapper() = default;

template <typename FilterOperation>
bool RetinaMapper::survives_breakdown(double t_s, FilterOperation&& operation) {
  try {
    operation();
    return true;
  } catch (const FilterBreakdown&) {
    // Nothing suggests the eye moved: the prior itself holds it.
    restart_from(prior_, t_s);
    ++counters_.filter_restarts;
    return false;
  }
}

ScanOutcome RetinaMapper::add_scan(double t_s, double phi_rad, double psi_rad, double r_mm) {
  if (!std::isfinite(t_s) || !std::isfinite(phi_rad) || !std::isfinite(psi_rad) ||
      !std::isfinite(r_mm) || !grid_.contains(phi_rad, psi_rad)) {
    ++counters_.invalid;
    return ScanOutcome::kInvalid;
  }
  const BasisRow h = basis_row(grid_, phi_rad, psi_rad);
  ScanInnovation in;
  if (!survives_breakdown(t_s, [&] { in = filter_->update(h, r_mm, t_s, gate_nis_); })) {
    return ScanOutcome::kFilterRestarted;
  }
  // Movement detector: window of capped NIS over every scan that reached the gate.
  const double capped = std::min(in.nis, config_.nis_cap);
  if (nis_count_ == nis_window_.size()) nis_sum_ -= nis_window_[nis_next_];
  nis_window_[nis_next_] = capped;
  nis_time_s_[nis_next_] = t_s;
  nis_sum_ += capped;
  nis_next_ = (nis_next_ + 1) % nis_window_.size();
  nis_count_ = std::min(nis_count_ + 1, nis_window_.size());
  ++scans_since_reset_;
  // nis_next_ now indexes the oldest entry of a full window.
  const bool sustained = nis_count_ == nis_window_.size() &&
                         t_s - nis_time_s_[nis_next_] <= config_.nis_window_max_span_s;
  movement_suspected_ = sustained && nis_window_mean() > config_.movement_nis_threshold;
  if (movement_suspected_ && config_.movement_reset &&
      t_s - last_reset_s_ >= config_.movement_holdoff_s) {
    reset_after_movement(t_s);
  }
  if (in.accepted) {
    ++counters_.used;
    return ScanOutcome::kUsed;
  }
  ++counters_.gated;
  return ScanOutcome::kGated;
}

ScanOutcome RetinaMapper::add_out_of_range(double t_s, double phi_rad, double psi_rad,
                                           double free_mm) {
  if (!std::isfinite(t_s) || !std::isfinite(phi_rad) || !std::isfinite(psi_rad) ||
      !std::isfinite(free_mm) || !grid_.contains(phi_rad, psi_rad)) {
    ++counters_.invalid;
    return ScanOutcome::kInvalid;
  }
  ++counters_.out_of_range;
  if (!config_.censor_out_of_range) return ScanOutcome::kOutOfRange;
  const BasisRow h = basis_row(grid_, phi_rad, psi_rad);
  double& deepest_used_mm = censored_free_mm_[static_cast<size_t>(
      std::min(h.first_phi, grid_.intervals_phi - 1) * grid_.intervals_psi +
      std::min(h.first_psi, grid_.intervals_psi - 1))];
  if (free_mm < deepest_used_mm + config_.censor_min_advance_mm) return ScanOutcome::kOutOfRange;
  double mean_mm = 0.0, variance_mm2 = 0.0;
  if (!survives_breakdown(t_s, [&] { filter_->predict(h, t_s, &mean_mm, &variance_mm2); })) {
    return ScanOutcome::kFilterRestarted;
  }
  // Already known: the safety bound lies beyond the free depth.
  if (mean_mm - lower_bound_sigmas_ * std::sqrt(variance_mm2 + representation_variance_) >=
      free_mm) {
    return ScanOutcome::kOutOfRange;
  }
  const CensoredSite site =
      censored_site(mean_mm, variance_mm2, free_mm,
                    representation_variance_ + filter_->options().measurement_variance_mm2);
  deepest_used_mm = free_mm;
  if (!site.informative) return ScanOutcome::kOutOfRange;
  if (!survives_breakdown(
          t_s, [&] { filter_->update(h, site.value_mm, t_s, 0.0, site.variance_mm2); })) {
    return ScanOutcome::kFilterRestarted;
  }
  ++counters_.censored;
  return ScanOutcome::kCensored;
}

double RetinaMapper::nis_window_mean() const {
  return nis_count_ == 0 ? 0.0 : nis_sum_ / static_cast<double>(nis_count_);
}

void RetinaMapper::reset_after_movement(double t_s) {
  // What was free before the eye moved is not known to be free now.
  restart_from(reset_prior_, t_s);
  ++counters_.movement_resets;
  last_reset_s_ = t_s;
}

void RetinaMapper::restart_from(const GaussianPrior& prior, double t_s) {
  filter_->reset(prior, t_s);
  // Free depths the filter no longer knows are news again.
  std::fill(censored_free_mm_.begin(), censored_free_mm_.end(),
            -std::numeric_limits<double>::infinity());
  scans_since_reset_ = 0;
  // The window restarts: the flag clears only if the new scans agree with the new model.
  nis_next_ = nis_count_ = 0;
  nis_sum_ = 0.0;
}

void RetinaMapper::flush(double t_s) {
  survives_breakdown(t_s, [&] { filter_->flush(t_s); });
}

RetinaModel RetinaMapper::model() const {
  return RetinaModel(BsplineSurface(grid_, filter_->control_points()), filter_->covariance_band(),
                     representation_variance_);
}

void RetinaMapper::fill_message(vitreo::retina_model_t* msg) const {
  fill_model_message(grid_, filter_->control_points().data(), band_width_,
                     filter_->covariance_band(), representation_variance_, msg);
}

}  // namespace vitreo
