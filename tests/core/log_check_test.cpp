#include "vitreo/core/log_check.hpp"

#include <gtest/gtest.h>
#include <lcm/lcm-cpp.hpp>

#include <cstdio>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "log_test_support.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/oct_scan_t.hpp"
#include "vitreo/sim_truth_t.hpp"

namespace vitreo {
namespace {

using testing::write_event;

// A log of SIM_TRUTH alone: one message (seq 0, 1, ...) at each of `utimes`; returns its path.
std::string truth_log(const std::string& name, const std::vector<int64_t>& utimes) {
  const std::string path = ::testing::TempDir() + name + ".lcmlog";
  lcm::LogFile log(path, "w");
  EXPECT_TRUE(log.good()) << path;
  vitreo::sim_truth_t truth{};
  for (size_t i = 0; i < utimes.size(); ++i) {
    truth.seq = static_cast<int64_t>(i);
    write_event(&log, channels::kSimTruth, utimes[i], truth);
  }
  return path;
}

const ChannelLogStats& stats_of(const std::vector<ChannelLogStats>& all, const char* channel) {
  for (const auto& s : all) {
    if (s.channel == channel) return s;
  }
  throw std::runtime_error(std::string("no stats for ") + channel);
}

// Scans 0..9, of which the simulator reports 3 and 4 lost in a dropout and 7 vanishes without
// a report (a transport loss): only 7 is a gap.
TEST(LogCheck, SensorDropoutsReportedBySimTruthAreNotTransportGaps) {
  const std::string path = ::testing::TempDir() + "log_check_dropouts.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    for (int64_t seq = 0; seq < 10; ++seq) {
      const int64_t utime = 1000000 + seq * 1429;
      const bool lost = seq == 3 || seq == 4;
      if (!lost && seq != 7) {
        vitreo::oct_scan_t scan{};
        scan.utime = utime;
        scan.seq = seq;
        scan.range_mm = 3.7;
        write_event(&log, channels::kOctScan, utime, scan);
      }
      vitreo::sim_truth_t truth{};
      truth.utime = utime;
      truth.seq = seq;
      truth.scan_seq = seq;
      truth.scan_delivered = !lost;  // 7 was delivered by the sensor and lost on the bus
      write_event(&log, channels::kSimTruth, utime, truth);
    }
  }
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const auto stats = analyse_log(path, config, LogCheckOptions{});
  const ChannelLogStats& oct = stats_of(stats, channels::kOctScan);
  EXPECT_EQ(oct.messages, 7);
  EXPECT_EQ(oct.sensor_dropouts, 2);
  EXPECT_EQ(oct.sequence_gaps, 1);
  EXPECT_EQ(stats_of(stats, channels::kSimTruth).sequence_gaps, 0);
  std::remove(path.c_str());
}

// Seqs 2^63 apart (a damaged or forged field) overflowed the gap's signed difference: the
// negative gap counted as short, and listing its seqs ran on until memory ran out. Now the gap
// is counted, saturating, and not listed.
TEST(LogCheck, SeqsFurtherApartThanAnInt64HoldsAreAGapNotARunaway) {
  const std::string path = ::testing::TempDir() + "log_check_seq_overflow.lcmlog";
  {
    lcm::LogFile log(path, "w");
    ASSERT_TRUE(log.good());
    const int64_t seqs[] = {-(int64_t{1} << 62) - 1, (int64_t{1} << 62) + 1,
                            std::numeric_limits<int64_t>::max()};
    int64_t utime = 1000000;
    for (const int64_t seq : seqs) {
      vitreo::sim_truth_t truth{};
      truth.utime = utime;
      truth.seq = seq;
      write_event(&log, channels::kSimTruth, utime, truth);
      utime += 1000;
    }
  }
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const auto stats = analyse_log(path, config, LogCheckOptions{});
  std::remove(path.c_str());
  const ChannelLogStats& truth = stats_of(stats, channels::kSimTruth);
  EXPECT_EQ(truth.messages, 3);
  EXPECT_EQ(truth.sequence_gaps, std::numeric_limits<int64_t>::max());  // saturated
  EXPECT_EQ(truth.out_of_order, 0);
}

