#pragma once
// What every reader of OCT_SCAN and ROBOT_STATE requires of a message before it uses it, beyond
// the checked decoder's finiteness and sizes. Neither channel is authenticated, so a message
// may come from anyone: its time and its joints must be ones the robot could have.

#include "vitreo/core/robot_model.hpp"
#include "vitreo/oct_scan_t.hpp"
#include "vitreo/robot_state_t.hpp"

namespace vitreo {

/// Joints this far beyond a URDF limit are still a measurement of the robot (rounding).
inline constexpr double kJointLimitToleranceReading = 1e-6;

/// Why `scan` is no reading of an OCT whose range is `sensor_range_mm` on `robot`, or nullptr if
/// it is one. A range beyond the sensor's would claim free space where it never looked, a
/// distance beyond the range is no echo it could have seen, and a pose beyond the joint limits
/// (a depth of 1000 mm, say) would move the OCT guard's limit where the tip cannot be.
inline const char* oct_reading_problem(const vitreo::oct_scan_t& scan, double sensor_range_mm,
                                       const RobotModel& robot) {
  if (scan.utime < 0) return "utime negative";
  if (!(scan.range_mm > 0.0) || scan.range_mm > sensor_range_mm + 1e-9) {
    return "range_mm not positive or beyond the OCT's range (robot_sim.oct_range_mm)";
  }
  if (!(scan.distance_mm >= 0.0)) return "distance_mm negative";
  if (scan.in_range && scan.distance_mm > scan.range_mm)
    return "in_range but distance_mm > range_mm";
  if (!robot.within_limits(joints_from(scan.joint_position), kJointLimitToleranceReading))
    return "joint_position outside the URDF limits";
  return nullptr;
}

/// Why `state` is no state of `robot`, or nullptr if it is one: its time (a negative one made
/// the supervisor's age of it overflow), its mode, and its joints.
inline const char* robot_state_problem(const vitreo::robot_state_t& state,
                                       const RobotModel& robot) {
  if (state.utime < 0) return "utime negative";
  if (state.mode < vitreo::robot_state_t::MODE_IDLE ||
      state.mode > vitreo::robot_state_t::MODE_ESTOP)
    return "unknown mode";
  if (!robot.within_limits(joints_from(state.joint_position), kJointLimitToleranceReading))
    return "joint_position outside the URDF limits";
  return nullptr;
}

}  // namespace vitreo
