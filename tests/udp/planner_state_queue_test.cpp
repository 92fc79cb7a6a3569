// The planner over real UDP multicast (run inside a private network namespace by ctest). Every
// robot state sweeps its coverage grid, so it must lose none while its LCM thread is held up:
// LCM's receive thread queues what arrives meanwhile and drops what does not fit the
// subscription's queue. (The in-memory provider has no such queue.)
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/planner_node.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"

namespace vitreo {
namespace {

TEST(PlannerStateQueue, LosesNoStateWhenItsThreadIsHeldUpForNearlyASecond) {
  auto lcm = open_lcm(kDefaultLcmUrl, "planner_state_queue_test");
  ASSERT_NE(lcm, nullptr) << "needs a multicast route: run inside scripts/netns-run";
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  RobotSimNode sim(lcm.get(), config, robot, AuthKey::from_bytes(std::vector<uint8_t>(32, 42)),
                   0.0);
  PlannerNode planner(lcm.get(), config, robot);
  // 900 states (0.9 s of robot time) while nothing is dispatched; a queue of 10 states, as the
  // planner had, keeps 10 of them.
  constexpr int kStates = 900;
  for (int i = 0; i < kStates; ++i) sim.tick();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  drain(*lcm);
  const InputHealth& health = planner.io().health();
  EXPECT_EQ(health.sequence_gaps(), 0);
  EXPECT_GE(health.accepted(), kStates - 1);  // the first state has no gap to count
}

}  // namespace
}  // namespace vitreo
