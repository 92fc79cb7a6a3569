#include "vitreo/robot_sim/eye_model.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

#include "vitreo/core/geometry.hpp"
#include "vitreo/robot_sim/random.hpp"

namespace vitreo::robot_sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

/// Unit direction from the retina's centre for [horizontal, vertical] angles away from the
/// posterior pole (-z): nasal (+x) and superior (+y) positive.
Eigen::Vector3d retina_direction(const std::array<double, 2>& position_deg) {
  const double h = position_deg[0] * kDeg, v = position_deg[1] * kDeg;
  return {std::sin(h) * std::cos(v), std::sin(v), -std::cos(h) * std::cos(v)};
}

/// max over x in [0, 1] of 6 n x^(2n-1) (1 - x^(2n))^2: the steepest slope of the profile
/// (1 - (r/R)^(2n))^3 per unit height and per unit R.
double profile_max_slope(double n) {
  double best = 0.0;
  constexpr int kSamples = 4000;
  for (int i = 1; i < kSamples; ++i) {
    const double x = static_cast<double>(i) / kSamples;
    const double x2n = std::pow(x, 2.0 * n);
    best = std::max(best, 6.0 * n * std::pow(x, 2.0 * n - 1.0) * (1.0 - x2n) * (1.0 - x2n));
  }
  return best;
}

/// max over x in (0, 1) of max(|f''(x)|, |f'(x) / x|) for f(x) = (1 - x^(2n))^3: a bound of the
/// profile's Hessian per unit height and per unit R^2 (f'' across, f'/x along circles).
double profile_max_curvature(double n) {
  double best = 0.0;
  constexpr int kSamples = 4000;
  for (int i = 1; i < kSamples; ++i) {
    const double x = static_cast<double>(i) / kSamples;
    const double x2n = std::pow(x, 2.0 * n), one = 1.0 - x2n;
    const double d1 = -6.0 * n * std::pow(x, 2.0 * n - 1.0) * one * one;
    const double d2 = -6.0 * n * (2.0 * n - 1.0) * std::pow(x, 2.0 * n - 2.0) * one * one +
                      24.0 * n * n * std::pow(x, 4.0 * n - 2.0) * one;
    best = std::max({best, std::abs(d2), std::abs(d1 / x)});
  }
  return best;
}

constexpr double kMinExponent = 1.0, kMaxExponent = 12.0;

