# Vitreo configuration: every tunable of every node, with its unit in its name.
# Every node reads and validates the whole file; paths are relative to this file.

seed: 1                               # seeds every random process (simulator disturbances, ant colony)
robot_urdf: robot.urdf                # the RCM robot: kinematics and joint limits
command_key_file: ../run/command.key  # HMAC key for ROBOT_COMMAND and OPERATOR (scripts/launch creates it)

procedure:                            # what every node knows about the procedure
  confidence: 0.9999                  # certainty of the bound surface the margin is kept from
  safety_margin_mm: 0.5               # closest the tip sphere may come to that surface
  instrument_radius_mm: 0.25          # 25G vitrectome
  cleaning_radius_mm: 1.0             # r_c: vitreous within this distance of the tip is removed
  trocar_end_depth_mm: 3.5            # the trocar's end; the tip stays deeper than this
  tip_speed_mm_s: 5.0                 # limit on the tip's speed
  tip_acceleration_mm_s2: 20.0        # limit on the tip's acceleration
  nominal_globe_radius_mm: 10.74      # average retina sphere (Nogueira et al. 2011, as in the paper)
  lens:                               # nominal crystalline lens in the RCM frame (average anatomy)
    centre_mm: [5.780, 0.0, 5.808]    # centre of the lens spheroid (config/eyes/emmetropic.yaml)
    axis: [0.7626, 0.0, -0.6469]      # its optical axis (normalised on load)
    equatorial_radius_mm: 4.6         # radius across the axis
    half_thickness_mm: 2.0            # half its thickness along the axis
    margin_mm: 1.5                    # inflation before the cone is drawn: covers every preset's lens

robot_sim:
  eye: eyes/emmetropic.yaml           # simulated eye (override with --eye)
  control_rate_hz: 1000.0             # control tick and ROBOT_STATE rate
  oct_rate_hz: 700.0                  # OCT A-scan rate
  oct_range_mm: 3.7                   # the OCT sees the retina up to this far ahead of the tip
  command_timeout_s: 0.05             # this long after the newest command's stamp without another the robot holds itself
  status_rate_hz: 10.0                # ROBOT_STATUS rate
  tracking_time_constant_s: 0.01      # joint servo: velocity asked = feed-forward + error / this
  truth_voxel_mm: 0.2                 # voxel edge of the truth grid that measures cleared vitreous
  disturbances:                       # each seeded by `seed`, each off when set to 0
    oct_noise_sd_mm: 0.020            # Gaussian noise on every A-scan distance
    heartbeat_sd_mm: 0.0072           # radial retina motion with the pulse (periodic)
    heartbeat_hz: 1.2
    breathing_sd_mm: 0.0059           # radial retina motion with breathing (periodic)
    breathing_hz: 0.25
    dropout_fraction: 0.01            # long-run share of A-scans lost ...
    dropout_mean_burst_scans: 10.0    # ... in bursts of this mean length
    spurious_fraction: 0.001          # share of A-scans that report a wrong distance
    patient_movement:                 # rigid shifts of the eye (the preset may add its own)
      shifts: 0                       # number of scheduled shifts listed below
      shift_start_s: []               # robot time each starts [s]
      shift_duration_s: []            # 0: a step; > 0: a smooth drift over this long [s]
      shift_offset_mm: []             # x y z displacement of each, RCM frame [mm]
      random_per_minute: 0.0          # random shifts (0: none) ...
      random_min_mm: 0.05             # ... of a size uniform in [min, max]
      random_max_mm: 0.5
      random_drift_fraction: 0.5      # share of random shifts that are slow drifts
      random_drift_duration_s: 5.0
      random_max_offset_mm: 1.0       # random shifts keep the total displacement within this

