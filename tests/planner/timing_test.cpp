#include "vitreo/planner/timing.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "vitreo/core/geometry.hpp"

namespace vitreo::planner {
namespace {

const RobotModel& robot() {
  static const RobotModel model = RobotModel::load(VITREO_SOURCE_DIR "/config/robot.urdf");
  return model;
}

// A ring of angular radius a at depth z about +z, then a lane change into a smaller one.
std::vector<Eigen::Vector3d> ring_path(double z, double a, double turns) {
  std::vector<Eigen::Vector3d> out;
  const int n = static_cast<int>(turns * 2000);
  for (int i = 0; i <= n; ++i) {
    const double t = 2 * M_PI * turns * i / n;
    const double alpha = a * (1.0 - 0.3 * i / n);
    out.push_back(z * Eigen::Vector3d(std::sin(alpha) * std::cos(t), std::sin(alpha) * std::sin(t),
                                      std::cos(alpha)));
  }
  return out;
}

TEST(Timing, RespectsTipAndJointLimits) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  for (double z : {3.6, 8.0, 18.0}) {
    const std::vector<Eigen::Vector3d> path = ring_path(z, 1.0, 2.0);
    const TimedPath timed = time_parameterize(path, 0.0, 0.0, 0.0, limits);
    ASSERT_GT(timed.duration_s(), 0.0);
    EXPECT_EQ(timed.v_mm_s.front(), 0.0);
    EXPECT_EQ(timed.v_mm_s.back(), 0.0);
    for (size_t i = 0; i + 1 < timed.points.size(); ++i) {
      EXPECT_LE(timed.v_mm_s[i], 5.0 + 1e-9);
      // Tangential acceleration from the profile: (v1^2 - v0^2) / (2 ds).
      const double ds = timed.s_mm[i + 1] - timed.s_mm[i];
      const double a =
          (timed.v_mm_s[i + 1] * timed.v_mm_s[i + 1] - timed.v_mm_s[i] * timed.v_mm_s[i]) /
          (2 * ds);
      EXPECT_LE(std::abs(a), 20.0 + 1e-6);
    }
    // The sampled waypoints: every Hermite cubic within the URDF limits (as the shared check
    // computes them), and the tip speed between waypoints within the limit (5 % for the chord).
    const std::vector<Waypoint> w = sample_timed_path(timed, 0, 0.05, 1e9, 0.0);
    EXPECT_TRUE(hermite_limit_violations(w, limits, 1.0).empty()) << "depth " << z;
    for (size_t i = 0; i + 1 < w.size(); ++i) {
      const Eigen::Vector3d a =
          w[i].position[kInsertion] * direction(w[i].position[kPhi], w[i].position[kPsi]);
      const Eigen::Vector3d b = w[i + 1].position[kInsertion] *
                                direction(w[i + 1].position[kPhi], w[i + 1].position[kPsi]);
      EXPECT_LE((b - a).norm() / 0.05, 5.0 * 1.05);
    }
    // Near the entry point the joints bind: the mean speed there is well below the limit.
    const double mean = timed.s_mm.back() / timed.duration_s();
    if (z < 4.0) {
      EXPECT_LT(mean, 4.0);
    } else if (z > 15.0) {
      EXPECT_GT(mean, 4.0);
    }
  }
}

TEST(Timing, StartsAtTheGivenSpeedAndMatchesTheWaypointVelocity) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  const std::vector<Eigen::Vector3d> path = ring_path(10.0, 0.8, 0.5);
  const TimedPath timed = time_parameterize(path, 3.0, 0.0, 0.0, limits);
  EXPECT_DOUBLE_EQ(timed.v_mm_s.front(), 3.0);
  const std::vector<Waypoint> w = sample_timed_path(timed, 1000, 0.05, 1e9, 0.0);
  EXPECT_EQ(w.front().utime, 1000);
  // The first waypoint's joint velocity is the tip velocity 3 mm/s along the path.
  const JointVector& q = w.front().position;
  const JointVector& qd = w.front().velocity;
  const double cp = std::cos(q[kPhi]), sp = std::sin(q[kPhi]);
  const double cs = std::cos(q[kPsi]), ss = std::sin(q[kPsi]);
  const Eigen::Vector3d d(sp, ss * cp, cs * cp), d_phi(cp, -ss * sp, -cs * sp),
      d_psi(0, cs * cp, -ss * cp);
  const Eigen::Vector3d v =
      qd[kInsertion] * d + q[kInsertion] * (qd[kPhi] * d_phi + qd[kPsi] * d_psi);
  EXPECT_NEAR(v.norm(), 3.0, 1e-3);
  EXPECT_GT(v.dot(path[1] - path[0]), 0.0);
  // Ends at rest at the path's end.
  EXPECT_NEAR(
      (w.back().position[kInsertion] * direction(w.back().position[kPhi], w.back().position[kPsi]) -
       path.back())
          .norm(),
      0.0, 1e-6);
  for (double x : w.back().velocity) EXPECT_NEAR(x, 0.0, 1e-9);
}