/// The exponent n whose profile has the given steepest slope per unit height / R; NaN if none.
double exponent_for_slope(double slope_per_height_radius) {
  double lo = kMinExponent, hi = kMaxExponent;
  if (slope_per_height_radius < profile_max_slope(lo) ||
      slope_per_height_radius > profile_max_slope(hi)) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  for (int i = 0; i < 50; ++i) {
    const double mid = 0.5 * (lo + hi);
    (profile_max_slope(mid) < slope_per_height_radius ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

Eigen::Matrix3d rotation_y(double angle_rad) {
  return Eigen::AngleAxisd(angle_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
}

Eigen::Matrix3d ellipsoid_shape(const EyePreset& p) {
  const Eigen::Matrix3d r = rotation_y(p.retina.tilt_deg * kDeg);
  Eigen::Vector3d inv2;
  for (int i = 0; i < 3; ++i) inv2[i] = 1.0 / (p.retina.semi_axes_mm[i] * p.retina.semi_axes_mm[i]);
  return r * inv2.asDiagonal() * r.transpose();
}

double ellipsoid_radius(const Eigen::Matrix3d& a, const Eigen::Vector3d& u) {
  return 1.0 / std::sqrt(u.dot(a * u));
}

/// Landmarks along the entry meridian, on the outer globe (retina ellipsoid + wall).
struct Meridian {
  Eigen::Vector3d centre;
  Eigen::Matrix3d shape;
  Eigen::Vector3d meridian;  // unit, in the xy plane
  double wall = 0.0;
  Eigen::Vector3d direction(double polar) const {
    return std::cos(polar) * Eigen::Vector3d::UnitZ() + std::sin(polar) * meridian;
  }
  Eigen::Vector3d outer(double polar) const {
    const Eigen::Vector3d u = direction(polar);
    return centre + (ellipsoid_radius(shape, u) + wall) * u;
  }
  double lateral(double polar) const { return outer(polar).head<2>().norm(); }
};

Meridian make_meridian(const EyePreset& p) {
  Meridian m;
  m.centre = Eigen::Vector3d(p.retina.centre_mm[0], p.retina.centre_mm[1], p.retina.centre_mm[2]);
  m.shape = ellipsoid_shape(p);
  const double clock = p.entry.clock_h * 30.0 * kDeg;
  m.meridian = Eigen::Vector3d(std::sin(clock), std::cos(clock), 0.0);
  m.wall = p.entry.wall_thickness_mm;
  return m;
}

/// Polar angle of the limbus on the meridian, or NaN if the globe is narrower than the limbus.
double limbus_polar(const Meridian& m, double limbus_radius) {
  double lo = 0.0, hi = M_PI / 2;
  if (m.lateral(hi) < limbus_radius) return std::numeric_limits<double>::quiet_NaN();
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (m.lateral(mid) < limbus_radius ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

/// Polar angle reached `arc_mm` along the outer globe behind the limbus (NaN past the pole).
double polar_behind_limbus(const Meridian& m, double limbus, double arc_mm) {
  constexpr double kStep = 1e-4;
  double polar = limbus, travelled = 0.0;
  Eigen::Vector3d previous = m.outer(polar);
  while (polar < M_PI) {
    const Eigen::Vector3d next = m.outer(polar + kStep);
    const double step = (next - previous).norm();
    if (travelled + step >= arc_mm) return polar + kStep * (arc_mm - travelled) / step;
    travelled += step;
    polar += kStep;
    previous = next;
  }
  return std::numeric_limits<double>::quiet_NaN();
}

double angle_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

/// Distance along -z from the eye-frame origin to the retina ellipsoid (the posterior pole).
double posterior_pole_z(const EyePreset& p) {
  const Eigen::Matrix3d a = ellipsoid_shape(p);
  const Eigen::Vector3d c(p.retina.centre_mm[0], p.retina.centre_mm[1], p.retina.centre_mm[2]);
  const Eigen::Vector3d d = -Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d o = -c;  // origin relative to the centre
  const double qa = d.dot(a * d), qb = o.dot(a * d), qc = o.dot(a * o) - 1.0;
  const double t = (-qb + std::sqrt(std::max(0.0, qb * qb - qa * qc))) / qa;
  return -t;
}

/// Feature seeds are tried for points up to this far from the retina: the band in which
/// closest() is exact (tested to 1 um against brute force up to 3 mm).
constexpr double kSeedBandMm = 3.5;

/// |(a, b)| without std::hypot's overflow care (slow, and needless at millimetre scale).
inline double length2(double a, double b) { return std::sqrt(a * a + b * b); }

/// Signed distance from (y0, y1) to the ellipse (x0/e0)^2 + (x1/e1)^2 = 1 (y0, y1 >= 0), with its
/// closest point; < 0 inside. The root of Eberly's function by safeguarded Newton.
double ellipse_distance(double e0, double e1, double y0, double y1, double* x0, double* x1) {
  bool swapped = false;
  if (e1 > e0) {
    std::swap(e0, e1);
    std::swap(y0, y1);
    swapped = true;
  }
  double c0 = 0.0, c1 = 0.0;
  const double inside_value = (y0 / e0) * (y0 / e0) + (y1 / e1) * (y1 / e1) - 1.0;
  if (y1 > 0.0) {
    if (y0 > 0.0) {
      // Closest point x_i = e_i^2 y_i / (t + e_i^2) with F(t) = sum (e_i y_i / (t + e_i^2))^2 - 1 =
      // 0, t in (-e1^2, inf), F decreasing.
      auto f = [&](double t, double* derivative) {
        const double a0 = e0 * y0 / (t + e0 * e0), a1 = e1 * y1 / (t + e1 * e1);
        *derivative = -2.0 * (a0 * a0 / (t + e0 * e0) + a1 * a1 / (t + e1 * e1));
        return a0 * a0 + a1 * a1 - 1.0;
      };
      // Bracket: inside, F(-e1^2 + e1 y1) >= 0 (its second term alone is 1) and F(0) < 0;
      // outside, F(0) > 0 and F(e0 |y|) <= 0.
      double lo = 0.0, hi = 0.0;
      if (inside_value < 0.0) {
        lo = -e1 * e1 + e1 * y1;
        hi = 0.0;
      } else {
        lo = 0.0;
        hi = e0 * length2(y0, y1);
      }
      // Start from the radial projection x = y / g(y), g = |(y0/e0, y1/e1)|: if it were the
      // closest point, y - x = t (x0/e0^2, x1/e1^2), so t = +-|y - x| / |(x0/e0^2, x1/e1^2)|.
      const double g = length2(y0 / e0, y1 / e1);
      const double p0 = y0 / g, p1 = y1 / g;
      const double normal = length2(p0 / (e0 * e0), p1 / (e1 * e1));
      const double guess = std::copysign(length2(y0 - p0, y1 - p1) / normal, g - 1.0);
      double t = std::clamp(guess, lo, hi);
      for (int i = 0; i < 80; ++i) {
        double d = 0.0;
        const double value = f(t, &d);
        if (value > 0.0)
          lo = t;
        else
          hi = t;
        if (value == 0.0) break;
        double next = t - value / d;
        if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
        if (std::abs(next - t) <= 1e-14 * std::max(1.0, std::abs(t)) ||
            hi - lo <= 1e-15 * std::max(1.0, std::abs(t))) {
          t = next;
          break;
        }
        t = next;
      }
      c0 = e0 * e0 * y0 / (t + e0 * e0);
      c1 = e1 * e1 * y1 / (t + e1 * e1);
    } else {
      c0 = 0.0;
      c1 = e1;
    }
  } else {
    const double numer = e0 * y0, denom = e0 * e0 - e1 * e1;
    if (numer < denom) {
      const double xde = numer / denom;
      c0 = e0 * xde;
      c1 = e1 * std::sqrt(std::max(0.0, 1.0 - xde * xde));
    } else {
      c0 = e0;
      c1 = 0.0;
    }
  }
  double distance = length2(c0 - y0, c1 - y1);
  if (inside_value < 0.0) distance = -distance;
  if (swapped) std::swap(c0, c1);
  *x0 = c0;
  *x1 = c1;
  return distance;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Preset validation (geometry)

void EyePreset::validate(
    const std::function<void(const std::string&, const std::string&)>& fail) const {
  for (double a : retina.semi_axes_mm) {
    if (!(a >= 5.0 && a <= 20.0)) fail("retina.semi_axes_mm", "expected radii in [5, 20] mm");
  }
  auto positive = [&](double v, const std::string& field) {
    if (!(v > 0.0) || !std::isfinite(v)) fail(field, "must be a positive number");
  };
  auto non_negative = [&](double v, const std::string& field) {
    if (!(v >= 0.0) || !std::isfinite(v)) fail(field, "must be >= 0");
  };
  positive(fovea.width_mm, "fovea.width_mm");
  non_negative(fovea.depth_mm, "fovea.depth_mm");
  positive(optic_disc.radius_mm, "optic_disc.radius_mm");
  non_negative(optic_disc.cup_radius_mm, "optic_disc.cup_radius_mm");
  non_negative(optic_disc.cup_depth_mm, "optic_disc.cup_depth_mm");
  non_negative(optic_disc.rim_height_mm, "optic_disc.rim_height_mm");
  if (optic_disc.cup_radius_mm >= optic_disc.radius_mm) {
    fail("optic_disc.cup_radius_mm", "must be smaller than radius_mm");
  }
  positive(staphyloma.radius_mm, "staphyloma.radius_mm");
  non_negative(staphyloma.depth_mm, "staphyloma.depth_mm");
  non_negative(deviations.amplitude_mm, "deviations.amplitude_mm");
  positive(deviations.spacing_mm, "deviations.spacing_mm");
  positive(lens.equatorial_radius_mm, "lens.equatorial_radius_mm");
  positive(lens.posterior_half_thickness_mm, "lens.posterior_half_thickness_mm");
  positive(lens.anterior_half_thickness_mm, "lens.anterior_half_thickness_mm");
  positive(entry.limbus_radius_mm, "entry.limbus_radius_mm");
  positive(entry.behind_limbus_mm, "entry.behind_limbus_mm");
  non_negative(entry.wall_thickness_mm, "entry.wall_thickness_mm");
  positive(trocar_protrusion_mm, "trocar.protrusion_mm");

  if (fovea.depth_mm > 0.0) {
    const double needed =
        std::tan(fovea.max_slope_deg * kDeg) * (0.5 * fovea.width_mm) / fovea.depth_mm;
    if (!std::isfinite(exponent_for_slope(needed))) {
      const double lo =
          std::atan(profile_max_slope(kMinExponent) * fovea.depth_mm / (0.5 * fovea.width_mm));
      const double hi =
          std::atan(profile_max_slope(kMaxExponent) * fovea.depth_mm / (0.5 * fovea.width_mm));
      fail("fovea.max_slope_deg", "a pit of this depth and width has a wall slope in [" +
                                      std::to_string(lo / kDeg) + ", " + std::to_string(hi / kDeg) +
                                      "] deg");
    }
  }

  const Meridian m = make_meridian(*this);
  const double limbus = limbus_polar(m, entry.limbus_radius_mm);
  if (!std::isfinite(limbus)) {
    fail("entry.limbus_radius_mm",
         "the limbus is wider than the globe: the entry point would be off the globe");
  }
  const double entry_polar = polar_behind_limbus(m, limbus, entry.behind_limbus_mm);
  if (!std::isfinite(entry_polar) || entry_polar > M_PI / 2) {
    fail("entry.behind_limbus_mm",
         "the entry point would be off the globe's front half (behind the equator or past the "
         "pole)");
  }
  const double ora_polar = polar_behind_limbus(m, limbus, ora_serrata_behind_limbus_mm);
  if (!std::isfinite(ora_polar)) {
    fail("ora_serrata_behind_limbus_mm", "the ora serrata would be off the globe");
  }
  if (ora_serrata_behind_limbus_mm <= entry.behind_limbus_mm) {
    fail("entry.behind_limbus_mm",
         "the entry point must lie in front of the ora serrata (pars plana)");
  }
  // The retina spans polar angles beyond the ora serrata's: a feature must lie wholly on it.
  const double mean_radius =
      (retina.semi_axes_mm[0] + retina.semi_axes_mm[1] + retina.semi_axes_mm[2]) / 3.0;
  auto on_retina = [&](const std::array<double, 2>& position, double radius_mm,
                       const std::string& field) {
    const double polar = angle_between(retina_direction(position), Eigen::Vector3d::UnitZ());
    if (polar - radius_mm / mean_radius < ora_polar) {
      fail(field, "outside the retina (it ends at the ora serrata, " +
                      std::to_string(180.0 - ora_polar / kDeg) + " deg from the posterior pole)");
    }
  };
  on_retina(fovea.position_deg, 0.5 * fovea.width_mm, "fovea.position_deg");
  on_retina(optic_disc.position_deg, optic_disc.radius_mm, "optic_disc.position_deg");
  if (staphyloma.depth_mm > 0.0)
    on_retina(staphyloma.position_deg, staphyloma.radius_mm, "staphyloma.position_deg");

  // The lens must sit inside the globe, clear of the retina, and away from the entry point.
  const double pole = posterior_pole_z(*this);
  const TrueLens true_lens(*this, pole);
  const Eigen::Matrix3d shape = ellipsoid_shape(*this);
  const Eigen::Vector3d centre(retina.centre_mm[0], retina.centre_mm[1], retina.centre_mm[2]);
  for (const Eigen::Vector3d& q : true_lens.surface_samples(24, 12)) {
    const Eigen::Vector3d w = q - centre;
    if (w.norm() > ellipsoid_radius(shape, w.normalized()) - 0.5) {
      fail("lens.vitreous_chamber_depth_mm",
           "the lens would reach within 0.5 mm of the globe wall");
    }
  }
  const Eigen::Vector3d u_entry = m.direction(entry_polar);
  const Eigen::Vector3d entry_point = centre + ellipsoid_radius(shape, u_entry) * u_entry;
  if (true_lens.signed_distance_mm(entry_point) < 1.0) {
    fail("entry.behind_limbus_mm", "the entry point would lie within 1 mm of the lens");
  }
}

// ---------------------------------------------------------------------------------------------
// The deviation field: a uniform cubic B-spline in R^3, evaluated at scale * u.

struct RetinaShape::Field {
  double spacing = 1.0, inv_spacing = 1.0, origin = 0.0;
  int n = 0;
  double input_scale = 1.0;  // mm per unit of u
  double output_scale = 0.0;
  double mean = 0.0;
  std::vector<double> control;

  static void basis(double t, double w[4], double dw[4], double ddw[4]) {
    const double s = 1.0 - t, t2 = t * t, t3 = t2 * t;
    w[0] = s * s * s / 6.0;
    w[1] = (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0;
    w[2] = (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0;
    w[3] = t3 / 6.0;
    if (dw) {
      dw[0] = -0.5 * s * s;
      dw[1] = 1.5 * t2 - 2.0 * t;
      dw[2] = -1.5 * t2 + t + 0.5;
      dw[3] = 0.5 * t2;
    }
    if (ddw) {
      ddw[0] = s;
      ddw[1] = 3.0 * t - 2.0;
      ddw[2] = -3.0 * t + 1.0;
      ddw[3] = t;
    }
  }

  /// Lattice cell and local coordinates of x (mm).
  void locate(const Eigen::Vector3d& x, int index[3], double local[3]) const {
    for (int a = 0; a < 3; ++a) {
      const double g = (x[a] - origin) * inv_spacing;
      const double f = std::floor(g);
      index[a] = static_cast<int>(f) - 1;
      local[a] = g - f;
      assert(index[a] >= 0 && index[a] + 3 < n);
    }
  }

  double raw_value(const Eigen::Vector3d& x) const {
    int idx[3];
    double t[3], wx[4], wy[4], wz[4];
    locate(x, idx, t);
    basis(t[0], wx, nullptr, nullptr);
    basis(t[1], wy, nullptr, nullptr);
    basis(t[2], wz, nullptr, nullptr);
    double value = 0.0;
    for (int a = 0; a < 4; ++a) {
      double sa = 0.0;
      for (int b = 0; b < 4; ++b) {
        const double* c =
            &control[static_cast<size_t>(((idx[0] + a) * n + idx[1] + b) * n + idx[2])];
        sa += wy[b] * (wz[0] * c[0] + wz[1] * c[1] + wz[2] * c[2] + wz[3] * c[3]);
      }
      value += wx[a] * sa;
    }
    return value;
  }

  /// Value and gradient of the raw B-spline at x (per mm).
  double raw_gradient(const Eigen::Vector3d& x, Eigen::Vector3d* g) const {
    int idx[3];
    double t[3], wx[4], dwx[4], wy[4], dwy[4], wz[4], dwz[4];
    locate(x, idx, t);
    basis(t[0], wx, dwx, nullptr);
    basis(t[1], wy, dwy, nullptr);
    basis(t[2], wz, dwz, nullptr);
    double v = 0, gx = 0, gy = 0, gz = 0;
    for (int a = 0; a < 4; ++a) {
      double t00 = 0, t10 = 0, t01 = 0;
      for (int b = 0; b < 4; ++b) {
        const double* c =
            &control[static_cast<size_t>(((idx[0] + a) * n + idx[1] + b) * n + idx[2])];
        const double s0 = wz[0] * c[0] + wz[1] * c[1] + wz[2] * c[2] + wz[3] * c[3];
        const double s1 = dwz[0] * c[0] + dwz[1] * c[1] + dwz[2] * c[2] + dwz[3] * c[3];
        t00 += wy[b] * s0;
        t10 += dwy[b] * s0;
        t01 += wy[b] * s1;
      }
      v += wx[a] * t00;
      gx += dwx[a] * t00;
      gy += wx[a] * t10;
      gz += wx[a] * t01;
    }
    *g = Eigen::Vector3d(gx, gy, gz) * inv_spacing;
    return v;
  }

  /// Value, gradient and Hessian of the raw B-spline at x (per mm).
  void raw_derivatives(const Eigen::Vector3d& x, double* v, Eigen::Vector3d* g,
                       Eigen::Matrix3d* h) const {
    int idx[3];
    double t[3], wx[4], dwx[4], ddwx[4], wy[4], dwy[4], ddwy[4], wz[4], dwz[4], ddwz[4];
    locate(x, idx, t);
    basis(t[0], wx, dwx, ddwx);
    basis(t[1], wy, dwy, ddwy);
    basis(t[2], wz, dwz, ddwz);
    double v000 = 0, v100 = 0, v010 = 0, v001 = 0, v200 = 0, v020 = 0, v002 = 0, v110 = 0, v101 = 0,
           v011 = 0;
    for (int a = 0; a < 4; ++a) {
      double t00 = 0, t10 = 0, t20 = 0, t01 = 0, t11 = 0, t02 = 0;
      for (int b = 0; b < 4; ++b) {
        const double* c =
            &control[static_cast<size_t>(((idx[0] + a) * n + idx[1] + b) * n + idx[2])];
        const double s0 = wz[0] * c[0] + wz[1] * c[1] + wz[2] * c[2] + wz[3] * c[3];
        const double s1 = dwz[0] * c[0] + dwz[1] * c[1] + dwz[2] * c[2] + dwz[3] * c[3];
        const double s2 = ddwz[0] * c[0] + ddwz[1] * c[1] + ddwz[2] * c[2] + ddwz[3] * c[3];
        t00 += wy[b] * s0;
        t10 += dwy[b] * s0;
        t20 += ddwy[b] * s0;
        t01 += wy[b] * s1;
        t11 += dwy[b] * s1;
        t02 += wy[b] * s2;
      }
      v000 += wx[a] * t00;
      v100 += dwx[a] * t00;
      v200 += ddwx[a] * t00;
      v010 += wx[a] * t10;
      v020 += wx[a] * t20;
      v110 += dwx[a] * t10;
      v001 += wx[a] * t01;
      v002 += wx[a] * t02;
      v101 += dwx[a] * t01;
      v011 += wx[a] * t11;
    }
    const double k = inv_spacing, k2 = k * k;
    *v = v000;
    *g = Eigen::Vector3d(v100, v010, v001) * k;
    *h << v200, v110, v101, v110, v020, v011, v101, v011, v002;
    *h *= k2;
  }
};

// ---------------------------------------------------------------------------------------------
// RetinaShape

RetinaShape::RetinaShape(const EyePreset& p) {
  centre_ = Eigen::Vector3d(p.retina.centre_mm[0], p.retina.centre_mm[1], p.retina.centre_mm[2]);
  shape_ = ellipsoid_shape(p);
  const auto& axes = p.retina.semi_axes_mm;
  sphere_radius_ = axes[0] == axes[1] && axes[1] == axes[2] ? axes[0] : 0.0;
  fovea_dir_ = retina_direction(p.fovea.position_deg);
  disc_dir_ = retina_direction(p.optic_disc.position_deg);
  bulge_dir_ = retina_direction(p.staphyloma.position_deg);

  auto add = [&](const Eigen::Vector3d& direction, double radius_mm, double height_mm,
                 double exponent) {
    if (height_mm == 0.0 || radius_mm <= 0.0) return;
    Bump b;
    b.direction = direction;
    const double local = ellipsoid_radius(shape_, direction);
    b.scale2 = (local / radius_mm) * (local / radius_mm);
    b.height = height_mm;
    b.exponent = exponent;
    b.cutoff_dot = 1.0 - 0.5 / b.scale2;  // chord^2 = 2 - 2 u.d < 1 / scale2
    b.support_rad = 2.0 * std::asin(std::min(1.0, 0.5 / std::sqrt(b.scale2)));
    b.cos_support = std::cos(b.support_rad);
    b.sin_support = std::sin(b.support_rad);
    // Chord and angle differ by < 2 % over a feature's support: 10 % allowance.
    b.slope_bound = 1.1 * std::abs(height_mm) * std::sqrt(b.scale2) * profile_max_slope(exponent);
    b.curvature_bound =
        1.1 * std::abs(height_mm) * b.scale2 * profile_max_curvature(exponent) + b.slope_bound;
    bumps_.push_back(b);
  };
  if (p.fovea.depth_mm > 0.0) {
    const double half_width = 0.5 * p.fovea.width_mm;
    const double n =
        exponent_for_slope(std::tan(p.fovea.max_slope_deg * kDeg) * half_width / p.fovea.depth_mm);
    add(fovea_dir_, half_width, p.fovea.depth_mm, std::isfinite(n) ? n : 1.0);
  }
  add(disc_dir_, p.optic_disc.radius_mm, -p.optic_disc.rim_height_mm, 1.0);
  add(disc_dir_, p.optic_disc.cup_radius_mm, p.optic_disc.cup_depth_mm, 1.0);
  add(bulge_dir_, p.staphyloma.radius_mm, p.staphyloma.depth_mm, 1.0);

  if (p.deviations.amplitude_mm > 0.0) {
    auto field = std::make_shared<Field>();
    Field& f = *field;
    f.input_scale =
        (p.retina.semi_axes_mm[0] + p.retina.semi_axes_mm[1] + p.retina.semi_axes_mm[2]) / 3.0;
    f.spacing = p.deviations.spacing_mm;
    f.inv_spacing = 1.0 / f.spacing;
    f.origin = -(f.input_scale + 2.0 * f.spacing);
    f.n = static_cast<int>(std::ceil(2.0 * f.input_scale / f.spacing)) + 7;
    f.control.resize(static_cast<size_t>(f.n) * static_cast<size_t>(f.n) *
                     static_cast<size_t>(f.n));
    Rng rng(p.deviations.seed, Stream::kAnatomy);
    for (double& c : f.control) c = rng.normal();
    constexpr int kSamples = 20000;
    double sum = 0.0;
    std::vector<double> values(kSamples);
    for (int i = 0; i < kSamples; ++i) {
      values[static_cast<size_t>(i)] =
          f.raw_value(f.input_scale * fibonacci_direction(i, kSamples));
      sum += values[static_cast<size_t>(i)];
    }
    f.mean = sum / kSamples;
    double largest = 0.0;
    for (double v : values) largest = std::max(largest, std::abs(v - f.mean));
    f.output_scale = largest > 0.0 ? p.deviations.amplitude_mm / largest : 0.0;
    field_ = field;
  }

  // Bounds of rho, of its slope and of its curvature: dense sampling of the smooth parts (with a
  // 25 % / 50 % allowance for what lies between samples, which are ~0.3 mm apart while the smooth
  // parts vary over millimetres) plus the bumps' analytic bounds.
  constexpr int kSamples = 40000;
  const double sample_angle = std::sqrt(4.0 * M_PI / kSamples);
  double slope = 0.0, curvature = 0.0;
  min_radius_ = std::numeric_limits<double>::infinity();
  max_radius_ = 0.0;
  for (int i = 0; i < kSamples; ++i) {
    const Eigen::Vector3d u = fibonacci_direction(i, kSamples);
    Eigen::Vector3d g;
    Eigen::Matrix3d h;
    ellipsoid(u, &g, &h);
    if (field_) {
      double fv = 0.0;
      Eigen::Vector3d fg;
      Eigen::Matrix3d fh;
      field_->raw_derivatives(field_->input_scale * u, &fv, &fg, &fh);
      g += field_->output_scale * field_->input_scale * fg;
      h += field_->output_scale * field_->input_scale * field_->input_scale * fh;
    }
    slope = std::max(slope, (g - g.dot(u) * u).norm());
    const Eigen::Vector3d e1 = u.unitOrthogonal(), e2 = u.cross(e1);
    const double radial = g.dot(u);
    Eigen::Matrix2d hs;
    hs << e1.dot(h * e1) - radial, e1.dot(h * e2), e2.dot(h * e1), e2.dot(h * e2) - radial;
    curvature = std::max(
        curvature,
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(hs).eigenvalues().cwiseAbs().maxCoeff());
    const double r = radius_mm(u);
    min_radius_ = std::min(min_radius_, r);
    max_radius_ = std::max(max_radius_, r);
  }
  smooth_slope_ = 1.25 * slope + 1e-6;
  smooth_curvature_ = 1.5 * curvature + 1e-6;
  // Bowl curvature of the smooth parts, 1/rho + (Hessian + slope terms) / rho^2 at the smallest
  // radius: within 0.9 of its inverse (and the band), closest() trusts a converged warm start.
  const double kappa =
      1.0 / min_radius_ + (smooth_curvature_ + 2.0 * smooth_slope_) / (min_radius_ * min_radius_);
  const double unique = std::min(kSeedBandMm, 0.9 / kappa);
  unique_distance2_ = unique * unique;
  max_slope_ = smooth_slope_;
  for (const Bump& b : bumps_) max_slope_ += b.slope_bound;
  min_radius_ -= max_slope_ * sample_angle;
  max_radius_ += max_slope_ * sample_angle;

  // Bounds of rho over each bump's support (sampled, widened by slope x sample spacing), so that
  // a query can tell when no point of a bump can be closer than what it has already found.
  for (Bump& b : bumps_) {
    constexpr int kCapSamples = 4000;
    const Eigen::Vector3d e1 = b.direction.unitOrthogonal(), e2 = b.direction.cross(e1);
    b.radius_lo = std::numeric_limits<double>::infinity();
    b.radius_hi = 0.0;
    b.ring_lo.fill(std::numeric_limits<double>::infinity());
    b.ring_hi.fill(0.0);
    for (int i = 0; i < kCapSamples; ++i) {
      const double angle = b.support_rad * std::sqrt((i + 0.5) / kCapSamples);
      const double azimuth = M_PI * (3.0 - std::sqrt(5.0)) * i;
      const Eigen::Vector3d u = std::cos(angle) * b.direction +
                                std::sin(angle) * (std::cos(azimuth) * e1 + std::sin(azimuth) * e2);
      const double r = radius_mm(u);
      b.radius_lo = std::min(b.radius_lo, r);
      b.radius_hi = std::max(b.radius_hi, r);
      const auto ring = static_cast<size_t>(
          std::min(Bump::kRings - 1, static_cast<int>(angle / b.support_rad * Bump::kRings)));
      b.ring_lo[ring] = std::min(b.ring_lo[ring], r);
      b.ring_hi[ring] = std::max(b.ring_hi[ring], r);
    }
    const double widen = max_slope_ * b.support_rad * std::sqrt(4.0 / kCapSamples) +
                         max_slope_ * b.support_rad / Bump::kRings;  // sample gap, ring edges
    b.radius_lo -= widen;
    b.radius_hi += widen;
    for (int ring = 0; ring < Bump::kRings; ++ring) {
      b.ring_lo[static_cast<size_t>(ring)] -= widen;
      b.ring_hi[static_cast<size_t>(ring)] += widen;
    }
  }
}

void RetinaShape::local_bounds(const Eigen::Vector3d& u, double angle_rad, double* slope,
                               double* curvature) const {
  *slope = smooth_slope_;
  *curvature = smooth_curvature_;
  const double ca = std::cos(angle_rad), sa = std::sin(angle_rad);
  for (const Bump& b : bumps_) {
    // Within reach if the angle to the bump's centre is below support + angle_rad.
    const double reach = b.support_rad + angle_rad;
    const double threshold = reach >= M_PI ? -1.0 : b.cos_support * ca - b.sin_support * sa;
    if (u.dot(b.direction) > threshold) {
      *slope += b.slope_bound;
      *curvature += b.curvature_bound;
    }
  }
}

double RetinaShape::ellipsoid(const Eigen::Vector3d& u, Eigen::Vector3d* gradient,
                              Eigen::Matrix3d* hessian) const {
  if (sphere_radius_ > 0.0) {  // the extension R / |x| at |u| = 1
    if (gradient) {
      *gradient = -sphere_radius_ * u;
      *hessian = sphere_radius_ * (3.0 * (u * u.transpose()) - Eigen::Matrix3d::Identity());
    }
    return sphere_radius_;
  }
  const Eigen::Vector3d au = shape_ * u;
  const double q = u.dot(au);
  const double inv_sqrt = 1.0 / std::sqrt(q);
  if (gradient) {
    const double inv_q = 1.0 / q;
    const double q32 = inv_sqrt * inv_q;
    *gradient = -q32 * au;
    *hessian = 3.0 * q32 * inv_q * (au * au.transpose()) - q32 * shape_;
  }
  return inv_sqrt;
}

void RetinaShape::add_bump(const Bump& b, const Eigen::Vector3d& u, double* value,
                           Eigen::Vector3d* gradient, Eigen::Matrix3d* hessian) {
  const double dot = u.dot(b.direction);
  if (dot <= b.cutoff_dot) return;
  const Eigen::Vector3d diff = u - b.direction;
  const double y = diff.squaredNorm() * b.scale2;
  if (y >= 1.0) return;
  const double n = b.exponent;
  double yn = 0.0, yn1 = 0.0, yn2 = 0.0;  // y^n, y^(n-1), y^(n-2)
  if (n == 1.0) {
    yn = y;
    yn1 = 1.0;
  } else if (y > 1e-300) {
    yn = std::exp(n * std::log(y));
    yn1 = yn / y;
    yn2 = yn1 / y;
  }
  const double one = 1.0 - yn;
  *value += b.height * one * one * one;
  if (!gradient) return;
  const double s1 = -3.0 * n * yn1 * one * one;
  const double s2 =
      (n == 1.0 ? 0.0 : -3.0 * n * (n - 1.0) * yn2 * one * one) + 6.0 * n * n * yn1 * yn1 * one;
  const Eigen::Vector3d dy = 2.0 * b.scale2 * diff;
  *gradient += b.height * s1 * dy;
  *hessian +=
      b.height * (s2 * (dy * dy.transpose()) + s1 * 2.0 * b.scale2 * Eigen::Matrix3d::Identity());
}

double RetinaShape::radius_mm(const Eigen::Vector3d& u) const {
  double value = ellipsoid(u, nullptr, nullptr);
  for (const Bump& b : bumps_) add_bump(b, u, &value, nullptr, nullptr);
  if (field_)
    value += field_->output_scale * (field_->raw_value(field_->input_scale * u) - field_->mean);
  return value;
}

void RetinaShape::radius_derivatives(const Eigen::Vector3d& u, double* value,
                                     Eigen::Vector3d* gradient, Eigen::Matrix3d* hessian) const {
  *value = ellipsoid(u, gradient, hessian);
  for (const Bump& b : bumps_) add_bump(b, u, value, gradient, hessian);
  if (field_) {
    double fv = 0.0;
    Eigen::Vector3d fg;
    Eigen::Matrix3d fh;
    field_->raw_derivatives(field_->input_scale * u, &fv, &fg, &fh);
    const double k = field_->output_scale;
    const double s = field_->input_scale;
    *value += k * (fv - field_->mean);
    *gradient += (k * s) * fg;
    *hessian += (k * s * s) * fh;
  }
}

double RetinaShape::radius_gradient(const Eigen::Vector3d& u, Eigen::Vector3d* gradient) const {
  double value = 0.0;
  if (sphere_radius_ > 0.0) {
    value = sphere_radius_;
    *gradient = -sphere_radius_ * u;
  } else {
    const Eigen::Vector3d au = shape_ * u;
    const double q = u.dot(au);
    const double inv_sqrt = 1.0 / std::sqrt(q);
    value = inv_sqrt;
    *gradient = -(inv_sqrt / q) * au;
  }
  Eigen::Matrix3d unused;
  for (const Bump& b : bumps_) {
    if (u.dot(b.direction) > b.cutoff_dot) add_bump(b, u, &value, gradient, &unused);
  }
  if (field_) {
    Eigen::Vector3d fg;
    const double fv = field_->raw_gradient(field_->input_scale * u, &fg);
    value += field_->output_scale * (fv - field_->mean);
    *gradient += (field_->output_scale * field_->input_scale) * fg;
  }
  return value;
}

double RetinaShape::radial_gap_mm(const Eigen::Vector3d& p, double pulse_mm) const {
  const Eigen::Vector3d w = p - centre_;
  const double s = w.norm();
  if (s < 1e-12) return min_radius_ + pulse_mm;
  return radius_mm(w / s) + pulse_mm - s;
}

std::optional<double> RetinaShape::ray_exit_mm(const Eigen::Vector3d& origin,
                                               const Eigen::Vector3d& dir_in, double max_mm,
                                               double pulse_mm, double clear_mm) const {
  // g(t) = |x(t) - c| - rho(x(t)) - pulse is > 0 outside. Each step is as long as a bound on
  // |g''| (from the local slope and curvature of rho) proves g cannot change sign: from g, g' and
  // K >= |g''|, g stays negative while g + g' h + K h^2 / 2 < 0. That is rigorous (no crossing is
  // skipped) and converges quadratically onto the crossing; Newton finishes it.
  const Eigen::Vector3d dir = dir_in.normalized();
  constexpr double kFinish = 1e-9;  // |g| below this: finish by Newton or hop over
  constexpr double kHop = 1e-6;     // hop across an entering crossing or away from the origin
  const double ball = min_radius_ + pulse_mm;
  bool inside_phase = false;
  double t = clear_mm > 0.0 ? clear_mm : 0.0;  // the ball of radius clear_mm is inside
  auto eval = [&](double at, double* s_out, Eigen::Vector3d* u_out, double* slope_out) {
    const Eigen::Vector3d w = origin + at * dir - centre_;
    const double s = w.norm();
    *s_out = s;
    if (s < 1e-9) {
      *u_out = -Eigen::Vector3d::UnitZ();
      *slope_out = 1.0;
      return -(min_radius_ + pulse_mm);
    }
    const Eigen::Vector3d u = w / s;
    Eigen::Vector3d grad;
    const double rho = radius_gradient(u, &grad);
    const Eigen::Vector3d tangential = grad - grad.dot(u) * u;
    *u_out = u;
    *slope_out = dir.dot(u - tangential / s);  // g'(t)
    return s - rho - pulse_mm;
  };
  auto safe_step = [&](double g, double gd, double s, const Eigen::Vector3d& u) {
    const double a = std::abs(g);
    const double directed = g < 0.0 ? gd : -gd;  // rate toward the crossing
    // Steps stay within cap * s, so |x - c| >= (1 - cap) s over the step, where
    // |g''| <= 1 / |x - c| + (curvature + 2 slope) / |x - c|^2 (the direction from the centre turns
    // at most 1 / |x - c| per mm and accelerates at most 2 / |x - c|^2 along the sphere).
    // Near the surface the steps are short, so a tighter cap gives a tighter bound.
    const double cap = std::clamp(3.0 * a / s, 0.02, 0.25);
    const double s_min = (1.0 - cap) * s;
    auto step_for = [&](double slope, double curvature) {
      const double k = 1.0 / s_min + (curvature + 2.0 * slope) / (s_min * s_min);
      return 2.0 * a / (directed + std::sqrt(directed * directed + 2.0 * k * a));
    };
    const double h1 = std::min(cap * s, step_for(smooth_slope_, smooth_curvature_));
    if (bumps_.empty()) return h1;
    double slope = 0.0, curvature = 0.0;
    local_bounds(u, std::asin(std::min(1.0, h1 / s)), &slope, &curvature);
    return std::min(h1, step_for(slope, curvature));
  };
  for (int iteration = 0; iteration < 100000; ++iteration) {
    if (t > max_mm) return std::nullopt;
    double s = 0.0, gd = 0.0;
    Eigen::Vector3d u;
    const double g = eval(t, &s, &u, &gd);
    if (g < 0.0) {
      inside_phase = true;
      if (-g < kFinish && gd > 0.0) {
        double tn = t, gn = g, gdn = gd;
        for (int k = 0; k < 20; ++k) {
          const double step = -gn / gdn;
          tn += step;
          if (std::abs(step) < 1e-15) break;
          double sn = 0.0;
          Eigen::Vector3d un;
          gn = eval(tn, &sn, &un, &gdn);
          if (!(gdn > 0.0)) break;
        }
        if (tn > max_mm) return std::nullopt;
        return std::max(tn, 0.0);
      }
      if (-g < kFinish) {
        t += kHop;  // at the surface but moving inward (e.g. starting at the entry point)
        continue;
      }
      if (s < ball) {
        t += std::max(ball - s, safe_step(g, gd, s, u));  // deep inside: a whole ball is inside
      } else {
        t += safe_step(g, gd, s, u);
      }
    } else {
      if (inside_phase) {
        // Only a hop can land outside: bisect back to the crossing.
        double lo = t - kHop, hi = t;
        for (int k = 0; k < 60; ++k) {
          const double mid = 0.5 * (lo + hi);
          double sm = 0.0, gm = 0.0;
          Eigen::Vector3d um;
          (eval(mid, &sm, &um, &gm) < 0.0 ? lo : hi) = mid;
        }
        return hi <= max_mm ? std::optional<double>(hi) : std::nullopt;
      }
      t += g < kFinish ? kHop : safe_step(g, gd, s, u);
    }
  }
  return std::nullopt;
}

double RetinaShape::newton_from(const Eigen::Vector3d& w, double pulse_mm,
                                Eigen::Vector3d* u_io) const {
  Eigen::Vector3d u = *u_io;
  // |r u - w|^2 directly: r^2 - 2 r u.w + w^2 cancels catastrophically near the surface.
  auto objective = [&](const Eigen::Vector3d& dir) {
    return ((radius_mm(dir) + pulse_mm) * dir - w).squaredNorm();
  };
  double f = std::numeric_limits<double>::quiet_NaN();
  for (int iteration = 0; iteration < 40; ++iteration) {
    double rho = 0.0;
    Eigen::Vector3d grad;
    Eigen::Matrix3d hess;
    radius_derivatives(u, &rho, &grad, &hess);
    const double r = rho + pulse_mm;
    const Eigen::Vector3d e1 = u.unitOrthogonal();
    const Eigen::Vector3d e2 = u.cross(e1);
    const double radial = grad.dot(u);
    const Eigen::Vector2d gr(grad.dot(e1), grad.dot(e2));
    Eigen::Matrix2d hr;
    hr << e1.dot(hess * e1) - radial, e1.dot(hess * e2), e2.dot(hess * e1),
        e2.dot(hess * e2) - radial;
    const double m = u.dot(w);
    const Eigen::Vector2d mi(e1.dot(w), e2.dot(w));
    f = (r * u - w).squaredNorm();
    const Eigen::Vector2d fg = 2.0 * (r - m) * gr - 2.0 * r * mi;
    Eigen::Matrix2d fh = 2.0 * gr * gr.transpose() + 2.0 * (r - m) * hr -
                         2.0 * (gr * mi.transpose() + mi * gr.transpose()) +
                         2.0 * r * m * Eigen::Matrix2d::Identity();
    // Keep the step a descent step: lift the Hessian's spectrum if it is not positive.
    const double half_trace = 0.5 * (fh(0, 0) + fh(1, 1));
    const double half_gap = 0.5 * (fh(0, 0) - fh(1, 1));
    const double lowest = half_trace - std::sqrt(half_gap * half_gap + fh(0, 1) * fh(0, 1));
    const double floor_value = 1e-6 * std::max(1.0, r * std::abs(m));
    if (lowest < floor_value) fh += (floor_value - lowest) * Eigen::Matrix2d::Identity();
    const double det = fh(0, 0) * fh(1, 1) - fh(0, 1) * fh(1, 0);
    Eigen::Vector2d step(-(fh(1, 1) * fg[0] - fh(0, 1) * fg[1]) / det,
                         -(fh(0, 0) * fg[1] - fh(1, 0) * fg[0]) / det);
    const double length = step.norm();
    constexpr double kMaxStep = 0.1;  // rad
    if (length > kMaxStep) step *= kMaxStep / length;
    double scale = 1.0;
    bool moved = false;
    for (int k = 0; k < 30; ++k) {
      const Eigen::Vector3d trial = (u + scale * (step[0] * e1 + step[1] * e2)).normalized();
      const double ft = objective(trial);
      if (ft <= f) {
        u = trial;
        f = ft;
        moved = true;
        break;
      }
      scale *= 0.5;
    }
    // Converged once the step is tiny. After a full Newton step (Hessian positive, not
    // shortened) of 1e-5 rad, quadratic convergence leaves ~1e-8 rad of direction error, whose
    // effect on the distance is of its square: far below 1e-9 mm. No further iteration needed.
    const double taken = scale * std::min(length, kMaxStep);
    if (!moved || taken < 1e-9) break;
    if (scale == 1.0 && length <= kMaxStep && lowest >= floor_value && taken < 1e-5) break;
  }
  *u_io = u;
  return f;
}

SurfaceDistance RetinaShape::closest(const Eigen::Vector3d& p, double pulse_mm,
                                     Eigen::Vector3d* warm_direction) const {
  // The closest point is a minimum of F(u) = |(rho(u) + pulse) u - w|^2 over directions u within
  // asin(D / |w|) of w's direction. Where the surface is smooth (ellipsoid and deviations, whose
  // bowls have focal lengths of several mm) F has one minimum there; the fovea, the disc and a
  // staphyloma are bowls with focal lengths down to ~0.5 mm, over which F can have several. So
  // Newton starts from the radial direction, from the caller's warm direction, and, for every
  // feature within reach, from seeds along the great circle through the feature's centre and w
  // (the feature is symmetric about its centre, so its minima lie near that circle).
  const Eigen::Vector3d w = p - centre_;
  const double s = w.norm();
  const Eigen::Vector3d radial =
      s > 1e-12 ? Eigen::Vector3d(w / s) : Eigen::Vector3d(-Eigen::Vector3d::UnitZ());
  Eigen::Vector3d best_u = radial;
  double best = std::numeric_limits<double>::infinity();
  auto try_seed = [&](const Eigen::Vector3d& seed) {
    Eigen::Vector3d u = seed;
    const double f = newton_from(w, pulse_mm, &u);
    if (f < best) {
      best = f;
      best_u = u;
    }
  };
  // The radial point is a retina point, so |gap| bounds the distance from above.
  const double gap = s > 1e-12 ? radius_mm(radial) + pulse_mm - s : min_radius_ + pulse_mm;
  const bool warm = warm_direction && warm_direction->squaredNorm() > 0.25;
  if (warm) try_seed(warm_direction->normalized());
  const bool in_band = std::abs(gap) < kSeedBandMm;

  // Features whose part of the retina could hold a point nearer than `best`: their centre is
  // within reach of p's direction and a lower bound of the distance to them is below best.
  auto relevant_features = [&](auto&& visit) {
    const double reach = s > 1e-12 ? std::asin(std::min(1.0, std::sqrt(best) / s)) : M_PI;
    const double cos_reach = std::cos(reach), sin_reach = std::sin(reach);
    for (size_t i = 0; i < bumps_.size(); ++i) {
      const Bump& b = bumps_[i];
      if (i > 0 && bumps_[i - 1].direction == b.direction) continue;  // same centre, same seeds
      const double total = b.support_rad + reach;
      const double threshold =
          total >= M_PI ? -1.0 : b.cos_support * cos_reach - b.sin_support * sin_reach;
      if (radial.dot(b.direction) <= threshold) continue;
      // Lower bound of the squared distance from p to the retina at angles [lo, hi] from the
      // bump's centre, whose radii lie in [r_lo, r_hi] (+ pulse).
      const double theta_p = std::acos(std::clamp(radial.dot(b.direction), -1.0, 1.0));
      auto lower2 = [&](double lo, double hi, double r_lo, double r_hi) {
        const double theta = std::max({0.0, lo - theta_p, theta_p - hi});
        const double along = s * std::cos(theta);
        const double nearest = std::clamp(along, r_lo + pulse_mm, r_hi + pulse_mm);
        return (along - nearest) * (along - nearest) + s * s * std::sin(theta) * std::sin(theta);
      };
      if (lower2(0.0, b.support_rad, b.radius_lo, b.radius_hi) >= best) continue;
      if (!visit(b, lower2)) return;
    }
  };

  // Away from the features the retina is smooth, with no bowl more curved than kappa: every
  // stationary point of F nearer than 1 / kappa is a minimum, so within that distance (and the
  // band) the connected piece of retina near p has one minimum, and a converged warm start found
  // it. Otherwise Newton also starts from the radial direction, and from seeds on the features.
  bool feature_near = false;
  relevant_features([&](const Bump&, auto&&) {
    feature_near = true;
    return false;
  });
  const bool settled = warm && !feature_near && best < unique_distance2_;
  if (!settled && (!warm || best > gap * gap || in_band)) try_seed(radial);
  if (!settled && (in_band || best < kSeedBandMm * kSeedBandMm)) {
    relevant_features([&](const Bump& b, auto&& lower2) {
      Eigen::Vector3d across = radial - radial.dot(b.direction) * b.direction;
      across = across.norm() > 1e-9 ? Eigen::Vector3d(across.normalized())
                                    : b.direction.unitOrthogonal();
      constexpr int kSeedsPerSide = 3;
      const double ring_width = b.support_rad / Bump::kRings;
      for (int k = -kSeedsPerSide; k <= kSeedsPerSide; ++k) {
        const double angle = 0.9 * b.support_rad * k / kSeedsPerSide;
        // A seed whose ring cannot hold anything nearer than what was found is not needed.
        const int ring = std::min(Bump::kRings - 1, static_cast<int>(std::abs(angle) / ring_width));
        const auto r = static_cast<size_t>(ring);
        if (lower2(ring * ring_width, (ring + 1) * ring_width, b.ring_lo[r], b.ring_hi[r]) >=
            best) {
          continue;
        }
        try_seed(std::cos(angle) * b.direction + std::sin(angle) * across);
      }
      return true;
    });
  }
  if (warm_direction) *warm_direction = best_u;
  SurfaceDistance out;
  out.closest_mm = surface_point(best_u, pulse_mm);
  const double distance = std::sqrt(std::max(0.0, best));
  out.distance_mm = gap >= 0.0 ? distance : -distance;
  return out;
}

// ---------------------------------------------------------------------------------------------
// TrueLens

TrueLens::TrueLens(const EyePreset& p, double posterior_pole_z_mm) {
  radius_ = p.lens.equatorial_radius_mm;
  posterior_ = p.lens.posterior_half_thickness_mm;
  anterior_ = p.lens.anterior_half_thickness_mm;
  axis_ = (Eigen::AngleAxisd(p.lens.tilt_deg[0] * kDeg, Eigen::Vector3d::UnitX()) *
           Eigen::AngleAxisd(p.lens.tilt_deg[1] * kDeg, Eigen::Vector3d::UnitY()) *
           Eigen::Vector3d::UnitZ())
              .normalized();
  const Eigen::Vector3d vertex(p.lens.decentre_mm[0], p.lens.decentre_mm[1],
                               posterior_pole_z_mm + p.lens.vitreous_chamber_depth_mm);
  equator_ = vertex + posterior_ * axis_;
}

namespace {

/// Distance from (r, z), z < 0, to the upper half (z >= 0, r >= 0) of the ellipse
/// (r/e0)^2 + (z/e1)^2 = 1: the arc seen from the other side of its chord. Coarse sampling of
/// the arc's angle, then golden-section refinement around the best sample.
double distance_to_far_arc(double e0, double e1, double r, double z, double* x0, double* x1) {
  auto f = [&](double theta) {
    const double dx = e0 * std::cos(theta) - r, dz = e1 * std::sin(theta) - z;
    return dx * dx + dz * dz;
  };
  constexpr int kSamples = 32;
  int best = 0;
  double best_value = f(0.0);
  for (int i = 1; i <= kSamples; ++i) {
    const double value = f(0.5 * M_PI * i / kSamples);
    if (value < best_value) {
      best_value = value;
      best = i;
    }
  }
  double lo = 0.5 * M_PI * std::max(0, best - 1) / kSamples;
  double hi = 0.5 * M_PI * std::min(kSamples, best + 1) / kSamples;
  constexpr double kGolden = 0.6180339887498949;
  double a = hi - kGolden * (hi - lo), b = lo + kGolden * (hi - lo);
  double fa = f(a), fb = f(b);
  for (int i = 0; i < 60; ++i) {
    if (fa < fb) {
      hi = b;
      b = a;
      fb = fa;
      a = hi - kGolden * (hi - lo);
      fa = f(a);
    } else {
      lo = a;
      a = b;
      fa = fb;
      b = lo + kGolden * (hi - lo);
      fb = f(b);
    }
  }
  double theta = 0.5 * (lo + hi);
  if (best_value < f(theta)) theta = 0.5 * M_PI * best / kSamples;
  *x0 = e0 * std::cos(theta);
  *x1 = e1 * std::sin(theta);
  return std::sqrt(f(theta));
}

}  // namespace

double TrueLens::closest_local(const Eigen::Vector3d& p, Eigen::Vector3d* closest) const {
  // Local coordinates: z along the axis from the equatorial plane, r across it.
  const Eigen::Vector3d d = p - equator_;
  const double z = d.dot(axis_);
  const Eigen::Vector3d across = d - z * axis_;
  const double r = across.norm();
  const Eigen::Vector3d radial = r > 1e-12 ? Eigen::Vector3d(across / r) : axis_.unitOrthogonal();
  const double sign = z >= 0.0 ? 1.0 : -1.0;
  const double h_same = z >= 0.0 ? anterior_ : posterior_;
  const double h_other = z >= 0.0 ? posterior_ : anterior_;
  double x0 = 0.0, x1 = 0.0;
  // Outside, the closest point lies on the same half (normals of the other half point away);
  // inside, it may lie on either half.
  double distance = ellipse_distance(radius_, h_same, r, std::abs(z), &x0, &x1);
  double qz = sign * x1, qr = x0;
  if (distance < 0.0) {
    double y0 = 0.0, y1 = 0.0;
    const double other = distance_to_far_arc(radius_, h_other, r, -std::abs(z), &y0, &y1);
    if (other < -distance) {
      distance = -other;
      qr = y0;
      qz = -sign * y1;
    }
  }
  *closest = equator_ + qr * radial + qz * axis_;
  return distance;
}

double TrueLens::signed_distance_mm(const Eigen::Vector3d& p) const {
  Eigen::Vector3d q;
  return closest_local(p, &q);
}

double TrueLens::segment_distance_mm(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                     double* warm_t) const {
  // The signed distance to a convex body is convex along a line: minimise over t in [0, 1] by a
  // safeguarded secant on its derivative, grad D . (b - a) with grad D = (p - q) / D.
  const Eigen::Vector3d ab = b - a;
  auto eval = [&](double t, double* derivative) {
    const Eigen::Vector3d p = a + t * ab;
    Eigen::Vector3d q;
    const double distance = closest_local(p, &q);
    *derivative = std::abs(distance) > 1e-12 ? (p - q).dot(ab) / distance : 0.0;
    return distance;
  };
  double d_lo = 0.0, d_hi = 0.0;
  const double t0 = warm_t ? std::clamp(*warm_t, 0.0, 1.0) : 1.0;
  double dt0 = 0.0;
  const double f0 = eval(t0, &dt0);
  // At an end with the derivative pointing out of [0, 1], that end is the minimum.
  if ((t0 == 1.0 && dt0 <= 0.0) || (t0 == 0.0 && dt0 >= 0.0)) {
    if (warm_t) *warm_t = t0;
    return f0;
  }
  // Inside (0, 1): secant steps from the warm parameter usually land on the minimum within one
  // or two steps. For a convex function a derivative below 1e-9 mm per unit t certifies that the
  // value is within 1e-9 mm of the minimum (t ranges over [0, 1]).
  const double tolerance = 1e-9;
  if (t0 > 0.0 && t0 < 1.0) {
    if (std::abs(dt0) <= tolerance) return f0;
    double ta = t0, da = dt0, tb = t0 + (t0 < 0.5 ? 1e-4 : -1e-4), db = 0.0;
    double best_secant = std::min(f0, eval(tb, &db));
    for (int k = 0; k < 4 && db != da; ++k) {
      const double tc = std::clamp(tb - db * (tb - ta) / (db - da), 0.0, 1.0);
      double dc = 0.0;
      best_secant = std::min(best_secant, eval(tc, &dc));
      if (std::abs(dc) <= tolerance || (tc == 0.0 && dc >= 0.0) || (tc == 1.0 && dc <= 0.0)) {
        if (warm_t) *warm_t = tc;
        return best_secant;
      }
      ta = tb;
      da = db;
      tb = tc;
      db = dc;
    }
  }
  double lo = 0.0, hi = 1.0;
  const double flo = t0 == 0.0 ? f0 : eval(lo, &d_lo);
  if (t0 == 0.0) d_lo = dt0;
  if (d_lo >= 0.0) {
    if (warm_t) *warm_t = 0.0;
    return flo;
  }
  const double fhi = t0 == 1.0 ? f0 : eval(hi, &d_hi);
  if (t0 == 1.0) d_hi = dt0;
  if (d_hi <= 0.0) {
    if (warm_t) *warm_t = 1.0;
    return fhi;
  }
  // Illinois false position on the derivative, from the warm parameter if it is inside.
  double best = std::min({f0, flo, fhi});
  double t = 0.5;
  if (t0 > lo && t0 < hi) {
    (dt0 < 0.0 ? lo : hi) = t0;
    (dt0 < 0.0 ? d_lo : d_hi) = dt0;
  }
  int side = 0;  // which end was kept last (-1 lo, +1 hi)
  for (int iteration = 0; iteration < 100 && hi - lo > 1e-10; ++iteration) {
    t = lo - d_lo * (hi - lo) / (d_hi - d_lo);
    if (!(t > lo && t < hi)) t = 0.5 * (lo + hi);
    double dt = 0.0;
    best = std::min(best, eval(t, &dt));
    if (std::abs(dt) <= tolerance) break;
    if (dt < 0.0) {
      lo = t;
      d_lo = dt;
      if (side == -1) d_hi *= 0.5;
      side = -1;
    } else {
      hi = t;
      d_hi = dt;
      if (side == 1) d_lo *= 0.5;
      side = 1;
    }
  }
  if (warm_t) *warm_t = t;
  return best;
}

std::vector<Eigen::Vector3d> TrueLens::surface_samples(int meridians, int rings) const {
  std::vector<Eigen::Vector3d> out;
  const Eigen::Vector3d e1 = axis_.unitOrthogonal();
  const Eigen::Vector3d e2 = axis_.cross(e1);
  for (int half = 0; half < 2; ++half) {
    const double h = half == 0 ? anterior_ : -posterior_;
    for (int ring = 0; ring <= rings; ++ring) {
      const double polar = 0.5 * M_PI * ring / rings;  // 0 at the vertex, pi/2 at the equator
      for (int k = 0; k < (ring == 0 ? 1 : meridians); ++k) {
        const double azimuth = 2.0 * M_PI * k / meridians;
        const Eigen::Vector3d radial = std::cos(azimuth) * e1 + std::sin(azimuth) * e2;
        out.push_back(equator_ + radius_ * std::sin(polar) * radial + h * std::cos(polar) * axis_);
      }
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// EyeModel

EyeModel::EyeModel(EyePreset preset)
    : preset_(std::move(preset)), retina_((preset_.validate(), preset_)) {
  lens_ = TrueLens(preset_, posterior_pole_z(preset_));
  const Meridian m = make_meridian(preset_);
  const double limbus = limbus_polar(m, preset_.entry.limbus_radius_mm);
  entry_polar_rad_ = polar_behind_limbus(m, limbus, preset_.entry.behind_limbus_mm);
  const Eigen::Vector3d u = m.direction(entry_polar_rad_);
  const Eigen::Vector3d entry = retina_.surface_point(u);

  auto frame = [&](const Eigen::Vector3d& z_axis) {
    const Eigen::Vector3d anterior = Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d x_axis = (anterior - anterior.dot(z_axis) * z_axis).normalized();
    const Eigen::Vector3d y_axis = z_axis.cross(x_axis);
    Eigen::Matrix3d eye_axes;  // columns: RCM axes in the eye frame
    eye_axes.col(0) = x_axis;
    eye_axes.col(1) = y_axis;
    eye_axes.col(2) = z_axis;
    Eigen::Isometry3d rcm_from_eye = Eigen::Isometry3d::Identity();
    rcm_from_eye.linear() = eye_axes.transpose();
    rcm_from_eye.translation() = -eye_axes.transpose() * entry;
    return rcm_from_eye;
  };
  const Eigen::Vector3d ideal_z = (-entry).normalized();  // toward the globe centre
  ideal_rcm_from_eye_ = frame(ideal_z);
  const Eigen::Matrix3d ideal_axes = ideal_rcm_from_eye_.linear().transpose();
  const double ax = preset_.entry.misalignment_deg[0] * kDeg,
               ay = preset_.entry.misalignment_deg[1] * kDeg;
  const Eigen::Vector3d z_axis =
      ideal_axes * (Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()) *
                    Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) * Eigen::Vector3d::UnitZ());
  rcm_from_eye_ = frame(z_axis.normalized());
  eye_from_rcm_ = rcm_from_eye_.inverse();
}

EyeModel EyeModel::load(const std::string& path) { return EyeModel(EyePreset::load(path)); }

std::optional<double> EyeModel::ray_cast_mm(const Eigen::Vector3d& origin,
                                            const Eigen::Vector3d& dir, double max_mm,
                                            const EyePose& pose, double clear_mm) const {
  return retina_.ray_exit_mm(to_eye(origin, pose), direction_to_eye(dir.normalized()), max_mm,
                             pose.pulse_mm, clear_mm);
}

std::optional<double> EyeModel::retina_range_mm(double phi, double psi, const EyePose& pose,
                                                double max_mm) const {
  return ray_cast_mm(Eigen::Vector3d::Zero(), direction(phi, psi), max_mm, pose);
}

double EyeModel::retina_distance_mm(const Eigen::Vector3d& p, const EyePose& pose) const {
  return retina_.closest(to_eye(p, pose), pose.pulse_mm).distance_mm;
}

SurfaceDistance EyeModel::retina_closest(const Eigen::Vector3d& p, const EyePose& pose) const {
  SurfaceDistance out = retina_.closest(to_eye(p, pose), pose.pulse_mm);
  out.closest_mm = to_rcm(out.closest_mm, pose);
  return out;
}

bool EyeModel::inside_retina(const Eigen::Vector3d& p, const EyePose& pose) const {
  return retina_.inside(to_eye(p, pose), pose.pulse_mm);
}

double EyeModel::lens_distance_mm(const Eigen::Vector3d& p, const EyePose& pose) const {
  return lens_.signed_distance_mm(to_eye(p, pose));
}

LensConfig EyeModel::lens_as_spheroid_rcm(bool ignore_misalignment) const {
  const Eigen::Isometry3d& t = ignore_misalignment ? ideal_rcm_from_eye_ : rcm_from_eye_;
  const Eigen::Vector3d centre =
      t * (0.5 * (lens_.posterior_vertex_mm() + lens_.anterior_vertex_mm()));
  const Eigen::Vector3d axis = t.linear() * lens_.axis();
  LensConfig c;
  c.centre_mm = {centre.x(), centre.y(), centre.z()};
  c.axis = {axis.x(), axis.y(), axis.z()};
  c.equatorial_radius_mm = lens_.equatorial_radius_mm();
  c.half_thickness_mm =
      0.5 * (lens_.posterior_half_thickness_mm() + lens_.anterior_half_thickness_mm());
  c.margin_mm = 0.0;
  return c;
}

// ---------------------------------------------------------------------------------------------
// WorkingVolume

WorkingVolume::WorkingVolume(const EyeModel& eye, const ProcedureConfig& procedure)
    : eye_(&eye),
      cone_(procedure.lens, procedure.instrument_radius_mm),
      margin_mm_(procedure.safety_margin_mm),
      trocar_mm_(procedure.trocar_end_depth_mm) {}

bool WorkingVolume::contains_rcm(const Eigen::Vector3d& p_rcm) const {
  return contains_eye(eye_->to_eye(p_rcm));
}

bool WorkingVolume::contains_eye(const Eigen::Vector3d& p_eye) const {
  const Eigen::Vector3d p_rcm = eye_->to_rcm(p_eye);
  if (p_rcm.norm() < trocar_mm_) return false;
  if (cone_.blocks(p_rcm)) return false;
  const RetinaShape& retina = eye_->retina();
  const double gap = retina.radial_gap_mm(p_eye);
  if (gap < margin_mm_) return false;  // the true distance is never more than the radial gap
  // If the closest retina point were nearer than the margin, the radial gap could exceed the
  // distance by at most slope * (angle subtended by the margin ball).
  const double s = (p_eye - retina.centre_mm()).norm();
  if (s > margin_mm_ &&
      gap >= margin_mm_ + retina.max_slope_mm_per_rad() * std::asin(margin_mm_ / s) + 1e-9) {
    return true;
  }
  return retina.closest(p_eye).distance_mm >= margin_mm_;
}

}  // namespace vitreo::robot_sim
