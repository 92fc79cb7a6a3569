#include "vitreo/planner/planner_node.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/parallel.hpp"
#include "vitreo/core/reading_checks.hpp"
#include "vitreo/planner/cleanup_tour.hpp"
#include "vitreo/planner/stop_room.hpp"

namespace vitreo {
namespace {

// SUPERVISOR_STATUS reason codes this node reacts to (supervisor_status_t.reason_code).
constexpr int32_t kReasonWaitingForTrajectory = 7;
constexpr int32_t kReasonTrajectoryRunning = 8;
bool watchdog_reason(int32_t code) { return code == 10 || code == 11 || code == 12 || code == 14; }

constexpr size_t kHistory = 16;              // published trajectories kept for splicing
constexpr double kConfirmTimeoutS = 0.5;     // give up waiting for a confirmation after this
constexpr double kRetryAfterFailureS = 1.0;  // wait this long after a trajectory failed its check
constexpr int kFailuresBeforeSkip = 3;       // failed trajectories from rest before a skip ...
constexpr double kSkipMm = 5.0;              // ... of this much of the plan (doubling in a row)
constexpr int kTourReplansOnStall = 2;       // a stalled tour is planned afresh this often
// Trajectories that go out but take the robot less than kStallProgressMm farther along the plan
// in kStallS of the supervisor taking trajectories are a stall (at the floor speed the robot
// covers 1.5 mm in that time).
constexpr double kStallS = 30.0;
constexpr double kStallProgressMm = 0.5;
// Robot time the LCM thread can fall behind its states by without losing one. Over UDP at x2 a
// queue of 10 states lost 3,748 of a run's 431,123, where the logger lost none.
constexpr double kStateQueueS = 1.0;
// Progress is located from the measured tip every this many states while a trajectory of an
// older plan streams, where the tip lies this close to the plan.
constexpr int kLocateEveryStates = 10;
constexpr double kOnPlanMm = 0.1;
// Where a point lies on the plan: the point of the plan nearest it, where this many mm along
// the plan from the expected place weigh as much as 1 mm off the plan. A layer's neighbouring
// rings are 1-2 mm apart and 50-200 mm long; the nearest point alone (a tie-break for the
// expected place) moved the progress 10-52 mm along a layer after a re-plan had pushed its
// ring in by about a ring's spacing, and the stretch between was never run.
constexpr double kArcMmPerOffMm = 20.0;
// A skip goes on from the robot's own point of the plan if it rests this close to the plan.
constexpr double kSkipFromRobotMm = 0.5;
// The robot rests once it has not moved for this long. After a pause in the supervisor's states
// it holds where the robot was when they came again, and the robot, moving then, brakes past
// that point and back: at the turn it is still for a few ms, off the held setpoint by up to
// 0.04 rad (over UDP with censored scans).
constexpr double kRestS = 0.05;
// Coverage checkpoints classified per state: a pass over the grid (~19,000 points) every ~6 s
// of robot time keeps COVERAGE's split current; classifying was a quarter of the node's CPU at
// 12 per state. The cleanup tour classifies the whole grid afresh first, every tip target
// confirmed by the tour's own test.
constexpr int kClassifyPerState = 3;
// Next to the bound, where even the slowest stop considered runs into the margin, the path is
// capped to this speed.
constexpr double kFloorSpeedMmS = 0.05;
// Repairs of a trajectory before it is given up, each kind with its own budget so that one kind
// cannot use up another's (slow-downs that changed nothing once took all 12 attempts, and a
// failure that a cut short of it would have passed was never cut): slow-downs around a joint
// limit, pushes off the margin (this far either side of the failure), and cuts short of a
// geometric failure.
constexpr int kSlowDowns = 8;
// A trajectory is cut at its horizon only where the whole path would take this much longer.
constexpr double kHorizonSlackS = 2.0;
// Room beyond what a trajectory can reach in which the plan must be the newest model's [s].
constexpr double kReachSlackS = 2.0;
constexpr int kMarginRepairs = 4;
constexpr int kCuts = 4;
constexpr double kRepairHalfWidthMm = 1.5;
constexpr const char* kSpliceCubicMessage = "a cubic at the splice exceeds a joint limit";

int64_t to_us(double s) { return static_cast<int64_t>(std::llround(s * 1e6)); }

Eigen::Vector3d tip_of(const JointVector& q) { return q[kInsertion] * direction(q[kPhi], q[kPsi]); }

// Tip velocity of a joint velocity: d/dt (z d(phi, psi)).
Eigen::Vector3d tip_velocity(const JointVector& q, const JointVector& qd) {
  const double sp = std::sin(q[kPhi]), cp = std::cos(q[kPhi]);
  const double ss = std::sin(q[kPsi]), cs = std::cos(q[kPsi]);
  const Eigen::Vector3d d(sp, ss * cp, cs * cp);
  const Eigen::Vector3d d_phi(cp, -ss * sp, -cs * sp);
  const Eigen::Vector3d d_psi(0.0, cs * cp, -ss * cp);
  return qd[kInsertion] * d + q[kInsertion] * (qd[kPhi] * d_phi + qd[kPsi] * d_psi);
}

}  // namespace

PlannerNode::PlannerNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot,
                         Planning planning)
    : io_(lcm),
      config_(config),
      robot_(robot),
      planner_(config, robot),
      check_(config.procedure, config.supervisor.check, robot),
      limits_(planner::TimingLimits::from(robot, config.procedure.tip_speed_mm_s,
                                          config.procedure.tip_acceleration_mm_s2)),
      planning_(planning) {
  grid_ =
      std::make_unique<planner::CoverageGrid>(planner::CoverageGrid::for_procedure(config, robot));
  // Every state sweeps the coverage grid, so none may be lost while this thread is busy (it
  // times, checks and publishes the trajectories): room for kStateQueueS of them.
  io_.subscribe<vitreo::robot_state_t>(
      channels::kRobotState, [this](const vitreo::robot_state_t& s) { return on_state(s); },
      SubscribeOptions{static_cast<int>(kStateQueueS * config.robot_sim.control_rate_hz) + 1, true,
                       kResyncAfter});
  io_.subscribe<vitreo::retina_model_t>(
      channels::kRetinaModel, [this](const vitreo::retina_model_t& m) { return on_model(m); },
      SubscribeOptions{4, true, kResyncAfter});
  io_.subscribe<vitreo::supervisor_status_t>(
      channels::kSupervisorStatus,
      [this](const vitreo::supervisor_status_t& s) { return on_supervisor(s); },
      SubscribeOptions{10, true, kResyncAfter});
  status_msg_.model_seq = -1;
  status_msg_.trajectory_seq = -1;
  check_.set_surface_threads(config.planner.threads);
  // Lines keep what the supervisor's check needs on its own mesh, not only on the spline. On a
  // planning thread, with a check of their own: check_ takes each new model as it comes.
  if (planning_ == Planning::kBackground) {
    line_check_ =
        std::make_unique<safety::SafetyCheck>(config.procedure, config.supervisor.check, robot);
  }
  const safety::SafetyCheck* line_check = line_check_ ? line_check_.get() : &check_;
  planner_.set_line_check([this, line_check](const Eigen::Vector3d& tip) {
    return line_check->tip_clearance_mm(planner::joints_of(tip, 0.0), 2.0) -
           config_.procedure.safety_margin_mm - 0.5 * config_.supervisor.check.path_step_mm -
           config_.planner.boundary_slack_mm;
  });
}

PlannerNode::~PlannerNode() { plan_thread_.join(); }

// ---------------------------------------------------------------------------------------------
// Inputs.

