#include "vitreo/robot_sim/eye_preset.hpp"

#include <cmath>
#include <map>

#include "vitreo/core/config.hpp"

namespace vitreo::robot_sim {
namespace {

/// [horizontal, vertical] angles from the posterior pole: horizontal in [-180, 180] (so that a
/// position can be given anywhere on the globe), vertical in [-90, 90].
std::array<double, 2> angles(const config::Section& s, const std::string& key) {
  const std::vector<double> v = s.numbers(key, 2);
  if (v[0] < -180.0 || v[0] > 180.0 || v[1] < -90.0 || v[1] > 90.0) {
    s.fail(key, "expected [horizontal in [-180, 180], vertical in [-90, 90]] deg");
  }
  return {v[0], v[1]};
}

std::array<double, 2> small_pair(const config::Section& s, const std::string& key, double limit) {
  const std::vector<double> v = s.numbers(key, 2);
  for (double a : v) {
    if (a < -limit || a > limit) {
      s.fail(key, "expected two numbers in [-" + std::to_string(limit) + ", " +
                      std::to_string(limit) + "]");
    }
  }
  return {v[0], v[1]};
}

}  // namespace

EyePreset EyePreset::load(const std::string& path) {
  // Named so: the file comes from --eye or robot_sim.eye, not from --config.
  return from_section(config::Section::load_file(
      path, "eye preset (--eye, or robot_sim.eye of the configuration)"));
}

EyePreset EyePreset::from_section(const config::Section& root) {
  EyePreset p;
  std::map<std::string, config::Section> sections;
  p.name = root.text("name");
  if (p.name.empty()) root.fail("name", "must not be empty");
  p.description = root.text("description");

  const config::Section retina = sections.emplace("retina", root.section("retina")).first->second;
  const std::vector<double> axes = retina.numbers("semi_axes_mm", 3);
  for (double a : axes) {
    if (!(a >= 5.0 && a <= 20.0)) retina.fail("semi_axes_mm", "expected three radii in [5, 20] mm");
  }
  p.retina.semi_axes_mm = {axes[0], axes[1], axes[2]};
  p.retina.centre_mm = retina.vector3("centre_mm");
  for (double v : p.retina.centre_mm) {
    if (std::abs(v) > 3.0) retina.fail("centre_mm", "expected each coordinate in [-3, 3] mm");
  }
  p.retina.tilt_deg = retina.number("tilt_deg", -30.0, 30.0);

  const config::Section fovea = sections.emplace("fovea", root.section("fovea")).first->second;
  p.fovea.position_deg = angles(fovea, "position_deg");
  p.fovea.depth_mm = fovea.number("depth_mm", 0.0, 1.0);
  p.fovea.width_mm = fovea.number("width_mm", 0.1, 6.0);
  p.fovea.max_slope_deg = fovea.number("max_slope_deg", 0.1, 60.0);

  const config::Section disc =
      sections.emplace("optic_disc", root.section("optic_disc")).first->second;
  p.optic_disc.position_deg = angles(disc, "position_deg");
  p.optic_disc.radius_mm = disc.number("radius_mm", 0.1, 3.0);
  p.optic_disc.rim_height_mm = disc.number("rim_height_mm", 0.0, 1.0);
  p.optic_disc.cup_radius_mm = disc.number("cup_radius_mm", 0.0, 3.0);
  p.optic_disc.cup_depth_mm = disc.number("cup_depth_mm", 0.0, 2.0);

  const config::Section bulge =
      sections.emplace("staphyloma", root.section("staphyloma")).first->second;
  p.staphyloma.position_deg = angles(bulge, "position_deg");
  p.staphyloma.radius_mm = bulge.number("radius_mm", 0.5, 12.0);
  p.staphyloma.depth_mm = bulge.number("depth_mm", 0.0, 4.0);

  const config::Section dev =
      sections.emplace("deviations", root.section("deviations")).first->second;
  p.deviations.amplitude_mm = dev.number("amplitude_mm", 0.0, 1.5);
  p.deviations.spacing_mm = dev.number("spacing_mm", 1.0, 20.0);
  p.deviations.seed = static_cast<uint64_t>(dev.integer("seed", 0, INT64_MAX));

  const config::Section lens = sections.emplace("lens", root.section("lens")).first->second;
  p.lens.vitreous_chamber_depth_mm = lens.number("vitreous_chamber_depth_mm", 8.0, 30.0);
  p.lens.posterior_half_thickness_mm = lens.number("posterior_half_thickness_mm", 0.5, 4.0);
  p.lens.anterior_half_thickness_mm = lens.number("anterior_half_thickness_mm", 0.5, 4.0);
  p.lens.equatorial_radius_mm = lens.number("equatorial_radius_mm", 2.0, 7.0);
  p.lens.tilt_deg = small_pair(lens, "tilt_deg", 15.0);
  p.lens.decentre_mm = small_pair(lens, "decentre_mm", 2.0);

  const config::Section entry = sections.emplace("entry", root.section("entry")).first->second;
  p.entry.limbus_radius_mm = entry.number("limbus_radius_mm", 3.0, 9.0);
  p.entry.behind_limbus_mm = entry.number("behind_limbus_mm", 0.5, 20.0);
  p.entry.clock_h = entry.number("clock_h", 0.0, 12.0);
  p.entry.wall_thickness_mm = entry.number("wall_thickness_mm", 0.0, 3.0);
  p.entry.misalignment_deg = small_pair(entry, "misalignment_deg", 10.0);

  p.ora_serrata_behind_limbus_mm = root.number("ora_serrata_behind_limbus_mm", 1.0, 20.0);
  const config::Section trocar = sections.emplace("trocar", root.section("trocar")).first->second;
  p.trocar_protrusion_mm = trocar.number("protrusion_mm", 0.5, 10.0);

  if (root.has("patient_movement")) {
    const config::Section& movement =
        sections.emplace("patient_movement", root.section("patient_movement")).first->second;
    p.patient_movement = PatientMovementConfig::from_section(movement);
    // The eye's own shifts are scheduled ones; random movement is the disturbances' (the
    // simulator draws it from robot_sim.disturbances.patient_movement only).
    if (p.patient_movement.random_per_minute > 0.0) {
      movement.fail("random_per_minute",
                    "must be 0 in an eye preset (random movement is set in "
                    "robot_sim.disturbances.patient_movement)");
    }
  }
  root.expect_done();

  p.validate([&](const std::string& field, const std::string& what) {
    const size_t dot = field.find('.');
    if (dot != std::string::npos) {
      auto section = sections.find(field.substr(0, dot));
      if (section != sections.end()) section->second.fail(field.substr(dot + 1), what);
    }
    root.fail(field, what);
  });
  return p;
}

void EyePreset::validate() const {
  validate([&](const std::string& field, const std::string& what) {
    throw config::Error("eye preset '" + name + "': " + field + ": " + what);
  });
}

}  // namespace vitreo::robot_sim
