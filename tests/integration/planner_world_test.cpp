// The planner node in the lockstep world with the real simulator and supervisor: it plans on
// the model, streams trajectories the supervisor accepts, splices re-plans without jumps and
// clears the vitreous it passes. The test stands in for the mapper with the fit of the
// simulated eye's true retina (a converged map, so that its bound is a true bound) whose sigma
// changes every second (every change is a re-plan), so that the planner alone is under test;
// the simulator's ground truth judges safety.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <string>

#include "../planner/planner_test_support.hpp"
#include "../support/no_thread.hpp"
#include "../support/rejected_trajectories.hpp"
#include "../support/rejection_count.hpp"
#include "../support/world_truth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/coverage_t.hpp"
#include "vitreo/operator_command_t.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/robot_sim/eye_model.hpp"
#include "vitreo/supervisor_status_t.hpp"
#include "vitreo/trajectory_t.hpp"
#include "vitreo/world/lockstep_world.hpp"
#include "vitreo/world/scenario.hpp"

namespace vitreo::world {
namespace {

// The fit of the simulated eye's true retina (a converged map, so that its bound is a true
// bound) with a uniform sigma.
class TrueRetina {
 public:
  TrueRetina(const SystemConfig& config, const LockstepWorld& world)
      : grid_(model_grid(config, world.robot())) {
    const robot_sim::EyeModel eye = robot_sim::EyeModel::load(config.robot_sim.eye_file);
    points_ = planner::testing::fit_control_points(
        grid_, [&](double phi, double psi) { return eye.retina_range_mm(phi, psi).value_or(0.0); });
  }
  RetinaModel model(double sigma) const {
    // Fully correlated control points: sigma(phi, psi) = sigma exactly.
    const CovarianceBand layout(grid_);
    std::vector<double> band(static_cast<size_t>(grid_.size() * layout.width()), sigma * sigma);
    return RetinaModel(BsplineSurface(grid_, points_), std::move(band), 0.0);
  }
  // Fully correlated control points with sigma 0.03 mm, except the one of the largest weight at
  // (phi, psi), whose sigma brings the bound there to bound_mm (k: the bound's multiplier): a
  // narrow spike of the bound towards the entry point, about a knot wide.
  RetinaModel model_with_spike(double phi, double psi, double bound_mm, double k) const {
    const double base = 0.03;
    const BasisRow h = basis_row(grid_, phi, psi);
    int peak = 0;
    for (int i = 1; i < h.count; ++i) {
      if (h.weight[static_cast<size_t>(i)] > h.weight[static_cast<size_t>(peak)]) peak = i;
    }
    const BsplineSurface surface(grid_, points_);
    const double needed_sigma = (surface.value(phi, psi) - bound_mm) / k;
    Eigen::VectorXd sigma = Eigen::VectorXd::Constant(grid_.size(), base);
    sigma[h.index[static_cast<size_t>(peak)]] =
        base + (needed_sigma - base) / h.weight[static_cast<size_t>(peak)];
    const CovarianceBand layout(grid_);
    const size_t width = static_cast<size_t>(layout.width());
    std::vector<double> band(static_cast<size_t>(grid_.size()) * width, 0.0);
    for (int i = 0; i < grid_.num_phi(); ++i) {
      for (int j = 0; j < grid_.num_psi(); ++j) {
        for (size_t k_slot = 0; k_slot < width; ++k_slot) {
          const int ii = i + layout.offsets()[k_slot].first;
          const int jj = j + layout.offsets()[k_slot].second;
          if (ii < 0 || jj < 0 || ii >= grid_.num_phi() || jj >= grid_.num_psi()) continue;
          band[static_cast<size_t>(grid_.index(i, j)) * width + k_slot] =
              sigma[grid_.index(i, j)] * sigma[grid_.index(ii, jj)];
        }
      }
    }
    return RetinaModel(surface, std::move(band), 0.0);
  }

