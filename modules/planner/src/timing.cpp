#include "vitreo/planner/timing.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace vitreo::planner {
namespace {

constexpr double kSplit = 0.70710678118654752;  // 1/sqrt(2): normal vs tangential share
constexpr double kCornerCos = 0.94;             // turns sharper than ~20 degrees at one point
constexpr double kRestMmS = 1e-4;               // a profile speed this low counts as rest

// A step that starts or ends at rest runs accelerate-cruise-brake: up from its first speed to
// a peak, at most the step's speed cap, and down to its last. At constant acceleration between
// its two speeds, a slow start into a corner (speed nil there) took 243 s for 0.115 mm at
// 1 um/s, and held a whole run. The peak is capped: a triangle to sqrt(a ds) and back ran a
// step of 0.2 mm at 1.7 mm/s where the stop room allowed 0.05, and ended at rest where the next
// step began moving.
//
// The peak of that step (at acceleration a, at most `cap`), or 0 where the step runs at constant
// acceleration instead: neither end at rest, or too short to change between its speeds at a
// (the profile brakes harder than the limits there, from a speed the robot already has).
double trapezoid_peak_mm_s(double vi, double vj, double ds, double a, double cap) {
  if (std::min(vi, vj) >= kRestMmS) return 0.0;
  const double reach = std::sqrt(a * ds + 0.5 * (vi * vi + vj * vj));  // no cruise
  if (reach < std::max(vi, vj)) return 0.0;
  const double peak = std::max(std::min(cap, reach), std::max(vi, vj));
  return peak < kRestMmS ? std::min(kRestMmS, reach) : peak;
}

// Up to the peak, cruise, down from it.
double trapezoid_duration_s(double vi, double vj, double ds, double a, double peak) {
  const double cruise_mm = ds - (2.0 * peak * peak - vi * vi - vj * vj) / (2.0 * a);
  return (2.0 * peak - vi - vj) / a + std::max(0.0, cruise_mm) / peak;
}

}  // namespace

TimingLimits TimingLimits::from(const RobotModel& robot, double tip_speed,
                                double tip_acceleration) {
  TimingLimits l;
  l.tip_speed_mm_s = tip_speed;
  l.tip_acceleration_mm_s2 = tip_acceleration;
  for (int j = 0; j < kNumJoints; ++j) l.joints[j] = robot.limits(j);
  return l;
}

JointVector joints_of(const Eigen::Vector3d& p, double roll) {
  const double depth = p.norm();
  JointVector q{};
  q[kPhi] = std::asin(std::clamp(p.x() / std::max(depth, 1e-12), -1.0, 1.0));
  q[kPsi] = std::atan2(p.y(), p.z());
  q[kRoll] = roll;
  q[kInsertion] = depth;
  return q;
}