Reason PlannerNode::on_model(const vitreo::retina_model_t& msg) {
  const double cpu0 = critical_path_cpu_ms();
  if (const char* problem = model_order_.problem(msg.utime, have_state_ ? now_us_ : -1)) {
    io_.reject_because(problem);
    return Reason::kStale;
  }
  // An unchanged surface (the mapper republishes when no scan was used) changes nothing.
  if (have_model_ && msg.degree == last_model_.degree && msg.num_phi == last_model_.num_phi &&
      msg.num_psi == last_model_.num_psi && msg.phi_min_rad == last_model_.phi_min_rad &&
      msg.psi_min_rad == last_model_.psi_min_rad &&
      msg.knot_spacing_phi_rad == last_model_.knot_spacing_phi_rad &&
      msg.knot_spacing_psi_rad == last_model_.knot_spacing_psi_rad &&
      msg.representation_variance_mm2 == last_model_.representation_variance_mm2 &&
      msg.control_points_mm == last_model_.control_points_mm &&
      msg.covariance_band_mm2 == last_model_.covariance_band_mm2) {
    model_seq_ = msg.seq;
    model_order_.take(msg.utime);
    return Reason::kNone;
  }
  std::optional<RetinaModel> model = RetinaModel::from_message(msg, &model_error_);
  if (!model) {
    io_.reject_because(model_error_.c_str());
    return Reason::kInvalid;
  }
  // Only a model that passed is what an unchanged one is compared with (a rejected one sent
  // again is rejected again, not taken as unchanged).
  last_model_ = msg;
  model_order_.take(msg.utime);
  model_ = std::make_shared<const RetinaModel>(std::move(*model));
  model_seq_ = msg.seq;
  have_model_ = true;
  // The check's mesh (~8 ms of CPU) is built when something is checked, not for every model
  // (20 Hz): under load the LCM thread otherwise fell behind its states.
  check_model_current_ = false;
  // Layers are (re-)planned on the newest model, but only when the plan can go out and at most
  // once per replan_interval_s: an idle or holding robot costs no planning, and models that
  // arrive in between are folded into the next re-plan.
  if (phase_ != Phase::kWaiting && phase_ != Phase::kLayers) return Reason::kNone;
  plan_pending_ = true;
  if (!planning_allowed()) return Reason::kNone;
  plan_on_newest_model(cpu0);
  // The re-planned continuation goes out at once unless the previous one awaits its answer
  // (then at the first state after it).
  in_model_handler_ = true;
  maybe_publish();
  in_model_handler_ = false;
  // (The coverage grid keeps classifying in turn, each checkpoint on the newest model.)
  return Reason::kNone;
}

Reason PlannerNode::on_supervisor(const vitreo::supervisor_status_t& s) {
  if (const char* problem = supervisor_status_order_.problem(s.utime, have_state_ ? now_us_ : -1)) {
    io_.reject_because(problem);
    return Reason::kStale;
  }
  supervisor_status_order_.take(s.utime);
  supervisor_ = s;
  have_supervisor_ = true;
  if (awaiting_seq_ >= 0 && s.accepted_trajectory_seq >= awaiting_seq_) {
    awaiting_seq_ = -1;
    // A rejection or a failed check is news only until a newer trajectory is accepted; and the
    // acceptance that answered it names the newest one (progress lines showed one accepted
    // minutes before).
    const std::string accepted = " accepted";
    const bool acceptance =
        message_.rfind("trajectory ", 0) == 0 && message_.size() > accepted.size() &&
        message_.compare(message_.size() - accepted.size(), accepted.size(), accepted) == 0;
    if (acceptance || message_.rfind("supervisor: ", 0) == 0 ||
        message_.rfind("trajectory failed", 0) == 0) {
      message_ = "trajectory " + std::to_string(s.accepted_trajectory_seq) + " accepted";
    }
  }
  // News against the status before, not against the most ever seen: one status claiming
  // INT64_MAX rejections (from anyone: the channel is not authenticated) hid every later one,
  // and so would a restarted supervisor's count from 0.
  const bool rejection_news = s.trajectories_rejected > last_status_rejections_;
  last_status_rejections_ = s.trajectories_rejected;
  if (rejection_news) {
    awaiting_seq_ = -1;
    // Continue from whatever the supervisor streams; from rest if that is nothing of ours.
    const Published* active = streaming();
    if (!active) restart_from_rest_ = true;
    message_ = "supervisor: " + s.last_rejection;
  }
  if (s.state != vitreo::supervisor_status_t::STATE_RUNNING) restart_from_rest_ = true;
  if (s.state == vitreo::supervisor_status_t::STATE_DONE && phase_ == Phase::kRetreat) {
    phase_ = Phase::kComplete;
  }
  // The final segment of a phase has been streamed to its end: the next phase.
  if (s.state == vitreo::supervisor_status_t::STATE_RUNNING &&
      s.reason_code == kReasonWaitingForTrajectory && phase_final_seq_ >= 0 &&
      s.accepted_trajectory_seq == phase_final_seq_) {
    end_phase();
  }
  return Reason::kNone;
}

Reason PlannerNode::on_state(const vitreo::robot_state_t& state) {
  if (const char* problem = robot_state_problem(state, robot_)) {
    io_.reject_because(problem);
    return Reason::kInvalid;
  }
  state_ = state;
  have_state_ = true;
  now_us_ = state.utime;
  if (robot_moving()) {
    resting_since_us_ = -1;
  } else if (resting_since_us_ < 0) {
    resting_since_us_ = state.utime;
  }
  grid_->sweep(measured_tip());
  track_progress();
  run_stall_clock();
  maybe_publish();
  // Timed once per plan version (about 2 ms for a whole plan), after the trajectory is out.
  if (profile_version_ != plan_version_) {
    profile_ = planner::PlanProfile(plan_, state_.joint_position[kRoll], limits_);
    profile_version_ = plan_version_;
  }
  // From the cleanup tour on, the split stays the one the tour was planned on: its stops passed
  // the shared check, which this cheaper classification does not ask.
  if (has_plan_ && !plan_thread_.running() && phase_ == Phase::kLayers) {
    grid_->classify(planner_, kClassifyPerState);
  }
  // Due, or scheduled further ahead than one period: robot time went back (a state stamped
  // far ahead, from someone else, had moved the schedule past every later state).
  const auto due = [this](int64_t* next_us, double rate_hz) {
    const int64_t period_us = to_us(1.0 / rate_hz);
    if (*next_us >= 0 && now_us_ < *next_us && *next_us <= now_us_ + period_us) return false;
    *next_us = now_us_ + period_us;
    return true;
  };
  if (due(&next_status_us_, config_.planner.status_rate_hz)) publish_status();
  if (due(&next_coverage_us_, config_.planner.coverage_rate_hz) && has_plan_) publish_coverage();
  return Reason::kNone;
}

// ---------------------------------------------------------------------------------------------
// Trajectories.

Eigen::Vector3d PlannerNode::measured_tip() const {
  // From the joints, which the state's check bounds, not from its tip field: an absurd tip would
  // sweep checkpoints the robot never reached.
  return robot_.tip_position(joints_from(state_.joint_position));
}

bool PlannerNode::robot_moving() const {
  const double still = 0.1 * config_.supervisor.splice_velocity_tolerance;
  for (int j = 0; j < kNumJoints; ++j) {
    if (std::abs(state_.joint_velocity[j]) > still) return true;
  }
  return false;
}

bool PlannerNode::robot_resting() const {
  return resting_since_us_ >= 0 && now_us_ - resting_since_us_ >= to_us(kRestS);
}

bool PlannerNode::supervisor_accepting() const {
  if (!have_supervisor_) return false;
  if (supervisor_.state == vitreo::supervisor_status_t::STATE_RUNNING) return true;
  return supervisor_.state == vitreo::supervisor_status_t::STATE_HOLD &&
         !watchdog_reason(supervisor_.reason_code);
}

