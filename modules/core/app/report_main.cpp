// vitreo-report: evaluates a recorded run against the simulator's ground truth.
//
// Exit codes: 0 the clearance was kept (and with --require-done the procedure finished),
// 1 otherwise, or the log has no event or no SIM_TRUTH or is damaged (truncated, garbled, or
// with messages that fail the checked decoder), 2 usage.
#include <iostream>
#include <string>

#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/run_report.hpp"
#include "vitreo/core/system_config.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-report", [&] {
    vitreo::CommandLine cli("vitreo-report",
                            "Summarises a recorded run: true clearances, coverage, supervisor.");
    cli.option("config", "configuration the run used", vitreo::kDefaultConfigFile);
    cli.flag("json", "print one JSON line instead");
    cli.flag("require-done", "fail unless the supervisor reached DONE");
    cli.allow_positional("LOG", "the log file", 1, 1);
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    const std::string& path = cli.positional()[0];
    const vitreo::RunReport report = vitreo::report_from_log(path);  // throws: no event in it
    if (cli.is_set("json")) {
      std::cout << vitreo::report_json(report) << std::endl;
    } else {
      std::cout << vitreo::format_report(report, config.procedure.safety_margin_mm);
    }
    // Without the ground truth there is nothing to evaluate (not a simulated run's log, or
    // recorded without SIM_TRUTH); a damaged log may have lost the part that matters.
    if (!report.have_truth)
      std::cerr << "vitreo-report: " << path << ": no SIM_TRUTH in the log (" << report.log_events
                << " events): nothing to evaluate the run against\n";
    // A message that fails the checked decoder was counted and left out: the run's figures may
    // miss what it said (vitreo-log-check fails the log too).
    const std::string log_problems = vitreo::log_problems(report, path);
    if (!log_problems.empty()) std::cerr << "vitreo-report: " << log_problems << "\n";
    const std::string violations = vitreo::truth_violations(
        report.min_tip_retina_distance_mm, report.min_shaft_lens_clearance_mm,
        report.tip_entered_trocar, config.procedure.safety_margin_mm);
    const bool safe = report.have_truth && violations.empty();
    const bool done = report.final_supervisor_state == "DONE";
    if (report.have_truth && !safe) std::cerr << "vitreo-report: UNSAFE: " << violations << "\n";
    if (cli.is_set("require-done") && !done)
      std::cerr << "vitreo-report: the procedure did not finish\n";
    return safe && log_problems.empty() && (done || !cli.is_set("require-done")) ? 0 : 1;
  });
}
