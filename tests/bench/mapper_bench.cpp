// vitreo-bench-mapper: cost of the retina filter per A-scan and per published model, against the
// plain dense Kalman filter (eqs. 14-18). Self-reporting (wall time inside the executable only);
// prints the markdown tables of docs/bench-retina.md.
//
//   vitreo-bench-mapper [--quick]
//
// Scans follow the tip: sweeps at 7e-4 rad per scan (5 mm/s at ~10 mm depth, 700 Hz), lines
// 0.02 rad apart. A model is published every 350 scans: 20 publications per second of processing
// at 7,000 scans/s. Publication = flush (fold the batch) + fill RETINA_MODEL + encode.
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/mapper/covariance_filter.hpp"
#include "vitreo/mapper/information_filter.hpp"
#include "vitreo/retina_model_t.hpp"

namespace {

using namespace vitreo;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// A square grid of side x side control points over the reachable domain.
SplineGrid grid_of(int side, int degree) {
  SplineGrid g;
  g.degree = degree;
  g.intervals_phi = g.intervals_psi = side - degree;
  g.phi_min_rad = g.psi_min_rad = -1.35;
  g.spacing_phi_rad = g.spacing_psi_rad = 2.7 / (side - degree);
  return g;
}

GaussianPrior prior_of(const SplineGrid& g, int modes) {
  GaussianPrior p;
  const int n = g.size();
  p.mean_mm = Eigen::VectorXd::Constant(n, 15.0);
  p.diagonal_mm2 = Eigen::VectorXd::Constant(n, 0.05);
  p.modes_mm = Eigen::MatrixXd::Zero(n, modes);
  for (int m = 0; m < modes; ++m) {
    for (int i = 0; i < g.num_phi(); ++i) {
      for (int j = 0; j < g.num_psi(); ++j) {
        p.modes_mm(g.index(i, j), m) =
            0.5 * std::cos(0.1 * (m + 1) * i) * std::sin(0.07 * (m + 2) * j + m);
      }
    }
  }
  return p;
}

struct ScanSource {
  explicit ScanSource(bool random) : random_(random), rng_(42) {}
  void next(double* phi, double* psi, double* z) {
    if (random_) {
      std::uniform_real_distribution<double> u(-1.3, 1.3);
      *phi = u(rng_);
      *psi = u(rng_);
    } else {
      phi_ += dir_ * 7e-4;
      if (phi_ > 1.2 || phi_ < -1.2) {
        dir_ = -dir_;
        psi_ += 0.02;
        if (psi_ > 1.2) psi_ = -1.2;
      }
      *phi = phi_;
      *psi = psi_;
    }
    *z = 15.0 + 0.3 * std::sin(3.0 * *phi) * std::cos(2.0 * *psi) + noise_(rng_);
  }
  bool random_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_{0.0, 0.0221};
  double phi_ = -1.2, psi_ = -1.2, dir_ = 1.0;
};

struct Timing {
  double update_us = 0.0;   // per scan, publications excluded
  double publish_ms = 0.0;  // mean per publication
  double publish_max_ms = 0.0;
  double scans_per_s = 0.0;  // including publication
};

void publish(RetinaFilter& f, double t, vitreo::retina_model_t* msg, std::vector<uint8_t>* buffer) {
  f.flush(t);
  const SplineGrid& g = f.grid();
  msg->degree = static_cast<int8_t>(g.degree);
  msg->num_phi = g.num_phi();
  msg->num_psi = g.num_psi();
  msg->num_control_points = g.size();
  msg->control_points_mm.assign(f.control_points().data(), f.control_points().data() + g.size());
  msg->band_width =
      static_cast<int32_t>(f.covariance_band().size() / static_cast<size_t>(g.size()));
  msg->num_band_values = static_cast<int32_t>(f.covariance_band().size());
  msg->covariance_band_mm2 = f.covariance_band();
  const int size = msg->getEncodedSize();
  if (static_cast<int>(buffer->size()) < size) buffer->resize(static_cast<size_t>(size));
  msg->encode(buffer->data(), 0, size);
}

Timing run(RetinaFilter& f, int scans, int per_publication, bool random) {
  ScanSource source(random);
  vitreo::retina_model_t msg{};
  std::vector<uint8_t> buffer;
  Timing t;
  double update_s = 0.0, publish_s = 0.0;
  int publications = 0;
  for (int k = 0; k < scans; ++k) {
    double phi, psi, z;
    source.next(&phi, &psi, &z);
    const BasisRow h = basis_row(f.grid(), phi, psi);
    const auto a = Clock::now();
    f.update(h, z, k / 700.0, 25.0);
    update_s += seconds_since(a);
    if (k % per_publication == per_publication - 1) {
      const auto b = Clock::now();
      publish(f, k / 700.0, &msg, &buffer);
      const double s = seconds_since(b);
      publish_s += s;
      t.publish_max_ms = std::max(t.publish_max_ms, 1e3 * s);
      ++publications;
    }
  }
  t.update_us = 1e6 * update_s / scans;
  t.publish_ms = publications ? 1e3 * publish_s / publications : 0.0;
  t.scans_per_s = scans / (update_s + publish_s);
  return t;
}

// The plain dense filter: microseconds per update (eqs. 14-18 with Q dt, K = P h^T S^-1).
double dense_us(const SplineGrid& g, const GaussianPrior& prior, double q, int updates) {
  const int n = g.size();
  Eigen::MatrixXd p = prior.modes_mm * prior.modes_mm.transpose();
  p.diagonal() += prior.diagonal_mm2;
  Eigen::VectorXd x = prior.mean_mm, ph(n);
  ScanSource source(false);
  const auto start = Clock::now();
  for (int k = 0; k < updates; ++k) {
    double phi, psi, z;
    source.next(&phi, &psi, &z);
    const BasisRow h = basis_row(g, phi, psi);
    if (q > 0.0) p.diagonal().array() += q / 700.0;
    ph.setZero();
    double hx = 0.0;
    for (int j = 0; j < h.count; ++j) {
      ph += h.weight[static_cast<size_t>(j)] * p.col(h.index[static_cast<size_t>(j)]);
      hx += h.weight[static_cast<size_t>(j)] * x[h.index[static_cast<size_t>(j)]];
    }
    double s = 0.000488;
    for (int j = 0; j < h.count; ++j)
      s += h.weight[static_cast<size_t>(j)] * ph[h.index[static_cast<size_t>(j)]];
    x += ph * ((z - hx) / s);
    p.noalias() -= (ph / s) * ph.transpose();
  }
  return 1e6 * seconds_since(start) / updates;
}

}  // namespace

