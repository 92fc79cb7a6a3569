// vitreo-supervisor: the sole command authority over the robot.
//
// Robot time drives every watchdog. Between states, the clock is extrapolated from the newest
// ROBOT_STATE (RobotClock), so that the supervisor notices a state stream that stops.
#include <chrono>
#include <iostream>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/supervisor/robot_clock.hpp"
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

    vitreo::RobotClock robot_clock;
    const auto started = std::chrono::steady_clock::now();
    const int status = vitreo::run_event_loop(*lcm, 1, [&] {
      supervisor.service();
      const double monotonic_us =
          std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - started)
              .count();
      const int64_t robot_us = robot_clock.estimate(supervisor.last_state_utime(), monotonic_us);
      if (robot_us >= 0) supervisor.on_clock(robot_us);
    });
    std::cout << "vitreo-supervisor: stopped in " << vitreo::state_name(supervisor.state())
              << " after " << supervisor.commands_sent() << " commands ("
              << supervisor.setpoints_blocked() << " setpoints blocked, "
              << supervisor.trajectories_accepted() << " trajectories accepted, "
              << supervisor.trajectories_rejected() << " rejected)" << std::endl;
    return status;
  });
}
