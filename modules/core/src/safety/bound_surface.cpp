#include "vitreo/core/safety/bound_surface.hpp"

#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/RSS.h>
#include <fcl/narrowphase/detail/traversal/collision_node.h>
#include <fcl/narrowphase/detail/traversal/distance/bvh_shape_distance_traversal_node.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/parallel.hpp"

namespace vitreo::safety {
namespace {

constexpr int kMaxPoly = 2 * kMaxSplineDegree + 1;  // coefficients of a product of two weights
using Poly = std::array<double, kMaxPoly>;          // power basis, index = exponent
using Poly2 = std::array<std::array<double, kMaxPoly>, kMaxPoly>;  // [exp_u][exp_v]

// Power-basis coefficients of the d + 1 uniform basis weights on [0, 1], from their value and
// derivatives at 0 (and the value at 1 for the cubic term).
std::array<Poly, kMaxSplineDegree + 1> weight_polynomials(int degree) {
  std::array<Poly, kMaxSplineDegree + 1> out{};
  const AxisWeights at0 = uniform_basis_weights(degree, 0.0);
  const AxisWeights at1 = uniform_basis_weights(degree, 1.0);
  for (int a = 0; a <= degree; ++a) {
    const auto ua = static_cast<size_t>(a);
    Poly& p = out[ua];
    p[0] = at0.value[ua];
    p[1] = at0.d1[ua];
    p[2] = 0.5 * at0.d2[ua];
    if (degree == 3) p[3] = at1.value[ua] - p[0] - p[1] - p[2];
    if (degree < 2) p[2] = 0.0;
  }
  return out;
}

Poly multiply(const Poly& a, const Poly& b, int degree) {
  Poly out{};
  for (int i = 0; i <= degree; ++i) {
    for (int j = 0; j <= degree; ++j) {
      out[static_cast<size_t>(i + j)] += a[static_cast<size_t>(i)] * b[static_cast<size_t>(j)];
    }
  }
  return out;
}

double binomial(int n, int k) {
  double r = 1.0;
  for (int i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

// Converts a tensor polynomial of degree n in each variable on [0, 1]^2 to its Bernstein
// coefficients and returns their range, which encloses the polynomial's range.
struct Range {
  double lo = 0.0, hi = 0.0;
  double abs_max() const { return std::max(std::abs(lo), std::abs(hi)); }
};

class BernsteinBounds {
 public:
  explicit BernsteinBounds(int n) : n_(n) {
    for (int k = 0; k <= n; ++k) {
      for (int j = 0; j <= k; ++j) m_[k][j] = binomial(k, j) / binomial(n, j);
    }
  }
  /// Bernstein coefficients of c (degree n_ per variable) into b.
  void coefficients(const Poly2& c, Poly2* b) const {
    double rows[kMaxPoly][kMaxPoly];  // after converting along u: [k_u][exp_v]
    for (int k = 0; k <= n_; ++k) {
      for (int e = 0; e <= n_; ++e) {
        double sum = 0.0;
        for (int j = 0; j <= k; ++j)
          sum += m_[k][j] * c[static_cast<size_t>(j)][static_cast<size_t>(e)];
        rows[k][e] = sum;
      }
    }
    for (int ku = 0; ku <= n_; ++ku) {
      for (int kv = 0; kv <= n_; ++kv) {
        double sum = 0.0;
        for (int j = 0; j <= kv; ++j) sum += m_[kv][j] * rows[ku][j];
        (*b)[static_cast<size_t>(ku)][static_cast<size_t>(kv)] = sum;
      }
    }
  }
  Range range(const Poly2& c) const {
    double rows[kMaxPoly][kMaxPoly];  // after converting along u: [k_u][exp_v]
    for (int k = 0; k <= n_; ++k) {
      for (int e = 0; e <= n_; ++e) {
        double s = 0.0;
        for (int j = 0; j <= k; ++j)
          s += m_[k][j] * c[static_cast<size_t>(j)][static_cast<size_t>(e)];
        rows[k][e] = s;
      }
    }
    Range r{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
    for (int ku = 0; ku <= n_; ++ku) {
      for (int kv = 0; kv <= n_; ++kv) {
        double s = 0.0;
        for (int j = 0; j <= kv; ++j) s += m_[kv][j] * rows[ku][j];
        r.lo = std::min(r.lo, s);
        r.hi = std::max(r.hi, s);
      }
    }
    return r;
  }

 private:
  int n_;
  double m_[kMaxPoly][kMaxPoly] = {};
};

// Bernstein coefficients (degree n) of the same polynomial on each of the `parts` equal parts of
// [0, 1] (part j in out[j]): de Casteljau splits off one part at a time, and one pass gives both
// sides of a split (the first and last points of its levels).
constexpr int kMaxParts = 16;  // BoundSurfaceOptions::subdivision <= 16
// kN > 0 fixes the degree at compile time (the loops unroll; the same operations in the same
// order), 0 takes it from n.
template <int kN>
void bernstein_parts_of(const double* in, int n_runtime, int parts, double (*out)[kMaxPoly]) {
  const int n = kN > 0 ? kN : n_runtime;
  double w[kMaxPoly];
  for (int k = 0; k <= n; ++k) w[k] = in[k];
  for (int j = 0; j + 1 < parts; ++j) {
    const double t = 1.0 / (parts - j);  // (j + 1) / parts within what is left, [j / parts, 1]
    double right[kMaxPoly];
    for (int k = 0; k <= n; ++k) {  // w holds level k of the scheme
      out[j][k] = w[0];
      right[n - k] = w[n - k];
      for (int m = 0; m < n - k; ++m) w[m] = (1.0 - t) * w[m] + t * w[m + 1];
    }
    for (int k = 0; k <= n; ++k) w[k] = right[k];
  }
  for (int k = 0; k <= n; ++k) out[parts - 1][k] = w[k];
}

void bernstein_parts(const double* in, int n, int parts, double (*out)[kMaxPoly]) {
  switch (n) {  // 2 x the spline's degree
    case 4:
      return bernstein_parts_of<4>(in, n, parts, out);
    case 6:
      return bernstein_parts_of<6>(in, n, parts, out);
    default:
      return bernstein_parts_of<0>(in, n, parts, out);
  }
}

// Closest distance from p to triangle abc (Ericson, Real-Time Collision Detection, 5.1.5).
double point_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                               const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0.0 && d2 <= 0.0) return ap.norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0.0 && d4 <= d3) return bp.norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    const double v = d1 / (d1 - d3);
    return (p - (a + v * ab)).norm();
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0.0 && d5 <= d6) return cp.norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    const double w = d2 / (d2 - d6);
    return (p - (a + w * ac)).norm();
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return (p - (b + w * (c - b))).norm();
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return (p - (a + ab * v + ac * w)).norm();
}

// The hierarchy: FCL builds it top-down, calling computeRule with a node's primitives in their
// current order and then apply once per primitive in that order; those for which apply is false
// go left, in order (BVHModel::recursiveBuildTree). The leaves are handed over sorted by the
// Morton code of their block of cells (the wall after them), and the rule sends left those
// before the first whose code has the highest bit in which the node's first and last codes
// differ: a linear BVH (Karras 2012) whose nodes are rectangles of blocks, the wall apart. The
// rule costs O(log n) per node; FCL's own rules need a fitted BV per node. The refit relies on
// FCL keeping the leaves in order (checked after the build), not on the shape of the tree.
class MortonSplitter final : public fcl::detail::BVSplitterBase<fcl::RSSd> {
 public:
  explicit MortonSplitter(const std::vector<uint32_t>* codes) : codes_(codes) {}
  void set(fcl::Vector3d*, fcl::Triangle*, fcl::BVHModelType) override {}
  void computeRule(const fcl::RSSd&, unsigned int* primitives, int count) override {
    calls_ = 0;
    split_ = count / 2;
    if (count < 2) return;
    const std::vector<uint32_t>& c = *codes_;
    const uint32_t first = c[primitives[0]], last = c[primitives[count - 1]];
    if (first == last) return;
    uint32_t bit = 1u << 31;
    while (((first ^ last) & bit) == 0) bit >>= 1;
    const unsigned int* split = std::partition_point(
        primitives, primitives + count, [&](unsigned int k) { return (c[k] & bit) == 0; });
    split_ = std::clamp(static_cast<int>(split - primitives), 1, count - 1);
  }
  bool apply(const fcl::Vector3d&) const override { return calls_++ >= split_; }
  void clear() override {}

