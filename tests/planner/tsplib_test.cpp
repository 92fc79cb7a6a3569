// TSPLIB reader: the distance rules against hand-computed values and published optima, every
// explicit matrix layout, malformed files, TOUR files and the vitreo-tsp command.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "../support/run_command.hpp"
#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/tsplib.hpp"

namespace vitreo::tsp {
namespace {

TsplibInstance parse(const std::string& text) {
  std::istringstream in(text);
  return parse_tsplib(in, "test.tsp");
}

/// Held-Karp dynamic programme: exact optimal closed tour length (n <= 16).
int64_t held_karp(const TsplibInstance& instance) {
  const int n = instance.dimension;
  const int m = n - 1;  // node 0 is the fixed start
  const int64_t kInf = std::numeric_limits<int64_t>::max() / 4;
  std::vector<int64_t> best((static_cast<size_t>(1) << m) * static_cast<size_t>(m), kInf);
  auto at = [m](unsigned mask, int last) { return static_cast<size_t>(mask) * m + last; };
  for (int j = 0; j < m; ++j) best[at(1u << j, j)] = instance.distance(0, j + 1);
  for (unsigned mask = 1; mask < (1u << m); ++mask) {
    for (int last = 0; last < m; ++last) {
      const int64_t here = best[at(mask, last)];
      if (here >= kInf || !(mask & (1u << last))) continue;
      for (int next = 0; next < m; ++next) {
        if (mask & (1u << next)) continue;
        int64_t& slot = best[at(mask | (1u << next), next)];
        slot = std::min(slot, here + instance.distance(last + 1, next + 1));
      }
    }
  }
  int64_t optimum = kInf;
  for (int last = 0; last < m; ++last) {
    optimum = std::min(optimum, best[at((1u << m) - 1, last)] + instance.distance(last + 1, 0));
  }
  return optimum;
}

std::string data_dir() {
  const char* env = std::getenv("VITREO_TSPLIB_DIR");
  return env ? env : std::string(VITREO_SOURCE_DIR) + "/data/tsplib";
}

std::map<std::string, int64_t> read_optima() {
  std::map<std::string, int64_t> optima;
  std::ifstream in(data_dir() + "/optima.tsv");
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string name;
    int64_t optimum = 0;
    if (fields >> name >> optimum) optima[name] = optimum;
  }
  return optima;
}

constexpr char kUlysses16[] = R"(NAME: ulysses16.tsp
TYPE: TSP
COMMENT: Odyssey of Ulysses (Groetschel/Padberg)
DIMENSION: 16
EDGE_WEIGHT_TYPE: GEO
DISPLAY_DATA_TYPE: COORD_DISPLAY
NODE_COORD_SECTION
 1 38.24 20.42
 2 39.57 26.15
 3 40.56 25.32
 4 36.26 23.12
 5 33.48 10.54
 6 37.56 12.19
 7 38.42 13.11
 8 37.52 20.44
 9 41.23 9.10
 10 41.17 13.05
 11 36.08 -5.21
 12 38.47 15.13
 13 38.15 15.35
 14 37.51 15.17
 15 35.49 14.32
 16 39.36 19.56
 EOF
)";

// ---- distance rules, by hand ----------------------------------------------------------------

TEST(TsplibDistance, Euclidean2dRoundsToNearest) {
  // eil51 nodes 1 (37, 52) and 2 (49, 49): sqrt(153) = 12.37.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc2d, {37, 52}, {49, 49}), 12);
  // 12.5 exactly rounds up: (0, 0) to (7.5, 10) is 12.5.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc2d, {0, 0}, {7.5, 10}), 13);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc2d, {0, 0}, {3, 4}), 5);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc2d, {1, 1}, {1, 1}), 0);
}

TEST(TsplibDistance, Ceil2dRoundsUp) {
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kCeil2d, {37, 52}, {49, 49}), 13);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kCeil2d, {0, 0}, {3, 4}), 5);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kCeil2d, {0, 0}, {0.1, 0}), 1);
}

TEST(TsplibDistance, Euclidean3dUsesAllThreeAxes) {
  // sqrt(1 + 4 + 9) = 3.74 -> 4; sqrt(9 + 16 + 144) = 13.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc3d, {0, 0, 0}, {1, 2, 3}), 4);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kEuc3d, {1, 1, 1}, {4, 5, 13}), 13);
}

