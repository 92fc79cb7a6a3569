// The supervisor's per-state path (ROBOT_STATE in, checked and signed ROBOT_COMMAND out, the
// OCT readings, its own commands coming back on the bus, the periodic status) does not
// allocate once it is streaming a trajectory: every heap allocation is counted while it runs
// (tests/support/heap_counter.hpp), also where it holds or stops the robot. With the mesh on
// its own thread too, where the event loop also calls service() on every cycle.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <string>

#include "../support/heap_counter.hpp"
#include "../support/wall_clock_wait.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"
#include "vitreo/world/scenario.hpp"

namespace vitreo {
namespace {

class SupervisorRealtime : public ::testing::TestWithParam<SupervisorNode::MeshBuild> {
 protected:
  void SetUp() override {
    config_ = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    robot_ = std::make_unique<RobotModel>(RobotModel::load(config_.robot_urdf));
    key_ = std::make_unique<AuthKey>(AuthKey::from_bytes(std::vector<uint8_t>(32, 7)));
    dut_ = std::make_unique<SupervisorNode>(&lcm_, config_, *robot_, *key_, GetParam());
    const SplineGrid grid = world::model_grid(config_, *robot_);
    model_ = std::make_unique<RetinaModel>(
        world::sphere_model(grid, config_.procedure.nominal_globe_radius_mm, 0.2));
    model_->fill_message(&model_msg_);
    state_.joint_position[kInsertion] = config_.procedure.trocar_end_depth_mm;
    state_.mode = vitreo::robot_state_t::MODE_TRACKING;
    state_buffer_.resize(static_cast<size_t>(state_.getEncodedSize()));
    scan_buffer_.resize(static_cast<size_t>(scan_.getEncodedSize()));
  }

  template <typename T>
  void publish(const char* channel, const T& msg) {
    std::vector<uint8_t> bytes(static_cast<size_t>(msg.getEncodedSize()));
    msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
    lcm_.publish(channel, bytes.data(), static_cast<unsigned>(bytes.size()));
    while (lcm_.handleTimeout(0) > 0) {
    }
  }
  // The same model every time: only the first is built (on the mesh thread: waited for here,
  // 60 s of wall time at most).
  void publish_model() {
    model_msg_.utime = utime_;
    model_msg_.seq = model_seq_++;
    publish(channels::kRetinaModel, model_msg_);
    ASSERT_TRUE(testing::wait_on_wall_clock([&] { return !dut_->mesh_pending(); },
                                            [&] { dut_->service(); }));
  }
  // One control tick: an OCT reading now and then, the state, and whatever comes back. Encodes
  // into buffers kept between calls, so the test itself does not allocate here.
  void tick(bool follow_setpoint, int64_t handled_late_us = 0) {
    utime_ += 1000;
    if (utime_ % 1429 < 1000) {
      scan_.utime = utime_;
      scan_.seq = scan_seq_++;
      for (int j = 0; j < kNumJoints; ++j) scan_.joint_position[j] = state_.joint_position[j];
      scan_.range_mm = 3.7;
      scan_.in_range = scan_distance_mm_ > 0.0;
      scan_.distance_mm = std::max(scan_distance_mm_, 0.0);
      scan_.encode(scan_buffer_.data(), 0, static_cast<int>(scan_buffer_.size()));
      lcm_.publish(channels::kOctScan, scan_buffer_.data(),
                   static_cast<unsigned>(scan_buffer_.size()));
    }
    state_.utime = utime_ - handled_late_us;
    state_.seq = state_seq_++;
    if (follow_setpoint && dut_->last_state_utime() >= 0) {
      for (int j = 0; j < kNumJoints; ++j)
        state_.joint_position[j] = dut_->setpoint().position[static_cast<size_t>(j)];
    }
    state_.encode(state_buffer_.data(), 0, static_cast<int>(state_buffer_.size()));
    lcm_.publish(channels::kRobotState, state_buffer_.data(),
                 static_cast<unsigned>(state_buffer_.size()));
    while (lcm_.handleTimeout(0) > 0) {
    }
    dut_->on_clock(utime_);
    dut_->service();  // as the process's event loop does
  }
  // A scan with a negative range and a state repeated with an old seq, as a faulty or replaying
  // sender would put them on the bus; encoded into buffers kept between calls.
  void publish_bad_scan() {
    bad_scan_ = scan_;
    bad_scan_.seq = scan_seq_++;
    bad_scan_.range_mm = -1.0;
    bad_scan_.encode(scan_buffer_.data(), 0, static_cast<int>(scan_buffer_.size()));
    lcm_.publish(channels::kOctScan, scan_buffer_.data(),
                 static_cast<unsigned>(scan_buffer_.size()));
    while (lcm_.handleTimeout(0) > 0) {
    }
  }
  void publish_replayed_state() {
    state_.encode(state_buffer_.data(), 0, static_cast<int>(state_buffer_.size()));
    lcm_.publish(channels::kRobotState, state_buffer_.data(),
                 static_cast<unsigned>(state_buffer_.size()));
    while (lcm_.handleTimeout(0) > 0) {
    }
  }
  void publish_bad_inputs() {
    publish_bad_scan();
    publish_replayed_state();
  }
  void run(int ticks) {
    for (int k = 0; k < ticks; ++k) {
      if (k % 100 == 0) publish_model();
      tick(true);
    }
  }

