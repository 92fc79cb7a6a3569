// Swept coverage against oracles: the exact distance from every voxel centre to the path, and a
// dense sampling of the path, on a straight and a circular move at the procedure's speed and ten
// times it (one 50 um step per tick).
#include <gtest/gtest.h>

#include "vitreo/core/system_config.hpp"
#include "vitreo/robot_sim/coverage_grid.hpp"

namespace vitreo::robot_sim {
namespace {

struct Fixture {
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  EyeModel eye = EyeModel::load(std::string(VITREO_SOURCE_DIR) + "/config/eyes/emmetropic.yaml");
  WorkingVolume volume{eye, config.procedure};
};

double segment_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                        const Eigen::Vector3d& b) {
  const Eigen::Vector3d d = b - a;
  const double t = std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0);
  return (p - a - t * d).norm();
}

/// Checks every voxel near the path: marked only if within r of the path (never more than was
/// swept), and marked whenever within r - tolerance (no gaps).
void check_against_exact(const CoverageGrid& grid,
                         const std::function<double(const Eigen::Vector3d&)>& distance,
                         const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double r,
                         double tolerance) {
  int marked = 0, interior = 0;
  const double v = grid.voxel_mm();
  for (int i = 0; i < grid.dims()[0]; ++i) {
    for (int j = 0; j < grid.dims()[1]; ++j) {
      for (int k = 0; k < grid.dims()[2]; ++k) {
        const Eigen::Vector3d c = grid.voxel_centre(i, j, k);
        if ((c.array() < lo.array() - r - v).any() || (c.array() > hi.array() + r + v).any())
          continue;
        const double d = distance(c);
        const bool cleared = grid.cleared(i, j, k);
        marked += cleared;
        if (cleared) {
          EXPECT_LE(d, r + 1e-9) << "over-counted voxel " << i << " " << j << " " << k;
        }
        if (d <= r - tolerance) {
          EXPECT_TRUE(cleared) << "gap at voxel " << i << " " << j << " " << k << ", " << d
                               << " mm from the path";
          ++interior;
        }
      }
    }
  }
  EXPECT_GT(interior, 100);
  EXPECT_GT(marked, interior);
}

/// Voxels whose centres lie within r of a dense sampling of the path (every 1 um): each sample
/// marks the voxels of its own ball.
std::vector<char> dense_oracle(const CoverageGrid& grid, const std::vector<Eigen::Vector3d>& path,
                               double r) {
  std::vector<char> hit(static_cast<size_t>(grid.dims()[0]) * grid.dims()[1] * grid.dims()[2], 0);
  const double v = grid.voxel_mm();
  const Eigen::Vector3d origin = grid.voxel_centre(0, 0, 0);
  int count = 0;
  auto visit = [&](const Eigen::Vector3d& p) {
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::max(0, static_cast<int>(std::ceil((p[a] - r - origin[a]) / v)));
      hi[a] =
          std::min(grid.dims()[a] - 1, static_cast<int>(std::floor((p[a] + r - origin[a]) / v)));
    }
    for (int i = lo[0]; i <= hi[0]; ++i) {
      for (int j = lo[1]; j <= hi[1]; ++j) {
        for (int k = lo[2]; k <= hi[2]; ++k) {
          const size_t index = (static_cast<size_t>(i) * grid.dims()[1] + j) * grid.dims()[2] + k;
          if (hit[index] || (grid.voxel_centre(i, j, k) - p).squaredNorm() > r * r) continue;
          hit[index] = 1;
          ++count;
        }
      }
    }
  };
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    const int n = std::max(1, static_cast<int>(std::ceil((path[i + 1] - path[i]).norm() / 1e-3)));
    for (int s = 0; s < n; ++s)
      visit(path[i] + (path[i + 1] - path[i]) * (static_cast<double>(s) / n));
  }
  visit(path.back());
  EXPECT_GT(count, 1000);
  return hit;
}

/// Every voxel on which the grid and the dense oracle disagree lies within `band` of the
/// sweep's boundary (its exact distance from the path is r to within band).
void expect_agreement(const CoverageGrid& grid, const std::vector<char>& oracle,
                      const std::function<double(const Eigen::Vector3d&)>& distance, double r,
                      double band) {
  int disagree = 0;
  for (int i = 0; i < grid.dims()[0]; ++i) {
    for (int j = 0; j < grid.dims()[1]; ++j) {
      for (int k = 0; k < grid.dims()[2]; ++k) {
        const size_t index = (static_cast<size_t>(i) * grid.dims()[1] + j) * grid.dims()[2] + k;
        if (grid.cleared(i, j, k) == (oracle[index] != 0)) continue;
        ++disagree;
        EXPECT_NEAR(distance(grid.voxel_centre(i, j, k)), r, band) << i << " " << j << " " << k;
      }
    }
  }
  ::testing::Test::RecordProperty("disagreements", disagree);
}

