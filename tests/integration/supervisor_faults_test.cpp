// The supervisor's fault-injection matrix, in lockstep on robot time: the real simulator and
// supervisor on the in-memory bus, with the test standing in for the mapper and the planner.
// Every test also asserts on the simulator's ground truth: the true clearance never fell below
// the 0.5 mm margin.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>

#include "../support/encode.hpp"
#include "../support/no_thread.hpp"
#include "../support/wall_clock_wait.hpp"
#include "../support/world_truth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/world/lockstep_world.hpp"
#include "vitreo/world/scenario.hpp"

namespace vitreo::world {
namespace {

using State = SupervisorState;
using Why = SupervisorReason;

using testing::encode;

class SupervisorFaults : public ::testing::Test {
 protected:
  static constexpr double kSigmaMm = 0.2;

  void SetUp() override {
    config_ = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    WorldOptions options;
    options.run_mapper = false;
    options.run_planner = false;
    options.supervisor_mesh = mesh_build_;
    world_ = std::make_unique<LockstepWorld>(config_, options);
    grid_ = model_grid(config_, world_->robot());
    model_ = std::make_unique<RetinaModel>(
        sphere_model(grid_, config_.procedure.nominal_globe_radius_mm, kSigmaMm));
    world_->stand_in_mapper(*model_, 20.0);
    if (mesh_build_ == SupervisorNode::MeshBuild::kBackground) {
      world_->step();
      ASSERT_TRUE(await_mesh());  // the operator starts on a model
    }
    ASSERT_TRUE(start_procedure(*world_)) << world_->supervisor().reason_text();
    k_sigma_ = world_->supervisor().check().k_sigma();
  }

  void TearDown() override {
    // Ground truth, whatever happened: the real tip never came closer than the margin, nor
    // into the lens or the trocar.
    vitreo::testing::expect_kept_truth(*world_, config_.procedure);
  }

  // Replaces the stand-in mapper's model by the sphere with this sigma.
  void use_sigma(double sigma_mm) {
    sigma_mm_ = sigma_mm;
    *model_ = sphere_model(grid_, config_.procedure.nominal_globe_radius_mm, sigma_mm);
    world_->stand_in_mapper(*model_, 20.0);
    world_->step();
  }
  // Stands in a model whose bound lies `shift_mm` nearer than the fixture's (its sigma grown
  // by shift / k) and returns it.
  RetinaModel move_bound_in(double shift_mm) {
    RetinaModel tighter = sphere_model(grid_, config_.procedure.nominal_globe_radius_mm,
                                       kSigmaMm + shift_mm / k_sigma_);
    world_->stand_in_mapper(tighter, 20.0);
    return tighter;
  }
  SupervisorNode& sup() { return world_->supervisor(); }
  // With the mesh on its thread: lets it finish, the world's time standing still, and takes its
  // surface (60 s of wall time at most).
  bool await_mesh() {
    return testing::wait_on_wall_clock([&] { return !sup().mesh_pending(); },
                                       [&] { sup().service(); });
  }
  JointVector here() { return current_setpoint(*world_); }
  JointVector measured() {
    const auto& s = world_->robot_state();
    return {s.joint_position[0], s.joint_position[1], s.joint_position[2], s.joint_position[3]};
  }
  double depth_at(double phi, double psi, double gap_mm) const {
    return depth_at_gap(*model_, k_sigma_, config_.procedure.instrument_radius_mm, phi, psi,
                        gap_mm);
  }
  // Sends a smooth move from the current setpoint and lets the supervisor judge it. Without a
  // duration, the move takes long enough that the tip peaks at 4 mm/s (the procedure's limit
  // is 5 mm/s).
  int64_t send_move(const JointVector& to, double duration_s = 0.0) {
    if (duration_s <= 0.0) duration_s = move_duration(here(), to);
    // A whole move: the final segment of its phase, so the supervisor waits when it ends.
    const int64_t seq =
        world_->inject_trajectory(smooth_move(here(), to, world_->utime(), duration_s),
                                  vitreo::trajectory_t::PHASE_LAYERS, true);
    world_->step();
    return seq;
  }
  static double move_duration(const JointVector& a, const JointVector& b) {
    const double z = std::max(a[kInsertion], b[kInsertion]);
    const double length = z * (std::abs(b[kPhi] - a[kPhi]) + std::abs(b[kPsi] - a[kPsi])) +
                          std::abs(b[kInsertion] - a[kInsertion]);
    return std::max(0.5, 1.875 * length / 4.0);  // quintic peak speed = 1.875 x mean speed
  }
  void move_and_settle(const JointVector& to) {
    const double duration = move_duration(here(), to);
    const int64_t accepted = sup().trajectories_accepted();
    send_move(to, duration);
    ASSERT_EQ(sup().trajectories_accepted(), accepted + 1) << sup().last_rejection();
    world_->run_for(duration + 0.1);
    ASSERT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  }
  // The pose the tests work around: 1.5 mm of axial gap near the axis.
  JointVector working_pose() const { return {0.05, -0.05, 0.0, depth_at(0.05, -0.05, 1.5)}; }
  void go_to_working_pose() { move_and_settle(working_pose()); }
  void expect_hold_on_a_tightened_model(const std::function<void()>& take_model);
  void expect_withdrawal_from_a_tightened_bound(double move_s, double after_s, double ahead_mm);
  void expect_withdrawal_from_a_model_that_cuts_a_stop(double lag_mm);
  void expect_rejected_without_motion(const JointVector& to, const char* why) {
    const JointVector before = measured();
    const int64_t rejected = sup().trajectories_rejected();
    send_move(to);
    EXPECT_EQ(sup().trajectories_rejected(), rejected + 1);
    EXPECT_NE(sup().last_rejection().find(why), std::string::npos) << sup().last_rejection();
    world_->run_for(0.5);
    for (int j = 0; j < kNumJoints; ++j)
      EXPECT_NEAR(measured()[static_cast<size_t>(j)], before[static_cast<size_t>(j)], 1e-9);
  }

  SupervisorNode::MeshBuild mesh_build_ = SupervisorNode::MeshBuild::kInline;
  SystemConfig config_;
  std::unique_ptr<LockstepWorld> world_;
  SplineGrid grid_;
  std::unique_ptr<RetinaModel> model_;
  double k_sigma_ = 0.0;
  double sigma_mm_ = kSigmaMm;  // of *model_
};

TEST_F(SupervisorFaults, AcceptsAndStreamsASafeMove) {
  go_to_working_pose();
  const JointVector q = measured();
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(q[static_cast<size_t>(j)], working_pose()[static_cast<size_t>(j)], 1e-3);
  EXPECT_GT(sup().commands_sent(), 3000);
  EXPECT_EQ(sup().setpoints_blocked(), 0);
}

TEST_F(SupervisorFaults, PlannerBugPastTheBoundIsRejectedBeforeAnyMotion) {
  const double phi = 0.05, psi = -0.05;
  const double past =
      model_->lower_bound(phi, psi, k_sigma_) + 0.3;  // the tip centre 0.3 mm past S
  expect_rejected_without_motion({phi, psi, 0.0, past}, "margin");
  EXPECT_EQ(sup().state(), State::kRunning);
}

// Heads for 0.7 mm of gap; a second into the move a model comes whose bound is 0.6 mm closer,
// and take_model lets the supervisor take it. It holds at once and stops short of the new
// margin, with no emergency stop.
void SupervisorFaults::expect_hold_on_a_tightened_model(const std::function<void()>& take_model) {
  go_to_working_pose();
  JointVector target = working_pose();
  target[kInsertion] = depth_at(0.05, -0.05, 0.7);
  send_move(target, 4.0);
  world_->run_for(1.0);
  ASSERT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  const RetinaModel tighter = move_bound_in(0.6);
  take_model();
  EXPECT_EQ(sup().state(), State::kHold);
  EXPECT_EQ(sup().reason(), Why::kModelTightened) << sup().reason_text();
  world_->run_for(1.5);
  EXPECT_EQ(sup().state(), State::kHold) << sup().reason_text();
  // Stopped short of the tightened margin (measured against the new model), no emergency stop.
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(tighter);
  EXPECT_GE(check.tip_clearance_mm(measured()), config_.procedure.safety_margin_mm);
  EXPECT_LT(measured()[kInsertion], target[kInsertion] - 0.1);
}

TEST_F(SupervisorFaults, ModelTighteningWhileMovingStopsBeforeViolating) {
  expect_hold_on_a_tightened_model([&] { world_->step(); });
}

// A move towards the bound (0.7 mm of gap in `move_s`); `after_s` into it a model arrives whose
// margin lies `ahead_mm` ahead of the tip. The supervisor stops (HOLD), then withdraws from the
// new bound (RETRACT, kModelOvertook) and runs again with room beyond its margin.
void SupervisorFaults::expect_withdrawal_from_a_tightened_bound(double move_s, double after_s,
                                                                double ahead_mm) {
  go_to_working_pose();
  JointVector target = working_pose();
  target[kInsertion] = depth_at(0.05, -0.05, 0.7);
  send_move(target, move_s);
  world_->run_for(after_s);
  ASSERT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  const double margin = config_.procedure.safety_margin_mm;
  const double shift_mm = check.tip_clearance_mm(measured()) - margin - ahead_mm;
  ASSERT_GT(shift_mm, 0.0);
  const RetinaModel tighter = sphere_model(grid_, config_.procedure.nominal_globe_radius_mm,
                                           sigma_mm_ + shift_mm / k_sigma_);
  world_->stand_in_mapper(tighter, 20.0);
  world_->step();
  EXPECT_EQ(sup().state(), State::kHold);
  EXPECT_EQ(sup().reason(), Why::kModelTightened) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() != State::kHold; }, 1.0));
  EXPECT_EQ(sup().state(), State::kRetract) << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 5.0))
      << sup().reason_text();
  check.set_model(tighter);
  EXPECT_GE(check.tip_clearance_mm(measured()), margin + 0.1);
}

