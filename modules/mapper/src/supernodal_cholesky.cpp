#include "vitreo/mapper/supernodal_cholesky.hpp"

#include <suitesparse/cholmod.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cassert>
#include <memory>
#include <stdexcept>
#include <string>

#include "blocked_products.hpp"

namespace vitreo {
namespace {

using Eigen::Map;
using Eigen::MatrixXd;
using Eigen::OuterStride;
using StridedMap = Map<MatrixXd, 0, OuterStride<>>;
using ConstStridedMap = Map<const MatrixXd, 0, OuterStride<>>;

// RAII for CHOLMOD's workspace and objects (only used during the symbolic analysis).
struct CholmodSession {
  cholmod_common common;
  cholmod_sparse* matrix = nullptr;
  cholmod_factor* factor = nullptr;
  CholmodSession() { cholmod_start(&common); }
  ~CholmodSession() {
    if (factor) cholmod_free_factor(&factor, &common);
    if (matrix) cholmod_free_sparse(&matrix, &common);
    cholmod_finish(&common);
  }
  CholmodSession(const CholmodSession&) = delete;
  CholmodSession& operator=(const CholmodSession&) = delete;
};

}  // namespace

SupernodalCholesky::SupernodalCholesky(int n, const std::vector<std::vector<int>>& lower_pattern,
                                       Ordering ordering, const std::vector<int>& given_order)
    : n_(n) {
  if (n <= 0 || static_cast<int>(lower_pattern.size()) != n) {
    throw std::invalid_argument("SupernodalCholesky: pattern must have one column per index");
  }
  size_t nnz = 0;
  for (int j = 0; j < n; ++j) {
    const auto& col = lower_pattern[static_cast<size_t>(j)];
    if (std::find(col.begin(), col.end(), j) == col.end()) {
      throw std::invalid_argument("SupernodalCholesky: diagonal entry missing in column " +
                                  std::to_string(j));
    }
    for (int i : col) {
      if (i < j || i >= n) {
        throw std::invalid_argument(
            "SupernodalCholesky: entry outside the lower triangle in "
            "column " +
            std::to_string(j));
      }
    }
    nnz += col.size();
  }

  // Symbolic analysis by CHOLMOD on the pattern.
  CholmodSession cm;
  cm.common.supernodal = CHOLMOD_SUPERNODAL;
  cm.common.nmethods = 1;
  cm.common.postorder = 1;
  cm.common.method[0].ordering = ordering == Ordering::kAmd                ? CHOLMOD_AMD
                                 : ordering == Ordering::kNestedDissection ? CHOLMOD_NESDIS
                                                                           : CHOLMOD_GIVEN;
  cm.matrix = cholmod_allocate_sparse(static_cast<size_t>(n), static_cast<size_t>(n), nnz, 1, 1, -1,
                                      CHOLMOD_PATTERN, &cm.common);
  if (!cm.matrix) throw std::runtime_error("SupernodalCholesky: CHOLMOD allocation failed");
  {
    int* p = static_cast<int*>(cm.matrix->p);
    int* idx = static_cast<int*>(cm.matrix->i);
    size_t k = 0;
    for (int j = 0; j < n; ++j) {
      p[j] = static_cast<int>(k);
      std::vector<int> col = lower_pattern[static_cast<size_t>(j)];
      std::sort(col.begin(), col.end());
      col.erase(std::unique(col.begin(), col.end()), col.end());
      for (int i : col) idx[k++] = i;
    }
    p[n] = static_cast<int>(k);
  }
  std::vector<int> user_perm;
  if (ordering == Ordering::kGiven) {
    if (static_cast<int>(given_order.size()) != n) {
      throw std::invalid_argument("SupernodalCholesky: given ordering has the wrong size");
    }
    user_perm = given_order;
  }
  cm.factor = cholmod_analyze_p(cm.matrix, user_perm.empty() ? nullptr : user_perm.data(), nullptr,
                                0, &cm.common);
  if (!cm.factor || cm.common.status != CHOLMOD_OK || !cm.factor->is_super) {
    throw std::runtime_error("SupernodalCholesky: CHOLMOD symbolic analysis failed");
  }
  const cholmod_factor* L = cm.factor;
  factor_flops_ = cm.common.fl;

  perm_.assign(static_cast<const int*>(L->Perm), static_cast<const int*>(L->Perm) + n);
  iperm_.assign(static_cast<size_t>(n), -1);
  for (int k = 0; k < n; ++k) iperm_[static_cast<size_t>(perm_[static_cast<size_t>(k)])] = k;
  const int nsuper = static_cast<int>(L->nsuper);
  const int* super = static_cast<const int*>(L->super);
  const int* pi = static_cast<const int*>(L->pi);
  const int* s_rows = static_cast<const int*>(L->s);
  super_first_.assign(super, super + nsuper + 1);
  row_start_.assign(pi, pi + nsuper + 1);
  rows_.assign(s_rows, s_rows + pi[nsuper]);

  super_of_.assign(static_cast<size_t>(n), -1);
  for (int s = 0; s < nsuper; ++s) {
    for (int k = super_first_[static_cast<size_t>(s)]; k < super_first_[static_cast<size_t>(s) + 1];
         ++k) {
      super_of_[static_cast<size_t>(k)] = s;
    }
  }
  parent_.assign(static_cast<size_t>(nsuper), -1);
  lx_start_.assign(static_cast<size_t>(nsuper) + 1, 0);
  ux_start_.assign(static_cast<size_t>(nsuper) + 1, 0);
  for (int s = 0; s < nsuper; ++s) {
    const int nc = ncols(s), nr = nrows(s);
    for (int k = 0; k < nc; ++k) {
      if (rows(s)[k] != super_first_[static_cast<size_t>(s)] + k) {
        throw std::runtime_error("SupernodalCholesky: unexpected supernode layout");
      }
    }
    for (int r = nc + 1; r < nr; ++r) {
      if (rows(s)[r] <= rows(s)[r - 1]) {
        throw std::runtime_error("SupernodalCholesky: supernode rows not sorted");
      }
    }
    if (nr > nc) parent_[static_cast<size_t>(s)] = super_of_[static_cast<size_t>(rows(s)[nc])];
    lx_start_[static_cast<size_t>(s) + 1] = lx_start_[static_cast<size_t>(s)] + int64_t{nr} * nc;
    ux_start_[static_cast<size_t>(s) + 1] =
        ux_start_[static_cast<size_t>(s)] + int64_t{nr - nc} * (nr - nc);
    max_rows_ = std::max(max_rows_, nr);
    factor_nonzeros_ += int64_t{nr} * nc - int64_t{nc} * (nc - 1) / 2;
  }
  lx_.assign(static_cast<size_t>(lx_start_.back()), 0.0);
  ux_.assign(static_cast<size_t>(ux_start_.back()), 0.0);
  child_start_.assign(static_cast<size_t>(nsuper) + 1, 0);
  for (int s = 0; s < nsuper; ++s) {
    const int p = parent_[static_cast<size_t>(s)];
    if (p >= 0) {
      if (p <= s) throw std::runtime_error("SupernodalCholesky: supernodes not postordered");
      ++child_start_[static_cast<size_t>(p) + 1];
    }
  }
  for (int s = 0; s < nsuper; ++s)
    child_start_[static_cast<size_t>(s) + 1] += child_start_[static_cast<size_t>(s)];
  children_.assign(static_cast<size_t>(child_start_.back()), -1);
  {
    std::vector<int> fill(child_start_.begin(), child_start_.end() - 1);
    for (int s = 0; s < nsuper; ++s) {
      const int p = parent_[static_cast<size_t>(s)];
      if (p >= 0) children_[static_cast<size_t>(fill[static_cast<size_t>(p)]++)] = s;
    }
  }

  // Entries of A: each owned by the supernode of its smaller pivot.
  relpos_.assign(static_cast<size_t>(n), -1);
  std::vector<std::vector<Entry>> by_super(static_cast<size_t>(nsuper));
  std::vector<std::vector<std::pair<int, int>>> keys(static_cast<size_t>(n));
  int slot_count = 0;
  for (int j = 0; j < n; ++j) {
    std::vector<int> col = lower_pattern[static_cast<size_t>(j)];
    std::sort(col.begin(), col.end());
    col.erase(std::unique(col.begin(), col.end()), col.end());
    for (int i : col) {
      const int pi_ = iperm_[static_cast<size_t>(i)], pj = iperm_[static_cast<size_t>(j)];
      const int lo = std::min(pi_, pj), hi = std::max(pi_, pj);
      keys[static_cast<size_t>(lo)].emplace_back(hi, slot_count);
      const int s = super_of_[static_cast<size_t>(lo)];
      by_super[static_cast<size_t>(s)].push_back(
          Entry{hi, lo - super_first_[static_cast<size_t>(s)], slot_count});
      ++slot_count;
    }
  }
  values_.assign(static_cast<size_t>(slot_count), 0.0);
  slot_col_start_.assign(static_cast<size_t>(n) + 1, 0);
  for (int k = 0; k < n; ++k) {
    auto& kk = keys[static_cast<size_t>(k)];
    std::sort(kk.begin(), kk.end());
    slot_col_start_[static_cast<size_t>(k) + 1] =
        slot_col_start_[static_cast<size_t>(k)] + static_cast<int>(kk.size());
    slot_keys_.insert(slot_keys_.end(), kk.begin(), kk.end());
  }
  entry_start_.assign(static_cast<size_t>(nsuper) + 1, 0);
  for (int s = 0; s < nsuper; ++s) {
    const int nr = nrows(s);
    for (int r = 0; r < nr; ++r) relpos_[static_cast<size_t>(rows(s)[r])] = r;
    for (Entry e : by_super[static_cast<size_t>(s)]) {
      const int local = relpos_[static_cast<size_t>(e.row)];
      if (local < 0 || rows(s)[local] != e.row) {
        throw std::runtime_error("SupernodalCholesky: entry of A outside the pattern of L");
      }
      e.row = local;
      entries_.push_back(e);
    }
    for (int r = 0; r < nr; ++r) relpos_[static_cast<size_t>(rows(s)[r])] = -1;
    entry_start_[static_cast<size_t>(s) + 1] = static_cast<int>(entries_.size());
  }
  dirty_.assign(static_cast<size_t>(nsuper), 1);
  front_.assign(static_cast<size_t>(max_rows_) * static_cast<size_t>(max_rows_), 0.0);
  work_.assign(static_cast<size_t>(n) + static_cast<size_t>(max_rows_), 0.0);
}

int SupernodalCholesky::slot(int i, int j) const {
  if (i < 0 || j < 0 || i >= n_ || j >= n_) return -1;
  const int a = iperm_[static_cast<size_t>(i)], b = iperm_[static_cast<size_t>(j)];
  const int lo = std::min(a, b), hi = std::max(a, b);
  const auto first = slot_keys_.begin() + slot_col_start_[static_cast<size_t>(lo)];
  const auto last = slot_keys_.begin() + slot_col_start_[static_cast<size_t>(lo) + 1];
  const auto it = std::lower_bound(first, last, std::make_pair(hi, -1));
  if (it == last || it->first != hi) return -1;
  return it->second;
}

void SupernodalCholesky::mark_changed(int j) {
  assert(j >= 0 && j < n_);
  dirty_[static_cast<size_t>(super_of_[static_cast<size_t>(iperm_[static_cast<size_t>(j)])])] = 1;
}

bool SupernodalCholesky::factor_supernode(int s) {
  const int nc = ncols(s), nr = nrows(s), nu = nr - nc;
  const int* r = rows(s);
  Map<MatrixXd> front(front_.data(), nr, nr);
  for (int c = 0; c < nr; ++c) front.col(c).tail(nr - c).setZero();
  for (int e = entry_start_[static_cast<size_t>(s)]; e < entry_start_[static_cast<size_t>(s) + 1];
       ++e) {
    const Entry& en = entries_[static_cast<size_t>(e)];
    front(en.row, en.col) += values_[static_cast<size_t>(en.slot)];
  }
  for (int k = 0; k < nr; ++k) relpos_[static_cast<size_t>(r[k])] = k;
  for (int ci = child_start_[static_cast<size_t>(s)]; ci < child_start_[static_cast<size_t>(s) + 1];
       ++ci) {
    const int ch = children_[static_cast<size_t>(ci)];
    const int cnc = ncols(ch), cnu = nrows(ch) - cnc;
    const int* crow = rows(ch) + cnc;
    const double* u = update(ch);
    for (int b = 0; b < cnu; ++b) {
      const int lb = relpos_[static_cast<size_t>(crow[b])];
      double* fcol = front_.data() + static_cast<size_t>(lb) * static_cast<size_t>(nr);
      const double* ucol = u + static_cast<size_t>(b) * static_cast<size_t>(cnu);
      for (int a = b; a < cnu; ++a) fcol[relpos_[static_cast<size_t>(crow[a])]] += ucol[a];
    }
  }
  for (int k = 0; k < nr; ++k) relpos_[static_cast<size_t>(r[k])] = -1;

  // Right-looking over the pivot columns in pieces of blocked::kBlockedPiece (at most 64), so
  // that none of Eigen's LLT, triangular solve and rank update takes its blocks from the heap
  // (with large fronts, degree 3 at N = 3600, they did; a partial refactorisation runs inside a
  // fold, which may run inside the per-scan update). The trailing update reaches the update
  // matrix's part of the front too: afterwards that part is F22 - F21 F21^T.
  const int piece = static_cast<int>(blocked::kBlockedPiece);
  for (int k0 = 0; k0 < nc; k0 += piece) {
    const int nk = std::min(piece, nc - k0), k1 = k0 + nk, rest = nr - k1;
    auto a11 = front.block(k0, k0, nk, nk);
    Eigen::LLT<Eigen::Ref<MatrixXd>> llt(a11);
    if (llt.info() != Eigen::Success) return false;
    if (rest == 0) continue;
    auto a21 = front.block(k1, k0, rest, nk);
    for (int r0 = 0; r0 < rest; r0 += piece) {
      auto rows_piece = a21.middleRows(r0, std::min(piece, rest - r0));
      a11.transpose().triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(rows_piece);
    }
    blocked::subtract_lower_product(front.block(k1, k1, rest, rest), a21, a21);
  }
  if (nu > 0) {
    Map<MatrixXd> u(update(s), nu, nu);
    u.triangularView<Eigen::Lower>() = front.bottomRightCorner(nu, nu);
  }
  Map<MatrixXd> l(block(s), nr, nc);
  l = front.leftCols(nc);
  last_flops_ += nc * (nc + 1.0) * (nc + 2.0) / 3.0 + double(nu) * nc * nc + double(nu) * nu * nc;
  return true;
}

bool SupernodalCholesky::factorize() {
  std::fill(dirty_.begin(), dirty_.end(), 1);
  return refactorize_changed();
}

bool SupernodalCholesky::refactorize_changed() {
  last_flops_ = 0.0;
  const int nsuper = num_supernodes();
  // Postorder: a parent's number is larger than its children's, so one ascending pass both
  // propagates dirtiness upwards and recomputes in a valid order.
  for (int s = 0; s < nsuper; ++s) {
    if (!dirty_[static_cast<size_t>(s)]) continue;
    if (!factor_supernode(s)) return false;
    const int p = parent_[static_cast<size_t>(s)];
    if (p >= 0) dirty_[static_cast<size_t>(p)] = 1;
    dirty_[static_cast<size_t>(s)] = 0;
  }
  return true;
}

void SupernodalCholesky::solve(const double* b, double* x) {
  double* u = work_.data();
  for (int k = 0; k < n_; ++k) u[k] = b[perm_[static_cast<size_t>(k)]];
  const int nsuper = num_supernodes();
  double* tmp = front_.data();
  for (int s = 0; s < nsuper; ++s) {
    const int nc = ncols(s), nr = nrows(s), nu = nr - nc;
    ConstStridedMap l(block(s), nr, nc, OuterStride<>(nr));
    Map<Eigen::VectorXd> xs(u + super_first_[static_cast<size_t>(s)], nc);
    l.topRows(nc).triangularView<Eigen::Lower>().solveInPlace(xs);
    if (nu > 0) {
      Map<Eigen::VectorXd> t(tmp, nu);
      t.noalias() = l.bottomRows(nu) * xs;
      const int* r = rows(s) + nc;
      for (int k = 0; k < nu; ++k) u[r[k]] -= tmp[k];
    }
  }
  backward(u, 1);
  for (int k = 0; k < n_; ++k) x[perm_[static_cast<size_t>(k)]] = u[k];
}

void SupernodalCholesky::forward_unit(int i, double* u, int* path, int* path_size) const {
  const int p = iperm_[static_cast<size_t>(i)];
  u[p] = 1.0;
  int count = 0;
  double tmp[512];
  for (int s = super_of_[static_cast<size_t>(p)]; s >= 0; s = parent_[static_cast<size_t>(s)]) {
    path[count++] = s;
    const int nc = ncols(s), nr = nrows(s), nu = nr - nc;
    ConstStridedMap l(block(s), nr, nc, OuterStride<>(nr));
    Map<Eigen::VectorXd> xs(u + super_first_[static_cast<size_t>(s)], nc);
    l.topRows(nc).triangularView<Eigen::Lower>().solveInPlace(xs);
    const int* r = rows(s) + nc;
    // Rows below in chunks so that no workspace is needed beyond the stack buffer.
    for (int k0 = 0; k0 < nu; k0 += 512) {
      const int len = std::min(512, nu - k0);
      Map<Eigen::VectorXd> t(tmp, len);
      t.noalias() = l.block(nc + k0, 0, len, nc) * xs;
      for (int k = 0; k < len; ++k) u[r[k0 + k]] -= tmp[k];
    }
  }
  *path_size = count;
}

void SupernodalCholesky::clear_forward(double* u, const int* path, int path_size) const {
  for (int k = 0; k < path_size; ++k) {
    const int s = path[k];
    std::fill(u + super_first_[static_cast<size_t>(s)],
              u + super_first_[static_cast<size_t>(s) + 1], 0.0);
  }
}

double SupernodalCholesky::dot_on_path(const double* u, const double* v, const int* path,
                                       int path_size) const {
  double sum = 0.0;
  for (int k = 0; k < path_size; ++k) {
    const int s = path[k];
    for (int c = super_first_[static_cast<size_t>(s)]; c < super_first_[static_cast<size_t>(s) + 1];
         ++c) {
      sum += u[c] * v[c];
    }
  }
  return sum;
}

void SupernodalCholesky::reserve_right_hand_sides(int m) {
  const size_t need =
      static_cast<size_t>(n_) + static_cast<size_t>(max_rows_) * static_cast<size_t>(m);
  if (work_.size() < need) work_.resize(need);
}

// Both backward solves work in pieces (blocked_products.hpp): at a large supernode Eigen's own
// triangular solve of m right-hand sides takes its blocks from the heap (~147 KB at the root
// at 1 mm knots and 13 modes, m = 64), and the fold that calls these runs inside the per-scan
// update.
void SupernodalCholesky::backward(double* u, int m) {
  reserve_right_hand_sides(m);         // a no-op once reserved for m
  double* gather = work_.data() + n_;  // after the solve vector used by solve()
  for (int s = num_supernodes() - 1; s >= 0; --s) {
    const int nc = ncols(s), nr = nrows(s), nu = nr - nc;
    ConstStridedMap l(block(s), nr, nc, OuterStride<>(nr));
    StridedMap ys(u + super_first_[static_cast<size_t>(s)], nc, m, OuterStride<>(n_));
    if (nu > 0) {
      const int* r = rows(s) + nc;
      Map<MatrixXd> g(gather, nu, m);
      for (int c = 0; c < m; ++c) {
        const double* col = u + static_cast<size_t>(c) * static_cast<size_t>(n_);
        for (int k = 0; k < nu; ++k) g(k, c) = col[r[k]];
      }
      blocked::subtract_product(ys, l.bottomRows(nu).transpose(), g);
    }
    blocked::solve_lower_transposed_in_place(l.topRows(nc), ys);
  }
}

void SupernodalCholesky::backward_rows(double* u, int m) {
  using RowMap = Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
  reserve_right_hand_sides(m);  // a no-op once reserved for m
  double* gather = work_.data() + n_;
  const size_t width = static_cast<size_t>(m);
  for (int s = num_supernodes() - 1; s >= 0; --s) {
    const int nc = ncols(s), nr = nrows(s), nu = nr - nc;
    ConstStridedMap l(block(s), nr, nc, OuterStride<>(nr));
    RowMap ys(u + static_cast<size_t>(super_first_[static_cast<size_t>(s)]) * width, nc, m);
    if (nu > 0) {
      const int* r = rows(s) + nc;
      for (int k = 0; k < nu; ++k) {
        std::copy(u + static_cast<size_t>(r[k]) * width, u + static_cast<size_t>(r[k] + 1) * width,
                  gather + static_cast<size_t>(k) * width);
      }
      blocked::subtract_product(ys, l.bottomRows(nu).transpose(), RowMap(gather, nu, m));
    }
    blocked::solve_lower_transposed_in_place(l.topRows(nc), ys);
  }
}

}  // namespace vitreo
