#include "vitreo/core/config/supervisor_config.hpp"

namespace vitreo {

SafetyCheckConfig SafetyCheckConfig::from_section(const config::Section& s) {
  SafetyCheckConfig c;
  c.mesh_subdivision = static_cast<int>(s.integer("mesh_subdivision", 1, 16));
  c.path_step_mm = s.number("path_step_mm", 0.001, 1.0);
  c.trocar_tolerance_mm = s.number("trocar_tolerance_mm", 0.0, 0.1);
  return c;
}

SupervisorConfig SupervisorConfig::from_section(const config::Section& s) {
  SupervisorConfig c;
  c.status_rate_hz = s.number("status_rate_hz", 0.1, 100.0);
  c.check = SafetyCheckConfig::from_section(s.section("check"));
  c.mesh_threads = static_cast<int>(s.integer("mesh_threads", 1, 64));
  c.state_timeout_s = s.number("state_timeout_s", 0.002, 1.0);
  c.state_max_latency_s = s.number("state_max_latency_s", 0.0, 1.0);
  c.model_timeout_s = s.number("model_timeout_s", 0.01, 10.0);
  c.oct_timeout_s = s.number("oct_timeout_s", 0.002, 10.0);
  c.trajectory_max_age_s = s.number("trajectory_max_age_s", 0.001, 10.0);
  c.splice_position_tolerance = s.number("splice_position_tolerance", 0.0, 0.1);
  c.splice_velocity_tolerance = s.number("splice_velocity_tolerance", 0.0, 1.0);
  c.stop_deceleration_fraction = s.number("stop_deceleration_fraction", 0.05, 1.0);
  c.retract_depth_mm = s.number("retract_depth_mm", 0.0, 30.0);
  c.retract_speed_mm_s = s.number("retract_speed_mm_s", 0.01, 50.0);
  c.movement_clear_s = s.number("movement_clear_s", 0.0, 60.0);
  c.operator_max_age_s = s.number("operator_max_age_s", 0.01, 60.0);
  c.oct_guard_sigma_mm = s.non_negative("oct_guard_sigma_mm");
  c.oct_guard_max_age_s = s.number("oct_guard_max_age_s", 0.0, 1.0);
  c.oct_guard_max_angle_rad = s.number("oct_guard_max_angle_rad", 0.0, 0.5);
  c.oct_guard_max_obliquity_rad = s.number("oct_guard_max_obliquity_rad", 0.0, 1.5);
  return c;
}

}  // namespace vitreo
