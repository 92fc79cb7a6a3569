#include "vitreo/supervisor/supervisor_node.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>

#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/reading_checks.hpp"

namespace vitreo {
namespace {

constexpr double kLimitTolerance = 1e-6;      // relative, on URDF velocity limits of setpoints
constexpr int kResetTicks = 50;               // MODE_RESET commands sent after an operator reset
constexpr int kLateStatesForHold = 5;         // consecutive late states before HOLD
constexpr double kNoClearance = 1e9;          // "none" in SUPERVISOR_STATUS (fields must be finite)
constexpr double kOvertookClearanceMm = 0.1;  // withdraw until this much beyond the margin
// Setpoints and their stops keep this much beyond the margin, which the measured tip must keep:
// the robot follows its setpoints within a few um (2 um measured in a stop), so a path on the
// margin itself would put the measured tip inside it.
constexpr double kTrackingAllowanceMm = 0.01;

bool is_watchdog(SupervisorReason reason) {
  switch (reason) {
    case SupervisorReason::kStateStale:
    case SupervisorReason::kModelStale:
    case SupervisorReason::kOctStale:
    case SupervisorReason::kStateLate:
      return true;
    default:
      return false;
  }
}

JointSample at_rest(const JointVector& position) {
  JointSample s;
  s.position = position;
  return s;
}

JointVector measured(const vitreo::robot_state_t& state) {
  return joints_from(state.joint_position);
}

bool moving(const JointSample& s) {
  for (double v : s.velocity) {
    if (std::abs(v) > 1e-9) return true;
  }
  return false;
}

// The first joint where `got` does not continue `expected` within the splice tolerances, or -1.
int first_joint_off(const JointSample& got, const JointSample& expected,
                    const SupervisorConfig& c) {
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    if (std::abs(got.position[u] - expected.position[u]) > c.splice_position_tolerance ||
        std::abs(got.velocity[u] - expected.velocity[u]) > c.splice_velocity_tolerance) {
      return j;
    }
  }
  return -1;
}

}  // namespace

const char* state_name(SupervisorState state) {
  switch (state) {
    case SupervisorState::kIdle:
      return "IDLE";
    case SupervisorState::kRunning:
      return "RUNNING";
    case SupervisorState::kHold:
      return "HOLD";
    case SupervisorState::kPaused:
      return "PAUSED";
    case SupervisorState::kRetract:
      return "RETRACT";
    case SupervisorState::kEstop:
      return "ESTOP";
    case SupervisorState::kDone:
      return "DONE";
  }
  return "UNKNOWN";
}

SupervisorNode::SupervisorNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot,
                               AuthKey key, MeshBuild mesh_build)
    : io_(lcm),
      config_(config),
      robot_(robot),
      signer_(std::move(key)),
      check_(config.procedure, config.supervisor.check, robot),
      period_us_(static_cast<int64_t>(std::llround(1e6 / config.robot_sim.control_rate_hz))),
      max_lead_us_(static_cast<int64_t>(std::llround(1e6 * config.supervisor.state_timeout_s))),
      mesh_build_(mesh_build) {
  check_.set_surface_threads(config.supervisor.mesh_threads);
  std::random_device entropy;
  session_id_ =
      static_cast<int64_t>((static_cast<uint64_t>(entropy()) << 31) ^ entropy()) & INT64_MAX;
  reason_text_.reserve(255);
  reason_text_ = "waiting for the operator's start";
  status_msg_.reason_text.reserve(255);
  status_msg_.last_rejection.reserve(255);
  status_msg_.operator_reply.reserve(255);
  status_msg_.health.last_reject.reserve(255);
  status_msg_.operator_reply_seq = -1;
  status_msg_.accepted_trajectory_seq = -1;
  for (auto* v : {&active_, &pending_, &incoming_}) v->reserve(8192);

  io_.subscribe<vitreo::robot_state_t>(
      channels::kRobotState, [this](const vitreo::robot_state_t& s) { return on_state(s); },
      SubscribeOptions{20, true, kResyncAfter});
  io_.subscribe<vitreo::retina_model_t>(
      channels::kRetinaModel, [this](const vitreo::retina_model_t& m) { return on_model(m); },
      SubscribeOptions{4, true, kResyncAfter});
  io_.subscribe<vitreo::oct_scan_t>(
      channels::kOctScan, [this](const vitreo::oct_scan_t& s) { return on_scan(s); },
      SubscribeOptions{1000, true, kResyncAfter});
  io_.subscribe<vitreo::mapper_status_t>(
      channels::kMapperStatus,
      [this](const vitreo::mapper_status_t& s) { return on_mapper_status(s); },
      SubscribeOptions{10, true, kResyncAfter});
  io_.subscribe<vitreo::trajectory_t>(
      channels::kTrajectory, [this](const vitreo::trajectory_t& t) { return on_trajectory(t); },
      SubscribeOptions{8, true, kResyncAfter});
  io_.subscribe<vitreo::operator_command_t>(
      channels::kOperator, [this](const vitreo::operator_command_t& r) { return on_operator(r); },
      SubscribeOptions{16, true});
  // Our own commands come back on the bus; anything else on ROBOT_COMMAND is foreign.
  io_.subscribe<vitreo::robot_command_t>(
      channels::kRobotCommand,
      [this](const vitreo::robot_command_t& c) { return on_command_seen(c); },
      SubscribeOptions{64, false});
}

SupervisorNode::~SupervisorNode() { mesh_thread_.join(); }

// ---------------------------------------------------------------------------------------------
// State changes.

void SupervisorNode::enter(SupervisorState state, SupervisorReason reason, const char* text) {
  state_ = state;
  reason_ = reason;
  reason_text_.assign(text, std::min<size_t>(std::strlen(text), 255));
  publish_status();
}

void SupervisorNode::enter_hold(SupervisorReason reason, const char* text) {
  if (motion_ == Motion::kTrack || motion_ == Motion::kStop) begin_stop(setpoint_, setpoint_utime_);
  have_pending_ = false;
  retract_after_stop_ = false;
  enter(SupervisorState::kHold, reason, text);
}

void SupervisorNode::enter_retract(SupervisorReason reason, const char* text) {
  have_pending_ = false;
  begin_stop(setpoint_, setpoint_utime_);
  retract_after_stop_ = true;
  enter(SupervisorState::kRetract, reason, text);
}

void SupervisorNode::enter_estop(SupervisorReason reason, const char* text) {
  motion_ = Motion::kHold;
  have_pending_ = false;
  retract_after_stop_ = false;
  reset_ticks_ = 0;
  enter(SupervisorState::kEstop, reason, text);
}

bool SupervisorNode::inputs_fresh(SupervisorReason* reason, const char** text) const {
  const SupervisorConfig& c = config_.supervisor;
  auto age = [&](int64_t since) { return static_cast<double>(now_us_ - since) * 1e-6; };
  if (!have_state_ || age(last_state_us_) > c.state_timeout_s) {
    *reason = SupervisorReason::kStateStale;
    *text = "no fresh ROBOT_STATE";
  } else if (late_states_ >= kLateStatesForHold) {
    *reason = SupervisorReason::kStateLate;
    *text = "ROBOT_STATE arrives too late to answer (deadline overrun)";
  } else if (!have_model_ || age(last_model_us_) > c.model_timeout_s) {
    *reason = SupervisorReason::kModelStale;
    *text = "no fresh RETINA_MODEL";
  } else if (!have_scan_ || age(last_scan_us_) > c.oct_timeout_s) {
    *reason = SupervisorReason::kOctStale;
    *text = "no fresh OCT_SCAN";
  } else {
    return true;
  }
  return false;
}

