#include "vitreo/planner/layer_path.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace vitreo::planner {
namespace {

constexpr double kTwoPi = 2.0 * M_PI;

double wrap(double theta) {
  theta = std::fmod(theta, kTwoPi);
  return theta < 0.0 ? theta + kTwoPi : theta;
}

// A piece of the layer: points in traversal order.
struct Piece {
  std::vector<Eigen::Vector3d> points;
  Eigen::Vector3d start_tangent() const {
    return points.size() < 2 ? Eigen::Vector3d::UnitX()
                             : Eigen::Vector3d((points[1] - points[0]).normalized());
  }
  Eigen::Vector3d end_tangent() const {
    const size_t n = points.size();
    return n < 2 ? Eigen::Vector3d::UnitX()
                 : Eigen::Vector3d((points[n - 1] - points[n - 2]).normalized());
  }
  double length() const {
    double l = 0.0;
    for (size_t i = 1; i < points.size(); ++i) l += (points[i] - points[i - 1]).norm();
    return l;
  }
  void reverse() { std::reverse(points.begin(), points.end()); }
  // Drops points within `trim` of the start / end (keeps at least two).
  void trim_start(double trim) {
    double l = 0.0;
    size_t k = 0;
    while (k + 2 < points.size() && l < trim) {
      l += (points[k + 1] - points[k]).norm();
      ++k;
    }
    points.erase(points.begin(), points.begin() + static_cast<long>(k));
  }
  void trim_end(double trim) {
    reverse();
    trim_start(trim);
    reverse();
  }
};

// Ring k of a shell: the outer line scaled towards c, alpha(theta) = lambda rho(theta): where
// the cap is widest it is the design's ring, elsewhere closer to its neighbours, and rings never
// cross the centre or each other.
struct Ring {
  const ShellOutline* outer;
  const PolarFrame* frame;
  double scale = 1.0;
  Ring(const ShellOutline* o, const PolarFrame* f, double fraction)
      : outer(o), frame(f), scale(fraction) {}
  double alpha(double theta) const { return outer->at(theta) * scale; }
  Eigen::Vector3d point(double theta) const {
    return outer->depth_mm * frame->direction(alpha(theta), theta);
  }
};

// Samples a ring from theta0 over `span` (signed) radians (their headings into `thetas`).
Piece sample_ring(const Ring& ring, double theta0, double span, double step_mm,
                  std::vector<double>* thetas = nullptr) {
  Piece piece;
  const double z = ring.outer->depth_mm;
  double theta = theta0;
  const double end = theta0 + span;
  const double dir = span >= 0.0 ? 1.0 : -1.0;
  piece.points.push_back(ring.point(theta));
  if (thetas) thetas->push_back(theta);
  while (dir * (end - theta) > 1e-12) {
    const double radius = std::max(z * std::sin(std::max(ring.alpha(theta), 1e-3)), 1e-3);
    // At most step_mm apart, and at most 0.05 rad to follow the outline's detail, but never
    // closer than half a step: on a small ring that detail is scaled down, and points ~20 um
    // apart would turn its interpolation kinks into sharp corners.
    const double d = std::min(step_mm / radius, std::max(0.05, 0.5 * step_mm / radius));
    theta = dir > 0 ? std::min(end, theta + d) : std::max(end, theta - d);
    piece.points.push_back(ring.point(theta));
    if (thetas) thetas->push_back(theta);
  }
  return piece;
}

// An arc of the outer line (from theta0 over `span`) drawn in towards c to `fraction` of it,
// except over `blend_mm` at each end, where it returns to the outer line (a raised cosine).
Piece sample_blended_arc(const Ring& outer_line, double theta0, double span, double fraction,
                         double blend_mm, double step_mm) {
  std::vector<double> thetas;
  Piece piece = sample_ring(outer_line, theta0, span, step_mm, &thetas);
  std::vector<double> along(piece.points.size(), 0.0);
  for (size_t i = 1; i < piece.points.size(); ++i)
    along[i] = along[i - 1] + (piece.points[i] - piece.points[i - 1]).norm();
  const double total = along.back();
  for (size_t i = 0; i < piece.points.size(); ++i) {
    const double from_end = std::min(along[i], total - along[i]);
    const double w =
        from_end >= blend_mm ? 0.0 : 0.5 * (1.0 + std::cos(M_PI * from_end / blend_mm));
    const double g = fraction + (1.0 - fraction) * w;
    piece.points[i] = outer_line.outer->depth_mm *
                      outer_line.frame->direction(g * outer_line.alpha(thetas[i]), thetas[i]);
  }
  return piece;
}

// Free runs of a ring (headings where it exists and the path cone does not block it), eroded
// by `clearance_mm` along the ring. Returns runs as (start, span > 0); a full ring as (0, 2 pi).
std::vector<std::pair<double, double>> free_runs(const Ring& ring, const LensCone& cone,
                                                 double clearance_mm, double min_alpha_mm) {
  constexpr int kSamples = 1440;
  // The samples' headings are the same for every ring: their cosines and sines once.
  static const std::vector<std::pair<double, double>> kCosSin = [] {
    std::vector<std::pair<double, double>> out(kSamples);
    for (int i = 0; i < kSamples; ++i) {
      const double theta = kTwoPi * i / kSamples;
      out[static_cast<size_t>(i)] = {std::cos(theta), std::sin(theta)};
    }
    return out;
  }();
  const double z = ring.outer->depth_mm;
  std::vector<char> ok(kSamples);
  double mean_radius = 0.0;
  for (int i = 0; i < kSamples; ++i) {
    const double theta = kTwoPi * i / kSamples;
    const double a = ring.alpha(theta);
    const auto [cos_theta, sin_theta] = kCosSin[static_cast<size_t>(i)];
    ok[static_cast<size_t>(i)] =
        a * z >= min_alpha_mm && !cone.blocks(ring.frame->direction(a, cos_theta, sin_theta));
    mean_radius += z * std::sin(std::max(a, 0.0)) / kSamples;
  }
  if (std::all_of(ok.begin(), ok.end(), [](char c) { return c != 0; })) return {{0.0, kTwoPi}};
  // Erode blocked stretches by the clearance (in samples, from the ring's mean radius).
  const int erode =
      mean_radius > 0.0
          ? std::max(0, static_cast<int>(std::min<double>(
                            kSamples, std::ceil(clearance_mm / (mean_radius * kTwoPi / kSamples)))))
          : kSamples;
  // A sample survives if no blocked sample lies within `erode` samples of it, either way
  // round: the distance to the nearest blocked sample in two sweeps each way (twice round the
  // ring, so that the seam is crossed), linear in the samples.
  std::vector<int> gap(kSamples, kSamples);
  for (int pass = 0, last = -kSamples; pass < 2 * kSamples; ++pass) {
    const int i = pass % kSamples;
    if (!ok[static_cast<size_t>(i)]) last = pass;
    gap[static_cast<size_t>(i)] = std::min(gap[static_cast<size_t>(i)], pass - last);
  }
  for (int pass = 2 * kSamples - 1, last = 3 * kSamples; pass >= 0; --pass) {
    const int i = pass % kSamples;
    if (!ok[static_cast<size_t>(i)]) last = pass;
    gap[static_cast<size_t>(i)] = std::min(gap[static_cast<size_t>(i)], last - pass);
  }
  std::vector<char> eroded(kSamples);
  for (int i = 0; i < kSamples; ++i)
    eroded[static_cast<size_t>(i)] = gap[static_cast<size_t>(i)] > erode;
  std::vector<std::pair<double, double>> runs;
  int first_blocked = -1;
  for (int i = 0; i < kSamples; ++i) {
    if (!eroded[static_cast<size_t>(i)]) {
      first_blocked = i;
      break;
    }
  }
  if (first_blocked < 0) return {{0.0, kTwoPi}};
  for (int k = 1; k <= kSamples; ++k) {
    const int i = (first_blocked + k) % kSamples;
    if (!eroded[static_cast<size_t>(i)]) continue;
    int len = 0;
    while (len < kSamples && eroded[static_cast<size_t>((i + len) % kSamples)]) ++len;
    runs.emplace_back(kTwoPi * i / kSamples, kTwoPi * (len - 1) / kSamples);
    k += len;
  }
  return runs;
}

// The longest of a ring's free runs (start, span); runs must not be empty.
std::pair<double, double> longest_run(const std::vector<std::pair<double, double>>& runs) {
  return *std::max_element(runs.begin(), runs.end(),
                           [](const auto& x, const auto& y) { return x.second < y.second; });
}

// The part of the cone outline inside the shell's outer line, as a piece on the shell (one
// contiguous run; the longest if the outline wanders in and out).
Piece cone_piece(const PolarFrame& frame, const ConeOutline& outline, const ShellOutline& outer,
                 double step_mm, bool* closed) {
  const auto& dirs = outline.directions();
  const size_t n = dirs.size();
  std::vector<char> inside(n);
  for (size_t i = 0; i < n; ++i) {
    double a, t;
    frame.to_polar(dirs[i], &a, &t);
    inside[i] = a < outer.at(wrap(t));
  }
  Piece piece;
  *closed = std::all_of(inside.begin(), inside.end(), [](char c) { return c != 0; });
  size_t best_start = 0, best_len = 0;
  if (*closed) {
    best_len = n + 1;
  } else {
    for (size_t i = 0; i < n; ++i) {
      if (!inside[i] || inside[(i + n - 1) % n]) continue;  // run starts here
      size_t len = 0;
      while (len < n && inside[(i + len) % n]) ++len;
      if (len > best_len) {
        best_len = len;
        best_start = i;
      }
    }
  }
  for (size_t k = 0; k < best_len; ++k) {
    const Eigen::Vector3d p = outer.depth_mm * dirs[(best_start + k) % n];
    // Densify long outline steps.
    if (!piece.points.empty()) {
      const Eigen::Vector3d q = piece.points.back();
      const int sub = static_cast<int>(std::ceil((p - q).norm() / step_mm));
      for (int s = 1; s < sub; ++s) {
        const Eigen::Vector3d m = q + (p - q) * (static_cast<double>(s) / sub);
        piece.points.push_back(outer.depth_mm * m.normalized());
      }
    }
    piece.points.push_back(p);
  }
  return piece;
}

// Accumulates pieces and the joins between them.
class Assembler {
 public:
  Assembler(double depth, double step) : depth_(depth), step_(step) {}
  bool empty() const { return points_.empty(); }
  const Eigen::Vector3d& last() const { return points_.back(); }
  // The direction of the last step that has a length (a repeated point has none).
  Eigen::Vector3d last_tangent() const {
    for (size_t k = points_.size(); k >= 2; --k) {
      const Eigen::Vector3d step = points_[k - 1] - points_[k - 2];
      if (step.norm() > 1e-9) return step.normalized();
    }
    return Eigen::Vector3d::UnitX();
  }
  // Joins the piece with a Hermite connector (on the shell if `on_shell`) and appends it.
  void add(const Piece& piece, double scale = 1.0, bool on_shell = true) {
    if (piece.points.empty()) return;
    if (!points_.empty()) {
      const Eigen::Vector3d a = points_.back(), b = piece.points.front();
      if ((b - a).norm() > 1e-6) {
        for (Eigen::Vector3d p :
             hermite_connector(a, last_tangent(), b, piece.start_tangent(), scale, step_)) {
          if (on_shell) p = depth_ * p.normalized();
          points_.push_back(p);
          kinds_.push_back(PathKind::kConnector);
        }
      }
    }
    for (size_t i = 0; i < piece.points.size(); ++i) {
      if (i == 0 && !points_.empty() && (piece.points[0] - points_.back()).norm() < 1e-9) continue;
      points_.push_back(piece.points[i]);
      kinds_.push_back(PathKind::kLine);
    }
  }
  void add_point(const Eigen::Vector3d& p, double scale, bool on_shell) {
    Piece piece;
    piece.points = {p};
    if (!points_.empty()) {
      // Arrive along the chord.
      piece.points.insert(piece.points.begin(), p - 1e-3 * (p - points_.back()).normalized());
    }
    add(piece, scale, on_shell);
  }
  TipPath finish(int layer, bool reverse) {
    TipPath out;
    if (reverse) {
      for (size_t i = points_.size(); i-- > 0;) out.append(points_[i], layer, kinds_[i]);
    } else {
      for (size_t i = 0; i < points_.size(); ++i) out.append(points_[i], layer, kinds_[i]);
    }
    return out;
  }

