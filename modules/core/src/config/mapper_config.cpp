#include "vitreo/core/config/mapper_config.hpp"

namespace vitreo {
namespace {

// [mean, sd] with a positive mean and a non-negative sd.
std::array<double, 2> mean_sd(const config::Section& s, const std::string& key) {
  const std::vector<double> v = s.numbers(key, 2);
  if (!(v[0] > 0.0) || !(v[1] >= 0.0)) s.fail(key, "expected [mean > 0, sd >= 0]");
  return {v[0], v[1]};
}

}  // namespace

AnatomicalPriorConfig AnatomicalPriorConfig::from_section(const config::Section& s) {
  AnatomicalPriorConfig c;
  c.samples = static_cast<int>(s.integer("samples", 16, 4096));
  c.modes = static_cast<int>(s.integer("modes", 0, 64));
  if (c.modes >= c.samples) s.fail("modes", "must be smaller than samples");
  c.horizontal_semi_axis_mm = mean_sd(s, "horizontal_semi_axis_mm");
  c.vertical_semi_axis_mm = mean_sd(s, "vertical_semi_axis_mm");
  c.axial_semi_axis_mm = mean_sd(s, "axial_semi_axis_mm");
  c.limbus_radius_mm = mean_sd(s, "limbus_radius_mm");
  c.behind_limbus_mm = mean_sd(s, "behind_limbus_mm");
  c.wall_thickness_mm = s.number("wall_thickness_mm", 0.0, 3.0);
  c.misalignment_sd_deg = s.number("misalignment_sd_deg", 0.0, 10.0);
  c.entry_offset_sd_mm = s.number("entry_offset_sd_mm", 0.0, 2.0);
  c.mode_inflation = s.number("mode_inflation", 1.0, 5.0);
  c.near_local_sigma_mm = s.number("near_local_sigma_mm", 1e-3, 5.0);
  c.far_local_sigma_mm = s.number("far_local_sigma_mm", 1e-3, 5.0);
  c.near_range_mm = s.number("near_range_mm", 0.0, 40.0);
  c.far_range_mm = s.number("far_range_mm", 0.0, 40.0);
  if (c.far_range_mm <= c.near_range_mm) s.fail("far_range_mm", "must exceed near_range_mm");
  return c;
}

RepresentationConfig RepresentationConfig::from_section(const config::Section& s) {
  RepresentationConfig c;
  c.fovea_depth_mm = s.number("fovea_depth_mm", 0.0, 2.0);
  c.fovea_radius_mm = s.number("fovea_radius_mm", 0.05, 5.0);
  c.disc_radius_mm = s.number("disc_radius_mm", 0.05, 5.0);
  c.disc_rim_height_mm = s.number("disc_rim_height_mm", 0.0, 2.0);
  c.cup_radius_mm = s.number("cup_radius_mm", 0.01, 5.0);
  c.cup_depth_mm = s.number("cup_depth_mm", 0.0, 2.0);
  c.deviation_amplitude_mm = s.number("deviation_amplitude_mm", 0.0, 3.0);
  c.deviation_spacing_mm = s.number("deviation_spacing_mm", 0.5, 50.0);
  c.margin = s.number("margin", 1.0, 5.0);
  return c;
}

MapperConfig MapperConfig::from_section(const config::Section& s) {
  MapperConfig c;
  c.degree = static_cast<int>(s.integer("degree", 1, 3));
  c.knot_spacing_mm = s.number("knot_spacing_mm", 0.25, 20.0);
  c.publish_rate_hz = s.number("publish_rate_hz", 1.0, 100.0);
  c.unchanged_model_rate_hz = s.number("unchanged_model_rate_hz", 1.0, 100.0);
  if (c.unchanged_model_rate_hz > c.publish_rate_hz)
    s.fail("unchanged_model_rate_hz", "must not exceed publish_rate_hz");
  c.measurement_sigma_mm = s.number("measurement_sigma_mm", 1e-4, 1.0);
  c.process_noise_mm2_per_s = s.number("process_noise_mm2_per_s", 0.0, 1.0);
  c.batch_capacity = static_cast<int>(s.integer("batch_capacity", 16, 512));
  c.max_dense_control_points = static_cast<int>(s.integer("max_dense_control_points", 1, 20000));
  c.prior = s.choice("prior", {"paper", "anatomical"});
  c.paper_prior_radius_mm = s.number("paper_prior_radius_mm", 1.0, 30.0);
  c.gate_sigma = s.number("gate_sigma", 0.0, 1000.0);
  c.confirm_distance_mm = s.number("confirm_distance_mm", 0.0, 10.0);
  c.confirm_window_s = s.number("confirm_window_s", 0.0, 1.0);
  c.nis_window_scans = static_cast<int>(s.integer("nis_window_scans", 1, 100000));
  c.nis_window_max_span_s = s.positive("nis_window_max_span_s");
  c.nis_cap = s.number("nis_cap", 1.0, 1e6);
  c.movement_nis_threshold = s.number("movement_nis_threshold", 1.0, 1e6);
  c.movement_reset = s.flag("movement_reset");
  c.movement_shift_sigma_mm = s.number("movement_shift_sigma_mm", 0.0, 10.0);
  c.movement_local_sigma_mm = s.number("movement_local_sigma_mm", 1e-3, 10.0);
  c.movement_holdoff_s = s.number("movement_holdoff_s", 0.0, 60.0);
  c.censor_out_of_range = s.flag("censor_out_of_range");
  c.censor_min_advance_mm = s.number("censor_min_advance_mm", 0.0, 10.0);
  c.anatomical = AnatomicalPriorConfig::from_section(s.section("anatomical_prior"));
  c.representation = RepresentationConfig::from_section(s.section("representation"));
  return c;
}

}  // namespace vitreo
