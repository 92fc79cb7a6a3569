#include "vitreo/core/safety/safety_check.hpp"

#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/ellipsoid.h>
#include <fcl/narrowphase/distance.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "vitreo/core/config.hpp"
#include "vitreo/core/geometry.hpp"

namespace vitreo::safety {

namespace {
constexpr double kClearanceCapMm = 2.0;  // check_pose's clearance saturates this far above the need
constexpr int kMaxRefinement = 64;       // samples that may replace one that only its slack failed
}  // namespace

const char* fault_name(Fault fault) {
  switch (fault) {
    case Fault::kNone:
      return "none";
    case Fault::kNoModel:
      return "no retina model";
    case Fault::kNonFinite:
      return "non-finite value";
    case Fault::kTiming:
      return "bad timing";
    case Fault::kJointLimit:
      return "joint limit";
    case Fault::kVelocityLimit:
      return "velocity limit";
    case Fault::kAccelerationLimit:
      return "acceleration limit";
    case Fault::kTrocar:
      return "trocar zone";
    case Fault::kLensCone:
      return "lens cone";
    case Fault::kLensShaft:
      return "shaft near the lens";
    case Fault::kOutsideModel:
      return "outside the model";
    case Fault::kMargin:
      return "margin";
  }
  return "unknown";
}

std::string PathReport::describe(int64_t reference_utime) const {
  if (ok()) return "ok";
  char text[200];
  std::snprintf(text, sizeof(text), "%s at t%+.3f s (segment %d): %.4g, limit %.4g",
                fault_name(fault), static_cast<double>(utime - reference_utime) * 1e-6, segment,
                value, limit);
  return text;
}

struct SafetyCheck::Lens {
  std::shared_ptr<fcl::Ellipsoidd> ellipsoid;
  fcl::Transform3d pose = fcl::Transform3d::Identity();
  // For the cheap bound: the map of the spheroid onto the unit ball about its centre, and its
  // smallest and largest semi-axes.
  Eigen::Matrix3d to_unit_ball = Eigen::Matrix3d::Identity();
  double smallest_semi_axis_mm = 0.0, largest_semi_axis_mm = 0.0;
};

namespace {

// Range of the cubic over [s0, 1] (extremes at the ends or at roots of p').
void cubic_range(const HermiteCubic& c, double s0, double* lo, double* hi) {
  *lo = std::min(c.at(s0), c.at(1.0));
  *hi = std::max(c.at(s0), c.at(1.0));
  const double a = 3.0 * c.c3, b = 2.0 * c.c2, cc = c.c1;
  auto consider = [&](double s) {
    if (s > s0 && s < 1.0) {
      *lo = std::min(*lo, c.at(s));
      *hi = std::max(*hi, c.at(s));
    }
  };
  if (std::abs(a) < 1e-15) {
    if (std::abs(b) > 1e-15) consider(-cc / b);
  } else {
    const double disc = b * b - 4.0 * a * cc;
    if (disc >= 0.0) {
      const double r = std::sqrt(disc);
      consider((-b + r) / (2.0 * a));
      consider((-b - r) / (2.0 * a));
    }
  }
}

}  // namespace

SafetyCheck::SafetyCheck(const ProcedureConfig& procedure, const SafetyCheckConfig& config,
                         const RobotModel& robot)
    : procedure_(procedure),
      config_(config),
      robot_(robot),
      cone_(procedure.lens, procedure.instrument_radius_mm),
      k_sigma_(sigma_multiplier(procedure.confidence, BoundSide::kOneSided)),
      lens_(std::make_unique<Lens>()) {
  // The tip must lie on the insertion axis at the insertion depth (RCM kinematics).
  if (const std::string problem = robot_.rcm_problem(); !problem.empty()) {
    throw config::Error(problem + "; the safety check needs one");
  }
  const LensConfig& lens = procedure.lens;
  lens_->ellipsoid = std::make_shared<fcl::Ellipsoidd>(
      lens.equatorial_radius_mm, lens.equatorial_radius_mm, lens.half_thickness_mm);
  const Eigen::Vector3d axis(lens.axis[0], lens.axis[1], lens.axis[2]);
  lens_->pose.linear() =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis.normalized())
          .toRotationMatrix();
  lens_->pose.translation() =
      Eigen::Vector3d(lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]);
  const Eigen::Vector3d semi_axes(lens.equatorial_radius_mm, lens.equatorial_radius_mm,
                                  lens.half_thickness_mm);
  lens_->to_unit_ball = semi_axes.cwiseInverse().asDiagonal() * lens_->pose.linear().transpose();
  lens_->smallest_semi_axis_mm = semi_axes.minCoeff();
  lens_->largest_semi_axis_mm = semi_axes.maxCoeff();
}

