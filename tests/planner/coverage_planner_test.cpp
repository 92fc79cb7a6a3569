// The whole layered plan on an analytic eye (a sphere through the entry point, the model its
// fit): every point of the path keeps the margin from the true sphere and stays out of the
// lens cone and the trocar, the path is smooth, covers the working volume, and re-plans on a
// newer model track the same structure. The simulator's anatomical presets are the integration
// tests' (planner_truth_test).
#include "vitreo/planner/coverage_planner.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "planner_test_support.hpp"
#include "vitreo/core/config.hpp"
#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/coverage_grid.hpp"

namespace vitreo::planner {
namespace {

using testing::AnalyticEye;
using testing::fitted_model;
using testing::grid_cover;
using testing::GridCover;
using testing::keeps_truth;

class CoveragePlannerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    config_ = new SystemConfig(load_system_config(VITREO_SOURCE_DIR "/config/default.yaml"));
    robot_ = new RobotModel(RobotModel::load(config_->robot_urdf));
    planner_ = new CoveragePlanner(*config_, *robot_);
    planner_->plan(fitted_model(AnalyticEye{}, 0.0004), 0.05);
  }
  static void TearDownTestSuite() {
    delete planner_;
    delete robot_;
    delete config_;
  }
  static SystemConfig* config_;
  static RobotModel* robot_;
  static CoveragePlanner* planner_;
};
SystemConfig* CoveragePlannerTest::config_ = nullptr;
RobotModel* CoveragePlannerTest::robot_ = nullptr;
CoveragePlanner* CoveragePlannerTest::planner_ = nullptr;

TEST_F(CoveragePlannerTest, EveryPointKeepsTheMarginFromTheTrueSphere) {
  const AnalyticEye eye;
  const TipPath path = planner_->path_from(0);
  ASSERT_GT(path.size(), 1000u);
  // The tip sphere (radius 0.25) keeps 0.5 mm from the true retina, out of the lens cone and
  // the trocar.
  EXPECT_TRUE(keeps_truth(path, eye, config_->procedure));
  double closest = 1e9;
  for (const PathPoint& p : path.points())
    closest = std::min(closest, eye.distance_inside(p.p) - config_->procedure.instrument_radius_mm);
  // The outer lines really follow the wall (not far inside it): they keep the boundary slack
  // (braking room) and the check's own sampling slack, no more.
  EXPECT_LT(closest,
            config_->procedure.safety_margin_mm + config_->planner.boundary_slack_mm + 0.18);
}

TEST_F(CoveragePlannerTest, LayersAreShellsJoinedSmoothly) {
  const double step = config_->planner.path_step_mm;
  int layers_checked = 0;
  for (int l = 0; l < planner_->layer_count(); ++l) {
    const PlannedLayer& layer = planner_->layer(l);
    if (layer.path.empty()) continue;
    ++layers_checked;
    // The depths of the layer's lines: its shell and its wall loops' (the slab next to it).
    std::vector<double> depths{layer.spec.outer.depth_mm};
    for (const ShellOutline& loop : layer.spec.wall_loops) depths.push_back(loop.depth_mm);
    const auto [shallowest, deepest] = std::minmax_element(depths.begin(), depths.end());
    auto off_every_depth_mm = [&](double r) {
      double off = 1e9;
      for (double d : depths) off = std::min(off, std::abs(r - d));
      return off;
    };
    int corners = 0, tight_line_points = 0;
    for (size_t i = 0; i < layer.path.size(); ++i) {
      // A line's point lies on one of those shells (to the 0.01 mm by which the plan rounds
      // sharp vertices), a join's between them.
      const double r = layer.path[i].p.norm();
      if (layer.path[i].kind == PathKind::kLine) {
        EXPECT_LE(off_every_depth_mm(r), 0.01 + 1e-9)
            << "layer " << l << " point " << i << " at " << r;
      }
      EXPECT_GE(r, *shallowest - 0.01) << "layer " << l << " point " << i;
      EXPECT_LE(r, *deepest + 0.01) << "layer " << l << " point " << i;
      if (i > 0) {
        // No jumps.
        EXPECT_LE((layer.path[i].p - layer.path[i - 1].p).norm(), 1.5 * step) << "layer " << l;
      }
      if (i > 0 && i + 1 < layer.path.size()) {
        const Eigen::Vector3d u = layer.path[i].p - layer.path[i - 1].p;
        const Eigen::Vector3d v = layer.path[i + 1].p - layer.path[i].p;
        const double angle = testing::turn_rad(layer.path, i);
        if (angle > 0.35) ++corners;  // > 20 degrees at one point: a tight join
        const bool line = layer.path[i - 1].kind == PathKind::kLine &&
                          layer.path[i].kind == PathKind::kLine &&
                          layer.path[i + 1].kind == PathKind::kLine;
        // Lines: curvature radius at least 0.2 mm.
        if (line && angle / (0.5 * (u.norm() + v.norm())) > 5.0) ++tight_line_points;
      }
    }
    EXPECT_LE(tight_line_points, 2) << "layer " << l;
    // Tight joins (U-turns between close rings, corners of the outer loop, joins rerouted
    // along great circles where a smooth one would leave the safe part): a handful per layer.
    EXPECT_LE(corners, 16) << "layer " << l;
    // Layers alternate: outward from c, then inward to it.
    EXPECT_EQ(layer.outward, l % 2 == 0);
  }
  EXPECT_GT(layers_checked, 8);
}

