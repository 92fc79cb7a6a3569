#include "vitreo/mapper/mapper_node.hpp"

#include <chrono>
#include <cmath>

#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/reading_checks.hpp"

namespace vitreo {
namespace {

constexpr double kHistogramMinUs = 0.1;
constexpr double kBinsPerDecade = 40.0;

double elapsed_us(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - since)
      .count();
}

}  // namespace

void DurationHistogram::add(double us) {
  const double x = std::log10(std::max(us, kHistogramMinUs) / kHistogramMinUs) * kBinsPerDecade;
  const int bin = std::min(kBins - 1, static_cast<int>(x));
  ++bins_[static_cast<size_t>(bin)];
  ++count_;
}

double DurationHistogram::percentile_us(double p) const {
  if (count_ == 0) return 0.0;
  const auto target = static_cast<int64_t>(std::ceil(p * static_cast<double>(count_)));
  int64_t seen = 0;
  for (int b = 0; b < kBins; ++b) {
    seen += bins_[static_cast<size_t>(b)];
    if (seen >= std::max<int64_t>(target, 1)) {
      // Upper edge of the bin: a conservative percentile.
      return kHistogramMinUs * std::pow(10.0, (b + 1) / kBinsPerDecade);
    }
  }
  return kHistogramMinUs * std::pow(10.0, kBins / kBinsPerDecade);
}

SplineGrid reachable_grid(const SystemConfig& config, const RobotModel& robot) {
  return SplineGrid::covering(
      config.mapper.degree, robot.limits(kPhi).lower, robot.limits(kPhi).upper,
      robot.limits(kPsi).lower, robot.limits(kPsi).upper,
      knot_spacing_rad(config.mapper.knot_spacing_mm, config.procedure.nominal_globe_radius_mm));
}

MapperNode::MapperNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot)
    : io_(lcm),
      config_(config),
      robot_(robot),
      mapper_(std::make_unique<RetinaMapper>(config.mapper, reachable_grid(config, robot),
                                             config.procedure.confidence, config.seed)),
      confirmer_(config.mapper.confirm_distance_mm, config.mapper.confirm_window_s),
      publish_period_us_(static_cast<int64_t>(std::llround(1e6 / config.mapper.publish_rate_hz))),
      unchanged_period_us_(
          static_cast<int64_t>(std::llround(1e6 / config.mapper.unchanged_model_rate_hz))) {
  // The status's newest rejection text grows to its cap at most once, here, not at 20 Hz.
  status_msg_.health.last_reject.reserve(255);
  io_.subscribe<vitreo::oct_scan_t>(
      channels::kOctScan, [this](const vitreo::oct_scan_t& scan) { return on_scan(scan); },
      SubscribeOptions{1000, true, kResyncAfter});
}

Eigen::Isometry3d MapperNode::oct_pose_of(const vitreo::oct_scan_t& scan) const {
  return robot_.oct_pose(joints_from(scan.joint_position));
}

namespace {
constexpr char kOutsideTheDomain[] = "the A-scan's point lies outside the model's domain";
}  // namespace

