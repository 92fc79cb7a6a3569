#pragma once
// The path of one layer: its outer line, the interior rings offset inwards from it, joined
// into one smooth path (docs/planner.md, "Filling a layer").
//
// On the shell of depth z, in polar coordinates (alpha, theta) about c, the outer line is
// alpha = rho(theta) (periodic interpolation of the root-found headings) and ring k is the outer
// line scaled towards c, alpha_k = lambda_k rho(theta), lambda_k from the covering design at the
// cap's widest heading: exactly the designed ring there, closer together elsewhere, and rings
// never cross.
//  - Where the lens cone (inflated by a clearance) cuts a ring, the ring opens into an arc that
//    stops a turn clearance short of the cone; consecutive arcs are joined by U-turns at
//    alternate ends (they go around the far side of the eye and back, never across the cone).
//  - Complete rings are joined by lane changes: over the last `lane_change_mm` of a ring the
//    path blends into the next ring (a short S-curve), so the layer spirals inwards without
//    stopping.
//  - The outer loop goes round the layer's free part: the outer line scaled by the design's
//    outermost fraction (1 where the design runs the outer line itself) and, where the cone
//    cuts it, the part of the cone's outline inside that, with rounded corners.
//  - Extra loops at other depths (wall rings of the layer design) are traversed next to the
//    outer loop.
// Joins are cubic Hermite curves with the tangents of the pieces they join: the path's tangent
// is continuous and its curvature bounded. A layer is built from the wall inwards and reversed
// for layers that run outwards.

#include <vector>

#include "vitreo/core/lens_cone.hpp"
#include "vitreo/planner/layer_boundary.hpp"
#include "vitreo/planner/tip_path.hpp"

namespace vitreo::planner {

/// The outer line of one depth, alpha(theta), from uniformly spaced headings.
struct ShellOutline {
  double depth_mm = 0.0;
  std::vector<double> alpha_rad;  // at theta_j = 2 pi j / n; < 0 where c is not feasible
  /// Periodic Catmull-Rom interpolation, kept between the two samples it lies between.
  double at(double theta) const;
  /// The outline scaled towards c by `fraction` (where c is feasible).
  ShellOutline scaled(double fraction) const;
  static ShellOutline from_boundary(const LayerBoundary& boundary);
};

/// The outline of the lens cone on the direction sphere: unit directions on its boundary,
/// ordered by the angle about the lens centre's direction (closed curve, not repeated).
class ConeOutline {
 public:
  ConeOutline(const LensCone& cone, int samples);
  const std::vector<Eigen::Vector3d>& directions() const { return directions_; }

 private:
  std::vector<Eigen::Vector3d> directions_;
};

struct LayerSpec {
  int index = 0;
  ShellOutline outer;           // the layer's outer line
  double outer_fraction = 1.0;  // the outer loop's fraction of it
  /// Interior rings as fractions lambda of the outer line (alpha = lambda rho(theta)), from the
  /// wall inwards (decreasing, below outer_fraction).
  std::vector<double> ring_fractions;
  bool centre = false;  // the layer ends (or starts) at the centre direction
  // Orientation of the loops (so that consecutive layers join at the wall without turning
  // back): a loop cut by the lens cone starts at an end of its outer line, along the cone
  // outline first or along the outer line first; a complete loop turns this way (+-1).
  bool cone_first = false;
  double loop_direction = 1.0;
  std::vector<ShellOutline> wall_loops;  // extra loops at the wall, in traversal order
};

struct LayerPathOptions {
  double step_mm = 0.2;            // spacing of the path's points
  double turn_clearance_mm = 0.9;  // arcs stop this far from the cone before turning
  double lane_change_mm = 4.0;     // length of a lane change between complete rings
  double corner_trim_mm = 0.5;     // corners of the outer loop are rounded from this far
  double min_alpha_mm = 0.3;       // ring points closer than this to the axis are dropped
  double min_arc_mm = 0.8;         // shorter arcs are dropped
};

/// The path of one layer, from the wall inwards (or reversed if !inward). `path_cone` is the
/// lens cone inflated by the path's clearance; `outline` is its outline.
TipPath build_layer_path(const PolarFrame& frame, const LensCone& path_cone,
                         const ConeOutline& outline, const LayerSpec& spec, bool inward,
                         const LayerPathOptions& options);

}  // namespace vitreo::planner
