// The run's evaluation from its log: what the planner reports is taken from the right phase.
#include "vitreo/core/run_report.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "log_test_support.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/robot_status_t.hpp"
#include "vitreo/sim_truth_t.hpp"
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

// A run that entered the true lens, or went back into the trocar, was reported a success (exit 0)
// as long as the retina's margin was kept: the verdict is all three rules, from the log too.
TEST(RunReport, TheTruthsVerdictNamesEveryRuleBroken) {
  EXPECT_EQ(truth_violations(1.3, 1.7, false, 0.5), "");
  EXPECT_EQ(truth_violations(0.499, 1.7, false, 0.5),
            "the tip sphere came 0.499 mm from the true retina, within the margin of 0.500 mm");
  EXPECT_EQ(truth_violations(1.3, -2.116, false, 0.5),
            "the instrument entered the true lens (clearance -2.116 mm)");
  EXPECT_EQ(truth_violations(1.3, 0.0, true, 0.5),
            "the instrument entered the true lens (clearance 0.000 mm); the tip went back into "
            "the trocar");
  EXPECT_NE(truth_violations(std::nan(""), 1.7, false, 0.5), "");

  const std::string path = ::testing::TempDir() + "run_report_truth.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    for (int k = 0; k < 3; ++k) {
      vitreo::sim_truth_t truth{};
      truth.utime = 1000000 + 1000 * k;
      truth.seq = k;
      truth.min_tip_retina_distance_mm = 1.2;
      truth.min_shaft_lens_clearance_mm = k == 2 ? -0.3 : 1.0;
      truth.tip_in_trocar = k == 1;  // only for a moment
      testing::write_event(&log, channels::kSimTruth, truth.utime, truth);
    }
  }
  const RunReport report = report_from_log(path);
  std::remove(path.c_str());
  ASSERT_TRUE(report.have_truth);
  EXPECT_TRUE(report.tip_entered_trocar);
  EXPECT_DOUBLE_EQ(report.min_shaft_lens_clearance_mm, -0.3);
  const std::string text = format_report(report, 0.5);
  EXPECT_NE(text.find("closest to lens       -0.300 mm (true, shaft: VIOLATED)"), std::string::npos)
      << text;
  EXPECT_NE(text.find("the tip went back into it: VIOLATED"), std::string::npos) << text;
  EXPECT_NE(report_json(report).find("\"tip_entered_trocar\": true"), std::string::npos);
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

// A log of n SIM_TRUTH events at path; returns the file's size.
int64_t write_truth_log(const std::string& path, int n) {
  {
    lcm::LogFile log(path, "w");
    EXPECT_TRUE(log.good());
    for (int k = 0; k < n; ++k) {
      vitreo::sim_truth_t truth{};
      truth.utime = 1000000 + 1000 * k;
      truth.seq = k;
      truth.min_tip_retina_distance_mm = 2.0 - 0.1 * k;
      testing::write_event(&log, channels::kSimTruth, truth.utime, truth);
    }
  }
  return static_cast<int64_t>(std::filesystem::file_size(path));
}

void expect_throw_naming(const std::string& path, const std::string& what) {
  try {
    report_from_log(path);
    ADD_FAILURE() << path << ": no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": " + what), std::string::npos) << e.what();
  }
}

