// Ant Colony System and local search against exact oracles (Held-Karp, brute force).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/local_search.hpp"
#include "vitreo/planner/tour_cost.hpp"

namespace vitreo::tsp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// Random points in a 1000 x 1000 square, Euclidean costs (not rounded).
CostMatrix euclidean(int n, unsigned seed,
                     std::vector<std::pair<double, double>>* points = nullptr) {
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> coordinate(0.0, 1000.0);
  std::vector<std::pair<double, double>> p(static_cast<size_t>(n));
  for (auto& point : p) point = {coordinate(random), coordinate(random)};
  CostMatrix cost(n);
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      cost.set(i, j,
               std::hypot(p[static_cast<size_t>(i)].first - p[static_cast<size_t>(j)].first,
                          p[static_cast<size_t>(i)].second - p[static_cast<size_t>(j)].second));
    }
  }
  if (points) *points = p;
  return cost;
}

/// Random symmetric costs in [1, 100): no triangle inequality.
CostMatrix random_matrix(int n, unsigned seed) {
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> value(1.0, 100.0);
  CostMatrix cost(n);
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) cost.set(i, j, value(random));
  }
  return cost;
}

CostMatrix instance(int n, unsigned seed) {
  return seed % 2 == 0 ? euclidean(n, seed) : random_matrix(n, seed);
}

/// Held-Karp: exact optimum of the closed tour (origin 0) or of the open path from `start`
/// with a free end (n <= 16).
double held_karp(const CostMatrix& cost, int start = -1) {
  const int n = cost.size();
  const int origin = start < 0 ? 0 : start;
  std::vector<int> others;
  for (int i = 0; i < n; ++i) {
    if (i != origin) others.push_back(i);
  }
  const int m = static_cast<int>(others.size());
  if (m == 0) return 0.0;
  std::vector<double> best((static_cast<size_t>(1) << m) * static_cast<size_t>(m), kInf);
  auto at = [m](unsigned mask, int last) { return static_cast<size_t>(mask) * m + last; };
  for (int j = 0; j < m; ++j) best[at(1u << j, j)] = cost(origin, others[static_cast<size_t>(j)]);
  for (unsigned mask = 1; mask < (1u << m); ++mask) {
    for (int last = 0; last < m; ++last) {
      const double here = best[at(mask, last)];
      if (here == kInf || !(mask & (1u << last))) continue;
      for (int next = 0; next < m; ++next) {
        if (mask & (1u << next)) continue;
        double& slot = best[at(mask | (1u << next), next)];
        slot = std::min(slot, here + cost(others[static_cast<size_t>(last)],
                                          others[static_cast<size_t>(next)]));
      }
    }
  }
  double optimum = kInf;
  for (int last = 0; last < m; ++last) {
    const double back = start < 0 ? cost(others[static_cast<size_t>(last)], origin) : 0.0;
    optimum = std::min(optimum, best[at((1u << m) - 1, last)] + back);
  }
  return optimum;
}

double brute_force(const CostMatrix& cost, int start = -1) {
  const int n = cost.size();
  std::vector<int> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  const int origin = start < 0 ? 0 : start;
  std::swap(order[0], order[static_cast<size_t>(origin)]);
  std::sort(order.begin() + 1, order.end());
  double optimum = kInf;
  do {
    optimum = std::min(optimum, tour_cost(cost, order, start < 0));
  } while (std::next_permutation(order.begin() + 1, order.end()));
  return optimum;
}

std::vector<int> random_tour(int n, unsigned seed) {
  std::vector<int> tour(static_cast<size_t>(n));
  std::iota(tour.begin(), tour.end(), 0);
  std::mt19937 random(seed);
  std::shuffle(tour.begin(), tour.end(), random);
  return tour;
}

