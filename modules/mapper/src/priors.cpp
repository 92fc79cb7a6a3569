#include "vitreo/mapper/priors.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/random.hpp"
#include "vitreo/mapper/supernodal_cholesky.hpp"

namespace vitreo {
namespace {

constexpr double kDeg = M_PI / 180.0;
// The population sample's stream of the core generator (vitreo::Rng).
constexpr uint64_t kPopulationStream = 0x5eed0fa11e5ull;

double energy_at(int degree, double tp, double ts) {
  const AxisWeights a = uniform_basis_weights(degree, tp);
  const AxisWeights b = uniform_basis_weights(degree, ts);
  double sa = 0.0, sb = 0.0;
  for (int k = 0; k <= degree; ++k) {
    sa += a.value[static_cast<size_t>(k)] * a.value[static_cast<size_t>(k)];
    sb += b.value[static_cast<size_t>(k)] * b.value[static_cast<size_t>(k)];
  }
  return sa * sb;
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

// Greville abscissa of control point i along an axis: the average of its inner knots.
double greville(double origin, double spacing, int degree, int i) {
  return origin + (i - 0.5 * (degree - 1)) * spacing;
}

// The sparsity pattern of a spline's normal matrix: control points sharing a patch.
std::vector<std::vector<int>> band_pattern(const SplineGrid& g) {
  std::vector<std::vector<int>> pattern(static_cast<size_t>(g.size()));
  const int d = g.degree;
  for (int i = 0; i < g.num_phi(); ++i) {
    for (int j = 0; j < g.num_psi(); ++j) {
      const int c = g.index(i, j);
      for (int di = -d; di <= d; ++di) {
        for (int dj = -d; dj <= d; ++dj) {
          const int ii = i + di, jj = j + dj;
          if (ii < 0 || jj < 0 || ii >= g.num_phi() || jj >= g.num_psi()) continue;
          if (g.index(ii, jj) >= c) pattern[static_cast<size_t>(c)].push_back(g.index(ii, jj));
        }
      }
    }
  }
  return pattern;
}

// Radial bump of the simulator's family: height (1 - (rho / radius)^2)^3 inside radius.
double bump(double height, double radius, double rho) {
  const double y = (rho / radius) * (rho / radius);
  if (y >= 1.0) return 0.0;
  const double one = 1.0 - y;
  return height * one * one * one;
}

// Worst error of the least-squares fit of f(x, y) [mm] by a flat spline of the given spacing,
// over a window of half-width `half` [mm] centred on the feature, for the feature at several
// offsets from the knots; the error is measured within `eval_half` of the centre (away from the
// window's edges). Samples every spacing / 12.
double flat_fit_error(int degree, double spacing, double half, double eval_half,
                      const std::function<double(double, double)>& f) {
  double worst = 0.0;
  const double offsets[][2] = {{0.0, 0.0}, {0.25, 0.0}, {0.5, 0.0}, {0.25, 0.25}, {0.5, 0.5}};
  for (const auto& off : offsets) {
    SplineGrid g;
    g.degree = degree;
    const int n = std::max(2, static_cast<int>(std::ceil(2.0 * half / spacing)));
    g.intervals_phi = g.intervals_psi = n;
    g.spacing_phi_rad = g.spacing_psi_rad = spacing;
    g.phi_min_rad = -0.5 * n * spacing + off[0] * spacing;
    g.psi_min_rad = -0.5 * n * spacing + off[1] * spacing;
    const SplineProjector fit(g);
    const Eigen::VectorXd cp = fit.fit(f);
    const BsplineSurface s(g, cp);
    const int m = 12 * n;
    for (int a = 0; a <= m; ++a) {
      for (int b = 0; b <= m; ++b) {
        const double x = g.phi_min_rad + a * (g.phi_max_rad() - g.phi_min_rad) / m;
        const double y = g.psi_min_rad + b * (g.psi_max_rad() - g.psi_min_rad) / m;
        if (std::abs(x) > eval_half || std::abs(y) > eval_half) continue;
        worst = std::max(worst, std::abs(s.value(x, y) - f(x, y)));
      }
    }
  }
  return worst;
}

}  // namespace

BasisEnergy basis_energy(int degree) {
  BasisEnergy e{1e300, 0.0};
  const int m = 200;
  for (int a = 0; a <= m; ++a) {
    for (int b = 0; b <= m; ++b) {
      const double v = energy_at(degree, double(a) / m, double(b) / m);
      e.min = std::min(e.min, v);
      e.max = std::max(e.max, v);
    }
  }
  return e;
}

double paper_prior_variance_mm2(int degree, double radius_mm, double k_two_sided) {
  const double half = radius_mm / k_two_sided;
  return half * half / basis_energy(degree).min;
}

GaussianPrior paper_prior(const SplineGrid& grid, double radius_mm, double k_two_sided) {
  GaussianPrior p;
  p.mean_mm = Eigen::VectorXd::Constant(grid.size(), radius_mm);
  p.diagonal_mm2 = Eigen::VectorXd::Constant(
      grid.size(), paper_prior_variance_mm2(grid.degree, radius_mm, k_two_sided));
  p.modes_mm.resize(grid.size(), 0);
  return p;
}

// ---------------------------------------------------------------------------------------------
// SplineProjector

SplineProjector::SplineProjector(const SplineGrid& grid) : grid_(grid) {
  const int s = grid.degree + 1;
  for (int i = 0; i < grid.intervals_phi; ++i) {
    for (int a = 0; a < s; ++a) {
      const double phi = grid.phi_min_rad + (i + (a + 0.5) / s) * grid.spacing_phi_rad;
      for (int j = 0; j < grid.intervals_psi; ++j) {
        for (int b = 0; b < s; ++b) {
          const double psi = grid.psi_min_rad + (j + (b + 0.5) / s) * grid.spacing_psi_rad;
          phi_.push_back(phi);
          psi_.push_back(psi);
          rows_.push_back(basis_row(grid, phi, psi));
        }
      }
    }
  }
  normal_ = std::make_unique<SupernodalCholesky>(grid.size(), band_pattern(grid));
  std::vector<double>& v = normal_->values();
  for (const BasisRow& h : rows_) {
    for (int a = 0; a < h.count; ++a) {
      for (int b = a; b < h.count; ++b) {
        const int slot =
            normal_->slot(h.index[static_cast<size_t>(a)], h.index[static_cast<size_t>(b)]);
        v[static_cast<size_t>(slot)] +=
            h.weight[static_cast<size_t>(a)] * h.weight[static_cast<size_t>(b)];
      }
    }
  }
  if (!normal_->factorize()) throw std::logic_error("spline projector: singular normal matrix");
}

SplineProjector::~SplineProjector() = default;

Eigen::VectorXd SplineProjector::fit(const Eigen::VectorXd& values) const {
  if (values.size() != num_samples()) throw std::invalid_argument("spline projector: wrong size");
  // A non-finite sample is an error: skipping it would need its row taken out of the normal
  // matrix too (skipped on the right-hand side only, it pulled the fit towards 0 there).
  for (int k = 0; k < num_samples(); ++k) {
    if (!std::isfinite(values[k])) {
      throw std::invalid_argument("spline projector: sample " + std::to_string(k) + " at (phi " +
                                  std::to_string(phi_[static_cast<size_t>(k)]) + ", psi " +
                                  std::to_string(psi_[static_cast<size_t>(k)]) +
                                  ") rad is not finite");
    }
  }
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(grid_.size());
  for (size_t k = 0; k < rows_.size(); ++k) {
    const BasisRow& h = rows_[k];
    for (int a = 0; a < h.count; ++a) {
      rhs[h.index[static_cast<size_t>(a)]] +=
          h.weight[static_cast<size_t>(a)] * values[static_cast<Eigen::Index>(k)];
    }
  }
  Eigen::VectorXd x(grid_.size());
  normal_->solve(rhs.data(), x.data());
  return x;
}

Eigen::VectorXd SplineProjector::fit(const std::function<double(double, double)>& r) const {
  Eigen::VectorXd values(num_samples());
  for (int k = 0; k < num_samples(); ++k)
    values[k] = r(phi_[static_cast<size_t>(k)], psi_[static_cast<size_t>(k)]);
  return fit(values);
}

// ---------------------------------------------------------------------------------------------
// Population

double PopulationEye::range_mm(const Eigen::Vector3d& d) const {
  // (t d - c)^T A (t d - c) = 1: the larger root is where the ray leaves the globe.
  const Eigen::Vector3d ad = shape * d;
  const double a = d.dot(ad);
  const double b = centre_mm.dot(ad);
  const double c = centre_mm.dot(shape * centre_mm) - 1.0;
  return (b + std::sqrt(std::max(b * b - a * c, 0.0))) / a;
}

namespace {

struct EyeParameters {
  double ax, ay, az;             // semi-axes (horizontal, vertical, axial) [mm]
  double limbus, behind;         // [mm]
  double clock;                  // [rad] around the optical axis
  double mis_x, mis_y;           // misalignment [rad]
  Eigen::Vector3d entry_offset;  // [mm], eye frame
};

PopulationEye build_eye(const EyeParameters& p, double wall) {
  // Eye frame: centre at the origin, +z anterior. The entry lies at polar angle theta from the
  // anterior pole: the limbus circle, then `behind` mm along the outer globe.
  const Eigen::Vector3d axes(p.ax, p.ay, p.az);
  const Eigen::Matrix3d a_eye = axes.cwiseInverse().cwiseAbs2().asDiagonal();
  const double outer = 0.5 * (p.ax + p.ay) + wall;
  const double theta = std::asin(std::min(1.0, p.limbus / outer)) + p.behind / outer;
  const Eigen::Vector3d u(std::sin(theta) * std::cos(p.clock), std::sin(theta) * std::sin(p.clock),
                          std::cos(theta));
  const Eigen::Vector3d entry = u / std::sqrt(u.dot(a_eye * u)) + p.entry_offset;
  // RCM frame: +z toward the centre (tilted by the misalignment), +x toward the anterior side.
  Eigen::Vector3d z = (-entry).normalized();
  Eigen::Vector3d x = (Eigen::Vector3d::UnitZ() - z.dot(Eigen::Vector3d::UnitZ()) * z).normalized();
  Eigen::Vector3d y = z.cross(x);
  z = (z + std::tan(p.mis_x) * x + std::tan(p.mis_y) * y).normalized();
  x = (x - x.dot(z) * z).normalized();
  y = z.cross(x);
  Eigen::Matrix3d r;  // columns: RCM axes in the eye frame
  r.col(0) = x;
  r.col(1) = y;
  r.col(2) = z;
  PopulationEye eye;
  eye.shape = r.transpose() * a_eye * r;
  eye.centre_mm = r.transpose() * (-entry);
  return eye;
}

EyeParameters mean_parameters(const AnatomicalPriorConfig& c) {
  return EyeParameters{c.horizontal_semi_axis_mm[0],
                       c.vertical_semi_axis_mm[0],
                       c.axial_semi_axis_mm[0],
                       c.limbus_radius_mm[0],
                       c.behind_limbus_mm[0],
                       0.0,
                       0.0,
                       0.0,
                       Eigen::Vector3d::Zero()};
}

}  // namespace

PopulationEye nominal_population_eye(const AnatomicalPriorConfig& config) {
  return build_eye(mean_parameters(config), config.wall_thickness_mm);
}

std::vector<PopulationEye> sample_population(const AnatomicalPriorConfig& c, int count,
                                             uint64_t seed) {
  // The core generator, not std:: distributions: the prior (and so every bound the stack keeps
  // from the retina) must be the same for a seed on every standard library.
  Rng rng(seed, kPopulationStream);
  std::vector<PopulationEye> eyes;
  eyes.reserve(static_cast<size_t>(count));
  for (int k = 0; k < count; ++k) {
    EyeParameters p = mean_parameters(c);
    p.ax += c.horizontal_semi_axis_mm[1] * rng.normal();
    p.ay += c.vertical_semi_axis_mm[1] * rng.normal();
    p.az += c.axial_semi_axis_mm[1] * rng.normal();
    p.limbus += c.limbus_radius_mm[1] * rng.normal();
    p.behind += c.behind_limbus_mm[1] * rng.normal();
    p.clock = rng.uniform(0.0, 2.0 * M_PI);
    p.mis_x = c.misalignment_sd_deg * kDeg * rng.normal();
    p.mis_y = c.misalignment_sd_deg * kDeg * rng.normal();
    for (int i = 0; i < 3; ++i) p.entry_offset[i] = c.entry_offset_sd_mm * rng.normal();
    eyes.push_back(build_eye(p, c.wall_thickness_mm));
  }
  return eyes;
}

GaussianPrior anatomical_prior(const SplineGrid& grid, const AnatomicalPriorConfig& config,
                               uint64_t seed, AnatomicalPriorReport* report) {
  const SplineProjector projector(grid);
  const std::vector<PopulationEye> eyes = sample_population(config, config.samples, seed);
  const int n = grid.size(), k = config.samples;
  std::vector<Eigen::Vector3d> dirs(static_cast<size_t>(projector.num_samples()));
  for (int s = 0; s < projector.num_samples(); ++s) {
    dirs[static_cast<size_t>(s)] = direction(projector.sample_phi(s), projector.sample_psi(s));
  }
  Eigen::MatrixXd fits(n, k);
  Eigen::VectorXd values(projector.num_samples());
  for (int e = 0; e < k; ++e) {
    for (int s = 0; s < projector.num_samples(); ++s) {
      values[s] = eyes[static_cast<size_t>(e)].range_mm(dirs[static_cast<size_t>(s)]);
    }
    fits.col(e) = projector.fit(values);
  }
  GaussianPrior prior;
  prior.mean_mm = fits.rowwise().mean();
  fits.colwise() -= prior.mean_mm;
  // Principal components from the k x k Gram matrix (k << N).
  const Eigen::MatrixXd gram = fits.transpose() * fits / (k - 1);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gram);
  const int kept = config.modes;
  prior.modes_mm.resize(n, kept);
  double total = eig.eigenvalues().cwiseMax(0.0).sum(), explained = 0.0;
  for (int m = 0; m < kept; ++m) {
    const int col = k - 1 - m;  // eigenvalues ascend
    const double lambda = std::max(eig.eigenvalues()[col], 0.0);
    explained += lambda;
    // Mode = X v / sqrt(k - 1): its outer product is the component lambda of the covariance.
    prior.modes_mm.col(m) = fits * eig.eigenvectors().col(col) / std::sqrt(double(k - 1));
  }
  // The covariance the kept modes leave out, per control point.
  Eigen::VectorXd residual = (fits.array().square().rowwise().sum() / (k - 1)).matrix();
  residual -= prior.modes_mm.array().square().rowwise().sum().matrix();
  prior.modes_mm *= config.mode_inflation;
  // Diagonal: local departures (near and far sigma, blended by the nominal range) and the
  // left-out population covariance, both divided by min sum h^2 so that the point variance
  // sum h^2 D reaches them everywhere in a patch.
  const double emin = basis_energy(grid.degree).min;
  prior.diagonal_mm2.resize(n);
  double max_res = 0.0;
  for (int c = 0; c < n; ++c) {
    const double blend = smoothstep((prior.mean_mm[c] - config.near_range_mm) /
                                    (config.far_range_mm - config.near_range_mm));
    const double local = config.near_local_sigma_mm +
                         blend * (config.far_local_sigma_mm - config.near_local_sigma_mm);
    const double res = std::max(residual[c], 0.0) * config.mode_inflation * config.mode_inflation;
    max_res = std::max(max_res, res);
    prior.diagonal_mm2[c] = (local * local + res) / emin;
  }
  if (report) {
    report->mode_sigma_mm = prior.modes_mm.cwiseAbs().colwise().maxCoeff().transpose();
    report->explained_fraction = total > 0.0 ? explained / total : 1.0;
    report->max_residual_sigma_mm = std::sqrt(max_res);
  }
  return prior;
}

GaussianPrior shifted_surface_prior(const SplineGrid& grid, const Eigen::VectorXd& mean_mm,
                                    double shift_sigma_mm, double local_sigma_mm) {
  // Range change of a globe through the entry under a small shift delta of its centre c:
  //   dr = 2 d . delta - (c . delta) / (d . c)   (sphere, first order),
  // with c estimated from the surface itself (r = 2 c . d fitted at the control points), and
  // 1 / (d . c) capped where rays graze the globe near the entry.
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  for (int i = 0; i < grid.num_phi(); ++i) {
    for (int j = 0; j < grid.num_psi(); ++j) {
      const Eigen::Vector3d d =
          direction(greville(grid.phi_min_rad, grid.spacing_phi_rad, grid.degree, i),
                    greville(grid.psi_min_rad, grid.spacing_psi_rad, grid.degree, j));
      ata += 4.0 * d * d.transpose();
      atb += 2.0 * d * mean_mm[grid.index(i, j)];
    }
  }
  const Eigen::Vector3d c = ata.ldlt().solve(atb);
  const SplineProjector projector(grid);
  GaussianPrior p;
  p.mean_mm = mean_mm;
  p.modes_mm.resize(grid.size(), 3);
  for (int axis = 0; axis < 3; ++axis) {
    const Eigen::Vector3d delta = shift_sigma_mm * Eigen::Vector3d::Unit(axis);
    p.modes_mm.col(axis) = projector.fit([&](double phi, double psi) {
      const Eigen::Vector3d d = direction(phi, psi);
      const double dc = std::max(d.dot(c), 0.2 * c.norm());
      return 2.0 * d.dot(delta) - c.dot(delta) / dc;
    });
  }
  p.diagonal_mm2 = Eigen::VectorXd::Constant(
      grid.size(), local_sigma_mm * local_sigma_mm / basis_energy(grid.degree).min);
  return p;
}

double representation_error_mm(const RepresentationConfig& c, int degree, double spacing_mm) {
  const double h = spacing_mm;
  double fovea = 0.0, disc = 0.0, deviation = 0.0;
  if (c.fovea_depth_mm > 0.0) {
    const double half = c.fovea_radius_mm + 3.0 * h;
    fovea = flat_fit_error(degree, h, half, half, [&](double x, double y) {
      return bump(c.fovea_depth_mm, c.fovea_radius_mm, std::hypot(x, y));
    });
  }
  if (c.cup_depth_mm > 0.0 || c.disc_rim_height_mm > 0.0) {
    const double half = c.disc_radius_mm + 3.0 * h;
    disc = flat_fit_error(degree, h, half, half, [&](double x, double y) {
      const double rho = std::hypot(x, y);
      return bump(-c.disc_rim_height_mm, c.disc_radius_mm, rho) +
             bump(c.cup_depth_mm, c.cup_radius_mm, rho);
    });
  }
  if (c.deviation_amplitude_mm > 0.0) {
    // A band-limited field on a lattice of spacing L has its shortest features ~2 L long: a
    // product of sines of wavelength 2 L and the full amplitude is the worst such feature.
    const double k = M_PI / c.deviation_spacing_mm;
    const double half = 2.0 * c.deviation_spacing_mm + 3.0 * h;
    deviation = flat_fit_error(degree, h, half, c.deviation_spacing_mm, [&](double x, double y) {
      return c.deviation_amplitude_mm * std::sin(k * x + 0.3) * std::sin(k * y + 0.7);
    });
  }
  // The disc and the fovea do not overlap; the deviations may lie on either.
  return c.margin * (std::max(fovea, disc) + deviation);
}

double representation_variance_mm2(const RepresentationConfig& config, int degree,
                                   double spacing_mm, double k_two_sided) {
  const double s = representation_error_mm(config, degree, spacing_mm) / k_two_sided;
  return s * s;
}

}  // namespace vitreo
