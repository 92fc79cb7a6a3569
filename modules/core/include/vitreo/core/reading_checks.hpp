#pragma once
// What every reader of OCT_SCAN and ROBOT_STATE requires of a message before it uses it, beyond
// the checked decoder's finiteness and sizes, and the order every reader of a node's own
// messages (RETINA_MODEL, MAPPER_STATUS, SUPERVISOR_STATUS) requires of them. None of these
// channels is authenticated, so a message may come from anyone: its time and its joints must be
// ones the robot could have, and a node's message must be newer than the last one taken.

#include <cstdint>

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

/// A message stamped further ahead of the reader's robot time than this is refused: a pause (states
/// lost on the bus, a node descheduled) explains a lead of a few periods, nothing explains 5 s.
inline constexpr int64_t kMaxMessageLeadUs = 5000000;

/// The time of the newest message taken from one node's channel. A node stamps its messages
/// with robot time, which never goes back, and the sequence gate (lcm_io.hpp) already refuses an
/// old number. But the gate takes a stream back after a few messages numbered from below (a
/// restarted publisher), so a replayed stretch of an old log would pass it: a stale "no
/// movement" clearing a withdrawal, an old model keeping the watchdog content. Its times give it
/// away. A restarted publisher stamps later times, so it is taken.
class MessageOrder {
 public:
  /// Why a message stamped `utime` cannot follow the newest one taken, at the reader's robot
  /// time `now_us` (negative: not known yet), or nullptr if it can. A newest one taken that
  /// robot time shows to be more than 5 s ahead (taken before any state, or while a forged
  /// state had moved robot time) is forgotten: one forged stamp must not shut the channel.
  const char* problem(int64_t utime, int64_t now_us) const {
    if (utime < 0) return "utime negative";
    if (now_us >= 0 && utime - now_us > kMaxMessageLeadUs)  // both >= 0: no overflow
      return "stamped more than 5 s after the reader's robot time";
    const bool anchor_implausible = now_us >= 0 && newest_utime_ - now_us > kMaxMessageLeadUs;
    if (utime < newest_utime_ && !anchor_implausible)
      return "stamped before the newest message taken: replayed";
    return nullptr;
  }
  /// Records the time of a message taken (one that had no problem()).
  void take(int64_t utime) { newest_utime_ = utime; }

 private:
  int64_t newest_utime_ = -1;
};

}  // namespace vitreo
