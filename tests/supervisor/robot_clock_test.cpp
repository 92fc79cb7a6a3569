// The supervisor process's robot time between states (RobotClock): it must run on when the
// states stop, so that the state watchdog notices, and never run so far ahead between states
// that the next one looks late (at --speed 0.01 it used to: no state was answered).
#include "vitreo/supervisor/robot_clock.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>

#include "vitreo/core/rate_loop.hpp"

namespace vitreo {
namespace {

constexpr int64_t kStatePeriodUs = 1000;  // robot time between states (1 kHz)

// The most the estimate runs ahead of the newest state, over ten event loop iterations between
// states, from the first state on, for a simulator at `speed`.
double largest_lead_us(double speed) {
  RobotClock clock;
  const double state_every_us = static_cast<double>(kStatePeriodUs) / speed;
  const double step_us = state_every_us / 10.0;
  int64_t newest = 0;
  double next_state_at_us = state_every_us;
  double lead_us = 0.0;
  for (int state = 0; state < 300;) {
    for (double t = next_state_at_us - state_every_us; t < next_state_at_us; t += step_us) {
      const int64_t estimate = clock.estimate(newest, t);
      lead_us = std::max(lead_us, static_cast<double>(estimate - newest));
    }
    newest += kStatePeriodUs;
    ++state;
    next_state_at_us += state_every_us;
  }
  return lead_us;
}

TEST(RobotClock, NeverRunsAPeriodAheadOfTheNextStateAtAnySpeedTheSimulatorAllows) {
  for (const double speed : {kMinSpeedFactor, 0.1, 0.5, 1.0, 2.0, 10.0, kMaxSpeedFactor}) {
    // The next state is stamped a period after the newest: the estimate stays within 10 % of it
    // (a state is late only beyond supervisor.state_max_latency_s, 5 periods).
    EXPECT_LE(largest_lead_us(speed), 1.1 * kStatePeriodUs) << "speed " << speed;
    EXPECT_GE(largest_lead_us(speed), 0.5 * kStatePeriodUs) << "speed " << speed;
  }
}

TEST(RobotClock, RunsOnAtTheStatesRateWhenTheyStop) {
  for (const double speed : {0.5, 2.0}) {
    RobotClock clock;
    EXPECT_EQ(clock.estimate(-1, 0.0), -1) << "no state yet: no robot time";
    const double state_every_us = static_cast<double>(kStatePeriodUs) / speed;
    int64_t newest = 0;
    double t = 0.0;
    for (int state = 0; state < 200; ++state, newest += kStatePeriodUs, t += state_every_us) {
      clock.estimate(newest, t);
    }
    newest -= kStatePeriodUs;
    t -= state_every_us;
    EXPECT_NEAR(clock.rate(), speed, 1e-6 * speed);
    // 30 ms of robot time without a state.
    const int64_t later = clock.estimate(newest, t + 30000.0 / speed);
    EXPECT_NEAR(static_cast<double>(later - newest), 30000.0, 1.0) << "speed " << speed;
  }
}

}  // namespace
}  // namespace vitreo
