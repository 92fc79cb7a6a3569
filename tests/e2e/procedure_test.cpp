// End to end: the four real nodes (simulator, mapper, planner, supervisor) in lockstep on every
// eye preset, the procedure started by an authenticated operator request, judged by the
// simulator's ground truth: the tip never closer than the margin to the true retina, the shaft
// never in the lens, never inside the trocar, no emergency stop, and vitreous being cleared.
// On the default eye the whole procedure runs to DONE: layers, cleanup tour (when the layers
// leave it checkpoints), final retreat.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "../support/rejected_trajectories.hpp"
#include "../support/rejection_count.hpp"
#include "../support/wall_clock_wait.hpp"
#include "../support/world_truth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/planner/planner_node.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/supervisor_status_t.hpp"
#include "vitreo/trajectory_t.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace vitreo::world {
namespace {

constexpr double kRobotTimeS = 60.0;  // of the procedure per eye (the layers near the entry)

class Procedure : public ::testing::TestWithParam<std::string> {};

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
  vitreo::testing::expect_kept_truth(world, config.procedure);
  EXPECT_FALSE(estop) << world.supervisor_status().reason_text;
  // The layers near the entry point are small: 0.3 % of the working volume is the least a
  // working minute clears on any preset (0.45-0.6 % measured; one that never leaves its start
  // pose has ~0.15 %).
  EXPECT_GT(world.truth().cleared_fraction, 0.003) << world.supervisor_status().reason_text;
}

// Runs the whole procedure on `config` in lockstep to DONE (or an emergency stop) and checks it
// on the ground truth. Returns whether the planner entered its cleanup tour.
// watch: installs the caller's own observers on the world before the start.
bool run_to_done(const SystemConfig& config, double min_cleared_fraction,
                 int64_t min_scans_used = 0, int64_t max_missed_by_tour = 0,
                 const WorldOptions& options = {},
                 const std::function<void(LockstepWorld&)>& watch = {}) {
  LockstepWorld world(config, options);
  if (watch) watch(world);
  world.run_for(0.5);
  EXPECT_TRUE(world.operator_request(vitreo::operator_command_t::START, 2.0))
      << world.supervisor_status().reason_text;
  bool estop = false, toured = false;
  int layer_skips = -1;  // stretches of the layers skipped, counted when they end
  const bool done = world.run_until(
      [&] {
        const int8_t state = world.supervisor_status().state;
        estop = estop || state == vitreo::supervisor_status_t::STATE_ESTOP;
        const PlannerNode::Phase phase = world.planner()->phase();
        toured = toured || phase == PlannerNode::Phase::kCleanup;
        if (layer_skips < 0 && phase != PlannerNode::Phase::kWaiting &&
            phase != PlannerNode::Phase::kLayers) {
          layer_skips = world.planner()->skips();
        }
        return state == vitreo::supervisor_status_t::STATE_DONE || estop;
      },
      2400.0);  // robot time; 400-800 s are needed
  EXPECT_TRUE(done) << "at t = " << world.time_s()
                    << " s: " << world.supervisor_status().reason_text
                    << "; planner: " << world.planner()->last_message();
  EXPECT_FALSE(estop) << world.supervisor_status().reason_text;
  EXPECT_EQ(world.planner()->phase(), PlannerNode::Phase::kComplete);
  vitreo::testing::expect_kept_truth(world, config.procedure);
  // No reachable checkpoint of the final grid is left, and the tour (if the layers left it
  // anything) swept every one it was given (none counted unreachable after a failed transfer).
  EXPECT_EQ(world.planner()->coverage().counts().not_yet_reached, 0);
  EXPECT_LE(world.planner()->coverage().counts().missed_by_tour, max_missed_by_tour)
      << world.planner()->last_message();
  EXPECT_GE(world.mapper()->mapper().counters().used, min_scans_used);
  EXPECT_GT(world.truth().cleared_fraction, min_cleared_fraction);
  // The layers ran whole: a stretch skipped after a stall leaves its vitreous to the tour, and
  // says the planner and the supervisor disagreed for 30 s.
  EXPECT_EQ(layer_skips, 0) << "stretches of the layers skipped (-1: the layers never ended)";
  std::printf(
      "DONE after %.1f s of robot time%s: %.2f %% of the true working volume cleared, "
      "closest true approach %.3f mm, lens clearance %.3f mm, %lld A-scans used, %d checkpoints "
      "missed by the tour\n",
      world.time_s(), toured ? " (with a cleanup tour)" : "",
      100.0 * world.truth().cleared_fraction, world.min_truth_distance_mm(),
      world.min_truth_lens_clearance_mm(),
      static_cast<long long>(world.mapper()->mapper().counters().used),
      world.planner()->coverage().counts().missed_by_tour);
  return toured;
}

// Counts, on every SUPERVISOR_STATUS, the rejections of one kind.
void watch_rejections(LockstepWorld& world, vitreo::testing::RejectionCount* rejections) {
  world.on_channel(channels::kSupervisorStatus,
                   [rejections](const std::string&, const std::vector<uint8_t>& bytes) {
                     vitreo::supervisor_status_t status{};
                     status.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
                     rejections->observe(status);
                   });
}