SafetyCheck::~SafetyCheck() = default;

std::shared_ptr<const BoundSurface> SafetyCheck::make_surface(const RetinaModel& model) const {
  BoundSurfaceOptions options;
  options.subdivision = config_.mesh_subdivision;
  options.threads = surface_threads_;
  return std::make_shared<const BoundSurface>(model, k_sigma_, options, surface_.get());
}

void SafetyCheck::set_model(const RetinaModel& model) { surface_ = make_surface(model); }

PoseReport SafetyCheck::check_pose(const JointVector& q, double extra_clearance_mm) const {
  PoseReport r =
      check_pose_knowing(q, extra_clearance_mm, -std::numeric_limits<double>::infinity());
  // Where the surface was asked (the direction is in the model's domain).
  if (r.fault == Fault::kNone || r.fault == Fault::kMargin)
    r.sigma_mm = surface_->sigma_mm(q[kPhi], q[kPsi]);
  return r;
}

PoseReport SafetyCheck::check_pose_knowing(const JointVector& q, double extra_clearance_mm,
                                           double known_tip_mm) const {
  PoseReport r;
  r.required_clearance_mm = procedure_.safety_margin_mm + extra_clearance_mm;
  for (double v : q) {
    if (!std::isfinite(v)) {
      r.fault = Fault::kNonFinite;
      return r;
    }
  }
  if (!robot_.within_limits(q)) {
    r.fault = Fault::kJointLimit;
    return r;
  }
  const Eigen::Isometry3d tip = robot_.tip_pose(q);
  r.tip_mm = tip.translation();
  r.depth_mm = q[kInsertion];
  if (r.depth_mm < procedure_.trocar_end_depth_mm - config_.trocar_tolerance_mm) {
    r.fault = Fault::kTrocar;
    return r;
  }
  const Eigen::Vector3d axis = direction(q[kPhi], q[kPsi]);
  r.lens_cone_value = cone_.value(axis);
  if (r.lens_cone_value >= 0.0) {
    r.fault = Fault::kLensCone;
    return r;
  }
  if (!surface_) {
    r.fault = Fault::kNoModel;
    return r;
  }
  if (!surface_->in_domain(q[kPhi], q[kPsi])) {
    r.fault = Fault::kOutsideModel;
    return r;
  }
  if (known_tip_mm >= r.required_clearance_mm) {
    r.tip_clearance_mm = known_tip_mm;
    return r;
  }
  // The answer saturates 2 mm above what is asked: enough to pass, cheap far from the retina.
  r.tip_clearance_mm = surface_->sphere_clearance_mm(r.tip_mm, procedure_.instrument_radius_mm,
                                                     r.required_clearance_mm + kClearanceCapMm);
  if (!(r.tip_clearance_mm >= r.required_clearance_mm)) r.fault = Fault::kMargin;
  return r;
}

double tip_travel_bound_mm(const JointVector& a, const JointVector& b) {
  return std::max(a[kInsertion], b[kInsertion]) *
             (std::abs(b[kPhi] - a[kPhi]) + std::abs(b[kPsi] - a[kPsi])) +
         std::abs(b[kInsertion] - a[kInsertion]);
}

