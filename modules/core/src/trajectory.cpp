#include "vitreo/core/trajectory.hpp"

namespace vitreo {
namespace {

template <typename Points, typename TimeOf, typename PosOf, typename VelOf>
JointSample hermite(const Points& points, int64_t utime, size_t* hint, TimeOf time_of, PosOf pos_of,
                    VelOf vel_of) {
  JointSample out;
  const size_t n = points.size();
  if (n == 0) return out;
  // Outside the span: at rest at the nearer end. At an end itself: that waypoint, velocity
  // included (a trajectory whose first point moves does not start at rest).
  auto copy_end = [&](size_t i, bool with_velocity) {
    for (int j = 0; j < kNumJoints; ++j) {
      out.position[static_cast<size_t>(j)] = pos_of(points[i], j);
      if (with_velocity) out.velocity[static_cast<size_t>(j)] = vel_of(points[i], j);
    }
  };
  if (utime <= time_of(points[0])) {
    copy_end(0, utime == time_of(points[0]));
    return out;
  }
  if (utime >= time_of(points[n - 1])) {
    copy_end(n - 1, utime == time_of(points[n - 1]));
    return out;
  }
  size_t i = (hint && *hint + 1 < n && time_of(points[*hint]) <= utime) ? *hint : 0;
  while (i + 1 < n && time_of(points[i + 1]) <= utime) ++i;
  if (hint) *hint = i;
  const double h = static_cast<double>(time_of(points[i + 1]) - time_of(points[i])) * 1e-6;
  const double s = static_cast<double>(utime - time_of(points[i])) * 1e-6 / h;
  const double s2 = s * s, s3 = s2 * s;
  const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2,
               h11 = s3 - s2;
  const double d00 = (6 * s2 - 6 * s) / h, d10 = 3 * s2 - 4 * s + 1, d01 = (-6 * s2 + 6 * s) / h,
               d11 = 3 * s2 - 2 * s;
  for (int j = 0; j < kNumJoints; ++j) {
    const double p0 = pos_of(points[i], j), p1 = pos_of(points[i + 1], j);
    const double v0 = vel_of(points[i], j), v1 = vel_of(points[i + 1], j);
    out.position[static_cast<size_t>(j)] = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1;
    out.velocity[static_cast<size_t>(j)] = d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1;
  }
  return out;
}

}  // namespace

double HermiteCubic::max_abs_d1(double s0) const {
  double m = std::max(std::abs(d1(s0)), std::abs(d1(1.0)));
  if (std::abs(c3) > 1e-15) {
    const double s = -c2 / (3.0 * c3);
    if (s > s0 && s < 1.0) m = std::max(m, std::abs(d1(s)));
  }
  return m;
}

HermiteCubic hermite_cubic(double p0, double v0, double p1, double v1, double h_s) {
  return {p0, h_s * v0, 3.0 * (p1 - p0) - h_s * (2.0 * v0 + v1), 2.0 * (p0 - p1) + h_s * (v0 + v1)};
}

JointSample sample_waypoints(const std::vector<Waypoint>& waypoints, int64_t utime, size_t* hint) {
  return hermite(
      waypoints, utime, hint, [](const Waypoint& w) { return w.utime; },
      [](const Waypoint& w, int j) { return w.position[static_cast<size_t>(j)]; },
      [](const Waypoint& w, int j) { return w.velocity[static_cast<size_t>(j)]; });
}

JointSample sample_message(const vitreo::trajectory_t& trajectory, int64_t utime, size_t* hint) {
  return hermite(
      trajectory.points, utime, hint, [](const vitreo::trajectory_point_t& p) { return p.utime; },
      [](const vitreo::trajectory_point_t& p, int j) { return p.joint_position[j]; },
      [](const vitreo::trajectory_point_t& p, int j) { return p.joint_velocity[j]; });
}

std::vector<Waypoint> waypoints_from_message(const vitreo::trajectory_t& trajectory) {
  std::vector<Waypoint> out(trajectory.points.size());
  for (size_t i = 0; i < out.size(); ++i) {
    out[i].utime = trajectory.points[i].utime;
    for (int j = 0; j < kNumJoints; ++j) {
      out[i].position[static_cast<size_t>(j)] = trajectory.points[i].joint_position[j];
      out[i].velocity[static_cast<size_t>(j)] = trajectory.points[i].joint_velocity[j];
    }
  }
  return out;
}

void waypoints_to_message(const std::vector<Waypoint>& waypoints,
                          vitreo::trajectory_t* trajectory) {
  trajectory->num_points = static_cast<int32_t>(waypoints.size());
  trajectory->points.resize(waypoints.size());
  for (size_t i = 0; i < waypoints.size(); ++i) {
    trajectory->points[i].utime = waypoints[i].utime;
    for (int j = 0; j < kNumJoints; ++j) {
      trajectory->points[i].joint_position[j] = waypoints[i].position[static_cast<size_t>(j)];
      trajectory->points[i].joint_velocity[j] = waypoints[i].velocity[static_cast<size_t>(j)];
    }
  }
}

}  // namespace vitreo
