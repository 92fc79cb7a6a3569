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
  c.equatorial_radius_mm = s.positive("equatorial_radius_mm");
  c.half_thickness_mm = s.positive("half_thickness_mm");
  c.margin_mm = s.non_negative("margin_mm");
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