 private:
  SplineGrid grid_;
  Eigen::VectorXd points_;
};

// The planner in the lockstep world with the fit of the true retina standing in for the mapper
// (sigma 0.03 mm, a new model at 20 Hz), the procedure started.
struct StandInWorld {
  explicit StandInWorld(PlannerNode::Planning planning = PlannerNode::Planning::kInline,
                        const std::function<void(SystemConfig*)>& adjust = {})
      : config(default_config(adjust)), world(config, options(planning)), retina(config, world) {
    world.stand_in_mapper(retina.model(0.03), 20.0);
  }
  static SystemConfig default_config(const std::function<void(SystemConfig*)>& adjust) {
    SystemConfig c = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    if (adjust) adjust(&c);
    return c;
  }
  static WorldOptions options(PlannerNode::Planning planning) {
    WorldOptions o;
    o.run_mapper = false;
    o.planning = planning;
    return o;
  }
  // The k-th of a series of new models, sigma alternating between 0.03 and 0.025 mm: each one
  // is a re-plan.
  void new_model(int k) { world.stand_in_mapper(retina.model(k % 2 ? 0.03 : 0.025), 20.0); }
  // Starts the procedure and runs onto the first layer, past the slow bridge down the axis from
  // the trocar's end.
  bool start_onto_the_first_layer() {
    if (!start_procedure(world)) return false;
    world.run_for(20.0);
    return true;
  }
  // Ground truth: the tip sphere never came closer than the margin, nor into the trocar.
  void expect_safe() const { vitreo::testing::expect_kept_truth(world, config.procedure); }
  const SystemConfig config;
  LockstepWorld world;
  const TrueRetina retina;
};

using vitreo::testing::RejectionCount;

// The supervisor's rejections whose text contains `what`, from now on (looked at after each step
// the test takes).
RejectionCount rejections_from_now(const LockstepWorld& world, const char* what) {
  return RejectionCount(what, world.supervisor_status().trajectories_rejected);
}

// Runs the world for `seconds` in steps of 0.1 s and returns how many trajectories the
// supervisor rejected meanwhile as not continuing the robot at rest (*seen is the count so far).
int run_counting_rest_rejections(LockstepWorld& world, double seconds, int64_t* seen) {
  RejectionCount rest("the robot at rest", *seen);
  for (int i = 0; i < static_cast<int>(std::lround(seconds / 0.1)); ++i) {
    world.run_for(0.1);
    rest.observe(world.supervisor_status());
  }
  *seen = rest.seen;
  return rest.count;
}

TEST(PlannerRetreat, EndsShallowerThanTheTipAndNeverAtTheTrocarsEnd) {
  const double top = 3.5;
  EXPECT_DOUBLE_EQ(PlannerNode::retreat_depth_mm(20.0, top), top + 0.2);
  EXPECT_DOUBLE_EQ(PlannerNode::retreat_depth_mm(top + 0.25, top), top + 0.15);
  for (const double gap : {0.12, 0.1, 0.05, 0.04, 0.02, 0.01, 0.001}) {
    const double to = PlannerNode::retreat_depth_mm(top + gap, top);
    EXPECT_LT(to, top + gap) << gap;  // there always is a retreat
    EXPECT_GT(to, top) << gap;
    EXPECT_GE(to, top + std::min(0.02, 0.5 * gap) - 1e-12) << gap;
  }
}

TEST(PlannerWorld, StreamsSplicesAndClearsSafely) {
  StandInWorld stand_in;
  const SystemConfig& config = stand_in.config;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(start_procedure(world)) << world.supervisor().reason_text();

  int64_t trajectories = 0;
  vitreo::planner_status_t status{};
  vitreo::coverage_t coverage{};
  // On every supervisor status (10 Hz and at each change of state): splice rejections, and
  // holds for a trajectory that ran out before its successor came.
  RejectionCount splice_rejections = rejections_from_now(world, "does not continue");
  int ran_out = 0;
  std::string ran_out_text;
  world.on_channel(
      channels::kSupervisorStatus, [&](const std::string&, const std::vector<uint8_t>& b) {
        vitreo::supervisor_status_t st{};
        st.decode(b.data(), 0, static_cast<int>(b.size()));
        splice_rejections.observe(st);
        if (st.reason_code == static_cast<int8_t>(SupervisorReason::kTrajectoryEnded)) {
          ++ran_out;
          ran_out_text = st.reason_text;
        }
      });
  world.on_channel(channels::kTrajectory,
                   [&](const std::string&, const std::vector<uint8_t>&) { ++trajectories; });
  world.on_channel(channels::kPlannerStatus,
                   [&](const std::string&, const std::vector<uint8_t>& b) {
                     status.decode(b.data(), 0, static_cast<int>(b.size()));
                   });
  world.on_channel(channels::kCoverage, [&](const std::string&, const std::vector<uint8_t>& b) {
    coverage.decode(b.data(), 0, static_cast<int>(b.size()));
  });
  const int64_t blocked_before = world.supervisor().setpoints_blocked();
  for (int k = 0; k < 25; ++k) {
    // A new model every second (alternating sigma): the planner re-plans and splices.
    stand_in.new_model(k);
    world.run_for(1.0);
  }
  const auto& s = world.supervisor_status();
  EXPECT_GE(s.trajectories_accepted, 5);
  EXPECT_EQ(splice_rejections.count, 0) << splice_rejections.last;
  // Never in a hold of the planner's making: no trajectory ran out, no setpoint was blocked.
  EXPECT_EQ(ran_out, 0) << ran_out_text;
  EXPECT_EQ(world.supervisor().setpoints_blocked(), blocked_before);
  EXPECT_EQ(s.state, static_cast<int8_t>(vitreo::supervisor_status_t::STATE_RUNNING))
      << s.reason_text;
  // Progress through the layers, on the newest model, reported.
  EXPECT_GE(status.layer_index, 2);
  EXPECT_GT(status.layer_count, 8);
  EXPECT_GT(status.path_length_mm, 1000.0);
  EXPECT_GE(status.model_seq, 0);
  EXPECT_GT(coverage.cleared, 50);
  EXPECT_EQ(coverage.total, coverage.cleared + coverage.not_yet_reached + coverage.unreachable);
  EXPECT_GT(trajectories, 10);
  // Ground truth: the tip sphere never came closer than the margin, nor into the trocar.
  vitreo::testing::expect_kept_truth(world, config.procedure);
}

// A re-plan's trajectory goes out after the layers it reaches; the rest of the re-plan (the next
// layer where it waited, a later layer's refresh) follows on the same model before the next state
// is handled, and the splices go on from the plan it leaves.
// On the planning thread too, where a newer model comes during nearly every re-plan.
class PlannerWorldModes : public ::testing::TestWithParam<PlannerNode::Planning> {};

TEST_P(PlannerWorldModes, TheRestOfAReplanFollowsItsTrajectory) {
  StandInWorld stand_in(GetParam());
  LockstepWorld& world = stand_in.world;
  const bool inline_planning = GetParam() == PlannerNode::Planning::kInline;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  // The planner is the planning thread's while a plan runs.
  ASSERT_TRUE(world.run_until([&] { return !world.planner()->plan_running(); }, 2.0));
  const planner::CoveragePlanner& planner = world.planner()->planner();
  const int layers = planner.layer_count();
  std::vector<std::vector<double>> outer_before;
  for (int l = 0; l < layers; ++l) outer_before.push_back(planner.layer(l).boundary.outer_alpha);
  RejectionCount continuity = rejections_from_now(world, "does not continue");
  const size_t replans_before = world.planner()->replan_latencies_ms().size();
  for (int k = 0; k < 120; ++k) {
    // A new model every 0.1 s, as from the mapper, each with a new sigma: every layer refreshed
    // moves.
    world.stand_in_mapper(stand_in.retina.model(0.03 + 0.0002 * (k + 1)), 20.0);
    world.run_for(0.1);
    continuity.observe(world.supervisor_status());
    if (inline_planning && k % 10 == 9) {
      EXPECT_FALSE(planner.refresh_pending()) << "t " << world.time_s();
    }
  }
  ASSERT_TRUE(world.run_until([&] { return !world.planner()->plan_running(); }, 2.0));
  EXPECT_GE(world.planner()->replan_latencies_ms().size(), replans_before + 10);
  // The far layers (the first ones are near, or cleared) are refreshed one per re-plan, in turn.
  ASSERT_EQ(planner.layer_count(), layers);
  int refreshed = 0;
  for (int l = 4; l < layers; ++l) {
    if (planner.layer(l).boundary.outer_alpha != outer_before[static_cast<size_t>(l)]) ++refreshed;
  }
  EXPECT_GE(refreshed, std::min(layers - 4, 8));
  std::printf("%zu re-plans; %d of the %d far layers refreshed\n",
              world.planner()->replan_latencies_ms().size() - replans_before, refreshed,
              layers - 4);
  EXPECT_EQ(continuity.count, 0) << continuity.last;
  stand_in.expect_safe();
}

INSTANTIATE_TEST_SUITE_P(Planning, PlannerWorldModes,
                         ::testing::Values(PlannerNode::Planning::kInline,
                                           PlannerNode::Planning::kBackground));

// After every re-plan the node rebuilds its plan from the robot's layer on and locates the
// robot's progress on it again: the progress's point stays where it was, to how far the new
// model moves the lines (sigma 0.03 / 0.025 mm: about 0.02 mm), also while the robot is on the
// transfer into a layer (the rebuilt plan once left that transfer out, and the progress went to
// the nearest line, once 115 mm along the layer).
TEST(PlannerWorld, AReplanLeavesTheProgressWhereItWasAlsoOnATransfer) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  const PlannerNode& node = *world.planner();
  int rebuilds = 0, on_transfers = 0;
  double worst_mm = 0.0, worst_on_transfer_mm = 0.0;
  for (int step = 0; step < 120000 && on_transfers < 3; ++step) {
    if (step % 100 == 0) stand_in.new_model(step / 100);  // a new model every 0.1 s
    const planner::TipPath& plan = node.plan();
    const Eigen::Vector3d before = plan.at(node.plan_progress_mm());
    const bool on_transfer =
        plan[plan.index_at(node.plan_progress_mm())].kind == planner::PathKind::kTransfer;
    const int64_t version = node.plan_version();
    world.run_for(0.001);  // one state: the tip moves by 5 um at most
    if (node.plan_version() == version || node.phase() != PlannerNode::Phase::kLayers) continue;
    const double moved_mm = (node.plan().at(node.plan_progress_mm()) - before).norm();
    ++rebuilds;
    worst_mm = std::max(worst_mm, moved_mm);
    if (on_transfer) {
      ++on_transfers;
      worst_on_transfer_mm = std::max(worst_on_transfer_mm, moved_mm);
      const planner::TipPath& now = node.plan();
      EXPECT_EQ(now[now.index_at(node.plan_progress_mm())].kind, planner::PathKind::kTransfer)
          << "t " << world.time_s();
    }
  }
  ASSERT_GE(on_transfers, 1) << rebuilds << " re-plans, none on a transfer";
  EXPECT_LE(worst_mm, 0.1);
  std::printf(
      "%d re-plans (%d on a transfer): the progress's point moved %.4f mm at most (%.4f on "
      "a transfer)\n",
      rebuilds, on_transfers, worst_mm, worst_on_transfer_mm);
  stand_in.expect_safe();
}

// With the planner on its own thread (as the process runs it), the world goes on while a plan
// is made: the planner keeps taking states and publishing its status, and each trajectory goes
// out from the state current when its plan is done, which the supervisor accepts.
TEST(PlannerWorld, PlansOnItsOwnThreadWhileTheWorldGoesOn) {
  StandInWorld stand_in(PlannerNode::Planning::kBackground);
  const SystemConfig& config = stand_in.config;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(start_procedure(world)) << world.supervisor().reason_text();

  PlannerNode& planner = *world.planner();
  int statuses_while_planning = 0, trajectories = 0;
  double worst_age_s = 0.0;
  world.on_channel(channels::kPlannerStatus, [&](const std::string&, const std::vector<uint8_t>&) {
    if (planner.plan_running()) ++statuses_while_planning;
  });
  // Rejections of what the thread changes: stale or misspliced trajectories (the supervisor's
  // acceleration check may refuse a first cubic at the splice, as with inline plans).
  int64_t rejections_seen = 0;
  int stale_or_misspliced = 0;
  world.on_channel(channels::kSupervisorStatus,
                   [&](const std::string&, const std::vector<uint8_t>& b) {
                     vitreo::supervisor_status_t st{};
                     st.decode(b.data(), 0, static_cast<int>(b.size()));
                     if (st.trajectories_rejected <= rejections_seen) return;
                     rejections_seen = st.trajectories_rejected;
                     if (st.last_rejection.find("too long ago") != std::string::npos ||
                         st.last_rejection.find("does not continue") != std::string::npos) {
                       ++stale_or_misspliced;
                     }
                   });
  world.on_channel(channels::kTrajectory, [&](const std::string&, const std::vector<uint8_t>& b) {
    vitreo::trajectory_t t{};
    t.decode(b.data(), 0, static_cast<int>(b.size()));
    worst_age_s = std::max(worst_age_s, world.time_s() - 1e-6 * static_cast<double>(t.utime));
    ++trajectories;
  });
  // Robot time runs as fast as the world can step it, several seconds during the first plan
  // (more on a loaded machine: the counts below start once it is done); models change every
  // second (re-plans on the thread).
  ASSERT_TRUE(
      world.run_until([&] { return world.supervisor_status().trajectories_accepted > 0; }, 60.0))
      << world.supervisor_status().reason_text;
  for (int k = 0; k < 20; ++k) {
    stand_in.new_model(k);
    for (int i = 0; i < 100; ++i) world.run_for(0.01);
  }
  const auto& s = world.supervisor_status();
  EXPECT_GT(statuses_while_planning, 5) << "the node's status stopped while it planned";
  EXPECT_GT(trajectories, 5);
  EXPECT_LE(worst_age_s, 0.002) << "a trajectory went out from an old state";
  EXPECT_GE(s.trajectories_accepted, 5);
  EXPECT_EQ(stale_or_misspliced, 0) << s.last_rejection;
  EXPECT_LE(s.trajectories_rejected, 2) << s.last_rejection;
  EXPECT_EQ(s.state, static_cast<int8_t>(vitreo::supervisor_status_t::STATE_RUNNING))
      << s.reason_text;
  vitreo::testing::expect_kept_truth(world, config.procedure);
}

// Where the system has no thread to give, the planning thread's node plans in the handler, as
// the lockstep world does, rather than waiting for a plan that never comes.
TEST(PlannerWorld, WithNoThreadToBeHadItPlansInTheHandler) {
  StandInWorld stand_in(PlannerNode::Planning::kBackground);
  LockstepWorld& world = stand_in.world;
  PlannerNode& planner = *world.planner();
  int starts = 0;
  planner.set_thread_start([&](std::function<void()> job) {
    ++starts;
    return testing::no_thread_to_be_had(job);
  });
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  ASSERT_GT(world.supervisor_status().trajectories_accepted, 0)
      << world.supervisor_status().reason_text;
  const size_t replans_before = planner.replan_latencies_ms().size();
  const int64_t accepted_before = world.supervisor_status().trajectories_accepted;
  for (int k = 0; k < 5; ++k) {
    stand_in.new_model(k);
    for (int i = 0; i < 100; ++i) {
      world.run_for(0.01);
      ASSERT_FALSE(planner.plan_running()) << "t " << world.time_s();
    }
  }
  EXPECT_GE(planner.replan_latencies_ms().size(), replans_before + 5);
  EXPECT_GT(starts, 5);  // every job asked for a thread
  EXPECT_GT(world.supervisor_status().trajectories_accepted, accepted_before + 3);
  EXPECT_EQ(world.supervisor_status().state,
            static_cast<int8_t>(vitreo::supervisor_status_t::STATE_RUNNING))
      << world.supervisor_status().reason_text;
  stand_in.expect_safe();
}

// A trajectory from rest holds still at its start for as long as the supervisor would take it
// at all (trajectory_max_age_s): one that reaches the supervisor late, but not too late, still
// continues the resting setpoint. Over UDP with censored scans, trajectories from rest reached
// it 0.33-0.46 s after their first point; with a hold of splice_lead_s (0.3 s) each was rejected.
TEST(PlannerWorld, ATrajectoryFromRestThatArrivesLateStillContinuesTheRestingRobot) {
  StandInWorld stand_in;
  const SystemConfig& config = stand_in.config;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  const double delay_s = 0.9 * config.supervisor.trajectory_max_age_s;
  ASSERT_GT(delay_s, config.planner.splice_lead_s);
  world.add_fault(channels::kTrajectory, [&](Packet*, int64_t* delay_us) {
    *delay_us = static_cast<int64_t>(delay_s * 1e6);
    return Verdict::kDelay;
  });
  // Each pause ends in a trajectory from rest along the plan.
  int64_t rejected_seen = world.supervisor_status().trajectories_rejected, rest_rejections = 0;
  int restarts = 0;
  for (int k = 0; k < 4; ++k) {
    ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::PAUSE));
    world.run_for(1.0);
    ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::RESUME));
    const int64_t accepted = world.supervisor_status().trajectories_accepted;
    rest_rejections += run_counting_rest_rejections(world, 5.0, &rejected_seen);
    if (world.supervisor_status().trajectories_accepted > accepted) ++restarts;
  }
  EXPECT_EQ(rest_rejections, 0) << world.supervisor_status().last_rejection;
  EXPECT_EQ(restarts, 4) << "no trajectory accepted after a pause";
  stand_in.expect_safe();
}