double SafetyCheck::stop_duration_s(const JointVector& v, double fraction) const {
  return robot_.synchronized_stop_s(v, fraction);
}

namespace {
// q + v t: where the joints' straight line along v is after t.
JointVector along(const JointVector& q, const JointVector& v, double t_s) {
  JointVector end = q;
  for (size_t u = 0; u < end.size(); ++u) end[u] += v[u] * t_s;
  return end;
}
}  // namespace

JointVector SafetyCheck::stop_end(const JointVector& q, const JointVector& v,
                                  double fraction) const {
  return along(q, v, 0.5 * stop_duration_s(v, fraction));
}

JointVector SafetyCheck::stop_reach(const JointVector& q, const JointVector& v,
                                    double fraction) const {
  return along(q, v, config_.command_coast_s + 0.5 * stop_duration_s(v, fraction));
}

PoseReport SafetyCheck::check_stop(const JointVector& q, const JointVector& q_stop,
                                   double extra_clearance_mm, double path_clearance_mm) const {
  const PoseReport start = check_pose(q, extra_clearance_mm + path_clearance_mm);
  if (!start.ok()) return start;
  // (Written so that a non-finite stop end goes on to its own check and fails there.)
  if (tip_travel_bound_mm(q, q_stop) <= 1e-9) return start;
  const PoseReport end = check_pose(q_stop, path_clearance_mm);
  if (!end.ok()) return end;
  auto at = [&](double f) {
    JointVector x;
    for (size_t u = 0; u < x.size(); ++u) x[u] = q[u] + f * (q_stop[u] - q[u]);
    return x;
  };
  // Bisection where the bound between two checked poses is not enough, depth first (an
  // explicit stack of at most kStopDepth + 1 pieces: no allocation).
  struct Piece {
    double from, to, c_from, c_to;
    int depth;
  };
  std::array<Piece, kStopDepth + 2> stack;
  size_t size = 0;
  stack[size++] = {0.0, 1.0, start.tip_clearance_mm, end.tip_clearance_mm, 0};
  const double margin = procedure_.safety_margin_mm + path_clearance_mm;
  while (size > 0) {
    const Piece p = stack[--size];
    const double travel = tip_travel_bound_mm(at(p.from), at(p.to));
    const double between = clearance_between_mm(p.c_from, p.c_to, travel);
    if (between >= margin) continue;
    const double mid = 0.5 * (p.from + p.to);
    PoseReport r = check_pose(at(mid), path_clearance_mm);
    if (!r.ok()) return r;
    if (p.depth == kStopDepth) {
      r.fault = Fault::kMargin;
      r.tip_clearance_mm = between;
      r.required_clearance_mm = margin;
      return r;
    }
    stack[size++] = {mid, p.to, r.tip_clearance_mm, p.c_to, p.depth + 1};
    stack[size++] = {p.from, mid, p.c_from, r.tip_clearance_mm, p.depth + 1};
  }
  return start;
}

double SafetyCheck::tip_clearance_mm(const JointVector& q, double cap_mm) const {
  if (!surface_) return -std::numeric_limits<double>::infinity();
  return surface_->sphere_clearance_mm(robot_.tip_position(q), procedure_.instrument_radius_mm,
                                       cap_mm);
}

double SafetyCheck::shaft_lens_distance_mm(const JointVector& q) const {
  const double depth = std::max(q[kInsertion], 1e-6);
  const Eigen::Vector3d axis = direction(q[kPhi], q[kPsi]);
  // FCL capsules are centred on their origin along local z; the hemispherical ends reach one
  // radius beyond the entry point and the tip, which only makes the check stricter.
  fcl::Capsuled shaft(procedure_.instrument_radius_mm, depth);
  fcl::Transform3d pose = fcl::Transform3d::Identity();
  pose.linear() =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  pose.translation() = 0.5 * depth * axis;
  fcl::DistanceRequestd request;
  request.enable_signed_distance = true;
  fcl::DistanceResultd result;
  fcl::distance(&shaft, pose, lens_->ellipsoid.get(), lens_->pose, request, result);
  return result.min_distance;
}