TEST(TsplibDistance, AttIsPseudoEuclidean) {
  // att48 nodes 1 (6734, 1453) and 2 (2233, 10): r = sqrt(22341250 / 10) = 1494.70 -> 1495.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kAtt, {6734, 1453}, {2233, 10}), 1495);
  // r = sqrt(10) = 3.16: nint gives 3 < r, so the rule adds one.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kAtt, {0, 0}, {10, 0}), 4);
  // r = sqrt(40) = 6.32 -> 7; r = sqrt(90) = 9.49 -> 10; r = sqrt(9) = 3 exactly stays 3.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kAtt, {0, 0}, {20, 0}), 7);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kAtt, {0, 0}, {30, 0}), 10);
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kAtt, {0, 0}, {9, 3}), 3);
}

TEST(TsplibDistance, GeoTruncatesDegrees) {
  // ulysses16 nodes 1 (38.24, 20.42) and 2 (39.57, 26.15). Truncating 39.57 to 39 degrees and
  // 57 minutes gives 509; rounding it to 40 degrees (TSPLIB's text says nint) would give 492.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kGeo, {38.24, 20.42}, {39.57, 26.15}), 509);
  // Negative longitude (node 11, 36.08 -5.21): truncation towards zero.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kGeo, {38.24, 20.42}, {36.08, -5.21}), 2314);
  // Equal points: acos(1) = 0, plus TSPLIB's 1.0 before truncation.
  EXPECT_EQ(tsplib_distance(EdgeWeightType::kGeo, {38.24, 20.42}, {38.24, 20.42}), 1);
}

// ---- optima reproduced ----------------------------------------------------------------------

TEST(TsplibOptimum, Ulysses16ByHeldKarpIsThePublishedOptimum) {
  const TsplibInstance instance = parse(kUlysses16);
  EXPECT_EQ(instance.name, "ulysses16.tsp");
  EXPECT_EQ(instance.dimension, 16);
  EXPECT_EQ(instance.edge_weight_type, EdgeWeightType::kGeo);
  EXPECT_EQ(held_karp(instance), 6859);  // optima.tsv
}

TEST(TsplibOptimum, HeldKarpMatchesBruteForceOnSubInstances) {
  // The oracle itself, against full enumeration, on the first 9 nodes of ulysses16.
  TsplibInstance full = parse(kUlysses16);
  TsplibInstance small;
  small.dimension = 9;
  small.distances.resize(81);
  for (int i = 0; i < 9; ++i) {
    for (int j = 0; j < 9; ++j)
      small.distances[static_cast<size_t>(i * 9 + j)] = full.distance(i, j);
  }
  std::vector<int> order = {0, 1, 2, 3, 4, 5, 6, 7, 8};
  int64_t brute = std::numeric_limits<int64_t>::max();
  do {
    brute = std::min(brute, small.tour_length(order));
  } while (std::next_permutation(order.begin() + 1, order.end()));
  EXPECT_EQ(held_karp(small), brute);
}

// Every instance in the data directory up to 100 nodes: the ACS must never go below the proven
// optimum (that would prove the distance rule wrong) and must reach it with one of 3 seeds.
// This checks EUC_2D, ATT, GEO and EXPLICIT (FULL_MATRIX, UPPER_ROW, LOWER_DIAG_ROW) files.
TEST(TsplibOptimum, AcsReproducesPublishedOptima) {
  const std::map<std::string, int64_t> optima = read_optima();
  ASSERT_FALSE(optima.empty()) << "no TSPLIB data in " << data_dir();
  int checked = 0;
  for (const auto& [name, optimum] : optima) {
    const TsplibInstance instance = read_tsplib_file(data_dir() + "/" + name + ".tsp");
    if (instance.dimension > 100) continue;
    const CostMatrix cost = instance.cost_matrix();
    int64_t best = std::numeric_limits<int64_t>::max();
    for (uint64_t seed = 1; seed <= 3 && best != optimum; ++seed) {
      AcsOptions options;
      options.seed = seed;
      options.max_iterations = 1500;
      options.target_cost = static_cast<double>(optimum);
      const AcsResult result = solve_tour(cost, options);
      const int64_t length = instance.tour_length(result.tour);
      EXPECT_EQ(static_cast<double>(length), result.cost) << name;
      EXPECT_GE(length, optimum) << name << ": below the proven optimum, distance rule wrong";
      best = std::min(best, length);
    }
    EXPECT_EQ(best, optimum) << name << " (" << to_string(instance.edge_weight_type) << ")";
    ++checked;
  }
  EXPECT_GE(checked, 10);
}