// After a pause in the supervisor's states it holds where the robot was when they came again;
// the robot, moving then, brakes past that point and comes back. It passes through zero velocity
// at the turn, away from the held setpoint: a trajectory from rest planned from that state does
// not continue the setpoint. Over UDP with censored scans such trajectories were rejected
// ("does not continue the current setpoint (the robot at rest ...)"), each costing a retry. The
// planner plans from rest only once the robot has rested for a while.
TEST(PlannerWorld, AfterAPauseInTheSupervisorsStatesTheNextTrajectoryStartsWhereTheRobotRests) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  int64_t rejected_seen = world.supervisor_status().trajectories_rejected, rest_rejections = 0;
  int pauses = 0;
  for (int k = 0; k < 8; ++k) {
    world.run_for(2.0 + 0.37 * k);
    const double* v = world.robot_state().joint_velocity;
    if (std::abs(v[kPhi]) + std::abs(v[kPsi]) < 0.05) continue;  // not moving: no overshoot
    ++pauses;
    world.stop_node(NodeId::kSupervisor);
    world.run_for(0.03);  // longer than state_timeout_s (0.02)
    world.resume_node(NodeId::kSupervisor);
    rest_rejections += run_counting_rest_rejections(world, 2.0, &rejected_seen);
  }
  ASSERT_GE(pauses, 4) << "the robot was not moving";
  EXPECT_EQ(rest_rejections, 0) << world.supervisor_status().last_rejection;
  stand_in.expect_safe();
}

