#pragma once
// The recursive fit of the retina model: a Kalman filter whose state is the control points of
// the B-spline surface r(phi, psi) (docs/retina_model.md).
//
//   prior      x ~ N(m, P0),  P0 = D + U U^T  (D diagonal, U = N x k prior modes, k >= 0)
//   process    x(t + dt) = x(t) + w,  w ~ N(0, q dt I)            (eq. 23, per second)
//   A-scan     z = h x + v,  v ~ N(0, R),  h = the sparse basis row at (phi, psi)
//
// Every implementation computes exactly the sequential Kalman filter of eqs. 14-18 (with
// K = P h^T S^-1): the innovation e = z - h x and its variance S = h P h^T + R of each scan are
// those of the plain dense filter given every earlier accepted scan, so gating decisions are the
// same, and after flush() the mean and the covariance band equal the dense filter's.
//
// How: scans are processed in batches. A batch starts from a base (mean x_b and covariance P_b
// at robot time t_b) and touches the set T of control points of its scans. Within the batch
//  - the marginal of x_T is tracked by a small dense Kalman filter (P_T, x_T): it is exactly
//    the full filter restricted to T, because scans only observe T and Q is diagonal; it gives
//    each scan's innovation and variance with the oracle's own numerics;
//  - the effect on everything else is kept in the exact low-rank form
//      P(t) = P_b + (t - t_b) q I - W M W^T,   W = [P_b(:, T), I(:, T)],   x(t) = x_b + W c,
//    (the I(:, T) half only when q > 0: the random-walk increments of T since t_b).
// A scan costs O(|T|^2) whatever N is, and only P_b(T, T) is needed while scanning. flush()
// folds the batch into the base (information form for q = 0, dense covariance form for q > 0):
// entries among T come from (P_T, x_T), the rest from the low-rank form, whose subtraction only
// cancels mildly there (the large variance reductions happen inside T).

#include <Eigen/Core>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/bspline.hpp"

namespace vitreo {

/// Gaussian prior over the control points: mean m and covariance D + U U^T.
struct GaussianPrior {
  Eigen::VectorXd mean_mm;       // N
  Eigen::VectorXd diagonal_mm2;  // N, each > 0
  Eigen::MatrixXd modes_mm;      // N x k (k may be 0)

  int size() const { return static_cast<int>(mean_mm.size()); }
  int num_modes() const { return static_cast<int>(modes_mm.cols()); }
  /// P0(a, b).
  double covariance(int a, int b) const {
    double v = a == b ? diagonal_mm2[a] : 0.0;
    if (modes_mm.cols() > 0) v += modes_mm.row(a).dot(modes_mm.row(b));
    return v;
  }
  /// Empty if consistent with n control points, else what is wrong.
  std::string validate(int n) const;
};

struct FilterOptions {
  double measurement_variance_mm2 = 0.000488;  // R (the paper's 22.1 um combined noise)
  double process_noise_mm2_per_s = 0.0;        // q of eq. 23, per control point
  int batch_capacity = 64;  // control points a batch may touch before it is folded
  // Added to S for the gate and the reported NIS only (not to the gain): the representation
  // variance, so that what the spline cannot fit is not mistaken for outliers.
  double gate_extra_variance_mm2 = 0.0;
};

/// Thrown by update, predict and flush when rounding has cost the filter its positive definite
/// matrix (possible only with a measurement variance many orders below the prior's). The filter is
/// then unusable until reset(): its batch may be half folded.
class FilterBreakdown : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Outcome of one A-scan.
struct ScanInnovation {
  double innovation_mm = 0.0;  // z - h x (prediction from every earlier accepted scan)
  double variance_mm2 = 0.0;   // S = h P h^T + R
  double nis = 0.0;            // e^2 / (S + gate_extra_variance)
  bool accepted = false;       // false: rejected by the gate, state unchanged
};

class RetinaFilter {
 public:
  virtual ~RetinaFilter() = default;

  const SplineGrid& grid() const { return grid_; }
  const FilterOptions& options() const { return options_; }

