#pragma once
// Joint trajectories as waypoints (time, position, velocity) joined by cubic Hermite
// segments: the form TRAJECTORY carries, and the one the supervisor samples at 1 kHz.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "vitreo/core/robot_model.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo {

struct Waypoint {
  int64_t utime = 0;       // robot time [us]
  JointVector position{};  // rad, mm
  JointVector velocity{};  // rad/s, mm/s
};

/// One joint's Hermite segment as a cubic in s in [0, 1] (s = elapsed time / h):
/// p(s) = c0 + c1 s + c2 s^2 + c3 s^3. Derivatives are in s: divide by h (velocity) or h^2
/// (acceleration) for time. The safety check and the planner's own checks share it, so that
/// both judge a segment by the same arithmetic.
struct HermiteCubic {
  double c0, c1, c2, c3;
  double at(double s) const { return c0 + s * (c1 + s * (c2 + s * c3)); }
  double d1(double s) const { return c1 + s * (2.0 * c2 + 3.0 * s * c3); }
  double d2(double s) const { return 2.0 * c2 + 6.0 * c3 * s; }
  /// Largest |p'(s)| over [s0, 1]: p' is quadratic, so at the ends or its vertex.
  double max_abs_d1(double s0) const;
  /// Largest |p''| over the segment: p'' is linear, so at an end.
  double max_abs_d2() const { return std::max(std::abs(d2(0.0)), std::abs(d2(1.0))); }
};
/// The segment from (p0, v0) to (p1, v1) over h seconds (velocities per second).
HermiteCubic hermite_cubic(double p0, double v0, double p1, double v1, double h_s);

struct JointSample {
  JointVector position{};
  JointVector velocity{};
};

/// Samples the Hermite interpolant of waypoints (strictly increasing utime) at utime, clamped
/// to the first and last waypoint (zero velocity outside; at an end, that waypoint's own). `hint`
/// speeds up monotone queries: pass the same variable every time; it holds the segment found last.
JointSample sample_waypoints(const std::vector<Waypoint>& waypoints, int64_t utime,
                             size_t* hint = nullptr);
JointSample sample_message(const vitreo::trajectory_t& trajectory, int64_t utime,
                           size_t* hint = nullptr);

std::vector<Waypoint> waypoints_from_message(const vitreo::trajectory_t& trajectory);
void waypoints_to_message(const std::vector<Waypoint>& waypoints, vitreo::trajectory_t* trajectory);

}  // namespace vitreo
