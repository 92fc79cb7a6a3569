#pragma once
// Writing LCM logs in tests.

#include <gtest/gtest.h>
#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <vector>

namespace vitreo::testing {

/// Appends `msg`, encoded, to the log as one event on `channel` at `utime`.
template <typename T>
void write_event(lcm::LogFile* log, const char* channel, int64_t utime, const T& msg) {
  std::vector<uint8_t> bytes(static_cast<size_t>(msg.getEncodedSize()));
  msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  lcm::LogEvent event{};
  event.timestamp = utime;
  event.channel = channel;
  event.datalen = static_cast<int32_t>(bytes.size());
  event.data = bytes.data();
  ASSERT_EQ(log->writeEvent(&event), 0);
}

}  // namespace vitreo::testing
