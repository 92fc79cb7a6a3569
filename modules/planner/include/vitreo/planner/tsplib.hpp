#pragma once
// TSPLIB reader for symmetric TSP instances and writer for TOUR files (Reinelt, "TSPLIB 95").
//
// Supported: NAME, TYPE (TSP only), COMMENT, DIMENSION, EDGE_WEIGHT_TYPE (EUC_2D, CEIL_2D,
// EUC_3D, ATT, GEO, EXPLICIT), EDGE_WEIGHT_FORMAT (FULL_MATRIX, UPPER_ROW, LOWER_ROW,
// UPPER_DIAG_ROW, LOWER_DIAG_ROW), NODE_COORD_TYPE, DISPLAY_DATA_TYPE, NODE_COORD_SECTION,
// EDGE_WEIGHT_SECTION, DISPLAY_DATA_SECTION (read and ignored) and EOF. Anything else is an
// error that names the file and line.
//
// Distances are TSPLIB's integers, computed exactly as TSPLIB 95 specifies (x, y, z the
// coordinates, nint(v) = floor(v + 0.5)):
//   EUC_2D, EUC_3D  nint(sqrt(dx^2 + dy^2 [+ dz^2]))
//   CEIL_2D         ceil(sqrt(dx^2 + dy^2))
//   ATT             r = sqrt((dx^2 + dy^2) / 10), t = nint(r), d = t < r ? t + 1 : t
//   GEO             x = latitude, y = longitude as DDD.MM (degrees, minutes): deg = the
//                   coordinate truncated to whole degrees, min = coordinate - deg,
//                   rad = PI (deg + 5 min / 3) / 180 with PI = 3.141592;
//                   q1 = cos(lon_i - lon_j), q2 = cos(lat_i - lat_j), q3 = cos(lat_i + lat_j),
//                   d = (int)(RRR acos(((1 + q1) q2 - (1 - q1) q3) / 2) + 1), RRR = 6378.388.
// (Truncating the degrees, not rounding them, is what reproduces the published GEO optima.)

#include <cstdint>
#include <istream>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/planner/tour_cost.hpp"

namespace vitreo::tsp {

enum class EdgeWeightType { kEuc2d, kCeil2d, kEuc3d, kAtt, kGeo, kExplicit };
enum class EdgeWeightFormat {
  kNone,
  kFullMatrix,
  kUpperRow,
  kLowerRow,
  kUpperDiagRow,
  kLowerDiagRow
};

const char* to_string(EdgeWeightType type);
const char* to_string(EdgeWeightFormat format);

struct TsplibPoint {
  double x = 0.0, y = 0.0, z = 0.0;
};

/// TSPLIB distance between two nodes for a coordinate type (not kExplicit).
int64_t tsplib_distance(EdgeWeightType type, const TsplibPoint& a, const TsplibPoint& b);

/// A parse failure: what() is "SOURCE:LINE: message".
class TsplibError : public std::runtime_error {
 public:
  TsplibError(const std::string& source, int line, const std::string& message);
  int line() const { return line_; }

 private:
  int line_;
};

/// The largest DIMENSION accepted (the instance is held as a dense matrix).
inline constexpr int kTsplibMaxDimension = 5000;
/// The largest |coordinate| and explicit weight accepted: a tour of kTsplibMaxDimension edges
/// then stays below 2^53 (exact as a double, far from int64 overflow).
inline constexpr double kTsplibMaxCoordinate = 1e11;
inline constexpr double kTsplibMaxWeight = 1e12;

struct TsplibInstance {
  std::string name, comment;
  int dimension = 0;
  EdgeWeightType edge_weight_type = EdgeWeightType::kEuc2d;
  EdgeWeightFormat edge_weight_format = EdgeWeightFormat::kNone;
  /// Node coordinates (empty for EXPLICIT), node i of the file at index i - 1.
  std::vector<TsplibPoint> coords;
  /// Dense symmetric distances, zero diagonal.
  std::vector<int64_t> distances;

  int64_t distance(int i, int j) const {
    return distances[static_cast<size_t>(i) * static_cast<size_t>(dimension) +
                     static_cast<size_t>(j)];
  }
  /// Length of the closed tour (0-based node order).
  int64_t tour_length(const std::vector<int>& tour) const;
  /// The distances as doubles for the solvers (exact: they are integers far below 2^53).
  CostMatrix cost_matrix() const;
};

/// Parses a TSPLIB file. Throws TsplibError naming `source` and the line on malformed input.
TsplibInstance parse_tsplib(std::istream& in, const std::string& source);
/// Reads and parses a file; throws TsplibError (also when it cannot be opened).
TsplibInstance read_tsplib_file(const std::string& path);

/// Writes a TSPLIB TOUR file: the nodes of `tour` (0-based) as 1-based ids, then -1 and EOF.
void write_tsplib_tour(std::ostream& out, const std::string& name, const std::string& comment,
                       const std::vector<int>& tour);
/// Parses a TOUR file back into 0-based nodes (checks DIMENSION and that it is a permutation).
std::vector<int> parse_tsplib_tour(std::istream& in, const std::string& source);

}  // namespace vitreo::tsp
