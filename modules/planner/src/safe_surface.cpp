#include "vitreo/planner/safe_surface.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <thread>

#include "vitreo/core/geometry.hpp"

namespace vitreo::planner {
namespace {

constexpr double kMinVariance = 1e-14;  // mm^2; keeps sigma's derivatives finite
constexpr int kFanSamplesPerInterval = 8;
constexpr size_t kFanBlock = 8;  // samples per block of the nearest-sample search
// A cell's polynomials: not built, being built by one thread, or ready to read.
constexpr unsigned char kCellEmpty = 0, kCellBuilding = 1, kCellReady = 2;

// Value and derivatives (d/dtp, d/dts, second) of sum c[i * side + j] tp^i ts^j, with the
// side fixed at compile time where kSide > 0 (the loops then unroll: the surface samples of
// a plan on the prior were a third of its instructions), else `side`.
template <int kSide>
void eval_polynomial_sized(const double* c, int side, double tp, double ts, double out[6]) {
  const int n = kSide > 0 ? kSide : side;
  double v = 0.0, vp = 0.0, vs = 0.0, vpp = 0.0, vps = 0.0, vss = 0.0;
  for (int i = n - 1; i >= 0; --i) {
    // The row polynomial in ts and its derivatives (Horner).
    double r = 0.0, rs = 0.0, rss = 0.0;
    const double* row = c + i * n;
    for (int j = n - 1; j >= 0; --j) {
      rss = rss * ts + 2.0 * rs;
      rs = rs * ts + r;
      r = r * ts + row[j];
    }
    // Horner in tp over the rows.
    vpp = vpp * tp + 2.0 * vp;
    vp = vp * tp + v;
    v = v * tp + r;
    vps = vps * tp + vs;
    vs = vs * tp + rs;
    vss = vss * tp + rss;
  }
  out[0] = v;
  out[1] = vp;
  out[2] = vs;
  out[3] = vpp;
  out[4] = vps;
  out[5] = vss;
}

// The value alone.
template <int kSide>
double eval_polynomial_value_sized(const double* c, int side, double tp, double ts) {
  const int n = kSide > 0 ? kSide : side;
  double v = 0.0;
  for (int i = n - 1; i >= 0; --i) {
    const double* row = c + i * n;
    double r = 0.0;
    for (int j = n - 1; j >= 0; --j) r = r * ts + row[j];
    v = v * tp + r;
  }
  return v;
}

// The sides of degree 2 and 3 splines' mean (degree + 1) and variance (2 degree + 1)
// polynomials are unrolled; the same operations in the same order, so the same values.
void eval_polynomial(const double* c, int side, double tp, double ts, double out[6]) {
  switch (side) {
    case 3:
      return eval_polynomial_sized<3>(c, side, tp, ts, out);
    case 4:
      return eval_polynomial_sized<4>(c, side, tp, ts, out);
    case 5:
      return eval_polynomial_sized<5>(c, side, tp, ts, out);
    case 7:
      return eval_polynomial_sized<7>(c, side, tp, ts, out);
    default:
      return eval_polynomial_sized<0>(c, side, tp, ts, out);
  }
}

double eval_polynomial_value(const double* c, int side, double tp, double ts) {
  switch (side) {
    case 3:
      return eval_polynomial_value_sized<3>(c, side, tp, ts);
    case 4:
      return eval_polynomial_value_sized<4>(c, side, tp, ts);
    case 5:
      return eval_polynomial_value_sized<5>(c, side, tp, ts);
    case 7:
      return eval_polynomial_value_sized<7>(c, side, tp, ts);
    default:
      return eval_polynomial_value_sized<0>(c, side, tp, ts);
  }
}

// d(phi, psi) and its derivatives.
struct DirectionJet {
  Eigen::Vector3d d, d_p, d_s, d_pp, d_ps, d_ss;
};
DirectionJet direction_jet(double phi, double psi) {
  const double sp = std::sin(phi), cp = std::cos(phi), ss = std::sin(psi), cs = std::cos(psi);
  DirectionJet j;
  j.d = direction_of(sp, cp, ss, cs);
  j.d_p = {cp, -ss * sp, -cs * sp};
  j.d_s = {0.0, cs * cp, -ss * cp};
  j.d_pp = -j.d;
  j.d_ps = {0.0, -cs * sp, ss * sp};
  j.d_ss = {0.0, -ss * cp, -cs * cp};
  return j;
}

}  // namespace

LineDistanceBound::LineDistanceBound(const Eigen::Vector3d& p) {
  const DirectionDepth dd = to_direction_depth(p);
  phi_ = dd.phi;
  psi_ = dd.psi;
  norm2_ = p.squaredNorm();
  cos_phi_ = norm2_ > 0.0 ? std::sqrt((p.y() * p.y() + p.z() * p.z()) / norm2_) : 0.0;
}

double LineDistanceBound::squared_at_least_mm2(double phi, double psi) const {
  // phi is the latitude from the plane x = 0 and psi the longitude about x, so the haversine
  // formula hav(angle) = hav(phi - phi_p) + cos(phi) cos(phi_p) hav(psi - psi_p) holds exactly,
  // and the distance from p to the line along d is |p| sin(angle). The Taylor polynomials of
  // sin and cos that end in a negative term are below them, those that end in a positive term
  // above (for x >= 0); so hav has bounds, and sin^2(angle) = 4 hav (1 - hav) is concave in hav:
  // its least over them is at an end.
  auto sin_bounds = [](double x, double* low, double* high) {  // for x in [0, pi]
    const double y = std::min(x, M_PI - x), y2 = y * y;
    *high = y * (1.0 - y2 / 6.0 * (1.0 - y2 / 20.0));
    *low = *high - y * y2 * y2 * y2 / 5040.0;
  };
  double lat_low, lat_high, lon_low, lon_high;
  sin_bounds(0.5 * std::abs(phi - phi_), &lat_low, &lat_high);
  sin_bounds(0.5 * std::abs(psi - psi_), &lon_low, &lon_high);
  const double x2 = phi * phi;
  const double cos_low = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0));
  const double hav_low = lat_low * lat_low + cos_phi_ * std::max(0.0, cos_low) * lon_low * lon_low;
  const double hav_high = std::min(1.0, lat_high * lat_high + cos_phi_ * lon_high * lon_high);
  return norm2_ * 4.0 * std::min(hav_low * (1.0 - hav_low), hav_high * (1.0 - hav_high));
}