// A stall (trajectories go out, the robot gets no farther along the plan) is skipped after 30 s
// of the supervisor taking trajectories, however often the plan is re-made meanwhile; a pause of
// the same length is no stall. Here the supervisor rejects every trajectory: a fault moves each
// one's first point 0.5 mm deeper, so it no longer continues the setpoint. Before the progress was
// summed over plan versions, the re-plan every second reset the stall's clock, and the planner
// retried for ever. The skip then takes the next trajectory from rest onto the plan past it: it
// once joined where the robot rested, skipping nothing, because the robot's nearest point of the
// plan is where it rests, and the progress had been left behind the robot while a trajectory of
// an older plan streamed.
// Models every 0.3 s whose sigma alternates between 0.03 and 0.2 mm move the lines by ~0.6 mm
// each time, faster than the robot follows a plan. Every re-plan is spliced onto what streams,
// and the supervisor must reject none of them as not continuing its setpoint:
// - some splices leave the robot's motion too sharply for a joint's acceleration at the first
//   splice point; the node splices later (0.2 or 0.5 s on), onto the same streaming trajectory;
// - some come within the hold of a trajectory from rest (one cubic from its first point to its
//   start 0.55 s later), where the splice point's velocity must stay as it was: changed, it bent
//   the cubic the robot was on, and the supervisor rejected trajectory 29 (insertion off by
//   2.6 um, 0.1 s into the hold of 28).
// Measured: 2 trajectories published at a later splice, none failed at every splice point, no
// rejection (some when the splice point's velocity is changed within the hold too).
// Deterministic; a change of the planner's timing may need another rhythm to reproduce both:
// with 7.5 s trajectories instead of 15 s, models every 0.3 s no longer made a later splice, and
// with the plan's corners rounded models every 0.25 s no longer did (0.2, 0.3 and 0.35 s do).
TEST(PlannerWorld, FastReplansSpliceOnWhatStreamsOverAJointLimitAndOntoAHoldFromRest) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  RejectionCount continuity = rejections_from_now(world, "does not continue");
  const int64_t accepted_before = world.supervisor_status().trajectories_accepted;
  for (int k = 0; k < 83; ++k) {  // 25 s
    world.stand_in_mapper(stand_in.retina.model(k % 2 ? 0.03 : 0.2), 20.0);
    world.run_for(0.3);
    continuity.observe(world.supervisor_status());
  }
  const PlannerNode& planner = *world.planner();
  std::printf(
      "%d trajectories published at a later splice, %d failed at every splice point, %lld "
      "accepted\n",
      planner.later_splices(), planner.failed_at_splices(),
      static_cast<long long>(world.supervisor_status().trajectories_accepted - accepted_before));
  EXPECT_GE(planner.later_splices(), 1);
  EXPECT_EQ(continuity.count, 0) << continuity.last;
  EXPECT_GT(world.supervisor_status().trajectories_accepted, accepted_before + 20);
  stand_in.expect_safe();
}