// Vertices of a path that turn by more than 0.35 rad (the timing stops at them) but less than
// 2 rad (reversals, which stay stops).
int sharp_vertices(const TipPath& path) {
  int sharp = 0;
  for (size_t i = 1; i + 1 < path.size(); ++i) {
    const double angle = testing::turn_rad(path, i);
    if (angle > 0.35 && angle < 2.0) ++sharp;
  }
  return sharp;
}

TEST_F(CoveragePlannerTest, ThePlanRoundsTheCornersOfItsLayers) {
  // The layers' own paths keep their corners (repaired joins meet their lines at 20-35
  // degrees); the plan made of them rounds them, each within 0.01 mm of its vertex, except where
  // the arc would leave the safe part (4 of 86 on this eye, where a join arrives at a layer's
  // first point). The plan's safety and coverage: the tests around.
  int in_layers = 0;
  for (int l = 0; l < planner_->layer_count(); ++l)
    in_layers += sharp_vertices(planner_->layer(l).path);
  const TipPath plan = planner_->path_from(0);
  const int in_plan = sharp_vertices(plan);
  std::printf("sharp vertices: %d in the layers' paths, %d in the plan\n", in_layers, in_plan);
  EXPECT_GE(in_layers, 20);            // the premise
  EXPECT_LE(in_plan, in_layers / 10);  // 4 of 86
}

TEST_F(CoveragePlannerTest, CoversTheWorkingVolume) {
  // Oracle: points 0.5 mm inside the true sphere, outside the lens cone and deeper than the
  // trocar, within r_c of the path.
  const AnalyticEye eye;
  const LensCone cone(config_->procedure.lens, config_->procedure.instrument_radius_mm);
  const TipPath path = planner_->path_from(0);
  const double rc = config_->procedure.cleaning_radius_mm;
  const GridCover cover =
      grid_cover(path, rc, Eigen::Vector3d(-10.3, -10.3, 0.1), Eigen::Vector3d(10.5, 10.5, 21.5),
                 0.53, [&](const Eigen::Vector3d& q) {
                   return eye.distance_inside(q) >= config_->procedure.safety_margin_mm &&
                          !cone.blocks(q) && q.norm() >= config_->procedure.trocar_end_depth_mm;
                 });
  ASSERT_GT(cover.inside, 10000);
  EXPECT_GT(cover.fraction(), 0.995) << cover.covered << " of " << cover.inside;
}

TEST_F(CoveragePlannerTest, ReplanTracksANewModel) {
  CoveragePlanner planner(*config_, *robot_);
  planner.plan(fitted_model(AnalyticEye{}, 0.02), 0.05);
  const int layers = planner.layer_count();
  const double before = planner.layer(3).path.length_mm();
  const std::vector<double> fractions = planner.layer(3).spec.ring_fractions;
  // A tighter bound: the outer lines move outwards, the layers stay.
  planner.replan(fitted_model(AnalyticEye{}, 0.005), 3, 0.05);
  EXPECT_EQ(planner.layer_count(), layers);
  EXPECT_EQ(planner.layer(3).spec.ring_fractions, fractions);
  EXPECT_GT(planner.layer(3).path.length_mm(), before);
  EXPECT_TRUE(keeps_truth(planner.path_from(0), AnalyticEye{}, config_->procedure));
}

