// The cleanup tour: OMPL transfers in (phi, psi, z) that the shared safety check accepts,
// deterministic for a seed, and an ant-colony order through every stop.
#include "vitreo/planner/cleanup_tour.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "planner_test_support.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/timing.hpp"
#include "vitreo/planner/tour_cost.hpp"

namespace vitreo::planner {
namespace {

class CleanupTour : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    config_ = new SystemConfig(load_system_config(VITREO_SOURCE_DIR "/config/default.yaml"));
    robot_ = new RobotModel(RobotModel::load(config_->robot_urdf));
    model_ = new RetinaModel(testing::fitted_model(testing::AnalyticEye{}, 0.0004));
    check_ = new safety::SafetyCheck(config_->procedure, config_->supervisor.check, *robot_);
    check_->set_model(*model_);
    planner_ = new CoveragePlanner(*config_, *robot_);
    planner_->plan(*model_, 0.05);
  }
  static void TearDownTestSuite() {
    delete planner_;
    delete check_;
    delete model_;
    delete robot_;
    delete config_;
  }
  static SystemConfig* config_;
  static RobotModel* robot_;
  static RetinaModel* model_;
  static safety::SafetyCheck* check_;
  static CoveragePlanner* planner_;
};
SystemConfig* CleanupTour::config_ = nullptr;
RobotModel* CleanupTour::robot_ = nullptr;
RetinaModel* CleanupTour::model_ = nullptr;
safety::SafetyCheck* CleanupTour::check_ = nullptr;
CoveragePlanner* CleanupTour::planner_ = nullptr;

TEST_F(CleanupTour, TransferAroundTheLensConeIsSafeAndDeterministic) {
  // Two points at depth 10 on either side of the lens cone (it sits towards +x), as close to it
  // as the check allows: the straight segment between them crosses it.
  const PolarFrame& frame = planner_->frame();  // e1 points to the lens
  auto beside = [&](double side) {
    for (double theta = 0.0; theta < M_PI; theta += 0.02) {
      const Eigen::Vector3d p = 10.0 * frame.direction(0.6, side * theta);
      if (planner_->tip_allowed(p) && check_->check_pose(joints_of(p, 0.0), 0.1).ok()) return p;
    }
    return Eigen::Vector3d(Eigen::Vector3d::Zero());
  };
  const Eigen::Vector3d a = beside(1.0), b = beside(-1.0);
  ASSERT_GT(a.norm(), 0.0);
  ASSERT_GT(b.norm(), 0.0);
  ASSERT_FALSE(planner_->segment_clear(a, b, 0.1));
  const TourOptions options = TourOptions::from(*config_);
  const std::vector<Eigen::Vector3d> leg = plan_transfer(*check_, *robot_, a, b, options, 7);
  ASSERT_GT(leg.size(), 2u);
  EXPECT_EQ(leg.front(), a);
  EXPECT_EQ(leg.back(), b);
  for (size_t i = 0; i + 1 < leg.size(); ++i) {
    const safety::PathReport r =
        check_->check_motion(joints_of(leg[i], 0.0), joints_of(leg[i + 1], 0.0));
    EXPECT_TRUE(r.ok()) << i << ": " << r.describe();
  }
  // And on the truth the model was fitted to: its margin, the lens cone and the trocar.
  EXPECT_TRUE(testing::keeps_truth(leg, testing::AnalyticEye{}, config_->procedure));
  // The same seed gives the same transfer, point for point.
  EXPECT_EQ(plan_transfer(*check_, *robot_, a, b, options, 7), leg);
  // Shorter than going through the centre line at this depth, longer than the chord.
  double length = 0.0;
  for (size_t i = 1; i < leg.size(); ++i) length += (leg[i] - leg[i - 1]).norm();
  EXPECT_GT(length, (b - a).norm());
  EXPECT_LT(length, 3.0 * (b - a).norm());
}

TEST_F(CleanupTour, VisitsEveryStopInAnAntColonyOrder) {
  // Checkpoints (their own tip targets) on both sides of the cone.
  std::vector<Eigen::Vector3d> points;
  // A ring about c that the lens cone cuts: the ends of the arc do not see each other.
  const PolarFrame& frame = planner_->frame();
  for (int k = 0; k < 24; ++k) {
    const double theta = 2.0 * M_PI * k / 24;
    const Eigen::Vector3d p = (8.0 + 0.5 * (k % 3)) * frame.direction(0.9, theta);
    if (planner_->tip_allowed(p) && check_->check_pose(joints_of(p, 0.0), 0.1).ok())
      points.push_back(p);
  }
  ASSERT_GE(points.size(), 6u);
  const Eigen::Vector3d start = 6.0 * Eigen::Vector3d(-0.2, 0.0, 1.0).normalized();
  const TourOptions options = TourOptions::from(*config_);
  const TourResult tour =
      plan_cleanup_tour(*planner_, *check_, *robot_, start, points, points, options);
  EXPECT_EQ(tour.visited, static_cast<int>(points.size()));
  EXPECT_EQ(tour.failed_legs, 0);
  EXPECT_GT(tour.planned_legs, 0);  // some legs had to go around the cone
  EXPECT_LE(tour.cost_mm, tour.nearest_neighbour_cost_mm + 1e-9);
  // The path passes within the cleaning radius of every checkpoint.
  for (const Eigen::Vector3d& p : points) {
    double nearest = 1e9;
    for (const PathPoint& q : tour.path.points()) nearest = std::min(nearest, (q.p - p).norm());
    EXPECT_LE(nearest, config_->procedure.cleaning_radius_mm);
  }
  // Every point of it is safe, by the shared check and on the truth.
  for (const PathPoint& q : tour.path.points())
    EXPECT_TRUE(check_->check_pose(joints_of(q.p, 0.0)).ok());
  EXPECT_TRUE(testing::keeps_truth(tour.path, testing::AnalyticEye{}, config_->procedure));
  // Deterministic.
  const TourResult again =
      plan_cleanup_tour(*planner_, *check_, *robot_, start, points, points, options);
  EXPECT_EQ(again.path.points().size(), tour.path.points().size());
  EXPECT_DOUBLE_EQ(again.cost_mm, tour.cost_mm);
}

