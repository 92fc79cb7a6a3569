// Every node rejects a message with the wrong fingerprint, truncated bytes or a NaN field,
// counts it in its published status, and keeps running. All four real node classes run on the
// in-memory provider, driven by the simulator's ticks.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <optional>
#include <vector>

#include "../support/encode.hpp"
#include "vitreo/core/auth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/mapper/mapper_node.hpp"
#include "vitreo/planner/planner_node.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"

namespace vitreo {
namespace {

using testing::encode;

class NodeInputs : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    robot_ = std::make_unique<RobotModel>(RobotModel::load(config_.robot_urdf));
    const auto key = AuthKey::from_bytes(std::vector<uint8_t>(32, 42));
    sim_ = std::make_unique<RobotSimNode>(&lcm_, config_, *robot_, key, 0.0);
    mapper_ = std::make_unique<MapperNode>(&lcm_, config_, *robot_);
    planner_ = std::make_unique<PlannerNode>(&lcm_, config_, *robot_);
    supervisor_ = std::make_unique<SupervisorNode>(&lcm_, config_, *robot_, key);
    on<vitreo::robot_status_t>(channels::kRobotStatus,
                               [this](const auto& m) { robot_health_ = m.health; });
    on<vitreo::mapper_status_t>(channels::kMapperStatus,
                                [this](const auto& m) { mapper_health_ = m.health; });
    on<vitreo::planner_status_t>(channels::kPlannerStatus,
                                 [this](const auto& m) { planner_health_ = m.health; });
    on<vitreo::supervisor_status_t>(channels::kSupervisorStatus,
                                    [this](const auto& m) { supervisor_health_ = m.health; });
    run_ticks(500);
  }

  // Calls `take` with every message the listener receives on `channel`.
  template <typename T, typename Take>
  void on(const char* channel, Take take) {
    listener_.subscribe<T>(channel, [take](const T& msg) mutable {
      take(msg);
      return Reason::kNone;
    });
  }

  // Publishes msg, encoded, on the bus and lets every node take it.
  void publish_bytes(const char* channel, const std::vector<uint8_t>& bytes) {
    lcm_.publish(channel, bytes.data(), static_cast<unsigned>(bytes.size()));
    drain(lcm_);
  }
  template <typename T>
  void publish(const char* channel, const T& msg) {
    publish_bytes(channel, encode(msg));
  }

  // From now on, the mapper's newest model and the model seq the planner's status names in use;
  // after 500 ticks, by which every reader has taken a valid model.
  struct ModelsSeen {
    std::optional<vitreo::retina_model_t> newest;
    int64_t planner_in_use = -1;
  };
  const ModelsSeen& follow_models() {
    on<vitreo::retina_model_t>(channels::kRetinaModel,
                               [this](const auto& m) { models_seen_.newest = m; });
    on<vitreo::planner_status_t>(channels::kPlannerStatus, [this](const auto& m) {
      models_seen_.planner_in_use = m.model_seq;
    });
    run_ticks(500);
    return models_seen_;
  }

  void run_ticks(int ticks) {
    for (int i = 0; i < ticks; ++i) {
      sim_->tick();
      drain(lcm_);
    }
  }

  // Publishes, on `channel`, a message of the wrong type, a truncated valid one and one with a
  // NaN, then checks the counters in `health` after a second of robot time.
  template <typename Good, typename Wrong>
  void expect_rejected(const char* channel, Good& good, double* nan_field, Wrong wrong,
                       const vitreo::node_health_t& health) {
    const vitreo::node_health_t before = health;
    publish_bytes(channel, encode(wrong));
    auto truncated = encode(good);
    truncated.resize(truncated.size() / 2);
    publish_bytes(channel, truncated);
    *nan_field = std::nan("");
    publish(channel, good);
    run_ticks(1000);  // the node keeps running and publishes its status
    EXPECT_EQ(health.rejected_fingerprint, before.rejected_fingerprint + 1) << channel;
    EXPECT_EQ(health.rejected_malformed, before.rejected_malformed + 1) << channel;
    EXPECT_EQ(health.rejected_nonfinite, before.rejected_nonfinite + 1) << channel;
    EXPECT_GT(health.accepted, before.accepted) << channel << ": good messages stopped";
    EXPECT_NE(health.last_reject.find(channel), std::string::npos) << health.last_reject;
  }

  lcm::LCM lcm_{"memq://"};
  NodeIo listener_{&lcm_};
  SystemConfig config_;
  std::unique_ptr<RobotModel> robot_;
  std::unique_ptr<RobotSimNode> sim_;
  std::unique_ptr<MapperNode> mapper_;
  std::unique_ptr<PlannerNode> planner_;
  std::unique_ptr<SupervisorNode> supervisor_;
  ModelsSeen models_seen_;
  vitreo::node_health_t robot_health_{}, mapper_health_{}, planner_health_{}, supervisor_health_{};
};

