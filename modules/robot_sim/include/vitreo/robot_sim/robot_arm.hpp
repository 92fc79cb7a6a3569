#pragma once
// The robot's joint servo: each joint follows a reference within the URDF's velocity and
// acceleration limits (the URDF `effort` of this robot is its acceleration limit).
//
// Tracking: a TRACK command gives a setpoint q_c and feed-forward velocity v_c for the time t_c
// of the state it answers; the reference is q_c + v_c (t - t_c) (so a late or missing command
// keeps the motion going for the robot's watchdog to catch). Each tick the joint asks for
//   v = v_c + e / tau,  e = reference - q,
// with the correction limited to the braking speed sqrt(2 a e) so that it never overshoots,
// clamps it to the velocity limit and to the braking speed short of the joint limits (so it never
// hits one), and reaches it within the acceleration limit. Holding: the joints brake together,
// each at the share of its acceleration limit that makes them all stop when the slowest to stop
// does, so that they stay on the straight joint line they were moving along (the supervisor
// checks every stop along that line), and then hold where they stopped. Within a tick
// the acceleration is constant, so the pose at any instant of the tick is exact (OCT scans).

#include <cstdint>

#include "vitreo/core/robot_model.hpp"

namespace vitreo::robot_sim {

class RobotArm {
 public:
  RobotArm(const RobotModel& robot, const JointVector& initial, double time_constant_s);

  /// Follow q + v (t - reference_time_s).
  void track(const JointVector& position, const JointVector& velocity, double reference_time_s);
  /// Brake to rest along the current joint-space direction and hold there (HOLD and ESTOP).
  void hold();
  bool tracking() const { return tracking_; }

  /// Advances from time t_s to t_s + dt_s.
  void step(double t_s, double dt_s);

  const JointVector& position() const { return q_; }
  const JointVector& velocity() const { return qd_; }
  /// Pose at `elapsed_s` in [0, dt] after the start of the last step.
  JointVector position_at(double elapsed_s) const;
  /// True if every joint is at rest.
  bool at_rest() const;

 private:
  const RobotModel* robot_;
  double tau_;
  bool tracking_ = false;
  JointVector q_{}, qd_{};
  JointVector ref_q_{}, ref_v_{};
  double ref_t_ = 0.0;
  JointVector hold_decel_{};  // per joint while holding: |qd| / (time the slowest joint needs)
  // The last step, for interpolation.
  JointVector start_q_{}, start_v_{}, accel_{};
  bool clamped_ = false;
  double last_dt_ = 0.0;
};

}  // namespace vitreo::robot_sim