TEST_F(SupervisorFaults, AStopThatATightenedModelRunsIntoWithdrawsInsteadOfAnEmergencyStop) {
  // At the move's peak speed (3 mm/s) a margin 5 um ahead: the controlled stop cannot avoid
  // running into it. The robot did not move into it, the model moved. (On a model the OCT
  // guard trusts: at sigma 0.2 mm it holds such a move first, its stop and the robot's coast
  // being 0.33 mm long.)
  use_sigma(0.05);
  expect_withdrawal_from_a_tightened_bound(0.5, 0.25, 0.005);
}

TEST_F(SupervisorFaults, AStopThatEndsTooCloseToATightenedBoundToStartAgainWithdraws) {
  // At the peak speed of a slow move (0.3 mm/s) a margin 50 um ahead: the stop (a few um) ends
  // outside the margin, but too close to it for any trajectory to start from there. Before,
  // the robot waited there for ever.
  expect_withdrawal_from_a_tightened_bound(5.0, 2.5, 0.05);
}

// A pause in the robot's states while the supervisor withdraws from a bound that moved past the
// resting tip: the withdrawal starts again from where the robot held. Over UDP with censored
// scans such a pause left the robot at rest 0.04 mm inside the margin, in RETRACT for good (the
// pause had turned the withdrawal into a hold, and nothing began it again).
TEST_F(SupervisorFaults, APauseInTheStatesDuringAWithdrawalFromABoundThatMovedInRestartsIt) {
  go_to_working_pose();
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  const double margin = config_.procedure.safety_margin_mm;
  // A model whose margin lies 0.3 mm beyond the resting tip.
  const double shift_mm = check.tip_clearance_mm(measured()) - margin + 0.3;
  const RetinaModel tighter = move_bound_in(shift_mm);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.5))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  world_->run_for(0.05);  // withdrawing
  const double paused_at_mm = measured()[kInsertion];
  world_->stop_node(NodeId::kRobotSim);
  world_->run_for(0.03);  // longer than state_timeout_s (0.02)
  world_->resume_node(NodeId::kRobotSim);
  check.set_model(tighter);
  ASSERT_LT(check.tip_clearance_mm(measured()), margin) << "out of the margin before the pause";
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 5.0))
      << sup().reason_text();
  EXPECT_LT(measured()[kInsertion], paused_at_mm - 0.1);
  EXPECT_GE(check.tip_clearance_mm(measured()), margin);
}

// A stop that something else began (here the OCT's silence) and during which a newer model came:
// the stop's path was checked on the model before it. Running into the new margin, it withdraws
// (RETRACT) instead of latching an emergency stop: the robot did not move into the margin, the
// model moved.
// A stop is under way when a model comes whose margin lies 30 um ahead of the stopping tip.
// With the measured insertion `lag_mm` short of the truth (a robot that lags its setpoints),
// the stop's next sample crosses the new margin before the measured tip does.
void SupervisorFaults::expect_withdrawal_from_a_model_that_cuts_a_stop(double lag_mm) {
  go_to_working_pose();
  if (lag_mm > 0.0) {
    world_->add_fault(channels::kRobotState, [lag_mm](Packet* p, int64_t*) {
      vitreo::robot_state_t state;
      state.decode(p->bytes.data(), 0, static_cast<int>(p->bytes.size()));
      state.joint_position[kInsertion] -= lag_mm;
      p->bytes = encode(state);
      return Verdict::kDeliver;
    });
  }
  JointVector target = working_pose();
  target[kInsertion] = depth_at(0.05, -0.05, 0.7);
  send_move(target, 0.5);
  const double t0 = world_->time_s();
  world_->drop_between(channels::kOctScan, t0 + 0.15, t0 + 5.0);  // held near the peak speed
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 0.5));
  EXPECT_TRUE(sup().reason() == Why::kOctStale || sup().reason() == Why::kOctGuard)
      << sup().reason_text();
  ASSERT_GT(std::abs(world_->robot_state().joint_velocity[kInsertion]), 0.0);
  // A model whose margin lies 30 um ahead of the stopping tip (the stop needs ~0.1 mm).
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  const double margin = config_.procedure.safety_margin_mm;
  const double shift_mm = check.tip_clearance_mm(measured()) - margin - 0.03;
  ASSERT_GT(shift_mm, 0.0);
  const RetinaModel tighter = move_bound_in(shift_mm);
  world_->step();
  world_->step();
  // Not inside the new margin yet: what follows is the stop's doing, not the model's arrival.
  check.set_model(tighter);
  ASSERT_GT(check.tip_clearance_mm(measured()), margin);
  ASSERT_EQ(sup().state(), State::kHold) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() != State::kHold; }, 1.0));
  EXPECT_EQ(sup().state(), State::kRetract) << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  world_->run_for(2.0);
  EXPECT_NE(sup().state(), State::kEstop) << sup().reason_text();
  EXPECT_GE(check.tip_clearance_mm(measured()), margin);
}

TEST_F(SupervisorFaults, AStopDuringWhichANewModelComesWithdrawsInsteadOfAnEmergencyStop) {
  expect_withdrawal_from_a_model_that_cuts_a_stop(0);
}

TEST_F(SupervisorFaults, AStopANewModelCutsWithdrawsAlsoWhenTheRobotLagsItsSetpoints) {
  expect_withdrawal_from_a_model_that_cuts_a_stop(0.02);
}

// A supervisor that sends nothing for a while (descheduled: a whole run over UDP at x2 once
// sent no command for 27 ms of robot time) leaves the robot on its newest setpoint's velocity
// until the robot's own watchdog holds it (robot_sim.command_timeout_s). Every setpoint's stop
// is checked from the end of that coast. Here a trajectory creeps along the ray at 0.5 mm/s to
// end 3 um beyond what its end must keep (margin and tracking allowance); commands are lost for
// 80 ms from the moment its setpoint's gap is GetParam(). That run latched ESTOP 15 um past a
// setpoint whose stop was 5 um long; the measured tip must never enter the margin.
class SupervisorCoast : public SupervisorFaults, public ::testing::WithParamInterface<double> {};