 private:
  double depth_, step_;
  std::vector<Eigen::Vector3d> points_;
  std::vector<PathKind> kinds_;
};

// Heading of a point in the frame, in [0, 2 pi).
double heading_of(const PolarFrame& frame, const Eigen::Vector3d& p) {
  double a, t;
  frame.to_polar(p, &a, &t);
  return wrap(t);
}

// The loop around one shell's free part: the outer line scaled by `fraction` (an arc where the
// cone cuts it) and the cone outline inside it, corners rounded. Starts at the end nearest to
// `near`. Where the cone cuts the loop, the arc returns to the outer line itself over its last
// lane change at each end, and the cone outline runs out to it: the cleaning sphere must reach
// into the corner between the wall and the cone, which neither a scaled arc's end nor the next
// ring's turn reaches (with the loop inside the outer line there, 0.04 % of the staphyloma's
// working volume was left in those corners).
std::vector<Piece> boundary_loop(const PolarFrame& frame, const LensCone& cone,
                                 const ConeOutline& outline, const ShellOutline& outer,
                                 double fraction, const Eigen::Vector3d& near, bool have_near,
                                 bool cone_first, double direction, const LayerPathOptions& o) {
  const ShellOutline scaled = outer.scaled(fraction);
  const Ring wall(&scaled, &frame, 1.0);
  const auto runs = free_runs(wall, cone, 0.0, o.min_alpha_mm);
  bool cone_closed = false;
  Piece cone_part = cone_piece(frame, outline, scaled, o.step_mm, &cone_closed);
  std::vector<Piece> loop;
  if (runs.empty()) return loop;
  if (runs.size() == 1 && runs[0].second >= kTwoPi - 1e-9) {
    // Complete outer line; the cone (if inside) is a separate closed loop.
    const double start = have_near ? heading_of(frame, near) : M_PI;
    loop.push_back(sample_ring(wall, start, direction * kTwoPi, o.step_mm));
    // (A closed cone piece already ends on its first point.)
    if (cone_closed && cone_part.points.size() > 2) loop.push_back(cone_part);
    return loop;
  }
  // The longest free run of the outer line (from its first end E1 to E2), then the cone outline
  // back to E1; cone first: the same loop the other way round.
  const auto longest = longest_run(runs);
  Piece arc = sample_ring(wall, longest.first, longest.second, o.step_mm);
  if (fraction < 1.0) {
    const Ring outer_line(&outer, &frame, 1.0);
    const auto outer_runs = free_runs(outer_line, cone, 0.0, o.min_alpha_mm);
    bool closed_in_outer = false;
    Piece to_outer = cone_piece(frame, outline, outer, o.step_mm, &closed_in_outer);
    if (!outer_runs.empty() && outer_runs[0].second < kTwoPi - 1e-9 && !closed_in_outer &&
        to_outer.points.size() >= 2) {
      const auto run = longest_run(outer_runs);
      arc = sample_blended_arc(outer_line, run.first, run.second, fraction, o.lane_change_mm,
                               o.step_mm);
      cone_part = std::move(to_outer);
    }
  }
  if (cone_part.points.size() < 2) {
    loop.push_back(arc);
    return loop;
  }
  // Orient the cone part from the arc's end back to its start.
  if ((cone_part.points.front() - arc.points.back()).norm() >
      (cone_part.points.back() - arc.points.back()).norm()) {
    cone_part.reverse();
  }
  Piece stub = arc;  // just past E1, to round the closing corner too
  stub.trim_start(o.corner_trim_mm);
  arc.trim_end(o.corner_trim_mm);
  cone_part.trim_start(o.corner_trim_mm);
  cone_part.trim_end(o.corner_trim_mm);
  if (cone_first) {
    // From E1 along the cone outline to E2, back along the outer line to E1 (the loop is
    // entered at E1's corner, from the layer above).
    cone_part.reverse();
    arc.reverse();
    loop.push_back(cone_part);
    loop.push_back(arc);
    return loop;
  }
  loop.push_back(arc);
  loop.push_back(cone_part);
  loop.push_back(Piece{{stub.points[0], stub.points[1]}});
  return loop;
}

}  // namespace

