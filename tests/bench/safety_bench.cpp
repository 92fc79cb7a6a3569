// vitreo-bench-safety: the supervisor's two time budgets, on the largest model (the default
// grid, 1 mm knots over every reachable direction: N = 3600 control points).
//  1. Model arrival -> bound mesh ready: decoding the RETINA_MODEL into a RetinaModel and
//     building its BoundSurface (goal <= 10 ms).
//  2. The per-setpoint check at 1 kHz: SafetyCheck::check_pose with the stopping room, and the
//     whole per-state path of SupervisorNode (state in, checks, signed command out) while it
//     streams a trajectory (goal: p99 <= 100 us).
//  3. The distance engine alone: BoundSurface (an FCL hierarchy with its own fit), and stock FCL
//     (build, refit, query) on the same mesh.
// Self-reporting: prints p50 / p99 / max. Usage: vitreo-bench-safety [repetitions]
#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/OBBRSS.h>
#include <fcl/math/bv/RSS.h>
#include <fcl/math/bv/kIOS.h>
#include <fcl/narrowphase/distance.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "../support/heap_counter.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/parallel.hpp"
#include "vitreo/core/safety/safety_check.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/supervisor/supervisor_node.hpp"
#include "vitreo/world/scenario.hpp"

// Allocations are counted (tests/support/heap_counter.hpp) to show which queries allocate.
namespace {

using Clock = std::chrono::steady_clock;

struct Stats {
  double p50, p99, max;
};
Stats stats(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {
    return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
  };
  return {at(0.5), at(0.99), v.back()};
}
double since_us(Clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
}

// A prior-like model (sigma ~ 1.2 mm, ripple between control points) or a measured-like one
// (sigma ~ 0.02 mm), both on the nominal globe.
vitreo::RetinaModel make_model(const vitreo::SplineGrid& grid, double radius_mm, double sigma_mm,
                               double independent_fraction) {
  vitreo::RetinaModel base = vitreo::world::sphere_model(grid, radius_mm, sigma_mm);
  std::vector<double> band = base.band();
  const int width = base.band_layout().width();
  for (int c = 0; c < grid.size(); ++c) {
    band[static_cast<size_t>(c * width)] += std::pow(independent_fraction * sigma_mm, 2);
  }
  return vitreo::RetinaModel(base.surface(), band, 0.0);
}

// 3. Stock FCL on the bound mesh (docs/bench-supervisor.md: why BoundSurface fits its own BVs).

// 3a. Stock FCL: a BVHModel over the mesh triangles, built by endModel, moved to the next model by
// beginUpdateModel / updateSubModel / endUpdateModel(refit = true, bottom-up), queried with
// fcl::distance and a point-sized sphere (the tip's radius is subtracted outside).
template <class BV>
void stock_fcl(const char* name, const vitreo::safety::BoundSurface& a,
               const vitreo::safety::BoundSurface& b, const std::vector<Eigen::Vector3d>& tips,
               int repetitions, bool nearest_points) {
  std::vector<fcl::Triangle> tris;
  for (const auto& t : a.triangles()) {
    tris.emplace_back(static_cast<size_t>(t[0]), static_cast<size_t>(t[1]),
                      static_cast<size_t>(t[2]));
  }
  std::vector<double> build, build_cpu, refit, refit_cpu;
  for (int r = 0; r < std::max(3, repetitions / 5); ++r) {
    fcl::BVHModel<BV> m;
    const Clock::time_point t0 = Clock::now();
    const double c0 = vitreo::thread_cpu_ms();
    m.beginModel();
    m.addSubModel(a.vertices(), tris);
    m.endModel();
    build_cpu.push_back(vitreo::thread_cpu_ms() - c0);
    build.push_back(since_us(t0) * 1e-3);
  }
  fcl::BVHModel<BV> mesh;
  mesh.beginModel();
  mesh.addSubModel(a.vertices(), tris);
  mesh.endModel();
  for (int r = 0; r < repetitions + 2; ++r) {  // ends on a's vertices, twice (no swept volumes)
    const auto& v = (r % 2 == 0 || r >= repetitions) ? b.vertices() : a.vertices();
    const Clock::time_point t0 = Clock::now();
    const double c0 = vitreo::thread_cpu_ms();
    mesh.beginUpdateModel();
    mesh.updateSubModel(r >= repetitions ? a.vertices() : v);
    mesh.endUpdateModel(true, true);
    if (r < repetitions) {
      refit_cpu.push_back(vitreo::thread_cpu_ms() - c0);
      refit.push_back(since_us(t0) * 1e-3);
    }
  }
  fcl::Sphered probe(1e-6);
  fcl::DistanceRequestd request;
  request.enable_nearest_points = nearest_points;
  std::vector<double> times;
  int contact = 0;  // every tip is >= 0.75 mm from the mesh: a distance below 0.1 mm is wrong
  const long alloc0 = vitreo::testing::heap_allocations();
  for (const auto& p : tips) {
    fcl::Transform3d at = fcl::Transform3d::Identity();
    at.translation() = p;
    fcl::DistanceResultd result;
    const Clock::time_point t0 = Clock::now();
    fcl::distance(&probe, at, &mesh, fcl::Transform3d::Identity(), request, result);
    times.push_back(since_us(t0));
    contact += !(result.min_distance > 0.1);
  }
  const double allocations =
      double(vitreo::testing::heap_allocations() - alloc0) / double(tips.size());
  const Stats sb = stats(build), cb = stats(build_cpu), sr = stats(refit), cr = stats(refit_cpu),
              q = stats(times);
  std::printf(
      "  stock FCL %s%s: build cpu p50 %.1f ms (wall %.1f); refit cpu p50 %.1f ms, max %.1f "
      "(wall p50 %.1f); query p50 %.1f us, p99 %.1f us; %.1f allocations per query; %d of %zu "
      "queries report contact (degenerate triangles)\n",
      name, nearest_points ? " (nearest points)" : "", cb.p50, sb.p50, cr.p50, cr.max, sr.p50,
      q.p50, q.p99, allocations, contact, tips.size());
}

}  // namespace