TEST(Timing, FromSpeedIntoALowerCapItBrakesWithinTheLimitsRatherThanAtOnce) {
  // A splice onto a new model whose stop room allows only the floor speed where the robot
  // already moves at 3 mm/s: the robot cannot slow at once. With the cap applied from the
  // first step, that step braked at ~10^4 mm/s^2 and its cubic exceeded a joint's
  // acceleration; now the profile brakes at the limits, then keeps the cap.
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  for (double z : {4.9, 10.0}) {
    const std::vector<Eigen::Vector3d> path = ring_path(z, 0.8, 0.5);
    std::vector<double> cap(path.size(), 0.05);
    cap[0] = std::numeric_limits<double>::infinity();
    const TimedPath timed = time_parameterize(path, 3.0, 0.0, 0.0, limits, nullptr, &cap);
    EXPECT_DOUBLE_EQ(timed.v_mm_s.front(), 3.0);
    double capped_from_mm = -1.0;
    for (size_t i = 0; i + 1 < timed.points.size(); ++i) {
      const double ds = timed.s_mm[i + 1] - timed.s_mm[i];
      const double a =
          (timed.v_mm_s[i + 1] * timed.v_mm_s[i + 1] - timed.v_mm_s[i] * timed.v_mm_s[i]) /
          (2 * ds);
      ASSERT_LE(std::abs(a), 20.0 + 1e-6) << "depth " << z << ", point " << i;
      if (timed.v_mm_s[i + 1] > 0.05 + 1e-12) {
        capped_from_mm = -1.0;
      } else if (capped_from_mm < 0.0) {
        capped_from_mm = timed.s_mm[i + 1];
      }
    }
    // And it does brake: at 4.5 mm/s^2 or more (the joints bind near the entry point; measured
    // 0.91 mm at 4.9 mm deep, 0.47 mm at 10 mm).
    EXPECT_GT(capped_from_mm, 0.0) << "depth " << z;
    EXPECT_LT(capped_from_mm, 1.0) << "depth " << z;
    const std::vector<Waypoint> w = sample_timed_path(timed, 0, 0.05, 1e9, 0.0);
    EXPECT_TRUE(hermite_limit_violations(w, limits, 0.97).empty()) << "depth " << z;
  }
}

TEST(Timing, StopsAtCorners) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  std::vector<Eigen::Vector3d> path;
  for (int i = 0; i <= 50; ++i) path.push_back(Eigen::Vector3d(0.1 * i, 0.0, 10.0));
  for (int i = 1; i <= 50; ++i) path.push_back(Eigen::Vector3d(5.0, 0.1 * i, 10.0));
  const TimedPath timed = time_parameterize(path, 0.0, 0.0, 0.0, limits);
  EXPECT_NEAR(timed.v_mm_s[50], 0.0, 1e-12);
  EXPECT_GT(timed.v_mm_s[25], 1.0);
  // Speed caps from outside (the supervisor's stop room) are honoured.
  std::vector<double> cap(path.size(), 1.5);
  const TimedPath slow = time_parameterize(path, 0.0, 0.0, 0.0, limits, nullptr, &cap);
  for (double v : slow.v_mm_s) EXPECT_LE(v, 1.5 + 1e-12);
}