void SupervisorNode::run_watchdogs() {
  SupervisorReason why = SupervisorReason::kNone;
  const char* text = "";
  const bool fresh = inputs_fresh(&why, &text);
  if (state_ == SupervisorState::kRunning && !fresh) {
    enter_hold(why, text);
  } else if (state_ == SupervisorState::kHold) {
    if (!fresh && why != reason_ && !is_watchdog(reason_)) {
      enter_hold(why, text);
    } else if (fresh && is_watchdog(reason_) && motion_ == Motion::kHold) {
      enter(SupervisorState::kRunning, SupervisorReason::kWaitingForTrajectory,
            "inputs are fresh again; waiting for a trajectory");
    }
  } else if (state_ == SupervisorState::kRetract && reason_ == SupervisorReason::kModelOvertook &&
             motion_ == Motion::kHold && fresh) {
    static constexpr char kAtRetractDepth[] =
        "withdrawn to the retract depth, still inside the new margin: waiting for a model that "
        "clears it, or ABORT";
    // Clear by the tracking allowance too: closer, no trajectory could start, and resting
    // there would withdraw again at once (where the withdrawal has no room, for ever).
    if (check_.check_pose(setpoint_.position, kTrackingAllowanceMm).ok()) {
      enter(SupervisorState::kRunning, SupervisorReason::kWaitingForTrajectory,
            "withdrawn clear of the new bound; waiting for a trajectory");
    } else if (setpoint_.position[kInsertion] > retract_depth_mm()) {
      // Not clear where the withdrawal stopped: a newer model moved the bound in again while
      // the inputs were stale. On out (to the retract depth at most).
      begin_retract(setpoint_.position, setpoint_utime_);
    } else if (std::strcmp(reason_text(), kAtRetractDepth) != 0) {
      // No farther out is safe: say so once, for the operator.
      enter(SupervisorState::kRetract, SupervisorReason::kModelOvertook, kAtRetractDepth);
    }
  } else if (state_ == SupervisorState::kRetract && reason_ == SupervisorReason::kPatientMovement &&
             motion_ == Motion::kHold && fresh && !movement_ && model_after_clear_us_ >= 0) {
    const safety::PoseReport pose = check_.check_pose(setpoint_.position);
    if (pose.ok()) {
      enter(SupervisorState::kRunning, SupervisorReason::kMovementCleared,
            "the model is consistent again; waiting for a trajectory");
    }
  }
  if (now_us_ >= next_status_us_) {
    next_status_us_ = now_us_ + static_cast<int64_t>(1e6 / config_.supervisor.status_rate_hz);
    publish_status();
  }
}

void SupervisorNode::on_clock(int64_t utime) {
  if (utime > now_us_) now_us_ = utime;
  const bool was_running = state_ == SupervisorState::kRunning;
  run_watchdogs();
  // Without states nothing can be streamed: ask the robot to hold once, if it still listens.
  if (was_running && state_ == SupervisorState::kHold && reason_ == SupervisorReason::kStateStale &&
      have_state_) {
    publish_command(state_msg_, vitreo::robot_command_t::MODE_HOLD, at_rest(measured(state_msg_)));
  }
}

// ---------------------------------------------------------------------------------------------
// Motion generation.

void SupervisorNode::begin_stop(const JointSample& from, int64_t from_utime) {
  stop_from_ = from;
  stop_start_us_ = from_utime;
  stop_duration_s_ =
      check_.stop_duration_s(from.velocity, config_.supervisor.stop_deceleration_fraction);
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    stop_decel_[u] = stop_duration_s_ > 0.0 ? from.velocity[u] / stop_duration_s_ : 0.0;
  }
  // The surface the stop's path was verified on: a tracked setpoint's own stop was checked with
  // it, and a stop begun again from one of its samples goes on along the same path.
  if (motion_ == Motion::kTrack) {
    stop_model_version_ = setpoint_model_version_;
  } else if (motion_ != Motion::kStop) {
    stop_model_version_ = model_version_;
  }
  motion_ = Motion::kStop;
}

JointSample SupervisorNode::stop_sample(int64_t utime) const {
  const double tau =
      std::clamp(static_cast<double>(utime - stop_start_us_) * 1e-6, 0.0, stop_duration_s_);
  JointSample s;
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    s.position[u] =
        stop_from_.position[u] + stop_from_.velocity[u] * tau - 0.5 * stop_decel_[u] * tau * tau;
    s.velocity[u] = tau < stop_duration_s_ ? stop_from_.velocity[u] - stop_decel_[u] * tau : 0.0;
  }
  return s;
}

JointVector SupervisorNode::stop_reach(const JointSample& s) const {
  return check_.stop_reach(s.position, s.velocity, config_.supervisor.stop_deceleration_fraction);
}

void SupervisorNode::begin_retract(const JointVector& from, int64_t from_utime) {
  retract_after_stop_ = false;
  retract_pose_ = from;
  retract_from_mm_ = from[kInsertion];
  retract_to_mm_ = std::min(retract_from_mm_, retract_depth_mm());
  retract_start_us_ = from_utime;
  // Even where it is out far enough already: the withdrawal then ends (and completes an abort)
  // at once.
  motion_ = Motion::kRetract;
}

double SupervisorNode::retract_depth_mm() const {
  return std::max(config_.supervisor.retract_depth_mm, config_.procedure.trocar_end_depth_mm);
}

void SupervisorNode::take_over_withdrawal(SupervisorReason reason, const char* text) {
  // A withdrawal under way already runs to the retract depth (only kModelOvertook ended it
  // early); a stop before it, or the rest after it, goes on out.
  if (motion_ == Motion::kStop) retract_after_stop_ = true;
  if (motion_ == Motion::kHold) begin_retract(setpoint_.position, setpoint_utime_);
  enter(SupervisorState::kRetract, reason, text);
}

JointSample SupervisorNode::retract_sample(int64_t utime) const {
  // Trapezoidal withdrawal of the insertion joint from retract_from_mm_ to retract_to_mm_.
  const JointLimits& l = robot_.limits(kInsertion);
  const double f = config_.supervisor.stop_deceleration_fraction;
  const double v_max = std::min(config_.supervisor.retract_speed_mm_s, f * l.velocity);
  const double a = f * l.acceleration;
  const double distance = retract_from_mm_ - retract_to_mm_;
  double t_acc = v_max / a, t_flat = 0.0, v_peak = v_max;
  if (a * t_acc * t_acc > distance) {
    t_acc = std::sqrt(distance / a);
    v_peak = a * t_acc;
  } else {
    t_flat = (distance - a * t_acc * t_acc) / v_max;
  }
  const double tau = std::max(0.0, static_cast<double>(utime - retract_start_us_) * 1e-6);
  double travelled = 0.0, speed = 0.0;
  if (tau < t_acc) {
    travelled = 0.5 * a * tau * tau;
    speed = a * tau;
  } else if (tau < t_acc + t_flat) {
    travelled = 0.5 * a * t_acc * t_acc + v_peak * (tau - t_acc);
    speed = v_peak;
  } else if (tau < 2.0 * t_acc + t_flat) {
    const double rest = 2.0 * t_acc + t_flat - tau;
    travelled = distance - 0.5 * a * rest * rest;
    speed = a * rest;
  } else {
    travelled = distance;
  }
  JointSample s = at_rest(retract_pose_);
  s.position[kInsertion] = retract_from_mm_ - travelled;
  s.velocity[kInsertion] = -speed;
  return s;
}

