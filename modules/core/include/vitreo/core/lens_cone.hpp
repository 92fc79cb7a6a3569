#pragma once
// The lens exclusion cone (docs/planner.md, docs/supervisor.md). The robot cannot see the lens, so
// the stack keeps the whole instrument out of the cone of rays from the entry point that meet the
// nominal lens, inflated by a margin and by the instrument's radius.
//
// The lens is a spheroid (centre c, axis a, equatorial radius R, half thickness h). Inflating
// its semi-axes by m gives a spheroid that contains every point within m of the original, so
// the test is conservative. In the RCM frame the ray x = t d (t > 0) meets the inflated spheroid
// (x - c)^T M (x - c) = 1 iff
//     B > 0 and B^2 - A C >= 0,   A = d^T M d,  B = d^T M c,  C = c^T M c - 1,
// which is an elliptic cone with apex at the entry point (C > 0: the entry is outside the lens).
// Since the shaft lies along d from the entry point to the tip, a direction outside the cone
// keeps the tip and the whole shaft clear of the lens.

#include <Eigen/Core>

#include "vitreo/core/config/procedure_config.hpp"

namespace vitreo {

class LensCone {
 public:
  /// extra_margin_mm is added to the lens's own margin (e.g. the instrument radius).
  LensCone(const LensConfig& lens, double extra_margin_mm);

  /// True if the ray from the entry point along d (need not be unit) meets the inflated lens.
  bool blocks(const Eigen::Vector3d& d) const { return value(d) >= 0.0; }

  /// A smooth signed measure, >= 0 inside the cone and < 0 outside: (B^2 - A C) / |d|^4 for
  /// B > 0, else -(A C) / |d|^4 - B^2 / |d|^4 (always negative: the lens is behind the ray).
  double value(const Eigen::Vector3d& d) const;

  /// Smallest angle [rad] between d and any ray of the cone's surface, positive outside the
  /// cone and negative inside; the nearest crossing on 64 great circles through d (a march of
  /// 0.02 rad, then bisection to ~1e-6 rad), so never less than the true angle, and where the
  /// cone's surface is flat across the circles' spacing at most 1 / cos(2.8 deg) = 1.0012 times
  /// it. Costs a few thousand value() calls: for planning and evaluation, not for 1 kHz checks.
  double angular_clearance_rad(const Eigen::Vector3d& d) const;

  const Eigen::Vector3d& centre_mm() const { return centre_; }
  const Eigen::Matrix3d& shape() const { return shape_; }  // M of the inflated spheroid

 private:
  Eigen::Vector3d centre_;
  Eigen::Matrix3d shape_;
  double c_term_;  // c^T M c - 1
};

}  // namespace vitreo