 private:
  const std::vector<uint32_t>* codes_;
  int split_ = 0;
  mutable int calls_ = 0;
};

// FCL fits a BV to every node while it builds (an eigen-decomposition per node for RSS); they are
// all refitted bottom-up afterwards (BoundSurface::Impl::refit), so the build fits nothing.
class DeferredFitter final : public fcl::detail::BVFitterBase<fcl::RSSd> {
 public:
  void set(fcl::Vector3d*, fcl::Triangle*, fcl::BVHModelType) override {}
  void set(fcl::Vector3d*, fcl::Vector3d*, fcl::Triangle*, fcl::BVHModelType) override {}
  fcl::RSSd fit(unsigned int*, int) override { return fcl::RSSd(); }
  void clear() override {}
};

// Morton (Z-order) codes interleave the bits of a cell's indices (u's in the odd places).
uint32_t compact_bits(uint32_t x) {  // bit 2i -> bit i
  x &= 0x55555555u;
  x = (x | (x >> 1)) & 0x33333333u;
  x = (x | (x >> 2)) & 0x0f0f0f0fu;
  x = (x | (x >> 4)) & 0x00ff00ffu;
  x = (x | (x >> 8)) & 0x0000ffffu;
  return x;
}
// Padding of every fitted RSS [mm]: covers the rounding of the projections and of FCL's
// rectangle distance (coordinates are tens of mm, so errors are ~1e-14 mm).
constexpr double kRssPadMm = 1e-9;

// The RSS with the given orthonormal axes (columns) whose rectangle spans [lo, hi] along the
// first two and whose radius is half the extent along the third: it contains every point x
// with lo <= axes^T x <= hi, since x lies within |w - w_mid| <= r of the rectangle point
// (u, v, w_mid).
void set_rss(const Eigen::Matrix3d& axes, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
             fcl::RSSd* bv) {
  bv->axis = axes;
  bv->l[0] = hi[0] - lo[0];
  bv->l[1] = hi[1] - lo[1];
  bv->r = 0.5 * (hi[2] - lo[2]) + kRssPadMm;
  bv->To = axes * Eigen::Vector3d(lo[0], lo[1], 0.5 * (lo[2] + hi[2]));
}

// Orthonormal axes with the given third column (unit) and the first along `along` projected
// off it (or any perpendicular if that vanishes).
Eigen::Matrix3d frame(const Eigen::Vector3d& normal, const Eigen::Vector3d& along) {
  Eigen::Vector3d a0 = along - normal * normal.dot(along);
  if (a0.squaredNorm() < 1e-24) a0 = normal.unitOrthogonal();
  a0.normalize();
  Eigen::Matrix3d axes;
  axes.col(0) = a0;
  axes.col(1) = normal.cross(a0);
  axes.col(2) = normal;
  return axes;
}

}  // namespace

struct BoundSurface::Impl {
  Impl(const RetinaModel& m, double k) : model(m), k_sigma(k) {}

  RetinaModel model;
  double k_sigma;
  int subdivision = 1;
  int threads = 1;               // BoundSurfaceOptions::threads
  int cells_u = 0, cells_v = 0;  // mesh cells along phi and psi
  double cell_du = 0.0, cell_dv = 0.0;
  std::vector<Eigen::Vector3d> vertices;
  std::vector<Eigen::Vector3i> triangles;  // 2 per cell (cell-major), then the wall
  std::vector<double> triangle_chord;
  std::vector<double> cell_chord;    // per mesh cell
  std::vector<double> vertex_sigma;  // sigma-bar at each surface vertex
  int surface_triangles = 0;
  double max_chord = 0.0, mean_chord = 0.0;
  // The FCL hierarchy. Leaf k < blocks is the block leaf_item[k] of up to kLeafCells x
  // kLeafCells mesh cells (their triangles, or ray hulls), leaf k >= blocks the wall triangle
  // leaf_item[k]; leaves sorted by leaf_code (Morton code of the block; the wall after all
  // blocks). Its BVs are fitted by refit(); node_chord[n] is the largest chord bound below n.
  static constexpr int kLeafCells = 2;
  int blocks_u = 0, blocks_v = 0, blocks = 0;
  std::unique_ptr<fcl::BVHModel<fcl::RSSd>> bvh;
  std::vector<int> leaf_item;
  std::vector<uint32_t> leaf_code;
  std::vector<double> node_chord;

  int vertex_index(int iu, int iv) const { return iu * (cells_v + 1) + iv; }