const char* SupervisorNode::oct_guard(const JointSample& next, double sigma_mm,
                                      double stop_mm) const {
  // Each reading bounds how deep the tip may go along its ray: the wall may be tilted up to
  // the configured obliquity, so the Euclidean room is at least distance x cos(obliquity); the
  // travel since the reading is subtracted. A single short reading (a spurious peak) does not
  // trip the guard: it trips when neither of the two newest readings along the instrument
  // shows enough room for the margin, the instrument's radius and the stop.
  const SupervisorConfig& c = config_.supervisor;
  if (next.velocity[kInsertion] <= 1e-9 || sigma_mm <= c.oct_guard_sigma_mm) return nullptr;
  const Eigen::Vector3d going = direction(next.position[kPhi], next.position[kPsi]);
  double limit = -std::numeric_limits<double>::infinity();
  int usable = 0;
  for (const GuardReading& r : guard_readings_) {
    if (!r.valid || static_cast<double>(now_us_ - r.utime) * 1e-6 > c.oct_guard_max_age_s) continue;
    if (std::acos(std::clamp(r.direction.dot(going), -1.0, 1.0)) > c.oct_guard_max_angle_rad)
      continue;
    ++usable;
    limit = std::max(limit, r.depth_limit_mm);
  }
  if (usable == 0) return "no fresh OCT reading along the instrument";
  const double need =
      config_.procedure.safety_margin_mm + config_.procedure.instrument_radius_mm + stop_mm;
  if (next.position[kInsertion] + need > limit) return "the OCT shows too little room ahead";
  return nullptr;
}

bool SupervisorNode::check_setpoint(const JointSample& next, const JointSample& previous,
                                    double dt_s, safety::PoseReport* report,
                                    SupervisorReason* reason) {
  *reason = SupervisorReason::kSetpointBlocked;
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    const double v_max = robot_.limits(j).velocity * (1.0 + kLimitTolerance);
    const double step = std::abs(next.position[u] - previous.position[u]);
    if (!(std::abs(next.velocity[u]) <= v_max) || !(step <= v_max * dt_s + 1e-12)) {
      std::snprintf(text_.data(), text_.size(),
                    "setpoint blocked: joint %d beyond its velocity limit", j);
      return false;
    }
  }
  const JointVector stop_at = stop_reach(next);
  const double stop_mm = safety::tip_travel_bound_mm(next.position, stop_at);
  const double travel =
      (robot_.tip_position(next.position) - robot_.tip_position(previous.position)).norm();
  // The setpoint and every pose of the stop that would follow it (the stop runs on a straight
  // joint line, so it is checked along that line, not as a ball of its length), from the end of
  // the robot's coast: should this supervisor send nothing more (descheduled), the robot goes
  // on at the setpoint's velocity until its own watchdog holds it. A whole run over UDP latched
  // ESTOP when the robot coasted 15 um past a setpoint whose stop was 5 um long.
  *report = check_.check_stop(next.position, stop_at, 0.5 * travel, kTrackingAllowanceMm);
  if (std::isfinite(report->tip_clearance_mm)) {
    last_clearance_mm_ = report->tip_clearance_mm;
    min_clearance_mm_ = std::min(min_clearance_mm_, report->tip_clearance_mm);
  }
  if (report->fault == safety::Fault::kMargin) {
    std::snprintf(text_.data(), text_.size(),
                  "setpoint blocked: %s (clearance %.3f mm, needs %.3f mm; stop within %.3f mm)",
                  safety::fault_name(report->fault), report->tip_clearance_mm,
                  report->required_clearance_mm, stop_mm);
    return false;
  }
  if (report->fault == safety::Fault::kTrocar) {
    std::snprintf(text_.data(), text_.size(),
                  "setpoint blocked: %s (a pose of its stop at depth %.6f mm, out past the "
                  "trocar's end at %.3f mm; stop within %.3f mm)",
                  safety::fault_name(report->fault), report->depth_mm,
                  config_.procedure.trocar_end_depth_mm, stop_mm);
    return false;
  }
  if (!report->ok()) {
    std::snprintf(text_.data(), text_.size(), "setpoint blocked: %s (stop within %.3f mm)",
                  safety::fault_name(report->fault), stop_mm);
    return false;
  }
  if (const char* why = oct_guard(next, report->sigma_mm, stop_mm)) {
    *reason = SupervisorReason::kOctGuard;
    std::snprintf(text_.data(), text_.size(), "OCT guard: advancing where sigma is %.3f mm: %s",
                  report->sigma_mm, why);
    return false;
  }
  return true;
}

JointSample SupervisorNode::expected_setpoint(int64_t utime) const {
  if (motion_ == Motion::kTrack && !active_.empty()) return sample_waypoints(active_, utime);
  return at_rest(setpoint_.position);
}

// ---------------------------------------------------------------------------------------------
// Inputs.

