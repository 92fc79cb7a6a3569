#include "vitreo/mapper/batch_fit.hpp"

#include <ceres/ceres.h>

#include <cmath>
#include <memory>
#include <stdexcept>

#include "vitreo/core/geometry.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/mapper/priors.hpp"

namespace vitreo {
namespace {

// (z - h x) / sqrt(R) over the patch's control points, each a parameter block of size 1.
class ScanResidual final : public ceres::CostFunction {
 public:
  ScanResidual(const BasisRow& h, double z, double inv_sigma)
      : h_(h), z_(z), inv_sigma_(inv_sigma) {
    set_num_residuals(1);
    for (int k = 0; k < h.count; ++k) mutable_parameter_block_sizes()->push_back(1);
  }
  bool Evaluate(double const* const* x, double* residual, double** jacobians) const override {
    double hx = 0.0;
    for (int k = 0; k < h_.count; ++k) hx += h_.weight[static_cast<size_t>(k)] * x[k][0];
    residual[0] = (z_ - hx) * inv_sigma_;
    if (jacobians) {
      for (int k = 0; k < h_.count; ++k) {
        if (jacobians[k]) jacobians[k][0] = -h_.weight[static_cast<size_t>(k)] * inv_sigma_;
      }
    }
    return true;
  }

 private:
  BasisRow h_;
  double z_, inv_sigma_;
};

// (x_c - m_c - U_c a) / sqrt(D_c): blocks x_c (1) and, with modes, a (k).
class PriorResidual final : public ceres::CostFunction {
 public:
  PriorResidual(double mean, double inv_sigma, Eigen::VectorXd modes)
      : mean_(mean), inv_sigma_(inv_sigma), modes_(std::move(modes)) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(1);
    if (modes_.size() > 0)
      mutable_parameter_block_sizes()->push_back(static_cast<int>(modes_.size()));
  }
  bool Evaluate(double const* const* x, double* residual, double** jacobians) const override {
    double v = x[0][0] - mean_;
    for (Eigen::Index m = 0; m < modes_.size(); ++m) v -= modes_[m] * x[1][m];
    residual[0] = v * inv_sigma_;
    if (jacobians) {
      if (jacobians[0]) jacobians[0][0] = inv_sigma_;
      if (modes_.size() > 0 && jacobians[1]) {
        for (Eigen::Index m = 0; m < modes_.size(); ++m) jacobians[1][m] = -modes_[m] * inv_sigma_;
      }
    }
    return true;
  }

 private:
  double mean_, inv_sigma_;
  Eigen::VectorXd modes_;
};

// a ~ N(0, I): residual a.
class ModePrior final : public ceres::CostFunction {
 public:
  explicit ModePrior(int k) : k_(k) {
    set_num_residuals(k);
    mutable_parameter_block_sizes()->push_back(k);
  }
  bool Evaluate(double const* const* x, double* residual, double** jacobians) const override {
    for (int m = 0; m < k_; ++m) residual[m] = x[0][m];
    if (jacobians && jacobians[0]) {
      for (int i = 0; i < k_ * k_; ++i) jacobians[0][i] = 0.0;
      for (int m = 0; m < k_; ++m) jacobians[0][m * k_ + m] = 1.0;
    }
    return true;
  }

 private:
  int k_;
};

// Distance of p from the sphere (centre, radius).
struct SphereResidual {
  explicit SphereResidual(const Eigen::Vector3d& p) : p_(p) {}
  template <typename T>
  bool operator()(const T* centre, const T* radius, T* residual) const {
    const T dx = T(p_.x()) - centre[0], dy = T(p_.y()) - centre[1], dz = T(p_.z()) - centre[2];
    residual[0] = ceres::sqrt(dx * dx + dy * dy + dz * dz) - radius[0];
    return true;
  }
  Eigen::Vector3d p_;
};

ceres::Solver::Options linear_options() {
  // The problem is linear: one Gauss-Newton step solves it. A huge initial trust region makes
  // Levenberg-Marquardt take that step undamped.
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  o.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  o.initial_trust_region_radius = 1e16;
  o.max_trust_region_radius = 1e32;
  o.min_lm_diagonal = 1e-32;
  o.max_num_iterations = 5;
  o.function_tolerance = 1e-16;
  o.gradient_tolerance = 1e-20;
  o.parameter_tolerance = 1e-16;
  o.num_threads = 1;
  o.logging_type = ceres::SILENT;
  return o;
}

}  // namespace