TimedPath time_parameterize(const std::vector<Eigen::Vector3d>& input, double v_start, double v_end,
                            double roll, const TimingLimits& limits,
                            const std::vector<double>* speed_scale,
                            const std::vector<double>* speed_cap) {
  TimedPath out;
  std::vector<double> scale, extra_cap;
  for (size_t k = 0; k < input.size(); ++k) {
    const Eigen::Vector3d& p = input[k];
    if (!out.points.empty() && (p - out.points.back()).norm() < 1e-7) continue;
    out.points.push_back(p);
    scale.push_back(speed_scale ? (*speed_scale)[k] : 1.0);
    extra_cap.push_back(speed_cap ? (*speed_cap)[k] : std::numeric_limits<double>::infinity());
  }
  const size_t n = out.points.size();
  out.s_mm.assign(n, 0.0);
  out.v_mm_s.assign(n, 0.0);
  out.t_s.assign(n, 0.0);
  out.peak_mm_s.assign(n > 0 ? n - 1 : 0, 0.0);
  out.step_accel_mm_s2.assign(n > 0 ? n - 1 : 0, 0.0);
  if (n < 2) return out;
  for (size_t i = 1; i < n; ++i)
    out.s_mm[i] = out.s_mm[i - 1] + (out.points[i] - out.points[i - 1]).norm();

  std::vector<JointVector> q(n);
  for (size_t i = 0; i < n; ++i) q[i] = joints_of(out.points[i], roll);
  // q' and q'' by finite differences; curvature from the turning of the segments.
  std::vector<JointVector> d1(n), d2(n);
  std::vector<double> kappa(n, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const size_t a = i == 0 ? 0 : i - 1, b = std::min(n - 1, i + 1);
    const double ds = out.s_mm[b] - out.s_mm[a];
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      d1[i][u] = ds > 0.0 ? (q[b][u] - q[a][u]) / ds : 0.0;
    }
    if (i > 0 && i + 1 < n) {
      const double h0 = out.s_mm[i] - out.s_mm[i - 1], h1 = out.s_mm[i + 1] - out.s_mm[i];
      for (int j = 0; j < kNumJoints; ++j) {
        const auto u = static_cast<size_t>(j);
        d2[i][u] = 2.0 * ((q[i + 1][u] - q[i][u]) / h1 - (q[i][u] - q[i - 1][u]) / h0) / (h0 + h1);
      }
      const Eigen::Vector3d t0 = (out.points[i] - out.points[i - 1]) / h0;
      const Eigen::Vector3d t1 = (out.points[i + 1] - out.points[i]) / h1;
      kappa[i] = (t1 - t0).norm() / (0.5 * (h0 + h1));
      // A corner (the join of two straight legs): stop there rather than round it.
      if (t0.dot(t1) < kCornerCos) kappa[i] = std::numeric_limits<double>::infinity();
    }
  }
  // Speed caps and tangential acceleration per point.
  const double a_tip = limits.tip_acceleration_mm_s2;
  // cap: the speed at each point; line_cap: the speed along the steps on either side of it,
  // the same but for a corner's, which holds at the corner alone.
  std::vector<double> cap(n), line_cap(n), accel(n), full_accel(n);
  for (size_t i = 0; i < n; ++i) {
    const bool corner = std::isinf(kappa[i]);
    double v = limits.tip_speed_mm_s;
    if (!corner && kappa[i] > 1e-9) v = std::min(v, std::sqrt(kSplit * a_tip / kappa[i]));
    double a = kSplit * a_tip;
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      const double qd = limits.joint_fraction * limits.joints[j].velocity;
      const double qdd = limits.joint_accel_fraction * limits.joints[j].acceleration;
      if (std::abs(d1[i][u]) > 1e-12) {
        v = std::min(v, qd / std::abs(d1[i][u]));
        a = std::min(a, 0.5 * qdd / std::abs(d1[i][u]));
      }
      // (At a corner q'' is the corner's, not the legs'.)
      if (!corner && std::abs(d2[i][u]) > 1e-12)
        v = std::min(v, std::sqrt(0.5 * qdd / std::abs(d2[i][u])));
    }
    line_cap[i] = std::min(v, extra_cap[i]) * scale[i];
    cap[i] = corner ? 0.0 : line_cap[i];
    full_accel[i] = a;
    accel[i] = a * scale[i] * scale[i];
  }
  std::vector<double>& v = out.v_mm_s;
  v[0] = v_start;  // continuity with what the robot does now takes precedence
  // Nor can the profile brake from it faster than the limits allow (`braking`: the speed of
  // the hardest braking from it, at the unscaled limits, so that a slow-down's scale does not
  // make that braking gentler). Where a cap ahead is below the robot's own speed (a new model
  // moved the bound in, and the stop room with it), the profile runs above that cap while it
  // brakes, and the safety check judges each setpoint. Without this the first step braked at
  // once, and the first cubic after a splice exceeded a joint's acceleration (19 of 43 failed
  // trajectories in a whole lockstep run with censored scans, and 6 more on the cubic after it).
  std::vector<double> braking(n, 0.0);
  braking[0] = v_start;
  for (size_t i = 0; i + 1 < n && braking[i] > 0.0; ++i) {
    const double ds = out.s_mm[i + 1] - out.s_mm[i];
    const double a = std::min(full_accel[i], full_accel[i + 1]);
    braking[i + 1] = std::sqrt(std::max(0.0, braking[i] * braking[i] - 2.0 * a * ds));
  }
  for (size_t i = 0; i + 1 < n; ++i) {
    const double ds = out.s_mm[i + 1] - out.s_mm[i];
    const double a = std::min(accel[i], accel[i + 1]);
    v[i + 1] =
        std::max(braking[i + 1], std::min(cap[i + 1], std::sqrt(v[i] * v[i] + 2.0 * a * ds)));
  }
  v[n - 1] = std::min(v[n - 1], v_end);
  for (size_t i = n - 1; i-- > 1;) {
    const double ds = out.s_mm[i + 1] - out.s_mm[i];
    const double a = std::min(accel[i], accel[i + 1]);
    v[i] = std::max(braking[i], std::min(v[i], std::sqrt(v[i + 1] * v[i + 1] + 2.0 * a * ds)));
  }
  for (size_t i = 0; i + 1 < n; ++i) {
    const double ds = out.s_mm[i + 1] - out.s_mm[i];
    const double a = std::max(1e-9, std::min(accel[i], accel[i + 1]));
    const double peak =
        trapezoid_peak_mm_s(v[i], v[i + 1], ds, a, std::min(line_cap[i], line_cap[i + 1]));
    if (peak > 0.0) {
      out.peak_mm_s[i] = peak;
      out.step_accel_mm_s2[i] = a;
      out.t_s[i + 1] = out.t_s[i] + trapezoid_duration_s(v[i], v[i + 1], ds, a, peak);
    } else {
      out.t_s[i + 1] = out.t_s[i] + ds / (0.5 * (v[i] + v[i + 1]));
    }
  }
  return out;
}

