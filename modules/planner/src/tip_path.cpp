#include "vitreo/planner/tip_path.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace vitreo::planner {

void TipPath::append(const Eigen::Vector3d& p, int32_t layer, PathKind kind) {
  const double s = points_.empty() ? 0.0 : arc_mm_.back() + (p - points_.back().p).norm();
  points_.push_back({p, layer, kind});
  arc_mm_.push_back(s);
}

void TipPath::append(const TipPath& other) {
  for (size_t i = 0; i < other.size(); ++i) {
    if (i == 0 && !points_.empty() && (other[0].p - points_.back().p).norm() < 1e-9) continue;
    append(other[i].p, other[i].layer, other[i].kind);
  }
}

size_t TipPath::index_at(double s) const {
  const auto it = std::lower_bound(arc_mm_.begin(), arc_mm_.end(), s);
  return std::min(static_cast<size_t>(it - arc_mm_.begin()),
                  points_.empty() ? 0 : points_.size() - 1);
}

std::pair<double, double> TipPath::layer_span_mm(int32_t layer) const {
  std::pair<double, double> span{std::numeric_limits<double>::infinity(),
                                 -std::numeric_limits<double>::infinity()};
  for (size_t i = 0; i < points_.size(); ++i) {
    if (points_[i].layer != layer) continue;
    span.first = std::min(span.first, arc_mm_[i]);
    span.second = std::max(span.second, arc_mm_[i]);
  }
  return span;
}

double locate_on_path(const TipPath& path, const Eigen::Vector3d& p, double expected_mm,
                      double lo_mm, double hi_mm, double arc_mm_per_off_mm) {
  auto in_range = [&](size_t i) {
    return i + 1 < path.size() && path.arc_mm(i + 1) >= lo_mm && path.arc_mm(i) <= hi_mm;
  };
  // Segment i's point nearest p: its arc length and squared distance.
  auto nearest = [&](size_t i) {
    const Eigen::Vector3d a = path[i].p, b = path[i + 1].p;
    const double len2 = (b - a).squaredNorm();
    const double t = len2 > 0.0 ? std::clamp((p - a).dot(b - a) / len2, 0.0, 1.0) : 0.0;
    return std::make_pair(path.arc_mm(i) + t * (path.arc_mm(i + 1) - path.arc_mm(i)),
                          (a + t * (b - a) - p).squaredNorm());
  };
  constexpr double kOnPathMm2 = 1e-12;  // (1 nm)^2
  double best = std::numeric_limits<double>::infinity();
  double best_on_path = std::numeric_limits<double>::infinity();  // |s - expected_mm|
  size_t best_i = path.size();
  double on_path_s = -1.0;
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    if (!in_range(i)) continue;
    const auto [s, d2] = nearest(i);
    const double along = (s - expected_mm) / arc_mm_per_off_mm;
    if (d2 + along * along < best) {
      best = d2 + along * along;
      best_i = i;
    }
    if (d2 <= kOnPathMm2 && std::abs(s - expected_mm) < best_on_path) {
      best_on_path = std::abs(s - expected_mm);
      on_path_s = s;
    }
  }
  if (on_path_s >= 0.0) return on_path_s;
  if (best_i == path.size()) return std::clamp(expected_mm, 0.0, path.length_mm());
  // The arc term picks the stretch; the point on it is the nearest one.
  for (bool moved = true; moved;) {
    moved = false;
    for (const size_t j : {best_i - 1, best_i + 1}) {
      if (j < path.size() && in_range(j) && nearest(j).second < nearest(best_i).second) {
        best_i = j;
        moved = true;
        break;
      }
    }
  }
  return nearest(best_i).first;
}

double TipPath::layer_lines_start_mm(int32_t layer) const {
  for (size_t i = 0; i < points_.size(); ++i) {
    if (points_[i].layer == layer && points_[i].kind != PathKind::kTransfer) return arc_mm_[i];
  }
  return -1.0;
}

Eigen::Vector3d TipPath::at(double s, size_t* segment) const {
  if (points_.empty()) return Eigen::Vector3d::Zero();
  if (s <= 0.0 || points_.size() == 1) {
    if (segment) *segment = 0;
    return points_.front().p;
  }
  if (s >= arc_mm_.back()) {
    if (segment) *segment = points_.size() - 2;
    return points_.back().p;
  }
  size_t i = index_at(s);
  if (i == 0) i = 1;
  const double len = arc_mm_[i] - arc_mm_[i - 1];
  const double t = len > 0.0 ? (s - arc_mm_[i - 1]) / len : 0.0;
  if (segment) *segment = i - 1;
  return (1.0 - t) * points_[i - 1].p + t * points_[i].p;
}

