// The shared safety check: poses, straight motions and Hermite trajectories, each fault on its
// own, and the continuous path check against a dense resampling of the same path.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/safety/safety_check.hpp"

namespace vitreo::safety {
namespace {

constexpr double kR = 10.74;

// The sphere through the entry point with a constant sigma (fully correlated covariance).
RetinaModel sphere_model(double sigma_mm) {
  const SplineGrid grid =
      SplineGrid::covering(2, -1.35, 1.35, -1.35, 1.35, knot_spacing_rad(1.0, kR));
  Eigen::VectorXd points(grid.size());
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const double phi = grid.phi_min_rad + (i - 0.5) * grid.spacing_phi_rad;
      const double psi = grid.psi_min_rad + (j - 0.5) * grid.spacing_psi_rad;
      points[grid.index(i, j)] = std::max(2.0 * kR * direction(phi, psi).z(), 0.5);
    }
  }
  const CovarianceBand layout(grid);
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), sigma_mm * sigma_mm);
  return RetinaModel(BsplineSurface(grid, points), std::move(band), 0.0);
}

// The lens these tests' poses were chosen around (the configuration's nominal lens with a 1 mm
// margin; the default is 1.5 mm, to cover every eye preset's lens).
ProcedureConfig procedure_of_these_tests() {
  ProcedureConfig procedure;
  procedure.lens.centre_mm = {5.78, 0.0, 5.84};
  procedure.lens.axis = {0.7625, 0.0, -0.6470};
  procedure.lens.margin_mm = 1.0;
  return procedure;
}

class SafetyCheckTest : public ::testing::Test {
 protected:
  SafetyCheckTest()
      : procedure_(procedure_of_these_tests()),
        robot_(RobotModel::load(std::string(VITREO_SOURCE_DIR) + "/config/robot.urdf")),
        dut_(procedure_, SafetyCheckConfig{}, robot_) {
    dut_.set_model(sphere_model(0.05));
  }
  // Insertion depth at which the tip sphere is exactly `clearance` from the bound, along the
  // ray (phi, psi) near the axis (where the wall faces the ray).
  double depth_for_axial_gap(double phi, double psi, double gap_mm) const {
    return dut_.surface()->bound_radius_mm(phi, psi) - procedure_.instrument_radius_mm - gap_mm;
  }
  // The tip's least clearance along the trajectory, sampled every 100 us (about 0.5 um).
  double dense_min_clearance_mm(const std::vector<Waypoint>& w) const {
    double least = std::numeric_limits<double>::infinity();
    size_t hint = 0;
    for (int64_t t = w.front().utime; t <= w.back().utime; t += 100) {
      least = std::min(least, dut_.tip_clearance_mm(sample_waypoints(w, t, &hint).position));
    }
    return least;
  }
  ProcedureConfig procedure_;
  RobotModel robot_;
  SafetyCheck dut_;
};

TEST_F(SafetyCheckTest, PoseFaults) {
  const double z_ok = depth_for_axial_gap(0.1, 0.05, 1.0);
  EXPECT_TRUE(dut_.check_pose({0.1, 0.05, 0.0, z_ok}).ok());
  // A planner bug 0.3 mm past the bound surface.
  const double z_past = dut_.surface()->bound_radius_mm(0.1, 0.05) + 0.3;
  const PoseReport past = dut_.check_pose({0.1, 0.05, 0.0, std::min(z_past, 23.9)});
  EXPECT_EQ(past.fault, Fault::kMargin);
  EXPECT_LT(past.tip_clearance_mm, 0.0);
  // Just inside the margin.
  EXPECT_EQ(dut_.check_pose({0.1, 0.05, 0.0, depth_for_axial_gap(0.1, 0.05, 0.45)}).fault,
            Fault::kMargin);
  EXPECT_EQ(dut_.check_pose({0.1, 0.05, 0.0, 2.0}).fault, Fault::kTrocar);
  EXPECT_EQ(dut_.check_pose({0.1, 0.05, 0.0, NAN}).fault, Fault::kNonFinite);
  EXPECT_EQ(dut_.check_pose({1.5, 0.05, 0.0, 8.0}).fault, Fault::kJointLimit);
  // Straight at the lens centre.
  const LensConfig& lens = procedure_.lens;
  const DirectionDepth at_lens =
      to_direction_depth({lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]});
  EXPECT_EQ(dut_.check_pose({at_lens.phi, at_lens.psi, 0.0, 5.0}).fault, Fault::kLensCone);
  // An extra clearance request (e.g. the stopping distance) tightens the same pose.
  EXPECT_EQ(dut_.check_pose({0.1, 0.05, 0.0, z_ok}, 0.6).fault, Fault::kMargin);
}