const PlannerNode::Published* PlannerNode::streaming() const {
  if (!have_supervisor_ || supervisor_.state != vitreo::supervisor_status_t::STATE_RUNNING ||
      supervisor_.reason_code != kReasonTrajectoryRunning) {
    return nullptr;
  }
  for (const Published& p : published_) {
    if (p.seq == supervisor_.accepted_trajectory_seq) return &p;
  }
  return nullptr;
}

void PlannerNode::track_progress() {
  // Where the robot is on the plan: the waypoint of the streaming trajectory it is at, if that
  // waypoint lies on the current plan.
  const Published* active = streaming();
  if (!active) return;
  double s = -1.0;
  if (active->plan_version == plan_version_) {
    const auto& w = active->waypoints;
    const auto it = std::upper_bound(w.begin(), w.end(), now_us_,
                                     [](int64_t t, const Waypoint& x) { return t < x.utime; });
    if (it == w.begin()) return;
    s = active->plan_s[static_cast<size_t>(it - w.begin()) - 1];
  } else if (plan_.size() >= 2 && ++locate_ticks_ % kLocateEveryStates == 0) {
    // A trajectory of an older plan streams (the one spliced onto the newest was not taken
    // yet, or was rejected): the measured tip, where it lies on the plan. Every re-plan
    // rejected in a row had left the progress 45 mm behind the robot, and a skip from there
    // skipped nothing.
    s = tip_on_plan_s(true, kOnPlanMm);
    if (s < 0.0) return;
  }
  // Never back along the same plan: a skip past a stall must outlast the trajectory that
  // streams up to it.
  if (s > plan_progress_s_) {
    stall_progress_mm_ += s - plan_progress_s_;
    plan_progress_s_ = s;
    join_past_skip_ = false;  // on the plan past the skip
  }
}

void PlannerNode::run_stall_clock() {
  // Running: the supervisor takes trajectories (not paused by the operator, nor held by its
  // watchdog for what it does not hear).
  const bool running = supervisor_accepting() && can_skip();
  if (running && stall_clock_last_us_ >= 0 && now_us_ > stall_clock_last_us_) {
    stall_clock_us_ += now_us_ - stall_clock_last_us_;
  }
  stall_clock_last_us_ = now_us_;
  if (stall_progress_mm_ >= kStallProgressMm) reset_stall_clock();
}

void PlannerNode::reset_stall_clock() {
  stall_progress_mm_ = 0.0;
  stall_clock_us_ = 0;
  stall_skips_in_a_row_ = 0;
}

int PlannerNode::current_layer() const {
  if (plan_.empty()) return plan_first_layer_;
  const size_t i = plan_.index_at(plan_progress_s_);
  return std::max(plan_first_layer_, static_cast<int>(plan_[i].layer));
}

void PlannerNode::rebuild_plan_path() {
  // The remaining layered path from the current layer on; progress re-located on it.
  const Eigen::Vector3d here = plan_.empty() ? Eigen::Vector3d::Zero() : plan_.at(plan_progress_s_);
  const int layer = current_layer();
  // As far past the start of the layer's lines as before: the stretch behind the robot is
  // mostly kept as it was (CoveragePlanner::replan_near), while a far part's re-found wall
  // loops change the layer's length.
  const double into_layer_mm = progress_past_lines_mm(layer).value_or(0.0);
  const bool had = !plan_.empty();
  previous_plan_ = std::move(plan_);
  previous_version_ = plan_version_;
  plan_ = planner_.path_from(layer);
  plan_first_layer_ = layer;
  ++plan_version_;
  plan_progress_s_ = 0.0;
  if (had && !plan_.empty()) {
    const double start_mm = std::max(0.0, plan_.layer_lines_start_mm(layer));
    const double end_mm = std::max(0.0, plan_.layer_span_mm(layer).second);  // -inf if none
    const double expected = std::clamp(start_mm + into_layer_mm, 0.0, end_mm);
    plan_progress_s_ = locate_on_plan(here, expected);
  }
}

std::optional<double> PlannerNode::progress_past_lines_mm(int layer) const {
  const double start_mm = plan_.layer_lines_start_mm(layer);
  if (start_mm < 0.0) return std::nullopt;
  return plan_progress_s_ - start_mm;
}

double PlannerNode::progress_in_layer(int layer) const {
  const auto [begin, end] = plan_.layer_span_mm(layer);
  return end > begin ? std::clamp((plan_progress_s_ - begin) / (end - begin), 0.0, 1.0) : 0.0;
}

void PlannerNode::refresh_plan_tail(double refresh_cpu_ms) {
  planner::TipPath fresh = planner_.path_from(plan_first_layer_);
  size_t same = 0;
  while (same < fresh.size() && same < plan_.size() && fresh[same].p == plan_[same].p &&
         fresh[same].layer == plan_[same].layer && fresh[same].kind == plan_[same].kind)
    ++same;
  const double same_mm = same > 0 ? plan_.arc_mm(same - 1) : -1.0;
  bool reached = plan_progress_s_ > same_mm;
  for (const Published& p : published_) {
    if (p.plan_version != plan_version_) continue;
    for (const double s : p.plan_s) reached = reached || s > same_mm;
  }
  if (reached) {
    // A trajectory out there runs into what changed (a short near layer): the next one goes
    // out on the whole re-plan, which its latency then counts.
    rebuild_plan_path();
    replan_due_ = true;
    model_cpu_ms_ += refresh_cpu_ms;
    return;
  }
  plan_ = std::move(fresh);
  profile_version_ = -1;  // timed again
}

double PlannerNode::locate_on_plan(const Eigen::Vector3d& p, double expected_s,
                                   bool not_behind) const {
  // Within a window about the expected arc length (kArcMmPerOffMm keeps it on the right ring
  // inside it).
  if (plan_.size() < 2) return 0.0;
  const double window = 0.1 * plan_.length_mm() + 5.0;
  const double lo = not_behind ? expected_s : expected_s - window, hi = expected_s + window;
  const double s = planner::locate_on_path(plan_, p, expected_s, lo, hi, kArcMmPerOffMm);
  return not_behind ? std::max(s, std::min(expected_s, plan_.length_mm())) : s;
}

double PlannerNode::tip_on_plan_s(bool not_behind, double within_mm) const {
  const Eigen::Vector3d tip = measured_tip();
  const double s = locate_on_plan(tip, plan_progress_s_, not_behind);
  return (plan_.at(s) - tip).norm() <= within_mm ? s : -1.0;
}

Eigen::Vector3d PlannerNode::clearance_gradient(const Eigen::Vector3d& tip, double roll) const {
  constexpr double kStepMm = 0.01;
  Eigen::Vector3d g;
  for (int axis = 0; axis < 3; ++axis) {
    const Eigen::Vector3d e = kStepMm * Eigen::Vector3d::Unit(axis);
    g[axis] = check_.tip_clearance_mm(planner::joints_of(tip + e, roll), 5.0) -
              check_.tip_clearance_mm(planner::joints_of(tip - e, roll), 5.0);
  }
  // Where the clearance is flat (it cannot be at the wall), back towards the entry point.
  return g.norm() > 1e-9 ? Eigen::Vector3d(g.normalized()) : Eigen::Vector3d(-tip.normalized());
}

double PlannerNode::check_extra_mm() const {
  return check_.surface()->max_chord_error_mm() + 0.5 * config_.supervisor.check.path_step_mm;
}

bool PlannerNode::planning_allowed() const {
  if (plan_thread_.running() || !have_model_ || !have_state_ || !supervisor_accepting())
    return false;
  return last_plan_us_ < 0 || now_us_ - last_plan_us_ >= to_us(config_.planner.replan_interval_s);
}

void PlannerNode::update_check() {
  if (check_model_current_ || !model_) return;
  check_.set_model(*model_);
  check_model_current_ = true;
}

