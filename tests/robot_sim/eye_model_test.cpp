// The true eye: presets, frames, ray casts and distances against independent oracles (analytic
// spheres, brute-force sampling of the surface), the lens, and the working volume.
#include <gtest/gtest.h>

#include <unistd.h>
#include <filesystem>
#include <fstream>
#include <random>

#include "vitreo/core/config.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/robot_sim/eye_model.hpp"

namespace vitreo::robot_sim {
namespace {

const std::string kEyes = std::string(VITREO_SOURCE_DIR) + "/config/eyes/";
const std::vector<std::string> kPresets = {"emmetropic", "myopic_long", "hyperopic_short",
                                           "fovea_off_axis", "staphyloma"};

std::string preset_path(const std::string& name) { return kEyes + name + ".yaml"; }

/// A smooth sphere eye (no features, no deviations) of radius r centred in the eye frame.
EyePreset sphere_preset(double r) {
  EyePreset p;
  p.name = "sphere";
  p.retina.semi_axes_mm = {r, r, r};
  p.fovea.depth_mm = 0.0;
  p.optic_disc.rim_height_mm = 0.0;
  p.optic_disc.cup_depth_mm = 0.0;
  p.staphyloma.depth_mm = 0.0;
  p.deviations.amplitude_mm = 0.0;
  return p;
}

/// Brute-force distance from p to the retina: the smallest distance to surface points on a
/// grid of directions around p's direction, refined twice on finer grids around the best.
double brute_force_distance(const RetinaShape& retina, const Eigen::Vector3d& p, double pulse,
                            double cap_rad) {
  const Eigen::Vector3d w = p - retina.centre_mm();
  const Eigen::Vector3d v = w.normalized();
  const Eigen::Vector3d e1 = v.unitOrthogonal(), e2 = v.cross(e1);
  Eigen::Vector3d centre = v;
  double half = std::tan(cap_rad);
  double best = std::numeric_limits<double>::infinity();
  for (int level = 0; level < 4; ++level) {
    constexpr int kSide = 120;
    Eigen::Vector3d best_dir = centre;
    for (int i = 0; i <= kSide; ++i) {
      for (int j = 0; j <= kSide; ++j) {
        const double a = -half + 2.0 * half * i / kSide, b = -half + 2.0 * half * j / kSide;
        const Eigen::Vector3d u = (centre + a * e1 + b * e2).normalized();
        const double d = (retina.surface_point(u, pulse) - p).norm();
        if (d < best) {
          best = d;
          best_dir = u;
        }
      }
    }
    centre = best_dir;
    half *= 4.0 / kSide;  // the next grid spans two cells around the best sample
  }
  return best;
}

TEST(EyePresets, EveryPresetLoads) {
  for (const std::string& name : kPresets) {
    const EyeModel eye = EyeModel::load(preset_path(name));
    EXPECT_EQ(eye.name(), name);
    EXPECT_GT(eye.retina().min_radius_mm(), 8.0);
  }
}

void expect_error(const std::string& text, const std::string& field) {
  const std::string path = testing::TempDir() + "bad_eye_" + std::to_string(getpid()) + ".yaml";
  {
    std::ofstream out(path);
    out << text;
  }
  try {
    EyePreset::load(path);
    ADD_FAILURE() << "no error for " << field;
  } catch (const config::Error& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(field), std::string::npos) << message;
  }
  std::filesystem::remove(path);
}

std::string emmetropic_text() {
  std::ifstream in(preset_path("emmetropic"));
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

// A missing preset was "cannot read configuration file": the user had given --eye.
TEST(EyePresets, AMissingPresetIsNamedAsAnEyePreset) {
  const std::string path = testing::TempDir() + "no_such_eye.yaml";
  try {
    EyePreset::load(path);
    ADD_FAILURE() << "no error for a missing preset";
  } catch (const config::Error& error) {
    EXPECT_EQ(std::string(error.what()),
              path +
                  ": cannot read eye preset (--eye, or robot_sim.eye of the configuration) (no "
                  "such file)");
  }
}

TEST(EyePresets, BadPresetsFailNamingTheFileAndField) {
  const std::string good = emmetropic_text();
  expect_error(replaced(good, "  depth_mm: 0.12", "  depht_mm: 0.12"), "fovea.depth_mm");
  expect_error(replaced(good, "  radius_mm: 0.9", "  radius_mm: -0.9"), "optic_disc.radius_mm");
  expect_error(replaced(good, "[10.74, 10.74, 10.74]", "[10.74, -10.74, 10.74]"),
               "retina.semi_axes_mm");
  expect_error(replaced(good, "position_deg: [-8.0, -1.0]", "position_deg: [-150.0, -10.0]"),
               "fovea.position_deg");
  expect_error(replaced(good, "behind_limbus_mm: 4.0", "behind_limbus_mm: 19.0"),
               "entry.behind_limbus_mm");
  expect_error(
      replaced(good, "ora_serrata_behind_limbus_mm: 6.0", "ora_serrata_behind_limbus_mm: 3.0"),
      "entry.behind_limbus_mm");
  expect_error(replaced(good, "max_slope_deg: 15.0", "max_slope_deg: 1.0"), "fovea.max_slope_deg");
  expect_error(good + "unexpected_key: 1\n", "unexpected_key");
  // Random movement is the disturbances'; a preset asking for it would have been ignored.
  const std::string movement =
      "patient_movement:\n  shifts: 0\n  shift_start_s: []\n  shift_duration_s: []\n"
      "  shift_offset_mm: []\n  random_per_minute: 2.0\n  random_min_mm: 0.05\n"
      "  random_max_mm: 0.5\n  random_drift_fraction: 0.5\n  random_drift_duration_s: 5.0\n"
      "  random_max_offset_mm: 1.0\n";
  expect_error(good + movement, "patient_movement.random_per_minute");
  const std::string path = testing::TempDir() + "still_eye_" + std::to_string(getpid()) + ".yaml";
  std::ofstream(path) << good +
                             replaced(movement, "random_per_minute: 2.0", "random_per_minute: 0.0");
  EXPECT_NO_THROW(EyePreset::load(path));
  std::filesystem::remove(path);
}

TEST(EyeFrames, EntryAndRcmFrameFollowTheDerivation) {
  const EyeModel eye = EyeModel::load(preset_path("emmetropic"));
  // Outer globe R + 1 = 11.74, limbus radius 5.9 -> 30.17 deg; 4 mm arc behind it -> 49.69 deg.
  const double limbus = std::asin(5.9 / 11.74);
  EXPECT_NEAR(eye.entry_polar_angle_rad(), limbus + 4.0 / 11.74, 1e-4);
  // The RCM origin lies on the retina; +z points at the globe centre; +x toward the front.
  EXPECT_NEAR(eye.retina_distance_mm(Eigen::Vector3d::Zero()), 0.0, 1e-9);
  const Eigen::Vector3d centre_rcm = eye.to_rcm(Eigen::Vector3d::Zero());
  EXPECT_NEAR(centre_rcm.normalized().z(), 1.0, 1e-12);
  EXPECT_NEAR(centre_rcm.norm(), 10.74, 0.41 + 1e-9);
  const Eigen::Vector3d anterior_rcm = eye.rcm_from_eye().linear() * Eigen::Vector3d::UnitZ();
  EXPECT_GT(anterior_rcm.x(), 0.5);
  EXPECT_NEAR(anterior_rcm.y(), 0.0, 1e-12);
  // Right-handed, orthonormal.
  EXPECT_NEAR(eye.rcm_from_eye().linear().determinant(), 1.0, 1e-12);
}

TEST(EyeFrames, MisalignmentTiltsTheInsertionAxis) {
  EyePreset p = EyePreset::load(preset_path("emmetropic"));
  p.entry.misalignment_deg = {3.0, -2.0};
  const EyeModel tilted(p);
  const Eigen::Vector3d centre_rcm = tilted.to_rcm(Eigen::Vector3d::Zero()).normalized();
  const double angle = std::acos(std::clamp(centre_rcm.z(), -1.0, 1.0));
  const double expected = std::acos(std::cos(3.0 * M_PI / 180) * std::cos(2.0 * M_PI / 180));
  EXPECT_NEAR(angle, expected, 1e-9);
}

TEST(EyeLens, ConfiguredNominalLensIsTheAverageEyes) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const EyeModel eye = EyeModel::load(preset_path("emmetropic"));
  const LensConfig nominal = eye.lens_as_spheroid_rcm(true);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(config.procedure.lens.centre_mm[static_cast<size_t>(i)],
                nominal.centre_mm[static_cast<size_t>(i)], 0.01);
    EXPECT_NEAR(config.procedure.lens.axis[static_cast<size_t>(i)],
                nominal.axis[static_cast<size_t>(i)], 1e-3);
  }
  EXPECT_NEAR(config.procedure.lens.equatorial_radius_mm, nominal.equatorial_radius_mm, 1e-9);
  EXPECT_NEAR(config.procedure.lens.half_thickness_mm, nominal.half_thickness_mm, 1e-9);
}