Reason SupervisorNode::on_state(const vitreo::robot_state_t& state) {
  const SupervisorConfig& c = config_.supervisor;
  // Before any arithmetic on its time: a state stamped near INT64_MIN made its age overflow to
  // "fresh" and the step allowed since the last one unbounded, and one stamped 2^62 ahead moved
  // robot time past every later state for good.
  if (const char* problem = robot_state_problem(state, robot_)) {
    io_.reject_because(problem);
    return Reason::kInvalid;
  }
  // A state may come well ahead of the supervisor's robot time after a pause (states lost on
  // the bus, the supervisor descheduled): the pause's own checks judge it. Only a lead no pause
  // explains is refused; a forged one within it holds the robot until robot time catches up.
  if (have_state_ && state.utime - now_us_ > kMaxMessageLeadUs) {  // both >= 0: no overflow
    io_.reject_because("stamped more than 5 s after the supervisor's robot time");
    return Reason::kInvalid;
  }
  newest_state_utime_ = std::max(newest_state_utime_, state.utime);
  if (static_cast<double>(now_us_ - state.utime) * 1e-6 > c.state_max_latency_s) {
    ++late_states_;  // answering it would command the robot for a moment already past
    run_watchdogs();
    io_.reject_because("older than state_max_latency_s when handled: not answered");
    return Reason::kStale;
  }
  late_states_ = 0;
  const bool resumed =
      have_state_ && static_cast<double>(std::max(now_us_, state.utime) - last_state_us_) * 1e-6 >
                         c.state_timeout_s;
  if (state.utime > now_us_) now_us_ = state.utime;
  state_msg_ = state;
  have_state_ = true;
  last_state_us_ = now_us_;
  const JointVector q = measured(state);
  const bool passive = state_ == SupervisorState::kIdle || state_ == SupervisorState::kDone ||
                       state_ == SupervisorState::kEstop;
  // A pause while the trajectory asks for no motion, the robot resting where it asks (the hold
  // that begins every trajectory from rest), changes nothing: it goes on. Over UDP with
  // censored scans, pauses every half second dropped each such trajectory within 0.1 s of its
  // 0.3 s hold, and the robot stood still for 370 s.
  bool harmless_pause = false;
  if (resumed && !passive && motion_ == Motion::kTrack && !active_.empty()) {
    const JointSample asked = sample_waypoints(active_, state.utime);
    harmless_pause = !moving(asked) && first_joint_off(at_rest(q), asked, c) < 0;
  }
  if (!have_setpoint_ || (resumed && !harmless_pause) || passive) {
    // The robot holds where it is: take the setpoint from it.
    setpoint_ = at_rest(q);
    setpoint_utime_ = state.utime;
    have_setpoint_ = true;
    // A withdrawal (or the stop before it) starts afresh from where the robot held: over UDP
    // with censored scans a pause in the stop before one left the robot at rest inside the
    // margin in RETRACT, waiting for a withdrawal that never began, for good.
    const bool withdrawing =
        state_ == SupervisorState::kRetract && (retract_after_stop_ || motion_ == Motion::kRetract);
    if (resumed && withdrawing) {
      have_pending_ = false;
      begin_retract(setpoint_.position, state.utime);
    } else if (resumed && motion_ != Motion::kHold) {
      motion_ = Motion::kHold;
      have_pending_ = false;
      // Say so: a status that still named the trajectory as streaming had the planner splice on
      // it, and miss by as far as the robot would have gone (over UDP with censored scans, a
      // descheduled supervisor then rejected hundreds of trajectories in a row).
      if (state_ == SupervisorState::kRunning) {
        enter(SupervisorState::kRunning, SupervisorReason::kWaitingForTrajectory,
              "the robot's states paused: holding where it is; waiting for a trajectory");
      }
    }
  }

  if (state.mode == vitreo::robot_state_t::MODE_ESTOP && state_ != SupervisorState::kEstop &&
      reset_ticks_ == 0) {
    enter_estop(SupervisorReason::kRobotEstop, "the robot latched an emergency stop");
  }
  run_watchdogs();

  // The measured tip must never be inside the margin (except while withdrawing from it).
  if ((state_ == SupervisorState::kRunning || state_ == SupervisorState::kHold ||
       state_ == SupervisorState::kPaused) &&
      check_.surface() != nullptr) {
    const double clearance = check_.tip_clearance_mm(q, check_.margin_mm() + 1.0);
    // A stop (or the rest after it) whose path was verified on an older surface than the
    // newest, whatever started it (a tightened model, a blocked setpoint, a watchdog): what it
    // runs into is the new surface's doing. A whole lockstep run with censored scans, models at
    // 20 Hz, once latched an emergency stop in a stop that a blocked setpoint began, the tip
    // 2 um off its setpoint at 0.4999 mm.
    const bool stopped_on_older_model = (motion_ == Motion::kStop || motion_ == Motion::kHold) &&
                                        stop_model_version_ != model_version_;
    const bool model_changed_since_state = model_version_ != state_model_version_;
    const bool model_overtook = model_changed_since_state || stopped_on_older_model;
    const bool tightened_stop =
        state_ == SupervisorState::kHold && reason_ == SupervisorReason::kModelTightened;
    // At rest where no trajectory can start: a resting robot gets no readings that could move
    // the bound back, so it would wait there for ever. Withdraw, as from a bound that overtook
    // the tip.
    //  - After a stop on a tightened model, within kOvertookClearanceMm of the margin: a
    //    trajectory's first samples need room beyond it.
    //  - Otherwise (RUNNING, or a HOLD that is not a watchdog's), outside the margin (inside it
    //    is the emergency stop below) with the resting setpoint within the tracking allowance
    //    every setpoint must keep: the first setpoint of any trajectory is blocked. A whole
    //    lockstep run with censored scans (hyperopic eye) held so for good, 5 um inside the
    //    allowance, after a model moved the bound in next to the resting tip.
    const auto stuck_at_rest = [&] {
      const bool resting =
          motion_ == Motion::kHold && (state_ == SupervisorState::kRunning ||
                                       (state_ == SupervisorState::kHold && !is_watchdog(reason_)));
      if (!resting) return false;
      if (tightened_stop) return clearance < check_.margin_mm() + kOvertookClearanceMm;
      return clearance >= check_.margin_mm() &&
             clearance < check_.margin_mm() + 2.0 * kTrackingAllowanceMm &&
             check_.tip_clearance_mm(setpoint_.position, check_.margin_mm() + 1.0) <
                 check_.margin_mm() + kTrackingAllowanceMm;
    };
    if (clearance < check_.margin_mm() && model_overtook) {
      // The robot did not move into it: a new model moved the bound past the tip (uncertainty
      // grows where the OCT has not looked, or readings pin the shape nearer). Withdraw along
      // the axis until clear.
      std::snprintf(text_.data(), text_.size(),
                    "a new model puts the tip inside the margin (clearance %.3f mm < %.3f mm)",
                    clearance, check_.margin_mm());
      enter_retract(SupervisorReason::kModelOvertook, text_.data());
    } else if (stuck_at_rest()) {
      if (tightened_stop) {
        std::snprintf(text_.data(), text_.size(),
                      "stopped %.3f mm beyond the tightened margin, too close to start again",
                      clearance - check_.margin_mm());
      } else {
        std::snprintf(text_.data(), text_.size(),
                      "at rest %.3f mm beyond the margin, closer than a setpoint may come",
                      clearance - check_.margin_mm());
      }
      enter_retract(SupervisorReason::kModelOvertook, text_.data());
    } else if (clearance < check_.margin_mm()) {
      // Where the robot was told to be: a tracking error shows as a distance to the setpoint.
      const double off_mm =
          (robot_.tip_position(q) - robot_.tip_position(setpoint_.position)).norm();
      std::snprintf(text_.data(), text_.size(),
                    "measured tip clearance %.4f mm < margin %.3f mm (%.4f mm from the setpoint, "
                    "whose clearance is %.4f mm)",
                    clearance, check_.margin_mm(), off_mm,
                    check_.tip_clearance_mm(setpoint_.position, check_.margin_mm() + 1.0));
      enter_estop(SupervisorReason::kMarginViolated, text_.data());
    }
  }
  state_model_version_ = model_version_;

  const int64_t t_next = state.utime + period_us_;
  const double dt = static_cast<double>(t_next - setpoint_utime_) * 1e-6;
  JointSample next = setpoint_;
  int8_t mode = vitreo::robot_command_t::MODE_TRACK;
  switch (state_) {
    case SupervisorState::kIdle:
    case SupervisorState::kDone:
      mode = vitreo::robot_command_t::MODE_HOLD;
      next = at_rest(q);
      break;
    case SupervisorState::kEstop:
      mode = vitreo::robot_command_t::MODE_ESTOP;
      next = at_rest(q);
      break;
    default: {
      if (have_pending_ && t_next >= pending_from_us_) {
        active_.swap(pending_);
        active_seq_ = pending_seq_;
        active_final_ = pending_final_;
        active_phase_ = pending_phase_;
        have_pending_ = false;
        hint_ = 0;
        motion_ = Motion::kTrack;
      }
      switch (motion_) {
        case Motion::kHold:
          next = at_rest(setpoint_.position);
          break;
        case Motion::kTrack: {
          if (t_next >= active_.back().utime) {
            const Waypoint& end = active_.back();
            JointSample last;
            last.position = end.position;
            last.velocity = end.velocity;
            if (moving(last)) {
              begin_stop(last, end.utime);  // verified at acceptance
              next = stop_sample(t_next);
            } else {
              motion_ = Motion::kHold;
              next = at_rest(end.position);
            }
            if (active_final_ && active_phase_ == vitreo::trajectory_t::PHASE_RETREAT) {
              done_when_at_rest_ = true;
            } else if (!active_final_) {
              enter(SupervisorState::kHold, SupervisorReason::kTrajectoryEnded,
                    "the trajectory ended before its successor arrived");
            } else {
              enter(SupervisorState::kRunning, SupervisorReason::kWaitingForTrajectory,
                    "final segment of its phase done; waiting for a trajectory");
            }
            break;
          }
          next = sample_waypoints(active_, t_next, &hint_);
          safety::PoseReport report;
          SupervisorReason why = SupervisorReason::kNone;
          if (!check_setpoint(next, setpoint_, dt, &report, &why)) {
            ++setpoints_blocked_;
            begin_stop(setpoint_, setpoint_utime_);
            next = stop_sample(t_next);
            have_pending_ = false;
            enter(SupervisorState::kHold, why, text_.data());
          } else {
            setpoint_model_version_ = model_version_;  // next, and its own stop, verified on it
          }
          break;
        }
        case Motion::kStop: {
          next = stop_sample(t_next);
          const safety::PoseReport report = check_.check_pose(next.position);
          if (!report.ok() && report.fault != safety::Fault::kNoModel &&
              state_ != SupervisorState::kRetract) {
            if (stop_model_version_ != model_version_) {
              // Verified on an older surface: the new one moved in on the stop's path (the
              // measured tip, lagging its setpoints, has not crossed yet). Withdraw, as from a
              // bound that overtook the tip.
              std::snprintf(text_.data(), text_.size(),
                            "a new model puts the stop's path inside the margin (%s)",
                            safety::fault_name(report.fault));
              enter_retract(SupervisorReason::kModelOvertook, text_.data());
              next = stop_sample(t_next);
              break;
            }
            std::snprintf(text_.data(), text_.size(), "the controlled stop itself fails: %s",
                          safety::fault_name(report.fault));
            enter_estop(SupervisorReason::kStopPathBlocked, text_.data());
            mode = vitreo::robot_command_t::MODE_ESTOP;
            next = at_rest(q);
            break;
          }
          if (static_cast<double>(t_next - stop_start_us_) * 1e-6 >= stop_duration_s_) {
            motion_ = Motion::kHold;
            if (retract_after_stop_) begin_retract(next.position, t_next);
          }
          break;
        }
        case Motion::kRetract: {
          next = retract_sample(t_next);
          if (reason_ == SupervisorReason::kModelOvertook &&
              check_.tip_clearance_mm(next.position, check_.margin_mm() + 1.0) >=
                  check_.margin_mm() + kOvertookClearanceMm) {
            // Clear again (with room to brake): no need to withdraw all the way.
            begin_stop(next, t_next);
            break;
          }
          if (next.position[kInsertion] <= retract_to_mm_ && !moving(next)) {
            motion_ = Motion::kHold;
            if (reason_ == SupervisorReason::kOperatorAbort) {
              enter(SupervisorState::kDone, SupervisorReason::kAbortComplete,
                    "aborted by the operator: retracted");
            }
          }
          break;
        }
      }
      if (done_when_at_rest_ && motion_ == Motion::kHold) {
        done_when_at_rest_ = false;
        if (state_ == SupervisorState::kRunning) {
          enter(SupervisorState::kDone, SupervisorReason::kProcedureComplete,
                "the final retreat is complete");
        }
      }
      if (state_ == SupervisorState::kEstop) {
        mode = vitreo::robot_command_t::MODE_ESTOP;
        next = at_rest(q);
      }
    }
  }
  if (reset_ticks_ > 0) {
    mode = vitreo::robot_command_t::MODE_RESET;
    --reset_ticks_;
    if (state.mode != vitreo::robot_state_t::MODE_ESTOP && reset_ticks_ < kResetTicks - 1)
      reset_ticks_ = 0;
  }
  publish_command(state, mode, next);
  setpoint_ = next;
  setpoint_utime_ = t_next;
  return Reason::kNone;
}

