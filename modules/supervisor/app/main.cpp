// vitreo-supervisor: the sole command authority over the robot.
//
// Robot time drives every watchdog. Between states, the clock is extrapolated from the newest
// ROBOT_STATE at the rate robot time has been running against the monotonic clock, so that the
// supervisor notices a state stream that stops (the wall clock never enters its logic).
#include <algorithm>
#include <chrono>
#include <iostream>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-supervisor", [&] {
    vitreo::CommandLine cli("vitreo-supervisor", "Checks and streams every command to the robot.");
    cli.node_options();
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
    vitreo::AuthKey key = vitreo::AuthKey::load(config.command_key_file);
    auto lcm = vitreo::open_lcm(cli.get("lcm-url"), "vitreo-supervisor");
    if (!lcm) return 1;
    vitreo::install_shutdown_handlers();
    // The mesh on its own thread: states go on being answered while a new model's is built.
    vitreo::SupervisorNode supervisor(lcm.get(), config, robot, std::move(key),
                                      vitreo::SupervisorNode::MeshBuild::kBackground);
    std::cout << "vitreo-supervisor: session " << supervisor.session_id()
              << ", waiting for the robot" << std::endl;

    using Clock = std::chrono::steady_clock;
    int64_t seen_utime = -1;
    Clock::time_point seen_at{};
    double rate = 1.0;  // robot microseconds per monotonic microsecond, smoothed
    const int status = vitreo::run_event_loop(*lcm, 1, [&] {
      supervisor.service();
      const Clock::time_point now = Clock::now();
      const int64_t last = supervisor.last_state_utime();
      if (last != seen_utime) {
        if (seen_utime >= 0) {
          const double wall_us = std::chrono::duration<double, std::micro>(now - seen_at).count();
          if (wall_us > 0.0) {
            rate = std::clamp(0.9 * rate + 0.1 * static_cast<double>(last - seen_utime) / wall_us,
                              0.1, 100.0);
          }
        }
        seen_utime = last;
        seen_at = now;
      }
      if (seen_utime >= 0) {
        const double elapsed_us = std::chrono::duration<double, std::micro>(now - seen_at).count();
        supervisor.on_clock(seen_utime + static_cast<int64_t>(rate * elapsed_us));
      }
    });
    std::cout << "vitreo-supervisor: stopped in " << vitreo::state_name(supervisor.state())
              << " after " << supervisor.commands_sent() << " commands ("
              << supervisor.setpoints_blocked() << " setpoints blocked, "
              << supervisor.trajectories_accepted() << " trajectories accepted, "
              << supervisor.trajectories_rejected() << " rejected)" << std::endl;
    return status;
  });
}
