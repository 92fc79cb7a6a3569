#pragma once
// Configuration of the supervisor node (the `supervisor` section) and of the safety check that
// the supervisor and the planner share (`supervisor.check`). Every time is robot time.

#include "vitreo/core/config.hpp"

namespace vitreo {

/// The shared safety check (modules/core safety/safety_check.hpp).
struct SafetyCheckConfig {
  int mesh_subdivision = 2;           // bound-surface mesh cells per knot interval along each axis
  double path_step_mm = 0.05;         // longest tip travel between two checked samples of a path
  double trocar_tolerance_mm = 1e-6;  // a tip this far inside the trocar's end still counts as out
  // Not read from the file: the longest the robot goes on along a setpoint's velocity when no
  // newer command comes (robot_sim.command_timeout_s and one control tick, set by
  // load_system_config). Every setpoint's stop is checked from the end of that coast.
  double command_coast_s = 0.0;

  static SafetyCheckConfig from_section(const config::Section& section);
};

struct SupervisorConfig {
  double status_rate_hz = 10.0;  // SUPERVISOR_STATUS rate (and at once on every state change)
  SafetyCheckConfig check;
  // Threads that build the bound mesh of each new model (the same mesh for any count): states
  // wait while it is built on the LCM thread.
  int mesh_threads = 2;

  // Watchdogs: an input older than this (on robot time) brings the robot to a controlled stop.
  double state_timeout_s = 0.02;       // ROBOT_STATE
  double state_max_latency_s = 0.005;  // a state older than this when handled is not answered
  double model_timeout_s = 0.5;        // RETINA_MODEL
  double oct_timeout_s = 0.1;          // OCT_SCAN
  double trajectory_max_age_s = 0.5;   // a TRAJECTORY planned longer ago is rejected

  // Splicing: a new trajectory must continue the setpoint it replaces.
  double splice_position_tolerance = 0.002;  // rad or mm
  double splice_velocity_tolerance = 0.05;   // rad/s or mm/s

  // Reactions.
  double stop_deceleration_fraction = 0.5;  // controlled stops use this fraction of URDF limits
  double retract_depth_mm = 4.0;            // RETRACT withdraws the tip to this depth
  double retract_speed_mm_s = 2.0;          // along the instrument axis
  double movement_clear_s = 0.5;  // after patient movement: no report for this long, then a model

  // Operator requests.
  double operator_max_age_s = 2.0;  // must answer a SUPERVISOR_STATUS at most this old

  // OCT guard: where sigma exceeds oct_guard_sigma_mm, advancing along the axis needs a fresh
  // reading along (almost) the same direction that shows room for the stop.
  double oct_guard_sigma_mm = 0.1;
  double oct_guard_max_age_s = 0.1;
  double oct_guard_max_angle_rad = 0.02;
  double oct_guard_max_obliquity_rad = 1.0;  // wall tilt from facing the axis the guard allows

  static SupervisorConfig from_section(const config::Section& section);
};

}  // namespace vitreo
