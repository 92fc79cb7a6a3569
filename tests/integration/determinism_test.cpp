// Same configuration and seed, same run: two lockstep worlds publish the same messages, in the
// same order, byte for byte, on every channel. Only the fields that measure the machine (the
// mapper's update and publish times, the planner's plan time) may differ; they are zeroed
// before the comparison. (20 s do not reach the cleanup tour, whose CPU time the planner's
// status text used to carry; two whole runs were compared by hand, docs/architecture.md.)
#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <vector>

#include "../support/encode.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/mapper_status_t.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace vitreo::world {
namespace {

struct Published {
  std::string channel;
  uint64_t digest = 0;  // FNV-1a of the bytes, measurements zeroed
  bool operator==(const Published& other) const {
    return channel == other.channel && digest == other.digest;
  }
};

uint64_t fnv1a(const std::vector<uint8_t>& bytes) {
  uint64_t hash = 1469598103934665603ull;
  for (const uint8_t byte : bytes) hash = (hash ^ byte) * 1099511628211ull;
  return hash;
}

// What the world publishes, on every channel, over `seconds` of the procedure after START.
std::vector<Published> record(const SystemConfig& config, double seconds) {
  LockstepWorld world(config);
  std::vector<Published> published;
  for (const char* channel :
       {channels::kRobotState, channels::kRobotCommand, channels::kRobotStatus, channels::kOctScan,
        channels::kSimTruth, channels::kRetinaModel, channels::kMapperStatus, channels::kTrajectory,
        channels::kCoverage, channels::kPlannerStatus, channels::kSupervisorStatus,
        channels::kOperator}) {
    world.on_channel(
        channel, [&published](const std::string& name, const std::vector<uint8_t>& bytes) {
          if (name == channels::kMapperStatus) {
            vitreo::mapper_status_t status{};
            status.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
            status.update_time_p50_us = status.update_time_p99_us = status.publish_time_ms = 0.0;
            published.push_back({name, fnv1a(testing::encode(status))});
          } else if (name == channels::kPlannerStatus) {
            vitreo::planner_status_t status{};
            status.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
            status.last_plan_time_ms = 0.0;
            published.push_back({name, fnv1a(testing::encode(status))});
          } else {
            published.push_back({name, fnv1a(bytes)});
          }
        });
  }
  world.run_for(0.5);
  EXPECT_TRUE(world.operator_request(vitreo::operator_command_t::START, 2.0))
      << world.supervisor_status().reason_text;
  world.run_for(seconds);
  EXPECT_GT(world.mapper()->mapper().counters().used, 1000) << "the map hardly changed";
  EXPECT_GT(world.planner()->replan_latencies_ms().size(), 2u) << "no re-plan";
  return published;
}

TEST(LockstepDeterminism, TwoRunsOfOneConfigurationAndSeedPublishTheSameMessages) {
  // With an OCT that sees 9 mm ahead, readings come in from the first layer: the model changes
  // and the planner re-plans on it, so every node's logic is in play.
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.robot_sim.oct_range_mm = 9.0;
  const std::vector<Published> first = record(config, 20.0);
  const std::vector<Published> second = record(config, 20.0);
  ASSERT_GT(first.size(), 40000u) << "20 s of the simulator's 1 kHz states and more";
  ASSERT_EQ(first.size(), second.size());
  for (size_t i = 0; i < first.size(); ++i) {
    ASSERT_EQ(first[i], second[i]) << "message " << i << " differs, on " << first[i].channel;
  }
  // The premise: a different seed is a different run.
  config.seed += 1;
  const std::vector<Published> other = record(config, 20.0);
  EXPECT_NE(other, first);
}

}  // namespace
}  // namespace vitreo::world
