// vitreo-bench-planner: the layered path against the volume it has to clear, and the cost of
// planning (docs/benchmarks.md, "Planner benchmark output").
//
// For every eye preset (config/eyes/*.yaml) the model is the B-spline least-squares fit of the
// simulator's true retina with a constant sigma (a converged map), on the mapper's grid (1 mm
// knots, N = 60 x 60 control points). Reported per eye:
//  - the layered path's length L against the lower bound V / (pi r_c^2), V the true working
//    volume (WorkingVolume: 0.5 mm inside the true retina, outside the lens cone, deeper than
//    the trocar), sampled on a 0.25 mm grid;
//  - the true coverage of V by the path: the fraction of V (0.5 mm grid) within r_c of it;
//  - on stderr, the floor of an ideal layout: the hexagonal pattern with its rows along every
//    boundary of V and no joins (docs/planner.md, "Known limits");
//  - the full plan's time (the median of --plans fresh plans), and the re-plan time over a
//    sequence of tightening models.
// Times are CPU time of this thread (independent of other load).
//
// With --world S: the planner node in the lockstep world (real simulator and supervisor), the
// mapper stood in for by the fit of the default eye with a sigma that changes on every
// publication (20 Hz), so every model is a re-plan; reports the node's latency from a model's
// arrival to the published trajectory (CPU time of the planner's handlers) over S seconds of
// robot time. With --planning-thread the node plans on its own thread, as in its process (its
// latency then includes what the planning thread does for the re-plan; the world is no longer
// deterministic).
//
// With --tour: the cleanup tour the node would plan after the layers (the coverage grid on the
// model, swept along the layered path), and the true coverage of the layers and the tour.
//
//   build/bin/vitreo-bench-planner [--config FILE] [--eye FILE] [--sigma MM] [--prior] [--tour]
//                                  [--plans N] [--replans N] [--world S] [--planning-thread]
//                                  [--design-slack MM] [--thesis-layout]
// --design-slack -0.1 leaves the cleanup tour a few hundred checkpoints (its cost figures).
// --thesis-layout plans the thesis's layout instead (layers and rings r_c apart from the outer
// line inwards): the baseline the issue's "spacing = r_c is about 3x" refers to.
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "../planner/planner_test_support.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/parallel.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/mapper/retina_mapper.hpp"
#include "vitreo/planner/cleanup_tour.hpp"
#include "vitreo/planner/coverage_grid.hpp"
#include "vitreo/planner/coverage_planner.hpp"
#include "vitreo/robot_sim/eye_model.hpp"
#include "vitreo/world/lockstep_world.hpp"
#include "vitreo/world/scenario.hpp"

namespace {

using vitreo::planner::CoveragePlanner;

// CPU time [s] along this thread's critical path (a layer's rays run on planner.threads
// threads, counted by the slowest).
double cpu_now() { return 1e-3 * vitreo::critical_path_cpu_ms(); }

double wall_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// The fit of the true retina with a constant sigma (fully correlated control points).
vitreo::RetinaModel true_model(const vitreo::robot_sim::EyeModel& eye,
                               const vitreo::SplineGrid& grid, double sigma_mm) {
  Eigen::VectorXd points = vitreo::planner::testing::fit_control_points(
      grid, [&](double phi, double psi) { return eye.retina_range_mm(phi, psi).value_or(0.0); });
  const vitreo::CovarianceBand layout(grid);
  std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), sigma_mm * sigma_mm);
  return vitreo::RetinaModel(vitreo::BsplineSurface(grid, points), std::move(band), 0.0);
}

// Distance from p to a polyline, with a bucket grid over its segments.
class PathIndex {
 public:
  PathIndex(const vitreo::planner::TipPath& path, double cell) : cell_(cell) {
    for (size_t i = 0; i + 1 < path.size(); ++i) {
      const Eigen::Vector3d a = path[i].p, b = path[i + 1].p;
      segments_.push_back({a, b});
      const Eigen::Vector3d lo = a.cwiseMin(b), hi = a.cwiseMax(b);
      for (int x = key(lo.x()); x <= key(hi.x()); ++x)
        for (int y = key(lo.y()); y <= key(hi.y()); ++y)
          for (int z = key(lo.z()); z <= key(hi.z()); ++z)
            buckets_[hash(x, y, z)].push_back(segments_.size() - 1);
    }
  }
  // True if some segment is within r of p (r <= cell).
  bool within(const Eigen::Vector3d& p, double r) const {
    const int cx = key(p.x()), cy = key(p.y()), cz = key(p.z());
    for (int x = cx - 1; x <= cx + 1; ++x)
      for (int y = cy - 1; y <= cy + 1; ++y)
        for (int z = cz - 1; z <= cz + 1; ++z) {
          auto it = buckets_.find(hash(x, y, z));
          if (it == buckets_.end()) continue;
          for (size_t s : it->second) {
            const auto& [a, b] = segments_[s];
            const double len2 = (b - a).squaredNorm();
            const double t = len2 > 0 ? std::clamp((p - a).dot(b - a) / len2, 0.0, 1.0) : 0.0;
            if ((a + t * (b - a) - p).squaredNorm() <= r * r) return true;
          }
        }
    return false;
  }

