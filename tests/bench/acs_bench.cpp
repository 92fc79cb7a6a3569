// vitreo-bench-acs: the Ant Colony System on TSPLIB instances with proven optima.
//
// For every instance and seed 1..N it runs solve_tour() under a wall-clock limit (default 2 s),
// stopping early at the proven optimum, and reports the mean gap to the optimum, the best and
// worst lengths, how many runs reached the optimum, and the mean time and iterations. With
// --markdown it prints the table for docs/bench-acs.md.
//
// Instances and optima are read from the TSPLIB directory (--data, default
// data/tsplib in the repository, or $VITREO_TSPLIB_DIR).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/planner/acs.hpp"
#include "vitreo/planner/tsplib.hpp"

namespace {

std::vector<std::string> split_commas(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

std::map<std::string, int64_t> read_optima(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open " + path);
  std::map<std::string, int64_t> optima;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string name;
    int64_t optimum = 0;
    if (fields >> name >> optimum) optima[name] = optimum;
  }
  return optima;
}

struct Row {
  std::string name;
  int n = 0;
  int64_t optimum = 0;
  double mean_length = 0.0, mean_gap_pct = 0.0, mean_time_s = 0.0, mean_iterations = 0.0;
  int64_t best = 0, worst = 0;
  int optimal_runs = 0, runs = 0;
};

/// Setup and per-iteration time of the default solver on random points in a square (the
/// planner's cleanup tour is of this kind), for choosing iteration budgets.
int scaling(const std::vector<std::string>& sizes) {
  std::printf(
      "| n | kind | setup + initial tour | per iteration | cost after 100 iterations / "
      "initial |\n|---:|---|---:|---:|---:|\n");
  for (const std::string& size : sizes) {
    const int n = std::stoi(size);
    std::mt19937_64 random(static_cast<uint64_t>(n));
    std::uniform_real_distribution<double> coordinate(0.0, 100.0);
    std::vector<std::pair<double, double>> points(static_cast<size_t>(n));
    for (auto& p : points) p = {coordinate(random), coordinate(random)};
    vitreo::tsp::CostMatrix cost(n);
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) {
        cost.set(
            i, j,
            std::hypot(
                points[static_cast<size_t>(i)].first - points[static_cast<size_t>(j)].first,
                points[static_cast<size_t>(i)].second - points[static_cast<size_t>(j)].second));
      }
    }
    for (const bool open : {false, true}) {
      double seconds[2] = {0.0, 0.0};
      vitreo::tsp::AcsResult result;
      for (const int64_t iterations : {1, 101}) {
        vitreo::tsp::AcsOptions options;
        options.max_iterations = iterations;
        const auto started = std::chrono::steady_clock::now();
        result = open ? vitreo::tsp::solve_open_path(cost, 0, options)
                      : vitreo::tsp::solve_tour(cost, options);
        seconds[iterations == 1 ? 0 : 1] =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      }
      const double per_iteration = (seconds[1] - seconds[0]) / 100.0;
      std::printf("| %d | %s | %.1f ms | %.2f ms | %.4f |\n", n, open ? "open path" : "closed tour",
                  1e3 * (seconds[0] - per_iteration), 1e3 * per_iteration,
                  result.cost / result.initial_cost);
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-bench-acs", [&] {
    vitreo::CommandLine cli("vitreo-bench-acs",
                            "Mean gap to the optimum of the ACS on TSPLIB instances.");
    const char* env_dir = std::getenv("VITREO_TSPLIB_DIR");
    cli.option("data", "TSPLIB directory with optima.tsv",
               env_dir ? env_dir : std::string(VITREO_SOURCE_DIR) + "/data/tsplib");
    cli.option("instances", "comma-separated instance names",
               "eil51,berlin52,kroA100,ch150,d198,a280");
    cli.option("seeds", "runs per instance (seeds 1..N)", "10");
    cli.option("time-limit", "seconds per run", "2");
    cli.option("iterations", "iteration budget per run (0 = only the time limit)", "0");
    cli.option("ants", "colony size", "10");
    cli.option("q0", "exploitation probability", "0.9");
    cli.option("beta", "heuristic weight", "2");
    cli.option("rho", "global evaporation", "0.1");
    cli.option("xi", "local evaporation", "0.1");
    cli.option("candidates", "candidate list size", "15");
    cli.flag("no-or-opt", "2-opt only");
    cli.flag("no-local-search", "the colony alone (the paper's plain ACS)");
    cli.flag("no-target", "do not stop at the optimum (always use the whole budget)");
    cli.flag("markdown", "print a Markdown table");
    cli.option("scaling",
               "instead: time per iteration on random uniform instances of these sizes "
               "(comma-separated), closed tour and open path",
               "");
    cli.check("scaling", [](const std::string& sizes) -> std::string {
      const vitreo::NumberRule size = vitreo::NumberRule::whole_number(3.0, 5000.0);
      if (split_commas(sizes).empty())
        return "expected sizes separated by commas, got '" + sizes + "'";
      for (const std::string& n : split_commas(sizes)) {
        if (const std::string complaint = size.check(n); !complaint.empty()) {
          return "each size " + complaint;
        }
      }
      return "";
    });
    cli.check_number("seeds", vitreo::NumberRule::whole_number(1.0, 1e6));
    cli.check_number("iterations", vitreo::NumberRule::whole_number(0.0));
    cli.check_number("ants", vitreo::NumberRule::whole_number(1.0, 1e6));
    cli.check_number("candidates", vitreo::NumberRule::whole_number(1.0, 1e6));
    // AcsOptions's own ranges, as usage errors naming the option (they were "ACS options: q0
    // must be in [0, 1]", exit 1).
    cli.check_number("time-limit", vitreo::NumberRule::at_least(0.0));
    cli.check_number("q0", vitreo::NumberRule::between(0.0, 1.0));
    cli.check_number("beta", vitreo::NumberRule::at_least(0.0));
    vitreo::NumberRule evaporation = vitreo::NumberRule::between(0.0, 1.0);
    evaporation.min_open = true;
    cli.check_number("rho", evaporation);
    cli.check_number("xi", vitreo::NumberRule::between(0.0, 1.0));
    if (!cli.parse(argc, argv)) return cli.exit_code();

    if (!cli.get("scaling").empty()) return scaling(split_commas(cli.get("scaling")));

    const std::string data = cli.get("data");
    const std::map<std::string, int64_t> optima = read_optima(data + "/optima.tsv");
    const int seeds = static_cast<int>(cli.get_whole("seeds"));

    vitreo::tsp::AcsOptions options;
    options.time_limit_s = cli.get_number("time-limit");
    options.max_iterations = cli.get_whole("iterations");
    options.ants = static_cast<int>(cli.get_whole("ants"));
    options.q0 = cli.get_number("q0");
    options.beta = cli.get_number("beta");
    options.rho = cli.get_number("rho");
    options.xi = cli.get_number("xi");
    options.candidates = static_cast<int>(cli.get_whole("candidates"));
    options.local_search_options.or_opt = !cli.is_set("no-or-opt");
    options.local_search = !cli.is_set("no-local-search");
    if (std::string error; !options.is_valid(&error)) {  // what no single option says
      std::cerr << "vitreo-bench-acs: " << error << " (see --help)\n";
      return 2;
    }

    std::vector<Row> rows;
    for (const std::string& name : split_commas(cli.get("instances"))) {
      const auto optimum = optima.find(name);
      if (optimum == optima.end()) throw std::runtime_error("no optimum for " + name);
      const vitreo::tsp::TsplibInstance instance =
          vitreo::tsp::read_tsplib_file(data + "/" + name + ".tsp");
      const vitreo::tsp::CostMatrix cost = instance.cost_matrix();
      Row row;
      row.name = name;
      row.n = instance.dimension;
      row.optimum = optimum->second;
      for (int seed = 1; seed <= seeds; ++seed) {
        options.seed = static_cast<uint64_t>(seed);
        if (!cli.is_set("no-target")) options.target_cost = static_cast<double>(row.optimum);
        const auto started = std::chrono::steady_clock::now();
        const vitreo::tsp::AcsResult result = vitreo::tsp::solve_tour(cost, options);
        const double time_s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        const int64_t length = instance.tour_length(result.tour);
        if (length < row.optimum) {
          throw std::runtime_error(name + ": length " + std::to_string(length) +
                                   " is below the proven optimum (distance rule wrong?)");
        }
        const double gap = 100.0 * static_cast<double>(length - row.optimum) / row.optimum;
        row.mean_length += static_cast<double>(length) / seeds;
        row.mean_gap_pct += gap / seeds;
        row.mean_time_s += time_s / seeds;
        row.mean_iterations += static_cast<double>(result.iterations) / seeds;
        row.best = seed == 1 ? length : std::min(row.best, length);
        row.worst = seed == 1 ? length : std::max(row.worst, length);
        row.optimal_runs += length == row.optimum ? 1 : 0;
        ++row.runs;
        if (!cli.is_set("markdown")) {
          std::printf("  %-10s seed %2d  length %7lld  gap %6.3f %%  %6.3f s  %7lld iterations\n",
                      name.c_str(), seed, static_cast<long long>(length), gap, time_s,
                      static_cast<long long>(result.iterations));
        }
      }
      rows.push_back(row);
    }

    if (cli.is_set("markdown")) {
      std::printf(
          "| instance | n | optimum | mean length | mean gap | best | worst | optimal runs | "
          "mean time | mean iterations |\n");
      std::printf("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
      for (const Row& r : rows) {
        std::printf("| %s | %d | %lld | %.1f | %.3f %% | %lld | %lld | %d/%d | %.3f s | %.0f |\n",
                    r.name.c_str(), r.n, static_cast<long long>(r.optimum), r.mean_length,
                    r.mean_gap_pct, static_cast<long long>(r.best), static_cast<long long>(r.worst),
                    r.optimal_runs, r.runs, r.mean_time_s, r.mean_iterations);
      }
    } else {
      std::printf("\n%-10s %5s %8s %9s %8s %8s %8s %9s %11s\n", "instance", "n", "optimum",
                  "mean gap", "best", "worst", "optimal", "mean s", "mean iter");
      for (const Row& r : rows) {
        std::printf("%-10s %5d %8lld %8.3f%% %8lld %8lld %5d/%-2d %9.3f %11.0f\n", r.name.c_str(),
                    r.n, static_cast<long long>(r.optimum), r.mean_gap_pct,
                    static_cast<long long>(r.best), static_cast<long long>(r.worst), r.optimal_runs,
                    r.runs, r.mean_time_s, r.mean_iterations);
      }
    }
    return 0;
  });
}
