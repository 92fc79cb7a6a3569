// The bound surface's distance never exceeds the true Euclidean distance to the continuous
// lower-bound surface (brute-force oracle), stays close to it, and its FCL hierarchy returns
// exactly the minimum over all leaves (brute force over the triangles; exhaustive over cells,
// ray hulls and wall).
#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/OBBRSS.h>
#include <fcl/narrowphase/distance.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/safety/bound_surface.hpp"

namespace vitreo::safety {
namespace {

constexpr double kGlobeRadiusMm = 10.74;
const double kSigmaK = sigma_multiplier(0.9999, BoundSide::kOneSided);

// A retina model of the sphere through the entry point (r = 2 R cos(angle to +z)) with smooth
// bumps, and covariance P = diag(d) + s s^T (positive semi-definite, varying and correlated).
RetinaModel make_model(double spacing_mm, double bump_mm, double sigma_lo, double sigma_hi,
                       uint32_t seed) {
  const SplineGrid grid = SplineGrid::covering(2, -1.35, 1.35, -1.35, 1.35,
                                               knot_spacing_rad(spacing_mm, kGlobeRadiusMm));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double bump_phase_a = 6.28 * unit(rng), bump_phase_b = 6.28 * unit(rng);
  Eigen::VectorXd points(grid.size());
  std::vector<double> diag(static_cast<size_t>(grid.size())),
      shared(static_cast<size_t>(grid.size()));
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const double phi = grid.phi_min_rad + (i - 0.5) * grid.spacing_phi_rad;
      const double psi = grid.psi_min_rad + (j - 0.5) * grid.spacing_psi_rad;
      const double r = 2.0 * kGlobeRadiusMm * direction(phi, psi).z();
      const double bump =
          bump_mm * std::sin(7.0 * phi + bump_phase_a) * std::cos(5.0 * psi + bump_phase_b);
      points[grid.index(i, j)] = std::max(r, 0.5) + bump;
      const double s =
          sigma_lo + (sigma_hi - sigma_lo) * 0.5 * (1.0 + std::sin(3.0 * phi + 2.0 * psi));
      shared[static_cast<size_t>(grid.index(i, j))] = s;
      diag[static_cast<size_t>(grid.index(i, j))] = std::pow(0.3 * s * unit(rng), 2);
    }
  }
  const CovarianceBand layout(grid);
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), 0.0);
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const int c = grid.index(i, j);
      for (int k = 0; k < layout.width(); ++k) {
        const auto [di, dj] = layout.offsets()[static_cast<size_t>(k)];
        const int i2 = i + di, j2 = j + dj;
        if (i2 >= grid.num_phi() || j2 < 0 || j2 >= grid.num_psi()) continue;
        const int c2 = grid.index(i2, j2);
        double p = shared[static_cast<size_t>(c)] * shared[static_cast<size_t>(c2)];
        if (c2 == c) p += diag[static_cast<size_t>(c)];
        band[static_cast<size_t>(c * layout.width() + k)] = p;
      }
    }
  }
  return RetinaModel(BsplineSurface(grid, points), std::move(band), 0.0);
}

Eigen::Vector3d surface_point(const RetinaModel& m, double phi, double psi) {
  return std::max(m.lower_bound(phi, psi, kSigmaK), 0.0) * direction(phi, psi);
}

// Brute force: a dense (phi, psi) grid over the whole domain, then a compass search from the
// best few samples down to 1e-9 rad. The result can only be >= the true minimum by the search
// tolerance, which is far below what the assertions resolve.
double oracle_distance(const RetinaModel& m, const Eigen::Vector3d& p) {
  const SplineGrid& g = m.grid();
  const double step = 0.01;
  std::vector<std::tuple<double, double, double>> best;
  for (double phi = g.phi_min_rad; phi <= g.phi_max_rad(); phi += step) {
    for (double psi = g.psi_min_rad; psi <= g.psi_max_rad(); psi += step) {
      best.emplace_back((surface_point(m, phi, psi) - p).norm(), phi, psi);
    }
  }
  std::partial_sort(best.begin(), best.begin() + 12, best.end());
  double result = std::get<0>(best.front());
  for (int k = 0; k < 12; ++k) {
    auto [d, phi, psi] = best[static_cast<size_t>(k)];
    for (double h = step; h > 1e-9; h *= 0.5) {
      bool improved = true;
      while (improved) {
        improved = false;
        const double dirs[4][2] = {{h, 0}, {-h, 0}, {0, h}, {0, -h}};
        for (const auto& dd : dirs) {
          const double a = std::clamp(phi + dd[0], g.phi_min_rad, g.phi_max_rad());
          const double b = std::clamp(psi + dd[1], g.psi_min_rad, g.psi_max_rad());
          const double v = (surface_point(m, a, b) - p).norm();
          if (v < d) {
            d = v;
            phi = a;
            psi = b;
            improved = true;
          }
        }
      }
    }
    result = std::min(result, d);
  }
  return result;
}