/// Largest gain of any 2-opt move on the closed tour (full enumeration).
double best_two_opt_gain(const CostMatrix& cost, const std::vector<int>& tour) {
  const int n = static_cast<int>(tour.size());
  double best = -kInf;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 2; j < n; ++j) {
      if (i == 0 && j == n - 1) continue;  // the two edges share node tour[0]
      const int a = tour[static_cast<size_t>(i)], b = tour[static_cast<size_t>(i + 1)];
      const int c = tour[static_cast<size_t>(j)], d = tour[static_cast<size_t>((j + 1) % n)];
      best = std::max(best, cost(a, b) + cost(c, d) - cost(a, c) - cost(b, d));
    }
  }
  return best;
}

bool adjacent(const std::vector<int>& tour, int a, int b) {
  const size_t n = tour.size();
  for (size_t p = 0; p < n; ++p) {
    const int u = tour[p], v = tour[(p + 1) % n];
    if ((u == a && v == b) || (u == b && v == a)) return true;
  }
  return false;
}

// ---- the oracles themselves -----------------------------------------------------------------

TEST(AcsOracle, HeldKarpMatchesBruteForce) {
  for (unsigned seed = 0; seed < 6; ++seed) {
    const CostMatrix cost = instance(8, seed);
    EXPECT_NEAR(held_karp(cost), brute_force(cost), 1e-9) << seed;
    EXPECT_NEAR(held_karp(cost, 3), brute_force(cost, 3), 1e-9) << seed;
  }
}

// ---- the colony -----------------------------------------------------------------------------

TEST(Acs, FindsTheOptimumOfSmallInstances) {
  for (unsigned seed = 0; seed < 36; ++seed) {
    const int n = 5 + static_cast<int>(seed % 9);  // 5 .. 13
    const CostMatrix cost = instance(n, 100 + seed);
    const double optimum = held_karp(cost);
    AcsOptions options;
    options.seed = seed;
    options.max_iterations = 100;
    const AcsResult result = solve_tour(cost, options);
    ASSERT_TRUE(is_permutation_of(result.tour, n));
    EXPECT_EQ(result.tour.front(), 0);
    EXPECT_DOUBLE_EQ(result.cost, tour_cost(cost, result.tour, true));
    EXPECT_NEAR(result.cost, optimum, 1e-9 * optimum) << "n " << n << " seed " << seed;
  }
}

TEST(Acs, FindsTheOptimumWithoutLocalSearch) {
  // The colony alone (no 2-opt / Or-opt), as in the paper's plain ACS.
  for (unsigned seed = 0; seed < 12; ++seed) {
    const int n = 6 + static_cast<int>(seed % 5);  // 6 .. 10
    const CostMatrix cost = instance(n, 200 + seed);
    AcsOptions options;
    options.seed = seed;
    options.max_iterations = 1000;
    options.local_search = false;
    const AcsResult result = solve_tour(cost, options);
    const double optimum = held_karp(cost);
    EXPECT_NEAR(result.cost, optimum, 1e-9 * optimum) << "n " << n << " seed " << seed;
  }
}

TEST(Acs, PheromoneFollowsTheRulesOfTheColony) {
  // One iteration, the local search off: every edge starts at tau0 = 1 / (n L_nn), L_nn the
  // nearest-neighbour tour from node 0 (recomputed here). A local update of an edge still at
  // tau0 leaves it there, so afterwards exactly the edges of the best-so-far tour (the result)
  // hold (1 - rho) tau0 + rho / L_best, and every other edge tau0. A global update on the
  // iteration's best tour, or on every ant's, would leave other values.
  for (unsigned seed = 0; seed < 8; ++seed) {
    const int n = 9;
    const CostMatrix cost = instance(n, 300 + seed);
    std::vector<char> seen(static_cast<size_t>(n), 0);
    double nn_cost = 0.0;
    int at = 0;
    seen[0] = 1;
    for (int step = 1; step < n; ++step) {
      int next = -1;
      for (int j = 0; j < n; ++j) {
        if (!seen[static_cast<size_t>(j)] && (next < 0 || cost(at, j) < cost(at, next))) next = j;
      }
      nn_cost += cost(at, next);
      seen[static_cast<size_t>(next)] = 1;
      at = next;
    }
    nn_cost += cost(at, 0);
    const double tau0 = 1.0 / (n * nn_cost);
    AcsOptions options;
    options.seed = seed;
    options.max_iterations = 1;
    options.ants = 3;
    options.rho = 0.3;
    options.xi = 0.2;
    options.local_search = false;
    options.report_pheromone = true;
    const AcsResult result = solve_tour(cost, options);
    ASSERT_EQ(result.pheromone.size(), static_cast<size_t>(n * n));
    std::vector<char> on_best(static_cast<size_t>(n * n), 0);
    for (int p = 0; p < n; ++p) {
      const int r = result.tour[static_cast<size_t>(p)], s = result.tour[(p + 1) % n];
      on_best[static_cast<size_t>(r * n + s)] = on_best[static_cast<size_t>(s * n + r)] = 1;
    }
    const double reinforced = (1.0 - options.rho) * tau0 + options.rho / result.cost;
    for (int r = 0; r < n; ++r) {
      for (int s = 0; s < n; ++s) {
        if (r == s) continue;
        const double expected = on_best[static_cast<size_t>(r * n + s)] ? reinforced : tau0;
        EXPECT_NEAR(result.pheromone[static_cast<size_t>(r * n + s)], expected, 1e-12 * tau0)
            << "seed " << seed << " edge " << r << "-" << s;
      }
    }
  }
}

