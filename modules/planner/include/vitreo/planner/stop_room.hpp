#pragma once
// Speed caps that leave room for the supervisor's controlled stop after every setpoint.

#include <Eigen/Core>
#include <vector>

#include "vitreo/core/safety/safety_check.hpp"

namespace vitreo::planner {

struct StopRoomOptions {
  double tip_speed_mm_s = 5.0;              // the path's speed limit
  double stop_deceleration_fraction = 0.5;  // supervisor.stop_deceleration_fraction
  double floor_speed_mm_s = 0.05;           // the cap where even the slowest stop may not fit
  // Bound a line's clearances from the line of the point before, where they settle a span (the
  // same caps with fewer queries); false: from queries alone (what the tests compare it with).
  bool bound_from_line_before = true;
  // Threads the points' stop lines are bounded on (the same caps for any count; each thread's
  // runs of points start without a line before, so a few more queries).
  int threads = 1;
};

/// Tip speed caps [mm/s] at `points` (arc lengths `arc_mm`, instrument roll `roll_rad`): at each
/// point's cap, the stop check.check_stop makes after a setpoint there, along the path's joint
/// tangent from the end of the command coast, keeps the clearance check_stop is sure to pass.
/// The cap is the speed limit where the full speed's stop fits, else the largest of 0.05 .. 0.85
/// of it that fits, else floor_speed_mm_s (which promises nothing); infinity at a point repeated.
/// Each cap rests on a lower bound of the clearance along the stop's line from clearance queries
/// (SafetyCheck::tip_clearance_mm) at the ends of a span of it, the span halved where the bound
/// falls short (down to 1/16 of the line): a stop well clear of the wall costs two queries, and
/// fewer where the line of the point before, less the tip's travel between the two, bounds it.
/// `queries`, if given, gets the number of clearance queries made.
std::vector<double> stop_room_speed_caps(const safety::SafetyCheck& check,
                                         const std::vector<Eigen::Vector3d>& points,
                                         const std::vector<double>& arc_mm, double roll_rad,
                                         const StopRoomOptions& options, int* queries = nullptr);

}  // namespace vitreo::planner
