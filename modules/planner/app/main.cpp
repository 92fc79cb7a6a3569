// vitreo-planner: the clearing path on the live retina model.
#include <iostream>

#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/planner/planner_node.hpp"

int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-planner", [&] {
    vitreo::CommandLine cli("vitreo-planner",
                            "Plans the vitreous-clearing path on the retina model.");
    cli.node_options();
    if (!cli.parse(argc, argv)) return cli.exit_code();
    const vitreo::SystemConfig config = vitreo::load_system_config(cli.get("config"));
    const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
    auto lcm = vitreo::open_lcm(cli.get("lcm-url"), "vitreo-planner");
    if (!lcm) return 1;
    vitreo::install_shutdown_handlers();
    // Plans on a thread of their own: the LCM thread keeps taking states meanwhile.
    vitreo::PlannerNode planner(lcm.get(), config, robot,
                                vitreo::PlannerNode::Planning::kBackground);
    std::cout << "vitreo-planner: waiting for the robot and the model" << std::endl;
    const int status = vitreo::run_event_loop(*lcm, 100, [] {});
    std::cout << "vitreo-planner: stopped after " << planner.trajectories_published()
              << " trajectories" << std::endl;
    return status;
  });
}