double SafetyCheck::shaft_lens_distance_lower_bound_mm(const JointVector& q) const {
  const Eigen::Vector3d tip = std::max(q[kInsertion], 1e-6) * direction(q[kPhi], q[kPsi]);
  // Distance from the origin to the segment a -> b.
  auto nearest = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    const Eigen::Vector3d d = b - a;
    return (a + std::clamp(-a.dot(d) / d.squaredNorm(), 0.0, 1.0) * d).norm();
  };
  // The shaft's axis runs from the entry point (the origin) to the tip; seen from the lens's
  // centre, and in the coordinates that make the lens the unit ball. The lens lies within the
  // sphere of its largest semi-axis, and a point x with |M (x - c)| = m lies at least
  // a_min (m - 1) from it.
  const Eigen::Vector3d from = -lens_->pose.translation(), to = tip - lens_->pose.translation();
  const double outside_sphere = nearest(from, to) - lens_->largest_semi_axis_mm;
  const double outside_ball = lens_->smallest_semi_axis_mm *
                              (nearest(lens_->to_unit_ball * from, lens_->to_unit_ball * to) - 1.0);
  return std::max(outside_sphere, outside_ball) - procedure_.instrument_radius_mm;
}

double SafetyCheck::shaft_lens_distance_or_bound_mm(const JointVector& q, double enough_mm) const {
  const double bound = shaft_lens_distance_lower_bound_mm(q);
  return bound >= enough_mm ? bound : shaft_lens_distance_mm(q);
}

bool SafetyCheck::check_sample(const JointVector& q, double slack_mm, int segment, int64_t utime,
                               PathReport* report, SampleFloors* floors) const {
  ++report->samples;
  const double known_tip_mm = floors ? floors->tip_mm : -std::numeric_limits<double>::infinity();
  if (!(known_tip_mm >= procedure_.safety_margin_mm + slack_mm)) ++report->distance_queries;
  const PoseReport pose = check_pose_knowing(q, slack_mm, known_tip_mm);
  if (std::isfinite(pose.tip_clearance_mm)) {
    report->min_tip_clearance_mm =
        std::min(report->min_tip_clearance_mm, pose.tip_clearance_mm - slack_mm);
  }
  auto fail = [&](Fault fault, double value, double limit) {
    report->fault = fault;
    report->segment = segment;
    report->utime = utime;
    report->value = value;
    report->limit = limit;
    return false;
  };
  switch (pose.fault) {
    case Fault::kNone:
      break;
    case Fault::kMargin:
      return fail(pose.fault, pose.tip_clearance_mm, pose.required_clearance_mm);
    case Fault::kTrocar:
      return fail(pose.fault, pose.depth_mm, procedure_.trocar_end_depth_mm);
    case Fault::kLensCone:
      return fail(pose.fault, pose.lens_cone_value, 0.0);
    default:
      return fail(pose.fault, 0.0, 0.0);
  }
  const double shaft_limit = procedure_.lens.margin_mm + slack_mm;
  const double shaft = floors && floors->shaft_mm >= shaft_limit
                           ? floors->shaft_mm
                           : shaft_lens_distance_or_bound_mm(q, shaft_limit);
  report->min_shaft_lens_mm = std::min(report->min_shaft_lens_mm, shaft - slack_mm);
  if (!(shaft >= shaft_limit)) return fail(Fault::kLensShaft, shaft, shaft_limit);
  if (floors) *floors = {pose.tip_clearance_mm, shaft};
  return true;
}