TEST(Acs, ALocalUpdatePullsAUsedEdgeBackTowardsTau0) {
  // Two iterations, one ant that always exploits (q0 = 1) and forgets at once (xi = 1): in the
  // second, every edge it takes returns to tau0 before the global update. Where the ant never
  // beats the nearest-neighbour tour, that tour's edges then hold either (1 - rho) tau0 + rho / L
  // (taken again) or the twice reinforced value, and with xi = 0 (no local update) only the
  // latter.
  const int n = 9;
  int instances = 0;
  for (unsigned instance_seed = 400; instance_seed < 440; ++instance_seed) {
    const CostMatrix cost = instance(n, instance_seed);
    int reset_edges[2] = {0, 0};
    bool usable = true;
    for (const double xi : {1.0, 0.0}) {
      AcsOptions options;
      options.seed = 3;
      options.max_iterations = 2;
      options.ants = 1;
      options.q0 = 1.0;
      options.rho = 0.3;
      options.xi = xi;
      options.local_search = false;
      options.report_pheromone = true;
      const AcsResult result = solve_tour(cost, options);
      if (result.best_iteration != 0) {
        usable = false;
        break;
      }
      const double tau0 = *std::min_element(result.pheromone.begin() + 1, result.pheromone.end());
      const double once = (1.0 - options.rho) * tau0 + options.rho / result.cost;
      const double twice = (1.0 - options.rho) * once + options.rho / result.cost;
      for (int p = 0; p < n; ++p) {
        const int r = result.tour[static_cast<size_t>(p)], s = result.tour[(p + 1) % n];
        const double tau = result.pheromone[static_cast<size_t>(r * n + s)];
        const bool reset = std::abs(tau - once) < 1e-12 * tau0;
        EXPECT_TRUE(reset || std::abs(tau - twice) < 1e-12 * tau0) << tau;
        if (reset) ++reset_edges[xi == 1.0 ? 0 : 1];
      }
    }
    if (!usable) continue;
    ++instances;
    EXPECT_GT(reset_edges[0], 0) << "the ant follows the reinforced edges and resets them";
    EXPECT_EQ(reset_edges[1], 0) << "without a local update nothing is reset";
  }
  EXPECT_GE(instances, 3);
}

TEST(Acs, FindsTheOptimumWithDuplicatePoints) {
  // Zero costs between duplicates: eta is floored, nothing divides by zero.
  std::vector<std::pair<double, double>> points;
  euclidean(6, 5, &points);
  CostMatrix cost(12);
  for (int i = 0; i < 12; ++i) {
    for (int j = i + 1; j < 12; ++j) {
      const auto& p = points[static_cast<size_t>(i % 6)];
      const auto& q = points[static_cast<size_t>(j % 6)];
      cost.set(i, j, std::hypot(p.first - q.first, p.second - q.second));
    }
  }
  const AcsResult result = solve_tour(cost, AcsOptions{});
  EXPECT_NEAR(result.cost, held_karp(cost), 1e-9);
}