double ShellOutline::at(double theta) const {
  const int n = static_cast<int>(alpha_rad.size());
  if (n == 0) return -1.0;
  const double u = wrap(theta) / kTwoPi * n;
  const double cell = std::floor(u);
  int i = static_cast<int>(cell);
  if (i >= n) i -= n;  // u rounded up to n
  const double t = u - cell;
  // Round the ring from k in [-1, n + 1] (the samples next to i): integer divisions made most
  // of this function's cost, which the free runs' 1440 samples per ring pay.
  auto a = [&](int k) {
    if (k < 0) k += n;
    if (k >= n) k -= n;
    if (k >= n) k %= n;  // n = 1
    return alpha_rad[static_cast<size_t>(k)];
  };
  const double p0 = a(i - 1), p1 = a(i), p2 = a(i + 1), p3 = a(i + 2);
  if (p0 < 0 || p1 < 0 || p2 < 0 || p3 < 0) return (1 - t) * p1 + t * p2;
  const double spline = 0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t * t +
                               (-p0 + 3 * p1 - 3 * p2 + p3) * t * t * t);
  // Never beyond the two roots it lies between: next to a narrow spike of the outline (a
  // finger of the free part where the shell grazes the wall) the spline overshoots outward,
  // into the margin.
  return std::clamp(spline, std::min(p1, p2), std::max(p1, p2));
}