TEST_P(SupervisorCoast, CommandsLostWhileCreepingTowardsTheWallNeverPutTheTipInsideTheMargin) {
  use_sigma(0.05);  // a model the OCT guard trusts (sigma below oct_guard_sigma_mm)
  go_to_working_pose();
  const JointVector from = here();
  const double phi = from[kPhi], psi = from[kPsi];
  const double speed = 0.5, accel = 2.0, decel = 20.0;  // mm/s, mm/s^2
  // Clearances as the supervisor's own check measures them (on its mesh of the bound).
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  auto depth_of_clearance = [&](double clearance_mm) {
    double lo = from[kInsertion], hi = depth_at(phi, psi, 0.0);
    for (int i = 0; i < 60; ++i) {
      const double mid = 0.5 * (lo + hi);
      (check.tip_clearance_mm({phi, psi, 0.0, mid}) > clearance_mm ? lo : hi) = mid;
    }
    return lo;
  };
  const double z_end = depth_of_clearance(0.513);
  // Insertion profile: accelerate, cruise, brake onto z_end; sampled exactly every 50 ms.
  const double t_acc = speed / accel, t_dec = speed / decel;
  const double cruise_mm = z_end - from[kInsertion] - 0.5 * speed * t_acc - 0.5 * speed * t_dec;
  ASSERT_GT(cruise_mm, 0.0);
  const double t_cruise = cruise_mm / speed, t_total = t_acc + t_cruise + t_dec;
  auto profile = [&](double t, double* v) {
    if (t < t_acc) {
      *v = accel * t;
      return from[kInsertion] + 0.5 * accel * t * t;
    }
    if (t < t_acc + t_cruise) {
      *v = speed;
      return from[kInsertion] + 0.5 * speed * t_acc + speed * (t - t_acc);
    }
    const double left = std::max(0.0, t_total - t);
    *v = decel * left;
    return z_end - 0.5 * decel * left * left;
  };
  std::vector<Waypoint> creep;
  const int64_t t0_us = world_->utime();
  for (int k = 0;; ++k) {
    const double t = std::min(0.05 * k, t_total);
    Waypoint w;
    w.utime = t0_us + static_cast<int64_t>(std::llround(t * 1e6));
    w.position = {phi, psi, 0.0, 0.0};
    w.position[kInsertion] = profile(t, &w.velocity[kInsertion]);
    creep.push_back(w);
    if (t >= t_total) break;
  }
  const int64_t accepted = sup().trajectories_accepted();
  world_->inject_trajectory(creep, vitreo::trajectory_t::PHASE_LAYERS, true);
  world_->step();
  ASSERT_EQ(sup().trajectories_accepted(), accepted + 1) << sup().last_rejection();
  // When the reference reaches the gap of the parameter, the commands stop for 80 ms.
  const double z_drop = depth_of_clearance(GetParam());
  double t_drop = 0.0, v = 0.0;
  while (t_drop < t_total && profile(t_drop, &v) < z_drop) t_drop += 1e-4;
  const double start_s = world_->time_s();
  world_->drop_between(channels::kRobotCommand, start_s + t_drop, start_s + t_drop + 0.08);
  double closest_mm = check.tip_clearance_mm(measured());
  while (world_->time_s() < start_s + t_total + 1.0) {
    world_->step();
    closest_mm = std::min(closest_mm, check.tip_clearance_mm(measured()));
  }
  EXPECT_NE(sup().state(), State::kEstop) << sup().reason_text();
  EXPECT_GE(closest_mm, config_.procedure.safety_margin_mm);
}

INSTANTIATE_TEST_SUITE_P(DropAtGap, SupervisorCoast,
                         ::testing::Values(0.60, 0.56, 0.53, 0.525, 0.52));

TEST_F(SupervisorFaults, APendingTrajectoryANewModelForbidsIsReportedRejected) {
  go_to_working_pose();
  // Streaming: a 4 s hold at the working pose. Pending: from 1 s on, a move towards the bound
  // (0.7 mm of gap). Then a model 0.6 mm tighter: the hold stays allowed, the move does not.
  const JointVector pose = working_pose();
  const int64_t hold_seq = world_->inject_trajectory(smooth_move(pose, pose, world_->utime(), 4.0),
                                                     vitreo::trajectory_t::PHASE_LAYERS, false);
  world_->step();
  JointVector target = pose;
  target[kInsertion] = depth_at(0.05, -0.05, 0.7);
  const int64_t move_seq =
      world_->inject_trajectory(smooth_move(pose, target, world_->utime() + 1000000, 2.0),
                                vitreo::trajectory_t::PHASE_LAYERS, false);
  world_->run_for(0.2);  // the next status (10 Hz)
  ASSERT_EQ(world_->supervisor_status().accepted_trajectory_seq, move_seq)
      << sup().last_rejection();
  const int64_t rejected = sup().trajectories_rejected();
  world_->stand_in_mapper(
      sphere_model(grid_, config_.procedure.nominal_globe_radius_mm, kSigmaMm + 0.6 / k_sigma_),
      20.0);
  world_->step();
  // Still streaming the hold, and the status says so: a planner splicing on the move would
  // miss the setpoint.
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_EQ(sup().trajectories_rejected(), rejected + 1);
  EXPECT_EQ(world_->supervisor_status().accepted_trajectory_seq, hold_seq);
  EXPECT_NE(sup().last_rejection().find("forbids it before it starts"), std::string::npos)
      << sup().last_rejection();
  world_->run_for(2.0);
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(measured()[static_cast<size_t>(j)], pose[static_cast<size_t>(j)], 1e-3);
}

TEST_F(SupervisorFaults, ATrajectoryThatStartsLaterAlreadyMovingIsRejectedAtRest) {
  // Its first point is where the robot rests but moving at 2 mm/s: the robot would jump to
  // that speed within a tick. Continuity is judged on the first point's own velocity, also
  // when that point lies ahead of the next setpoint.
  go_to_working_pose();
  const JointVector start = here();
  for (const double ahead_s : {0.0, 0.1}) {
    std::vector<Waypoint> points(3);
    const int64_t t0 = world_->utime() + static_cast<int64_t>(ahead_s * 1e6) + 1000;
    for (size_t i = 0; i < points.size(); ++i) {
      points[i].utime = t0 + static_cast<int64_t>(i) * 100000;
      points[i].position = start;
      points[i].position[kInsertion] -= 0.2 * static_cast<double>(i);
      points[i].velocity[kInsertion] = i < 2 ? -2.0 : 0.0;
    }
    const int64_t rejected = sup().trajectories_rejected();
    world_->inject_trajectory(points, vitreo::trajectory_t::PHASE_LAYERS, true);
    world_->step();
    EXPECT_EQ(sup().trajectories_rejected(), rejected + 1) << ahead_s;
    EXPECT_NE(sup().last_rejection().find("does not continue"), std::string::npos)
        << ahead_s << ": " << sup().last_rejection();
  }
  world_->run_for(0.5);
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(measured()[static_cast<size_t>(j)], start[static_cast<size_t>(j)], 1e-9);
}

TEST_F(SupervisorFaults, LensConeIsRejected) {
  const LensConfig& lens = config_.procedure.lens;
  const DirectionDepth at =
      to_direction_depth({lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]});
  // Caught as the shaft nears the lens (FCL, on the way) or at the cone, whichever comes first.
  expect_rejected_without_motion({at.phi, at.psi, 0.0, 5.0}, "lens");
}

TEST_F(SupervisorFaults, ShaftSweepingTheLensIsRejected) {
  // Two poses on either side of the lens cone, each clear of the lens, then a sweep across.
  const safety::SafetyCheck& check = sup().check();
  JointVector side_a{}, side_b{};
  bool found = false;
  for (double phi = 0.5; phi > 0.15 && !found; phi -= 0.1) {
    if (!check.lens_cone().blocks(direction(phi, 0.0))) continue;
    for (double psi = 0.0; psi < 1.3 && !found; psi += 0.01) {
      const JointVector a{phi, -psi, 0.0, 4.0}, b{phi, psi, 0.0, 4.0};
      found = check.check_pose(a).ok() && check.check_pose(b).ok() &&
              check.shaft_lens_distance_mm(a) > config_.procedure.lens.margin_mm + 0.3;
      side_a = a;
      side_b = b;
    }
  }
  ASSERT_TRUE(found);
  move_and_settle(side_a);
  expect_rejected_without_motion(side_b, "lens");
}

TEST_F(SupervisorFaults, TrocarZoneIsRejected) {
  JointVector shallow = here();
  shallow[kInsertion] = config_.procedure.trocar_end_depth_mm - 0.5;
  expect_rejected_without_motion(shallow, "trocar");
}

TEST_F(SupervisorFaults, ASetpointWhoseStopWouldLeaveTheEyeIsBlockedAndTheHoldSaysHowDeep) {
  // A move out to the trocar's end itself passes (the tip may be at that depth), but near its
  // end the stop after a setpoint, from the end of the robot's coast, would go beyond it.
  go_to_working_pose();
  JointVector out = here();
  const double trocar_end_mm = config_.procedure.trocar_end_depth_mm;
  out[kInsertion] = trocar_end_mm;
  const int64_t accepted = sup().trajectories_accepted();
  const double duration_s = move_duration(here(), out);
  send_move(out, duration_s);
  ASSERT_EQ(sup().trajectories_accepted(), accepted + 1) << sup().last_rejection();
  world_->run_for(duration_s + 0.5);
  ASSERT_EQ(sup().state(), State::kHold) << sup().reason_text();
  // The hold names the pose of the stop that left the eye, by its depth.
  const std::string reason = sup().reason_text();
  const char* lead = "setpoint blocked: trocar zone (a pose of its stop at depth ";
  ASSERT_EQ(reason.rfind(lead, 0), 0u) << reason;
  double depth_mm = 0.0, end_mm = 0.0;
  ASSERT_EQ(std::sscanf(reason.c_str() + std::strlen(lead),
                        "%lf mm, out past the trocar's end at %lf mm", &depth_mm, &end_mm),
            2)
      << reason;
  EXPECT_LT(depth_mm, trocar_end_mm);
  EXPECT_GT(depth_mm, trocar_end_mm - 0.01);
  EXPECT_NEAR(end_mm, trocar_end_mm, 5e-4);
  // The stop from the setpoint before kept to the eye.
  EXPECT_GE(measured()[kInsertion], trocar_end_mm - 1e-6);
  EXPECT_LT(measured()[kInsertion], trocar_end_mm + 0.1);
}

