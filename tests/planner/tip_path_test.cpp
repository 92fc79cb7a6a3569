// Corner rounding of a tip path, against the geometry of the corner it replaces, and what it buys
// the timing: a tip that slows through the corner instead of stopping at it. Where a point lies
// on a path with two lanes side by side.
#include "vitreo/planner/tip_path.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "planner_test_support.hpp"
#include "vitreo/planner/timing.hpp"

namespace vitreo::planner {
namespace {

// An L: along x to the corner at (1, 0, 10), then along y, points 0.2 mm apart.
TipPath right_angle() {
  TipPath path;
  for (int i = 0; i <= 5; ++i) path.append({0.2 * i, 0.0, 10.0}, 0, PathKind::kLine);
  for (int i = 1; i <= 5; ++i) path.append({1.0, 0.2 * i, 10.0}, 0, PathKind::kConnector);
  return path;
}

double largest_turn_rad(const TipPath& path) {
  double largest = 0.0;
  for (size_t i = 1; i + 1 < path.size(); ++i)
    largest = std::max(largest, testing::turn_rad(path, i));
  return largest;
}

double distance_to_segment(const Eigen::Vector3d& x, const Eigen::Vector3d& a,
                           const Eigen::Vector3d& b) {
  const double t = std::clamp((x - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
  return (x - (a + t * (b - a))).norm();
}

const auto kAnywhere = [](const Eigen::Vector3d&) { return true; };

TEST(RoundCorners, ARightAngleBecomesAnArcThatCutsTheCornerByAtMostTheCut) {
  const TipPath before = right_angle();
  TipPath path = before;
  const CornerRounding options;
  EXPECT_EQ(round_corners(&path, options, kAnywhere), 1);
  EXPECT_LE(largest_turn_rad(path), options.step_rad + 1e-9);
  EXPECT_EQ(path[0].p, before[0].p);
  EXPECT_EQ(path.back(), before.back());
  const Eigen::Vector3d corner(1.0, 0.0, 10.0);
  double nearest_mm = std::numeric_limits<double>::infinity(), off_mm = 0.0;
  for (const PathPoint& q : path.points()) {
    nearest_mm = std::min(nearest_mm, (q.p - corner).norm());
    // Inside the corner, within the cut of the two legs.
    off_mm = std::max(off_mm, std::min(distance_to_segment(q.p, {0, 0, 10}, corner),
                                       distance_to_segment(q.p, corner, {1, 1, 10})));
    EXPECT_LE(q.p.x(), 1.0 + 1e-12);
    EXPECT_GE(q.p.y(), -1e-12);
  }
  // The arc's middle (sampled: 16 pieces) is exactly the cut from the vertex; no point is
  // farther than that from the legs.
  EXPECT_NEAR(nearest_mm, options.max_cut_mm, 1e-9);
  EXPECT_LE(off_mm, options.max_cut_mm + 1e-9);
  EXPECT_LT(path.length_mm(), before.length_mm());
  EXPECT_GT(path.length_mm(), before.length_mm() - 2.0 * options.max_cut_mm);
}

TEST(RoundCorners, OnAShellTheArcStaysOnTheShell) {
  // Two great circles of a sphere of 10 mm meeting at 30 degrees.
  TipPath path;
  const double r = 10.0, step = 0.02;  // rad along each
  for (int i = 0; i <= 10; ++i) {
    const double t = step * i;
    path.append(r * Eigen::Vector3d(std::sin(t), 0.0, std::cos(t)), 0, PathKind::kLine);
  }
  const Eigen::Vector3d corner = path.back();
  const Eigen::Vector3d east = corner.normalized().cross(Eigen::Vector3d::UnitY()).normalized();
  const Eigen::Vector3d along =
      std::cos(0.52) * (-east) + std::sin(0.52) * Eigen::Vector3d::UnitY();
  for (int i = 1; i <= 10; ++i) {
    const double t = step * i;
    path.append(r * (std::cos(t) * corner.normalized() + std::sin(t) * along), 0, PathKind::kLine);
  }
  ASSERT_GT(largest_turn_rad(path), 0.45);
  EXPECT_EQ(round_corners(&path, CornerRounding{}, kAnywhere), 1);
  for (const PathPoint& q : path.points()) EXPECT_NEAR(q.p.norm(), r, 1e-12);
  EXPECT_LE(largest_turn_rad(path), 0.35);  // what the timing takes for a corner
}

TEST(RoundCorners, KeepsACornerWhoseArcIsNotAllowedAReversalAndDropsRepeatedPoints) {
  TipPath path = right_angle();
  EXPECT_EQ(
      round_corners(&path, CornerRounding{}, [](const Eigen::Vector3d& x) { return x.y() > 0.05; }),
      0);
  EXPECT_EQ(path.size(), right_angle().size());
  EXPECT_EQ(path[5].p, Eigen::Vector3d(1.0, 0.0, 10.0));
  TipPath back_and_forth;
  for (int i = 0; i <= 5; ++i) back_and_forth.append({0.2 * i, 0.0, 10.0}, 0, PathKind::kLine);
  back_and_forth.append({1.0, 0.0, 10.0}, 0, PathKind::kLine);  // repeated
  for (int i = 4; i >= 0; --i) back_and_forth.append({0.2 * i, 0.01, 10.0}, 0, PathKind::kLine);
  EXPECT_EQ(round_corners(&back_and_forth, CornerRounding{}, kAnywhere), 0);
  EXPECT_EQ(back_and_forth.size(), 11u);
}

TEST(RoundCorners, OnlyTheFlaggedVerticesAreConsidered) {
  // A plan made of rounded layers rounds only where they meet: its other vertices were
  // rounded, or kept, on the model their layer was built on.
  TipPath path = right_angle();
  std::vector<char> only(path.size(), 1);
  only[5] = 0;  // the corner
  EXPECT_EQ(round_corners(&path, CornerRounding{}, kAnywhere, &only), 0);
  EXPECT_EQ(path.size(), right_angle().size());
  only.assign(path.size(), 0);
  only[5] = 1;
  EXPECT_EQ(round_corners(&path, CornerRounding{}, kAnywhere, &only), 1);
  EXPECT_GT(path.size(), right_angle().size());
  EXPECT_LT(largest_turn_rad(path), 0.11);
}

TEST(RoundCorners, TheTipSlowsThroughARoundedCornerInsteadOfStopping) {
  const RobotModel robot = RobotModel::load(VITREO_SOURCE_DIR "/config/robot.urdf");
  const TimingLimits limits = TimingLimits::from(robot, 5.0, 20.0);
  auto slowest_inside = [&](const TipPath& path) {
    std::vector<Eigen::Vector3d> points;
    for (const PathPoint& q : path.points()) points.push_back(q.p);
    const TimedPath timed = time_parameterize(points, 0.0, 0.0, 0.0, limits);
    double slowest = std::numeric_limits<double>::infinity();
    for (size_t i = 3; i + 3 < timed.v_mm_s.size(); ++i)
      slowest = std::min(slowest, timed.v_mm_s[i]);
    return slowest;
  };
  TipPath rounded = right_angle();
  round_corners(&rounded, CornerRounding{}, kAnywhere);
  EXPECT_NEAR(slowest_inside(right_angle()), 0.0, 1e-12);
  // Through a radius of about 0.02 mm at 20 mm/s^2: a few tenths of a mm/s.
  EXPECT_GT(slowest_inside(rounded), 0.2);
}

// Two lanes 1.5 mm apart joined by a U-turn: along x at y = 0 from 0 to 60 mm, back at y = 1.5.
TipPath two_lanes() {
  TipPath path;
  for (int i = 0; i <= 120; ++i) path.append({0.5 * i, 0.0, 10.0}, 0, PathKind::kLine);
  for (int k = 1; k < 8; ++k) {
    const double a = -0.5 * M_PI + M_PI * k / 8.0;
    path.append({60.0 + 0.75 * std::cos(a), 0.75 + 0.75 * std::sin(a), 10.0}, 0,
                PathKind::kConnector);
  }
  for (int i = 120; i >= 0; --i) path.append({0.5 * i, 1.5, 10.0}, 0, PathKind::kLine);
  return path;
}

TEST(LocateOnPath, ThePointNearItsExpectedPlaceWinsOverANearerOneOnTheNextLane) {
  // 0.9 mm from the first lane where it is expected, 0.6 mm from the second lane 100 mm on (as
  // a ring that a re-plan pushed in): the first lane's point. The nearest point alone took the
  // second lane's, and the 100 mm between were never run.
  const TipPath path = two_lanes();
  const Eigen::Vector3d p(10.0, 0.9, 10.0);
  const double s = locate_on_path(path, p, 10.0, 0.0, path.length_mm(), 20.0);
  EXPECT_LT((path.at(s) - Eigen::Vector3d(10.0, 0.0, 10.0)).norm(), 1e-9) << s;
  // Where the range leaves only the second lane out: its point.
  const double lo = path.length_mm() - 60.0;
  const double s_second = locate_on_path(path, p, 10.0, lo, path.length_mm(), 20.0);
  EXPECT_LT((path.at(s_second) - Eigen::Vector3d(10.0, 1.5, 10.0)).norm(), 1e-9) << s_second;
  // A point on the path is located exactly, 4 mm from where it is expected, and on the second
  // lane, 100 mm from where it is expected and 1.5 mm from the first lane there.
  EXPECT_DOUBLE_EQ(locate_on_path(path, {10.0, 0.0, 10.0}, 14.0, 0.0, path.length_mm(), 20.0),
                   10.0);
  const double s_lane2 = locate_on_path(path, {10.0, 1.5, 10.0}, 10.0, 0.0, path.length_mm(), 20.0);
  EXPECT_LT((path.at(s_lane2) - Eigen::Vector3d(10.0, 1.5, 10.0)).norm(), 1e-9) << s_lane2;
  // Nothing in the range: the expected place, clamped to the path.
  EXPECT_DOUBLE_EQ(locate_on_path(path, p, 1e4, 1e4, 2e4, 20.0), path.length_mm());
}

}  // namespace
}  // namespace vitreo::planner
