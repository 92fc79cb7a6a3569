// The log reader against damaged logs: every length is checked against the file before LCM's
// reader trusts it, and the damage is named with its offsets, for vitreo-report and
// vitreo-log-check alike.
#include "vitreo/core/log_reader.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "log_test_support.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/log_check.hpp"
#include "vitreo/core/run_report.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/sim_truth_t.hpp"

namespace vitreo {
namespace {

// Five SIM_TRUTH events of the same size; returns that size.
int64_t write_log(const std::string& path) {
  {
    lcm::LogFile log(path, "w");
    vitreo::sim_truth_t truth{};
    for (int k = 0; k < 5; ++k) {
      truth.utime = 1000000 + 1000 * k;
      truth.seq = k;
      testing::write_event(&log, channels::kSimTruth, truth.utime, truth);
    }
  }
  return static_cast<int64_t>(std::filesystem::file_size(path)) / 5;
}

// Overwrites 4 bytes (big-endian) at `offset`.
void poke(const std::string& path, int64_t offset, uint32_t value) {
  std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
  const char bytes[4] = {static_cast<char>(value >> 24), static_cast<char>(value >> 16),
                         static_cast<char>(value >> 8), static_cast<char>(value)};
  file.seekp(offset);
  file.write(bytes, 4);
}

int64_t count_events(LogReader* reader) {
  while (reader->next() != nullptr) {
  }
  return reader->events();
}

// LCM's reader allocated the 2 GB the field gave and read into the null pointer it got back:
// the report crashed. The damaged event is skipped, and the events after it are read.
TEST(LogReader, AnEventWhoseLengthsRunPastTheFilesEndIsSkippedInsteadOfACrash) {
  const std::string path = ::testing::TempDir() + "log_reader_huge_data.lcmlog";
  const int64_t event_bytes = write_log(path);
  poke(path, 2 * event_bytes + 24, 0x7fffffff);  // the third event's data length
  LogReader reader(path);
  EXPECT_EQ(count_events(&reader), 4);
  const std::string third = std::to_string(2 * event_bytes);
  EXPECT_EQ(reader.damage(), path + ": " + std::to_string(event_bytes) + " bytes at offset " +
                                 third + " are not an event (skipped; the event at offset " +
                                 third + " gives a channel of 9 and data of 2147483647 bytes, " +
                                 std::to_string(3 * event_bytes - 28) +
                                 " bytes before the file's end)");
  const RunReport report = report_from_log(path);
  EXPECT_EQ(report.log_events, 4);
  EXPECT_EQ(report.log_damage, reader.damage());

  // The last event so damaged: the tail is not a complete event, and says why.
  write_log(path);
  poke(path, 4 * event_bytes + 20, 0);  // its channel length
  LogReader tail(path);
  EXPECT_EQ(count_events(&tail), 4);
  EXPECT_EQ(
      tail.damage(),
      path + ": the last " + std::to_string(event_bytes) + " bytes (from offset " +
          std::to_string(4 * event_bytes) + ") are not a complete event (the event at offset " +
          std::to_string(4 * event_bytes) + " gives a channel of 0 and data " + "of " +
          std::to_string(event_bytes - 28 - 9) + " bytes, " + std::to_string(event_bytes - 28) +
          " bytes before the file's end): the log is truncated or garbled there");

  // A log of one event, so damaged: no event at all, and the error says why.
  write_log(path);
  std::filesystem::resize_file(path, static_cast<uintmax_t>(event_bytes));
  poke(path, 24, 0x7fffffff);
  try {
    report_from_log(path);
    ADD_FAILURE() << "a log with no readable event was reported";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()),
              path + ": no readable event: the event at offset 0 gives a channel of 9 and data " +
                  "of 2147483647 bytes, " + std::to_string(event_bytes - 28) +
                  " bytes before the file's end (a damaged log, or not an LCM log)");
  }
  std::remove(path.c_str());
}

// vitreo-log-check said "ok" of a log cut short or with bytes after its last event.
TEST(LogReader, TheLogCheckReportsATruncatedTailAndBytesBetweenEvents) {
  const std::string path = ::testing::TempDir() + "log_reader_check.lcmlog";
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  std::string damage = "unset";
  const int64_t event_bytes = write_log(path);
  analyse_log(path, config, LogCheckOptions{}, &damage);
  EXPECT_EQ(damage, "");

  std::filesystem::resize_file(path, static_cast<uintmax_t>(5 * event_bytes - 10));
  analyse_log(path, config, LogCheckOptions{}, &damage);
  EXPECT_EQ(damage, path + ": the last " + std::to_string(event_bytes - 10) +
                        " bytes (from offset " + std::to_string(4 * event_bytes) +
                        ") are not a complete event (the event at offset " +
                        std::to_string(4 * event_bytes) + " gives a channel of 9 and data of " +
                        std::to_string(event_bytes - 28 - 9) + " bytes, " +
                        std::to_string(event_bytes - 28 - 10) +
                        " bytes before the file's end): the log is truncated or garbled there");

  write_log(path);
  poke(path, event_bytes, 0x6a756e6b);  // "junk" over the second event's sync word
  LogReader reader(path);
  EXPECT_EQ(count_events(&reader), 4);
  EXPECT_EQ(reader.damage(), path + ": " + std::to_string(event_bytes) + " bytes at offset " +
                                 std::to_string(event_bytes) + " are not an event (skipped)");
  analyse_log(path, config, LogCheckOptions{}, &damage);
  EXPECT_EQ(damage, reader.damage());
  std::remove(path.c_str());
}

TEST(LogReader, ADirectoryOrAMissingFileIsNamed) {
  const std::string dir = ::testing::TempDir();
  try {
    LogReader reader(dir);
    ADD_FAILURE() << "a directory was opened as a log";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), dir + ": cannot read the LCM log (a directory, not a file)");
  }
  const std::string missing = dir + "log_reader_no_such.lcmlog";
  try {
    LogReader reader(missing);
    ADD_FAILURE() << "a missing file was opened as a log";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), missing + ": cannot read the LCM log (no such file)");
  }
}

}  // namespace
}  // namespace vitreo
