// vitreo-fit's files and report: errors name the line and column; the fit of a synthetic globe
// recovers it with the truth inside the band, by the filter and by the batch fit alike.
#include "vitreo/mapper/offline_fit.hpp"

#include <gtest/gtest.h>

#include <cstdio>

#include <cmath>
#include <random>
#include <sstream>

#include "vitreo/core/geometry.hpp"

namespace vitreo {
namespace {

std::string error_of(const std::string& text) {
  try {
    parse_scans_csv(text, "scans.csv");
  } catch (const CsvError& e) {
    return e.what();
  }
  return "";
}

TEST(ScanCsv, ParsesRowsAndOutOfRange) {
  const auto rows = parse_scans_csv(
      "# comment\n"
      "t_s,phi_rad,psi_rad,z_mm,s_mm\n"
      "0.0,0.1,-0.2,8.0,2.5\n"
      "0.1,0.1,-0.2,8.0,\n",
      "scans.csv");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_DOUBLE_EQ(rows[0].psi_rad, -0.2);
  EXPECT_DOUBLE_EQ(*rows[0].s_mm, 2.5);
  EXPECT_FALSE(rows[1].s_mm.has_value());
  // Columns may come in any order.
  const auto swapped = parse_scans_csv("s_mm,z_mm,psi_rad,phi_rad,t_s\n1,2,3,4,5\n", "x");
  EXPECT_DOUBLE_EQ(swapped[0].phi_rad, 4.0);
  EXPECT_DOUBLE_EQ(*swapped[0].s_mm, 1.0);
}

TEST(ScanCsv, ErrorsNameTheLineAndColumn) {
  const std::string header = "t_s,phi_rad,psi_rad,z_mm,s_mm\n";
  EXPECT_EQ(error_of(header + "0,0,0,1,1\n0.1,abc,0,1,1\n"),
            "scans.csv:3:2 (phi_rad): expected a finite number, got 'abc'");
  EXPECT_EQ(error_of(header + "0,0,0,1,1\n0.1,0,nan,1,1\n"),
            "scans.csv:3:3 (psi_rad): expected a finite number, got 'nan'");
  EXPECT_EQ(error_of(header + "0,0,0,,1\n"),
            "scans.csv:2:4 (z_mm): expected a finite number, got ''");
  EXPECT_EQ(error_of(header + "0,0,0,1\n"), "scans.csv:2:5: expected 5 fields, got 4");
  EXPECT_EQ(error_of(header + "1,0,0,1,1\n0.5,0,0,1,1\n"),
            "scans.csv:3:1 (t_s): time goes backwards");
  EXPECT_EQ(error_of(header + "0,0,0,1,-1\n"), "scans.csv:2:5 (s_mm): negative distance");
  EXPECT_EQ(error_of(header + "0,0,0,-5,1\n"), "scans.csv:2:4 (z_mm): negative insertion depth");
  EXPECT_EQ(error_of("t_s,phi_rad,psi,z_mm,s_mm\n"),
            "scans.csv:1:3 (psi): unknown column (expected t_s,phi_rad,psi_rad,z_mm,s_mm)");
  EXPECT_EQ(error_of("t_s,phi_rad,psi_rad,z_mm\n"), "scans.csv:1:5 (s_mm): missing column");
  EXPECT_EQ(error_of("t_s,t_s,psi_rad,z_mm,s_mm\n"), "scans.csv:1:2 (t_s): duplicate column");
  EXPECT_EQ(error_of(""), "scans.csv:1:1: no header line (expected t_s,phi_rad,psi_rad,z_mm,s_mm)");
  // A header alone fitted nothing, and scored a truth file of no rows as 0 um of error.
  EXPECT_EQ(error_of(header + "# no scans\n"),
            "scans.csv:3:1: no data line after the header: nothing to read");
  EXPECT_THROW(parse_truth_csv("phi_rad,psi_rad,r_mm\n", "t"), CsvError);
  EXPECT_THROW(parse_truth_csv("phi_rad,psi_rad,r_mm\n0,0,x\n", "t"), CsvError);
  for (const char* r : {"0", "-5", "1e308"}) {
    try {
      parse_truth_csv(std::string("phi_rad,psi_rad,r_mm\n0,0,20\n0,0,") + r + "\n", "truth.csv");
      ADD_FAILURE() << "r_mm " << r << " accepted";
    } catch (const CsvError& e) {
      EXPECT_EQ(std::string(e.what()),
                "truth.csv:3:3 (r_mm): must be > 0 and at most 100 mm (the retina's distance "
                "from the entry point)");
    }
  }
  EXPECT_THROW(read_text_file("/nonexistent/scans.csv"), CsvError);
}

TEST(OfflineFit, FilterAndBatchRecoverASyntheticGlobe) {
  SystemConfig config = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  config.mapper.knot_spacing_mm = 3.0;
  config.mapper.anatomical.samples = 64;
  config.mapper.anatomical.modes = 6;
  std::mt19937_64 rng(2);
  std::normal_distribution<double> noise(0.0, 0.0221);
  std::vector<ScanRow> scans;
  std::vector<TruthRow> truth;
  auto r = [](double phi, double psi) { return 21.6 * direction(phi, psi).z(); };  // R = 10.8
  double phi = -0.4, dir = 1.0, psi = -0.4;
  for (int k = 0; k < 20000; ++k) {
    phi += dir * 1e-3;
    if (std::abs(phi) > 0.4) {
      dir = -dir;
      psi += 0.05;
    }
    ScanRow s;
    s.line = k + 2;  // after the header
    s.t_s = k / 700.0;
    s.phi_rad = phi;
    s.psi_rad = psi;
    s.z_mm = 8.0;
    if (k % 50 != 7) s.s_mm = r(phi, psi) - 8.0 + noise(rng);  // every 50th: out of range
    if (k % 1000 == 3) s.s_mm = 0.5;                           // spurious peaks
    scans.push_back(s);
  }
  // A reading no eye gives: the filter's gate refuses it, the batch fit (which has no gate)
  // refuses its radius.
  ScanRow absurd = scans.back();
  absurd.line = 20002;
  absurd.z_mm = 1e300;
  scans.push_back(absurd);
  for (double a = -0.3; a <= 0.3; a += 0.02) {
    for (double b = -0.3; b <= 0.3; b += 0.02) truth.push_back({a, b, r(a, b)});
  }
  // What the fits must beat: the prior alone (a fit of no scan).
  const OfflineFitResult prior_only = fit_scans(config, {}, OfflineFitOptions{});
  const double prior_rms_um =
      compare_with_truth(*prior_only.model, truth, config.procedure.confidence).rms_error_um;
  for (bool batch : {false, true}) {
    OfflineFitOptions options;
    options.batch = batch;
    const OfflineFitResult fit = fit_scans(config, scans, options);
    ASSERT_TRUE(fit.model.has_value());
    const TruthReport report = compare_with_truth(*fit.model, truth, config.procedure.confidence);
    EXPECT_EQ(fit.scans_out_of_range, 400);
    if (!batch) {
      // Truth where the surface is only extrapolated scores nothing: an error naming the line.
      EXPECT_NO_THROW(check_truth_in_domain(*fit.model, truth, "truth.csv"));
      const std::vector<TruthRow> outside =
          parse_truth_csv("phi_rad,psi_rad,r_mm\n0,0,21.6\n100,0,1\n", "truth.csv");
      try {
        check_truth_in_domain(*fit.model, outside, "truth.csv");
        ADD_FAILURE() << "truth outside the domain was accepted";
      } catch (const CsvError& e) {
        EXPECT_EQ(
            std::string(e.what()).rfind(
                "truth.csv:3: (phi, psi) = (100, 0) rad lies outside the model's domain [", 0),
            0u)
            << e.what();
      }
      EXPECT_EQ(fit.scans_rejected, 21);  // the gate caught every spurious peak, and the absurd
      EXPECT_EQ(fit.scans_used, 20000 - 400 - 20);
      EXPECT_EQ(fit.first_rejected_line, 5);  // the first spurious peak, k = 3
      EXPECT_NE(fit.first_rejection.find("the filter's gate refused it"), std::string::npos)
          << fit.first_rejection;
    } else {
      EXPECT_EQ(fit.scans_rejected, 1);
      EXPECT_EQ(fit.scans_used, 20000 - 400);
      EXPECT_EQ(fit.first_rejected_line, 20002);
      EXPECT_NE(fit.first_rejection.find("r = z_mm + s_mm = 1e+300 mm is no retina's"),
                std::string::npos)
          << fit.first_rejection;
    }
    // Measured 1.3 um (filter) and 21.2 um (batch: no gate, the spurious peaks pull it), the
    // prior alone 139 um.
    EXPECT_LT(report.rms_error_um, batch ? 60.0 : 15.0) << "batch " << batch;
    EXPECT_LT(report.rms_error_um, 0.25 * prior_rms_um) << "batch " << batch;
    std::printf("%s: rms %.1f um (the prior alone %.1f um)\n", batch ? "batch" : "filter",
                report.rms_error_um, prior_rms_um);
    EXPECT_DOUBLE_EQ(report.bound_coverage, 1.0) << "batch " << batch;
    const std::string json = fit_report_json(fit, report);
    for (const char* key : {"rms_error_um", "max_error_um", "p9999_error_um", "bound_coverage",
                            "scans_used", "scans_rejected", "control_points", "fit_seconds"}) {
      EXPECT_NE(json.find(std::string("\"") + key + "\": "), std::string::npos) << key;
    }
  }
  EXPECT_NE(fit_report_json(OfflineFitResult{}, std::nullopt).find("\"rms_error_um\": null"),
            std::string::npos);
}

}  // namespace
}  // namespace vitreo
