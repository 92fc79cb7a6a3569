#include "vitreo/planner/cleanup_tour.hpp"

#include <ompl/base/MotionValidator.h>
#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/PathGeometric.h>
#include <ompl/geometric/PathSimplifier.h>
#include <ompl/geometric/planners/prm/PRM.h>
#include <ompl/geometric/planners/rrt/RRTConnect.h>
#include <ompl/util/Console.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "vitreo/core/geometry.hpp"
#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/coverage_grid.hpp"
#include "vitreo/planner/timing.hpp"

namespace vitreo::planner {
namespace {

namespace ob = ompl::base;
namespace og = ompl::geometric;

// OMPL's random choices, seeded per instance (never from OMPL's process-wide seed sequence).
class SeededSampler : public ob::RealVectorStateSampler {
 public:
  SeededSampler(const ob::StateSpace* space, uint32_t seed) : ob::RealVectorStateSampler(space) {
    rng_.setLocalSeed(seed);
  }
};
class SeededRRTConnect : public og::RRTConnect {
 public:
  SeededRRTConnect(const ob::SpaceInformationPtr& si, uint32_t seed) : og::RRTConnect(si) {
    rng_.setLocalSeed(seed);
  }
};
class SeededPRM : public og::PRM {
 public:
  SeededPRM(const ob::SpaceInformationPtr& si, uint32_t seed) : og::PRM(si) {
    rng_.setLocalSeed(seed);
  }
};
class SeededSimplifier : public og::PathSimplifier {
 public:
  SeededSimplifier(const ob::SpaceInformationPtr& si, uint32_t seed) : og::PathSimplifier(si) {
    rng_.setLocalSeed(seed);
  }
};

JointVector joints(const ob::State* s) {
  const auto* v = s->as<ob::RealVectorStateSpace::StateType>();
  JointVector q{};
  q[kPhi] = v->values[0];
  q[kPsi] = v->values[1];
  q[kRoll] = 0.0;
  q[kInsertion] = v->values[2];
  return q;
}

Eigen::Vector3d tip_of(const JointVector& q) { return q[kInsertion] * direction(q[kPhi], q[kPsi]); }

// The shared check's straight joint-space motion test, for OMPL.
class CheckMotionValidator : public ob::MotionValidator {
 public:
  CheckMotionValidator(const ob::SpaceInformationPtr& si, const safety::SafetyCheck* check)
      : ob::MotionValidator(si), check_(check) {}
  bool checkMotion(const ob::State* a, const ob::State* b) const override {
    const bool ok = si_->isValid(b) && check_->check_motion(joints(a), joints(b)).ok();
    if (ok)
      ++valid_;
    else
      ++invalid_;
    return ok;
  }
  bool checkMotion(const ob::State* a, const ob::State* b,
                   std::pair<ob::State*, double>& last_valid) const override {
    // Bisect the last valid fraction along the straight joint motion.
    if (checkMotion(a, b)) return true;
    double lo = 0.0, hi = 1.0;
    ob::State* mid = si_->allocState();
    for (int i = 0; i < 20; ++i) {
      const double t = 0.5 * (lo + hi);
      si_->getStateSpace()->interpolate(a, b, t, mid);
      if (si_->isValid(mid) && check_->check_motion(joints(a), joints(mid)).ok())
        lo = t;
      else
        hi = t;
    }
    if (last_valid.first) si_->getStateSpace()->interpolate(a, b, lo, last_valid.first);
    last_valid.second = lo;
    si_->freeState(mid);
    return false;
  }

 private:
  const safety::SafetyCheck* check_;
};

double path_length(const std::vector<Eigen::Vector3d>& p) {
  double l = 0.0;
  for (size_t i = 1; i < p.size(); ++i) l += (p[i] - p[i - 1]).norm();
  return l;
}

std::vector<Eigen::Vector3d> straight(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                      double step) {
  std::vector<Eigen::Vector3d> out;
  const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step)));
  for (int i = 0; i <= n; ++i) out.push_back(a + (b - a) * (static_cast<double>(i) / n));
  return out;
}