TEST_F(CoveragePlannerTest, ThePathFromALayerStartsWithTheTransferIntoIt) {
  // A robot on the transfer into a layer is on the path from that layer on (the node rebuilds
  // its plan from the layer the robot is in): the transfer runs from the last point of the
  // layer before it, and it is the whole plan's transfer, to the corner rounding at its ends.
  const TipPath whole = planner_->path_from(0);
  for (const int l : {1, 5, planner_->layer_count() - 1}) {
    const TipPath from = planner_->path_from(l);
    ASSERT_GE(from.size(), 2u);
    EXPECT_TRUE(keeps_truth(from, AnalyticEye{}, config_->procedure)) << "layer " << l;
    EXPECT_EQ(from[0].p, planner_->layer(l - 1).rounded.back()) << "layer " << l;
    size_t transfer = 0;
    while (transfer < from.size() && from[transfer].kind == PathKind::kTransfer) {
      EXPECT_EQ(from[transfer].layer, l);
      double nearest = 1e18;
      for (const PathPoint& q : whole.points())
        nearest = std::min(nearest, (q.p - from[transfer].p).norm());
      EXPECT_LE(nearest, 0.011) << "layer " << l << ", point " << transfer;
      ++transfer;
    }
    EXPECT_GE(transfer, 2u) << "layer " << l;
    EXPECT_DOUBLE_EQ(from.layer_lines_start_mm(l), from.arc_mm(transfer)) << "layer " << l;
    EXPECT_DOUBLE_EQ(from.layer_lines_start_mm(l - 1), -1.0) << "layer " << l;
    // The rest is the whole plan's, point for point.
    size_t in_whole = whole.index_at(whole.layer_span_mm(l).first);
    while (whole[in_whole].kind == PathKind::kTransfer) ++in_whole;
    ASSERT_EQ(from.size() - transfer, whole.size() - in_whole) << "layer " << l;
    for (size_t i = transfer; i < from.size(); ++i)
      ASSERT_EQ(from[i].p, whole[in_whole + i - transfer].p) << "layer " << l << ", point " << i;
  }
}

bool same_points(const TipPath& a, const TipPath& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].p != b[i].p) return false;
  }
  return true;
}

TEST_F(CoveragePlannerTest, AReplanInTwoPartsBuildsWhatTheWholeReplanBuilds) {
  // The node re-plans the current layer, publishes, then refreshes the rest on the same model.
  CoveragePlanner whole(*config_, *robot_), parts(*config_, *robot_);
  const RetinaModel first = fitted_model(AnalyticEye{}, 0.02);
  whole.plan(first, 0.05);
  parts.plan(first, 0.05);
  const RetinaModel tighter = fitted_model(AnalyticEye{}, 0.005);
  const int current = 3;
  whole.replan(tighter, current, 0.05);
  parts.replan_near(tighter, current, 0.05, true);
  ASSERT_TRUE(parts.refresh_pending());
  // Only the current layer so far: the next one is still the first model's.
  EXPECT_TRUE(same_points(parts.layer(current).path, whole.layer(current).path));
  EXPECT_FALSE(same_points(parts.layer(current + 1).path, whole.layer(current + 1).path));
  parts.refresh_later();
  EXPECT_FALSE(parts.refresh_pending());
  ASSERT_EQ(parts.layer_count(), whole.layer_count());
  for (int l = 0; l < whole.layer_count(); ++l)
    EXPECT_TRUE(same_points(parts.layer(l).rounded, whole.layer(l).rounded)) << "layer " << l;
  EXPECT_TRUE(same_points(parts.path_from(current), whole.path_from(current)));
  EXPECT_TRUE(keeps_truth(parts.path_from(0), AnalyticEye{}, config_->procedure));
  // A plan from scratch leaves none pending.
  parts.replan_near(first, current, 0.05, true);
  ASSERT_TRUE(parts.refresh_pending());
  parts.plan(first, 0.05);
  EXPECT_FALSE(parts.refresh_pending());
}