TEST_F(SafetyCheckTest, ThePoseCheckExceptClearanceFindsEveryOtherFault) {
  // Past the bound and within the margin pass (what the stop room asks of a stop's end) ...
  const double z_past = dut_.surface()->bound_radius_mm(0.1, 0.05) + 0.3;
  EXPECT_TRUE(dut_.check_pose_except_clearance({0.1, 0.05, 0.0, std::min(z_past, 23.9)}).ok());
  EXPECT_TRUE(
      dut_.check_pose_except_clearance({0.1, 0.05, 0.0, depth_for_axial_gap(0.1, 0.05, 0.45)})
          .ok());
  // ... every other fault of check_pose is found.
  const double trocar_end_mm = procedure_.trocar_end_depth_mm;
  EXPECT_TRUE(dut_.check_pose_except_clearance({0.1, 0.05, 0.0, trocar_end_mm}).ok());
  EXPECT_EQ(dut_.check_pose_except_clearance({0.1, 0.05, 0.0, trocar_end_mm - 0.001}).fault,
            Fault::kTrocar);
  EXPECT_EQ(dut_.check_pose_except_clearance({0.1, 0.05, 0.0, NAN}).fault, Fault::kNonFinite);
  EXPECT_EQ(dut_.check_pose_except_clearance({1.5, 0.05, 0.0, 8.0}).fault, Fault::kJointLimit);
  const LensConfig& lens = procedure_.lens;
  const DirectionDepth at_lens =
      to_direction_depth({lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]});
  EXPECT_EQ(dut_.check_pose_except_clearance({at_lens.phi, at_lens.psi, 0.0, 5.0}).fault,
            Fault::kLensCone);
  SafetyCheck fresh(procedure_, SafetyCheckConfig{}, robot_);
  EXPECT_EQ(fresh.check_pose_except_clearance({0.0, 0.0, 0.0, 6.0}).fault, Fault::kNoModel);
}

TEST_F(SafetyCheckTest, NoModelMeansNoGeometricPass) {
  SafetyCheck fresh(procedure_, SafetyCheckConfig{}, robot_);
  EXPECT_EQ(fresh.check_pose({0.0, 0.0, 0.0, 6.0}).fault, Fault::kNoModel);
}

TEST_F(SafetyCheckTest, ShaftLensDistanceWithFcl) {
  // Pointing away from the lens the shaft is far from it; pointing at it, the distance is
  // negative once the shaft reaches the lens.
  EXPECT_GT(dut_.shaft_lens_distance_mm({-0.5, 0.0, 0.0, 10.0}), 2.0);
  const LensConfig& lens = procedure_.lens;
  const DirectionDepth at_lens =
      to_direction_depth({lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]});
  EXPECT_LE(dut_.shaft_lens_distance_mm({at_lens.phi, at_lens.psi, 0.0, at_lens.depth_mm}), 0.0);
}

