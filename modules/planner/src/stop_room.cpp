#include "vitreo/planner/stop_room.hpp"

#include <algorithm>
#include <bitset>
#include <cstdint>
#include <limits>
#include <numeric>

#include "vitreo/core/parallel.hpp"
#include "vitreo/planner/timing.hpp"

namespace vitreo::planner {

namespace {

constexpr int kPieces = 16;  // the full stop's line is bounded from samples k / kPieces along it
// Increasing: the bound only falls and the need only grows as the stop gets longer.
constexpr double kSpeedShares[] = {0.05, 0.1, 0.2, 0.3, 0.4, 0.55, 0.7, 0.85};

// The clearances known at a stop line's samples k / kPieces: queried, or bounded from below.
struct LineSamples {
  uint32_t known = 0, queried = 0;  // bit k: clearance_mm[k] is a lower bound / exact
  JointVector at[kPieces + 1];
  double clearance_mm[kPieces + 1];
  bool known_at(int k) const { return known & (1u << k); }
  bool queried_at(int k) const { return queried & (1u << k); }
};

// The stop line from full speed at one point, its clearance queried where a bound needs it. The
// line of the point before lies close by (the path's points are about 0.2 mm apart), and the
// clearance is 1-Lipschitz in the tip's position, so its clearance at sample k less the tip's
// travel from there bounds this line's at k: a span settled on such bounds needs no query, and
// one that is not is decided again on queried values, so the caps are those of queries alone.
class StopLine {
 public:
  StopLine(const safety::SafetyCheck& check, const JointVector& from, const JointVector& to,
           const LineSamples& before)
      : check_(check),
        from_(from),
        to_(to),
        full_mm_(safety::tip_travel_bound_mm(from, to)),
        before_(before) {}

  double full_mm() const { return full_mm_; }
  const LineSamples& samples() const { return samples_; }
  /// The joints a share t of the way along the line.
  JointVector at(double t) const {
    JointVector q;
    for (size_t u = 0; u < q.size(); ++u) q[u] = from_[u] + t * (to_[u] - from_[u]);
    return q;
  }

  /// Whether the clearance along the line's first `reach` pieces (0 < reach <= kPieces) is at
  /// least need_mm for sure: the bound on a span from its ends, halved where it does not suffice.
  bool holds(double reach, double need_mm) {
    struct Span {
      int from, to;
    };
    Span stack[2 * kPieces];
    int size = 0;
    stack[size++] = {0, kPieces};
    while (size > 0) {
      const Span span = stack[--size];
      if (span.from >= reach) continue;
      auto bound_from = [&](double c_from, double c_to) {
        double bound = safety::clearance_between_mm(
            c_from, c_to,
            safety::tip_travel_bound_mm(samples_.at[span.from], samples_.at[span.to]));
        // Up to reach only: the travel along a part of the line is at most its share of the
        // whole.
        if (span.to > reach)
          bound = std::max(bound, c_from - (reach - span.from) * full_mm_ / kPieces);
        return bound;
      };
      double bound = bound_from(lower_mm(span.from), lower_mm(span.to));
      if (bound < need_mm && !(samples_.queried_at(span.from) && samples_.queried_at(span.to)))
        bound = bound_from(clearance_mm(span.from), clearance_mm(span.to));
      if (bound >= need_mm) continue;
      if (span.to - span.from == 1) return false;
      const int mid = (span.from + span.to) / 2;
      stack[size++] = {mid, span.to};
      stack[size++] = {span.from, mid};
    }
    return true;
  }

 private:
  void place(int k) {
    if (!samples_.known_at(k)) samples_.at[k] = at(static_cast<double>(k) / kPieces);
  }
  // The clearance at sample k, queried.
  double clearance_mm(int k) {
    if (!samples_.queried_at(k)) {
      place(k);
      samples_.clearance_mm[k] = check_.tip_clearance_mm(samples_.at[k], 2.0);
      samples_.known |= 1u << k;
      samples_.queried |= 1u << k;
    }
    return samples_.clearance_mm[k];
  }
  // A lower bound of the clearance at sample k: from the line before where it knows one there.
  double lower_mm(int k) {
    if (samples_.known_at(k)) return samples_.clearance_mm[k];
    if (!before_.known_at(k)) return clearance_mm(k);
    place(k);
    samples_.clearance_mm[k] =
        before_.clearance_mm[k] - safety::tip_travel_bound_mm(before_.at[k], samples_.at[k]);
    samples_.known |= 1u << k;
    return samples_.clearance_mm[k];
  }

