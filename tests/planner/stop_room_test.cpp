// Speed caps that leave room for the supervisor's controlled stop: at every point's cap, the
// stop the supervisor would check (SafetyCheck::stop_reach, check_stop) keeps the margin along
// a densely sampled line, and a stop with room to spare is not slowed.
#include "vitreo/planner/stop_room.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <tuple>

#include "planner_test_support.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/core/trajectory.hpp"
#include "vitreo/planner/timing.hpp"

namespace vitreo::planner {
namespace {

class StopRoom : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    config_ = new SystemConfig(load_system_config(VITREO_SOURCE_DIR "/config/default.yaml"));
    robot_ = new RobotModel(RobotModel::load(config_->robot_urdf));
    model_ = new RetinaModel(testing::fitted_model(eye_, 0.0004));
    check_ = new safety::SafetyCheck(config_->procedure, config_->supervisor.check, *robot_);
    check_->set_model(*model_);
  }
  static void TearDownTestSuite() {
    delete check_;
    delete model_;
    delete robot_;
    delete config_;
  }

  static StopRoomOptions options() {
    StopRoomOptions o;
    o.tip_speed_mm_s = config_->procedure.tip_speed_mm_s;
    o.stop_deceleration_fraction = config_->supervisor.stop_deceleration_fraction;
    return o;
  }

  // Points about step_mm apart from depth `from` below the true retina to `to` below it, along
  // directions d(t) for t in [0, 1].
  template <typename Direction>
  static std::vector<Eigen::Vector3d> path(Direction d, double from_gap_mm, double to_gap_mm,
                                           double step_mm = 0.2) {
    std::vector<Eigen::Vector3d> out;
    const int n = 4000;
    for (int i = 0; i <= n; ++i) {
      const double t = static_cast<double>(i) / n;
      const Eigen::Vector3d dir = d(t);
      const Eigen::Vector3d p =
          (eye_.radius_along(dir) - (from_gap_mm + t * (to_gap_mm - from_gap_mm))) * dir;
      if (out.empty() || (p - out.back()).norm() >= step_mm || i == n) out.push_back(p);
    }
    return out;
  }

  static std::vector<double> arc_of(const std::vector<Eigen::Vector3d>& points) {
    std::vector<double> arc(points.size(), 0.0);
    for (size_t j = 1; j < points.size(); ++j)
      arc[j] = arc[j - 1] + (points[j] - points[j - 1]).norm();
    return arc;
  }