TEST_F(SafetyCheckTest, TheCheapShaftLensBoundNeverExceedsFclsDistanceAndClearsMostPoses) {
  // Random poses, many of them pointing past the lens (it lies towards +x): the bound is below
  // FCL's distance wherever that is positive, never positive where the shaft meets the lens, and
  // clears the margin on its own for most poses that FCL does.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> angle(-1.2, 1.2), depth(3.0, 22.0);
  const double limit = procedure_.lens.margin_mm;
  int clear = 0, cleared_by_bound = 0;
  double closest_gap_mm = std::numeric_limits<double>::infinity();
  for (int trial = 0; trial < 4000; ++trial) {
    const JointVector q{angle(rng), angle(rng), 0.0, depth(rng)};
    const double exact = dut_.shaft_lens_distance_mm(q);
    const double bound = dut_.shaft_lens_distance_lower_bound_mm(q);
    // (FCL's negative distances are penetration depths: there the bound only needs to be <= 0.)
    ASSERT_LE(std::max(bound, 0.0), std::max(exact, 0.0) + 1e-9) << "trial " << trial;
    if (exact > 0.0) closest_gap_mm = std::min(closest_gap_mm, exact - bound);
    if (exact >= limit) ++clear;
    if (bound >= limit) ++cleared_by_bound;
  }
  EXPECT_GT(cleared_by_bound, clear / 2) << cleared_by_bound << " of " << clear;
  EXPECT_LT(closest_gap_mm, 0.05) << "the bound is nowhere tight";
}

TEST_F(SafetyCheckTest, MotionThroughTheLensConeIsCaughtBetweenSafeEnds) {
  // Two poses on either side of the cone in psi (it spans about |psi| < 0.9 at phi = 0.5).
  const JointVector a{0.5, -1.0, 0.0, 4.0}, b{0.5, 1.0, 0.0, 4.0};
  ASSERT_TRUE(dut_.check_pose(a).ok());
  ASSERT_TRUE(dut_.check_pose(b).ok());
  EXPECT_EQ(dut_.check_motion(a, b).fault, Fault::kLensCone);
}

TEST_F(SafetyCheckTest, TrajectoryLimitFaults) {
  const double z = 8.0;
  std::vector<Waypoint> w(3);
  for (size_t i = 0; i < w.size(); ++i) {
    w[i].utime = static_cast<int64_t>(i) * 100000;
    w[i].position = {-0.3, 0.0, 0.0, z};
  }
  EXPECT_TRUE(dut_.check_waypoints(w).ok());

  auto fast = w;  // phi by 0.3 rad in 0.1 s: 3 rad/s > 1.5 rad/s
  fast[1].position[kPhi] = 0.0;
  EXPECT_EQ(dut_.check_waypoints(fast).fault, Fault::kVelocityLimit);

  auto jerky = w;  // 0.01 rad in 0.1 s with zero end velocities: 6 * 0.01 / 0.01 = 6 rad/s^2 peak
  jerky[1].position[kPhi] = -0.3 + 0.012;
  EXPECT_EQ(dut_.check_waypoints(jerky).fault, Fault::kAccelerationLimit);

  auto beyond = w;  // through the insertion limit (24 mm)
  beyond[1].position[kInsertion] = 24.5;
  EXPECT_EQ(dut_.check_waypoints(beyond).fault, Fault::kJointLimit);

  auto nan = w;
  nan[2].velocity[kPsi] = NAN;
  EXPECT_EQ(dut_.check_waypoints(nan).fault, Fault::kNonFinite);

  auto backwards = w;
  backwards[2].utime = backwards[1].utime;
  EXPECT_EQ(dut_.check_waypoints(backwards).fault, Fault::kTiming);

  // The cubic dips 0.2 mm below the trocar's end between waypoints just outside it.
  std::vector<Waypoint> trocar(2);
  trocar[1].utime = 400000;
  trocar[0].position = trocar[1].position = {-0.3, 0.0, 0.0, 3.6};
  trocar[0].velocity[kInsertion] = -2.0;
  trocar[1].velocity[kInsertion] = 2.0;
  EXPECT_EQ(dut_.check_waypoints(trocar).fault, Fault::kTrocar);
}

