#include "vitreo/robot_sim/robot_sim_node.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>

#include "vitreo/core/channels.hpp"
#include "vitreo/core/config.hpp"

namespace vitreo {
namespace {

constexpr size_t kMessageCapacity = 256;  // strings in published messages, reserved up front

JointVector initial_pose(const SystemConfig& config, const RobotModel& robot) {
  JointVector q{};
  q[kInsertion] = std::clamp(config.procedure.trocar_end_depth_mm, robot.limits(kInsertion).lower,
                             robot.limits(kInsertion).upper);
  return q;
}

}  // namespace

RobotSimNode::RobotSimNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot,
                           AuthKey key, double speed_factor)
    : RobotSimNode(lcm, config, robot, std::move(key), speed_factor,
                   robot_sim::EyeModel::load(config.robot_sim.eye_file)) {}

RobotSimNode::RobotSimNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot,
                           AuthKey key, double speed_factor, robot_sim::EyeModel eye)
    : io_(lcm),
      config_(config),
      robot_(robot),
      signer_(std::move(key)),
      speed_factor_(speed_factor),
      eye_(std::move(eye)),
      motion_(config.robot_sim.disturbances, eye_.preset().patient_movement, config.seed),
      oct_(config.robot_sim, config.seed),
      arm_(robot_, initial_pose(config, robot), config.robot_sim.tracking_time_constant_s),
      truth_(eye_, config.procedure, config.robot_sim.truth_voxel_mm),
      period_us_(static_cast<int64_t>(std::llround(1e6 / config.robot_sim.control_rate_hz))),
      timeout_us_(static_cast<int64_t>(std::llround(config.robot_sim.command_timeout_s * 1e6))),
      status_period_us_(static_cast<int64_t>(std::llround(1e6 / config.robot_sim.status_rate_hz))) {
  // The trocar, the shaft's truth and the eye's sweep assume the shaft passes through the entry
  // point. A URDF that is not so ran here, and the supervisor alone refused it.
  if (const std::string problem = robot.rcm_problem(); !problem.empty()) {
    throw config::Error(problem + "; the simulator's trocar needs one");
  }
  next_scan_us_ = static_cast<int64_t>(std::llround(1e6 / config_.robot_sim.oct_rate_hz));
  message_.reserve(kMessageCapacity);
  status_msg_.message.reserve(kMessageCapacity);
  status_msg_.health.last_reject.reserve(2 * kMessageCapacity);
  io_.subscribe<vitreo::robot_command_t>(
      channels::kRobotCommand,
      [this](const vitreo::robot_command_t& cmd) { return on_command(cmd); });
}

void RobotSimNode::latch_estop(const char* why) {
  if (mode_ != vitreo::robot_state_t::MODE_ESTOP) ++estop_latches_;
  mode_ = vitreo::robot_state_t::MODE_ESTOP;
  arm_.hold();
  // Into the reserved buffer: a forged command is handled inside the fixed-rate loop.
  message_.assign("ESTOP latched: ").append(why);
}

Reason RobotSimNode::on_command(const vitreo::robot_command_t& cmd) {
  if (!signer_.verify(cmd)) {
    // Someone other than the supervisor is commanding the robot: stop and stay stopped.
    latch_estop("forged ROBOT_COMMAND (bad tag)");
    io_.reject_because("bad authentication tag: ESTOP latched");
    return Reason::kAuth;
  }
  // Compared without a subtraction that could overflow (a stamp near INT64_MIN).
  if (cmd.utime > utime_ || cmd.utime < utime_ - timeout_us_) {
    io_.reject_because("stamped after the robot's time, or older than command_timeout_s");
    return Reason::kStale;
  }
  switch (cmd.mode) {
    case vitreo::robot_command_t::MODE_ESTOP:
      latch_estop("commanded");
      break;
    case vitreo::robot_command_t::MODE_RESET:
      if (mode_ == vitreo::robot_state_t::MODE_ESTOP) {
        mode_ = vitreo::robot_state_t::MODE_HOLD;
        arm_.hold();
        message_ = "ESTOP released by RESET";
      }
      break;
    case vitreo::robot_command_t::MODE_HOLD:
      if (mode_ != vitreo::robot_state_t::MODE_ESTOP) {
        mode_ = vitreo::robot_state_t::MODE_HOLD;
        arm_.hold();
      }
      break;
    case vitreo::robot_command_t::MODE_TRACK: {
      JointVector q{}, v{};
      for (int j = 0; j < kNumJoints; ++j) {
        const auto u = static_cast<size_t>(j);
        q[u] = cmd.joint_position[j];
        v[u] = cmd.joint_velocity[j];
        if (std::abs(v[u]) > robot_.limits(j).velocity) {
          io_.reject_because("joint_velocity beyond the URDF limit");
          return Reason::kInvalid;
        }
      }
      if (!robot_.within_limits(q)) {
        io_.reject_because("joint_position outside the URDF limits");
        return Reason::kInvalid;
      }
      if (mode_ == vitreo::robot_state_t::MODE_ESTOP) break;  // latched: not executed
      arm_.track(q, v, static_cast<double>(cmd.utime) * 1e-6);
      mode_ = vitreo::robot_state_t::MODE_TRACKING;
      // From the stamp, as the arm's reference: a command that arrived late must not extend
      // the coast the supervisor's stop reach assumes (command_timeout_s from the setpoint).
      last_command_utime_ = cmd.utime;
      break;
    }
    default:
      io_.reject_because("unknown mode");
      return Reason::kInvalid;
  }
  last_command_seq_ = cmd.seq;
  ++commands_accepted_;
  return Reason::kNone;
}