TEST_F(NodeInputs, RobotSimRejectsBadCommands) {
  vitreo::robot_command_t command{};
  command.seq = 1 << 30;
  expect_rejected(channels::kRobotCommand, command, &command.joint_position[0],
                  vitreo::oct_scan_t{}, robot_health_);
}

TEST_F(NodeInputs, MapperRejectsBadScans) {
  vitreo::oct_scan_t scan{};
  scan.seq = 1 << 30;
  expect_rejected(channels::kOctScan, scan, &scan.distance_mm, vitreo::robot_state_t{},
                  mapper_health_);
}

TEST_F(NodeInputs, PlannerRejectsBadStates) {
  vitreo::robot_state_t state{};
  state.seq = 1 << 30;
  expect_rejected(channels::kRobotState, state, &state.joint_position[1], vitreo::oct_scan_t{},
                  planner_health_);
}

TEST_F(NodeInputs, PlannerRejectsAnInvalidModelAgainWhenItComesAgain) {
  // The mapper's own model made invalid (a negative control point variance), sent twice with
  // the same content: the second is no "unchanged model" to the planner, and the model in use
  // stays the last valid one.
  const ModelsSeen& seen = follow_models();
  ASSERT_TRUE(seen.newest.has_value());
  mapper_.reset();  // no newer valid model from here on
  const vitreo::retina_model_t model = *seen.newest;
  vitreo::retina_model_t bad = model;
  bad.covariance_band_mm2[0] = -1.0;
  const vitreo::node_health_t before = planner_health_;
  for (int k = 1; k <= 2; ++k) {
    bad.seq = model.seq + k;
    publish(channels::kRetinaModel, bad);
    run_ticks(200);
  }
  EXPECT_EQ(planner_health_.rejected_invalid, before.rejected_invalid + 2);
  EXPECT_NE(planner_health_.last_reject.find("negative variance"), std::string::npos)
      << planner_health_.last_reject;
  ASSERT_GE(seen.planner_in_use, 0) << "no PLANNER_STATUS named a model";
  EXPECT_LE(seen.planner_in_use, model.seq);
}

TEST_F(NodeInputs, SupervisorRejectsBadTrajectories) {
  vitreo::trajectory_t trajectory{};
  trajectory.seq = 1 << 30;
  trajectory.num_points = 2;
  trajectory.points.resize(2);
  trajectory.points[1].utime = 1000;
  expect_rejected(channels::kTrajectory, trajectory, &trajectory.points[1].joint_position[0],
                  vitreo::robot_state_t{}, supervisor_health_);
}

// The channels that carry robot time are not authenticated. A state stamped near INT64_MIN
// made the supervisor's age of it overflow to "fresh" and let it command an unchecked jump; one
// 2^62 ahead moved the supervisor's robot time past every later state (no command again) and
// stopped the planner's statuses; a scan stamped so moved the mapper's clock though it was
// rejected (no model again); a reading at 1000 mm of depth moved the OCT guard's limit there.
// Each is rejected before its time or its joints are used, and every node goes on.
TEST_F(NodeInputs, MessagesStampedOutsideRobotTimeOrBeyondTheJointLimitsAreRejected) {
  int64_t models = 0, planner_statuses = 0;
  on<vitreo::retina_model_t>(channels::kRetinaModel, [&](const auto&) { ++models; });
  on<vitreo::planner_status_t>(channels::kPlannerStatus, [&](const auto&) { ++planner_statuses; });
  const auto invalid = [](const NodeIo& io) { return io.health().rejected(Reason::kInvalid); };
  const int64_t supervisor_invalid = invalid(supervisor_->io()),
                planner_invalid = invalid(planner_->io()), mapper_invalid = invalid(mapper_->io());
  const int64_t commands = supervisor_->commands_sent();
  vitreo::robot_state_t state{};
  state.seq = int64_t{1} << 40;  // far ahead of the simulator's: the seq gate admits it
  state.joint_position[kInsertion] = 5.0;
  state.utime = INT64_MIN + 5;
  publish(channels::kRobotState, state);
  state.utime = int64_t{1} << 62;
  ++state.seq;
  publish(channels::kRobotState, state);
  state.utime = sim_->utime();
  state.joint_position[kInsertion] = 1000.0;
  ++state.seq;
  publish(channels::kRobotState, state);
  vitreo::oct_scan_t scan{};
  scan.seq = int64_t{1} << 40;
  scan.range_mm = config_.robot_sim.oct_range_mm;
  scan.utime = int64_t{1} << 62;
  scan.joint_position[kInsertion] = 1000.0;
  publish(channels::kOctScan, scan);
  scan.utime = INT64_MIN + 5;
  scan.joint_position[kInsertion] = 5.0;
  ++scan.seq;
  publish(channels::kOctScan, scan);
  scan.utime = int64_t{1} << 62;  // a reading in every other respect: only its time is wrong
  ++scan.seq;
  publish(channels::kOctScan, scan);
  // The supervisor: the negative stamp, the one ahead and the joints (3 states), and the three
  // scans. The planner takes the state ahead (it has no clock of its own: its schedules
  // recover, below); the mapper rejects the three scans.
  EXPECT_EQ(invalid(supervisor_->io()) - supervisor_invalid, 6)
      << supervisor_->io().health().last_reject();
  EXPECT_EQ(invalid(planner_->io()) - planner_invalid, 2) << planner_->io().health().last_reject();
  EXPECT_EQ(invalid(mapper_->io()) - mapper_invalid, 3) << mapper_->io().health().last_reject();
  EXPECT_NE(mapper_->io().health().last_reject().find("stamped more than 5 s after the last scan"),
            std::string::npos)
      << mapper_->io().health().last_reject();
  models = planner_statuses = 0;
  run_ticks(2000);
  EXPECT_EQ(supervisor_->commands_sent() - commands, 2000) << "a command for every state";
  EXPECT_GE(models, 7) << "RETINA_MODEL at least at its keep-alive rate (4 Hz) for 2 s";
  EXPECT_GE(planner_statuses, 10) << "PLANNER_STATUS went on";
}