void PlannerNode::plan_on_newest_model(double cpu_start_ms) {
  update_check();  // kInline: the lines are checked with it
  plan_pending_ = false;
  last_plan_us_ = now_us_;
  job_.kind = PlanJob::Kind::kLayers;
  job_.model = model_;
  job_.surface = check_.shared_surface();
  job_.first = !has_plan_;
  job_.layer = job_.first ? 0 : current_layer();
  job_.extra_mm = check_extra_mm();
  // The trajectory that goes out next reaches at most this far along the plan (at the speed
  // limit, to its horizon and the slack of its cut, from the splice point; and some room): where
  // the current layer goes on beyond it, the next layer is rebuilt after it is out.
  const double reach_mm =
      (config_.planner.splice_lead_s + config_.planner.horizon_s + kHorizonSlackS + kReachSlackS) *
      config_.procedure.tip_speed_mm_s;
  const double layer_end_mm = plan_.layer_span_mm(job_.layer).second;
  job_.current_only = !job_.first && layer_end_mm - plan_progress_s_ > reach_mm;
  // The reach along the layer's own path: from its first point after the transfer into it.
  job_.reach = {};
  const std::optional<double> from_mm = progress_past_lines_mm(job_.layer);
  if (!job_.first && from_mm) job_.reach = {*from_mm, *from_mm + reach_mm};
  start_job(cpu_start_ms);
}

void PlannerNode::start_job(double cpu_start_ms) {
  job_.error.clear();
  if (planning_ == Planning::kBackground && start_plan_thread(cpu_start_ms)) return;
  // Inline, or no thread to be had (planned here rather than waited for for ever). As on the
  // planning thread: a failed job is handled by finish_plan (a failed tour goes on to the
  // retreat), not thrown out of the handler with the phase half changed.
  run_plan_job_caught();
  finish_plan(critical_path_cpu_ms() - cpu_start_ms);
}

bool PlannerNode::start_plan_thread(double cpu_start_ms) {
  job_.handler_cpu_ms = critical_path_cpu_ms() - cpu_start_ms;
  return plan_thread_.start([this] {
    const double cpu0 = critical_path_cpu_ms();
    run_plan_job_caught();
    job_.cpu_ms = critical_path_cpu_ms() - cpu0;
  });
}

void PlannerNode::start_refresh() {
  // Also where a newer model has come meanwhile (its re-plan is not due yet): on the planning
  // thread one comes during nearly every re-plan, and the later layers would never be refreshed
  // nor designed afresh. The refresh is the re-plan's own model's.
  if (!planner_.refresh_pending() || plan_thread_.running()) return;
  job_.kind = PlanJob::Kind::kRefresh;
  start_job(critical_path_cpu_ms());
}

void PlannerNode::run_plan_job_caught() {
  try {
    run_plan_job();
  } catch (const std::exception& error) {
    job_.error = error.what();
  } catch (...) {
    job_.error = "an unknown exception";
  }
}

void PlannerNode::run_plan_job() {
  if (job_.kind == PlanJob::Kind::kRefresh) {
    planner_.refresh_later();  // on the model (and line check) of the re-plan it completes
    return;
  }
  if (line_check_) line_check_->set_surface(job_.surface);
  if (job_.kind == PlanJob::Kind::kTour) {
    if (before_tour_planned_) before_tour_planned_();
    const safety::SafetyCheck& check = line_check_ ? *line_check_ : check_;
    job_.tour = planner::plan_cleanup_tour(planner_, check, robot_, job_.start, job_.points,
                                           job_.targets, planner::TourOptions::from(config_));
  } else if (job_.first) {
    planner_.plan(*job_.model, job_.extra_mm);
  } else {
    planner_.replan_near(*job_.model, job_.layer, job_.extra_mm, job_.current_only, job_.reach);
  }
}

bool PlannerNode::collect_plan(bool wait) {
  if (!plan_thread_.running()) return true;
  if (!wait && !plan_thread_.done()) return false;
  plan_thread_.join();
  finish_plan(job_.handler_cpu_ms + job_.cpu_ms);
  return true;
}

void PlannerNode::finish_plan(double cpu_ms) {
  // The path is rebuilt here: part of the latency.
  const double finish_cpu0 = critical_path_cpu_ms();
  if (!job_.error.empty() && job_.kind == PlanJob::Kind::kTour) {
    // No tour: what the layers left is counted as missed by it, and the retreat follows.
    message_ = "planning the cleanup tour failed: " + job_.error;
    start_retreat();
    return;
  }
  if (!job_.error.empty()) {
    // The model it was planned on is counted rejected.
    io_.health().reject(Reason::kInvalid, channels::kRetinaModel,
                        ("planning failed: " + job_.error).c_str());
    message_ = "planning failed: " + job_.error;
    has_plan_ = planner_.has_plan();
    return;
  }
  if (job_.kind == PlanJob::Kind::kTour) {
    finish_cleanup(cpu_ms);
    return;
  }
  has_plan_ = planner_.has_plan();
  layer_count_ = planner_.layer_count();
  if (job_.kind == PlanJob::Kind::kRefresh) {
    if (phase_ == Phase::kLayers) refresh_plan_tail(cpu_ms);
  } else if (job_.first) {
    first_plan_ms_ = planner_.last_plan_ms();
    phase_ = Phase::kLayers;
    rebuild_plan_path();
    first_plan_length_mm_ = plan_.length_mm();
    phase_length_mm_ = plan_.length_mm();
    restart_from_rest_ = true;
    message_ = "planned " + std::to_string(planner_.layer_count()) + " layers";
  } else {
    rebuild_plan_path();
    // Where the near layers leave nothing, what the later ones hold decides (below).
    if (plan_.size() < 2 && planner_.refresh_pending()) {
      planner_.refresh_later();
      rebuild_plan_path();
    }
    replan_due_ = true;
  }
  if (job_.kind != PlanJob::Kind::kRefresh) {
    last_plan_ms_ = planner_.last_plan_ms();
    model_cpu_ms_ = cpu_ms + critical_path_cpu_ms() - finish_cpu0;
  }
  // The model may leave nothing of the layers (found by the re-plan, or by the refresh that
  // follows its trajectory's check): the bound moved in past what was left of them.
  // Nothing would ever be published from an empty plan, and the phase would never end (a whole
  // lockstep run with censored scans waited so from 430 s to its limit of 2400 s, withdrawn by
  // the supervisor on the last layer). What is left is the cleanup tour's.
  if (phase_ == Phase::kLayers && plan_.size() < 2) {
    const std::string why = "nothing of the layers is left on model " + std::to_string(model_seq_);
    end_phase();
    message_ = why + "; " + message_;
  }
}

