#pragma once
// The evaluation of a run from its log: the simulator's ground truth (closest approach to the
// retina and the lens, vitreous cleared), what the supervisor did and why, the planner's path
// and the coverage grid. This is the only code besides tests that reads SIM_TRUTH.

#include <string>
#include <vector>

namespace vitreo {

class planner_status_t;

struct StateChange {
  double robot_time_s = 0.0;
  std::string state;
  std::string reason;
};

struct RunReport {
  double robot_duration_s = 0.0;
  bool have_truth = false;
  double min_tip_retina_distance_mm = 0.0;
  double min_shaft_lens_clearance_mm = 0.0;
  bool tip_entered_trocar = false;  // at any moment of the log
  double cleared_fraction = 0.0;
  std::string final_supervisor_state;  // empty if no status was logged
  std::vector<StateChange> supervisor_changes;
  int64_t trajectories_accepted = 0, trajectories_rejected = 0, setpoints_blocked = 0;
  bool planner_complete = false;
  double path_length_mm = 0.0;    // the layered path, as planned when the layers began
  double tour_length_mm = 0.0;    // the cleanup tour's path (0: none)
  int32_t stretches_skipped = 0;  // of the plan (left to the cleanup tour)
  double skipped_length_mm = 0.0;
  int32_t planner_trajectories_failed = 0;  // the planner's own check, never published
  int32_t coverage_total = 0, coverage_cleared = 0, coverage_unreachable = 0;
  int64_t scans_used = 0, scans_out_of_range = 0, scans_censored = 0, scans_gated = 0;
  // The simulator's real-time loop, from its newest ROBOT_STATUS (all 0 without one).
  bool have_robot_status = false;
  int64_t robot_loop_cycles = 0, robot_deadline_misses = 0;
  double robot_jitter_p99_us = 0.0;
  int64_t robot_missed_periods_run = 0;  // run after the missed deadlines, nothing published
  int64_t robot_oct_not_taken = 0;       // A-scans due in them
  int64_t robot_watchdog_holds = 0;      // the robot held itself for lack of commands
  int64_t rejected_inputs = 0;           // over every node's status
  int64_t undecodable = 0;               // messages in the log that fail the checked decoder
  int64_t log_events = 0;                // events read from the log
  /// Empty if every byte of the log is in an event; else where it is not, naming the file and
  /// the offset: bytes between events (skipped), or a tail that is not a complete event
  /// (truncated or garbled; the events after it, if any, are not read).
  std::string log_damage;
};

/// What the ground truth of a whole run says was broken, "" if nothing: the tip sphere closer
/// to the retina than the margin, the instrument in the lens, the tip back in the trocar. The
/// verdict of vitreo-world and vitreo-report alike.
std::string truth_violations(double min_tip_retina_distance_mm, double min_shaft_lens_clearance_mm,
                             bool tip_entered_trocar, double margin_mm);

/// What is wrong with the log at `path` itself, "" if nothing: its damage (log_damage, which
/// names the file), and messages that fail the checked decoder. Either fails vitreo-report, as
/// it fails vitreo-log-check.
std::string log_problems(const RunReport& report, const std::string& path);

/// Reads a log. Throws std::runtime_error naming the file if it cannot be read or holds no
/// event at all (empty, or not an LCM log).
RunReport report_from_log(const std::string& path);

/// Human-readable summary, a few lines.
std::string format_report(const RunReport& report, double margin_mm);
std::string report_json(const RunReport& report);

const char* supervisor_state_name(int state);

/// Where the planner is, for an operator's progress line: the phase (the layer, its progress),
/// what is left of the phase's path and how long that is expected to take, e.g. "layer 7 of 13
/// (45 % of it); 657 mm of the layers left, about 3 min 31 s of robot time" (robot time: the
/// simulator may run faster than real time).
std::string planner_progress_text(const vitreo::planner_status_t& status);

}  // namespace vitreo
