#pragma once
// The one safety check of the stack (docs/supervisor.md). The supervisor runs it on every
// trajectory it accepts and every setpoint it streams; the planner runs the same code on
// everything it publishes, so a plan the planner considers safe is one the supervisor accepts.
//
// A pose q is safe when
//   - every joint value is finite and within the URDF position limits,
//   - the tip is no shallower than the trocar's end (procedure.trocar_end_depth_mm),
//   - the instrument's direction is outside the lens cone (LensCone inflated by the instrument
//     radius), which keeps the whole shaft clear of the lens by the lens margin,
//   - the direction lies in the model's domain and the tip sphere (procedure.instrument_radius_mm)
//     keeps procedure.safety_margin_mm (+ any extra asked for) from the 99.99 % one-sided lower
//     bound surface, in Euclidean distance (BoundSurface: never more than the true distance).
// A path is safe when every point of it is: limits are checked exactly per Hermite segment
// (position, velocity and acceleration extremes of the cubic); geometry is checked at samples
// no farther apart than path_step_mm of tip travel (a proven bound on the tip's speed along the
// segment), each with path_step_mm / 2 of extra clearance, since clearance is 1-Lipschitz in the
// tip's position. The shaft is also checked against the lens spheroid with FCL (capsule vs
// ellipsoid) at those samples. The shaft's distance is 1-Lipschitz in the tip's position too
// (the shaft runs from the fixed entry point to the tip), so a sample whose two distances the
// sample before already proves (its own, less the tip's travel between them) needs no query.
//
// Kinematics: the margin check assumes the RCM robot of config/robot.urdf, whose tip lies on
// the instrument axis at the insertion depth (checked at construction).

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "vitreo/core/config/procedure_config.hpp"
#include "vitreo/core/config/supervisor_config.hpp"
#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/safety/bound_surface.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/trajectory_t.hpp"

namespace vitreo::safety {

/// Why a pose or a path is unsafe. Stable values: they appear in SUPERVISOR_STATUS texts.
enum class Fault : int {
  kNone = 0,
  kNoModel,            // no retina model yet
  kNonFinite,          // NaN or infinity
  kTiming,             // empty, or times not strictly increasing
  kJointLimit,         // URDF position limit
  kVelocityLimit,      // URDF velocity limit
  kAccelerationLimit,  // URDF acceleration limit (the URDF effort)
  kTrocar,             // tip inside the trocar zone
  kLensCone,           // direction inside the lens exclusion cone
  kLensShaft,          // shaft closer to the lens than its margin (FCL)
  kOutsideModel,       // direction outside the model's domain, or tip beyond the bound surface
  kMargin,             // tip sphere closer than the margin to the bound surface
};
const char* fault_name(Fault fault);

/// Result of checking one pose. Real-time safe to produce.
struct PoseReport {
  Fault fault = Fault::kNone;
  double tip_clearance_mm = std::numeric_limits<double>::infinity();  // conservative; < 0 beyond S
  double required_clearance_mm = 0.0;                                 // margin + extra asked for
  double lens_cone_value = 0.0;  // LensCone::value (>= 0 inside the cone)
  double depth_mm = 0.0;
  double sigma_mm = 0.0;  // model sigma along the direction (0 without a model)
  Eigen::Vector3d tip_mm = Eigen::Vector3d::Zero();
  bool ok() const { return fault == Fault::kNone; }
};

/// Result of checking a path: the first failure (if any) and the smallest clearances seen.
struct PathReport {
  Fault fault = Fault::kNone;
  int segment = -1;    // index of the waypoint that starts the failing segment
  int64_t utime = 0;   // robot time of the failure (trajectories)
  double value = 0.0;  // the offending value (clearance, speed, ...)
  double limit = 0.0;  // what it had to respect
  // Minus sampling slack; a lower bound where a sample was proven by the one before it.
  double min_tip_clearance_mm = std::numeric_limits<double>::infinity();
  // Closest shaft-lens distance seen, minus sampling slack (a lower bound on it where the shaft
  // kept well clear of the lens).
  double min_shaft_lens_mm = std::numeric_limits<double>::infinity();
  int samples = 0;           // geometric samples checked
  int distance_queries = 0;  // of them, those whose tip clearance was queried (not proven)
  bool ok() const { return fault == Fault::kNone; }
  /// One line for status messages, e.g. "margin at t+0.840 s (segment 42): 0.213 < 0.525 mm".
  std::string describe(int64_t reference_utime = 0) const;
};

/// Lower bound of the clearance along a motion whose ends have clearances c_a, c_b and whose tip
/// travels at most travel_mm between them (clearance is 1-Lipschitz in the tip's position).
inline double clearance_between_mm(double c_a, double c_b, double travel_mm) {
  const double mid = 0.5 * (c_a + c_b - travel_mm);
  return std::min(std::min(c_a, c_b), mid);
}

/// Bound on the tip's travel along the straight joint-space motion from a to b (the tip is at
/// depth z on the axis d(phi, psi), |d_phi| = 1, |d_psi| <= 1).
double tip_travel_bound_mm(const JointVector& a, const JointVector& b);

class SafetyCheck {
 public:
  static constexpr int kStopDepth = 4;  // check_stop halves a piece of the stop at most this often

