#include "vitreo/mapper/offline_fit.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include "vitreo/core/config.hpp"
#include "vitreo/core/files.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/mapper/batch_fit.hpp"
#include "vitreo/mapper/mapper_node.hpp"
#include "vitreo/mapper/retina_mapper.hpp"

namespace vitreo {
namespace {

std::vector<std::string> split_fields(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::stringstream ss(line);
  while (std::getline(ss, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

std::string trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r");
  if (a == std::string::npos) return "";
  const size_t b = s.find_last_not_of(" \t\r");
  return s.substr(a, b - a + 1);
}

// Rows of a CSV with a required set of columns; calls row(fields by column) for each data line.
class CsvTable {
 public:
  CsvTable(const std::string& text, const std::string& name,
           const std::vector<std::string>& columns)
      : name_(name), columns_(columns) {
    std::stringstream in(text);
    std::string line;
    int number = 0;
    bool header = false;
    while (std::getline(in, line)) {
      ++number;
      const std::string content = trim(line);
      if (content.empty() || content[0] == '#') continue;
      std::vector<std::string> fields = split_fields(content);
      for (std::string& f : fields) f = trim(f);
      if (!header) {
        parse_header(fields, number);
        header = true;
        continue;
      }
      if (fields.size() != width_) {
        fail(
            number, static_cast<int>(std::min(fields.size(), width_)) + 1, "",
            "expected " + std::to_string(width_) + " fields, got " + std::to_string(fields.size()));
      }
      rows_.emplace_back(number, std::move(fields));
    }
    if (!header) fail(number + 1, 1, "", "no header line (expected " + joined() + ")");
    if (rows_.empty()) fail(number + 1, 1, "", "no data line after the header: nothing to read");
  }

  size_t size() const { return rows_.size(); }
  int line(size_t r) const { return rows_[r].first; }
  // Field of required column c in row r, and its 1-based column number.
  const std::string& field(size_t r, size_t c) const { return rows_[r].second[position_[c]]; }
  int column_number(size_t c) const { return static_cast<int>(position_[c]) + 1; }

  double number(size_t r, size_t c) const {
    const std::string& f = field(r, c);
    const char* begin = f.c_str();
    char* end = nullptr;
    const double v = f.empty() ? 0.0 : std::strtod(begin, &end);
    if (f.empty() || end != begin + f.size() || !std::isfinite(v)) {
      fail(line(r), column_number(c), columns_[c], "expected a finite number, got '" + f + "'");
    }
    return v;
  }

  [[noreturn]] void fail(int line, int column, const std::string& column_name,
                         const std::string& what) const {
    throw CsvError(name_ + ":" + std::to_string(line) + ":" + std::to_string(column) +
                   (column_name.empty() ? "" : " (" + column_name + ")") + ": " + what);
  }

 private:
  std::string joined() const {
    std::string s;
    for (const std::string& c : columns_) s += (s.empty() ? "" : ",") + c;
    return s;
  }
  void parse_header(const std::vector<std::string>& fields, int number) {
    width_ = fields.size();
    position_.assign(columns_.size(), static_cast<size_t>(-1));
    for (size_t f = 0; f < fields.size(); ++f) {
      const auto it = std::find(columns_.begin(), columns_.end(), fields[f]);
      if (it == columns_.end()) {
        fail(number, static_cast<int>(f) + 1, fields[f],
             "unknown column (expected " + joined() + ")");
      }
      const size_t c = static_cast<size_t>(it - columns_.begin());
      if (position_[c] != static_cast<size_t>(-1))
        fail(number, static_cast<int>(f) + 1, fields[f], "duplicate column");
      position_[c] = f;
    }
    for (size_t c = 0; c < columns_.size(); ++c) {
      if (position_[c] == static_cast<size_t>(-1)) {
        fail(number, static_cast<int>(fields.size()) + 1, columns_[c], "missing column");
      }
    }
  }

  std::string name_;
  std::vector<std::string> columns_;
  std::vector<size_t> position_;
  size_t width_ = 0;
  std::vector<std::pair<int, std::vector<std::string>>> rows_;
};

std::string json_number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

}  // namespace

std::vector<ScanRow> parse_scans_csv(const std::string& text, const std::string& name) {
  const CsvTable table(text, name, {"t_s", "phi_rad", "psi_rad", "z_mm", "s_mm"});
  std::vector<ScanRow> rows;
  rows.reserve(table.size());
  double last_t = -1e300;
  for (size_t r = 0; r < table.size(); ++r) {
    ScanRow row;
    row.line = table.line(r);
    row.t_s = table.number(r, 0);
    if (row.t_s < last_t)
      table.fail(table.line(r), table.column_number(0), "t_s", "time goes backwards");
    last_t = row.t_s;
    row.phi_rad = table.number(r, 1);
    row.psi_rad = table.number(r, 2);
    row.z_mm = table.number(r, 3);
    // The batch fit took a depth behind the entry point, which the filter rejects.
    if (row.z_mm < 0.0)
      table.fail(table.line(r), table.column_number(3), "z_mm", "negative insertion depth");
    if (!table.field(r, 4).empty()) {
      row.s_mm = table.number(r, 4);
      if (*row.s_mm < 0.0)
        table.fail(table.line(r), table.column_number(4), "s_mm", "negative distance");
    }
    rows.push_back(row);
  }
  return rows;
}

constexpr double kMaxTruthRadiusMm = 100.0;

std::vector<TruthRow> parse_truth_csv(const std::string& text, const std::string& name) {
  const CsvTable table(text, name, {"phi_rad", "psi_rad", "r_mm"});
  std::vector<TruthRow> rows;
  rows.reserve(table.size());
  for (size_t r = 0; r < table.size(); ++r) {
    rows.push_back({table.number(r, 0), table.number(r, 1), table.number(r, 2), table.line(r)});
    // The retina's distance from the entry point: 0, negative or 1e308 gave a report of
    // nonsense or of nulls, and exit 0.
    if (!(rows.back().r_mm > 0.0 && rows.back().r_mm <= kMaxTruthRadiusMm)) {
      table.fail(table.line(r), table.column_number(2), "r_mm",
                 "must be > 0 and at most " + config::format_number(kMaxTruthRadiusMm) +
                     " mm (the retina's distance from the entry point)");
    }
  }
  return rows;
}

void check_truth_in_domain(const RetinaModel& model, const std::vector<TruthRow>& truth,
                           const std::string& name) {
  const SplineGrid& g = model.grid();
  for (const TruthRow& t : truth) {
    if (g.contains(t.phi_rad, t.psi_rad)) continue;
    std::ostringstream what;
    what << name << ":" << t.line << ": (phi, psi) = (" << t.phi_rad << ", " << t.psi_rad
         << ") rad lies outside the model's domain [" << g.phi_min_rad << ", " << g.phi_max_rad()
         << "] x [" << g.psi_min_rad << ", " << g.psi_max_rad()
         << "] rad, where its surface is only extrapolated";
    throw CsvError(what.str());
  }
}

std::string read_text_file(const std::string& path) {
  if (const std::string why = why_unreadable(path); !why.empty()) {
    throw CsvError(path + ": cannot read (" + why + ")");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CsvError(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

OfflineFitResult fit_scans(const SystemConfig& config, const std::vector<ScanRow>& scans,
                           const OfflineFitOptions& options) {
  const RobotModel robot = RobotModel::load(config.robot_urdf);
  const SplineGrid grid = reachable_grid(config, robot);
  OfflineFitResult out;
  RetinaMapper mapper(config.mapper, grid, config.procedure.confidence, config.seed);
  auto outside_domain = [&](const ScanRow& s) {
    std::ostringstream why;
    why << "(phi, psi) = (" << s.phi_rad << ", " << s.psi_rad << ") rad lies outside the model's "
        << "domain [" << grid.phi_min_rad << ", " << grid.phi_max_rad() << "] x ["
        << grid.psi_min_rad << ", " << grid.psi_max_rad() << "] rad";
    return why.str();
  };
  auto rejected = [&](const ScanRow& s, const std::string& why) {
    ++out.scans_rejected;
    if (!out.first_rejection.empty()) return;
    out.first_rejected_line = s.line;
    out.first_rejection = why;
  };
  auto invalid = [&](const ScanRow& s) {
    rejected(s, grid.contains(s.phi_rad, s.psi_rad) ? "not a finite reading" : outside_domain(s));
  };
  const auto start = std::chrono::steady_clock::now();
  if (!options.batch) {
    double last_t = 0.0;
    for (const ScanRow& s : scans) {
      last_t = s.t_s;
      if (!s.s_mm) {
        if (mapper.add_out_of_range(s.t_s, s.phi_rad, s.psi_rad,
                                    s.z_mm + config.robot_sim.oct_range_mm) ==
            ScanOutcome::kInvalid) {
          invalid(s);
        }
        continue;
      }
      const ScanOutcome outcome = mapper.add_scan(s.t_s, s.phi_rad, s.psi_rad, s.z_mm + *s.s_mm);
      if (outcome == ScanOutcome::kInvalid) {
        invalid(s);
      } else if (outcome == ScanOutcome::kGated) {
        rejected(s, "the filter's gate refused it: r = z_mm + s_mm = " +
                        config::format_number(s.z_mm + *s.s_mm) +
                        " mm lies too far from the model");
      }
    }
    mapper.flush(last_t);
    out.fit_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    out.model = mapper.model();
    out.scans_used = mapper.counters().used;
    out.scans_out_of_range = mapper.counters().out_of_range;
    out.scans_censored = mapper.counters().censored;
    return out;
  }
  // The batch fit has no gate: a radius no eye has (a z_mm of 1e300) made its cost infinite
  // and Ceres's report the only message. No point of the globe lies further from the entry
  // point than its diameter; twice that bounds any eye the configuration could mean.
  const double max_radius_mm = 4.0 * config.procedure.nominal_globe_radius_mm;
  std::vector<RangeScan> in;
  for (const ScanRow& s : scans) {
    if (!s.s_mm) {
      ++out.scans_out_of_range;
      continue;
    }
    const double r_mm = s.z_mm + *s.s_mm;
    if (!grid.contains(s.phi_rad, s.psi_rad)) {
      rejected(s, outside_domain(s));
    } else if (!(r_mm > 0.0 && r_mm <= max_radius_mm)) {
      rejected(s, "r = z_mm + s_mm = " + config::format_number(r_mm) + " mm is no retina's (0, " +
                      config::format_number(max_radius_mm) + "] mm");
    } else {
      in.push_back({s.phi_rad, s.psi_rad, r_mm});
    }
  }
  BatchFitOptions bo;
  bo.measurement_variance_mm2 =
      config.mapper.measurement_sigma_mm * config.mapper.measurement_sigma_mm;
  const BatchFitResult fit = batch_fit(grid, mapper.prior(), in, bo);
  out.fit_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!fit.converged) throw std::runtime_error("batch fit failed: " + fit.report);
  out.model = RetinaModel(BsplineSurface(grid, fit.control_points_mm), fit.covariance_band_mm2,
                          mapper.representation_variance_mm2());
  out.scans_used = static_cast<int64_t>(in.size());
  return out;
}

TruthReport compare_with_truth(const RetinaModel& model, const std::vector<TruthRow>& truth,
                               double confidence) {
  const double k2 = sigma_multiplier(confidence, BoundSide::kTwoSided);
  TruthReport r;
  std::vector<double> errors;
  int64_t inside = 0;
  double sum2 = 0.0;
  for (const TruthRow& t : truth) {
    const double e = std::abs(model.mean(t.phi_rad, t.psi_rad) - t.r_mm);
    errors.push_back(e);
    sum2 += e * e;
    if (e <= k2 * model.sigma(t.phi_rad, t.psi_rad)) ++inside;
  }
  r.points = static_cast<int64_t>(errors.size());
  if (errors.empty()) return r;
  std::sort(errors.begin(), errors.end());
  const size_t rank = static_cast<size_t>(std::ceil(0.9999 * static_cast<double>(errors.size())));
  r.rms_error_um = 1e3 * std::sqrt(sum2 / static_cast<double>(errors.size()));
  r.max_error_um = 1e3 * errors.back();
  r.p9999_error_um = 1e3 * errors[std::max<size_t>(rank, 1) - 1];
  r.bound_coverage = static_cast<double>(inside) / static_cast<double>(errors.size());
  return r;
}

std::string fit_report_json(const OfflineFitResult& fit, const std::optional<TruthReport>& truth) {
  const double nan = std::nan("");
  std::ostringstream o;
  o << "{\"rms_error_um\": " << json_number(truth ? truth->rms_error_um : nan)
    << ", \"max_error_um\": " << json_number(truth ? truth->max_error_um : nan)
    << ", \"p9999_error_um\": " << json_number(truth ? truth->p9999_error_um : nan)
    << ", \"bound_coverage\": " << json_number(truth ? truth->bound_coverage : nan)
    << ", \"scans_used\": " << fit.scans_used << ", \"scans_rejected\": " << fit.scans_rejected
    << ", \"control_points\": " << (fit.model ? fit.model->grid().size() : 0)
    << ", \"fit_seconds\": " << json_number(fit.fit_seconds) << "}";
  return o.str();
}

}  // namespace vitreo