TEST(Timing, ASlowStartIntoACornerAcceleratesAndBrakesWithinTheStep) {
  // 0.115 mm at 1 um/s into a right-angle corner (speed nil there): at constant acceleration
  // between the two speeds that step took 243 s. Accelerating and braking within it takes
  // 2 sqrt(ds / a), well under a second, and the sampled waypoints follow that profile.
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  std::vector<Eigen::Vector3d> path = {Eigen::Vector3d(0.0, 0.0, 10.0),
                                       Eigen::Vector3d(0.115, 0.0, 10.0)};
  for (int i = 1; i <= 20; ++i) path.push_back(Eigen::Vector3d(0.115, 0.1 * i, 10.0));
  const TimedPath timed = time_parameterize(path, 0.001, 0.0, 0.0, limits);
  ASSERT_NEAR(timed.v_mm_s[1], 0.0, 1e-12);
  const double step_s = timed.t_s[1] - timed.t_s[0];
  EXPECT_LT(step_s, 1.0);
  EXPECT_GT(step_s, 2.0 * std::sqrt(0.115 / 20.0) - 1e-9);  // never faster than a_tip allows
  std::vector<double> s;
  const std::vector<Waypoint> w = sample_timed_path(timed, 0, 0.01, 1e9, 0.0, &s);
  ASSERT_GT(w.size(), 3u);
  for (size_t k = 1; k < s.size(); ++k) EXPECT_GE(s[k], s[k - 1] - 1e-12);
  EXPECT_NEAR(s.back(), timed.s_mm.back(), 1e-9);
  EXPECT_LT(timed.duration_s(), 5.0);
}

// The largest speed along the sampled trajectory: arc length between consecutive waypoints
// over their time apart.
double fastest_between_waypoints_mm_s(const TimedPath& timed, double period_s) {
  std::vector<double> s;
  const std::vector<Waypoint> w = sample_timed_path(timed, 0, period_s, 1e9, 0.0, &s);
  double fastest = 0.0;
  for (size_t k = 1; k < w.size(); ++k) {
    const double dt = static_cast<double>(w[k].utime - w[k - 1].utime) * 1e-6;
    fastest = std::max(fastest, (s[k] - s[k - 1]) / dt);
  }
  return fastest;
}

TEST(Timing, StepsFromAndToRestKeepTheirSpeedCaps) {
  // A step that starts or ends at rest accelerates and brakes within itself; its peak is
  // capped like any other speed. A triangle to sqrt(a ds) ran 0.2 mm steps at 1.7 mm/s where
  // the stop room allowed 0.05 mm/s, and two points 10 mm apart at 11.9 mm/s.
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i <= 50; ++i) line.push_back(Eigen::Vector3d(0.2 * i, 0.0, 12.0));
  const std::vector<double> slow(line.size(), 0.05);
  const TimedPath crawl = time_parameterize(line, 0.0, 0.0, 0.0, limits, nullptr, &slow);
  EXPECT_LE(fastest_between_waypoints_mm_s(crawl, 0.01), 0.05 + 1e-9);
  EXPECT_NEAR(crawl.duration_s(), 10.0 / 0.05, 0.1);  // at the cap all the way
  const std::vector<Eigen::Vector3d> two = {line.front(), line.back()};
  const TimedPath long_step = time_parameterize(two, 0.0, 0.0, 0.0, limits);
  EXPECT_LE(fastest_between_waypoints_mm_s(long_step, 0.01), 5.0 + 1e-9);
  // Accelerate to 5 mm/s over 0.88 mm at 14.1 mm/s^2 (a_tip / sqrt(2)), cruise, brake.
  const double a = 20.0 / std::sqrt(2.0);
  EXPECT_NEAR(long_step.duration_s(), 2.0 * 5.0 / a + (10.0 - 25.0 / a) / 5.0, 1e-9);
  // A step that ends at rest starts at the speed the step before it ended with.
  const TimedPath from_speed = time_parameterize(line, 0.3, 0.0, 0.0, limits, nullptr, &slow);
  std::vector<double> s;
  const std::vector<Waypoint> w = sample_timed_path(from_speed, 0, 0.001, 1e9, 0.0, &s);
  ASSERT_GT(w.size(), 2u);
  EXPECT_NEAR((s[1] - s[0]) / 0.001, 0.3, 0.02);
}