PlanProfile::PlanProfile(const TipPath& plan, double roll, const TimingLimits& limits) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(plan.size());
  for (const PathPoint& p : plan.points()) points.push_back(p.p);
  TimedPath timed = time_parameterize(points, 0.0, 0.0, roll, limits);
  s_mm_ = std::move(timed.s_mm);
  t_s_ = std::move(timed.t_s);
}

double PlanProfile::remaining_s(double s_mm) const {
  if (t_s_.empty()) return 0.0;
  const auto it = std::upper_bound(s_mm_.begin(), s_mm_.end(), s_mm);
  if (it == s_mm_.begin()) return t_s_.back() - t_s_.front();
  if (it == s_mm_.end()) return 0.0;
  const size_t k = static_cast<size_t>(it - s_mm_.begin());
  const double ds = s_mm_[k] - s_mm_[k - 1];
  const double u = ds > 0.0 ? (s_mm - s_mm_[k - 1]) / ds : 0.0;
  return t_s_.back() - (t_s_[k - 1] + u * (t_s_[k] - t_s_[k - 1]));
}

TimedPath time_parameterize_within(const std::vector<Eigen::Vector3d>& points, double v_start,
                                   double roll, const TimingLimits& limits,
                                   const std::vector<double>* speed_scale,
                                   const std::vector<double>* speed_cap, double horizon_s,
                                   double slack_s, bool* cut_short) {
  if (cut_short) *cut_short = false;
  TimedPath timed = time_parameterize(points, v_start, 0.0, roll, limits, speed_scale, speed_cap);
  if (timed.duration_s() <= horizon_s + slack_s) return timed;
  size_t cut = 0;
  while (cut + 1 < timed.t_s.size() && timed.t_s[cut] < horizon_s) ++cut;
  const std::vector<Eigen::Vector3d> shorter(timed.points.begin(),
                                             timed.points.begin() + static_cast<long>(cut + 1));
  // The scales and caps of the points the profile kept (it drops repeated ones).
  std::vector<double> scale, cap;
  for (size_t k = 0; k < points.size() && scale.size() < shorter.size(); ++k) {
    if (k > 0 && (points[k] - shorter[scale.size() - 1]).norm() < 1e-7) continue;
    scale.push_back(speed_scale ? (*speed_scale)[k] : 1.0);
    cap.push_back(speed_cap ? (*speed_cap)[k] : std::numeric_limits<double>::infinity());
  }
  scale.resize(shorter.size(), 1.0);
  cap.resize(shorter.size(), std::numeric_limits<double>::infinity());
  if (cut_short) *cut_short = true;
  return time_parameterize(shorter, v_start, 0.0, roll, limits, &scale, &cap);
}

std::vector<size_t> hermite_limit_violations(const std::vector<Waypoint>& w,
                                             const TimingLimits& limits, double fraction) {
  std::vector<size_t> out;
  for (size_t i = 0; i + 1 < w.size(); ++i) {
    const double h = static_cast<double>(w[i + 1].utime - w[i].utime) * 1e-6;
    if (!(h > 0.0)) continue;
    bool bad = false;
    for (int j = 0; j < kNumJoints && !bad; ++j) {
      const auto u = static_cast<size_t>(j);
      const HermiteCubic c = hermite_cubic(w[i].position[u], w[i].velocity[u], w[i + 1].position[u],
                                           w[i + 1].velocity[u], h);
      bad = c.max_abs_d2() / (h * h) > fraction * limits.joints[j].acceleration ||
            c.max_abs_d1(0.0) / h > fraction * limits.joints[j].velocity;
    }
    if (bad) out.push_back(i);
  }
  return out;
}

