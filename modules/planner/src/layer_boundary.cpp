#include "vitreo/planner/layer_boundary.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/parallel.hpp"

namespace vitreo::planner {
namespace {

// A bracket's end on x's side of the root replaced by x (f >= 0: the feasible side).
void narrow(double x, double fx, double* in, double* f_in, double* out, double* f_out) {
  if (fx >= 0.0) {
    *in = x;
    *f_in = fx;
  } else {
    *out = x;
    *f_out = fx;
  }
}

// Below this |F| a ray step is short enough to stay in the closest point's basin.
constexpr double kLocalQueryMm = 0.3;
// Largest over-relaxation of the scans' steps (1: plain sphere tracing).
constexpr double kMaxRelax = 1.9;
// How much the margin's ball about a point of S is shrunk against rounding [mm].
constexpr double kBallShrinkMm = 1e-9;

}  // namespace

PolarFrame PolarFrame::about(const Eigen::Vector3d& centre, const Eigen::Vector3d& towards) {
  PolarFrame f;
  f.centre = centre.normalized();
  Eigen::Vector3d e1 = towards - towards.dot(f.centre) * f.centre;
  if (e1.norm() < 1e-9) e1 = f.centre.unitOrthogonal();
  f.e1 = e1.normalized();
  f.e2 = f.centre.cross(f.e1);
  return f;
}

void PolarFrame::to_polar(const Eigen::Vector3d& d_in, double* alpha, double* theta) const {
  const Eigen::Vector3d d = d_in.normalized();
  const double c = std::clamp(d.dot(centre), -1.0, 1.0);
  *alpha = std::acos(c);
  *theta = std::atan2(d.dot(e2), d.dot(e1));
}

BoundaryFinder::BoundaryFinder(const SafeSurface& surface, const RobotModel& robot,
                               const PolarFrame& frame, const BoundaryOptions& options)
    : surface_(&surface), frame_(frame), options_(options) {
  lo_[0] = robot.limits(kPhi).lower;
  hi_[0] = robot.limits(kPhi).upper;
  lo_[1] = robot.limits(kPsi).lower;
  hi_[1] = robot.limits(kPsi).upper;
  joint_scale_ = std::cos(std::max(std::abs(lo_[0]), std::abs(hi_[0])));
}

double BoundaryFinder::joint_margin_rad(const Eigen::Vector3d& d) const {
  const double phi = std::asin(std::clamp(d.x() / d.norm(), -1.0, 1.0));
  const double psi = std::atan2(d.y(), d.z());
  return std::min({phi - lo_[0], hi_[0] - phi, psi - lo_[1], hi_[1] - psi}) -
         options_.joint_margin_rad;
}

double BoundaryFinder::depth_joint_mm(const Eigen::Vector3d& p) const {
  return p.norm() * joint_scale_ * joint_margin_rad(p);
}

double BoundaryFinder::feasibility_mm(const Eigen::Vector3d& p, ClosestPoint* hint) const {
  return feasibility_with_joint_mm(p, depth_joint_mm(p), hint);
}

double BoundaryFinder::feasibility_with_joint_mm(const Eigen::Vector3d& p, double joint_mm,
                                                 ClosestPoint* hint) const {
  if (joint_mm < 0.0) return joint_mm - options_.slack_mm;  // outside the limits: no query
  // Beyond a few mm only the sign and a lower bound matter (the step size): cap the search.
  constexpr double kCapMm = 2.0;
  return std::min(surface_->clearance_mm(p, kCapMm, hint), joint_mm) - options_.slack_mm;
}

double BoundaryFinder::feasibility_or_beyond_mm(const Eigen::Vector3d& p,
                                                ClosestPoint* hint) const {
  // Beyond S the signed distance is negative, so F <= -(margin + slack) and, F being
  // 1-Lipschitz, it stays negative for at least that far: a step of a scan needs no more
  // than one bound value there.
  const double joint_mm = depth_joint_mm(p);
  if (joint_mm >= 0.0 && !surface_->inside(p)) {
    if (hint) hint->phi = std::nan("");
    return -(surface_->margin_mm() + options_.slack_mm);
  }
  return feasibility_with_joint_mm(p, joint_mm, hint);
}

bool FeasibilityChain::at_least(const Eigen::Vector3d& x, double threshold_mm) {
  if (queried_) {
    const double reach = kLipschitz * (x - last_).norm();
    if (last_mm_ - reach >= threshold_mm) return true;
    if (last_mm_ + reach < threshold_mm) return false;
  }
  last_ = x;
  last_mm_ = finder_->feasibility_mm(x);
  queried_ = true;
  return last_mm_ >= threshold_mm;
}

double BoundaryFinder::scan_limit(double theta) const {
  // The joint box seen from c is left once along a ray. Each of its four sides is a half-space
  // of directions, g(d) = n . d - s >= 0: phi >= lo is d.x >= sin(lo), and psi >= lo (the box
  // spans less than pi in psi) is d.y cos(lo) - d.z sin(lo) >= 0. Along the ray g is a sinusoid
  // in alpha, so where it turns negative is closed form (a re-plan asked for about 1,000 exits;
  // bisecting each took 50 evaluations of the margin).
  const Eigen::Vector3d radial = std::cos(theta) * frame_.e1 + std::sin(theta) * frame_.e2;
  if (joint_margin_rad(frame_.centre) < 0.0) return 0.0;
  const double m = options_.joint_margin_rad;
  const double phi_lo = lo_[0] + m, phi_hi = hi_[0] - m, psi_lo = lo_[1] + m, psi_hi = hi_[1] - m;
  const std::pair<Eigen::Vector3d, double> sides[4] = {
      {Eigen::Vector3d(1.0, 0.0, 0.0), std::sin(phi_lo)},
      {Eigen::Vector3d(-1.0, 0.0, 0.0), -std::sin(phi_hi)},
      {Eigen::Vector3d(0.0, std::cos(psi_lo), -std::sin(psi_lo)), 0.0},
      {Eigen::Vector3d(0.0, -std::cos(psi_hi), std::sin(psi_hi)), 0.0}};
  double limit = M_PI;
  for (const auto& [normal, offset] : sides) {
    // g(alpha) = a cos(alpha) + b sin(alpha) - offset = r cos(alpha - phase) - offset, which
    // falls through zero at phase + acos(offset / r).
    const double a = normal.dot(frame_.centre), b = normal.dot(radial);
    const double r = std::hypot(a, b);
    if (r <= std::abs(offset)) continue;  // never crosses zero
    double exit = std::atan2(b, a) + std::acos(offset / r);
    exit = std::fmod(exit + 4.0 * M_PI, 2.0 * M_PI);
    limit = std::min(limit, exit);
  }
  return std::max(0.0, limit - 1e-12);  // inside the box (the bisection's side of the exit)
}

double BoundaryFinder::feasibility_slope(double depth, double alpha, double theta,
                                         ClosestPoint* hint, double* slope) const {
  const Eigen::Vector3d radial = std::cos(theta) * frame_.e1 + std::sin(theta) * frame_.e2;
  const Eigen::Vector3d d = std::cos(alpha) * frame_.centre + std::sin(alpha) * radial;
  const Eigen::Vector3d d_alpha = -std::sin(alpha) * frame_.centre + std::cos(alpha) * radial;
  const Eigen::Vector3d p = depth * d;
  const double joint = depth * joint_scale_ * joint_margin_rad(p);
  *slope = std::nan("");
  if (joint < 0.0) return joint - options_.slack_mm;
  constexpr double kCapMm = 2.0;
  Eigen::Vector3d gradient;
  const double clearance = surface_->clearance_mm(p, kCapMm, hint, &gradient);
  if (clearance <= joint && gradient.squaredNorm() > 0.0) *slope = depth * gradient.dot(d_alpha);
  return std::min(clearance, joint) - options_.slack_mm;
}

double BoundaryFinder::refine_root(double depth, double theta, double alpha_in, double alpha_out,
                                   ClosestPoint* hint) const {
  // Safeguarded Newton between a point with F >= 0 (a) and one with F < 0 (b). Newton's
  // iterates converge from one side, so the bracket is closed by a probe once they stall.
  double a = alpha_in, b = alpha_out;
  const double tol = options_.root_tolerance_mm / std::max(depth, 1e-3);
  const double towards_a = a < b ? -1.0 : 1.0;
  double slope = 0.0;
  double fa = feasibility_slope(depth, a, theta, hint, &slope);
  double x = a, fx = fa;
  double fb = feasibility_at(depth, b, theta, hint);
  for (int iter = 0; iter < 100 && std::abs(b - a) > tol; ++iter) {
    const double lo = std::min(a, b), hi = std::max(a, b);
    double next =
        std::isfinite(slope) && slope != 0.0 ? x - fx / slope : a - fa * (b - a) / (fb - fa);
    if (!(next > lo && next < hi)) next = 0.5 * (a + b);
    if (std::abs(next - x) < 0.5 * tol) {
      // Converged: the feasible point tol / 2 towards a closes the bracket.
      next = std::clamp(next + towards_a * 0.5 * tol, lo, hi);
      const double f = feasibility_at(depth, next, theta, hint);
      if (f >= 0.0) {
        a = next;
        // and the point tol / 2 beyond it should be infeasible
        const double beyond = std::clamp(next - towards_a * tol, lo, hi);
        if (feasibility_at(depth, beyond, theta, hint) < 0.0) return a;
        x = beyond;
        fx = feasibility_slope(depth, x, theta, hint, &slope);
        if (fx >= 0.0)
          a = x;
        else
          b = x;
        continue;
      }
      b = next;
      fb = f;
      x = 0.5 * (a + b);
      fx = feasibility_slope(depth, x, theta, hint, &slope);
      narrow(x, fx, &a, &fa, &b, &fb);
      continue;
    }
    x = next;
    fx = feasibility_slope(depth, x, theta, hint, &slope);
    narrow(x, fx, &a, &fa, &b, &fb);
  }
  return a;  // the feasible end of the final bracket: the root itself is feasible
}

double BoundaryFinder::verified_root(double depth, double theta, double alpha_in, double alpha_out,
                                     ClosestPoint* hint) const {
  // Stepping used the local basin of the hint; a nearer basin would make the true feasibility
  // smaller, moving the root inwards. Check the root globally and refine again if so.
  double root = refine_root(depth, theta, alpha_in, alpha_out, hint);
  for (int pass = 0; pass < 3; ++pass) {
    // Global, started from the local basin's point (the nearest seed's basin is tried too).
    ClosestPoint global = *hint;
    global.start_only = true;
    const double f = feasibility_at(depth, root, theta, &global);
    if (f >= 0.0) break;
    *hint = global;
    // The root is infeasible after all: step back towards the feasible side of the bracket.
    const double towards = alpha_in < alpha_out ? -1.0 : 1.0;
    const double lo = std::min(alpha_in, alpha_out), hi = std::max(alpha_in, alpha_out);
    double inner = root;
    double fi = f;
    for (int i = 0; i < 60 && fi < 0.0; ++i) {
      inner =
          std::clamp(inner + towards * std::max(-fi / depth, options_.min_step_mm / depth), lo, hi);
      fi = feasibility_at(depth, inner, theta, hint);
      if (inner == lo || inner == hi) break;
    }
    if (fi < 0.0) return alpha_in;  // keep the known feasible end
    root = refine_root(depth, theta, inner, root, hint);
  }
  return root;
}

Intervals BoundaryFinder::scan_ray(double depth, double theta) const {
  Intervals out;
  const double limit = scan_limit(theta);
  const double min_step = options_.min_step_mm / depth;
  ClosestPoint hint;
  hint.phi = std::nan("");
  double alpha = 0.0;
  auto scan_at = [&](double a) {
    return feasibility_or_beyond_mm(depth * frame_.direction(a, theta), &hint);
  };
  // Where F < 0 a point c of S certifies more than the ball |F| about alpha: every point
  // within margin + slack of c is infeasible, and the ray meets that ball in one arc
  // (|x(alpha) - c|^2 is a sinusoid in alpha). Returns where the arc about `a` ends (`a` if
  // it is not inside). Beyond the wall, in the margin's band, plain steps start from nothing at
  // the root: 44 % of a plan's searches were there.
  const Eigen::Vector3d radial = std::cos(theta) * frame_.e1 + std::sin(theta) * frame_.e2;
  const double ball_mm = surface_->margin_mm() + options_.slack_mm - kBallShrinkMm;
  auto ball_exit = [&](double a, const Eigen::Vector3d& c) {
    const double along = c.dot(frame_.centre), across = c.dot(radial);
    const double r = std::hypot(along, across);
    if (r <= 0.0 || (depth * frame_.direction(a, theta) - c).norm() >= ball_mm) return a;
    // along cos(x) + across sin(x) = r cos(x - phase) >= k inside the ball.
    const double k = (depth * depth + c.squaredNorm() - ball_mm * ball_mm) / (2.0 * depth);
    const double phase = std::atan2(across, along);
    const double half = std::acos(std::clamp(k / r, -1.0, 1.0));
    // The arc [phase - half, phase + half] (mod 2 pi) that holds a.
    const double centre = phase + 2.0 * M_PI * std::round((a - phase) / (2.0 * M_PI));
    return std::max(a, centre + half - 1e-12);
  };
  Eigen::Vector3d surface_point = Eigen::Vector3d::Zero();
  bool have_point = false;
  auto keep_point = [&]() {
    if (std::isfinite(hint.phi)) {  // a search ran: its point is on S
      surface_point = hint.point;
      have_point = true;
    }
  };
  auto query = [&](double a) {
    const double value = scan_at(a);
    keep_point();
    return value;
  };
  double f = query(alpha);
  bool in = f >= 0.0;
  double start = 0.0;
  double rate = 1.0;  // the fall of |F| per mm of the last step (1: as if head on)
  while (alpha < limit) {
    // A hinted (local) query is only an upper bound of |F|: use it for short steps near the
    // surface, where the basin cannot change, and a global query for long ones.
    const bool local = std::abs(f) <= kLocalQueryMm;
    if (!local) hint.phi = std::nan("");
    // Over-relaxed sphere tracing (after Keinert et al., "Enhanced sphere tracing", 2014): a
    // step of w |F| stands where F keeps its sign and the balls of radius |F| about its two ends
    // still cover it; else the plain step |F| is taken instead. Along a wall met at a grazing
    // angle plain steps shrink or grow by little each: most of a plan's queries were there.
    // Where |F| fell by a share `rate` of the last step, F linear would keep the cover up to
    // w = 2 / (1 + rate): a little less than that, from 1 (head on) to kMaxRelax.
    const double plain = std::max(std::abs(f) / depth, min_step);
    const double certified = f < 0.0 && have_point ? ball_exit(alpha, surface_point) : alpha;
    const double w = std::clamp(0.9 * 2.0 / (1.0 + rate), 1.0, kMaxRelax);
    const double relaxed = w * std::abs(f) / depth;
    double next = std::min(std::max(alpha + std::max(plain, relaxed), certified), limit);
    double f_next = query(next);
    if (relaxed > plain && next > certified &&
        ((f_next >= 0.0) != in || (next - alpha) * depth > std::abs(f) + std::abs(f_next))) {
      if (!local) hint.phi = std::nan("");
      next = std::min(std::max(alpha + plain, certified), limit);
      f_next = query(next);
    }
    rate = (std::abs(f) - std::abs(f_next)) / ((next - alpha) * depth);
    const bool in_next = f_next >= 0.0;
    if (in_next != in) {
      const double root = in ? verified_root(depth, theta, alpha, next, &hint)
                             : verified_root(depth, theta, next, alpha, &hint);
      keep_point();
      if (in) {
        out.emplace_back(start, root);
      } else {
        start = root;
      }
      in = in_next;
    }
    alpha = next;
    f = f_next;
  }
  if (in) out.emplace_back(start, limit);
  return out;
}

void BoundaryFinder::tighten(double depth, double theta, Intervals* intervals,
                             const Intervals& predicted, Intervals* from_spline,
                             Intervals* pulls) const {
  pulls->assign(intervals->size(), {0.0, 0.0});
  *from_spline = *intervals;
  if (!options_.verify) return;
  from_spline->clear();
  constexpr int kMaxSteps = 40;
  constexpr double kMinStepMm = 0.002;
  // Each end moves towards the interval's other end until verify holds, to within
  // kToleranceMm of where it starts to; the interval is dropped if it gets there first.
  constexpr double kToleranceMm = 1e-3;
  const double tolerance = kToleranceMm / depth;
  auto check = [&](double alpha) {
    return options_.verify(depth * frame_.direction(alpha, theta));
  };
  // Where the check crosses zero in the last bracket closed (its secant root): the pull there
  // predicts the next model's.
  double zero = 0.0;
  auto secant_root = [](double failing, double v_failing, double passing, double v_passing) {
    return v_failing < v_passing
               ? failing + (passing - failing) * v_failing / (v_failing - v_passing)
               : 0.5 * (failing + passing);
  };
  // Closes the bracket [failing, passing] to within kToleranceMm; returns its passing end. The
  // check is a clearance, close to linear over such a bracket: probes just past and just short
  // of the secant's root close it in about two checks where bisection took five to eight (a
  // re-plan with the mapping under way pulled about 1,000 ends in). Bisection if that stalls.
  auto close_bracket = [&](double failing, double v_failing, double passing, double v_passing) {
    for (int probe = 0; std::abs(passing - failing) > tolerance; ++probe) {
      const double lo = std::min(failing, passing), hi = std::max(failing, passing);
      double x = 0.5 * (failing + passing);
      if (probe < 4) {
        const double past = probe % 2 == 0 ? 0.45 * tolerance : -0.45 * tolerance;
        const double secant = secant_root(failing, v_failing, passing, v_passing) +
                              (passing > failing ? past : -past);
        if (secant > lo && secant < hi) x = secant;
      }
      narrow(x, check(x), &passing, &v_passing, &failing, &v_failing);
    }
    zero = secant_root(failing, v_failing, passing, v_passing);
    return passing;
  };
  // From a failing point, steps towards `other` until the check holds, then closes the bracket.
  auto step_in = [&](double* end, double failing, double v, double other) {
    const double towards = other > failing ? 1.0 : -1.0;
    double step_mm = kMinStepMm;
    for (int i = 0; i < kMaxSteps; ++i) {
      // The clearance grows by at most the distance moved; the wall may meet the shell at a
      // slant, so the step grows while it does not hold.
      step_mm = std::max({-v, kMinStepMm, 1.5 * step_mm});
      const double next = failing + towards * step_mm / depth;
      if ((other - next) * towards <= 0.0) return false;
      const double v_next = check(next);
      if (v_next >= 0.0) {
        *end = close_bracket(failing, v, next, v_next);
        return true;
      }
      failing = next;
      v = v_next;
    }
    return false;
  };
  // Pulls *end in; `expected`: the pull to where the check crossed zero on the model before.
  auto pull = [&](double* end, double other, double expected) {
    const double towards = other > *end ? 1.0 : -1.0;
    zero = *end;
    if (expected > 0.0) {
      // A new model moves the pull little: a bracket of 0.9 tolerance about the expected
      // zero closes in two checks where it holds.
      const double inside = *end + towards * (expected + 0.45 * tolerance);
      const double outside = *end + towards * std::max(0.0, expected - 0.45 * tolerance);
      if ((other - inside) * towards > 0.0) {
        const double v_inside = check(inside);
        if (v_inside < 0.0) return step_in(end, inside, v_inside, other);  // pulled further
        const double v_outside = check(outside);
        if (v_outside < 0.0) {
          *end = close_bracket(outside, v_outside, inside, v_inside);
          return true;
        }
        // Pulled less far: past the secant's root outwards, else from the end found.
        const double x = std::clamp(
            secant_root(inside, v_inside, outside, v_outside) - towards * 0.45 * tolerance,
            std::min(*end, outside), std::max(*end, outside));
        const double v_x = check(x);
        if (v_x < 0.0) {
          *end = close_bracket(x, v_x, outside, v_outside);
          return true;
        }
        const double v_end = x == *end ? v_x : check(*end);
        if (v_end < 0.0) *end = close_bracket(*end, v_end, x, v_x);
        return true;
      }
    }
    const double v = check(*end);
    return v >= 0.0 || step_in(end, *end, v, other);
  };
  Intervals kept, made;
  for (size_t i = 0; i < intervals->size(); ++i) {
    auto iv = (*intervals)[i];
    const auto spline = iv;
    const auto expected = i < predicted.size() ? predicted[i] : std::make_pair(0.0, 0.0);
    if (!pull(&iv.second, iv.first, expected.second)) continue;
    const double second_zero = zero;
    if (iv.first > 0.0 && !pull(&iv.first, iv.second, expected.first)) continue;
    const double first_zero = iv.first > 0.0 ? zero : 0.0;
    kept.push_back(iv);
    from_spline->push_back(spline);
    made.emplace_back(std::max(0.0, first_zero - spline.first),
                      std::max(0.0, spline.second - second_zero));
  }
  *intervals = std::move(kept);
  *pulls = std::move(made);
}

double BoundaryFinder::track_end(double depth, double theta, double previous, bool inside_above,
                                 ClosestPoint* hint_io) const {
  const double min_step = options_.min_step_mm / depth;
  const double limit = scan_limit(theta);
  ClosestPoint hint;
  hint.phi = std::nan("");
  // The previous root's closest point starts a local search (the root is verified globally).
  if (hint_io) hint = *hint_io;
  hint.start_only = false;
  double alpha = std::clamp(previous, 0.0, limit);
  double f = feasibility_at(depth, alpha, theta, &hint);
  if (std::abs(f) > kLocalQueryMm && hint_io) {
    // Far from the old basin's surface: only a global query bounds the step.
    hint.phi = std::nan("");
    f = feasibility_at(depth, alpha, theta, &hint);
  }
  // Feasible: the end lies away from the interval; infeasible: towards it.
  const double away = inside_above ? -1.0 : 1.0;
  for (int iter = 0; iter < 24; ++iter) {
    const double step = std::max(std::abs(f) / depth, min_step);
    const double next = std::clamp(alpha + (f >= 0.0 ? away : -away) * step, 0.0, limit);
    if (std::abs(f) > kLocalQueryMm) hint.phi = std::nan("");
    const double f_next = feasibility_at(depth, next, theta, &hint);
    if ((f >= 0.0) != (f_next >= 0.0)) {
      const double root = f >= 0.0 ? verified_root(depth, theta, alpha, next, &hint)
                                   : verified_root(depth, theta, next, alpha, &hint);
      if (hint_io) *hint_io = hint;
      return root;
    }
    if (next == alpha) break;  // at the scan limit or the centre
    alpha = next;
    f = f_next;
  }
  if (hint_io) hint_io->phi = std::nan("");
  return std::nan("");
}

double BoundaryFinder::track_outer(double depth, double theta, double previous,
                                   ClosestPoint* hint_io) const {
  const double root = track_end(depth, theta, previous, false, hint_io);
  if (!std::isnan(root)) return root;
  const Intervals full = scan_ray(depth, theta);
  if (!full.empty() && full.front().first == 0.0) return full.front().second;
  return -1.0;
}

// Every end of a previous ray's intervals tracked on the new model; empty if one cannot be
// (the caller scans the ray afresh). An interval reaching the centre or the ray's limit keeps
// that end.
static bool track_intervals(const BoundaryFinder& finder, double depth, double theta,
                            const Intervals& previous, Intervals* out) {
  const double limit = finder.scan_limit(theta);
  out->clear();
  for (const auto& [a, b] : previous) {
    const double lo = a == 0.0 ? 0.0 : finder.track_end(depth, theta, a, true);
    const double hi = b >= limit ? limit : finder.track_end(depth, theta, b, false);
    if (std::isnan(lo) || std::isnan(hi) || !(lo < hi)) return false;
    if (!out->empty() && !(out->back().second < lo)) return false;  // merged or reordered
    out->emplace_back(lo, hi);
  }
  return true;
}

int label_components(const std::vector<Intervals>& intervals,
                     std::vector<std::vector<int>>* labels) {
  // Union-find over all intervals; neighbours (cyclically) that overlap are joined.
  std::vector<int> first(intervals.size() + 1, 0);
  for (size_t j = 0; j < intervals.size(); ++j) {
    first[j + 1] = first[j] + static_cast<int>(intervals[j].size());
  }
  std::vector<int> parent(static_cast<size_t>(first.back()));
  for (size_t i = 0; i < parent.size(); ++i) parent[i] = static_cast<int>(i);
  auto find = [&](int x) {
    while (parent[static_cast<size_t>(x)] != x) {
      parent[static_cast<size_t>(x)] = parent[static_cast<size_t>(parent[static_cast<size_t>(x)])];
      x = parent[static_cast<size_t>(x)];
    }
    return x;
  };
  const size_t n = intervals.size();
  for (size_t j = 0; j < n; ++j) {
    const size_t k = (j + 1) % n;
    for (size_t a = 0; a < intervals[j].size(); ++a) {
      for (size_t b = 0; b < intervals[k].size(); ++b) {
        const auto& u = intervals[j][a];
        const auto& v = intervals[k][b];
        if (u.first <= v.second && v.first <= u.second) {
          parent[static_cast<size_t>(find(first[j] + static_cast<int>(a)))] =
              find(first[k] + static_cast<int>(b));
        }
      }
    }
    // Intervals that start at the centre all touch c.
    if (!intervals[j].empty() && intervals[j][0].first == 0.0) {
      for (size_t m = 0; m < n; ++m) {
        if (!intervals[m].empty() && intervals[m][0].first == 0.0) {
          parent[static_cast<size_t>(find(first[j]))] = find(first[m]);
        }
      }
      break;
    }
  }
  labels->assign(n, {});
  std::vector<int> label_of(parent.size(), -1);
  int count = 0;
  for (size_t j = 0; j < n; ++j) {
    for (size_t a = 0; a < intervals[j].size(); ++a) {
      const int root = find(first[j] + static_cast<int>(a));
      if (label_of[static_cast<size_t>(root)] < 0) label_of[static_cast<size_t>(root)] = count++;
      (*labels)[j].push_back(label_of[static_cast<size_t>(root)]);
    }
  }
  return count;
}

// The pulls the model before made at the ends of `previous`'s ray `ray` nearest to the ends of
// `spline` (an interval as this model's spline has it), where they lie within a few hundredths
// of a mm (a new model moves an end less than that); 0 where none does.
static std::pair<double, double> expected_pulls(const LayerBoundary& previous, size_t ray,
                                                const std::pair<double, double>& spline) {
  constexpr double kNearMm = 0.05;
  const double near = kNearMm / previous.depth_mm;
  std::pair<double, double> expected{0.0, 0.0}, distance{near, near};
  const Intervals& ends = previous.spline_intervals[ray];
  const Intervals& pulls = previous.pulls[ray];
  for (size_t i = 0; i < ends.size() && i < pulls.size(); ++i) {
    const auto [first, second] = ends[i];
    if (std::abs(first - spline.first) < distance.first) {
      distance.first = std::abs(first - spline.first);
      expected.first = pulls[i].first;
    }
    if (std::abs(second - spline.second) < distance.second) {
      distance.second = std::abs(second - spline.second);
      expected.second = pulls[i].second;
    }
  }
  return expected;
}

LayerBoundary BoundaryFinder::layer(double depth, int headings,
                                    const LayerBoundary* previous) const {
  return std::move(layers({{depth, previous}}, headings).front());
}

std::vector<LayerBoundary> BoundaryFinder::layers(const std::vector<LayerRequest>& requests,
                                                  int headings) const {
  // The rays of every layer share the threads: the two layers at the bottom that a re-plan
  // rebuilt held 16 boundaries, and one of them alone took 35 of the 43 ms that the 16 took
  // with a boundary per thread.
  std::vector<LayerBoundary> found(requests.size());
  ClosestPoint unknown;
  unknown.phi = std::nan("");
  for (size_t r = 0; r < requests.size(); ++r) {
    LayerBoundary& out = found[r];
    out.depth_mm = requests[r].depth_mm;
    out.headings.resize(static_cast<size_t>(headings));
    out.intervals.resize(static_cast<size_t>(headings));
    out.outer_alpha.assign(static_cast<size_t>(headings), -1.0);
    out.outer_hint.assign(static_cast<size_t>(headings), unknown);
    out.spline_intervals.resize(static_cast<size_t>(headings));
    out.pulls.resize(static_cast<size_t>(headings));
  }
  // Each ray writes only its own slots.
  const int rays = static_cast<int>(requests.size()) * headings;
  parallel_for(rays, options_.threads, [&](int index) {
    const LayerRequest& request = requests[static_cast<size_t>(index / headings)];
    LayerBoundary& out = found[static_cast<size_t>(index / headings)];
    const int j = index % headings;
    const double depth = request.depth_mm;
    const LayerBoundary* previous = request.previous;
    const bool same_rays = previous && previous->depth_mm == depth &&
                           previous->headings.size() == static_cast<size_t>(headings);
    const bool track = same_rays && previous->centre_feasible;
    const auto uj = static_cast<size_t>(j);
    const double theta = 2.0 * M_PI * j / headings;
    out.headings[uj] = theta;
    if (track) {
      ClosestPoint h = uj < previous->outer_hint.size() ? previous->outer_hint[uj] : unknown;
      const double alpha = track_outer(depth, theta, previous->outer_alpha[uj], &h);
      out.outer_hint[uj] = h;
      out.intervals[uj] = previous->intervals[uj];
      if (alpha >= 0.0) {
        if (!out.intervals[uj].empty() && out.intervals[uj][0].first == 0.0) {
          out.intervals[uj][0].second = alpha;
        } else {
          out.intervals[uj].insert(out.intervals[uj].begin(), {0.0, alpha});
        }
      } else if (!out.intervals[uj].empty() && out.intervals[uj][0].first == 0.0) {
        out.intervals[uj].erase(out.intervals[uj].begin());
      }
    } else if (!same_rays ||
               !track_intervals(*this, depth, theta, previous->intervals[uj], &out.intervals[uj])) {
      out.intervals[uj] = scan_ray(depth, theta);
    }
    Intervals expected(out.intervals[uj].size(), {0.0, 0.0});
    if (same_rays && uj < previous->pulls.size() && uj < previous->spline_intervals.size()) {
      for (size_t i = 0; i < expected.size(); ++i) {
        // Tracked layers keep the inner intervals as they were pulled: only their outer end
        // comes from this model's spline.
        const bool from_spline = !track || (i == 0 && out.intervals[uj][0].first == 0.0);
        if (!from_spline) continue;
        expected[i] = expected_pulls(*previous, uj, out.intervals[uj][i]);
      }
    }
    tighten(depth, theta, &out.intervals[uj], expected, &out.spline_intervals[uj], &out.pulls[uj]);
    const Intervals& iv = out.intervals[uj];
    if (!iv.empty() && iv[0].first == 0.0) out.outer_alpha[uj] = iv[0].second;
  });
  parallel_for(static_cast<int>(requests.size()), options_.threads,
               [&](int r) { finish_layer(&found[static_cast<size_t>(r)]); });
  return found;
}

void BoundaryFinder::finish_layer(LayerBoundary* layer) const {
  LayerBoundary& out = *layer;
  const int headings = static_cast<int>(out.headings.size());
  const double depth = out.depth_mm;
  out.centre_feasible = std::all_of(out.outer_alpha.begin(), out.outer_alpha.end(),
                                    [](double a) { return a >= 0.0; });
  std::vector<std::vector<int>> labels;
  out.components = label_components(out.intervals, &labels);
  out.lines.resize(static_cast<size_t>(out.components));
  // Boundary lines: the outer ends in increasing heading, then (for components that do not
  // contain c) the inner ends in decreasing heading.
  std::vector<std::vector<Eigen::Vector3d>> inner(static_cast<size_t>(out.components));
  for (int j = 0; j < headings; ++j) {
    const auto uj = static_cast<size_t>(j);
    for (size_t a = 0; a < out.intervals[uj].size(); ++a) {
      const auto& iv = out.intervals[uj][a];
      const auto c = static_cast<size_t>(labels[uj][a]);
      out.lines[c].points.push_back(depth * frame_.direction(iv.second, out.headings[uj]));
      if (iv.first == 0.0) {
        out.lines[c].contains_centre = true;
      } else {
        inner[c].push_back(depth * frame_.direction(iv.first, out.headings[uj]));
      }
    }
  }
  for (size_t c = 0; c < out.lines.size(); ++c) {
    if (out.lines[c].contains_centre) continue;
    out.lines[c].points.insert(out.lines[c].points.end(), inner[c].rbegin(), inner[c].rend());
  }
}

ConeCut cone_cut(const LensCone& cone, const PolarFrame& frame, double theta, double alpha_max,
                 double angular_slack_rad) {
  ConeCut cut;
  constexpr double kStep = 0.004;  // rad; the cone is wide (tens of degrees)
  auto blocked = [&](double alpha) { return cone.blocks(frame.direction(alpha, theta)); };
  auto bisect = [&](double lo, double hi) {  // blocked(lo) != blocked(hi)
    const bool at_lo = blocked(lo);
    for (int i = 0; i < 50; ++i) {
      const double mid = 0.5 * (lo + hi);
      if (blocked(mid) == at_lo)
        lo = mid;
      else
        hi = mid;
    }
    return 0.5 * (lo + hi);
  };
  bool prev = blocked(0.0);
  double entry = prev ? 0.0 : -1.0;
  double prev_alpha = 0.0;
  for (double alpha = kStep; alpha <= alpha_max + kStep; alpha += kStep) {
    const double a = std::min(alpha, alpha_max);
    const bool now = blocked(a);
    if (now != prev) {
      const double root = bisect(prev_alpha, a);
      if (now) {
        entry = root;
      } else if (entry >= 0.0) {
        cut.cuts = true;
        cut.alpha_in = entry;
        cut.alpha_out = root;
        break;
      }
      prev = now;
    }
    prev_alpha = a;
    if (a >= alpha_max) break;
  }
  if (!cut.cuts && entry >= 0.0 && prev) {  // still inside at alpha_max
    cut.cuts = true;
    cut.alpha_in = entry;
    cut.alpha_out = alpha_max;
  }
  if (cut.cuts) {
    cut.alpha_in = std::max(0.0, cut.alpha_in - angular_slack_rad);
    cut.alpha_out += angular_slack_rad;
  }
  return cut;
}

}  // namespace vitreo::planner