// The sequence gate takes a stream back after three messages numbered from below (a restarted
// publisher), so a replayed stretch of an old log passed it: an old model became the one in
// use and kept the model watchdog content, and an old "no movement" could clear a withdrawal.
// Their times give them away: each is rejected as stale, and the genuine stream goes on.
TEST_F(NodeInputs, AReplayedStretchOfANodesOldMessagesIsRejectedByItsTime) {
  std::vector<vitreo::retina_model_t> models;
  std::vector<vitreo::mapper_status_t> mapper_statuses;
  std::vector<vitreo::supervisor_status_t> supervisor_statuses;
  on<vitreo::retina_model_t>(channels::kRetinaModel, [&](const auto& m) { models.push_back(m); });
  on<vitreo::mapper_status_t>(channels::kMapperStatus,
                              [&](const auto& m) { mapper_statuses.push_back(m); });
  on<vitreo::supervisor_status_t>(channels::kSupervisorStatus,
                                  [&](const auto& m) { supervisor_statuses.push_back(m); });
  run_ticks(2000);
  constexpr size_t kReplayed = 5;  // 2 refused by the gate, the third resyncs it, 2 more pass it
  ASSERT_GE(models.size(), kReplayed + 1);
  ASSERT_GE(mapper_statuses.size(), kReplayed + 1);
  ASSERT_GE(supervisor_statuses.size(), kReplayed + 1);
  ASSERT_FALSE(mapper_statuses.front().patient_movement_suspected);
  const auto stale = [](const NodeIo& io) { return io.health().rejected(Reason::kStale); };
  const int64_t supervisor_stale = stale(supervisor_->io()), planner_stale = stale(planner_->io());
  const int64_t supervisor_model = supervisor_->model_seq();
  ASSERT_GT(supervisor_model, models.front().seq + static_cast<int64_t>(kReplayed));
  for (size_t i = 0; i < kReplayed; ++i) publish(channels::kRetinaModel, models[i]);
  EXPECT_EQ(supervisor_->model_seq(), supervisor_model) << "an old model is in use";
  EXPECT_EQ(stale(supervisor_->io()) - supervisor_stale, 3)
      << supervisor_->io().health().last_reject();
  EXPECT_EQ(stale(planner_->io()) - planner_stale, 3) << planner_->io().health().last_reject();
  EXPECT_NE(planner_->io().health().last_reject().find("replayed"), std::string::npos)
      << planner_->io().health().last_reject();
  for (size_t i = 0; i < kReplayed; ++i) publish(channels::kMapperStatus, mapper_statuses[i]);
  EXPECT_EQ(stale(supervisor_->io()) - supervisor_stale, 6)
      << supervisor_->io().health().last_reject();
  for (size_t i = 0; i < kReplayed; ++i) {
    publish(channels::kSupervisorStatus, supervisor_statuses[i]);
  }
  EXPECT_EQ(stale(planner_->io()) - planner_stale, 6) << planner_->io().health().last_reject();
  // The genuine streams: numbered above the replayed stretch, stamped after it.
  run_ticks(1000);
  EXPECT_GT(supervisor_->model_seq(), supervisor_model);
  EXPECT_EQ(stale(supervisor_->io()) - supervisor_stale, 6)
      << supervisor_->io().health().last_reject();
  EXPECT_EQ(stale(planner_->io()) - planner_stale, 6) << planner_->io().health().last_reject();
}

