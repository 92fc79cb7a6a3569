// The run's evaluation from its log: what the planner reports is taken from the right phase.
#include "vitreo/core/run_report.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "log_test_support.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo {
namespace {

// The planner's status names the current phase's path. The last status of a run is the final
// retreat's (a few mm), which the report once printed as the planned path.
TEST(RunReport, TakesThePathOfTheLayersAndOfTheTourAndKeepsTheSkipsAndFailures) {
  const std::string path = ::testing::TempDir() + "run_report_phases.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    struct Status {
      int8_t phase;
      double length_mm;
      int32_t skips;
      double skipped_mm;
      int32_t failed;
    };
    const Status statuses[] = {{vitreo::trajectory_t::PHASE_LAYERS, 2011.0, 0, 0.0, 0},
                               {vitreo::trajectory_t::PHASE_LAYERS, 1987.5, 1, 5.0, 4},
                               {vitreo::trajectory_t::PHASE_CLEANUP, 121.25, 3, 20.0, 9},
                               {vitreo::trajectory_t::PHASE_RETREAT, 5.189, 3, 20.0, 11}};
    int64_t utime = 1000000;
    for (const Status& s : statuses) {
      vitreo::planner_status_t status{};
      status.utime = utime;
      status.phase = s.phase;
      status.path_length_mm = s.length_mm;
      status.stretches_skipped = s.skips;
      status.skipped_length_mm = s.skipped_mm;
      status.trajectories_failed = s.failed;
      status.complete = s.phase == vitreo::trajectory_t::PHASE_RETREAT;
      testing::write_event(&log, channels::kPlannerStatus, utime, status);
      utime += 100000;
    }
  }
  const RunReport report = report_from_log(path);
  std::remove(path.c_str());
  EXPECT_EQ(report.undecodable, 0);
  EXPECT_DOUBLE_EQ(report.path_length_mm, 1987.5);
  EXPECT_DOUBLE_EQ(report.tour_length_mm, 121.25);
  EXPECT_EQ(report.stretches_skipped, 3);
  EXPECT_DOUBLE_EQ(report.skipped_length_mm, 20.0);
  EXPECT_EQ(report.planner_trajectories_failed, 11);  // the newest count, whatever the phase
  EXPECT_TRUE(report.planner_complete);
  const std::string text = format_report(report, 0.5);
  EXPECT_NE(text.find("layers 1987.500 mm, cleanup tour 121.250 mm, complete; 3 stretches "
                      "skipped (20.000 mm); 11 trajectories failed its own check"),
            std::string::npos)
      << text;
  EXPECT_NE(report_json(report).find("\"tour_length_mm\": 121.25"), std::string::npos);
}

// The operator's progress line (vitreo-ctl status, vitreo-world) in every phase.
TEST(RunReport, ThePlannersProgressNamesThePhaseWhatIsLeftAndHowLongItTakes) {
  vitreo::planner_status_t s{};
  EXPECT_EQ(planner_progress_text(s), "no path yet");
  s.phase = vitreo::trajectory_t::PHASE_LAYERS;
  s.layer_index = 7;
  s.layer_count = 13;
  s.layer_progress = 0.454;
  s.remaining_length_mm = 657.3;
  s.expected_duration_s = 210.9;
  EXPECT_EQ(
      planner_progress_text(s),
      "layer 7 of 13 (45 % of it); 657 mm of the layers left, about 3 min 31 s of robot time");
  s.phase = vitreo::trajectory_t::PHASE_CLEANUP;
  s.remaining_length_mm = 20.6;
  s.expected_duration_s = 59.4;
  EXPECT_EQ(planner_progress_text(s),
            "cleanup tour; 21 mm of the tour left, about 59 s of robot time");
  s.phase = vitreo::trajectory_t::PHASE_RETREAT;
  s.remaining_length_mm = 5.0;
  s.expected_duration_s = 60.0;
  EXPECT_EQ(planner_progress_text(s),
            "final retreat; 5 mm of the retreat left, about 1 min 0 s of robot time");
  s.expected_duration_s = std::nan("");
  EXPECT_EQ(planner_progress_text(s), "final retreat; 5 mm of the retreat left, time unknown");
  s.complete = true;
  EXPECT_EQ(planner_progress_text(s), "complete");
}

}  // namespace
}  // namespace vitreo
