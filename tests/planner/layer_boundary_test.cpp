#include "vitreo/planner/layer_boundary.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "planner_test_support.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/planner/layer_path.hpp"

namespace vitreo::planner {
namespace {

using testing::AnalyticEye;
using testing::fitted_model;

constexpr double kK = 3.719;
constexpr double kMargin = 0.75;

const RobotModel& robot() {
  static const RobotModel model = RobotModel::load(VITREO_SOURCE_DIR "/config/robot.urdf");
  return model;
}

// The analytic eye's exact fit and its safe surface, built once: most tests here use them.
const SafeSurface& analytic_surface() {
  static const RetinaModel model = fitted_model(AnalyticEye{}, 0.0);
  static const SafeSurface surface(model, kK, kMargin);
  return surface;
}

PolarFrame default_frame() {
  return PolarFrame::about(Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(5.78, 0.0, 5.84));
}

// Oracle clearance: distance to S by dense sampling of a window of the surface around the
// point's direction (+-0.35 rad every 0.0125 rad, then shrinking windows around the best
// sample), signed by the side, minus the margin.
double oracle_clearance(const SafeSurface& s, const Eigen::Vector3d& p) {
  const SplineGrid& g = s.grid();
  const DirectionDepth dd = to_direction_depth(p);
  auto dist = [&](double phi, double psi) {
    phi = std::clamp(phi, g.phi_min_rad, g.phi_max_rad());
    psi = std::clamp(psi, g.psi_min_rad, g.psi_max_rad());
    return (s.bound_radius_mm(phi, psi) * direction(phi, psi) - p).norm();
  };
  double best = 1e9, bp = dd.phi, bs = dd.psi;
  for (int i = -28; i <= 28; ++i) {
    for (int j = -28; j <= 28; ++j) {
      const double d = dist(dd.phi + 0.0125 * i, dd.psi + 0.0125 * j);
      if (d < best) {
        best = d;
        bp = dd.phi + 0.0125 * i;
        bs = dd.psi + 0.0125 * j;
      }
    }
  }
  double half = 0.025;
  for (int level = 0; level < 14; ++level) {
    const double cp = bp, cs = bs;
    for (int i = -8; i <= 8; ++i) {
      for (int j = -8; j <= 8; ++j) {
        const double d = dist(cp + half * i / 8, cs + half * j / 8);
        if (d < best) {
          best = d;
          bp = cp + half * i / 8;
          bs = cs + half * j / 8;
        }
      }
    }
    half *= 0.35;
  }
  return (s.inside(p) ? best : -best) - kMargin;
}

// Root of the oracle clearance along the ray by bisection.
double oracle_root(const SafeSurface& s, const PolarFrame& f, double depth, double theta, double lo,
                   double hi) {
  for (int i = 0; i < 36; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (oracle_clearance(s, depth * f.direction(mid, theta)) >= 0.0)
      lo = mid;
    else
      hi = mid;
  }
  return 0.5 * (lo + hi);
}

// A covariance that varies over the domain, so that the bound is bumpy.
RetinaModel bumpy_model() {
  AnalyticEye eye;
  RetinaModel base = fitted_model(eye, 0.0);
  const SplineGrid& g = base.grid();
  const CovarianceBand layout(g);
  std::vector<double> band(static_cast<size_t>(g.size() * layout.width()), 0.0);
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      band[static_cast<size_t>(g.index(i, j) * layout.width())] =
          0.01 + 0.008 * std::sin(0.3 * i) * std::cos(0.25 * j);
    }
  }
  return RetinaModel(base.surface(), band, 1e-6);
}

TEST(LayerBoundary, OuterLineMatchesTheSphere) {
  const SafeSurface& surface = analytic_surface();
  const BoundaryFinder dut(surface, robot(), default_frame(), BoundaryOptions{});
  const double r = AnalyticEye{}.semi_axes.x();
  for (double depth : {8.0, 12.0, 17.0}) {
    const LayerBoundary layer = dut.layer(depth, 24);
    ASSERT_TRUE(layer.centre_feasible);
    EXPECT_EQ(layer.components, 1);
    ASSERT_EQ(layer.outer_alpha.size(), 24u);  // one root per heading
    // Shell |p| = z meets the sphere of radius R - m about c where
    // cos(alpha) = (z^2 + 2 R m - m^2) / (2 z R).
    const double alpha =
        std::acos((depth * depth + 2 * r * kMargin - kMargin * kMargin) / (2 * depth * r));
    for (double a : layer.outer_alpha) EXPECT_NEAR(a * depth, alpha * depth, 3e-3) << depth;
  }
}