 private:
  int key(double v) const { return static_cast<int>(std::floor(v / cell_)); }
  static int64_t hash(int x, int y, int z) {
    return (static_cast<int64_t>(x + 1000) * 4000 + (y + 1000)) * 4000 + (z + 1000);
  }
  double cell_;
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> segments_;
  std::unordered_map<int64_t, std::vector<size_t>> buckets_;
};

struct Row {
  std::string eye;
  int layers = 0;
  double length_mm = 0, volume_mm3 = 0, bound_mm = 0, ratio = 0, covered = 0;
  double plan_ms = 0, replan_p50_ms = 0, replan_p99_ms = 0, replan_max_ms = 0;
  double covered_after_tour = -1;  // with --tour
  std::vector<size_t> gaps;  // uncovered samples near the wall, the lens cone, the trocar, inside
};

// Calls fn(x) along the path at most step_mm apart.
template <typename Fn>
void walk(const vitreo::planner::TipPath& path, double step_mm, Fn fn) {
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    const Eigen::Vector3d a = path[i].p, b = path[i + 1].p;
    const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step_mm)));
    for (int k = 0; k < n; ++k) fn(a + (b - a) * (static_cast<double>(k) / n));
  }
  if (path.size() > 0) fn(path[path.size() - 1].p);
}

