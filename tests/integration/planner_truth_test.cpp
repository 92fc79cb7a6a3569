// The layered plan on every anatomical preset, judged by the simulator's ground truth: the model
// is the fit of the true retina with a small sigma (a converged map); no pose of the path may
// bring the tip sphere closer than the margin to the true retina, or any part of the instrument
// into the true lens, and the path must reach (within r_c) almost all of the true working
// volume (the cleanup tour visits the rest).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "../planner/planner_test_support.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/coverage_planner.hpp"
#include "vitreo/robot_sim/eye_model.hpp"

namespace vitreo::planner {
namespace {

RetinaModel fit_truth(const robot_sim::EyeModel& eye, const SplineGrid& grid, double sigma) {
  Eigen::VectorXd points = testing::fit_control_points(
      grid, [&](double phi, double psi) { return eye.retina_range_mm(phi, psi).value_or(0.0); });
  const CovarianceBand layout(grid);
  // Fully correlated control points: sigma(phi, psi) = sigma exactly.
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), sigma * sigma);
  return RetinaModel(BsplineSurface(grid, points), std::move(band), 0.0);
}

class PlannerTruth : public ::testing::TestWithParam<std::string> {};

TEST_P(PlannerTruth, PathIsSafeAndCoversTheTrueWorkingVolume) {
  const SystemConfig config = load_system_config(VITREO_SOURCE_DIR "/config/default.yaml");
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  const robot_sim::EyeModel eye = robot_sim::EyeModel::load(GetParam());
  const SplineGrid grid = SplineGrid::covering(
      config.mapper.degree, robot.limits(kPhi).lower, robot.limits(kPhi).upper,
      robot.limits(kPsi).lower, robot.limits(kPsi).upper,
      knot_spacing_rad(config.mapper.knot_spacing_mm, config.procedure.nominal_globe_radius_mm));
  CoveragePlanner planner(config, robot);
  planner.plan(fit_truth(eye, grid, 0.03), 0.05);
  const TipPath path = planner.path_from(0);
  ASSERT_GT(path.size(), 1000u) << eye.name();

  // Safety on the truth.
  const double margin = config.procedure.safety_margin_mm,
               radius = config.procedure.instrument_radius_mm;
  double closest = 1e9;
  int bad_retina = 0, bad_lens = 0, bad_trocar = 0;
  for (size_t i = 0; i < path.size(); ++i) {
    const Eigen::Vector3d& p = path[i].p;
    const double d = eye.retina_distance_mm(p) - radius;  // tip sphere to retina
    closest = std::min(closest, d);
    if (d < margin) ++bad_retina;
    if (p.norm() < config.procedure.trocar_end_depth_mm) ++bad_trocar;
    // The whole instrument (the shaft from the entry point to the tip, with its radius) stays
    // out of the true lens.
    const Eigen::Vector3d a = eye.to_eye(Eigen::Vector3d::Zero()), b = eye.to_eye(p);
    if (eye.lens().segment_distance_mm(a, b) <= radius) ++bad_lens;
  }
  EXPECT_EQ(bad_retina, 0) << eye.name() << ": closest " << closest;
  EXPECT_EQ(bad_lens, 0) << eye.name();
  EXPECT_EQ(bad_trocar, 0) << eye.name();
  EXPECT_LT(closest, margin + 0.4) << eye.name() << ": the outer lines follow the wall";

  // Coverage of the true working volume (a 0.7 mm grid of it).
  const robot_sim::WorkingVolume volume(eye, config.procedure);
  const double rc = config.procedure.cleaning_radius_mm;
  const testing::GridCover cover = testing::grid_cover(
      path, rc, Eigen::Vector3d(-13.9, -13.9, 0.05), Eigen::Vector3d(14, 14, 26), 0.7,
      [&](const Eigen::Vector3d& q) { return volume.contains_rcm(q); });
  ASSERT_GT(cover.inside, 5000);
  // The layers alone (the cleanup tour clears the rest): 99.4-99.97 % measured; the outer lines
  // keep braking room from the wall, which on the staphyloma's bulge leaves the most behind.
  EXPECT_GT(cover.fraction(), 0.99)
      << eye.name() << ": " << cover.covered << " of " << cover.inside;
}

std::vector<std::string> presets() {
  std::vector<std::string> out;
  for (const auto& e : std::filesystem::directory_iterator(VITREO_SOURCE_DIR "/config/eyes")) {
    if (e.path().extension() == ".yaml") out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

INSTANTIATE_TEST_SUITE_P(Eyes, PlannerTruth, ::testing::ValuesIn(presets()),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           return std::filesystem::path(info.param).stem().string();
                         });

}  // namespace
}  // namespace vitreo::planner