TEST(EyeLens, EveryTrueLensLiesInsideTheInflatedNominalLens) {
  // The stack cannot see the lens and excludes the cone tangent to the nominal lens inflated by
  // the margin; that is safe only if every eye's true lens lies inside that inflated spheroid.
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const LensConfig& n = config.procedure.lens;
  const Eigen::Vector3d c(n.centre_mm[0], n.centre_mm[1], n.centre_mm[2]);
  const Eigen::Vector3d a = Eigen::Vector3d(n.axis[0], n.axis[1], n.axis[2]).normalized();
  const double radius = n.equatorial_radius_mm + n.margin_mm,
               half = n.half_thickness_mm + n.margin_mm;
  for (const std::string& name : kPresets) {
    const EyeModel eye = EyeModel::load(preset_path(name));
    double worst = 0.0;
    for (const Eigen::Vector3d& q_eye : eye.lens().surface_samples(72, 36)) {
      const Eigen::Vector3d d = eye.to_rcm(q_eye) - c;
      const double along = d.dot(a);
      const double across2 = (d - along * a).squaredNorm();
      worst = std::max(worst, across2 / (radius * radius) + along * along / (half * half));
    }
    EXPECT_LT(worst, 1.0) << name << ": the true lens pokes out of the inflated nominal lens";
  }
}