mapper:
  degree: 2                           # B-spline degree (2 = quadratic, C1)
  knot_spacing_mm: 1.0                # knot spacing on the retina
  publish_rate_hz: 20.0               # RETINA_MODEL and MAPPER_STATUS rate, on robot time
  unchanged_model_rate_hz: 4.0        # RETINA_MODEL rate while no scan changes it (a keep-alive: its period must be below 0.8 x supervisor.model_timeout_s)
  measurement_sigma_mm: 0.0221        # A-scan noise: sensor + heartbeat + breathing (R = 0.000488 mm^2)
  process_noise_mm2_per_s: 0.0        # q of eq. 23 per control point; > 0 selects the dense covariance form
  batch_capacity: 64                  # control points a batch of scans may touch before it is folded
  max_dense_control_points: 2500      # largest model the covariance form accepts (8 N^2 bytes)
  prior: anatomical                   # paper (diagonal, no anatomy) | anatomical (population of globes)
  paper_prior_radius_mm: 10.74        # the paper's prior: mean R, band covering [0, 2R] on every ray
  gate_sigma: 5.0                     # innovation gate: reject a scan with |e| / sqrt(S) above this
  confirm_distance_mm: 0.15           # a scan is used once another lands this close to its retina point ...
  confirm_window_s: 0.02              # ... within this long (spurious peaks are isolated; 0: no confirmation)
  nis_window_scans: 140               # window of the movement detector (0.2 s at 700 Hz)
  nis_window_max_span_s: 1.0          # the window counts only if its scans span at most this long:
                                      # isolated spurious readings over minutes are not a movement
  nis_cap: 25.0                       # per-scan cap of the NIS in that window (one outlier cannot trip it)
  movement_nis_threshold: 6.0         # window mean NIS above this: patient movement suspected
  movement_reset: true                # after a suspected movement, restart from the prior (its mean, not the current surface) widened by a rigid shift
  movement_shift_sigma_mm: 0.5        # uncertainty of the eye's rigid shift at that reset
  movement_local_sigma_mm: 0.1        # local uncertainty added at that reset
  movement_holdoff_s: 0.5             # no second reset within this long
  censor_out_of_range: false          # use "no retina within range" as "the retina lies beyond": closes the mapping loop (docs/retina_model.md); a whole run takes 1.5-2 times as long
  censor_min_advance_mm: 0.25         # per knot cell, only a free depth this much deeper than the last one used
  anatomical_prior:                   # population of eyes (mean, sd) the prior band covers with no data
    samples: 256                      # eyes drawn (seeded by `seed`) to find the principal modes
    modes: 10                         # principal modes kept as explicit filter states
    horizontal_semi_axis_mm: [10.9, 0.5]  # retina ellipsoid semi-axes [mean, sd]
    vertical_semi_axis_mm: [10.9, 0.5]
    axial_semi_axis_mm: [10.9, 0.9]       # hyperopes ~9.8, high myopes ~12.6
    limbus_radius_mm: [5.9, 0.2]      # the entry point lies on the globe ...
    behind_limbus_mm: [4.0, 0.25]     # ... this far behind the limbus
    wall_thickness_mm: 1.0            # retina to outer sclera
    misalignment_sd_deg: 1.5          # insertion axis vs. toward the globe centre, per axis
    entry_offset_sd_mm: 0.15          # the entry point off the ellipsoid (local shape there)
    mode_inflation: 1.2               # safety factor on the population's spread
    near_local_sigma_mm: 0.40         # local departures where the retina is near the entry (0.15 let the bound pass the truth beside the entry once readings arrived)
    far_local_sigma_mm: 0.55          # ... and on the far wall (fovea, optic disc, staphyloma)
    near_range_mm: 8.0                # nominal range below which the near sigma applies ...
    far_range_mm: 16.0                # ... and above which the far sigma applies
  representation:                     # anatomy the spline must honour; its worst fit error widens the band
    fovea_depth_mm: 0.25              # the paper's foveal pit: 0.25 mm deep ...
    fovea_radius_mm: 1.3              # ... from its centre to its rim (1.2-1.5 mm)
    disc_radius_mm: 0.9               # optic disc radius
    disc_rim_height_mm: 0.1           # neuroretinal rim toward the vitreous
    cup_radius_mm: 0.35               # optic cup radius ...
    cup_depth_mm: 0.4                 # ... and depth
    deviation_amplitude_mm: 0.41      # smooth departures from the ellipsoid ...
    deviation_spacing_mm: 4.0         # ... on a lattice this coarse
    margin: 1.25                      # factor on the least-squares fit error (the filter's fit is not uniform)

