#include "vitreo/planner/tsplib.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "vitreo/core/files.hpp"

namespace vitreo::tsp {

namespace {

std::string trim(const std::string& text) {
  const char* space = " \t\r\n\f\v";
  const size_t first = text.find_first_not_of(space);
  if (first == std::string::npos) return {};
  const size_t last = text.find_last_not_of(space);
  return text.substr(first, last - first + 1);
}

std::vector<std::string> split(const std::string& text) {
  std::vector<std::string> tokens;
  std::istringstream in(text);
  std::string token;
  while (in >> token) tokens.push_back(token);
  return tokens;
}

bool parse_double(const std::string& token, double* value) {
  if (token.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double parsed = std::strtod(token.c_str(), &end);
  if (end != token.c_str() + token.size() || errno == ERANGE || !std::isfinite(parsed)) {
    return false;
  }
  *value = parsed;
  return true;
}

bool parse_integer(const std::string& token, long long* value) {
  if (token.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long parsed = std::strtoll(token.c_str(), &end, 10);
  if (end != token.c_str() + token.size() || errno == ERANGE) return false;
  *value = parsed;
  return true;
}

double nint(double value) { return std::floor(value + 0.5); }

/// Radians of a TSPLIB GEO coordinate DDD.MM (whole degrees truncated, see the header).
double geo_radians(double coordinate) {
  constexpr double kPi = 3.141592;
  const double degrees = std::trunc(coordinate);
  const double minutes = coordinate - degrees;
  return kPi * (degrees + 5.0 * minutes / 3.0) / 180.0;
}

/// Iterates over the (row, column) cells of an EDGE_WEIGHT_SECTION in file order.
class MatrixCells {
 public:
  MatrixCells(EdgeWeightFormat format, int n) : format_(format), n_(n) {
    switch (format_) {
      case EdgeWeightFormat::kUpperRow:
        j_ = 1;
        break;
      case EdgeWeightFormat::kLowerRow:
        i_ = 1;
        break;
      default:
        break;
    }
  }
  static long long count(EdgeWeightFormat format, int n) {
    const long long m = n;
    switch (format) {
      case EdgeWeightFormat::kFullMatrix:
        return m * m;
      case EdgeWeightFormat::kUpperRow:
      case EdgeWeightFormat::kLowerRow:
        return m * (m - 1) / 2;
      case EdgeWeightFormat::kUpperDiagRow:
      case EdgeWeightFormat::kLowerDiagRow:
        return m * (m + 1) / 2;
      case EdgeWeightFormat::kNone:
        break;
    }
    return 0;
  }
  int row() const { return i_; }
  int column() const { return j_; }
  void advance() {
    ++j_;
    switch (format_) {
      case EdgeWeightFormat::kFullMatrix:
        if (j_ == n_) next_row(0);
        break;
      case EdgeWeightFormat::kUpperRow:
        if (j_ == n_) next_row(i_ + 2);
        break;
      case EdgeWeightFormat::kUpperDiagRow:
        if (j_ == n_) next_row(i_ + 1);
        break;
      case EdgeWeightFormat::kLowerRow:
        if (j_ == i_) next_row(0);
        break;
      case EdgeWeightFormat::kLowerDiagRow:
        if (j_ > i_) next_row(0);
        break;
      case EdgeWeightFormat::kNone:
        break;
    }
  }

 private:
  void next_row(int first_column) {
    ++i_;
    j_ = first_column;
  }
  EdgeWeightFormat format_;
  int n_;
  int i_ = 0, j_ = 0;
};

bool is_section(const std::string& key) {
  return key.size() > 8 && key.compare(key.size() - 8, 8, "_SECTION") == 0;
}

class Parser {
 public:
  Parser(std::istream& in, const std::string& source) : in_(in), source_(source) {}

  TsplibInstance parse() {
    bool have_type = false, have_dimension = false, have_weight_type = false;
    bool have_data = false;
    std::string line;
    while (next_line(&line)) {
      const std::string text = trim(line);
      if (text.empty()) continue;
      if (!starts_keyword(text)) {
        fail("data line outside a section (more entries than DIMENSION?): '" + text + "'");
      }
      std::string key = text, value;
      const size_t colon = text.find(':');
      if (colon != std::string::npos) {
        key = trim(text.substr(0, colon));
        value = trim(text.substr(colon + 1));
      }
      // EOF is optional in TSPLIB: the end of the file ends the data too.
      if (key == "EOF") break;
      if (is_section(key)) {
        if (!value.empty()) fail("unexpected text after " + key + ": '" + value + "'");
        if (!have_dimension) fail(key + " before DIMENSION");
        if (!have_weight_type) fail(key + " before EDGE_WEIGHT_TYPE");
        if (key == "NODE_COORD_SECTION") {
          if (instance_.edge_weight_type == EdgeWeightType::kExplicit) {
            fail("NODE_COORD_SECTION with EDGE_WEIGHT_TYPE EXPLICIT");
          }
          if (!instance_.coords.empty()) fail("second NODE_COORD_SECTION");
          read_coordinates(&instance_.coords, "NODE_COORD_SECTION");
          have_data = true;
        } else if (key == "DISPLAY_DATA_SECTION") {
          std::vector<TsplibPoint> ignored;
          read_coordinates(&ignored, "DISPLAY_DATA_SECTION");
        } else if (key == "EDGE_WEIGHT_SECTION") {
          if (instance_.edge_weight_type != EdgeWeightType::kExplicit) {
            fail("EDGE_WEIGHT_SECTION needs EDGE_WEIGHT_TYPE EXPLICIT, not " +
                 std::string(to_string(instance_.edge_weight_type)));
          }
          if (instance_.edge_weight_format == EdgeWeightFormat::kNone) {
            fail("EDGE_WEIGHT_SECTION before EDGE_WEIGHT_FORMAT");
          }
          if (have_data) fail("second EDGE_WEIGHT_SECTION");
          read_weights();
          have_data = true;
        } else {
          fail("unsupported section " + key);
        }
        continue;
      }
      if (colon == std::string::npos) fail("expected 'KEYWORD : value', got '" + text + "'");
      if (key == "NAME") {
        instance_.name = value;
      } else if (key == "COMMENT") {
        if (!instance_.comment.empty()) instance_.comment += "\n";
        instance_.comment += value;
      } else if (key == "TYPE") {
        if (value != "TSP") fail("TYPE " + value + " is not supported (only TSP)");
        have_type = true;
      } else if (key == "DIMENSION") {
        long long dimension = 0;
        if (have_dimension) fail("second DIMENSION");
        if (!parse_integer(value, &dimension) || dimension < 1) {
          fail("DIMENSION must be a positive integer, got '" + value + "'");
        }
        if (dimension > kTsplibMaxDimension) {
          fail("DIMENSION " + value + " is above the supported maximum " +
               std::to_string(kTsplibMaxDimension));
        }
        instance_.dimension = static_cast<int>(dimension);
        have_dimension = true;
      } else if (key == "EDGE_WEIGHT_TYPE") {
        // Once only: the data is read under it (a second one after the data would change how).
        if (have_weight_type) fail("second EDGE_WEIGHT_TYPE");
        instance_.edge_weight_type = weight_type(value);
        have_weight_type = true;
      } else if (key == "EDGE_WEIGHT_FORMAT") {
        if (instance_.edge_weight_format != EdgeWeightFormat::kNone) {
          fail("second EDGE_WEIGHT_FORMAT");
        }
        instance_.edge_weight_format = weight_format(value);
      } else if (key == "NODE_COORD_TYPE") {
        if (value != "TWOD_COORDS" && value != "THREED_COORDS" && value != "NO_COORDS") {
          fail("unknown NODE_COORD_TYPE " + value);
        }
      } else if (key == "DISPLAY_DATA_TYPE") {
        if (value != "COORD_DISPLAY" && value != "TWOD_DISPLAY" && value != "NO_DISPLAY") {
          fail("unknown DISPLAY_DATA_TYPE " + value);
        }
      } else {
        fail("unknown or unsupported keyword " + key);
      }
    }
    if (line_number_ == 0) throw TsplibError(source_, 1, "empty file: no TSPLIB instance");
    if (!have_type) fail("missing TYPE");
    if (!have_dimension) fail("missing DIMENSION");
    if (!have_weight_type) fail("missing EDGE_WEIGHT_TYPE");
    if (!have_data) {
      fail(instance_.edge_weight_type == EdgeWeightType::kExplicit ? "missing EDGE_WEIGHT_SECTION"
                                                                   : "missing NODE_COORD_SECTION");
    }
    if (instance_.edge_weight_type != EdgeWeightType::kExplicit) compute_distances();
    return std::move(instance_);
  }

 private:
  [[noreturn]] void fail(const std::string& message) const {
    throw TsplibError(source_, line_number_, message);
  }

  bool next_line(std::string* line) {
    if (!std::getline(in_, *line)) return false;
    // A UTF-8 byte order mark, which some editors write, is not part of the first keyword.
    if (++line_number_ == 1 && line->rfind("\xEF\xBB\xBF", 0) == 0) line->erase(0, 3);
    return true;
  }

  EdgeWeightType weight_type(const std::string& value) const {
    if (value == "EUC_2D") return EdgeWeightType::kEuc2d;
    if (value == "CEIL_2D") return EdgeWeightType::kCeil2d;
    if (value == "EUC_3D") return EdgeWeightType::kEuc3d;
    if (value == "ATT") return EdgeWeightType::kAtt;
    if (value == "GEO") return EdgeWeightType::kGeo;
    if (value == "EXPLICIT") return EdgeWeightType::kExplicit;
    fail("unsupported EDGE_WEIGHT_TYPE '" + value + "'");
  }

  EdgeWeightFormat weight_format(const std::string& value) const {
    if (value == "FULL_MATRIX") return EdgeWeightFormat::kFullMatrix;
    if (value == "UPPER_ROW") return EdgeWeightFormat::kUpperRow;
    if (value == "LOWER_ROW") return EdgeWeightFormat::kLowerRow;
    if (value == "UPPER_DIAG_ROW") return EdgeWeightFormat::kUpperDiagRow;
    if (value == "LOWER_DIAG_ROW") return EdgeWeightFormat::kLowerDiagRow;
    fail("unsupported EDGE_WEIGHT_FORMAT '" + value + "'");
  }

  /// Keywords start with a letter; data lines with a digit or a sign.
  bool starts_keyword(const std::string& text) const {
    return !text.empty() && std::isalpha(static_cast<unsigned char>(text[0]));
  }

  /// Reads DIMENSION lines "id x y [z]", one node per line, ids 1..DIMENSION in any order. The
  /// display data are always two-dimensional (TSPLIB 95, 1.3.3), the coordinates as the edge
  /// weight type says.
  void read_coordinates(std::vector<TsplibPoint>* points, const std::string& section) {
    const int n = instance_.dimension;
    const bool three_d =
        section == "NODE_COORD_SECTION" && instance_.edge_weight_type == EdgeWeightType::kEuc3d;
    const size_t fields = three_d ? 4 : 3;
    points->assign(static_cast<size_t>(n), TsplibPoint{});
    std::vector<char> seen(static_cast<size_t>(n), 0);
    int read = 0;
    std::string line;
    while (read < n) {
      if (!next_line(&line)) {
        fail(section + " ended at the end of the file after " + std::to_string(read) + " of " +
             std::to_string(n) + " nodes");
      }
      const std::string text = trim(line);
      if (text.empty()) continue;
      if (starts_keyword(text)) {
        fail(section + " has " + std::to_string(read) + " of " + std::to_string(n) +
             " nodes before '" + text + "'");
      }
      const std::vector<std::string> tokens = split(text);
      if (tokens.size() != fields) {
        fail(section + ": expected " + std::to_string(fields) + " numbers (id and " +
             (three_d ? "x y z" : "x y") + "), got " + std::to_string(tokens.size()));
      }
      long long id = 0;
      if (!parse_integer(tokens[0], &id))
        fail(section + ": node id '" + tokens[0] + "' is not an integer");
      if (id < 1 || id > n) {
        fail(section + ": node id " + tokens[0] + " is outside 1.." + std::to_string(n));
      }
      if (seen[static_cast<size_t>(id - 1)])
        fail(section + ": node " + tokens[0] + " appears twice");
      seen[static_cast<size_t>(id - 1)] = 1;
      double value[3] = {0.0, 0.0, 0.0};
      for (size_t f = 1; f < fields; ++f) {
        if (!parse_double(tokens[f], &value[f - 1])) {
          fail(section + ": coordinate '" + tokens[f] + "' is not a finite number");
        }
        if (std::abs(value[f - 1]) > kTsplibMaxCoordinate) {
          fail(section + ": coordinate '" + tokens[f] + "' is beyond +-" +
               std::to_string(static_cast<long long>(kTsplibMaxCoordinate)));
        }
      }
      (*points)[static_cast<size_t>(id - 1)] = TsplibPoint{value[0], value[1], value[2]};
      ++read;
    }
  }

  /// Reads the explicit matrix into instance_.distances.
  void read_weights() {
    const int n = instance_.dimension;
    const EdgeWeightFormat format = instance_.edge_weight_format;
    const long long total = MatrixCells::count(format, n);
    instance_.distances.assign(static_cast<size_t>(n) * static_cast<size_t>(n), 0);
    const bool full = format == EdgeWeightFormat::kFullMatrix;
    MatrixCells cell(format, n);
    long long read = 0;
    std::string line;
    while (read < total) {
      if (!next_line(&line)) {
        fail("EDGE_WEIGHT_SECTION ended at the end of the file after " + std::to_string(read) +
             " of " + std::to_string(total) + " weights");
      }
      const std::string text = trim(line);
      if (text.empty()) continue;
      if (starts_keyword(text)) {
        fail("EDGE_WEIGHT_SECTION has " + std::to_string(read) + " of " + std::to_string(total) +
             " weights before '" + text + "'");
      }
      for (const std::string& token : split(text)) {
        if (read == total) {
          fail("EDGE_WEIGHT_SECTION: more than the " + std::to_string(total) + " weights of a " +
               std::string(to_string(format)) + " with DIMENSION " + std::to_string(n));
        }
        double weight = 0.0;
        if (!parse_double(token, &weight)) fail("weight '" + token + "' is not a finite number");
        if (weight != std::floor(weight) || weight < 0.0 || weight > kTsplibMaxWeight) {
          fail("weight '" + token + "' is not a non-negative integer (at most " +
               std::to_string(static_cast<long long>(kTsplibMaxWeight)) + ")");
        }
        const int i = cell.row(), j = cell.column();
        if (i != j) {
          const int64_t w = static_cast<int64_t>(weight);
          int64_t& forward = instance_.distances[static_cast<size_t>(i) * n + j];
          int64_t& backward = instance_.distances[static_cast<size_t>(j) * n + i];
          if (full && j < i && backward != w) {
            fail("FULL_MATRIX is not symmetric: row " + std::to_string(i + 1) + " column " +
                 std::to_string(j + 1) + " is " + token + " but row " + std::to_string(j + 1) +
                 " column " + std::to_string(i + 1) + " is " + std::to_string(backward));
          }
          forward = w;
          backward = w;
        }
        cell.advance();
        ++read;
      }
    }
  }

  void compute_distances() {
    const int n = instance_.dimension;
    instance_.distances.assign(static_cast<size_t>(n) * static_cast<size_t>(n), 0);
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        const int64_t d =
            tsplib_distance(instance_.edge_weight_type, instance_.coords[static_cast<size_t>(i)],
                            instance_.coords[static_cast<size_t>(j)]);
        instance_.distances[static_cast<size_t>(i) * n + j] = d;
        instance_.distances[static_cast<size_t>(j) * n + i] = d;
      }
    }
  }

  std::istream& in_;
  const std::string& source_;
  int line_number_ = 0;
  TsplibInstance instance_;
};

}  // namespace

const char* to_string(EdgeWeightType type) {
  switch (type) {
    case EdgeWeightType::kEuc2d:
      return "EUC_2D";
    case EdgeWeightType::kCeil2d:
      return "CEIL_2D";
    case EdgeWeightType::kEuc3d:
      return "EUC_3D";
    case EdgeWeightType::kAtt:
      return "ATT";
    case EdgeWeightType::kGeo:
      return "GEO";
    case EdgeWeightType::kExplicit:
      return "EXPLICIT";
  }
  return "?";
}

const char* to_string(EdgeWeightFormat format) {
  switch (format) {
    case EdgeWeightFormat::kNone:
      return "none";
    case EdgeWeightFormat::kFullMatrix:
      return "FULL_MATRIX";
    case EdgeWeightFormat::kUpperRow:
      return "UPPER_ROW";
    case EdgeWeightFormat::kLowerRow:
      return "LOWER_ROW";
    case EdgeWeightFormat::kUpperDiagRow:
      return "UPPER_DIAG_ROW";
    case EdgeWeightFormat::kLowerDiagRow:
      return "LOWER_DIAG_ROW";
  }
  return "?";
}

int64_t tsplib_distance(EdgeWeightType type, const TsplibPoint& a, const TsplibPoint& b) {
  const double dx = a.x - b.x, dy = a.y - b.y, dz = a.z - b.z;
  switch (type) {
    case EdgeWeightType::kEuc2d:
      return static_cast<int64_t>(nint(std::sqrt(dx * dx + dy * dy)));
    case EdgeWeightType::kEuc3d:
      return static_cast<int64_t>(nint(std::sqrt(dx * dx + dy * dy + dz * dz)));
    case EdgeWeightType::kCeil2d:
      return static_cast<int64_t>(std::ceil(std::sqrt(dx * dx + dy * dy)));
    case EdgeWeightType::kAtt: {
      const double r = std::sqrt((dx * dx + dy * dy) / 10.0);
      const double t = nint(r);
      return static_cast<int64_t>(t < r ? t + 1.0 : t);
    }
    case EdgeWeightType::kGeo: {
      constexpr double kEarthRadius = 6378.388;
      const double lat_a = geo_radians(a.x), lon_a = geo_radians(a.y);
      const double lat_b = geo_radians(b.x), lon_b = geo_radians(b.y);
      const double q1 = std::cos(lon_a - lon_b);
      const double q2 = std::cos(lat_a - lat_b);
      const double q3 = std::cos(lat_a + lat_b);
      // Clamped so that equal points give acos(1) = 0 rather than NaN from rounding.
      const double c = std::clamp(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0);
      return static_cast<int64_t>(kEarthRadius * std::acos(c) + 1.0);
    }
    case EdgeWeightType::kExplicit:
      break;
  }
  throw std::invalid_argument("tsplib_distance: EXPLICIT has no coordinate rule");
}

TsplibError::TsplibError(const std::string& source, int line, const std::string& message)
    // Line 0: the file as a whole (it cannot be read), not a line of it.
    : std::runtime_error(source + (line > 0 ? ":" + std::to_string(line) : "") + ": " + message),
      line_(line) {}

int64_t TsplibInstance::tour_length(const std::vector<int>& tour) const {
  int64_t total = 0;
  for (size_t k = 0; k < tour.size(); ++k) {
    total += distance(tour[k], tour[k + 1 == tour.size() ? 0 : k + 1]);
  }
  return total;
}

CostMatrix TsplibInstance::cost_matrix() const {
  CostMatrix cost(dimension);
  for (int i = 0; i < dimension; ++i) {
    for (int j = 0; j < dimension; ++j) {
      if (i != j) cost.set_entry(i, j, static_cast<double>(distance(i, j)));
    }
  }
  return cost;
}

TsplibInstance parse_tsplib(std::istream& in, const std::string& source) {
  return Parser(in, source).parse();
}

TsplibInstance read_tsplib_file(const std::string& path) {
  if (const std::string why = why_unreadable(path); !why.empty()) {
    throw TsplibError(path, 0, "cannot read the file (" + why + ")");
  }
  std::ifstream in(path);
  if (!in) throw TsplibError(path, 0, "cannot open the file");
  return parse_tsplib(in, path);
}

void write_tsplib_tour(std::ostream& out, const std::string& name, const std::string& comment,
                       const std::vector<int>& tour) {
  out << "NAME : " << name << "\n";
  if (!comment.empty()) out << "COMMENT : " << comment << "\n";
  out << "TYPE : TOUR\n";
  out << "DIMENSION : " << tour.size() << "\n";
  out << "TOUR_SECTION\n";
  for (int node : tour) out << node + 1 << "\n";
  out << "-1\nEOF\n";
}

std::vector<int> parse_tsplib_tour(std::istream& in, const std::string& source) {
  std::string line;
  int line_number = 0;
  long long dimension = -1;
  std::vector<int> tour;
  bool in_section = false, done = false;
  auto fail = [&](const std::string& message) { throw TsplibError(source, line_number, message); };
  while (!done && std::getline(in, line)) {
    ++line_number;
    const std::string text = trim(line);
    if (text.empty()) continue;
    if (in_section) {
      for (const std::string& token : split(text)) {
        long long id = 0;
        if (!parse_integer(token, &id)) fail("tour entry '" + token + "' is not an integer");
        if (id == -1) {
          done = true;
          break;
        }
        if (id < 1 || id > dimension) fail("tour node " + token + " is outside 1..DIMENSION");
        tour.push_back(static_cast<int>(id - 1));
      }
      continue;
    }
    const size_t colon = text.find(':');
    const std::string key = trim(text.substr(0, colon));
    const std::string value = colon == std::string::npos ? "" : trim(text.substr(colon + 1));
    if (key == "TOUR_SECTION") {
      if (dimension < 1) fail("TOUR_SECTION before DIMENSION");
      in_section = true;
    } else if (key == "DIMENSION") {
      if (!parse_integer(value, &dimension) || dimension < 1) fail("bad DIMENSION '" + value + "'");
    } else if (key == "TYPE") {
      if (value != "TOUR") fail("TYPE " + value + " is not TOUR");
    } else if (key != "NAME" && key != "COMMENT") {
      fail("unexpected '" + text + "'");
    }
  }
  if (!done) fail("TOUR_SECTION does not end with -1");
  if (!is_permutation_of(tour, static_cast<int>(dimension))) {
    fail("the tour does not visit each of the DIMENSION nodes exactly once");
  }
  return tour;
}

}  // namespace vitreo::tsp