TEST(EyeLens, DistanceMatchesBruteForceSampling) {
  const EyeModel eye = EyeModel::load(preset_path("myopic_long"));
  const TrueLens& lens = eye.lens();
  const std::vector<Eigen::Vector3d> surface = lens.surface_samples(360, 180);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> offset(-7.0, 7.0);
  for (int trial = 0; trial < 40; ++trial) {
    const Eigen::Vector3d p =
        lens.equator_centre_mm() + Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
    double brute = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& q : surface) brute = std::min(brute, (q - p).norm());
    const double d = lens.signed_distance_mm(p);
    // The samples are ~0.04 mm apart: the brute force may be that much too large.
    EXPECT_LE(std::abs(d), brute + 1e-9);
    EXPECT_GE(std::abs(d), brute - 0.03) << p.transpose();
  }
  // Segments: the minimum over the segment against dense sampling of the segment.
  for (int trial = 0; trial < 40; ++trial) {
    const Eigen::Vector3d a =
        lens.equator_centre_mm() + Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
    const Eigen::Vector3d b =
        lens.equator_centre_mm() + Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
    double dense = std::numeric_limits<double>::infinity();
    for (int i = 0; i <= 20000; ++i)
      dense = std::min(dense, lens.signed_distance_mm(a + (b - a) * (i / 20000.0)));
    double warm = 0.5;
    const double d = lens.segment_distance_mm(a, b, &warm);
    // The distance is 1-Lipschitz: the dense minimum is within half a sample spacing of the true.
    EXPECT_LE(d, dense + 1e-12);
    EXPECT_GE(d, dense - 0.5 * (b - a).norm() / 20000.0 - 1e-12);
  }
}