TEST(FeasibilityChain, DecidesAsTheQueryOfEveryPointDoes) {
  // Chains of nearby points (steps of 0.005-0.2 mm, as along arcs and sampled segments) that
  // wander across the wall and the joint limits, tested against thresholds about F's values.
  const SafeSurface& surface = analytic_surface();
  BoundaryOptions options;
  options.slack_mm = 0.1;
  const BoundaryFinder finder(surface, robot(), default_frame(), options);
  std::mt19937 rng(7);  // test data only
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  int tests = 0, near_threshold = 0, mismatches = 0;
  for (int chain_index = 0; chain_index < 200; ++chain_index) {
    FeasibilityChain chain(finder);
    const double threshold = 0.05 * unit(rng);
    // Starts near the outer line of a random layer and heading.
    const double depth = 6.0 + 8.0 * (0.5 + 0.5 * unit(rng));
    const double theta = M_PI * unit(rng);
    const LayerBoundary layer = finder.layer(depth, 8);
    const double alpha0 =
        layer.outer_alpha.empty() || layer.outer_alpha[0] < 0.0 ? 0.6 : layer.outer_alpha[0];
    Eigen::Vector3d x = depth * finder.frame().direction(alpha0, theta);
    const double step = chain_index % 2 == 0 ? 0.005 : 0.2;
    for (int k = 0; k < 60; ++k) {
      x += step * Eigen::Vector3d(unit(rng), unit(rng), unit(rng)).normalized();
      const double f = finder.feasibility_mm(x);
      ++tests;
      if (std::abs(f - threshold) < 0.02) ++near_threshold;
      if (chain.at_least(x, threshold) != (f >= threshold)) ++mismatches;
    }
  }
  EXPECT_EQ(mismatches, 0) << "of " << tests;
  EXPECT_GT(near_threshold, 500);  // the premise: many points decided close to the threshold
}

TEST(LayerBoundary, RootsMatchDenseSamplingWithinOneMicron) {
  const RetinaModel model = bumpy_model();
  const SafeSurface surface(model, kK, kMargin);
  const PolarFrame frame = default_frame();
  const BoundaryFinder dut(surface, robot(), frame, BoundaryOptions{});
  int checked = 0;
  for (double depth : {6.0, 11.0, 18.0}) {
    for (int j = 0; j < 6; ++j) {
      const double theta = 2 * M_PI * (j + 0.37) / 6;
      const Intervals iv = dut.scan_ray(depth, theta);
      ASSERT_FALSE(iv.empty());
      ASSERT_EQ(iv[0].first, 0.0);
      const double root = iv[0].second;
      const double oracle = oracle_root(surface, frame, depth, theta, root - 0.003, root + 0.003);
      EXPECT_LE(std::abs(root - oracle) * depth, 1e-3 * 1.0)  // 1 um = 1e-3 mm
          << "depth " << depth << " theta " << theta;
      // The returned root is itself feasible.
      EXPECT_GE(dut.feasibility_at(depth, root, theta), -1e-12);
      ++checked;
    }
  }
  EXPECT_EQ(checked, 18);
}

TEST(LayerBoundary, TrackingANewModelFindsTheSameRoots) {
  AnalyticEye eye;
  const RetinaModel before = fitted_model(eye, 0.02);
  const RetinaModel after = fitted_model(eye, 0.01);  // tighter bound: the line moves out
  const SafeSurface s0(before, kK, kMargin), s1(after, kK, kMargin);
  const BoundaryFinder f0(s0, robot(), default_frame(), BoundaryOptions{});
  const BoundaryFinder f1(s1, robot(), default_frame(), BoundaryOptions{});
  const LayerBoundary old_layer = f0.layer(12.0, 48);
  const LayerBoundary tracked = f1.layer(12.0, 48, &old_layer);
  const LayerBoundary scanned = f1.layer(12.0, 48);
  for (size_t j = 0; j < 48; ++j) {
    EXPECT_GT(tracked.outer_alpha[j], old_layer.outer_alpha[j]);
    // Both are the feasible end of a bracket of root_tolerance_mm about the same root.
    EXPECT_NEAR(tracked.outer_alpha[j] * 12.0, scanned.outer_alpha[j] * 12.0,
                BoundaryOptions{}.root_tolerance_mm);
  }
}