Row run(const std::string& eye_file, const vitreo::SystemConfig& config,
        const vitreo::RobotModel& robot, double sigma_mm, int plans, int replans, bool prior,
        bool tour, bool thesis_layout) {
  Row row;
  const vitreo::robot_sim::EyeModel eye = vitreo::robot_sim::EyeModel::load(eye_file);
  row.eye = eye.name();
  const vitreo::SplineGrid grid = vitreo::SplineGrid::covering(
      config.mapper.degree, robot.limits(vitreo::kPhi).lower, robot.limits(vitreo::kPhi).upper,
      robot.limits(vitreo::kPsi).lower, robot.limits(vitreo::kPsi).upper,
      vitreo::knot_spacing_rad(config.mapper.knot_spacing_mm,
                               config.procedure.nominal_globe_radius_mm));
  // The converged fit, or (--prior) the mapper's model before any reading: what the first
  // plan of a whole procedure sees.
  const vitreo::RetinaModel model = [&] {
    if (!prior) return true_model(eye, grid, sigma_mm);
    vitreo::RetinaMapper mapper(config.mapper, grid, config.procedure.confidence, config.seed);
    mapper.flush(0.0);
    return mapper.model();
  }();
  const double extra = 0.05;  // the shared check's chord bound and sampling slack, typically
  // The full plan from scratch, `plans` times on fresh planners (no cache carries over): the
  // median, since the machine's noise only ever adds.
  std::unique_ptr<CoveragePlanner> fresh;
  std::vector<double> plan_ms, plan_wall_ms;
  for (int k = 0; k < std::max(1, plans); ++k) {
    fresh = std::make_unique<CoveragePlanner>(config, robot);
    fresh->set_thesis_layout(thesis_layout);
    const double t0 = cpu_now(), wall0 = wall_now();
    fresh->plan(model, extra);
    plan_ms.push_back((cpu_now() - t0) * 1e3);
    plan_wall_ms.push_back((wall_now() - wall0) * 1e3);
  }
  std::sort(plan_ms.begin(), plan_ms.end());
  std::sort(plan_wall_ms.begin(), plan_wall_ms.end());
  row.plan_ms = plan_ms[plan_ms.size() / 2];
  std::fprintf(stderr,
               "%s: %zu full plans on %d threads: %.0f to %.0f ms of CPU along the critical path, "
               "%.0f to %.0f ms of wall time\n",
               eye.name().c_str(), plan_ms.size(), config.planner.threads, plan_ms.front(),
               plan_ms.back(), plan_wall_ms.front(), plan_wall_ms.back());
  // Once more (untimed) with the design's line shares measured, for the report below.
  fresh->set_measure_line_shares(true);
  fresh->plan(model, extra);
  CoveragePlanner& planner = *fresh;
  row.layers = planner.layer_count();
  std::fprintf(stderr,
               "%s: design volume %.0f mm^3, design uncovered %.2f mm^3, design ring length %.0f "
               "mm, bottom %.2f mm\n",
               row.eye.c_str(), planner.design().volume_mm3, planner.design().uncovered_volume_mm3,
               planner.design().ring_length_mm, planner.bottom_mm());
  {
    // Where the design's length goes: swept section volume per mm of ring, by kind of line.
    const auto& d = planner.design();
    auto kind = [](const char* name, const vitreo::planner::LineShare& s) {
      std::fprintf(stderr, " %s %.0f mm at %.2f mm^2;", name, s.length_mm,
                   s.length_mm > 0 ? s.volume_mm3 / s.length_mm : 0.0);
    };
    std::fprintf(stderr, "%s: design efficiency (hexagonal %.2f mm^2):", row.eye.c_str(),
                 vitreo::planner::hexagonal_sweep_mm2(config.procedure.cleaning_radius_mm -
                                                      config.planner.design_slack_mm));
    kind("outer lines", d.outer_share);
    kind("interior rings", d.interior_share);
    kind("wall rings", d.wall_ring_share);
    std::fprintf(stderr, "\n");
  }
  for (int l = 0; l < planner.layer_count(); ++l) {
    const auto& layer = planner.layer(l);
    std::fprintf(stderr, "  layer %d depth %.2f rings %zu centre %d walls %zu length %.0f\n", l,
                 layer.spec.outer.depth_mm, layer.spec.ring_fractions.size(),
                 layer.spec.centre ? 1 : 0, layer.spec.wall_loops.size(), layer.path.length_mm());
  }
  const vitreo::planner::TipPath path = planner.path_from(0);
  row.length_mm = path.length_mm();

  // The path on the truth: the tip sphere's closest approach to the true retina.
  double closest = 1e9;
  for (size_t i = 0; i < path.size(); ++i) {
    closest = std::min(closest,
                       eye.retina_distance_mm(path[i].p) - config.procedure.instrument_radius_mm);
  }
  double by_kind[5] = {0, 0, 0, 0, 0};
  for (size_t i = 1; i < path.size(); ++i)
    by_kind[static_cast<int>(path[i].kind)] += (path[i].p - path[i - 1].p).norm();
  std::fprintf(stderr,
               "%s: path %.0f mm: lines %.0f, joins %.0f, transfers %.0f; closest true approach "
               "%.3f mm (margin %.2f)\n",
               row.eye.c_str(), row.length_mm, by_kind[0], by_kind[1], by_kind[2], closest,
               config.procedure.safety_margin_mm);
  // The true working volume.
  const vitreo::robot_sim::WorkingVolume volume(eye, config.procedure);
  const double h = 0.25;
  std::vector<Eigen::Vector3d> inside;
  for (double x = -14; x <= 14; x += h)
    for (double y = -14; y <= 14; y += h)
      for (double z = 0; z <= 26; z += h) {
        const Eigen::Vector3d p(x, y, z);
        if (volume.contains_rcm(p)) inside.push_back(p);
      }
  row.volume_mm3 = static_cast<double>(inside.size()) * h * h * h;
  const double rc = config.procedure.cleaning_radius_mm;
  row.bound_mm = row.volume_mm3 / (M_PI * rc * rc);
  row.ratio = row.length_mm / row.bound_mm;
  {
    // The floor of the layout docs/planner.md asks for ("Known limits"): the hexagonal
    // pattern's rows laid along every boundary of V (retina, lens cone, trocar), no joins. Its
    // first row lies r_d / 2 inside the boundary and owns a band 1.25 r_d deep where inner rows
    // own 1.5 r_d, so it sweeps as if V were larger by the band r_d / 4 deep along the
    // boundary: the part of V farther than r_d / 4 from any point outside it is V less that
    // band (a sample is in it if 64 points of the sphere of that radius about it are in V).
    const double rd = rc - config.planner.design_slack_mm;
    const double band_mm = 0.25 * rd;
    constexpr int kDirections = 64;
    std::vector<Eigen::Vector3d> sphere;
    for (int k = 0; k < kDirections; ++k)
      sphere.push_back(band_mm * vitreo::fibonacci_direction(k, kDirections));
    size_t sampled = 0, deep = 0;
    for (size_t i = 0; i < inside.size(); i += 8) {
      ++sampled;
      const Eigen::Vector3d& p = inside[i];
      deep += std::all_of(sphere.begin(), sphere.end(),
                          [&](const Eigen::Vector3d& u) { return volume.contains_rcm(p + u); });
    }
    const double band_mm3 =
        row.volume_mm3 * (1.0 - static_cast<double>(deep) / static_cast<double>(sampled));
    const double hexagonal_mm2 = vitreo::planner::hexagonal_sweep_mm2(rd);
    const double floor_mm = (row.volume_mm3 + band_mm3) / hexagonal_mm2;
    std::fprintf(stderr,
                 "%s: hexagonal rows along every boundary, no joins: V %.0f + band %.0f mm^3 "
                 "(%.3f mm deep) at %.2f mm^2 per mm = %.0f mm, %.2f x the bound\n",
                 row.eye.c_str(), row.volume_mm3, band_mm3, band_mm, hexagonal_mm2, floor_mm,
                 floor_mm / row.bound_mm);
  }
  const PathIndex index(path, rc);
  size_t covered = 0, checked = 0;
  const vitreo::LensCone cone(config.procedure.lens, config.procedure.instrument_radius_mm);
  size_t gap_wall = 0, gap_lens = 0, gap_trocar = 0, gap_inner = 0;
  for (size_t i = 0; i < inside.size(); i += 8) {  // every 8th of the 0.25 mm grid
    ++checked;
    if (index.within(inside[i], rc)) {
      ++covered;
      continue;
    }
    const Eigen::Vector3d& p = inside[i];
    if (std::getenv("VITREO_BENCH_GAPS")) {
      // Where the gap is: depth, heading and angle from c, distance to the path and the wall.
      double nearest = 1e9;
      for (size_t k = 0; k < path.size(); ++k) nearest = std::min(nearest, (path[k].p - p).norm());
      double alpha = 0, theta = 0;
      planner.frame().to_polar(p.normalized(), &alpha, &theta);
      std::fprintf(stderr,
                   "gap %.3f %.3f %.3f r %.2f alpha %.3f theta %.2f path %.3f retina %.3f lens "
                   "cone %.3f\n",
                   p.x(), p.y(), p.z(), p.norm(), alpha, theta, nearest, eye.retina_distance_mm(p),
                   cone.angular_clearance_rad(p) * p.norm());
    }
    if (eye.retina_distance_mm(p) < config.procedure.safety_margin_mm + 1.0) {
      ++gap_wall;
    } else if (cone.angular_clearance_rad(p) * p.norm() < 1.5) {
      ++gap_lens;
    } else if (p.norm() < config.procedure.trocar_end_depth_mm + 1.0) {
      ++gap_trocar;
    } else {
      ++gap_inner;
    }
  }
  row.gaps = {gap_wall, gap_lens, gap_trocar, gap_inner};
  row.covered = checked ? static_cast<double>(covered) / static_cast<double>(checked) : 0.0;
  if (tour) {
    // The cleanup tour as the node plans it: the coverage grid on this model, swept along the
    // layered path, then the tour through what it left, and the true coverage of both.
    vitreo::planner::CoverageGrid coverage =
        vitreo::planner::CoverageGrid::for_procedure(config, robot);
    coverage.classify_all(planner);
    walk(path, 0.05, [&](const Eigen::Vector3d& x) { coverage.sweep(x); });
    std::vector<Eigen::Vector3d> points, targets;
    coverage.remaining(&points, &targets);
    vitreo::safety::SafetyCheck check(config.procedure, config.supervisor.check, robot);
    check.set_model(model);
    const double t0 = cpu_now();
    const vitreo::planner::TourResult result =
        vitreo::planner::plan_cleanup_tour(planner, check, robot, path[path.size() - 1].p, points,
                                           targets, vitreo::planner::TourOptions::from(config));
    const double tour_s = cpu_now() - t0;
    walk(result.path, 0.05, [&](const Eigen::Vector3d& x) { coverage.sweep(x); });
    const PathIndex tour_index(result.path, rc);
    size_t covered_after = 0;
    for (size_t i = 0; i < inside.size(); i += 8) {
      if (index.within(inside[i], rc) || tour_index.within(inside[i], rc)) ++covered_after;
    }
    row.covered_after_tour =
        checked ? static_cast<double>(covered_after) / static_cast<double>(checked) : 0.0;
    const vitreo::planner::CoverageCounts counts = coverage.counts();
    std::fprintf(stderr,
                 "%s: cleanup tour: %zu checkpoints left by the layers, %d stops, %.0f mm; %d "
                 "pairs costed (%d by OMPL, %d not found), %d orderings; %.2f s of CPU; "
                 "afterwards %lld reachable checkpoints not yet reached; true volume within r_c "
                 "%.2f %%\n",
                 row.eye.c_str(), points.size(), result.visited, result.path.length_mm(),
                 result.evaluated_legs, result.planned_legs, result.failed_legs, result.orderings,
                 tour_s, static_cast<long long>(counts.not_yet_reached),
                 100.0 * row.covered_after_tour);
  }
  // Re-plans on a tightening sequence of models, the robot moving through the layers.
  std::vector<double> times;
  for (int k = 0; k < replans; ++k) {
    const double s = sigma_mm * (1.0 + 0.5 * std::cos(0.7 * k));
    const vitreo::RetinaModel next = true_model(eye, grid, s);
    const int layer = (k * planner.layer_count()) / std::max(1, replans);
    const double t0 = cpu_now();
    planner.replan(next, layer, extra);
    times.push_back((cpu_now() - t0) * 1e3);
  }
  std::sort(times.begin(), times.end());
  if (!times.empty()) {
    row.replan_p50_ms = times[times.size() / 2];
    row.replan_p99_ms = times[std::min(times.size() - 1, static_cast<size_t>(0.99 * times.size()))];
    row.replan_max_ms = times.back();
  }
  return row;
}

}  // namespace