// The pose check (margin, cone, trocar, limits) and the shaft's distance to the lens, as the
// motion check tests it.
bool joints_valid(const safety::SafetyCheck& check, const JointVector& q) {
  const double shaft_limit =
      check.procedure().lens.margin_mm + 0.5 * check.config().path_step_mm + 0.005;
  return check.check_pose(q).ok() &&
         check.shaft_lens_distance_or_bound_mm(q, shaft_limit) >= shaft_limit;
}

}  // namespace

bool tour_tip_valid(const safety::SafetyCheck& check, const Eigen::Vector3d& tip_mm) {
  return joints_valid(check, joints_of(tip_mm, 0.0));
}

TourOptions TourOptions::from(const SystemConfig& c) {
  TourOptions o;
  o.seed = c.seed;
  o.cleaning_radius_mm = c.procedure.cleaning_radius_mm;
  o.step_mm = c.planner.tour.state_step_mm;
  o.use_prm = c.planner.tour.planner == "prm";
  o.planner_iterations = c.planner.tour.planner_iterations;
  o.simplify_iterations = c.planner.tour.simplify_iterations;
  o.max_stops = c.planner.tour.max_checkpoints;
  o.acs_ants = c.planner.tour.acs_ants;
  o.acs_iterations = c.planner.tour.acs_iterations;
  o.acs_candidates = c.planner.tour.acs_candidates;
  o.acs_q0 = c.planner.tour.acs_q0;
  o.acs_beta = c.planner.tour.acs_beta;
  o.acs_rho = c.planner.tour.acs_rho;
  o.acs_xi = c.planner.tour.acs_xi;
  return o;
}

std::vector<Eigen::Vector3d> plan_transfer(const safety::SafetyCheck& check,
                                           const RobotModel& robot, const Eigen::Vector3d& from,
                                           const Eigen::Vector3d& to, const TourOptions& options,
                                           uint32_t seed) {
  ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
  auto space = std::make_shared<ob::RealVectorStateSpace>(3);
  ob::RealVectorBounds bounds(3);
  bounds.setLow(0, robot.limits(kPhi).lower);
  bounds.setHigh(0, robot.limits(kPhi).upper);
  bounds.setLow(1, robot.limits(kPsi).lower);
  bounds.setHigh(1, robot.limits(kPsi).upper);
  bounds.setLow(2, check.procedure().trocar_end_depth_mm);
  bounds.setHigh(2, robot.limits(kInsertion).upper);
  space->setBounds(bounds);
  // Angles are weighed by a nominal depth so that distances are about tip millimetres.
  space->setStateSamplerAllocator(
      [seed](const ob::StateSpace* s) { return std::make_shared<SeededSampler>(s, seed); });
  auto si = std::make_shared<ob::SpaceInformation>(space);
  si->setStateValidityChecker(
      [&check](const ob::State* s) { return joints_valid(check, joints(s)); });
  si->setMotionValidator(std::make_shared<CheckMotionValidator>(si, &check));
  si->setup();
  ob::ScopedState<> start(space), goal(space);
  const JointVector qa = joints_of(from, 0.0), qb = joints_of(to, 0.0);
  start[0] = qa[kPhi];
  start[1] = qa[kPsi];
  start[2] = qa[kInsertion];
  goal[0] = qb[kPhi];
  goal[1] = qb[kPsi];
  goal[2] = qb[kInsertion];
  if (!si->isValid(start.get()) || !si->isValid(goal.get())) return {};
  auto pdef = std::make_shared<ob::ProblemDefinition>(si);
  pdef->setStartAndGoalStates(start, goal);
  ob::PlannerPtr planner;
  if (options.use_prm) {
    planner = std::make_shared<SeededPRM>(si, seed);
  } else {
    auto rrt = std::make_shared<SeededRRTConnect>(si, seed);
    rrt->setRange(0.1);  // rad / mm of the joint space per extension
    planner = rrt;
  }
  planner->setProblemDefinition(pdef);
  planner->setup();
  // An iteration budget, not a time limit: RRTConnect's result does not depend on the machine.
  // (PRM's does: OMPL's PRM grows and expands its roadmap on timers and asks this condition
  // from a thread of its own too, hence the atomic.)
  std::atomic<int> iterations{0};
  const int budget = options.planner_iterations;
  const ob::PlannerTerminationCondition ptc(
      [&iterations, budget] { return ++iterations > budget; });
  const ob::PlannerStatus status = planner->solve(ptc);
  if (status != ob::PlannerStatus::EXACT_SOLUTION) return {};
  auto* path = pdef->getSolutionPath()->as<og::PathGeometric>();
  SeededSimplifier simplifier(si, seed ^ 0x9e3779b9u);
  const unsigned steps = static_cast<unsigned>(options.simplify_iterations);
  simplifier.reduceVertices(*path, steps);
  simplifier.shortcutPath(*path, steps);
  simplifier.smoothBSpline(*path, 3);
  // Densify in joint space to tip steps of about step_mm.
  std::vector<Eigen::Vector3d> out;
  for (size_t i = 0; i + 1 < path->getStateCount(); ++i) {
    const JointVector a = joints(path->getState(i)), b = joints(path->getState(i + 1));
    const double len = (tip_of(b) - tip_of(a)).norm();
    const int n = std::max(1, static_cast<int>(std::ceil(len / options.step_mm)));
    for (int k = 0; k < n; ++k) {
      const double t = static_cast<double>(k) / n;
      JointVector q{};
      for (int j = 0; j < kNumJoints; ++j)
        q[static_cast<size_t>(j)] =
            (1 - t) * a[static_cast<size_t>(j)] + t * b[static_cast<size_t>(j)];
      out.push_back(tip_of(q));
    }
  }
  out.push_back(tip_of(joints(path->getState(path->getStateCount() - 1))));
  out.front() = from;
  out.back() = to;
  return out;
}