  // Minimum clearance along the joint line a -> b, sampled 2000 times (with no saturation).
  static double dense_min_clearance_mm(const JointVector& a, const JointVector& b) {
    double lowest = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= 2000; ++k) {
      JointVector q;
      for (size_t u = 0; u < q.size(); ++u) q[u] = a[u] + (b[u] - a[u]) * k / 2000.0;
      lowest = std::min(lowest, check_->tip_clearance_mm(q, 20.0));
    }
    return lowest;
  }

  struct Counts {
    int capped = 0;     // below the speed limit
    int unlimited = 0;  // at the limit or uncapped
    int between = 0;    // capped, above the floor
  };

  // Every point's stop at its cap passes check_stop and keeps the margin on the dense line; where
  // the full speed's stop keeps it with room to spare and ends in the eye, the cap is the speed
  // limit.
  static Counts expect_caps_hold(const std::vector<Eigen::Vector3d>& points) {
    const StopRoomOptions o = options();
    const std::vector<double> arc = arc_of(points);
    const std::vector<double> cap = stop_room_speed_caps(*check_, points, arc, 0.0, o);
    EXPECT_EQ(cap.size(), points.size());
    Counts counts;
    for (size_t j = 0; j < points.size(); ++j) {
      const size_t a = j == 0 ? 0 : j - 1, b = std::min(points.size() - 1, j + 1);
      const JointVector qa = joints_of(points[a], 0.0), qb = joints_of(points[b], 0.0);
      const JointVector q = joints_of(points[j], 0.0);
      auto stop_at = [&](double speed_mm_s) {
        JointVector v{};
        for (size_t u = 0; u < v.size(); ++u)
          v[u] = speed_mm_s * (qb[u] - qa[u]) / (arc[b] - arc[a]);
        return check_->stop_reach(q, v, o.stop_deceleration_fraction);
      };
      // The stop's end, and where it would be from the next point: the profile may brake from
      // this cap through the step to it. Both in the eye, outside the cone, within the limits.
      auto ends_in_the_eye = [&](const JointVector& end) {
        JointVector end_ahead = end;
        for (size_t u = 0; u < end.size(); ++u) end_ahead[u] += qb[u] - q[u];
        return check_->check_pose_except_clearance(end).ok() &&
               check_->check_pose_except_clearance(end_ahead).ok();
      };
      const double speed = std::min(cap[j], o.tip_speed_mm_s);
      if (speed > o.floor_speed_mm_s) {  // the floor promises nothing: not even it may fit
        const JointVector end = stop_at(speed);
        const safety::PoseReport report = check_->check_stop(q, end);
        EXPECT_TRUE(report.ok()) << "point " << j << " at " << speed << " mm/s";
        EXPECT_TRUE(ends_in_the_eye(end)) << "point " << j << " at " << speed << " mm/s";
        EXPECT_GE(dense_min_clearance_mm(q, end), config_->procedure.safety_margin_mm)
            << "point " << j;
      }
      // The bound from 16 pieces is within half a piece of the truth.
      const JointVector full = stop_at(o.tip_speed_mm_s);
      const double full_mm = safety::tip_travel_bound_mm(q, full);
      const double need_mm = check_->stop_clearance_needed_mm(full_mm) + 0.01;
      if (ends_in_the_eye(full) &&
          dense_min_clearance_mm(q, full) >= need_mm + full_mm / 16.0 + 0.01) {
        EXPECT_GE(cap[j], o.tip_speed_mm_s) << "point " << j << " is slowed needlessly";
      }
      if (cap[j] < o.tip_speed_mm_s) {
        ++counts.capped;
        EXPECT_GE(cap[j], o.floor_speed_mm_s);
        if (cap[j] > o.floor_speed_mm_s) ++counts.between;
      } else {
        ++counts.unlimited;
      }
    }
    return counts;
  }

  // What the supervisor does with the planner's trajectories: each path timed under its caps from
  // rest to rest, and every setpoint of it (sampled at 1 kHz from the waypoints) put through
  // check_stop from the end of its coast. Returns how many setpoints were blocked; *setpoints gets
  // how many there were, *first the first blocked one.
  static int blocked_setpoints(const std::vector<Eigen::Vector3d>& points, int* setpoints,
                               std::string* first) {
    const planner::TimingLimits limits = planner::TimingLimits::from(
        *robot_, config_->procedure.tip_speed_mm_s, config_->procedure.tip_acceleration_mm_s2);
    const double fraction = config_->supervisor.stop_deceleration_fraction;
    const std::vector<double> cap =
        stop_room_speed_caps(*check_, points, arc_of(points), 0.0, options());
    const TimedPath timed = time_parameterize(points, 0.0, 0.0, 0.0, limits, nullptr, &cap);
    const std::vector<Waypoint> waypoints = sample_timed_path(
        timed, 0, config_->planner.waypoint_period_s, std::numeric_limits<double>::infinity(), 0.0);
    int blocked = 0;
    *setpoints = 0;
    for (int64_t t = 0; t <= waypoints.back().utime; t += 1000, ++*setpoints) {
      const JointSample s = sample_waypoints(waypoints, t);
      const safety::PoseReport report =
          check_->check_stop(s.position, check_->stop_reach(s.position, s.velocity, fraction));
      if (report.ok()) continue;
      if (blocked++ == 0) {
        *first = "at " + std::to_string(t * 1e-6) + " s, depth " +
                 std::to_string(s.position[kInsertion]) +
                 " mm: " + safety::fault_name(report.fault);
      }
    }
    return blocked;
  }

  static const testing::AnalyticEye eye_;
  static SystemConfig* config_;
  static RobotModel* robot_;
  static RetinaModel* model_;
  static safety::SafetyCheck* check_;
};
const testing::AnalyticEye StopRoom::eye_{};
SystemConfig* StopRoom::config_ = nullptr;
RobotModel* StopRoom::robot_ = nullptr;
RetinaModel* StopRoom::model_ = nullptr;
safety::SafetyCheck* StopRoom::check_ = nullptr;

TEST_F(StopRoom, StraightAtTheWallTheCapsFallToTheFloorAndEveryStopKeepsTheMargin) {
  const std::vector<Eigen::Vector3d> points =
      path([](double) { return direction(-0.2, 0.1); }, 6.0, 0.75);
  ASSERT_GT(points.size(), 20u);
  const Counts counts = expect_caps_hold(points);
  // Far from the wall the stop fits whole; the last millimetres are slowed.
  EXPECT_GT(counts.unlimited, 5);
  EXPECT_GT(counts.between, 3);
}

