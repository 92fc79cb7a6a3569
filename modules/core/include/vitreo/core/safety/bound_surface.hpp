#pragma once
// The safety surface of one retina model: the one-sided lower confidence bound
//   r_lb(phi, psi) = r_hat(phi, psi) - k sigma(phi, psi),   S(phi, psi) = r_lb d(phi, psi),
// meshed, with a distance query that never reports more than the true Euclidean distance to S.
//
// Mesh. Vertices lie on S at a regular (phi, psi) grid, `subdivision` mesh cells per knot
// interval along each axis, two triangles per cell. The domain boundary is closed by a wall of
// triangles from the entry point to the boundary vertices, so that no point of the reachable
// directions is farther from the mesh than from the unmodelled retina beyond the domain.
//
// Ripples. sigma of a prior-like covariance ripples within each knot interval (h P h^T dips
// between control points), and k sigma makes that a ripple of the bound itself, too fine for the
// mesh. So the mesh is not drawn through S but through a surface S~ that lies on S or closer
// to the entry point along every ray: r~ = r_hat - k sigma~, where sigma~ is, on each triangle,
// the linear interpolant of sigma-bar at its vertices, and sigma-bar at a vertex is the largest
// upper bound of sigma over the mesh cells around it (Bernstein coefficients of the polynomial
// q = sigma^2 = h P h^T + rep on the cell). Since sigma~ >= sigma, r~ <= r_lb: a point below S~
// (closer to the entry) is separated from S by S~ and the wall, so its distance to S is at
// least its distance to S~.
//
// Chords. A triangle is the linear interpolant L S~ of S~ over its (phi, psi) triangle. For any
// x in a parameter triangle with circumradius R (Taylor at x, the gradient terms cancel):
//   |S~(x) - L S~(x)| <= 1/2 R^2 max |D^2 S~[e, e]|   over the triangle and unit directions e,
// and with |d| = 1, |d_e| <= 1, |d_ee| <= min(2, 1 + 1.618 |sin phi|) (d of geometry.hpp) and
// sigma~ linear on the triangle,
//   |D^2 S~[e, e]| <= |r_hat_ee| + 2 (|r_hat_e| + k |sigma~_e|) + |d_ee| r~,
// with the mean's bounds proven from its control points (convex hull of the derivative
// splines). Where r~ may reach 0 on a cell (the bound touches the entry point) a cruder bound
// holds: the surface point and its chord point both lie within the cell's range of radii.
// Each triangle carries its bound e_T, and the query returns  min over triangles
// (|p - T| - e_T),  which is <= the distance from p to S~, hence to S, for every p below S~;
// points on or beyond S~ are reported on the wrong side (a negative clearance).
//
// Query (FCL). The cells, in blocks of 2 x 2, and the wall triangles are the leaves of an FCL
// BVHModel<RSS>; the distance is FCL's depth-first traversal (fcl::detail::distance, nearest
// child first) with this surface's own node tests:
//   leaf:  min over its triangles T of (|p - T| - e_T), |p - T| the exact point-triangle distance
//          (robust for the zero-area triangles where r~ is clamped at the entry point); for a
//          ray-hull cell, the hull's distance less its slack;
//   node:  FCL's RSS distance from p to the node's BV less E_n, the largest e_T below the node.
// A node is skipped when its test is >= the best leaf value so far. That loses nothing: its BV
// (padded by 1e-9 mm against rounding) contains every triangle and hull below it, so each of
// them has |p - T| - e_T >= dist(p, BV) - E_n >= best; a visited leaf reports at most its own
// bound (exactly it, except inside a hull's cone, where it reports -slack). Hence the result is
// at most the smallest of these bounds over all leaves (capped), which is <= the distance to S~
// as shown above; the tests find it equal to exhaustive_distance_mm and to brute force.
// The hierarchy: leaves in Morton order, split where the Morton codes of a node's first and last
// leaf first differ (a custom FCL splitter; FCL's build fits nothing), so that every node is a
// rectangle of blocks; then each node's RSS is fitted, children first, to the exact extents of
// its block's vertices (and ray-hull points) along axes from the block's corners. No eigen-
// decomposition: FCL's own build and refit (BVHModel::endModel, endUpdateModel) take 25-90 ms on
// this mesh, this 1-3 ms. The splits depend only on the mesh's layout, so a surface built after
// one of the same layout copies its hierarchy and fits only the boxes. The query does not
// allocate: the traversal node lives on the stack.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "vitreo/core/retina_model.hpp"