int bench_main(int argc, char** argv) {
  // [REPETITIONS]: a whole number >= 3 (anything else was read as 3 and ran the whole bench).
  int repetitions = 30;
  vitreo::CommandLine cli("vitreo-bench-safety", "The shared safety check's query costs.");
  cli.allow_positional("REPETITIONS", "repetitions of each query set, 3 to 100000 (default 30)", 0,
                       1);
  if (!cli.parse(argc, argv)) return cli.exit_code();
  if (!cli.positional().empty()) {
    const std::string complaint =
        vitreo::NumberRule::whole_number(3.0, 100000.0).check(cli.positional()[0]);
    if (!complaint.empty()) {
      std::fprintf(stderr, "vitreo-bench-safety: REPETITIONS: %s\n", complaint.c_str());
      return 2;
    }
    repetitions = std::stoi(cli.positional()[0]);
  }
  const std::string root = VITREO_SOURCE_DIR;
  const vitreo::SystemConfig config = vitreo::load_system_config(root + "/config/default.yaml");
  const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
  const vitreo::SplineGrid grid = vitreo::world::model_grid(config, robot);
  vitreo::safety::SafetyCheck check(config.procedure, config.supervisor.check, robot);
  std::printf("model: N = %d control points (%d x %d), degree %d, mesh subdivision %d\n",
              grid.size(), grid.num_phi(), grid.num_psi(), grid.degree,
              config.supervisor.check.mesh_subdivision);

  // 1. Model arrival -> mesh ready, on one thread and on two (the default of both
  // supervisor.mesh_threads and planner.threads). CPU time, unlike wall time, leaves out
  // preemption by other processes; on two threads it is the critical path's
  // (vitreo::critical_path_cpu_ms).
  for (const int threads : {1, 2}) {
    check.set_surface_threads(threads);
    for (const auto& [name, sigma, fraction] :
         {std::tuple<const char*, double, double>{"prior-like (sigma 1.2 mm)", 1.2, 0.3},
          std::tuple<const char*, double, double>{"measured-like (sigma 0.02 mm)", 0.02, 0.3}}) {
      const vitreo::RetinaModel model =
          make_model(grid, config.procedure.nominal_globe_radius_mm, sigma, fraction);
      vitreo::retina_model_t msg{};
      model.fill_message(&msg);
      std::vector<double> times, cpu;
      double chord = 0.0;
      for (int r = 0; r < repetitions; ++r) {
        const Clock::time_point t0 = Clock::now();
        const double c0 = vitreo::critical_path_cpu_ms();
        std::string error;
        const auto decoded = vitreo::RetinaModel::from_message(msg, &error);
        check.set_model(*decoded);
        cpu.push_back(vitreo::critical_path_cpu_ms() - c0);
        times.push_back(since_us(t0) * 1e-3);
        chord = check.surface()->max_chord_error_mm();
      }
      const Stats s = stats(times), c = stats(cpu);
      std::printf(
          "model -> bound mesh ready, %s, %d thread%s: wall p50 %.2f ms, p99 %.2f ms, max %.2f "
          "ms; cpu p50 %.2f ms, max %.2f ms (%zu triangles, largest chord bound %.4f mm)\n",
          name, threads, threads == 1 ? "" : "s", s.p50, s.p99, s.max, c.p50, c.max,
          check.surface()->triangles().size(), chord);
    }
  }
  check.set_surface_threads(1);

  // 2a. check_pose on setpoints near the bound (prior-like model, 0.5-2 mm of axial gap).
  {
    const vitreo::RetinaModel model =
        make_model(grid, config.procedure.nominal_globe_radius_mm, 1.2, 0.3);
    check.set_model(model);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> angle(-0.9, 0.2), gap(0.5, 2.0);
    std::vector<vitreo::JointVector> poses;
    while (poses.size() < 20000) {
      const double phi = angle(rng), psi = angle(rng);
      const double z = check.surface()->bound_radius_mm(phi, psi) - 0.25 - gap(rng);
      if (z > config.procedure.trocar_end_depth_mm) poses.push_back({phi, psi, 0.0, z});
    }
    std::vector<double> times;
    int ok = 0;
    for (const auto& q : poses) {
      const Clock::time_point t0 = Clock::now();
      const vitreo::safety::PoseReport r = check.check_pose(q, 0.05);
      times.push_back(since_us(t0));
      ok += r.ok();
    }
    const Stats s = stats(times);
    std::printf(
        "check_pose (margin + lens cone + trocar + limits): p50 %.1f us, p99 %.1f us, max %.1f us "
        "(%d of %zu poses pass)\n",
        s.p50, s.p99, s.max, ok, poses.size());
  }

  // 2b. The supervisor's whole per-state path while streaming, on its own in-memory bus.
  {
    lcm::LCM lcm("memq://");
    const vitreo::AuthKey key = vitreo::AuthKey::from_bytes(std::vector<uint8_t>(32, 9));
    vitreo::SupervisorNode sup(&lcm, config, robot, key);
    const vitreo::RetinaModel model =
        make_model(grid, config.procedure.nominal_globe_radius_mm, 1.2, 0.3);
    vitreo::retina_model_t model_msg{};
    model.fill_message(&model_msg);
    vitreo::robot_state_t state{};
    vitreo::oct_scan_t scan{};
    state.mode = vitreo::robot_state_t::MODE_TRACKING;
    state.joint_position[vitreo::kInsertion] = config.procedure.trocar_end_depth_mm;
    std::vector<uint8_t> buffer(1 << 20);
    int64_t utime = 0, model_seq = 0;
    auto publish = [&](const char* channel, const auto& msg) {
      const int size = msg.getEncodedSize();
      if (static_cast<int>(buffer.size()) < size) buffer.resize(static_cast<size_t>(size));
      msg.encode(buffer.data(), 0, size);
      lcm.publish(channel, buffer.data(), static_cast<unsigned>(size));
    };
    auto drain = [&] {
      while (lcm.handleTimeout(0) > 0) {
      }
    };
    std::vector<double> times;
    auto tick = [&](bool measure) {
      utime += 1000;
      if (utime % 100000 == 1000) {
        model_msg.utime = utime;
        model_msg.seq = model_seq++;
        publish(vitreo::channels::kRetinaModel, model_msg);
        drain();
      }
      scan.utime = utime;
      scan.seq = utime;
      scan.range_mm = 3.7;
      for (int j = 0; j < 4; ++j) scan.joint_position[j] = state.joint_position[j];
      publish(vitreo::channels::kOctScan, scan);
      drain();
      state.utime = utime;
      state.seq = utime;
      if (sup.last_state_utime() >= 0) {
        for (int j = 0; j < 4; ++j)
          state.joint_position[j] = sup.setpoint().position[static_cast<size_t>(j)];
      }
      publish(vitreo::channels::kRobotState, state);
      const Clock::time_point t0 = Clock::now();
      drain();  // ROBOT_STATE -> checks -> signed ROBOT_COMMAND (and its echo on the bus)
      sup.on_clock(utime);
      if (measure) times.push_back(since_us(t0));
    };
    for (int k = 0; k < 300; ++k) tick(false);
    vitreo::operator_command_t start{};
    start.seq = 1;
    start.session_id = sup.session_id();
    start.status_utime = (utime / 100000) * 100000;
    start.command = vitreo::operator_command_t::START;
    vitreo::MessageSigner signer(key);
    signer.sign(&start);
    publish(vitreo::channels::kOperator, start);
    drain();
    vitreo::JointVector from = sup.setpoint().position, to = from;
    to[vitreo::kPhi] -= 0.4;
    to[vitreo::kInsertion] += 6.0;
    vitreo::trajectory_t t{};
    vitreo::waypoints_to_message(vitreo::world::smooth_move(from, to, utime, 30.0), &t);
    t.utime = utime;
    t.seq = 1;
    t.final_segment = true;
    publish(vitreo::channels::kTrajectory, t);
    drain();
    for (int k = 0; k < 20000; ++k) tick(true);
    const Stats s = stats(times);
    std::printf(
        "supervisor per-state path (%s, %lld trajectories accepted, %lld setpoints blocked): "
        "p50 %.1f us, p99 %.1f us, max %.1f us over %zu states\n",
        vitreo::state_name(sup.state()), static_cast<long long>(sup.trajectories_accepted()),
        static_cast<long long>(sup.setpoints_blocked()), s.p50, s.p99, s.max, times.size());
  }
  // 3. The distance engine alone, on tips 0.75-2.25 mm from the prior-like bound mesh, each
  // query capped as check_pose caps it.
  {
    const vitreo::RetinaModel prior =
        make_model(grid, config.procedure.nominal_globe_radius_mm, 1.2, 0.3);
    const vitreo::RetinaModel measured =
        make_model(grid, config.procedure.nominal_globe_radius_mm, 0.02, 0.3);
    const auto sa = check.make_surface(prior);
    const auto sb = check.make_surface(measured);
    const double cap =
        config.procedure.safety_margin_mm + 2.0 + config.procedure.instrument_radius_mm;
    auto make_tips = [&](const vitreo::safety::BoundSurface& s) {
      std::mt19937 rng(5);
      std::uniform_real_distribution<double> angle(-0.9, 0.2), gap(0.5, 2.0);
      std::vector<Eigen::Vector3d> out;
      while (out.size() < 5000) {
        const double phi = angle(rng), psi = angle(rng);
        const double z = s.bound_radius_mm(phi, psi) - 0.25 - gap(rng);
        if (z > config.procedure.trocar_end_depth_mm)
          out.push_back(z * vitreo::direction(phi, psi));
      }
      return out;
    };
    const std::vector<Eigen::Vector3d> tips = make_tips(*sa);
    std::printf("distance engine (%zu tips 0.75-2.25 mm from the prior-like mesh):\n", tips.size());
    {
      // BoundSurface alone (mesh, chord bounds, FCL hierarchy and its fit; no decoding).
      std::vector<double> build;
      vitreo::safety::BoundSurfaceOptions options;
      options.subdivision = config.supervisor.check.mesh_subdivision;
      for (int r = 0; r < repetitions; ++r) {
        const double c0 = vitreo::thread_cpu_ms();
        const vitreo::safety::BoundSurface built(r % 2 == 0 ? measured : prior, check.k_sigma(),
                                                 options);
        build.push_back(vitreo::thread_cpu_ms() - c0);
      }
      std::vector<double> times;
      const long alloc0 = vitreo::testing::heap_allocations();
      for (const auto& p : tips) {
        const Clock::time_point t0 = Clock::now();
        const double d = sa->distance(p, cap).distance_mm;
        times.push_back(since_us(t0));
        if (d < 0.0) std::abort();
      }
      const double allocations =
          double(vitreo::testing::heap_allocations() - alloc0) / double(tips.size());
      const Stats f = stats(build), q = stats(times);
      std::printf(
          "  BoundSurface (FCL RSS hierarchy, own fit): construction cpu p50 %.2f ms, max %.2f; "
          "query p50 %.1f us, p99 %.1f us; %.1f allocations per query\n",
          f.p50, f.max, q.p50, q.p99, allocations);
    }
    stock_fcl<fcl::OBBRSSd>("OBBRSS", *sa, *sb, tips, repetitions, false);
    stock_fcl<fcl::OBBRSSd>("OBBRSS", *sa, *sb, tips, repetitions, true);
    stock_fcl<fcl::RSSd>("RSS", *sa, *sb, tips, repetitions, false);
    stock_fcl<fcl::kIOSd>("kIOS", *sa, *sb, tips, repetitions, false);
  }
  return 0;
}

// A bad configuration or eye file is an error that names it, not an abort.
int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-bench-safety", [&] { return bench_main(argc, argv); });
}
