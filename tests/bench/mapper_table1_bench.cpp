// vitreo-bench-mapper-table1: the paper's Table I experiment with the mapper's own filter.
//
//   vitreo-bench-mapper-table1 [SPECTRALIS_CSV]
//
// Sections on a 10.74 mm globe seen from the entry point (arc length on the far wall is 2 R per
// radian of direction angle), scanned along their length with Gaussian noise of 22.1 um:
//  - fovea: a pit 0.25 mm deep whose depth changes over 1.3 mm (raised cosine of radius
//    1.3 mm), in the middle of a 9 mm line, 12,000 scans;
//  - line 1: 9 mm with smooth deviations up to 0.41 mm, 39,000 scans;
//  - line 2: 18 mm with smooth deviations up to 0.41 mm, 45,000 scans;
//  - OCT: the measured ILM of a Spectralis line scan through a fovea (to the optic disc's rim),
//    its linear trend removed (OCT flattens curvature) and laid on the globe, 12,000 scans.
// Degree 2, the paper's diagonal prior (derived P0), spacings 1, 3, 6, 9 and 18 mm. Where a
// feature falls between the knots matters (a pit centred in a knot interval fits far better than
// one on a knot), so every section is fitted at 8 offsets of the knot grid, uniform over one knot
// interval. Reported: RMS of the fit error along the section (the paper's sigma), mean over the
// offsets and worst offset; the largest error; and the smallest share of the section inside the
// published 99.99 % band over the offsets, with and without the representation variance.
#include <Eigen/Core>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/config/mapper_config.hpp"
#include "vitreo/core/files.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/retina_model.hpp"
#include "vitreo/mapper/information_filter.hpp"
#include "vitreo/mapper/priors.hpp"

namespace {

using namespace vitreo;

constexpr double kR = 10.74;
constexpr double kPhiCentre = -0.25, kPsiCentre = 0.05;
constexpr double kK2 = 3.8905918864131;

struct Section {
  std::string name;
  double length_mm;
  int scans;
  std::function<double(double s_mm, double t_mm)> feature;  // outward [mm] at (along, across)
};

double globe(double phi, double psi) { return 2.0 * kR * direction(phi, psi).z(); }

// Smooth deviations: three sinusoids of 6-20 mm wavelength scaled to a largest |value| of 0.41
// mm over the section.
std::function<double(double, double)> deviations(double length, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> wl(6.0, 20.0), ph(0.0, 2.0 * M_PI), amp(0.5, 1.0);
  double k[3], p[3], a[3];
  for (int i = 0; i < 3; ++i) {
    k[i] = 2.0 * M_PI / wl(rng);
    p[i] = ph(rng);
    a[i] = amp(rng);
  }
  auto raw = [=](double s) {
    double v = 0.0;
    for (int i = 0; i < 3; ++i) v += a[i] * std::sin(k[i] * s + p[i]);
    return v;
  };
  double largest = 0.0;
  for (int i = 0; i <= 1000; ++i)
    largest = std::max(largest, std::abs(raw(-0.5 * length + length * i / 1000.0)));
  const double scale = 0.41 / largest;
  return [=](double s, double /*t*/) { return scale * raw(s); };
}

double pit(double s, double t) {
  const double rho = std::hypot(s, t);
  return rho >= 1.3 ? 0.0 : 0.25 * 0.5 * (1.0 + std::cos(M_PI * rho / 1.3));
}

// The Spectralis ILM profile [mm], x centred on the line, linear trend removed.
// A bad file throws, naming it (and the line): guarded_main prints it and exits 1.
std::function<double(double, double)> oct_profile(const std::string& path, double* length) {
  if (const std::string why = vitreo::why_unreadable(path); !why.empty())
    throw std::runtime_error("cannot read the OCT profile " + path + " (" + why + ")");
  std::ifstream in(path);
  std::vector<double> xs, ys;
  std::string line;
  int line_number = 0;
  // A field as a finite number, or (the file's "no segmentation", any case) NaN; anything else
  // is an error naming the file and the line.
  auto field_value = [&](const std::string& text, const char* what) {
    std::string lower = text;
    for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (lower == "nan") return std::nan("");
    char* end = nullptr;
    const double value = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || !std::isfinite(value)) {
      throw std::runtime_error(path + ":" + std::to_string(line_number) + ": " + what + " '" +
                               text + "' is not a number");
    }
    return value;
  };
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty() || line[0] == '#' || line[0] == 'a') continue;
    std::stringstream ss(line);
    std::string field;
    std::vector<std::string> f;
    while (std::getline(ss, field, ',')) f.push_back(field);
    if (f.size() < 5) {
      throw std::runtime_error(path + ":" + std::to_string(line_number) +
                               ": expected at least 5 comma-separated fields, got " +
                               std::to_string(f.size()));
    }
    const double x_mm = field_value(f[1], "x_mm"), ilm_um = field_value(f[4], "ILM depth");
    if (std::isnan(ilm_um)) continue;  // no segmentation of the ILM at this A-scan
    if (std::isnan(x_mm)) {
      throw std::runtime_error(path + ":" + std::to_string(line_number) +
                               ": an ILM depth at no x_mm");
    }
    xs.push_back(x_mm);
    ys.push_back(1e-3 * ilm_um);
  }
  if (xs.size() < 10) {
    throw std::runtime_error(path + ": " + std::to_string(xs.size()) +
                             " ILM depths, at least 10 needed for the OCT profile");
  }
  const double x0 = 0.5 * (xs.front() + xs.back());
  *length = xs.back() - xs.front();
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  const double n = static_cast<double>(xs.size());
  for (size_t i = 0; i < xs.size(); ++i) {
    const double x = xs[i] - x0;
    sx += x;
    sy += ys[i];
    sxx += x * x;
    sxy += x * ys[i];
  }
  const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx), offset = (sy - slope * sx) / n;
  for (size_t i = 0; i < xs.size(); ++i) {
    xs[i] -= x0;
    ys[i] -= offset + slope * xs[i];
  }
  return [xs, ys](double s, double /*t*/) {
    const auto it = std::lower_bound(xs.begin(), xs.end(), s);
    if (it == xs.begin()) return ys.front();
    if (it == xs.end()) return ys.back();
    const size_t k = static_cast<size_t>(it - xs.begin());
    const double w = (s - xs[k - 1]) / (xs[k] - xs[k - 1]);
    return ys[k - 1] + w * (ys[k] - ys[k - 1]);
  };
}