namespace vitreo::safety {

struct BoundSurfaceOptions {
  int subdivision = 2;       // mesh cells per knot interval along each axis, >= 1
  bool close_domain = true;  // add the wall along the domain boundary
  int threads = 1;           // threads that build it (parallel_for: the same surface for any), >= 1
};

/// Result of a distance query.
struct SurfaceDistance {
  double distance_mm = 0.0;      // lower bound of the distance from the point to S (>= 0)
  bool safe_side = false;        // the point's direction is in the domain and |p| < r_lb there
  double bound_radius_mm = 0.0;  // r_lb along the point's direction (0 outside the domain)
};

class BoundSurface {
 public:
  /// k_sigma: multiplier of sigma (sigma_multiplier(confidence, kOneSided) for the safety bound).
  /// `earlier`: a surface of an earlier model, or null. The hierarchy's shape depends only on the
  /// mesh's layout, so where the layout is the same its shape is copied and only the boxes are
  /// fitted (the same surface and answers, for about a tenth less work).
  /// Throws std::invalid_argument if the options are invalid.
  BoundSurface(const RetinaModel& model, double k_sigma, const BoundSurfaceOptions& options = {},
               const BoundSurface* earlier = nullptr);
  ~BoundSurface();
  BoundSurface(const BoundSurface&) = delete;
  BoundSurface& operator=(const BoundSurface&) = delete;

  /// Conservative distance from p (RCM frame, mm) to S, and on which side of S p lies. The
  /// distance saturates at cap_mm: a check that needs only "at least c" passes c (plus a little)
  /// and the query visits only the cells within it. Real-time safe: no allocation, no lock.
  SurfaceDistance distance(const Eigen::Vector3d& p,
                           double cap_mm = std::numeric_limits<double>::infinity()) const;

  /// The distance() bound without the hierarchy or a cap: every cell and wall triangle visited
  /// (O(n), for tests of the hierarchy).
  double exhaustive_distance_mm(const Eigen::Vector3d& p) const;

  /// Signed conservative clearance of a sphere of radius_mm at p: distance - radius on the safe
  /// side, -(distance + radius) beyond S or outside the domain; saturates at cap_mm.
  /// Real-time safe.
  double sphere_clearance_mm(const Eigen::Vector3d& p, double radius_mm,
                             double cap_mm = std::numeric_limits<double>::infinity()) const;

  /// r_lb exactly (from the model, not the mesh), clamped at 0.
  double bound_radius_mm(double phi, double psi) const;
  /// r~ of the meshed surface (<= r_lb), clamped at 0: the side test uses it.
  double mesh_radius_mm(double phi, double psi) const;
  bool in_domain(double phi, double psi) const;
  double sigma_mm(double phi, double psi) const;

  /// Largest and mean chord bound e_T over the surface triangles [mm].
  double max_chord_error_mm() const;
  double mean_chord_error_mm() const;

  /// The mesh (vertices in mm, triangles as vertex index triples, surface then wall), for
  /// cross-checks against FCL and for display.
  const std::vector<Eigen::Vector3d>& vertices() const;
  const std::vector<Eigen::Vector3i>& triangles() const;
  /// Chord bound of each triangle, in the order of triangles() (0 for the wall).
  const std::vector<double>& triangle_chord_errors() const;

  const RetinaModel& model() const;
  double k_sigma() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace vitreo::safety