// Where each wall loop of a layer lies on its path: the arc lengths of its points (on the
// loop's own shell) in the order the path takes them.
struct LoopOnPath {
  size_t loop;
  double first_mm, last_mm;
};
std::vector<LoopOnPath> loops_on_path(const PlannedLayer& layer) {
  std::vector<LoopOnPath> out;
  for (size_t k = 0; k < layer.spec.wall_loops.size(); ++k) {
    const double depth = layer.spec.wall_loops[k].depth_mm;
    LoopOnPath on{k, -1.0, -1.0};
    for (size_t i = 0; i < layer.rounded.size(); ++i) {
      if (std::abs(layer.rounded[i].p.norm() - depth) > 1e-6) continue;
      if (on.first_mm < 0.0) on.first_mm = layer.rounded.arc_mm(i);
      on.last_mm = layer.rounded.arc_mm(i);
    }
    if (on.first_mm >= 0.0) out.push_back(on);
  }
  std::sort(out.begin(), out.end(),
            [](const LoopOnPath& a, const LoopOnPath& b) { return a.first_mm < b.first_mm; });
  return out;
}

// How many points of `part` within [from_mm, to_mm] of its arc length are not points of `whole`,
// of how many there.
std::pair<int, int> points_not_in(const TipPath& part, double from_mm, double to_mm,
                                  const TipPath& whole) {
  std::pair<int, int> missing{0, 0};
  for (size_t i = 0; i < part.size(); ++i) {
    if (part.arc_mm(i) < from_mm || part.arc_mm(i) > to_mm) continue;
    ++missing.second;
    bool found = false;
    for (size_t j = 0; j < whole.size() && !found; ++j) found = part[i].p == whole[j].p;
    if (!found) ++missing.first;
  }
  return missing;
}

TEST_F(CoveragePlannerTest,
       AReplanWithinAReachFindsTheWallLoopsItReachesAndLeavesTheRestToTheRefresh) {
  // The node's next trajectory runs only so far along the current layer: the wall loops the
  // robot has passed keep their boundaries, those beyond its reach are found by the refresh.
  CoveragePlanner whole(*config_, *robot_), parts(*config_, *robot_);
  const RetinaModel first = fitted_model(AnalyticEye{}, 0.02);
  whole.plan(first, 0.05);
  parts.plan(first, 0.05);
  // A layer with a loop on its path before a long one (over 30.5 mm) and one after it.
  int current = -1;
  LoopOnPath passed{}, reached{}, beyond{};
  for (int l = 0; l < parts.layer_count() && current < 0; ++l) {
    const std::vector<LoopOnPath> loops = loops_on_path(parts.layer(l));
    for (size_t i = 1; i + 1 < loops.size() && current < 0; ++i) {
      if (loops[i].last_mm - loops[i].first_mm < 30.5) continue;
      current = l;
      passed = loops[i - 1];
      reached = loops[i];
      beyond = loops[i + 1];
    }
  }
  ASSERT_GE(current, 0) << "no layer with three wall loops on its path";
  // The robot 15.25 mm into the long loop, its trajectory short (the planner keeps 15 mm on
  // either side, the joins to the loops before and after included): the loop before lies
  // behind, the loop after beyond.
  Reach reach;
  reach.from_mm = reached.first_mm + 15.25;
  reach.to_mm = reach.from_mm;
  const RetinaModel tighter = fitted_model(AnalyticEye{}, 0.005);
  const PlannedLayer before = parts.layer(current);
  whole.replan_near(tighter, current, 0.05, true);
  parts.replan_near(tighter, current, 0.05, true, reach);
  auto same_loop = [](const CoveragePlanner& a, const CoveragePlanner& b, int l, size_t k) {
    return a.layer(l).spec.wall_loops[k].alpha_rad == b.layer(l).spec.wall_loops[k].alpha_rad;
  };
  auto as_before = [&](size_t k) {
    return parts.layer(current).spec.wall_loops[k].alpha_rad == before.spec.wall_loops[k].alpha_rad;
  };
  // The new model moves every loop: kept and found apart are told apart.
  for (size_t k : {passed.loop, reached.loop, beyond.loop}) {
    ASSERT_NE(whole.layer(current).spec.wall_loops[k].alpha_rad,
              before.spec.wall_loops[k].alpha_rad)
        << "loop " << k;
  }
  EXPECT_TRUE(as_before(passed.loop));
  EXPECT_TRUE(same_loop(parts, whole, current, reached.loop));
  EXPECT_TRUE(as_before(beyond.loop));
  EXPECT_EQ(parts.layer(current).spec.outer.alpha_rad, whole.layer(current).spec.outer.alpha_rad);
  // Where the trajectory runs, the path is the whole re-plan's.
  const TipPath& part_path = parts.layer(current).rounded;
  const auto [missing, of] = points_not_in(part_path, reach.from_mm - 10.0, reach.to_mm + 10.0,
                                           whole.layer(current).rounded);
  EXPECT_EQ(missing, 0) << "of " << of;
  EXPECT_GT(of, 50);
  // The refresh finds the loop beyond on the same model; the one behind stays as it was. All
  // that lies ahead of the robot is then the whole re-plan's.
  ASSERT_TRUE(parts.refresh_pending());
  whole.refresh_later();
  parts.refresh_later();
  EXPECT_TRUE(same_loop(parts, whole, current, beyond.loop));
  EXPECT_TRUE(as_before(passed.loop));
  const TipPath& refreshed = parts.layer(current).rounded;
  const auto [missing_ahead, ahead] =
      points_not_in(refreshed, reach.from_mm, refreshed.length_mm(), whole.layer(current).rounded);
  EXPECT_EQ(missing_ahead, 0) << "of " << ahead;
  EXPECT_GT(ahead, 200);
  // And it keeps the truth: the margin from the true sphere, out of the lens and the trocar.
  EXPECT_TRUE(keeps_truth(parts.path_from(0), AnalyticEye{}, config_->procedure));
}