// A 4 Hz channel in a 5.1 s log: the window without the skipped ends (3.6 s) holds 14 or 15
// of its messages by phase, 3.9 or 4.2 Hz counted; its intervals give the rate itself.
TEST(LogCheck, ASlowChannelsRateIsItsIntervalsNotACountInTheWindow) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  for (int64_t phase_us : {0, 80'000, 170'000, 240'000}) {
    const std::string path = ::testing::TempDir() + "log_check_slow.lcmlog";
    {
      lcm::LogFile log(path, "w");
      ASSERT_TRUE(log.good());
      vitreo::sim_truth_t truth{};  // marks the log's ends
      write_event(&log, channels::kSimTruth, 0, truth);
      for (int64_t k = 0; k < 20; ++k) {
        vitreo::sim_truth_t model_tick{};
        model_tick.seq = k;
        const int64_t utime = phase_us + k * 250'000;
        if (utime < 5'100'000) write_event(&log, "VITREO_LOG_CHECK_TEST", utime, model_tick);
      }
      truth.seq = 1;
      write_event(&log, channels::kSimTruth, 5'100'000, truth);
    }
    const auto stats = analyse_log(path, config, LogCheckOptions{});
    EXPECT_NEAR(stats_of(stats, "VITREO_LOG_CHECK_TEST").rate_hz, 4.0, 1e-6) << phase_us;
    std::remove(path.c_str());
  }
}

// A log no longer than its skipped ends reported every channel at "0 Hz", saying not why.
TEST(LogCheck, ALogShorterThanItsSkippedEndsSaysSoOnceRatherThanZeroHzEverywhere) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  // 1.2 s < 1.0 + 0.5 s skipped
  const std::string path = truth_log("log_check_short", {0, 1'200'000});
  const auto stats = analyse_log(path, config, LogCheckOptions{});
  const std::vector<std::string> problems = log_problems(stats, LogCheckOptions{});
  ASSERT_FALSE(problems.empty());
  EXPECT_EQ(problems.front(),
            "the log is no longer than the 1.5 s its start and end skips leave out: no span to "
            "measure rates over");
  for (const std::string& p : problems) EXPECT_EQ(p.find(" Hz, expected"), std::string::npos) << p;
  std::remove(path.c_str());
}

// scripts/vitrectomy's logs leave RETINA_MODEL out (400 kB a model): checked with
// --not-recorded RETINA_MODEL, its absence is no problem; without, it is. A channel that is not
// a periodic one is refused, naming it.
TEST(LogCheck, AChannelTheRecordingLeftOutIsNotExpected) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  std::vector<int64_t> utimes;
  for (int64_t i = 0; i < 4000; ++i) utimes.push_back(i * 1000);  // 4 s at 1 kHz
  const std::string path = truth_log("log_check_left_out", utimes);
  auto problems_with = [&](const LogCheckOptions& options) {
    return log_problems(analyse_log(path, config, options), options);
  };
  auto names_the_model = [](const std::vector<std::string>& problems) {
    for (const std::string& p : problems) {
      if (p == "RETINA_MODEL: no messages") return true;
    }
    return false;
  };
  LogCheckOptions left_out;
  left_out.not_recorded = {channels::kRetinaModel};
  EXPECT_TRUE(names_the_model(problems_with(LogCheckOptions{})));
  const std::vector<std::string> problems = problems_with(left_out);
  EXPECT_FALSE(names_the_model(problems));
  EXPECT_EQ(problems.size(), 7u) << "the other seven periodic channels have no messages";
  for (const auto& s : analyse_log(path, config, left_out))
    EXPECT_NE(s.channel, channels::kRetinaModel) << "not in the table either";
  LogCheckOptions typo;
  typo.not_recorded = {"RETINA_MODELS"};
  EXPECT_EQ(typo.check().rfind("not_recorded: 'RETINA_MODELS' is not one of the periodic "
                               "channels (MAPPER_STATUS, ",
                               0),
            0u)
      << typo.check();
  EXPECT_THROW(analyse_log(path, config, typo), std::invalid_argument);
  std::remove(path.c_str());
}