Reason SupervisorNode::on_model(const vitreo::retina_model_t& msg) {
  service();  // a surface finished meanwhile is taken first
  if (const char* problem = model_order_.problem(msg.utime, have_state_ ? now_us_ : -1)) {
    io_.reject_because(problem);
    return Reason::kStale;
  }
  // An unchanged surface (the mapper republishes when no scan was used) keeps its mesh.
  const bool same = have_last_model_ && msg.degree == last_model_.degree &&
                    msg.phi_min_rad == last_model_.phi_min_rad &&
                    msg.psi_min_rad == last_model_.psi_min_rad &&
                    msg.knot_spacing_phi_rad == last_model_.knot_spacing_phi_rad &&
                    msg.knot_spacing_psi_rad == last_model_.knot_spacing_psi_rad &&
                    msg.num_phi == last_model_.num_phi && msg.num_psi == last_model_.num_psi &&
                    msg.representation_variance_mm2 == last_model_.representation_variance_mm2 &&
                    msg.control_points_mm == last_model_.control_points_mm &&
                    msg.covariance_band_mm2 == last_model_.covariance_band_mm2;
  if (same) {
    // The newest changed model is the one it repeats: whichever surface that is, in use, being
    // built or waiting, now dates from this message.
    DatedModel* newest = queued_model_    ? &*queued_model_
                         : mesh_pending() ? &*mesh_job_.model
                                          : nullptr;
    if (newest) {
      newest->seq = msg.seq;
      newest->arrived_us = now_us_;
    } else {
      note_model(msg.seq, now_us_);
    }
    model_order_.take(msg.utime);
    return Reason::kNone;
  }
  std::optional<RetinaModel> model = RetinaModel::from_message(msg, &model_error_);
  if (!model) {
    io_.reject_because(model_error_.c_str());
    return Reason::kInvalid;
  }
  DatedModel dated{std::move(*model), msg.seq, now_us_};
  if (mesh_pending()) {
    queued_model_ = std::move(dated);  // a model that waited for it is superseded
  } else {
    build_surface(std::move(dated));  // if it throws, the model is not taken
  }
  last_model_ = msg;
  have_last_model_ = true;
  model_order_.take(msg.utime);
  return Reason::kNone;
}

void SupervisorNode::build_surface(DatedModel model) {
  if (mesh_build_ == MeshBuild::kBackground) {
    mesh_job_.model = std::move(model);
    if (start_mesh_thread()) return;
    model = std::move(*mesh_job_.model);  // no thread to be had: built here, not waited for
  }
  check_.set_model(model.model);
  take_surface(model.seq, model.arrived_us);
}