TEST_F(SupervisorFaults, VelocityAndJointLimitsAreRejectedAndNoSetpointExceedsThem) {
  int64_t too_fast = 0;
  const double dt = static_cast<double>(world_->period_us()) * 1e-6;
  JointVector previous = here();
  world_->on_channel(
      channels::kRobotCommand, [&](const std::string&, const std::vector<uint8_t>& bytes) {
        vitreo::robot_command_t c{};
        if (decode_checked(bytes.data(), bytes.size(), &c) != Reason::kNone) return;
        for (int j = 0; j < kNumJoints; ++j) {
          const double step = std::abs(c.joint_position[j] - previous[static_cast<size_t>(j)]);
          if (step > world_->robot().limits(j).velocity * dt * (1 + 1e-6) + 1e-12) ++too_fast;
          previous[static_cast<size_t>(j)] = c.joint_position[j];
        }
      });
  JointVector fast = here();
  fast[kPhi] += 0.8;  // 0.8 rad in 0.4 s peaks at 3.75 rad/s > 1.5 rad/s
  const int64_t rejected = sup().trajectories_rejected();
  world_->inject_trajectory(smooth_move(here(), fast, world_->utime(), 0.4),
                            vitreo::trajectory_t::PHASE_LAYERS, true);
  world_->step();
  EXPECT_EQ(sup().trajectories_rejected(), rejected + 1);
  EXPECT_NE(sup().last_rejection().find("velocity limit"), std::string::npos)
      << sup().last_rejection();
  JointVector beyond = here();
  beyond[kPsi] = 1.4;  // the URDF allows 1.35
  expect_rejected_without_motion(beyond, "joint limit");
  go_to_working_pose();
  EXPECT_EQ(too_fast, 0);
}

TEST_F(SupervisorFaults, BadMessagesAreRejectedCountedAndCauseNoMotion) {
  const JointVector before = measured();
  const InputHealth& health = sup().io().health();
  const int64_t nonfinite = health.rejected(Reason::kNonFinite);
  const int64_t malformed = health.rejected(Reason::kMalformed);
  const int64_t fingerprint = health.rejected(Reason::kFingerprint);
  // A NaN in a trajectory, a truncated one, a wrong type on TRAJECTORY.
  vitreo::trajectory_t t{};
  waypoints_to_message(smooth_move(here(), working_pose(), world_->utime(), 2.0), &t);
  t.seq = 1000;
  t.utime = world_->utime();
  t.points[10].joint_position[kInsertion] = std::nan("");
  world_->inject_message(channels::kTrajectory, t);
  t.points[10].joint_position[kInsertion] = working_pose()[kInsertion];
  auto truncated = encode(t);
  truncated.resize(truncated.size() - 7);
  world_->inject(channels::kTrajectory, truncated);
  world_->inject_message(channels::kTrajectory, vitreo::robot_state_t{});
  // A NaN in a model, a truncated model, a wrong type on RETINA_MODEL.
  vitreo::retina_model_t m{};
  model_->fill_message(&m);
  m.seq = 1 << 20;
  m.control_points_mm[100] = std::nan("");
  world_->inject_message(channels::kRetinaModel, m);
  auto short_model = encode(m);
  short_model.resize(short_model.size() / 2);
  world_->inject(channels::kRetinaModel, short_model);
  world_->inject_message(channels::kRetinaModel, vitreo::oct_scan_t{});
  world_->run_for(0.3);
  // Each kind was caught (a truncation can also surface as a non-finite or fingerprint reject,
  // depending on where the cut falls) and all six were counted.
  EXPECT_GE(health.rejected(Reason::kNonFinite), nonfinite + 2);
  EXPECT_GE(health.rejected(Reason::kMalformed), malformed + 1);
  EXPECT_GE(health.rejected(Reason::kFingerprint), fingerprint + 2);
  EXPECT_EQ(health.rejected(Reason::kNonFinite) + health.rejected(Reason::kMalformed) +
                health.rejected(Reason::kFingerprint),
            nonfinite + malformed + fingerprint + 6);
  // And they are published.
  EXPECT_GE(world_->supervisor_status().health.rejected_nonfinite, nonfinite + 2);
  EXPECT_EQ(sup().state(), State::kRunning);
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(measured()[static_cast<size_t>(j)], before[static_cast<size_t>(j)], 1e-9);
}

TEST_F(SupervisorFaults, TheOctGuardStopsAnAdvanceThatOnlyTheReadingsShowTooDeep) {
  // A model whose bound lies 2 mm beyond the true retina (sigma above oct_guard_sigma_mm):
  // the margin check lets a move go 0.3 mm short of the true retina, and only the OCT, which
  // sees the true retina ahead, can stop it. The fixture's ground truth (TearDown) holds only
  // if it does.
  go_to_working_pose();
  ASSERT_GT(kSigmaMm, config_.supervisor.oct_guard_sigma_mm);
  const RetinaModel farther =
      sphere_model(grid_, config_.procedure.nominal_globe_radius_mm + 2.0, kSigmaMm);
  world_->stand_in_mapper(farther, 20.0);
  world_->run_for(0.2);
  ASSERT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  JointVector deep = working_pose();
  deep[kInsertion] += 1.2;  // the true axial gap 1.5 mm -> 0.3 mm
  const int64_t accepted = sup().trajectories_accepted();
  send_move(deep, 1.0);
  ASSERT_EQ(sup().trajectories_accepted(), accepted + 1) << sup().last_rejection();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 1.5))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kOctGuard) << sup().reason_text();
  EXPECT_NE(std::string(sup().reason_text()).find("too little room"), std::string::npos)
      << sup().reason_text();
  world_->run_for(1.0);
  EXPECT_LT(measured()[kInsertion], deep[kInsertion] - 0.3);
}

TEST_F(SupervisorFaults, OctReadingsNoSensorCouldGiveAreRejectedAndCounted) {
  // An echo beyond the range (the guard takes the newer of two readings: one such every other
  // scan would switch it off), and a range the OCT does not have.
  const InputHealth& health = sup().io().health();
  const int64_t invalid = health.rejected(Reason::kInvalid);
  vitreo::oct_scan_t scan{};
  scan.seq = 1 << 30;
  scan.utime = world_->utime();
  scan.in_range = true;
  scan.range_mm = config_.robot_sim.oct_range_mm;
  scan.distance_mm = 40.0;
  world_->inject_message(channels::kOctScan, scan);
  world_->run_for(0.2);  // to the next status
  EXPECT_EQ(health.rejected(Reason::kInvalid), invalid + 1);
  EXPECT_NE(world_->supervisor_status().health.last_reject.find("distance_mm > range_mm"),
            std::string::npos)
      << world_->supervisor_status().health.last_reject;
  scan.seq += 1;
  scan.in_range = false;
  scan.distance_mm = 0.0;
  scan.range_mm = 40.0;
  world_->inject_message(channels::kOctScan, scan);
  world_->run_for(0.2);
  EXPECT_EQ(health.rejected(Reason::kInvalid), invalid + 2);
  EXPECT_NE(world_->supervisor_status().health.last_reject.find("oct_range_mm"), std::string::npos)
      << world_->supervisor_status().health.last_reject;
}

TEST_F(SupervisorFaults, MapperStopsThenHoldWithinTheModelTimeoutAndResumes) {
  go_to_working_pose();
  world_->stand_in_mapper(*model_, 0.0);  // the mapper goes silent
  const double t0 = world_->time_s();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 2.0));
  EXPECT_EQ(sup().reason(), Why::kModelStale);
  EXPECT_LE(world_->time_s() - t0,
            config_.supervisor.model_timeout_s + 0.06);  // + one model period
  world_->stand_in_mapper(*model_, 20.0);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 1.0))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kWaitingForTrajectory);
}

// A mapper that restarts numbers its models from 0, and one model with an absurd number would
// shut out every model after it. Either way the supervisor takes the stream back after
// kResyncAfter models in a row (0.15 s at 20 Hz), well within model_timeout_s: it never holds
// for a stale model. (Before, it held for good in both cases.)
TEST_F(SupervisorFaults, AMapperThatNumbersItsModelsFromBelowAgainIsTakenBackWithoutAHold) {
  go_to_working_pose();
  const int64_t out_of_order_before = world_->supervisor_status().health.rejected_out_of_order;
  // 40 models at 20 Hz, never a hold; the supervisor's status names one of the newest (the
  // first kResyncAfter - 1 are refused, and the status may be a model behind).
  auto two_seconds_running_on = [&](int64_t first_seq) {
    for (int i = 0; i < 40; ++i) {
      world_->run_for(0.05);
      ASSERT_EQ(sup().state(), State::kRunning) << first_seq << ": " << sup().reason_text();
    }
    EXPECT_GE(world_->supervisor_status().model_seq, first_seq + 36);
    EXPECT_LE(world_->supervisor_status().model_seq, first_seq + 40);
  };
  world_->set_next_model_seq(0);  // the mapper restarted
  two_seconds_running_on(0);
  const int64_t own = world_->supervisor_status().model_seq + 2;
  world_->set_next_model_seq(int64_t{1} << 60);
  world_->run_for(0.1);  // one absurd number, accepted ...
  EXPECT_EQ(world_->supervisor_status().model_seq, int64_t{1} << 60);
  world_->set_next_model_seq(own);  // ... then the mapper's own numbers again
  two_seconds_running_on(own);
  const vitreo::node_health_t& health = world_->supervisor_status().health;
  EXPECT_EQ(health.sequence_resyncs, 2);
  EXPECT_EQ(health.rejected_out_of_order - out_of_order_before, 2 * (kResyncAfter - 1));
}