TEST(Timing, EverySlowDownAroundALimitSlowsThePathFurther) {
  // The node repairs a trajectory by slowing it where a cubic exceeded a limit, pass after
  // pass; a repair that only capped the scale left every later pass as the first.
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  std::vector<Eigen::Vector3d> path;
  std::vector<double> arc;
  for (int i = 0; i <= 200; ++i) {
    path.push_back(Eigen::Vector3d(0.1 * i, 0.0, 12.0));
    arc.push_back(0.1 * i);
  }
  std::vector<double> scale(path.size(), 1.0);
  double previous_mm_s = 5.0;
  for (int pass = 1; pass <= 3; ++pass) {
    // Two places near 10 mm: each point near them is slowed once per pass.
    slow_down_around(arc, {9.9, 10.1}, 2.0, 0.8, &scale);
    EXPECT_NEAR(scale[100], std::pow(0.8, pass), 1e-12);
    EXPECT_NEAR(scale[80], std::pow(0.8, pass), 1e-12);  // 1.9 mm from the nearer place
    EXPECT_EQ(scale[78], 1.0);                           // 2.1 mm from it
    EXPECT_EQ(scale[150], 1.0);
    const TimedPath timed = time_parameterize(path, 0.0, 0.0, 0.0, limits, &scale);
    EXPECT_LE(timed.v_mm_s[100], 5.0 * std::pow(0.8, pass) + 1e-9);
    EXPECT_LT(timed.v_mm_s[100], previous_mm_s - 0.5);
    EXPECT_NEAR(timed.v_mm_s[150], 5.0, 1e-9);  // far from them, full speed
    previous_mm_s = timed.v_mm_s[100];
  }
  for (int pass = 0; pass < 40; ++pass) slow_down_around(arc, {10.0}, 2.0, 0.8, &scale, 0.05);
  EXPECT_EQ(scale[100], 0.05);  // never below the floor
}

TEST(Timing, APathIsCutAtTheHorizonOnlyWhenItIsLongerAndKeepsItsCapsWhereItRepeatsPoints) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  // The robot's own position repeated (a trajectory from rest at the very end of a layer): no
  // cut, though the profile keeps one point of three.
  const Eigen::Vector3d p(1.0, 2.0, 12.0);
  bool cut = true;
  const TimedPath at_end =
      time_parameterize_within({p, p, p}, 0.0, 0.0, limits, nullptr, nullptr, 15.0, 2.0, &cut);
  EXPECT_FALSE(cut);
  EXPECT_EQ(at_end.points.size(), 1u);
  // Two turns of a ring 10 mm deep, 0.8 rad wide (about 90 mm, over 18 s at 5 mm/s), with
  // repeated points near its start and a cap of 2 mm/s on its second quarter.
  std::vector<Eigen::Vector3d> ring = ring_path(10.0, 0.8, 2.0);
  ring.insert(ring.begin() + 10, 3, ring[10]);
  std::vector<double> cap(ring.size(), std::numeric_limits<double>::infinity());
  for (size_t k = ring.size() / 8; k < ring.size() / 4; ++k) cap[k] = 2.0;
  const TimedPath whole = time_parameterize(ring, 0.0, 0.0, 0.0, limits, nullptr, &cap);
  ASSERT_GT(whole.duration_s(), 17.0);
  const TimedPath kept =
      time_parameterize_within(ring, 0.0, 0.0, limits, nullptr, &cap, 15.0, 2.0, &cut);
  EXPECT_TRUE(cut);
  EXPECT_GE(kept.duration_s(), 15.0);
  EXPECT_LE(kept.duration_s(), 16.0);  // braking from 5 mm/s takes well under a second
  EXPECT_EQ(kept.v_mm_s.back(), 0.0);
  EXPECT_LT(kept.points.size(), whole.points.size());
  // Up to where it brakes, the same profile on the same points, the cap included.
  for (size_t i = 0; i < kept.points.size(); ++i) {
    ASSERT_EQ(kept.points[i], whole.points[i]) << i;
    if (kept.s_mm[i] < kept.s_mm.back() - 2.0) {
      ASSERT_NEAR(kept.v_mm_s[i], whole.v_mm_s[i], 1e-9) << i;
    }
  }
}