std::vector<Eigen::Vector3d> hermite_connector(const Eigen::Vector3d& a, const Eigen::Vector3d& ta,
                                               const Eigen::Vector3d& b, const Eigen::Vector3d& tb,
                                               double scale, double step_mm) {
  const double chord = (b - a).norm();
  const double m = scale * chord;
  // Length estimate for the sampling: chord plus the tangents' reach.
  const double length = chord + 0.5 * m;
  const int n = std::max(2, static_cast<int>(std::ceil(length / step_mm)));
  std::vector<Eigen::Vector3d> out;
  for (int i = 1; i < n; ++i) {
    const double t = static_cast<double>(i) / n;
    const double t2 = t * t, t3 = t2 * t;
    const double h00 = 2 * t3 - 3 * t2 + 1, h10 = t3 - 2 * t2 + t, h01 = -2 * t3 + 3 * t2,
                 h11 = t3 - t2;
    out.push_back(h00 * a + h10 * m * ta + h01 * b + h11 * m * tb);
  }
  return out;
}

int round_corners(TipPath* path, const CornerRounding& options,
                  const std::function<bool(const Eigen::Vector3d&)>& allowed,
                  const std::vector<char>* only) {
  std::vector<char> considered;
  {  // Repeated points have no direction to round from.
    TipPath distinct;
    for (size_t i = 0; i < path->size(); ++i) {
      const PathPoint& q = (*path)[i];
      if (distinct.empty() || (q.p - distinct.back()).norm() > 1e-9) {
        distinct.append(q.p, q.layer, q.kind);
        considered.push_back(only ? (*only)[i] : 1);
      }
    }
    *path = std::move(distinct);
  }
  if (path->size() < 3) return 0;
  TipPath out;
  out.append((*path)[0].p, (*path)[0].layer, (*path)[0].kind);
  std::vector<Eigen::Vector3d> arc;
  int rounded = 0;
  for (size_t i = 1; i + 1 < path->size(); ++i) {
    const PathPoint& vertex = (*path)[i];
    const Eigen::Vector3d a = (*path)[i - 1].p, v = vertex.p, b = (*path)[i + 1].p;
    const double h0 = (v - a).norm(), h1 = (b - v).norm();
    arc.clear();
    if (considered[i] && h0 > 1e-9 && h1 > 1e-9) {
      const Eigen::Vector3d u0 = (v - a) / h0, u1 = (b - v) / h1;
      const double turn = std::acos(std::clamp(u0.dot(u1), -1.0, 1.0));
      if (turn > options.from_rad && turn < options.up_to_rad) {
        // The arc's middle passes 0.5 L sin(turn / 2) from the vertex, L the length it takes
        // of each leg.
        const double leg = std::min(options.leg_share * std::min(h0, h1),
                                    2.0 * options.max_cut_mm / std::sin(0.5 * turn));
        const Eigen::Vector3d p0 = v - leg * u0, p1 = v + leg * u1;
        const double depth = v.norm();
        const bool on_shell =
            std::abs(a.norm() - depth) < 1e-6 && std::abs(b.norm() - depth) < 1e-6;
        // The tangent turns fastest at the middle, 2 tan(turn / 2) per unit of the parameter.
        const int pieces =
            std::max(2, static_cast<int>(std::ceil(2.0 * std::tan(0.5 * turn) / options.step_rad)));
        for (int k = 0; k <= pieces; ++k) {
          const double t = static_cast<double>(k) / pieces;
          Eigen::Vector3d x = (1 - t) * (1 - t) * p0 + 2 * t * (1 - t) * v + t * t * p1;
          if (on_shell) x *= depth / x.norm();
          // The ends lie on the legs, which the path passes anyway.
          if (k > 0 && k < pieces && !allowed(x)) {
            arc.clear();
            break;
          }
          arc.push_back(x);
        }
      }
    }
    if (arc.empty()) {
      out.append(v, vertex.layer, vertex.kind);
      continue;
    }
    for (const Eigen::Vector3d& x : arc) out.append(x, vertex.layer, vertex.kind);
    ++rounded;
  }
  const PathPoint& last = (*path)[path->size() - 1];
  out.append(last.p, last.layer, last.kind);
  *path = std::move(out);
  return rounded;
}

}  // namespace vitreo::planner
