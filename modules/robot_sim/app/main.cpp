// vitreo-robot-sim: the simulated robot and eye, paced in real time (robot time runs `--speed`
// times faster than the wall clock). Prints a summary of the run's ground truth at shutdown.
#include <iostream>
#include <limits>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/rate_loop.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-robot-sim", [&] {
    vitreo::CommandLine cli("vitreo-robot-sim",
                            "Simulated RCM robot with an OCT sensor and an eye.");
    cli.node_options();
    cli.option("speed", "robot time per wall time (2 = twice as fast as real time)", "1");
    cli.option("eye", "eye preset file (default: robot_sim.eye of the configuration)", "");
    cli.seed_option("seed of every disturbance (default: seed of the configuration)");
    cli.check_number("speed",
                     vitreo::NumberRule::between(vitreo::kMinSpeedFactor, vitreo::kMaxSpeedFactor));
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const double speed = cli.get_number("speed");
    vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    if (!cli.get("eye").empty()) config.robot_sim.eye_file = cli.get("eye");
    if (!cli.get("seed").empty()) config.seed = static_cast<uint64_t>(cli.get_whole("seed"));
    const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
    vitreo::AuthKey key = vitreo::AuthKey::load(config.command_key_file);
    auto lcm = vitreo::open_lcm(cli.get("lcm-url"), "vitreo-robot-sim");
    if (!lcm) return 1;
    vitreo::install_shutdown_handlers();
    vitreo::RobotSimNode sim(lcm.get(), config, robot, std::move(key), speed);
    vitreo::RateLoop loop(config.robot_sim.control_rate_hz, speed);
    sim.set_loop_timing(&loop.timing());
    std::cout << "vitreo-robot-sim: eye '" << sim.eye().name() << "', seed " << config.seed
              << ", running at " << config.robot_sim.control_rate_hz << " Hz x " << speed
              << std::endl;
    while (!vitreo::g_shutdown_requested.load()) {
      // Before the commands that queued up meanwhile, as a robot's own servo would have run on
      // without them: they are judged at the stall's end (one older than command_timeout_s by
      // then is refused as stale; the robot's watchdog has held it already).
      sim.run_missed_periods(loop.wait_next());
      vitreo::drain(*lcm);
      sim.tick();
    }
    std::cout << "vitreo-robot-sim: stopped\n" << sim.finish_summary() << std::flush;
    return 0;
  });
}
