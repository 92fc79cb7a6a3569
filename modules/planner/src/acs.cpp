#include "vitreo/planner/acs.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "vitreo/core/random.hpp"

namespace vitreo::tsp {

namespace {

// The colony's random numbers: the core generator's stream 0 for the given seed.
using Random = vitreo::Rng;

/// The colony on an n-node instance. For an open path the instance already contains the dummy
/// node (dummy >= 0) whose edge to `start` is fixed.
class Colony {
 public:
  Colony(const CostMatrix& cost, const AcsOptions& options, int dummy, int start)
      : cost_(cost),
        options_(options),
        n_(cost.size()),
        dummy_(dummy),
        start_(start),
        // The dummy is every node's nearest neighbour; one more slot keeps k real candidates.
        neighbours_(cost, options.candidates + (dummy >= 0 ? 1 : 0)),
        search_(cost, neighbours_, options.local_search_options),
        random_(options.seed) {
    if (dummy_ >= 0) search_.fix_edge(dummy_, start_);
  }

  AcsResult run(const std::vector<int>& initial_tour);

 private:
  size_t at(int i, int j) const {
    return static_cast<size_t>(i) * static_cast<size_t>(n_) + static_cast<size_t>(j);
  }
  std::vector<int> nearest_neighbour_tour() const;
  void construct_tours();
  int choose_next(int ant, int r);
  void local_update(int r, int s) {
    const double tau = (1.0 - options_.xi) * tau_[at(r, s)] + options_.xi * tau0_;
    tau_[at(r, s)] = tau;
    tau_[at(s, r)] = tau;
  }
  void global_update();
  void improve(std::vector<int>& tour) {
    if (options_.local_search) search_.improve(tour);
  }

