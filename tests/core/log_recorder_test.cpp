// The log recorder's errors, on LCM's in-memory provider (its queue over real UDP is tested in
// tests/udp/log_recorder_test.cpp).
#include "vitreo/core/log_recorder.hpp"

#include <gtest/gtest.h>
#include <unistd.h>
#include <lcm/lcm-cpp.hpp>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/node_runtime.hpp"

namespace vitreo {
namespace {

TEST(LogRecorder, NamesTheFileItCannotCreate) {
  lcm::LCM lcm("memq://");
  try {
    LogRecorder recorder(lcm, "/nonexistent-dir/run.lcmlog");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent-dir/run.lcmlog"), std::string::npos)
        << error.what();
  }
  LogRecorderOptions options;
  options.queue_capacity = 0;
  const std::string path = "/tmp/vitreo-recorder-zero-" + std::to_string(::getpid()) + ".lcmlog";
  EXPECT_THROW(LogRecorder(lcm, path, options), std::runtime_error);
  std::filesystem::remove(path);
}

// A channel expression LCM refuses is an error before the file is created: an existing log of
// that name used to be truncated first.
TEST(LogRecorder, ARefusedExpressionLeavesAnExistingLogUntouched) {
  lcm::LCM lcm("memq://");
  const std::string path = ::testing::TempDir() + "vitreo-recorder-keep.lcmlog";
  std::ofstream(path) << "an earlier run's log";
  LogRecorderOptions options;
  options.channel_regex = "(";
  try {
    LogRecorder recorder(lcm, path, options);
    ADD_FAILURE() << "expected an error";
  } catch (const std::runtime_error& error) {
    EXPECT_EQ(std::string(error.what()).rfind("LCM refused the channel expression '(': ", 0), 0u)
        << error.what();
  }
  EXPECT_EQ(std::filesystem::file_size(path), std::string("an earlier run's log").size());
  std::filesystem::remove(path);
}

// A full disk: the failure is reported with its cause once the buffered writes reach the
// device, and nothing more is appended after it (the log would otherwise go on behind a
// partial event).
TEST(LogRecorder, StopsWritingAndSaysWhyWhenTheDiskIsFull) {
  if (!std::filesystem::exists("/dev/full")) GTEST_SKIP() << "no /dev/full here";
  lcm::LCM lcm("memq://");
  LogRecorder recorder(lcm, "/dev/full");
  const std::vector<uint8_t> payload(1000, 7);
  constexpr int kMessages = 2000;  // 2 MB: more than any stdio buffer
  for (int i = 0; i < kMessages; ++i) {
    lcm.publish("FILL", payload.data(), static_cast<unsigned>(payload.size()));
    drain(lcm);
  }
  recorder.flush();
  ASSERT_TRUE(recorder.failed());
  EXPECT_NE(recorder.error().find("/dev/full"), std::string::npos) << recorder.error();
  EXPECT_NE(recorder.error().find("No space left on device"), std::string::npos)
      << recorder.error();
  EXPECT_GT(recorder.lost_after_failure(), 0);
  EXPECT_EQ(recorder.recorded() + recorder.lost_after_failure(), kMessages);
  EXPECT_LT(recorder.recorded(), kMessages);
  EXPECT_FALSE(recorder.flush());
}

}  // namespace
}  // namespace vitreo