// RETINA_MODEL goes out at 20 Hz while the model changes and at 4 Hz while it does not: any
// rate between the two is right, one outside them (by more than the tolerance) is reported.
TEST(LogCheck, AChannelSentFasterWithNewsIsCheckedAgainstItsRange) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  ASSERT_EQ(slowest_rates_hz(config).at(channels::kRetinaModel), 4.0);
  ASSERT_EQ(expected_rates_hz(config).at(channels::kRetinaModel), 20.0);
  auto problems_at = [&](const char* channel, double rate_hz, double floor_hz, double nominal_hz) {
    ChannelLogStats s;
    s.channel = channel;
    s.messages = 100;
    s.rate_hz = rate_hz;
    s.expected_rate_hz = nominal_hz;
    s.slowest_rate_hz = floor_hz;
    return log_problems({s}, LogCheckOptions{});
  };
  for (double rate : {3.7, 4.0, 11.0, 20.0, 21.9})
    EXPECT_TRUE(problems_at(channels::kRetinaModel, rate, 4.0, 20.0).empty()) << rate;
  const auto slow = problems_at(channels::kRetinaModel, 3.5, 4.0, 20.0);
  ASSERT_EQ(slow.size(), 1u);
  EXPECT_NE(slow[0].find("expected between 4 and 20 Hz"), std::string::npos) << slow[0];
  EXPECT_EQ(problems_at(channels::kRetinaModel, 22.5, 4.0, 20.0).size(), 1u);
  // A fixed-rate channel keeps its narrow band.
  EXPECT_EQ(problems_at(channels::kRobotState, 880.0, 1000.0, 1000.0).size(), 1u);
  EXPECT_TRUE(problems_at(channels::kRobotState, 950.0, 1000.0, 1000.0).empty());
}

// --speed 0, -1 or nan and --tolerance nan made every rate comparison false: "log check: ok"
// on any log. Such options are refused, naming the field.
TEST(LogCheck, OptionsThatWouldSwitchTheRateCheckOffAreRefused) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(LogCheckOptions{}.check(), "");
  const auto with = [](auto change) {
    LogCheckOptions options;
    change(&options);
    return options;
  };
  const std::vector<std::pair<LogCheckOptions, std::string>> bad = {
      {with([](LogCheckOptions* o) { o->speed_factor = 0.0; }), "speed_factor"},
      {with([](LogCheckOptions* o) { o->speed_factor = -1.0; }), "speed_factor"},
      {with([&](LogCheckOptions* o) { o->speed_factor = nan; }), "speed_factor"},
      {with([&](LogCheckOptions* o) { o->speed_factor = inf; }), "speed_factor"},
      {with([&](LogCheckOptions* o) { o->rate_tolerance = nan; }), "rate_tolerance"},
      {with([](LogCheckOptions* o) { o->rate_tolerance = 1.0; }), "rate_tolerance"},
      {with([](LogCheckOptions* o) { o->rate_tolerance = -0.1; }), "rate_tolerance"},
      {with([&](LogCheckOptions* o) { o->skip_start_s = nan; }), "skip_start_s"},
      {with([](LogCheckOptions* o) { o->skip_start_s = -1.0; }), "skip_start_s"},
  };
  ChannelLogStats slow;
  slow.channel = channels::kRobotState;
  slow.messages = 100;
  slow.rate_hz = 1.0;
  slow.expected_rate_hz = 1000.0;
  slow.slowest_rate_hz = 1000.0;
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  for (const auto& [options, field] : bad) {
    EXPECT_NE(options.check().find(field), std::string::npos) << field << ": " << options.check();
    EXPECT_THROW(log_problems({slow}, options), std::invalid_argument) << field;
    EXPECT_THROW(analyse_log("/nonexistent.lcmlog", config, options), std::invalid_argument)
        << field;
  }
  EXPECT_EQ(log_problems({slow}, LogCheckOptions{}).size(), 1u);
}

}  // namespace
}  // namespace vitreo