bool LineDistanceBound::beyond(double phi, double psi, double distance2_mm2) const {
  // The bound is below |p|^2 ((phi - phi_p)^2 + (psi - psi_p)^2): near p's direction, where most
  // trials are, that decides without it.
  const double d_phi = phi - phi_, d_psi = psi - psi_;
  if (norm2_ * (d_phi * d_phi + d_psi * d_psi) <= distance2_mm2) return false;
  // With room for the rounding of the bound and of p's angles (1e-16 rad, times |p|^2 pi).
  return squared_at_least_mm2(phi, psi) > distance2_mm2 * (1.0 + 1e-9) + 1e-14 * norm2_;
}

SafeSurface::SafeSurface(const RetinaModel& model, double k_sigma, double margin_mm)
    : d_(std::make_shared<Data>(model)), margin_(margin_mm) {
  Data* d = d_.get();
  d->k_sigma = k_sigma;
  const SplineGrid& g = d->model.grid();
  const int n = g.degree + 1;
  d->mean_side = n;
  d->var_side = 2 * g.degree + 1;
  const int cells = g.intervals_phi * g.intervals_psi;
  d->poly_stride = n * n + d->var_side * d->var_side;
  d->polys.assign(static_cast<size_t>(cells * d->poly_stride), 0.0);
  d->poly_state = std::make_unique<std::atomic<unsigned char>[]>(static_cast<size_t>(cells));
  for (int c = 0; c < cells; ++c) d->poly_state[static_cast<size_t>(c)] = kCellEmpty;
  // Monomial coefficients of the uniform basis: B_a(t) = sum_e basis[a][e] t^e (degree <= 3,
  // so the second derivative is linear).
  const AxisWeights w0 = uniform_basis_weights(g.degree, 0.0);
  const AxisWeights w1 = uniform_basis_weights(g.degree, 1.0);
  for (int a = 0; a < n; ++a) {
    const auto ua = static_cast<size_t>(a);
    d->basis[a][0] = w0.value[ua];
    d->basis[a][1] = w0.d1[ua];
    d->basis[a][2] = 0.5 * w0.d2[ua];
    d->basis[a][3] = (w1.d2[ua] - w0.d2[ua]) / 6.0;
  }
  // The closing fan and the seeds are built on first use: a re-plan never asks the margin
  // surface (only a design and the coverage grid do), and building them for it was 6 % of the
  // instructions of a re-plan's near part.
}

