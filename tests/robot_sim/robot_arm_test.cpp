// The joint servo: tracking within the URDF's velocity and acceleration limits, braking to rest,
// joint limits, and exact poses within a tick.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "vitreo/robot_sim/robot_arm.hpp"

namespace vitreo::robot_sim {
namespace {

const RobotModel& robot() {
  static const RobotModel model =
      RobotModel::load(std::string(VITREO_SOURCE_DIR) + "/config/robot.urdf");
  return model;
}

constexpr double kDt = 1e-3;

/// Runs the arm for n ticks from t, checking every tick against the limits.
void run_checked(RobotArm* arm, double* t, int n) {
  for (int i = 0; i < n; ++i) {
    const JointVector q0 = arm->position(), v0 = arm->velocity();
    arm->step(*t, kDt);
    *t += kDt;
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      const JointLimits& l = robot().limits(j);
      ASSERT_LE(std::abs(arm->velocity()[u]), l.velocity * (1 + 1e-12));
      ASSERT_LE(std::abs(arm->velocity()[u] - v0[u]), l.acceleration * kDt * (1 + 1e-9));
      ASSERT_GE(arm->position()[u], l.lower);
      ASSERT_LE(arm->position()[u], l.upper);
      // Within the tick the speed never exceeds the larger of its ends (constant acceleration).
      ASSERT_LE(std::abs(arm->position()[u] - q0[u]),
                std::max(std::abs(v0[u]), std::abs(arm->velocity()[u])) * kDt + 1e-12);
    }
  }
}

TEST(RobotArm, TracksARampWithoutLagOnceCaughtUp) {
  RobotArm arm(robot(), {0.0, 0.0, 0.0, 5.0}, 0.01);
  double t = 0.0;
  const JointVector v{0.2, -0.1, 0.0, 2.0};
  for (int i = 0; i < 2000; ++i) {
    JointVector q{};
    for (size_t j = 0; j < q.size(); ++j) q[j] = (j == 3 ? 5.0 : 0.0) + v[j] * t;
    arm.track(q, v, t);
    run_checked(&arm, &t, 1);
  }
  for (size_t j = 0; j < v.size(); ++j) {
    EXPECT_NEAR(arm.position()[j], (j == 3 ? 5.0 : 0.0) + v[j] * t, 1e-9);
    EXPECT_NEAR(arm.velocity()[j], v[j], 1e-9);
  }
}

TEST(RobotArm, ReachesAFarSetpointWithinLimitsWithoutOvershoot) {
  RobotArm arm(robot(), {0.0, 0.0, 0.0, 5.0}, 0.01);
  double t = 0.0;
  const JointVector target{0.8, -0.6, 1.0, 20.0};
  arm.track(target, {}, t);
  double overshoot = 0.0;
  for (int i = 0; i < 4000; ++i) {
    run_checked(&arm, &t, 1);
    for (size_t j = 0; j < target.size(); ++j) {
      overshoot = std::max(overshoot, (arm.position()[j] - target[j]) * (target[j] > 0 ? 1 : -1));
    }
  }
  for (size_t j = 0; j < target.size(); ++j) {
    EXPECT_NEAR(arm.position()[j], target[j], 1e-9);
  }
  EXPECT_LT(overshoot, 1e-4);
}

TEST(RobotArm, HoldBrakesAtTheAccelerationLimitAndStays) {
  RobotArm arm(robot(), {0.0, 0.0, 0.0, 5.0}, 0.01);
  double t = 0.0;
  arm.track({0.0, 0.0, 0.0, 24.0}, {}, t);
  run_checked(&arm, &t, 1500);  // insertion now at its 10 mm/s limit
  const double v = arm.velocity()[kInsertion];
  ASSERT_NEAR(v, robot().limits(kInsertion).velocity, 1e-9);
  const double from = arm.position()[kInsertion];
  arm.hold();
  run_checked(&arm, &t, 1);
  EXPECT_LT(arm.velocity()[kInsertion], v);  // braking from the very next tick
  run_checked(&arm, &t, 1000);
  EXPECT_TRUE(arm.at_rest());
  const double a = robot().limits(kInsertion).acceleration;
  EXPECT_NEAR(arm.position()[kInsertion] - from, v * v / (2.0 * a), v * kDt);
  const JointVector rest = arm.position();
  run_checked(&arm, &t, 100);
  EXPECT_EQ(arm.position(), rest);
}

TEST(RobotArm, AHoldBrakesAllJointsTogetherOnTheLineTheyWereMovingAlong) {
  // The supervisor checks every stop along the straight joint line of the motion. Braking each
  // joint at its own limit, the robot left that line: from 5 mm/s its tip came up to 59 um from
  // it, and up to 0.22 mm from the line's point where the leading joint was (measured here).
  // Braking together it stays on it, and stops when the slowest joint alone would.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const double z = 12.0 + 4.0 * unit(rng);
    const JointVector q{0.3 * unit(rng), 0.3 * unit(rng), 0.0, z};
    // About 5 mm/s of tip speed in a random direction.
    const double dphi = unit(rng), dpsi = unit(rng), dz = unit(rng);
    const double norm = std::hypot(z * dphi, z * dpsi, dz);
    const JointVector v{5.0 * dphi / norm, 5.0 * dpsi / norm, 0.0, 5.0 * dz / norm};
    // On the reference q + v t, moving at v, when the hold comes at t = 0.
    JointVector start = q;
    for (size_t u = 0; u < start.size(); ++u) start[u] -= v[u];
    RobotArm arm(robot(), start, 0.01);
    double t = -1.0;
    while (t < -1e-9) {
      JointVector reference = q;
      for (size_t u = 0; u < reference.size(); ++u) reference[u] += v[u] * t;
      arm.track(reference, v, t);
      run_checked(&arm, &t, 1);
    }
    const JointVector from = arm.position(), moving = arm.velocity();
    double stop_s = 0.0;
    for (int j = 0; j < kNumJoints; ++j) {
      stop_s = std::max(stop_s,
                        std::abs(moving[static_cast<size_t>(j)]) / robot().limits(j).acceleration);
    }
    arm.hold();
    double off_line = 0.0;
    int ticks = 0;
    while (!arm.at_rest() && ticks < 2000) {
      run_checked(&arm, &t, 1);
      ++ticks;
      // Where on the line the insertion joint (or phi) is; every joint must be there too.
      const size_t lead = std::abs(moving[kInsertion]) * 10.0 > std::abs(moving[kPhi]) * z
                              ? static_cast<size_t>(kInsertion)
                              : static_cast<size_t>(kPhi);
      const double s = (arm.position()[lead] - from[lead]) / moving[lead];
      JointVector on_line = from;
      for (size_t u = 0; u < on_line.size(); ++u) on_line[u] += moving[u] * s;
      off_line = std::max(
          off_line, (robot().tip_position(arm.position()) - robot().tip_position(on_line)).norm());
    }
    ASSERT_TRUE(arm.at_rest()) << "trial " << trial;
    EXPECT_LT(off_line, 1e-4) << "trial " << trial;  // mm of tip
    EXPECT_LE(ticks * kDt, stop_s + 2.0 * kDt) << "trial " << trial;
  }
}

