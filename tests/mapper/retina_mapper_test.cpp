// The mapper's handling of bad data and patient movement, on a synthetic globe.
#include "vitreo/mapper/retina_mapper.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "vitreo/core/geometry.hpp"

namespace vitreo {
namespace {

constexpr double kConfidence = 0.9999;

SplineGrid test_domain(int degree = 2) {
  return SplineGrid::covering(degree, -0.6, 0.6, -0.6, 0.6, knot_spacing_rad(2.0, 10.74));
}

MapperConfig test_config(const std::string& prior = "anatomical") {
  MapperConfig c;
  c.knot_spacing_mm = 2.0;
  c.prior = prior;
  c.anatomical.samples = 64;
  c.anatomical.modes = 6;
  return c;
}

// The retina of the tests: a 10.74 mm globe through the entry, optionally shifted.
double truth_r(double phi, double psi, const Eigen::Vector3d& shift = Eigen::Vector3d::Zero()) {
  const Eigen::Vector3d d = direction(phi, psi);
  const Eigen::Vector3d c = Eigen::Vector3d(0, 0, 10.74) + shift;
  const double b = d.dot(c);
  return b + std::sqrt(b * b - c.squaredNorm() + 10.74 * 10.74);
}

// A raster of sweeps at 700 Hz over the domain (tip at ~5 mm/s on a 10 mm deep layer).
struct Raster {
  double phi = -0.55, psi = -0.55, dir = 1.0;
  void step() {
    phi += dir * 7e-4;
    if (phi > 0.55 || phi < -0.55) {
      dir = -dir;
      psi += 0.03;
      if (psi > 0.55) psi = -0.55;
    }
  }
};

TEST(RetinaMapper, CountsOutOfRangeAndInvalidScansWithoutUpdating) {
  RetinaMapper m(test_config(), test_domain(), kConfidence, 1);
  m.flush(0.0);
  const Eigen::VectorXd before = m.filter().control_points();
  m.add_out_of_range();
  EXPECT_EQ(m.add_scan(0.1, 0.0, 0.0, std::nan("")), ScanOutcome::kInvalid);
  EXPECT_EQ(m.add_scan(0.1, 2.0, 0.0, 10.0), ScanOutcome::kInvalid);  // outside the domain
  EXPECT_EQ(m.add_scan(0.1, 0.0, std::numeric_limits<double>::infinity(), 10.0),
            ScanOutcome::kInvalid);
  m.add_invalid();
  m.flush(0.2);
  EXPECT_EQ(m.counters().out_of_range, 1);
  EXPECT_EQ(m.counters().invalid, 4);
  EXPECT_EQ(m.counters().used, 0);
  EXPECT_EQ((m.filter().control_points() - before).cwiseAbs().maxCoeff(), 0.0);
}

// An A-scan that saw nothing within range: the retina lies beyond its free depth. The same
// fact seen again is not news; a deeper one in the same knot cell is; a free depth the bound
// already lies beyond is not.
TEST(RetinaMapper, OutOfRangeScansRaiseTheBoundOncePerFactAndNeverPastTheFreeDepth) {
  MapperConfig on = test_config();
  on.censor_out_of_range = true;
  RetinaMapper m(on, test_domain(), kConfidence, 1);
  const double k1 = sigma_multiplier(kConfidence, BoundSide::kOneSided);
  m.flush(0.0);
  const double phi = 0.1, psi = -0.05;
  const double bound_before = m.model().lower_bound(phi, psi, k1);
  const double free_mm = bound_before + 2.5;  // known free well beyond the prior's bound
  ASSERT_LT(free_mm, truth_r(phi, psi));
  EXPECT_EQ(m.add_out_of_range(0.1, phi, psi, free_mm), ScanOutcome::kCensored);
  for (int k = 0; k < 200; ++k) {  // the tip lingers: the same fact 200 times
    EXPECT_EQ(m.add_out_of_range(0.1 + k / 700.0, phi, psi, free_mm + 1e-3 * (k % 3)),
              ScanOutcome::kOutOfRange);
  }
  m.flush(0.5);
  const double bound_once = m.model().lower_bound(phi, psi, k1);
  EXPECT_GT(bound_once, bound_before + 0.3);
  EXPECT_LT(bound_once, free_mm);
  // 0.3 mm deeper in the same cell is news again.
  EXPECT_EQ(m.add_out_of_range(0.6, phi, psi, free_mm + 0.3), ScanOutcome::kCensored);
  m.flush(0.6);
  const double bound_twice = m.model().lower_bound(phi, psi, k1);
  EXPECT_GT(bound_twice, bound_once);
  EXPECT_LT(bound_twice, free_mm + 0.3);
  // Behind the bound: nothing new.
  EXPECT_EQ(m.add_out_of_range(0.7, phi + 0.3, psi, 1.0), ScanOutcome::kOutOfRange);
  EXPECT_EQ(m.counters().censored, 2);
  EXPECT_EQ(m.counters().out_of_range, 203);
  EXPECT_EQ(m.counters().used, 0);
  // Bad input is counted, never used.
  EXPECT_EQ(m.add_out_of_range(0.8, phi, psi, std::nan("")), ScanOutcome::kInvalid);
  EXPECT_EQ(m.add_out_of_range(0.8, 2.0, psi, 15.0), ScanOutcome::kInvalid);
  // Switched off (the default), it is only counted.
  RetinaMapper n(test_config(), test_domain(), kConfidence, 1);
  EXPECT_EQ(n.add_out_of_range(0.1, phi, psi, free_mm), ScanOutcome::kOutOfRange);
  EXPECT_EQ(n.counters().censored, 0);
}

// With a measurement sigma nine orders below the sensor's and scans that contradict each other
// by 0.5 mm, rounding costs the information filter its positive definite matrix within a few
// scans. The mapper restarts it from the prior and counts it: nothing escapes, and the model it
// then publishes is finite. (Before, the half-folded filter threw on every later scan and
// flush, and the node never published a model again.)
TEST(RetinaMapper, AFilterBreakdownRestartsFromThePriorAndTheMapperGoesOn) {
  MapperConfig c = test_config();
  c.measurement_sigma_mm = 1e-9;
  c.gate_sigma = 1e9;  // every contradiction let in
  c.movement_reset = false;
  RetinaMapper m(c, test_domain(), kConfidence, 1);
  m.flush(0.0);
  const Eigen::VectorXd prior_mean = m.filter().control_points();
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> angle(-0.5, 0.5);
  const int scans = 2000;
  int used = 0, restarts = 0;
  for (int i = 0; i < scans; ++i) {
    const double phi = angle(rng), psi = angle(rng);
    ScanOutcome outcome = ScanOutcome::kInvalid;
    ASSERT_NO_THROW(outcome = m.add_scan(1e-3 * i, phi, psi, 10.0 + 0.5 * (i % 2))) << i;
    if (outcome == ScanOutcome::kUsed) ++used;
    if (outcome == ScanOutcome::kFilterRestarted) {
      ++restarts;
      // Right after the restart the model is the prior, exactly.
      EXPECT_EQ((m.filter().control_points() - prior_mean).cwiseAbs().maxCoeff(), 0.0) << i;
    }
  }
  EXPECT_GE(restarts, 1);
  EXPECT_EQ(used + restarts, scans);  // no gate: every scan is used or lost to a restart
  ASSERT_NO_THROW(m.flush(1e-3 * scans));
  EXPECT_GE(m.counters().filter_restarts, restarts);
  EXPECT_LE(m.counters().filter_restarts, restarts + 1);  // the flush's own, if it broke down
  EXPECT_EQ(m.counters().used, used);
  EXPECT_TRUE(m.filter().control_points().allFinite());
  const RetinaModel model = m.model();
  for (const double phi : {-0.4, 0.0, 0.4}) {
    for (const double psi : {-0.4, 0.0, 0.4}) {
      EXPECT_TRUE(std::isfinite(model.mean(phi, psi))) << phi << " " << psi;
      EXPECT_GT(model.sigma(phi, psi), 0.0) << phi << " " << psi;
    }
  }
}

TEST(RetinaMapper, GateRejectsSpuriousReadingsAndTheyChangeNothing) {
  RetinaMapper clean(test_config(), test_domain(), kConfidence, 1);
  RetinaMapper dirty(test_config(), test_domain(), kConfidence, 1);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.0221);
  Raster raster;
  int spurious = 0;
  for (int k = 0; k < 20000; ++k) {
    raster.step();
    const double t = k / 700.0;
    const double z = truth_r(raster.phi, raster.psi) + noise(rng);
    if (k > 2000 && k % 97 == 0) {
      // A wrong peak 1-3 mm off: the dirty mapper sees it, the clean one does not.
      EXPECT_EQ(dirty.add_scan(t, raster.phi, raster.psi, z - 1.0 - (k % 3)), ScanOutcome::kGated);
      ++spurious;
    }
    EXPECT_EQ(clean.add_scan(t, raster.phi, raster.psi, z), ScanOutcome::kUsed);
    EXPECT_EQ(dirty.add_scan(t, raster.phi, raster.psi, z), ScanOutcome::kUsed);
  }
  clean.flush(30.0);
  dirty.flush(30.0);
  EXPECT_EQ(dirty.counters().gated, spurious);
  EXPECT_LT(
      (clean.filter().control_points() - dirty.filter().control_points()).cwiseAbs().maxCoeff(),
      1e-9);
  EXPECT_FALSE(dirty.movement_suspected());
  EXPECT_EQ(dirty.counters().movement_resets, 0);
}

TEST(RetinaMapper, NoFalseMovementOnCleanData) {
  RetinaMapper m(test_config(), test_domain(), kConfidence, 1);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 0.0221);
  Raster raster;
  double worst = 0.0;
  for (int k = 0; k < 60000; ++k) {
    raster.step();
    m.add_scan(k / 700.0, raster.phi, raster.psi, truth_r(raster.phi, raster.psi) + noise(rng));
    worst = std::max(worst, m.nis_window_mean());
  }
  EXPECT_EQ(m.counters().movement_resets, 0);
  EXPECT_LT(worst, test_config().movement_nis_threshold);
  EXPECT_LT(m.counters().gated, 10);
}