void run_world(const vitreo::SystemConfig& config, double seconds, double sigma,
               bool planning_thread) {
  using namespace vitreo;
  world::WorldOptions options;
  options.run_mapper = false;
  if (planning_thread) options.planning = PlannerNode::Planning::kBackground;
  world::LockstepWorld w(config, options);
  const SplineGrid grid = world::model_grid(config, w.robot());
  const robot_sim::EyeModel eye = robot_sim::EyeModel::load(config.robot_sim.eye_file);
  const Eigen::VectorXd points = planner::testing::fit_control_points(
      grid, [&](double phi, double psi) { return eye.retina_range_mm(phi, psi).value_or(0.0); });
  const CovarianceBand layout(grid);
  auto model = [&](double s) {
    std::vector<double> band(static_cast<size_t>(grid.size() * layout.width()), s * s);
    return RetinaModel(BsplineSurface(grid, points), std::move(band), 0.0);
  };
  const RetinaModel a = model(sigma), b = model(0.9 * sigma);
  w.stand_in_mapper(a, 20.0);
  if (!world::start_procedure(w)) {
    std::fprintf(stderr, "the supervisor did not start\n");
    return;
  }
  // A different model every 50 ms: alternate the two (every publication differs from the last).
  const int64_t period = 50000;
  int k = 0;
  while (w.time_s() < seconds) {
    w.stand_in_mapper((k++ % 2) ? a : b, 20.0);
    const int64_t end = w.utime() + period;
    while (w.utime() < end) w.step();
  }
  std::vector<double> t = w.planner()->replan_latencies_ms();
  std::sort(t.begin(), t.end());
  if (t.empty()) {
    std::printf("no re-plans published\n");
    return;
  }
  std::printf(
      "world: %.0f s robot time, %zu re-plans published (%d after the model's handler): model "
      "arrival to published trajectory p50 %.1f ms, p99 %.1f ms, max %.1f ms (planner CPU "
      "time along the critical path); min true clearance %.3f mm\n",
      w.time_s(), t.size(), w.planner()->deferred_replans(), t[t.size() / 2],
      t[std::min(t.size() - 1, static_cast<size_t>(0.99 * t.size()))], t.back(),
      w.min_truth_distance_mm());
}

