// The OCT sensor: exact without disturbances, and each disturbance's statistics within 5 % of
// the configuration over a long run.
#include <gtest/gtest.h>

#include "vitreo/core/geometry.hpp"
#include "vitreo/robot_sim/oct_sensor.hpp"

namespace vitreo::robot_sim {
namespace {

EyeModel sphere_eye() {
  EyePreset p;
  p.name = "sphere";
  p.fovea.depth_mm = 0.0;
  p.optic_disc.rim_height_mm = 0.0;
  p.optic_disc.cup_depth_mm = 0.0;
  p.deviations.amplitude_mm = 0.0;
  return EyeModel(p);
}

RobotSimConfig quiet_config() {
  RobotSimConfig c;
  c.disturbances = DisturbanceConfig::none();
  return c;
}

/// An OCT origin 2 mm in front of the far wall of the 10.74 mm sphere, looking at it.
struct Pose {
  Eigen::Vector3d origin, axis;
  double truth_mm;
};
Pose facing_wall(double gap_mm) {
  const Eigen::Vector3d axis = direction(0.1, -0.05);
  const double r = 2.0 * 10.74 * axis.z();  // chord of the sphere through the RCM origin
  return {(r - gap_mm) * axis, axis, gap_mm};
}

TEST(OctSensor, WithoutDisturbancesReadsTheTrueDistance) {
  const EyeModel eye = sphere_eye();
  OctSensor oct(quiet_config(), 1);
  for (double gap : {0.0001, 0.5, 2.0, 3.69}) {
    const Pose p = facing_wall(gap);
    const OctReading r = oct.scan(eye, p.origin, p.axis, {});
    ASSERT_TRUE(r.delivered);
    ASSERT_TRUE(r.in_range);
    EXPECT_NEAR(r.distance_mm, gap, 1e-9);
  }
  const Pose far = facing_wall(3.75);
  EXPECT_FALSE(oct.scan(eye, far.origin, far.axis, {}).in_range);
  // The moving retina: 10 um outward, the reading grows by that much (normal incidence).
  const Eigen::Vector3d axis(0, 0, 1);
  const Eigen::Vector3d origin(0, 0, 2.0 * 10.74 - 1.0);
  EyePose pose;
  pose.pulse_mm = 0.010;
  EXPECT_NEAR(oct.scan(eye, origin, axis, pose).distance_mm, 1.010, 1e-9);
}

TEST(OctSensor, NoiseHasTheConfiguredDeviation) {
  const EyeModel eye = sphere_eye();
  RobotSimConfig c = quiet_config();
  c.disturbances.oct_noise_sd_mm = 0.020;
  OctSensor oct(c, 3);
  const Pose p = facing_wall(2.0);
  double sum = 0.0, square = 0.0;
  constexpr int kScans = 40000;
  for (int i = 0; i < kScans; ++i) {
    const double e = oct.scan(eye, p.origin, p.axis, {}).distance_mm - p.truth_mm;
    sum += e;
    square += e * e;
  }
  const double mean = sum / kScans;
  EXPECT_NEAR(mean, 0.0, 5.0 * 0.020 / std::sqrt(kScans));
  EXPECT_NEAR(std::sqrt(square / kScans - mean * mean), 0.020, 0.05 * 0.020);
}

TEST(OctSensor, DropoutsComeInBurstsAtTheConfiguredRate) {
  const EyeModel eye = sphere_eye();
  RobotSimConfig c = quiet_config();
  c.disturbances.dropout_fraction = 0.1;
  c.disturbances.dropout_mean_burst_scans = 10.0;
  OctSensor oct(c, 5);
  const Pose p = facing_wall(2.0);
  constexpr int kScans = 400000;  // ~4000 bursts
  int lost = 0, bursts = 0;
  bool previous = true;
  for (int i = 0; i < kScans; ++i) {
    const bool delivered = oct.scan(eye, p.origin, p.axis, {}).delivered;
    lost += !delivered;
    bursts += previous && !delivered;
    previous = delivered;
  }
  EXPECT_EQ(oct.dropped(), lost);
  EXPECT_NEAR(static_cast<double>(lost) / kScans, 0.1, 0.05 * 0.1);
  EXPECT_NEAR(static_cast<double>(lost) / bursts, 10.0, 0.05 * 10.0);
}

TEST(OctSensor, SpuriousPeaksAreUniformWithinRange) {
  const EyeModel eye = sphere_eye();
  RobotSimConfig c = quiet_config();
  c.disturbances.spurious_fraction = 0.05;
  OctSensor oct(c, 9);
  const Pose p = facing_wall(2.0);
  constexpr int kScans = 100000;
  int spurious = 0;
  double sum = 0.0;
  for (int i = 0; i < kScans; ++i) {
    const OctReading r = oct.scan(eye, p.origin, p.axis, {});
    ASSERT_TRUE(r.in_range);
    if (r.spurious) {
      ++spurious;
      sum += r.distance_mm;
      EXPECT_GE(r.distance_mm, 0.0);
      EXPECT_LE(r.distance_mm, c.oct_range_mm);
    } else {
      EXPECT_NEAR(r.distance_mm, 2.0, 1e-9);
    }
  }
  EXPECT_NEAR(static_cast<double>(spurious) / kScans, 0.05, 0.05 * 0.05);
  EXPECT_NEAR(sum / spurious, 0.5 * c.oct_range_mm, 0.05 * 0.5 * c.oct_range_mm);
}

TEST(OctSensor, StreamsAreIndependent) {
  // Switching dropouts on does not change the noise drawn for the scans that are delivered.
  const EyeModel eye = sphere_eye();
  RobotSimConfig noisy = quiet_config();
  noisy.disturbances.oct_noise_sd_mm = 0.02;
  RobotSimConfig both = noisy;
  both.disturbances.dropout_fraction = 0.2;
  OctSensor a(noisy, 4), b(both, 4);
  const Pose p = facing_wall(2.0);
  int compared = 0;
  for (int i = 0; i < 2000; ++i) {
    const OctReading ra = a.scan(eye, p.origin, p.axis, {});
    const OctReading rb = b.scan(eye, p.origin, p.axis, {});
    if (rb.delivered) {
      EXPECT_EQ(ra.distance_mm, rb.distance_mm);
      ++compared;
    }
  }
  // Both premises: b did drop about a fifth, and the rest were compared. Dropouts come in bursts
  // (mean length 10), so the count's sd over 2000 scans is about 70, not a binomial's 18.
  EXPECT_NEAR(static_cast<double>(b.dropped()), 400.0, 250.0);
  EXPECT_EQ(compared + b.dropped(), 2000);
}

}  // namespace
}  // namespace vitreo::robot_sim