Reason MapperNode::on_scan(const vitreo::oct_scan_t& scan) {
  // A reading that is none, or one from before the last (its seq passed, its time did not), is
  // rejected before it can move the mapper's clock: its time decides the publications, and one
  // stamped 2^62 ahead stopped them for good.
  const char* problem = oct_reading_problem(scan, config_.robot_sim.oct_range_mm, robot_);
  if (problem == nullptr && scan.utime < last_scan_utime_) {
    problem = "utime before the last scan's";
  }
  // (Differences of times known to be >= 0 and in order: no subtraction can overflow.)
  if (problem == nullptr && first_utime_ >= 0 &&
      scan.utime - last_scan_utime_ > kMaxMessageLeadUs) {
    // A real gap this long (the OCT silent for seconds) goes on in scans that follow each other;
    // a forged stamp stands alone.
    const bool follows = ahead_in_a_row_ > 0 && scan.utime >= ahead_utime_ &&
                         scan.utime - ahead_utime_ <= kMaxMessageLeadUs;
    ahead_in_a_row_ = follows ? ahead_in_a_row_ + 1 : 1;
    ahead_utime_ = scan.utime;
    if (ahead_in_a_row_ < kResyncAfter) {
      problem = "stamped more than 5 s after the last scan (taken at the third such in a row)";
    }
  }
  if (problem == nullptr) ahead_in_a_row_ = 0;
  if (problem != nullptr) {
    mapper_->add_invalid();
    io_.reject_because(problem);
    return Reason::kInvalid;
  }
  if (first_utime_ < 0) {
    first_utime_ = scan.utime;
    next_publish_us_ = scan.utime;
    publish(scan.utime, next_publish_us_);  // the prior, before any data
    next_publish_us_ += publish_period_us_;
  }
  const double t_s = 1e-6 * static_cast<double>(scan.utime - first_utime_);
  last_scan_seq_ = scan.seq;
  last_scan_utime_ = scan.utime;
  Reason reason = Reason::kNone;
  if (!scan.in_range && !config_.mapper.censor_out_of_range) {
    mapper_->add_out_of_range();
  } else if (!scan.in_range) {
    // Nothing within range: the end of the range is free (a censored measurement).
    const auto start = std::chrono::steady_clock::now();
    const Eigen::Isometry3d oct = oct_pose_of(scan);
    const DirectionDepth free =
        to_direction_depth(oct.translation() + scan.range_mm * oct.linear().col(2));
    const ScanOutcome outcome = mapper_->add_out_of_range(t_s, free.phi, free.psi, free.depth_mm);
    if (outcome == ScanOutcome::kCensored) update_times_.add(elapsed_us(start));
    if (outcome == ScanOutcome::kInvalid) {
      io_.reject_because(kOutsideTheDomain);
      reason = Reason::kInvalid;
    }
  } else {
    const auto start = std::chrono::steady_clock::now();
    const Eigen::Isometry3d oct = oct_pose_of(scan);
    mapper::PendingScan offered;
    offered.t_s = t_s;
    offered.point_mm = oct.translation() + scan.distance_mm * oct.linear().col(2);
    const DirectionDepth dd = to_direction_depth(offered.point_mm);
    offered.phi = dd.phi;
    offered.psi = dd.psi;
    offered.depth_mm = dd.depth_mm;
    if (!mapper_->grid().contains(dd.phi, dd.psi)) {
      // Counted where the mapper counts its invalid scans, and rejected on the channel.
      mapper_->add_invalid();
      io_.reject_because(kOutsideTheDomain);
      reason = Reason::kInvalid;
    } else {
      mapper::PendingScan confirmed[2];
      const int n = confirmer_.offer(offered, confirmed);
      for (int i = 0; i < n; ++i) {
        mapper_->add_scan(confirmed[i].t_s, confirmed[i].phi, confirmed[i].psi,
                          confirmed[i].depth_mm);
      }
      update_times_.add(elapsed_us(start));
    }
  }
  if (scan.utime >= next_publish_us_) {
    publish(scan.utime, next_publish_us_);
    next_publish_us_ += publish_period_us_;
    if (next_publish_us_ <= scan.utime) next_publish_us_ = scan.utime + publish_period_us_;
  }
  return reason;
}

int64_t MapperNode::model_version() const {
  const MapperCounters& n = mapper_->counters();
  return n.used + n.censored + n.movement_resets + n.filter_restarts;
}

void MapperNode::publish(int64_t utime, int64_t tick_us) {
  // Process noise widens the band as time passes: then every model is new.
  const bool changed =
      model_version() != published_version_ || config_.mapper.process_noise_mm2_per_s > 0.0;
  // The keep-alive is timed on the ticks, not on the scans that trigger them: a scan arrives
  // up to a scan period (more after a dropout) after its tick, and timing from it would let
  // the keep-alive slip a whole tick late. It goes out at the last tick before it is due, so
  // it is never slower than unchanged_model_rate_hz.
  const bool keep_alive_due = tick_us + publish_period_us_ > next_unchanged_us_;
  if (changed || keep_alive_due) {
    const auto start = std::chrono::steady_clock::now();
    mapper_->flush(1e-6 * static_cast<double>(utime - first_utime_));
    mapper_->fill_message(&model_msg_);
    model_msg_.utime = utime;
    model_msg_.seq = model_seq_++;
    // Censored scans change the model too.
    const int64_t incorporated = mapper_->counters().used + mapper_->counters().censored;
    // The newest A-scan handled, used or not (retina_model_t.lcm); -1 only before the first.
    model_msg_.last_scan_seq = last_scan_seq_;
    model_msg_.scans_used = incorporated;
    io_.publish(channels::kRetinaModel, model_msg_);
    last_publish_ms_ = 1e-3 * elapsed_us(start);
    published_version_ = model_version();
    next_unchanged_us_ = tick_us + unchanged_period_us_;
  }

  const MapperCounters& n = mapper_->counters();
  status_msg_.utime = utime;
  status_msg_.seq = status_seq_++;
  io_.health().fill(&status_msg_.health);
  status_msg_.model_seq = model_msg_.seq;
  status_msg_.scans_used = n.used;
  status_msg_.scans_out_of_range = n.out_of_range;
  status_msg_.scans_censored = n.censored;
  status_msg_.scans_gated = n.gated;
  status_msg_.scans_invalid = n.invalid;
  status_msg_.nis_window_mean = mapper_->nis_window_mean();
  status_msg_.patient_movement_suspected = mapper_->movement_suspected();
  status_msg_.update_time_p50_us = update_times_.percentile_us(0.50);
  status_msg_.update_time_p99_us = update_times_.percentile_us(0.99);
  status_msg_.publish_time_ms = last_publish_ms_;
  status_msg_.movement_resets = n.movement_resets;
  status_msg_.representation_sigma_mm = std::sqrt(mapper_->representation_variance_mm2());
  status_msg_.scans_unconfirmed = confirmer_.unconfirmed();
  status_msg_.filter_restarts = n.filter_restarts;
  io_.publish(channels::kMapperStatus, status_msg_);
}

}  // namespace vitreo