void PlannerNode::maybe_publish() {
  // While a plan runs, the trajectory streaming goes on (it reaches horizon_s ahead); the
  // planner is the planning thread's.
  if (!collect_plan(false)) return;
  // A finished plan goes out before the next one starts (which would hold it up).
  if (plan_pending_ && (phase_ == Phase::kWaiting || phase_ == Phase::kLayers) &&
      planning_allowed() && !(planning_ == Planning::kBackground && replan_due_)) {
    plan_on_newest_model(critical_path_cpu_ms());
    if (plan_thread_.running()) return;
  }
  if (phase_ != Phase::kLayers && phase_ != Phase::kCleanup && phase_ != Phase::kRetreat) return;
  if (!have_state_ || !have_model_ || !supervisor_accepting() || plan_.size() < 2) return;
  if (last_publish_us_ >= 0 &&
      now_us_ - last_publish_us_ < to_us(config_.planner.republish_interval_s)) {
    return;
  }
  if (awaiting_seq_ >= 0 && now_us_ - last_publish_us_ < to_us(kConfirmTimeoutS)) return;
  const Published* active = streaming();
  // From rest only once the robot rests: one planned from a robot still in its controlled stop
  // is rejected ("a controlled stop is in progress") or misses where the stop ends, and one
  // planned at the turn of a robot braking past its held setpoint misses that setpoint. A
  // trajectory that ends before the splice point is no splice either: the next one is from rest
  // (publish_from), so it waits for the robot to come to rest at its end (over UDP one was
  // planned from the robot still braking into that end, 0.011 rad from its setpoint).
  const bool from_rest =
      restart_from_rest_ || !active || !runs_past_splice(*active, config_.planner.splice_lead_s);
  if (from_rest && !robot_resting()) return;
  if (active && active->final_segment && active->seq == phase_final_seq_ && !replan_due_) return;
  bool due = replan_due_ || restart_from_rest_;
  if (!due && active) {
    due = static_cast<double>(active->waypoints.back().utime - now_us_) * 1e-6 <
          config_.planner.refresh_s;
  }
  if (!due && !active && supervisor_.state == vitreo::supervisor_status_t::STATE_RUNNING) {
    due = true;  // waiting for a trajectory
  }
  if (!due) return;
  // After a trajectory that failed its check, wait a little (or for a new model) before trying
  // again: the same plan would fail the same way.
  if (failed_publish_us_ >= 0 && !replan_due_ &&
      now_us_ - failed_publish_us_ < to_us(kRetryAfterFailureS)) {
    return;
  }
  if (phase_final_seq_ >= 0 && active && active->seq == phase_final_seq_ && !replan_due_) return;
  const double cpu0 = critical_path_cpu_ms();
  const bool replanned = replan_due_;
  const std::string message_before = message_;
  bool published = publish_from(config_.planner.splice_lead_s);
  // A splice whose cubics exceed a joint limit: splice later, where the old motion may join the
  // new one more gently (the old trajectory must still run past it).
  for (const double later_s : {0.2, 0.5}) {
    if (published || !failed_at_splice_) break;
    const Published* streamed = streaming();
    const double lead_s = config_.planner.splice_lead_s + later_s;
    if (!streamed || !runs_past_splice(*streamed, lead_s)) break;
    published = publish_from(lead_s);
    if (published) {
      message_ = message_before;
      ++later_splices_;
    }
  }
  if (published) {
    failed_publish_us_ = -1;
    failures_at_rest_ = 0;
    skips_in_a_row_ = 0;
    skip_a_stall();
    if (replanned) {
      replan_latencies_ms_.push_back(model_cpu_ms_ + critical_path_cpu_ms() - cpu0);
      if (!in_model_handler_) ++deferred_replans_;
    }
  } else {
    ++failed_trajectories_;
    if (failed_at_splice_) ++failed_at_splices_;
    failed_publish_us_ = now_us_;
    replan_due_ = false;
    // A robot at rest with nothing streaming gets no new readings, so the model and the plan
    // stay as they are and every retry fails the same way: after a few, go on from further
    // along the plan. What the layers skip is left to the cleanup tour; what the tour skips
    // is counted as missed by it (a whole run once waited 1300 s on a tour leg's failure).
    if (!active && ++failures_at_rest_ >= kFailuresBeforeSkip && can_skip()) {
      failures_at_rest_ = 0;
      restart_from_rest_ = true;
      skip_ahead(&skips_in_a_row_, message_ + "; ");
    }
  }
  if (replanned && phase_ == Phase::kLayers) start_refresh();
}

bool PlannerNode::runs_past_splice(const Published& trajectory, double lead_s) const {
  return trajectory.waypoints.back().utime >
         now_us_ + to_us(lead_s) + to_us(config_.planner.waypoint_period_s);
}

