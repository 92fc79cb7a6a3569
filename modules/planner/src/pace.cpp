#include "vitreo/planner/pace.hpp"

#include <algorithm>
#include <cmath>

namespace vitreo::planner {

Pace::Pace(double min_observed_s, double step_s)
    : min_observed_us_(static_cast<int64_t>(std::llround(1e6 * min_observed_s))),
      step_us_(std::max<int64_t>(1, static_cast<int64_t>(std::llround(1e6 * step_s)))) {}

void Pace::observe(int64_t utime, const Eigen::Vector3d& tip_mm, bool running) {
  if (!tip_mm.allFinite()) return;
  if (anchor_us_ < 0 || utime < anchor_us_ || running != anchor_running_) {
    // A new step: the first state, time going back (a new run), or running changed.
    anchor_us_ = utime;
    anchor_tip_mm_ = tip_mm;
    anchor_running_ = running;
    return;
  }
  if (utime - anchor_us_ < step_us_) return;
  if (running) {
    running_us_ += utime - anchor_us_;
    travelled_mm_ += (tip_mm - anchor_tip_mm_).norm();
  }
  anchor_us_ = utime;
  anchor_tip_mm_ = tip_mm;
}

double Pace::mean_speed_mm_s() const {
  if (running_us_ < min_observed_us_ || running_us_ <= 0) return 0.0;
  return travelled_mm_ / (1e-6 * static_cast<double>(running_us_));
}

double Pace::duration_s(double remaining_mm, double speed_limit_mm_s) const {
  const double mean = mean_speed_mm_s();
  const double speed = mean > 0.0 ? std::min(mean, speed_limit_mm_s) : speed_limit_mm_s;
  return std::max(0.0, remaining_mm) / std::max(1e-9, speed);
}

}  // namespace vitreo::planner