TEST_F(CoveragePlannerTest, ReplanDesignsTheLaterLayersAfreshWhenTheBottomMoves) {
  // First readings narrow a wide band: the deepest feasible point moves out by ~2 mm.
  CoveragePlanner planner(*config_, *robot_);
  planner.plan(fitted_model(AnalyticEye{}, 0.3), 0.05);
  const int layers_before = planner.layer_count();
  const double bottom_before = planner.bottom_mm();
  const int current = 2, keep = current + config_->planner.near_layers;
  std::vector<double> kept_depths;
  for (int l = 0; l < keep; ++l) kept_depths.push_back(planner.layer(l).spec.outer.depth_mm);
  planner.replan(fitted_model(AnalyticEye{}, 0.0004), current, 0.05);
  ASSERT_GT(planner.bottom_mm(), bottom_before + 1.0);
  EXPECT_EQ(planner.redesigns(), 1);
  EXPECT_GT(planner.layer_count(), layers_before);
  for (int l = 0; l < keep; ++l) EXPECT_EQ(planner.layer(l).spec.outer.depth_mm, kept_depths[l]);
  // The new layers continue the old ones: the same spacing, alternating direction, down to
  // the new bottom.
  const double spacing = config_->planner.layer_spacing_mm;
  for (int l = keep; l < planner.layer_count(); ++l) {
    const double gap =
        planner.layer(l).spec.outer.depth_mm - planner.layer(l - 1).spec.outer.depth_mm;
    EXPECT_GT(gap, 0.5 * spacing) << "layer " << l;
    EXPECT_LE(gap, spacing + 1e-9) << "layer " << l;
    EXPECT_EQ(planner.layer(l).spec.index, l);
    EXPECT_EQ(planner.layer(l).outward, l % 2 == 0);
  }
  EXPECT_GT(planner.layer(planner.layer_count() - 1).spec.outer.depth_mm,
            planner.bottom_mm() - spacing);
  // Oracle: below the kept layers, the working volume of the new model is covered by the path
  // from the last kept layer on; nothing of it comes closer to the true sphere than the margin.
  const AnalyticEye eye;
  const LensCone cone(config_->procedure.lens, config_->procedure.instrument_radius_mm);
  const TipPath path = planner.path_from(keep - 1);
  ASSERT_TRUE(keeps_truth(path, eye, config_->procedure));
  const double below_mm = kept_depths.back() + 0.5 * config_->procedure.cleaning_radius_mm;
  const GridCover cover =
      grid_cover(path, config_->procedure.cleaning_radius_mm, Eigen::Vector3d(-10.3, -10.3, 0.1),
                 Eigen::Vector3d(10.5, 10.5, 21.5), 0.53, [&](const Eigen::Vector3d& q) {
                   return eye.distance_inside(q) >= config_->procedure.safety_margin_mm &&
                          !cone.blocks(q) && q.norm() >= below_mm;
                 });
  ASSERT_GT(cover.inside, 5000);
  EXPECT_GT(cover.fraction(), 0.995) << cover.covered << " of " << cover.inside;
}