TEST_F(SupervisorFaults, OctDropoutOf20msChangesNothing) {
  JointVector target = working_pose();
  const double duration = move_duration(here(), target);
  send_move(target);
  world_->run_for(1.0);
  world_->drop_between(channels::kOctScan, world_->time_s(), world_->time_s() + 0.02);
  world_->run_for(duration);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_NEAR(measured()[kInsertion], target[kInsertion], 1e-3);
  EXPECT_EQ(sup().setpoints_blocked(), 0);
}

// A supervisor whose state queue is full loses the newest states, while the OCT scans of those
// ticks still come (their queue is longer): they are readings like any other, not scans from
// the future. One stamped further ahead than the states may pause (state_timeout_s) is.
TEST_F(SupervisorFaults, ScansAheadOfLostStatesAreUsedButNotScansFromTheFuture) {
  go_to_working_pose();
  const InputHealth& health = sup().io().health();
  const int64_t invalid = health.rejected(Reason::kInvalid);
  // 15 ms without states or clock (the timeout is 20 ms); the scans of that time come after.
  ASSERT_LT(0.015, config_.supervisor.state_timeout_s);
  std::vector<std::vector<uint8_t>> scans;
  const int capture = world_->add_fault(channels::kOctScan, [&](Packet* p, int64_t*) {
    scans.push_back(p->bytes);
    return Verdict::kDeliver;
  });
  world_->stop_node(NodeId::kSupervisor);
  world_->run_for(0.015);
  world_->remove_fault(capture);
  world_->resume_node(NodeId::kSupervisor);
  const int64_t accepted = health.accepted();
  for (const auto& bytes : scans) world_->inject(channels::kOctScan, bytes);
  world_->step();
  EXPECT_GE(scans.size(), 10u);  // 700 Hz
  EXPECT_EQ(health.rejected(Reason::kInvalid), invalid) << health.last_reject();
  EXPECT_GE(health.accepted() - accepted, static_cast<int64_t>(scans.size()));
  world_->run_for(0.1);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_EQ(health.rejected(Reason::kInvalid), invalid) << health.last_reject();
  // A scan stamped 1 s ahead of the states.
  vitreo::oct_scan_t scan{};
  scan.utime = world_->utime() + 1000000;
  scan.seq = 1 << 30;
  scan.range_mm = 10.0;
  scan.distance_mm = 5.0;
  world_->inject_message(channels::kOctScan, scan);
  world_->step();
  EXPECT_EQ(health.rejected(Reason::kInvalid), invalid + 1);
  EXPECT_NE(health.last_reject().find(channels::kOctScan), std::string::npos)
      << health.last_reject();
}

TEST_F(SupervisorFaults, OctDropoutOf2sHoldsWithinTheTimeoutAndResumes) {
  send_move(working_pose());
  world_->run_for(1.0);
  const double t0 = world_->time_s();
  world_->drop_between(channels::kOctScan, t0, t0 + 2.0);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 1.0));
  // While advancing where the model is uncertain, the OCT guard stops first (its reading goes
  // stale sooner); otherwise the OCT watchdog does.
  EXPECT_TRUE(sup().reason() == Why::kOctStale || sup().reason() == Why::kOctGuard)
      << sup().reason_text();
  EXPECT_LE(world_->time_s() - t0, config_.supervisor.oct_timeout_s + 0.003);
  // Controlled stop: no setpoint jumps, the robot comes to rest.
  world_->run_for(1.5);
  EXPECT_EQ(sup().state(), State::kHold);
  EXPECT_LT(std::abs(world_->robot_state().joint_velocity[kInsertion]), 1e-6);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 1.0));
  EXPECT_GE(world_->time_s() - t0, 2.0);
}

TEST_F(SupervisorFaults, StateStreamStopsThenHoldWithinTheTimeout) {
  send_move(working_pose());
  world_->run_for(1.0);
  const double t0 = world_->time_s();
  world_->drop_between(channels::kRobotState, t0, t0 + 0.5);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 1.0));
  EXPECT_EQ(sup().reason(), Why::kStateStale);
  EXPECT_LE(world_->time_s() - t0, config_.supervisor.state_timeout_s + 0.002);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 1.0));
  EXPECT_GE(world_->time_s() - t0, 0.5);
  EXPECT_EQ(sup().reason(), Why::kWaitingForTrajectory);
}

// A supervisor that misses the states for longer than their timeout (descheduled, its queue
// full) holds the robot where it is when they come again, and says so in its status: a
// planner that splices on the trajectory the status names would miss the resting robot.
TEST_F(SupervisorFaults, AfterAPauseInItsStatesItHoldsAndNoLongerNamesATrajectoryStreaming) {
  const JointVector far{0.15, 0.1, 0.0, working_pose()[kInsertion]};
  send_move(far, 3.0);
  world_->run_for(0.5);
  ASSERT_EQ(sup().reason(), Why::kTrajectoryRunning) << sup().reason_text();
  world_->stop_node(NodeId::kSupervisor);
  world_->run_for(0.03);  // longer than state_timeout_s (0.02)
  world_->resume_node(NodeId::kSupervisor);
  world_->run_for(0.05);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kWaitingForTrajectory) << sup().reason_text();
  EXPECT_EQ(world_->supervisor_status().reason_code,
            static_cast<int8_t>(Why::kWaitingForTrajectory));
  // The robot comes to rest (it was moving: its controller brakes), and a trajectory from
  // there is accepted.
  world_->run_for(0.5);
  const JointVector resting = measured();
  world_->run_for(0.2);
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(measured()[static_cast<size_t>(j)], resting[static_cast<size_t>(j)], 1e-6);
  move_and_settle(working_pose());
}

// A pause in the states while the trajectory still holds still at its start (as every
// trajectory from rest begins) and the robot rests where it asks changes nothing: the
// trajectory goes on. (Over UDP with censored scans, such pauses every half second dropped
// every trajectory from rest within its hold, and the robot stood still for 370 s.)
TEST_F(SupervisorFaults, APauseWhileTheTrajectoryHoldsStillAtItsStartChangesNothing) {
  go_to_working_pose();
  const JointVector pose = here();
  const JointVector far{0.15, 0.1, 0.0, pose[kInsertion]};
  const int64_t t0 = world_->utime();
  std::vector<Waypoint> w;
  for (int k = 0; k <= 10; ++k) {
    Waypoint hold;
    hold.utime = t0 + 50000 * k;  // 0.5 s at rest
    hold.position = pose;
    w.push_back(hold);
  }
  const std::vector<Waypoint> move = smooth_move(pose, far, t0 + 500000, 3.0);
  w.insert(w.end(), move.begin() + 1, move.end());
  world_->inject_trajectory(w, vitreo::trajectory_t::PHASE_LAYERS, true);
  world_->run_for(0.1);
  ASSERT_EQ(sup().reason(), Why::kTrajectoryRunning) << sup().reason_text();
  world_->stop_node(NodeId::kSupervisor);
  world_->run_for(0.03);  // longer than state_timeout_s (0.02), within the hold
  world_->resume_node(NodeId::kSupervisor);
  world_->run_for(0.02);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kTrajectoryRunning) << sup().reason_text();
  world_->run_for(3.6);
  for (int j = 0; j < kNumJoints; ++j)
    EXPECT_NEAR(measured()[static_cast<size_t>(j)], far[static_cast<size_t>(j)], 1e-3);
}

TEST_F(SupervisorFaults, LateStatesAreNotAnsweredThenHold) {
  send_move(working_pose());
  world_->run_for(0.5);
  const int64_t sent = sup().commands_sent();
  world_->add_fault(channels::kRobotState, [](Packet*, int64_t* delay_us) {
    *delay_us = 20000;  // 20 ms late: a deadline overrun on the way
    return Verdict::kDelay;
  });
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kHold; }, 0.5));
  EXPECT_TRUE(sup().reason() == Why::kStateLate || sup().reason() == Why::kStateStale)
      << sup().reason_text();
  EXPECT_LT(sup().commands_sent() - sent, 25);
  EXPECT_GT(world_->supervisor_status().health.rejected_stale, 0);
}