bool PlannerNode::publish_from(double lead_s) {
  failed_at_splice_ = false;
  update_check();
  const double period = config_.planner.waypoint_period_s;
  const Published* active = restart_from_rest_ ? nullptr : streaming();
  std::vector<Waypoint> prefix;
  std::vector<double> prefix_s;
  JointVector q0{}, qd0{};
  int64_t t0 = now_us_;
  double s0 = -1.0;
  double s_previous = -1.0;  // the splice point on the plan before the newest re-plan
  bool from_rest = false;    // or spliced onto the trajectory the robot streams
  if (active && runs_past_splice(*active, lead_s)) {
    size_t k0 = 0;
    while (k0 + 1 < active->waypoints.size() &&
           active->waypoints[k0].utime < now_us_ + to_us(lead_s))
      ++k0;
    size_t k_start = 0;
    while (k_start + 1 < k0 && active->waypoints[k_start + 1].utime <= now_us_) ++k_start;
    for (size_t k = k_start; k < k0; ++k) {
      prefix.push_back(active->waypoints[k]);
      prefix_s.push_back(active->plan_version == plan_version_ ? active->plan_s[k] : -1.0);
    }
    q0 = active->waypoints[k0].position;
    qd0 = active->waypoints[k0].velocity;
    t0 = active->waypoints[k0].utime;
    if (active->plan_version == plan_version_) s0 = active->plan_s[k0];
    if (active->plan_version == previous_version_) s_previous = active->plan_s[k0];
  } else {
    from_rest = true;
    // From rest: hold still first. The trajectory reaches the supervisor some time after now
    // (transport, and this node's own processing in real time); it must still be at rest there
    // to continue the held setpoint. So the hold lasts as long as the supervisor would take the
    // trajectory at all: over UDP with censored scans, trajectories from rest reached it
    // 0.33-0.46 s after their first point, past a hold of splice_lead_s, and were rejected.
    for (int j = 0; j < kNumJoints; ++j) q0[static_cast<size_t>(j)] = state_.joint_position[j];
    Waypoint hold;
    hold.utime = now_us_;
    hold.position = q0;
    prefix.push_back(hold);
    prefix_s.push_back(-1.0);
    t0 = now_us_ + to_us(std::max(lead_s, config_.supervisor.trajectory_max_age_s + period));
  }
  const Eigen::Vector3d p0 = tip_of(q0);
  const Eigen::Vector3d v0 = tip_velocity(q0, qd0);
  const double speed0 = v0.norm();
  // After a skip, onto the plan past what was skipped: the robot rests on the plan where it
  // stopped, its nearest point, and that stretch is what failed (skips of 5 and 10 mm once left
  // the join where it was).
  if (s0 < 0.0) s0 = locate_on_plan(p0, plan_progress_s_, join_past_skip_);
  // The geometric continuation: straight on along the plan, or a bridge onto it.
  std::vector<Eigen::Vector3d> points;
  std::vector<double> point_s;  // plan arc length of each point, -1 on the bridge
  // Every trajectory ends at rest (the supervisor needs a safe stop after it; the next one
  // takes over long before): about horizon_s of the plan at the speed limit.
  const double reach_mm = config_.procedure.tip_speed_mm_s * config_.planner.horizon_s;
  const Eigen::Vector3d on_plan = plan_.at(s0);
  size_t seg = 0;
  plan_.at(std::min(s0 + 1e-3, plan_.length_mm()), &seg);
  const Eigen::Vector3d tangent =
      (plan_[std::min(seg + 1, plan_.size() - 1)].p - plan_[seg].p).normalized();
  double start_s = s0;
  points.push_back(p0);
  point_s.push_back(-1.0);
  const bool aligned =
      (on_plan - p0).norm() < 1e-5 && (speed0 < 1e-6 || tangent.dot(v0 / speed0) > 0.9999);
  if (aligned) {
    point_s.back() = s0;
  } else if (s_previous >= 0.0 && previous_plan_.size() >= 2 && speed0 > 1e-6) {
    // On the plan before the re-plan: blend from it into the new one over a short stretch
    // (both are clear there, and a blend of the two stays between them), continuous in
    // position and direction.
    const double step = config_.planner.path_step_mm;
    const double blend = std::max(2.0, 0.5 * speed0);
    for (double d = step; d < blend; d += step) {
      const double u = d / blend, w = u * u * (3.0 - 2.0 * u);
      const Eigen::Vector3d a = previous_plan_.at(s_previous + d), b = plan_.at(s0 + d);
      const Eigen::Vector3d x = (1.0 - w) * a + w * b;
      points.push_back(((1.0 - w) * a.norm() + w * b.norm()) * x.normalized());
      point_s.push_back(-1.0);
    }
    start_s = std::min(plan_.length_mm(), s0 + blend);
    points.push_back(plan_.at(start_s));
    point_s.push_back(start_s);
  } else if (speed0 < 1e-6) {
    // From rest (the start at the trocar's end, or after a stop): along the axis to the plan's
    // depth, then along its shell to the nearest point of the plan; or, where that is not
    // clear (after a withdrawal from a bound that moved in, the axis leads back to where the
    // tip withdrew from), along the robot's own shell first, then along the plan point's ray;
    // where neither is clear, the one that keeps farther from the wall.
    const std::vector<Eigen::Vector3d> bridge =
        planner_.bridge_from_rest(p0, on_plan, config_.planner.path_step_mm);
    for (const Eigen::Vector3d& x : bridge) {
      points.push_back(x);
      point_s.push_back(-1.0);
    }
    point_s.back() = s0;
  } else {
    // Bridge: leave along the current velocity, join the plan a little ahead.
    const double ahead = std::max(1.0, 0.6 * speed0);
    start_s = std::min(plan_.length_mm(), s0 + ahead);
    size_t jseg = 0;
    const Eigen::Vector3d target = plan_.at(start_s, &jseg);
    const Eigen::Vector3d jt =
        (plan_[std::min(jseg + 1, plan_.size() - 1)].p - plan_[jseg].p).normalized();
    const Eigen::Vector3d leave =
        speed0 > 1e-6 ? Eigen::Vector3d(v0 / speed0) : Eigen::Vector3d((target - p0).normalized());
    for (Eigen::Vector3d x :
         planner::hermite_connector(p0, leave, target, jt, 1.0, config_.planner.path_step_mm)) {
      // Never shallower than the trocar's end (the bridge from the start pose runs near it).
      const double floor = config_.procedure.trocar_end_depth_mm + 0.05;
      if (x.norm() < floor) x *= floor / x.norm();
      points.push_back(x);
      point_s.push_back(-1.0);
    }
    points.push_back(target);
    point_s.push_back(start_s);
  }
  for (size_t i = plan_.index_at(start_s); i < plan_.size(); ++i) {
    if (plan_.arc_mm(i) <= start_s + 1e-9) continue;
    if (plan_.arc_mm(i) > start_s + reach_mm) break;
    points.push_back(plan_[i].p);
    point_s.push_back(plan_.arc_mm(i));
  }
  const bool reaches_end = point_s.back() >= plan_.length_mm() - 1e-9;
  const double roll = q0[kRoll];
  // Arc length along `points` of the bridge's end: after it the points follow the plan.
  double bridge_len = 0.0;
  size_t first_plan_point = 0;
  while (first_plan_point + 1 < points.size() && point_s[first_plan_point] < 0.0) {
    bridge_len += (points[first_plan_point + 1] - points[first_plan_point]).norm();
    ++first_plan_point;
  }
  const double base_s = point_s[first_plan_point];
  std::vector<double> arc(points.size(), 0.0);
  for (size_t j = 1; j < points.size(); ++j)
    arc[j] = arc[j - 1] + (points[j] - points[j - 1]).norm();

  // Time-parameterise, sample, check; where the sampled cubics exceed a joint limit, slow down
  // around that place and try again; where the geometry fails, stop short of it.
  // The supervisor checks the controlled stop that would follow every setpoint, along the
  // straight joint line it runs on (SafetyCheck::check_stop): near the wall the speed must be
  // low enough that this stop keeps the margin (planner::stop_room_speed_caps).
  planner::StopRoomOptions stop_room;
  stop_room.tip_speed_mm_s = config_.procedure.tip_speed_mm_s;
  stop_room.stop_deceleration_fraction = config_.supervisor.stop_deceleration_fraction;
  stop_room.floor_speed_mm_s = kFloorSpeedMmS;
  stop_room.threads = config_.planner.threads;
  // Only as far as the horizon can reach: a path that even uncapped (and caps only slow it) runs
  // past horizon_s + kHorizonSlackS is cut before that point, so the caps beyond never count.
  const planner::TimedPath uncapped =
      planner::time_parameterize(points, speed0, 0.0, roll, limits_);
  size_t capped = points.size();
  for (size_t k = 0; k < uncapped.t_s.size(); ++k) {
    if (uncapped.t_s[k] > config_.planner.horizon_s + kHorizonSlackS) {
      capped =
          std::min(points.size(),
                   static_cast<size_t>(std::upper_bound(arc.begin(), arc.end(), uncapped.s_mm[k]) -
                                       arc.begin()) +
                       1);
      break;
    }
  }
  std::vector<double> cap = planner::stop_room_speed_caps(
      check_,
      std::vector<Eigen::Vector3d>(points.begin(), points.begin() + static_cast<long>(capped)),
      std::vector<double>(arc.begin(), arc.begin() + static_cast<long>(capped)), roll, stop_room);
  cap.resize(points.size(), std::numeric_limits<double>::infinity());
  std::vector<double> scale(points.size(), 1.0);
  std::vector<Waypoint> waypoints;
  std::vector<double> plan_s;
  bool final_segment = false;
  bool published_ok = false;
  size_t usable = points.size();  // points[0, usable) are used
  const std::string message_before = message_;
  int slow_downs = 0, margin_repairs = 0, cuts = 0;
  // Every pass either publishes, gives up, or spends one repair of one kind's budget.
  while (!published_ok) {
    const std::vector<Eigen::Vector3d> used(points.begin(),
                                            points.begin() + static_cast<long>(usable));
    const bool to_end = reaches_end && usable == points.size();
    // About horizon_s of it (and still ending at rest).
    bool cut_short = false;
    const planner::TimedPath timed =
        planner::time_parameterize_within(used, speed0, roll, limits_, &scale, &cap,
                                          config_.planner.horizon_s, kHorizonSlackS, &cut_short);
    std::vector<double> local_s;
    std::vector<Waypoint> fresh = planner::sample_timed_path(
        timed, t0, period, std::numeric_limits<double>::infinity(), roll, &local_s);
    if (fresh.size() < 2) break;
    fresh.front().position = q0;
    fresh.front().velocity = qd0;
    waypoints = prefix;
    waypoints.insert(waypoints.end(), fresh.begin(), fresh.end());
    if (!from_rest && !prefix.empty() && fresh.size() >= 2 &&
        prefix.back().utime >= now_us_ + to_us(0.5 * lead_s)) {
      // The splice point keeps its position; its velocity is the gentlest for the cubic before
      // it, on the old motion, and the one after it, on the new (a central difference of the
      // two, as at every interior waypoint, had the first cubic after the splice over a joint's
      // acceleration in 19 of 43 failed trajectories of a whole lockstep run with censored
      // scans). Only where that cubic lies well ahead of the robot: the supervisor compares the
      // new trajectory with the streaming one where it is when the trajectory arrives, so the
      // cubic through that moment must stay as accepted. A trajectory from rest holds still in
      // one cubic from its first point to its start 0.55 s later; a re-plan spliced onto it
      // within that time changed the cubic the robot was on, and the supervisor rejected it.
      const size_t k = prefix.size();
      waypoints[k].velocity = planner::gentlest_velocity(waypoints, k);
      fresh.front().velocity = waypoints[k].velocity;
    }
    plan_s = prefix_s;
    for (size_t k = 0; k < fresh.size(); ++k) {
      plan_s.push_back(local_s[k] + 1e-9 >= bridge_len ? base_s + (local_s[k] - bridge_len) : -1.0);
    }
    final_segment = to_end && !cut_short;
    // Our own pass over every cubic first: slow down everywhere it exceeds a limit at once.
    const std::vector<size_t> hot = planner::hermite_limit_violations(fresh, limits_, 0.97);
    // The first cubic after a splice runs from the robot's own setpoint at its own speed:
    // slowing what follows only brakes it harder (whole runs slowed such splices on every pass
    // and failed them all).
    const bool splice_cubic_hot = !from_rest && !hot.empty() && hot.front() == 0;
    if (splice_cubic_hot && hot.size() == 1) {
      message_ = kSpliceCubicMessage;
      failed_at_splice_ = true;
      break;
    }
    if (!hot.empty() && !splice_cubic_hot && slow_downs < kSlowDowns) {
      // Slower by a fifth on each pass (capping the scale at 0.8 instead left every later pass
      // as the first, and whole runs spent every attempt unchanged on such trajectories).
      ++slow_downs;
      std::vector<double> hot_s;
      for (size_t k : hot) hot_s.push_back(local_s[k]);
      planner::slow_down_around(arc, hot_s, 2.0, 0.8, &scale);
      continue;
    }
    // (Past the slow-down budget the supervisor's own check decides: ours is stricter.)
    // From now on, the prefix copied from the streaming trajectory included: it was checked on
    // an older model, and the newest (often the one that asked for this plan) may forbid it.
    // The supervisor checks from its next setpoint too.
    const int64_t check_from =
        from_rest || prefix.empty() ? t0 : std::max(prefix.front().utime, now_us_);
    const safety::PathReport report = check_.check_waypoints(waypoints, check_from);
    if (report.ok()) {
      published_ok = true;
      message_ = message_before;  // not a failure left over from an earlier attempt
      break;
    }
    message_ = "trajectory failed its check (" + report.describe(t0) + ")";
    const int bad = report.segment - static_cast<int>(prefix.size());
    const bool limit_fault = report.fault == safety::Fault::kVelocityLimit ||
                             report.fault == safety::Fault::kAccelerationLimit;
    // Over a limit on one of the two cubics at the splice (before and after the splice point).
    if (limit_fault && !from_rest && (bad == -1 || bad == 0)) {
      message_ = std::string(kSpliceCubicMessage) + " (" + report.describe(t0) + ")";
      failed_at_splice_ = true;
      break;
    }
    if (bad < 0) break;  // the prefix itself (the accepted trajectory) fails: nothing to splice
    const double fail_s = local_s[std::min(static_cast<size_t>(bad), local_s.size() - 1)];
    if (limit_fault) {
      if (++slow_downs > kSlowDowns) break;
      planner::slow_down_around(arc, {fail_s}, 3.0, 0.7, &scale);
    } else if (report.fault == safety::Fault::kMargin && margin_repairs < kMarginRepairs) {
      // The path grazes the bound surface (between root-found headings, or on a join): push it
      // away from the surface (up the clearance's gradient) around the failure, tapered so
      // that it stays smooth, by twice the shortfall plus the boundary slack. The robot's own
      // position stays.
      ++margin_repairs;
      const double pull_mm =
          2.0 * std::max(0.0, report.limit - report.value) + config_.planner.boundary_slack_mm;
      size_t at = 0;
      while (at + 1 < usable && arc[at] < fail_s) ++at;
      const Eigen::Vector3d away = clearance_gradient(points[at], roll);
      for (size_t j = 1; j < usable; ++j) {
        const double d = std::abs(arc[j] - fail_s);
        if (d >= kRepairHalfWidthMm) continue;
        const double w = 0.5 * (1.0 + std::cos(M_PI * d / kRepairHalfWidthMm));
        points[j] += w * pull_mm * away;
      }
      for (size_t j = 1; j < points.size(); ++j)
        arc[j] = arc[j - 1] + (points[j] - points[j - 1]).norm();
    } else {
      // Stop a little before the failure (if that leaves anything).
      if (++cuts > kCuts) break;
      size_t keep = 0;
      while (keep < usable && arc[keep] < std::max(fail_s - 1.0, 0.5 * fail_s)) ++keep;
      if (keep < 3) break;
      usable = keep;
    }
  }
  if (!published_ok) return false;

  trajectory_msg_.utime = now_us_;
  trajectory_msg_.seq = trajectory_seq_++;
  trajectory_msg_.model_seq = model_seq_;
  trajectory_msg_.phase = phase_ == Phase::kCleanup   ? vitreo::trajectory_t::PHASE_CLEANUP
                          : phase_ == Phase::kRetreat ? vitreo::trajectory_t::PHASE_RETREAT
                                                      : vitreo::trajectory_t::PHASE_LAYERS;
  trajectory_msg_.final_segment = final_segment;
  waypoints_to_message(waypoints, &trajectory_msg_);
  io_.publish(channels::kTrajectory, trajectory_msg_);

  Published record;
  record.seq = trajectory_msg_.seq;
  record.phase = trajectory_msg_.phase;
  record.final_segment = final_segment;
  record.waypoints = std::move(waypoints);
  record.plan_s = std::move(plan_s);
  record.plan_version = plan_version_;
  published_.push_back(std::move(record));
  while (published_.size() > kHistory) published_.pop_front();
  if (final_segment) phase_final_seq_ = trajectory_msg_.seq;
  last_publish_us_ = now_us_;
  awaiting_seq_ = trajectory_msg_.seq;
  replan_due_ = false;
  restart_from_rest_ = false;
  return true;
}