PathReport SafetyCheck::check_motion(const JointVector& a, const JointVector& b) const {
  PathReport report;
  for (int j = 0; j < kNumJoints; ++j) {
    if (!std::isfinite(a[static_cast<size_t>(j)]) || !std::isfinite(b[static_cast<size_t>(j)])) {
      report.fault = Fault::kNonFinite;
      return report;
    }
  }
  // Tip path length <= z_max (|d phi| + |d psi|) + |d z| for the RCM kinematics.
  const double z_max = std::max(a[kInsertion], b[kInsertion]);
  const double length = z_max * (std::abs(b[kPhi] - a[kPhi]) + std::abs(b[kPsi] - a[kPsi])) +
                        std::abs(b[kInsertion] - a[kInsertion]);
  const double step = config_.path_step_mm;
  const int n = std::max(1, static_cast<int>(std::ceil(length / step)));
  const double slack = 0.5 * std::min(step, length / n);
  SampleFloors floors;
  for (int k = 0; k <= n; ++k) {
    const double s = static_cast<double>(k) / n;
    JointVector q;
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      q[u] = a[u] + s * (b[u] - a[u]);
    }
    floors.travel(2.0 * slack);  // the tip's travel from the sample before at most
    if (!check_sample(q, slack, 0, 0, &report, &floors)) return report;
  }
  return report;
}