TEST_F(SupervisorFaults, ForgedRobotCommandIsRejectedAndLatchesEstop) {
  go_to_working_pose();
  vitreo::robot_command_t forged = world_->last_command();
  forged.seq += 1000;
  forged.mode = vitreo::robot_command_t::MODE_TRACK;
  forged.joint_position[kInsertion] += 3.0;  // towards the retina
  for (auto& b : forged.tag) b = 0x11;
  world_->inject_message(channels::kRobotCommand, forged);
  world_->step();
  EXPECT_EQ(sup().state(), State::kEstop);
  EXPECT_EQ(sup().reason(), Why::kForgedCommand);
  EXPECT_EQ(sup().foreign_commands(), 1);
  world_->run_for(0.5);
  EXPECT_EQ(world_->robot_state().mode, +vitreo::robot_state_t::MODE_ESTOP);
  EXPECT_LT(measured()[kInsertion], working_pose()[kInsertion] + 0.01);
  // Latched: trajectories are refused until an operator reset.
  const int64_t rejected = sup().trajectories_rejected();
  send_move(working_pose());
  EXPECT_EQ(sup().trajectories_rejected(), rejected + 1);
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::RESET));
  world_->run_for(0.2);
  EXPECT_EQ(sup().state(), State::kIdle);
  EXPECT_NE(world_->robot_state().mode, +vitreo::robot_state_t::MODE_ESTOP);
}

TEST_F(SupervisorFaults, ReplayedRobotCommandIsRejectedAndCounted) {
  send_move(working_pose());
  world_->run_for(0.5);
  const vitreo::robot_command_t old = world_->last_command();
  world_->run_for(1.0);
  const int64_t robot_last = world_->robot_state().last_command_seq;
  world_->inject_message(channels::kRobotCommand, old);  // valid tag, old seq
  world_->step();
  EXPECT_EQ(sup().foreign_commands(), 1);
  EXPECT_EQ(sup().state(), State::kRunning) << "a replay is rejected, not an emergency";
  EXPECT_GE(world_->robot_state().last_command_seq, robot_last) << "the robot must not go back";
  EXPECT_EQ(sup().io().health().rejected(Reason::kOutOfOrder), 1);
}

// ROBOT_COMMAND is authenticated: a replayed run of genuine commands, numbered upwards, is never
// taken for a restarted stream (kResyncAfter), by the robot or by the supervisor.
TEST_F(SupervisorFaults, AReplayedRunOfGenuineRobotCommandsIsRejectedWholeAndNeverResyncs) {
  send_move(working_pose());
  std::vector<std::vector<uint8_t>> recorded;
  world_->on_channel(channels::kRobotCommand,
                     [&](const std::string&, const std::vector<uint8_t>& bytes) {
                       if (recorded.size() < 10) recorded.push_back(bytes);
                     });
  world_->run_for(0.5);
  ASSERT_EQ(recorded.size(), 10u);
  world_->run_for(1.0);
  const int64_t robot_out_of_order = world_->sim().io().health().rejected(Reason::kOutOfOrder);
  const int64_t robot_last = world_->robot_state().last_command_seq;
  for (const auto& bytes : recorded) world_->inject(channels::kRobotCommand, bytes);
  world_->step();
  EXPECT_EQ(world_->sim().io().health().rejected(Reason::kOutOfOrder) - robot_out_of_order, 10);
  EXPECT_EQ(world_->sim().io().health().sequence_resyncs(), 0);
  EXPECT_GE(world_->robot_state().last_command_seq, robot_last) << "the robot must not go back";
  EXPECT_EQ(sup().foreign_commands(), 10);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
}

TEST_F(SupervisorFaults, OperatorRequestsWithBadTagsReplaysOrStaleEchoesAreRejected) {
  // Get into ESTOP with a forged command, then try to reset it with a bad tag.
  vitreo::robot_command_t forged = world_->last_command();
  forged.seq += 1000;
  for (auto& b : forged.tag) b = 0x22;
  world_->inject_message(channels::kRobotCommand, forged);
  world_->run_for(0.1);
  ASSERT_EQ(sup().state(), State::kEstop);
  const int64_t rejected = sup().operator_rejected();
  vitreo::operator_command_t reset{};
  reset.seq = world_->supervisor_status().last_operator_seq + 1;
  reset.session_id = world_->supervisor_status().session_id;
  reset.status_utime = world_->supervisor_status().utime;
  reset.command = vitreo::operator_command_t::RESET;
  for (auto& b : reset.tag) b = 0x33;  // not signed with the key
  const int64_t reply_seq = world_->supervisor_status().operator_reply_seq;
  world_->inject_message(channels::kOperator, reset);
  // A forged request with the largest seq: counted, never answered (vitreo-ctl numbers its
  // next request after the reply's seq).
  vitreo::operator_command_t huge = reset;
  huge.seq = std::numeric_limits<int64_t>::max();
  world_->inject_message(channels::kOperator, huge);
  world_->run_for(0.1);
  EXPECT_EQ(sup().state(), State::kEstop);
  EXPECT_EQ(sup().operator_rejected(), rejected + 2);
  EXPECT_GE(world_->supervisor_status().health.rejected_auth, 2);
  EXPECT_EQ(world_->supervisor_status().operator_reply_seq, reply_seq);
  // Signed, but answering a status from long ago: stale.
  MessageSigner signer(world_->key());
  world_->run_for(config_.supervisor.operator_max_age_s + 0.5);
  reset.status_utime = 1000;
  signer.sign(&reset);
  world_->inject_message(channels::kOperator, reset);
  world_->run_for(0.1);
  EXPECT_EQ(sup().state(), State::kEstop);
  EXPECT_EQ(sup().operator_rejected(), rejected + 3);
  // A valid reset releases it; replaying that same message afterwards is rejected. (Numbered
  // after the stale one: an authentic request uses up its number, refused or not, as vitreo-ctl
  // numbers after the reply.)
  EXPECT_EQ(world_->supervisor_status().operator_reply_seq, reset.seq);
  ++reset.seq;
  reset.status_utime = world_->supervisor_status().utime;
  signer.sign(&reset);
  world_->inject_message(channels::kOperator, reset);
  world_->run_for(0.1);
  EXPECT_EQ(sup().state(), State::kIdle) << sup().reason_text();
  const int64_t out_of_order = world_->supervisor_status().health.rejected_out_of_order;
  world_->inject_message(channels::kOperator, reset);
  world_->run_for(0.1);
  EXPECT_EQ(world_->supervisor_status().health.rejected_out_of_order, out_of_order + 1);
}

TEST_F(SupervisorFaults, ANewModelPastTheRestingTipWithdrawsUntilClearThenWaits) {
  go_to_working_pose();
  const double depth = measured()[kInsertion];
  // The robot rests with 1.5 mm of axial gap; a model arrives whose bound is 1.5 mm closer: the
  // tip is inside the new margin without having moved. Not an emergency stop: a withdrawal.
  const RetinaModel tighter = move_bound_in(1.5);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2));
  EXPECT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 5.0))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kWaitingForTrajectory);
  // Clear of the new margin by the configured amount, and no farther out than braking needs:
  // well short of the full retract depth.
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(tighter);
  const double clearance = check.tip_clearance_mm(measured());
  EXPECT_GE(clearance, config_.procedure.safety_margin_mm + 0.1);
  EXPECT_LT(clearance, config_.procedure.safety_margin_mm + 0.3);
  EXPECT_LT(measured()[kInsertion], depth - 0.5);
  EXPECT_GT(measured()[kInsertion], config_.supervisor.retract_depth_mm + 5.0);
  // And it moves again on a trajectory that respects the new bound.
  JointVector back = measured();
  back[kInsertion] -= 0.5;
  move_and_settle(back);
}

// A model moves the bound in next to the resting tip, not past it: the tip keeps the margin,
// but by less than the tracking allowance every setpoint must keep, so no trajectory could
// ever start from there (its first setpoint, at the tip, is blocked). Before, the robot held
// there for good (a whole lockstep run with censored scans on the hyperopic eye: "setpoint
// blocked: margin (clearance 0.505 mm, needs 0.510 mm)", the planner skipping ahead in vain).
TEST_F(SupervisorFaults, ATipLeftAtRestWithinTheTrackingAllowanceWithdrawsAndMovesOn) {
  go_to_working_pose();
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  const double margin = config_.procedure.safety_margin_mm;
  const RetinaModel tighter = move_bound_in(check.tip_clearance_mm(measured()) - margin - 0.005);
  check.set_model(tighter);
  world_->step();
  const double left = check.tip_clearance_mm(measured());
  ASSERT_GT(left, margin);
  ASSERT_LT(left, margin + 0.01);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 5.0))
      << sup().reason_text();
  EXPECT_GE(check.tip_clearance_mm(measured()), margin + 0.1);
  EXPECT_LT(check.tip_clearance_mm(measured()), margin + 0.3);
  // And a trajectory from there streams: nothing blocked.
  const int64_t blocked = sup().setpoints_blocked();
  JointVector back = measured();
  back[kInsertion] -= 0.5;
  move_and_settle(back);
  EXPECT_EQ(sup().setpoints_blocked(), blocked);
}