// Spurious readings that come one at a time (the tip far from the wall, everything else out of
// range) are gated one by one; scattered over minutes they are not a sustained run and flag no
// movement, however many there are. The same readings in a burst at 700 Hz are one.
TEST(RetinaMapper, ScatteredOutliersAreNotAMovement) {
  RetinaMapper m(test_config(), test_domain(), kConfidence, 1);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.0221);
  Raster raster;
  int k = 0;
  for (; k < 60000; ++k) {  // map the domain first, so that a 1 mm error is an outlier
    raster.step();
    m.add_scan(k / 700.0, raster.phi, raster.psi, truth_r(raster.phi, raster.psi) + noise(rng));
  }
  ASSERT_EQ(m.counters().movement_resets, 0);
  const double start_s = k / 700.0;
  const int64_t gated_before = m.counters().gated;
  std::uniform_real_distribution<double> angle(-0.5, 0.5);
  const int outliers = 3 * test_config().nis_window_scans;
  for (int j = 0; j < outliers; ++j) {
    const double phi = angle(rng), psi = angle(rng);
    m.add_scan(start_s + 1.5 * j, phi, psi, truth_r(phi, psi) - 1.0);  // one every 1.5 s
    EXPECT_FALSE(m.movement_suspected()) << "after " << j + 1 << " outliers";
  }
  EXPECT_EQ(m.counters().gated - gated_before, outliers);
  EXPECT_EQ(m.counters().movement_resets, 0);
  const double burst_s = start_s + 1.5 * outliers + 10.0;
  for (int j = 0; j < test_config().nis_window_scans; ++j) {
    const double phi = angle(rng), psi = angle(rng);
    m.add_scan(burst_s + j / 700.0, phi, psi, truth_r(phi, psi) - 1.0);
  }
  EXPECT_EQ(m.counters().movement_resets, 1);
}