TEST(LayerBoundary, ASecondCheckPullsTheLineInUntilItHolds) {
  // The second check is a surface 0.2 mm further in (as the safety mesh is where sigma changes
  // fast): every outer end keeps it, lies within 1 um inside where it starts to hold, and is
  // found in a few checks (each a distance query on the safety mesh in the node).
  const SafeSurface& surface = analytic_surface();
  const SafeSurface stricter = surface.with_margin(kMargin + 0.2);
  BoundaryOptions with_check;
  long checks = 0;
  with_check.verify = [&](const Eigen::Vector3d& p) {
    ++checks;
    return stricter.clearance_mm(p);
  };
  const BoundaryFinder plain(surface, robot(), default_frame(), BoundaryOptions{});
  const BoundaryFinder checked(surface, robot(), default_frame(), with_check);
  const BoundaryFinder oracle(stricter, robot(), default_frame(), BoundaryOptions{});
  for (double depth : {8.0, 12.0, 17.0}) {
    const LayerBoundary free = plain.layer(depth, 24);
    const LayerBoundary layer = checked.layer(depth, 24);
    const LayerBoundary truth = oracle.layer(depth, 24);
    ASSERT_TRUE(layer.centre_feasible);
    for (size_t j = 0; j < layer.outer_alpha.size(); ++j) {
      const double theta = layer.headings[j];
      EXPECT_GE(
          stricter.clearance_mm(depth * default_frame().direction(layer.outer_alpha[j], theta)),
          0.0);
      EXPECT_LT(layer.outer_alpha[j], free.outer_alpha[j] - 0.1 / depth);
      // Never beyond where the check starts to hold (the oracle's own root, to its tolerance).
      EXPECT_LE(layer.outer_alpha[j],
                truth.outer_alpha[j] + BoundaryOptions{}.root_tolerance_mm / depth);
      // Within the pull's tolerance (1 um) of where the check starts to hold.
      EXPECT_GT(layer.outer_alpha[j] * depth, truth.outer_alpha[j] * depth - 0.0011) << depth;
    }
  }
  // Each of the 72 ends takes the check at its own root, a step or two in, and about two
  // probes about the secant's root: 384 checks (bisecting the last step took 864).
  EXPECT_LE(checks, 6 * 3 * 24);
}

TEST(LayerBoundary, ARayLeavesTheJointBoxWhereDenseSamplingSaysItDoes) {
  // The scan's limit (closed form) against the first sample of the ray, 1e-4 rad apart,
  // whose (phi, psi) leaves the box shrunk by the joint margin, refined by bisection.
  const SafeSurface& surface = analytic_surface();
  BoundaryOptions options;
  options.joint_margin_rad = 0.05;
  const double m = options.joint_margin_rad;
  const JointLimits phi = robot().limits(kPhi), psi = robot().limits(kPsi);
  auto inside = [&](const Eigen::Vector3d& d) {
    const double a = std::asin(d.x()), b = std::atan2(d.y(), d.z());
    return a >= phi.lower + m && a <= phi.upper - m && b >= psi.lower + m && b <= psi.upper - m;
  };
  int rays = 0;
  for (const Eigen::Vector3d& centre :
       {Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0.3, -0.2, 1), Eigen::Vector3d(-0.4, 0.5, 1)}) {
    const PolarFrame frame = PolarFrame::about(centre, Eigen::Vector3d(5.78, 0.0, 5.84));
    const BoundaryFinder finder(surface, robot(), frame, options);
    for (int j = 0; j < 64; ++j) {
      const double theta = 2.0 * M_PI * j / 64;
      double lo = 0.0, hi = M_PI;
      for (double alpha = 0.0; alpha <= M_PI; alpha += 1e-4) {
        if (!inside(frame.direction(alpha, theta))) {
          hi = alpha;
          break;
        }
        lo = alpha;
      }
      for (int k = 0; k < 40; ++k) {
        const double mid = 0.5 * (lo + hi);
        (inside(frame.direction(mid, theta)) ? lo : hi) = mid;
      }
      EXPECT_NEAR(finder.scan_limit(theta), lo, 1e-9) << j;
      ++rays;
    }
  }
  EXPECT_EQ(rays, 3 * 64);
}

