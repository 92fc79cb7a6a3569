// vitreo-ctl: the operator's tool. Sends one authenticated OPERATOR request (start, pause,
// resume, abort, reset) answering the newest SUPERVISOR_STATUS, waits for the supervisor's
// answer and prints the state it is in after it; `status` only prints the newest status, with
// the planner's progress after its first line when a PLANNER_STATUS arrives.
//
// Exit codes: 0 done (or status printed), 1 setup error, 2 usage, 3 no status or no answer
// within --timeout-s, 4 the supervisor refused or rejected the request.
#include <algorithm>
#include <chrono>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <thread>
#include <utility>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/run_report.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/operator_command_t.hpp"
#include "vitreo/planner_status_t.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"
#include "vitreo/supervisor_status_t.hpp"

namespace {

const char* state_text(int8_t state) {
  return vitreo::state_name(static_cast<vitreo::SupervisorState>(state));
}

// planner: empty, or the planner's progress (printed after the supervisor's state).
void print_status(const vitreo::supervisor_status_t& s, const std::string& planner = "") {
  std::cout << "supervisor: " << state_text(s.state) << " (reason " << s.reason_code << ": "
            << s.reason_text << ")\n";
  if (!planner.empty()) std::cout << "planner: " << planner << "\n";
  std::cout << "  model " << s.model_seq << ", trajectory " << s.accepted_trajectory_seq << " ("
            << s.trajectories_accepted << " accepted, " << s.trajectories_rejected << " rejected)\n"
            << "  setpoints " << s.setpoints_sent << " sent, " << s.setpoints_blocked
            << " blocked; smallest checked clearance " << s.min_model_clearance_mm << " mm\n"
            << "  operator requests rejected " << s.operator_rejected << ", foreign robot commands "
            << s.foreign_commands << "\n";
  if (!s.last_rejection.empty()) std::cout << "  last rejection: " << s.last_rejection << "\n";
  if (!s.health.last_reject.empty())
    std::cout << "  last input reject: " << s.health.last_reject << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-ctl", [&] {
    vitreo::CommandLine cli("vitreo-ctl", "Operator requests to the supervisor.");
    cli.node_options();
    cli.option("timeout-s", "how long to wait for the supervisor [s], 0 to 3600", "2");
    // (1e300 s overflowed the clock: no wait at all.)
    cli.check_number("timeout-s", vitreo::NumberRule::between(0.0, 3600.0));
    cli.allow_positional("COMMAND", "start | pause | resume | abort | reset | status", 1, 1);
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const std::map<std::string, int8_t> commands = {{"start", vitreo::operator_command_t::START},
                                                    {"pause", vitreo::operator_command_t::PAUSE},
                                                    {"resume", vitreo::operator_command_t::RESUME},
                                                    {"abort", vitreo::operator_command_t::ABORT},
                                                    {"reset", vitreo::operator_command_t::RESET},
                                                    {"status", vitreo::operator_command_t::STATUS}};
    const std::string name = cli.positional().front();
    const auto command = commands.find(name);
    if (command == commands.end()) {
      std::cerr << "vitreo-ctl: unknown command '" << name << "'\n" << cli.usage();
      return 2;
    }
    const double timeout_s = cli.get_number("timeout-s");
    const vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    auto lcm = vitreo::open_lcm(cli.get("lcm-url"), "vitreo-ctl");
    if (!lcm) return 1;

    vitreo::NodeIo io(lcm.get());
    bool have_status = false;
    vitreo::supervisor_status_t status{};
    io.subscribe<vitreo::supervisor_status_t>(
        vitreo::channels::kSupervisorStatus,
        [&](const vitreo::supervisor_status_t& s) {
          status = s;
          have_status = true;
          return vitreo::Reason::kNone;
        },
        vitreo::SubscribeOptions{16, false});
    std::string planner_progress;
    io.subscribe<vitreo::planner_status_t>(
        vitreo::channels::kPlannerStatus,
        [&](const vitreo::planner_status_t& s) {
          planner_progress = vitreo::planner_progress_text(s);
          if (!s.message.empty()) planner_progress += " (" + s.message + ")";
          return vitreo::Reason::kNone;
        },
        vitreo::SubscribeOptions{16, false});
    auto wait_for = [&](const std::function<bool()>& done, double wait_s) {
      const auto end = std::chrono::steady_clock::now() +
                       std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                           std::chrono::duration<double>(wait_s));
      while (!done() && std::chrono::steady_clock::now() < end) lcm->handleTimeout(20);
      return done();
    };
    // A request's key before any wait: a missing key file was reported only once a supervisor
    // answered, and without one as "no SUPERVISOR_STATUS" (exit 3).
    std::optional<vitreo::AuthKey> key;
    if (command->second != vitreo::operator_command_t::STATUS)
      key.emplace(vitreo::AuthKey::load(config.command_key_file));
    if (!wait_for([&] { return have_status; }, timeout_s)) {
      std::cerr << "vitreo-ctl: no SUPERVISOR_STATUS within " << timeout_s
                << " s: is the supervisor running on " << cli.get("lcm-url") << "?\n";
      return 3;
    }
    if (command->second == vitreo::operator_command_t::STATUS) {
      // The planner publishes at 10 Hz: a little longer for it, and none is no error (the
      // supervisor's status is what this command is for).
      wait_for([&] { return !planner_progress.empty(); }, std::min(timeout_s, 0.5));
      print_status(status, planner_progress.empty() ? "no PLANNER_STATUS heard" : planner_progress);
      return 0;
    }

    vitreo::MessageSigner signer(std::move(*key));
    vitreo::operator_command_t request{};
    // Above both the last accepted and the last answered request (a refused one is answered but
    // does not advance the supervisor's sequence).
    request.seq = std::max(status.last_operator_seq, status.operator_reply_seq) + 1;
    request.session_id = status.session_id;
    request.status_utime = status.utime;
    request.command = command->second;
    signer.sign(&request);
    io.publish(vitreo::channels::kOperator, request);
    if (!wait_for([&] { return status.operator_reply_seq == request.seq; }, timeout_s)) {
      std::cerr << "vitreo-ctl: no answer to '" << name << "' within " << timeout_s
                << " s (lost, or rejected before it was read: another request may have used seq "
                << request.seq << ")\n";
      print_status(status);
      return 3;
    }
    std::cout << name << ": " << status.operator_reply << "\n";
    print_status(status);
    return status.operator_accepted ? 0 : 4;
  });
}
