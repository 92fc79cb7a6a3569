#pragma once
// Where a layer (the shell of constant insertion depth z) meets the safe surface: its outer
// lines, found by root finding on the spline along rays of the direction domain.
//
// Directions are written in polar coordinates about a centre direction c (a deep direction of
// the model, outside the lens cone):
//   d(alpha, theta) = cos(alpha) c + sin(alpha) (cos(theta) e1 + sin(theta) e2),
// with e1 towards the lens, so the lens cone sits around theta = 0. Every direction lies on
// exactly one ray theta = const, alpha in [0, pi], so scanning all rays finds every component
// of the layer, not only the one around c.
//
// Along a ray the tip p = z d(alpha, theta) is feasible when
//   F(p) = min(clearance(p), z cos(q_lim) joint_margin(p)) - slack >= 0,
// clearance from SafeSurface (Euclidean, 1-Lipschitz) and joint_margin the angular distance of
// (phi, psi) inside the joint limits, scaled so that it is at most 1-Lipschitz in mm along the
// shell as well. Each step from a feasible or infeasible point advances by |F| / z (no root
// can be closer: sphere tracing), at least min_step; a sign change is then refined by a
// safeguarded Newton iteration (dF/dalpha from the distance gradient, bisection when a step
// leaves the bracket) to roots accurate to root_tolerance_mm along the shell.
//
// The lens cone does not depend on depth: its interval along each ray is found once per frame.

#include <Eigen/Core>
#include <functional>
#include <utility>
#include <vector>

#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/planner/safe_surface.hpp"

namespace vitreo::planner {

/// Polar coordinates about a centre direction.
struct PolarFrame {
  Eigen::Vector3d centre{0.0, 0.0, 1.0};
  Eigen::Vector3d e1{1.0, 0.0, 0.0};
  Eigen::Vector3d e2{0.0, 1.0, 0.0};

  /// Frame about `centre` with e1 along the part of `towards` perpendicular to it.
  static PolarFrame about(const Eigen::Vector3d& centre, const Eigen::Vector3d& towards);
  Eigen::Vector3d direction(double alpha, double theta) const {
    return direction(alpha, std::cos(theta), std::sin(theta));
  }
  /// The same from theta's cosine and sine (for callers with a table of them).
  Eigen::Vector3d direction(double alpha, double cos_theta, double sin_theta) const {
    return std::cos(alpha) * centre + std::sin(alpha) * (cos_theta * e1 + sin_theta * e2);
  }
  /// alpha in [0, pi], theta in (-pi, pi].
  void to_polar(const Eigen::Vector3d& d, double* alpha, double* theta) const;
};

/// Feasible intervals [first, second] of alpha along one ray.
using Intervals = std::vector<std::pair<double, double>>;

struct BoundaryOptions {
  double slack_mm = 0.0;            // feasible means F >= slack (kept inside the safe surface)
  double min_step_mm = 0.05;        // smallest step along the shell while scanning
  double root_tolerance_mm = 1e-5;  // accuracy of each root along the shell
  double joint_margin_rad = 0.0;    // keep (phi, psi) this far inside the joint limits
  // A second conservative clearance [mm] (>= 0: allowed) that every end of a feasible interval
  // must also keep: the shared safety check's mesh, whose bound on sigma is coarser than the
  // spline's where sigma changes fast. Ends are pulled inward along their ray until it holds
  // (it is 1-Lipschitz). Empty: none.
  std::function<double(const Eigen::Vector3d&)> verify;
  // Threads a layer's rays are found on (each ray is its own, so the boundary is the same for
  // any count). verify must then be safe to call from several threads at once.
  int threads = 1;
};

/// One closed line of a layer: points on the shell, in order, for display and tests.
struct BoundaryLine {
  std::vector<Eigen::Vector3d> points;
  bool contains_centre = false;  // the component around c (its line is the outer line rho)
};

struct LayerBoundary {
  double depth_mm = 0.0;
  std::vector<double> headings;      // theta_j, uniform over [0, 2 pi)
  std::vector<Intervals> intervals;  // feasible alpha intervals per heading (wall and limits)
  /// End of the interval that starts at alpha = 0 (the outer line around c), or -1 if the
  /// centre direction is not feasible on this layer.
  std::vector<double> outer_alpha;
  /// The closest surface point at each outer end (where known): tracking starts from it.
  std::vector<ClosestPoint> outer_hint;
  /// The intervals as the spline has them, before the second check pulled their ends in, and
  /// how far in (alpha) the check crosses zero from each end: per heading, aligned with
  /// `intervals`. The next model's pull starts there.
  std::vector<Intervals> spline_intervals;
  std::vector<Intervals> pulls;
  bool centre_feasible = false;
  int components = 0;               // connected feasible components found
  std::vector<BoundaryLine> lines;  // their boundary lines
};

class BoundaryFinder {
 public:
  BoundaryFinder(const SafeSurface& surface, const RobotModel& robot, const PolarFrame& frame,
                 const BoundaryOptions& options);

  const PolarFrame& frame() const { return frame_; }
  const SafeSurface& surface() const { return *surface_; }