TEST_F(CoveragePlannerTest, PlansAreTheSameOnAnyNumberOfThreads) {
  // A layer's rays, and the layers' lines, run on planner.threads threads, each writing its
  // own results: the plan, a re-plan in two parts and a redesign of the later layers come out
  // the same to the bit. The line check (the node's is the shared safety check) is called from
  // every thread; here it is the true sphere's, 0.1 mm inward, so that it pulls ends in.
  const AnalyticEye eye;
  std::vector<std::unique_ptr<CoveragePlanner>> planners;
  for (const int threads : {1, 2, 3}) {
    SystemConfig config = *config_;
    config.planner.threads = threads;
    planners.push_back(std::make_unique<CoveragePlanner>(config, *robot_));
    planners.back()->set_line_check([&](const Eigen::Vector3d& tip) {
      return eye.distance_inside(tip) - config_->procedure.instrument_radius_mm -
             config_->procedure.safety_margin_mm - 0.1;
    });
  }
  auto expect_same = [&](const char* when) {
    const CoveragePlanner& one = *planners[0];
    ASSERT_GT(one.layer_count(), 5) << when;
    EXPECT_TRUE(keeps_truth(one.path_from(0), eye, config_->procedure)) << when;
    for (size_t k = 1; k < planners.size(); ++k) {
      const CoveragePlanner& other = *planners[k];
      ASSERT_EQ(other.layer_count(), one.layer_count()) << when << ", " << k + 1 << " threads";
      for (int l = 0; l < one.layer_count(); ++l) {
        EXPECT_EQ(other.layer(l).boundary.outer_alpha, one.layer(l).boundary.outer_alpha)
            << when << ", layer " << l << ", " << k + 1 << " threads";
        EXPECT_EQ(other.layer(l).boundary.intervals, one.layer(l).boundary.intervals)
            << when << ", layer " << l << ", " << k + 1 << " threads";
        EXPECT_TRUE(same_points(other.layer(l).rounded, one.layer(l).rounded))
            << when << ", layer " << l << ", " << k + 1 << " threads";
      }
    }
  };
  // A wide band first, as on the prior; readings then move the bottom out (a redesign).
  for (auto& planner : planners) planner->plan(fitted_model(eye, 0.3), 0.05);
  expect_same("the plan");
  for (auto& planner : planners) planner->replan_near(fitted_model(eye, 0.0004), 2, 0.05, false);
  expect_same("the near layers of a re-plan");
  for (auto& planner : planners) planner->refresh_later();
  ASSERT_EQ(planners[0]->redesigns(), 1);
  expect_same("the rest of the re-plan, with a redesign");
  // The current layer alone: its joins' pushes and their smoothing are what then runs on the
  // threads (in chunks of its points).
  for (auto& planner : planners) planner->replan_near(fitted_model(eye, 0.0004), 4, 0.05, true);
  expect_same("the current layer alone");
  EXPECT_GT(planners[0]->pushed_points(), 0) << "no join was pushed: the pushes are not compared";
  for (size_t k = 1; k < planners.size(); ++k)
    EXPECT_EQ(planners[k]->pushed_points(), planners[0]->pushed_points()) << k + 1 << " threads";
}