  void build_vertices_and_chords();
  // kDegree > 0 fixes the spline's degree at compile time (the loops over a patch unroll; the
  // same operations in the same order), 0 takes it from the grid.
  template <int kDegree>
  void build_vertices_and_chords_of();
  void build_wall();
  // The hierarchy's shape depends only on the mesh's layout (its cells and wall): `earlier`, a
  // surface with the same layout, lends its own, and only the boxes are fitted.
  void build_hierarchy(const Impl* earlier);
  void refit();
  class DistanceNode;
  double query(const Eigen::Vector3d& p, double cap) const;
  double mesh_radius(double phi, double psi) const {
    const SplineGrid& g = model.grid();
    const double u = (phi - g.phi_min_rad) / cell_du, v = (psi - g.psi_min_rad) / cell_dv;
    const int cu = std::clamp(static_cast<int>(std::floor(u)), 0, cells_u - 1);
    const int cv = std::clamp(static_cast<int>(std::floor(v)), 0, cells_v - 1);
    const double a = std::clamp(u - cu, 0.0, 1.0), b = std::clamp(v - cv, 0.0, 1.0);
    auto sig = [&](int du, int dv) {
      return vertex_sigma[static_cast<size_t>(vertex_index(cu + du, cv + dv))];
    };
    // The two triangles of a cell: (00, 10, 11) where b <= a, (00, 11, 01) where b >= a.
    const double sigma =
        a >= b ? sig(0, 0) + a * (sig(1, 0) - sig(0, 0)) + b * (sig(1, 1) - sig(1, 0))
               : sig(0, 0) + b * (sig(0, 1) - sig(0, 0)) + a * (sig(1, 1) - sig(0, 1));
    return std::max(model.mean(phi, psi) - k_sigma * sigma, 0.0);
  }
  // Where the surface may reach the entry point, a cell's part of S~ lies in the solid of
  // rays {t d(x): x in the cell, 0 <= t <= r_hi}, which is within r_hi R^2 of the convex hull
  // H of the entry point and r_hi d(corners); its distance is bounded by that of H.
  struct Hull {
    std::array<Eigen::Vector3d, 5> points;  // entry point, then the four scaled corners
    double r_hi = 0.0, slack = 0.0;
    Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // mean direction of the corners
    double half_angle = 0.0;                          // largest angle of a corner from it
  };
  std::vector<Hull> hulls;
  std::vector<int> hull_of_cell;  // index into hulls, or -1
  double hull_distance(const Hull& h, const Eigen::Vector3d& p, double bound) const {
    // Cheap lower bounds first: H lies within r_hi of the entry point and within the cone of
    // half-angle `half_angle` around `axis` (the sector's rays); near the rim, where many such
    // cells crowd around the entry point, they prune nearly all of them.
    const double norm = p.norm();
    double lower = norm - h.r_hi;
    if (norm > 0.0) {
      const double off = std::acos(std::clamp(h.axis.dot(p) / norm, -1.0, 1.0)) - h.half_angle;
      if (off > 0.0) lower = std::max(lower, off >= M_PI / 2 ? norm : norm * std::sin(off));
    }
    if (lower - h.slack >= bound) return lower - h.slack;
    // Inside the cone of the corners and within r_hi: possibly inside H, so 0.
    if (p.norm() <= h.r_hi) {
      auto in_cone = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                         const Eigen::Vector3d& c) {
        const double s = a.cross(b).dot(c);
        const double x = p.cross(b).dot(c) / s, y = a.cross(p).dot(c) / s,
                     z = a.cross(b).dot(p) / s;
        return x >= 0.0 && y >= 0.0 && z >= 0.0;
      };
      if (in_cone(h.points[1], h.points[2], h.points[3]) ||
          in_cone(h.points[1], h.points[3], h.points[4])) {
        return -h.slack;
      }
    }
    // Outside H: its boundary is made of triangles among the five points.
    double best = std::numeric_limits<double>::infinity();
    for (int a = 0; a < 5; ++a) {
      for (int b = a + 1; b < 5; ++b) {
        for (int c = b + 1; c < 5; ++c) {
          best = std::min(best, point_triangle_distance(p, h.points[static_cast<size_t>(a)],
                                                        h.points[static_cast<size_t>(b)],
                                                        h.points[static_cast<size_t>(c)]));
        }
      }
    }
    return best - h.slack;
  }

  double cell_distance(int cu, int cv, const Eigen::Vector3d& p,
                       double bound = std::numeric_limits<double>::infinity()) const {
    const int t = 2 * (cu * cells_v + cv);
    const int hull = hull_of_cell[static_cast<size_t>(cu * cells_v + cv)];
    if (hull >= 0) return hull_distance(hulls[static_cast<size_t>(hull)], p, bound);
    const double e = cell_chord[static_cast<size_t>(cu * cells_v + cv)];
    double best = std::numeric_limits<double>::infinity();
    for (int k = 0; k < 2; ++k) {
      const Eigen::Vector3i& tri = triangles[static_cast<size_t>(t + k)];
      best = std::min(best, point_triangle_distance(p, vertices[static_cast<size_t>(tri[0])],
                                                    vertices[static_cast<size_t>(tri[1])],
                                                    vertices[static_cast<size_t>(tri[2])]));
    }
    return best - e;
  }

  // min (|p - T| - e_T) over the triangles of leaf k (for a ray-hull cell, its hull's distance
  // less its slack), or a lower bound of it that is >= bound.
  double leaf_distance(int k, const Eigen::Vector3d& p, double bound) const {
    const int item = leaf_item[static_cast<size_t>(k)];
    if (k < blocks) {
      const int u0 = (item / blocks_v) * kLeafCells, v0 = (item % blocks_v) * kLeafCells;
      const int u1 = std::min(u0 + kLeafCells, cells_u), v1 = std::min(v0 + kLeafCells, cells_v);
      double best = bound;
      for (int cu = u0; cu < u1; ++cu) {
        for (int cv = v0; cv < v1; ++cv) best = std::min(best, cell_distance(cu, cv, p, best));
      }
      return best;
    }
    const Eigen::Vector3i& tri = triangles[static_cast<size_t>(item)];
    return point_triangle_distance(p, vertices[static_cast<size_t>(tri[0])],
                                   vertices[static_cast<size_t>(tri[1])],
                                   vertices[static_cast<size_t>(tri[2])]);
  }
};

void BoundSurface::Impl::build_vertices_and_chords() {
  switch (model.grid().degree) {
    case 2:
      return build_vertices_and_chords_of<2>();
    case 3:
      return build_vertices_and_chords_of<3>();
    default:
      return build_vertices_and_chords_of<0>();
  }
}