void SafeSurface::build_fan(Data* d) const {
  const SplineGrid& g = grid();
  // Dense samples of the four edges of the domain.
  const double phi_lo = g.phi_min_rad, phi_hi = g.phi_max_rad();
  const double psi_lo = g.psi_min_rad, psi_hi = g.psi_max_rad();
  auto make_edge = [&](bool varies_psi, double fixed, double lo, double hi, int intervals) {
    FanEdge edge;
    edge.varies_psi = varies_psi;
    edge.fixed = fixed;
    const int count = intervals * kFanSamplesPerInterval;
    for (int i = 0; i <= count; ++i) {
      const double s = lo + (hi - lo) * i / count;
      const double phi = varies_psi ? fixed : s, psi = varies_psi ? s : fixed;
      edge.params.push_back(s);
      edge.points.push_back(sampled_bound_mm(phi, psi) * direction(phi, psi));
    }
    for (size_t b = 0; b * kFanBlock < edge.points.size(); ++b) {
      const size_t first = b * kFanBlock, last = std::min(edge.points.size(), first + kFanBlock);
      const Eigen::Vector3d& middle = edge.points[(first + last) / 2];
      double reach = 0.0;
      for (size_t i = first; i < last; ++i)
        reach = std::max(reach, (edge.points[i] - middle).norm());
      edge.block_reach.push_back(reach);
    }
    return edge;
  };
  d->fan.push_back(make_edge(true, phi_lo, psi_lo, psi_hi, g.intervals_psi));
  d->fan.push_back(make_edge(true, phi_hi, psi_lo, psi_hi, g.intervals_psi));
  d->fan.push_back(make_edge(false, psi_lo, phi_lo, phi_hi, g.intervals_phi));
  d->fan.push_back(make_edge(false, psi_hi, phi_lo, phi_hi, g.intervals_phi));
}

void SafeSurface::ensure_fan() const {
  std::call_once(d_->fan_once, [this] { build_fan(d_.get()); });
}

void SafeSurface::ensure_seeds() const {
  std::call_once(d_->seeds_once, [this] { build_seeds(d_.get()); });
}

void SafeSurface::build_seeds(Data* d) const {
  const SplineGrid& g = grid();
  constexpr int kPerInterval = 1;
  const int np = g.intervals_phi * kPerInterval, ns = g.intervals_psi * kPerInterval;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = Eigen::Vector3d::Constant(-1e9);
  for (int i = 0; i <= np; ++i) {
    for (int j = 0; j <= ns; ++j) {
      const double phi = g.phi_min_rad + (g.phi_max_rad() - g.phi_min_rad) * i / np;
      const double psi = g.psi_min_rad + (g.psi_max_rad() - g.psi_min_rad) * j / ns;
      Seed seed{sampled_bound_mm(phi, psi) * direction(phi, psi), phi, psi};
      lo = lo.cwiseMin(seed.point);
      hi = hi.cwiseMax(seed.point);
      d->seeds.push_back(seed);
    }
  }
  // Every point of S lies in a seed cell; within half the cell's longer diagonal of a corner,
  // up to the cell's sag (bounded generously by a tenth of the diagonal).
  double cover = 0.0;
  for (int i = 0; i < np; ++i) {
    for (int j = 0; j < ns; ++j) {
      const Eigen::Vector3d& a = d->seeds[static_cast<size_t>(i * (ns + 1) + j)].point;
      const Eigen::Vector3d& b = d->seeds[static_cast<size_t>(i * (ns + 1) + j + 1)].point;
      const Eigen::Vector3d& c = d->seeds[static_cast<size_t>((i + 1) * (ns + 1) + j)].point;
      const Eigen::Vector3d& e = d->seeds[static_cast<size_t>((i + 1) * (ns + 1) + j + 1)].point;
      cover = std::max(cover, 0.6 * std::max((a - e).norm(), (b - c).norm()));
    }
  }
  d->seed_cover_mm = cover;
  d->bucket_size_mm = 1.0;
  d->bucket_origin = lo - Eigen::Vector3d::Constant(1e-6);
  for (int k = 0; k < 3; ++k) {
    d->buckets[k] =
        std::max(1, static_cast<int>(std::ceil((hi[k] - lo[k] + 2e-6) / d->bucket_size_mm)));
  }
  const int total = d->buckets[0] * d->buckets[1] * d->buckets[2];
  std::vector<int> bucket_of(d->seeds.size());
  d->bucket_start.assign(static_cast<size_t>(total + 1), 0);
  for (size_t s = 0; s < d->seeds.size(); ++s) {
    int idx[3];
    for (int k = 0; k < 3; ++k) {
      idx[k] = std::clamp(
          static_cast<int>((d->seeds[s].point[k] - d->bucket_origin[k]) / d->bucket_size_mm), 0,
          d->buckets[k] - 1);
    }
    bucket_of[s] = (idx[0] * d->buckets[1] + idx[1]) * d->buckets[2] + idx[2];
    ++d->bucket_start[static_cast<size_t>(bucket_of[s] + 1)];
  }
  for (int b = 0; b < total; ++b)
    d->bucket_start[static_cast<size_t>(b + 1)] += d->bucket_start[static_cast<size_t>(b)];
  d->seed_order.assign(d->seeds.size(), 0);
  std::vector<int> fill(d->bucket_start.begin(), d->bucket_start.end() - 1);
  for (size_t s = 0; s < d->seeds.size(); ++s) {
    d->seed_order[static_cast<size_t>(fill[static_cast<size_t>(bucket_of[s])]++)] =
        static_cast<int>(s);
  }
}

