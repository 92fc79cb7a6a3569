// vitreo-log-check: checks a recorded log (every message decodes, no sequence gaps, periodic
// channels at their configured rates) and prints a table.
#include <cstdio>
#include <iostream>
#include <set>
#include <sstream>
#include <string>

#include "vitreo/core/log_check.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"

namespace {

// "A,B" as {A, B}; empty names are left out.
std::set<std::string> channel_list(const std::string& text) {
  std::set<std::string> channels;
  std::stringstream list(text);
  for (std::string channel; std::getline(list, channel, ',');) {
    if (!channel.empty()) channels.insert(channel);
  }
  return channels;
}

}  // namespace

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-log-check", [&] {
    vitreo::CommandLine cli("vitreo-log-check",
                            "Checks an LCM log: decoding, sequence gaps and channel rates.");
    cli.option("config", "configuration the run used", vitreo::kDefaultConfigFile);
    cli.option("tolerance", "allowed relative rate error", "0.10");
    cli.option("skip-start", "seconds of start-up to ignore for rates", "1.0");
    cli.option("speed", "speed factor of the recorded run", "1");
    cli.option("not-recorded",
               "channels the recording left out, comma-separated (scripts/vitrectomy's logs: "
               "RETINA_MODEL)",
               "");
    vitreo::NumberRule fraction = vitreo::NumberRule::between(0.0, 1.0);
    fraction.max_open = true;  // [0, 1)
    cli.check_number("tolerance", fraction);
    cli.check_number("skip-start", vitreo::NumberRule::at_least(0.0));
    // 0 (or NaN) would switch the rate check off.
    cli.check_number("speed", vitreo::NumberRule::above(0.0));
    cli.check("not-recorded", [](const std::string& text) -> std::string {
      const std::set<std::string> channels = channel_list(text);
      return channels.empty() ? "no channel named" : vitreo::not_recorded_problem(channels);
    });
    cli.allow_positional("LOG", "the log file", 1, 1);
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    vitreo::LogCheckOptions options;
    options.rate_tolerance = cli.get_number("tolerance");
    options.skip_start_s = cli.get_number("skip-start");
    options.speed_factor = cli.get_number("speed");
    options.not_recorded = channel_list(cli.get("not-recorded"));
    std::string damage;
    const auto stats = vitreo::analyse_log(cli.positional()[0], config, options, &damage);
    std::printf("%-20s %9s %10s %10s %6s %8s %8s\n", "channel", "messages", "rate_hz", "expected",
                "gaps", "dropouts", "undecod.");
    for (const auto& s : stats) {
      std::printf("%-20s %9lld %10.2f %10.2f %6lld %8lld %8lld\n", s.channel.c_str(),
                  static_cast<long long>(s.messages), s.rate_hz, s.expected_rate_hz,
                  static_cast<long long>(s.sequence_gaps),
                  static_cast<long long>(s.sensor_dropouts),
                  static_cast<long long>(s.decode_failures));
    }
    auto problems = vitreo::log_problems(stats, options);
    if (!damage.empty()) problems.insert(problems.begin(), damage);
    for (const auto& p : problems) std::cout << "problem: " << p << "\n";
    std::cout << (problems.empty() ? "log check: ok" : "log check: FAILED") << std::endl;
    return problems.empty() ? 0 : 1;
  });
}