void RobotSimNode::step_robot(int64_t start) {
  // The robot's own watchdog: without fresh commands it holds where it is.
  if (mode_ == vitreo::robot_state_t::MODE_TRACKING && start - last_command_utime_ > timeout_us_) {
    mode_ = vitreo::robot_state_t::MODE_HOLD;
    arm_.hold();
    ++watchdog_holds_;
  }
  arm_.step(static_cast<double>(start) * 1e-6, static_cast<double>(period_us_) * 1e-6);
  utime_ = start + period_us_;
}

void RobotSimNode::advance_scan_schedule() {
  ++scan_index_;
  next_scan_us_ = static_cast<int64_t>(
      std::llround(static_cast<double>(scan_index_) * 1e6 / config_.robot_sim.oct_rate_hz));
}

const robot_sim::TruthSample& RobotSimNode::sample_truth(const Eigen::Isometry3d& tip) {
  const robot_sim::EyePose pose = motion_.pose_at(utime_);
  last_tip_rcm_ = tip.translation();
  last_pose_ = pose;
  return truth_.update(tip.translation(), tip.linear().col(2), arm_.position()[kInsertion], pose);
}

void RobotSimNode::run_missed_periods(int64_t periods) {
  const int64_t run = std::clamp<int64_t>(periods, 0, kMaxMissedRobotTimeUs / period_us_);
  for (int64_t i = 0; i < run; ++i) {
    step_robot(utime_);
    // The sensor's host stalled with the loop: these A-scans were never taken, so they have no
    // seq (a gap in seq is a scan taken and lost, which SIM_TRUTH accounts for).
    while (next_scan_us_ <= utime_) {
      oct_.skip();
      ++scans_missed_;
      advance_scan_schedule();
    }
    // The next published truth says so if the tip was in the trocar meanwhile: the report
    // looks only at what is published.
    tip_in_trocar_missed_ |= sample_truth(robot_.tip_pose(arm_.position())).tip_in_trocar;
  }
  missed_periods_run_ += run;
}

void RobotSimNode::tick() {
  const int64_t start = utime_;
  step_robot(start);
  const int64_t end = utime_;
  ++ticks_;

  truth_msg_.scan_seq = -1;
  while (next_scan_us_ <= end) {
    take_scan(next_scan_us_, start);
    advance_scan_schedule();
  }

  const JointVector& q = arm_.position();
  const JointVector& qd = arm_.velocity();
  const Eigen::Isometry3d tip = robot_.tip_pose(q);
  state_msg_.utime = end;
  state_msg_.seq = state_seq_++;
  state_msg_.mode = mode_;
  for (int j = 0; j < kNumJoints; ++j) {
    state_msg_.joint_position[j] = q[static_cast<size_t>(j)];
    state_msg_.joint_velocity[j] = qd[static_cast<size_t>(j)];
  }
  for (int i = 0; i < 3; ++i) state_msg_.tip_position_mm[i] = tip.translation()[i];
  state_msg_.last_command_seq = last_command_seq_;
  io_.publish(channels::kRobotState, state_msg_);

  const robot_sim::TruthSample& sample = sample_truth(tip);
  const robot_sim::EyePose& pose = last_pose_;
  truth_msg_.utime = end;
  truth_msg_.seq = truth_seq_++;
  truth_msg_.tip_retina_distance_mm = sample.tip_retina_mm;
  truth_msg_.min_tip_retina_distance_mm = truth_.min_tip_retina_mm();
  truth_msg_.shaft_lens_clearance_mm = sample.shaft_lens_mm;
  truth_msg_.min_shaft_lens_clearance_mm = truth_.min_shaft_lens_mm();
  truth_msg_.tip_in_trocar = sample.tip_in_trocar || tip_in_trocar_missed_;
  tip_in_trocar_missed_ = false;
  truth_msg_.cleared_fraction = truth_.coverage().cleared_fraction();
  for (int i = 0; i < 3; ++i) truth_msg_.eye_offset_mm[i] = pose.offset_mm[i];
  truth_msg_.retina_pulse_mm = pose.pulse_mm;
  truth_msg_.shaft_retina_distance_mm = sample.shaft_retina_mm;
  truth_msg_.min_shaft_retina_distance_mm = truth_.min_shaft_retina_mm();
  truth_msg_.working_volume_mm3 = truth_.coverage().working_volume_mm3();
  io_.publish(channels::kSimTruth, truth_msg_);

  if (end >= next_status_us_) {
    next_status_us_ = end + status_period_us_;
    publish_status();
  }
}