const SafeSurface::Seed* SafeSurface::nearest_seed(const Eigen::Vector3d& p,
                                                   double radius_mm) const {
  // Search cubic shells of buckets around p's bucket until the shell is farther than the best.
  int centre[3];
  for (int k = 0; k < 3; ++k) {
    centre[k] = static_cast<int>(std::floor((p[k] - d_->bucket_origin[k]) / d_->bucket_size_mm));
  }
  const Seed* best = nullptr;
  double best_d2 = radius_mm * radius_mm;
  const int max_ring = std::max({d_->buckets[0], d_->buckets[1], d_->buckets[2]}) + 1;
  // The buckets (i, j, k_first..k_last): a column's buckets are consecutive, so their seeds are
  // one run of seed_order (a face of the shell in one loop rather than bucket by bucket, where
  // most buckets are empty: the buckets cover a volume, the seeds a sheet).
  auto visit = [&](int i, int j, int k_first, int k_last) {
    const int b = (i * d_->buckets[1] + j) * d_->buckets[2];
    for (int s = d_->bucket_start[static_cast<size_t>(b + k_first)];
         s < d_->bucket_start[static_cast<size_t>(b + k_last + 1)]; ++s) {
      const Seed& seed = d_->seeds[static_cast<size_t>(d_->seed_order[static_cast<size_t>(s)])];
      const double d2 = (seed.point - p).squaredNorm();
      if (d2 < best_d2) {
        best_d2 = d2;
        best = &seed;
      }
    }
  };
  for (int ring = 0; ring <= max_ring; ++ring) {
    // Every point in ring `ring` is at least (ring - 1) bucket sizes away.
    const double reach = std::max(0, ring - 1) * d_->bucket_size_mm;
    if (reach * reach > best_d2) break;
    // The shell of the cube of half-width `ring` (in the order of a scan of the whole cube):
    // where i or j is on a face, every k; elsewhere only the two k faces.
    const int i0 = std::max(0, centre[0] - ring),
              i1 = std::min(d_->buckets[0] - 1, centre[0] + ring);
    const int j0 = std::max(0, centre[1] - ring),
              j1 = std::min(d_->buckets[1] - 1, centre[1] + ring);
    const int k0 = std::max(0, centre[2] - ring),
              k1 = std::min(d_->buckets[2] - 1, centre[2] + ring);
    for (int i = i0; i <= i1; ++i) {
      const bool i_face = std::abs(i - centre[0]) == ring;
      for (int j = j0; j <= j1; ++j) {
        if (i_face || std::abs(j - centre[1]) == ring) {
          if (k0 <= k1) visit(i, j, k0, k1);
        } else {
          for (const int k : {centre[2] - ring, centre[2] + ring}) {
            if (k >= 0 && k < d_->buckets[2]) visit(i, j, k, k);  // p may lie outside the box
          }
        }
      }
    }
  }
  return best;
}

const double* SafeSurface::cell_polynomials(int cell) const {
  // Built on first use: most cells are never queried by a plan.
  Data* d = d_.get();
  double* out = d->polys.data() + static_cast<size_t>(cell) * static_cast<size_t>(d->poly_stride);
  std::atomic<unsigned char>& state = d->poly_state[static_cast<size_t>(cell)];
  if (state.load(std::memory_order_acquire) == kCellReady) return out;
  unsigned char expected = kCellEmpty;
  if (state.compare_exchange_strong(expected, kCellBuilding, std::memory_order_acquire)) {
    build_cell_polynomials(cell, out);
    state.store(kCellReady, std::memory_order_release);
  } else {
    // Another thread is building it (a few microseconds).
    while (state.load(std::memory_order_acquire) != kCellReady) std::this_thread::yield();
  }
  return out;
}

void SafeSurface::build_cell_polynomials(int cell, double* out) const {
  const Data* d = d_.get();
  const SplineGrid& g = d->model.grid();
  const int n = g.degree + 1, m = n * n, side = d->var_side;
  const int i_phi = cell / g.intervals_psi, i_psi = cell % g.intervals_psi;
  const Eigen::VectorXd& cp = d->model.surface().control_points();
  // basis_of[k][q]: coefficient of t_phi^e t_psi^f (q = e n + f) in the product basis
  // function k = (a, b) of the cell.
  double basis_of[kMaxPatchSize][kMaxPatchSize];
  for (int k = 0; k < m; ++k) {
    for (int q = 0; q < m; ++q) basis_of[k][q] = d->basis[k / n][q / n] * d->basis[k % n][q % n];
  }
  int index[kMaxPatchSize];
  for (int k = 0; k < m; ++k) index[k] = g.index(i_phi + k / n, i_psi + k % n);
  for (int q = 0; q < m; ++q) {
    double c = 0.0;
    for (int k = 0; k < m; ++k) c += basis_of[k][q] * cp[index[k]];
    out[q] = c;
  }
  // The variance only matters with a bound below the mean: the margin surface (k_sigma 0) keeps
  // zeros there, and its sigma is the floor's, times 0.
  if (d->k_sigma == 0.0) return;
  // Variance: h^T C h with h = basis_of tau (tau the monomials), so its coefficients are those
  // of basis_of^T C basis_of gathered by the sum of the exponents.
  double cov[kMaxPatchSize][kMaxPatchSize];
  for (int k = 0; k < m; ++k) {
    for (int l = 0; l < m; ++l) {
      cov[k][l] =
          d->model.covariance_mm2(i_phi + k / n, i_psi + k % n, i_phi + l / n, i_psi + l % n);
    }
  }
  double cb[kMaxPatchSize][kMaxPatchSize];  // C basis_of
  for (int k = 0; k < m; ++k) {
    for (int q = 0; q < m; ++q) {
      double c = 0.0;
      for (int l = 0; l < m; ++l) c += cov[k][l] * basis_of[l][q];
      cb[k][q] = c;
    }
  }
  double* var = out + m;
  for (int q = 0; q < m; ++q) {
    for (int r = 0; r < m; ++r) {
      double c = 0.0;
      for (int k = 0; k < m; ++k) c += basis_of[k][q] * cb[k][r];
      var[(q / n + r / n) * side + (q % n + r % n)] += c;
    }
  }
}

