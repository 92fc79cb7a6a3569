#include "vitreo/core/config/planner_config.hpp"

namespace vitreo {

TourConfig TourConfig::from_section(const config::Section& s) {
  TourConfig c;
  c.planner = s.choice("planner", {"rrtconnect", "prm"});
  c.planner_iterations = static_cast<int>(s.integer("planner_iterations", 10, 10000000));
  c.simplify_iterations = static_cast<int>(s.integer("simplify_iterations", 0, 100000));
  c.state_step_mm = s.number("state_step_mm", 0.005, 1.0);
  // The tour's travel costs are a dense matrix: 5000 stops are 200 MB of it (100,000 would have
  // asked for 80 GB at the cleanup tour, with the instrument in the eye).
  c.max_checkpoints = static_cast<int>(s.integer("max_checkpoints", 1, 5000));
  c.acs_ants = static_cast<int>(s.integer("acs_ants", 1, 1000));
  c.acs_iterations = static_cast<int>(s.integer("acs_iterations", 1, 1000000));
  c.acs_q0 = s.number("acs_q0", 0.0, 1.0);
  c.acs_beta = s.number("acs_beta", 0.0, 20.0);
  c.acs_rho = s.number("acs_rho", 0.001, 1.0);  // 0 would never forget: the colony refuses it
  c.acs_xi = s.number("acs_xi", 0.0, 1.0);
  c.acs_candidates = static_cast<int>(s.integer("acs_candidates", 1, 1000));
  return c;
}

PlannerConfig PlannerConfig::from_section(const config::Section& s) {
  PlannerConfig c;
  c.design_slack_mm = s.number("design_slack_mm", 0.0, 0.5);
  c.layer_spacing_mm = s.number("layer_spacing_mm", 0.1, 5.0);
  c.design_sample_mm = s.number("design_sample_mm", 0.005, 0.5);
  c.headings = static_cast<int>(s.integer("headings", 8, 4096));
  c.boundary_slack_mm = s.number("boundary_slack_mm", 0.0, 1.0);
  c.lens_clearance_mm = s.number("lens_clearance_mm", 0.0, 2.0);
  c.turn_clearance_mm = s.number("turn_clearance_mm", 0.0, 5.0);
  c.lane_change_mm = s.number("lane_change_mm", 0.1, 20.0);
  c.corner_trim_mm = s.number("corner_trim_mm", 0.0, 5.0);
  c.path_step_mm = s.number("path_step_mm", 0.01, 1.0);
  c.horizon_s = s.number("horizon_s", 0.1, 600.0);
  c.waypoint_period_s = s.number("waypoint_period_s", 0.001, 1.0);
  c.refresh_s = s.number("refresh_s", 0.0, 600.0);
  c.splice_lead_s = s.number("splice_lead_s", 0.0, 5.0);
  c.republish_interval_s = s.number("republish_interval_s", 0.0, 10.0);
  c.replan_interval_s = s.number("replan_interval_s", 0.0, 10.0);
  c.threads = static_cast<int>(s.integer("threads", 1, 64));
  c.near_layers = static_cast<int>(s.integer("near_layers", 1, 100));
  c.refresh_layers_per_model = static_cast<int>(s.integer("refresh_layers_per_model", 0, 100));
  c.redesign_depth_change_mm = s.number("redesign_depth_change_mm", 0.01, 100.0);
  c.status_rate_hz = s.number("status_rate_hz", 0.1, 100.0);
  c.coverage_rate_hz = s.number("coverage_rate_hz", 0.01, 100.0);
  c.checkpoint_spacing_mm = s.number("checkpoint_spacing_mm", 0.1, 5.0);
  c.max_remaining_listed = static_cast<int>(s.integer("max_remaining_listed", 0, 100000));
  if (c.refresh_s >= c.horizon_s) s.fail("refresh_s", "must be less than horizon_s");
  c.tour = TourConfig::from_section(s.section("tour"));
  return c;
}

}  // namespace vitreo
