// vitreo-record: records LCM traffic into an LCM log file with a deep subscription queue, so
// that a recorder descheduled for a moment loses nothing (see log_recorder.hpp). Stops on
// SIGINT/SIGTERM, flushes, and prints what it recorded per channel.
#include <cstdio>
#include <stdexcept>
#include <string>

#include "vitreo/core/files.hpp"
#include "vitreo/core/log_recorder.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-record", [&] {
    vitreo::CommandLine cli("vitreo-record", "Records LCM traffic into an LCM log file.");
    cli.option("lcm-url", "LCM URL", vitreo::kDefaultLcmUrl);
    cli.check("lcm-url", vitreo::lcm_url_problem);
    cli.option("channels", "channels to record (LCM regular expression)", ".*");
    cli.check("channels", [](const std::string& expression) {
      const std::string why = vitreo::channel_regex_problem(expression);
      return why.empty() ? why : "LCM refuses this channel expression: " + why;
    });
    cli.option("queue", "messages held while the recorder waits for the CPU", "65536");
    cli.flag("quiet", "print only errors");
    cli.flag("force", "overwrite LOG if it exists");
    cli.check_number("queue", vitreo::NumberRule::whole_number(1.0, 1e8));
    cli.allow_positional("LOG", "the log file to create", 1, 1);
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const int64_t queue = cli.get_whole("queue");
    if (const std::string problem =
            vitreo::new_log_problem(cli.positional()[0], cli.is_set("force"));
        !problem.empty()) {
      throw std::runtime_error(problem);
    }
    vitreo::install_shutdown_handlers();
    auto lcm = vitreo::open_lcm(cli.get("lcm-url"), "vitreo-record");
    if (!lcm) return 1;
    vitreo::LogRecorderOptions options;
    options.channel_regex = cli.get("channels");
    options.queue_capacity = static_cast<int>(queue);
    vitreo::LogRecorder recorder(*lcm, cli.positional()[0], options);
    if (!cli.is_set("quiet")) {
      // Subscribed and the file created: scripts/launch starts the nodes on this line.
      std::printf("vitreo-record: recording to %s\n", recorder.path().c_str());
      std::fflush(stdout);
    }
    const int loop_status = vitreo::run_event_loop(*lcm, 100, [&] {
      if (recorder.failed()) vitreo::g_shutdown_requested.store(true);
    });
    // What is still queued or in the socket's buffer: until 50 ms pass without a message
    // (at most 2 s: the publishers are normally stopped first).
    for (int round = 0; round < 40 && lcm->handleTimeout(50) > 0; ++round) vitreo::drain(*lcm);
    recorder.flush();
    if (recorder.failed()) {
      std::fprintf(stderr, "vitreo-record: %s (%lld messages lost after it)\n",
                   recorder.error().c_str(), static_cast<long long>(recorder.lost_after_failure()));
      return 1;
    }
    if (!cli.is_set("quiet")) {
      std::printf("vitreo-record: %lld messages on %zu channels to %s\n",
                  static_cast<long long>(recorder.recorded()), recorder.per_channel().size(),
                  recorder.path().c_str());
      for (const auto& [channel, count] : recorder.per_channel()) {
        std::printf("  %-20s %lld\n", channel.c_str(), static_cast<long long>(count));
      }
    }
    if (loop_status != 0) std::fprintf(stderr, "vitreo-record: LCM failed while recording\n");
    return loop_status;
  });
}