const double* SafeSurface::polynomials_at(double phi, double psi, PatchLocation* at) const {
  const SplineGrid& g = grid();
  *at = locate(g, phi, psi);
  return cell_polynomials(at->i_phi * g.intervals_psi + at->i_psi);
}

double SafeSurface::bound_variance(double polynomial_variance) const {
  return std::max(std::max(polynomial_variance, 0.0) + d_->model.representation_variance_mm2(),
                  kMinVariance);
}

BoundSample SafeSurface::bound_sample(double phi, double psi) const {
  const SplineGrid& g = grid();
  PatchLocation at;
  const double* poly = polynomials_at(phi, psi, &at);
  const int n = d_->mean_side;
  double mean[6], var[6];
  eval_polynomial(poly, n, at.t_phi, at.t_psi, mean);
  eval_polynomial(poly + n * n, d_->var_side, at.t_phi, at.t_psi, var);
  // Per unit of t to per radian.
  const double ip = 1.0 / g.spacing_phi_rad, is = 1.0 / g.spacing_psi_rad;
  const double scale[6] = {1.0, ip, is, ip * ip, ip * is, is * is};
  for (int i = 1; i < 6; ++i) {
    mean[i] *= scale[i];
    var[i] *= scale[i];
  }
  const double q = bound_variance(var[0]);
  const double qp = var[1], qs = var[2], qpp = var[3], qps = var[4], qss = var[5];
  const double sigma = std::sqrt(q);
  const double s_p = qp / (2.0 * sigma), s_s = qs / (2.0 * sigma);
  const double s3 = 4.0 * sigma * sigma * sigma;
  const double s_pp = qpp / (2.0 * sigma) - qp * qp / s3;
  const double s_ps = qps / (2.0 * sigma) - qp * qs / s3;
  const double s_ss = qss / (2.0 * sigma) - qs * qs / s3;
  BoundSample out;
  out.r = mean[0] - d_->k_sigma * sigma;
  out.r_phi = mean[1] - d_->k_sigma * s_p;
  out.r_psi = mean[2] - d_->k_sigma * s_s;
  out.r_phi_phi = mean[3] - d_->k_sigma * s_pp;
  out.r_phi_psi = mean[4] - d_->k_sigma * s_ps;
  out.r_psi_psi = mean[5] - d_->k_sigma * s_ss;
  return out;
}

double SafeSurface::bound_value(double phi, double psi) const {
  // bound_sample's value without its derivatives (most queries need no more).
  PatchLocation at;
  const double* poly = polynomials_at(phi, psi, &at);
  const int n = d_->mean_side;
  const double mean = eval_polynomial_value(poly, n, at.t_phi, at.t_psi);
  const double var = eval_polynomial_value(poly + n * n, d_->var_side, at.t_phi, at.t_psi);
  return mean - d_->k_sigma * std::sqrt(bound_variance(var));
}

double SafeSurface::sampled_bound_mm(double phi, double psi) const {
  // The model's own basis sums: one query at a point costs far less this way than building
  // the cell's polynomials, which the seeds and the fan samples, one or a few per cell of the
  // whole domain, would otherwise force for every cell.
  return std::max(0.0, d_->k_sigma == 0.0 ? d_->model.mean(phi, psi)
                                          : d_->model.lower_bound(phi, psi, d_->k_sigma));
}

double SafeSurface::bound_radius_mm(double phi, double psi) const {
  return std::max(0.0, bound_value(phi, psi));
}

