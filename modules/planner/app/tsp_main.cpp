// vitreo-tsp: solves a TSPLIB instance with the planner's Ant Colony System.
#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "vitreo/core/files.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/tsplib.hpp"

namespace {

// "" if text is a count (digits only, at most 2^64 - 1), else what is wrong with it: stoull
// would skip blanks and wrap a sign (" -1" to 2^64 - 1).
std::string count_complaint(const std::string& text) {
  const bool digits = !text.empty() && std::all_of(text.begin(), text.end(), [](char c) {
    return std::isdigit(static_cast<unsigned char>(c)) != 0;
  });
  try {
    if (digits) {
      std::stoull(text, nullptr, 10);
      return "";
    }
  } catch (...) {
  }
  return "expected a non-negative integer, got '" + text + "'";
}

// A count that parse() has checked with count_complaint.
uint64_t count(const vitreo::CommandLine& cli, const std::string& name) {
  return std::stoull(cli.get(name), nullptr, 10);
}

std::string json_string(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char escaped[8];
      std::snprintf(escaped, sizeof escaped, "\\u%04x", static_cast<unsigned>(c));
      out += escaped;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

}  // namespace

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-tsp", [&] {
    vitreo::CommandLine cli("vitreo-tsp",
                            "Solves a symmetric TSPLIB instance with the Ant Colony System and "
                            "2-opt/Or-opt local search.");
    cli.allow_positional("FILE", "TSPLIB .tsp file", 1, 1);
    cli.seed_option("random seed (same seed and iterations: same tour)", "1");
    cli.option("iterations", "iteration budget (default 1000, or no limit with --time-limit)", "");
    cli.option("time-limit", "extra stop after S seconds of wall time (0 = none)", "0");
    cli.option("tour", "write the best tour to this TSPLIB TOUR file", "");
    cli.flag("json", "print one JSON line {name, n, length, time_s}");
    // Usage errors exit 2 (parse() reports them), a bad file 1.
    cli.check("iterations", count_complaint);
    cli.check_number("time-limit", vitreo::NumberRule::at_least(0.0));
    if (!cli.parse(argc, argv)) return cli.exit_code();

    vitreo::tsp::AcsOptions options;
    options.seed = static_cast<uint64_t>(cli.get_whole("seed"));
    options.time_limit_s = cli.get_number("time-limit");
    if (cli.is_set("iterations")) {
      const uint64_t iterations = count(cli, "iterations");
      if (iterations > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
        std::cerr << "vitreo-tsp: --iterations must be at most 2^63 - 1, got " << iterations
                  << "\n";
        return 2;
      }
      options.max_iterations = static_cast<int64_t>(iterations);
    } else {
      options.max_iterations = options.time_limit_s > 0.0 ? 0 : 1000;
    }
    std::string error;
    if (options.max_iterations == 0 && !(options.time_limit_s > 0.0)) {
      std::cerr << "vitreo-tsp: --iterations 0 (no limit) needs --time-limit (see --help)\n";
      return 2;
    }
    if (!options.is_valid(&error)) {
      std::cerr << "vitreo-tsp: " << error << " (see --help)\n";
      return 2;
    }

    const std::string path = cli.positional().front();
    const vitreo::tsp::TsplibInstance instance = vitreo::tsp::read_tsplib_file(path);
    const vitreo::tsp::CostMatrix cost = instance.cost_matrix();
    // Before the solve, which may run for --time-limit: a file that cannot be written is known
    // now (and one from before is left as it is until this one replaces it).
    if (cli.is_set("tour")) {
      if (const std::string why = vitreo::why_unwritable(cli.get("tour"), {path}); !why.empty())
        throw std::runtime_error("--tour: cannot write " + cli.get("tour") + " (" + why + ")");
    }

    const auto started = std::chrono::steady_clock::now();
    const vitreo::tsp::AcsResult result = vitreo::tsp::solve_tour(cost, options);
    const double time_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    const int64_t length = instance.tour_length(result.tour);

    if (cli.is_set("tour")) {
      std::ostringstream comment;
      comment << "Length " << length << ", vitreo-tsp (ACS, seed " << options.seed << ", "
              << result.iterations << " iterations)";
      std::ofstream tour_file(cli.get("tour"));
      vitreo::tsp::write_tsplib_tour(tour_file, instance.name, comment.str(), result.tour);
      tour_file.flush();
      if (!tour_file) throw std::runtime_error("--tour: cannot write " + cli.get("tour"));
    }

    char time_text[32];
    std::snprintf(time_text, sizeof time_text, "%.4f", time_s);
    if (cli.is_set("json")) {
      std::cout << "{\"name\": " << json_string(instance.name) << ", \"n\": " << instance.dimension
                << ", \"length\": " << length << ", \"time_s\": " << time_text << "}" << std::endl;
    } else {
      std::cout << instance.name << ": n " << instance.dimension << ", length " << length << ", "
                << result.iterations << " iterations (best at " << result.best_iteration
                << ", stopped by " << vitreo::tsp::to_string(result.stop) << "), " << time_text
                << " s" << std::endl;
    }
    return 0;
  });
}
