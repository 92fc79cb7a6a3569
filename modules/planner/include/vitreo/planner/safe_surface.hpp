#pragma once
// The planner's exact geometry of the safe surface (docs/planner.md, docs/supervisor.md).
//
// The bound surface is S(phi, psi) = r_lb(phi, psi) d(phi, psi) with the one-sided lower
// confidence bound r_lb = r_hat - k sigma of the retina model, over the model's (phi, psi)
// domain. Beyond the domain nothing is modelled, so the surface is closed by the fan of
// segments from the entry point to the domain's boundary curve (as the shared safety check
// closes its mesh). The tip centre is safe from the wall where its Euclidean distance to
// S u fan, on the inner side, is at least the margin m = safety margin + instrument radius:
//   clearance(p) = signed distance(p, S u fan) - m   (>= 0: safe).
// The signed distance is 1-Lipschitz, which the root finders use to step along rays without
// missing a crossing (sphere tracing).
//
// Derivatives of r_lb: with q = sigma^2 = h P h^T + rep (h the basis row, P the patch block of
// the covariance), sigma_u = q_u / (2 sigma), sigma_uv = q_uv / (2 sigma) - q_u q_v / (4 sigma^3),
// q_u = 2 h_u P h^T, q_uv = 2 (h_uv P h^T + h_u P h_v^T). The patch blocks of P are gathered
// from the band once per model.
//
// The closest point on S is found by a projected Newton iteration on
// f(u) = |S(u) - p|^2 / 2 over the domain box, started at p's own direction and at the nearest
// of a cloud of surface samples (half a knot apart, in a bucket grid), so that a bumpy bound
// (sigma varies with the data) does not trap it in a far local minimum; the fan by a scan and
// golden-section refinement along each edge of the domain.

#include <Eigen/Core>
#include <atomic>
#include <limits>
#include <memory>
#include <mutex>
#include <vector>

#include "vitreo/core/retina_model.hpp"

namespace vitreo::planner {

/// r_lb and its derivatives with respect to (phi, psi) [mm, mm/rad, mm/rad^2].
struct BoundSample {
  double r = 0.0;
  double r_phi = 0.0, r_psi = 0.0;
  double r_phi_phi = 0.0, r_phi_psi = 0.0, r_psi_psi = 0.0;
};

/// Closest point of the bound surface (or its closing fan) to a query point.
struct ClosestPoint {
  double distance_mm = 0.0;  // unsigned Euclidean distance
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  double phi = 0.0, psi = 0.0;  // surface parameters of the closest point (of the fan's edge point)
  bool on_fan = false;
  // As a hint: only a start; the search is still global (the nearest seed's basin is tried).
  bool start_only = false;
};

/// A lower bound of |r d(phi, psi) - p|^2 over every real r, from the angles alone (no
/// trigonometry): the closest-point search rejects a line-search trial with it unsampled.
class LineDistanceBound {
 public:
  explicit LineDistanceBound(const Eigen::Vector3d& p);
  double squared_at_least_mm2(double phi, double psi) const;
  /// True if every point of the line is farther from p than sqrt(distance2_mm2).
  bool beyond(double phi, double psi, double distance2_mm2) const;

 private:
  double phi_ = 0.0, psi_ = 0.0, cos_phi_ = 0.0, norm2_ = 0.0;  // of p
};

class SafeSurface {
 public:
  /// k_sigma: multiplier of sigma for the one-sided bound; margin_mm: safety margin plus the
  /// instrument radius (the tip sphere's centre keeps this from S).
  SafeSurface(const RetinaModel& model, double k_sigma, double margin_mm);

  /// The same surface with another margin (shares everything else).
  SafeSurface with_margin(double margin_mm) const { return SafeSurface(d_, margin_mm); }

  const RetinaModel& model() const { return d_->model; }
  const SplineGrid& grid() const { return d_->model.grid(); }
  double k_sigma() const { return d_->k_sigma; }
  double margin_mm() const { return margin_; }

  /// r_lb at (phi, psi), clamped into the domain, and with derivatives.
  double bound_radius_mm(double phi, double psi) const;
  BoundSample bound_sample(double phi, double psi) const;
  /// bound_sample(phi, psi).r, without the derivatives.
  double bound_value(double phi, double psi) const;
  /// S(u) and its first derivatives.
  void surface_point(double phi, double psi, Eigen::Vector3d* s, Eigen::Vector3d* s_phi,
                     Eigen::Vector3d* s_psi) const;