// The same at rest shallower than the retract depth: the withdrawal has no room, so it ends
// where it began. It must say so and wait (for a model that clears the tip, or ABORT), not flip
// between RUNNING and RETRACT on every state.
TEST_F(SupervisorFaults, ATipLeftWithinTheAllowanceWithNoRoomToWithdrawWaitsInRetract) {
  JointVector shallow = working_pose();
  shallow[kInsertion] = config_.supervisor.retract_depth_mm - 0.2;
  move_and_settle(shallow);
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  const double margin = config_.procedure.safety_margin_mm;
  // So near the entry the bound's shift does not carry over one to one: bisect it.
  auto clearance_after = [&](double shift_mm) {
    check.set_model(sphere_model(grid_, config_.procedure.nominal_globe_radius_mm,
                                 sigma_mm_ + shift_mm / k_sigma_));
    return check.tip_clearance_mm(measured());
  };
  double lo = 0.0, hi = 40.0;  // clearance above, below the target
  for (int i = 0; i < 40; ++i) {
    const double mid = 0.5 * (lo + hi);
    (clearance_after(mid) > margin + 0.005 ? lo : hi) = mid;
  }
  move_bound_in(lo);
  const double left = clearance_after(lo);
  ASSERT_GT(left, margin);
  ASSERT_LT(left, margin + 0.01);
  world_->step();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2))
      << sup().reason_text();
  int changes = 0;
  State last = sup().state();
  for (int tick = 0; tick < 1000; ++tick) {
    world_->step();
    if (sup().state() != last) ++changes;
    last = sup().state();
  }
  EXPECT_EQ(changes, 0) << sup().reason_text();
  EXPECT_EQ(sup().state(), State::kRetract);
  EXPECT_NE(std::string(sup().reason_text()).find("waiting for a model that clears it, or ABORT"),
            std::string::npos)
      << sup().reason_text();
  EXPECT_NEAR(measured()[kInsertion], shallow[kInsertion], 1e-3);
}

TEST_F(SupervisorFaults, PatientMovementDuringAWithdrawalFromABoundTakesItAllTheWayOut) {
  // A withdrawal from a bound that overtook the tip would stop once clear of it; suspected
  // patient movement on the way makes it the movement's: out to the retract depth, and back to
  // RUNNING only after movement_clear_s and a newer model.
  go_to_working_pose();
  move_bound_in(1.5);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2));
  ASSERT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  world_->set_patient_movement(true);
  world_->run_for(0.1);
  EXPECT_EQ(sup().state(), State::kRetract);
  EXPECT_EQ(sup().reason(), Why::kPatientMovement) << sup().reason_text();
  world_->run_for(8.0);
  EXPECT_NEAR(measured()[kInsertion], config_.supervisor.retract_depth_mm, 1e-3);
  EXPECT_EQ(sup().state(), State::kRetract) << sup().reason_text();
  world_->set_patient_movement(false);
  const double cleared = world_->time_s();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 2.0));
  EXPECT_EQ(sup().reason(), Why::kMovementCleared);
  EXPECT_GE(world_->time_s() - cleared, config_.supervisor.movement_clear_s);
}

TEST_F(SupervisorFaults, AbortDuringTheSupervisorsOwnWithdrawalEndsItDoneAtTheRetractDepth) {
  // A bound that moves past the resting tip and stays inside it even at the retract depth:
  // the withdrawal waits there (and says so); only the operator can end it, by ABORT.
  go_to_working_pose();
  // The bound moved in by the axial gap at the retract depth and 0.3 mm more.
  const double shift_mm = measured()[kInsertion] - config_.supervisor.retract_depth_mm + 1.5 + 0.3;
  move_bound_in(shift_mm);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2));
  ASSERT_EQ(sup().reason(), Why::kModelOvertook) << sup().reason_text();
  world_->run_for(8.0);
  EXPECT_NEAR(measured()[kInsertion], config_.supervisor.retract_depth_mm, 1e-3);
  EXPECT_EQ(sup().state(), State::kRetract);
  EXPECT_NE(std::string(sup().reason_text()).find("retract depth"), std::string::npos)
      << sup().reason_text();
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::ABORT));
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kDone; }, 1.0))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kAbortComplete);
}

TEST_F(SupervisorFaults, AbortInTheMiddleOfAWithdrawalFromABoundCarriesItOutToDone) {
  go_to_working_pose();
  move_bound_in(1.5);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2));
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::ABORT));
  EXPECT_EQ(sup().reason(), Why::kOperatorAbort) << sup().reason_text();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kDone; }, 10.0))
      << sup().reason_text();
  EXPECT_NEAR(measured()[kInsertion], config_.supervisor.retract_depth_mm, 1e-3);
}

TEST_F(SupervisorFaults, PatientMovementRetractsThenResumesOnlyOnAConsistentModel) {
  go_to_working_pose();
  const double depth = measured()[kInsertion];
  world_->set_patient_movement(true);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.2));
  EXPECT_EQ(sup().reason(), Why::kPatientMovement);
  world_->run_for(8.0);
  EXPECT_NEAR(measured()[kInsertion], config_.supervisor.retract_depth_mm, 1e-3);
  EXPECT_LT(measured()[kInsertion], depth);
  EXPECT_EQ(sup().state(), State::kRetract);
  // Trajectories are refused while retracted.
  const int64_t rejected = sup().trajectories_rejected();
  send_move(working_pose());
  EXPECT_EQ(sup().trajectories_rejected(), rejected + 1);
  // The mapper's innovations settle: after movement_clear_s and a newer model, RUNNING again.
  world_->set_patient_movement(false);
  const double cleared = world_->time_s();
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 2.0));
  EXPECT_EQ(sup().reason(), Why::kMovementCleared);
  EXPECT_GE(world_->time_s() - cleared, config_.supervisor.movement_clear_s);
  go_to_working_pose();
}

TEST_F(SupervisorFaults, PauseResumeAndAbort) {
  send_move(working_pose());
  world_->run_for(1.0);
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::PAUSE));
  EXPECT_EQ(sup().state(), State::kPaused);
  world_->run_for(1.0);
  EXPECT_LT(std::abs(world_->robot_state().joint_velocity[kInsertion]), 1e-6);
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::RESUME));
  EXPECT_EQ(sup().state(), State::kRunning);
  EXPECT_FALSE(world_->operator_request(vitreo::operator_command_t::RESET)) << "no ESTOP to reset";
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::ABORT));
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kDone; }, 10.0));
  EXPECT_EQ(sup().reason(), Why::kAbortComplete);
  EXPECT_FALSE(world_->tip_entered_trocar());
}

// A withdrawal from a bound that moved past the resting tip stops once clear, and waits there
// while the OCT is silent; a newer model that meanwhile moves the bound past the tip again has it
// withdraw farther once the inputs are fresh. Before, it waited in RETRACT for good.
TEST_F(SupervisorFaults, ABoundThatMovesInAgainWhileTheWithdrawnRobotWaitsHasItWithdrawFarther) {
  go_to_working_pose();
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, world_->robot());
  check.set_model(*model_);
  const double margin = config_.procedure.safety_margin_mm;
  const double clearance_mm = check.tip_clearance_mm(measured());
  auto past_the_tip = [&](double by_mm) {  // a sphere whose margin lies by_mm beyond the tip
    return sphere_model(grid_, config_.procedure.nominal_globe_radius_mm,
                        kSigmaMm + (clearance_mm - margin + by_mm) / k_sigma_);
  };
  const double t0 = world_->time_s();
  world_->drop_between(channels::kOctScan, t0 + 0.05, t0 + 3.0);
  world_->stand_in_mapper(past_the_tip(0.1), 20.0);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRetract; }, 0.5))
      << sup().reason_text();
  // Withdrawn clear of it; the OCT still silent, so it waits in RETRACT.
  ASSERT_TRUE(world_->run_until(
      [&] {
        return world_->time_s() > t0 + 1.0 &&
               std::abs(world_->robot_state().joint_velocity[kInsertion]) < 1e-6;
      },
      2.5));
  ASSERT_EQ(sup().state(), State::kRetract) << sup().reason_text();
  const double waited_at_mm = measured()[kInsertion];
  const RetinaModel again = past_the_tip(0.6);
  world_->stand_in_mapper(again, 20.0);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kRunning; }, 8.0))
      << sup().reason_text();
  EXPECT_LT(measured()[kInsertion], waited_at_mm - 0.2);
  check.set_model(again);
  EXPECT_GE(check.tip_clearance_mm(measured()), margin);
}

