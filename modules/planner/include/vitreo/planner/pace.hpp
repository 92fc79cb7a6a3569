#pragma once
// The pace a procedure actually makes, for the expected duration in PLANNER_STATUS.

#include <Eigen/Core>
#include <cstdint>

namespace vitreo::planner {

/// Tip travel per second of robot time while the procedure runs. Holds, waits for a plan and the
/// slow stretches by the wall are all part of what is left, so the remaining path divided by
/// this pace predicts the remaining time (median error 22-26 % over whole lockstep runs'
/// layers); divided by the tip speed limit it was a lower bound, 33-58 % short. Travel is
/// summed over steps of at least `step_s` (not state by state), so that the measured tip's
/// jitter at rest adds no phantom travel.
class Pace {
 public:
  explicit Pace(double min_observed_s = 10.0, double step_s = 0.1);

  /// One state of the robot: its time, its measured tip, and whether the procedure runs (time
  /// and travel while it does not, e.g. paused by the operator, are not counted).
  void observe(int64_t utime, const Eigen::Vector3d& tip_mm, bool running);

  /// Mean tip speed while running [mm/s]; 0 until `min_observed_s` of running are seen.
  double mean_speed_mm_s() const;
  /// Expected time for `remaining_mm` of path: at the mean speed, or at `speed_limit_mm_s` (a
  /// lower bound) while too little has been observed.
  double duration_s(double remaining_mm, double speed_limit_mm_s) const;

  double running_s() const { return 1e-6 * static_cast<double>(running_us_); }
  double travelled_mm() const { return travelled_mm_; }

 private:
  int64_t min_observed_us_, step_us_;
  int64_t anchor_us_ = -1;  // start of the current step
  Eigen::Vector3d anchor_tip_mm_ = Eigen::Vector3d::Zero();
  bool anchor_running_ = false;
  int64_t running_us_ = 0;
  double travelled_mm_ = 0.0;
};

}  // namespace vitreo::planner