bool SupervisorNode::start_mesh_thread() {
  mesh_job_.error.clear();
  // The thread reads the surface in use (the seeds of the new one) and nothing of this node
  // writes it until the thread is done: service() takes the new surface after the join.
  return mesh_thread_.start([this] {
    // Under the real-time FIFO scheduler (scripts/launch) the build and its helpers would keep
    // both cores from the state handler and the simulator until done (over UDP: about 1,200
    // states not answered in time in a run); the normal scheduler lets those preempt it.
    // Lowering the policy needs no privilege; where it fails the build runs on as it is.
    const sched_param normal{};
    pthread_setschedparam(pthread_self(), SCHED_OTHER, &normal);
    mesh_job_.retired.reset();
    if (before_mesh_built_) before_mesh_built_();
    try {
      mesh_job_.surface = check_.make_surface(mesh_job_.model->model);
    } catch (const std::exception& error) {
      mesh_job_.error = error.what();
    } catch (...) {
      mesh_job_.error = "an unknown exception";
    }
  });
}

void SupervisorNode::service() {
  if (!mesh_thread_.running() || !mesh_thread_.done()) return;
  mesh_thread_.join();
  const DatedModel& built = *mesh_job_.model;
  if (mesh_job_.error.empty()) {
    mesh_job_.retired = check_.shared_surface();
    check_.set_surface(std::move(mesh_job_.surface));
    take_surface(built.seq, built.arrived_us);
  } else {
    // Counted as the model's rejection, as it is when the handler builds the surface itself.
    std::snprintf(text_.data(), text_.size(), "model seq %lld: its bound surface failed: %s",
                  static_cast<long long>(built.seq), mesh_job_.error.c_str());
    io_.health().reject(Reason::kInvalid, channels::kRetinaModel, text_.data());
    if (!queued_model_) have_last_model_ = false;  // its next repeat is built again
  }
  if (queued_model_) {
    DatedModel next = std::move(*queued_model_);
    queued_model_.reset();
    build_surface(std::move(next));
  }
}

void SupervisorNode::note_model(int64_t seq, int64_t arrived_us) {
  have_model_ = true;
  last_model_us_ = arrived_us;
  model_seq_ = seq;
  if (!movement_ && movement_clear_since_us_ >= 0 &&
      static_cast<double>(arrived_us - movement_clear_since_us_) * 1e-6 >=
          config_.supervisor.movement_clear_s &&
      model_after_clear_us_ < 0) {
    model_after_clear_us_ = arrived_us;
  }
}

void SupervisorNode::take_surface(int64_t seq, int64_t arrived_us) {
  ++model_version_;
  note_model(seq, arrived_us);
  // The newest model may forbid what was accepted on an older one: stop at once if so.
  if (motion_ == Motion::kTrack && state_ == SupervisorState::kRunning) {
    const safety::PathReport report = check_.check_waypoints(active_, setpoint_utime_);
    if (!report.ok()) {
      std::snprintf(text_.data(), text_.size(),
                    "the new model (seq %lld) forbids the trajectory: %s",
                    static_cast<long long>(seq), report.describe(now_us_).c_str());
      enter_hold(SupervisorReason::kModelTightened, text_.data());
    }
  }
  if (have_pending_ && !check_.check_waypoints(pending_, pending_from_us_).ok()) {
    // Dropped before it started: say so, or the planner goes on splicing on a trajectory that
    // never streams (over UDP with censored scans, 3 in 4 of its trajectories then missed the
    // setpoint, by up to 0.6 rad).
    have_pending_ = false;
    status_msg_.accepted_trajectory_seq = motion_ == Motion::kTrack ? active_seq_ : -1;
    char what[96];
    std::snprintf(what, sizeof(what), "the new model (seq %lld) forbids it before it starts",
                  static_cast<long long>(seq));
    count_rejection(pending_seq_, what);
  }
}

Reason SupervisorNode::on_scan(const vitreo::oct_scan_t& scan) {
  // The guard trusts the reading's distance: one beyond the range would switch it off.
  if (const char* problem = oct_reading_problem(scan, config_.robot_sim.oct_range_mm, robot_)) {
    io_.reject_because(problem);
    return Reason::kInvalid;
  }
  if (have_state_ && scan.utime - now_us_ > max_lead_us_) {  // both >= 0: no overflow
    io_.reject_because("stamped more than state_timeout_s after the newest ROBOT_STATE");
    return Reason::kInvalid;
  }
  // A reading older than the OCT watchdog allows must not keep that watchdog content.
  if (have_state_ &&
      static_cast<double>(now_us_ - scan.utime) * 1e-6 > config_.supervisor.oct_timeout_s) {
    io_.reject_because("older than oct_timeout_s");
    return Reason::kStale;
  }
  scan_ = scan;
  have_scan_ = true;
  last_scan_us_ = now_us_;
  GuardReading& r = guard_readings_[guard_next_];
  guard_next_ = (guard_next_ + 1) % guard_readings_.size();
  r.valid = true;
  r.utime = scan.utime;
  r.direction = direction(scan.joint_position[kPhi], scan.joint_position[kPsi]);
  const double room = scan.in_range ? scan.distance_mm : scan.range_mm;
  r.depth_limit_mm = scan.joint_position[kInsertion] +
                     room * std::cos(config_.supervisor.oct_guard_max_obliquity_rad);
  return Reason::kNone;
}

Reason SupervisorNode::on_mapper_status(const vitreo::mapper_status_t& status) {
  // Only what clears a suspicion must be in order: a suspicion, from whenever, only withdraws,
  // and a status forged ahead must not silence the mapper's own for seconds.
  const char* problem = mapper_status_order_.problem(status.utime, have_state_ ? now_us_ : -1);
  if (problem && !(status.patient_movement_suspected && status.utime >= 0)) {
    io_.reject_because(problem);
    return Reason::kStale;
  }
  if (!problem) mapper_status_order_.take(status.utime);
  if (status.patient_movement_suspected) {
    movement_ = true;
    movement_clear_since_us_ = -1;
    model_after_clear_us_ = -1;
    const char* const text = "the mapper suspects patient movement: withdrawing along the axis";
    if (state_ == SupervisorState::kRunning || state_ == SupervisorState::kHold ||
        state_ == SupervisorState::kPaused) {
      enter_retract(SupervisorReason::kPatientMovement, text);
    } else if (state_ == SupervisorState::kRetract && reason_ == SupervisorReason::kModelOvertook) {
      take_over_withdrawal(SupervisorReason::kPatientMovement, text);
    }
  } else if (movement_) {
    movement_ = false;
    movement_clear_since_us_ = now_us_;
  }
  return Reason::kNone;
}

void SupervisorNode::count_rejection(int64_t seq, const char* what) {
  ++trajectories_rejected_;
  std::snprintf(text_.data(), text_.size(), "trajectory %lld: %s", static_cast<long long>(seq),
                what);
  status_msg_.last_rejection.assign(text_.data());
  publish_status();
}