// A re-plan copies the streaming trajectory up to its splice point, splice_lead_s ahead, and that
// prefix was checked on an older model. Here a new model's bound forbids the prefix alone: a
// spike of it about a knot wide, on the ray through where the tip will be halfway to the splice
// point, 0.7 mm beyond it (the tip's clearance there 0.45 mm < 0.5). The tip now, at the splice
// point and past it stays clear. (A lead of 1 s, not 0.3, leaves the tip 1.7 mm apart at those
// points: a spike narrow enough for 0.3 s at 3.5 mm/s needs finer knots than the model has.)
// Every TRAJECTORY that goes out on that model must pass its check from its own time on.
// Measured: 1 refused, then 5 published on the spike in 3 s, passing. With the prefix left out of
// the planner's check (checked from the splice point on), none was refused and trajectory 8 went
// out inside the spike's margin 0.26 s after its start.
TEST(PlannerWorld, ANewModelThatForbidsOnlyTheCopiedPrefixKeepsTheSpliceFromGoingOut) {
  const double lead_s = 1.0;
  StandInWorld stand_in(PlannerNode::Planning::kInline, [&](SystemConfig* c) {
    c->planner.splice_lead_s = lead_s;
    // as the configuration requires, above the lead
    c->supervisor.trajectory_max_age_s = lead_s + 0.2;
  });
  LockstepWorld& world = stand_in.world;
  std::map<int64_t, vitreo::trajectory_t> published;
  world.on_channel(channels::kTrajectory, [&](const std::string&, const std::vector<uint8_t>& b) {
    vitreo::trajectory_t t;
    t.decode(b.data(), 0, static_cast<int>(b.size()));
    published[t.seq] = t;
  });
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  world.run_for(10.0);
  const int64_t streaming = world.supervisor_status().accepted_trajectory_seq;
  ASSERT_EQ(published.count(streaming), 1u);
  const RobotModel& robot = world.robot();
  auto pose_ahead = [&](double ahead_s) {
    return sample_message(published[streaming], world.utime() + std::llround(ahead_s * 1e6))
        .position;
  };
  const DirectionDepth mid = to_direction_depth(robot.tip_position(pose_ahead(0.5 * lead_s)));
  const double k = world.supervisor().check().k_sigma();
  const RetinaModel spike =
      stand_in.retina.model_with_spike(mid.phi, mid.psi, mid.depth_mm + 0.7, k);
  safety::SafetyCheck check(stand_in.config.procedure, stand_in.config.supervisor.check, robot);
  check.set_model(spike);
  ASSERT_FALSE(check.check_pose(pose_ahead(0.5 * lead_s)).ok());
  for (const double clear_s : {0.0, lead_s, 1.5 * lead_s}) {
    ASSERT_TRUE(check.check_pose(pose_ahead(clear_s)).ok())
        << clear_s << " s ahead: clearance "
        << check.check_pose(pose_ahead(clear_s)).tip_clearance_mm;
  }
  const int64_t spike_seq = 1000000;
  world.set_next_model_seq(spike_seq);
  const int failed_before = world.planner()->failed_trajectories();
  world.stand_in_mapper(spike, 20.0);
  world.run_for(3.0);
  int checked = 0;
  for (const auto& [seq, t] : published) {
    if (t.model_seq < spike_seq) continue;
    const safety::PathReport report = check.check_waypoints(waypoints_from_message(t), t.utime);
    EXPECT_TRUE(report.ok()) << "trajectory " << seq << ": " << report.describe(t.utime);
    ++checked;
  }
  std::printf("%d trajectories published on the spike, %d refused (%s)\n", checked,
              world.planner()->failed_trajectories() - failed_before,
              world.planner()->last_message().c_str());
  EXPECT_GT(world.planner()->failed_trajectories(), failed_before);
  // And the planner goes on: trajectories on the spike do go out, so the check above ran.
  EXPECT_GE(checked, 1);
  stand_in.expect_safe();
}