template <int kDegree>
void BoundSurface::Impl::build_vertices_and_chords_of() {
  const SplineGrid& g = model.grid();
  const int d = kDegree > 0 ? kDegree : g.degree;
  const int n = d + 1;   // weights per axis
  const int np = 2 * d;  // degree of q per axis
  const int s = subdivision;
  const double hu = g.spacing_phi_rad, hv = g.spacing_psi_rad;
  cells_u = g.intervals_phi * s;
  cells_v = g.intervals_psi * s;
  cell_du = hu / s;
  cell_dv = hv / s;
  const double circum2 = 0.25 * (cell_du * cell_du + cell_dv * cell_dv);  // R^2 of each triangle

  const auto w = weight_polynomials(d);
  // Products w_a w_c (same for both axes on a uniform grid).
  std::array<std::array<Poly, kMaxSplineDegree + 1>, kMaxSplineDegree + 1> ww{};
  for (int a = 0; a < n; ++a) {
    for (int c = 0; c < n; ++c) ww[a][c] = multiply(w[a], w[c], d);
  }
  // Mean polynomial weights per patch entry are w_a(u) w_b(v): evaluate through AxisWeights.
  std::vector<AxisWeights> sub_weights(static_cast<size_t>(s + 1));
  for (int k = 0; k <= s; ++k)
    sub_weights[static_cast<size_t>(k)] = uniform_basis_weights(d, double(k) / s);

  // Band slot and owner for each pair of patch entries (uniform across the grid).
  const CovarianceBand& layout = model.band_layout();
  const int width = layout.width();
  const int patch = n * n;
  // band[(owner at the patch origin) * width + pair_offset[pair]] is P of the pair: the owner's
  // index and the slot are the same relative to the patch origin everywhere.
  std::vector<int> pair_offset(static_cast<size_t>(patch * patch));
  for (int k1 = 0; k1 < patch; ++k1) {
    for (int k2 = 0; k2 < patch; ++k2) {
      const int a1 = k1 / n, b1 = k1 % n, a2 = k2 / n, b2 = k2 % n;
      const bool first_owns = (a2 > a1) || (a2 == a1 && b2 >= b1);
      const int owner_local = first_owns ? k1 : k2;
      const int owner = (owner_local / n) * g.num_psi() + owner_local % n;  // g.index offset
      pair_offset[static_cast<size_t>(k1 * patch + k2)] =
          owner * width + layout.slot(a1, b1, a2, b2);
    }
  }
  const std::vector<double>& band = model.band();
  const Eigen::VectorXd& points = model.surface().control_points();
  const double rep = model.representation_variance_mm2();
  const BernsteinBounds bernstein(np);

  vertices.assign(static_cast<size_t>((cells_u + 1) * (cells_v + 1)), Eigen::Vector3d::Zero());
  cell_chord.assign(static_cast<size_t>(cells_u * cells_v), 0.0);
  struct SubCell {
    double sigma_hi = 0.0, mu_lo = 0.0, mu_hi = 0.0, mu_u = 0.0, mu_v = 0.0, mu_second = 0.0;
    double d_ee = 2.0;
  };
  std::vector<SubCell> sub_cells(static_cast<size_t>(cells_u * cells_v));
  std::vector<double> vertex_mean(vertices.size(), 0.0);

  // Each row of knot cells writes only its own mesh cells and vertices: the rows can run on
  // any number of threads for the same surface.
  parallel_for(g.intervals_phi, threads, [&](int i) {
    std::vector<double> p_patch(static_cast<size_t>(patch * patch));
    std::vector<double> v_patch(static_cast<size_t>(patch));
    for (int j = 0; j < g.intervals_psi; ++j) {
      // Patch control points and covariance.
      for (int k = 0; k < patch; ++k) {
        v_patch[static_cast<size_t>(k)] = points[g.index(i + k / n, j + k % n)];
      }
      const double* band_here = band.data() + static_cast<size_t>(g.index(i, j)) * width;
      for (size_t pair = 0; pair < p_patch.size(); ++pair) {
        p_patch[pair] = band_here[pair_offset[pair]];
      }
      // q(u, v) = sum_{ab,ce} P[(a,b),(c,e)] w_a w_c (u) w_b w_e (v) + rep.
      Poly2 q{};
      for (int a = 0; a < n; ++a) {
        for (int c = 0; c < n; ++c) {
          Poly gv{};
          for (int b = 0; b < n; ++b) {
            for (int e = 0; e < n; ++e) {
              const double pv = p_patch[static_cast<size_t>((a * n + b) * patch + (c * n + e))];
              if (pv == 0.0) continue;
              for (int m = 0; m <= np; ++m) gv[m] += pv * ww[b][e][m];
            }
          }
          for (int m = 0; m <= np; ++m) {
            const double au = ww[a][c][m];
            if (au == 0.0) continue;
            for (int e = 0; e <= np; ++e) q[m][e] += au * gv[e];
          }
        }
      }
      q[0][0] += rep;
      Poly2 bq;  // Bernstein coefficients of q on the knot cell
      bernstein.coefficients(q, &bq);

      // Bounds of the mean and its derivatives (convex hull of differenced control points).
      double mu_lo = std::numeric_limits<double>::infinity(), mu_hi = -mu_lo;
      double mu_u = 0.0, mu_v = 0.0, mu_uu = 0.0, mu_vv = 0.0, mu_uv = 0.0;
      auto V = [&](int a, int b) { return v_patch[static_cast<size_t>(a * n + b)]; };
      for (int a = 0; a < n; ++a) {
        for (int b = 0; b < n; ++b) {
          mu_lo = std::min(mu_lo, V(a, b));
          mu_hi = std::max(mu_hi, V(a, b));
          if (a + 1 < n) mu_u = std::max(mu_u, std::abs(V(a + 1, b) - V(a, b)));
          if (b + 1 < n) mu_v = std::max(mu_v, std::abs(V(a, b + 1) - V(a, b)));
          if (a + 2 < n) mu_uu = std::max(mu_uu, std::abs(V(a + 2, b) - 2 * V(a + 1, b) + V(a, b)));
          if (b + 2 < n) mu_vv = std::max(mu_vv, std::abs(V(a, b + 2) - 2 * V(a, b + 1) + V(a, b)));
          if (a + 1 < n && b + 1 < n) {
            mu_uv =
                std::max(mu_uv, std::abs(V(a + 1, b + 1) - V(a + 1, b) - V(a, b + 1) + V(a, b)));
          }
        }
      }
      mu_u /= hu;
      mu_v /= hv;
      mu_uu /= hu * hu;
      mu_vv /= hv * hv;
      mu_uv /= hu * hv;

      // |d_ee| <= 1 + 1.618 |sin phi| (and <= 2) over the cell's directions.
      const double phi_far =
          std::max(std::abs(g.phi_min_rad + i * hu), std::abs(g.phi_min_rad + (i + 1) * hu));
      const double d_ee = std::min(2.0, 1.0 + 1.618034 * std::sin(std::min(phi_far, M_PI / 2)));
      // q on each mesh cell of this knot cell: the largest of its Bernstein coefficients there
      // bounds q (hence sigma) on the mesh cell. Split along u (per coefficient column), then
      // each row of mesh cells along v.
      double rows[kMaxParts][kMaxPoly][kMaxPoly];  // [mesh row a][k_u][k_v]
      {
        double column[kMaxPoly], parts[kMaxParts][kMaxPoly];
        for (int e = 0; e <= np; ++e) {
          for (int k = 0; k <= np; ++k)
            column[k] = bq[static_cast<size_t>(k)][static_cast<size_t>(e)];
          bernstein_parts(column, np, s, parts);
          for (int a = 0; a < s; ++a) {
            for (int k = 0; k <= np; ++k) rows[a][k][e] = parts[a][k];
          }
        }
      }
      for (int a = 0; a < s; ++a) {
        double q_hi[kMaxParts];
        for (int b = 0; b < s; ++b) q_hi[b] = -std::numeric_limits<double>::infinity();
        double parts[kMaxParts][kMaxPoly];
        for (int k = 0; k <= np; ++k) {
          bernstein_parts(rows[a][k], np, s, parts);
          for (int b = 0; b < s; ++b) {
            for (int l = 0; l <= np; ++l) q_hi[b] = std::max(q_hi[b], parts[b][l]);
          }
        }
        for (int b = 0; b < s; ++b) {
          // Only sigma's upper bound on this mesh cell is kept (see the header).
          SubCell& sc = sub_cells[static_cast<size_t>((i * s + a) * cells_v + (j * s + b))];
          sc.sigma_hi = std::sqrt(std::max(q_hi[b], rep));
          sc.mu_lo = mu_lo;
          sc.mu_hi = mu_hi;
          sc.mu_u = mu_u;
          sc.mu_v = mu_v;
          sc.mu_second = 0.5 * (mu_uu + mu_vv) +
                         std::sqrt(0.25 * (mu_uu - mu_vv) * (mu_uu - mu_vv) + mu_uv * mu_uv);
          sc.d_ee = d_ee;
        }
      }

      // Vertices of this knot cell (the last row and column only on the domain's far edges).
      const int a_end = (i == g.intervals_phi - 1) ? s : s - 1;
      const int b_end = (j == g.intervals_psi - 1) ? s : s - 1;
      for (int a = 0; a <= a_end; ++a) {
        const AxisWeights& wu = sub_weights[static_cast<size_t>(a)];
        for (int b = 0; b <= b_end; ++b) {
          const AxisWeights& wv = sub_weights[static_cast<size_t>(b)];
          double mean = 0.0;
          for (int pa = 0; pa < n; ++pa) {
            for (int pb = 0; pb < n; ++pb) mean += wu.value[pa] * wv.value[pb] * V(pa, pb);
          }
          vertex_mean[static_cast<size_t>(vertex_index(i * s + a, j * s + b))] = mean;
        }
      }
    }
  });

  // The directions of the mesh's grid lines (each vertex and hull corner is on one of each):
  // the same values as direction(phi, psi) at each, with one sine and cosine per line.
  std::vector<double> sin_u(static_cast<size_t>(cells_u + 1)), cos_u(sin_u.size());
  std::vector<double> sin_v(static_cast<size_t>(cells_v + 1)), cos_v(sin_v.size());
  for (int iu = 0; iu <= cells_u; ++iu) {
    const double phi = g.phi_min_rad + iu * cell_du;
    sin_u[static_cast<size_t>(iu)] = std::sin(phi);
    cos_u[static_cast<size_t>(iu)] = std::cos(phi);
  }
  for (int iv = 0; iv <= cells_v; ++iv) {
    const double psi = g.psi_min_rad + iv * cell_dv;
    sin_v[static_cast<size_t>(iv)] = std::sin(psi);
    cos_v[static_cast<size_t>(iv)] = std::cos(psi);
  }
  auto grid_direction = [&](int iu, int iv) {
    const auto u = static_cast<size_t>(iu), v = static_cast<size_t>(iv);
    return direction_of(sin_u[u], cos_u[u], sin_v[v], cos_v[v]);
  };
  // Vertices: sigma-bar = the largest sigma bound of the mesh cells around the vertex, so that
  // on every triangle the linear interpolant of sigma-bar is >= sigma.
  vertex_sigma.assign(vertices.size(), 0.0);
  parallel_for(cells_u + 1, threads, [&](int iu) {
    for (int iv = 0; iv <= cells_v; ++iv) {
      double sigma_bar = 0.0;
      for (int du = -1; du <= 0; ++du) {
        for (int dv = -1; dv <= 0; ++dv) {
          const int cu = iu + du, cv = iv + dv;
          if (cu < 0 || cv < 0 || cu >= cells_u || cv >= cells_v) continue;
          sigma_bar =
              std::max(sigma_bar, sub_cells[static_cast<size_t>(cu * cells_v + cv)].sigma_hi);
        }
      }
      const size_t v = static_cast<size_t>(vertex_index(iu, iv));
      vertex_sigma[v] = sigma_bar;
      const double r = std::max(vertex_mean[v] - k_sigma * sigma_bar, 0.0);
      vertices[v] = r * grid_direction(iu, iv);
    }
  });
  // Chords of the meshed surface r~ = mean - k sigma~ (sigma~ linear on each triangle). Cells
  // where it may reach the entry point take a ray hull instead (hull_r_hi >= 0 marks them): they
  // are few, and are numbered in cell order afterwards, whatever the threads.
  hulls.clear();
  hull_of_cell.assign(static_cast<size_t>(cells_u * cells_v), -1);
  std::vector<double> hull_r_hi(static_cast<size_t>(cells_u * cells_v), -1.0);
  parallel_for(cells_u, threads, [&](int cu) {
    for (int cv = 0; cv < cells_v; ++cv) {
      const SubCell& sc = sub_cells[static_cast<size_t>(cu * cells_v + cv)];
      const double s00 = vertex_sigma[static_cast<size_t>(vertex_index(cu, cv))];
      const double s10 = vertex_sigma[static_cast<size_t>(vertex_index(cu + 1, cv))];
      const double s01 = vertex_sigma[static_cast<size_t>(vertex_index(cu, cv + 1))];
      const double s11 = vertex_sigma[static_cast<size_t>(vertex_index(cu + 1, cv + 1))];
      const double s_min = std::min({s00, s10, s01, s11}), s_max = std::max({s00, s10, s01, s11});
      const double g_u = std::max(std::abs(s10 - s00), std::abs(s11 - s01)) / cell_du;
      const double g_v = std::max(std::abs(s11 - s10), std::abs(s01 - s00)) / cell_dv;
      const double r_lo = sc.mu_lo - k_sigma * s_max,
                   r_hi = std::max(sc.mu_hi - k_sigma * s_min, 0.0);
      if (r_lo > 0.0) {
        const double r_u = sc.mu_u + k_sigma * g_u, r_v = sc.mu_v + k_sigma * g_v;
        const double m = sc.mu_second + 2.0 * std::sqrt(r_u * r_u + r_v * r_v) + sc.d_ee * r_hi;
        cell_chord[static_cast<size_t>(cu * cells_v + cv)] = 0.5 * m * circum2;
      } else {
        hull_r_hi[static_cast<size_t>(cu * cells_v + cv)] = r_hi;
      }
    }
  });
  for (int cu = 0; cu < cells_u; ++cu) {
    for (int cv = 0; cv < cells_v; ++cv) {
      const double r_hi = hull_r_hi[static_cast<size_t>(cu * cells_v + cv)];
      if (r_hi < 0.0) continue;  // the cell has its chord bound
      // The surface may reach the entry point here: use the hull of its rays instead.
      Hull h;
      h.r_hi = r_hi;
      h.slack = r_hi * circum2;
      h.points[0] = Eigen::Vector3d::Zero();
      const int corner[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
      for (int k = 0; k < 4; ++k) {
        h.points[static_cast<size_t>(k + 1)] =
            r_hi * grid_direction(cu + corner[k][0], cv + corner[k][1]);
      }
      Eigen::Vector3d axis = Eigen::Vector3d::Zero();
      for (int k = 0; k < 4; ++k) {
        axis += grid_direction(cu + corner[k][0], cv + corner[k][1]);
      }
      h.axis = axis.normalized();
      for (int k = 0; k < 4; ++k) {
        const Eigen::Vector3d dk = grid_direction(cu + corner[k][0], cv + corner[k][1]);
        // The sector's edges bulge beyond the corners by less than R^2: pad the angle.
        h.half_angle =
            std::max(h.half_angle, std::acos(std::clamp(h.axis.dot(dk), -1.0, 1.0)) + circum2);
      }
      hull_of_cell[static_cast<size_t>(cu * cells_v + cv)] = static_cast<int>(hulls.size());
      hulls.push_back(h);
      cell_chord[static_cast<size_t>(cu * cells_v + cv)] = h.slack;
    }
  }

  triangles.clear();
  triangle_chord.clear();
  triangles.reserve(static_cast<size_t>(2 * cells_u * cells_v));
  triangle_chord.reserve(static_cast<size_t>(2 * cells_u * cells_v));
  double chord_sum = 0.0;
  max_chord = 0.0;
  for (int cu = 0; cu < cells_u; ++cu) {
    for (int cv = 0; cv < cells_v; ++cv) {
      const int v00 = vertex_index(cu, cv), v10 = vertex_index(cu + 1, cv);
      const int v01 = vertex_index(cu, cv + 1), v11 = vertex_index(cu + 1, cv + 1);
      triangles.emplace_back(v00, v10, v11);
      triangles.emplace_back(v00, v11, v01);
      const double e = cell_chord[static_cast<size_t>(cu * cells_v + cv)];
      triangle_chord.push_back(e);
      triangle_chord.push_back(e);
      chord_sum += 2.0 * e;
      max_chord = std::max(max_chord, e);
    }
  }
  surface_triangles = static_cast<int>(triangles.size());
  mean_chord = surface_triangles > 0 ? chord_sum / surface_triangles : 0.0;
}

void BoundSurface::Impl::build_hierarchy(const Impl* earlier) {
  blocks_u = (cells_u + kLeafCells - 1) / kLeafCells;
  blocks_v = (cells_v + kLeafCells - 1) / kLeafCells;
  blocks = blocks_u * blocks_v;
  const int total = blocks + static_cast<int>(triangles.size()) - surface_triangles;
  if (earlier && earlier->cells_u == cells_u && earlier->cells_v == cells_v &&
      earlier->surface_triangles == surface_triangles &&
      earlier->triangles.size() == triangles.size() &&
      earlier->vertices.size() == vertices.size()) {
    leaf_item = earlier->leaf_item;
    leaf_code = earlier->leaf_code;
    bvh = std::make_unique<fcl::BVHModel<fcl::RSSd>>(*earlier->bvh);
    // FCL's copy of the vertices (which the queries never read) is this mesh's, too.
    std::copy(vertices.begin(), vertices.end(), bvh->vertices);
    bvh->computeLocalAABB();
    refit();
    return;
  }
  // Leaves: the blocks in Morton order (walk the codes of the enclosing power-of-two square and
  // skip the rest), then the wall triangles in order around the domain.
  leaf_item.resize(static_cast<size_t>(total));
  leaf_code.assign(static_cast<size_t>(total), 0xffffffffu);  // the wall: all equal, last
  int side = 1;
  while (side < std::max(blocks_u, blocks_v)) side *= 2;
  int k = 0;
  for (uint32_t code = 0; code < static_cast<uint32_t>(side) * static_cast<uint32_t>(side);
       ++code) {
    const int u = static_cast<int>(compact_bits(code >> 1));
    const int v = static_cast<int>(compact_bits(code));
    if (u >= blocks_u || v >= blocks_v) continue;
    leaf_item[static_cast<size_t>(k)] = u * blocks_v + v;
    leaf_code[static_cast<size_t>(k)] = code;
    ++k;
  }
  // FCL keeps a triangle per leaf (for a block, the first of its first cell); queries never read
  // them.
  std::vector<fcl::Triangle> leaves(static_cast<size_t>(total));
  for (k = 0; k < total; ++k) {
    int t;
    if (k < blocks) {
      const int b = leaf_item[static_cast<size_t>(k)];
      t = 2 * ((b / blocks_v) * kLeafCells * cells_v + (b % blocks_v) * kLeafCells);
    } else {
      t = surface_triangles + (k - blocks);
      leaf_item[static_cast<size_t>(k)] = t;
    }
    const Eigen::Vector3i& tri = triangles[static_cast<size_t>(t)];
    leaves[static_cast<size_t>(k)] = fcl::Triangle(
        static_cast<size_t>(tri[0]), static_cast<size_t>(tri[1]), static_cast<size_t>(tri[2]));
  }
  bvh = std::make_unique<fcl::BVHModel<fcl::RSSd>>();
  bvh->bv_splitter = std::make_shared<MortonSplitter>(&leaf_code);
  bvh->bv_fitter = std::make_shared<DeferredFitter>();
  bvh->beginModel(total, static_cast<int>(vertices.size()));
  bvh->addSubModel(vertices, leaves);
  bvh->endModel();
  bvh->bv_splitter.reset();  // it points into this surface
  bvh->bv_fitter.reset();
  // refit() reads a node's leaves as leaf_item[first_primitive ...]: FCL must have kept them in
  // the order given (it does with this splitter; a later FCL that did not would fail here).
  for (int n = 0; n < bvh->getNumBVs(); ++n) {
    const fcl::BVNode<fcl::RSSd>& node = bvh->getBV(n);
    if (node.isLeaf() && node.primitiveId() != node.first_primitive) {
      throw std::logic_error("bound surface: FCL reordered the hierarchy's leaves");
    }
  }
  refit();
}

void BoundSurface::Impl::refit() {
  const int count = bvh->getNumBVs();
  node_chord.assign(static_cast<size_t>(count), 0.0);
  const Eigen::Vector3d* vertex = vertices.data();
  // Ray hulls: at each surface vertex the farthest hull corner on its ray (none: the vertex). A
  // hull conv(0, r_hi d(corners)) lies in conv(0, those points), so a node's extents over its
  // vertices, these points and the entry point (if it has a hull cell) bound its hulls too.
  const int grid_vertices = (cells_u + 1) * (cells_v + 1);
  std::vector<Eigen::Vector3d> far(vertex, vertex + grid_vertices);
  std::vector<int> hull_count(static_cast<size_t>(grid_vertices), 0);  // prefix sums over cells
  std::vector<double> block_chord(static_cast<size_t>(blocks), 0.0);
  for (int cu = 0; cu < cells_u; ++cu) {
    for (int cv = 0; cv < cells_v; ++cv) {
      const int cell = cu * cells_v + cv;
      double& bc = block_chord[static_cast<size_t>((cu / kLeafCells) * blocks_v + cv / kLeafCells)];
      bc = std::max(bc, cell_chord[static_cast<size_t>(cell)]);
      const int hull = hull_of_cell[static_cast<size_t>(cell)];
      hull_count[static_cast<size_t>(vertex_index(cu + 1, cv + 1))] =
          (hull >= 0) + hull_count[static_cast<size_t>(vertex_index(cu, cv + 1))] +
          hull_count[static_cast<size_t>(vertex_index(cu + 1, cv))] -
          hull_count[static_cast<size_t>(vertex_index(cu, cv))];
      if (hull < 0) continue;
      const Hull& h = hulls[static_cast<size_t>(hull)];
      const int corner[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};  // order of Hull::points
      for (int j = 0; j < 4; ++j) {
        Eigen::Vector3d& f =
            far[static_cast<size_t>(vertex_index(cu + corner[j][0], cv + corner[j][1]))];
        if (h.points[static_cast<size_t>(j + 1)].squaredNorm() > f.squaredNorm())
          f = h.points[static_cast<size_t>(j + 1)];
      }
    }
  }
  auto hulls_in = [&](int u0, int v0, int u1, int v1) {  // hull cells in [u0, u1) x [v0, v1)
    auto at = [&](int u, int v) { return hull_count[static_cast<size_t>(vertex_index(u, v))]; };
    return at(u1, v1) - at(u0, v1) - at(u1, v0) + at(u0, v0);
  };
  const Eigen::Vector3d inf = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  // A node's box depends only on the mesh below it, except the root's (its children's boxes):
  // every other node is fitted on the threads, in chunks, and the root with the chord bounds
  // after them.
  auto fit = [&](int n) {
    fcl::BVNode<fcl::RSSd>& node = bvh->getBV(n);
    const int first = node.first_primitive, num = node.num_primitives;
    Eigen::Matrix3d axes, to_local;
    Eigen::Vector3d lo = inf, hi = -inf;
    auto add = [&](const Eigen::Vector3d& x) {
      const Eigen::Vector3d y = to_local * x;
      lo = lo.cwiseMin(y);
      hi = hi.cwiseMax(y);
    };
    if (first + num <= blocks) {
      // Surface blocks only. A node of the Morton hierarchy is a rectangle of blocks, from its
      // first leaf's block to its last (a Morton code grows with each index); if it is not (had
      // FCL split otherwise), its blocks are taken one by one. Exact extents either way.
      const int b0 = leaf_item[static_cast<size_t>(first)];
      const int b1 = leaf_item[static_cast<size_t>(first + num - 1)];
      const int bu0 = b0 / blocks_v, bv0 = b0 % blocks_v, bu1 = b1 / blocks_v, bv1 = b1 % blocks_v;
      const bool rectangle = bu1 >= bu0 && bv1 >= bv0 && (bu1 - bu0 + 1) * (bv1 - bv0 + 1) == num;
      // Cells [u0, u1) x [v0, v1) (the bounding rectangle of the node's blocks).
      const int u0 = bu0 * kLeafCells, v0 = bv0 * kLeafCells;
      const int u1 = std::min((bu1 + 1) * kLeafCells, cells_u);
      const int v1 = std::min((bv1 + 1) * kLeafCells, cells_v);
      const bool any_hull = !rectangle || hulls_in(u0, v0, u1, v1) > 0;
      const Eigen::Vector3d& a = vertex[vertex_index(u0, v0)];
      const Eigen::Vector3d& b = vertex[vertex_index(u1, v0)];
      const Eigen::Vector3d& c = vertex[vertex_index(u0, v1)];
      const Eigen::Vector3d& d = vertex[vertex_index(u1, v1)];
      Eigen::Vector3d normal = (d - a).cross(c - b);
      if (any_hull) {
        // Ray hulls reach the entry point: long along the block's mean ray.
        Eigen::Vector3d ray = far[static_cast<size_t>(vertex_index(u0, v0))] +
                              far[static_cast<size_t>(vertex_index(u1, v0))] +
                              far[static_cast<size_t>(vertex_index(u0, v1))] +
                              far[static_cast<size_t>(vertex_index(u1, v1))];
        ray = ray.squaredNorm() > 1e-24 ? ray.normalized() : Eigen::Vector3d::UnitZ();
        axes = frame(ray.unitOrthogonal(), ray);
      } else {
        normal = normal.squaredNorm() > 1e-24 ? normal.normalized() : Eigen::Vector3d::UnitZ();
        axes = frame(normal, (b - a) + (d - c));  // the first axis along phi
      }
      to_local = axes.transpose();
      if (rectangle) {
        for (int iu = u0; iu <= u1; ++iu) {
          for (int iv = v0; iv <= v1; ++iv) {
            add(vertex[vertex_index(iu, iv)]);
            if (any_hull) add(far[static_cast<size_t>(vertex_index(iu, iv))]);
          }
        }
      } else {
        for (int k = first; k < first + num; ++k) {
          const int blk = leaf_item[static_cast<size_t>(k)];
          const int cu0 = (blk / blocks_v) * kLeafCells, cv0 = (blk % blocks_v) * kLeafCells;
          for (int iu = cu0; iu <= std::min(cu0 + kLeafCells, cells_u); ++iu) {
            for (int iv = cv0; iv <= std::min(cv0 + kLeafCells, cells_v); ++iv) {
              add(vertex[vertex_index(iu, iv)]);
              add(far[static_cast<size_t>(vertex_index(iu, iv))]);
            }
          }
        }
      }
      if (any_hull) add(Eigen::Vector3d::Zero());
    } else if (first >= blocks) {
      // Wall triangles only (a fan around the entry point): the plane of the first and last.
      const Eigen::Vector3i& t0 =
          triangles[static_cast<size_t>(leaf_item[static_cast<size_t>(first)])];
      const Eigen::Vector3i& t1 =
          triangles[static_cast<size_t>(leaf_item[static_cast<size_t>(first + num - 1)])];
      const Eigen::Vector3d& o = vertex[t0[0]];
      Eigen::Vector3d normal = (vertex[t0[1]] - o).cross(vertex[t1[2]] - o);
      if (!(normal.squaredNorm() > 1e-24)) normal = (vertex[t0[1]] - o).cross(vertex[t0[2]] - o);
      normal = normal.squaredNorm() > 1e-24 ? normal.normalized() : Eigen::Vector3d::UnitZ();
      axes = frame(normal, vertex[t1[2]] - vertex[t0[1]]);
      to_local = axes.transpose();
      for (int k = first; k < first + num; ++k) {
        const Eigen::Vector3i& t =
            triangles[static_cast<size_t>(leaf_item[static_cast<size_t>(k)])];
        for (int j = 0; j < 3; ++j) add(vertex[t[j]]);
      }
    } else {
      return;  // blocks and wall together: the root, below
    }
    set_rss(axes, lo, hi, &node.bv);
  };
  constexpr int kNodesPerTask = 64;
  parallel_for((count + kNodesPerTask - 1) / kNodesPerTask, threads, [&](int task) {
    const int end = std::min(count, (task + 1) * kNodesPerTask);
    for (int n = task * kNodesPerTask; n < end; ++n) fit(n);
  });
  // FCL numbers a node's children after it, so a backward pass sees children before parents.
  for (int n = count - 1; n >= 0; --n) {
    fcl::BVNode<fcl::RSSd>& node = bvh->getBV(n);
    const int first = node.first_primitive, num = node.num_primitives;
    if (first >= blocks) continue;  // wall triangles only: no chord bound
    if (num == 1) {
      node_chord[static_cast<size_t>(n)] =
          block_chord[static_cast<size_t>(leaf_item[static_cast<size_t>(first)])];
      continue;
    }
    node_chord[static_cast<size_t>(n)] =
        std::max(node_chord[static_cast<size_t>(node.leftChild())],
                 node_chord[static_cast<size_t>(node.rightChild())]);
    if (first + num <= blocks) continue;
    // Blocks and wall together (only the root, whose BV the traversal never tests): the
    // children's rectangles' corners, rounded by the larger radius. A point y + z of a child
    // (y on its rectangle, |z| <= its radius) lies within half the corners' thickness of the
    // rectangle, plus |z|.
    const fcl::RSSd& a = bvh->getBV(node.leftChild()).bv;
    const fcl::RSSd& b = bvh->getBV(node.rightChild()).bv;
    Eigen::Vector3d lo = inf, hi = -inf;
    for (const fcl::RSSd* c : {&a, &b}) {
      const Eigen::Vector3d e0 = c->l[0] * c->axis.col(0), e1 = c->l[1] * c->axis.col(1);
      for (const Eigen::Vector3d& x :
           {c->To, Eigen::Vector3d(c->To + e0), Eigen::Vector3d(c->To + e1),
            Eigen::Vector3d(c->To + e0 + e1)}) {
        lo = lo.cwiseMin(x);
        hi = hi.cwiseMax(x);
      }
    }
    set_rss(Eigen::Matrix3d::Identity(), lo, hi, &node.bv);
    node.bv.r += std::max(a.r, b.r);
  }
}

void BoundSurface::Impl::build_wall() {
  // Boundary vertices in order around the domain, then fan triangles from the entry point.
  std::vector<int> ring;
  for (int iv = 0; iv < cells_v; ++iv) ring.push_back(vertex_index(0, iv));
  for (int iu = 0; iu < cells_u; ++iu) ring.push_back(vertex_index(iu, cells_v));
  for (int iv = cells_v; iv > 0; --iv) ring.push_back(vertex_index(cells_u, iv));
  for (int iu = cells_u; iu > 0; --iu) ring.push_back(vertex_index(iu, 0));
  const int origin = static_cast<int>(vertices.size());
  vertices.push_back(Eigen::Vector3d::Zero());
  const size_t count = ring.size();
  for (size_t k = 0; k < count; ++k) {
    triangles.emplace_back(origin, ring[k], ring[(k + 1) % count]);
    triangle_chord.push_back(0.0);
  }
}

// FCL's depth-first distance traversal (fcl::detail::distance, nearest child first) over the
// RSS hierarchy, with the bound surface's own leaf test: the exact point-triangle distance less
// the triangle's chord bound (or the ray hull's distance less its slack). A node is pruned when
// its RSS distance less the largest chord bound below it is no smaller than the best so far,
// which every leaf below it then also is. No allocation: the node lives on the stack.
class BoundSurface::Impl::DistanceNode final
    : public fcl::detail::BVHShapeDistanceTraversalNode<fcl::RSSd, fcl::Sphered> {
 public:
  DistanceNode(const Impl& surface, const Eigen::Vector3d& p, fcl::DistanceResultd* result)
      : surface_(surface), p_(p) {
    this->model1 = surface.bvh.get();
    this->result = result;
  }
  // The distance from the query point to the node's RSS: FCL's rectangle [0, l0] x [0, l1] in
  // its axes at To, swept by a sphere of radius r. RSS::distance against the point as a
  // degenerate RSS gives the same, through the general rectangle-to-rectangle case, which was
  // 40 % of a query's time.
  double BVTesting(int b1, int) const override {
    const fcl::RSSd& bv = this->model1->getBV(b1).bv;
    const Eigen::Vector3d t = bv.axis.transpose() * (p_ - bv.To);
    const double dx = t.x() - std::clamp(t.x(), 0.0, bv.l[0]);
    const double dy = t.y() - std::clamp(t.y(), 0.0, bv.l[1]);
    const double to_rss = std::max(std::sqrt(dx * dx + dy * dy + t.z() * t.z()) - bv.r, 0.0);
    return to_rss - surface_.node_chord[static_cast<size_t>(b1)];
  }
  void leafTesting(int b1, int) const override {
    const int k = this->model1->getBV(b1).primitiveId();
    const double d = surface_.leaf_distance(k, p_, this->result->min_distance);
    if (d < this->result->min_distance) {
      this->result->min_distance = d;
      this->result->b1 = k;
    }
  }
  bool canStop(double c) const override { return c >= this->result->min_distance; }
  void preprocess() override {}
  void postprocess() override {}

 private:
  const Impl& surface_;
  Eigen::Vector3d p_;
};

double BoundSurface::Impl::query(const Eigen::Vector3d& p, double cap) const {
  // Everything at or beyond `cap` is pruned: far from the surface (inside the globe every cell
  // is at nearly the same distance) an exact answer would visit all of them.
  fcl::DistanceResultd result;
  result.min_distance = cap;
  // A good first guess: the cell along p's own direction.
  const DirectionDepth dd = to_direction_depth(p);
  const SplineGrid& g = model.grid();
  if (dd.depth_mm > 0.0 && g.contains(dd.phi, dd.psi)) {
    const int cu = std::clamp(static_cast<int>((dd.phi - g.phi_min_rad) / cell_du), 0, cells_u - 1);
    const int cv = std::clamp(static_cast<int>((dd.psi - g.psi_min_rad) / cell_dv), 0, cells_v - 1);
    result.min_distance =
        std::min(result.min_distance, cell_distance(cu, cv, p, result.min_distance));
  }
  DistanceNode node(*this, p, &result);
  fcl::detail::distance(&node, nullptr, 2);
  return std::max(result.min_distance, 0.0);
}

BoundSurface::BoundSurface(const RetinaModel& model, double k_sigma,
                           const BoundSurfaceOptions& options, const BoundSurface* earlier)
    : impl_(std::make_unique<Impl>(model, k_sigma)) {
  if (options.subdivision < 1 || options.subdivision > 16) {
    throw std::invalid_argument("bound surface: subdivision must be in [1, 16]");
  }
  if (!(k_sigma >= 0.0) || !std::isfinite(k_sigma)) {
    throw std::invalid_argument("bound surface: k_sigma must be finite and >= 0");
  }
  if (options.threads < 1) throw std::invalid_argument("bound surface: threads must be >= 1");
  impl_->subdivision = options.subdivision;
  impl_->threads = options.threads;
  impl_->build_vertices_and_chords();
  if (options.close_domain) impl_->build_wall();
  impl_->build_hierarchy(earlier ? earlier->impl_.get() : nullptr);
}

BoundSurface::~BoundSurface() = default;

double BoundSurface::exhaustive_distance_mm(const Eigen::Vector3d& p) const {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < static_cast<int>(impl_->leaf_item.size()); ++k)
    best = std::min(best, impl_->leaf_distance(k, p, best));
  return std::max(best, 0.0);
}