// The simulator's real-time loop as its newest ROBOT_STATUS gives it: the deadlines it missed,
// the periods run after them and the A-scans not taken in them (the whole runs' stall counts).
TEST(RunReport, TheSimulatorsLoopIsTakenFromItsNewestStatus) {
  const std::string path = ::testing::TempDir() + "run_report_robot_status.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    for (int k = 1; k <= 2; ++k) {
      vitreo::robot_status_t status{};
      status.utime = 100000 * k;
      status.seq = k;
      status.health.loop_cycles = 364904 * k;
      status.health.deadline_misses = 6 * k;
      status.health.loop_jitter_p99_us = 40.0 * k;
      status.missed_periods_run = 7 * k;
      status.oct_not_taken = 5 * k;
      status.watchdog_holds = k - 1;
      testing::write_event(&log, channels::kRobotStatus, status.utime, status);
    }
  }
  const RunReport report = report_from_log(path);
  std::remove(path.c_str());
  ASSERT_TRUE(report.have_robot_status);
  EXPECT_EQ(report.robot_loop_cycles, 729808);
  EXPECT_EQ(report.robot_deadline_misses, 12);
  EXPECT_EQ(report.robot_missed_periods_run, 14);
  EXPECT_EQ(report.robot_oct_not_taken, 10);
  EXPECT_EQ(report.robot_watchdog_holds, 1);
  const std::string text = format_report(report, 0.5);
  EXPECT_NE(text.find("simulator loop        12 of 729808 deadlines missed (p99 lateness 80 us), "
                      "14 periods run after them, 10 A-scans not taken in them; robot watchdog "
                      "holds 1\n"),
            std::string::npos)
      << text;
  const std::string json = report_json(report);
  EXPECT_NE(json.find("\"have_robot_status\": true, \"robot_loop_cycles\": 729808, "
                      "\"robot_deadline_misses\": 12, \"robot_jitter_p99_us\": 80, "
                      "\"robot_missed_periods_run\": 14, \"robot_oct_not_taken\": 10, "
                      "\"robot_watchdog_holds\": 1"),
            std::string::npos)
      << json;
  // No ROBOT_STATUS, no line.
  const std::string truth_only = ::testing::TempDir() + "run_report_no_robot_status.lcmlog";
  write_truth_log(truth_only, 3);
  const RunReport without = report_from_log(truth_only);
  std::remove(truth_only.c_str());
  EXPECT_FALSE(without.have_robot_status);
  EXPECT_EQ(format_report(without, 0.5).find("simulator loop"), std::string::npos);
  EXPECT_NE(report_json(without).find("\"have_robot_status\": false"), std::string::npos);
}

// `printf garbage > bad.lcmlog` and an empty file were reported as runs (exit 0).
TEST(RunReport, AFileWithNoEventIsAnErrorNamingIt) {
  const std::string garbage = ::testing::TempDir() + "run_report_garbage.lcmlog";
  std::ofstream(garbage) << "garbage";
  expect_throw_naming(garbage, "not an LCM log (no event in its 7 bytes)");
  const std::string empty = ::testing::TempDir() + "run_report_empty.lcmlog";
  std::ofstream(empty).flush();
  expect_throw_naming(empty, "empty file");
  std::remove(garbage.c_str());
  std::remove(empty.c_str());
}

TEST(RunReport, AnIntactLogHasNoDamage) {
  const std::string path = ::testing::TempDir() + "run_report_intact.lcmlog";
  write_truth_log(path, 5);
  const RunReport report = report_from_log(path);
  std::remove(path.c_str());
  EXPECT_EQ(report.log_events, 5);
  EXPECT_EQ(report.log_damage, "");
  EXPECT_EQ(log_problems(report, path), "");
  EXPECT_TRUE(report.have_truth);
  EXPECT_NEAR(report.min_tip_retina_distance_mm, 1.6, 1e-12);
}