BatchFitResult batch_fit(const SplineGrid& grid, const GaussianPrior& prior,
                         const std::vector<RangeScan>& scans, const BatchFitOptions& options) {
  if (const std::string problem = prior.validate(grid.size()); !problem.empty()) {
    throw std::invalid_argument("batch fit: " + problem);
  }
  const int n = grid.size(), k = prior.num_modes();
  // One buffer, the control points first and the mode amplitudes after them: Ceres orders
  // parameter blocks by their addresses (the covariance's columns among them), and two
  // allocations would put the amplitudes before or after the points as the heap had it.
  std::vector<double> parameters(static_cast<size_t>(n + std::max(k, 1)), 0.0);
  std::copy(prior.mean_mm.data(), prior.mean_mm.data() + n, parameters.begin());
  double* const x = parameters.data();
  double* const a = parameters.data() + n;
  ceres::Problem::Options po;
  ceres::Problem problem(po);
  for (int c = 0; c < n; ++c) {
    std::vector<double*> blocks = {&x[c]};
    Eigen::VectorXd modes;
    if (k > 0) {
      modes = prior.modes_mm.row(c).transpose();
      blocks.push_back(a);
    }
    problem.AddResidualBlock(
        new PriorResidual(prior.mean_mm[c], 1.0 / std::sqrt(prior.diagonal_mm2[c]), modes), nullptr,
        blocks);
  }
  if (k > 0) problem.AddResidualBlock(new ModePrior(k), nullptr, a);
  const double inv_sigma = 1.0 / std::sqrt(options.measurement_variance_mm2);
  for (const RangeScan& s : scans) {
    if (!grid.contains(s.phi_rad, s.psi_rad) || !std::isfinite(s.r_mm)) continue;
    const BasisRow h = basis_row(grid, s.phi_rad, s.psi_rad);
    std::vector<double*> blocks;
    for (int j = 0; j < h.count; ++j) blocks.push_back(&x[h.index[static_cast<size_t>(j)]]);
    problem.AddResidualBlock(new ScanResidual(h, s.r_mm, inv_sigma), nullptr, blocks);
  }
  ceres::Solver::Summary summary;
  ceres::Solve(linear_options(), &problem, &summary);
  BatchFitResult result;
  result.control_points_mm = Eigen::Map<const Eigen::VectorXd>(x, n);
  result.converged = summary.IsSolutionUsable();
  result.iterations = static_cast<int>(summary.iterations.size());
  result.report = summary.BriefReport();
  if (options.covariance_band) {
    const CovarianceBand layout(grid);
    std::vector<std::pair<const double*, const double*>> pairs;
    std::vector<std::pair<int, int>> where;  // (control point, slot)
    for (int i = 0; i < grid.num_phi(); ++i) {
      for (int j = 0; j < grid.num_psi(); ++j) {
        for (int s = 0; s < layout.width(); ++s) {
          const int ii = i + layout.offsets()[static_cast<size_t>(s)].first;
          const int jj = j + layout.offsets()[static_cast<size_t>(s)].second;
          if (ii < 0 || jj < 0 || ii >= grid.num_phi() || jj >= grid.num_psi()) continue;
          pairs.emplace_back(&x[grid.index(i, j)], &x[grid.index(ii, jj)]);
          where.emplace_back(grid.index(i, j), s);
        }
      }
    }
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::SPARSE_QR;
    co.num_threads = 1;
    ceres::Covariance covariance(co);
    result.covariance_band_mm2.assign(static_cast<size_t>(n) * static_cast<size_t>(layout.width()),
                                      0.0);
    if (covariance.Compute(pairs, &problem)) {
      for (size_t p = 0; p < pairs.size(); ++p) {
        double v = 0.0;
        covariance.GetCovarianceBlock(pairs[p].first, pairs[p].second, &v);
        result.covariance_band_mm2[static_cast<size_t>(where[p].first) *
                                       static_cast<size_t>(layout.width()) +
                                   static_cast<size_t>(where[p].second)] = v;
      }
    } else {
      result.converged = false;
      result.report += " (covariance failed)";
    }
  }
  return result;
}

double GlobeFit::range_mm(const Eigen::Vector3d& d) const {
  const double b = d.dot(centre_mm);
  const double disc = b * b - centre_mm.squaredNorm() + radius_mm * radius_mm;
  return b + std::sqrt(std::max(disc, 0.0));
}

GlobeFit robust_globe_fit(const std::vector<RangeScan>& scans, const GlobeFitOptions& options) {
  GlobeFit fit;
  double centre[3] = {options.initial_centre_mm.x(), options.initial_centre_mm.y(),
                      options.initial_centre_mm.z()};
  double radius = options.initial_radius_mm;
  ceres::Problem problem;
  for (const RangeScan& s : scans) {
    if (!std::isfinite(s.r_mm) || !std::isfinite(s.phi_rad) || !std::isfinite(s.psi_rad)) continue;
    ceres::LossFunction* loss = nullptr;
    if (options.loss == GlobeFitOptions::Loss::kCauchy)
      loss = new ceres::CauchyLoss(options.loss_scale_mm);
    if (options.loss == GlobeFitOptions::Loss::kHuber)
      loss = new ceres::HuberLoss(options.loss_scale_mm);
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<SphereResidual, 1, 3, 1>(
                                 new SphereResidual(s.r_mm * direction(s.phi_rad, s.psi_rad))),
                             loss, centre, &radius);
  }
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.max_num_iterations = 100;
  o.function_tolerance = 1e-14;
  o.parameter_tolerance = 1e-12;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  fit.centre_mm = Eigen::Vector3d(centre[0], centre[1], centre[2]);
  fit.radius_mm = radius;
  fit.converged = summary.termination_type == ceres::CONVERGENCE;
  fit.iterations = static_cast<int>(summary.iterations.size());
  return fit;
}

GaussianPrior centred_prior(const SplineGrid& grid, const GaussianPrior& prior,
                            const GlobeFit& fit) {
  GaussianPrior p = prior;
  const SplineProjector projector(grid);
  p.mean_mm =
      projector.fit([&](double phi, double psi) { return fit.range_mm(direction(phi, psi)); });
  return p;
}

}  // namespace vitreo
