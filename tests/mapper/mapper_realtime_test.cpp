// The per-scan update is fixed-rate code (700 Hz): after start-up it must not allocate, not even
// in a movement reset. Counted at malloc itself, so that Eigen's temporaries (which never pass
// through operator new) count too.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstddef>

#include "vitreo/core/geometry.hpp"
#include "vitreo/mapper/retina_mapper.hpp"

// Under a sanitizer, malloc is the sanitizer's: no counting there.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define VITREO_COUNTS_MALLOC 0
#else
#define VITREO_COUNTS_MALLOC 1
#endif

namespace {
std::atomic<int64_t> g_mallocs{0};
}

#if VITREO_COUNTS_MALLOC
extern "C" {
void* __libc_malloc(size_t size);
void* __libc_calloc(size_t count, size_t size);
void* __libc_realloc(void* p, size_t size);
void* malloc(size_t size) {
  ++g_mallocs;
  return __libc_malloc(size);
}
void* calloc(size_t count, size_t size) {
  ++g_mallocs;
  return __libc_calloc(count, size);
}
void* realloc(void* p, size_t size) {
  ++g_mallocs;
  return __libc_realloc(p, size);
}
}
#endif

namespace vitreo {
namespace {

// A 10.74 mm globe through the entry; `shift_mm` farther along every ray.
double globe_range_mm(double phi, double psi, double shift_mm) {
  const Eigen::Vector3d d = direction(phi, psi);
  const Eigen::Vector3d c(0, 0, 10.74);
  const double b = d.dot(c);
  return b + std::sqrt(b * b - c.squaredNorm() + 10.74 * 10.74) + shift_mm;
}

// Runs 40,000 scans with a movement reset and expects no malloc after the first 2000. Process
// noise selects the dense covariance filter, none the information filter.
void expect_no_allocation_in_updates(double process_noise_mm2_per_s, double knot_spacing_mm,
                                     int modes) {
  MapperConfig config;
  config.process_noise_mm2_per_s = process_noise_mm2_per_s;
  config.knot_spacing_mm = knot_spacing_mm;
  config.anatomical.samples = 64;
  config.anatomical.modes = modes;
  const SplineGrid grid =
      SplineGrid::covering(2, -0.6, 0.6, -0.6, 0.6, knot_spacing_rad(knot_spacing_mm, 10.74));
  RetinaMapper mapper(config, grid, 0.9999, 1);
  mapper.flush(0.0);
  // A raster at 700 Hz; the eye moves 1.5 mm half way (the innovations then call for a reset).
  double phi = -0.5, psi = -0.5, dir = 1.0, t_s = 0.0;
  int64_t in_updates = 0, warm_up = 0;
  const int scans = 40000;
  for (int k = 0; k < scans; ++k) {
    phi += dir * 7e-4;
    if (phi > 0.5 || phi < -0.5) {
      dir = -dir;
      psi = psi > 0.45 ? -0.5 : psi + 0.03;
    }
    t_s += 1.0 / 700.0;
    const int64_t before = g_mallocs.load();
    mapper.add_scan(t_s, phi, psi, globe_range_mm(phi, psi, k > scans / 2 ? 1.5 : 0.0));
    (k < 2000 ? warm_up : in_updates) += g_mallocs.load() - before;
    if (k % 35 == 34) mapper.flush(t_s);  // the model's publication (20 Hz), not counted
  }
  EXPECT_GE(mapper.counters().movement_resets, 1);
  EXPECT_GT(mapper.counters().used, scans / 2);
  EXPECT_EQ(in_updates, 0) << "after the first 2000 scans (" << warm_up << " before)";
}

TEST(MapperRealtime, TheScanUpdateDoesNotAllocateNotEvenInAMovementReset) {
  if (!VITREO_COUNTS_MALLOC) GTEST_SKIP() << "malloc is the sanitizer's";
  expect_no_allocation_in_updates(0.0, 2.0, 6);
}

TEST(MapperRealtime, NorDoesTheDenseFiltersUpdateWithProcessNoise) {
  if (!VITREO_COUNTS_MALLOC) GTEST_SKIP() << "malloc is the sanitizer's";
  // Large enough for Eigen's product kernel to take its blocks from the heap (about 1400
  // control points and 13 modes): a smaller reset passed with the product too.
  expect_no_allocation_in_updates(1e-6, 0.7, 10);
}

}  // namespace
}  // namespace vitreo
