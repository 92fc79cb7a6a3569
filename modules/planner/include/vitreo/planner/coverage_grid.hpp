#pragma once
// The coverage grid (docs/planner.md): checkpoints on a cubic lattice (1 mm by default)
// inside the margin surface of the newest model (at least the safety margin from the bound
// surface: what the cleaning sphere must reach). A checkpoint is cleared, for good, when the
// robot's actual tip passes within the cleaning radius of it.
//
// Each checkpoint inside is also classified: reachable if some feasible tip position (wall,
// joint limits, lens cone, trocar) lies within 0.8 r_c of it — the point itself or one of a
// few probes towards the centre direction and along the axes — and unreachable otherwise
// (behind the lens cone, in the trocar zone, or beyond the margin). The probe that worked is
// kept as the tip target of the cleanup tour.
//
// Classification costs a closest-point query per checkpoint, so it runs incrementally: a
// budget of checkpoints per call, in turn. Sweeping is real-time safe (no allocation).

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <vector>

#include "vitreo/planner/coverage_planner.hpp"

namespace vitreo::planner {

/// How close, as a fraction of r_c, a tip target must be to a checkpoint for the cleanup tour
/// to count on sweeping it: the shared check may stop a leg short of a target on the margin
/// (0.19 mm short was seen, which left a checkpoint 0.9 r_c away unswept).
inline constexpr double kTourReachFraction = 0.8;

struct CoverageCounts {
  int total = 0;            // checkpoints inside the margin surface
  int cleared = 0;          // of them, swept
  int not_yet_reached = 0;  // reachable, not swept
  int unreachable = 0;      // not reachable, not swept (missed by the tour included)
  int missed_by_tour = 0;   // of them: reachable, but the cleanup tour did not sweep them
};

class CoverageGrid {
 public:
  /// Lattice of `spacing_mm` over the box [lo, hi] of the RCM frame.
  CoverageGrid(double spacing_mm, double cleaning_radius_mm, const Eigen::Vector3d& lo_mm,
               const Eigen::Vector3d& hi_mm);
  /// The grid the planner keeps: the configured spacing and cleaning radius over a box that
  /// holds the eye (the insertion's reach deep, about 1.3 nominal globe radii to each side).
  static CoverageGrid for_procedure(const SystemConfig& config, const RobotModel& robot);

  /// Tells whether a tip target the planner allows passes a stricter test as well.
  using TargetCheck = std::function<bool(const Eigen::Vector3d&)>;
  /// Classifies up to `budget` checkpoints on the planner's newest model (in turn; a full
  /// pass restarts after the last). Returns how many it classified. A target must also pass
  /// `confirm` if one is given.
  int classify(const CoveragePlanner& planner, int budget, const TargetCheck& confirm = nullptr);
  /// One whole pass over the grid on the planner's newest model (before a cleanup tour,
  /// `confirm` is the tour's own test of a stop: the planner's spline bound and the shared
  /// check's mesh differ by up to ~0.15 mm where sigma changes fast).
  void classify_all(const CoveragePlanner& planner, const TargetCheck& confirm = nullptr) {
    cursor_ = 0;
    classify(planner, static_cast<int>(points_.size()), confirm);
  }
  /// Restarts the classification from the first checkpoint (a new model).
  void restart_classification() { cursor_ = 0; }
  bool classified_once() const { return passes_ > 0; }

  /// Marks every checkpoint within the cleaning radius of the tip as cleared. Real-time safe.
  void sweep(const Eigen::Vector3d& tip_mm);

  /// After the cleanup tour: what it did not sweep (no transfer found, a leg stopped short)
  /// counts as unreachable from now on, and is not offered to another tour. Returns how many.
  int mark_missed_by_tour();

  CoverageCounts counts() const;
  /// Reachable, not cleared: checkpoint positions and their tip targets.
  void remaining(std::vector<Eigen::Vector3d>* points, std::vector<Eigen::Vector3d>* targets) const;

  double spacing_mm() const { return spacing_; }
  size_t size() const { return points_.size(); }
  const Eigen::Vector3d& point(size_t i) const { return points_[i]; }
  bool inside(size_t i) const { return (flags_[i] & kInside) != 0; }
  bool cleared(size_t i) const { return (flags_[i] & kCleared) != 0; }
  bool reachable(size_t i) const { return (flags_[i] & kReachable) != 0; }

 private:
  // kCleared and kMissedByTour persist through classification; the others are re-derived.
  enum : uint8_t { kInside = 1, kReachable = 2, kCleared = 4, kClassified = 8, kMissedByTour = 16 };
  // Reachable and neither swept nor given up by the tour: what a tour is offered.
  static bool offered(uint8_t f) {
    return (f & kInside) && (f & kReachable) && !(f & (kCleared | kMissedByTour));
  }
  size_t index(int i, int j, int k) const {
    return (static_cast<size_t>(i) * dims_[1] + static_cast<size_t>(j)) * dims_[2] +
           static_cast<size_t>(k);
  }

  double spacing_, radius_;
  Eigen::Vector3d lo_;
  int dims_[3];
  std::vector<Eigen::Vector3d> points_;
  std::vector<Eigen::Vector3d> targets_;
  std::vector<uint8_t> flags_;
  size_t cursor_ = 0;
  int passes_ = 0;
};

}  // namespace vitreo::planner