TEST(Acs, OpenPathMatchesBruteForce) {
  for (unsigned seed = 0; seed < 30; ++seed) {
    const int n = 3 + static_cast<int>(seed % 10);  // 3 .. 12
    const CostMatrix cost = instance(n, 300 + seed);
    const int start = static_cast<int>(seed * 7) % n;
    const double optimum = n <= 9 ? brute_force(cost, start) : held_karp(cost, start);
    AcsOptions options;
    options.seed = seed;
    options.max_iterations = 100;
    const AcsResult result = solve_open_path(cost, start, options);
    ASSERT_TRUE(is_permutation_of(result.tour, n));
    EXPECT_EQ(result.tour.front(), start);
    EXPECT_DOUBLE_EQ(result.cost, tour_cost(cost, result.tour, false));
    EXPECT_NEAR(result.cost, optimum, 1e-9 * optimum) << "n " << n << " seed " << seed;
  }
}

TEST(Acs, TinyInstances) {
  for (int n = 1; n <= 4; ++n) {
    const CostMatrix cost = random_matrix(n, 40 + static_cast<unsigned>(n));
    const AcsResult closed = solve_tour(cost, AcsOptions{});
    ASSERT_TRUE(is_permutation_of(closed.tour, n));
    EXPECT_NEAR(closed.cost, n == 1 ? 0.0 : brute_force(cost), 1e-9) << n;
    for (int start = 0; start < n; ++start) {
      const AcsResult open = solve_open_path(cost, start, AcsOptions{});
      ASSERT_TRUE(is_permutation_of(open.tour, n));
      EXPECT_EQ(open.tour.front(), start);
      EXPECT_NEAR(open.cost, brute_force(cost, start), 1e-9) << n << " from " << start;
    }
  }
}

TEST(Acs, SameSeedSameTour) {
  const CostMatrix cost = euclidean(200, 11);
  AcsOptions options;
  options.seed = 42;
  options.max_iterations = 40;
  const AcsResult first = solve_tour(cost, options);
  const AcsResult second = solve_tour(cost, options);
  EXPECT_EQ(first.tour, second.tour);
  EXPECT_EQ(first.cost, second.cost);  // bit-identical
  EXPECT_EQ(first.best_iteration, second.best_iteration);
  const AcsResult open_first = solve_open_path(cost, 17, options);
  const AcsResult open_second = solve_open_path(cost, 17, options);
  EXPECT_EQ(open_first.tour, open_second.tour);
  EXPECT_EQ(open_first.cost, open_second.cost);
}

TEST(Acs, ATimeLimitedRunIsTheRunWithTheIterationsItReached) {
  const CostMatrix cost = euclidean(300, 12);
  AcsOptions timed;
  timed.seed = 5;
  timed.max_iterations = 0;
  timed.time_limit_s = 0.2;
  const AcsResult by_time = solve_tour(cost, timed);
  EXPECT_EQ(by_time.stop, AcsStop::kTimeLimit);
  ASSERT_GT(by_time.iterations, 0);
  AcsOptions budget = timed;
  budget.time_limit_s = 0.0;
  budget.max_iterations = by_time.iterations;
  const AcsResult by_budget = solve_tour(cost, budget);
  EXPECT_EQ(by_budget.stop, AcsStop::kIterations);
  EXPECT_EQ(by_budget.tour, by_time.tour);
  EXPECT_EQ(by_budget.cost, by_time.cost);
}

TEST(Acs, StopsAtTheTarget) {
  const CostMatrix cost = euclidean(11, 13);
  AcsOptions options;
  options.max_iterations = 100000;
  options.target_cost = held_karp(cost) + 1e-9;
  const AcsResult result = solve_tour(cost, options);
  EXPECT_EQ(result.stop, AcsStop::kTarget);
  EXPECT_LE(result.cost, *options.target_cost);
  EXPECT_LT(result.iterations, 100000);
}

