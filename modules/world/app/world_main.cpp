// vitreo-world: the whole autonomous vitrectomy in one process, in lockstep. The four real node
// classes run on in-memory LCM with a virtual clock, so a run is deterministic for a seed and
// much faster than real time. Prints a progress line as it goes, records every message to an
// LCM log (for vitreo-report, lcm-logplayer, lcm-spy), and reports against the ground truth.
#include <lcm/lcm-cpp.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <regex>

#include "vitreo/core/channel_registry.hpp"
#include "vitreo/core/files.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/run_report.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/world/lockstep_world.hpp"

namespace {

// Writes every message the nodes exchange to an LCM log, stamped with robot time.
class LogRecorder {
 public:
  explicit LogRecorder(const std::string& path) : log_(path, "w") {
    if (!log_.good()) throw std::runtime_error(path + ": cannot write the log");
  }
  void record(int64_t utime, const std::string& channel, const std::vector<uint8_t>& bytes) {
    lcm::LogEvent event;
    event.eventnum = events_++;
    event.timestamp = utime;
    event.channel = channel;
    event.datalen = static_cast<int32_t>(bytes.size());
    event.data = const_cast<uint8_t*>(bytes.data());
    log_.writeEvent(&event);
  }

 private:
  lcm::LogFile log_;
  int64_t events_ = 0;
};

}  // namespace

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-world", [&] {
    vitreo::CommandLine cli("vitreo-world",
                            "Runs the full autonomous vitrectomy in lockstep (one process, "
                            "virtual clock) and reports against the simulator's ground truth.");
    cli.option("config", "configuration file", vitreo::kDefaultConfigFile);
    cli.option("eye", "eye preset (default: the configuration's robot_sim.eye)", "");
    cli.seed_option("seed (default: the configuration's seed)");
    cli.option("log", "record every message to this LCM log", "");
    cli.flag("force", "overwrite the --log file if it exists");
    cli.option("log-channels",
               "record only channels matching this regular expression (ECMAScript, whole name)",
               ".*");
    cli.option("max-time", "give up after this much robot time [s]", "3600");
    cli.option("progress", "robot time between progress lines [s]", "10");
    cli.flag("quiet", "no progress lines");
    cli.flag("verbose", "every progress line says what the supervisor and the planner last did");
    // At least one control period (1 ms): a progress line per step is the most there can be.
    cli.check_number("max-time", vitreo::NumberRule::at_least(0.001));
    cli.check_number("progress", vitreo::NumberRule::at_least(0.001));
    cli.only_with("force", "log", "it lets the log overwrite a file");
    cli.not_with("verbose", "quiet", "--quiet prints no progress line to say more in");
    cli.check("log-channels", [](const std::string& expression) -> std::string {
      try {
        std::regex{expression};
        return "";
      } catch (const std::regex_error& e) {
        return std::string("not a regular expression (") + e.what() + ")";
      }
    });
    if (!cli.parse(argc, argv)) return cli.exit_code();
    vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    if (!cli.get("eye").empty()) config.robot_sim.eye_file = cli.get("eye");
    if (!cli.get("seed").empty()) config.seed = static_cast<uint64_t>(cli.get_whole("seed"));
    const double max_time_s = cli.get_number("max-time");
    const double progress_s = cli.get_number("progress");

    // Checked before anything is built or a log file is created (and so truncated).
    if (const std::string problem = vitreo::new_log_problem(cli.get("log"), cli.is_set("force"));
        cli.is_set("log") && !problem.empty()) {
      throw std::invalid_argument("--log: " + problem);
    }
    const std::regex wanted(cli.get("log-channels"));  // checked by parse()
    vitreo::world::LockstepWorld world(config);
    std::unique_ptr<LogRecorder> recorder;
    if (!cli.get("log").empty()) {
      recorder = std::make_unique<LogRecorder>(cli.get("log"));
      for (const vitreo::ChannelType& type : vitreo::channel_types()) {
        if (!std::regex_match(type.channel, wanted)) continue;
        world.on_channel(type.channel,
                         [&](const std::string& channel, const std::vector<uint8_t>& bytes) {
                           recorder->record(world.utime(), channel, bytes);
                         });
      }
    }
    vitreo::planner_status_t planner{};
    vitreo::coverage_t coverage{};
    world.on_channel(vitreo::channels::kPlannerStatus,
                     [&](const std::string&, const std::vector<uint8_t>& b) {
                       vitreo::decode_checked(b.data(), b.size(), &planner);
                     });
    world.on_channel(vitreo::channels::kCoverage,
                     [&](const std::string&, const std::vector<uint8_t>& b) {
                       vitreo::decode_checked(b.data(), b.size(), &coverage);
                     });

    std::cout << "vitreo-world: eye " << config.robot_sim.eye_file << ", seed " << config.seed
              << std::endl;
    const auto wall_start = std::chrono::steady_clock::now();
    world.run_for(0.5);  // the mapper's first model and the supervisor's first status
    if (!world.operator_request(vitreo::operator_command_t::START, 2.0)) {
      const vitreo::supervisor_status_t& status = world.supervisor_status();
      if (status.operator_reply_seq < 0) {
        std::cerr << "vitreo-world: the supervisor did not answer START within 2 s: "
                  << status.reason_text << "\n";
      } else {
        std::cerr << "vitreo-world: the supervisor refused START: " << status.operator_reply
                  << "\n";
      }
      return 1;
    }
    auto state_of = [&] { return world.supervisor_status().state; };
    // Ctrl-C (or scripts/vitrectomy's TERM) ends the run between two steps, so that the log is
    // closed whole; it used to kill the process with the log's tail unwritten.
    vitreo::install_shutdown_handlers();
    auto finished = [&] {
      const int s = state_of();
      return s == vitreo::supervisor_status_t::STATE_DONE ||
             s == vitreo::supervisor_status_t::STATE_ESTOP || vitreo::g_shutdown_requested.load();
    };
    while (!finished() && world.time_s() < max_time_s) {
      world.run_until(finished, std::min(progress_s, max_time_s - world.time_s()));
      if (!cli.is_set("quiet")) {
        std::printf("t=%7.1f s  %-8s  cleared %5.1f %%  grid %d/%d  closest %.3f mm  %s",
                    world.time_s(), vitreo::supervisor_state_name(state_of()),
                    100.0 * world.truth().cleared_fraction, coverage.cleared, coverage.total,
                    world.min_truth_distance_mm(), vitreo::planner_progress_text(planner).c_str());
        // Why it is not moving, when it is not (held, or running but waiting for a trajectory),
        // or always if asked.
        if (cli.is_set("verbose") || state_of() != vitreo::supervisor_status_t::STATE_RUNNING ||
            world.supervisor_status().reason_code ==
                static_cast<int32_t>(vitreo::SupervisorReason::kWaitingForTrajectory)) {
          std::printf("  (%s; planner: %s)", world.supervisor_status().reason_text.c_str(),
                      planner.message.c_str());
        }
        std::printf("\n");
        std::fflush(stdout);
      }
    }
    if (vitreo::g_shutdown_requested.load()) {
      std::fprintf(stderr, "vitreo-world: interrupted after %.1f s of robot time%s\n",
                   world.time_s(), recorder ? "; the log is closed" : "");
      return 130;
    }
    const double wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
    std::printf("vitreo-world: %s after %.1f s of robot time in %.1f s (x%.0f real time)\n",
                vitreo::supervisor_state_name(state_of()), world.time_s(), wall_s,
                world.time_s() / std::max(wall_s, 1e-9));
    std::printf(
        "vitreo-world: closest true approach to the retina %.3f mm (limit %.3f), to the lens %.3f "
        "mm; "
        "vitreous cleared %.2f %%\n",
        world.min_truth_distance_mm(), config.procedure.safety_margin_mm,
        world.min_truth_lens_clearance_mm(), 100.0 * world.truth().cleared_fraction);
    if (!world.supervisor_status().reason_text.empty()) {
      const auto& supervisor = world.supervisor_status();
      std::printf("vitreo-world: supervisor: %s; trajectories accepted %lld, rejected %lld\n",
                  supervisor.reason_text.c_str(),
                  static_cast<long long>(supervisor.trajectories_accepted),
                  static_cast<long long>(supervisor.trajectories_rejected));
    }
    const vitreo::planner::CoverageCounts grid = world.planner()->coverage().counts();
    std::printf(
        "vitreo-world: coverage grid %d of %d checkpoints cleared, %d reachable not yet reached, "
        "%d unreachable (%d of them missed by the cleanup tour)\n",
        grid.cleared, grid.total, grid.not_yet_reached, grid.unreachable, grid.missed_by_tour);
    if (world.mapper() != nullptr) {
      // Whether the mapping loop ran: scans used are what moves the bound towards the retina.
      const vitreo::MapperCounters& scans = world.mapper()->mapper().counters();
      std::printf(
          "vitreo-world: mapper: %lld A-scans used, %lld out of range, %lld gated, %lld invalid, "
          "%lld movement resets, %lld filter restarts\n",
          static_cast<long long>(scans.used), static_cast<long long>(scans.out_of_range),
          static_cast<long long>(scans.gated), static_cast<long long>(scans.invalid),
          static_cast<long long>(scans.movement_resets),
          static_cast<long long>(scans.filter_restarts));
    }
    if (world.planner() != nullptr && !world.planner()->replan_latencies_ms().empty()) {
      // What the model's changes cost the planner (its CPU time per published re-plan).
      std::vector<double> ms = world.planner()->replan_latencies_ms();
      std::sort(ms.begin(), ms.end());
      const auto at = [&](double q) {
        return ms[std::min(ms.size() - 1, static_cast<size_t>(q * static_cast<double>(ms.size())))];
      };
      std::printf(
          "vitreo-world: planner: first plan %.0f ms, %zu re-plans (%d designed the later layers "
          "afresh): p50 %.1f, p99 %.1f, max %.1f ms; %d %s skipped (%.1f mm); %d %s failed its "
          "own check (%d over a joint limit at the splice); %d spliced later\n",
          world.planner()->first_plan_ms(), ms.size(), world.planner()->planner().redesigns(),
          at(0.5), at(0.99), ms.back(), world.planner()->skips(),
          world.planner()->skips() == 1 ? "stretch" : "stretches", world.planner()->skipped_mm(),
          world.planner()->failed_trajectories(),
          world.planner()->failed_trajectories() == 1 ? "trajectory" : "trajectories",
          world.planner()->failed_at_splices(), world.planner()->later_splices());
    }
    const std::string violations =
        world.truth_seen() ? vitreo::truth_violations(
                                 world.min_truth_distance_mm(), world.min_truth_lens_clearance_mm(),
                                 world.tip_entered_trocar(), config.procedure.safety_margin_mm)
                           : "no SIM_TRUTH came: nothing to judge the run by";
    if (!violations.empty()) std::cerr << "vitreo-world: UNSAFE: " << violations << "\n";
    const bool done = state_of() == vitreo::supervisor_status_t::STATE_DONE;
    if (!done && state_of() != vitreo::supervisor_status_t::STATE_ESTOP) {
      std::cerr << "vitreo-world: gave up at --max-time " << max_time_s
                << " s of robot time without DONE (the start-up's 0.5 s and START come first)\n";
    }
    return violations.empty() && done ? 0 : 1;
  });
}