struct Result {
  double rms_um, max_um, coverage, coverage_no_rep;
};

// Over 8 offsets: mean and worst RMS, largest error, smallest coverages.
struct Summary {
  double mean_rms_um = 0.0, worst_rms_um = 0.0, max_um = 0.0, coverage = 1.0, coverage_no_rep = 1.0;
};

Result fit_section(const Section& sec, double spacing_mm, double rep_variance, uint64_t seed,
                   double offset) {
  const double half = 0.5 * sec.length_mm / (2.0 * kR);  // half length in direction angle
  const double h = knot_spacing_rad(spacing_mm, kR);
  SplineGrid g = SplineGrid::covering(2, kPhiCentre - half, kPhiCentre + half, kPsiCentre - 0.5 * h,
                                      kPsiCentre + 0.5 * h, h);
  g.phi_min_rad -= offset * h;  // the knots move by a fraction of an interval under the section
  g.intervals_phi += 1;
  const GaussianPrior prior = paper_prior(g, kR, kK2);
  InformationFilter filter(g, FilterOptions{}, prior);
  auto truth = [&](double phi, double psi) {
    return globe(phi, psi) +
           sec.feature(2.0 * kR * (phi - kPhiCentre), 2.0 * kR * (psi - kPsiCentre));
  };
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> along(-half, half);
  std::normal_distribution<double> noise(0.0, 0.0221);
  for (int k = 0; k < sec.scans; ++k) {
    const double phi = kPhiCentre + along(rng);
    filter.update(basis_row(g, phi, kPsiCentre), truth(phi, kPsiCentre) + noise(rng), k / 700.0,
                  0.0);
  }
  filter.flush(sec.scans / 700.0);
  const RetinaModel with(BsplineSurface(g, filter.control_points()), filter.covariance_band(),
                         rep_variance);
  const RetinaModel without(BsplineSurface(g, filter.control_points()), filter.covariance_band(),
                            0.0);
  Result r{0, 0, 0, 0};
  const int m = 4000;
  double sum2 = 0.0;
  int in = 0, in0 = 0;
  for (int i = 0; i <= m; ++i) {
    const double phi = kPhiCentre - half + 2.0 * half * i / m;
    const double e = with.mean(phi, kPsiCentre) - truth(phi, kPsiCentre);
    sum2 += e * e;
    r.max_um = std::max(r.max_um, 1e3 * std::abs(e));
    if (std::abs(e) <= kK2 * with.sigma(phi, kPsiCentre)) ++in;
    if (std::abs(e) <= kK2 * without.sigma(phi, kPsiCentre)) ++in0;
  }
  r.rms_um = 1e3 * std::sqrt(sum2 / (m + 1));
  r.coverage = double(in) / (m + 1);
  r.coverage_no_rep = double(in0) / (m + 1);
  return r;
}

}  // namespace

