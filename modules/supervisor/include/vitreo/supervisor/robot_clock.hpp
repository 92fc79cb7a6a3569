#pragma once
// Robot time between states, for the supervisor's watchdogs. Robot time is the only clock of
// the supervisor's logic, but it moves only when a ROBOT_STATE arrives: a state stream that stops
// would stop it too, and nothing would notice. So the process extrapolates it from the newest
// state at the rate robot time has been running against the monotonic clock (the wall clock's
// only part: it never decides anything but how much robot time has passed since a state).

#include <cstdint>

#include "vitreo/core/rate_loop.hpp"

namespace vitreo {

class RobotClock {
 public:
  /// The robot time to give SupervisorNode::on_clock when the monotonic clock reads
  /// `monotonic_us` and the newest state handled was stamped `state_utime` (negative: none yet);
  /// -1 before the first state.
  int64_t estimate(int64_t state_utime, double monotonic_us);

  /// Robot microseconds per monotonic microsecond, smoothed over the last states.
  double rate() const { return rate_; }

 private:
  int64_t seen_utime_ = -1;
  double seen_at_us_ = 0.0;
  // Until the first interval between two states is measured, the slowest the simulator runs:
  // a start from 1 ran 90 ms ahead before the second state at --speed 0.01, and the
  // supervisor's robot time, which never goes back, stayed ahead of the states for seconds.
  double rate_ = kMinSpeedFactor;
  bool have_rate_ = false;
};

}  // namespace vitreo