// Largest end acceleration of the two Hermite cubics through waypoint 1 of three, per joint.
double worst_end_acceleration(const std::vector<Waypoint>& w, size_t u) {
  double worst = 0.0;
  for (size_t i = 0; i < 2; ++i) {
    const double h = static_cast<double>(w[i + 1].utime - w[i].utime) * 1e-6;
    const double dp = w[i + 1].position[u] - w[i].position[u];
    const double v0 = w[i].velocity[u], v1 = w[i + 1].velocity[u];
    const double c2 = 3.0 * dp - (2.0 * v0 + v1) * h, c3 = (v0 + v1) * h - 2.0 * dp;
    worst =
        std::max({worst, std::abs(2.0 * c2 / (h * h)), std::abs((2.0 * c2 + 6.0 * c3) / (h * h))});
  }
  return worst;
}

TEST(Timing, TheGentlestVelocityAtASpliceIsTheBestOfADenseSearchAndNoWorseThanACentralDifference) {
  // Old motion into the splice point, new motion out of it: random positions, velocities and
  // (unequal) periods. The oracle is a dense search of the velocity.
  uint64_t state = 12345;
  auto uniform = [&](double lo, double hi) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + (hi - lo) * static_cast<double>(state >> 11) / 9007199254740992.0;
  };
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<Waypoint> w(3);
    w[0].utime = 0;
    w[1].utime = static_cast<int64_t>(uniform(0.02, 0.08) * 1e6);
    w[2].utime = w[1].utime + static_cast<int64_t>(uniform(0.02, 0.08) * 1e6);
    for (size_t u = 0; u < w[0].position.size(); ++u) {
      const double speed = uniform(-0.5, 0.5);
      w[0].position[u] = uniform(-0.5, 0.5);
      w[0].velocity[u] = speed + uniform(-0.1, 0.1);
      w[1].position[u] = w[0].position[u] + speed * 0.05 + uniform(-0.005, 0.005);
      w[2].position[u] = w[1].position[u] + uniform(0.3, 1.0) * speed * 0.05;
      w[2].velocity[u] = uniform(0.3, 1.0) * speed;
      const double h = static_cast<double>(w[2].utime - w[0].utime) * 1e-6;
      w[1].velocity[u] = (w[2].position[u] - w[0].position[u]) / h;
    }
    std::vector<double> central(w[0].position.size());
    for (size_t u = 0; u < central.size(); ++u) central[u] = worst_end_acceleration(w, u);
    std::vector<Waypoint> chosen = w;
    chosen[1].velocity = gentlest_velocity(w, 1);
    for (size_t u = 0; u < central.size(); ++u) {
      const double got = worst_end_acceleration(chosen, u);
      double dense = std::numeric_limits<double>::infinity();
      std::vector<Waypoint> probe = w;
      for (int k = -20000; k <= 20000; ++k) {
        probe[1].velocity[u] = w[1].velocity[u] + 1e-4 * k;
        dense = std::min(dense, worst_end_acceleration(probe, u));
      }
      ASSERT_LE(got, dense + 1e-9) << "trial " << trial << ", joint " << u;
      // Within what the search's step can miss: |d accel / d v| <= 6 / h_min = 300 per s.
      ASSERT_GE(got, dense - 300.0 * 1e-4) << "trial " << trial << ", joint " << u;
      ASSERT_LE(got, central[u] + 1e-12) << "trial " << trial << ", joint " << u;
    }
  }
}