TEST_F(SafetyCheckTest, HermiteBulgePastTheMarginIsCaughtBetweenSafeWaypoints) {
  // Both waypoints keep 1 mm, but their velocities push the cubic 0.9 mm deeper in between.
  const double z = depth_for_axial_gap(0.0, 0.0, 1.0);
  std::vector<Waypoint> w(2);
  w[0].utime = 0;
  w[1].utime = 400000;
  w[0].position = w[1].position = {0.0, 0.0, 0.0, z};
  w[0].velocity[kInsertion] = 9.0;
  w[1].velocity[kInsertion] = -9.0;  // peak excursion h (v0 - v1) / 8 = 0.9 mm
  ASSERT_TRUE(dut_.check_pose(w[0].position).ok());
  const PathReport report = dut_.check_waypoints(w);
  EXPECT_EQ(report.fault, Fault::kMargin);
  EXPECT_GT(report.utime, 0);
  EXPECT_LT(report.utime, 400000);
}

TEST_F(SafetyCheckTest, AcceptedPathsHoldTheMarginWhenResampledDensely) {
  // Random smooth trajectories near the bound: whenever the check accepts one, a resampling at
  // 100 us (about 0.5 um of travel) never finds the tip closer than the margin.
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> angle(-0.6, 0.3), unit(0.0, 1.0);
  int accepted = 0, rejected = 0;
  for (int trial = 0; trial < 60; ++trial) {
    // A slow sweep whose depth follows the bound at a gap oscillating around the margin.
    const double phi0 = angle(rng), psi0 = angle(rng), dphi = 0.1 * (unit(rng) - 0.5),
                 dpsi = 0.1 * (unit(rng) - 0.5), gap0 = 0.4 + 0.6 * unit(rng),
                 phase = 6.28 * unit(rng);
    std::vector<Waypoint> w(11);
    for (size_t i = 0; i < w.size(); ++i) {
      const double t = 0.1 * static_cast<double>(i);
      const double phi = phi0 + dphi * t, psi = psi0 + dpsi * t;
      w[i].utime = static_cast<int64_t>(i) * 100000;
      w[i].position = {phi, psi, 0.0,
                       depth_for_axial_gap(phi, psi, gap0 + 0.2 * std::sin(3.0 * t + phase))};
    }
    for (size_t i = 0; i < w.size(); ++i) {  // Catmull-Rom velocities, at rest at both ends
      if (i == 0 || i + 1 == w.size()) continue;
      for (int j = 0; j < kNumJoints; ++j) {
        const auto u = static_cast<size_t>(j);
        w[i].velocity[u] = (w[i + 1].position[u] - w[i - 1].position[u]) / 0.2;
      }
    }
    const PathReport report = dut_.check_waypoints(w);
    if (!report.ok()) {
      ++rejected;
      continue;
    }
    ++accepted;
    const double dense_min = dense_min_clearance_mm(w);
    EXPECT_GE(dense_min, dut_.margin_mm()) << "trial " << trial;
    EXPECT_GE(dense_min + 1e-9, report.min_tip_clearance_mm) << "trial " << trial;
  }
  EXPECT_GT(accepted, 5);
  EXPECT_GT(rejected, 2);
}

TEST_F(SafetyCheckTest, AcceptedPathsHoldTheMarginWhereASlowSegmentMeetsAFastOne) {
  // The first sample of a segment is where the one before it ended, and it must clear the
  // margin by this segment's own sampling slack: a short slow segment's end, checked with its
  // own small slack only, left up to half of the next segment's first sample interval
  // unchecked (the tip 2-3 um inside the margin in accepted trajectories).
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double phi = 0.1, psi = 0.05;
  auto depth_for_clearance = [&](double clearance_mm) {
    double lo = 5.0, hi = 23.9;
    for (int i = 0; i < 60; ++i) {
      const double z = 0.5 * (lo + hi);
      (dut_.tip_clearance_mm({phi, psi, 0.0, z}) > clearance_mm ? lo : hi) = z;
    }
    return lo;
  };
  int accepted = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const double v = 0.05 + 1.5 * unit(rng);               // inwards at the join [mm/s]
    const double h0 = v / 50.0 * (1.6 + 2.0 * unit(rng));  // a short first segment [s]
    const double eps = 1e-5 + 1e-3 * unit(rng);
    const double z0 = depth_for_clearance(dut_.margin_mm() + eps + 0.5 * v * h0);
    const double h1 = 0.01 + 0.2 * unit(rng);
    std::vector<Waypoint> w(3);
    w[0].position = {phi, psi, 0.0, z0 - 0.5 * v * h0};
    w[1].utime = static_cast<int64_t>(h0 * 1e6);
    w[1].position = {phi, psi, 0.0, z0};
    w[1].velocity = {0.0, 0.0, 0.0, v};
    w[2].utime = w[1].utime + static_cast<int64_t>(h1 * 1e6);
    w[2].position = {phi, psi, 0.0, z0 - 0.1 * unit(rng)};
    w[2].velocity = {0.0, 0.0, 0.0, -2.0 * unit(rng)};
    if (!dut_.check_waypoints(w).ok()) continue;
    ++accepted;
    const double dense_min = dense_min_clearance_mm(w);
    ASSERT_GE(dense_min, dut_.margin_mm()) << "trial " << trial;
  }
  EXPECT_GT(accepted, 30);
}