TEST(LayerBoundary, TheModelBeforePredictsEachPull) {
  // On the next model each end's pull starts from where the check crossed zero on the one
  // before: two checks where the check has not moved, and where it has (4 um either way), ends
  // as exact as those pulled from the spline's root.
  const SafeSurface& surface = analytic_surface();
  const SafeSurface* stricter = nullptr;
  BoundaryOptions with_check;
  long checks = 0;
  with_check.verify = [&](const Eigen::Vector3d& p) {
    ++checks;
    return stricter->clearance_mm(p);
  };
  const BoundaryFinder checked(surface, robot(), default_frame(), with_check);
  const SafeSurface before = surface.with_margin(kMargin + 0.2);
  for (double depth : {8.0, 12.0, 17.0}) {
    stricter = &before;
    const LayerBoundary first = checked.layer(depth, 24);
    ASSERT_TRUE(first.centre_feasible);
    checks = 0;
    const LayerBoundary same = checked.layer(depth, 24, &first);
    EXPECT_EQ(checks, 2 * 24) << depth;
    for (size_t j = 0; j < same.outer_alpha.size(); ++j) {
      EXPECT_NEAR(same.outer_alpha[j] * depth, first.outer_alpha[j] * depth, 0.001) << depth;
    }
    for (double moved_mm : {0.004, -0.004}) {
      const SafeSurface now = surface.with_margin(kMargin + 0.2 + moved_mm);
      const BoundaryFinder oracle(now, robot(), default_frame(), BoundaryOptions{});
      const LayerBoundary truth = oracle.layer(depth, 24);
      stricter = &now;
      checks = 0;
      const LayerBoundary next = checked.layer(depth, 24, &first);
      // No more than from the spline's root (384 checks for 72 ends, above): five or six.
      EXPECT_LE(checks, 6 * 24) << depth << " " << moved_mm;
      for (size_t j = 0; j < next.outer_alpha.size(); ++j) {
        const Eigen::Vector3d end =
            depth * default_frame().direction(next.outer_alpha[j], next.headings[j]);
        EXPECT_GE(now.clearance_mm(end), 0.0);
        EXPECT_LE(next.outer_alpha[j],
                  truth.outer_alpha[j] + BoundaryOptions{}.root_tolerance_mm / depth);
        EXPECT_GT(next.outer_alpha[j] * depth, truth.outer_alpha[j] * depth - 0.0011)
            << depth << " " << moved_mm;
      }
    }
  }
}

TEST(LayerBoundary, BeyondTheBoundAScanStepIsSafeWithoutASearch) {
  // Along rays that cross the wall of the bumpy model: inside S the scan's value is F itself;
  // beyond S it is -(margin + slack), no less than F, and F stays negative (dense samples)
  // over the whole step it allows.
  const RetinaModel model = bumpy_model();
  const SafeSurface surface(model, kK, kMargin);
  BoundaryOptions options;
  options.slack_mm = 0.05;
  const BoundaryFinder dut(surface, robot(), default_frame(), options);
  const double beyond_mm = -(kMargin + options.slack_mm);
  int inside = 0, skipped = 0;
  for (double depth : {7.0, 12.0, 17.0}) {
    for (int j = 0; j < 5; ++j) {
      const double theta = 2 * M_PI * (j + 0.21) / 5;
      const double limit = dut.scan_limit(theta);
      for (double alpha = 0.0; alpha < limit; alpha += 0.04) {
        const Eigen::Vector3d p = depth * dut.frame().direction(alpha, theta);
        const double f = dut.feasibility_mm(p);
        const double scan = dut.feasibility_or_beyond_mm(p, nullptr);
        if (surface.inside(p)) {
          EXPECT_EQ(scan, f) << "depth " << depth << " alpha " << alpha;
          ++inside;
          continue;
        }
        // F itself beyond the joint limits (no surface query there either).
        EXPECT_TRUE(scan == beyond_mm || scan == f) << "depth " << depth << " alpha " << alpha;
        EXPECT_GE(scan, f);
        if (scan == beyond_mm) ++skipped;
        const double step = -scan / depth;
        for (int k = 1; k <= 20 && alpha + step * k / 20 < limit; ++k) {
          EXPECT_LT(dut.feasibility_at(depth, alpha + step * k / 20, theta), 0.0)
              << "depth " << depth << " alpha " << alpha << " k " << k;
        }
      }
    }
  }
  EXPECT_GT(inside, 50);
  EXPECT_GT(skipped, 50);
}

