#pragma once
// What every node knows about the procedure: the safety numbers and the nominal anatomy it
// plans around (the `procedure` section of the configuration).

#include <array>

#include "vitreo/core/config.hpp"

namespace vitreo {

/// Nominal crystalline lens in the RCM frame (average anatomy; the robot cannot measure it).
/// Modelled as a spheroid: equatorial radius across its axis, half thickness along it.
struct LensConfig {
  std::array<double, 3> centre_mm{5.780, 0.0, 5.808};
  std::array<double, 3> axis{0.7626, 0.0, -0.6469};  // optical axis, unit (normalised on load)
  double equatorial_radius_mm = 4.6;
  double half_thickness_mm = 2.0;
  double margin_mm = 1.5;  // inflation before the tangent cone is taken: covers every preset's lens

  static LensConfig from_section(const config::Section& section);
};

struct ProcedureConfig {
  double confidence = 0.9999;              // of the bound surface the margin is kept from
  double safety_margin_mm = 0.5;           // tip sphere to the lower-bound surface
  double instrument_radius_mm = 0.25;      // 25G
  double cleaning_radius_mm = 1.0;         // r_c: vitreous within it of the tip is removed
  double trocar_end_depth_mm = 3.5;        // the tip must stay deeper than this
  double tip_speed_mm_s = 5.0;             // limit on the tip's speed
  double tip_acceleration_mm_s2 = 20.0;    // limit on the tip's acceleration
  double nominal_globe_radius_mm = 10.74;  // the paper's average retina sphere
  LensConfig lens;

  static ProcedureConfig from_section(const config::Section& section);
};

}  // namespace vitreo
