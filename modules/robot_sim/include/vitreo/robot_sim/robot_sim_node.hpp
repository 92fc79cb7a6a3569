#pragma once
// robot_sim: the RCM robot, its OCT sensor and the patient's eye, at a fixed rate. It publishes
// only what a real robot would (ROBOT_STATE, OCT_SCAN, ROBOT_STATUS) plus the ground truth for
// evaluation (SIM_TRUTH), and obeys only authenticated ROBOT_COMMANDs.
//
// Each tick (1 kHz): the command watchdog, the joint servo (robot_arm.hpp), every A-scan due in
// the tick at its exact time with the pose at that time (oct_sensor.hpp), the state, the truth
// (truth_monitor.hpp) and, at a low rate, the status. Real-time mode paces tick() on a RateLoop;
// lockstep mode simply calls tick() (virtual robot time). tick() does not allocate, lock or
// print after construction (LCM's own publish path aside).
//
// When the real-time loop misses periods (the host stalled it), run_missed_periods() moves the
// robot through them before the next tick, so robot time keeps pace with the wall clock and the
// truth covers the motion (the next SIM_TRUTH's tip_in_trocar also covers them); nothing is
// published for them. Skipping them instead paused robot time, and a supervisor whose clock ran
// on saw every later state as late for as long as the stall had lasted (its late-state HOLD
// after a stall of about 10 ms or more).
//
// Command acceptance (every reject is counted by reason in ROBOT_STATUS.health):
// - malformed, wrong type, non-finite, repeated or reordered seq: rejected by NodeIo;
// - bad HMAC tag: rejected (auth) and an emergency stop is latched;
// - cmd.utime in the future, or older than robot_sim.command_timeout_s: rejected (stale);
// - a TRACK setpoint outside the URDF joint limits or a feed-forward velocity above them, or an
//   unknown mode: rejected (invalid), never executed;
// - ESTOP latches; only an authenticated RESET releases it (to HOLD). While latched, valid TRACK
//   and HOLD commands are accepted but not executed.
// - HOLD and ESTOP take effect from the next tick; without a fresh TRACK for command_timeout_s
//   the robot holds by itself (watchdog).

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <string>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/rate_loop.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/oct_scan_t.hpp"
#include "vitreo/robot_command_t.hpp"
#include "vitreo/robot_sim/eye_model.hpp"
#include "vitreo/robot_sim/eye_motion.hpp"
#include "vitreo/robot_sim/oct_sensor.hpp"
#include "vitreo/robot_sim/robot_arm.hpp"
#include "vitreo/robot_sim/truth_monitor.hpp"
#include "vitreo/robot_state_t.hpp"
#include "vitreo/robot_status_t.hpp"
#include "vitreo/sim_truth_t.hpp"

namespace vitreo {

class RobotSimNode {
 public:
  /// Loads the eye named by config.robot_sim.eye_file; seeds every disturbance from config.seed.
  /// speed_factor: robot time per wall time in real-time mode (reported; 0 = lockstep).
  RobotSimNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot, AuthKey key,
               double speed_factor);
  /// The same with an eye built by the caller (tests, scenarios).
  RobotSimNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot, AuthKey key,
               double speed_factor, robot_sim::EyeModel eye);

  /// Advances robot time by one control period and publishes what is due.
  void tick();
  /// Advances robot time through `periods` control periods that the real-time loop missed
  /// (RateLoop::wait_next's count), up to kMaxMissedRobotTimeUs: the watchdog, the servo and the
  /// truth run as in a tick, the A-scans due in them are never taken (no seq is used; their
  /// random draws are made), and nothing is published. Under a load that misses every period,
  /// robot time keeps pace but states and scans come at a fraction of their rates.
  void run_missed_periods(int64_t periods);
  /// The longest stall run through; robot time pauses for the rest of a longer one.
  static constexpr int64_t kMaxMissedRobotTimeUs = 1'000'000;

  int64_t utime() const { return utime_; }
  int64_t ticks() const { return ticks_; }
  /// Periods run by run_missed_periods(), and the A-scans lost in them.
  int64_t missed_periods_run() const { return missed_periods_run_; }
  int64_t scans_missed() const { return scans_missed_; }
  const JointVector& joint_position() const { return arm_.position(); }
  const JointVector& joint_velocity() const { return arm_.velocity(); }
  int8_t mode() const { return mode_; }
  const NodeIo& io() const { return io_; }
  const robot_sim::EyeModel& eye() const { return eye_; }
  const robot_sim::EyeMotion& motion() const { return motion_; }
  const robot_sim::TruthMonitor& truth() const { return truth_; }
  const robot_sim::OctSensor& oct() const { return oct_; }
  const vitreo::sim_truth_t& last_truth() const { return truth_msg_; }
  int64_t commands_accepted() const { return commands_accepted_; }
  int64_t watchdog_holds() const { return watchdog_holds_; }
  int64_t estop_latches() const { return estop_latches_; }
  /// Records the timing of the loop that drives tick() (real-time mode), for the status.
  void set_loop_timing(const LoopTiming* timing) { loop_timing_ = timing; }

  /// Sweeps the coverage still buffered and returns a multi-line summary of the run.
  std::string finish_summary();

 private:
  Reason on_command(const vitreo::robot_command_t& cmd);
  void latch_estop(const char* why);
  void step_robot(int64_t start);  // the watchdog and the servo over the period from start
  void advance_scan_schedule();
  const robot_sim::TruthSample& sample_truth(const Eigen::Isometry3d& tip);
  void take_scan(int64_t scan_utime, int64_t tick_start_utime);
  void publish_status();

  NodeIo io_;
  SystemConfig config_;
  RobotModel robot_;
  MessageSigner signer_;
  double speed_factor_;
  const LoopTiming* loop_timing_ = nullptr;

  robot_sim::EyeModel eye_;
  robot_sim::EyeMotion motion_;
  robot_sim::OctSensor oct_;
  robot_sim::RobotArm arm_;
  robot_sim::TruthMonitor truth_;

  int64_t utime_ = 0;
  int64_t ticks_ = 0;
  int64_t missed_periods_run_ = 0;
  int64_t scans_missed_ = 0;
  bool tip_in_trocar_missed_ = false;  // in a period run by run_missed_periods since the last tick
  int64_t period_us_;
  int64_t timeout_us_;
  int64_t scan_index_ = 1;
  int64_t next_scan_us_ = 0;
  int64_t status_period_us_;
  int64_t next_status_us_ = 0;
  int8_t mode_ = vitreo::robot_state_t::MODE_IDLE;
  int64_t last_command_utime_ = 0;
  int64_t last_command_seq_ = -1;
  int64_t commands_accepted_ = 0;
  int64_t watchdog_holds_ = 0;
  int64_t estop_latches_ = 0;
  std::string message_;
  Eigen::Vector3d last_tip_rcm_ = Eigen::Vector3d::Zero();  // at the last tick, for the OCT
  robot_sim::EyePose last_pose_;

  vitreo::robot_state_t state_msg_{};
  vitreo::oct_scan_t scan_msg_{};
  vitreo::sim_truth_t truth_msg_{};
  vitreo::robot_status_t status_msg_{};
  int64_t state_seq_ = 0, scan_seq_ = 0, truth_seq_ = 0, status_seq_ = 0;
};

}  // namespace vitreo
