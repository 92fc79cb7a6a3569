#include "vitreo/robot_sim/robot_arm.hpp"

#include <algorithm>
#include <cmath>

namespace vitreo::robot_sim {
namespace {

/// Largest end-of-tick speed toward a point `distance` ahead, for a joint now moving toward it at
/// `speed`, from which it can still stop short of the point decelerating at `accel`. Positions
/// follow the trapezoid rule, q' = q + (v + v') dt / 2, whose stopping distance from v is at most
/// v^2 / (2 a) + a dt^2 / 8; requiring (v + v') dt / 2 + that <= distance gives
/// v' <= sqrt((a dt / 2)^2 + 2 a d') - a dt / 2 with d' = distance - v dt / 2 - a dt^2 / 8.
/// Below a dt the joint stops in one tick, travelling v' dt / 2: then v' <= (distance - v dt / 2)
/// / dt, which lets it settle exactly on the point.
double braking_speed(double accel, double distance, double speed, double dt) {
  const double half = 0.5 * accel * dt;
  const double room = distance - 0.5 * speed * dt - 0.125 * accel * dt * dt;
  const double fast =
      std::max(0.0, std::sqrt(half * half + 2.0 * accel * std::max(0.0, room)) - half);
  const double slow = std::min(accel * dt, std::max(0.0, (distance - 0.5 * speed * dt) / dt));
  return std::max(fast, slow);
}

}  // namespace

RobotArm::RobotArm(const RobotModel& robot, const JointVector& initial, double time_constant_s)
    : robot_(&robot), tau_(time_constant_s), q_(initial), ref_q_(initial), start_q_(initial) {}

void RobotArm::track(const JointVector& position, const JointVector& velocity,
                     double reference_time_s) {
  tracking_ = true;
  ref_q_ = position;
  ref_v_ = velocity;
  ref_t_ = reference_time_s;
}

void RobotArm::hold() {
  tracking_ = false;
  const double stop_s = robot_->synchronized_stop_s(qd_, 1.0);
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    hold_decel_[u] = stop_s > 0.0 ? std::abs(qd_[u]) / stop_s : robot_->limits(j).acceleration;
  }
}

void RobotArm::step(double t_s, double dt_s) {
  start_q_ = q_;
  start_v_ = qd_;
  last_dt_ = dt_s;
  clamped_ = false;
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    const JointLimits& limit = robot_->limits(j);
    const double v = qd_[u];
    double desired = 0.0;
    if (tracking_) {
      const double reference =
          std::clamp(ref_q_[u] + ref_v_[u] * (t_s - ref_t_), limit.lower, limit.upper);
      const double error = reference - q_[u];
      // Approach the reference no faster than allows stopping on it (relative to its motion).
      const double toward = error >= 0.0 ? v - ref_v_[u] : ref_v_[u] - v;
      const double correction =
          std::copysign(std::min(std::abs(error) / tau_,
                                 braking_speed(limit.acceleration, std::abs(error), toward, dt_s)),
                        error);
      desired = std::clamp(ref_v_[u] + correction, -limit.velocity, limit.velocity);
      // Never run into a joint limit: no faster toward it than one can still stop before it.
      desired = std::min(desired, braking_speed(limit.acceleration, limit.upper - q_[u], v, dt_s));
      desired =
          std::max(desired, -braking_speed(limit.acceleration, q_[u] - limit.lower, -v, dt_s));
    }
    const double max_change = (tracking_ ? limit.acceleration : hold_decel_[u]) * dt_s;
    const double a = std::clamp(desired - v, -max_change, max_change) / dt_s;
    double v_new = v + a * dt_s;
    double q_new = q_[u] + v * dt_s + 0.5 * a * dt_s * dt_s;
    accel_[u] = a;
    if (q_new < limit.lower || q_new > limit.upper) {
      q_new = std::clamp(q_new, limit.lower, limit.upper);
      v_new = 0.0;
      clamped_ = true;
    }
    q_[u] = q_new;
    qd_[u] = v_new;
  }
}

JointVector RobotArm::position_at(double elapsed_s) const {
  JointVector q{};
  if (last_dt_ <= 0.0) return q_;
  const double s = std::clamp(elapsed_s, 0.0, last_dt_);
  for (size_t u = 0; u < q.size(); ++u) {
    q[u] = clamped_ ? start_q_[u] + (q_[u] - start_q_[u]) * (s / last_dt_)
                    : start_q_[u] + start_v_[u] * s + 0.5 * accel_[u] * s * s;
  }
  return q;
}

bool RobotArm::at_rest() const {
  for (double v : qd_) {
    if (v != 0.0) return false;
  }
  return true;
}

}  // namespace vitreo::robot_sim
