#pragma once
// A layered descent of the mapper alone against an eye's true retina (vitreo-bench-censor and
// the censored-scan test): the tip may only go as deep as the model's one-sided 99.99 % lower
// bound allows, less margin and instrument radius; layers 0.5 mm apart from the trocar's end,
// a raster of A-scans every 0.02 rad over |phi|, |psi| <= 1.2 rad (in range: the truth plus the
// OCT's noise; beyond: offered as out of range with the range's end as free depth); after every
// layer the bound is checked against the truth on a 0.015 rad grid, apart for the directions
// where the tip can be (true retina deeper than the trocar's end plus 0.75 mm) and the
// shallower wall beside the entry.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/retina_mapper.hpp"
#include "vitreo/robot_sim/eye_model.hpp"

namespace vitreo::testing {

struct DescentResult {
  int64_t in_range = 0, censored = 0, gated = 0, movement_resets = 0;
  // Over the directions whose true retina lies deeper than the trocar's end plus margin and
  // instrument radius (where the tip can be on the ray):
  int violations = 0;       // checks where the bound passed the truth
  double min_gap_mm = 1e9;  // smallest truth - lower bound over every layer
  // Over the shallower ones (the wall beside the entry, grazing from it):
  int shallow_violations = 0;
  double shallow_min_gap_mm = 1e9;
  double mean_final_gap_mm = 0;  // truth - bound at the end, mean over the test directions
  double mean_prior_gap_mm = 0;
};

// Sweeps layer after layer (0.5 mm apart) over a raster of directions, the tip at the layer's
// depth where the bound allows it; checks the bound against the truth after every layer.
inline DescentResult descend(const SystemConfig& config, const SplineGrid& grid,
                             const robot_sim::EyeModel& eye, bool censor, double last_depth_mm,
                             bool verbose) {
  MapperConfig mc = config.mapper;
  mc.censor_out_of_range = censor;
  RetinaMapper mapper(mc, grid, config.procedure.confidence, config.seed);
  const double k1 = sigma_multiplier(config.procedure.confidence, BoundSide::kOneSided);
  const double keep_out_mm =
      config.procedure.safety_margin_mm + config.procedure.instrument_radius_mm;
  const double range_mm = config.robot_sim.oct_range_mm;
  std::mt19937_64 rng(config.seed);
  std::normal_distribution<double> noise(0.0, config.robot_sim.disturbances.oct_noise_sd_mm);
  const double lo = -1.2, hi = 1.2, scan_step = 0.02, test_step = 0.015;
  mapper.flush(0.0);
  DescentResult out;
  double worst_phi = 0.0, worst_psi = 0.0, worst_truth = 0.0;
  auto check = [&](double* mean_gap) {
    const RetinaModel model = mapper.model();
    double sum = 0.0;
    int n = 0;
    for (double phi = lo; phi <= hi; phi += test_step) {
      for (double psi = lo; psi <= hi; psi += test_step) {
        const auto truth = eye.retina_range_mm(phi, psi);
        if (!truth) continue;
        const double gap = *truth - model.lower_bound(phi, psi, k1);
        if (*truth < config.procedure.trocar_end_depth_mm + keep_out_mm) {
          out.shallow_min_gap_mm = std::min(out.shallow_min_gap_mm, gap);
          if (gap < 0.0) ++out.shallow_violations;
          continue;
        }
        if (gap < out.min_gap_mm) {
          out.min_gap_mm = gap;
          worst_phi = phi;
          worst_psi = psi;
          worst_truth = *truth;
        }
        if (gap < 0.0) ++out.violations;
        sum += gap;
        ++n;
      }
    }
    if (mean_gap) *mean_gap = sum / std::max(n, 1);
  };
  check(&out.mean_prior_gap_mm);
  double t_s = 0.0;
  for (double depth = config.procedure.trocar_end_depth_mm; depth <= last_depth_mm; depth += 0.5) {
    const RetinaModel model = mapper.model();
    double dir = 1.0;
    for (double psi = lo; psi <= hi; psi += scan_step, dir = -dir) {
      for (int i = 0; i <= static_cast<int>((hi - lo) / scan_step); ++i) {
        const double phi = dir > 0 ? lo + i * scan_step : hi - i * scan_step;
        if (depth > model.lower_bound(phi, psi, k1) - keep_out_mm) continue;  // not allowed
        const auto truth = eye.retina_range_mm(phi, psi);
        if (!truth) continue;
        t_s += 1.0 / 700.0;
        if (*truth - depth <= range_mm) {
          mapper.add_scan(t_s, phi, psi, *truth + noise(rng));
          ++out.in_range;
        } else if (mapper.add_out_of_range(t_s, phi, psi, depth + range_mm) ==
                   ScanOutcome::kCensored) {
          ++out.censored;
        }
      }
    }
    mapper.flush(t_s);
    const double before = out.min_gap_mm;
    out.min_gap_mm = 1e9;
    double mean_gap = 0.0;
    check(&mean_gap);
    if (verbose) {
      std::printf(
          "  layer %5.1f mm: censored %6lld in range %7lld gated %6lld resets %lld | "
          "min gap %.3f mm at (%.3f, %.3f), r %.2f mm, mean gap %.3f\n",
          depth, static_cast<long long>(out.censored), static_cast<long long>(out.in_range),
          static_cast<long long>(mapper.counters().gated),
          static_cast<long long>(mapper.counters().movement_resets), out.min_gap_mm, worst_phi,
          worst_psi, worst_truth, mean_gap);
    }
    out.min_gap_mm = std::min(before, out.min_gap_mm);
  }
  check(&out.mean_final_gap_mm);
  out.gated = mapper.counters().gated;
  out.movement_resets = mapper.counters().movement_resets;
  return out;
}

}  // namespace vitreo::testing