TEST(Acs, InitialTourIsKeptWhenBetter) {
  const CostMatrix cost = euclidean(120, 14);
  AcsOptions long_run;
  long_run.max_iterations = 200;
  const AcsResult good = solve_tour(cost, long_run);
  AcsOptions warm;
  warm.max_iterations = 1;
  warm.initial_tour = good.tour;
  const AcsResult result = solve_tour(cost, warm);
  EXPECT_LE(result.cost, good.cost);
  // Open path: the initial path must begin with the start node.
  std::vector<int> path = good.tour;  // begins with node 0
  warm.initial_tour = path;
  const AcsResult open = solve_open_path(cost, 0, warm);
  EXPECT_LE(open.cost, tour_cost(cost, path, false) + 1e-9);
  EXPECT_THROW(solve_open_path(cost, 1, warm), std::invalid_argument);
}

TEST(Acs, RejectsBadInput) {
  const CostMatrix cost = euclidean(10, 15);
  auto with = [](auto change) {
    AcsOptions options;
    change(options);
    return options;
  };
  const std::vector<AcsOptions> bad = {
      with([](AcsOptions& o) { o.q0 = 1.5; }),
      with([](AcsOptions& o) { o.rho = 0.0; }),
      with([](AcsOptions& o) { o.xi = -0.1; }),
      with([](AcsOptions& o) { o.ants = 0; }),
      with([](AcsOptions& o) { o.candidates = 0; }),
      with([](AcsOptions& o) { o.beta = std::nan(""); }),
      with([](AcsOptions& o) { o.max_iterations = 0; }),  // no limit without a time limit
      with([](AcsOptions& o) { o.time_limit_s = -1.0; }),
      with([](AcsOptions& o) { o.local_search_options.max_segment = 0; }),
      with([](AcsOptions& o) {
        o.initial_tour = {0, 1, 2};
      }),
  };
  for (const AcsOptions& options : bad) {
    EXPECT_THROW(solve_tour(cost, options), std::invalid_argument);
  }
  EXPECT_TRUE(AcsOptions{}.is_valid(nullptr));
  std::string error;
  EXPECT_FALSE(bad[0].is_valid(&error));
  EXPECT_NE(error.find("q0"), std::string::npos);

  CostMatrix asymmetric = cost;
  asymmetric.set_entry(2, 3, asymmetric(2, 3) + 1.0);
  EXPECT_THROW(solve_tour(asymmetric, AcsOptions{}), std::invalid_argument);
  CostMatrix negative = cost;
  negative.set(1, 4, -1.0);
  EXPECT_THROW(solve_tour(negative, AcsOptions{}), std::invalid_argument);
  CostMatrix infinite = cost;
  infinite.set(1, 4, kInf);
  EXPECT_THROW(solve_tour(infinite, AcsOptions{}), std::invalid_argument);
  EXPECT_THROW(solve_open_path(cost, 10, AcsOptions{}), std::invalid_argument);
  EXPECT_THROW(solve_open_path(cost, -1, AcsOptions{}), std::invalid_argument);
}

// ---- local search ---------------------------------------------------------------------------

struct Variant {
  const char* name;
  LocalSearchOptions options;
};

std::vector<Variant> variants() {
  LocalSearchOptions two_opt;
  two_opt.or_opt = false;
  LocalSearchOptions or_opt;
  or_opt.two_opt = false;
  LocalSearchOptions both;
  LocalSearchOptions both_sweep;
  both_sweep.final_sweep = true;
  return {{"2-opt", two_opt}, {"Or-opt", or_opt}, {"both", both}, {"both+sweep", both_sweep}};
}

