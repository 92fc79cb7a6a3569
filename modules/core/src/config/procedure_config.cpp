#include "vitreo/core/config/procedure_config.hpp"

#include <cmath>
#include <stdexcept>

#include "vitreo/core/lens_cone.hpp"

namespace vitreo {

LensConfig LensConfig::from_section(const config::Section& s) {
  LensConfig c;
  c.centre_mm = s.vector3("centre_mm");
  c.axis = s.vector3("axis");
  const double norm =
      std::sqrt(c.axis[0] * c.axis[0] + c.axis[1] * c.axis[1] + c.axis[2] * c.axis[2]);
  if (norm < 1e-9) s.fail("axis", "expected a non-zero direction");
  for (double& v : c.axis) v /= norm;
  // Human lenses (infant to cataractous) are 6-10.5 mm across and 3-5.5 mm thick; the ranges
  // leave room around that, and catch what is no lens: the planner and the supervisor keep
  // out of this lens alone, so a typo here, a lens of 1e-300 mm, turns the protection off.
  c.equatorial_radius_mm = s.number("equatorial_radius_mm", 2.5, 6.5);
  c.half_thickness_mm = s.number("half_thickness_mm", 1.0, 3.5);
  c.margin_mm = s.number("margin_mm", 0.0, 3.0);
  return c;
}

ProcedureConfig ProcedureConfig::from_section(const config::Section& s) {
  ProcedureConfig c;
  c.confidence = s.number("confidence", 0.9, 0.999999);
  c.safety_margin_mm = s.number("safety_margin_mm", 0.0, 5.0);
  c.instrument_radius_mm = s.number("instrument_radius_mm", 0.05, 1.0);
  c.cleaning_radius_mm = s.number("cleaning_radius_mm", 0.1, 5.0);
  c.trocar_end_depth_mm = s.number("trocar_end_depth_mm", 0.0, 10.0);
  c.tip_speed_mm_s = s.number("tip_speed_mm_s", 0.01, 50.0);
  c.tip_acceleration_mm_s2 = s.number("tip_acceleration_mm_s2", 0.1, 1000.0);
  c.nominal_globe_radius_mm = s.number("nominal_globe_radius_mm", 5.0, 20.0);
  c.lens = LensConfig::from_section(s.section("lens"));
  // The entry point is on the globe, so no point of the eye is further from it than the
  // globe's diameter: a lens beyond that is not in this eye.
  const double lens_distance_mm = std::sqrt(c.lens.centre_mm[0] * c.lens.centre_mm[0] +
                                            c.lens.centre_mm[1] * c.lens.centre_mm[1] +
                                            c.lens.centre_mm[2] * c.lens.centre_mm[2]);
  if (!(lens_distance_mm <= 2.0 * c.nominal_globe_radius_mm)) {
    s.section("lens").fail("centre_mm", "lies " + config::format_number(lens_distance_mm) +
                                            " mm from the entry point, beyond the globe (" +
                                            "2 x nominal_globe_radius_mm = " +
                                            config::format_number(2.0 * c.nominal_globe_radius_mm) +
                                            " mm)");
  }
  // The lens cone's apex is the entry point (the origin): the lens, inflated by its margin and
  // the instrument radius, must leave it outside, or no cone exists (the nodes would stop at
  // start-up with an error naming no key).
  try {
    const LensCone cone(c.lens, c.instrument_radius_mm);
  } catch (const std::invalid_argument&) {
    s.section("lens").fail("centre_mm",
                           "the entry point lies inside the lens inflated by margin_mm and "
                           "instrument_radius_mm (move centre_mm away from the origin)");
  }
  return c;
}

}  // namespace vitreo