// A groove along phi = 0 pulls the back of the eye in by 3 mm: deep layers split in two
// halves, and neither contains the centre direction. sigma_mm: on every control point alone.
RetinaModel groove_model(double sigma_mm) {
  AnalyticEye eye;
  const SplineGrid grid = testing::default_grid();
  Eigen::VectorXd points = testing::fit_control_points(grid, [&](double phi, double psi) {
    return eye.r(phi, psi) - 3.0 * std::exp(-phi * phi / (2 * 0.08 * 0.08));
  });
  const CovarianceBand layout(grid);
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), 0.0);
  for (int i = 0; i < grid.size(); ++i)
    band[static_cast<size_t>(i * layout.width())] = sigma_mm * sigma_mm;
  return RetinaModel(BsplineSurface(grid, points), band, 0.0);
}

TEST(LayerBoundary, FindsSeveralComponents) {
  const RetinaModel model = groove_model(0.0);
  const SafeSurface surface(model, kK, kMargin);
  const PolarFrame frame = default_frame();
  const BoundaryFinder dut(surface, robot(), frame, BoundaryOptions{});
  const LayerBoundary layer = dut.layer(19.0, 64);
  EXPECT_FALSE(layer.centre_feasible);
  ASSERT_EQ(layer.components, 2);
  for (const BoundaryLine& line : layer.lines) {
    EXPECT_FALSE(line.contains_centre);
    EXPECT_GT(line.points.size(), 20u);
    // Every boundary point is on the safe surface, and the two halves are on either side.
    const double side = line.points.front().x();
    for (const Eigen::Vector3d& p : line.points) {
      EXPECT_NEAR(surface.clearance_mm(p), 0.0, BoundaryOptions{}.root_tolerance_mm);
      EXPECT_GT(p.x() * side, 0.0);
    }
  }
  // An easy layer of the same model is still one component around the centre.
  EXPECT_EQ(dut.layer(8.0, 32).components, 1);
}

TEST(LayerBoundary, AScanFindsEverySignChangeThatDenseSamplingFinds) {
  // The scan's steps (sphere tracing, and the cheap ones beyond S) must not step over a
  // crossing: every sign change of F between 1500 samples along a ray is an end of the scan's
  // intervals, and every end lies at one.
  const RetinaModel groove = groove_model(0.0);
  const RetinaModel bumpy = bumpy_model();
  int ends = 0, several = 0;
  for (const RetinaModel* model : {&groove, &bumpy}) {
    const SafeSurface surface(*model, kK, kMargin);
    BoundaryOptions options;
    options.slack_mm = 0.05;
    const BoundaryFinder dut(surface, robot(), default_frame(), options);
    for (double depth : {9.0, 15.0, 19.0}) {
      for (int j = 0; j < 4; ++j) {
        const double theta = 2 * M_PI * (j + 0.4) / 4;
        const double limit = dut.scan_limit(theta);
        const Intervals scan = dut.scan_ray(depth, theta);
        std::vector<double> scan_ends;
        for (const auto& [a, b] : scan) {
          if (a > 0.0) scan_ends.push_back(a);
          if (b < limit) scan_ends.push_back(b);
        }
        constexpr int kSamples = 1500;
        const double step = limit / kSamples;
        std::vector<double> crossings;  // the middle of each gap where F changes sign
        bool in = dut.feasibility_at(depth, 0.0, theta) >= 0.0;
        for (int k = 1; k <= kSamples; ++k) {
          const bool in_k = dut.feasibility_at(depth, std::min(k * step, limit), theta) >= 0.0;
          if (in_k != in) crossings.push_back((k - 0.5) * step);
          in = in_k;
        }
        ASSERT_EQ(scan_ends.size(), crossings.size()) << "depth " << depth << " theta " << theta;
        for (size_t i = 0; i < crossings.size(); ++i) {
          EXPECT_NEAR(scan_ends[i], crossings[i], 0.5 * step + 1e-9)
              << "depth " << depth << " theta " << theta;
        }
        ends += static_cast<int>(scan_ends.size());
        if (scan_ends.size() >= 2) ++several;
      }
    }
  }
  // The premise: rays that cross the wall, some of them more than once.
  EXPECT_GE(ends, 24);
  EXPECT_GE(several, 2);
}