// ---------------------------------------------------------------------------------------------
// Phases.

void PlannerNode::skip_a_stall() {
  if (!can_skip() || stall_clock_us_ < to_us(kStallS)) return;
  // The bound keeps moving under the tour: a leg that the newest model forbids is planned
  // afresh on it, with the checkpoints it classifies afresh, before stretches are skipped (a skip
  // of 5-10 mm of a tour passes several of its stops).
  if (phase_ == Phase::kCleanup && tour_replans_ < kTourReplansOnStall) {
    ++tour_replans_;
    reset_stall_clock();
    start_cleanup();
    message_ = "no progress along the tour for " + std::to_string(static_cast<int>(kStallS)) +
               " s: " + message_;
    return;
  }
  // A whole lockstep run with censored scans once streamed 1 s trajectories for 450 s in its
  // cleanup tour, each repaired to end at rest before the same failing stretch; over UDP, the
  // robot once stood 370 s at rest while every trajectory was dropped in its first hold and
  // each re-plan made a new plan version.
  skip_ahead(&stall_skips_in_a_row_, "no progress along the plan for " +
                                         std::to_string(static_cast<int>(kStallS)) + " s: ");
}

bool PlannerNode::can_skip() const { return phase_ == Phase::kLayers || phase_ == Phase::kCleanup; }

void PlannerNode::skip_ahead(int* skips_in_a_row, const std::string& why) {
  // Each skip in a row goes twice as far: a whole run once failed the same way, a few mm from
  // the robot, after every skip of 5 mm.
  const double skip_mm = kSkipMm * static_cast<double>(1 << std::min(*skips_in_a_row, 6));
  ++*skips_in_a_row;
  ++skips_;
  // From where the robot rests on the plan, if it is ahead of the progress (a stall where the
  // progress lagged the robot by 9 mm once skipped nothing).
  const double from = std::max(plan_progress_s_, tip_on_plan_s(false, kSkipFromRobotMm));
  plan_progress_s_ = std::min(plan_.length_mm(), from + skip_mm);
  skipped_mm_ += plan_progress_s_ - from;
  join_past_skip_ = true;
  // Where the plan goes on from here gets the stall's whole time again (a skip after failures
  // at rest was followed by a stall skip at once, for the time those failures had taken).
  stall_progress_mm_ = 0.0;
  stall_clock_us_ = 0;
  const std::string what = why + "skipped " + std::to_string(static_cast<int>(skip_mm)) +
                           " mm of the plan" +
                           (phase_ == Phase::kLayers ? " (left to the cleanup tour)" : "");
  message_ = what;
  // A skip to the plan's end leaves nothing to go on to: the phase is over. Before, the next
  // trajectory went to that end again, and a lockstep run with censored scans failed to reach
  // the tour's last stop from 1,150 s on, skipping "320 mm" of nothing every 30 s for ever.
  if (plan_progress_s_ >= plan_.length_mm() - 1e-9) {
    end_phase();
    message_ = what + ", to its end; " + message_;
  }
  skip_message_ = message_;
}