Reason SupervisorNode::on_trajectory(const vitreo::trajectory_t& t) {
  service();  // checked on the newest surface there is
  auto reject = [&](Reason reason, const char* what) {
    count_rejection(t.seq, what);
    io_.reject_because(status_msg_.last_rejection.c_str());  // kept until the next rejection
    return reason;
  };
  // Its size first, whatever the state: the planner's trajectories cover horizon_s (7.5 s) in
  // about 200 points, and a million points took the handler 1.1 s and kept its buffers that
  // large for good. (Times are compared only once the first is known not to be negative.)
  if (t.num_points > kMaxTrajectoryPoints)
    return reject(Reason::kInvalid, "more points than kMaxTrajectoryPoints (20000)");
  if (t.num_points >= 1 && t.points.front().utime < 0)
    return reject(Reason::kInvalid, "a point's utime negative");
  if (t.num_points >= 2 && t.points.back().utime >= t.points.front().utime &&
      static_cast<double>(t.points.back().utime - t.points.front().utime) * 1e-6 >
          kMaxTrajectoryDurationS) {
    return reject(Reason::kInvalid, "longer than kMaxTrajectoryDurationS (120 s)");
  }
  // Not while the mapper suspects patient movement (RUNNING then withdraws at once; HOLD after
  // an operator's reset may see it).
  const bool accepting =
      !movement_ && (state_ == SupervisorState::kRunning ||
                     (state_ == SupervisorState::kHold && !is_watchdog(reason_)));
  if (!accepting) {
    std::snprintf(text_.data(), text_.size(), "not accepting trajectories in %s",
                  state_name(state_));
    std::string what(text_.data());
    return reject(Reason::kNone, what.c_str());
  }
  if (!have_state_ || check_.surface() == nullptr)
    return reject(Reason::kNone, "no state or model yet");
  if (t.num_points < 2) return reject(Reason::kInvalid, "fewer than two points");
  if (t.utime < 0) return reject(Reason::kInvalid, "utime negative");
  if (static_cast<double>(now_us_ - t.utime) * 1e-6 > config_.supervisor.trajectory_max_age_s) {
    return reject(Reason::kStale, "planned too long ago");
  }
  if (t.utime - now_us_ > max_lead_us_) return reject(Reason::kInvalid, "planned in the future");
  incoming_.resize(t.points.size());
  for (size_t i = 0; i < t.points.size(); ++i) {
    incoming_[i].utime = t.points[i].utime;
    for (int j = 0; j < kNumJoints; ++j) {
      incoming_[i].position[static_cast<size_t>(j)] = t.points[i].joint_position[j];
      incoming_[i].velocity[static_cast<size_t>(j)] = t.points[i].joint_velocity[j];
    }
    if (i > 0 && incoming_[i].utime <= incoming_[i - 1].utime) {
      return reject(Reason::kInvalid, "times not strictly increasing");
    }
  }
  const int64_t t_next = setpoint_utime_ + period_us_;
  const int64_t splice = std::max(incoming_.front().utime, t_next);
  if (incoming_.back().utime <= splice)
    return reject(Reason::kInvalid, "ends before it could start");
  if (motion_ == Motion::kStop || motion_ == Motion::kRetract) {
    return reject(Reason::kNone, "a controlled stop is in progress");
  }
  if (motion_ == Motion::kTrack && splice > active_.back().utime) {
    return reject(Reason::kInvalid, "starts after the current trajectory ends");
  }
  const JointSample expected = expected_setpoint(splice);
  const JointSample got = sample_waypoints(incoming_, splice);
  if (const int j = first_joint_off(got, expected, config_.supervisor); j >= 0) {
    const auto u = static_cast<size_t>(j);
    const double dp = std::abs(got.position[u] - expected.position[u]);
    const double dv = std::abs(got.velocity[u] - expected.velocity[u]);
    // Name what it was compared with: the planner must splice on what actually streams.
    char against[64];
    if (motion_ == Motion::kTrack && !active_.empty()) {
      std::snprintf(against, sizeof(against), "trajectory %lld",
                    static_cast<long long>(active_seq_));
    } else {
      std::snprintf(against, sizeof(against), "the robot at rest");
    }
    char what[224];
    std::snprintf(what, sizeof(what),
                  "does not continue the current setpoint (%s, %.3f s from its first point): "
                  "joint %d off by %.4g (velocity %.4g)",
                  against, 1e-6 * static_cast<double>(splice - incoming_.front().utime), j, dp, dv);
    return reject(Reason::kInvalid, what);
  }
  const safety::PathReport report = check_.check_waypoints(incoming_, splice);
  if (!report.ok()) return reject(Reason::kInvalid, report.describe(now_us_).c_str());
  // If it ends moving, the stop beyond its end must be safe too.
  JointSample end;
  end.position = incoming_.back().position;
  end.velocity = incoming_.back().velocity;
  if (moving(end)) {
    const safety::PoseReport stop =
        check_.check_stop(end.position, stop_reach(end), 0.0, kTrackingAllowanceMm);
    if (!stop.ok()) return reject(Reason::kInvalid, "no safe stop after its last point");
  }

  if (splice <= t_next) {
    active_.swap(incoming_);
    active_seq_ = t.seq;
    active_final_ = t.final_segment;
    active_phase_ = t.phase;
    hint_ = 0;
    motion_ = Motion::kTrack;
    have_pending_ = false;
  } else {
    pending_.swap(incoming_);
    pending_seq_ = t.seq;
    pending_final_ = t.final_segment;
    pending_phase_ = t.phase;
    pending_from_us_ = splice;
    have_pending_ = true;
  }
  ++trajectories_accepted_;
  status_msg_.accepted_trajectory_seq = t.seq;
  if (state_ != SupervisorState::kRunning || reason_ != SupervisorReason::kTrajectoryRunning) {
    enter(SupervisorState::kRunning, SupervisorReason::kTrajectoryRunning,
          "streaming a trajectory");
  }
  return Reason::kNone;
}

void SupervisorNode::reply(int64_t seq, bool accepted, const char* text) {
  status_msg_.operator_reply_seq = seq;
  status_msg_.operator_accepted = accepted;
  status_msg_.operator_reply.assign(text);
  if (!accepted) ++operator_rejected_;
  publish_status();
}

