#pragma once
// Sparse Cholesky A = L L^T of a symmetric positive definite matrix with a fixed sparsity
// pattern, built for repeated refactorisation after changes in a few columns.
//
// The symbolic analysis (fill-reducing ordering, supernodes, row structure of L) comes from
// CHOLMOD once, at construction. The numeric factorisation is our own multifrontal one over
// those supernodes: each supernode s assembles its frontal matrix from the columns of A it owns
// plus the update matrices of its children, factorises the pivot block densely and leaves its
// own update matrix, which is kept. When only a few columns of A change, only the supernodes
// owning them and their ancestors in the supernodal elimination tree are recomputed; every other
// update matrix is reused (refactorize_changed). With a nested-dissection-like ordering that is
// one root-to-leaf path per changed area, a small fraction of a full factorisation.
//
// Index spaces: the public interface speaks the caller's indices (0 .. n-1). Internally the
// factor is of P A P^T; `perm()` maps a pivot position to the caller's index.
//
// Not thread-safe. After construction no method allocates (the backward solves: once
// reserve_right_hand_sides has been called for their width).

#include <Eigen/Core>
#include <cstdint>
#include <utility>
#include <vector>

namespace vitreo {

class SupernodalCholesky {
 public:
  /// Ordering used for the symbolic analysis.
  enum class Ordering { kAmd, kNestedDissection, kGiven };

  /// pattern: the lower triangle of A by column in the caller's indices, every (i, j) with
  /// i >= j that may ever be non-zero (the diagonal must be present). given_order: with
  /// Ordering::kGiven, the caller's index of each pivot in elimination order.
  /// Throws std::invalid_argument on a bad pattern, std::runtime_error if CHOLMOD fails.
  SupernodalCholesky(int n, const std::vector<std::vector<int>>& lower_pattern,
                     Ordering ordering = Ordering::kAmd, const std::vector<int>& given_order = {});

  int size() const { return n_; }
  int64_t factor_nonzeros() const { return factor_nonzeros_; }
  double factor_flops() const { return factor_flops_; }
  int num_supernodes() const { return static_cast<int>(super_first_.size()) - 1; }

  /// Storage slot of A(i, j) (either order), or -1 if (i, j) is not in the pattern.
  int slot(int i, int j) const;
  /// The values of A, one per pattern entry, addressed by slot().
  std::vector<double>& values() { return values_; }
  const std::vector<double>& values() const { return values_; }

  /// Declares that column j (caller's index) of A changed since the last factorisation.
  void mark_changed(int j);

  /// Full numeric factorisation. False if A is not (numerically) positive definite.
  bool factorize();
  /// Recomputes only the supernodes owning columns marked changed and their ancestors.
  bool refactorize_changed();
  /// Flops of the last (partial) factorisation.
  double last_factor_flops() const { return last_flops_; }

  /// Solves A x = b (caller's indices). b and x may alias. Uses internal workspace.
  void solve(const double* b, double* x);

  /// Forward solve with a unit right-hand side: u = L^-1 P e_i, written into the pivot-ordered
  /// dense vector u (size n, all zero on entry except where a previous call left values: the
  /// caller clears them with clear_forward). Only supernodes on the path from i's supernode to
  /// the root are touched; they are returned in *path (ascending) and *path_size.
  /// Then (A^-1)(i, j) = u_i . u_j over the union of both paths.
  void forward_unit(int i, double* u, int* path, int* path_size) const;
  /// Zeroes u on the given path.
  void clear_forward(double* u, const int* path, int path_size) const;
  /// Dot product of two forward solutions, summed over the columns of the supernodes on path.
  double dot_on_path(const double* u, const double* v, const int* path, int path_size) const;

  /// Sizes the workspace of the backward solves for up to m right-hand sides (they allocate on
  /// a first call with more than reserved; reserve at set-up to keep them allocation-free).
  void reserve_right_hand_sides(int m);
  /// Backward solve Y = P^T L^-T U for m right-hand sides: u is pivot-ordered (n x m,
  /// column-major, leading dimension n) and is overwritten by the pivot-ordered result.
  void backward(double* u, int m);
  /// The same with the right-hand sides stored by rows: u is pivot-ordered n x m row-major (the
  /// m values of pivot k at u[k * m]), which keeps the gathers of a supernode's rows contiguous.
  void backward_rows(double* u, int m);

  /// Caller's index of pivot k, and pivot position of caller's index i.
  int perm(int k) const { return perm_[static_cast<size_t>(k)]; }
  int pivot_of(int i) const { return iperm_[static_cast<size_t>(i)]; }
  /// Longest column count of any supernode (for workspace sizing by callers).
  int max_rows() const { return max_rows_; }

 private:
  struct Entry {
    int row;   // local row within the supernode
    int col;   // local column
    int slot;  // into values_
  };
  bool factor_supernode(int s);
  int ncols(int s) const {
    return super_first_[static_cast<size_t>(s) + 1] - super_first_[static_cast<size_t>(s)];
  }
  int nrows(int s) const {
    return row_start_[static_cast<size_t>(s) + 1] - row_start_[static_cast<size_t>(s)];
  }
  const int* rows(int s) const { return rows_.data() + row_start_[static_cast<size_t>(s)]; }
  double* block(int s) { return lx_.data() + lx_start_[static_cast<size_t>(s)]; }
  const double* block(int s) const { return lx_.data() + lx_start_[static_cast<size_t>(s)]; }
  double* update(int s) { return ux_.data() + ux_start_[static_cast<size_t>(s)]; }

  int n_ = 0;
  std::vector<int> perm_, iperm_;
  std::vector<int> super_first_;  // nsuper + 1: first pivot of each supernode
  std::vector<int> row_start_;    // nsuper + 1: into rows_
  std::vector<int> rows_;         // pivot-ordered row indices per supernode (its columns first)
  std::vector<int64_t> lx_start_, ux_start_;
  std::vector<double> lx_;   // per supernode: nrows x ncols column-major block of L
  std::vector<double> ux_;   // per supernode: (nrows - ncols)^2 update matrix (lower part used)
  std::vector<int> parent_;  // supernode parent, -1 at a root
  std::vector<int> child_start_, children_;
  std::vector<int> super_of_;        // pivot -> supernode
  std::vector<int> entry_start_;     // nsuper + 1: into entries_
  std::vector<Entry> entries_;       // the entries of A each supernode assembles
  std::vector<int> slot_col_start_;  // caller's column j (as the smaller pivot) -> slot search
  std::vector<std::pair<int, int>> slot_keys_;  // (other pivot, slot) sorted per pivot column
  std::vector<double> values_;
  std::vector<char> dirty_;
  std::vector<int> relpos_;    // workspace: pivot -> local row in the current front
  std::vector<double> front_;  // workspace: largest frontal matrix
  std::vector<double> work_;   // workspace for solves
  int max_rows_ = 0;
  int64_t factor_nonzeros_ = 0;
  double factor_flops_ = 0.0, last_flops_ = 0.0;
};

}  // namespace vitreo