// Clearances are 1-Lipschitz in the tip's position, so a sample the one before it proves clear
// (its clearance less the tip's travel between them) is not queried. Far from the wall most
// samples are proven that way; a dip into the margin between far stretches is still found, in
// its own segment, and what is reported as the least clearance never exceeds the dense one.
TEST_F(SafetyCheckTest, SamplesProvenByTheOneBeforeNeedNoQueryAndADipIsStillFound) {
  auto sweep = [&](double dip_gap_mm) {
    std::vector<Waypoint> w(13);
    for (size_t i = 0; i < w.size(); ++i) {
      const double phi = -0.5 + 0.05 * static_cast<double>(i);
      const double gap_mm = i == 7 ? dip_gap_mm : 1.6;
      w[i].utime = static_cast<int64_t>(i) * 500000;
      w[i].position = {phi, 0.05, 0.0, depth_for_axial_gap(phi, 0.05, gap_mm)};
    }
    for (size_t i = 1; i + 1 < w.size(); ++i) {  // Catmull-Rom velocities, at rest at the ends
      for (int j = 0; j < kNumJoints; ++j) {
        const auto u = static_cast<size_t>(j);
        w[i].velocity[u] = (w[i + 1].position[u] - w[i - 1].position[u]) / 1.0;
      }
    }
    return w;
  };
  const std::vector<Waypoint> far = sweep(1.6);
  const PathReport clear = dut_.check_waypoints(far);
  ASSERT_TRUE(clear.ok()) << clear.describe();
  EXPECT_GT(clear.samples, 200);
  EXPECT_LT(clear.distance_queries, clear.samples / 4);
  EXPECT_GE(dense_min_clearance_mm(far) + 1e-9, clear.min_tip_clearance_mm);
  // The dip: 1.6 mm clear everywhere but at waypoint 7, 0.45 mm (inside the 0.5 mm margin).
  const std::vector<Waypoint> dipping = sweep(0.45);
  ASSERT_LT(dense_min_clearance_mm(dipping), dut_.margin_mm());
  const PathReport dip = dut_.check_waypoints(dipping);
  EXPECT_EQ(dip.fault, Fault::kMargin);
  EXPECT_TRUE(dip.segment == 6 || dip.segment == 7) << dip.describe();
  // Just clear of it at the waypoint (0.55 mm): accepted, and the dense resampling agrees.
  const std::vector<Waypoint> close = sweep(0.55);
  const PathReport near = dut_.check_waypoints(close);
  EXPECT_TRUE(near.ok()) << near.describe();
  EXPECT_GE(dense_min_clearance_mm(close), dut_.margin_mm());
  EXPECT_GT(near.distance_queries, clear.distance_queries);
  // A straight motion far from the wall, and one into it.
  const JointVector from{-0.2, 0.05, 0.0, depth_for_axial_gap(-0.2, 0.05, 1.6)};
  const JointVector to{0.2, 0.05, 0.0, depth_for_axial_gap(0.2, 0.05, 1.6)};
  const PathReport straight = dut_.check_motion(from, to);
  ASSERT_TRUE(straight.ok()) << straight.describe();
  EXPECT_LT(straight.distance_queries, straight.samples / 4);
  const JointVector into{0.2, 0.05, 0.0, depth_for_axial_gap(0.2, 0.05, 0.3)};
  EXPECT_EQ(dut_.check_motion(from, into).fault, Fault::kMargin);
}

