// Every node rejects a message with the wrong fingerprint, truncated bytes or a NaN field,
// counts it in its published status, and keeps running. All four real node classes run on the
// in-memory provider, driven by the simulator's ticks.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <optional>
#include <vector>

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

template <typename T>
std::vector<uint8_t> encode(const T& msg) {
  std::vector<uint8_t> bytes(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  return bytes;
}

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
    listener_.subscribe<vitreo::robot_status_t>(channels::kRobotStatus, [this](const auto& m) {
      robot_health_ = m.health;
      return Reason::kNone;
    });
    listener_.subscribe<vitreo::mapper_status_t>(channels::kMapperStatus, [this](const auto& m) {
      mapper_health_ = m.health;
      return Reason::kNone;
    });
    listener_.subscribe<vitreo::planner_status_t>(channels::kPlannerStatus, [this](const auto& m) {
      planner_health_ = m.health;
      return Reason::kNone;
    });
    listener_.subscribe<vitreo::supervisor_status_t>(channels::kSupervisorStatus,
                                                     [this](const auto& m) {
                                                       supervisor_health_ = m.health;
                                                       return Reason::kNone;
                                                     });
    run_ticks(500);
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
    auto publish = [&](const std::vector<uint8_t>& bytes) {
      lcm_.publish(channel, bytes.data(), static_cast<unsigned>(bytes.size()));
      drain(lcm_);
    };
    publish(encode(wrong));
    auto truncated = encode(good);
    truncated.resize(truncated.size() / 2);
    publish(truncated);
    *nan_field = std::nan("");
    publish(encode(good));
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
  std::optional<vitreo::retina_model_t> model;
  int64_t model_in_use = -1;
  listener_.subscribe<vitreo::retina_model_t>(channels::kRetinaModel, [&](const auto& m) {
    model = m;
    return Reason::kNone;
  });
  listener_.subscribe<vitreo::planner_status_t>(channels::kPlannerStatus, [&](const auto& m) {
    model_in_use = m.model_seq;
    return Reason::kNone;
  });
  run_ticks(500);
  ASSERT_TRUE(model.has_value());
  mapper_.reset();  // no newer valid model from here on
  vitreo::retina_model_t bad = *model;
  bad.covariance_band_mm2[0] = -1.0;
  const vitreo::node_health_t before = planner_health_;
  for (int k = 1; k <= 2; ++k) {
    bad.seq = model->seq + k;
    const std::vector<uint8_t> bytes = encode(bad);
    lcm_.publish(channels::kRetinaModel, bytes.data(), static_cast<unsigned>(bytes.size()));
    run_ticks(200);
  }
  EXPECT_EQ(planner_health_.rejected_invalid, before.rejected_invalid + 2);
  EXPECT_NE(planner_health_.last_reject.find("negative variance"), std::string::npos)
      << planner_health_.last_reject;
  ASSERT_GE(model_in_use, 0) << "no PLANNER_STATUS named a model";
  EXPECT_LE(model_in_use, model->seq);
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

}  // namespace
}  // namespace vitreo