// ---- explicit matrix layouts ----------------------------------------------------------------

std::string explicit_file(const std::vector<std::vector<int>>& w, const std::string& format,
                          int per_line) {
  const int n = static_cast<int>(w.size());
  std::ostringstream out;
  out << "NAME : layout\nTYPE : TSP\nDIMENSION : " << n << "\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
      << "EDGE_WEIGHT_FORMAT : " << format << "\nEDGE_WEIGHT_SECTION\n";
  std::vector<int> values;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const bool take = (format == "FULL_MATRIX") || (format == "UPPER_ROW" && j > i) ||
                        (format == "LOWER_ROW" && j < i) ||
                        (format == "UPPER_DIAG_ROW" && j >= i) ||
                        (format == "LOWER_DIAG_ROW" && j <= i);
      if (take) values.push_back(w[static_cast<size_t>(i)][static_cast<size_t>(j)]);
    }
  }
  // Rows wrap at an arbitrary width, as in real files (gr24).
  for (size_t k = 0; k < values.size(); ++k) {
    out << " " << values[k] << ((k + 1) % static_cast<size_t>(per_line) == 0 ? "\n" : "");
  }
  out << "\nEOF\n";
  return out.str();
}

TEST(TsplibExplicit, EveryFormatGivesTheSameMatrix) {
  std::mt19937 random(7);
  const int n = 9;
  std::vector<std::vector<int>> w(n, std::vector<int>(n, 0));
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      w[static_cast<size_t>(i)][static_cast<size_t>(j)] =
          w[static_cast<size_t>(j)][static_cast<size_t>(i)] = static_cast<int>(random() % 1000);
    }
  }
  for (const char* format :
       {"FULL_MATRIX", "UPPER_ROW", "LOWER_ROW", "UPPER_DIAG_ROW", "LOWER_DIAG_ROW"}) {
    for (int per_line : {1, 7, 100}) {
      const TsplibInstance instance = parse(explicit_file(w, format, per_line));
      ASSERT_EQ(instance.dimension, n);
      EXPECT_STREQ(to_string(instance.edge_weight_format), format);
      for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
          ASSERT_EQ(instance.distance(i, j), w[static_cast<size_t>(i)][static_cast<size_t>(j)])
              << format << " width " << per_line << " at " << i << "," << j;
        }
      }
    }
  }
}

TEST(TsplibExplicit, Gr24InEveryFormatHasTheSameOptimum) {
  const std::map<std::string, int64_t> optima = read_optima();
  ASSERT_FALSE(optima.empty()) << "no TSPLIB data in " << data_dir();
  const TsplibInstance gr24 = read_tsplib_file(data_dir() + "/gr24.tsp");
  ASSERT_EQ(gr24.edge_weight_format, EdgeWeightFormat::kLowerDiagRow);
  std::vector<std::vector<int>> w(24, std::vector<int>(24));
  for (int i = 0; i < 24; ++i) {
    for (int j = 0; j < 24; ++j)
      w[static_cast<size_t>(i)][static_cast<size_t>(j)] = static_cast<int>(gr24.distance(i, j));
  }
  for (const char* format : {"FULL_MATRIX", "UPPER_ROW", "LOWER_ROW", "UPPER_DIAG_ROW"}) {
    const TsplibInstance copy = parse(explicit_file(w, format, 12));
    EXPECT_EQ(copy.distances, gr24.distances) << format;
    AcsOptions options;
    options.max_iterations = 300;
    const AcsResult result = solve_tour(copy.cost_matrix(), options);
    EXPECT_EQ(copy.tour_length(result.tour), optima.at("gr24")) << format;
  }
}

// ---- malformed files ------------------------------------------------------------------------

struct Malformed {
  const char* what;
  std::string text;
  int line;
  const char* message;  // a part of the error text
};

