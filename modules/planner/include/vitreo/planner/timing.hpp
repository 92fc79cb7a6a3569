#pragma once
// Time parameterisation of a tip path under the tip's speed and acceleration limits and the
// robot's joint velocity and acceleration limits (URDF), and its sampling into the Hermite
// waypoints a TRAJECTORY carries.
//
// Along the path (arc length s, dense points), the joints are q(s) = (asin(x/|p|),
// atan2(y, z), roll, |p|) with q' = dq/ds and q'' from finite differences. The speed v(s) is
// bounded at every point by
//   v <= v_tip,   v^2 kappa <= f a_tip (normal acceleration),
//   |q_j'| v <= qd_j,   |q_j''| v^2 <= qdd_j / 2      (joint velocity, centripetal joint part)
// and between points the tangential acceleration a by
//   |a| <= f a_tip,   |q_j'| |a| <= qdd_j / 2         (the other half of each joint's budget),
// with f = 1/sqrt(2) so that normal and tangential parts together stay within a_tip. The
// standard forward/backward passes (v_{i+1}^2 <= v_i^2 + 2 a ds) give the fastest profile
// within those bounds; small shells near the entry point are where the joint limits bind.

#include <vector>

#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/planner/tip_path.hpp"

namespace vitreo::planner {

struct TimingLimits {
  double tip_speed_mm_s = 5.0;
  double tip_acceleration_mm_s2 = 20.0;
  JointLimits joints[kNumJoints];
  double joint_fraction = 0.9;  // of the URDF velocity limits
  // Of the URDF acceleration limits: the Hermite cubics between waypoints reach higher
  // accelerations at their ends than the profile's own.
  double joint_accel_fraction = 0.45;
  static TimingLimits from(const RobotModel& robot, double tip_speed, double tip_acceleration);
};

/// Joint values of a tip position (roll given).
JointVector joints_of(const Eigen::Vector3d& tip_mm, double roll_rad);

/// A timed path: per point of a polyline, arc length, speed and time.
struct TimedPath {
  std::vector<Eigen::Vector3d> points;
  std::vector<double> s_mm, v_mm_s, t_s;
  // Per step (points i to i + 1) that starts or ends at rest: it runs accelerate-cruise-brake,
  // from v_i up to peak_mm_s (at most the step's speed cap) at step_accel_mm_s2 and down to
  // v_{i+1}, rather than at constant acceleration between its two speeds. 0 for other steps.
  std::vector<double> peak_mm_s, step_accel_mm_s2;
  double duration_s() const { return t_s.empty() ? 0.0 : t_s.back(); }
};

/// Fastest profile along `points` from speed v_start to v_end (the latter 0 to stop at the
/// end; it is reduced where the path is too short to reach it).
/// `speed_scale` (optional, one per point) multiplies each point's speed cap (the node slows
/// down where a sampled trajectory exceeded a limit).
/// `speed_cap` (optional, one per point) is an extra absolute speed limit [mm/s].
TimedPath time_parameterize(const std::vector<Eigen::Vector3d>& points, double v_start_mm_s,
                            double v_end_mm_s, double roll_rad, const TimingLimits& limits,
                            const std::vector<double>* speed_scale = nullptr,
                            const std::vector<double>* speed_cap = nullptr);

/// time_parameterize from v_start to rest, kept to about `horizon_s`: where the whole path would
/// take longer than horizon_s + slack_s, it ends at rest at its first point reached after
/// horizon_s instead, and `*cut_short` (optional) says so. (Whether the path was cut cannot be
/// told from the profile's number of points: it drops repeated points. A trajectory from rest
/// at the very end of a layer, the robot's own position repeated, was then never its phase's
/// last, and a whole run re-published it every 0.1 s for ever.)
TimedPath time_parameterize_within(const std::vector<Eigen::Vector3d>& points, double v_start_mm_s,
                                   double roll_rad, const TimingLimits& limits,
                                   const std::vector<double>* speed_scale,
                                   const std::vector<double>* speed_cap, double horizon_s,
                                   double slack_s, bool* cut_short = nullptr);

/// A plan timed at the limits from rest to rest, for the expected duration in PLANNER_STATUS:
/// how long the rest of it takes from a point on it. The trajectories follow the plan at this
/// profile (time_parameterize, in pieces of about horizon_s), so it leaves out only what the
/// plan does not know: holds, waits for a trajectory, and the speed caps where a stop would come
/// near the wall. On the default eye it predicted the end of the layers to within 1 % (median
/// over the run), and within 19 % with censored scans, where the layers are designed afresh;
/// tip travel per second observed so far gave 22 % and 27 %, the tip speed limit 33 % and 58 %.
class PlanProfile {
 public:
  PlanProfile() = default;
  PlanProfile(const TipPath& plan, double roll_rad, const TimingLimits& limits);
  /// Time from arc length s_mm (clamped to the plan) to the plan's end [s]; 0 when empty.
  double remaining_s(double s_mm) const;

 private:
  std::vector<double> s_mm_, t_s_;  // per point of the profile
};

/// Largest end accelerations and velocities of the Hermite cubics between waypoints, per
/// segment, over the URDF limits (as the shared safety check computes them): the index of every
/// segment where some joint exceeds `fraction` of a limit.
std::vector<size_t> hermite_limit_violations(const std::vector<Waypoint>& waypoints,
                                             const TimingLimits& limits, double fraction);

/// The velocity at waypoint `at` (index 1 or more, with a waypoint after it) that keeps the
/// two Hermite cubics meeting there gentlest: per joint, the one minimising the largest end
/// acceleration of both, the neighbours' positions and velocities fixed. Where a trajectory is
/// spliced onto another, the waypoint before the splice point follows the old motion and the
/// one after it the new; a central difference there averages the two, and the first cubic
/// after the splice exceeded a joint's acceleration.
JointVector gentlest_velocity(const std::vector<Waypoint>& waypoints, size_t at);

/// Slows a path down around places where its trajectory exceeded a limit: the speed scale of
/// every point within `half_width_mm` of one of them (arc lengths `at_mm`; `arc_mm` per point)
/// is multiplied by `factor` (once per call, however many places are near it), down to `floor`.
/// Each call slows further, so that repeated repairs converge.
void slow_down_around(const std::vector<double>& arc_mm, const std::vector<double>& at_mm,
                      double half_width_mm, double factor, std::vector<double>* speed_scale,
                      double floor = 0.05);
/// Hermite waypoints every period_s from t0_utime, up to max_duration_s of the timed path (or
/// its end). Velocities are q'(s) v(s). Returns the arc length of every waypoint in *s_out.
std::vector<Waypoint> sample_timed_path(const TimedPath& path, int64_t t0_utime, double period_s,
                                        double max_duration_s, double roll_rad,
                                        std::vector<double>* s_out = nullptr);

}  // namespace vitreo::planner