TEST_F(CoveragePlannerTest, ABridgeFromRestByTheWallGoesAlongTheShellNotThroughTheWall) {
  // The robot rests within the planner's slack of the wall (where a bound that moved in leaves
  // it: the shared check lets it be there, segment_clear does not), below a plan point 2 mm
  // deeper and nearer the centre. Neither L-shaped bridge is clear from its first point on.
  // Along the robot's own axis the bridge leaves the eye; along its shell it keeps the margin.
  const AnalyticEye eye;
  auto at = [](double angle_rad, double depth_mm) {  // in the meridian plane away from the lens
    return Eigen::Vector3d(-depth_mm * std::sin(angle_rad), 0.0, depth_mm * std::cos(angle_rad));
  };
  // The angle from c at which a point 12 mm deep lies 0.05 mm inside the safe surface.
  double lo = 0.0, hi = 1.2;
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (planner_->wall_feasibility_mm(at(mid, 12.0)) > 0.05 ? lo : hi) = mid;
  }
  const Eigen::Vector3d from = at(lo, 12.0), to = at(0.6 * lo, 14.0);
  const double step = config_->planner.path_step_mm;
  ASSERT_NEAR(planner_->wall_feasibility_mm(from), 0.05, 1e-6);
  ASSERT_GT(planner_->wall_feasibility_mm(to), 0.5);
  ASSERT_FALSE(planner_->segment_clear(from, from, step)) << "the robot is not within the slack";
  double axis_closest_mm = 1e9;
  for (const Eigen::Vector3d& x : CoveragePlanner::l_bridge(from, to, true, step))
    axis_closest_mm = std::min(axis_closest_mm, eye.distance_inside(x));
  EXPECT_LT(axis_closest_mm, 0.0) << "the axis-first bridge was to leave the eye";

  const std::vector<Eigen::Vector3d> bridge = planner_->bridge_from_rest(from, to, step);
  ASSERT_FALSE(bridge.empty());
  EXPECT_LT((bridge.back() - to).norm(), 1e-12);
  Eigen::Vector3d previous = from;
  for (const Eigen::Vector3d& x : bridge) {
    EXPECT_LE((x - previous).norm(), 1.02 * step);  // chords projected onto a shell stretch
    previous = x;
  }
  // On the truth: the tip sphere keeps the margin from the true sphere all the way.
  std::vector<Eigen::Vector3d> from_rest{from};
  from_rest.insert(from_rest.end(), bridge.begin(), bridge.end());
  EXPECT_TRUE(keeps_truth(from_rest, eye, config_->procedure));
}

TEST_F(CoveragePlannerTest, CoverageGridClearsWhatTheTipPasses) {
  CoverageGrid grid(1.0, 1.0, Eigen::Vector3d(-12, -12, 0), Eigen::Vector3d(12, 12, 22));
  while (!grid.classified_once()) grid.classify(*planner_, 5000);
  const CoverageCounts before = grid.counts();
  EXPECT_EQ(before.cleared, 0);
  EXPECT_GT(before.total, 3000);
  EXPECT_EQ(before.total, before.not_yet_reached + before.unreachable);
  // The lens cone holds unreachable checkpoints.
  EXPECT_GT(before.unreachable, 50);
  // Sweep along the first layer: exactly the checkpoints within 1 mm of a swept point clear.
  const TipPath& path = planner_->layer(0).path;
  for (const PathPoint& p : path.points()) grid.sweep(p.p);
  for (size_t i = 0; i < grid.size(); ++i) {
    if (!grid.inside(i)) continue;
    double nearest = 1e9;
    for (const PathPoint& p : path.points())
      nearest = std::min(nearest, (p.p - grid.point(i)).norm());
    EXPECT_EQ(grid.cleared(i), nearest <= 1.0) << grid.point(i).transpose();
  }
  const CoverageCounts after = grid.counts();
  EXPECT_GT(after.cleared, 0);
  EXPECT_EQ(after.total, after.cleared + after.not_yet_reached + after.unreachable);
  // What a tour left unswept counts as unreachable from then on, through reclassification,
  // and is not offered to a tour again.
  const int missed = grid.mark_missed_by_tour();
  EXPECT_EQ(missed, after.not_yet_reached);
  grid.classify_all(*planner_);
  const CoverageCounts final_counts = grid.counts();
  EXPECT_EQ(final_counts.not_yet_reached, 0);
  EXPECT_EQ(final_counts.missed_by_tour, missed);
  EXPECT_EQ(final_counts.unreachable, after.unreachable + missed);
  std::vector<Eigen::Vector3d> left;
  grid.remaining(&left, nullptr);
  EXPECT_TRUE(left.empty());
  EXPECT_EQ(grid.mark_missed_by_tour(), 0);
}

