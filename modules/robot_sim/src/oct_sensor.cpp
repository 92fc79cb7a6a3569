#include "vitreo/robot_sim/oct_sensor.hpp"

namespace vitreo::robot_sim {

namespace {
// The truth is cast a little beyond the range so that noise can carry a reading across it.
constexpr double kCastBeyondRangeMm = 0.2;
}  // namespace

OctSensor::OctSensor(const RobotSimConfig& config, uint64_t seed)
    : range_mm_(config.oct_range_mm),
      noise_sd_mm_(config.disturbances.oct_noise_sd_mm),
      spurious_fraction_(config.disturbances.spurious_fraction),
      noise_rng_(seed, Stream::kOctNoise),
      dropout_rng_(seed, Stream::kDropout),
      spurious_rng_(seed, Stream::kSpurious) {
  // Two-state chain: leave a burst with probability 1/L (mean length L); enter one with the
  // probability that makes the stationary share of lost scans f: p_in = f p_out / (1 - f).
  const double f = config.disturbances.dropout_fraction;
  leave_dropout_ = 1.0 / config.disturbances.dropout_mean_burst_scans;
  enter_dropout_ = f > 0.0 ? std::min(1.0, f * leave_dropout_ / (1.0 - f)) : 0.0;
}

OctSensor::Draws OctSensor::draw() {
  Draws d;
  d.noise_mm = noise_sd_mm_ > 0.0 ? noise_sd_mm_ * noise_rng_.normal() : 0.0;
  const double u_dropout = dropout_rng_.uniform();
  d.u_spurious = spurious_rng_.uniform();
  d.u_value = spurious_rng_.uniform();
  in_dropout_ = in_dropout_ ? u_dropout >= leave_dropout_ : u_dropout < enter_dropout_;
  return d;
}

void OctSensor::skip() { draw(); }

OctReading OctSensor::scan(const EyeModel& eye, const Eigen::Vector3d& origin_rcm,
                           const Eigen::Vector3d& axis_rcm, const EyePose& pose, double clear_mm) {
  ++scans_;
  OctReading r;
  const Draws d = draw();
  if (in_dropout_) {  // lost: no ray cast needed (its truth is not reported either)
    r.delivered = false;
    ++dropped_;
    return r;
  }
  const std::optional<double> hit =
      eye.ray_cast_mm(origin_rcm, axis_rcm, range_mm_ + kCastBeyondRangeMm, pose, clear_mm);
  r.true_in_range = hit && *hit <= range_mm_;
  r.true_distance_mm = hit ? *hit : 0.0;
  if (d.u_spurious < spurious_fraction_) {
    r.spurious = true;
    r.in_range = true;
    r.distance_mm = d.u_value * range_mm_;
    ++spurious_;
    return r;
  }
  if (hit) {
    const double measured = *hit + d.noise_mm;
    if (measured >= 0.0 && measured <= range_mm_) {
      r.in_range = true;
      r.distance_mm = measured;
    }
  }
  return r;
}

}  // namespace vitreo::robot_sim
