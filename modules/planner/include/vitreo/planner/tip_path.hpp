#pragma once
// A geometric tip path: a dense polyline in the RCM frame with what each stretch is for.

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

namespace vitreo::planner {

enum class PathKind : uint8_t {
  kLine = 0,   // a ring or arc of a layer (the outer line included)
  kConnector,  // a smooth join inside a layer (lane change, U-turn, corner)
  kTransfer,   // between layers, or to a tour checkpoint
  kTour,       // cleanup tour leg
  kRetreat,    // withdrawal to the trocar
};

struct PathPoint {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  int32_t layer = -1;  // layer index (-1 outside the layers)
  PathKind kind = PathKind::kLine;
};

/// Points, with cumulative arc length.
class TipPath {
 public:
  void append(const Eigen::Vector3d& p, int32_t layer, PathKind kind);
  /// Appends another path, dropping its first point if it repeats our last one.
  void append(const TipPath& other);
  void clear() {
    points_.clear();
    arc_mm_.clear();
  }

  size_t size() const { return points_.size(); }
  bool empty() const { return points_.empty(); }
  const PathPoint& operator[](size_t i) const { return points_[i]; }
  const std::vector<PathPoint>& points() const { return points_; }
  double arc_mm(size_t i) const { return arc_mm_[i]; }
  double length_mm() const { return arc_mm_.empty() ? 0.0 : arc_mm_.back(); }
  const Eigen::Vector3d& back() const { return points_.back().p; }
  /// The point at arc length s (linear between points) and the index of its segment.
  Eigen::Vector3d at(double s_mm, size_t* segment = nullptr) const;
  /// Index of the first point at or after arc length s.
  size_t index_at(double s_mm) const;
  /// Arc lengths of the first and last points of `layer`; first > last where it has none.
  std::pair<double, double> layer_span_mm(int32_t layer) const;
  /// Arc length of the first point of `layer` after the transfer into it; -1 where it has none.
  /// (A transfer changes its length and shape from model to model; the layer's lines start at a
  /// point the re-plans keep.)
  double layer_lines_start_mm(int32_t layer) const;

 private:
  std::vector<PathPoint> points_;
  std::vector<double> arc_mm_;
};

/// Where p lies on `path` about the arc length expected_mm, between lo_mm and hi_mm. The
/// segment whose point nearest p minimises its squared distance from p [mm^2] plus
/// ((s - expected_mm) / arc_mm_per_off_mm)^2 picks the stretch (arc_mm_per_off_mm along the
/// path weigh as much as 1 mm off it); the result is the arc length of the point nearest p on
/// that stretch (from there, segment by segment while the distance falls). A point on the path
/// (within 1 nm) is located exactly: of its places, the one nearest expected_mm. expected_mm,
/// clamped to the path, where no segment is in range.
double locate_on_path(const TipPath& path, const Eigen::Vector3d& p, double expected_mm,
                      double lo_mm, double hi_mm, double arc_mm_per_off_mm);

/// Cubic Hermite connector from a (leaving along unit ta) to b (arriving along unit tb), with
/// tangent magnitudes `scale` times |b - a|, sampled about every step_mm (ends excluded).
std::vector<Eigen::Vector3d> hermite_connector(const Eigen::Vector3d& a, const Eigen::Vector3d& ta,
                                               const Eigen::Vector3d& b, const Eigen::Vector3d& tb,
                                               double scale, double step_mm);

/// Options of round_corners.
struct CornerRounding {
  double from_rad = 0.30;    // vertices that turn more than this are rounded (the timing stops at
                             // turns over about 0.35 rad) ...
  double up_to_rad = 2.0;    // ... and less than this (a reversal stays a stop)
  double max_cut_mm = 0.01;  // how far the arc may pass from the vertex
  double leg_share = 0.45;   // how much of each leg the arc may take
  double step_rad = 0.1;     // the arc's turn between consecutive points, at most
};

/// Rounds the sharp vertices of the path: each becomes a quadratic Bezier arc from a point on
/// the leg before it to one on the leg after it (through the vertex's control point, so its
/// tangent is continuous with both legs), sampled so that no point turns by more than step_rad.
/// A vertex whose neighbours share its distance from the origin (a shell) keeps its arc on that
/// shell. A vertex keeps its corner if any point of its arc is not allowed. With `only` (one
/// flag per point of the path), only the flagged vertices are considered: the others are
/// already rounded or were kept. Returns the number of vertices rounded.
int round_corners(TipPath* path, const CornerRounding& options,
                  const std::function<bool(const Eigen::Vector3d&)>& allowed,
                  const std::vector<char>* only = nullptr);

}  // namespace vitreo::planner
