#include "vitreo/planner/coverage_grid.hpp"

#include <algorithm>
#include <cmath>

namespace vitreo::planner {

CoverageGrid CoverageGrid::for_procedure(const SystemConfig& config, const RobotModel& robot) {
  const double reach = robot.limits(kInsertion).upper;
  const double side = std::min(reach, 1.3 * config.procedure.nominal_globe_radius_mm);
  return CoverageGrid(config.planner.checkpoint_spacing_mm, config.procedure.cleaning_radius_mm,
                      Eigen::Vector3d(-side, -side, 0.0), Eigen::Vector3d(side, side, reach));
}

CoverageGrid::CoverageGrid(double spacing, double radius, const Eigen::Vector3d& lo,
                           const Eigen::Vector3d& hi)
    : spacing_(spacing), radius_(radius), lo_(lo) {
  for (int k = 0; k < 3; ++k) {
    dims_[k] = std::max(1, static_cast<int>(std::floor((hi[k] - lo[k]) / spacing)) + 1);
  }
  const size_t n = static_cast<size_t>(dims_[0]) * dims_[1] * dims_[2];
  points_.resize(n);
  targets_.assign(n, Eigen::Vector3d::Zero());
  flags_.assign(n, 0);
  for (int i = 0; i < dims_[0]; ++i) {
    for (int j = 0; j < dims_[1]; ++j) {
      for (int k = 0; k < dims_[2]; ++k) {
        points_[index(i, j, k)] = lo + spacing * Eigen::Vector3d(i, j, k);
      }
    }
  }
}

int CoverageGrid::classify(const CoveragePlanner& planner, int budget, const TargetCheck& confirm) {
  const ModelGeometry* g = planner.geometry();
  if (!g) return 0;
  const Eigen::Vector3d c = planner.frame().centre;
  int done = 0;
  while (done < budget) {
    if (cursor_ >= points_.size()) {
      cursor_ = 0;
      ++passes_;
      if (done > 0) break;
    }
    const size_t i = cursor_++;
    const Eigen::Vector3d& p = points_[i];
    uint8_t f = static_cast<uint8_t>((flags_[i] & (kCleared | kMissedByTour)) | kClassified);
    // Cheap rejection: outside the bound surface altogether.
    if (p.norm() > 1e-9 && g->cover.inside(p) && g->cover.clearance_mm(p, 1.0) >= 0.0) {
      f |= kInside;
      // Probes: the point, then towards c's axis and along the axes, within the tour's reach.
      const double reach = kTourReachFraction * radius_;
      Eigen::Vector3d axial = p - p.dot(c) * c;  // from the axis to p
      const Eigen::Vector3d towards =
          axial.norm() > 1e-9 ? Eigen::Vector3d(-axial.normalized()) : Eigen::Vector3d::UnitX();
      const Eigen::Vector3d probes[] = {
          p,
          p + reach * towards,
          p + 0.5 * reach * towards,
          p + reach * c,
          p - reach * c,
          p + reach * Eigen::Vector3d::UnitX(),
          p - reach * Eigen::Vector3d::UnitX(),
          p + reach * Eigen::Vector3d::UnitY(),
          p - reach * Eigen::Vector3d::UnitY(),
      };
      for (const Eigen::Vector3d& q : probes) {
        if (planner.tip_allowed(q) && (!confirm || confirm(q))) {
          f |= kReachable;
          targets_[i] = q;
          break;
        }
      }
    }
    flags_[i] = f;
    ++done;
  }
  return done;
}

void CoverageGrid::sweep(const Eigen::Vector3d& tip) {
  const double r2 = radius_ * radius_;
  int lo[3], hi[3];
  for (int k = 0; k < 3; ++k) {
    lo[k] = std::max(0, static_cast<int>(std::ceil((tip[k] - radius_ - lo_[k]) / spacing_)));
    hi[k] = std::min(dims_[k] - 1,
                     static_cast<int>(std::floor((tip[k] + radius_ - lo_[k]) / spacing_)));
  }
  for (int i = lo[0]; i <= hi[0]; ++i) {
    for (int j = lo[1]; j <= hi[1]; ++j) {
      for (int k = lo[2]; k <= hi[2]; ++k) {
        const size_t n = index(i, j, k);
        if ((points_[n] - tip).squaredNorm() <= r2) flags_[n] |= kCleared;
      }
    }
  }
}

int CoverageGrid::mark_missed_by_tour() {
  int missed = 0;
  for (uint8_t& f : flags_) {
    if (offered(f)) {
      f = static_cast<uint8_t>(f | kMissedByTour);
      ++missed;
    }
  }
  return missed;
}

CoverageCounts CoverageGrid::counts() const {
  CoverageCounts c;
  for (uint8_t f : flags_) {
    if (!(f & kInside)) continue;
    ++c.total;
    if (f & kCleared) {
      ++c.cleared;
    } else if (offered(f)) {
      ++c.not_yet_reached;
    } else {
      ++c.unreachable;
      if (f & kMissedByTour) ++c.missed_by_tour;
    }
  }
  return c;
}

void CoverageGrid::remaining(std::vector<Eigen::Vector3d>* points,
                             std::vector<Eigen::Vector3d>* targets) const {
  points->clear();
  if (targets) targets->clear();
  for (size_t i = 0; i < flags_.size(); ++i) {
    if (offered(flags_[i])) {
      points->push_back(points_[i]);
      if (targets) targets->push_back(targets_[i]);
    }
  }
}

}  // namespace vitreo::planner
