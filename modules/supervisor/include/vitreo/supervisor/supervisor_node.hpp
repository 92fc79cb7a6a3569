#pragma once
// supervisor: the only process that commands the robot (docs/supervisor.md).
//
// Locked to ROBOT_STATE: for every state it sends exactly one signed ROBOT_COMMAND, the setpoint
// for the next control tick. In RUNNING that setpoint comes from the trajectory it last
// accepted; every TRAJECTORY is checked whole before it is accepted (safety::SafetyCheck: margin
// against the newest model's bound surface, lens, trocar, URDF limits, finiteness, timing,
// continuity with the current setpoint), and every setpoint is checked again against the newest
// model and OCT reading, with room left for a controlled stop, before it goes out.
//
// States: IDLE, RUNNING, HOLD (controlled stop; resumes by itself when the cause clears),
// PAUSED (operator), RETRACT (withdraw along the axis), ESTOP (latched; only an authenticated
// operator reset leaves it), DONE. Every change carries a reason code and text.
//
// Time is robot time only: the utime of ROBOT_STATE, and on_clock(), which the lockstep world
// drives from its virtual clock and the real-time main from a monotonic estimate of robot time,
// so that watchdogs fire even when the state stream stops.
//
// Real-time: on_state() and on_clock() do not allocate, lock or print once running (tested by
// counting every allocation at malloc). Model arrival (mesh build) and trajectory acceptance
// allocate; they are not on the per-state path. In the process the mesh is built on a thread of its
// own (MeshBuild::kBackground), and states are answered meanwhile against the previous model.

#include <lcm/lcm-cpp.hpp>

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/parallel.hpp"
#include "vitreo/core/reading_checks.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/mapper_status_t.hpp"
#include "vitreo/oct_scan_t.hpp"
#include "vitreo/operator_command_t.hpp"
#include "vitreo/retina_model_t.hpp"
#include "vitreo/robot_command_t.hpp"
#include "vitreo/robot_state_t.hpp"
#include "vitreo/supervisor_status_t.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo {

/// Supervisor states (the values of supervisor_status_t.STATE_*).
enum class SupervisorState : int8_t {
  kIdle = vitreo::supervisor_status_t::STATE_IDLE,
  kRunning = vitreo::supervisor_status_t::STATE_RUNNING,
  kHold = vitreo::supervisor_status_t::STATE_HOLD,
  kPaused = vitreo::supervisor_status_t::STATE_PAUSED,
  kRetract = vitreo::supervisor_status_t::STATE_RETRACT,
  kEstop = vitreo::supervisor_status_t::STATE_ESTOP,
  kDone = vitreo::supervisor_status_t::STATE_DONE,
};
const char* state_name(SupervisorState state);

/// Reason codes of SUPERVISOR_STATUS (stable numbers; docs/supervisor.md lists them).
enum class SupervisorReason : int32_t {
  kNone = 0,
  kStartup = 1,               // IDLE after start: waiting for the operator
  kOperatorStart = 2,         // RUNNING on the operator's request
  kOperatorPause = 3,         // PAUSED
  kOperatorResume = 4,        // RUNNING again
  kOperatorAbort = 5,         // RETRACT to the retract depth, then DONE
  kOperatorReset = 6,         // IDLE after a latched ESTOP was released
  kWaitingForTrajectory = 7,  // RUNNING, holding until a trajectory is accepted
  kTrajectoryRunning = 8,     // RUNNING, streaming an accepted trajectory
  kStateStale = 10,           // HOLD: no ROBOT_STATE for state_timeout_s
  kModelStale = 11,           // HOLD: no RETINA_MODEL for model_timeout_s
  kOctStale = 12,             // HOLD: no OCT_SCAN for oct_timeout_s
  kTrajectoryEnded = 13,      // HOLD: the trajectory ran out before its successor came
  kStateLate = 14,            // HOLD: states keep arriving later than state_max_latency_s
  kSetpointBlocked = 20,      // HOLD: the next setpoint failed its check
  kModelTightened = 21,       // HOLD: a new model invalidated the accepted trajectory
  kOctGuard = 22,             // HOLD: advancing without an OCT reading that shows room
  kModelOvertook = 23,        // RETRACT: a new model put the resting tip inside the margin
  kPatientMovement = 30,      // RETRACT: the mapper suspects patient movement
  kMovementCleared = 31,      // RUNNING again after a consistent model
  kMarginViolated = 40,       // ESTOP: the measured tip is inside the margin
  kRobotEstop = 41,           // ESTOP: the robot latched one (e.g. it received a forged command)
  kForgedCommand = 42,        // ESTOP: a ROBOT_COMMAND with a bad tag was seen
  kStopPathBlocked = 43,      // ESTOP: a controlled stop itself would violate the margin
  kProcedureComplete = 50,    // DONE: the final retreat trajectory finished
  kAbortComplete = 51,        // DONE: the operator's abort retract finished
};