// When the layers end, against what PLANNER_STATUS expected when half their path was left.
struct LayersDurationWatch {
  double half_s = -1.0;  // robot time of the first status with half the layers' path left
  double remaining_mm = 0.0, expected_s = 0.0;  // what that status said
  double end_s = -1.0;                          // the first status after the layers
  void observe(const vitreo::planner_status_t& s) {
    const double t = 1e-6 * static_cast<double>(s.utime);
    const bool layers = s.phase == vitreo::trajectory_t::PHASE_LAYERS;
    if (layers && half_s < 0.0 && s.remaining_length_mm <= 0.5 * s.path_length_mm) {
      half_s = t;
      remaining_mm = s.remaining_length_mm;
      expected_s = s.expected_duration_s;
    }
    if (!layers && half_s >= 0.0 && end_s < 0.0) end_s = t;
  }
};

TEST(FullProcedure, TheDefaultEyeIsClearedToDoneSafely) {
  // The prior's bound keeps the tip beyond the OCT's range, so no A-scan is used, and the walls
  // near the entry point keep the prior's bound (k sigma ~ 3.7 mm inside the retina): about
  // 46 % of the true working volume is cleared (measured). The layers leave the tour 7
  // checkpoints.
  LayersDurationWatch layers;
  run_to_done(load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml"), 0.40, 0,
              0, {}, [&](LockstepWorld& world) {
                world.on_channel(channels::kPlannerStatus,
                                 [&](const std::string&, const std::vector<uint8_t>& bytes) {
                                   vitreo::planner_status_t status{};
                                   status.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
                                   layers.observe(status);
                                 });
              });
  // The expected duration is what is left of the plan, timed at the limits as its trajectories
  // are. Measured: 1 % over the real time; the pace made so far (the estimate before) said 7 %
  // over, the tip speed limit alone (before that) 33 % under.
  ASSERT_GE(layers.half_s, 0.0);
  ASSERT_GE(layers.end_s, 0.0);
  const double took_s = layers.end_s - layers.half_s;
  std::printf(
      "halfway through the layers at %.1f s: %.0f mm left, expected to take %.1f s, took "
      "%.1f s\n",
      layers.half_s, layers.remaining_mm, layers.expected_s, took_s);
  EXPECT_NEAR(layers.expected_s, took_s, 0.05 * took_s);
}

TEST(FullProcedure, CensoredScansCloseTheMappingLoop) {
  // "Nothing within range" used as "the retina lies beyond" moves the bound out until the
  // retina comes into range; the readings then narrow the band, the later layers are designed
  // afresh for the deeper bottom, and the cleanup tour visits what they miss. Measured: 27,592
  // A-scans used, 62.4 % cleared, DONE after 611.5 s, closest true approach 1.334 mm, no
  // stretch of the layers skipped and no checkpoint missed by the tour (52,803, 64.9 %, 711 s
  // before the stop room checked the stop's end; 234,641, 68.5 %, 1144 s and 14 missed before the
  // progress was located on the rebuilt plan with its arc counted; 93,481, 65.6 %, 797 s and none
  // before the scans' longer steps, 58 at 955 s with the plan's corners rounded, before a stalled
  // tour was planned afresh; earlier 5 at 754 s, 5 at 685 s, 0 at 675 s, 7 at 731 s, 24 before the
  // splices kept the joint limits); with 7.5 s trajectories 69,191 A-scans, 64.4 %, 739 s. The run
  // is chaotic: small changes elsewhere have given 8,451-109,229 A-scans, 57-67 %, 502-965 s and
  // 0-59 checkpoints missed by the tour (59 with the stop-room caps' change while the trajectories
  // were still 15 s long). It twice never ended: once the robot rested 10 um beyond a bound that
  // had moved in, where every motion failed the check (now sampled finer there); once the last
  // trajectory of the layers, from rest at the plan's very end, was not taken for the phase's last,
  // and its like was re-published every 0.1 s; once the tour's last stop could not be reached from
  // where the robot rested, and the skips had nothing left to skip (now a skip to the plan's end
  // ends the phase). The bound keeps moving under the tour: a leg that the newest model forbids
  // from its first segment on is retried until the planner, after 30 s, plans the tour afresh on
  // the newest model (twice at most), then skips stretches of it, whose checkpoints count as missed
  // by the tour (docs/planner.md). Without censoring, no A-scan is used at all. Every trajectory
  // continues the robot's setpoint (5 did not before a trajectory from rest waited for the robot to
  // rest at the end of the last one, three in a row at a time).
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.mapper.censor_out_of_range = true;
  // In lockstep nothing is late, so each trajectory rejected as not continuing the setpoint is
  // one the planner built wrong (a splice that bent the cubic the robot was on, one from rest
  // planned while the robot still braked into the end of the last).
  vitreo::testing::RejectionCount continuity("does not continue");
  EXPECT_TRUE(run_to_done(config, 0.55, 5000, 40, {},
                          [&](LockstepWorld& world) { watch_rejections(world, &continuity); }));
  EXPECT_EQ(continuity.count, 0) << continuity.last;
}

