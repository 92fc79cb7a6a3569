#pragma once
// mapper: turns OCT A-scans into the retina model and publishes it (docs/retina_model.md,
// docs/messages.md).
//
// Consumes OCT_SCAN. Each scan's joint pose gives the OCT frame through the robot's forward
// kinematics; the retina point it saw is p = o + s a (origin o, axis a, distance s), which the
// model sees as the range r = |p| along the direction angles of p. The RetinaMapper does the
// rest. MAPPER_STATUS goes out at publish_rate_hz on robot time from the first OCT_SCAN on,
// and RETINA_MODEL with it whenever the model has changed since the last one (the first carries
// the prior alone); an unchanged model goes out again at unchanged_model_rate_hz only, as a
// keep-alive (never less often): each is ~400 kB of multicast that every process on the group
// receives.

#include <lcm/lcm-cpp.hpp>

#include <array>
#include <cstdint>
#include <memory>

#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/retina_mapper.hpp"
#include "vitreo/mapper/scan_confirmer.hpp"
#include "vitreo/mapper_status_t.hpp"
#include "vitreo/oct_scan_t.hpp"
#include "vitreo/retina_model_t.hpp"

namespace vitreo {

/// Fixed-size histogram of durations (log-spaced bins, 0.1 us to 1 s) for percentiles without
/// allocation in the loop.
class DurationHistogram {
 public:
  void add(double microseconds);
  double percentile_us(double p) const;  // 0 if empty
  int64_t count() const { return count_; }

 private:
  static constexpr int kBins = 280;  // 40 per decade
  std::array<int64_t, kBins> bins_{};
  int64_t count_ = 0;
};

class MapperNode {
 public:
  MapperNode(lcm::LCM* lcm, const SystemConfig& config, const RobotModel& robot);

  const NodeIo& io() const { return io_; }
  int64_t models_published() const { return model_seq_; }
  const RetinaMapper& mapper() const { return *mapper_; }
  /// In-range scans never corroborated by a neighbour (not used: likely spurious peaks).
  int64_t scans_unconfirmed() const { return confirmer_.unconfirmed(); }

 private:
  Reason on_scan(const vitreo::oct_scan_t& scan);
  /// The OCT frame at the scan's joint pose (forward kinematics).
  Eigen::Isometry3d oct_pose_of(const vitreo::oct_scan_t& scan) const;
  /// Publishes at the scan time utime for the publication tick tick_us (<= utime).
  void publish(int64_t utime, int64_t tick_us);
  /// Changes whenever the model does: scans used or censored, movement resets.
  int64_t model_version() const;

  NodeIo io_;
  SystemConfig config_;
  RobotModel robot_;  // a copy: callers need not keep theirs alive
  std::unique_ptr<RetinaMapper> mapper_;
  mapper::ScanConfirmer confirmer_;
  int64_t publish_period_us_, unchanged_period_us_;
  int64_t first_utime_ = -1;
  int64_t next_publish_us_ = -1;
  int64_t next_unchanged_us_ = -1;  // when an unchanged model is due again
  int64_t published_version_ = -1;  // model_version() of the last RETINA_MODEL
  int64_t model_seq_ = 0, status_seq_ = 0;
  int64_t last_scan_seq_ = -1;
  int64_t last_scan_utime_ = 0;
  // Scans stamped too far after the last one, in a row, each close after the one before: a
  // jump is taken at the kResyncAfter-th (a lone forged stamp never is).
  int ahead_in_a_row_ = 0;
  int64_t ahead_utime_ = 0;
  double last_publish_ms_ = 0.0;
  DurationHistogram update_times_;
  vitreo::retina_model_t model_msg_{};
  vitreo::mapper_status_t status_msg_{};
};

/// The (phi, psi) domain of the model: every direction the robot's joint limits allow.
SplineGrid reachable_grid(const SystemConfig& config, const RobotModel& robot);

}  // namespace vitreo