  /// True if p's direction is inside the domain and |p| < r_lb along it.
  bool inside(const Eigen::Vector3d& p) const;
  /// Closest point on S (domain box) only, from a start parameter (NaN: p's direction).
  ClosestPoint closest_on_surface(const Eigen::Vector3d& p, double phi0, double psi0) const;
  /// Closest point on S u fan. With a cap, the search stops once everything is known to be at
  /// least cap_mm away: then distance_mm is only a lower bound >= cap_mm (and the point is
  /// unspecified). Far points are much cheaper that way.
  /// `hint` (optional, in/out): the closest surface point of a nearby earlier query. If it
  /// holds one, only that basin is searched (fast, local: for stepping along a ray, verified
  /// by a query without hint at the end); it is updated with the result.
  ClosestPoint closest(const Eigen::Vector3d& p,
                       double cap_mm = std::numeric_limits<double>::infinity(),
                       ClosestPoint* hint = nullptr) const;
  /// Signed distance to S u fan, positive inside (magnitude a lower bound >= cap_mm if it
  /// exceeds cap_mm).
  double signed_distance_mm(const Eigen::Vector3d& p,
                            double cap_mm = std::numeric_limits<double>::infinity(),
                            ClosestPoint* hint = nullptr) const;
  /// signed_distance - margin: >= 0 where the tip centre is clear of the wall. Exact below
  /// cap_mm of clearance magnitude, else a value of the right sign at least cap_mm from 0.
  /// `gradient` (optional): the gradient of the signed distance at p (unit; zero if unknown,
  /// i.e. beyond the cap).
  double clearance_mm(const Eigen::Vector3d& p,
                      double cap_mm = std::numeric_limits<double>::infinity(),
                      ClosestPoint* hint = nullptr, Eigen::Vector3d* gradient = nullptr) const;
  /// Largest distance from a point of S to its nearest seed sample [mm].
  double seed_cover_mm() const {
    ensure_seeds();
    return d_->seed_cover_mm;
  }

 private:
  // The knot cell's mean and variance as polynomials in its (t_phi, t_psi): (d+1)^2 then
  // (2d+1)^2 monomial coefficients, built on first use, as are the closing fan and the seeds;
  // each once, whichever thread asks first (a layer's rays are found on several threads).
  const double* cell_polynomials(int cell) const;
  void build_cell_polynomials(int cell, double* out) const;
  /// The polynomials of the cell holding (phi, psi), and where in it (phi, psi) lies.
  const double* polynomials_at(double phi, double psi, PatchLocation* at) const;
  /// The variance the bound uses: a polynomial's value, the representation variance added.
  double bound_variance(double polynomial_variance) const;
  // Fan of the domain edge: dense samples of the edge curve, 4 edges in order.
  struct FanEdge {
    std::vector<Eigen::Vector3d> points;  // C(s_i)
    std::vector<double> params;           // the varying parameter s_i
    bool varies_psi = true;               // edge at fixed phi (varying psi) or fixed psi
    double fixed = 0.0;                   // the fixed parameter
    // Per block of consecutive points: the farthest of its points from its middle one.
    std::vector<double> block_reach;
  };
  // Seeds: samples of S with their parameters, bucketed on a cubic grid.
  struct Seed {
    Eigen::Vector3d point;
    double phi, psi;
  };
  /// Nearest seed within radius_mm of p, or null (then no seed is that close). The seeds must
  /// be built (ensure_seeds: closest() does, as it reads their cover first).
  const Seed* nearest_seed(const Eigen::Vector3d& p, double radius_mm) const;
  double edge_angle_lower_bound(const FanEdge& edge, const Eigen::Vector3d& dir) const;
  void fan_closest(const Eigen::Vector3d& p, ClosestPoint* best) const;

  // Everything but the margin, shared by copies (with_margin).
  struct Data {
    explicit Data(const RetinaModel& m) : model(m) {}
    RetinaModel model;
    double k_sigma = 0.0;
    int mean_side = 0, var_side = 0, poly_stride = 0;
    double basis[4][4] = {};    // monomial coefficients of the uniform basis functions
    std::vector<double> polys;  // per cell: see cell_polynomials
    // Per cell: kCellEmpty, kCellBuilding (by one thread) or kCellReady.
    std::unique_ptr<std::atomic<unsigned char>[]> poly_state;
    std::vector<FanEdge> fan;
    std::vector<Seed> seeds;
    std::once_flag fan_once, seeds_once;  // both built on first use
    std::vector<int> bucket_start;        // CSR over buckets into seed_order
    std::vector<int> seed_order;
    Eigen::Vector3d bucket_origin = Eigen::Vector3d::Zero();
    double bucket_size_mm = 1.0;
    int buckets[3] = {1, 1, 1};
    double seed_cover_mm = 0.0;
  };
  SafeSurface(std::shared_ptr<Data> data, double margin) : d_(std::move(data)), margin_(margin) {}
  void build_fan(Data* d) const;
  void build_seeds(Data* d) const;
  void ensure_fan() const;
  void ensure_seeds() const;
  /// bound_radius_mm for one-off samples (seeds, fan edges): from the model directly.
  double sampled_bound_mm(double phi, double psi) const;

  std::shared_ptr<Data> d_;
  double margin_;
};

}  // namespace vitreo::planner
