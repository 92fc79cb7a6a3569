// vitreo-bench-censor: the mapper alone in a layered descent against each eye preset's true
// retina, with and without censored scans ("nothing within range" used as "the retina lies
// beyond the range's end"). The tip may go only as deep as the model's one-sided 99.99 % lower
// bound allows, less margin and instrument radius; layers 0.5 mm apart from the trocar's end, a
// raster of A-scans every 0.02 rad over |phi|, |psi| <= 1.2 rad (in range: the truth plus the
// OCT's noise). After every layer the bound is checked against the truth on a 0.015 rad grid,
// split into directions where the tip can be (true retina deeper than the trocar's end plus
// 0.75 mm) and the shallower wall beside the entry. Prints the scans used, the smallest
// truth - bound over every check (negative: the bound passed the retina), the mean at the end
// and how many checks were violated. docs/retina_model.md, section 9, has the figures.
//
//   build/bin/vitreo-bench-censor [--layers] [--config FILE] [EYE.yaml ...]
//       (default: every preset in config/eyes; --layers: the figures after every layer)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "../support/censored_descent.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/mapper_node.hpp"
#include "vitreo/mapper/retina_mapper.hpp"
#include "vitreo/robot_sim/eye_model.hpp"

int main(int argc, char** argv) {
  using namespace vitreo;
  CommandLine cli("vitreo-bench-censor",
                  "Censored descents through the first layers of each eye preset.");
  cli.option("config", "configuration file",
             std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  cli.flag("layers", "a line per layer");
  cli.allow_positional("EYE.yaml", "eye presets (default: every one in config/eyes)", 0, 100);
  if (!cli.parse(argc, argv)) return cli.exit_code();
  try {
    const std::string config_file = cli.get("config");
    const SystemConfig config = load_system_config(config_file);
    const RobotModel robot = RobotModel::load(config.robot_urdf);
    const SplineGrid grid = reachable_grid(config, robot);
    std::vector<std::string> files = cli.positional();
    const bool verbose = cli.is_set("layers");
    if (files.empty()) {
      for (const auto& entry :
           std::filesystem::directory_iterator(std::string(VITREO_SOURCE_DIR) + "/config/eyes")) {
        if (entry.path().extension() == ".yaml") files.push_back(entry.path().string());
      }
      std::sort(files.begin(), files.end());
    }
    std::printf("%-22s %-4s %9s %9s %12s %12s %12s %10s %17s %10s\n", "eye", "cens", "censored",
                "in range", "min gap mm", "final gap mm", "prior gap mm", "violations",
                "shallow min gap", "violations");
    for (const std::string& file : files) {
      const robot_sim::EyeModel eye = robot_sim::EyeModel::load(file);
      for (const bool censor : {false, true}) {
        const testing::DescentResult r = testing::descend(config, grid, eye, censor, 22.0, verbose);
        std::printf("%-22s %-4s %9lld %9lld %12.3f %12.3f %12.3f %10d %17.3f %10d\n",
                    std::filesystem::path(file).filename().c_str(), censor ? "on" : "off",
                    static_cast<long long>(r.censored), static_cast<long long>(r.in_range),
                    r.min_gap_mm, r.mean_final_gap_mm, r.mean_prior_gap_mm, r.violations,
                    r.shallow_min_gap_mm, r.shallow_violations);
        std::fflush(stdout);
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vitreo-bench-censor: %s\n", e.what());
    return 1;
  }
  return 0;
}
