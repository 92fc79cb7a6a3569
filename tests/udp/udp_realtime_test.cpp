// The simulator's fixed-rate loop on the provider the processes run on (UDP multicast, inside a
// private network namespace): its tick, which publishes ROBOT_STATE and OCT_SCAN, and the
// handling of a command (receive, decode, check of the HMAC tag, track) do not allocate on the
// loop's thread. The tests on the in-memory bus leave out what that bus's lcm_publish
// allocates (tests/support/heap_counter.hpp); this is the check that the real bus does not.
#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <vector>

#include "../support/heap_counter.hpp"
#include "vitreo/core/auth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"

namespace vitreo {
namespace {

TEST(UdpRealtime, TheSimulatorsLoopDoesNotAllocateOverUdp) {
  VITREO_REQUIRE_HEAP_COUNTER();
  auto lcm = open_lcm(kDefaultLcmUrl, "udp_realtime_test");
  ASSERT_NE(lcm, nullptr) << "needs a multicast route: run inside scripts/netns-run";
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  const std::vector<uint8_t> key(32, 42);
  RobotSimNode sim(lcm.get(), config, robot, AuthKey::from_bytes(key), 0.0);
  MessageSigner signer(AuthKey::from_bytes(key));
  vitreo::robot_command_t command{};
  int64_t counted = 0;
  // One loop cycle: a command to hold where the arm is goes out (not counted: the supervisor
  // sends it, in another process), the simulator takes it (waiting for it, up to 1 s) and ticks.
  auto cycle = [&](int64_t seq, bool count) {
    command = {};
    command.utime = sim.utime();
    command.seq = seq;
    command.mode = vitreo::robot_command_t::MODE_TRACK;
    for (int j = 0; j < kNumJoints; ++j) {
      command.joint_position[j] = sim.joint_position()[static_cast<size_t>(j)];
    }
    signer.sign(&command);
    lcm->publish(channels::kRobotCommand, &command);
    const int64_t accepted = sim.io().health().accepted();
    const int64_t before = testing::heap_allocations();
    for (int wait = 0; wait < 100 && sim.io().health().accepted() == accepted; ++wait) {
      lcm->handleTimeout(10);
    }
    sim.tick();
    if (count) counted += testing::heap_allocations() - before;
  };
  int64_t seq = 0;
  for (int i = 0; i < 500; ++i) cycle(++seq, false);  // every buffer reaches its size
  const int64_t accepted_before = sim.io().health().accepted();
  for (int i = 0; i < 2000; ++i) cycle(++seq, true);
  EXPECT_EQ(sim.io().health().accepted() - accepted_before, 2000)
      << sim.io().health().last_reject();
  EXPECT_EQ(sim.mode(), +vitreo::robot_state_t::MODE_TRACKING);
  EXPECT_EQ(counted, 0) << "allocations in 2000 cycles of the simulator's loop";
}

}  // namespace
}  // namespace vitreo