TEST(EyeRayCast, MatchesAnAnalyticSphereTo1e9) {
  const double radius = 10.74;
  const EyeModel eye(sphere_preset(radius));
  const Eigen::Vector3d c = eye.to_rcm(Eigen::Vector3d::Zero());
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> angle(-1.2, 1.2), depth(0.0, 20.0), pulse(-0.03, 0.03);
  int hits = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const Eigen::Vector3d d = direction(angle(rng), angle(rng));
    const Eigen::Vector3d dir = direction(angle(rng), angle(rng));
    const Eigen::Vector3d o = std::min(depth(rng), 2.0 * radius * d.z() - 0.01) * d;
    EyePose pose;
    pose.pulse_mm = pulse(rng);
    const double max_mm = 25.0;
    // Exact: the exit of o + t dir from the sphere |x - c| = R + pulse.
    const double r = radius + pose.pulse_mm;
    const Eigen::Vector3d oc = o - c;
    const double b = oc.dot(dir), cc = oc.squaredNorm() - r * r;
    const std::optional<double> t = eye.ray_cast_mm(o, dir, max_mm, pose);
    const double disc = b * b - cc;
    if (cc < 0.0) {  // inside: always one exit ahead
      const double exact = -b + std::sqrt(disc);
      ASSERT_TRUE(t.has_value());
      EXPECT_NEAR(*t, exact, 1e-9);
      ++hits;
    } else if (disc > 0.0 && -b - std::sqrt(disc) > 0.0) {  // outside, facing the sphere
      ASSERT_TRUE(t.has_value());
      EXPECT_NEAR(*t, -b + std::sqrt(disc), 1e-9);
    }
  }
  EXPECT_GT(hits, 2000);
}

TEST(EyeRayCast, FindsTheFirstCrossingOfTheFeaturedRetina) {
  // Dense sampling along each ray: the first sign change of the radial gap is the crossing.
  for (const std::string& name : {std::string("emmetropic"), std::string("staphyloma")}) {
    const EyeModel eye = EyeModel::load(preset_path(name));
    const RetinaShape& retina = eye.retina();
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    int checked = 0;
    for (int trial = 0; trial < 300; ++trial) {
      // Rays from points near the fovea, disc and bulge toward them, and random ones.
      const Eigen::Vector3d feature = trial % 3 == 0   ? retina.fovea_direction()
                                      : trial % 3 == 1 ? retina.disc_direction()
                                                       : retina.staphyloma_direction();
      const Eigen::Vector3d target = retina.surface_point(
          (feature + 0.05 * Eigen::Vector3d(unit(rng), unit(rng), unit(rng))).normalized());
      const Eigen::Vector3d dir =
          (feature + 0.4 * Eigen::Vector3d(unit(rng), unit(rng), unit(rng))).normalized();
      const Eigen::Vector3d o = target - (1.0 + 2.5 * (unit(rng) + 1.0) * 0.5) * dir;
      if (!retina.inside(o)) continue;
      const std::optional<double> t = retina.ray_exit_mm(o, dir, 3.7);
      double first = -1.0;
      constexpr int kSamples = 37000;  // 0.1 um apart
      for (int i = 1; i <= kSamples; ++i) {
        const double s = 3.7 * i / kSamples;
        if (!retina.inside(o + s * dir)) {
          first = s;
          break;
        }
      }
      if (first < 0.0) {
        EXPECT_FALSE(t.has_value());
      } else {
        ASSERT_TRUE(t.has_value()) << name << " trial " << trial;
        EXPECT_NEAR(*t, first, 1.1e-4);
        ++checked;
      }
    }
    EXPECT_GT(checked, 100) << name;
  }
}