  /// Throws config::Error if the robot's tip is not on its insertion axis.
  SafetyCheck(const ProcedureConfig& procedure, const SafetyCheckConfig& config,
              const RobotModel& robot);
  ~SafetyCheck();

  /// Builds and installs the bound surface of model (allocates; about N x subdivision^2 x 2
  /// triangles and their FCL hierarchy). Until the first model every geometric check fails with
  /// kNoModel.
  void set_model(const RetinaModel& model);
  /// Builds a surface without installing it (for building off the real-time path).
  std::shared_ptr<const BoundSurface> make_surface(const RetinaModel& model) const;
  /// Threads that build each surface (BoundSurfaceOptions::threads; 1 by default).
  void set_surface_threads(int threads) { surface_threads_ = threads; }
  void set_surface(std::shared_ptr<const BoundSurface> surface) { surface_ = std::move(surface); }
  const BoundSurface* surface() const { return surface_.get(); }
  const std::shared_ptr<const BoundSurface>& shared_surface() const { return surface_; }

  double margin_mm() const { return procedure_.safety_margin_mm; }
  double k_sigma() const { return k_sigma_; }
  const LensCone& lens_cone() const { return cone_; }
  const ProcedureConfig& procedure() const { return procedure_; }
  const SafetyCheckConfig& config() const { return config_; }
  const RobotModel& robot() const { return robot_; }

  /// Checks one pose; the clearance must be at least margin + extra_clearance_mm. The reported
  /// tip clearance saturates 2 mm above that (tip_clearance_mm() gives it uncapped).
  /// Real-time safe (no allocation): the lens is checked by its cone only.
  PoseReport check_pose(const JointVector& q, double extra_clearance_mm = 0.0) const;
  /// What check_pose checks but the tip's clearance (finite joints, joint limits, trocar zone,
  /// lens cone, the model's domain), without querying the surface. Real-time safe.
  PoseReport check_pose_except_clearance(const JointVector& q) const {
    return check_pose_knowing(q, 0.0, std::numeric_limits<double>::infinity());
  }

  /// Where a controlled stop from (q, v) comes to rest: every joint decelerates uniformly over
  /// the time the slowest needs at `fraction` of its URDF acceleration, so the joints move on the
  /// straight line from q to this pose.
  JointVector stop_end(const JointVector& q, const JointVector& v, double fraction) const;
  /// How long that stop takes [s].
  double stop_duration_s(const JointVector& v, double fraction) const;
  /// The far end of where the robot may go from the setpoint (q, v) when it is stopped there:
  /// on along v for config().command_coast_s (no newer command reached it: it follows the
  /// setpoint's velocity until its own watchdog holds it), then the controlled stop. On the
  /// same straight joint line as stop_end, and at least as far.
  JointVector stop_reach(const JointVector& q, const JointVector& v, double fraction) const;