PathReport SafetyCheck::check_waypoints(const std::vector<Waypoint>& w, int64_t from_utime) const {
  PathReport report;
  auto fail = [&](Fault fault, int segment, int64_t utime, double value, double limit) {
    report.fault = fault;
    report.segment = segment;
    report.utime = utime;
    report.value = value;
    report.limit = limit;
    return report;
  };
  if (w.empty()) return fail(Fault::kTiming, -1, 0, 0.0, 0.0);
  constexpr double kRelTol = 1e-9;
  for (size_t i = 0; i < w.size(); ++i) {
    const int seg = static_cast<int>(i);
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      if (!std::isfinite(w[i].position[u]) || !std::isfinite(w[i].velocity[u])) {
        return fail(Fault::kNonFinite, seg, w[i].utime, 0.0, 0.0);
      }
      const JointLimits& l = robot_.limits(j);
      if (std::abs(w[i].velocity[u]) > l.velocity * (1.0 + kRelTol)) {
        return fail(Fault::kVelocityLimit, seg, w[i].utime, w[i].velocity[u], l.velocity);
      }
    }
    if (!robot_.within_limits(w[i].position))
      return fail(Fault::kJointLimit, seg, w[i].utime, 0.0, 0.0);
    if (i > 0 && w[i].utime <= w[i - 1].utime)
      return fail(Fault::kTiming, seg, w[i].utime, 0.0, 0.0);
  }
  const double step = config_.path_step_mm;
  if (w.size() == 1 || from_utime >= w.back().utime) {
    // A single point (or only the end is left): a pose.
    const Waypoint& last = w.back();
    check_sample(last.position, 0.0, static_cast<int>(w.size()) - 1, last.utime, &report);
    return report;
  }
  SampleFloors floors;
  for (size_t i = 0; i + 1 < w.size(); ++i) {
    const Waypoint& p = w[i];
    const Waypoint& n = w[i + 1];
    if (n.utime <= from_utime) continue;
    const int seg = static_cast<int>(i);
    const double h = static_cast<double>(n.utime - p.utime) * 1e-6;
    const double s0 = from_utime > p.utime ? static_cast<double>(from_utime - p.utime) /
                                                 static_cast<double>(n.utime - p.utime)
                                           : 0.0;
    HermiteCubic cubic[kNumJoints];
    double speed[kNumJoints];
    for (int j = 0; j < kNumJoints; ++j) {
      const auto u = static_cast<size_t>(j);
      const JointLimits& l = robot_.limits(j);
      cubic[j] = hermite_cubic(p.position[u], p.velocity[u], n.position[u], n.velocity[u], h);
      double lo = 0.0, hi = 0.0;
      cubic_range(cubic[j], 0.0, &lo, &hi);
      if (lo < l.lower || hi > l.upper) {
        return fail(Fault::kJointLimit, seg, p.utime, lo < l.lower ? lo : hi,
                    lo < l.lower ? l.lower : l.upper);
      }
      speed[j] = cubic[j].max_abs_d1(0.0) / h;
      if (speed[j] > l.velocity * (1.0 + kRelTol)) {
        return fail(Fault::kVelocityLimit, seg, p.utime, speed[j], l.velocity);
      }
      const double accel = cubic[j].max_abs_d2() / (h * h);
      if (accel > l.acceleration * (1.0 + kRelTol)) {
        return fail(Fault::kAccelerationLimit, seg, p.utime, accel, l.acceleration);
      }
    }
    // Trocar exactly: the smallest depth of the cubic on the checked part.
    double z_lo = 0.0, z_hi = 0.0;
    cubic_range(cubic[kInsertion], s0, &z_lo, &z_hi);
    if (z_lo < procedure_.trocar_end_depth_mm - config_.trocar_tolerance_mm) {
      return fail(Fault::kTrocar, seg, p.utime, z_lo, procedure_.trocar_end_depth_mm);
    }
    // Geometry at samples no more than `step` of tip travel apart.
    const double tip_speed = z_hi * (speed[kPhi] + speed[kPsi]) + speed[kInsertion];
    const double length = tip_speed * h * (1.0 - s0);
    const int count = std::max(1, static_cast<int>(std::ceil(length / step)));
    const double slack = 0.5 * length / count;
    auto sample = [&](double s, double slack_mm, SampleFloors* carried = nullptr) {
      JointVector q;
      for (int j = 0; j < kNumJoints; ++j) q[static_cast<size_t>(j)] = cubic[j].at(s);
      const int64_t t =
          p.utime + static_cast<int64_t>(std::llround(s * static_cast<double>(n.utime - p.utime)));
      return check_sample(q, slack_mm, seg, t, &report, carried);
    };
    // Every segment's first sample too, though the segment before ended there: it must clear
    // the margin by this segment's slack, and a short slow segment's end cleared only its own
    // (an accepted trajectory came 2-3 um inside the margin just after such a join).
    const double ds = (1.0 - s0) / count;
    for (int k = 0; k <= count; ++k) {
      const double s = s0 + ds * k;
      // At most length / count of tip travel from the sample before; the first is where the
      // segment before ended (up to rounding).
      floors.travel(k == 0 ? 1e-9 : 2.0 * slack);
      if (sample(s, slack, &floors)) continue;
      // A sample clear of the margin itself but not of the margin plus its slack (half the
      // travel to its neighbours): check its part of the segment again, m samples finer. A robot
      // resting 10 um beyond a bound that moved in could otherwise not leave it at all: the
      // first segment of every motion from there needed 16 um.
      const double gap_mm = report.value - procedure_.safety_margin_mm;
      if (report.fault != Fault::kMargin || !(gap_mm > 0.0)) return report;
      const double a = std::max(s0, s - 0.5 * ds), b = std::min(1.0, s + 0.5 * ds);
      const double width_mm = length * (b - a) / (1.0 - s0);  // tip travel over [a, b]
      const int m = static_cast<int>(std::ceil(width_mm / gap_mm));
      if (m > kMaxRefinement) return report;
      for (int i = 0; i < m; ++i) {
        if (!sample(a + (b - a) * (i + 0.5) / m, 0.5 * width_mm / m)) return report;
      }
      report.fault = Fault::kNone;
      floors = SampleFloors();  // s itself proves nothing beyond its finer samples
    }
  }
  return report;
}

PathReport SafetyCheck::check_trajectory(const vitreo::trajectory_t& trajectory,
                                         int64_t from_utime) const {
  if (trajectory.num_points != static_cast<int32_t>(trajectory.points.size())) {
    PathReport report;
    report.fault = Fault::kTiming;
    return report;
  }
  return check_waypoints(waypoints_from_message(trajectory), from_utime);
}

}  // namespace vitreo::safety