// The travel costs are evaluated lazily (each stop's candidate list, then what the order uses,
// until the order uses only real costs). The oracle: the same ant colony on every pair's real
// cost, each pair's leg the straight one where it is clear and an OMPL transfer elsewhere.
TEST_F(CleanupTour, LazyCostsFindAnOrderAsShortAsEveryPairCosted) {
  // Stops on both sides of the lens cone, at five depths and three angles from c each: the
  // straight legs between the two sides cross it.
  const PolarFrame& frame = planner_->frame();  // e1 points to the lens
  std::vector<Eigen::Vector3d> points;
  for (const double side : {1.0, -1.0}) {
    for (const double depth : {7.0, 8.0, 9.0, 10.0, 11.0}) {
      for (const double angle : {0.5, 0.7, 0.9}) {
        for (double theta = 0.0; theta < M_PI; theta += 0.02) {
          const Eigen::Vector3d p = depth * frame.direction(angle, side * theta);
          if (planner_->tip_allowed(p) && check_->check_pose(joints_of(p, 0.0), 0.1).ok()) {
            points.push_back(p);
            break;
          }
        }
      }
    }
  }
  ASSERT_GE(points.size(), 30u);
  const Eigen::Vector3d start = 6.0 * Eigen::Vector3d(-0.2, 0.0, 1.0).normalized();
  const TourOptions options = TourOptions::from(*config_);
  const TourResult tour =
      plan_cleanup_tour(*planner_, *check_, *robot_, start, points, points, options);
  ASSERT_EQ(tour.visited, static_cast<int>(points.size())) << "each point is its own stop";
  EXPECT_EQ(tour.failed_legs, 0);
  EXPECT_TRUE(testing::keeps_truth(tour.path, testing::AnalyticEye{}, config_->procedure));

  std::vector<Eigen::Vector3d> nodes = {start};
  nodes.insert(nodes.end(), points.begin(), points.end());
  const int n = static_cast<int>(nodes.size());
  tsp::CostMatrix every_pair(n);
  int around = 0;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      const Eigen::Vector3d &a = nodes[static_cast<size_t>(i)], &b = nodes[static_cast<size_t>(j)];
      double length = (b - a).norm();
      if (!planner_->segment_clear(a, b, options.step_mm)) {
        ++around;
        const std::vector<Eigen::Vector3d> leg =
            plan_transfer(*check_, *robot_, a, b, options, static_cast<uint32_t>(i * n + j));
        ASSERT_FALSE(leg.empty()) << i << "-" << j;
        ASSERT_TRUE(testing::keeps_truth(leg, testing::AnalyticEye{}, config_->procedure))
            << i << "-" << j;
        length = 0.0;
        for (size_t m = 1; m < leg.size(); ++m) length += (leg[m] - leg[m - 1]).norm();
      }
      every_pair.set(i, j, length);
    }
  }
  ASSERT_GT(around, n) << "too few pairs blocked for the test to mean anything";
  const tsp::AcsResult oracle = tsp::solve_open_path(every_pair, 0, options.acs(n));
  // OMPL's transfers differ by seed: 2 % of the tour for those.
  EXPECT_LE(tour.cost_mm, 1.02 * oracle.cost) << "oracle " << oracle.cost;
  // Each stop's 15 candidates alone are half the pairs of so few stops; OMPL is what costs.
  EXPECT_LT(tour.evaluated_legs, 0.6 * n * (n - 1) / 2) << "of " << n * (n - 1) / 2 << " pairs";
  EXPECT_LT(tour.planned_legs, around / 3) << "OMPL for most of the pairs across the cone";
  std::printf(
      "lazy tour %.1f mm (%d pairs costed, %d by OMPL, %d orderings), every pair %.1f mm "
      "(%d by OMPL)\n",
      tour.cost_mm, tour.evaluated_legs, tour.planned_legs, tour.orderings, oracle.cost, around);
}

}  // namespace
}  // namespace vitreo::planner
