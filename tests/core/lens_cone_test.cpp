// The lens cone against an oracle that shares none of its algebra: a ray from the entry point is
// in the cone iff it meets the inflated spheroid, found by a ternary search along the ray in the
// lens's own frame ((radial / R)^2 + (along / H)^2 <= 1, R and H the inflated semi-axes). The
// planner, the safety check and the simulator's working volume all use LensCone, so their tests of
// the lens rest on this one.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <random>

#include "vitreo/core/lens_cone.hpp"

namespace vitreo {
namespace {

// The smallest value of the spheroid's implicit function along the ray t d, t >= 0 (up to
// 40 mm, past the far side of any eye): <= 1 where the ray meets it. Along a ray the function
// is a convex quadratic in t, so a ternary search finds its minimum to rounding.
double smallest_implicit_along(const LensConfig& lens, double extra_margin_mm,
                               const Eigen::Vector3d& d) {
  const double margin = lens.margin_mm + extra_margin_mm;
  const double radius = lens.equatorial_radius_mm + margin;
  const double half_thickness = lens.half_thickness_mm + margin;
  const Eigen::Vector3d centre(lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]);
  const Eigen::Vector3d axis =
      Eigen::Vector3d(lens.axis[0], lens.axis[1], lens.axis[2]).normalized();
  const Eigen::Vector3d unit = d.normalized();
  auto implicit = [&](double t) {
    const Eigen::Vector3d offset = t * unit - centre;
    const double along = offset.dot(axis);
    const double radial = (offset - along * axis).norm();
    return std::pow(radial / radius, 2) + std::pow(along / half_thickness, 2);
  };
  double lo = 0.0, hi = 40.0;
  for (int i = 0; i < 100; ++i) {  // (2/3)^100 of 40 mm: to rounding
    const double a = lo + (hi - lo) / 3.0, b = hi - (hi - lo) / 3.0;
    if (implicit(a) < implicit(b)) {
      hi = b;
    } else {
      lo = a;
    }
  }
  return implicit(0.5 * (lo + hi));
}

TEST(LensCone, BlocksExactlyTheRaysThatMeetTheInflatedLens) {
  const LensConfig lens;  // the default configuration's
  const double extra_margin_mm = 0.25;
  const LensCone cone(lens, extra_margin_mm);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal;
  const Eigen::Vector3d towards_lens =
      Eigen::Vector3d(lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]).normalized();
  int inside = 0, outside = 0, grazing = 0;
  for (int k = 0; k < 1200; ++k) {
    // Half of the rays near the lens's direction (both sides of the cone's surface), half anywhere
    // (most of them far from it, some pointing away from the lens: behind the entry point).
    Eigen::Vector3d d(normal(rng), normal(rng), normal(rng));
    if (k % 2 == 0) d = towards_lens + 0.6 * d.normalized() * std::abs(normal(rng));
    const double smallest = smallest_implicit_along(lens, extra_margin_mm, d);
    // Rays within rounding of tangent are left undecided.
    if (std::abs(smallest - 1.0) < 1e-9) {
      ++grazing;
      continue;
    }
    const bool meets = smallest < 1.0;
    EXPECT_EQ(cone.blocks(d), meets) << "ray (" << d.transpose() << "), smallest " << smallest;
    EXPECT_EQ(cone.blocks(3.7 * d), meets) << "the ray's length does not matter";
    // The angular clearance has the sign of the side the ray is on.
    EXPECT_EQ(cone.angular_clearance_rad(d) < 0.0, meets) << "ray (" << d.transpose() << ")";
    ++(meets ? inside : outside);
  }
  // Both sides well sampled, and few rays left undecided by the oracle.
  EXPECT_GT(inside, 200);
  EXPECT_GT(outside, 400);
  EXPECT_LT(grazing, 3);
}

TEST(LensCone, TheAngularClearanceIsTheAngleToTheNearestRayOfTheOtherSide) {
  const LensConfig lens;
  const LensCone cone(lens, 0.25);
  auto meets = [&](const Eigen::Vector3d& d) {
    return smallest_implicit_along(lens, 0.25, d) < 1.0;
  };
  const Eigen::Vector3d towards_lens =
      Eigen::Vector3d(lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]).normalized();
  const Eigen::Vector3d across = towards_lens.unitOrthogonal();
  for (double tilt : {0.0, 0.2, 0.35, 0.5, 0.8}) {
    const Eigen::Vector3d d = std::cos(tilt) * towards_lens + std::sin(tilt) * across;
    const double clearance = cone.angular_clearance_rad(d);
    const bool d_meets = meets(d);
    EXPECT_EQ(clearance < 0.0, d_meets) << "tilt " << tilt;
    // Brute force on the great circles the clearance searches (64 headings about d, from the
    // same basis): along each, the first angle, on a 1 mrad march refined by bisection to
    // 1e-7 rad, where the oracle's side changes; the nearest of them.
    const Eigen::Vector3d u = d.unitOrthogonal(), w = d.cross(u);
    double nearest = M_PI;
    for (int heading = 0; heading < 64; ++heading) {
      const double h = 2.0 * M_PI * heading / 64;
      const Eigen::Vector3d t = std::cos(h) * u + std::sin(h) * w;
      auto at = [&](double angle) { return std::cos(angle) * d + std::sin(angle) * t; };
      for (double angle = 1e-3; angle < 1.2; angle += 1e-3) {
        if (meets(at(angle)) == d_meets) continue;
        double lo = angle - 1e-3, hi = angle;
        while (hi - lo > 1e-7) {
          const double mid = 0.5 * (lo + hi);
          (meets(at(mid)) == d_meets ? lo : hi) = mid;
        }
        nearest = std::min(nearest, hi);
        break;
      }
    }
    ASSERT_LT(nearest, 1.2) << "tilt " << tilt << ": no crossing found";
    // Before, the search stopped at its last whole 0.02 rad step below the best so far and
    // missed nearer crossings between the two: 0.5535 instead of 0.5500 rad at tilt 0.2, and
    // 0.0902 instead of 0.0840 at tilt 0.8.
    EXPECT_NEAR(std::abs(clearance), nearest, 1e-5) << "tilt " << tilt;
  }
}

}  // namespace
}  // namespace vitreo