// LCM's reader stops, as at the end of the file, at an event it cannot read whole: the report
// covered the events before it and said nothing.
TEST(RunReport, ATruncatedOrGarbledTailIsReported) {
  const std::string path = ::testing::TempDir() + "run_report_truncated.lcmlog";
  const int64_t size = write_truth_log(path, 5);
  std::filesystem::resize_file(path, static_cast<uintmax_t>(size - 10));
  const RunReport truncated = report_from_log(path);
  EXPECT_EQ(truncated.log_events, 4);
  EXPECT_NE(truncated.log_damage.find(path + ": the last "), std::string::npos)
      << truncated.log_damage;
  EXPECT_NE(truncated.log_damage.find("truncated or garbled"), std::string::npos);
  EXPECT_NE(format_report(truncated, 0.5).find("DAMAGED"), std::string::npos);
  EXPECT_NE(report_json(truncated).find("\"log_damaged\": true"), std::string::npos);

  // A garbled event (its channel length broken) in the middle: skipped, and the two events
  // after it are read (LCM's own reader stopped there).
  write_truth_log(path, 5);
  const int64_t event_bytes = size / 5;
  {
    std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(2 * event_bytes + 20);  // the third event's channel length
    file.write("\x7f\xff\xff\xff", 4);
  }
  const RunReport garbled = report_from_log(path);
  EXPECT_EQ(garbled.log_events, 4);
  EXPECT_NE(garbled.log_damage.find(std::to_string(event_bytes) + " bytes at offset " +
                                    std::to_string(2 * event_bytes) +
                                    " are not an event (skipped; the event at offset "),
            std::string::npos)
      << garbled.log_damage;

  // Bytes between two events: skipped to the next sync word, and reported (LCM's own reader
  // gave up at the event before them).
  write_truth_log(path, 2);
  {
    std::ofstream out(path, std::ios::app | std::ios::binary);
    out << "junk";
  }
  {
    lcm::LogFile log(path, "a");
    vitreo::sim_truth_t truth{};
    testing::write_event(&log, channels::kSimTruth, 2000000, truth);
  }
  const RunReport between = report_from_log(path);
  EXPECT_EQ(between.log_events, 3);
  EXPECT_EQ(between.log_damage, path + ": 4 bytes at offset " + std::to_string(2 * event_bytes) +
                                    " are not an event (skipped)");

  // Bytes before the first event: skipped to its sync word, reported.
  std::ofstream(path, std::ios::trunc | std::ios::binary) << "junk";
  {
    lcm::LogFile log(path, "a");
    vitreo::sim_truth_t truth{};
    testing::write_event(&log, channels::kSimTruth, 2000000, truth);
    testing::write_event(&log, channels::kSimTruth, 2001000, truth);
  }
  const RunReport skipped = report_from_log(path);
  EXPECT_EQ(skipped.log_events, 2);
  EXPECT_EQ(skipped.log_damage, path + ": 4 bytes at offset 0 are not an event (skipped)");
  EXPECT_EQ(log_problems(skipped, path), skipped.log_damage);
  std::remove(path.c_str());
}

// Whole events whose message fails the checked decoder (here a SIM_TRUTH cut short, and one of
// another type): the framing is intact, but what they said is missing from the figures.
// vitreo-report exited 0 on such a log, which vitreo-log-check fails.
TEST(RunReport, MessagesThatFailTheDecoderAreAProblemOfTheLog) {
  const std::string path = ::testing::TempDir() + "run_report_undecodable.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    vitreo::sim_truth_t truth{};
    testing::write_event(&log, channels::kSimTruth, 1000000, truth);
    std::vector<uint8_t> bytes(static_cast<size_t>(truth.getEncodedSize()));
    truth.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
    lcm::LogEvent cut{};
    cut.timestamp = 1001000;
    cut.channel = channels::kSimTruth;
    cut.datalen = static_cast<int32_t>(bytes.size() / 2);
    cut.data = bytes.data();
    ASSERT_EQ(log.writeEvent(&cut), 0);
    vitreo::planner_status_t wrong_type{};
    testing::write_event(&log, channels::kSimTruth, 1002000, wrong_type);
  }
  const RunReport report = report_from_log(path);
  std::remove(path.c_str());
  EXPECT_EQ(report.log_damage, "");
  EXPECT_EQ(report.undecodable, 2);
  EXPECT_EQ(log_problems(report, path),
            path +
                ": 2 messages fail the checked decoder (a wrong type on its channel, "
                "truncated, or not finite)");
}

}  // namespace
}  // namespace vitreo