JointVector gentlest_velocity(const std::vector<Waypoint>& w, size_t at) {
  JointVector out = w[at].velocity;
  if (at == 0 || at + 1 >= w.size()) return out;
  const double h_in = static_cast<double>(w[at].utime - w[at - 1].utime) * 1e-6;
  const double h_out = static_cast<double>(w[at + 1].utime - w[at].utime) * 1e-6;
  if (!(h_in > 0.0) || !(h_out > 0.0)) return out;
  for (int j = 0; j < kNumJoints; ++j) {
    const auto u = static_cast<size_t>(j);
    // The end accelerations of both cubics are linear in the free velocity v: alpha + beta v.
    double alpha[4], beta[4];
    auto ends = [](const HermiteCubic& c, double h, double* a) {
      a[0] = c.d2(0.0) / (h * h);
      a[1] = c.d2(1.0) / (h * h);
    };
    const double p_in = w[at - 1].position[u], v_in = w[at - 1].velocity[u];
    const double p_at = w[at].position[u];
    const double p_out = w[at + 1].position[u], v_out = w[at + 1].velocity[u];
    double at0[4], at1[4];
    ends(hermite_cubic(p_in, v_in, p_at, 0.0, h_in), h_in, at0);
    ends(hermite_cubic(p_at, 0.0, p_out, v_out, h_out), h_out, at0 + 2);
    ends(hermite_cubic(p_in, v_in, p_at, 1.0, h_in), h_in, at1);
    ends(hermite_cubic(p_at, 1.0, p_out, v_out, h_out), h_out, at1 + 2);
    for (int i = 0; i < 4; ++i) {
      alpha[i] = at0[i];
      beta[i] = at1[i] - at0[i];
    }
    auto worst = [&](double v) {
      double m = 0.0;
      for (int i = 0; i < 4; ++i) m = std::max(m, std::abs(alpha[i] + beta[i] * v));
      return m;
    };
    // The maximum of |linear| terms is convex and piecewise linear: its minimum lies where
    // one term vanishes or two meet (with either sign).
    double best = out[u], best_worst = worst(out[u]);
    auto consider = [&](double v) {
      if (!std::isfinite(v)) return;
      const double m = worst(v);
      if (m < best_worst) {
        best_worst = m;
        best = v;
      }
    };
    for (int i = 0; i < 4; ++i) {
      if (beta[i] != 0.0) consider(-alpha[i] / beta[i]);
      for (int k = i + 1; k < 4; ++k) {
        if (beta[i] != beta[k]) consider((alpha[k] - alpha[i]) / (beta[i] - beta[k]));
        if (beta[i] != -beta[k]) consider(-(alpha[k] + alpha[i]) / (beta[i] + beta[k]));
      }
    }
    out[u] = best;
  }
  return out;
}

void slow_down_around(const std::vector<double>& arc_mm, const std::vector<double>& at_mm,
                      double half_width_mm, double factor, std::vector<double>* speed_scale,
                      double floor) {
  const size_t n = std::min(arc_mm.size(), speed_scale->size());
  for (size_t j = 0; j < n; ++j) {
    const bool near = std::any_of(at_mm.begin(), at_mm.end(), [&](double s) {
      return std::abs(arc_mm[j] - s) < half_width_mm;
    });
    if (near) (*speed_scale)[j] = std::max(factor * (*speed_scale)[j], floor);
  }
}