// The expected duration's profile on an arc of a shell at 20 mm, 1 rad long (20 mm), where only
// the tip's limits bind (phi at 0.25 rad/s and 0.71 rad/s^2, well inside the URDF's): from rest
// to rest it takes L / v + v / (f a) with f = 1/sqrt(2) of the acceleration along the path, and
// is symmetric about the arc's middle.
TEST(PlanProfile, TimesWhatIsLeftOfAPlanAtTheLimits) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  const double depth_mm = 20.0, half_rad = 0.5;
  TipPath plan;
  const int n = 2000;  // points 0.01 mm apart
  for (int i = 0; i <= n; ++i) {
    const double a = -half_rad + 2.0 * half_rad * i / n;
    plan.append(depth_mm * Eigen::Vector3d(std::sin(a), 0.0, std::cos(a)), 0, PathKind::kLine);
  }
  const PlanProfile profile(plan, 0.0, limits);
  const double length_mm = plan.length_mm();
  const double ramp_s = 5.0 / (20.0 / std::sqrt(2.0));
  const double whole_s = length_mm / 5.0 + ramp_s;
  EXPECT_NEAR(profile.remaining_s(0.0), whole_s, 0.01);
  EXPECT_NEAR(profile.remaining_s(-1.0), whole_s, 0.01);  // before the start: all of it
  EXPECT_NEAR(profile.remaining_s(0.5 * length_mm), 0.5 * whole_s, 0.01);
  // 5 mm before the end: at full speed until the braking distance v^2 / (2 f a) before it.
  const double braking_mm = 25.0 / (2.0 * 20.0 / std::sqrt(2.0));
  EXPECT_NEAR(profile.remaining_s(length_mm - 5.0), (5.0 - braking_mm) / 5.0 + ramp_s, 0.01);
  EXPECT_DOUBLE_EQ(profile.remaining_s(length_mm), 0.0);
  EXPECT_DOUBLE_EQ(profile.remaining_s(length_mm + 1.0), 0.0);
  EXPECT_DOUBLE_EQ(PlanProfile().remaining_s(3.0), 0.0);
}

// In a small shell near the entry point the joints bind: the same arc at 3 mm asks phi for
// 1.67 rad/s at the tip's 5 mm/s, over the URDF's 1.5 (0.9 of it used): the profile is slower
// than the tip's limits alone.
TEST(PlanProfile, InASmallShellTheJointSpeedLimitsIt) {
  const TimingLimits limits = TimingLimits::from(robot(), 5.0, 20.0);
  TipPath plan;
  const double depth_mm = 3.0;
  for (int i = 0; i <= 2000; ++i) {
    const double a = -0.5 + 1.0 * i / 2000;
    plan.append(depth_mm * Eigen::Vector3d(std::sin(a), 0.0, std::cos(a)), 0, PathKind::kLine);
  }
  const PlanProfile profile(plan, 0.0, limits);
  const double phi_speed_rad_s = 0.9 * 1.5;  // joint_fraction of the URDF's velocity
  EXPECT_GT(profile.remaining_s(0.0), plan.length_mm() / (phi_speed_rad_s * depth_mm));
  EXPECT_LT(profile.remaining_s(0.0), plan.length_mm() / (phi_speed_rad_s * depth_mm) + 1.0);
}

}  // namespace
}  // namespace vitreo::planner