TEST(CoverageGrid, StraightMoveMatchesTheOracles) {
  Fixture f;
  const double r = f.config.procedure.cleaning_radius_mm;
  for (double step_mm : {0.005, 0.05}) {
    CoverageGrid grid(f.eye, f.volume, 0.2, r);
    const Eigen::Vector3d a(-2.0, 1.0, -3.0), b(2.5, -1.0, -1.5);
    std::vector<Eigen::Vector3d> path;
    const int n = static_cast<int>((b - a).norm() / step_mm);
    for (int i = 0; i <= n; ++i) path.push_back(a + (b - a) * (static_cast<double>(i) / n));
    for (const Eigen::Vector3d& p : path) grid.move_to(p);
    grid.flush();
    const Eigen::Vector3d lo = a.cwiseMin(b), hi = a.cwiseMax(b);
    auto to_path = [&](const Eigen::Vector3d& c) { return segment_distance(c, a, b); };
    check_against_exact(grid, to_path, lo, hi, r, 2e-5);
    // The dense oracle differs only on voxels at the sweep's boundary (ties and rounding).
    expect_agreement(grid, dense_oracle(grid, path, r), to_path, r, 2e-5);
  }
}

TEST(CoverageGrid, CircularMoveHasNoGapsAtSpeed) {
  Fixture f;
  const double r = f.config.procedure.cleaning_radius_mm;
  const Eigen::Vector3d centre(0.5, -0.5, -2.0);
  const double radius = 4.0;
  const Eigen::Vector3d e1 = Eigen::Vector3d(1, 1, 0).normalized(),
                        e2 = Eigen::Vector3d(0, 0.3, 1).normalized().cross(e1).normalized();
  for (double step_mm : {0.005, 0.05}) {
    CoverageGrid grid(f.eye, f.volume, 0.2, r);
    std::vector<Eigen::Vector3d> path;
    const int n = static_cast<int>(2.0 * M_PI * radius / step_mm);
    for (int i = 0; i <= n; ++i) {
      const double a = 2.0 * M_PI * i / n;
      path.push_back(centre + radius * (std::cos(a) * e1 + std::sin(a) * e2));
    }
    for (const Eigen::Vector3d& p : path) grid.move_to(p);
    grid.flush();
    const Eigen::Vector3d normal = e1.cross(e2);
    auto to_circle = [&](const Eigen::Vector3d& c) {
      const Eigen::Vector3d d = c - centre;
      const double h = d.dot(normal);
      const double in_plane = (d - h * normal).norm();
      return std::hypot(in_plane - radius, h);
    };
    // The path is the polygon through the samples, within (step^2 / 8 R) of the circle. The sweep
    // follows each run's chord (at most 0.1 mm + a step long) with its radius reduced by the run's
    // deviation from the chord: it may miss voxels up to twice that deviation inside the boundary.
    const double sagitta = step_mm * step_mm / (8.0 * radius);
    const double chord = 0.1 + step_mm;
    const double tolerance = 2.0 * chord * chord / (8.0 * radius) + 2.0 * sagitta + 1e-5;
    const Eigen::Vector3d span = Eigen::Vector3d::Constant(radius);
    // Over-count check against the circle allows for the polygon lying inside it by the sagitta.
    int marked = 0, interior = 0;
    for (int i = 0; i < grid.dims()[0]; ++i) {
      for (int j = 0; j < grid.dims()[1]; ++j) {
        for (int k = 0; k < grid.dims()[2]; ++k) {
          const Eigen::Vector3d c = grid.voxel_centre(i, j, k);
          if (((c - centre).cwiseAbs().array() > span.array() + r + 0.4).any()) continue;
          const double d = to_circle(c);
          const bool cleared = grid.cleared(i, j, k);
          marked += cleared;
          if (cleared) {
            EXPECT_LE(d, r + sagitta + 1e-9);
          }
          if (d <= r - tolerance) {
            EXPECT_TRUE(cleared) << "gap " << d << " mm from the path at step " << step_mm;
            ++interior;
          }
        }
      }
    }
    EXPECT_GT(interior, 1000);  // voxels the no-gap check ran on
    EXPECT_GT(marked, interior);
    expect_agreement(grid, dense_oracle(grid, path, r), to_circle, r, tolerance);
  }
}

TEST(CoverageGrid, FractionCountsOnlyTheWorkingVolume) {
  Fixture f;
  CoverageGrid grid(f.eye, f.volume, 0.2, 1.0);
  ASSERT_GT(grid.working_voxels(), 100000);
  // Sweep right across the eye, through the working volume and out beyond the retina.
  grid.sweep(Eigen::Vector3d(-14, 0, -2), Eigen::Vector3d(14, 0, -2), 1.0);
  int64_t working_cleared = 0, cleared = 0;
  for (int i = 0; i < grid.dims()[0]; ++i) {
    for (int j = 0; j < grid.dims()[1]; ++j) {
      for (int k = 0; k < grid.dims()[2]; ++k) {
        cleared += grid.cleared(i, j, k);
        working_cleared += grid.cleared(i, j, k) && grid.working(i, j, k);
      }
    }
  }
  EXPECT_EQ(grid.cleared_voxels(), working_cleared);
  EXPECT_GT(cleared, working_cleared);  // some swept voxels lie outside the working volume
  EXPECT_NEAR(grid.cleared_fraction(), static_cast<double>(working_cleared) / grid.working_voxels(),
              1e-15);
  // Sweeping again adds nothing.
  grid.sweep(Eigen::Vector3d(-14, 0, -2), Eigen::Vector3d(14, 0, -2), 1.0);
  EXPECT_EQ(grid.cleared_voxels(), working_cleared);
}

}  // namespace
}  // namespace vitreo::robot_sim