TEST(EyeDistance, MatchesAnAnalyticSphere) {
  const double radius = 10.74;
  const EyeModel eye(sphere_preset(radius));
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> angle(-1.0, 1.0), depth(0.5, 20.0);
  const Eigen::Vector3d c = eye.to_rcm(Eigen::Vector3d::Zero());
  for (int trial = 0; trial < 2000; ++trial) {
    const Eigen::Vector3d p = depth(rng) * direction(angle(rng), angle(rng));
    EXPECT_NEAR(eye.retina_distance_mm(p), radius - (p - c).norm(), 1e-9);
  }
}

TEST(EyeDistance, IsConservativeAndWithin1umOfBruteForce) {
  // Points within 3 mm of the retina, most over the fovea, the disc and the staphyloma, where
  // the surface is least like a sphere (a quarter exactly on a feature's axis, where its minima
  // form a ring). Never larger than the brute force; never more than 1 um smaller.
  for (const std::string& name : kPresets) {
    const EyeModel eye = EyeModel::load(preset_path(name));
    const RetinaShape& retina = eye.retina();
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> unit(-1.0, 1.0), gap(0.02, 3.0);
    double worst_below = 0.0;
    for (int trial = 0; trial < 80; ++trial) {
      Eigen::Vector3d u;
      switch (trial % 4) {
        case 0:
          u = retina.fovea_direction();
          break;
        case 1:
          u = retina.disc_direction();
          break;
        case 2:
          u = retina.staphyloma_direction();
          break;
        default:
          u = Eigen::Vector3d(unit(rng), unit(rng), unit(rng)).normalized();
          break;
      }
      if (trial % 16 >= 4)
        u = (u + 0.08 * Eigen::Vector3d(unit(rng), unit(rng), unit(rng))).normalized();
      const double pulse = 0.01 * unit(rng);
      const Eigen::Vector3d q = retina.surface_point(u, pulse);
      const Eigen::Vector3d p = q - gap(rng) * (q - retina.centre_mm()).normalized();
      const SurfaceDistance ours = retina.closest(p, pulse);
      const double cap =
          std::asin(std::min(1.0, (ours.distance_mm + 0.05) / (p - retina.centre_mm()).norm()));
      const double brute = brute_force_distance(retina, p, pulse, cap);
      EXPECT_LE(ours.distance_mm, brute + 1e-9) << name << " trial " << trial;
      EXPECT_GE(ours.distance_mm, brute - 1e-3) << name << " trial " << trial;
      EXPECT_NEAR((ours.closest_mm - p).norm(), ours.distance_mm, 1e-9);
      worst_below = std::max(worst_below, brute - ours.distance_mm);
    }
    RecordProperty(name + "_worst_below_brute_force_mm", std::to_string(worst_below));
  }
}

TEST(EyeWorkingVolume, MembershipMatchesItsDefinition) {
  const SystemConfig config =
      load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  const EyeModel eye = EyeModel::load(preset_path("emmetropic"));
  const WorkingVolume volume(eye, config.procedure);
  const LensCone cone(config.procedure.lens, config.procedure.instrument_radius_mm);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  int inside = 0, near_margin = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const Eigen::Vector3d p = Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * 12.0 +
                              eye.to_rcm(Eigen::Vector3d::Zero());
    const double distance = eye.retina_distance_mm(p);
    const bool expected = distance >= config.procedure.safety_margin_mm && !cone.blocks(p) &&
                          p.norm() >= config.procedure.trocar_end_depth_mm;
    EXPECT_EQ(volume.contains_rcm(p), expected) << p.transpose() << " distance " << distance;
    inside += expected;
    near_margin += std::abs(distance - config.procedure.safety_margin_mm) < 0.3;
  }
  EXPECT_GT(inside, 3000);
  EXPECT_GT(near_margin, 200);
}

}  // namespace
}  // namespace vitreo::robot_sim