class SupervisorNode {
 public:
  /// Bounds of an acceptable TRAJECTORY: the planner's cover horizon_s (7.5 s) in about 200
  /// points; a test's slow sweep takes 30 s.
  static constexpr int kMaxTrajectoryPoints = 20000;
  static constexpr double kMaxTrajectoryDurationS = 120.0;

  /// Where a changed model's bound surface (mesh and FCL hierarchy, about 8 ms of CPU) is built.
  /// kInline: inside the model's handler, so the lockstep world stays deterministic; states wait
  /// meanwhile. kBackground (the process): on a thread of its own, under the normal scheduler
  /// (the node may run under the real-time one); states are answered meanwhile against the
  /// previous model, and service() takes the new surface when it is done, as if the model had
  /// come that much later. A changed model that comes meanwhile waits (the newest only).
  enum class MeshBuild { kInline, kBackground };

  SupervisorNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot, AuthKey key,
                 MeshBuild mesh_build = MeshBuild::kInline);
  ~SupervisorNode();
  SupervisorNode(const SupervisorNode&) = delete;
  SupervisorNode& operator=(const SupervisorNode&) = delete;

  /// Robot time now [us]: runs the watchdogs. Call at least every control period; never
  /// backwards (older values are ignored). Real-time safe.
  void on_clock(int64_t utime);

  /// kBackground: takes the surface the mesh thread has finished, if any, checks the accepted
  /// trajectories against it (a hold if it forbids the one streaming) and starts the newest
  /// model that waited. Call between messages (the process's event loop, the lockstep world's
  /// step); it is not real-time safe. Does nothing in kInline.
  void service();
  /// kBackground: a changed model's surface is being built, or waits to be.
  bool mesh_pending() const { return mesh_thread_.running(); }
  /// Test seam (kBackground): runs on the mesh thread before each surface is built. A test holds
  /// the thread there to see states answered meanwhile: a build alone is over in a few ms.
  void set_before_mesh_built(std::function<void()> hook) { before_mesh_built_ = std::move(hook); }
  /// Test seam (kBackground): how the node starts its mesh thread. A start that throws
  /// std::system_error stands for a system with no thread to give: the job then runs in the
  /// handler, as kInline. Otherwise it must return the running thread.
  void set_thread_start(ThreadStart start) { mesh_thread_.set_start(std::move(start)); }

  /// Session id published in SUPERVISOR_STATUS; OPERATOR requests must echo it. Drawn at random
  /// at construction; the lockstep world sets a seeded one for repeatability.
  void set_session_id(int64_t id) { session_id_ = id; }
  int64_t session_id() const { return session_id_; }

  SupervisorState state() const { return state_; }
  SupervisorReason reason() const { return reason_; }
  const char* reason_text() const { return reason_text_.data(); }
  const NodeIo& io() const { return io_; }
  const safety::SafetyCheck& check() const { return check_; }
  /// The seq of the model in use (the newest that repeats it), -1 before the first.
  int64_t model_seq() const { return model_seq_; }
  int64_t commands_sent() const { return command_seq_; }
  int64_t setpoints_blocked() const { return setpoints_blocked_; }
  int64_t trajectories_accepted() const { return trajectories_accepted_; }
  int64_t trajectories_rejected() const { return trajectories_rejected_; }
  const std::string& last_rejection() const { return status_msg_.last_rejection; }
  int64_t foreign_commands() const { return foreign_commands_; }
  int64_t operator_rejected() const { return operator_rejected_; }
  /// What the newest OPERATOR request got (as published in SUPERVISOR_STATUS).
  const std::string& operator_reply() const { return status_msg_.operator_reply; }
  double min_model_clearance_mm() const { return min_clearance_mm_; }
  /// The newest setpoint sent (joint order of robot_state_t).
  const JointSample& setpoint() const { return setpoint_; }
  int64_t now_utime() const { return now_us_; }
  /// utime of the newest ROBOT_STATE received, answered or not (-1 before the first): the
  /// real-time main extrapolates robot time from it for on_clock().
  int64_t last_state_utime() const { return newest_state_utime_; }

 private:
  enum class Motion { kHold, kTrack, kStop, kRetract };

  Reason on_state(const vitreo::robot_state_t& state);
  Reason on_model(const vitreo::retina_model_t& model);
  Reason on_scan(const vitreo::oct_scan_t& scan);
  Reason on_mapper_status(const vitreo::mapper_status_t& status);
  Reason on_trajectory(const vitreo::trajectory_t& trajectory);
  Reason on_operator(const vitreo::operator_command_t& request);
  Reason on_command_seen(const vitreo::robot_command_t& command);
  // A changed model, with the seq and arrival of the newest message that repeats it.
  struct DatedModel {
    RetinaModel model;
    int64_t seq = -1;
    int64_t arrived_us = 0;
  };
  // A changed model's surface is in use (check_): counts it and checks what was accepted on an
  // older one against it.
  void take_surface(int64_t seq, int64_t arrived_us);
  // A model in use (changed or not) came at arrived_us: the model watchdog and the movement
  // clearance count from there.
  void note_model(int64_t seq, int64_t arrived_us);
  // Builds the model's surface: on the mesh thread (kBackground), or here, taking it at once
  // (kInline, or where no thread can be had).
  void build_surface(DatedModel model);
  // Starts the mesh thread on mesh_job_.model; false if no thread can be had.
  bool start_mesh_thread();

  // State changes; all of them publish a status at once.
  void enter(SupervisorState state, SupervisorReason reason, const char* text);
  void enter_hold(SupervisorReason reason, const char* text);  // with a controlled stop
  void enter_retract(SupervisorReason reason, const char* text);
  void enter_estop(SupervisorReason reason, const char* text);
  void run_watchdogs();

  // Motion generation.
  void begin_stop(const JointSample& from, int64_t from_utime);
  // Withdraws along the axis from a pose at rest to the retract depth (no farther out than the
  // pose already is).
  void begin_retract(const JointVector& from, int64_t from_utime);
  // Where every withdrawal ends at most: the retract depth, never inside the trocar.
  double retract_depth_mm() const;
  // A withdrawal under way (or the stop before it, or the rest after it) becomes one for
  // `reason`, all the way out to the retract depth: patient movement, or the operator's abort,
  // taking over one from a bound that overtook the tip.
  void take_over_withdrawal(SupervisorReason reason, const char* text);
  JointSample stop_sample(int64_t utime) const;
  JointSample retract_sample(int64_t utime) const;
  // The far end of a stop at s: the robot's coast on s's velocity, then the controlled stop.
  JointVector stop_reach(const JointSample& s) const;
  bool check_setpoint(const JointSample& next, const JointSample& previous, double dt_s,
                      safety::PoseReport* report, SupervisorReason* reason);
  const char* oct_guard(const JointSample& next, double sigma_mm, double stop_mm) const;
  JointSample expected_setpoint(int64_t utime) const;

  void publish_command(const vitreo::robot_state_t& state, int8_t mode, const JointSample& s);
  void publish_status();
  /// Counts a rejected trajectory and publishes why (SUPERVISOR_STATUS.last_rejection).
  void count_rejection(int64_t seq, const char* what);
  void reply(int64_t seq, bool accepted, const char* text);
  bool inputs_fresh(SupervisorReason* reason, const char** text) const;

  NodeIo io_;
  SystemConfig config_;
  RobotModel robot_;
  MessageSigner signer_;
  safety::SafetyCheck check_;
  int64_t period_us_;
  std::string model_error_;           // why the last model was rejected
  MessageOrder model_order_;          // RETINA_MODEL
  MessageOrder mapper_status_order_;  // MAPPER_STATUS
  // The numbers of authentic OPERATOR requests, refused or not (the subscription's own gate
  // admits only the accepted ones: last_operator_seq_).
  SequenceGate authentic_operator_seqs_;
  // How far a scan or a trajectory may be stamped ahead of the newest state handled: a full
  // state queue drops the newest states, so the other inputs run ahead of them. Up to
  // state_timeout_s that is no fault (beyond it, the next state holds the robot anyway).
  int64_t max_lead_us_;
  int64_t session_id_;

  SupervisorState state_ = SupervisorState::kIdle;
  SupervisorReason reason_ = SupervisorReason::kStartup;
  std::string reason_text_;

  // Robot time.
  int64_t now_us_ = 0;
  bool have_state_ = false;
  int64_t last_state_us_ = 0;  // arrival of the newest state (on the clock)
  int64_t late_states_ = 0;
  int64_t newest_state_utime_ = -1;  // consecutive states not answered because late
  vitreo::robot_state_t state_msg_{};
  bool have_model_ = false;
  int64_t last_model_us_ = 0;
  int64_t model_seq_ = -1;
  // The newest changed model taken: its surface is in use, being built or waiting (what an
  // unchanged model is recognised by; none before the first, or after a build that failed).
  vitreo::retina_model_t last_model_{};
  bool have_last_model_ = false;
  // kBackground: the surface being built (the thread reads the model, drops retired, writes
  // surface and error, then done; the LCM thread moves the model's seq and arrival on with
  // unchanged models), and the newest changed model that came meanwhile.
  MeshBuild mesh_build_;
  struct MeshJob {
    std::optional<DatedModel> model;
    std::shared_ptr<const safety::BoundSurface> surface;
    std::shared_ptr<const safety::BoundSurface> retired;  // freed on the thread, not the LCM's
    std::string error;
  };
  MeshJob mesh_job_;
  JobThread mesh_thread_;  // running while a build is in flight
  std::function<void()> before_mesh_built_;
  std::optional<DatedModel> queued_model_;
  bool have_scan_ = false;
  int64_t last_scan_us_ = 0;
  vitreo::oct_scan_t scan_{};
  struct GuardReading {
    bool valid = false;
    int64_t utime = 0;
    Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
    double depth_limit_mm = 0.0;  // insertion depth the reading allows along its ray
  };
  std::array<GuardReading, 2> guard_readings_{};  // the two newest readings
  size_t guard_next_ = 0;
  bool movement_ = false;
  int64_t movement_clear_since_us_ = -1;
  int64_t model_after_clear_us_ = -1;  // arrival of the first model after the movement cleared

  // Motion.
  Motion motion_ = Motion::kHold;
  int64_t model_version_ = 0;           // counts the bound surfaces taken
  int64_t state_model_version_ = 0;     // the surface at the last state's check
  int64_t setpoint_model_version_ = 0;  // the surface the tracked setpoint's stop passed on
  int64_t stop_model_version_ = 0;      // the surface the current stop's path was verified on
  JointSample setpoint_{};              // the newest setpoint sent
  int64_t setpoint_utime_ = 0;          // the robot time it is for
  bool have_setpoint_ = false;
  bool retract_after_stop_ = false;
  bool done_when_at_rest_ = false;
  std::vector<Waypoint> active_, pending_, incoming_;
  bool have_pending_ = false;
  int64_t pending_from_us_ = 0;
  int64_t active_seq_ = -1, pending_seq_ = -1;
  bool active_final_ = false, pending_final_ = false;
  int8_t active_phase_ = 0, pending_phase_ = 0;
  size_t hint_ = 0;
  JointSample stop_from_{};
  int64_t stop_start_us_ = 0;
  std::array<double, kNumJoints> stop_decel_{};
  double stop_duration_s_ = 0.0;
  double retract_from_mm_ = 0.0, retract_to_mm_ = 0.0;
  int64_t retract_start_us_ = 0;
  JointVector retract_pose_{};
  int reset_ticks_ = 0;  // MODE_RESET commands still to send

  // Outputs and counters.
  int64_t command_seq_ = 0, status_seq_ = 0;
  int64_t next_status_us_ = 0;
  int64_t setpoints_sent_ = 0, setpoints_blocked_ = 0;
  int64_t trajectories_accepted_ = 0, trajectories_rejected_ = 0;
  int64_t foreign_commands_ = 0, operator_rejected_ = 0;
  int64_t last_operator_seq_ = -1;
  int64_t first_status_us_ = -1;
  double min_clearance_mm_ = 1e9, last_clearance_mm_ = 1e9;
  struct SentCommand {
    int64_t seq = -1;
    std::array<int8_t, 32> tag{};
  };
  // The newest commands, by seq modulo their number, to recognise our own on the bus. After a
  // pause the supervisor answers a queue of states at once and their echoes queue behind them:
  // with 16, a whole run over UDP counted 18,400 of its own commands as replays.
  std::array<SentCommand, 256> sent_{};
  vitreo::robot_command_t command_msg_{};
  vitreo::supervisor_status_t status_msg_{};
  std::array<char, 256> text_{};  // formatting buffer
  // Channel names as strings made once: a name longer than the small-string buffer would
  // allocate on every publish otherwise.
  const std::string command_channel_{channels::kRobotCommand};
  const std::string status_channel_{channels::kSupervisorStatus};
};

}  // namespace vitreo
