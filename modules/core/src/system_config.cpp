#include "vitreo/core/system_config.hpp"

namespace vitreo {

SystemConfig load_system_config(const std::string& path) {
  const config::Section root = config::Section::load_file(path);
  SystemConfig c;
  c.file = path;
  c.seed = static_cast<uint64_t>(root.integer("seed", 0, INT64_MAX));
  c.robot_urdf = root.existing_file("robot_urdf");
  c.command_key_file = root.path("command_key_file");
  c.procedure = ProcedureConfig::from_section(root.section("procedure"));
  c.robot_sim = RobotSimConfig::from_section(root.section("robot_sim"));
  const config::Section mapper = root.section("mapper");
  c.mapper = MapperConfig::from_section(mapper);
  const config::Section planner = root.section("planner");
  c.planner = PlannerConfig::from_section(planner);
  const config::Section supervisor = root.section("supervisor");
  c.supervisor = SupervisorConfig::from_section(supervisor);
  // A retraction into the trocar was raised to its end without a word.
  if (c.supervisor.retract_depth_mm < c.procedure.trocar_end_depth_mm) {
    supervisor.fail("retract_depth_mm", "must be at least procedure.trocar_end_depth_mm (" +
                                            config::format_number(c.procedure.trocar_end_depth_mm) +
                                            " mm): the tip stays deeper than the trocar's end");
  }
  // The robot follows its newest setpoint's velocity until its own watchdog holds it: a
  // supervisor that sends nothing for a while (descheduled) leaves it coasting that long.
  c.supervisor.check.command_coast_s =
      c.robot_sim.command_timeout_s + 1.0 / c.robot_sim.control_rate_hz;
  // An unchanged model is only sent as a keep-alive: the supervisor must not find it stale.
  if (1.0 / c.mapper.unchanged_model_rate_hz >= 0.8 * c.supervisor.model_timeout_s) {
    mapper.fail("unchanged_model_rate_hz",
                "its period must be below 0.8 of supervisor.model_timeout_s, or an unchanged "
                "model looks stale to the supervisor");
  }
  // A trajectory takes over splice_lead_s after the state it was planned from; one that reaches
  // the supervisor later than trajectory_max_age_s is rejected however far ahead it splices.
  if (c.planner.splice_lead_s >= c.supervisor.trajectory_max_age_s) {
    planner.fail("splice_lead_s",
                 "must be below supervisor.trajectory_max_age_s: a longer lead delays every "
                 "re-plan and saves no trajectory the supervisor would not reject as too old");
  }
  root.expect_done();
  return c;
}

}  // namespace vitreo