// A model can leave nothing of the layers: here the bound becomes a sphere of 2.5 mm radius
// through the entry point while the robot works on the first layer, and no layer has a free part
// left. The planner goes on to the cleanup tour (nothing is reachable) and the retreat. Before,
// nothing was ever published from the empty plan and the layers never ended: a whole lockstep
// run with censored scans waited so on its last layer, the tip withdrawn clear by the
// supervisor, from 430 s to its limit of 2400 s. Here the supervisor withdraws the tip to the
// retract depth, still inside the new margin, and waits for the operator; the operator's ABORT
// ends it, and the planner with it.
TEST(PlannerWorld, AModelThatLeavesNothingOfTheLayersEndsThemForTheTourAndTheRetreat) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  ASSERT_EQ(world.planner()->phase(), PlannerNode::Phase::kLayers);
  world.stand_in_mapper(sphere_model(model_grid(stand_in.config, world.robot()), 2.5, 0.03), 20.0);
  ASSERT_TRUE(
      world.run_until([&] { return world.planner()->phase() != PlannerNode::Phase::kLayers; }, 5.0))
      << world.planner()->last_message();
  EXPECT_NE(world.planner()->last_message().find("nothing of the layers is left"),
            std::string::npos)
      << world.planner()->last_message();
  EXPECT_EQ(world.planner()->phase(), PlannerNode::Phase::kRetreat);
  EXPECT_EQ(world.planner()->coverage().counts().not_yet_reached, 0);
  ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::ABORT, 2.0));
  EXPECT_TRUE(world.run_until(
      [&] { return world.supervisor_status().state == vitreo::supervisor_status_t::STATE_DONE; },
      20.0))
      << world.supervisor().reason_text();
  world.run_for(0.5);
  EXPECT_EQ(world.planner()->phase(), PlannerNode::Phase::kComplete);
  stand_in.expect_safe();
}

