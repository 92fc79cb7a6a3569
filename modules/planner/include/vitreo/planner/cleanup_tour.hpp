#pragma once
// The cleanup tour (docs/planner.md): after the layers, visit every reachable checkpoint
// that is still uncleared.
//
// 1. Stops: the checkpoints' tip targets (CoverageGrid), thinned by a greedy set cover (a stop
//    clears every checkpoint within the cleaning radius), at most max_checkpoints of them.
// 2. Travel costs: the length of a collision-free transfer between every pair of stops: the
//    straight tip segment where it is clear, else a path planned with OMPL (RRTConnect or PRM)
//    in the robot's (phi, psi, z) space, state validity = the shared safety check's pose check,
//    motion validity = its straight joint-space motion check, then reduced, shortcut and
//    B-spline smoothed. Every random choice comes from generators seeded from the
//    configuration's seed and the pair, and every budget is an iteration count, so the tour is
//    deterministic.
// 3. Order: the Ant Colony System (acs.hpp) as an open path from the robot's position.
// 4. The tour path: the legs in that order, as tip positions.

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/coverage_planner.hpp"
#include "vitreo/planner/tip_path.hpp"

namespace vitreo::planner {

struct TourOptions {
  uint64_t seed = 1;
  double cleaning_radius_mm = 1.0;
  double step_mm = 0.1;  // straight legs and OMPL motions are checked this finely
  bool use_prm = false;  // PRM: not deterministic (OMPL's PRM works on timers and a thread)
  int planner_iterations = 4000;
  int simplify_iterations = 200;
  int max_stops = 400;
  int acs_ants = 10, acs_iterations = 300, acs_candidates = 15;
  double acs_q0 = 0.9, acs_beta = 2.0, acs_rho = 0.1, acs_xi = 0.1;
  static TourOptions from(const SystemConfig& config);
  /// The ant colony's options for an order through n nodes.
  tsp::AcsOptions acs(int n) const;
};

struct TourResult {
  TipPath path;            // from the robot's position through every stop
  int visited = 0;         // stops on it
  int evaluated_legs = 0;  // pairs given their real cost (the others keep the straight bound)
  int planned_legs = 0;    // of those, the pairs that needed OMPL
  int failed_legs = 0;     // pairs OMPL found no path for (given a large cost)
  int orderings = 0;       // ACS runs: again until the order uses only real costs
  double cost_mm = 0.0;    // of the chosen order
  double nearest_neighbour_cost_mm = 0.0;
};

/// Whether a tour may stop at or pass through this tip position: the shared safety check's pose
/// check and the shaft's distance to the lens, as its motion check tests them (OMPL's state
/// validity).
bool tour_tip_valid(const safety::SafetyCheck& check, const Eigen::Vector3d& tip_mm);

/// One OMPL transfer between two tip positions; empty if none was found within the budget.
std::vector<Eigen::Vector3d> plan_transfer(const safety::SafetyCheck& check,
                                           const RobotModel& robot, const Eigen::Vector3d& from,
                                           const Eigen::Vector3d& to, const TourOptions& options,
                                           uint32_t seed);

/// `checkpoints` and their tip `targets` (same order) from CoverageGrid::remaining.
TourResult plan_cleanup_tour(const CoveragePlanner& planner, const safety::SafetyCheck& check,
                             const RobotModel& robot, const Eigen::Vector3d& start,
                             const std::vector<Eigen::Vector3d>& checkpoints,
                             const std::vector<Eigen::Vector3d>& targets,
                             const TourOptions& options);

}  // namespace vitreo::planner