planner:                              # the clearing path (docs/planner.md)
  design_slack_mm: 0.02               # lines are designed for the cleaning radius less this
  layer_spacing_mm: 1.4               # layers (shells of constant depth) at most this far apart
  design_sample_mm: 0.05              # sampling of the meridian section for the line design
  headings: 128                       # rays per outer line (root finding on the spline)
  boundary_slack_mm: 0.10             # outer lines this much inside what the safety check needs: room to brake at speed
  lens_clearance_mm: 0.05             # lines keep this much farther from the lens than the shaft check needs
  turn_clearance_mm: 0.9              # arcs stop this far from the lens cone to turn back
  lane_change_mm: 4.0                 # length of the join between complete rings
  corner_trim_mm: 0.5                 # corners of a layer's outer loop are rounded from this far
  path_step_mm: 0.2                   # spacing of the geometric path's points
  horizon_s: 7.5                      # length of each published trajectory
  waypoint_period_s: 0.05             # time between its waypoints
  refresh_s: 5.0                      # the continuation is published when less than this is left
  splice_lead_s: 0.3                  # a new trajectory takes over this far ahead of now
                                      # (one from rest holds for supervisor.trajectory_max_age_s)
  republish_interval_s: 0.1           # at most one trajectory per this (and per confirmation)
  replan_interval_s: 0.5              # at most one re-plan per this; newer models wait for it
  threads: 2                          # threads a plan and its check's mesh run on (the same plans for any count)
  near_layers: 2                      # layers re-planned exactly on every model
  refresh_layers_per_model: 1         # the other layers refreshed per model, in turn
  redesign_depth_change_mm: 0.7       # ... or designed afresh once the deepest feasible depth has moved this far
  status_rate_hz: 10.0                # PLANNER_STATUS rate
  coverage_rate_hz: 2.0               # COVERAGE rate
  checkpoint_spacing_mm: 1.0          # coverage grid spacing (1 mm^3 checkpoints)
  max_remaining_listed: 3000          # COVERAGE lists at most this many remaining checkpoints
  tour:                               # cleanup tour of what the layers missed
    planner: rrtconnect               # OMPL planner for blocked transfers: rrtconnect, or prm (not deterministic)
    planner_iterations: 4000          # iteration budget per transfer plan (deterministic, no time limit)
    simplify_iterations: 200          # shortcutting budget per transfer path
    state_step_mm: 0.1                # motion validation step (tip travel)
    max_checkpoints: 400              # the tour visits at most this many checkpoints (1-5000: its costs are a dense matrix)
    acs_ants: 10                      # ant colony size
    acs_iterations: 300               # ant colony iteration budget
    acs_q0: 0.9                       # probability of the greedy choice
    acs_beta: 2.0                     # weight of the heuristic 1/cost
    acs_rho: 0.1                      # global evaporation
    acs_xi: 0.1                       # local evaporation
    acs_candidates: 15                # candidate list size

supervisor:                           # every time below is robot time
  status_rate_hz: 10.0                # SUPERVISOR_STATUS rate (and at once on every state change)
  check:                              # the safety check the supervisor and the planner share
    mesh_subdivision: 2               # bound-surface mesh cells per knot interval along each axis
    path_step_mm: 0.05                # longest tip travel between two checked samples of a path
    trocar_tolerance_mm: 0.000001     # a tip this far inside the trocar's end still counts as out
  mesh_threads: 2                     # threads that build each new model's mesh (the same mesh for any count)
  state_timeout_s: 0.02               # no ROBOT_STATE for this long: HOLD (the robot holds itself too)
  state_max_latency_s: 0.005          # a state older than this when handled is not answered
  model_timeout_s: 0.5                # no RETINA_MODEL for this long: HOLD
  oct_timeout_s: 0.1                  # no OCT_SCAN for this long: HOLD
  trajectory_max_age_s: 0.5           # a TRAJECTORY planned longer ago than this is rejected
  splice_position_tolerance: 0.002    # rad or mm: a new trajectory must start at the current setpoint
  splice_velocity_tolerance: 0.05     # rad/s or mm/s, likewise
  stop_deceleration_fraction: 0.5     # controlled stops decelerate at this fraction of URDF limits
  retract_depth_mm: 4.0               # RETRACT withdraws the tip along its axis to this depth
  retract_speed_mm_s: 2.0             # speed of that withdrawal
  movement_clear_s: 0.5               # after patient movement: resume once none is reported this long
  operator_max_age_s: 2.0             # an OPERATOR request must answer a status at most this old
  oct_guard_sigma_mm: 0.1             # advancing where sigma exceeds this needs a fresh OCT reading
  oct_guard_max_age_s: 0.1            # how fresh that reading must be (travel since is accounted)
  oct_guard_max_angle_rad: 0.02       # how closely it must look along the instrument's direction
  oct_guard_max_obliquity_rad: 1.0    # wall tilt from facing the axis that the guard allows for