ShellOutline ShellOutline::scaled(double fraction) const {
  ShellOutline out = *this;
  for (double& a : out.alpha_rad) {
    if (a > 0.0) a *= fraction;
  }
  return out;
}

ShellOutline ShellOutline::from_boundary(const LayerBoundary& boundary) {
  ShellOutline out;
  out.depth_mm = boundary.depth_mm;
  out.alpha_rad = boundary.outer_alpha;
  return out;
}

ConeOutline::ConeOutline(const LensCone& cone, int samples) {
  const Eigen::Vector3d u0 = cone.centre_mm().normalized();
  const Eigen::Vector3d v1 = u0.unitOrthogonal();
  const Eigen::Vector3d v2 = u0.cross(v1);
  for (int i = 0; i < samples; ++i) {
    const double w = kTwoPi * i / samples;
    const Eigen::Vector3d t = std::cos(w) * v1 + std::sin(w) * v2;
    double lo = 0.0, hi = 0.5 * M_PI;  // blocked at lo, free at hi
    for (int k = 0; k < 50; ++k) {
      const double mid = 0.5 * (lo + hi);
      if (cone.blocks(std::cos(mid) * u0 + std::sin(mid) * t))
        lo = mid;
      else
        hi = mid;
    }
    directions_.push_back(std::cos(hi) * u0 + std::sin(hi) * t);
  }
}