TEST(TsplibMalformed, ErrorsNameTheLine) {
  const std::string header = "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\n";
  const std::vector<Malformed> cases = {
      {"non-numeric coordinate", header + "NODE_COORD_SECTION\n1 0 0\n2 abc 1\n3 1 1\nEOF\n", 7,
       "'abc' is not a finite number"},
      {"coordinate too large for exact tour lengths",
       header + "NODE_COORD_SECTION\n1 0 0\n2 1e300 1\n3 1 1\nEOF\n", 7, "'1e300' is beyond"},
      {"a second weight type after the data (read under the first)",
       header + "NODE_COORD_SECTION\n1 0 0\n2 1 1\n3 1 1\nEDGE_WEIGHT_TYPE : EXPLICIT\nEOF\n", 9,
       "second EDGE_WEIGHT_TYPE"},
      {"a second weight format",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "UPPER_ROW\nEDGE_WEIGHT_SECTION\n1 2 3\nEDGE_WEIGHT_FORMAT : FULL_MATRIX\n",
       8, "second EDGE_WEIGHT_FORMAT"},
      {"weight too large for exact tour lengths",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "UPPER_ROW\nEDGE_WEIGHT_SECTION\n1 10000000000000 3\n",
       7, "at most 1000000000000"},
      {"too few nodes", header + "NODE_COORD_SECTION\n1 0 0\n2 1 1\nEOF\n", 8, "2 of 3 nodes"},
      {"file ends in the section", header + "NODE_COORD_SECTION\n1 0 0\n", 6, "end of the file"},
      {"node id out of range", header + "NODE_COORD_SECTION\n1 0 0\n4 1 1\n3 1 1\n", 7,
       "outside 1..3"},
      {"duplicate node", header + "NODE_COORD_SECTION\n1 0 0\n1 1 1\n3 1 1\n", 7, "twice"},
      {"missing y", header + "NODE_COORD_SECTION\n1 0 0\n2 1\n3 1 1\n", 7, "expected 3 numbers"},
      {"extra node", header + "NODE_COORD_SECTION\n1 0 0\n2 1 1\n3 1 1\n4 2 2\nEOF\n", 9,
       "more entries than DIMENSION"},
      {"section before DIMENSION",
       "NAME : bad\nTYPE : TSP\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n", 4,
       "before DIMENSION"},
      {"bad DIMENSION", "NAME : bad\nTYPE : TSP\nDIMENSION : three\n", 3, "positive integer"},
      {"zero DIMENSION", "NAME : bad\nTYPE : TSP\nDIMENSION : 0\n", 3, "positive integer"},
      {"unsupported type", "NAME : bad\nTYPE : ATSP\n", 2, "TYPE ATSP is not supported"},
      {"unsupported weight type",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : MAN_2D\n", 4,
       "unsupported EDGE_WEIGHT_TYPE 'MAN_2D'"},
      {"unknown keyword", header + "CAPACITY : 10\n", 5, "unknown or unsupported keyword CAPACITY"},
      {"missing colon", "NAME bad\n", 1, "expected 'KEYWORD : value'"},
      {"empty file", "", 1, "empty file"},
      {"no data", header + "EOF\n", 5, "missing NODE_COORD_SECTION"},
      {"no TYPE",
       "NAME : bad\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 1 "
       "1\n3 1 1\n",
       7, "missing TYPE"},
      {"unsupported section",
       header + "NODE_COORD_SECTION\n1 0 0\n2 1 1\n3 1 1\nFIXED_EDGES_SECTION\n1 2\n-1\n", 9,
       "unsupported section FIXED_EDGES_SECTION"},
      {"coordinates for EXPLICIT",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nNODE_COORD_SECTION\n",
       5, "EXPLICIT"},
      {"weights without format",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_SECTION\n1 "
       "2 "
       "3\n",
       5, "before EDGE_WEIGHT_FORMAT"},
      {"weights for coordinates", header + "EDGE_WEIGHT_SECTION\n", 5,
       "needs EDGE_WEIGHT_TYPE EXPLICIT"},
      {"too many weights",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "UPPER_ROW\nEDGE_WEIGHT_SECTION\n1 2\n3 4\n",
       8, "more than the 3 weights"},
      {"too few weights",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "LOWER_ROW\nEDGE_WEIGHT_SECTION\n1 2\nEOF\n",
       8, "2 of 3 weights"},
      {"fractional weight",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "UPPER_ROW\nEDGE_WEIGHT_SECTION\n1\n2.5 3\n",
       8, "not a non-negative integer"},
      {"negative weight",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "UPPER_ROW\nEDGE_WEIGHT_SECTION\n1 -2 3\n",
       7, "not a non-negative integer"},
      {"asymmetric full matrix",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "FULL_MATRIX\nEDGE_WEIGHT_SECTION\n0 1 2\n1 0 3\n2 4 0\n",
       9, "not symmetric: row 3 column 2"},
      {"unknown format",
       "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : "
       "FUNCTION\n",
       5, "unsupported EDGE_WEIGHT_FORMAT"},
  };
  for (const Malformed& c : cases) {
    try {
      parse(c.text);
      ADD_FAILURE() << c.what << ": parsed without an error";
    } catch (const TsplibError& error) {
      EXPECT_EQ(error.line(), c.line) << c.what << ": " << error.what();
      const std::string what = error.what();
      EXPECT_EQ(what.rfind("test.tsp:" + std::to_string(c.line) + ": ", 0), 0u) << what;
      EXPECT_NE(what.find(c.message), std::string::npos) << c.what << ": " << what;
    }
  }
}