tsp::AcsOptions TourOptions::acs(int n) const {
  tsp::AcsOptions a;
  a.seed = seed;
  a.max_iterations = acs_iterations;
  a.ants = acs_ants;
  a.q0 = acs_q0;
  a.beta = acs_beta;
  a.rho = acs_rho;
  a.xi = acs_xi;
  a.candidates = std::min(acs_candidates, n - 1);
  return a;
}

TourResult plan_cleanup_tour(const CoveragePlanner& planner, const safety::SafetyCheck& check,
                             const RobotModel& robot, const Eigen::Vector3d& start,
                             const std::vector<Eigen::Vector3d>& checkpoints,
                             const std::vector<Eigen::Vector3d>& targets, const TourOptions& o) {
  TourResult result;
  // 1. Stops by greedy set cover of the checkpoints.
  // A checkpoint's own target lies exactly this far away (rounding aside).
  const double reach = kTourReachFraction * o.cleaning_radius_mm + 1e-6;
  std::vector<char> covered(checkpoints.size(), 0);
  std::vector<Eigen::Vector3d> stops;
  for (size_t i = 0; i < checkpoints.size(); ++i) {
    if ((checkpoints[i] - start).norm() <= reach) covered[i] = 1;
  }
  while (static_cast<int>(stops.size()) < o.max_stops) {
    int best = -1, best_count = 0;
    for (size_t c = 0; c < targets.size(); ++c) {
      int count = 0;
      for (size_t i = 0; i < checkpoints.size(); ++i) {
        if (!covered[i] && (checkpoints[i] - targets[c]).norm() <= reach) ++count;
      }
      if (count > best_count) {
        best_count = count;
        best = static_cast<int>(c);
      }
    }
    if (best < 0) break;
    stops.push_back(targets[static_cast<size_t>(best)]);
    for (size_t i = 0; i < checkpoints.size(); ++i) {
      if ((checkpoints[i] - targets[static_cast<size_t>(best)]).norm() <= reach) covered[i] = 1;
    }
  }
  if (stops.empty()) return result;
  // 2. Travel costs, evaluated lazily. Every pair starts at the straight distance, a lower
  // bound of any transfer; the pairs of each stop's candidate list, and then every pair the
  // best order uses, get their real cost (the straight leg if it is clear, else an OMPL
  // transfer), and the order is found again until it uses only real costs. All pairs up front
  // cost 13 s of CPU for 276 stops, nearly all of it checking straight legs no order would use.
  const int n = static_cast<int>(stops.size()) + 1;
  std::vector<Eigen::Vector3d> nodes = {start};
  nodes.insert(nodes.end(), stops.begin(), stops.end());
  tsp::CostMatrix cost(n);
  double largest = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      const double d = (nodes[static_cast<size_t>(i)] - nodes[static_cast<size_t>(j)]).norm();
      cost.set(i, j, d);
      largest = std::max(largest, d);
    }
  }
  // Pairs without a transfer get a cost no order would choose while another exists.
  const double no_transfer = 1000.0 * (largest + 1.0) * n;
  std::vector<std::vector<std::vector<Eigen::Vector3d>>> legs(
      static_cast<size_t>(n), std::vector<std::vector<Eigen::Vector3d>>(static_cast<size_t>(n)));
  std::vector<char> known(static_cast<size_t>(n) * static_cast<size_t>(n), 0);
  auto store = [&](int i, int j, std::vector<Eigen::Vector3d> leg) {
    legs[static_cast<size_t>(i)][static_cast<size_t>(j)] = leg;
    std::reverse(leg.begin(), leg.end());
    legs[static_cast<size_t>(j)][static_cast<size_t>(i)] = std::move(leg);
  };
  // Gives (i, j) its real cost; true if that is more than the bound it had.
  auto evaluate = [&](int i, int j) {
    if (i > j) std::swap(i, j);
    char& done = known[static_cast<size_t>(i) * static_cast<size_t>(n) + static_cast<size_t>(j)];
    if (done) return false;
    done = 1;
    ++result.evaluated_legs;
    const Eigen::Vector3d& a = nodes[static_cast<size_t>(i)];
    const Eigen::Vector3d& b = nodes[static_cast<size_t>(j)];
    if (planner.segment_clear(a, b, o.step_mm)) {
      store(i, j, straight(a, b, o.step_mm));
      return false;  // the bound itself
    }
    ++result.planned_legs;
    const uint32_t seed = static_cast<uint32_t>(
        o.seed * 1000003u + static_cast<uint64_t>(i) * 4099u + static_cast<uint64_t>(j));
    std::vector<Eigen::Vector3d> leg = plan_transfer(check, robot, a, b, o, seed);
    if (leg.empty()) {
      ++result.failed_legs;
      cost.set(i, j, no_transfer);
      return true;
    }
    cost.set(i, j, path_length(leg));
    store(i, j, std::move(leg));
    return true;
  };
  const tsp::AcsOptions acs = o.acs(n);
  {
    const tsp::NeighbourLists nearest(cost, acs.candidates);
    for (int i = 0; i < n; ++i) {
      for (int k = 0; k < acs.candidates; ++k) evaluate(i, nearest.of(i)[k]);
    }
  }
  // 3. Order.
  std::vector<int> order;
  if (n == 2) {
    order = {0, 1};
  } else {
    // Each round gives at least one more pair its real cost, so this ends; the cap only bounds
    // the time (the order then keeps what it found, its legs all real below).
    constexpr int kMaxRounds = 50;
    for (int round = 0;; ++round) {
      const tsp::AcsResult r = tsp::solve_open_path(cost, 0, acs);
      order = r.tour;
      result.nearest_neighbour_cost_mm = r.initial_cost;
      ++result.orderings;
      bool raised = false;
      for (size_t k = 1; k < order.size(); ++k) raised = evaluate(order[k - 1], order[k]) || raised;
      if (!raised || round + 1 == kMaxRounds) break;
    }
  }
  // 4. The path (legs that have no transfer are skipped, with their stop).
  int at = 0;
  result.path.append(start, -1, PathKind::kTour);
  for (size_t k = 1; k < order.size(); ++k) {
    const int next = order[k];
    evaluate(at, next);  // after a stop without a transfer, a pair the order did not use
    const auto& leg = legs[static_cast<size_t>(at)][static_cast<size_t>(next)];
    if (leg.empty()) continue;
    for (size_t m = 1; m < leg.size(); ++m) result.path.append(leg[m], -1, PathKind::kTour);
    result.cost_mm += cost(at, next);
    ++result.visited;
    at = next;
  }
  return result;
}

}  // namespace vitreo::planner