struct Pose {
  Eigen::Vector3d p;
  double axial_gap_mm;
};

// Random points on the safe side: a direction, then a depth a little short of the bound.
std::vector<Pose> random_poses(const RetinaModel& m, int count, double max_angle, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> angle(-max_angle, max_angle), gap(0.05, 2.5);
  std::vector<Pose> out;
  while (static_cast<int>(out.size()) < count) {
    const double phi = angle(rng), psi = angle(rng);
    const double r = m.lower_bound(phi, psi, kSigmaK);
    const double g = gap(rng);
    if (r - g < 3.5) continue;
    out.push_back({(r - g) * direction(phi, psi), g});
  }
  return out;
}

TEST(SafetyBoundSurface, NeverExceedsTheTrueDistanceOnRandomPoses) {
  const RetinaModel model = make_model(1.0, 0.3, 0.05, 1.2, 7);
  const BoundSurface dut(model, kSigmaK);
  double worst_gap = 0.0;
  int beyond = 0;
  for (const Pose& pose : random_poses(model, 60, 1.2, 11)) {
    const SurfaceDistance d = dut.distance(pose.p);
    const double truth = oracle_distance(model, pose.p);
    if (!d.safe_side) {  // within the envelope's gap of S: reported beyond it (conservative)
      ++beyond;
      EXPECT_LT(dut.sphere_clearance_mm(pose.p, 0.25), 0.0);
      EXPECT_LT(truth, 0.3) << pose.p.transpose();
      continue;
    }
    ASSERT_LE(d.distance_mm, truth + 1e-9) << "at " << pose.p.transpose();
    worst_gap = std::max(worst_gap, truth - d.distance_mm);
  }
  EXPECT_LT(beyond, 10);
  // Conservative, but not uselessly so: on this deliberately rough model (sigma from 0.05 to
  // 1.2 mm, with independent per-control-point variance that makes k sigma ripple by tenths of
  // a millimetre within a knot interval) the envelope and the chord bounds cost < 0.3 mm; on a
  // smooth sigma (the oblique test, a mapper prior) a few hundredths.
  EXPECT_LT(worst_gap, 0.3);
  std::vector<double> chords = dut.triangle_chord_errors();
  std::nth_element(chords.begin(), chords.begin() + chords.size() / 2, chords.end());
  EXPECT_LT(chords[chords.size() / 2], 0.04) << "median chord bound";
}

TEST(SafetyBoundSurface, ObliqueWallsNearTheEntryPoint) {
  // Far from the axis the sphere through the entry point meets the instrument's ray at a
  // grazing angle: the axial gap overstates the Euclidean clearance there.
  const RetinaModel model = make_model(1.0, 0.0, 0.02, 0.02, 3);
  const BoundSurface dut(model, kSigmaK);
  int oblique = 0, compared = 0;
  for (const Pose& pose : random_poses(model, 80, 1.3, 5)) {
    const DirectionDepth dd = to_direction_depth(pose.p);
    if (direction(dd.phi, dd.psi).z() > 0.5) continue;  // keep rays > 60 degrees off the axis
    ++oblique;
    const double truth = oracle_distance(model, pose.p);
    const SurfaceDistance d = dut.distance(pose.p);
    if (!d.safe_side) continue;  // conservative by construction
    ++compared;
    const double reported = d.distance_mm;
    EXPECT_LE(reported, truth + 1e-9) << pose.p.transpose();
    EXPECT_LT(truth, 0.9 * pose.axial_gap_mm) << "the wall should be oblique here";
    EXPECT_GT(reported, truth - 0.06);
  }
  EXPECT_GE(oblique, 10);
  EXPECT_GE(compared, 10);  // poses on the safe side, where the three comparisons ran
}

// Distance from p to triangle abc, computed independently of the code under test: the plane
// projection if it falls inside, else the nearest of the three edges.
double reference_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                   const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d n = (b - a).cross(c - a);
  auto segment = [&](const Eigen::Vector3d& x, const Eigen::Vector3d& y) {
    const double t = std::clamp((p - x).dot(y - x) / (y - x).squaredNorm(), 0.0, 1.0);
    return (p - (x + t * (y - x))).norm();
  };
  double best = std::min({segment(a, b), segment(b, c), segment(c, a)});
  if (n.squaredNorm() > 1e-30) {
    const Eigen::Vector3d q = p - n * (p - a).dot(n) / n.squaredNorm();
    const bool inside = (b - a).cross(q - a).dot(n) >= 0 && (c - b).cross(q - b).dot(n) >= 0 &&
                        (a - c).cross(q - c).dot(n) >= 0;
    if (inside) best = std::min(best, (p - q).norm());
  }
  return best;
}