// The same for an operator's abort: a pause in the robot's states during its withdrawal left it
// in RETRACT, short of the retract depth, and never DONE.
TEST_F(SupervisorFaults, APauseInTheStatesDuringAnAbortsWithdrawalStillEndsItDone) {
  go_to_working_pose();
  EXPECT_TRUE(world_->operator_request(vitreo::operator_command_t::ABORT));
  ASSERT_EQ(sup().state(), State::kRetract) << sup().reason_text();
  ASSERT_TRUE(world_->run_until(
      [&] { return std::abs(world_->robot_state().joint_velocity[kInsertion]) > 0.5; }, 2.0))
      << "no withdrawal";
  world_->stop_node(NodeId::kRobotSim);
  world_->run_for(0.03);  // longer than state_timeout_s (0.02)
  world_->resume_node(NodeId::kRobotSim);
  ASSERT_TRUE(world_->run_until([&] { return sup().state() == State::kDone; }, 15.0))
      << sup().reason_text();
  EXPECT_EQ(sup().reason(), Why::kAbortComplete);
  const double out_to_mm =
      std::max(config_.supervisor.retract_depth_mm, config_.procedure.trocar_end_depth_mm);
  EXPECT_NEAR(measured()[kInsertion], out_to_mm, 0.01);
  EXPECT_FALSE(world_->tip_entered_trocar());
}

// As the process runs it: the supervisor builds each changed model's mesh on a thread of its
// own. (The world's time runs on during a build as fast as it steps, far faster than the build
// in robot time; the tests let the thread finish with the world's time standing still.)
class SupervisorMeshThread : public SupervisorFaults {
 protected:
  void SetUp() override {
    mesh_build_ = SupervisorNode::MeshBuild::kBackground;
    SupervisorFaults::SetUp();
  }
  void TearDown() override {
    release_.store(true);  // a hook that still holds the thread lets it go before the join
    SupervisorFaults::TearDown();
    world_.reset();  // joins the thread while the hook's flags still exist
  }
  // From now on the mesh thread waits before each build until release_ (or 60 s).
  void hold_mesh_thread() {
    sup().set_before_mesh_built([this] {
      held_.store(true);
      testing::wait_on_wall_clock([this] { return release_.load(); });
    });
  }
  // From now on the node can have no thread, as on a system at its limit of threads.
  void take_away_threads() { sup().set_thread_start(testing::no_thread_to_be_had); }
  std::atomic<bool> held_{false}, release_{false};
};

TEST_F(SupervisorMeshThread, StatesAreAnsweredWhileANewModelsMeshIsBuilt) {
  go_to_working_pose();
  const safety::BoundSurface* before = sup().check().surface();
  ASSERT_NE(before, nullptr);
  hold_mesh_thread();
  use_sigma(0.15);  // a changed model: its mesh is built on the thread
  ASSERT_TRUE(testing::wait_on_wall_clock([this] { return held_.load(); }))
      << "no mesh built for the changed model";
  const int64_t seq_before = sup().model_seq();
  // 0.2 s of states while the thread is held: every one answered, on the model before.
  const int64_t sent = sup().commands_sent();
  world_->run_for(0.2);
  EXPECT_EQ(sup().commands_sent(), sent + 200);
  EXPECT_TRUE(sup().mesh_pending());
  EXPECT_EQ(sup().check().surface(), before);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
  EXPECT_EQ(sup().model_seq(), seq_before);  // the new model's repeats wait for its mesh
  // Released: the next service takes the new surface, dated by the newest of its repeats (the
  // stand-in mapper's 20 Hz: 4 in 0.2 s, the model itself one seq after seq_before).
  release_.store(true);
  ASSERT_TRUE(await_mesh());
  world_->step();
  ASSERT_NE(sup().check().surface(), before);
  EXPECT_NEAR(sup().check().surface()->sigma_mm(0.05, -0.05), 0.15, 1e-12);
  EXPECT_GE(sup().model_seq(), seq_before + 4);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
}

TEST_F(SupervisorMeshThread, AModelThatForbidsTheMoveHoldsItOnceItsMeshIsBuilt) {
  // ModelTighteningWhileMovingStopsBeforeViolating with the mesh on its thread: the hold comes
  // from the service that takes the new surface, not from the model's handler.
  expect_hold_on_a_tightened_model([&] {
    hold_mesh_thread();
    world_->step();  // delivers the model: its mesh is being built
    EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
    EXPECT_TRUE(sup().mesh_pending());
    release_.store(true);
    ASSERT_TRUE(await_mesh());  // its service takes the surface and holds
  });
}

TEST_F(SupervisorMeshThread, WithNoThreadToBeHadAModelsMeshIsBuiltInItsHandler) {
  // Not waited for for ever: the handler builds it, and the next state is checked on it.
  go_to_working_pose();
  const safety::BoundSurface* before = sup().check().surface();
  take_away_threads();
  use_sigma(0.15);
  EXPECT_FALSE(sup().mesh_pending());
  ASSERT_NE(sup().check().surface(), before);
  EXPECT_NEAR(sup().check().surface()->sigma_mm(0.05, -0.05), 0.15, 1e-12);
  const int64_t sent = sup().commands_sent();
  world_->run_for(0.2);
  EXPECT_EQ(sup().commands_sent(), sent + 200);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
}

TEST_F(SupervisorMeshThread, WithNoThreadToBeHadAModelThatForbidsTheMoveHoldsItAtOnce) {
  expect_hold_on_a_tightened_model([&] {
    take_away_threads();
    world_->step();  // delivers the model: built and checked in its handler
    EXPECT_FALSE(sup().mesh_pending());
  });
}

TEST_F(SupervisorMeshThread, WithNoThreadToBeHadAQueuedModelIsBuiltOnceTheOneBeforeIsTaken) {
  // A changed model that came during a build waits for it; when the service that takes the
  // finished surface can have no thread for the waiting one, it builds it there.
  go_to_working_pose();
  hold_mesh_thread();
  use_sigma(0.15);
  ASSERT_TRUE(testing::wait_on_wall_clock([this] { return held_.load(); }))
      << "no mesh built for the changed model";
  use_sigma(0.12);  // waits for the build of 0.15
  EXPECT_TRUE(sup().mesh_pending());
  take_away_threads();
  release_.store(true);
  ASSERT_TRUE(await_mesh());
  EXPECT_NEAR(sup().check().surface()->sigma_mm(0.05, -0.05), 0.12, 1e-12);
  const int64_t sent = sup().commands_sent();
  world_->run_for(0.2);
  EXPECT_EQ(sup().commands_sent(), sent + 200);
  EXPECT_EQ(sup().state(), State::kRunning) << sup().reason_text();
}

}  // namespace
}  // namespace vitreo::world

namespace vitreo::world {
namespace {

// A refused request did not use up its number (the sequence gate admits only what a handler
// accepts): a START captured while the supervisor refused it could be replayed, within
// operator_max_age_s, once it would be accepted. Every authentic request now uses up its
// number, and a replay is rejected unanswered.
TEST(SupervisorOperator, ARefusedRequestReplayedOnceItWouldBeAcceptedIsRejected) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  LockstepWorld world(config);
  std::vector<uint8_t> refused_start;
  world.on_channel(channels::kOperator, [&](const std::string&, const std::vector<uint8_t>& bytes) {
    if (refused_start.empty()) refused_start = bytes;
  });
  // Refused: no fresh model (the models are dropped for a while).
  world.run_for(0.3);
  const int no_models =
      world.add_fault(channels::kRetinaModel, [](Packet*, int64_t*) { return Verdict::kDrop; });
  world.run_for(1.0);
  ASSERT_FALSE(world.operator_request(vitreo::operator_command_t::START, 0.01));
  EXPECT_NE(world.supervisor_status().operator_reply.find("no fresh RETINA_MODEL"),
            std::string::npos)
      << world.supervisor_status().operator_reply;
  ASSERT_FALSE(refused_start.empty());
  world.remove_fault(no_models);
  world.run_for(0.6);  // now it would be accepted (a fresh request is, below)
  const int64_t out_of_order = world.supervisor().io().health().rejected(Reason::kOutOfOrder);
  world.inject(channels::kOperator, refused_start);
  world.run_for(0.05);
  EXPECT_EQ(world.supervisor().state(), SupervisorState::kIdle)
      << world.supervisor_status().operator_reply;
  EXPECT_EQ(world.supervisor().io().health().rejected(Reason::kOutOfOrder) - out_of_order, 1);
  // A fresh request is taken.
  EXPECT_TRUE(world.operator_request(vitreo::operator_command_t::START))
      << world.supervisor_status().operator_reply;
}

}  // namespace
}  // namespace vitreo::world