// A trajectory that ends before the splice point is no splice: the next one starts from rest,
// and only once the robot rests at that end. Here the planner stops (it hears and sends nothing,
// like a planner starved of its processor) while the streaming trajectory runs on, and comes
// back 0.2 s before that trajectory ends, the robot braking into its end. A trajectory from rest
// planned from that moving state did not continue the setpoint; over UDP with censored scans one
// was rejected 0.011 rad off, and the lockstep run with censored scans had 5 such rejections.
TEST(PlannerWorld, BackJustBeforeTheStreamingTrajectoryEndsItWaitsForTheRobotToRestThere) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  std::map<int64_t, int64_t> end_us;  // last waypoint's time of every trajectory, by seq
  world.on_channel(channels::kTrajectory, [&](const std::string&, const std::vector<uint8_t>& b) {
    vitreo::trajectory_t t{};
    t.decode(b.data(), 0, static_cast<int>(b.size()));
    if (!t.points.empty()) end_us[t.seq] = t.points.back().utime;
  });
  // Right after an acceptance, so that nothing of the planner's is on its way.
  const int64_t accepted_before = world.supervisor_status().accepted_trajectory_seq;
  ASSERT_TRUE(world.run_until(
      [&] { return world.supervisor_status().accepted_trajectory_seq != accepted_before; }, 20.0));
  world.run_for(0.1);
  const int64_t streaming_seq = world.supervisor_status().accepted_trajectory_seq;
  ASSERT_EQ(end_us.count(streaming_seq), 1u);
  const int64_t end = end_us[streaming_seq];
  ASSERT_GT(end - world.utime(), 2'000'000) << "the trajectory ends too soon for the test";
  world.stop_node(NodeId::kPlanner);
  ASSERT_TRUE(world.run_until([&] { return world.utime() >= end - 200'000; }, 20.0));
  const double* v = world.robot_state().joint_velocity;
  ASSERT_GT(std::abs(v[kPhi]) + std::abs(v[kPsi]) + std::abs(v[kInsertion]),
            world.config().supervisor.splice_velocity_tolerance)
      << "the robot is not moving into the trajectory's end";
  world.resume_node(NodeId::kPlanner);
  RejectionCount continuity = rejections_from_now(world, "does not continue");
  for (int i = 0; i < 30; ++i) {
    world.run_for(0.1);
    continuity.observe(world.supervisor_status());
  }
  EXPECT_EQ(continuity.count, 0) << continuity.last;
  // The procedure goes on from where the robot came to rest.
  const auto& s = world.supervisor_status();
  EXPECT_GT(s.accepted_trajectory_seq, streaming_seq);
  EXPECT_EQ(s.state, static_cast<int8_t>(vitreo::supervisor_status_t::STATE_RUNNING))
      << s.reason_text;
  stand_in.expect_safe();
}

TEST(PlannerWorld, AStallIsSkippedThoughEveryModelMakesANewPlanButAPauseIsNoStall) {
  StandInWorld stand_in;
  const SystemConfig& config = stand_in.config;
  LockstepWorld& world = stand_in.world;
  ASSERT_TRUE(start_procedure(world)) << world.supervisor().reason_text();
  // Skips of the plan are the planner's own count (its message is soon replaced by the next
  // rejection's; the next PLANNER_STATUS names the skip all the same, below).
  const PlannerNode& planner = *world.planner();
  double first_stall_s = -1.0, last_moving_s = 0.0;
  int k = 0;
  auto run_with_new_models = [&](double seconds) {
    for (int i = 0; i < static_cast<int>(seconds); ++i, ++k) {
      stand_in.new_model(k);
      world.run_for(1.0);
      if (first_stall_s < 0.0 && planner.skips() > 0) first_stall_s = world.time_s();
      const double* v = world.robot_state().joint_velocity;
      if (first_stall_s < 0.0 &&
          std::abs(v[kPhi]) + std::abs(v[kPsi]) + std::abs(v[kInsertion]) > 1e-4) {
        last_moving_s = world.time_s();
      }
    }
  };
  run_with_new_models(10.0);
  const int64_t accepted_before_pause = world.supervisor_status().trajectories_accepted;
  ASSERT_GE(accepted_before_pause, 2);
  // A pause longer than the stall's 30 s, with re-plans going on.
  ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::PAUSE));
  run_with_new_models(40.0);
  ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::RESUME));
  run_with_new_models(5.0);
  EXPECT_GT(world.supervisor_status().trajectories_accepted, accepted_before_pause);
  EXPECT_LT(first_stall_s, 0.0) << "a pause was taken for a stall";

  // After the skip, the next trajectory from rest joins the plan past the skipped 5 mm, not at
  // the robot's own point of it (which the nearest point of the plan is: it rests on it).
  vitreo::planner_status_t status{};
  int statuses_naming_the_skip = 0;
  world.on_channel(channels::kPlannerStatus,
                   [&](const std::string&, const std::vector<uint8_t>& b) {
                     status.decode(b.data(), 0, static_cast<int>(b.size()));
                     if (status.message.find("skipped 5 mm of the plan") != std::string::npos)
                       ++statuses_naming_the_skip;
                   });
  int after_skip = 0;  // trajectories seen once the skip was made
  double rest_s = -1.0, join_s = -1.0;
  world.on_channel(channels::kTrajectory, [&](const std::string&, const std::vector<uint8_t>& b) {
    // The first one seen after the skip went out before it (the skip follows a publication).
    vitreo::trajectory_t t{};
    t.decode(b.data(), 0, static_cast<int>(b.size()));
    if (planner.skips() != 1 || ++after_skip != 2 || status.layer_index < 1) return;
    const planner::TipPath plan = planner.planner().path_from(status.layer_index - 1);
    auto tip = [](const double* q) -> Eigen::Vector3d {
      return q[kInsertion] * direction(q[kPhi], q[kPsi]);
    };
    // Arc length and distance of p's nearest point on the plan (brute force).
    auto on_plan = [&](const Eigen::Vector3d& p, double* distance) {
      double best = 1e18, best_s = 0.0;
      for (size_t i = 0; i + 1 < plan.size(); ++i) {
        const Eigen::Vector3d a = plan[i].p, ab = plan[i + 1].p - a;
        const double u = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-18), 0.0, 1.0);
        const double d = (a + u * ab - p).norm();
        if (d < best) {
          best = d;
          best_s = plan.arc_mm(i) + u * (plan.arc_mm(i + 1) - plan.arc_mm(i));
        }
      }
      *distance = best;
      return best_s;
    };
    const Eigen::Vector3d rest = tip(t.points[1].joint_position);
    double d = 0.0;
    rest_s = on_plan(rest, &d);
    ASSERT_LT(d, 0.05) << "the robot rests off the plan (each model moves it a little)";
    for (int i = 2; i < t.num_points && join_s < 0.0; ++i) {
      const Eigen::Vector3d p = tip(t.points[static_cast<size_t>(i)].joint_position);
      if ((p - rest).norm() < 0.01) continue;  // still holding
      const double s_here = on_plan(p, &d);
      if (d < 1e-4) join_s = s_here;
    }
  });

  // Every trajectory from now on is rejected.
  const int64_t rejected_before = world.supervisor_status().trajectories_rejected;
  const double fault_s = world.time_s();
  world.add_fault(channels::kTrajectory, vitreo::testing::first_point_deeper);
  run_with_new_models(55.0);
  const auto& s = world.supervisor_status();
  EXPECT_GE(s.trajectories_rejected, rejected_before + 10) << s.last_rejection;
  // It holds where the last accepted trajectory ended, waiting for the next.
  EXPECT_EQ(s.state, static_cast<int8_t>(vitreo::supervisor_status_t::STATE_HOLD)) << s.reason_text;
  // The trajectory running when the fault began takes the robot on for up to its horizon; the
  // stall's clock starts from the last 0.5 mm of progress. The robot ends that trajectory
  // crawling along the wall at the floor speed (0.05 mm/s), so the last 0.5 mm began up to
  // 10 s before it stopped (states are looked at once a second here).
  ASSERT_GE(first_stall_s, 0.0) << "no stall skip in 55 s of rejected trajectories";
  EXPECT_GE(first_stall_s - fault_s, 30.0);
  EXPECT_GT(last_moving_s, fault_s);
  EXPECT_GE(first_stall_s - last_moving_s, 19.0);
  EXPECT_LE(first_stall_s - last_moving_s, 32.0);
  EXPECT_EQ(planner.skips(), 1) << "the next skip comes 30 s after the first";
  // The status keeps the count and the length, long after the message naming the skip is gone;
  // the status after the skip names it once, though the next rejection came in the same step.
  EXPECT_EQ(status.stretches_skipped, 1) << status.message;
  EXPECT_EQ(statuses_naming_the_skip, 1);
  EXPECT_NEAR(status.skipped_length_mm, 5.0, 1e-9);
  ASSERT_GE(rest_s, 0.0) << "no trajectory after the skip";
  ASSERT_GE(join_s, 0.0) << "the trajectory after the skip never reaches the plan";
  EXPECT_GE(join_s - rest_s, 4.9) << "joined at " << join_s << " mm, resting at " << rest_s;
  vitreo::testing::expect_kept_truth(world, config.procedure);
}