TEST(RobotArm, NeverLeavesTheJointLimits) {
  RobotArm arm(robot(), {1.3, 0.0, 0.0, 23.5}, 0.01);
  double t = 0.0;
  arm.track({1.35, 0.0, 0.0, 24.0}, {1.5, 0.0, 0.0, 10.0}, t);  // feed-forward past the limit
  run_checked(&arm, &t, 500);
  EXPECT_NEAR(arm.position()[kPhi], 1.35, 1e-6);  // it brakes onto the limit, never through
  EXPECT_NEAR(arm.position()[kInsertion], 24.0, 1e-6);
}

TEST(RobotArm, PoseWithinATickIsTheExactConstantAccelerationMotion) {
  RobotArm arm(robot(), {0.0, 0.0, 0.0, 5.0}, 0.01);
  double t = 0.0;
  arm.track({0.5, 0.0, 0.0, 10.0}, {}, t);
  run_checked(&arm, &t, 30);  // accelerating
  const JointVector q0 = arm.position(), v0 = arm.velocity();
  arm.step(t, kDt);
  const JointVector q1 = arm.position(), v1 = arm.velocity();
  EXPECT_EQ(arm.position_at(0.0), q0);
  for (size_t j = 0; j < q1.size(); ++j) {
    EXPECT_NEAR(arm.position_at(kDt)[j], q1[j], 1e-15);
  }
  for (double s : {0.2e-3, 0.5e-3, 0.9e-3}) {
    const JointVector q = arm.position_at(s);
    for (size_t j = 0; j < q.size(); ++j) {
      const double a = (v1[j] - v0[j]) / kDt;
      EXPECT_NEAR(q[j], q0[j] + v0[j] * s + 0.5 * a * s * s, 1e-13);
    }
  }
}

}  // namespace
}  // namespace vitreo::robot_sim
