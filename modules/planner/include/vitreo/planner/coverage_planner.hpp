#pragma once
// The layered clearing path on one retina model (docs/planner.md), with no
// LCM: the node feeds it models and asks it for the path.
//
// A plan is: a polar frame about the deepest direction c (chosen on the first model and kept,
// so the layers keep their places), the layer depths and ring offsets of the covering design,
// each layer's path built on its outer lines, and transfers between layers. Layers alternate
// direction: layer 0 runs from c outwards (the tip starts on the axis at the trocar's end),
// layer 1 from the wall inwards, and so on, so that every transfer is either radial at c or a
// short step along the wall.
//
// Re-planning on a newer model recomputes, by tracking, the outer lines of the layers about to
// be cleared (the current one and the next) and rebuilds their paths with the same ring
// offsets; the later layers are refreshed a few per model, in turn, or designed afresh when
// the deepest feasible depth has moved by more than planner.redesign_depth_change_mm (the
// band narrowing from the prior's as readings arrive). The node runs a re-plan in two parts
// (replan_near, refresh_later): what its next trajectory reaches first (of the near layers'
// wall loops, only those within its reach), the rest after that trajectory is out.

#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <vector>

#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/layer_boundary.hpp"
#include "vitreo/planner/layer_path.hpp"
#include "vitreo/planner/ring_design.hpp"
#include "vitreo/planner/safe_surface.hpp"
#include "vitreo/planner/tip_path.hpp"

namespace vitreo::planner {

struct PlannedLayer {
  LayerSpec spec;
  LayerBoundary boundary;            // at spec.outer's depth
  std::vector<LayerBoundary> walls;  // of spec.wall_loops
  bool outward = false;              // runs from c to the wall
  TipPath path;
  // The path with its corners rounded on the model it was built on: plans are made of these,
  // so that a re-plan rounds only the layers it rebuilds.
  TipPath rounded;
};

/// Where a re-plan's trajectory can run, along the current layer's path from its start [mm]:
/// from the robot's place to as far as it can reach (past the layer's end into the next).
struct Reach {
  double from_mm = -std::numeric_limits<double>::infinity();
  double to_mm = std::numeric_limits<double>::infinity();
};

/// The geometry of one model that the planner plans on.
struct ModelGeometry {
  ModelGeometry(const RetinaModel& model, const ProcedureConfig& procedure, double slack_mm);
  SafeSurface safe;  // margin: safety margin + instrument radius (the tip centre)
  // The mean surface (the best estimate of the retina) with the safety margin: what the
  // cleaning sphere must reach.
  SafeSurface cover;
  double slack_mm;
};

class CoveragePlanner {
 public:
  CoveragePlanner(const SystemConfig& config, const RobotModel& robot);

  /// Plans from scratch on the model (the first plan also fixes the frame). `extra_slack_mm`:
  /// what the safety check needs on top of the margin (mesh chord bound, sampling).
  void plan(const RetinaModel& model, double extra_slack_mm = 0.0);
  /// Re-plans on a newer model from layer `current` on (see the header comment): replan_near,
  /// then refresh_later.
  void replan(const RetinaModel& model, int current, double extra_slack_mm = 0.0);
  /// The part of a re-plan that the next trajectory needs: the near layers on the new model,
  /// or only the current one with `current_only` (the trajectory ends within it). The rest is
  /// then pending: a trajectory can go out first. Of the near layers' wall loops, those the
  /// `reach` has passed are kept as they are (the tip has cleared them) and those beyond it are
  /// left to refresh_later.
  void replan_near(const RetinaModel& model, int current, double extra_slack_mm = 0.0,
                   bool current_only = false, Reach reach = Reach());
  /// The rest of the re-plan: the near layers not yet rebuilt, then a few later layers
  /// refreshed on the same model, or all of them designed afresh when the bottom has moved.
  /// Nothing if none is pending.
  void refresh_later();
  bool refresh_pending() const { return refresh_from_ >= 0; }
  /// A conservative clearance [mm] (>= 0: allowed) that the lines must keep besides the
  /// spline's: the node passes the shared safety check's mesh (BoundaryOptions::verify).
  void set_line_check(std::function<double(const Eigen::Vector3d&)> check) {
    line_check_ = std::move(check);
  }