std::vector<Waypoint> sample_timed_path(const TimedPath& path, int64_t t0_utime, double period_s,
                                        double max_duration_s, double roll,
                                        std::vector<double>* s_out) {
  std::vector<Waypoint> out;
  if (s_out) s_out->clear();
  const size_t n = path.points.size();
  if (n < 2) return out;
  const double end = std::min(path.duration_s(), max_duration_s);
  auto state_at = [&](double t, size_t* seg) {
    while (*seg + 2 < n && path.t_s[*seg + 1] <= t) ++(*seg);
    const size_t i = *seg;
    const double dt = path.t_s[i + 1] - path.t_s[i];
    const double ds = path.s_mm[i + 1] - path.s_mm[i];
    const double tau = std::clamp(t - path.t_s[i], 0.0, dt);
    const double vi = path.v_mm_s[i], vj = path.v_mm_s[i + 1];
    double s = 0.0, v = 0.0;
    const double peak = path.peak_mm_s[i], a_step = path.step_accel_mm_s2[i];
    if (peak <= 0.0 || dt <= 0.0) {
      const double a = ds > 0.0 ? (vj * vj - vi * vi) / (2.0 * ds) : 0.0;
      s = std::min(ds, vi * tau + 0.5 * a * tau * tau);
      v = std::max(0.0, vi + a * tau);
    } else {
      // From or to rest: time_parameterize's accelerate-cruise-brake step.
      const double up_s = (peak - vi) / a_step, down_s = (peak - vj) / a_step;
      const double up_mm = 0.5 * (vi + peak) * up_s;
      if (tau <= up_s) {
        s = vi * tau + 0.5 * a_step * tau * tau;
        v = vi + a_step * tau;
      } else if (tau < dt - down_s) {
        s = up_mm + peak * (tau - up_s);
        v = peak;
      } else {
        const double r = std::max(0.0, dt - tau);  // time left: the brake run backwards
        s = ds - (vj * r + 0.5 * a_step * r * r);
        v = vj + a_step * r;
      }
      s = std::clamp(s, 0.0, ds);
    }
    const double f = ds > 0.0 ? s / ds : 0.0;
    const Eigen::Vector3d p = (1.0 - f) * path.points[i] + f * path.points[i + 1];
    const Eigen::Vector3d dir = ds > 0.0
                                    ? Eigen::Vector3d((path.points[i + 1] - path.points[i]) / ds)
                                    : Eigen::Vector3d::Zero();
    Waypoint w;
    w.position = joints_of(p, roll);
    // Joint velocity: J^-1 times the tip velocity along the segment.
    const double depth = p.norm();
    const Eigen::Vector3d pv = v * dir;
    const double rho2 = p.y() * p.y() + p.z() * p.z();
    w.velocity[kInsertion] = depth > 0.0 ? p.dot(pv) / depth : 0.0;
    // phi = asin(x / |p|): dphi = (xdot |p| - x d|p|) / (|p|^2 cos phi) = (xdot - x ddepth/|p|) /
    // sqrt(y^2+z^2)
    w.velocity[kPhi] =
        rho2 > 0.0 ? (pv.x() - p.x() * w.velocity[kInsertion] / depth) / std::sqrt(rho2) : 0.0;
    w.velocity[kPsi] = rho2 > 0.0 ? (p.z() * pv.y() - p.y() * pv.z()) / rho2 : 0.0;
    w.velocity[kRoll] = 0.0;
    return std::make_pair(w, path.s_mm[i] + s);
  };
  size_t seg = 0;
  const int count = static_cast<int>(std::floor(end / period_s + 1e-9));
  for (int k = 0; k <= count; ++k) {
    const double t = k * period_s;
    auto [w, s] = state_at(t, &seg);
    w.utime = t0_utime + static_cast<int64_t>(std::llround(t * 1e6));
    out.push_back(w);
    if (s_out) s_out->push_back(s);
  }
  // The end of the path itself, if it is within reach and not already the last waypoint.
  // (Velocities below: from the waypoints' own positions.)
  if (path.duration_s() <= max_duration_s && end - count * period_s > 1e-4) {
    auto [w, s] = state_at(end, &seg);
    w.utime = t0_utime + static_cast<int64_t>(std::llround(end * 1e6));
    // A sliver of a last segment (the stop just after a sample) would brake within it: the
    // end takes the last sample's place instead.
    if (out.size() > 1 && end - count * period_s < 0.5 * period_s) {
      out.pop_back();
      if (s_out) s_out->pop_back();
    }
    if (w.utime > out.back().utime) {
      out.push_back(w);
      if (s_out) s_out->push_back(s);
    }
  }
  // Interior velocities by central differences of the waypoints themselves: the polyline's
  // direction jumps at its vertices, and cubics whose end velocities disagree with their
  // chords accelerate hard; these agree with them (the first velocity, the splice, and the last,
  // at rest or at the profile's speed, stay).
  for (size_t k = 1; k + 1 < out.size(); ++k) {
    const double h = static_cast<double>(out[k + 1].utime - out[k - 1].utime) * 1e-6;
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      out[k].velocity[u] = (out[k + 1].position[u] - out[k - 1].position[u]) / h;
    }
  }
  return out;
}

}  // namespace vitreo::planner