TEST(TsplibMalformed, MissingFileIsAnError) {
  EXPECT_THROW(read_tsplib_file("/nonexistent/none.tsp"), TsplibError);
}

TEST(TsplibParse, AcceptsLayoutVariants) {
  // Spaces around the colon or none, CRLF line ends, blank lines, exponent coordinates, a
  // DISPLAY_DATA_SECTION, no EOF.
  const TsplibInstance instance = parse(
      "NAME:x\r\nTYPE : TSP\r\nCOMMENT : one\nCOMMENT: two\nDIMENSION:3\nEDGE_WEIGHT_TYPE : "
      "CEIL_2D\n\nNODE_COORD_SECTION\n3 3.0e+00 4.0e+00\n1 0 0\n 2   0.0   1.5\n"
      "DISPLAY_DATA_SECTION\n1 0 0\n2 1 1\n3 2 2\n");
  EXPECT_EQ(instance.name, "x");
  EXPECT_EQ(instance.comment, "one\ntwo");
  EXPECT_EQ(instance.distance(0, 2), 5);
  EXPECT_EQ(instance.distance(0, 1), 2);  // ceil(1.5)
  EXPECT_EQ(instance.distance(1, 2), 4);  // ceil(sqrt(9 + 6.25)) = ceil(3.905)
  EXPECT_EQ(instance.tour_length({0, 1, 2}), 11);
}

// A byte order mark before the first keyword, and the two-dimensional display data of a
// three-dimensional instance, were rejected as malformed.
TEST(TsplibParse, AcceptsAByteOrderMarkAndTwoDimensionalDisplayDataOfEuc3d) {
  const TsplibInstance instance = parse(
      "\xEF\xBB\xBFNAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_3D\n"
      "NODE_COORD_SECTION\n1 0 0 0\n2 2 3 6\nDISPLAY_DATA_SECTION\n1 0 0\n2 1 1\nEOF\n");
  EXPECT_EQ(instance.name, "x");
  EXPECT_EQ(instance.distance(0, 1), 7);  // sqrt(4 + 9 + 36)
}

// ---- TOUR files -----------------------------------------------------------------------------

TEST(TsplibTour, WriteThenParseRoundTrips) {
  const std::vector<int> tour = {0, 4, 2, 1, 3};
  std::stringstream file;
  write_tsplib_tour(file, "five", "Length 12", tour);
  const std::string text = file.str();
  EXPECT_NE(text.find("TYPE : TOUR"), std::string::npos);
  EXPECT_NE(text.find("DIMENSION : 5"), std::string::npos);
  EXPECT_NE(text.find("TOUR_SECTION\n1\n5\n3\n2\n4\n-1\nEOF\n"), std::string::npos) << text;
  EXPECT_EQ(parse_tsplib_tour(file, "five.tour"), tour);
}

TEST(TsplibTour, RejectsAToursThatIsNotAPermutation) {
  std::istringstream file("NAME : t\nTYPE : TOUR\nDIMENSION : 3\nTOUR_SECTION\n1\n2\n2\n-1\nEOF\n");
  EXPECT_THROW(parse_tsplib_tour(file, "t.tour"), TsplibError);
}

// ---- the command ----------------------------------------------------------------------------

std::string tsp_binary() { return std::string(VITREO_BINARY_DIR) + "/bin/vitreo-tsp"; }