void SafeSurface::surface_point(double phi, double psi, Eigen::Vector3d* s, Eigen::Vector3d* s_phi,
                                Eigen::Vector3d* s_psi) const {
  const BoundSample b = bound_sample(phi, psi);
  const DirectionJet j = direction_jet(phi, psi);
  *s = b.r * j.d;
  if (s_phi) *s_phi = b.r_phi * j.d + b.r * j.d_p;
  if (s_psi) *s_psi = b.r_psi * j.d + b.r * j.d_s;
}

bool SafeSurface::inside(const Eigen::Vector3d& p) const {
  const DirectionDepth dd = to_direction_depth(p);
  if (dd.depth_mm <= 0.0) return false;  // the entry point is on the fan
  if (!grid().contains(dd.phi, dd.psi)) return false;
  return dd.depth_mm < bound_value(dd.phi, dd.psi);
}

// A line-search step longer than this is checked against the line bound from its first trial.
constexpr double kLongStepRad = 0.01;

ClosestPoint SafeSurface::closest_on_surface(const Eigen::Vector3d& p, double phi0,
                                             double psi0) const {
  const SplineGrid& g = grid();
  const double lo[2] = {g.phi_min_rad, g.psi_min_rad};
  const double hi[2] = {g.phi_max_rad(), g.psi_max_rad()};
  double u[2] = {phi0, psi0};
  if (!std::isfinite(u[0]) || !std::isfinite(u[1])) {
    const DirectionDepth dd = to_direction_depth(p);
    u[0] = dd.phi;
    u[1] = dd.psi;
  }
  for (int k = 0; k < 2; ++k) u[k] = std::clamp(u[k], lo[k], hi[k]);

  // Built at the first long or rejected trial: near S (most searches) none is needed, and its
  // angles of p cost an asin and an atan2.
  std::optional<LineDistanceBound> line;
  BoundSample b = bound_sample(u[0], u[1]);
  DirectionJet j = direction_jet(u[0], u[1]);
  Eigen::Vector3d e = b.r * j.d - p;
  double f = 0.5 * e.squaredNorm();
  for (int iter = 0; iter < 100; ++iter) {
    const Eigen::Vector3d sp = b.r_phi * j.d + b.r * j.d_p;
    const Eigen::Vector3d ss = b.r_psi * j.d + b.r * j.d_s;
    const Eigen::Vector3d spp = b.r_phi_phi * j.d + 2.0 * b.r_phi * j.d_p + b.r * j.d_pp;
    const Eigen::Vector3d sps =
        b.r_phi_psi * j.d + b.r_phi * j.d_s + b.r_psi * j.d_p + b.r * j.d_ps;
    const Eigen::Vector3d sss = b.r_psi_psi * j.d + 2.0 * b.r_psi * j.d_s + b.r * j.d_ss;
    const Eigen::Vector2d grad(sp.dot(e), ss.dot(e));
    Eigen::Matrix2d gn;
    gn << sp.dot(sp), sp.dot(ss), sp.dot(ss), ss.dot(ss);
    Eigen::Matrix2d hess = gn;
    hess(0, 0) += spp.dot(e);
    hess(0, 1) += sps.dot(e);
    hess(1, 0) += sps.dot(e);
    hess(1, 1) += sss.dot(e);
    // Far from S the Hessian can be indefinite: shift it to positive definite (a trust-region
    // like step) rather than dropping the curvature.
    const double tr = hess.trace(), det = hess.determinant();
    const double lambda_min = 0.5 * tr - std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
    const double floor = 1e-6 * gn.trace() + 1e-12;
    if (lambda_min < floor) hess.diagonal().array() += floor - lambda_min;
    // Active set of the box: a coordinate at a bound whose descent would leave the box is fixed.
    bool active[2];
    for (int k = 0; k < 2; ++k) {
      active[k] = (u[k] <= lo[k] && grad[k] > 0.0) || (u[k] >= hi[k] && grad[k] < 0.0);
    }
    Eigen::Vector2d step = Eigen::Vector2d::Zero();
    if (!active[0] && !active[1]) {
      step = -hess.inverse() * grad;
    } else {
      for (int k = 0; k < 2; ++k) {
        if (!active[k]) step[k] = -grad[k] / hess(k, k);
      }
    }
    if (step.lpNorm<1>() < 1e-12) break;  // converged (f cannot decrease any further)
    // Backtracking line search on f within the box; the accepted sample is the next iterate.
    // A step this short is the last of the quadratic convergence: its gain in f is below
    // f's rounding, and the search would halve it some 20 times before giving up. It is
    // taken as it is.
    const bool last = step.lpNorm<1>() < 1e-7;
    double t = 1.0;
    double trial[2] = {u[0], u[1]};
    bool moved = false;
    BoundSample bt;
    DirectionJet jt;
    Eigen::Vector3d et;
    // Where the Hessian was shifted far from S a step can be thousands of radians: its first
    // trials all clamp to the same corner of the box (on the prior, 7 million of a plan's 10
    // million surface samples were such repeats). The corner is sampled once.
    bool corner_rejected = false;
    bool sampled = false;  // a trial of this line search has been sampled
    // Halves the step after a rejected trial; false where what is left of it is negligible.
    auto halve = [&] {
      t *= 0.5;
      return !(t * step.lpNorm<1>() < 1e-13);
    };
    for (int ls = 0; ls < 30; ++ls) {
      bool corner = true;
      for (int k = 0; k < 2; ++k) {
        const double x = u[k] + t * step[k];
        corner = corner && (x <= lo[k] || x >= hi[k]);
        trial[k] = std::clamp(x, lo[k], hi[k]);
      }
      if (corner && corner_rejected) {
        t *= 0.5;
        continue;
      }
      corner_rejected = corner;
      // A trial whose direction alone puts every point of its line farther than the iterate
      // would be rejected: no sample needed (on the prior, 40 % of the trials left by the corner).
      if (!last && (ls > 0 || step.lpNorm<1>() > kLongStepRad)) {
        if (!line) line.emplace(p);
        if (line->beyond(trial[0], trial[1], 2.0 * f * (1.0 + 1e-15))) {
          if (!halve()) break;
          continue;
        }
      }
      // The first trial with the bound's derivatives (near S it is nearly always taken); after
      // a rejection the value alone decides (bound_sample's value, computed the same way), and
      // the derivatives follow for the trial taken: on the prior 40 % of the trials sampled
      // were not.
      const bool full = !sampled;
      sampled = true;
      jt = direction_jet(trial[0], trial[1]);
      if (full) bt = bound_sample(trial[0], trial[1]);
      et = (full ? bt.r : bound_value(trial[0], trial[1])) * jt.d - p;
      if (last || 0.5 * et.squaredNorm() <= f * (1.0 + 1e-15)) {
        if (!full) bt = bound_sample(trial[0], trial[1]);
        moved = true;
        break;
      }
      if (!halve()) break;
    }
    if (!moved) break;
    const double change = std::abs(trial[0] - u[0]) + std::abs(trial[1] - u[1]);
    u[0] = trial[0];
    u[1] = trial[1];
    b = bt;
    j = jt;
    e = et;
    f = 0.5 * e.squaredNorm();
    if (last || change < 1e-12) break;
  }
  ClosestPoint out;
  out.phi = u[0];
  out.psi = u[1];
  out.point = p + e;
  out.distance_mm = e.norm();
  return out;
}

