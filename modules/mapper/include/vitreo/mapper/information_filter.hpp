#pragma once
// The exact retina filter for a static retina (q = 0) in information form.
//
// With the prior written with explicit mode states a ~ N(0, I),
//   x = m + U a + e,  e ~ N(0, D),
// the joint information matrix of (x, a) is
//   Lambda0 = [ D^-1        -D^-1 U          ]
//             [ -U^T D^-1   I + U^T D^-1 U   ],
// sparse apart from k dense rows. Every A-scan adds h^T h / R, which only couples control points
// that share a patch, so Lambda keeps a fixed pattern: the band of the spline plus the border.
// A SupernodalCholesky of Lambda is the base of every batch:
//  - while scanning, P_b(i, j) for the control points of the batch are dot products of forward
//    solves u = L^-1 e_i, which only touch the path from i's supernode to the root;
//  - a fold computes Y = P_b(:, T) by one blocked backward solve, updates the published band by
//    the exact low-rank change band(P) -= band(Y M Y^T) (among T: the local filter's covariance),
//    moves the mean by Y c (among T: the local filter's mean), adds the batch's information to
//    Lambda and refactorises only the supernodes the batch touched and their ancestors.
// The mean is carried in covariance form, as the dense filter does, rather than solved from
// the information vector: Lambda's condition number (prior 1/P0 against thousands of scans
// of 1/R) would cost digits that the oracle keeps.

#include <memory>

#include "vitreo/mapper/retina_filter.hpp"
#include "vitreo/mapper/supernodal_cholesky.hpp"

namespace vitreo {

class InformationFilter final : public RetinaFilter {
 public:
  /// max_modes: the largest number of prior modes reset() will be given (the pattern keeps that
  /// many border rows; a prior with fewer modes is padded with zero modes).
  /// Throws std::invalid_argument if options ask for process noise (use DenseCovarianceFilter).
  InformationFilter(
      const SplineGrid& grid, const FilterOptions& options, const GaussianPrior& prior,
      int max_modes = -1,
      SupernodalCholesky::Ordering ordering = SupernodalCholesky::Ordering::kNestedDissection);

  void reset(const GaussianPrior& prior, double t_s) override;

  const SupernodalCholesky& factor() const { return *chol_; }

 protected:
  void base_entries(int index, int slot, double* base_cov_row, double* diag, double* mean) override;
  void fold(double t_s) override;

 private:
  int n_control_ = 0;
  int num_modes_ = 0;
  std::unique_ptr<SupernodalCholesky> chol_;
  // n x capacity: u = L^-1 e_i of each slot, pivot order; non-zero only on the slot's path,
  // which base_entries clears before the slot's next solve.
  std::vector<double> forward_;
  std::vector<int> paths_;  // capacity x nsuper: supernode path of each slot
  std::vector<int> path_size_;
  std::vector<double> y_rows_, w_rows_;  // n x capacity row-major: Y = P_b(:, T) and Y M
  std::vector<int> band_neighbor_;       // N * band_width: neighbour control point or -1
};

}  // namespace vitreo
