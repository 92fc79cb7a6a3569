#pragma once
// Ant Colony System (Dorigo & Gambardella, IEEE Trans. Evol. Comput. 1(1), 1997) for
// symmetric travelling-salesman tours and open paths, with 2-opt / Or-opt local search on
// every ant's tour.
//
// Every iteration, `ants` ants build tours in lockstep, one step each in turn. An ant at node
// r moves to s chosen by the pseudo-random-proportional rule:
//   with probability q0:  s = argmax over u in J of tau(r, u) eta(r, u)^beta   (exploitation)
//   otherwise:            P(s) = tau(r, s) eta(r, s)^beta / sum over u in J     (exploration)
// with eta = 1 / c and J the unvisited nodes of r's candidate list (its `candidates` nearest
// neighbours); once all of them are visited, s is the best unvisited node overall by
// tau eta^beta. Each step applies the local update to the edge taken,
//   tau(r, s) <- (1 - xi) tau(r, s) + xi tau0,   tau0 = 1 / (n L_nn),
// with L_nn the cost of the nearest-neighbour tour (also the initial pheromone everywhere).
// The ants' tours are then improved by the local search, and the global update reinforces the
// edges of the best-so-far tour only:
//   tau(r, s) <- (1 - rho) tau(r, s) + rho / L_best.
// The best-so-far tour starts as the locally optimised nearest-neighbour tour (or the given
// initial tour when that is better).
//
// Open paths (solve_open_path): a dummy node with zero cost to every node closes the path into
// a tour; the edge dummy-start is fixed (ants start at `start`, the local search never removes
// it), so the other edge at the dummy marks the free end.
//
// Reproducibility: all randomness comes from one generator seeded by `seed` (xoshiro256**,
// defined here, so results do not depend on the standard library), and every loop runs in a
// fixed order. For a given seed and iteration budget the tour is bit-identical across runs.
// time_limit_s is only an extra stop, checked between iterations: a run stopped by time equals
// the run with the iteration budget it reached (reported in AcsResult::iterations), which
// depends on machine speed and load. Planning code uses iteration budgets.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "vitreo/planner/local_search.hpp"
#include "vitreo/planner/tour_cost.hpp"

namespace vitreo::tsp {

struct AcsOptions {
  /// Seed of the colony's random generator.
  uint64_t seed = 1;
  /// Iteration budget (every ant builds and improves one tour per iteration). 0 = no limit,
  /// allowed only with a time limit.
  int64_t max_iterations = 1000;
  /// Extra stop on wall-clock time, seconds; 0 = none. Results then depend on machine speed.
  double time_limit_s = 0.0;
  /// Stop as soon as the best cost is <= this (e.g. a known optimum).
  std::optional<double> target_cost;

  /// Colony size m.
  int ants = 10;
  /// Probability of the exploiting (greedy) choice.
  double q0 = 0.9;
  /// Weight of the heuristic eta = 1/c against the pheromone.
  double beta = 2.0;
  /// Global evaporation / deposit rate.
  double rho = 0.1;
  /// Local evaporation rate (pulls used edges back towards tau0).
  double xi = 0.1;
  /// Candidate list size (nearest neighbours) for the construction and the local search.
  int candidates = 15;

  /// Run the local search on every ant's tour (2-opt and Or-opt by default).
  bool local_search = true;
  LocalSearchOptions local_search_options;

  /// Optional starting tour (closed: a permutation of 0..n-1; open path: a permutation that
  /// begins with the start node). Used as best-so-far if better than the nearest-neighbour
  /// tour, e.g. the previous tour when re-planning.
  std::vector<int> initial_tour;
  /// Copy the final pheromone matrix into AcsResult::pheromone (to inspect the colony's rules).
  bool report_pheromone = false;

  /// True if usable; otherwise false with the reason in *error (if not null).
  bool is_valid(std::string* error) const;
};

enum class AcsStop { kIterations, kTimeLimit, kTarget };
const char* to_string(AcsStop stop);

struct AcsResult {
  /// Closed tour: every node once, starting at node 0, with tour[1] < tour.back(). Open path:
  /// every node once, starting at the start node.
  std::vector<int> tour;
  /// Cost of the closed tour (with the edge back to tour[0]) or of the open path.
  double cost = 0.0;
  /// Iterations run, and the one that found the best tour (0: the initial tour).
  int64_t iterations = 0;
  int64_t best_iteration = 0;
  /// Cost of the initial best-so-far tour (locally optimised nearest-neighbour tour).
  double initial_cost = 0.0;
  AcsStop stop = AcsStop::kIterations;
  /// With AcsOptions::report_pheromone: tau(r, s) at the end, row-major n x n (n including an
  /// open path's dummy node, the last one).
  std::vector<double> pheromone;
};

/// Shortest closed tour through every node. Throws std::invalid_argument on invalid options,
/// a matrix that is not symmetric, finite and >= 0, or an invalid initial tour.
AcsResult solve_tour(const CostMatrix& cost, const AcsOptions& options);

/// Shortest path that starts at `start`, visits every node once and ends anywhere (it does not
/// return). Throws as solve_tour, and if start is not a node.
AcsResult solve_open_path(const CostMatrix& cost, int start, const AcsOptions& options);

}  // namespace vitreo::tsp
