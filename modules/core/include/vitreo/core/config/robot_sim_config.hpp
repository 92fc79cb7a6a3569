#pragma once
// Configuration of the robot_sim node (the `robot_sim` section): rates, the eye preset, the
// robot's own command watchdog, the truth grid, and every disturbance of the simulated patient
// and sensor. Defaults are the paper's numbers (docs/simulator.md).

#include <array>
#include <string>
#include <vector>

#include "vitreo/core/config.hpp"

namespace vitreo {

/// One rigid shift of the eye (patient movement) relative to the robot.
struct RigidShift {
  double start_s = 0.0;                      // robot time at which it starts [s]
  double duration_s = 0.0;                   // 0: a step; > 0: a smooth drift over this long
  std::array<double, 3> offset_mm{0, 0, 0};  // displacement it adds, RCM frame [mm]
};

/// Patient movement: scheduled shifts plus, optionally, random ones (seeded).
struct PatientMovementConfig {
  std::vector<RigidShift>
      scheduled;                   // keys shifts, shift_start_s, shift_duration_s, shift_offset_mm
  double random_per_minute = 0.0;  // mean rate of random shifts (0: none)
  double random_min_mm = 0.05;     // size of each random shift, uniform in [min, max]
  double random_max_mm = 0.5;
  double random_drift_fraction = 0.5;  // share of random shifts that are slow drifts, not steps
  double random_drift_duration_s = 5.0;
  double random_max_offset_mm = 1.0;  // random shifts keep the total displacement within this

  /// Reads a `patient_movement` section (also used by eye presets).
  static PatientMovementConfig from_section(const config::Section& section);
};

/// Disturbances of the sensor and of the patient.
struct DisturbanceConfig {
  double oct_noise_sd_mm = 0.020;   // Gaussian noise on each A-scan distance
  double heartbeat_sd_mm = 0.0072;  // radial retina motion from the pulse (periodic)
  double heartbeat_hz = 1.2;
  double breathing_sd_mm = 0.0059;  // radial retina motion from breathing (periodic)
  double breathing_hz = 0.25;
  double dropout_fraction = 0.01;          // long-run share of A-scans lost, in bursts
  double dropout_mean_burst_scans = 10.0;  // mean length of a burst of lost A-scans
  double spurious_fraction = 0.001;        // share of A-scans that report a wrong distance
  PatientMovementConfig patient_movement;

  static DisturbanceConfig from_section(const config::Section& section);
  /// The same configuration with every disturbance switched off (for exact tests).
  static DisturbanceConfig none();
};

struct RobotSimConfig {
  std::string eye_file;             // eye preset, resolved path (override: --eye)
  double control_rate_hz = 1000.0;  // control tick and ROBOT_STATE rate
  double oct_rate_hz = 700.0;       // A-scan rate
  double oct_range_mm = 3.7;        // OCT sees this far ahead of the tip
  double command_timeout_s = 0.05;  // no fresh command for this long: the robot holds by itself
  double status_rate_hz = 10.0;     // ROBOT_STATUS rate
  double tracking_time_constant_s = 0.01;  // joint servo: error/time constant is the velocity asked
  double truth_voxel_mm = 0.2;             // edge of the truth grid's voxels (cleared vitreous)
  DisturbanceConfig disturbances;

  static RobotSimConfig from_section(const config::Section& section);
};

}  // namespace vitreo