TEST(LocalSearch, NeverWorsensATour) {
  for (unsigned seed = 0; seed < 8; ++seed) {
    const int n = 5 + static_cast<int>(seed) * 13;
    const CostMatrix cost = instance(n, 400 + seed);
    for (int k : {3, 8, n - 1}) {
      const NeighbourLists neighbours(cost, k);
      for (const Variant& variant : variants()) {
        LocalSearch search(cost, neighbours, variant.options);
        for (unsigned t = 0; t < 3; ++t) {
          std::vector<int> tour = random_tour(n, seed * 10 + t);
          const double before = tour_cost(cost, tour, true);
          const double decrease = search.improve(tour);
          ASSERT_TRUE(is_permutation_of(tour, n)) << variant.name;
          const double after = tour_cost(cost, tour, true);
          EXPECT_LE(after, before + 1e-9) << variant.name << " n " << n << " k " << k;
          EXPECT_NEAR(decrease, before - after, 1e-9 * before);
          // Improving an improved tour again changes nothing for the exhaustive variant.
          if (variant.options.final_sweep) {
            std::vector<int> again = tour;
            EXPECT_EQ(search.improve(again), 0.0);
            EXPECT_EQ(again, tour);
          }
        }
      }
    }
  }
}

TEST(LocalSearch, EndsWhereRoundingOfHugeCostsExceedsTheGainThreshold) {
  // The cleanup tour's instance: stops on a 1 mm lattice (many exactly equal costs) and pairs
  // without a transfer at 1000 (largest + 1) n, ~1e7. A gain computed from such terms carries
  // rounding errors of ~1e-9, and an exactly neutral move could look like a gain both ways:
  // the search cycled for ever (ctest's timeout fails this test if it does again).
  const int n = 401;
  std::vector<std::array<int, 3>> lattice(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) lattice[static_cast<size_t>(i)] = {i % 7, (i / 7) % 7, i / 49};
  CostMatrix cost(n);
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      double squared = 0.0;
      for (size_t a = 0; a < 3; ++a) {
        const int d = lattice[static_cast<size_t>(i)][a] - lattice[static_cast<size_t>(j)][a];
        squared += d * d;
      }
      cost.set(i, j, std::sqrt(squared));
    }
  }
  std::mt19937 random(3);
  std::uniform_int_distribution<int> node(0, n - 1);
  const double no_transfer = 1000.0 * (10.0 + 1.0) * n;
  for (int m = 0; m < n * n / 4; ++m) {
    const int i = node(random), j = node(random);
    if (i != j) cost.set(std::min(i, j), std::max(i, j), no_transfer);
  }
  for (const Variant& variant : variants()) {
    const NeighbourLists neighbours(cost, 15);
    LocalSearch search(cost, neighbours, variant.options);
    std::vector<int> tour = random_tour(n, 5);
    const double before = tour_cost(cost, tour, true);
    search.improve(tour);
    ASSERT_TRUE(is_permutation_of(tour, n)) << variant.name;
    EXPECT_LE(tour_cost(cost, tour, true), before) << variant.name;
  }
  // And the whole colony on it, as the tour runs it.
  AcsOptions acs;
  acs.max_iterations = 300;
  acs.candidates = 15;
  const AcsResult result = solve_open_path(cost, 0, acs);
  ASSERT_TRUE(is_permutation_of(result.tour, n));
  EXPECT_LE(tour_cost(cost, result.tour, false), result.initial_cost);
}

TEST(LocalSearch, ResultIsTwoOptOptimal) {
  // With full neighbour lists and the final sweep, no 2-opt move gains (brute force).
  for (unsigned seed = 0; seed < 6; ++seed) {
    const int n = 60;
    const CostMatrix cost = instance(n, 500 + seed);
    const NeighbourLists neighbours(cost, n - 1);
    for (bool or_opt : {false, true}) {
      LocalSearchOptions options;
      options.or_opt = or_opt;
      options.final_sweep = true;
      LocalSearch search(cost, neighbours, options);
      std::vector<int> tour = random_tour(n, seed);
      search.improve(tour);
      EXPECT_LE(best_two_opt_gain(cost, tour), search.min_gain())
          << "seed " << seed << (or_opt ? " with" : " without") << " Or-opt";
    }
  }
}