// A motion from a pose 4 um beyond the margin: its first sample is clear of the margin but
// not of the margin plus the sampling slack (half the travel to the next sample, 45 um here).
// That part of the segment is sampled again, finer. Away from the bound the motion is
// accepted, and a dense resampling keeps the margin; towards it, it is still rejected. Before,
// both were rejected, and a robot resting 10 um beyond a bound that moved in could not leave.
TEST_F(SafetyCheckTest, AMotionFromAPoseJustBeyondTheMarginIsSampledFinerNotRejected) {
  // The depth on the axis that leaves the tip 4 um beyond the margin, by bisection.
  const double target_mm = dut_.margin_mm() + 0.004;
  double lo = depth_for_axial_gap(0.0, 0.0, 1.0), hi = depth_for_axial_gap(0.0, 0.0, 0.0);
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (dut_.tip_clearance_mm({0.0, 0.0, 0.0, mid}) > target_mm ? lo : hi) = mid;
  }
  const double z = lo;
  auto motion = [&](double dz_mm) {
    std::vector<Waypoint> w(2);
    w[0].utime = 0;
    w[1].utime = 300000;  // at rest at both ends: peak speed 1.5 * 0.06 / 0.3 = 0.3 mm/s
    w[0].position = {0.0, 0.0, 0.0, z};
    w[1].position = {0.0, 0.0, 0.0, z + dz_mm};
    return w;
  };
  const std::vector<Waypoint> away = motion(-0.06), towards = motion(0.06);
  ASSERT_NEAR(dut_.tip_clearance_mm(away[0].position), target_mm, 1e-6);
  const PathReport leaving = dut_.check_waypoints(away);
  EXPECT_TRUE(leaving.ok()) << leaving.describe();
  const double dense_min = dense_min_clearance_mm(away);
  EXPECT_GE(dense_min, dut_.margin_mm());
  EXPECT_GE(dense_min + 1e-9, leaving.min_tip_clearance_mm);
  EXPECT_EQ(dut_.check_waypoints(towards).fault, Fault::kMargin);
}

TEST_F(SafetyCheckTest, AStopToANonFiniteEndFails) {
  const JointVector q{0.1, 0.05, 0.0, 12.0};
  ASSERT_TRUE(dut_.check_pose(q).ok());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(dut_.check_stop(q, {nan, 0.05, 0.0, 12.0}).fault, Fault::kNonFinite);
  EXPECT_EQ(dut_.check_stop(q, dut_.stop_end(q, {nan, 0.0, 0.0, 0.0}, 0.5)).fault,
            Fault::kNonFinite);
}

TEST_F(SafetyCheckTest, StopIsCheckedAlongItsJointLineNotAsABall) {
  // At 0.15 mm beyond the margin, near the axis where the wall faces the ray: a stop of 0.3 mm
  // along the shell stays clear (a ball of its length would not), one into the wall does not.
  const double z = depth_for_axial_gap(0.0, 0.0, dut_.margin_mm() + 0.15);
  const JointVector q{0.0, 0.0, 0.0, z};
  const double f = 0.5;
  const double phi_rate = std::sqrt(0.3 * 2.0 * f * robot_.limits(kPhi).acceleration / z);
  const JointVector along = dut_.stop_end(q, {phi_rate, 0.0, 0.0, 0.0}, f);
  EXPECT_NEAR(tip_travel_bound_mm(q, along), 0.3, 1e-9);
  EXPECT_TRUE(dut_.check_stop(q, along).ok());
  EXPECT_FALSE(dut_.check_pose(q, tip_travel_bound_mm(q, along)).ok());

  const double z_rate = std::sqrt(0.3 * 2.0 * f * robot_.limits(kInsertion).acceleration);
  const JointVector into = dut_.stop_end(q, {0.0, 0.0, 0.0, z_rate}, f);
  EXPECT_NEAR(tip_travel_bound_mm(q, into), 0.3, 1e-9);
  const PoseReport report = dut_.check_stop(q, into);
  EXPECT_EQ(report.fault, Fault::kMargin);
  EXPECT_LT(report.tip_clearance_mm, dut_.margin_mm());
}

