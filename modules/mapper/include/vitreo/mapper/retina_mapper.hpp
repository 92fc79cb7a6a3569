#pragma once
// The mapper's logic without any messaging: A-scans in (direction angles and observed range),
// the retina model out. The node (mapper_node.hpp) feeds it from OCT_SCAN through the robot's
// kinematics; vitreo-fit feeds it from a file.
//
// Per A-scan (real-time safe: no allocation, lock or print):
//  - out of range (no retina within range): the retina lies beyond the free depth c at the end
//    of the range. Used (censored_site) only where it is news: c beyond the model's one-sided
//    lower bound there, and at least censor_min_advance_mm deeper than the deepest free depth
//    already used in that knot cell (the same fact seen by hundreds of A-scans is applied
//    once, not hundreds of times, which would make the bound over-confident); otherwise
//    counted, no update;
//  - non-finite, or outside the model's domain: counted as invalid, no update;
//  - otherwise the filter's exact update behind a Mahalanobis gate |e| <= g sqrt(S + rho)
//    (rho: the representation variance, so that what the spline cannot fit is not an outlier);
//    gated scans are counted and change nothing;
//  - the capped NIS min(e^2 / (S + rho), cap) of every gated or accepted scan enters a window;
//    its mean above a threshold flags a suspected patient movement, if the window's scans came
//    within nis_window_max_span_s of each other (a sustained run, not scattered outliers). With
//    movement_reset the model is then re-initialised to the prior widened by a rigid shift of the
//    eye (movement_shift_sigma_mm per axis) and local uncertainty: its band holds the moved eye, so
//    the model is consistent again at once and re-converges from the new scans; the global
//    modes come back within a few hundred scans, local detail where it is scanned again
//    (docs/retina_model.md, "Bad data").
//  - should rounding cost the filter its positive definite matrix (FilterBreakdown: seen only with
//    a measurement sigma many orders below the sensor's), the filter restarts from the prior
//    and the scan is lost; counted in filter_restarts. Left as it was, the half-folded filter
//    threw on every later scan and flush, and the node published no model again.

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "vitreo/core/config/mapper_config.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/mapper/priors.hpp"
#include "vitreo/mapper/retina_filter.hpp"
#include "vitreo/retina_model_t.hpp"

namespace vitreo {

struct MapperCounters {
  int64_t used = 0;          // updated the model
  int64_t out_of_range = 0;  // no retina within range (censored ones included)
  int64_t censored = 0;      // of those, used as "the retina lies beyond the free depth"
  int64_t gated = 0;         // rejected by the innovation gate
  int64_t invalid = 0;       // non-finite or outside the model's domain
  int64_t movement_resets = 0;
  int64_t filter_restarts = 0;  // from the prior after a FilterBreakdown (the scan lost)
};

enum class ScanOutcome { kUsed, kOutOfRange, kCensored, kGated, kInvalid, kFilterRestarted };

class RetinaMapper {
 public:
  /// confidence: of the published band (two-sided multiplier for the paper prior and the
  /// representation variance). seed: the configuration's seed (anatomical prior samples).
  /// Throws config::Error-free std::invalid_argument on an inconsistent configuration.
  RetinaMapper(const MapperConfig& config, const SplineGrid& grid, double confidence,
               uint64_t seed);
  ~RetinaMapper();

  /// One A-scan in range, observing the retina at r_mm along direction (phi, psi) at robot time
  /// t_s (non-decreasing).
  ScanOutcome add_scan(double t_s, double phi_rad, double psi_rad, double r_mm);
  /// One A-scan that saw no retina within range, whose range ended at free_mm along direction
  /// (phi, psi): kCensored if it updated the model, else kOutOfRange (or kInvalid).
  ScanOutcome add_out_of_range(double t_s, double phi_rad, double psi_rad, double free_mm);
  /// One A-scan that saw no retina within range, where its ray is not known: counted only.
  void add_out_of_range() { ++counters_.out_of_range; }
  /// Counts an A-scan rejected before it reached add_scan (non-finite pose, bad range).
  void add_invalid() { ++counters_.invalid; }

  /// Folds everything seen into the model at robot time t_s (the model's time).
  void flush(double t_s);
  /// After flush: the model as subscribers see it.
  RetinaModel model() const;
  /// After flush: fills geometry, control points, band and representation variance of msg
  /// (identity fields are the caller's). Reuses msg's vectors (no allocation once sized).
  void fill_message(vitreo::retina_model_t* msg) const;

  const SplineGrid& grid() const { return grid_; }
  const MapperCounters& counters() const { return counters_; }
  const RetinaFilter& filter() const { return *filter_; }
  const GaussianPrior& prior() const { return prior_; }
  double representation_variance_mm2() const { return representation_variance_; }
  double nis_window_mean() const;
  bool movement_suspected() const { return movement_suspected_; }
  int64_t scans_since_reset() const { return scans_since_reset_; }

 private:
  void reset_after_movement(double t_s);
  // Runs `operation` on the filter: true, or false after a FilterBreakdown, once the filter has
  // restarted from the prior (counted).
  template <typename FilterOperation>
  bool survives_breakdown(double t_s, FilterOperation&& operation);
  // The filter from `prior` at t_s, with every record of what the scans had taught it cleared.
  void restart_from(const GaussianPrior& prior, double t_s);

  MapperConfig config_;
  SplineGrid grid_;
  // Of the published band: CovarianceBand(grid_).width(), kept (a band per publication allocated).
  int band_width_ = 0;
  double representation_variance_ = 0.0;
  double gate_nis_ = 0.0;
  double lower_bound_sigmas_ = 0.0;  // one-sided multiplier of the safety bound
  // Per knot cell, the deepest free depth used so far (censored scans); -inf: none.
  std::vector<double> censored_free_mm_;
  GaussianPrior prior_;
  GaussianPrior reset_prior_;  // the prior plus shift modes and local uncertainty
  std::unique_ptr<RetinaFilter> filter_;
  MapperCounters counters_;
  std::vector<double> nis_window_;
  std::vector<double> nis_time_s_;  // robot time of each window entry
  size_t nis_next_ = 0, nis_count_ = 0;
  double nis_sum_ = 0.0;
  bool movement_suspected_ = false;
  double last_reset_s_ = -1e300;
  int64_t scans_since_reset_ = 0;
};

}  // namespace vitreo
