#pragma once
// A fault for the lockstep world's TRAJECTORY channel (the tests of the planner in the lockstep
// world and the whole procedure): it moves each trajectory's first point 0.5 mm deeper, so that
// none continues the supervisor's setpoint and the supervisor rejects every one.

#include <cstddef>
#include <cstdint>

#include "vitreo/core/robot_model.hpp"
#include "vitreo/trajectory_t.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace vitreo::testing {

inline world::Verdict first_point_deeper(world::Packet* packet, int64_t* /*delay_us*/) {
  vitreo::trajectory_t t{};
  t.decode(packet->bytes.data(), 0, static_cast<int>(packet->bytes.size()));
  if (t.num_points > 0) t.points[0].joint_position[kInsertion] += 0.5;
  packet->bytes.resize(static_cast<size_t>(t.getEncodedSize()));
  t.encode(packet->bytes.data(), 0, static_cast<int>(packet->bytes.size()));
  return world::Verdict::kDeliver;
}

}  // namespace vitreo::testing
