// The lockstep world: all four real nodes on the in-memory bus, bit-for-bit repeatable for a
// given seed, and the router delivers every message exactly once.
#include <gtest/gtest.h>

#include <cstring>

#include "../support/world_truth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/world/lockstep_world.hpp"
#include "vitreo/world/scenario.hpp"

namespace vitreo::world {
namespace {

struct Outcome {
  vitreo::robot_state_t state{};
  vitreo::sim_truth_t truth{};
  int64_t commands = 0, scans = 0, states = 0, models = 0, ticks = 0;
  int8_t supervisor_state = 0;
};

Outcome run_once(double seconds) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  LockstepWorld world(config);
  Outcome out;
  world.on_channel(channels::kOctScan,
                   [&](const std::string&, const std::vector<uint8_t>&) { ++out.scans; });
  world.on_channel(channels::kRobotState,
                   [&](const std::string&, const std::vector<uint8_t>&) { ++out.states; });
  world.on_channel(channels::kRetinaModel,
                   [&](const std::string&, const std::vector<uint8_t>&) { ++out.models; });
  world.run_for(0.3);
  EXPECT_TRUE(world.operator_request(vitreo::operator_command_t::START))
      << world.supervisor().operator_reply();
  world.run_for(seconds);
  out.state = world.robot_state();
  out.truth = world.truth();
  out.commands = world.commands_seen();
  out.ticks = world.utime() / world.period_us();
  out.supervisor_state = static_cast<int8_t>(world.supervisor().state());
  vitreo::testing::expect_kept_truth(world, config.procedure);
  return out;
}

TEST(SupervisorWorld, RepeatsBitForBitAndDeliversEverything) {
  const Outcome a = run_once(0.7), b = run_once(0.7);
  EXPECT_EQ(
      std::memcmp(a.state.joint_position, b.state.joint_position, sizeof(a.state.joint_position)),
      0);
  EXPECT_EQ(a.state.utime, b.state.utime);
  EXPECT_EQ(a.truth.tip_retina_distance_mm, b.truth.tip_retina_distance_mm);
  EXPECT_EQ(a.commands, b.commands);
  EXPECT_EQ(a.models, b.models);
  EXPECT_EQ(a.supervisor_state, b.supervisor_state);
  // One state per tick, one command per state, the OCT at its rate (less its dropouts), and
  // models from the real mapper.
  EXPECT_EQ(a.states, a.ticks);
  EXPECT_EQ(a.commands, a.states);
  EXPECT_GT(a.scans, 0.65 * static_cast<double>(a.ticks));
  EXPECT_LE(a.scans, 0.7 * static_cast<double>(a.ticks) + 1);
  // No scan is in range this near the entry: the prior, then the unchanged model again every
  // 0.25 s of the run's 1 s (unchanged_model_rate_hz).
  EXPECT_GE(a.models, 4);
  EXPECT_LE(a.models, 5);
}

// Whatever time is left, however little, is at least one step: vitreo-world loops on
// run_until to its --max-time, and with under half a microsecond left that loop never ended.
TEST(SupervisorWorld, RunUntilStepsAtLeastOnceAndRoundsToWholeSteps) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  LockstepWorld world(config);
  const auto never = [] { return false; };
  EXPECT_FALSE(world.run_until(never, 1e-300));
  EXPECT_EQ(world.utime(), world.period_us());
  EXPECT_FALSE(world.run_until(never, 0.0));
  EXPECT_EQ(world.utime(), world.period_us());
  EXPECT_FALSE(world.run_until(never, 0.0105));
  EXPECT_EQ(world.utime(), 12 * world.period_us());  // 10.5 ms: eleven more 1 ms steps
}

}  // namespace
}  // namespace vitreo::world
