// The per-scan update is fixed-rate code (700 Hz): after start-up it must not allocate, not even
// in a movement reset or a fold inside it; nor must the publication (fold and message). Counted
// at malloc itself (tests/support/heap_counter.hpp), so that Eigen's temporaries, which never
// pass through operator new, count too.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

#include "../support/heap_counter.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/mapper/retina_mapper.hpp"

namespace vitreo {
namespace {

// A 10.74 mm globe through the entry; `shift_mm` farther along every ray.
double globe_range_mm(double phi, double psi, double shift_mm) {
  const Eigen::Vector3d d = direction(phi, psi);
  const Eigen::Vector3d c(0, 0, 10.74);
  const double b = d.dot(c);
  return b + std::sqrt(b * b - c.squaredNorm() + 10.74 * 10.74) + shift_mm;
}

struct RealtimeCase {
  int degree = 2;
  double process_noise_mm2_per_s = 0.0;  // > 0 selects the dense covariance filter
  double knot_spacing_mm = 2.0;
  int modes = 6;
  double limit_rad = 0.6;  // the grid covers [-limit, limit]^2
  int batch_capacity = 64;
  int flush_every = 35;  // scans between publications (35: 20 Hz at 700 Hz)
  int scans = 40000;
};

struct RealtimeResult {
  int64_t mallocs_in_updates = 0;  // after warm-up
  int64_t mallocs_in_warm_up = 0;
  int64_t folds_in_updates = 0;         // folds that happened inside add_scan after warm-up
  int64_t mallocs_in_publications = 0;  // flush + fill_message, after warm-up
};

// A raster at 700 Hz over +-0.5 rad, the eye moving 1.5 mm half way (the innovations then call
// for a reset); mallocs and folds inside add_scan, and mallocs in the publications (the fold
// and filling the message, which reuses its vectors), are counted after the first 2000 scans.
RealtimeResult run_raster(const RealtimeCase& c) {
  MapperConfig config;
  config.process_noise_mm2_per_s = c.process_noise_mm2_per_s;
  config.knot_spacing_mm = c.knot_spacing_mm;
  config.anatomical.samples = 64;
  config.anatomical.modes = c.modes;
  config.batch_capacity = c.batch_capacity;
  config.degree = c.degree;
  const SplineGrid grid =
      SplineGrid::covering(c.degree, -c.limit_rad, c.limit_rad, -c.limit_rad, c.limit_rad,
                           knot_spacing_rad(c.knot_spacing_mm, 10.74));
  RetinaMapper mapper(config, grid, 0.9999, 1);
  mapper.flush(0.0);
  double phi = -0.5, psi = -0.5, dir = 1.0, t_s = 0.0;
  RealtimeResult out;
  vitreo::retina_model_t msg{};
  mapper.fill_message(&msg);  // sizes the message's vectors
  for (int k = 0; k < c.scans; ++k) {
    phi += dir * 7e-4;
    if (phi > 0.5 || phi < -0.5) {
      dir = -dir;
      psi = psi > 0.45 ? -0.5 : psi + 0.03;
    }
    t_s += 1.0 / 700.0;
    const int64_t folds_before = mapper.filter().folds();
    const int64_t before = testing::heap_allocations();
    mapper.add_scan(t_s, phi, psi, globe_range_mm(phi, psi, k > c.scans / 2 ? 1.5 : 0.0));
    const int64_t mallocs = testing::heap_allocations() - before;
    if (k < 2000) {
      out.mallocs_in_warm_up += mallocs;
    } else {
      out.mallocs_in_updates += mallocs;
      out.folds_in_updates += mapper.filter().folds() - folds_before;
    }
    if (k % c.flush_every == c.flush_every - 1) {  // a publication
      const int64_t before_publication = testing::heap_allocations();
      mapper.flush(t_s);
      mapper.fill_message(&msg);
      if (k >= 2000)
        out.mallocs_in_publications += testing::heap_allocations() - before_publication;
    }
  }
  EXPECT_GE(mapper.counters().movement_resets, 1);
  EXPECT_GT(mapper.counters().used, c.scans / 2);
  return out;
}

// Runs the raster and expects no malloc after the first 2000 scans, in the updates nor in the
// publications (20 Hz: fixed-rate too, the fold and the message's vectors reused), and at
// least `min_folds` folds inside the updates (0: any).
void expect_no_allocation(const RealtimeCase& c, int64_t min_folds = 0) {
  const RealtimeResult r = run_raster(c);
  EXPECT_GE(r.folds_in_updates, min_folds) << "the case must fold inside add_scan";
  EXPECT_EQ(r.mallocs_in_updates, 0) << "in " << r.folds_in_updates << " folds inside add_scan ("
                                     << r.mallocs_in_warm_up << " mallocs in the warm-up)";
  EXPECT_EQ(r.mallocs_in_publications, 0) << "flush + fill_message";
}

TEST(MapperRealtime, TheScanUpdateDoesNotAllocateNotEvenInAMovementReset) {
  VITREO_REQUIRE_HEAP_COUNTER();
  expect_no_allocation(RealtimeCase{});
}

TEST(MapperRealtime, NorDoesTheDenseFiltersUpdateWithProcessNoise) {
  VITREO_REQUIRE_HEAP_COUNTER();
  // Large enough for Eigen's product kernel to take its blocks from the heap (about 1400
  // control points and 13 modes): a smaller reset passed with the product too.
  RealtimeCase c;
  c.process_noise_mm2_per_s = 1e-6;  // the dense covariance filter
  c.knot_spacing_mm = 0.7;
  c.modes = 10;
  expect_no_allocation(c);
}

// A fold may happen inside add_scan (a batch overflows, or admit refuses a point whose variance
// the batch has already reduced too far): it must not allocate either. The tests above fold
// almost only at the publications; here the publications are ten times rarer and the batches
// smaller, so that most folds happen inside add_scan, and the grid is the default one (1 mm
// knots over the joint limits: N = 3600, 10 + 3 modes), whose supernodes are large enough for
// Eigen's triangular solve and products to want blocks above its stack limit.
TEST(MapperRealtime, FoldsInsideTheScanUpdateDoNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  RealtimeCase c;
  c.knot_spacing_mm = 1.0;
  c.modes = 10;
  c.limit_rad = 1.35;
  c.batch_capacity = 16;
  c.flush_every = 700;
  expect_no_allocation(c, 101);
}

TEST(MapperRealtime, NorDoTheDenseFiltersFoldsInsideTheScanUpdate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  RealtimeCase c;
  c.process_noise_mm2_per_s = 1e-6;
  c.knot_spacing_mm = 0.7;
  c.modes = 10;
  c.batch_capacity = 24;
  c.flush_every = 350;
  expect_no_allocation(c, 101);
}

// Degree 3 has larger fronts: there the factorisation of a movement reset and the partial
// refactorisation of a fold (Eigen's LLT, solve and rank update of a front) took blocks from
// the heap too.
TEST(MapperRealtime, NorDoTheFoldsOfACubicModel) {
  VITREO_REQUIRE_HEAP_COUNTER();
  RealtimeCase c;
  c.degree = 3;
  c.knot_spacing_mm = 1.0;
  c.modes = 10;
  c.limit_rad = 1.35;
  c.batch_capacity = 32;
  c.flush_every = 700;
  c.scans = 20000;
  expect_no_allocation(c, 11);
}

}  // namespace
}  // namespace vitreo