int main(int argc, char** argv) {
  vitreo::CommandLine cli("vitreo-bench-mapper", "The mapper's update and publication costs.");
  cli.flag("quick", "7000 scans instead of 35000");
  if (!cli.parse(argc, argv)) return cli.exit_code();
  const bool quick = cli.is_set("quick");
  const int scans = quick ? 7000 : 35000;
  const int per_publication = 350;

  std::printf("## Update and publication cost\n\n");
  std::printf("Sweeping scans, one publication per %d scans; k = 10 prior modes for q = 0.\n\n",
              per_publication);
  std::printf(
      "| form | degree | N | update [us/scan] | publication [ms] mean / max | scans/s incl. "
      "publication | dense oracle [us/scan] | speed-up |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  for (int degree : {2, 3}) {
    for (int side : {10, 20, 32, 40, 60}) {
      const SplineGrid g = grid_of(side, degree);
      const int n = g.size();
      for (double q : {0.0, 1e-5}) {
        if (q > 0.0 && n > 1600) continue;  // the dense form's 8 N^2 bytes and N^2 |T| folds
        FilterOptions options;
        options.process_noise_mm2_per_s = q;
        const GaussianPrior prior = prior_of(g, q > 0.0 ? 0 : 10);
        std::unique_ptr<RetinaFilter> f;
        if (q > 0.0) {
          f = std::make_unique<DenseCovarianceFilter>(g, options, prior);
        } else {
          f = std::make_unique<InformationFilter>(g, options, prior);
        }
        const Timing t = run(*f, scans, per_publication, false);
        const int oracle_updates =
            std::max(50, std::min(3000, static_cast<int>(4e9 / (double(n) * n))));
        const double oracle =
            dense_us(g, prior, q, quick ? oracle_updates / 4 + 10 : oracle_updates);
        const double fast = 1e6 / t.scans_per_s;
        std::printf("| %s | %d | %d | %.2f | %.2f / %.2f | %.0f | %.0f | %.0fx |\n",
                    q > 0.0 ? "covariance, q > 0" : "information, q = 0", degree, n, t.update_us,
                    t.publish_ms, t.publish_max_ms, t.scans_per_s, oracle, oracle / fast);
        std::fflush(stdout);
      }
    }
  }

  std::printf("\n## Worst case: scans at random positions (every scan a new patch)\n\n");
  std::printf(
      "| form | degree | N | update [us/scan] | publication [ms] | scans/s incl. publication |\n");
  std::printf("|---|---|---|---|---|---|\n");
  for (int side : {32, 60}) {
    const SplineGrid g = grid_of(side, 2);
    InformationFilter f(g, FilterOptions{}, prior_of(g, 10));
    const Timing t = run(f, quick ? 3500 : 14000, per_publication, true);
    std::printf("| information, q = 0 | 2 | %d | %.2f | %.2f | %.0f |\n", g.size(), t.update_us,
                t.publish_ms, t.scans_per_s);
  }

  std::printf("\n## Real-time rate: one publication per 35 scans (20 Hz at 700 Hz)\n\n");
  std::printf(
      "| form | degree | N | update [us/scan] | publication [ms] mean / max | CPU share at 700 Hz "
      "|\n");
  std::printf("|---|---|---|---|---|---|\n");
  for (int degree : {2, 3}) {
    const SplineGrid g = grid_of(60, degree);
    InformationFilter f(g, FilterOptions{}, prior_of(g, 10));
    const Timing t = run(f, quick ? 3500 : 14000, 35, false);
    const double cpu = 700.0 * t.update_us * 1e-6 + 20.0 * t.publish_ms * 1e-3;
    std::printf("| information, q = 0 | %d | %d | %.2f | %.2f / %.2f | %.1f %% |\n", degree,
                g.size(), t.update_us, t.publish_ms, t.publish_max_ms, 100.0 * cpu);
  }
  return 0;
}