  // START, answering the newest status, then a trajectory from the setpoint: by default a slow
  // 20 s sweep far from the retina (`to` null), else a move to *to in duration_s. Returns where
  // it starts.
  JointVector start_streaming(const JointVector* to = nullptr, double duration_s = 20.0) {
    vitreo::operator_command_t start{};
    start.seq = 1;
    start.session_id = dut_->session_id();
    start.command = vitreo::operator_command_t::START;
    // Echo the utime of a status actually published: the supervisor publishes one at once on
    // every state change and every 100 ms from its first; take the newest multiple.
    start.status_utime = (utime_ / 100000) * 100000;
    MessageSigner(*key_).sign(&start);
    publish(channels::kOperator, start);
    EXPECT_EQ(dut_->state(), SupervisorState::kRunning) << dut_->operator_reply();
    const JointVector from = dut_->setpoint().position;
    JointVector sweep_to = from;
    sweep_to[kPhi] -= 0.3;  // away from the lens
    sweep_to[kInsertion] += 3.0;
    vitreo::trajectory_t t{};
    waypoints_to_message(world::smooth_move(from, to ? *to : sweep_to, utime_, duration_s), &t);
    t.utime = utime_;
    t.seq = 1;
    t.final_segment = true;
    publish(channels::kTrajectory, t);
    return from;
  }

  // 0.3 s of states, START and the sweep, then 0.5 s of streaming, which warms up every buffer
  // once; false if the sweep was not accepted. `from`: where it starts.
  bool streaming_warmed_up(JointVector* from = nullptr) {
    run(300);
    const JointVector start = start_streaming();
    if (from != nullptr) *from = start;
    if (dut_->trajectories_accepted() != 1) return false;
    run(500);
    return true;
  }

  // The heap allocations the calling thread makes in work().
  template <typename Work>
  static int64_t allocations_in(Work&& work) {
    const int64_t before = testing::heap_allocations();
    work();
    return testing::heap_allocations() - before;
  }
  void expect_in(SupervisorState state, SupervisorReason reason) const {
    EXPECT_EQ(dut_->state(), state) << dut_->reason_text();
    EXPECT_EQ(dut_->reason(), reason) << dut_->reason_text();
  }

