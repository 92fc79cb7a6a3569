// The multifrontal supernodal Cholesky against a dense Cholesky of the same matrix.
#include "vitreo/mapper/supernodal_cholesky.hpp"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <random>

namespace vitreo {
namespace {

// A grid of side x side points with a (2 d + 1)^2 stencil plus `border` dense rows: the shape of
// the information matrix of a degree-d spline with global prior modes.
struct TestMatrix {
  int n = 0;
  std::vector<std::vector<int>> pattern;
  Eigen::MatrixXd dense;
};

TestMatrix make_matrix(int side, int d, int border, uint64_t seed) {
  TestMatrix t;
  const int grid = side * side;
  t.n = grid + border;
  t.pattern.assign(static_cast<size_t>(t.n), {});
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  // Diagonally dominant random values on the pattern.
  t.dense = Eigen::MatrixXd::Zero(t.n, t.n);
  for (int i = 0; i < side; ++i) {
    for (int j = 0; j < side; ++j) {
      const int a = i * side + j;
      for (int di = -d; di <= d; ++di) {
        for (int dj = -d; dj <= d; ++dj) {
          const int ii = i + di, jj = j + dj;
          if (ii < 0 || jj < 0 || ii >= side || jj >= side) continue;
          const int b = ii * side + jj;
          if (b < a) continue;
          t.pattern[static_cast<size_t>(a)].push_back(b);
          const double v = b == a ? 0.0 : unit(rng);
          t.dense(a, b) = t.dense(b, a) = v;
        }
      }
    }
  }
  for (int m = 0; m < border; ++m) {
    const int b = grid + m;
    for (int a = 0; a <= b; ++a) {
      t.pattern[static_cast<size_t>(a)].push_back(b);
      if (a != b) t.dense(a, b) = t.dense(b, a) = 0.1 * unit(rng);
    }
  }
  for (int a = 0; a < t.n; ++a) t.dense(a, a) = t.dense.row(a).cwiseAbs().sum() + 0.5;
  return t;
}

void load(const TestMatrix& t, SupernodalCholesky* chol) {
  for (int j = 0; j < t.n; ++j) {
    for (int i : t.pattern[static_cast<size_t>(j)]) {
      const int s = chol->slot(i, j);
      ASSERT_GE(s, 0);
      EXPECT_EQ(chol->slot(j, i), s);
      chol->values()[static_cast<size_t>(s)] = t.dense(i, j);
    }
  }
}

class SupernodalCholeskyTest : public ::testing::TestWithParam<SupernodalCholesky::Ordering> {};

TEST_P(SupernodalCholeskyTest, SolvesLikeDenseCholesky) {
  for (int d = 1; d <= 3; ++d) {
    const TestMatrix t = make_matrix(14, d, 4, 3 + d);
    SupernodalCholesky chol(t.n, t.pattern, GetParam());
    load(t, &chol);
    ASSERT_TRUE(chol.factorize());
    std::mt19937_64 rng(9);
    std::normal_distribution<double> normal;
    Eigen::VectorXd b(t.n);
    for (int i = 0; i < t.n; ++i) b[i] = normal(rng);
    Eigen::VectorXd x(t.n);
    chol.solve(b.data(), x.data());
    const Eigen::VectorXd expected = t.dense.llt().solve(b);
    EXPECT_LT((x - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.cwiseAbs().maxCoeff());
  }
}

TEST_P(SupernodalCholeskyTest, ForwardUnitGivesInverseEntriesAndBackwardGivesColumns) {
  const TestMatrix t = make_matrix(12, 2, 3, 21);
  SupernodalCholesky chol(t.n, t.pattern, GetParam());
  load(t, &chol);
  ASSERT_TRUE(chol.factorize());
  const Eigen::MatrixXd inverse = t.dense.inverse();
  const std::vector<int> picks = {0, 5, 17, 77, 143, t.n - 1};
  const int m = static_cast<int>(picks.size());
  std::vector<double> u(static_cast<size_t>(t.n) * static_cast<size_t>(m), 0.0);
  std::vector<std::vector<int>> paths(static_cast<size_t>(m),
                                      std::vector<int>(static_cast<size_t>(chol.num_supernodes())));
  std::vector<int> sizes(static_cast<size_t>(m));
  for (int k = 0; k < m; ++k) {
    chol.forward_unit(picks[static_cast<size_t>(k)],
                      u.data() + static_cast<size_t>(k) * static_cast<size_t>(t.n),
                      paths[static_cast<size_t>(k)].data(), &sizes[static_cast<size_t>(k)]);
  }
  for (int a = 0; a < m; ++a) {
    for (int b = 0; b < m; ++b) {
      const double got =
          chol.dot_on_path(u.data() + static_cast<size_t>(a) * static_cast<size_t>(t.n),
                           u.data() + static_cast<size_t>(b) * static_cast<size_t>(t.n),
                           paths[static_cast<size_t>(a)].data(), sizes[static_cast<size_t>(a)]);
      EXPECT_NEAR(got, inverse(picks[static_cast<size_t>(a)], picks[static_cast<size_t>(b)]),
                  1e-14);
    }
  }
  chol.backward(u.data(), m);
  for (int k = 0; k < m; ++k) {
    for (int piv = 0; piv < t.n; ++piv) {
      EXPECT_NEAR(u[static_cast<size_t>(k) * static_cast<size_t>(t.n) + static_cast<size_t>(piv)],
                  inverse(chol.perm(piv), picks[static_cast<size_t>(k)]), 1e-14);
    }
  }
}

// The backward solves work in pieces of 64 (rows of a supernode, right-hand sides, depth) so
// that Eigen never takes its blocks from the heap: at the default grid's size, with more
// right-hand sides than a piece and supernodes larger than one, by columns and by rows.
TEST_P(SupernodalCholeskyTest, BackwardSolvesInPiecesOfLargeSupernodesAndManyColumns) {
  const TestMatrix t = make_matrix(30, 2, 13, 8);
  SupernodalCholesky chol(t.n, t.pattern, GetParam());
  load(t, &chol);
  ASSERT_TRUE(chol.factorize());
  ASSERT_GT(chol.max_rows(), 64) << "the case must have supernodes larger than a piece";
  const Eigen::LLT<Eigen::MatrixXd> dense(t.dense);
  const int m = 70;
  chol.reserve_right_hand_sides(m);
  std::vector<int> picks;
  for (int k = 0; k < m; ++k) picks.push_back((k * 131) % t.n);
  picks.back() = t.n - 1;  // a border row (in the root)
  std::vector<double> cols(static_cast<size_t>(t.n) * static_cast<size_t>(m), 0.0);
  std::vector<double> rows(cols.size(), 0.0);
  std::vector<int> path(static_cast<size_t>(chol.num_supernodes()));
  int path_size = 0;
  for (int k = 0; k < m; ++k) {
    double* u = cols.data() + static_cast<size_t>(k) * static_cast<size_t>(t.n);
    chol.forward_unit(picks[static_cast<size_t>(k)], u, path.data(), &path_size);
    for (int p = 0; p < t.n; ++p) {
      rows[static_cast<size_t>(p) * static_cast<size_t>(m) + static_cast<size_t>(k)] = u[p];
    }
  }
  chol.backward(cols.data(), m);
  chol.backward_rows(rows.data(), m);
  double worst_cols = 0.0, worst_rows = 0.0;
  for (int k = 0; k < m; ++k) {
    const Eigen::VectorXd expected =
        dense.solve(Eigen::VectorXd::Unit(t.n, picks[static_cast<size_t>(k)]));
    for (int p = 0; p < t.n; ++p) {
      const double want = expected[chol.perm(p)];
      worst_cols = std::max(
          worst_cols,
          std::abs(
              cols[static_cast<size_t>(k) * static_cast<size_t>(t.n) + static_cast<size_t>(p)] -
              want));
      worst_rows = std::max(
          worst_rows,
          std::abs(rows[static_cast<size_t>(p) * static_cast<size_t>(m) + static_cast<size_t>(k)] -
                   want));
    }
  }
  EXPECT_LT(worst_cols, 1e-13);
  EXPECT_LT(worst_rows, 1e-13);
}

TEST_P(SupernodalCholeskyTest, PartialRefactorisationEqualsFull) {
  TestMatrix t = make_matrix(16, 2, 3, 5);
  SupernodalCholesky chol(t.n, t.pattern, GetParam());
  load(t, &chol);
  ASSERT_TRUE(chol.factorize());
  const double full_flops = chol.last_factor_flops();
  // Add a positive semidefinite patch h h^T on a 3 x 3 block of grid points.
  std::vector<int> idx;
  for (int i = 4; i < 7; ++i) {
    for (int j = 9; j < 12; ++j) idx.push_back(i * 16 + j);
  }
  for (int a : idx) {
    for (int b : idx) {
      if (b < a) continue;
      const double v = 3.0 + 0.1 * (a % 7) + 0.2 * (b % 5);
      t.dense(a, b) += a == b ? 2.0 * v : v * 0.5;
      if (a != b) t.dense(b, a) = t.dense(a, b);
      const int s = chol.slot(a, b);
      ASSERT_GE(s, 0);
      chol.values()[static_cast<size_t>(s)] = t.dense(a, b);
    }
    chol.mark_changed(a);
  }
  ASSERT_TRUE(chol.refactorize_changed());
  EXPECT_LT(chol.last_factor_flops(), 0.8 * full_flops);
  Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(t.n, -1.0, 2.0);
  Eigen::VectorXd x(t.n);
  chol.solve(b.data(), x.data());
  const Eigen::VectorXd expected = t.dense.llt().solve(b);
  EXPECT_LT((x - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.cwiseAbs().maxCoeff());
}

TEST(SupernodalCholesky, RejectsIndefiniteAndBadPatterns) {
  TestMatrix t = make_matrix(6, 1, 0, 1);
  SupernodalCholesky chol(t.n, t.pattern);
  load(t, &chol);
  chol.values()[static_cast<size_t>(chol.slot(7, 7))] = -5.0;
  EXPECT_FALSE(chol.factorize());
  std::vector<std::vector<int>> bad = {{1}, {1}};
  EXPECT_THROW(SupernodalCholesky(2, bad), std::invalid_argument);
  EXPECT_EQ(chol.slot(0, 35), -1);
}

INSTANTIATE_TEST_SUITE_P(Orderings, SupernodalCholeskyTest,
                         ::testing::Values(SupernodalCholesky::Ordering::kAmd,
                                           SupernodalCholesky::Ordering::kNestedDissection));

}  // namespace
}  // namespace vitreo