SurfaceDistance BoundSurface::distance(const Eigen::Vector3d& p, double cap_mm) const {
  SurfaceDistance out;
  out.distance_mm = impl_->query(p, cap_mm);
  const DirectionDepth dd = to_direction_depth(p);
  if (in_domain(dd.phi, dd.psi)) {
    out.bound_radius_mm = impl_->mesh_radius(dd.phi, dd.psi);
    out.safe_side = dd.depth_mm < out.bound_radius_mm;
  }
  return out;
}

double BoundSurface::sphere_clearance_mm(const Eigen::Vector3d& p, double radius_mm,
                                         double cap_mm) const {
  const SurfaceDistance d = distance(p, cap_mm + radius_mm);
  return d.safe_side ? d.distance_mm - radius_mm : -(d.distance_mm + radius_mm);
}

double BoundSurface::bound_radius_mm(double phi, double psi) const {
  return std::max(impl_->model.lower_bound(phi, psi, impl_->k_sigma), 0.0);
}

double BoundSurface::mesh_radius_mm(double phi, double psi) const {
  return impl_->mesh_radius(phi, psi);
}

bool BoundSurface::in_domain(double phi, double psi) const {
  return impl_->model.grid().contains(phi, psi);
}

double BoundSurface::sigma_mm(double phi, double psi) const { return impl_->model.sigma(phi, psi); }
double BoundSurface::max_chord_error_mm() const { return impl_->max_chord; }
double BoundSurface::mean_chord_error_mm() const { return impl_->mean_chord; }
const std::vector<Eigen::Vector3d>& BoundSurface::vertices() const { return impl_->vertices; }
const std::vector<Eigen::Vector3i>& BoundSurface::triangles() const { return impl_->triangles; }
const std::vector<double>& BoundSurface::triangle_chord_errors() const {
  return impl_->triangle_chord;
}
const RetinaModel& BoundSurface::model() const { return impl_->model; }
double BoundSurface::k_sigma() const { return impl_->k_sigma; }

}  // namespace vitreo::safety
