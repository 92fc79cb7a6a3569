// The first layers of a censored descent on the default eye (tests/support/censored_descent.hpp):
// free space narrows the band until the retina comes into range, and the first precise A-scans
// then shrink variances by 10^3. Before a point could enter a batch only while the batch had
// reduced its variance less than a hundredfold, points entering the same batch got their
// posterior as a difference of nearly equal numbers, the local covariance lost definiteness
// (h P h^T < 0 at the 63rd control point of a batch) and the model's mean ran off to
// -35,729 mm: 267 scans gated and a movement reset. This checks that the model stays
// consistent: nothing gated, no reset, the bound within 0.1 mm of the truth or behind it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "../support/censored_descent.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/mapper/mapper_node.hpp"

namespace vitreo {
namespace {

TEST(MapperCensor, TheFirstPreciseScansAfterFreeSpaceLeaveTheModelConsistent) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  const SplineGrid grid = reachable_grid(config, robot);
  const robot_sim::EyeModel eye = robot_sim::EyeModel::load(config.robot_sim.eye_file);
  const testing::DescentResult r = testing::descend(config, grid, eye, true, 5.0, false);
  std::printf(
      "layers 3.5-5.0 mm: censored %lld, in range %lld, gated %lld, resets %lld, "
      "truth - bound min %.3f mm, mean %.3f mm (prior %.3f mm)\n",
      static_cast<long long>(r.censored), static_cast<long long>(r.in_range),
      static_cast<long long>(r.gated), static_cast<long long>(r.movement_resets), r.min_gap_mm,
      r.mean_final_gap_mm, r.mean_prior_gap_mm);
  EXPECT_GT(r.censored, 500);
  EXPECT_GT(r.in_range, 1000);  // free space brought the retina into range
  EXPECT_EQ(r.gated, 0);
  EXPECT_EQ(r.movement_resets, 0);
  // Consistent, not calibrated: the bound is known to pass the truth slightly on the wall
  // beside the entry once readings arrive (docs/retina_model.md, section 9); the fault this
  // guards against put it 35,729 mm off.
  EXPECT_GT(r.min_gap_mm, -0.1);
  EXPECT_LT(r.mean_final_gap_mm, 0.5 * r.mean_prior_gap_mm);
}

// The first layers without censoring on the myopic eye with the local prior near the entry
// widened to 0.40 mm: the batch's low-rank form, updated with the local filter's S instead of
// its own, let its rounding errors double scan after scan (by 10^10 within 60 scans of one
// batch); the points entering the batch then made P_T indefinite, 61 scans were gated and the
// movement reset fired (later layers: the bound 75 mm off, then a NaN mean).
TEST(MapperCensor, AWiderLocalPriorLeavesTheModelConsistentOnTheMyopicEye) {
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.mapper.anatomical.near_local_sigma_mm = 0.40;
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  const SplineGrid grid = reachable_grid(config, robot);
  const robot_sim::EyeModel eye =
      robot_sim::EyeModel::load(std::string(VITREO_SOURCE_DIR) + "/config/eyes/myopic_long.yaml");
  const testing::DescentResult r = testing::descend(config, grid, eye, false, 4.5, false);
  std::printf(
      "layers 3.5-4.5 mm: in range %lld, gated %lld, resets %lld, truth - bound min %.3f mm"
      " (wall beside the entry %.3f mm)\n",
      static_cast<long long>(r.in_range), static_cast<long long>(r.gated),
      static_cast<long long>(r.movement_resets), r.min_gap_mm, r.shallow_min_gap_mm);
  EXPECT_GT(r.in_range, 400);
  EXPECT_EQ(r.gated, 0);
  EXPECT_EQ(r.movement_resets, 0);
  EXPECT_GT(r.min_gap_mm, 0.2);  // 0.24 mm
  EXPECT_TRUE(std::isfinite(r.mean_final_gap_mm));
}

}  // namespace
}  // namespace vitreo