TEST(LayerBoundary, TrackingALayerWithoutItsCentreFindsEveryEndOfEveryInterval) {
  // The groove layer (two components, centre infeasible) on a model whose bound tightens: the
  // inner and outer ends of every interval, tracked from the old layer, equal a fresh scan's.
  const RetinaModel before = groove_model(0.06), after = groove_model(0.03);
  const SafeSurface s0(before, kK, kMargin), s1(after, kK, kMargin);
  const BoundaryFinder f0(s0, robot(), default_frame(), BoundaryOptions{});
  const BoundaryFinder f1(s1, robot(), default_frame(), BoundaryOptions{});
  const LayerBoundary old_layer = f0.layer(19.0, 64);
  ASSERT_FALSE(old_layer.centre_feasible);
  const LayerBoundary tracked = f1.layer(19.0, 64, &old_layer);
  const LayerBoundary scanned = f1.layer(19.0, 64);
  EXPECT_EQ(tracked.components, scanned.components);
  int ends = 0;
  for (size_t j = 0; j < 64; ++j) {
    ASSERT_EQ(tracked.intervals[j].size(), scanned.intervals[j].size()) << j;
    for (size_t a = 0; a < tracked.intervals[j].size(); ++a) {
      // Both are the feasible end of a bracket of root_tolerance_mm about the same root.
      EXPECT_NEAR(tracked.intervals[j][a].first * 19.0, scanned.intervals[j][a].first * 19.0,
                  BoundaryOptions{}.root_tolerance_mm);
      EXPECT_NEAR(tracked.intervals[j][a].second * 19.0, scanned.intervals[j][a].second * 19.0,
                  BoundaryOptions{}.root_tolerance_mm);
      ends += 2;
    }
  }
  EXPECT_GT(ends, 60);
}

TEST(LayerBoundary, ConeCutBracketsTheLensCone) {
  const SystemConfig config = load_system_config(VITREO_SOURCE_DIR "/config/default.yaml");
  const LensCone cone(config.procedure.lens, config.procedure.instrument_radius_mm);
  const PolarFrame frame = default_frame();
  int cut = 0;
  for (int j = 0; j < 72; ++j) {
    const double theta = -M_PI + 2 * M_PI * j / 72;
    const ConeCut c = cone_cut(cone, frame, theta, 1.5, 0.0);
    if (!c.cuts) {
      for (double a = 0.0; a <= 1.5; a += 0.01)
        EXPECT_FALSE(cone.blocks(frame.direction(a, theta)));
      continue;
    }
    ++cut;
    EXPECT_FALSE(cone.blocks(frame.direction(c.alpha_in - 1e-6, theta)));
    EXPECT_TRUE(cone.blocks(frame.direction(c.alpha_in + 1e-6, theta)));
    EXPECT_TRUE(cone.blocks(frame.direction(c.alpha_out - 1e-6, theta)));
    if (c.alpha_out < 1.5) {
      EXPECT_FALSE(cone.blocks(frame.direction(c.alpha_out + 1e-6, theta)));
    }
    // The lens is towards e1: cut rays point that way.
    EXPECT_GT(std::cos(theta), 0.0);
  }
  EXPECT_GT(cut, 10);
}

TEST(ShellOutline, NeverReachesPastTheRootsItInterpolates) {
  // A finger of the free part two rays wide, as where a shell grazes a staphyloma's shelf: the
  // unclamped spline rose 0.017 rad above the finger's roots between them, into the margin.
  ShellOutline outline;
  outline.depth_mm = 20.7;
  outline.alpha_rad.assign(128, 0.25);
  outline.alpha_rad[67] = 0.4753;
  outline.alpha_rad[68] = 0.4586;
  const int n = static_cast<int>(outline.alpha_rad.size());
  for (int i = 0; i < n; ++i) {
    const double a = outline.alpha_rad[static_cast<size_t>(i)];
    const double b = outline.alpha_rad[static_cast<size_t>((i + 1) % n)];
    for (double t = 0.0; t <= 1.0; t += 0.01) {
      const double alpha = outline.at(2.0 * M_PI * (i + t) / n);
      EXPECT_LE(alpha, std::max(a, b) + 1e-12) << "ray " << i << " + " << t;
      EXPECT_GE(alpha, std::min(a, b) - 1e-12) << "ray " << i << " + " << t;
    }
  }
  // Away from the finger it is still the smooth spline through the roots.
  outline.alpha_rad.assign(128, 0.0);
  for (int i = 0; i < n; ++i)
    outline.alpha_rad[static_cast<size_t>(i)] = 0.3 + 0.05 * std::sin(2.0 * M_PI * i / n);
  for (double theta = 0.0; theta < 2.0 * M_PI; theta += 0.013) {
    EXPECT_NEAR(outline.at(theta), 0.3 + 0.05 * std::sin(theta), 1e-6);
  }
}

}  // namespace
}  // namespace vitreo::planner