double SafeSurface::edge_angle_lower_bound(const FanEdge& edge, const Eigen::Vector3d& dir) const {
  if (edge.varies_psi) {
    // Directions with fixed phi form a circle of latitude: the angle to it is the difference
    // of latitudes.
    return std::abs(std::asin(std::clamp(dir.x(), -1.0, 1.0)) - edge.fixed);
  }
  // Directions with fixed psi lie on the great circle through +-x with normal (0, cos, -sin).
  const Eigen::Vector3d normal(0.0, std::cos(edge.fixed), -std::sin(edge.fixed));
  return std::asin(std::min(1.0, std::abs(dir.dot(normal))));
}

void SafeSurface::fan_closest(const Eigen::Vector3d& p, ClosestPoint* best) const {
  ensure_fan();
  const double depth = p.norm();
  if (depth <= 0.0) {
    best->distance_mm = 0.0;
    best->point = Eigen::Vector3d::Zero();
    best->on_fan = true;
    return;
  }
  const Eigen::Vector3d dir = p / depth;
  auto segment = [&](const Eigen::Vector3d& c, Eigen::Vector3d* nearest) {
    const double cc = c.squaredNorm();
    const double t = cc > 0.0 ? std::clamp(p.dot(c) / cc, 0.0, 1.0) : 0.0;
    *nearest = t * c;
    return (p - *nearest).norm();
  };
  for (const FanEdge& edge : d_->fan) {
    const double angle = edge_angle_lower_bound(edge, dir);
    const double bound = angle >= 0.5 * M_PI ? depth : depth * std::sin(angle);
    if (bound >= best->distance_mm) continue;
    // Coarse: the nearest sample; fine: golden section on the exact edge curve around it.
    size_t arg = 0;
    double d_min = std::numeric_limits<double>::infinity();
    Eigen::Vector3d nearest;
    // Blocks of samples: the segment to a sample is within the sample's distance from the
    // block's middle sample of the segment to that one, so a block whose middle is farther
    // than the best so far by more than its reach holds no better sample (the same argmin as
    // a scan of every sample).
    for (size_t b = 0; b < edge.block_reach.size(); ++b) {
      const size_t first = b * kFanBlock, last = std::min(edge.points.size(), first + kFanBlock);
      if (segment(edge.points[(first + last) / 2], &nearest) - edge.block_reach[b] >= d_min) {
        continue;
      }
      for (size_t i = first; i < last; ++i) {
        const double d = segment(edge.points[i], &nearest);
        if (d < d_min) {
          d_min = d;
          arg = i;
        }
      }
    }
    const size_t i0 = arg > 0 ? arg - 1 : 0;
    const size_t i1 = std::min(arg + 1, edge.points.size() - 1);
    double a = edge.params[i0], b = edge.params[i1];
    auto at = [&](double s, Eigen::Vector3d* q) {
      const double phi = edge.varies_psi ? edge.fixed : s, psi = edge.varies_psi ? s : edge.fixed;
      return segment(bound_radius_mm(phi, psi) * direction(phi, psi), q);
    };
    const double ratio = 0.5 * (std::sqrt(5.0) - 1.0);
    double x1 = b - ratio * (b - a), x2 = a + ratio * (b - a);
    Eigen::Vector3d q1, q2;
    double f1 = at(x1, &q1), f2 = at(x2, &q2);
    // To 1e-10 rad: 2.5e-9 mm at 25 mm, far below the roots' tolerance.
    for (int it = 0; it < 60 && b - a > 1e-10; ++it) {
      if (f1 < f2) {
        b = x2;
        x2 = x1;
        f2 = f1;
        x1 = b - ratio * (b - a);
        f1 = at(x1, &q1);
      } else {
        a = x1;
        x1 = x2;
        f1 = f2;
        x2 = a + ratio * (b - a);
        f2 = at(x2, &q2);
      }
    }
    const double s = 0.5 * (a + b);
    Eigen::Vector3d q;
    const double d = std::min(at(s, &q), d_min);
    if (d < best->distance_mm) {
      best->distance_mm = d;
      best->point = q;
      best->on_fan = true;
      best->phi = edge.varies_psi ? edge.fixed : s;
      best->psi = edge.varies_psi ? s : edge.fixed;
    }
  }
}

