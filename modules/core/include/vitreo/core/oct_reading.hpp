#pragma once
// What every reader of OCT_SCAN requires of a reading before it uses it.

#include "vitreo/oct_scan_t.hpp"

namespace vitreo {

/// Why `scan` is no reading of an OCT whose range is `sensor_range_mm`, or nullptr if it is
/// one. A range beyond the sensor's would claim free space where it never looked, and a
/// distance beyond the range is no echo it could have seen.
inline const char* oct_reading_problem(const vitreo::oct_scan_t& scan, double sensor_range_mm) {
  if (!(scan.range_mm > 0.0) || scan.range_mm > sensor_range_mm + 1e-9) {
    return "range_mm not positive or beyond the OCT's range (robot_sim.oct_range_mm)";
  }
  if (!(scan.distance_mm >= 0.0)) return "distance_mm negative";
  if (scan.in_range && scan.distance_mm > scan.range_mm)
    return "in_range but distance_mm > range_mm";
  return nullptr;
}

}  // namespace vitreo
