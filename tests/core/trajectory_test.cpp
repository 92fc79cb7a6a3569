// Sampling a trajectory's cubic Hermite segments, at its ends above all.
#include "vitreo/core/trajectory.hpp"

#include <gtest/gtest.h>

#include <vector>

namespace vitreo {
namespace {

TEST(Trajectory, AtAnEndTheSampleIsThatWaypointVelocityIncludedAndRestOutside) {
  // At an end the interpolant's own velocity (the limit from inside the span), not rest: a
  // trajectory whose first point moves must not look like one that starts at rest.
  std::vector<Waypoint> w(2);
  w[0].utime = 1'000'000;
  w[1].utime = 1'100'000;
  w[0].position = {0.1, -0.1, 0.0, 10.0};
  w[1].position = {0.1, -0.1, 0.0, 10.25};
  w[0].velocity = {0.0, 0.0, 0.0, 2.0};
  w[1].velocity = {0.0, 0.0, 0.0, 3.0};
  for (size_t end = 0; end < 2; ++end) {
    const int64_t t = w[end].utime;
    const int64_t inside = end == 0 ? t + 1 : t - 1;  // 1 us into the span
    const int64_t outside = end == 0 ? t - 1 : t + 1;
    const JointSample at = sample_waypoints(w, t);
    EXPECT_EQ(at.position, w[end].position);
    EXPECT_EQ(at.velocity, w[end].velocity);
    EXPECT_NEAR(sample_waypoints(w, inside).velocity[kInsertion], w[end].velocity[kInsertion],
                1e-3);
    const JointSample beyond = sample_waypoints(w, outside);
    EXPECT_EQ(beyond.position, w[end].position);
    EXPECT_EQ(beyond.velocity, JointVector{});
  }
}

}  // namespace
}  // namespace vitreo