// The truth check that every path test relies on fails, naming the point, on each of its rules.
TEST(KeepsTruth, NamesTheFirstPointThatBreaksARule) {
  const ProcedureConfig procedure;
  const AnalyticEye eye;  // the sphere through the entry point, 10.74 mm in radius
  const Eigen::Vector3d fine(0.0, 0.0, 10.0);
  const Eigen::Vector3d lens_centre(procedure.lens.centre_mm[0], procedure.lens.centre_mm[1],
                                    procedure.lens.centre_mm[2]);
  EXPECT_TRUE(keeps_truth(std::vector<Eigen::Vector3d>{fine, fine}, eye, procedure));
  auto failure = [&](const std::vector<Eigen::Vector3d>& points) {
    const ::testing::AssertionResult result = keeps_truth(points, eye, procedure);
    return result ? std::string("passed") : std::string(result.message());
  };
  // The tip sphere 0.49 mm from the retina at the second point, 0.53 mm at the first, 0.04 mm
  // before it; and 0.23 mm at a point 11 mm on, which the points between reach first.
  const std::string at_second =
      failure({Eigen::Vector3d(0.0, 0.0, 20.7), Eigen::Vector3d(0.0, 0.0, 20.74)});
  EXPECT_NE(at_second.find("point 1 of 2"), std::string::npos) << at_second;
  EXPECT_NE(at_second.find("from the true retina"), std::string::npos) << at_second;
  const std::string between = failure({fine, Eigen::Vector3d(0.0, 0.0, 21.0)});
  EXPECT_NE(between.find("point 0 of 2"), std::string::npos) << between;
  EXPECT_NE(between.find("from the true retina (between this point and the next)"),
            std::string::npos)
      << between;
  EXPECT_NE(failure({fine, lens_centre}).find("meets the lens"), std::string::npos);
  EXPECT_NE(failure({Eigen::Vector3d(0.0, 0.0, 2.0), fine}).find("in the trocar"),
            std::string::npos);
  // Between two points that keep the rules, a middle that does not: across the lens cone, 3 mm
  // along the lens's direction, the ends as near either side of the cone as the rules allow.
  const Eigen::Vector3d in_cone = 3.0 * lens_centre.normalized();
  double side_mm = 0.0;
  while (side_mm < 8.0 && failure({in_cone + side_mm * Eigen::Vector3d::UnitY()}) != "passed")
    side_mm += 0.1;
  const Eigen::Vector3d side_a = in_cone + side_mm * Eigen::Vector3d::UnitY(),
                        side_b = in_cone - side_mm * Eigen::Vector3d::UnitY();
  ASSERT_EQ(failure({side_a}), "passed");
  ASSERT_EQ(failure({side_b}), "passed");
  EXPECT_NE(failure({side_a, side_b}).find("meets the lens (between this point and the next)"),
            std::string::npos);
  EXPECT_EQ(failure({}), "no points to check");
}

TEST(CoveragePlannerConfig, ALensClearanceThatCoversTheEntryPointIsAnErrorNamingIt) {
  // 2 mm of the planner's own clearance (the most its range allows) around the default lens
  // covers the entry point, though the procedure's cone exists: the planner names its key
  // instead of stopping with "lens cone: ...".
  SystemConfig config = load_system_config(VITREO_SOURCE_DIR "/config/default.yaml");
  const double default_clearance_mm = config.planner.lens_clearance_mm;
  config.planner.lens_clearance_mm = 2.0;
  auto cone_exists = [&](double extra_mm) {
    try {
      LensCone(config.procedure.lens, config.procedure.instrument_radius_mm + extra_mm);
      return true;
    } catch (const std::invalid_argument&) {
      return false;
    }
  };
  ASSERT_TRUE(cone_exists(0.0));
  ASSERT_FALSE(cone_exists(2.0));
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  try {
    CoveragePlanner planner(config, robot);
    FAIL() << "no error";
  } catch (const config::Error& error) {
    EXPECT_NE(std::string(error.what()).find("planner.lens_clearance_mm"), std::string::npos)
        << error.what();
    EXPECT_NE(std::string(error.what()).find("default.yaml"), std::string::npos) << error.what();
  }
  config.planner.lens_clearance_mm = default_clearance_mm;
  EXPECT_NO_THROW(CoveragePlanner(config, robot));
}

}  // namespace
}  // namespace vitreo::planner