ClosestPoint SafeSurface::closest(const Eigen::Vector3d& p, double cap_mm,
                                  ClosestPoint* hint) const {
  const bool warm = hint && !hint->on_fan && std::isfinite(hint->phi);
  const bool global = !warm || hint->start_only;
  if (global) ensure_seeds();
  // The nearest seed within cap + cover, looked up first: with none, every point of S is at
  // least cap away, and the Newton search is not needed at all (queries away from the wall:
  // 7 % of a plan on the prior).
  const Seed* seed = global ? nearest_seed(p, cap_mm + d_->seed_cover_mm) : nullptr;
  if (global && !seed) {
    ClosestPoint capped;
    capped.phi = capped.psi = std::nan("");
    capped.distance_mm = cap_mm;
    if (hint) *hint = capped;
    fan_closest(p, &capped);
    return capped;
  }
  ClosestPoint best =
      closest_on_surface(p, warm ? hint->phi : std::nan(""), warm ? hint->psi : std::nan(""));
  if (global) {
    // Another basin can only hold a nearer point if a seed lies within best + cover; basins
    // can be less than a knot apart where the bound folds, so try the nearest seed's unless
    // it is the same point. (The nearest within cap + cover is the nearest within that.)
    const double search = std::min(best.distance_mm, cap_mm) + d_->seed_cover_mm;
    if ((seed->point - p).squaredNorm() < search * search) {
      const double knot = grid().spacing_phi_rad;
      if (std::abs(seed->phi - best.phi) + std::abs(seed->psi - best.psi) > 0.05 * knot) {
        const ClosestPoint other = closest_on_surface(p, seed->phi, seed->psi);
        if (other.distance_mm < best.distance_mm) best = other;
      }
    }
  }
  if (hint) *hint = best;
  // Beyond the cap only the cap is returned: two starts of the search may both miss the
  // nearest basin, and a distance past the cap is then a few um too long (up to 7 um at
  // 1.6-4 mm on a bumpy bound), where the cap is a lower bound.
  best.distance_mm = std::min(best.distance_mm, cap_mm);
  fan_closest(p, &best);
  return best;
}

double SafeSurface::signed_distance_mm(const Eigen::Vector3d& p, double cap_mm,
                                       ClosestPoint* hint) const {
  const double d = closest(p, cap_mm, hint).distance_mm;
  return inside(p) ? d : -d;
}

double SafeSurface::clearance_mm(const Eigen::Vector3d& p, double cap_mm, ClosestPoint* hint,
                                 Eigen::Vector3d* gradient) const {
  const double cap = std::isfinite(cap_mm) ? cap_mm + margin_ : cap_mm;
  const ClosestPoint c = closest(p, cap, hint);
  const bool in = inside(p);
  if (gradient) {
    const Eigen::Vector3d away = p - c.point;
    const double n = away.norm();
    *gradient = (c.distance_mm < cap && n > 1e-12) ? Eigen::Vector3d((in ? 1.0 : -1.0) * away / n)
                                                   : Eigen::Vector3d::Zero();
  }
  return (in ? c.distance_mm : -c.distance_mm) - margin_;
}

}  // namespace vitreo::planner