  bool has_plan() const { return !layers_.empty(); }
  const PolarFrame& frame() const { return frame_; }
  int layer_count() const { return static_cast<int>(layers_.size()); }
  const PlannedLayer& layer(int l) const { return layers_[static_cast<size_t>(l)]; }
  const CoverageDesign& design() const { return design_; }
  /// Whether the next plans' designs measure their line shares (CoverageDesign::outer_share
  /// etc.: a diagnostic that costs ~4 % of a plan, off by default).
  void set_measure_line_shares(bool on) { measure_line_shares_ = on; }
  /// Whether the next plans use the thesis's layout (DesignOptions::thesis_layout, layers and
  /// rings r_c apart) instead of the covering design: a baseline for the benchmark.
  void set_thesis_layout(bool on) { thesis_layout_ = on; }
  /// The whole path from layer `first` on: layer paths joined by transfers. It starts with the
  /// transfer into `first` from the layer before it (the last one with a path), if there is one.
  TipPath path_from(int first) const;
  /// A transfer from the end of path a to the start of path b (labelled with `layer`): a smooth
  /// join if clear, else straight, else through the centre line c.
  TipPath join(const TipPath& a, const TipPath& b, int layer) const;

  /// The geometry of the newest model (null before the first).
  const ModelGeometry* geometry() const { return geometry_.get(); }
  /// Wall and joint-limit feasibility (>= 0: the tip centre may be there) of the newest model,
  /// with no slack, and whether the lens cone or the trocar forbid the point.
  double wall_feasibility_mm(const Eigen::Vector3d& p) const;
  bool lens_or_trocar(const Eigen::Vector3d& p) const;
  /// Where the planner puts the tip: feasible with its slack (but for tolerance_mm), off the
  /// lines' lens cone (the shaft keeps the lens margin the safety check demands) and below the
  /// trocar.
  /// `chain`: the feasibility tests of nearby points before this one, to save queries.
  bool tip_allowed(const Eigen::Vector3d& p, double tolerance_mm = 0.0,
                   FeasibilityChain* chain = nullptr) const;
  /// A straight tip segment that stays allowed but for join_tolerance_mm (samples every step_mm).
  bool segment_clear(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double step_mm) const;
  /// What joins (and the arcs that round corners) may lack of feasibility: half the boundary
  /// slack.
  double join_tolerance_mm() const;
  /// From a robot at rest at `from` onto the plan at `to` (the points after `from`, ending at
  /// `to`, step_mm apart): the axis-first bridge if it is clear, else the shell-first one if it
  /// is clear or keeps farther from the wall. Where the robot rests within the planner's slack
  /// of the wall (a bound that moved in), neither is clear from its first point on.
  std::vector<Eigen::Vector3d> bridge_from_rest(const Eigen::Vector3d& from,
                                                const Eigen::Vector3d& to, double step_mm) const;
  /// An L-shaped bridge: along from's ray to to's depth, then along that shell (axis first), or
  /// along from's shell to to's ray, then along it (shell first).
  static std::vector<Eigen::Vector3d> l_bridge(const Eigen::Vector3d& from,
                                               const Eigen::Vector3d& to, bool axis_first,
                                               double step_mm);

  /// Deepest feasible depth along c on the newest model.
  double bottom_mm() const { return bottom_mm_; }
  /// Volume of the design's meridian section swept about c (without the lens) [mm^3].
  double design_volume_mm3() const { return design_.volume_mm3; }

  /// Wall time of the last plan, re-plan or refresh [ms] (for the report only).
  double last_plan_ms() const { return last_plan_ms_; }
  /// Re-plans that designed the later layers afresh (the bottom had moved).
  int redesigns() const { return redesigns_; }
  /// Join points pushed off the lens cone or back inside the wall, over every build so far.
  long long pushed_points() const { return pushed_points_; }