  /// F(p) [mm], >= 0 where the tip centre may be (wall and joint limits; not the lens).
  /// `hint`: closest surface point of a nearby earlier query (in/out), see SafeSurface.
  double feasibility_mm(const Eigen::Vector3d& p, ClosestPoint* hint = nullptr) const;
  double feasibility_at(double depth_mm, double alpha, double theta,
                        ClosestPoint* hint = nullptr) const {
    return feasibility_mm(depth_mm * frame_.direction(alpha, theta), hint);
  }
  /// F(p), except beyond S (F < -margin there): then -(margin + slack), which is all a scan's
  /// step needs, without a closest-point search.
  double feasibility_or_beyond_mm(const Eigen::Vector3d& p, ClosestPoint* hint) const;
  /// F and dF/dalpha along the ray (slope NaN where it is not known).
  double feasibility_slope(double depth_mm, double alpha, double theta, ClosestPoint* hint,
                           double* slope) const;
  /// Largest alpha worth scanning on a ray: where the ray leaves the joint limits for good.
  double scan_limit(double theta) const;

  /// All feasible intervals along a ray on the shell of the given depth.
  Intervals scan_ray(double depth_mm, double theta) const;
  /// The root of F between a feasible alpha_in and an infeasible alpha_out (Brent).
  double refine_root(double depth_mm, double theta, double alpha_in, double alpha_out,
                     ClosestPoint* hint = nullptr) const;
  /// refine_root, then checked by a global query (stepping uses the local basin only).
  double verified_root(double depth_mm, double theta, double alpha_in, double alpha_out,
                       ClosestPoint* hint) const;
  /// Re-finds the outer root near a previous one (a new model moves it a little); falls back
  /// to a full scan of the ray if it is not bracketed nearby.
  /// `hint` (in/out, optional): the closest surface point at the previous root, then at the
  /// new one.
  double track_outer(double depth_mm, double theta, double previous_alpha,
                     ClosestPoint* hint = nullptr) const;
  /// Re-finds an end of a feasible interval near a previous one: an outer end (the interval
  /// lies below it in alpha) or, with inside_above, an inner end. NaN when no root is
  /// bracketed within a few steps or the end has reached the ray's limits.
  double track_end(double depth_mm, double theta, double previous_alpha, bool inside_above,
                   ClosestPoint* hint = nullptr) const;

  /// The layer at `depth_mm` with `headings` rays. With `previous` (same depth and headings,
  /// an older model) the ends of its intervals are tracked instead of scanned (a ray whose
  /// ends cannot all be tracked is scanned afresh). `previous` may also be the layer of a
  /// surface inside this one (the safe surface for the margin surface): then only outer_alpha
  /// and centre_feasible of the result are meaningful, since the other intervals are copied.
  LayerBoundary layer(double depth_mm, int headings, const LayerBoundary* previous = nullptr) const;
  /// A layer to find: its depth and the layer it tracks (as for `layer`).
  struct LayerRequest {
    double depth_mm = 0.0;
    const LayerBoundary* previous = nullptr;
  };
  /// `layer` for each request, every layer's rays shared out over the threads together (the
  /// same layers as one by one).
  std::vector<LayerBoundary> layers(const std::vector<LayerRequest>& requests, int headings) const;

 private:
  /// The components and boundary lines of a layer whose rays are found.
  void finish_layer(LayerBoundary* layer) const;
  double joint_margin_rad(const Eigen::Vector3d& d) const;
  /// The joint limits' term of F [mm] (before the slack).
  double depth_joint_mm(const Eigen::Vector3d& p) const;
  /// F(p) with that term already known.
  double feasibility_with_joint_mm(const Eigen::Vector3d& p, double joint_mm,
                                   ClosestPoint* hint) const;
  /// Pulls the ends of the intervals of one ray inward until options_.verify holds there;
  /// drops intervals that vanish. `predicted`: a pull per end expected from the model before
  /// (0: none), aligned with *intervals; `from_spline` gets the kept intervals as they were
  /// and `pulls` the pulls to where the check crosses zero.
  void tighten(double depth_mm, double theta, Intervals* intervals, const Intervals& predicted,
               Intervals* from_spline, Intervals* pulls) const;

  const SafeSurface* surface_;
  PolarFrame frame_;
  BoundaryOptions options_;
  double lo_[2], hi_[2];  // joint limits of phi, psi
  double joint_scale_;    // cos(largest |phi| limit): makes joint margins 1-Lipschitz in mm
};

/// Feasibility tests of a chain of nearby points (a sampled segment, a corner's arc) with fewer
/// surface queries. F changes by at most about 1 mm per mm (the header comment; the joint term
/// is scaled for it), so within (F(q) - threshold) / kLipschitz of the last point q queried the
/// answer is known without a query. Decides as feasibility_mm(x) >= threshold does.
class FeasibilityChain {
 public:
  explicit FeasibilityChain(const BoundaryFinder& finder) : finder_(&finder) {}
  bool at_least(const Eigen::Vector3d& x, double threshold_mm);

 private:
  static constexpr double kLipschitz = 1.5;  // above F's own, for the joint term's radial part
  const BoundaryFinder* finder_;
  bool queried_ = false;
  Eigen::Vector3d last_ = Eigen::Vector3d::Zero();
  double last_mm_ = 0.0;
};

/// Connected components of the feasible set of a layer from its per-ray intervals (intervals of
/// neighbouring rays that overlap belong together; the rays wrap around). Returns the component
/// index of every interval, per heading, and the number of components.
int label_components(const std::vector<Intervals>& intervals,
                     std::vector<std::vector<int>>* labels);

/// The interval of alpha where the ray theta meets the lens cone, if any.
struct ConeCut {
  bool cuts = false;
  double alpha_in = 0.0, alpha_out = 0.0;  // the cone occupies (alpha_in, alpha_out)
};
ConeCut cone_cut(const LensCone& cone, const PolarFrame& frame, double theta, double alpha_max,
                 double angular_slack_rad);

}  // namespace vitreo::planner
