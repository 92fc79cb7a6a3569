// The pace behind PLANNER_STATUS's expected duration: tip travel per second of robot time while
// the procedure runs, against the travel and time of a synthetic motion known exactly.
#include "vitreo/planner/pace.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace vitreo::planner {
namespace {

constexpr int64_t kStateUs = 1000;  // states at 1 kHz

// A tip on a circle of radius 5 mm at `speed_mm_s`, with +-1 um of jitter on every state.
struct Motion {
  std::mt19937 random{7};
  std::uniform_real_distribution<double> jitter{-1e-3, 1e-3};
  double angle_rad = 0.0;
  Eigen::Vector3d tip(double speed_mm_s, double dt_s) {
    angle_rad += speed_mm_s * dt_s / 5.0;
    return Eigen::Vector3d(5.0 * std::cos(angle_rad) + jitter(random),
                           5.0 * std::sin(angle_rad) + jitter(random), 10.0 + jitter(random));
  }
};

TEST(Pace, CountsTravelAndTimeOnlyWhileRunningAndJitterAddsNoTravel) {
  Pace pace;
  Motion motion;
  int64_t t = 0;
  auto run = [&](double seconds, double speed_mm_s, bool running) {
    for (int i = 0; i < static_cast<int>(std::lround(seconds * 1e6 / kStateUs)); ++i) {
      t += kStateUs;
      pace.observe(t, motion.tip(speed_mm_s, 1e-6 * kStateUs), running);
    }
  };
  run(20.0, 3.0, true);   // 60 mm
  run(30.0, 4.0, false);  // paused by the operator, moved by hand: not counted
  run(10.0, 0.0, true);   // held at rest: counted as time, no travel
  // Travel 60 mm in 30 s of running: 2 mm/s. The chords of 0.1 s steps on a 5 mm circle are
  // shorter than its arc by 1 - sinc(0.03) = 1.5e-4; the jitter adds under 0.02 mm per
  // 0.1 s step at rest (100 steps: a bound of 2 mm, 0.2 mm expected).
  EXPECT_NEAR(pace.running_s(), 30.0, 0.25);  // each change of running loses under one step
  EXPECT_NEAR(pace.travelled_mm(), 60.0, 0.5);
  EXPECT_NEAR(pace.mean_speed_mm_s(), 2.0, 0.03);
  EXPECT_NEAR(pace.duration_s(100.0, 5.0), 50.0, 0.8);
}

TEST(Pace, TheSpeedLimitBoundsItUntilEnoughIsObserved) {
  Pace pace(10.0);
  Motion motion;
  int64_t t = 0;
  for (int i = 0; i < 5000; ++i) {  // 5 s at 1 mm/s
    t += kStateUs;
    pace.observe(t, motion.tip(1.0, 1e-6 * kStateUs), true);
  }
  EXPECT_EQ(pace.mean_speed_mm_s(), 0.0);
  EXPECT_DOUBLE_EQ(pace.duration_s(50.0, 5.0), 10.0);  // at the limit: a lower bound
  for (int i = 0; i < 10000; ++i) {
    t += kStateUs;
    pace.observe(t, motion.tip(1.0, 1e-6 * kStateUs), true);
  }
  EXPECT_NEAR(pace.mean_speed_mm_s(), 1.0, 0.02);
  EXPECT_NEAR(pace.duration_s(50.0, 5.0), 50.0, 1.0);
  // Never faster than the limit, whatever was measured; nothing left takes no time.
  EXPECT_DOUBLE_EQ(pace.duration_s(50.0, 0.5), 100.0);
  EXPECT_EQ(pace.duration_s(-1.0, 5.0), 0.0);
}

TEST(Pace, IgnoresNonFiniteTipsAndStartsAfreshWhenTimeGoesBack) {
  Pace pace(0.0);
  pace.observe(0, Eigen::Vector3d(0, 0, 10), true);
  pace.observe(200000, Eigen::Vector3d(std::nan(""), 0, 10), true);
  pace.observe(200000, Eigen::Vector3d(1, 0, 10), true);
  EXPECT_NEAR(pace.travelled_mm(), 1.0, 1e-12);
  EXPECT_NEAR(pace.running_s(), 0.2, 1e-12);
  pace.observe(100000, Eigen::Vector3d(50, 0, 10), true);  // back in time: a new anchor only
  pace.observe(300000, Eigen::Vector3d(50, 2, 10), true);
  EXPECT_NEAR(pace.travelled_mm(), 3.0, 1e-12);
  EXPECT_NEAR(pace.running_s(), 0.4, 1e-12);
}

}  // namespace
}  // namespace vitreo::planner
