// vitreo-bench-censor: censored scans ("nothing within range") against the truth, in a
// layered descent where the tip may go only as deep as the model's one-sided 99.99 % lower
// bound allows (less margin and instrument radius). Layers 0.5 mm apart, a raster of A-scans
// every 0.02 rad; after every layer the bound is checked against the true retina on a 0.015 rad
// grid. Prints, per eye, the scans used, the smallest truth - bound over every check (negative:
// the bound passed the retina) and how many checked directions were violated, with censoring on
// and off. docs/retina_model.md, section 9, has the figures and why censoring is off by default.
//
//   build/bin/vitreo-bench-censor [--layers] [EYE.yaml ...]   (default: every preset in
//   config/eyes)
// --layers prints the figures after every layer.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "../support/censored_descent.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/mapper_node.hpp"
#include "vitreo/mapper/retina_mapper.hpp"
#include "vitreo/robot_sim/eye_model.hpp"

int main(int argc, char** argv) {
  using namespace vitreo;
  using vitreo::testing::DescentResult;
  try {
    const SystemConfig config =
        load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    const RobotModel robot = RobotModel::load(config.robot_urdf);
    const SplineGrid grid = reachable_grid(config, robot);
    std::vector<std::string> files;
    bool verbose = false;
    for (int i = 1; i < argc; ++i) {
      if (std::string(argv[i]) == "--layers") {
        verbose = true;
      } else {
        files.push_back(argv[i]);
      }
    }
    if (files.empty()) {
      for (const auto& entry :
           std::filesystem::directory_iterator(std::string(VITREO_SOURCE_DIR) + "/config/eyes")) {
        if (entry.path().extension() == ".yaml") files.push_back(entry.path().string());
      }
      std::sort(files.begin(), files.end());
    }
    std::printf("%-22s %-4s %9s %9s %12s %12s %12s %10s\n", "eye", "cens", "censored", "in range",
                "min gap mm", "final gap mm", "prior gap mm", "violations");
    for (const std::string& file : files) {
      const robot_sim::EyeModel eye = robot_sim::EyeModel::load(file);
      for (const bool censor : {false, true}) {
        const DescentResult r = testing::descend(config, grid, eye, censor, 22.0, verbose);
        std::printf("%-22s %-4s %9lld %9lld %12.3f %12.3f %12.3f %10d\n",
                    std::filesystem::path(file).filename().c_str(), censor ? "on" : "off",
                    static_cast<long long>(r.censored), static_cast<long long>(r.in_range),
                    r.min_gap_mm, r.mean_final_gap_mm, r.mean_prior_gap_mm, r.violations);
        std::fflush(stdout);
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vitreo-bench-censor: %s\n", e.what());
    return 1;
  }
  return 0;
}