TEST(SafetyBoundSurface, HierarchyEqualsBruteForceAndStockFcl) {
  // Small sigma keeps r_lb > 0 everywhere and no wall: no degenerate triangles for stock FCL.
  const RetinaModel model = make_model(2.0, 0.2, 0.02, 0.1, 21);
  BoundSurfaceOptions open;
  open.close_domain = false;
  const BoundSurface dut(model, kSigmaK, open);
  const auto& v = dut.vertices();
  const auto& t = dut.triangles();
  const auto& e = dut.triangle_chord_errors();
  // The same mesh as a stock FCL BVH: its distance ignores the chord bounds, so it brackets ours.
  auto mesh = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
  std::vector<fcl::Triangle> fcl_triangles;
  for (const auto& tri : t) fcl_triangles.emplace_back(tri[0], tri[1], tri[2]);
  mesh->beginModel();
  mesh->addSubModel(v, fcl_triangles);
  mesh->endModel();
  const double e_min = *std::min_element(e.begin(), e.end());
  const double e_max = *std::max_element(e.begin(), e.end());
  constexpr double kProbeRadius = 1e-6;
  fcl::Sphered probe(kProbeRadius);
  fcl::DistanceRequestd request;
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> coord(-12.0, 12.0), depth(0.0, 24.0), unit(0.0, 1.0);
  for (int k = 0; k < 40; ++k) {
    Eigen::Vector3d p(coord(rng), coord(rng), depth(rng));
    if (k % 2 == 1) {  // half of them within 1.5 mm of the mesh, where pruning is tight
      const Eigen::Vector3d& a =
          v[static_cast<size_t>(t[static_cast<size_t>(k * 97) % t.size()][0])];
      p = a * (1.0 - 1.5 * unit(rng) / std::max(a.norm(), 1.0));
    }
    double brute = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < t.size(); ++i) {
      brute = std::min(brute, reference_triangle_distance(p, v[static_cast<size_t>(t[i][0])],
                                                          v[static_cast<size_t>(t[i][1])],
                                                          v[static_cast<size_t>(t[i][2])]) -
                                  e[i]);
    }
    const double ours = dut.distance(p).distance_mm;
    EXPECT_NEAR(ours, std::max(brute, 0.0), 1e-9) << p.transpose();
    // A cap saturates the answer and changes nothing below it.
    const double cap = 0.5 * std::max(brute, 0.0) + 0.1;
    EXPECT_NEAR(dut.distance(p, cap).distance_mm, std::min(std::max(brute, 0.0), cap), 1e-9);
    fcl::Transform3d at = fcl::Transform3d::Identity();
    at.translation() = p;
    fcl::DistanceResultd result;
    fcl::distance(&probe, at, mesh.get(), fcl::Transform3d::Identity(), request, result);
    const double fcl_distance = result.min_distance + kProbeRadius;
    EXPECT_LE(ours, std::max(fcl_distance - e_min, 0.0) + 1e-6) << p.transpose();
    EXPECT_GE(ours, std::max(fcl_distance - e_max, 0.0) - 1e-6) << p.transpose();
  }
}

// Random points over the whole globe and close to the entry point, where ray hulls, clamped
// (zero-area) triangles and the wall meet.
std::vector<Eigen::Vector3d> probe_points(int count, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> coord(-12.0, 12.0), depth(0.0, 24.0), unit(0.0, 1.0);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < count; ++k) {
    Eigen::Vector3d p(coord(rng), coord(rng), depth(rng));
    if (k % 3 == 0) p *= 0.25 * unit(rng);  // within a few mm of the entry point
    out.push_back(p);
  }
  return out;
}

TEST(SafetyBoundSurface, HierarchyEqualsExhaustiveWithRayHullsAndWall) {
  // Large sigma: the bound reaches the entry point near the rim (ray hulls, vertices clamped to
  // the entry point, degenerate wall triangles).
  const RetinaModel model = make_model(1.0, 0.3, 0.05, 1.2, 7);
  const BoundSurface dut(model, kSigmaK);
  int clamped = 0;
  for (size_t i = 0; i + 1 < dut.vertices().size(); ++i) clamped += dut.vertices()[i].norm() == 0.0;
  ASSERT_GT(clamped, 10) << "the model should reach the entry point";
  for (const Eigen::Vector3d& p : probe_points(400, 9)) {
    EXPECT_EQ(dut.distance(p).distance_mm, dut.exhaustive_distance_mm(p)) << p.transpose();
  }
}