class SafetyCheckStops : public SafetyCheckTest, public ::testing::WithParamInterface<double> {};

TEST_P(SafetyCheckStops, AcceptedStopsHoldTheMarginWhenResampledDensely) {
  // Random stops near the bound at up to ~6 mm/s in random directions: whenever check_stop
  // accepts one, 2000 poses along its joint line all keep the margin, and the path clearance
  // asked for beyond it.
  const double path_mm = GetParam();
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> angle(-0.6, 0.3), unit(-1.0, 1.0), gap(0.5, 1.2);
  int accepted = 0, rejected = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const double phi = angle(rng), psi = angle(rng);
    const JointVector q{phi, psi, 0.0, depth_for_axial_gap(phi, psi, gap(rng))};
    const JointVector v{0.3 * unit(rng), 0.3 * unit(rng), 0.0, 6.0 * unit(rng)};
    const JointVector end = dut_.stop_end(q, v, 0.5);
    if (!dut_.check_stop(q, end, 0.0, path_mm).ok()) {
      ++rejected;
      continue;
    }
    ++accepted;
    double dense_min = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= 2000; ++k) {
      JointVector at;
      for (size_t u = 0; u < at.size(); ++u) at[u] = q[u] + (end[u] - q[u]) * k / 2000.0;
      dense_min = std::min(dense_min, dut_.tip_clearance_mm(at));
    }
    EXPECT_GE(dense_min, dut_.margin_mm() + path_mm) << "trial " << trial;
  }
  EXPECT_GT(accepted, 40);
  EXPECT_GT(rejected, 20);
}

INSTANTIATE_TEST_SUITE_P(PathClearance, SafetyCheckStops, ::testing::Values(0.0, 0.01, 0.1));

TEST_F(SafetyCheckTest, FromUtimeSkipsThePastPart) {
  // The first segment goes through the trocar zone; checked from after it, the rest is fine.
  std::vector<Waypoint> w(3);
  w[0].utime = 0;
  w[1].utime = 500000;
  w[2].utime = 1000000;
  w[0].position = {0.0, 0.0, 0.0, 3.0};
  w[1].position = {0.0, 0.0, 0.0, 5.0};
  w[2].position = {0.0, 0.0, 0.0, 5.5};
  w[1].velocity[kInsertion] = 2.0;
  EXPECT_EQ(dut_.check_waypoints(w).fault, Fault::kTrocar);
  EXPECT_TRUE(dut_.check_waypoints(w, 500000).ok());
}

TEST_F(SafetyCheckTest, PoseClearanceIsDeterministicAndNearTheAxialGapNearTheAxis) {
  const JointVector q{0.2, -0.1, 0.0, depth_for_axial_gap(0.2, -0.1, 0.8)};
  const PoseReport a = dut_.check_pose(q);
  // Another check built on the same model gives the same bits, also after other queries.
  SafetyCheck other(procedure_, SafetyCheckConfig{}, robot_);
  other.set_model(sphere_model(0.05));
  other.check_pose({-0.3, 0.2, 0.0, 9.0});
  const PoseReport b = other.check_pose(q);
  EXPECT_EQ(a.tip_clearance_mm, b.tip_clearance_mm);
  EXPECT_EQ(dut_.check_pose(q).tip_clearance_mm, a.tip_clearance_mm);
  EXPECT_LE(a.tip_clearance_mm, 0.8);
  EXPECT_GT(a.tip_clearance_mm, 0.7);
}

}  // namespace
}  // namespace vitreo::safety