TEST_F(StopRoom, AlongTheWallTheStopsKeepTheMarginAndRoomySpansRunAtTheLimit) {
  const std::vector<Eigen::Vector3d> points =
      path([](double t) { return direction(-0.25, -0.6 + 1.2 * t); }, 3.0, 0.75);
  ASSERT_GT(points.size(), 20u);
  const Counts counts = expect_caps_hold(points);
  EXPECT_GT(counts.unlimited, 5);
}

TEST_F(StopRoom, OutToTheTrocarsEndEveryStopStaysInTheEye) {
  // Straight out along the axis, far from the retina, to 0.027 mm below the trocar's end in
  // steps of 0.05 mm (the default eye's final retreat): clearance never binds, the trocar zone
  // does.
  const double trocar_end_mm = config_->procedure.trocar_end_depth_mm;
  const Eigen::Vector3d axis = direction(0.0105, 0.5967);
  std::vector<Eigen::Vector3d> points;
  for (int k = 40; k >= 0; --k) points.push_back((trocar_end_mm + 0.027 + 0.05 * k) * axis);
  const Counts counts = expect_caps_hold(points);
  // Some way in the stop fits whole; the last few tenths of a millimetre are slowed.
  EXPECT_GT(counts.unlimited, 10);
  EXPECT_GT(counts.between, 3);
}

TEST_F(StopRoom, NoSetpointOfARetreatTimedUnderItsCapsIsBlocked) {
  // Out along the axis to just below the trocar's end. The first is the default eye's final
  // retreat (0.1 mm in two steps; a setpoint 0.035 mm before its end was blocked, its stop 0.1
  // um beyond the trocar's end). The second ends 0.02 mm below it, as the planner's shortest
  // retreats do (PlannerNode::retreat_depth_mm): with caps for clearance alone a stop went 8 um
  // beyond the end, and with caps that ignore the braking through the step after a point 10 um.
  // The last runs from 8 mm deep in the planner's 0.2 mm steps.
  const double trocar_end_mm = config_->procedure.trocar_end_depth_mm;
  const Eigen::Vector3d axis = direction(0.0105, 0.5967);
  for (const auto& [from_mm, to_mm, steps] :
       {std::tuple{trocar_end_mm + 0.127, trocar_end_mm + 0.027, 2},
        std::tuple{trocar_end_mm + 0.42, trocar_end_mm + 0.02, 3},
        std::tuple{8.0, trocar_end_mm + 0.2, 23}}) {
    std::vector<Eigen::Vector3d> points;
    for (int i = 0; i <= steps; ++i)
      points.push_back((from_mm + (to_mm - from_mm) * i / steps) * axis);
    int setpoints = 0;
    std::string first;
    EXPECT_EQ(blocked_setpoints(points, &setpoints, &first), 0)
        << "from " << from_mm << ": " << first;
    EXPECT_GT(setpoints, 100);
  }
}

TEST_F(StopRoom, NoSetpointOfAnApproachToTheLensConeTimedUnderItsCapsIsBlocked) {
  // Along a shell, straight (in the joints' angles) towards the lens, to 0.02-0.3 mm before the
  // lens cone, far from the retina: only the cone binds. With the stop's end unchecked, 6 of
  // these 18 approaches had setpoints blocked by the cone (58 in one).
  const LensConfig& lens = config_->procedure.lens;
  const DirectionDepth at_lens =
      to_direction_depth({lens.centre_mm[0], lens.centre_mm[1], lens.centre_mm[2]});
  int approaches = 0;
  for (const double depth_mm : {7.0, 10.0}) {
    for (const double psi_offset : {-0.3, 0.0, 0.3}) {
      for (const double short_mm : {0.02, 0.1, 0.3}) {
        const double phi0 = at_lens.phi - 1.0, psi0 = at_lens.psi + psi_offset;
        auto joints_at = [&](double t) {
          return JointVector{phi0 + t * (at_lens.phi - phi0), psi0 + t * (at_lens.psi - psi0), 0.0,
                             depth_mm};
        };
        auto in_cone = [&](double t) {
          return check_->check_pose_except_clearance(joints_at(t)).fault ==
                 safety::Fault::kLensCone;
        };
        ASSERT_TRUE(check_->check_pose_except_clearance(joints_at(0.0)).ok());
        ASSERT_TRUE(in_cone(1.0));
        double outside = 0.0, inside = 1.0;  // the cone's edge, by bisection
        for (int k = 0; k < 50; ++k) {
          const double mid = 0.5 * (outside + inside);
          (in_cone(mid) ? inside : outside) = mid;
        }
        auto tip_at = [&](double t) { return robot_->tip_position(joints_at(t)); };
        // The end: short_mm from the edge (by bisection); points about 0.2 mm apart up to it.
        double before = 0.0, after = outside;
        for (int k = 0; k < 50; ++k) {
          const double mid = 0.5 * (before + after);
          ((tip_at(mid) - tip_at(outside)).norm() > short_mm ? before : after) = mid;
        }
        std::vector<Eigen::Vector3d> points{tip_at(0.0)};
        const int n = 400;
        for (int i = 1; i < n; ++i) {
          const double t = before * i / n;
          if ((tip_at(t) - points.back()).norm() >= 0.2 &&
              (tip_at(before) - tip_at(t)).norm() >= 0.1) {
            points.push_back(tip_at(t));
          }
        }
        points.push_back(tip_at(before));
        ASSERT_GT(points.size(), 5u);
        int setpoints = 0;
        std::string first;
        EXPECT_EQ(blocked_setpoints(points, &setpoints, &first), 0)
            << depth_mm << " mm deep, psi offset " << psi_offset << ", " << short_mm
            << " mm short: " << first;
        ++approaches;
      }
    }
  }
  EXPECT_EQ(approaches, 18);
}

