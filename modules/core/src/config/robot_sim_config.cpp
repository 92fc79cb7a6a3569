#include "vitreo/core/config/robot_sim_config.hpp"

#include <cmath>

namespace vitreo {

PatientMovementConfig PatientMovementConfig::from_section(const config::Section& s) {
  PatientMovementConfig c;
  const auto count = static_cast<size_t>(s.integer("shifts", 0, 1000));
  const std::vector<double> start = s.numbers("shift_start_s", count);
  const std::vector<double> duration = s.numbers("shift_duration_s", count);
  const std::vector<double> offset = s.numbers("shift_offset_mm", 3 * count);
  for (size_t i = 0; i < count; ++i) {
    RigidShift shift;
    shift.start_s = start[i];
    shift.duration_s = duration[i];
    shift.offset_mm = {offset[3 * i], offset[3 * i + 1], offset[3 * i + 2]};
    if (shift.start_s < 0.0) s.fail("shift_start_s", "every start must be >= 0");
    if (shift.duration_s < 0.0 || shift.duration_s > 600.0) {
      s.fail("shift_duration_s", "every duration must be in [0, 600] s");
    }
    const double size = std::sqrt(shift.offset_mm[0] * shift.offset_mm[0] +
                                  shift.offset_mm[1] * shift.offset_mm[1] +
                                  shift.offset_mm[2] * shift.offset_mm[2]);
    if (size > 2.0) s.fail("shift_offset_mm", "a shift larger than 2 mm is not a patient movement");
    c.scheduled.push_back(shift);
  }
  c.random_per_minute = s.number("random_per_minute", 0.0, 60.0);
  c.random_min_mm = s.number("random_min_mm", 0.0, 2.0);
  c.random_max_mm = s.number("random_max_mm", 0.0, 2.0);
  if (c.random_max_mm < c.random_min_mm) s.fail("random_max_mm", "must be >= random_min_mm");
  c.random_drift_fraction = s.number("random_drift_fraction", 0.0, 1.0);
  c.random_drift_duration_s = s.number("random_drift_duration_s", 0.0, 600.0);
  c.random_max_offset_mm = s.number("random_max_offset_mm", 0.0, 5.0);
  if (c.random_per_minute > 0.0 && c.random_max_offset_mm < c.random_max_mm) {
    s.fail("random_max_offset_mm", "must be >= random_max_mm when random shifts are on");
  }
  return c;
}

DisturbanceConfig DisturbanceConfig::from_section(const config::Section& s) {
  DisturbanceConfig c;
  c.oct_noise_sd_mm = s.number("oct_noise_sd_mm", 0.0, 1.0);
  c.heartbeat_sd_mm = s.number("heartbeat_sd_mm", 0.0, 0.5);
  c.heartbeat_hz = s.number("heartbeat_hz", 0.1, 5.0);
  c.breathing_sd_mm = s.number("breathing_sd_mm", 0.0, 0.5);
  c.breathing_hz = s.number("breathing_hz", 0.01, 2.0);
  c.dropout_fraction = s.number("dropout_fraction", 0.0, 0.9);
  c.dropout_mean_burst_scans = s.number("dropout_mean_burst_scans", 1.0, 1e6);
  // Bursts of mean length L make a fraction f only if entering one per scan, f / (L (1 - f)),
  // is a probability.
  if (c.dropout_fraction / (c.dropout_mean_burst_scans * (1.0 - c.dropout_fraction)) > 1.0) {
    s.fail("dropout_mean_burst_scans",
           "too short for dropout_fraction: bursts of mean length L give a fraction f only for "
           "L >= f / (1 - f)");
  }
  c.spurious_fraction = s.number("spurious_fraction", 0.0, 0.5);
  c.patient_movement = PatientMovementConfig::from_section(s.section("patient_movement"));
  return c;
}

DisturbanceConfig DisturbanceConfig::none() {
  DisturbanceConfig c;
  c.oct_noise_sd_mm = 0.0;
  c.heartbeat_sd_mm = 0.0;
  c.breathing_sd_mm = 0.0;
  c.dropout_fraction = 0.0;
  c.spurious_fraction = 0.0;
  c.patient_movement = PatientMovementConfig{};
  return c;
}

RobotSimConfig RobotSimConfig::from_section(const config::Section& s) {
  RobotSimConfig c;
  c.eye_file = s.existing_file("eye");
  c.control_rate_hz = s.number("control_rate_hz", 100.0, 10000.0);
  c.oct_rate_hz = s.number("oct_rate_hz", 1.0, 10000.0);
  if (c.oct_rate_hz > c.control_rate_hz) s.fail("oct_rate_hz", "must not exceed control_rate_hz");
  c.oct_range_mm = s.number("oct_range_mm", 0.1, 20.0);
  c.command_timeout_s = s.number("command_timeout_s", 0.001, 1.0);
  c.status_rate_hz = s.number("status_rate_hz", 0.1, 100.0);
  c.tracking_time_constant_s = s.number("tracking_time_constant_s", 0.0001, 1.0);
  if (c.tracking_time_constant_s * c.control_rate_hz < 1.0) {
    s.fail("tracking_time_constant_s", "must be at least one control period (stability)");
  }
  c.truth_voxel_mm = s.number("truth_voxel_mm", 0.05, 1.0);
  c.disturbances = DisturbanceConfig::from_section(s.section("disturbances"));
  return c;
}

}  // namespace vitreo