int run(const std::string& command, std::string* output) {
  return vitreo::testing::run_command(command, output);
}

std::string temp_path(const std::string& name) {
  const char* dir = std::getenv("TMPDIR");
  // The process id keeps concurrent test runs (other build trees) apart.
  return std::string(dir ? dir : "/tmp") + "/vitreo_tsplib_test_" + std::to_string(getpid()) + "_" +
         name;
}

TEST(TspCommand, JsonLineAndTourFile) {
  ASSERT_TRUE(std::ifstream(tsp_binary())) << tsp_binary() << " not built";
  const std::string problem = temp_path("ulysses16.tsp"), tour = temp_path("ulysses16.tour");
  std::ofstream(problem) << kUlysses16;
  std::string output;
  ASSERT_EQ(run(tsp_binary() + " " + problem + " --seed 3 --iterations 200 --json --tour " + tour,
                &output),
            0)
      << output;
  EXPECT_EQ(
      output.rfind("{\"name\": \"ulysses16.tsp\", \"n\": 16, \"length\": 6859, \"time_s\": ", 0),
      0u)
      << output;
  EXPECT_EQ(std::count(output.begin(), output.end(), '\n'), 1) << output;
  std::ifstream tour_file(tour);
  const std::vector<int> nodes = parse_tsplib_tour(tour_file, tour);
  EXPECT_EQ(parse(kUlysses16).tour_length(nodes), 6859);
  std::remove(problem.c_str());
  std::remove(tour.c_str());
}

TEST(TspCommand, MalformedFileExitsNonZeroNamingTheLine) {
  ASSERT_TRUE(std::ifstream(tsp_binary())) << tsp_binary() << " not built";
  const std::string problem = temp_path("bad.tsp");
  std::ofstream(problem) << "NAME : bad\nTYPE : TSP\nDIMENSION : 2\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                            "NODE_COORD_SECTION\n1 0 0\n2 zero 1\n";
  std::string output;
  EXPECT_NE(run(tsp_binary() + " " + problem, &output), 0);
  EXPECT_NE(output.find(problem + ":7: "), std::string::npos) << output;
  EXPECT_NE(run(tsp_binary() + " " + temp_path("missing.tsp"), &output), 0);
  // Bad flags on a good file: the flag is named.
  const std::string good = temp_path("good.tsp");
  std::ofstream(good) << "NAME : good\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                         "NODE_COORD_SECTION\n1 0 0\n2 3 0\n3 0 4\nEOF\n";
  // --seed takes what the nodes' --seed and the configuration take: 0 to 2^63 - 1.
  for (const std::string seed : {"7", "+7", "0", "9223372036854775807"})
    EXPECT_EQ(run(tsp_binary() + " " + good + " --seed " + seed, &output), 0) << seed << output;
  for (const std::string flags : {"--seed -1", "--seed ' -1'", "--seed 1x",
                                  "--seed 9223372036854775808", "--iterations ''"}) {
    EXPECT_EQ(run(tsp_binary() + " " + good + " " + flags, &output), 2) << flags;
    const std::string option = flags.substr(0, flags.find(' '));
    EXPECT_NE(output.find(option == "--seed" ? "--seed: must be a whole number in [0, 2^63 - 1]"
                                             : "--iterations: expected"),
              std::string::npos)
        << flags << ": " << output;
  }
  EXPECT_NE(run(tsp_binary() + " " + good + " --bogus", &output), 0);
  EXPECT_NE(output.find("bogus"), std::string::npos) << output;
  // A tour file that cannot be written is found before the solve (here 100 s of it).
  EXPECT_NE(
      run(tsp_binary() + " " + good + " --time-limit 100 --tour /nonexistent/dir/x.tour", &output),
      0);
  EXPECT_NE(output.find("--tour: cannot write /nonexistent/dir/x.tour"), std::string::npos)
      << output;
  // Nor over the instance itself: it would be gone.
  EXPECT_EQ(run(tsp_binary() + " " + good + " --tour " + good, &output), 1);
  EXPECT_NE(output.find("--tour: cannot write " + good + " (it is the input " + good + " itself)"),
            std::string::npos)
      << output;
  EXPECT_EQ(run(tsp_binary() + " " + good, &output), 0) << "the instance is intact: " << output;
  std::remove(problem.c_str());
  std::remove(good.c_str());
}

}  // namespace
}  // namespace vitreo::tsp
