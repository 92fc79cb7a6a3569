#pragma once
// planner: the clearing path on the live retina model (docs/planner.md, docs/messages.md).
//
// Event driven, on robot time. Plans run either in the handler that needs them (Planning::kInline:
// deterministic, as the lockstep world runs it) or on a planning thread of the node's own
// (Planning::kBackground: the process). A plan from scratch takes about a second on an uncertain
// model; on the LCM thread it held up the node's states for as long, LCM dropped the newer ones
// from the full queue, and the trajectory went out from a state older than the supervisor
// accepts. On its own thread, the LCM thread goes on taking states and publishing its status,
// and the plan goes out from the state that is current when it is done.
//  - RETINA_MODEL: plans from scratch on the first model, then re-plans on every new one
//    (CoveragePlanner::replan) and marks the trajectory for a splice.
//  - ROBOT_STATE: sweeps the coverage grid with the actual tip; when the supervisor accepts
//    trajectories and one is due (a re-plan, the horizon running out, the supervisor waiting),
//    builds the next TRAJECTORY: the prefix of the accepted one up to a waypoint splice_lead_s
//    ahead, then the plan from there (a Hermite bridge if the plan moved), time-parameterised
//    under the tip and joint limits, sampled every waypoint_period_s over horizon_s, checked by
//    the shared safety check (nothing that fails is published), naming the model it used.
//  - SUPERVISOR_STATUS: which trajectory is streaming, whether it waits, holds or is done.
// Phases: the layers, then the cleanup tour of the checkpoints they missed, then the retreat
// to the trocar's end; PLANNER_STATUS reports them with the path's length and duration.

#include <lcm/lcm-cpp.hpp>

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/parallel.hpp"
#include "vitreo/core/reading_checks.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/coverage_t.hpp"
#include "vitreo/planner/cleanup_tour.hpp"
#include "vitreo/planner/coverage_grid.hpp"
#include "vitreo/planner/coverage_planner.hpp"
#include "vitreo/planner/timing.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/retina_model_t.hpp"
#include "vitreo/robot_state_t.hpp"
#include "vitreo/supervisor_status_t.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo {

class PlannerNode {
 public:
  enum class Phase { kWaiting, kLayers, kCleanup, kRetreat, kComplete };
  enum class Planning { kInline, kBackground };

  PlannerNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot,
              Planning planning = Planning::kInline);
  ~PlannerNode();
  PlannerNode(const PlannerNode&) = delete;
  PlannerNode& operator=(const PlannerNode&) = delete;

  /// Where the final retreat from a tip `tip_depth_mm` deep ends: 0.2 mm below the trocar's end
  /// (`trocar_end_mm`), or 0.1 mm out from the tip, but never at the trocar's end itself and
  /// always shallower than the tip while the tip is deeper than that end (the supervisor
  /// finishes the procedure on a completed retreat, so there must be one).
  static double retreat_depth_mm(double tip_depth_mm, double trocar_end_mm);

  const NodeIo& io() const { return io_; }
  int64_t trajectories_published() const { return trajectory_seq_; }
  Phase phase() const { return phase_; }
  /// The planner (kBackground: the planning thread's while a plan runs, see plan_running()).
  const planner::CoveragePlanner& planner() const { return planner_; }
  bool plan_running() const { return plan_thread_.running(); }
  /// The plan being executed, where the robot is on it (arc length) and its version (for
  /// tests and reports; rebuilt after every re-plan).
  const planner::TipPath& plan() const { return plan_; }
  double plan_progress_mm() const { return plan_progress_s_; }
  int64_t plan_version() const { return plan_version_; }
  const planner::CoverageGrid& coverage() const { return *grid_; }
  /// The whole layered path of the first plan (for reports).
  double first_plan_length_mm() const { return first_plan_length_mm_; }
  double first_plan_ms() const { return first_plan_ms_; }
  /// For each re-plan that was published: the planner's own processing time from the model's
  /// arrival to the published trajectory [ms], CPU time of its handlers along the critical
  /// path (its rays' threads counted by the slowest: critical_path_cpu_ms; for benchmarks;
  /// unaffected by other load, equal to wall time with a core for each thread).
  const std::vector<double>& replan_latencies_ms() const { return replan_latencies_ms_; }
  /// How many of those went out later than the model's own handler (the previous trajectory
  /// awaited the supervisor's confirmation, or the republish interval had not passed).
  int deferred_replans() const { return deferred_replans_; }
  const std::string& last_message() const { return message_; }
  /// Stretches of the plan skipped: every trajectory from rest onto them failed its check, or
  /// the robot got no farther along the plan for 30 s (a stall).
  int skips() const { return skips_; }
  /// The plan length those skips passed over [mm].
  double skipped_mm() const { return skipped_mm_; }
  /// Cleanup tours planned afresh after a stall in the tour (before any stretch of it is skipped).
  int tour_replans() const { return tour_replans_; }
  /// Trajectories that failed this node's own check after every repair (never published).
  int failed_trajectories() const { return failed_trajectories_; }
  /// Of those, the ones over a joint limit at the splice, at every splice point tried.
  int failed_at_splices() const { return failed_at_splices_; }
  /// Trajectories published at a later splice point, after the first one's cubics were over a
  /// joint limit.
  int later_splices() const { return later_splices_; }
  /// For tests, kBackground only, set before the procedure starts: `hook` runs on the planning
  /// thread just before the cleanup tour is planned. A test holds the thread there to see the
  /// node go on meanwhile: how long the tour itself takes depends on the machine's load.
  void set_before_tour_planned(std::function<void()> hook) {
    before_tour_planned_ = std::move(hook);
  }
  /// Test seam (kBackground): how the node starts its planning thread. A start that throws
  /// std::system_error stands for a system with no thread to give: the job then runs in the
  /// handler, as kInline. Otherwise it must return the running thread.
  void set_thread_start(ThreadStart start) { plan_thread_.set_start(std::move(start)); }

 private:
  // One published trajectory and where on the plan each waypoint is.
  struct Published {
    int64_t seq = -1;
    int8_t phase = 0;
    bool final_segment = false;
    std::vector<Waypoint> waypoints;
    std::vector<double> plan_s;  // arc length on plan_ (of plan_version), -1 off the plan
    int64_t plan_version = -1;
  };

  Reason on_state(const vitreo::robot_state_t& state);
  Reason on_model(const vitreo::retina_model_t& model);
  Reason on_supervisor(const vitreo::supervisor_status_t& status);

  bool supervisor_accepting() const;
  const Published* streaming() const;
  void track_progress();
  void run_stall_clock();  // counts the time the supervisor takes trajectories towards a stall
  void reset_stall_clock();
  void maybe_publish();
  /// Whether the measured robot still moves (faster than a tenth of the supervisor's splice
  /// velocity tolerance in any joint).
  bool robot_moving() const;
  /// Whether it has not moved for kRestS: a robot braking past its setpoint passes through rest
  /// at the turn.
  bool robot_resting() const;
  Eigen::Vector3d measured_tip() const;  // of the newest state handled
  /// Whether `trajectory` still runs past a splice point `lead_s` (and a waypoint) ahead of now:
  /// else what follows it is from rest.
  bool runs_past_splice(const Published& trajectory, double lead_s) const;
  /// Publishes the continuation spliced `lead_s` ahead on the streaming trajectory (or from
  /// rest); false if it failed the node's own check after every repair.
  bool publish_from(double lead_s);
  /// Unit direction in which the tip's clearance to the bound surface grows fastest.
  Eigen::Vector3d clearance_gradient(const Eigen::Vector3d& tip, double roll) const;
  /// Whether a (re-)plan could go out now and the re-plan interval has passed.
  bool planning_allowed() const;
  /// Plans the layers on the newest model, or re-plans those left (the current one from the
  /// robot's position): at once (kInline) or on the planning thread (kBackground).
  /// cpu_start_ms: this thread's critical_path_cpu_ms when the work for it began (the latency
  /// report).
  void plan_on_newest_model(double cpu_start_ms);
  /// Runs job_ at once (kInline) or starts it on the planning thread (kBackground).
  void start_job(double cpu_start_ms);
  /// Starts job_ on the planning thread; false if no thread can be had.
  bool start_plan_thread(double cpu_start_ms);
  /// After a re-plan's trajectory went out (or failed): the rest of that re-plan, the later
  /// layers' refresh (CoveragePlanner::refresh_later), as a job of its own, on the re-plan's
  /// model.
  void start_refresh();
  /// The plan itself, on the planning thread in kBackground: only it uses planner_ and
  /// line_check_ meanwhile.
  void run_plan_job();
  void run_plan_job_caught();  // the job's exception, if any, into job_.error
  /// kBackground: takes a finished plan over; true if no plan is running (any more). wait: until
  /// the running one is done.
  bool collect_plan(bool wait);
  /// Takes the planner's new layers (or the tour) into the plan being executed (on the LCM
  /// thread).
  void finish_plan(double cpu_ms);
  /// Gives check_ the newest model, if it has not got it yet.
  void update_check();
  /// What the shared check needs beyond the margin: its mesh's chord bound and sampling slack.
  double check_extra_mm() const;
  void rebuild_plan_path();
  /// How far along the plan's stretch of `layer` the progress is, 0 to 1 (0 if it has none).
  double progress_in_layer(int layer) const;
  /// How far past the start of `layer`'s lines on the plan the progress is [mm] (less than 0 on
  /// the transfer into it); none where the plan has none of its lines. A transfer changes its
  /// length from model to model; the stretch of lines behind the robot is mostly kept.
  std::optional<double> progress_past_lines_mm(int layer) const;
  /// After a refresh of the later layers: the plan with them, under the same version where no
  /// published trajectory reaches past the part that stayed the same (else rebuild_plan_path,
  /// and a trajectory on it is due). refresh_cpu_ms: what the refresh took.
  void refresh_plan_tail(double refresh_cpu_ms);
  /// Where p lies on the plan about expected_s (planner::locate_on_path, within a window about
  /// it, not before it if not_behind).
  double locate_on_plan(const Eigen::Vector3d& p, double expected_s, bool not_behind = false) const;
  /// The measured tip's point of the plan about the progress, if it lies within within_mm of
  /// the plan; -1 otherwise.
  double tip_on_plan_s(bool not_behind, double within_mm) const;
  /// After a published trajectory: skips ahead if the robot has got no farther along the
  /// plan for kStallS of the supervisor taking trajectories.
  void skip_a_stall();
  /// Only the layers and the tour skip what fails (what the layers skip is left to the tour).
  bool can_skip() const;
  /// Moves progress kSkipMm ahead, doubled for each skip in a row (*skips_in_a_row counts
  /// them), and says so in the message after `why`. A skip to the plan's end ends the phase.
  void skip_ahead(int* skips_in_a_row, const std::string& why);
  /// The layers go on to the cleanup tour, the tour to the retreat.
  void end_phase();
  /// Classifies the coverage grid and plans the tour through what is left (a job).
  void start_cleanup();
  void finish_cleanup(double cpu_ms);
  void start_retreat();
  void publish_status();
  void publish_coverage();
  int current_layer() const;

  NodeIo io_;
  SystemConfig config_;
  RobotModel robot_;
  planner::CoveragePlanner planner_;
  safety::SafetyCheck check_;
  bool check_model_current_ = false;  // check_ has the newest model (update_check())
  // The lines' check on the planning thread's model (kBackground; kInline uses check_).
  std::unique_ptr<safety::SafetyCheck> line_check_;
  planner::TimingLimits limits_;
  std::unique_ptr<planner::CoverageGrid> grid_;

  // Inputs.
  bool have_state_ = false, have_model_ = false, have_supervisor_ = false;
  vitreo::robot_state_t state_{};
  vitreo::supervisor_status_t supervisor_{};
  int64_t model_seq_ = -1;
  int64_t now_us_ = 0;
  std::shared_ptr<const RetinaModel> model_;
  vitreo::retina_model_t last_model_{};
  std::string model_error_;               // why the last model was rejected
  MessageOrder model_order_;              // RETINA_MODEL
  MessageOrder supervisor_status_order_;  // SUPERVISOR_STATUS

  // The plan being executed: the remaining path of the current phase.
  Phase phase_ = Phase::kWaiting;
  planner::TipPath plan_;
  int64_t plan_version_ = 0;
  planner::TipPath previous_plan_;  // before the newest re-plan (splices blend from it)
  int64_t previous_version_ = -1;
  int plan_first_layer_ = 0;
  double plan_progress_s_ = 0.0;  // where the robot is on plan_ (arc length)
  bool replan_due_ = false;
  bool plan_pending_ = false;  // a newer model than the plan's, planned on when it can go out
  int64_t last_plan_us_ = -1;  // robot time of the newest (re-)plan
  bool restart_from_rest_ = true;
  int64_t resting_since_us_ = -1;  // utime of the first state of the robot's rest, -1 moving
  std::deque<Published> published_;
  int64_t last_publish_us_ = -1;
  int64_t failed_publish_us_ = -1;  // robot time of the last trajectory that failed its check
  int64_t awaiting_seq_ = -1;       // published, not yet confirmed by SUPERVISOR_STATUS
  int64_t last_status_rejections_ = 0;
  int64_t phase_final_seq_ = -1;  // the final segment of the current phase
  double phase_length_mm_ = 0.0;
  planner::PlanProfile profile_;  // plan_ timed at the limits, for the expected duration
  int64_t profile_version_ = -1;  // the plan_version_ it was timed for
  double model_cpu_ms_ = 0.0;     // processing time of the newest model's handler
  bool in_model_handler_ = false;
  int deferred_replans_ = 0;
  int failures_at_rest_ = 0;  // trajectories from rest that failed their check in a row
  int skips_in_a_row_ = 0;    // skips without a trajectory published in between
  int skips_ = 0;
  double skipped_mm_ = 0.0;  // plan length the skips passed over, in all
  int failed_trajectories_ = 0;
  bool failed_at_splice_ = false;  // the last publish_from failed at a cubic of its splice
  int failed_at_splices_ = 0, later_splices_ = 0;
  // Trajectories from rest join the plan past the last skip until the robot gets there.
  bool join_past_skip_ = false;
  int64_t locate_ticks_ = 0;  // states while a trajectory of an older plan streams
  // A stall: trajectories go out while the supervisor runs, and the robot gets no farther along
  // the plan (each one cut short before the same failing point). Progress is summed over plan
  // versions, since every re-plan makes a new one; the clock runs only while the supervisor
  // takes trajectories, so that a pause is no stall.
  double stall_progress_mm_ = 0.0;  // along the plan since the clock was last reset
  int64_t stall_clock_us_ = 0;      // robot time the supervisor took trajectories since then
  int64_t stall_clock_last_us_ = -1;
  int stall_skips_in_a_row_ = 0;
  int tour_replans_ = 0;  // tours planned afresh after a stall

  // The plan being made: its inputs (set on the LCM thread before it starts) and outputs.
  Planning planning_;
  struct PlanJob {
    enum class Kind { kLayers, kRefresh, kTour } kind = Kind::kLayers;
    std::shared_ptr<const RetinaModel> model;
    // check_'s mesh for `model`, built on the LCM thread: the planning thread's line check shares
    // it (the mesh is immutable) instead of building its own.
    std::shared_ptr<const safety::BoundSurface> surface;
    bool first = false;  // from scratch (else a re-plan from `layer` on)
    int layer = 0;
    bool current_only = false;  // the next trajectory stays within that layer
    planner::Reach reach;       // where in that layer it can run
    double extra_mm = 0.0;
    // The tour: from start through the checkpoints left (and their tip targets).
    Eigen::Vector3d start = Eigen::Vector3d::Zero();
    std::vector<Eigen::Vector3d> points, targets;
    planner::TourResult tour;
    double handler_cpu_ms = 0.0;  // the LCM thread's share of the latency
    double cpu_ms = 0.0;          // the planning thread's
    std::string error;            // what the plan threw (kBackground)
  } job_;
  JobThread plan_thread_;  // running while a plan is in flight (kBackground)
  std::function<void()> before_tour_planned_;
  // What the LCM thread needs of the planner while a plan runs, as of the last one.
  bool has_plan_ = false;
  int layer_count_ = 0;

  // Outputs.
  int64_t trajectory_seq_ = 0, status_seq_ = 0, coverage_seq_ = 0;
  int64_t next_status_us_ = -1, next_coverage_us_ = -1;
  vitreo::trajectory_t trajectory_msg_{};
  vitreo::planner_status_t status_msg_{};
  vitreo::coverage_t coverage_msg_{};
  std::string message_;
  // The newest skip's message, until a PLANNER_STATUS has carried it: the next rejection, often
  // in the same step, replaces message_.
  std::string skip_message_;
  double first_plan_length_mm_ = 0.0, first_plan_ms_ = 0.0, last_plan_ms_ = 0.0;
  std::vector<double> replan_latencies_ms_;
};

}  // namespace vitreo
