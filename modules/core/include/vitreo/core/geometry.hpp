#pragma once
// Frames and the direction convention (docs/architecture.md).
//
// RCM frame: origin at the scleral entry point, +z along the nominal insertion direction.
// The instrument direction for angles (phi, psi) is
//   d(phi, psi) = (sin phi, sin psi cos phi, cos psi cos phi)     (the paper's eq. 9)
// and the tip is at p = z d for insertion depth z [mm].

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

namespace vitreo {

/// d(phi, psi) from the angles' sines and cosines (for callers that have them already).
inline Eigen::Vector3d direction_of(double sin_phi, double cos_phi, double sin_psi,
                                    double cos_psi) {
  return {sin_phi, sin_psi * cos_phi, cos_psi * cos_phi};
}

/// Instrument direction d(phi, psi), a unit vector.
inline Eigen::Vector3d direction(double phi, double psi) {
  return direction_of(std::sin(phi), std::cos(phi), std::sin(psi), std::cos(psi));
}

/// Tip position for direction angles and insertion depth z [mm].
/// Direction i of n spread evenly over the unit sphere (the Fibonacci lattice).
inline Eigen::Vector3d fibonacci_direction(int i, int n) {
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  const double z = 1.0 - (2.0 * i + 1.0) / n;
  const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
  const double a = golden * i;
  return {r * std::cos(a), r * std::sin(a), z};
}

inline Eigen::Vector3d tip_position(double phi, double psi, double depth_mm) {
  return depth_mm * direction(phi, psi);
}

/// Direction angles and depth of a point in the RCM frame (inverse of tip_position for
/// |phi| < pi/2 and points not at the origin).
struct DirectionDepth {
  double phi = 0.0;
  double psi = 0.0;
  double depth_mm = 0.0;
};
inline DirectionDepth to_direction_depth(const Eigen::Vector3d& p) {
  DirectionDepth out;
  out.depth_mm = p.norm();
  if (out.depth_mm <= 0.0) return out;
  out.phi = std::asin(std::clamp(p.x() / out.depth_mm, -1.0, 1.0));
  out.psi = std::atan2(p.y(), p.z());
  return out;
}

/// Standard normal quantile: the z with P(N(0,1) <= z) = p, for p in (0, 1).
double normal_quantile(double p);

/// Multiplier of sigma for a confidence bound. One-sided: P(x >= r - k sigma) = confidence.
/// Two-sided: P(|x - r| <= k sigma) = confidence. For 99.99 %: 3.719 and 3.891.
enum class BoundSide { kOneSided, kTwoSided };
double sigma_multiplier(double confidence, BoundSide side);

}  // namespace vitreo
