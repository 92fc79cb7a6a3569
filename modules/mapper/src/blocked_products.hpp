#pragma once
// Dense products and triangular solves in pieces that Eigen never takes from the heap.
//
// Eigen packs the operands of a matrix product, a triangular solve or a triangular product into
// blocks it declares on the stack up to EIGEN_STACK_ALLOCATION_LIMIT (128 KB) and takes from
// the heap beyond. Those blocks are chosen by a cache heuristic but never exceed the operands
// (a block is depth x rows of the left operand or depth x columns of the right one), so pieces
// of at most kBlockedPiece in depth and kBlockedArea / depth in rows and columns (64 KB per
// block) never allocate, whatever the cache sizes. The fold runs inside the per-scan update,
// which must not allocate (DEVELOPERS.md).
//
// Private to the mapper's sources.

#include <Eigen/Core>
#include <algorithm>
#include <utility>

namespace vitreo {
namespace blocked {

constexpr Eigen::Index kBlockedPiece = 64;       // depth; and every side of a triangular solve
constexpr Eigen::Index kBlockedArea = 64 * 128;  // doubles: rows (or columns) x depth

/// Rows or columns of a piece of a product of the given depth piece (a multiple of 8).
inline Eigen::Index side_for_depth(Eigen::Index depth_piece) {
  return std::max<Eigen::Index>(8, (kBlockedArea / std::max<Eigen::Index>(depth_piece, 1)) / 8 * 8);
}

/// c += a * b, or c -= a * b with `subtract`, in pieces (c, a and b must not overlap).
template <typename C, typename A, typename B>
void accumulate_product(C&& c, const A& a, const B& b, bool subtract) {
  using Eigen::Index;
  const Index rows = c.rows(), cols = c.cols(), depth = a.cols();
  const Index side = side_for_depth(std::min(kBlockedPiece, depth));
  for (Index j = 0; j < cols; j += side) {
    const Index nj = std::min(side, cols - j);
    for (Index i = 0; i < rows; i += side) {
      const Index ni = std::min(side, rows - i);
      for (Index k = 0; k < depth; k += kBlockedPiece) {
        const Index nk = std::min(kBlockedPiece, depth - k);
        auto piece = c.block(i, j, ni, nj);
        if (subtract) {
          piece.noalias() -= a.block(i, k, ni, nk) * b.block(k, j, nk, nj);
        } else {
          piece.noalias() += a.block(i, k, ni, nk) * b.block(k, j, nk, nj);
        }
      }
    }
  }
}

/// c -= a * b, in pieces (c, a and b must not overlap).
template <typename C, typename A, typename B>
void subtract_product(C&& c, const A& a, const B& b) {
  accumulate_product(std::forward<C>(c), a, b, true);
}

/// c = a * b, in pieces (c, a and b must not overlap).
template <typename C, typename A, typename B>
void assign_product(C&& c, const A& a, const B& b) {
  c.setZero();
  accumulate_product(std::forward<C>(c), a, b, false);
}

/// The lower triangle of the square c -= a * b^T (the upper triangle is not touched).
template <typename C, typename A, typename B>
void subtract_lower_product(C&& c, const A& a, const B& b) {
  using Eigen::Index;
  const Index n = c.rows(), depth = a.cols();
  const Index side = side_for_depth(std::min(kBlockedPiece, depth));
  for (Index j = 0; j < n; j += side) {
    const Index nj = std::min(side, n - j);
    for (Index k = 0; k < depth; k += kBlockedPiece) {
      const Index nk = std::min(kBlockedPiece, depth - k);
      c.block(j, j, nj, nj).template triangularView<Eigen::Lower>() -=
          a.block(j, k, nj, nk) * b.block(j, k, nj, nk).transpose();
    }
    if (j + nj < n) {
      subtract_product(c.block(j + nj, j, n - j - nj, nj), a.bottomRows(n - j - nj),
                       b.middleRows(j, nj).transpose());
    }
  }
}

/// Solves l^T y = y in place for the lower triangular square l (so l^T is upper): blocks of
/// the diagonal by Eigen's triangular solve, the rest by subtract_product.
template <typename L, typename Y>
void solve_lower_transposed_in_place(const L& l, Y&& y) {
  using Eigen::Index;
  const Index n = l.rows(), m = y.cols();
  for (Index k1 = n; k1 > 0;) {
    const Index k0 = std::max<Index>(0, k1 - kBlockedPiece), nk = k1 - k0;
    const auto diag = l.block(k0, k0, nk, nk);
    for (Index c = 0; c < m; c += kBlockedPiece) {
      const Index nc = std::min(kBlockedPiece, m - c);
      auto piece = y.block(k0, c, nk, nc);
      diag.transpose().template triangularView<Eigen::Upper>().solveInPlace(piece);
    }
    if (k0 > 0) {
      subtract_product(y.topRows(k0), l.block(k0, 0, nk, k0).transpose(), y.middleRows(k0, nk));
    }
    k1 = k0;
  }
}

}  // namespace blocked
}  // namespace vitreo