int bench_main(int argc, char** argv) {
  vitreo::CommandLine cli("vitreo-bench-planner",
                          "The layered path against the volume it clears, and the cost of "
                          "planning (docs/benchmarks.md, section Planner benchmark output).");
  cli.option("config", "configuration file",
             std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  cli.option("eye", "only this eye preset file (default: every config/eyes/*.yaml)", "");
  cli.option("sigma", "the model's constant sigma [mm]", "0.03");
  cli.flag("prior", "plan on the prior model");
  cli.flag("tour", "also the cleanup tour and the true coverage of layers and tour");
  cli.option("plans", "fresh full plans per eye (their median time)", "5");
  cli.option("replans", "re-plans per eye on tightening models", "40");
  cli.option("world", "instead: the planner node in the lockstep world for S s of robot time", "0");
  cli.flag("planning-thread", "with --world: plan on the node's own thread, as in its process");
  cli.option("design-slack", "override planner.design_slack_mm [mm]", "");
  cli.flag("thesis-layout", "the thesis's layout (layers and rings r_c apart)");
  cli.option("threads", "override planner.threads (a layer's rays on this many threads)", "");
  cli.check_number("sigma", vitreo::NumberRule::at_least(0.0));
  cli.check_number("plans", vitreo::NumberRule::whole_number(1.0, 1e6));
  cli.check_number("replans", vitreo::NumberRule::whole_number(0.0, 1e6));
  cli.check_number("world", vitreo::NumberRule::at_least(0.0));
  cli.check_number("design-slack", vitreo::NumberRule{});  // any finite number
  cli.check_number("threads", vitreo::NumberRule::whole_number(1.0, 64.0));
  if (!cli.parse(argc, argv)) return cli.exit_code();
  const std::string only = cli.get("eye");
  const std::string config_file = cli.get("config");
  const double sigma = cli.get_number("sigma");
  const int plans = static_cast<int>(cli.get_whole("plans"));
  const int replans = static_cast<int>(cli.get_whole("replans"));
  const double world_s = cli.get_number("world");
  if (cli.is_set("planning-thread") && world_s <= 0.0) {
    std::fprintf(stderr, "vitreo-bench-planner: --planning-thread needs --world S\n");
    return 2;
  }
  const bool prior = cli.is_set("prior");
  const bool tour = cli.is_set("tour");
  const bool thesis_layout = cli.is_set("thesis-layout");
  const double design_slack_mm = cli.get("design-slack").empty()
                                     ? std::numeric_limits<double>::quiet_NaN()
                                     : cli.get_number("design-slack");
  vitreo::SystemConfig config = vitreo::load_system_config(config_file);
  // Negative (outside the configuration's range): lines designed for a wider cleaning radius
  // than the real one leave gaps between them for the cleanup tour, as in the tour's tests.
  if (!std::isnan(design_slack_mm)) config.planner.design_slack_mm = design_slack_mm;
  if (!cli.get("threads").empty())
    config.planner.threads = static_cast<int>(cli.get_whole("threads"));
  const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
  if (world_s > 0.0) {
    run_world(config, world_s, sigma, cli.is_set("planning-thread"));
    return 0;
  }
  std::vector<std::string> eyes;
  if (!only.empty()) {
    eyes.push_back(only);
  } else {
    for (const auto& entry :
         std::filesystem::directory_iterator(std::string(VITREO_SOURCE_DIR) + "/config/eyes")) {
      if (entry.path().extension() == ".yaml") eyes.push_back(entry.path().string());
    }
    std::sort(eyes.begin(), eyes.end());
  }
  // Every preset read before the table starts, so that a bad one is the only output.
  for (const std::string& e : eyes) vitreo::robot_sim::EyeModel::load(e);
  std::printf(
      "| eye | layers | path L [mm] | V [mm^3] | V/(pi r_c^2) [mm] | L / bound | V within r_c | "
      "plan [ms] | re-plan p50 / p99 / max [ms] |\n");
  std::printf("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  for (const std::string& e : eyes) {
    const Row r = run(e, config, robot, sigma, plans, replans, prior, tour, thesis_layout);
    std::printf("| %s | %d | %.0f | %.0f | %.0f | %.2f | %.2f %% | %.0f | %.1f / %.1f / %.1f |\n",
                r.eye.c_str(), r.layers, r.length_mm, r.volume_mm3, r.bound_mm, r.ratio,
                100.0 * r.covered, r.plan_ms, r.replan_p50_ms, r.replan_p99_ms, r.replan_max_ms);
    std::fprintf(stderr,
                 "%s: uncovered samples near wall %zu, lens %zu, trocar %zu, elsewhere %zu\n",
                 r.eye.c_str(), r.gaps[0], r.gaps[1], r.gaps[2], r.gaps[3]);
    std::fflush(stdout);
  }
  return 0;
}

// A bad configuration or eye file is an error that names it, not an abort.
int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-bench-planner", [&] { return bench_main(argc, argv); });
}