// A message taken before the reader had any robot time, stamped 2^62, left every genuine one
// after it "stamped before the newest message taken" for good: once robot time shows the stamp
// to be implausible, it is forgotten, and the genuine stream (taken back by the sequence gate
// after three) is taken again.
TEST_F(NodeInputs, AForgedStampTakenBeforeAnyStateDoesNotShutTheChannel) {
  const ModelsSeen& seen = follow_models();
  ASSERT_TRUE(seen.newest.has_value());
  // Readers that have seen no state yet.
  supervisor_.reset();
  planner_.reset();
  const auto key = AuthKey::from_bytes(std::vector<uint8_t>(32, 42));
  supervisor_ = std::make_unique<SupervisorNode>(&lcm_, config_, *robot_, key);
  planner_ = std::make_unique<PlannerNode>(&lcm_, config_, *robot_);
  const int64_t genuine_seq = seen.newest->seq;  // (the listener's own gate takes the forged one)
  vitreo::retina_model_t forged = *seen.newest;
  forged.utime = int64_t{1} << 62;
  forged.seq = genuine_seq + 1000000;
  publish(channels::kRetinaModel, forged);
  EXPECT_EQ(supervisor_->model_seq(), forged.seq) << "the premise: taken without robot time";
  run_ticks(2000);
  EXPECT_GT(supervisor_->model_seq(), genuine_seq) << "the genuine models were never taken again";
  EXPECT_LT(supervisor_->model_seq(), forged.seq) << "the genuine models were never taken again";
  EXPECT_GT(seen.planner_in_use, genuine_seq) << "the planner's model in use";
  EXPECT_LT(seen.planner_in_use, forged.seq) << "the planner's model in use";
}

// One SUPERVISOR_STATUS claiming INT64_MAX rejected trajectories hid every later rejection from
// the planner, which compared each count with the most it had seen.
TEST_F(NodeInputs, TheSupervisorsRejectionsReachThePlannerAfterAForgedCount) {
  std::optional<vitreo::supervisor_status_t> status;
  std::string planner_message;
  on<vitreo::supervisor_status_t>(channels::kSupervisorStatus, [&](const auto& m) { status = m; });
  on<vitreo::planner_status_t>(channels::kPlannerStatus,
                               [&](const auto& m) { planner_message = m.message; });
  run_ticks(200);
  ASSERT_TRUE(status.has_value());
  vitreo::supervisor_status_t forged = *status;
  ++forged.seq;  // the supervisor's next number: its own next status is refused as a repeat
  forged.utime = sim_->utime();
  forged.trajectories_rejected = INT64_MAX;
  forged.last_rejection = "forged";
  publish(channels::kSupervisorStatus, forged);
  run_ticks(1000);
  ASSERT_GT(status->seq, forged.seq) << "no genuine status after the forged one";
  vitreo::supervisor_status_t next = *status;  // as the supervisor's next, one more rejection
  ++next.seq;
  next.utime = sim_->utime();
  ++next.trajectories_rejected;
  next.last_rejection = "the next rejection";
  publish(channels::kSupervisorStatus, next);
  run_ticks(200);
  EXPECT_NE(planner_message.find("supervisor: the next rejection"), std::string::npos)
      << planner_message;
}

// A trajectory of a million points took the supervisor's handler 1.1 s and kept its buffers
// that large for good; one of hours is no plan either.
TEST_F(NodeInputs, TheSupervisorBoundsATrajectorysPointsAndDuration) {
  const int64_t before = supervisor_->io().health().rejected(Reason::kInvalid);
  vitreo::trajectory_t trajectory{};
  trajectory.seq = 1 << 30;
  trajectory.utime = sim_->utime();
  trajectory.num_points = SupervisorNode::kMaxTrajectoryPoints + 1;
  trajectory.points.resize(static_cast<size_t>(trajectory.num_points));
  for (int i = 0; i < trajectory.num_points; ++i) {
    trajectory.points[static_cast<size_t>(i)].utime = sim_->utime() + 1000 * i;
  }
  publish(channels::kTrajectory, trajectory);
  EXPECT_EQ(supervisor_->io().health().rejected(Reason::kInvalid) - before, 1);
  EXPECT_NE(supervisor_->io().health().last_reject().find("more points than"), std::string::npos)
      << supervisor_->io().health().last_reject();
  trajectory.num_points = 2;
  trajectory.points.resize(2);
  trajectory.points[1].utime =
      sim_->utime() + static_cast<int64_t>(1e6 * SupervisorNode::kMaxTrajectoryDurationS) + 1000;
  publish(channels::kTrajectory, trajectory);
  EXPECT_EQ(supervisor_->io().health().rejected(Reason::kInvalid) - before, 2);
  EXPECT_NE(supervisor_->io().health().last_reject().find("longer than"), std::string::npos)
      << supervisor_->io().health().last_reject();
}

}  // namespace
}  // namespace vitreo