 private:
  void build_geometry(const RetinaModel& model, double extra_slack_mm);
  PolarFrame choose_frame(const SafeSurface& surface) const;
  /// Designs the layers below the first `keep` (all of them for 0) on the newest model, with
  /// their outer lines (build_layers_from finishes them).
  void design_layers(int keep);
  /// The outer lines (if `outer_lines`) and wall loops of layers [first, end) on the newest
  /// model, each tracking its previous boundary (boundaries on threads); with `only`, just the
  /// wall loops it flags (per layer from `first`, per loop).
  void find_boundaries(int first, int end, bool outer_lines,
                       const std::vector<std::vector<char>>* only = nullptr);
  /// What a re-plan of layers [first, end) must build now for a trajectory within `reach`, and
  /// what it leaves to refresh_later: per layer from `first`, per wall loop, whether to find it
  /// on this model now or in the refresh, and the stretch of the path (arc length [mm]) the
  /// near part repairs (the refresh repairs from the same start on).
  struct NearPart {
    int first = 0;
    std::vector<std::vector<char>> find_now, left;
    std::vector<std::pair<double, double>> repair_mm;
  };
  NearPart near_part(int first, int end, const Reach& reach) const;
  /// The paths of layers [first, end) from their boundaries: lines, joins repaired, corners
  /// rounded (on threads); with `repair_mm`, repaired and rounded only within those stretches
  /// of arc length (per layer).
  void build_lines_of(int first, int end,
                      const std::vector<std::pair<double, double>>* repair_mm = nullptr);
  /// The layer's lines and joins from its boundaries (none where its centre is not feasible).
  TipPath lay_lines(const PlannedLayer& layer) const;
  /// Layers [first, end) on the newest model: find_boundaries, then build_lines_of.
  void rebuild_layers(int first, int end);
  /// The wall loops and lines of the layers from `first` on, just designed (design_layers).
  void build_layers_from(int first);
  /// Rounds the path's corners whose arcs stay allowed (round_corners), `only` those flagged.
  void round_allowed_corners(TipPath* path, const std::vector<char>* only = nullptr) const;
  LayerPathOptions path_options() const;
  /// A point through which two straight pieces join p and q clear of everything, if any.
  std::optional<Eigen::Vector3d> clear_via(const Eigen::Vector3d& p, const Eigen::Vector3d& q,
                                           double step) const;
  /// Replaces the path's joins that leave the safe part; returns, per point, whether it was
  /// found clear (push_inside then skips it).
  std::vector<char> replace_bad_joins(TipPath* path) const;
  /// Pushes the paths' points off the lens cone and inside the wall and smooths the kinks the
  /// moves leave (every path's points on threads), those in `repaired` (per path, [first, end)
  /// of its points); returns how many moved.
  int push_inside(const std::vector<TipPath*>& paths,
                  const std::vector<std::vector<char>>& known_clear,
                  const std::vector<std::pair<size_t, size_t>>& repaired) const;

  SystemConfig config_;
  RobotModel robot_;
  LensCone cone_;       // the real cone (instrument radius)
  LensCone path_cone_;  // inflated by the lines' lens clearance
  ConeOutline outline_;
  bool have_frame_ = false;
  PolarFrame frame_;
  std::vector<std::pair<double, double>> lens_cut_;  // what the design need not cover
  std::unique_ptr<ModelGeometry> geometry_;
  std::unique_ptr<BoundaryFinder> finder_, cover_finder_;
  std::function<double(const Eigen::Vector3d&)> line_check_;
  CoverageDesign design_;
  bool measure_line_shares_ = false;
  bool thesis_layout_ = false;
  std::vector<PlannedLayer> layers_;
  int refresh_cursor_ = 0;
  int refresh_from_ = -1;     // the first layer of the pending refresh, -1 none
  int refresh_near_end_ = 0;  // ... and the end of the near layers it rebuilds first
  NearPart left_;             // the last near part: what it left to the pending refresh
  double bottom_mm_ = 0.0;
  double design_bottom_mm_ = 0.0;  // bottom_mm_ when the layers were last designed
  int redesigns_ = 0;
  long long pushed_points_ = 0;
  double last_plan_ms_ = 0.0;
};

}  // namespace vitreo::planner
