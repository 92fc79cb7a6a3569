// One layer's path on its own: smooth where it closes a loop around the lens cone.
#include "vitreo/planner/layer_path.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace vitreo::planner {
namespace {

TEST(LayerPath, AClosedLoopAroundTheConeHasNoRepeatedPointAndNoCusp) {
  // A round outer line (1.2 rad at 15 mm) and a small lens cone wholly inside it: the cone's
  // outline is a closed loop of its own. It ended on its first point twice, and the zero-length
  // step left the next join without a tangent: the path turned 160 degrees there, and the
  // timing stopped the tip.
  const PolarFrame frame = PolarFrame::about(Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(1, 0, 0));
  LensConfig lens;
  const Eigen::Vector3d centre = 20.0 * frame.direction(0.5, 0.0);
  lens.centre_mm = {centre.x(), centre.y(), centre.z()};
  lens.axis = {0.0, 0.0, 1.0};
  lens.equatorial_radius_mm = 1.0;
  lens.half_thickness_mm = 1.0;
  lens.margin_mm = 0.5;
  const LensCone cone(lens, 0.25);
  const ConeOutline outline(cone, 256);
  LayerSpec spec;
  spec.index = 3;
  spec.outer.depth_mm = 15.0;
  spec.outer.alpha_rad.assign(64, 1.2);
  spec.outer_fraction = 1.0;
  spec.ring_fractions = {0.85, 0.7};
  const TipPath path = build_layer_path(frame, cone, outline, spec, true, LayerPathOptions{});
  ASSERT_GT(path.size(), 100u);
  double sharpest_cos = 1.0;
  for (size_t i = 1; i < path.size(); ++i) {
    ASSERT_GT((path[i].p - path[i - 1].p).norm(), 1e-9) << "point " << i << " repeated";
    if (i + 1 == path.size()) break;
    const Eigen::Vector3d in = (path[i].p - path[i - 1].p).normalized();
    const Eigen::Vector3d out = (path[i + 1].p - path[i].p).normalized();
    sharpest_cos = std::min(sharpest_cos, in.dot(out));
  }
  // No cusp. (The join from that loop to the next ring still turns 30 degrees at one point,
  // which the timing takes for a corner: docs/planner.md, "Known limits".)
  EXPECT_GT(sharpest_cos, 0.8);
}

}  // namespace
}  // namespace vitreo::planner
