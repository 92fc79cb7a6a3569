#pragma once
// The forward-looking OCT at the instrument tip: a ray cast from the OCT frame along its axis
// against the true, moving retina, with the sensor's disturbances: Gaussian noise, bursts of
// lost A-scans (a two-state Markov chain with the configured long-run loss and mean burst
// length) and spurious peaks (a uniformly random distance within range). Each disturbance
// draws from its own seeded stream, one draw per A-scan whatever the outcome, so changing one
// disturbance leaves the others' sequences unchanged.

#include <Eigen/Core>
#include <cstdint>

#include "vitreo/core/config/robot_sim_config.hpp"
#include "vitreo/robot_sim/eye_model.hpp"
#include "vitreo/robot_sim/random.hpp"

namespace vitreo::robot_sim {

struct OctReading {
  bool delivered = true;  // false: lost (a dropout); nothing is published
  bool in_range = false;  // the reported reading
  double distance_mm = 0.0;
  bool spurious = false;       // the reading is a spurious peak
  bool true_in_range = false;  // the noiseless truth
  double true_distance_mm = 0.0;
};

class OctSensor {
 public:
  OctSensor(const RobotSimConfig& config, uint64_t seed);

  /// One A-scan from origin along axis (RCM frame, axis unit) with the eye at pose. clear_mm:
  /// a radius about the origin known to be inside the retina (speeds the ray cast; 0: none).
  OctReading scan(const EyeModel& eye, const Eigen::Vector3d& origin_rcm,
                  const Eigen::Vector3d& axis_rcm, const EyePose& pose, double clear_mm = 0.0);

  /// An A-scan due while the simulator's loop was stalled, never taken: its draws are made (and
  /// the dropout burst goes on) so that every later scan reads as it would have, but nothing is
  /// cast or counted.
  void skip();

  double range_mm() const { return range_mm_; }
  int64_t scans() const { return scans_; }
  int64_t dropped() const { return dropped_; }
  int64_t spurious() const { return spurious_; }

 private:
  double range_mm_;
  double noise_sd_mm_;
  double enter_dropout_, leave_dropout_;  // per-scan transition probabilities
  double spurious_fraction_;
  // One A-scan's draws, one from each stream whatever the scan comes to, and the dropout burst
  // stepped: scan() and skip() alike, so the streams stay where ticking would leave them.
  struct Draws {
    double noise_mm, u_spurious, u_value;
  };
  Draws draw();

  bool in_dropout_ = false;
  Rng noise_rng_, dropout_rng_, spurious_rng_;
  int64_t scans_ = 0, dropped_ = 0, spurious_ = 0;
};

}  // namespace vitreo::robot_sim