TEST(SafetyBoundSurface, ASurfaceBuiltAfterAnotherAnswersAsOneBuiltAlone) {
  // The earlier surface: a prior-like model (ray hulls at the rim) on the same grid, then one on
  // another grid, whose layout differs (its hierarchy is built afresh).
  const RetinaModel model = make_model(1.0, 0.3, 0.05, 0.4, 11);
  const BoundSurface alone(model, kSigmaK);
  const BoundSurface same_layout(make_model(1.0, 0.1, 0.05, 1.2, 3), kSigmaK);
  const BoundSurface other_layout(make_model(2.0, 0.1, 0.05, 0.2, 3), kSigmaK);
  for (const BoundSurface* earlier : {&same_layout, &other_layout}) {
    const BoundSurface after(model, kSigmaK, {}, earlier);
    ASSERT_EQ(after.vertices().size(), alone.vertices().size());
    for (const Eigen::Vector3d& p : probe_points(400, 12)) {
      EXPECT_EQ(after.distance(p).distance_mm, alone.distance(p).distance_mm) << p.transpose();
      EXPECT_EQ(after.distance(p, 0.8).distance_mm, alone.distance(p, 0.8).distance_mm);
    }
  }
}

TEST(SafetyBoundSurface, AnyNumberOfThreadsBuildsTheSameSurface) {
  // Ray hulls at the rim (numbered in cell order whatever the threads), with and without an
  // earlier surface's hierarchy; the threaded hierarchy still answers as the exhaustive search.
  const RetinaModel model = make_model(1.0, 0.3, 0.05, 1.2, 7);
  const BoundSurface earlier(make_model(1.0, 0.1, 0.05, 0.4, 3), kSigmaK);
  const BoundSurface one(model, kSigmaK);
  for (const BoundSurface* before : {static_cast<const BoundSurface*>(nullptr), &earlier}) {
    for (int threads : {2, 3}) {
      BoundSurfaceOptions options;
      options.threads = threads;
      const BoundSurface dut(model, kSigmaK, options, before);
      ASSERT_EQ(dut.vertices().size(), one.vertices().size());
      for (size_t i = 0; i < one.vertices().size(); ++i)
        ASSERT_EQ(dut.vertices()[i], one.vertices()[i]) << "vertex " << i;
      ASSERT_EQ(dut.triangles(), one.triangles());
      ASSERT_EQ(dut.triangle_chord_errors(), one.triangle_chord_errors());
      EXPECT_EQ(dut.max_chord_error_mm(), one.max_chord_error_mm());
      for (const Eigen::Vector3d& p : probe_points(400, 13)) {
        EXPECT_EQ(dut.distance(p).distance_mm, one.distance(p).distance_mm) << p.transpose();
        EXPECT_EQ(dut.distance(p).distance_mm, dut.exhaustive_distance_mm(p)) << p.transpose();
        EXPECT_EQ(dut.distance(p, 0.8).distance_mm, one.distance(p, 0.8).distance_mm);
      }
    }
  }
}

TEST(SafetyBoundSurface, SideOfTheSurface) {
  const RetinaModel model = make_model(1.0, 0.0, 0.05, 0.05, 1);
  const BoundSurface dut(model, kSigmaK);
  const double r = dut.bound_radius_mm(0.1, -0.2);
  EXPECT_NEAR(r, model.lower_bound(0.1, -0.2, kSigmaK), 1e-12);
  EXPECT_TRUE(dut.distance((r - 1.0) * direction(0.1, -0.2)).safe_side);
  EXPECT_FALSE(dut.distance((r + 0.2) * direction(0.1, -0.2)).safe_side);
  EXPECT_LT(dut.sphere_clearance_mm((r + 0.2) * direction(0.1, -0.2), 0.25), -0.25);
  // Just short of the surface, the clearance is at most the axial gap minus the radius.
  const double c = dut.sphere_clearance_mm((r - 1.0) * direction(0.1, -0.2), 0.25);
  EXPECT_LE(c, 0.75 + 1e-9);
  EXPECT_GT(c, 0.6);
}

TEST(SafetyBoundSurface, RejectsBadOptions) {
  const RetinaModel model = make_model(2.0, 0.0, 0.05, 0.05, 1);
  BoundSurfaceOptions options;
  options.subdivision = 0;
  EXPECT_THROW(BoundSurface(model, kSigmaK, options), std::invalid_argument);
  options.subdivision = 2;
  options.threads = 0;
  EXPECT_THROW(BoundSurface(model, kSigmaK, options), std::invalid_argument);
  EXPECT_THROW(BoundSurface(model, -1.0), std::invalid_argument);
}

}  // namespace
}  // namespace vitreo::safety