TEST(RetinaMapper, MovementIsFlaggedAndTheModelBecomesConsistentAgain) {
  RetinaMapper m(test_config(), test_domain(), kConfidence, 1);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.0221);
  Raster raster;
  // The eye moves 0.9 mm: ranges change by 0.3-0.7 mm, beyond what the band allows for the
  // spline's misfit. (Smaller moves stay inside the band and are absorbed as data.)
  const Eigen::Vector3d shift(0.4, 0.3, -0.8);
  int k = 0;
  for (; k < 60000; ++k) {  // one full raster: the next one revisits mapped ground
    raster.step();
    m.add_scan(k / 700.0, raster.phi, raster.psi, truth_r(raster.phi, raster.psi) + noise(rng));
  }
  ASSERT_EQ(m.counters().movement_resets, 0);
  int detected_after = -1;
  for (int j = 0; j < 70000; ++j, ++k) {
    raster.step();
    m.add_scan(k / 700.0, raster.phi, raster.psi,
               truth_r(raster.phi, raster.psi, shift) + noise(rng));
    if (detected_after < 0 && m.counters().movement_resets > 0) detected_after = j;
  }
  ASSERT_GE(detected_after, 0);
  EXPECT_LT(detected_after, 300) << "scans until the movement was acted on";
  EXPECT_EQ(m.counters().movement_resets, 1);
  EXPECT_FALSE(m.movement_suspected());
  // Consistent again: the shifted truth lies in the band everywhere.
  m.flush(k / 700.0);
  const RetinaModel model = m.model();
  const double k2 = sigma_multiplier(kConfidence, BoundSide::kTwoSided);
  int outside = 0, points = 0;
  for (double phi = -0.5; phi <= 0.5; phi += 0.02) {
    for (double psi = -0.5; psi <= 0.5; psi += 0.02) {
      ++points;
      if (std::abs(model.mean(phi, psi) - truth_r(phi, psi, shift)) > k2 * model.sigma(phi, psi))
        ++outside;
    }
  }
  EXPECT_EQ(outside, 0) << "of " << points;
}

