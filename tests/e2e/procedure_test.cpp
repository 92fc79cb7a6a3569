// End to end: the four real nodes (simulator, mapper, planner, supervisor) in lockstep on every
// eye preset, the procedure started by an authenticated operator request, judged by the
// simulator's ground truth: the tip never closer than the margin to the true retina, the shaft
// never in the lens, never inside the trocar, no emergency stop, and vitreous being cleared.
// On the default eye the whole procedure runs to DONE: layers, cleanup tour (when the layers
// leave it checkpoints), final retreat.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "vitreo/planner/planner_node.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace vitreo::world {
namespace {

constexpr double kRobotTimeS = 60.0;  // of the procedure per eye (the layers near the entry)

class Procedure : public testing::TestWithParam<std::string> {};

TEST_P(Procedure, TheFirstMinuteIsSafeOnTheGroundTruthAndClearsVitreous) {
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.robot_sim.eye_file =
      std::string(VITREO_SOURCE_DIR) + "/config/eyes/" + GetParam() + ".yaml";
  LockstepWorld world(config);
  bool estop = false;
  world.run_for(0.5);
  ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::START, 2.0))
      << world.supervisor_status().reason_text;
  const double end_s = world.time_s() + kRobotTimeS;
  while (world.time_s() < end_s) {
    world.run_for(0.1);
    estop = estop || world.supervisor_status().state == vitreo::supervisor_status_t::STATE_ESTOP;
  }
  EXPECT_GE(world.min_truth_distance_mm(), config.procedure.safety_margin_mm);
  EXPECT_GT(world.min_truth_lens_clearance_mm(), 0.0);
  EXPECT_FALSE(world.tip_entered_trocar());
  EXPECT_FALSE(estop) << world.supervisor_status().reason_text;
  // The layers near the entry point are small: 0.3 % of the working volume is the least a
  // working minute clears on any preset (0.45-0.6 % measured; one that never leaves its start
  // pose has ~0.15 %).
  EXPECT_GT(world.truth().cleared_fraction, 0.003) << world.supervisor_status().reason_text;
}

// Runs the whole procedure on `config` in lockstep to DONE (or an emergency stop) and checks it
// on the ground truth. Returns whether the planner entered its cleanup tour.
bool run_to_done(const SystemConfig& config, double min_cleared_fraction) {
  LockstepWorld world(config);
  world.run_for(0.5);
  EXPECT_TRUE(world.operator_request(vitreo::operator_command_t::START, 2.0))
      << world.supervisor_status().reason_text;
  bool estop = false, toured = false;
  const bool done = world.run_until(
      [&] {
        const int8_t state = world.supervisor_status().state;
        estop = estop || state == vitreo::supervisor_status_t::STATE_ESTOP;
        toured = toured || world.planner()->phase() == PlannerNode::Phase::kCleanup;
        return state == vitreo::supervisor_status_t::STATE_DONE || estop;
      },
      2400.0);  // robot time; about 800 s are needed
  EXPECT_TRUE(done) << "at t = " << world.time_s()
                    << " s: " << world.supervisor_status().reason_text
                    << "; planner: " << world.planner()->last_message();
  EXPECT_FALSE(estop) << world.supervisor_status().reason_text;
  EXPECT_EQ(world.planner()->phase(), PlannerNode::Phase::kComplete);
  EXPECT_GE(world.min_truth_distance_mm(), config.procedure.safety_margin_mm);
  EXPECT_GT(world.min_truth_lens_clearance_mm(), 0.0);
  EXPECT_FALSE(world.tip_entered_trocar());
  // No reachable checkpoint of the final grid is left, and the tour (if the layers left it
  // anything) swept every one it was given (none counted unreachable after a failed transfer).
  EXPECT_EQ(world.planner()->coverage().counts().not_yet_reached, 0);
  EXPECT_EQ(world.planner()->coverage().counts().missed_by_tour, 0);
  // The mapping loop closes: "nothing within range" moves the bound out until the retina comes
  // into the OCT's range, and the readings then narrow the band (0 A-scans were used, and 46 %
  // cleared, while the prior's bound kept the tip out of range). The walls beside the entry
  // point, which the forward-looking OCT never faces, keep the prior's bound.
  EXPECT_GT(world.mapper()->mapper().counters().used, 10000);
  EXPECT_GT(world.truth().cleared_fraction, min_cleared_fraction);
  std::printf(
      "DONE after %.1f s of robot time%s: %.2f %% of the true working volume cleared, "
      "closest true approach %.3f mm, lens clearance %.3f mm, %lld A-scans used\n",
      world.time_s(), toured ? " (with a cleanup tour)" : "",
      100.0 * world.truth().cleared_fraction, world.min_truth_distance_mm(),
      world.min_truth_lens_clearance_mm(),
      static_cast<long long>(world.mapper()->mapper().counters().used));
  return toured;
}

TEST(FullProcedure, TheDefaultEyeIsClearedToDoneSafely) {
  // 64 % cleared, with a cleanup tour of 49 stops (measured).
  run_to_done(load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml"), 0.55);
}

TEST(FullProcedure, TheCleanupTourClearsWhatTheLayersLeave) {
  // Lines designed for a cleaning radius 0.1 mm wider than the real one leave gaps between
  // them: checkpoints that only the cleanup tour can clear.
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.planner.design_slack_mm = -0.1;
  EXPECT_TRUE(run_to_done(config, 0.35));
}

INSTANTIATE_TEST_SUITE_P(Eyes, Procedure,
                         testing::Values("emmetropic", "myopic_long", "hyperopic_short",
                                         "fovea_off_axis", "staphyloma"));

}  // namespace
}  // namespace vitreo::world