  /// Processes one A-scan observing z_mm through basis row h at robot time t_s (non-decreasing).
  /// With gate_nis > 0 a scan whose NIS e^2 / S exceeds it is rejected and changes nothing.
  /// Folds the current batch first if h would overflow it.
  ScanInnovation update(const BasisRow& h, double z_mm, double t_s, double gate_nis);
  /// The same with a measurement variance of its own instead of the configured R (a
  /// pseudo-measurement, e.g. the Gaussian site of a censored scan).
  ScanInnovation update(const BasisRow& h, double z_mm, double t_s, double gate_nis,
                        double measurement_variance_mm2);
  /// Predictive mean h x and variance h P h^T (no R) at h, time t_s, given every accepted scan.
  void predict(const BasisRow& h, double t_s, double* mean_mm, double* variance_mm2);

  /// Folds everything into the base at time t_s (>= the last scan time); afterwards
  /// control_points() and covariance_band() describe the model at t_s.
  void flush(double t_s);
  const Eigen::VectorXd& control_points() const { return mean_; }
  const std::vector<double>& covariance_band() const { return band_; }

  /// Restarts from a prior at time t_s (same number of control points; at most the number of
  /// modes the filter was built for).
  virtual void reset(const GaussianPrior& prior, double t_s) = 0;

  int64_t scans_accepted() const { return scans_accepted_; }
  int64_t folds() const { return folds_; }
  /// Control points touched by the current batch.
  int batch_size() const { return t_; }

 protected:
  RetinaFilter(const SplineGrid& grid, const FilterOptions& options);

  // The base covariance P_b(i, j) and mean x_b(i) for a control point entering the batch:
  // fill base_cov_row[k] = P_b(index, T_k) for every slot k < t_ (already in the batch) and
  // return P_b(index, index) in *diag.
  virtual void base_entries(int index, int slot, double* base_cov_row, double* diag,
                            double* mean) = 0;
  // Folds the batch (slots 0 .. t_ - 1 with M, c) into the base at time t_s and recomputes
  // mean_ and band_.
  virtual void fold(double t_s) = 0;

  void begin_batch(double t_s);
  void init_band_from_prior(const GaussianPrior& prior);
  int batch_index(int slot) const { return batch_index_[static_cast<size_t>(slot)]; }

  SplineGrid grid_;
  FilterOptions options_;
  bool process_noise_ = false;
  bool accumulate_information_ = false;  // keep dlambda_ (information form)
  int capacity_ = 0;
  int band_width_ = 0;
  std::vector<std::pair<int, int>> offsets_;  // CovarianceBand order

  // Base state (after the last fold).
  Eigen::VectorXd mean_;      // N control points
  std::vector<double> band_;  // N * band_width
  double base_time_s_ = 0.0;

  // Batch state. Slots 0 .. t_ - 1 hold the control points of T.
  int t_ = 0;
  std::vector<int> batch_index_;  // slot -> control point
  std::vector<int> slot_of_;      // control point -> slot or -1
  Eigen::MatrixXd pb_;            // P_b(T, T), capacity^2
  Eigen::VectorXd xb_;            // x_b(T)
  Eigen::MatrixXd pt_;            // P(T, T) now (posterior, at last_time_s_)
  Eigen::VectorXd xt_;            // x(T) now
  Eigen::MatrixXd ma_, mb_, mc_;  // blocks of M: (Y, Y), (Y, I), (I, I)
  Eigen::VectorXd ca_, cb_;       // blocks of c
  Eigen::MatrixXd dlambda_;       // accepted information h^T h / R on T (information form)
  double last_time_s_ = 0.0;
  int64_t scans_accepted_ = 0;
  int64_t folds_ = 0;

 private:
  bool fits(const BasisRow& h) const;
  // Enters h's control points into the batch; false (and nothing entered) if the batch has
  // already reduced one's variance so much that its posterior would lose its digits.
  bool admit(const BasisRow& h);
  // admit, folding the batch first (at t_s) when it refuses.
  void admit_or_fold(const BasisRow& h, double t_s);
  // Dense scratch for one scan (capacity each).
  Eigen::VectorXd q_, ph_, ga_, gb_, tmp_a_, tmp_b_;
};

}  // namespace vitreo