void RobotSimNode::take_scan(int64_t scan_utime, int64_t tick_start_utime) {
  const JointVector q = arm_.position_at(static_cast<double>(scan_utime - tick_start_utime) * 1e-6);
  const Eigen::Isometry3d oct = robot_.oct_pose(q);
  const robot_sim::EyePose pose = motion_.pose_at(scan_utime);
  // The tip's true distance at the last tick, less how far the OCT origin, the retina and the eye
  // may have moved since, is a ball about the origin inside the retina: the ray cast skips it.
  double clear = 0.0;
  if (ticks_ > 1) {
    const double moved = (oct.translation() - last_tip_rcm_).norm() +
                         std::abs(pose.pulse_mm - last_pose_.pulse_mm) +
                         (pose.offset_mm - last_pose_.offset_mm).norm();
    clear = std::max(
        0.0, truth_.last().tip_retina_mm + config_.procedure.instrument_radius_mm - moved - 1e-9);
  }
  const robot_sim::OctReading reading =
      oct_.scan(eye_, oct.translation(), oct.linear().col(2), pose, clear);
  const int64_t seq = scan_seq_++;  // lost scans leave a gap in seq, as a real sensor's would
  truth_msg_.scan_seq = seq;
  truth_msg_.scan_delivered = reading.delivered;
  truth_msg_.scan_spurious = reading.spurious;
  truth_msg_.scan_true_in_range = reading.true_in_range;
  truth_msg_.scan_true_distance_mm = reading.true_distance_mm;
  if (!reading.delivered) return;
  scan_msg_.utime = scan_utime;
  scan_msg_.seq = seq;
  for (int j = 0; j < kNumJoints; ++j) scan_msg_.joint_position[j] = q[static_cast<size_t>(j)];
  scan_msg_.in_range = reading.in_range;
  scan_msg_.distance_mm = reading.in_range ? reading.distance_mm : 0.0;
  scan_msg_.range_mm = oct_.range_mm();
  io_.publish(channels::kOctScan, scan_msg_);
}

void RobotSimNode::publish_status() {
  status_msg_.utime = utime_;
  status_msg_.seq = status_seq_++;
  io_.health().fill(&status_msg_.health);
  if (loop_timing_) loop_timing_->fill(&status_msg_.health);
  status_msg_.mode = mode_;
  status_msg_.commands_accepted = commands_accepted_;
  status_msg_.commands_rejected = io_.health().rejected_total();
  status_msg_.watchdog_holds = watchdog_holds_;
  status_msg_.speed_factor = speed_factor_;
  status_msg_.message.assign(message_, 0, std::min(message_.size(), kMessageCapacity));
  status_msg_.estop_latches = estop_latches_;
  status_msg_.oct_scans = oct_.scans();
  status_msg_.oct_dropped = oct_.dropped();
  status_msg_.oct_spurious = oct_.spurious();
  status_msg_.missed_periods_run = missed_periods_run_;
  status_msg_.oct_not_taken = scans_missed_;
  io_.publish(channels::kRobotStatus, status_msg_);
}

std::string RobotSimNode::finish_summary() {
  truth_.coverage().flush();
  const InputHealth& h = io_.health();
  std::ostringstream out;
  out << "eye                   " << eye_.name() << " (seed " << config_.seed << ")\n";
  out << "robot time            " << static_cast<double>(utime_) * 1e-6 << " s (" << ticks_
      << " ticks, " << missed_periods_run_ << " periods run after missed deadlines)\n";
  out << "closest tip-retina    " << truth_.min_tip_retina_mm() << " mm (true; margin "
      << config_.procedure.safety_margin_mm << " mm)\n";
  out << "closest shaft-retina  " << truth_.min_shaft_retina_mm() << " mm (outside the cannula)\n";
  out << "closest shaft-lens    " << truth_.min_shaft_lens_mm() << " mm\n";
  out << "cleared vitreous      " << 100.0 * truth_.coverage().cleared_fraction() << " % of "
      << truth_.coverage().working_volume_mm3() << " mm^3\n";
  out << "A-scans               " << oct_.scans() << " taken, " << oct_.dropped() << " lost, "
      << oct_.spurious() << " spurious, " << scans_missed_ << " not taken in missed periods\n";
  out << "commands              " << commands_accepted_ << " accepted, " << h.rejected_total()
      << " rejected (auth " << h.rejected(Reason::kAuth) << ", stale " << h.rejected(Reason::kStale)
      << ", invalid " << h.rejected(Reason::kInvalid) << ", out of order "
      << h.rejected(Reason::kOutOfOrder) << ", malformed " << h.rejected(Reason::kMalformed)
      << ")\n";
  out << "watchdog holds        " << watchdog_holds_ << "\n";
  out << "emergency stops       " << estop_latches_
      << (message_.empty() ? "" : " (" + message_ + ")") << "\n";
  if (loop_timing_) {
    out << "deadline misses       " << loop_timing_->deadline_misses() << " of "
        << loop_timing_->cycles() << " cycles (p99 lateness " << loop_timing_->quantile_us(0.99)
        << " us)\n";
  }
  return out.str();
}

}  // namespace vitreo
