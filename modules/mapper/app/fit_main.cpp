// vitreo-fit: runs the mapper's recursive filter (or, with --batch, the Ceres batch fit) over a
// file of A-scans and reports the fit against an optional truth.
#include <fstream>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "vitreo/core/files.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/offline_fit.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-fit", [&] {
    vitreo::CommandLine cli("vitreo-fit",
                            "Fits the retina model to a file of A-scans (t_s,phi_rad,psi_rad,z_mm,"
                            "s_mm; empty s_mm = out of range) and reports it against a truth "
                            "(phi_rad,psi_rad,r_mm).");
    cli.option("input", "SCANS.csv", "", true);
    cli.option("spacing-mm", "knot spacing on the retina [mm]", "", true);
    cli.option("degree", "B-spline degree (1, 2 or 3)", "", true);
    cli.option("truth", "TRUTH.csv to compare with", "");
    cli.option("prior", "paper | anatomical (default: the configuration's)", "");
    cli.option("config", "configuration file", vitreo::kDefaultConfigFile);
    cli.option("json", "also write the report to this file", "");
    cli.flag("batch", "use the Ceres batch least-squares fit instead of the recursive filter");
    // Usage errors, found by parse() (exit 2, naming the option).
    cli.check_number("spacing-mm", vitreo::NumberRule::between(0.25, 20.0));
    cli.check_number("degree", vitreo::NumberRule::whole_number(1, 3));
    cli.check("prior", [](const std::string& prior) -> std::string {
      // Checked only when given: `--prior=` names no prior (the default is the configuration's).
      return prior == "paper" || prior == "anatomical"
                 ? ""
                 : "expected paper or anatomical, got '" + prior + "'";
    });
    if (!cli.parse(argc, argv)) return cli.exit_code();

    vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    config.mapper.knot_spacing_mm = cli.get_number("spacing-mm");
    config.mapper.degree = static_cast<int>(cli.get_whole("degree"));
    if (cli.is_set("prior")) config.mapper.prior = cli.get("prior");
    const std::string input = cli.get("input");
    const auto scans = vitreo::parse_scans_csv(vitreo::read_text_file(input), input);
    std::optional<std::vector<vitreo::TruthRow>> truth;
    if (cli.is_set("truth")) {
      const std::string path = cli.get("truth");
      truth = vitreo::parse_truth_csv(vitreo::read_text_file(path), path);
    }
    // Before the fit, which may take minutes: a report that cannot be written is known now
    // (and one from before is left as it is until this one replaces it).
    if (cli.is_set("json")) {
      std::vector<std::string> inputs{input, cli.get("config")};
      if (truth) inputs.push_back(cli.get("truth"));
      if (const std::string why = vitreo::why_unwritable(cli.get("json"), inputs); !why.empty())
        throw std::runtime_error("--json: cannot write " + cli.get("json") + " (" + why + ")");
    }
    vitreo::OfflineFitOptions options;
    options.batch = cli.is_set("batch");
    const vitreo::OfflineFitResult fit = vitreo::fit_scans(config, scans, options);
    if (fit.scans_rejected > 0) {
      std::cerr << "vitreo-fit: " << fit.scans_rejected << " A-scans rejected; the first at "
                << input << ":" << fit.first_rejected_line << ": " << fit.first_rejection << "\n";
    }
    // A fit of no reading is the prior: nothing was fitted, and the report would hide it.
    if (fit.scans_used == 0 && fit.scans_censored == 0) {
      throw std::runtime_error(input + ": none of its A-scans could be used (" +
                               std::to_string(fit.scans_rejected) + " rejected, " +
                               std::to_string(fit.scans_out_of_range) + " out of range)");
    }
    std::optional<vitreo::TruthReport> report;
    if (truth) {
      vitreo::check_truth_in_domain(*fit.model, *truth, cli.get("truth"));
      report = vitreo::compare_with_truth(*fit.model, *truth, config.procedure.confidence);
    }
    const std::string json = vitreo::fit_report_json(fit, report);
    std::cout << json << std::endl;
    if (cli.is_set("json")) {
      std::ofstream json_file(cli.get("json"));
      json_file << json << "\n";
      json_file.flush();
      if (!json_file) throw std::runtime_error("--json: cannot write " + cli.get("json"));
    }
    return 0;
  });
}
