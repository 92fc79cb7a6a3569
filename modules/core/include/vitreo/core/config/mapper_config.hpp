#pragma once
// Configuration of the mapper node (the `mapper` section). docs/retina_model.md explains every
// number; the defaults here equal config/default.yaml.

#include <array>
#include <string>

#include "vitreo/core/config.hpp"

namespace vitreo {

/// The population of eyes the anatomical prior describes (mean and standard deviation of each
/// quantity), plus the local departures from an ellipsoid that it must also cover.
struct AnatomicalPriorConfig {
  int samples = 256;  // eyes drawn from the population to find its principal modes
  int modes = 10;     // principal modes kept as explicit states (the rest goes to the diagonal)
  std::array<double, 2> horizontal_semi_axis_mm{10.9, 0.5};  // retina ellipsoid [mean, sd]
  std::array<double, 2> vertical_semi_axis_mm{10.9, 0.5};
  std::array<double, 2> axial_semi_axis_mm{10.9, 0.9};
  std::array<double, 2> limbus_radius_mm{5.9, 0.2};   // places the entry on the globe ...
  std::array<double, 2> behind_limbus_mm{4.0, 0.25};  // ... this far behind the limbus
  double wall_thickness_mm = 1.0;                     // retina to outer sclera
  double misalignment_sd_deg = 1.5;   // insertion axis vs. toward the globe centre, per axis
  double entry_offset_sd_mm = 0.15;   // entry point off the ellipsoid (local shape there)
  double mode_inflation = 1.2;        // safety factor on the population's spread
  double near_local_sigma_mm = 0.40;  // local departures where the retina is near the entry
  double far_local_sigma_mm = 0.55;   // ... and on the far wall (fovea, disc, staphyloma)
  double near_range_mm = 8.0;         // nominal r below which "near" applies ...
  double far_range_mm = 16.0;         // ... and above which "far" applies (smooth in between)

  static AnatomicalPriorConfig from_section(const config::Section& section);
};

/// Anatomy the spline must honour at its knot spacing: the worst approximation error of these
/// features sets the representation variance added to every published variance.
struct RepresentationConfig {
  double fovea_depth_mm = 0.25;          // the paper's pit: 0.25 mm over ...
  double fovea_radius_mm = 1.3;          // ... from the centre to the rim (1.2-1.5 mm)
  double disc_radius_mm = 0.9;           // optic disc
  double disc_rim_height_mm = 0.1;       // neuroretinal rim toward the vitreous
  double cup_radius_mm = 0.35;           // optic cup ...
  double cup_depth_mm = 0.4;             // ... and its depth
  double deviation_amplitude_mm = 0.41;  // smooth departures from the ellipsoid ...
  double deviation_spacing_mm = 4.0;     // ... on a lattice this coarse
  double margin = 1.25;                  // the filter's fit is not the uniform least-squares fit

  static RepresentationConfig from_section(const config::Section& section);
};

struct MapperConfig {
  int degree = 2;                 // B-spline degree: 1, 2 or 3
  double knot_spacing_mm = 1.0;   // on the retina (delta angle = spacing / (2 R))
  double publish_rate_hz = 20.0;  // RETINA_MODEL and MAPPER_STATUS rate, on robot time
  // RETINA_MODEL rate while nothing changes it (no scan used, censored or reset, no process
  // noise): a keep-alive that says the mapper is there. Each model is ~400 kB of multicast.
  double unchanged_model_rate_hz = 4.0;
  double measurement_sigma_mm = 0.0221;  // sensor + heartbeat + breathing (R = sigma^2)
  double process_noise_mm2_per_s = 0.0;  // q of eq. 23; > 0 selects the covariance form
  int batch_capacity = 64;               // control points a batch may touch before a fold
  int max_dense_control_points = 2500;   // limit of the covariance form (8 N^2 bytes)
  std::string prior = "anatomical";      // "paper" or "anatomical"
  double paper_prior_radius_mm = 10.74;  // the paper's prior covers [0, 2 R] on every ray
  double gate_sigma = 5.0;               // reject a scan whose |e| / sqrt(S) exceeds this
  double confirm_distance_mm = 0.15;     // a scan is used once a neighbour lands this close ...
  double confirm_window_s = 0.02;        // ... within this long (0: every scan used at once)
  int nis_window_scans = 140;            // window of the movement detector (0.2 s at 700 Hz)
  double nis_window_max_span_s = 1.0;    // only a run of scans this close in time is "sustained"
  double nis_cap = 25.0;                 // per-scan NIS cap inside the window
  double movement_nis_threshold = 6.0;   // window mean above this: movement suspected
  bool movement_reset = true;            // re-initialise the model after a movement
  double movement_shift_sigma_mm = 0.5;  // uncertainty of the eye's shift at a reset
  double movement_local_sigma_mm = 0.1;  // local uncertainty added at a reset
  double movement_holdoff_s = 0.5;       // no second reset within this long
  bool censor_out_of_range = false;      // use "no retina within range" as r > free depth
  double censor_min_advance_mm = 0.25;   // per knot cell, a free depth this much deeper than
                                         // the deepest already used, or it is not used
  AnatomicalPriorConfig anatomical;
  RepresentationConfig representation;

  static MapperConfig from_section(const config::Section& section);
};

}  // namespace vitreo