  const CostMatrix& cost_;
  const AcsOptions& options_;
  const int n_, dummy_, start_;
  NeighbourLists neighbours_;
  LocalSearch search_;
  Random random_;
  double tau0_ = 0.0;
  std::vector<double> tau_, heuristic_;  // tau(r, s) and eta(r, s)^beta, dense
  std::vector<std::vector<int>> tours_;  // one per ant
  std::vector<std::vector<char>> visited_;
  std::vector<double> weights_;
  std::vector<int> best_tour_;
  double best_cost_ = 0.0;
};

std::vector<int> Colony::nearest_neighbour_tour() const {
  std::vector<int> tour;
  tour.reserve(static_cast<size_t>(n_));
  std::vector<char> visited(static_cast<size_t>(n_), 0);
  auto visit = [&](int node) {
    tour.push_back(node);
    visited[static_cast<size_t>(node)] = 1;
  };
  if (dummy_ >= 0) visit(dummy_);
  visit(start_);
  while (static_cast<int>(tour.size()) < n_) {
    const int r = tour.back();
    int best = -1;
    for (int s = 0; s < n_; ++s) {
      if (!visited[static_cast<size_t>(s)] && (best < 0 || cost_(r, s) < cost_(r, best))) best = s;
    }
    visit(best);
  }
  return tour;
}

int Colony::choose_next(int ant, int r) {
  const std::vector<char>& visited = visited_[static_cast<size_t>(ant)];
  const int* near = neighbours_.of(r);
  const int k = neighbours_.k();
  const double* tau = tau_.data() + at(r, 0);
  const double* eta = heuristic_.data() + at(r, 0);
  int chosen = -1;
  if (random_.uniform() < options_.q0) {
    double best = -1.0;
    for (int q = 0; q < k; ++q) {
      const int s = near[q];
      if (visited[static_cast<size_t>(s)]) continue;
      const double value = tau[s] * eta[s];
      if (value > best) {
        best = value;
        chosen = s;
      }
    }
  } else {
    double sum = 0.0;
    for (int q = 0; q < k; ++q) {
      const int s = near[q];
      const double value = visited[static_cast<size_t>(s)] ? 0.0 : tau[s] * eta[s];
      weights_[static_cast<size_t>(q)] = value;
      sum += value;
    }
    if (sum > 0.0) {
      const double pick = random_.uniform() * sum;
      double running = 0.0;
      for (int q = 0; q < k; ++q) {
        if (weights_[static_cast<size_t>(q)] <= 0.0) continue;
        chosen = near[q];
        running += weights_[static_cast<size_t>(q)];
        if (pick < running) break;
      }
    }
  }
  if (chosen >= 0) return chosen;
  // Every candidate is visited: the best unvisited node overall.
  double best = -1.0;
  for (int s = 0; s < n_; ++s) {
    if (visited[static_cast<size_t>(s)]) continue;
    const double value = tau[s] * eta[s];
    if (value > best) {
      best = value;
      chosen = s;
    }
  }
  return chosen;
}

void Colony::construct_tours() {
  const int ants = options_.ants;
  int built = 0;  // nodes already placed in every tour
  for (int ant = 0; ant < ants; ++ant) {
    std::vector<int>& tour = tours_[static_cast<size_t>(ant)];
    std::vector<char>& visited = visited_[static_cast<size_t>(ant)];
    tour.clear();
    std::fill(visited.begin(), visited.end(), 0);
    if (dummy_ >= 0) {
      tour.push_back(dummy_);
      tour.push_back(start_);
    } else {
      tour.push_back(random_.below(n_));
    }
    for (int node : tour) visited[static_cast<size_t>(node)] = 1;
    built = static_cast<int>(tour.size());
  }
  // Lockstep: every ant takes one step before any takes the next, as in the paper, so the
  // local updates of one ant influence the others within the iteration.
  for (int step = built; step < n_; ++step) {
    for (int ant = 0; ant < ants; ++ant) {
      std::vector<int>& tour = tours_[static_cast<size_t>(ant)];
      const int r = tour.back();
      const int s = choose_next(ant, r);
      visited_[static_cast<size_t>(ant)][static_cast<size_t>(s)] = 1;
      tour.push_back(s);
      local_update(r, s);
    }
  }
  for (int ant = 0; ant < ants; ++ant) {
    const std::vector<int>& tour = tours_[static_cast<size_t>(ant)];
    if (n_ > 1) local_update(tour.back(), tour.front());
  }
}

void Colony::global_update() {
  const double deposit = best_cost_ > 0.0 ? 1.0 / best_cost_ : 1.0;
  for (int p = 0; p < n_; ++p) {
    const int r = best_tour_[static_cast<size_t>(p)];
    const int s = best_tour_[static_cast<size_t>(p + 1 == n_ ? 0 : p + 1)];
    const double tau = (1.0 - options_.rho) * tau_[at(r, s)] + options_.rho * deposit;
    tau_[at(r, s)] = tau;
    tau_[at(s, r)] = tau;
  }
}

AcsResult Colony::run(const std::vector<int>& initial_tour) {
  using Clock = std::chrono::steady_clock;
  const Clock::time_point started = Clock::now();
  AcsResult result;

  // tau0 = 1 / (n L_nn), with n the number of real nodes and L_nn the nearest-neighbour cost.
  std::vector<int> tour = nearest_neighbour_tour();
  const double nn_cost = tour_cost(cost_, tour, true);
  const int real_nodes = dummy_ >= 0 ? n_ - 1 : n_;
  tau0_ = nn_cost > 0.0 ? 1.0 / (real_nodes * nn_cost) : 1.0;

  // eta = 1 / c, with zero costs (duplicate points, the dummy) floored to a millionth of the
  // mean nearest-neighbour cost so that eta^beta stays finite.
  double nearest_sum = 0.0;
  int nearest_count = 0;
  for (int i = 0; i < n_; ++i) {
    if (i == dummy_ || neighbours_.k() == 0) continue;
    for (int q = 0; q < neighbours_.k(); ++q) {
      const int j = neighbours_.of(i)[q];
      if (j == dummy_) continue;
      nearest_sum += cost_(i, j);
      ++nearest_count;
      break;
    }
  }
  const double mean_nearest = nearest_count > 0 ? nearest_sum / nearest_count : 0.0;
  const double floor = mean_nearest > 0.0 ? 1e-6 * mean_nearest : 1.0;
  const size_t cells = static_cast<size_t>(n_) * static_cast<size_t>(n_);
  tau_.assign(cells, tau0_);
  heuristic_.resize(cells);
  const double beta = options_.beta;
  for (int i = 0; i < n_; ++i) {
    for (int j = 0; j < n_; ++j) {
      const double eta = 1.0 / std::max(cost_(i, j), floor);
      heuristic_[at(i, j)] = beta == 2.0 ? eta * eta : std::pow(eta, beta);  // pow is slow
    }
  }
  tours_.assign(static_cast<size_t>(options_.ants), std::vector<int>());
  for (auto& t : tours_) t.reserve(static_cast<size_t>(n_));
  visited_.assign(static_cast<size_t>(options_.ants), std::vector<char>(static_cast<size_t>(n_)));
  weights_.resize(static_cast<size_t>(std::max(1, neighbours_.k())));

  improve(tour);
  best_tour_ = tour;
  best_cost_ = tour_cost(cost_, tour, true);
  if (!initial_tour.empty()) {
    tour = initial_tour;
    improve(tour);
    const double initial = tour_cost(cost_, tour, true);
    if (initial < best_cost_) {
      best_tour_ = tour;
      best_cost_ = initial;
    }
  }
  result.initial_cost = best_cost_;

  auto reached_target = [&] { return options_.target_cost && best_cost_ <= *options_.target_cost; };
  result.stop = AcsStop::kIterations;
  int64_t iteration = 0;
  while (true) {
    if (reached_target()) {
      result.stop = AcsStop::kTarget;
      break;
    }
    if (options_.max_iterations > 0 && iteration >= options_.max_iterations) {
      result.stop = AcsStop::kIterations;
      break;
    }
    if (options_.time_limit_s > 0.0 &&
        std::chrono::duration<double>(Clock::now() - started).count() >= options_.time_limit_s) {
      result.stop = AcsStop::kTimeLimit;
      break;
    }
    ++iteration;
    construct_tours();
    for (auto& ant_tour : tours_) {
      improve(ant_tour);
      const double ant_cost = tour_cost(cost_, ant_tour, true);
      if (ant_cost < best_cost_) {
        best_cost_ = ant_cost;
        best_tour_ = ant_tour;
        result.best_iteration = iteration;
      }
    }
    global_update();
  }
  result.iterations = iteration;
  result.tour = best_tour_;
  result.cost = best_cost_;
  if (options_.report_pheromone) result.pheromone = tau_;
  return result;
}

void check_inputs(const CostMatrix& cost, const AcsOptions& options) {
  std::string error;
  if (!options.is_valid(&error)) throw std::invalid_argument("ACS options: " + error);
  const std::string matrix_error = cost.check();
  if (!matrix_error.empty()) throw std::invalid_argument("ACS cost matrix: " + matrix_error);
}

}  // namespace

bool AcsOptions::is_valid(std::string* error) const {
  std::string reason;
  if (max_iterations < 0) {
    reason = "max_iterations must be >= 0";
  } else if (!(time_limit_s >= 0.0) || !std::isfinite(time_limit_s)) {
    reason = "time_limit_s must be finite and >= 0";
  } else if (max_iterations == 0 && time_limit_s <= 0.0) {
    reason = "max_iterations = 0 (no limit) needs a time limit";
  } else if (target_cost && !std::isfinite(*target_cost)) {
    reason = "target_cost must be finite";
  } else if (ants < 1) {
    reason = "ants must be >= 1";
  } else if (!(q0 >= 0.0 && q0 <= 1.0)) {
    reason = "q0 must be in [0, 1]";
  } else if (!(beta >= 0.0) || !std::isfinite(beta)) {
    reason = "beta must be finite and >= 0";
  } else if (!(rho > 0.0 && rho <= 1.0)) {
    reason = "rho must be in (0, 1]";
  } else if (!(xi >= 0.0 && xi <= 1.0)) {
    reason = "xi must be in [0, 1]";
  } else if (candidates < 1) {
    reason = "candidates must be >= 1";
  } else if (local_search_options.max_segment < 1 ||
             local_search_options.max_segment > LocalSearch::kMaxSegment) {
    reason = "local_search_options.max_segment must be in 1 .. 8";
  }
  if (error) *error = reason;
  return reason.empty();
}

const char* to_string(AcsStop stop) {
  switch (stop) {
    case AcsStop::kIterations:
      return "iterations";
    case AcsStop::kTimeLimit:
      return "time limit";
    case AcsStop::kTarget:
      return "target";
  }
  return "?";
}

AcsResult solve_tour(const CostMatrix& cost, const AcsOptions& options) {
  check_inputs(cost, options);
  const int n = cost.size();
  if (!options.initial_tour.empty() && !is_permutation_of(options.initial_tour, n)) {
    throw std::invalid_argument("ACS: initial_tour is not a permutation of 0..n-1");
  }
  AcsResult result;
  if (n <= 3) {  // every tour is optimal
    for (int i = 0; i < n; ++i) result.tour.push_back(i);
    result.cost = result.initial_cost = tour_cost(cost, result.tour, true);
    return result;
  }
  Colony colony(cost, options, /*dummy=*/-1, /*start=*/0);
  result = colony.run(options.initial_tour);
  // Canonical form: start at node 0, then the smaller of its two tour neighbours.
  std::vector<int>& tour = result.tour;
  std::rotate(tour.begin(), std::find(tour.begin(), tour.end(), 0), tour.end());
  if (tour[1] > tour.back()) std::reverse(tour.begin() + 1, tour.end());
  result.cost = tour_cost(cost, tour, true);  // summed in the returned order, exactly
  return result;
}

AcsResult solve_open_path(const CostMatrix& cost, int start, const AcsOptions& options) {
  check_inputs(cost, options);
  const int n = cost.size();
  if (start < 0 || start >= n) {
    throw std::invalid_argument("ACS: open-path start " + std::to_string(start) +
                                " is not a node of the " + std::to_string(n) + "-node matrix");
  }
  const std::vector<int>& initial = options.initial_tour;
  if (!initial.empty() && (!is_permutation_of(initial, n) || initial.front() != start)) {
    throw std::invalid_argument(
        "ACS: initial_tour must be a permutation of 0..n-1 that begins with the start node");
  }
  AcsResult result;
  if (n <= 2) {
    result.tour.push_back(start);
    if (n == 2) result.tour.push_back(1 - start);
    result.cost = result.initial_cost = tour_cost(cost, result.tour, false);
    return result;
  }
  // Closed tour through a dummy node n whose edges cost nothing.
  const int dummy = n;
  CostMatrix augmented(n + 1, 0.0);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) augmented.set_entry(i, j, cost(i, j));
  }
  std::vector<int> augmented_initial;
  if (!initial.empty()) {
    augmented_initial.push_back(dummy);
    augmented_initial.insert(augmented_initial.end(), initial.begin(), initial.end());
  }
  Colony colony(augmented, options, dummy, start);
  result = colony.run(augmented_initial);
  // Read the path off the cycle: from the dummy, towards start (the fixed edge).
  std::vector<int>& tour = result.tour;
  std::rotate(tour.begin(), std::find(tour.begin(), tour.end(), dummy), tour.end());
  if (tour[1] != start) std::reverse(tour.begin() + 1, tour.end());
  tour.erase(tour.begin());
  result.cost = tour_cost(cost, tour, false);
  return result;
}

}  // namespace vitreo::tsp
