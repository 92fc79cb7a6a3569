#pragma once
// Waits in a test for another thread (a node's planning or mesh thread, or the test's own
// thread held by such a node's hook): polls `done` until it holds, for at most `limit` of wall
// time, so that a broken node fails the test instead of hanging it. `meanwhile` runs between
// the polls (e.g. the node's service()).

#include <chrono>
#include <functional>
#include <thread>

namespace vitreo::testing {

inline bool wait_on_wall_clock(const std::function<bool()>& done,
                               const std::function<void()>& meanwhile = {},
                               std::chrono::microseconds poll = std::chrono::milliseconds(1),
                               std::chrono::seconds limit = std::chrono::seconds(60)) {
  const auto give_up = std::chrono::steady_clock::now() + limit;
  while (!done() && std::chrono::steady_clock::now() < give_up) {
    std::this_thread::sleep_for(poll);
    if (meanwhile) meanwhile();
  }
  return done();
}

}  // namespace vitreo::testing
