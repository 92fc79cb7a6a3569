#pragma once
// vitreo-fit's library: scan and truth files, the offline fit (the mapper's own recursive
// filter, or the Ceres batch fit) and its report.
//
// SCANS.csv: a header naming the columns t_s, phi_rad, psi_rad, z_mm, s_mm (any order), then
// one A-scan per row; an empty s_mm means out of range. TRUTH.csv: phi_rad, psi_rad, r_mm.
// Every malformed field throws CsvError "FILE:LINE:COLUMN (name): what".

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/retina_model.hpp"
#include "vitreo/core/system_config.hpp"

namespace vitreo {

class CsvError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ScanRow {
  double t_s = 0.0;
  double phi_rad = 0.0;
  double psi_rad = 0.0;
  double z_mm = 0.0;
  std::optional<double> s_mm;  // empty: out of range
  int line = 0;                // in its file, for messages
};

struct TruthRow {
  double phi_rad = 0.0;
  double psi_rad = 0.0;
  double r_mm = 0.0;
  int line = 0;  // in its file, for messages
};

/// Reads SCANS.csv; `name` stands for the file in messages.
std::vector<ScanRow> parse_scans_csv(const std::string& text, const std::string& name);
std::vector<TruthRow> parse_truth_csv(const std::string& text, const std::string& name);
/// Reads a whole file (throws CsvError naming it if it cannot be read).
std::string read_text_file(const std::string& path);

struct OfflineFitOptions {
  bool batch = false;  // the Ceres batch fit instead of the recursive filter
};

struct OfflineFitResult {
  std::optional<RetinaModel> model;
  int64_t scans_used = 0;
  int64_t scans_rejected = 0;  // gated by the filter, or unusable (outside the domain, non-finite)
  int64_t scans_out_of_range = 0;
  int64_t scans_censored = 0;  // of those, used as "the retina lies beyond" (the filter's option)
  /// The first rejected scan's line and why ("" if none was rejected), for the user to look at.
  int first_rejected_line = 0;
  std::string first_rejection;
  double fit_seconds = 0.0;  // wall time of the fit itself
};

/// Fits the scans with the configuration's mapper settings over its robot's reachable domain.
OfflineFitResult fit_scans(const SystemConfig& config, const std::vector<ScanRow>& scans,
                           const OfflineFitOptions& options);

struct TruthReport {
  double rms_error_um = 0.0;
  double max_error_um = 0.0;
  double p9999_error_um = 0.0;  // 99.99th percentile of |error| (nearest rank)
  double bound_coverage = 0.0;  // share of truth points inside the two-sided band
  int64_t points = 0;
};
/// Throws CsvError naming `name` and the line of the first truth row outside the model's domain.
void check_truth_in_domain(const RetinaModel& model, const std::vector<TruthRow>& truth,
                           const std::string& name);
TruthReport compare_with_truth(const RetinaModel& model, const std::vector<TruthRow>& truth,
                               double confidence);

/// The report as one JSON object with the fixed keys (nulls where there is no truth).
std::string fit_report_json(const OfflineFitResult& fit, const std::optional<TruthReport>& truth);

}  // namespace vitreo