TipPath build_layer_path(const PolarFrame& frame, const LensCone& path_cone,
                         const ConeOutline& outline, const LayerSpec& spec, bool inward,
                         const LayerPathOptions& o) {
  const double z = spec.outer.depth_mm;
  Assembler path(z, o.step_mm);
  // Wall loops first (other depths: joined off the shell), then the outer loop.
  for (const ShellOutline& loop_outline : spec.wall_loops) {
    const auto loop = boundary_loop(frame, path_cone, outline, loop_outline, 1.0,
                                    path.empty() ? Eigen::Vector3d::Zero() : path.last(),
                                    !path.empty(), spec.cone_first, spec.loop_direction, o);
    bool first = true;
    for (const Piece& piece : loop) {
      path.add(piece, 1.0, !first);
      first = false;
    }
  }
  {
    const bool joined = !path.empty();
    const auto loop = boundary_loop(frame, path_cone, outline, spec.outer, spec.outer_fraction,
                                    joined ? path.last() : Eigen::Vector3d::Zero(), joined,
                                    spec.cone_first, spec.loop_direction, o);
    bool first = true;
    for (const Piece& piece : loop) {
      path.add(piece, 1.0, !(first && joined));
      first = false;
    }
  }
  // Interior rings.
  double widest = 0.0;
  for (double a : spec.outer.alpha_rad) widest = std::max(widest, a);
  for (size_t k = 0; k < spec.ring_fractions.size(); ++k) {
    const Ring ring(&spec.outer, &frame, spec.ring_fractions[k]);
    const double previous = k == 0 ? spec.outer_fraction : spec.ring_fractions[k - 1];
    const double gap = (previous - spec.ring_fractions[k]) * widest * z;
    const double clearance = std::max(o.turn_clearance_mm, 0.55 * gap);
    const auto runs = free_runs(ring, path_cone, clearance, o.min_alpha_mm);
    if (runs.empty()) continue;
    if (runs.size() == 1 && runs[0].second >= kTwoPi - 1e-9) {
      // Complete ring: start where we are, keep turning the same way, leave a lane change.
      const double start = path.empty() ? M_PI : heading_of(frame, path.last());
      double dir = 1.0;
      if (!path.empty()) {
        const Eigen::Vector3d ahead = ring.point(start + 0.01) - ring.point(start);
        dir = ahead.dot(path.last_tangent()) >= 0.0 ? 1.0 : -1.0;
      }
      const double radius = std::max(z * std::sin(std::max(ring.alpha(start), 1e-3)), 1e-3);
      const double lane = std::min(o.lane_change_mm / radius, 0.5 * M_PI);
      // Begin a lane change ahead of the seam, end the ring a lane change before it.
      Piece piece = sample_ring(ring, start + dir * lane, dir * (kTwoPi - lane), o.step_mm);
      path.add(piece, 1.0, true);
      continue;
    }
    for (const auto& run : runs) {
      Piece arc = sample_ring(ring, run.first, run.second, o.step_mm);
      if (arc.length() < o.min_arc_mm) continue;
      if (!path.empty() &&
          (arc.points.back() - path.last()).norm() < (arc.points.front() - path.last()).norm()) {
        arc.reverse();
      }
      // U-turn from the previous arc: reach out by about half the gap.
      const bool u_turn = !path.empty() && path.last_tangent().dot(arc.start_tangent()) < -0.5;
      path.add(arc, u_turn ? 2.0 : 1.0, true);
    }
  }
  if (spec.centre) path.add_point(z * frame.centre, 1.0, true);
  return path.finish(spec.index, !inward);
}

}  // namespace vitreo::planner