TEST(RetinaMapper, AnatomicalPriorKnowsWhereTheFirstLayersEnd) {
  // Near the entry (large angles) the paper's prior puts the lower bound at or behind the entry
  // point; the anatomical prior keeps it well inside the eye.
  const SplineGrid g =
      SplineGrid::covering(2, -1.35, 1.35, -1.35, 1.35, knot_spacing_rad(2.0, 10.74));
  MapperConfig paper = test_config("paper"), anatomical = test_config("anatomical");
  anatomical.anatomical.samples = 128;
  anatomical.anatomical.modes = 10;
  RetinaMapper a(anatomical, g, kConfidence, 1), p(paper, g, kConfidence, 1);
  a.flush(0.0);
  p.flush(0.0);
  const double k1 = sigma_multiplier(kConfidence, BoundSide::kOneSided);
  const RetinaModel ma = a.model(), mp = p.model();
  int layer_ends_known = 0;
  for (double phi = -0.9; phi <= 0.9; phi += 0.1) {
    EXPECT_LE(mp.lower_bound(phi, 0.0, k1), 0.0);
    if (ma.lower_bound(phi, 0.0, k1) > 4.0) ++layer_ends_known;  // deeper than the trocar
  }
  EXPECT_GT(layer_ends_known, 10);
}

}  // namespace
}  // namespace vitreo
