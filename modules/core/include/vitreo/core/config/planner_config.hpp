#pragma once
// Configuration of the planner node (the `planner` section). Lengths in mm, times in s of robot
// time.

#include <string>

#include "vitreo/core/config.hpp"

namespace vitreo {

/// The cleanup tour (planner.tour): OMPL transfer paths and the ant colony over them.
struct TourConfig {
  std::string planner = "rrtconnect";  // OMPL planner for blocked transfers: rrtconnect or prm
  int planner_iterations = 4000;       // iteration budget of one transfer plan (no time limit)
  int simplify_iterations = 200;       // shortcutting budget of one transfer path
  double state_step_mm = 0.1;          // motion validation step of the transfers (tip travel)
  int max_checkpoints = 400;           // the tour visits at most this many checkpoints
  int acs_ants = 10;
  int acs_iterations = 300;
  double acs_q0 = 0.9;
  double acs_beta = 2.0;
  double acs_rho = 0.1;
  double acs_xi = 0.1;
  int acs_candidates = 15;

  static TourConfig from_section(const config::Section& section);
};

struct PlannerConfig {
  // Layers and lines (docs/planner.md).
  double design_slack_mm = 0.02;    // lines are designed for the cleaning radius less this
  double layer_spacing_mm = 1.4;    // layers are at most this far apart
  double design_sample_mm = 0.05;   // sampling of the meridian section for the design
  int headings = 128;               // rays per outer line
  double boundary_slack_mm = 0.10;  // outer lines this much inside the check's need (braking)
  double lens_clearance_mm = 0.05;  // lines keep this much farther from the lens than needed
  double turn_clearance_mm = 0.9;   // arcs stop this far from the cone to turn
  double lane_change_mm = 4.0;      // length of the join between complete rings
  double corner_trim_mm = 0.5;      // corners of the outer loop are rounded from this far
  double path_step_mm = 0.2;        // spacing of the geometric path's points

  // Trajectories.
  double horizon_s = 7.5;             // length of each published trajectory
  double waypoint_period_s = 0.05;    // time between its waypoints
  double refresh_s = 5.0;             // the continuation is published when less than this is left
  double splice_lead_s = 0.3;         // a new trajectory takes over this far ahead of now
  double republish_interval_s = 0.1;  // at most one trajectory per this (and per confirmation)
  double replan_interval_s = 0.5;     // at most one re-plan per this; newer models wait for it

  // Threads a plan and its check's mesh run on: the plans are the same for any count, the
  // latency of a plan falls where cores are free.
  int threads = 2;

  // Re-planning.
  int near_layers = 2;               // layers re-planned exactly on every model
  int refresh_layers_per_model = 1;  // other layers refreshed per model, in turn
  // The layers after the near ones are designed afresh once the deepest feasible depth along
  // the centre line has moved this far since they were designed.
  double redesign_depth_change_mm = 0.7;

  // Outputs.
  double status_rate_hz = 10.0;        // PLANNER_STATUS rate
  double coverage_rate_hz = 2.0;       // COVERAGE rate
  double checkpoint_spacing_mm = 1.0;  // coverage grid spacing
  int max_remaining_listed = 3000;     // COVERAGE lists at most this many remaining checkpoints

  TourConfig tour;

  static PlannerConfig from_section(const config::Section& section);
};

}  // namespace vitreo