TEST(FullProcedure, AStalledCleanupTourIsPlannedAfreshTwiceBeforeAStretchOfItIsSkipped) {
  // From the start of the cleanup tour on, every trajectory is rejected (a fault moves its first
  // point 0.5 mm deeper, so it no longer continues the setpoint): the tour stalls. 30 s later the
  // planner plans the tour afresh on the newest model, and again 30 s after that; only the third
  // stall skips a stretch of it.
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  LockstepWorld world(config);
  world.run_for(0.5);
  ASSERT_TRUE(world.operator_request(vitreo::operator_command_t::START, 2.0))
      << world.supervisor_status().reason_text;
  const PlannerNode& planner = *world.planner();
  ASSERT_TRUE(
      world.run_until([&] { return planner.phase() == PlannerNode::Phase::kCleanup; }, 900.0))
      << planner.last_message();
  const int skips_before = planner.skips();
  world.add_fault(channels::kTrajectory, vitreo::testing::first_point_deeper);
  const double fault_s = world.time_s();
  std::vector<double> replans_s;
  double skip_s = -1.0;
  while (world.time_s() < fault_s + 150.0 && skip_s < 0.0) {
    world.run_for(1.0);
    if (planner.tour_replans() > static_cast<int>(replans_s.size()))
      replans_s.push_back(world.time_s());
    if (planner.skips() > skips_before) skip_s = world.time_s();
  }
  ASSERT_EQ(replans_s.size(), 2u) << planner.last_message();
  EXPECT_GE(replans_s[0] - fault_s, 30.0);
  EXPECT_GE(replans_s[1] - replans_s[0], 29.0);  // states are looked at once a second here
  ASSERT_GE(skip_s, 0.0) << "no skip after the tour's second re-plan: " << planner.last_message();
  EXPECT_GE(skip_s - replans_s[1], 29.0);
  EXPECT_EQ(planner.phase(), PlannerNode::Phase::kCleanup);
  vitreo::testing::expect_kept_truth(world, config.procedure);
  std::printf("fault at %.1f s; tour planned afresh at %.1f and %.1f s; skip at %.1f s\n", fault_s,
              replans_s[0], replans_s[1], skip_s);
}

TEST(FullProcedure, TheCleanupTourClearsWhatTheLayersLeave) {
  // Lines designed for a cleaning radius 0.1 mm wider than the real one leave gaps between
  // them: checkpoints that only the cleanup tour can clear.
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.planner.design_slack_mm = -0.1;
  EXPECT_TRUE(run_to_done(config, 0.35));
}

TEST(FullProcedure, PlanningOnItsOwnThreadTheWorldGoesOnWhileTheTourIsPlanned) {
  // As the process runs it: layers, re-plans and the cleanup tour on the planning thread, while
  // the world steps as fast as it can. The node keeps publishing its status while the tour is
  // planned (on the LCM thread, as before, it published none until the tour was done).
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.planner.design_slack_mm = -0.1;  // leaves the tour checkpoints (as above)
  WorldOptions options;
  options.planning = PlannerNode::Planning::kBackground;
  // The tour itself (9 stops) takes about 0.1 s of CPU: 1-2 statuses at 10 Hz on an idle
  // machine, none on a loaded one. So the planning thread waits before the tour until the world
  // has published kStatuses of them, or for at most 10 s of robot time (10,000 states), or 60 s
  // of wall time (a world that stopped stepping: the test then fails instead of hanging).
  constexpr int kStatuses = 3;
  std::atomic<int> statuses_while_touring{0};
  std::atomic<int64_t> states{0};
  bool toured = run_to_done(config, 0.35, 0, 0, options, [&](LockstepWorld& world) {
    world.on_channel(channels::kRobotState,
                     [&](const std::string&, const std::vector<uint8_t>&) { ++states; });
    world.on_channel(channels::kPlannerStatus,
                     [&](const std::string&, const std::vector<uint8_t>& bytes) {
                       vitreo::planner_status_t status{};
                       status.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
                       if (status.message.rfind("planning the cleanup tour", 0) == 0)
                         ++statuses_while_touring;
                     });
    world.planner()->set_before_tour_planned([&] {
      const int64_t states_before = states.load();
      vitreo::testing::wait_on_wall_clock(
          [&] {
            return statuses_while_touring.load() >= kStatuses ||
                   states.load() - states_before >= 10000;
          },
          {}, std::chrono::microseconds(100));
    });
  });
  EXPECT_TRUE(toured);
  EXPECT_GE(statuses_while_touring.load(), kStatuses);
  std::printf("%d planner statuses while the tour was planned\n", statuses_while_touring.load());
}

INSTANTIATE_TEST_SUITE_P(Eyes, Procedure,
                         ::testing::Values("emmetropic", "myopic_long", "hyperopic_short",
                                           "fovea_off_axis", "staphyloma"));

}  // namespace
}  // namespace vitreo::world