void PlannerNode::end_phase() {
  phase_final_seq_ = -1;
  if (phase_ == Phase::kLayers) {
    start_cleanup();
  } else if (phase_ == Phase::kCleanup) {
    start_retreat();
  }
}

void PlannerNode::start_cleanup() {
  const double cpu0 = critical_path_cpu_ms();
  update_check();
  collect_plan(true);  // the tour needs the planner (a re-plan of the layers is moot now)
  grid_->classify_all(planner_, [this](const Eigen::Vector3d& tip) {
    return planner::tour_tip_valid(check_, tip);
  });
  job_.kind = PlanJob::Kind::kTour;
  job_.model = model_;
  job_.surface = check_.shared_surface();
  grid_->remaining(&job_.points, &job_.targets);
  job_.start = measured_tip();
  // On the planning thread (kBackground): OMPL's transfers between up to max_stops stops take
  // seconds, while the states, the models and the status go on.
  message_ =
      "planning the cleanup tour for " + std::to_string(job_.points.size()) + " checkpoints left";
  start_job(cpu0);
}

void PlannerNode::finish_cleanup(double cpu_ms) {
  const planner::TourResult& tour = job_.tour;
  plan_ = tour.path;
  ++plan_version_;
  plan_progress_s_ = 0.0;
  reset_stall_clock();  // the tour's planning (seconds, on the planning thread) is no stall
  phase_length_mm_ = plan_.length_mm();
  // Its CPU time goes out as a measurement; in the text it made the lockstep world's logs of one
  // configuration and seed differ from run to run.
  last_plan_ms_ = cpu_ms;
  message_ = "cleanup tour: " + std::to_string(tour.visited) + " stops for " +
             std::to_string(job_.points.size()) + " checkpoints left";
  if (tour.failed_legs > 0) {
    message_ += " (" + std::to_string(tour.failed_legs) + " transfers not found)";
  }
  restart_from_rest_ = true;
  if (plan_.size() < 2) {
    start_retreat();
    return;
  }
  phase_ = Phase::kCleanup;
}

double PlannerNode::retreat_depth_mm(double tip_depth_mm, double trocar_end_mm) {
  // Just below the trocar's end, or (the tour may end there already) a little out from here;
  // within 0.04 mm of that end, halfway to it (before, a tip within 0.02 mm of it got no
  // retreat at all).
  const double gap = tip_depth_mm - trocar_end_mm;
  return std::max(trocar_end_mm + std::min(0.02, 0.5 * gap),
                  std::min(trocar_end_mm + 0.2, tip_depth_mm - 0.1));
}

void PlannerNode::start_retreat() {
  // The tour is over (or had nothing to do): what it left unswept is not reachable after all.
  const int missed = grid_->mark_missed_by_tour();
  if (missed > 0) {
    message_ = "the cleanup tour left " + std::to_string(missed) +
               " checkpoints unswept (now counted unreachable); " + message_;
  }
  // Straight out along the instrument axis to just below the trocar's end.
  const Eigen::Vector3d here = measured_tip();
  const double depth = here.norm();
  const double to = retreat_depth_mm(depth, config_.procedure.trocar_end_depth_mm);
  plan_.clear();
  const Eigen::Vector3d d = here / std::max(depth, 1e-9);
  const int n =
      std::max(2, static_cast<int>(std::ceil((depth - to) / config_.planner.path_step_mm)));
  for (int i = 0; i <= n; ++i) {
    plan_.append((depth + (to - depth) * i / n) * d, -1, planner::PathKind::kRetreat);
  }
  ++plan_version_;
  plan_progress_s_ = 0.0;
  phase_length_mm_ = plan_.length_mm();
  restart_from_rest_ = true;
  phase_ = depth > to ? Phase::kRetreat : Phase::kComplete;
}

// ---------------------------------------------------------------------------------------------
// Outputs.

void PlannerNode::publish_status() {
  status_msg_.utime = now_us_;
  status_msg_.seq = status_seq_++;
  io_.health().fill(&status_msg_.health);
  status_msg_.phase = phase_ == Phase::kLayers    ? vitreo::trajectory_t::PHASE_LAYERS
                      : phase_ == Phase::kCleanup ? vitreo::trajectory_t::PHASE_CLEANUP
                      : phase_ == Phase::kRetreat ? vitreo::trajectory_t::PHASE_RETREAT
                                                  : vitreo::trajectory_t::PHASE_IDLE;
  status_msg_.complete = phase_ == Phase::kComplete;
  const int layer = current_layer();
  status_msg_.layer_index = phase_ == Phase::kLayers ? layer + 1 : 0;
  status_msg_.layer_count = layer_count_;
  status_msg_.layer_progress = phase_ == Phase::kLayers ? progress_in_layer(layer) : 0.0;
  status_msg_.path_length_mm = phase_length_mm_;
  status_msg_.remaining_length_mm = std::max(0.0, plan_.length_mm() - plan_progress_s_);
  status_msg_.expected_duration_s = profile_.remaining_s(plan_progress_s_);  // timed in on_state
  status_msg_.model_seq = model_seq_;
  status_msg_.trajectory_seq = trajectory_seq_ - 1;
  status_msg_.last_plan_time_ms = last_plan_ms_;
  status_msg_.stretches_skipped = skips_;
  status_msg_.skipped_length_mm = skipped_mm_;
  status_msg_.trajectories_failed = failed_trajectories_;
  status_msg_.message = skip_message_.empty() || skip_message_ == message_
                            ? message_
                            : skip_message_ + "; then " + message_;
  skip_message_.clear();
  io_.publish(channels::kPlannerStatus, status_msg_);
}

void PlannerNode::publish_coverage() {
  const planner::CoverageCounts c = grid_->counts();
  coverage_msg_.utime = now_us_;
  coverage_msg_.seq = coverage_seq_++;
  coverage_msg_.model_seq = model_seq_;
  coverage_msg_.checkpoint_spacing_mm = grid_->spacing_mm();
  coverage_msg_.total = c.total;
  coverage_msg_.cleared = c.cleared;
  coverage_msg_.not_yet_reached = c.not_yet_reached;
  coverage_msg_.unreachable = c.unreachable;
  coverage_msg_.remaining_x_mm.clear();
  coverage_msg_.remaining_y_mm.clear();
  coverage_msg_.remaining_z_mm.clear();
  if (c.not_yet_reached <= config_.planner.max_remaining_listed) {
    std::vector<Eigen::Vector3d> points;
    grid_->remaining(&points, nullptr);
    for (const Eigen::Vector3d& p : points) {
      coverage_msg_.remaining_x_mm.push_back(static_cast<float>(p.x()));
      coverage_msg_.remaining_y_mm.push_back(static_cast<float>(p.y()));
      coverage_msg_.remaining_z_mm.push_back(static_cast<float>(p.z()));
    }
  }
  coverage_msg_.num_remaining = static_cast<int32_t>(coverage_msg_.remaining_x_mm.size());
  io_.publish(channels::kCoverage, coverage_msg_);
}

}  // namespace vitreo
