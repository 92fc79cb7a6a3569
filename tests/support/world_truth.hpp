#pragma once
// What every test of a path in the lockstep world asserts on the simulator's ground truth, over
// the whole run so far: the tip sphere never came closer to the true retina than the margin,
// the instrument never entered the true lens, and the tip never went back into the trocar.

#include <gtest/gtest.h>

#include "vitreo/core/config/procedure_config.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace vitreo::testing {

inline void expect_kept_truth(const world::LockstepWorld& world, const ProcedureConfig& procedure) {
  ASSERT_TRUE(world.truth_seen()) << "no SIM_TRUTH: the minima below judge nothing";
  EXPECT_GE(world.min_truth_distance_mm(), procedure.safety_margin_mm)
      << "the tip sphere came within the margin of the true retina";
  EXPECT_GT(world.min_truth_lens_clearance_mm(), 0.0) << "the instrument entered the true lens";
  EXPECT_FALSE(world.tip_entered_trocar()) << "the tip went back into the trocar";
}

}  // namespace vitreo::testing