  const safety::SafetyCheck& check_;
  const JointVector from_, to_;
  const double full_mm_;
  const LineSamples& before_;
  LineSamples samples_;
};

}  // namespace

std::vector<double> stop_room_speed_caps(const safety::SafetyCheck& check,
                                         const std::vector<Eigen::Vector3d>& points,
                                         const std::vector<double>& arc_mm, double roll_rad,
                                         const StopRoomOptions& options, int* queries) {
  std::vector<double> cap(points.size(), std::numeric_limits<double>::infinity());
  const double f = options.stop_deceleration_fraction;
  const double vmax = options.tip_speed_mm_s;
  const double coast_s = check.config().command_coast_s;
  // What check_stop is sure to pass, and 0.01 mm because the waypoints' velocity is not exactly
  // the tangent.
  auto need = [&](double length_mm) { return check.stop_clearance_needed_mm(length_mm) + 0.01; };
  auto caps_of_run = [&](size_t first, size_t last, int* run_queries) {
    LineSamples before;  // of the last point's stop line
    for (size_t j = first; j < last; ++j) {
      const size_t a = j == 0 ? 0 : j - 1, b = std::min(points.size() - 1, j + 1);
      const double ds = arc_mm[b] - arc_mm[a];
      if (!(ds > 1e-9)) continue;
      const JointVector qa = joints_of(points[a], roll_rad), qb = joints_of(points[b], roll_rad);
      const JointVector q = joints_of(points[j], roll_rad);
      // Joint velocities at full speed along the path. The supervisor checks each setpoint's stop
      // from the end of the robot's coast on it (SafetyCheck::stop_reach): from speed
      // v = share vmax the coast covers share of the full speed's and the stop share^2 (its
      // duration and its line scale with v), both on the same joint line.
      JointVector velocity{};
      for (size_t u = 0; u < velocity.size(); ++u) velocity[u] = vmax * (qb[u] - qa[u]) / ds;
      StopLine line(check, q, check.stop_reach(q, velocity, f), before);
      const double half_stop_s = 0.5 * check.stop_duration_s(velocity, f);
      auto reached = [&](double share) {  // fraction of the full speed's line
        return share * (coast_s + share * half_stop_s) / (coast_s + half_stop_s);
      };
      // check_stop also checks the stop's end for what is not clearance: the trocar zone, the
      // lens cone, the joint limits (the joints run linearly along the line, so its end decides
      // the depth and the limits; the cone and the model's domain check_stop asks only at the
      // poses it checks, the end among them). The profile may brake through the step to the next
      // point from this point's cap, so the stop must also fit from there: the default eye's final
      // retreat, 0.1 mm out in two steps to just below the trocar's end, had a setpoint blocked
      // when its stop left the eye, first at the speed limit and then 0.035 mm before the end.
      auto ends_in_the_eye = [&](double reach) {
        const JointVector end = line.at(reach);
        JointVector end_ahead = end;
        for (size_t u = 0; u < end.size(); ++u) end_ahead[u] += qb[u] - q[u];
        return check.check_pose_except_clearance(end).ok() &&
               check.check_pose_except_clearance(end_ahead).ok();
      };
      auto fits = [&](double share) {
        const double reach = reached(share);
        return ends_in_the_eye(reach) && line.holds(reach * kPieces, need(reach * line.full_mm()));
      };
      // Most stops fit whole, even near the wall; otherwise the fastest share that fits.
      if (fits(1.0)) {
        cap[j] = vmax;
      } else {
        cap[j] = options.floor_speed_mm_s;
        for (const double share : kSpeedShares) {
          if (!fits(share)) break;
          cap[j] = share * vmax;
        }
      }
      *run_queries += static_cast<int>(std::bitset<kPieces + 1>(line.samples().queried).count());
      if (options.bound_from_line_before) before = line.samples();
    }
  };
  // Runs of consecutive points, a few per thread (their costs differ: near the wall a line takes
  // many queries): each run's first line has no line before it, and the caps are those of
  // queries alone whatever the runs.
  const int threads = std::max(1, options.threads);
  const int runs =
      threads == 1 ? 1
                   : static_cast<int>(std::min(points.size(), static_cast<size_t>(4 * threads)));
  std::vector<int> run_queries(static_cast<size_t>(std::max(runs, 1)), 0);
  parallel_for(runs, threads, [&](int r) {
    const size_t first = points.size() * static_cast<size_t>(r) / static_cast<size_t>(runs);
    const size_t last = points.size() * static_cast<size_t>(r + 1) / static_cast<size_t>(runs);
    caps_of_run(first, last, &run_queries[static_cast<size_t>(r)]);
  });
  if (queries) *queries = std::accumulate(run_queries.begin(), run_queries.end(), 0);
  return cap;
}

}  // namespace vitreo::planner
