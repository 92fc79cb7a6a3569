#include "vitreo/core/lens_cone.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <stdexcept>

namespace vitreo {

LensCone::LensCone(const LensConfig& lens, double extra_margin_mm) {
  const double margin = lens.margin_mm + extra_margin_mm;
  const double equatorial = lens.equatorial_radius_mm + margin;
  const double half_thickness = lens.half_thickness_mm + margin;
  centre_ = Eigen::Vector3d(lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]);
  const Eigen::Vector3d axis =
      Eigen::Vector3d(lens.axis[0], lens.axis[1], lens.axis[2]).normalized();
  // M = (I - a a^T) / R^2 + a a^T / h^2
  const Eigen::Matrix3d along = axis * axis.transpose();
  shape_ = (Eigen::Matrix3d::Identity() - along) / (equatorial * equatorial) +
           along / (half_thickness * half_thickness);
  c_term_ = centre_.dot(shape_ * centre_) - 1.0;
  if (!(c_term_ > 0.0)) {
    throw std::invalid_argument("lens cone: the entry point lies inside the inflated lens");
  }
}

double LensCone::value(const Eigen::Vector3d& d) const {
  const double n2 = d.squaredNorm();
  const double a = d.dot(shape_ * d);
  const double b = d.dot(shape_ * centre_);
  if (b > 0.0) return (b * b - a * c_term_) / (n2 * n2);
  return -(a * c_term_ + b * b) / (n2 * n2);
}

double LensCone::angular_clearance_rad(const Eigen::Vector3d& d_in) const {
  const Eigen::Vector3d d = d_in.normalized();
  const bool inside = blocks(d);
  // Search great circles through d in many directions for the nearest sign change.
  Eigen::Vector3d u = d.unitOrthogonal();
  const Eigen::Vector3d w = d.cross(u);
  constexpr int kHeadings = 64;
  constexpr double kStep = 0.02;  // rad, coarse march before bisection
  double best = M_PI;
  for (int k = 0; k < kHeadings; ++k) {
    const double heading = 2.0 * M_PI * k / kHeadings;
    const Eigen::Vector3d t = std::cos(heading) * u + std::sin(heading) * w;
    auto at = [&](double angle) { return std::cos(angle) * d + std::sin(angle) * t; };
    // March up to the best so far, that angle itself included: a crossing between the last
    // whole step and it is nearer than the best (stopping at the last whole step missed such
    // crossings, by up to a step).
    double lo = 0.0;
    for (int step = 1; lo < best; ++step) {
      const double angle = std::min(step * kStep, best);
      if (blocks(at(angle)) != inside) {
        double hi = angle;
        for (int i = 0; i < 40; ++i) {
          const double mid = 0.5 * (lo + hi);
          if (blocks(at(mid)) != inside)
            hi = mid;
          else
            lo = mid;
        }
        best = std::min(best, hi);
        break;
      }
      lo = angle;
    }
  }
  return inside ? -best : best;
}

}  // namespace vitreo