  /// Checks every pose of the straight joint-space motion from q to q_stop (a controlled stop,
  /// see stop_end). Both ends are checked in full (q with extra_clearance_mm); between two
  /// checked poses the clearance, 1-Lipschitz in the tip's position, is at least
  /// min(c_a, c_b, (c_a + c_b - l) / 2), l the bound tip_travel_bound_mm on the tip's travel
  /// between them; where that is below the margin the piece is halved, down to 1/2^kStopDepth
  /// of the stop. So a stop that keeps margin + 2^-(kStopDepth+1) of its length passes: far
  /// less conservative than a ball of the stopping distance where the stop runs along the wall.
  /// The report is q's, or the failing pose's (for a bound between poses: kMargin with that
  /// bound as the clearance). path_clearance_mm: every pose of the stop keeps this much beyond
  /// the margin too (what a robot that follows its setpoints only closely needs). Real-time
  /// safe.
  /// Clearance a stop of stop_mm (tip travel bound) must keep along its line to be sure to pass
  /// check_stop: the margin plus the halving's resolution.
  double stop_clearance_needed_mm(double stop_mm) const {
    return procedure_.safety_margin_mm + std::ldexp(stop_mm, -(kStopDepth + 1));
  }
  PoseReport check_stop(const JointVector& q, const JointVector& q_stop,
                        double extra_clearance_mm = 0.0, double path_clearance_mm = 0.0) const;

  /// Conservative clearance of the tip sphere at q from the bound surface (< 0 beyond it),
  /// saturating at cap_mm (a small cap keeps it fast far from the retina). Real-time safe.
  double tip_clearance_mm(const JointVector& q,
                          double cap_mm = std::numeric_limits<double>::infinity()) const;

  /// Distance from the shaft (a capsule of the instrument radius from the entry point to the
  /// tip) to the nominal lens spheroid, with FCL. Not real-time safe (FCL allocates).
  double shaft_lens_distance_mm(const JointVector& q) const;
  /// A lower bound on shaft_lens_distance_mm where that is positive (and never positive where
  /// the shaft meets the lens), without FCL: from the lens's bounding sphere and its smallest
  /// semi-axis. Real-time safe.
  double shaft_lens_distance_lower_bound_mm(const JointVector& q) const;
  /// The lower bound where it is at least enough_mm, else shaft_lens_distance_mm: as good as the
  /// exact distance for a test against enough_mm, and FCL is asked only near the lens.
  double shaft_lens_distance_or_bound_mm(const JointVector& q, double enough_mm) const;

  /// A straight joint-space motion from a to b, continuously.
  PathReport check_motion(const JointVector& a, const JointVector& b) const;

  /// Waypoints joined by cubic Hermite segments (trajectory.hpp), continuously, from
  /// from_utime on (the part before it is not checked geometrically).
  PathReport check_waypoints(const std::vector<Waypoint>& waypoints,
                             int64_t from_utime = std::numeric_limits<int64_t>::min()) const;
  PathReport check_trajectory(const vitreo::trajectory_t& trajectory,
                              int64_t from_utime = std::numeric_limits<int64_t>::min()) const;

 private:
  // Lower bounds of the tip clearance and the shaft-lens distance, carried from one sample of a
  // path to the next: less the tip's travel between them, they prove the next sample where they
  // suffice (then it makes no distance query); each sample checked leaves its own.
  struct SampleFloors {
    double tip_mm = -std::numeric_limits<double>::infinity();
    double shaft_mm = -std::numeric_limits<double>::infinity();
    void travel(double tip_travel_mm) {
      tip_mm -= tip_travel_mm;
      shaft_mm -= tip_travel_mm;
    }
  };
  /// check_pose, with a tip clearance already proven to be at least known_tip_mm: where that
  /// suffices it is reported as the clearance and the surface is not queried. Without the
  /// model's sigma (a path's samples do not report it).
  PoseReport check_pose_knowing(const JointVector& q, double extra_clearance_mm,
                                double known_tip_mm) const;
  bool check_sample(const JointVector& q, double slack_mm, int segment, int64_t utime,
                    PathReport* report, SampleFloors* floors = nullptr) const;

  ProcedureConfig procedure_;
  SafetyCheckConfig config_;
  RobotModel robot_;
  LensCone cone_;
  double k_sigma_;
  std::shared_ptr<const BoundSurface> surface_;
  int surface_threads_ = 1;
  struct Lens;
  std::unique_ptr<Lens> lens_;  // FCL objects of the lens and a unit shaft
};

}  // namespace vitreo::safety