// A skip that reaches the plan's end ends the phase: there is nothing of it left to go on to.
// Here, on a bound that is a sphere of 4 mm radius through the entry point (a short plan), every
// trajectory is rejected once the robot is on the first layer, so the stall skips (every 30 s,
// each twice as long) reach the end of the layers and then of the tour. Before, the next
// trajectory went to the plan's end again: a lockstep run with censored scans could not reach
// the tour's last stop from 1,150 s on and skipped nothing every 30 s for ever. Once the
// retreat is due the trajectories get through, and the procedure ends.
TEST(PlannerWorld, ASkipToThePlansEndEndsTheLayersAndTheTour) {
  StandInWorld stand_in;
  LockstepWorld& world = stand_in.world;
  world.stand_in_mapper(sphere_model(model_grid(stand_in.config, world.robot()), 4.0, 0.03), 20.0);
  ASSERT_TRUE(stand_in.start_onto_the_first_layer()) << world.supervisor().reason_text();
  const PlannerNode& planner = *world.planner();
  ASSERT_EQ(planner.phase(), PlannerNode::Phase::kLayers);
  const int64_t accepted = world.supervisor_status().trajectories_accepted;
  const int fault = world.add_fault(channels::kTrajectory, vitreo::testing::first_point_deeper);
  // The skips made while the layers went on, and by the step that ended them (the message that
  // names the skip is overwritten by the next rejection in the same step).
  int skips_in_layers = 0, skips_at_their_end = -1;
  ASSERT_TRUE(world.run_until(
      [&] {
        if (planner.phase() == PlannerNode::Phase::kLayers) {
          skips_in_layers = planner.skips();
        } else if (skips_at_their_end < 0) {
          skips_at_their_end = planner.skips();
        }
        return planner.phase() == PlannerNode::Phase::kRetreat;
      },
      600.0))
      << "phase " << static_cast<int>(planner.phase()) << ": " << planner.last_message();
  EXPECT_EQ(skips_at_their_end, skips_in_layers + 1) << "the layers did not end on a skip";
  EXPECT_GE(skips_in_layers, 1);
  // A stalled tour is planned afresh twice before any of it is skipped.
  EXPECT_EQ(planner.tour_replans(), 2);
  EXPECT_GT(planner.skips(), skips_at_their_end) << "the tour did not end on a skip";
  EXPECT_EQ(world.supervisor_status().trajectories_accepted, accepted);
  world.remove_fault(fault);
  EXPECT_TRUE(world.run_until(
      [&] { return world.supervisor_status().state == vitreo::supervisor_status_t::STATE_DONE; },
      30.0))
      << world.supervisor().reason_text() << "; planner: " << planner.last_message();
  stand_in.expect_safe();
}

}  // namespace
}  // namespace vitreo::world