  lcm::LCM lcm_{"memq://"};
  SystemConfig config_;
  std::unique_ptr<RobotModel> robot_;
  std::unique_ptr<AuthKey> key_;
  std::unique_ptr<SupervisorNode> dut_;
  std::unique_ptr<RetinaModel> model_;
  vitreo::retina_model_t model_msg_{};
  vitreo::robot_state_t state_{};
  vitreo::oct_scan_t scan_{}, bad_scan_{};
  std::vector<uint8_t> state_buffer_, scan_buffer_;
  int64_t utime_ = 0, state_seq_ = 0, scan_seq_ = 0, model_seq_ = 0;
  double scan_distance_mm_ = -1.0;  // what the OCT reads (every 1.43 ms); <= 0: out of range
};

TEST_P(SupervisorRealtime, StreamingDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  JointVector from{};
  ASSERT_TRUE(streaming_warmed_up(&from)) << dut_->last_rejection();
  const int64_t sent_before = dut_->commands_sent();

  int64_t allocations = 0;
  for (int k = 0; k < 3000; ++k) {
    if (k % 100 == 0) publish_model();  // the model handler may allocate; it is not per-state
    const int64_t before = testing::heap_allocations();
    tick(true);
    allocations += testing::heap_allocations() - before;
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_EQ(dut_->commands_sent() - sent_before, 3000);
  EXPECT_EQ(dut_->state(), SupervisorState::kRunning) << dut_->reason_text();
  EXPECT_EQ(dut_->setpoints_blocked(), 0);
  EXPECT_LT(dut_->setpoint().position[kPhi], from[kPhi]);
}

// Rejecting bad input on the per-state path does not allocate either, and the health names
// what was wrong.
TEST_P(SupervisorRealtime, RejectingBadScansAndReplayedStatesDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  run(500);
  const InputHealth& health = dut_->io().health();
  const int64_t invalid = health.rejected(Reason::kInvalid);
  const int64_t out_of_order = health.rejected(Reason::kOutOfOrder);
  // Warm up: a status with the longest rejection text grows the encoding buffer once.
  for (int k = 0; k < 200; ++k) {
    tick(true);
    publish_bad_inputs();
  }
  int64_t allocations = 0;
  for (int k = 0; k < 1000; ++k) {
    const int64_t before = testing::heap_allocations();
    tick(true);
    publish_bad_inputs();
    allocations += testing::heap_allocations() - before;
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_EQ(health.rejected(Reason::kInvalid) - invalid, 1200) << health.last_reject();
  EXPECT_EQ(health.rejected(Reason::kOutOfOrder) - out_of_order, 1200);
  EXPECT_EQ(health.last_reject().rfind("ROBOT_STATE: out of order (seq ", 0), 0)
      << health.last_reject();
  publish_bad_scan();
  EXPECT_NE(health.last_reject().find("range_mm not positive"), std::string::npos)
      << health.last_reject();
}

// What stops the robot inside the per-state path must not allocate either: states too late to
// answer until five in a row hold, states that stop coming (the watchdog's hold, on the clock),
// and the robot's own emergency stop. Each is met once per run, not warmed up: the first time
// counts.
TEST_P(SupervisorRealtime, LateStatesAndTheHoldTheyCauseDoNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  ASSERT_TRUE(streaming_warmed_up()) << dut_->last_rejection();
  const int64_t stale = dut_->io().health().rejected(Reason::kStale);
  EXPECT_EQ(allocations_in([&] {
              for (int k = 0; k < 8; ++k) tick(true, 10'000);  // each 9 ms old when handled
            }),
            0);
  EXPECT_EQ(dut_->io().health().rejected(Reason::kStale) - stale, 8);  // the limit is 5 ms
  expect_in(SupervisorState::kHold, SupervisorReason::kStateLate);
}

TEST_P(SupervisorRealtime, TheWatchdogsHoldWhenStatesStopDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  ASSERT_TRUE(streaming_warmed_up()) << dut_->last_rejection();
  EXPECT_EQ(allocations_in([&] {
              for (int k = 0; k < 40; ++k) {  // 40 ms of robot time without a state
                utime_ += 1000;
                dut_->on_clock(utime_);
                dut_->service();
              }
            }),
            0);
  expect_in(SupervisorState::kHold, SupervisorReason::kStateStale);
}

TEST_P(SupervisorRealtime, TheRobotsEmergencyStopDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  ASSERT_TRUE(streaming_warmed_up()) << dut_->last_rejection();
  state_.mode = vitreo::robot_state_t::MODE_ESTOP;
  EXPECT_EQ(allocations_in([&] {
              for (int k = 0; k < 50; ++k) tick(true);
            }),
            0);
  expect_in(SupervisorState::kEstop, SupervisorReason::kRobotEstop);
}

// Advancing where sigma (0.2 mm here) exceeds oct_guard_sigma_mm needs an OCT reading that shows
// room ahead: when the readings show the wall 0.3 mm ahead, the guard blocks the next setpoint
// and holds, inside the per-state path.
TEST_P(SupervisorRealtime, TheOctGuardsBlockedSetpointDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  ASSERT_TRUE(streaming_warmed_up()) << dut_->last_rejection();
  ASSERT_EQ(dut_->setpoints_blocked(), 0);
  scan_distance_mm_ = 0.3;
  EXPECT_EQ(allocations_in([&] {
              for (int k = 0; k < 50; ++k) tick(true);  // no model: its handler may allocate
            }),
            0);
  EXPECT_GE(dut_->setpoints_blocked(), 1);
  expect_in(SupervisorState::kHold, SupervisorReason::kOctGuard);
}

// A move straight out to 4 um beyond the margin passes the check of its waypoints (the margin
// alone), but its last setpoints do not pass the setpoint check (the margin and the 10 um
// tracking allowance every setpoint keeps): the margin blocks one and holds, inside the
// per-state path.
TEST_P(SupervisorRealtime, TheMarginsBlockedSetpointDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  run(300);
  safety::SafetyCheck check(config_.procedure, config_.supervisor.check, *robot_);
  check.set_model(*model_);
  const double margin_mm = check.margin_mm();
  JointVector to = dut_->setpoint().position;
  to[kPhi] -= 0.3;  // away from the lens
  // The depth 4 um beyond the margin, by bisection (the clearance falls with depth here).
  double near_mm = to[kInsertion], far_mm = robot_->limits(kInsertion).upper;
  for (int k = 0; k < 60; ++k) {
    to[kInsertion] = 0.5 * (near_mm + far_mm);
    (check.tip_clearance_mm(to) > margin_mm + 0.004 ? near_mm : far_mm) = to[kInsertion];
  }
  to[kInsertion] = near_mm;
  ASSERT_GT(near_mm, 15.0);  // across the eye
  start_streaming(&to, 8.0);
  ASSERT_EQ(dut_->trajectories_accepted(), 1) << dut_->last_rejection();
  // Streaming, with a model every 0.1 s, to 30 um beyond the margin (the block comes at about
  // 10 um, 0.17 s later on this profile).
  for (int k = 0; check.tip_clearance_mm(dut_->setpoint().position) > margin_mm + 0.03; ++k) {
    ASSERT_LT(k, 8000) << "the move never came within 30 um of the margin";
    if (k % 100 == 0) publish_model();
    tick(true);
  }
  ASSERT_EQ(dut_->setpoints_blocked(), 0);
  EXPECT_EQ(allocations_in([&] {
              for (int k = 0; k < 300; ++k) tick(true);  // within model_timeout_s
            }),
            0);
  EXPECT_EQ(dut_->setpoints_blocked(), 1);
  expect_in(SupervisorState::kHold, SupervisorReason::kSetpointBlocked);
  EXPECT_NE(std::string(dut_->reason_text()).find("margin"), std::string::npos)
      << dut_->reason_text();
}

// After a pause the supervisor answers the queued states at once; the echoes of those commands
// come back behind them and are still its own, not replays.
TEST_P(SupervisorRealtime, ItsOwnCommandsComingBackAfterABurstAreNotForeign) {
  run(500);
  const int64_t foreign = dut_->foreign_commands();
  const int64_t sent = dut_->commands_sent();
  for (int burst = 0; burst < 5; ++burst) {
    // 20 states (the state queue's depth) before the supervisor runs.
    for (int k = 0; k < 20; ++k) {
      utime_ += 1000;
      state_.utime = utime_;
      state_.seq = state_seq_++;
      state_.encode(state_buffer_.data(), 0, static_cast<int>(state_buffer_.size()));
      lcm_.publish(channels::kRobotState, state_buffer_.data(),
                   static_cast<unsigned>(state_buffer_.size()));
    }
    while (lcm_.handleTimeout(0) > 0) {
    }
    run(50);
  }
  EXPECT_GE(dut_->commands_sent() - sent, 5 * (20 + 50) - 20);
  EXPECT_EQ(dut_->foreign_commands(), foreign);
}

INSTANTIATE_TEST_SUITE_P(MeshBuild, SupervisorRealtime,
                         ::testing::Values(SupervisorNode::MeshBuild::kInline,
                                           SupervisorNode::MeshBuild::kBackground),
                         [](const ::testing::TestParamInfo<SupervisorNode::MeshBuild>& info) {
                           return info.param == SupervisorNode::MeshBuild::kInline ? "Inline"
                                                                                   : "OnItsThread";
                         });

// On its thread, a changed model's mesh is taken by service() on the event loop's cycle, which
// then hands the model that waited for it to the thread: neither makes nor joins a thread (a
// std::thread per build allocated on the real-time thread, once per model).
class SupervisorRealtimeMeshThread : public SupervisorRealtime {};

TEST_P(SupervisorRealtimeMeshThread, TakingABuiltMeshAndStartingTheNextDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  const SplineGrid grid = world::model_grid(config_, *robot_);
  // Each round's first build waits until its second model has come, so that the second waits
  // for it and service() hands it on.
  std::atomic<bool> release{false};
  dut_->set_before_mesh_built([&] { testing::wait_on_wall_clock([&] { return release.load(); }); });
  for (int k = 0; k < 100; ++k) tick(false);  // the first states grow buffers once
  int64_t allocations = 0, taken_in_cycles = 0;
  for (int round = 0; round < 8; ++round) {
    // Two changed models (not counted: the model's handler decodes them and may allocate).
    release.store(false);
    for (int k = 0; k < 2; ++k) {
      world::sphere_model(grid, config_.procedure.nominal_globe_radius_mm,
                          0.2 + 0.01 * (2 * round + k))
          .fill_message(&model_msg_);
      model_msg_.utime = utime_;
      model_msg_.seq = model_seq_++;
      publish(channels::kRetinaModel, model_msg_);
    }
    ASSERT_TRUE(dut_->mesh_pending());
    release.store(true);
    int64_t seen = dut_->model_seq();
    ASSERT_TRUE(testing::wait_on_wall_clock([&] {
      const int64_t before = testing::heap_allocations();
      tick(false);  // the state, and the event loop's service(), as the process runs
      allocations += testing::heap_allocations() - before;
      if (dut_->model_seq() != seen) ++taken_in_cycles;
      seen = dut_->model_seq();
      return seen == model_seq_ - 1 && !dut_->mesh_pending();
    })) << "round "
        << round << ": the waiting model's mesh was never taken";
  }
  EXPECT_EQ(taken_in_cycles, 16) << "each round's two meshes, both taken by service()";
  EXPECT_EQ(allocations, 0);
}

INSTANTIATE_TEST_SUITE_P(MeshBuild, SupervisorRealtimeMeshThread,
                         ::testing::Values(SupervisorNode::MeshBuild::kBackground),
                         [](const ::testing::TestParamInfo<SupervisorNode::MeshBuild>&) {
                           return std::string("OnItsThread");
                         });

}  // namespace
}  // namespace vitreo
