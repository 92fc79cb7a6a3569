#include "vitreo/supervisor/robot_clock.hpp"

#include <algorithm>

#include "vitreo/core/rate_loop.hpp"

namespace vitreo {

int64_t RobotClock::estimate(int64_t state_utime, double monotonic_us) {
  if (state_utime < 0) return -1;
  if (state_utime != seen_utime_) {
    if (seen_utime_ >= 0) {
      const double between_us = monotonic_us - seen_at_us_;
      if (between_us > 0.0) {
        // The first interval sets the rate. Within the simulator's own speeds: a floor of 0.1
        // made every state at 0.01 look 9 ms late, and none was answered.
        const double measured = static_cast<double>(state_utime - seen_utime_) / between_us;
        rate_ = std::clamp(have_rate_ ? 0.9 * rate_ + 0.1 * measured : measured, kMinSpeedFactor,
                           kMaxSpeedFactor);
        have_rate_ = true;
      }
    }
    seen_utime_ = state_utime;
    seen_at_us_ = monotonic_us;
  }
  return seen_utime_ + static_cast<int64_t>(rate_ * (monotonic_us - seen_at_us_));
}

}  // namespace vitreo