TEST(LocalSearch, TwoOptUntanglesPointsInConvexPosition) {
  // Points on a circle: a 2-opt-optimal Euclidean tour has no crossings, so it is the circle
  // order, which is optimal.
  const int n = 40;
  CostMatrix cost(n);
  auto point = [n](int i) {
    const double angle = 2.0 * M_PI * i / n + 0.01 * std::sin(7.0 * i);
    return std::make_pair(std::cos(angle), std::sin(angle));
  };
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      cost.set(i, j,
               std::hypot(point(i).first - point(j).first, point(i).second - point(j).second));
    }
  }
  std::vector<int> circle(static_cast<size_t>(n));
  std::iota(circle.begin(), circle.end(), 0);
  const double optimum = tour_cost(cost, circle, true);
  const NeighbourLists neighbours(cost, n - 1);
  LocalSearchOptions options;
  options.or_opt = false;
  options.final_sweep = true;
  LocalSearch search(cost, neighbours, options);
  for (unsigned seed = 0; seed < 5; ++seed) {
    std::vector<int> tour = random_tour(n, seed);
    search.improve(tour);
    EXPECT_NEAR(tour_cost(cost, tour, true), optimum, 1e-9) << seed;
  }
}

TEST(LocalSearch, OrOptPutsDisplacedSegmentsBack) {
  // Points on a line, visited out and back: the optimum is 0 1 .. n-1 (cost 2 (n - 1)).
  const int n = 30;
  CostMatrix cost(n);
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) cost.set(i, j, j - i);
  }
  LocalSearchOptions options;
  options.two_opt = false;
  const NeighbourLists neighbours(cost, 6);
  LocalSearch search(cost, neighbours, options);
  // Node 5 moved between 20 and 21; the segment 10 11 12 moved, reversed, between 25 and 26.
  std::vector<int> tour;
  for (int i = 0; i < n; ++i) {
    if (i == 5 || (i >= 10 && i <= 12)) continue;
    tour.push_back(i);
    if (i == 20) tour.push_back(5);
    if (i == 25) tour.insert(tour.end(), {12, 11, 10});
  }
  ASSERT_TRUE(is_permutation_of(tour, n));
  search.improve(tour);
  EXPECT_DOUBLE_EQ(tour_cost(cost, tour, true), 2.0 * (n - 1));
  EXPECT_GE(search.or_opt_moves(), 2);
}

TEST(LocalSearch, NeverRemovesTheFixedEdge) {
  for (unsigned seed = 0; seed < 10; ++seed) {
    const int n = 50;
    const CostMatrix cost = instance(n, 600 + seed);
    const NeighbourLists neighbours(cost, 10);
    LocalSearch search(cost, neighbours);
    std::vector<int> tour = random_tour(n, seed);
    const int a = tour[7], b = tour[8];
    search.fix_edge(a, b);
    const double before = tour_cost(cost, tour, true);
    search.improve(tour);
    EXPECT_TRUE(adjacent(tour, a, b)) << seed;
    EXPECT_LT(tour_cost(cost, tour, true), before);
  }
}

TEST(NeighbourLists, NearestFirstWithTiesByIndex) {
  CostMatrix cost(5, 0.0);
  for (int i = 0; i < 5; ++i) {
    for (int j = i + 1; j < 5; ++j) cost.set(i, j, 1.0);
  }
  cost.set(0, 3, 0.5);
  const NeighbourLists neighbours(cost, 10);  // clamped to 4
  EXPECT_EQ(neighbours.k(), 4);
  EXPECT_EQ(std::vector<int>(neighbours.of(0), neighbours.of(0) + 4),
            (std::vector<int>{3, 1, 2, 4}));
  EXPECT_EQ(std::vector<int>(neighbours.of(2), neighbours.of(2) + 4),
            (std::vector<int>{0, 1, 3, 4}));
}

TEST(CostMatrix, CheckNamesTheBadEntry) {
  CostMatrix cost(3, 1.0);
  EXPECT_EQ(cost.check(), "");
  cost.set_entry(0, 2, 2.0);
  EXPECT_NE(cost.check().find("cost(0, 2)"), std::string::npos) << cost.check();
  cost.set(0, 2, std::nan(""));
  EXPECT_NE(cost.check().find("finite"), std::string::npos) << cost.check();
}

}  // namespace
}  // namespace vitreo::tsp