Reason SupervisorNode::on_operator(const vitreo::operator_command_t& r) {
  // Every refusal is answered, and named in the health (the reply is kept until the next one).
  auto refuse = [&](const char* why, Reason reason = Reason::kInvalid) {
    reply(r.seq, false, why);
    io_.reject_because(status_msg_.operator_reply.c_str());
    return reason;
  };
  if (!signer_.verify(r)) {
    // Counted, not answered: a reply would publish the forger's seq, which vitreo-ctl numbers
    // its next request after (seq INT64_MAX would lock the operator out).
    ++operator_rejected_;
    io_.reject_because("rejected: bad authentication tag (not answered)");
    return Reason::kAuth;
  }
  // Every authentic request uses up its number, refused or not: the sequence gate admits only
  // what is accepted, so a refused START, captured, could be replayed within operator_max_age_s
  // once it would be accepted. Not answered, as a forgery is not: its reply would name an old
  // number.
  int64_t skipped_numbers = 0;
  if (!authentic_operator_seqs_.admit(r.seq, &skipped_numbers)) {
    ++operator_rejected_;
    io_.reject_because("rejected: a request numbered at or below an earlier one (a replay)");
    return Reason::kOutOfOrder;
  }
  if (r.session_id != session_id_) return refuse("rejected: wrong session id");
  // The age only of a time within [first status, now]: no subtraction can overflow.
  if (first_status_us_ < 0 || r.status_utime < first_status_us_ || r.status_utime > now_us_ ||
      static_cast<double>(now_us_ - r.status_utime) * 1e-6 >
          config_.supervisor.operator_max_age_s) {
    return refuse("rejected: stale request (it must answer a recent status)", Reason::kStale);
  }
  SupervisorReason fresh_reason = SupervisorReason::kNone;
  const char* fresh_text = "";
  switch (r.command) {
    case vitreo::operator_command_t::START: {
      if (state_ != SupervisorState::kIdle && state_ != SupervisorState::kDone) {
        return refuse("refused: start needs IDLE or DONE");
      }
      if (!inputs_fresh(&fresh_reason, &fresh_text)) {
        std::snprintf(text_.data(), text_.size(), "refused: %s", fresh_text);
        std::string why(text_.data());
        return refuse(why.c_str());
      }
      if (state_msg_.mode == vitreo::robot_state_t::MODE_ESTOP)
        return refuse("refused: the robot is in ESTOP");
      if (movement_) return refuse("refused: the mapper suspects patient movement");
      const safety::PoseReport pose = check_.check_pose(measured(state_msg_));
      if (!pose.ok()) {
        std::snprintf(text_.data(), text_.size(), "refused: the tip's pose fails the check (%s)",
                      safety::fault_name(pose.fault));
        std::string why(text_.data());
        return refuse(why.c_str());
      }
      setpoint_ = at_rest(measured(state_msg_));
      motion_ = Motion::kHold;
      last_operator_seq_ = r.seq;
      enter(SupervisorState::kRunning, SupervisorReason::kOperatorStart,
            "started by the operator; waiting for a trajectory");
      break;
    }
    case vitreo::operator_command_t::PAUSE:
      if (state_ != SupervisorState::kRunning && state_ != SupervisorState::kHold) {
        return refuse("refused: pause needs RUNNING or HOLD");
      }
      if (motion_ == Motion::kTrack || motion_ == Motion::kStop)
        begin_stop(setpoint_, setpoint_utime_);
      have_pending_ = false;
      last_operator_seq_ = r.seq;
      enter(SupervisorState::kPaused, SupervisorReason::kOperatorPause, "paused by the operator");
      break;
    case vitreo::operator_command_t::RESUME:
      if (state_ != SupervisorState::kPaused) return refuse("refused: resume needs PAUSED");
      if (motion_ != Motion::kHold) return refuse("refused: still stopping");
      if (!inputs_fresh(&fresh_reason, &fresh_text)) {
        std::snprintf(text_.data(), text_.size(), "refused: %s", fresh_text);
        std::string why(text_.data());
        return refuse(why.c_str());
      }
      last_operator_seq_ = r.seq;
      enter(SupervisorState::kRunning, SupervisorReason::kOperatorResume,
            "resumed by the operator; waiting for a trajectory");
      break;
    case vitreo::operator_command_t::ABORT:
      if (state_ == SupervisorState::kEstop || state_ == SupervisorState::kDone ||
          (state_ == SupervisorState::kRetract && reason_ == SupervisorReason::kOperatorAbort)) {
        return refuse("refused: abort needs IDLE, RUNNING, HOLD, PAUSED or RETRACT");
      }
      if (state_ == SupervisorState::kRetract) {
        // A withdrawal of the supervisor's own (a bound that overtook the tip, patient
        // movement) becomes the abort's: out to the retract depth, then DONE. At rest there
        // already, it ends at once.
        last_operator_seq_ = r.seq;
        take_over_withdrawal(SupervisorReason::kOperatorAbort,
                             "aborted by the operator: retracting");
        break;
      }
      if (state_ == SupervisorState::kIdle) setpoint_ = at_rest(setpoint_.position);
      last_operator_seq_ = r.seq;
      enter_retract(SupervisorReason::kOperatorAbort, "aborted by the operator: retracting");
      break;
    case vitreo::operator_command_t::RESET:
      if (state_ != SupervisorState::kEstop) return refuse("refused: reset needs ESTOP");
      reset_ticks_ = kResetTicks;
      motion_ = Motion::kHold;
      last_operator_seq_ = r.seq;
      enter(SupervisorState::kIdle, SupervisorReason::kOperatorReset,
            "emergency stop released by the operator");
      break;
    case vitreo::operator_command_t::STATUS:
      last_operator_seq_ = r.seq;
      break;
    default:
      return refuse("refused: unknown command");
  }
  reply(r.seq, true, "accepted");
  return Reason::kNone;
}

Reason SupervisorNode::on_command_seen(const vitreo::robot_command_t& command) {
  const SentCommand& sent = sent_[static_cast<size_t>(command.seq) % sent_.size()];
  if (sent.seq == command.seq &&
      std::equal(sent.tag.begin(), sent.tag.end(), std::begin(command.tag))) {
    return Reason::kNone;  // our own
  }
  ++foreign_commands_;
  if (!signer_.verify(command)) {
    if (state_ != SupervisorState::kEstop) {
      enter_estop(SupervisorReason::kForgedCommand,
                  "a ROBOT_COMMAND with a bad tag was seen on the bus");
    }
    io_.reject_because("bad authentication tag: a forged command");
    return Reason::kAuth;
  }
  io_.reject_because("a valid tag this supervisor did not just send: a replay");
  return Reason::kOutOfOrder;
}

// ---------------------------------------------------------------------------------------------
// Outputs.

void SupervisorNode::publish_command(const vitreo::robot_state_t& state, int8_t mode,
                                     const JointSample& s) {
  command_msg_.utime = state.utime;
  command_msg_.seq = command_seq_++;
  command_msg_.state_seq = state.seq;
  command_msg_.mode = mode;
  for (int j = 0; j < kNumJoints; ++j) {
    command_msg_.joint_position[j] = s.position[static_cast<size_t>(j)];
    command_msg_.joint_velocity[j] = s.velocity[static_cast<size_t>(j)];
  }
  signer_.sign(&command_msg_);
  SentCommand& slot = sent_[static_cast<size_t>(command_msg_.seq) % sent_.size()];
  slot.seq = command_msg_.seq;
  std::copy(std::begin(command_msg_.tag), std::end(command_msg_.tag), slot.tag.begin());
  io_.publish(command_channel_, command_msg_);
  if (mode == vitreo::robot_command_t::MODE_TRACK) ++setpoints_sent_;
}

void SupervisorNode::publish_status() {
  if (first_status_us_ < 0) first_status_us_ = now_us_;
  status_msg_.utime = now_us_;
  status_msg_.seq = status_seq_++;
  io_.health().fill(&status_msg_.health);
  status_msg_.state = static_cast<int8_t>(state_);
  status_msg_.reason_code = static_cast<int32_t>(reason_);
  status_msg_.reason_text.assign(reason_text_);
  status_msg_.trajectories_accepted = trajectories_accepted_;
  status_msg_.trajectories_rejected = trajectories_rejected_;
  status_msg_.setpoints_sent = setpoints_sent_;
  status_msg_.setpoints_blocked = setpoints_blocked_;
  status_msg_.min_model_clearance_mm = min_clearance_mm_;
  status_msg_.model_seq = model_seq_;
  status_msg_.last_operator_seq = last_operator_seq_;
  status_msg_.session_id = session_id_;
  status_msg_.operator_rejected = operator_rejected_;
  status_msg_.foreign_commands = foreign_commands_;
  status_msg_.tip_clearance_mm =
      std::isfinite(last_clearance_mm_) ? last_clearance_mm_ : kNoClearance;
  status_msg_.bound_mesh_chord_mm = check_.surface() ? check_.surface()->max_chord_error_mm() : 0.0;
  io_.publish(status_channel_, status_msg_);
}

}  // namespace vitreo
