#pragma once
// The supervisor's rejections of one kind, counted from its statuses (the tests of the planner
// in the lockstep world and the whole procedure): each status whose rejection count has grown
// shows the newest rejection, which counts if its text contains `what`.

#include <cstdint>
#include <string>
#include <utility>

#include "vitreo/supervisor_status_t.hpp"

namespace vitreo::testing {

struct RejectionCount {
  explicit RejectionCount(std::string what_text, int64_t rejected_so_far = 0)
      : what(std::move(what_text)), seen(rejected_so_far) {}
  void observe(const vitreo::supervisor_status_t& s) {
    if (s.trajectories_rejected <= seen) return;
    seen = s.trajectories_rejected;
    if (s.last_rejection.find(what) == std::string::npos) return;
    ++count;
    last = s.last_rejection;
  }
  const std::string what;
  int64_t seen;      // the supervisor's rejections seen so far, of any kind
  int count = 0;     // of this kind
  std::string last;  // the newest one counted
};

}  // namespace vitreo::testing
