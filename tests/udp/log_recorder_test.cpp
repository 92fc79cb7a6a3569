// The log recorder over real UDP multicast (run inside a private network namespace by ctest).
// A burst arrives while nobody dispatches, the way it does when the recorder is descheduled:
// LCM's receive thread queues it, and drops what does not fit in the subscription's queue.
#include <gtest/gtest.h>
#include <lcm/eventlog.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "vitreo/core/log_recorder.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"

namespace vitreo {
namespace {

constexpr int kBurst = 3000;  // one second of the simulator's two 1 kHz channels and more

std::string temp_log(const char* name) {
  return "/tmp/vitreo-recorder-" + std::to_string(::getpid()) + "-" + name + ".lcmlog";
}

// Publishes the burst (payload: its index), waits without dispatching, then drains.
void publish_burst_then_drain(lcm::LCM& lcm) {
  for (int32_t i = 0; i < kBurst; ++i) {
    std::vector<uint8_t> payload(200, static_cast<uint8_t>(i));
    std::memcpy(payload.data(), &i, sizeof(i));
    lcm.publish(i % 2 == 0 ? "BURST_A" : "BURST_B", payload.data(),
                static_cast<unsigned>(payload.size()));
  }
  // The receive thread moves every datagram from the socket into the queue meanwhile.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  drain(lcm);
}

std::vector<int32_t> indices_in(const std::string& path) {
  std::vector<int32_t> indices;
  lcm_eventlog_t* log = lcm_eventlog_create(path.c_str(), "r");
  EXPECT_NE(log, nullptr) << path;
  if (log == nullptr) return indices;
  while (lcm_eventlog_event_t* event = lcm_eventlog_read_next_event(log)) {
    int32_t i = -1;
    if (event->datalen == 200) std::memcpy(&i, event->data, sizeof(i));
    const std::string expected_channel = i % 2 == 0 ? "BURST_A" : "BURST_B";
    EXPECT_EQ(std::string(event->channel), expected_channel) << "event " << event->eventnum;
    indices.push_back(i);
    lcm_eventlog_free_event(event);
  }
  lcm_eventlog_destroy(log);
  return indices;
}

TEST(LogRecorder, KeepsEveryMessageOfABurstThatArrivesWhileItWaits) {
  auto lcm = open_lcm(kDefaultLcmUrl, "log_recorder_test");
  ASSERT_NE(lcm, nullptr) << "needs a multicast route: run inside scripts/netns-run";
  const std::string path = temp_log("deep");
  {
    LogRecorder recorder(*lcm, path);
    publish_burst_then_drain(*lcm);
    EXPECT_TRUE(recorder.flush());
    EXPECT_EQ(recorder.recorded(), kBurst);
    EXPECT_FALSE(recorder.failed()) << recorder.error();
    EXPECT_EQ(recorder.per_channel().at("BURST_A"), kBurst / 2);
  }
  const std::vector<int32_t> indices = indices_in(path);
  ASSERT_EQ(indices.size(), static_cast<size_t>(kBurst));
  for (int32_t i = 0; i < kBurst; ++i) ASSERT_EQ(indices[static_cast<size_t>(i)], i);
  std::remove(path.c_str());
}

// The premise: with LCM's default queue (what lcm-logger uses) the same burst is mostly lost.
TEST(LogRecorder, WithLcmsDefaultQueueTheSameBurstLosesMessages) {
  auto lcm = open_lcm(kDefaultLcmUrl, "log_recorder_test");
  ASSERT_NE(lcm, nullptr) << "needs a multicast route: run inside scripts/netns-run";
  const std::string path = temp_log("default");
  LogRecorderOptions options;
  options.queue_capacity = 30;
  LogRecorder recorder(*lcm, path, options);
  publish_burst_then_drain(*lcm);
  EXPECT_LE(recorder.recorded(), 31);  // 1.3.1 admits one more than the capacity
  EXPECT_GE(recorder.recorded(), 30);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace vitreo