TEST_F(StopRoom, BoundsFromTheLineBeforeGiveTheCapsOfQueriesAloneWithFewerQueries) {
  // Along the wall closing in, straight at it, and weaving 1.4 mm from it (points 0.1 mm apart):
  // the caps are the same to the bit, with 40 % fewer queries (450 of 772 when written), and on
  // 2 or 3 threads.
  const std::vector<std::vector<Eigen::Vector3d>> paths{
      path([](double t) { return direction(-0.25, -0.6 + 1.2 * t); }, 3.0, 0.75),
      path([](double) { return direction(-0.2, 0.1); }, 6.0, 0.75),
      path([](double t) { return direction(-0.3 + 0.5 * t, 0.2 * std::sin(6.0 * t)); }, 1.4, 1.4,
           0.1)};
  int with_total = 0, alone_total = 0, capped = 0;
  for (const std::vector<Eigen::Vector3d>& points : paths) {
    const std::vector<double> arc = arc_of(points);
    StopRoomOptions alone = options();
    alone.bound_from_line_before = false;
    int with_queries = 0, alone_queries = 0;
    const std::vector<double> with =
        stop_room_speed_caps(*check_, points, arc, 0.0, options(), &with_queries);
    const std::vector<double> reference =
        stop_room_speed_caps(*check_, points, arc, 0.0, alone, &alone_queries);
    ASSERT_EQ(with.size(), reference.size());
    for (size_t j = 0; j < with.size(); ++j) {
      EXPECT_EQ(with[j], reference[j]) << "point " << j;
      capped += with[j] < options().tip_speed_mm_s;
    }
    EXPECT_LE(with_queries, alone_queries);
    with_total += with_queries;
    alone_total += alone_queries;
    // On threads, each thread's runs of points start without a line before: the same caps.
    for (const int threads : {2, 3}) {
      StopRoomOptions on_threads = options();
      on_threads.threads = threads;
      int threaded_queries = 0;
      const std::vector<double> threaded =
          stop_room_speed_caps(*check_, points, arc, 0.0, on_threads, &threaded_queries);
      EXPECT_EQ(threaded, reference) << threads << " threads";
      EXPECT_GE(threaded_queries, with_queries) << threads << " threads";
      EXPECT_LE(threaded_queries, alone_queries) << threads << " threads";
    }
  }
  EXPECT_GT(capped, 10);  // where the bounds from the line before fall short
  // Queries alone: at least two per point.
  EXPECT_GE(alone_total, 2 * static_cast<int>(paths[0].size() + paths[1].size()));
  EXPECT_LT(with_total, 0.7 * alone_total) << with_total << " of " << alone_total;
}

TEST_F(StopRoom, APointRepeatedOrAloneHasNoCap) {
  const Eigen::Vector3d p = 8.0 * direction(-0.2, 0.1);
  const std::vector<Eigen::Vector3d> points{p, p};
  const std::vector<double> cap = stop_room_speed_caps(*check_, points, {0.0, 0.0}, 0.0, options());
  ASSERT_EQ(cap.size(), 2u);
  EXPECT_TRUE(std::isinf(cap[0]));
  EXPECT_TRUE(std::isinf(cap[1]));
}

}  // namespace
}  // namespace vitreo::planner