int bench_main(int argc, char** argv) {
  vitreo::CommandLine cli("vitreo-bench-mapper-table1",
                          "The mapper's fit of retina profiles, beside the thesis's Table 1.");
  cli.allow_positional("SPECTRALIS_CSV",
                       "the OCT line scan (default data/retina/"
                       "spectralis_linescan_fovea_disc_OD_ILM_BM.csv)",
                       0, 1);
  if (!cli.parse(argc, argv)) return cli.exit_code();
  const std::string oct_path =
      !cli.positional().empty() ? cli.positional()[0]
                                : std::string(VITREO_SOURCE_DIR) +
                                      "/data/retina/spectralis_linescan_fovea_disc_OD_ILM_BM.csv";
  double oct_length = 0.0;
  const auto oct = oct_profile(oct_path, &oct_length);
  const std::vector<Section> sections = {
      {"fovea (synthetic, 9 mm)", 9.0, 12000, pit},
      {"line 1 (9 mm)", 9.0, 39000, deviations(9.0, 1)},
      {"line 2 (18 mm)", 18.0, 45000, deviations(18.0, 2)},
      {"OCT fovea line (Spectralis)", oct_length, 12000, oct},
  };
  const double paper[5][3] = {{26.7, 8.1, 29.8},
                              {51.8, 25.9, 71.4},
                              {67.1, 27.0, 87.5},
                              {120.7, 27.8, 99.0},
                              {120.7, 27.8, 118.0}};
  const double spacings[5] = {1, 3, 6, 9, 18};
  const RepresentationConfig rep_config;
  std::printf(
      "RMS error [um], mean over knot offsets (worst offset in brackets), beside the "
      "paper's sigma:\n\n");
  std::printf(
      "| spacing [mm] | fovea: ours / paper | line 1: ours / paper | line 2: ours / paper | OCT "
      "fovea line | rep. sigma [um] |\n");
  std::printf("|---|---|---|---|---|---|\n");
  std::vector<std::vector<Summary>> all;
  for (int s = 0; s < 5; ++s) {
    const double rep = representation_variance_mm2(rep_config, 2, spacings[s], kK2);
    std::vector<Summary> row;
    for (size_t k = 0; k < sections.size(); ++k) {
      Summary sum;
      for (int o = 0; o < 8; ++o) {
        const Result r = fit_section(sections[k], spacings[s], rep, 100 + k + 10 * o, o / 8.0);
        sum.mean_rms_um += r.rms_um / 8.0;
        sum.worst_rms_um = std::max(sum.worst_rms_um, r.rms_um);
        sum.max_um = std::max(sum.max_um, r.max_um);
        sum.coverage = std::min(sum.coverage, r.coverage);
        sum.coverage_no_rep = std::min(sum.coverage_no_rep, r.coverage_no_rep);
      }
      row.push_back(sum);
    }
    all.push_back(row);
    std::printf(
        "| %g | %.1f (%.1f) / %.1f | %.1f (%.1f) / %.1f | %.1f (%.1f) / %.1f | %.1f (%.1f) | %.0f "
        "|\n",
        spacings[s], row[0].mean_rms_um, row[0].worst_rms_um, paper[s][0], row[1].mean_rms_um,
        row[1].worst_rms_um, paper[s][1], row[2].mean_rms_um, row[2].worst_rms_um, paper[s][2],
        row[3].mean_rms_um, row[3].worst_rms_um, 1e3 * std::sqrt(rep));
    std::fflush(stdout);
  }
  std::printf(
      "\nLargest error [um]; smallest share of the section inside the 99.99 %% band, with the "
      "representation variance (without it in brackets):\n\n");
  std::printf(
      "| spacing [mm] | fovea | line 1 | line 2 | OCT fovea line |\n|---|---|---|---|---|\n");
  for (int s = 0; s < 5; ++s) {
    std::printf("| %g |", spacings[s]);
    for (const Summary& r : all[static_cast<size_t>(s)]) {
      std::printf(" %.0f; %.4f (%.4f) |", r.max_um, r.coverage, r.coverage_no_rep);
    }
    std::printf("\n");
  }
  return 0;
}

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-bench-mapper-table1", [&] { return bench_main(argc, argv); });
}
