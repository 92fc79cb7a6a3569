// vitreo-bench-robot-sim: simulated ticks per second of robot_sim in lockstep (one core), for the
// default eye (CPU time of the thread), with the robot moving the tip at the procedure's speed
// along layered rings through the eye on authenticated commands, as the supervisor would. Reports
// the whole node (commands, servo, OCT, truth, coverage, messages) and a breakdown by part.
// Figures: docs/bench-simulator.md.
//
//   build/bin/vitreo-bench-robot-sim [--ticks N] [--eye FILE] [--check-distance N]
// (default 200000 ticks, the default eye; --check-distance compares the tracked truth distance
// with brute force at N points of the route)
#include <lcm/lcm-cpp.hpp>

#include <time.h>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"
#include "vitreo/core/lens_cone.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"

namespace {

// CPU time of this thread, not wall time: the figure should not depend on what else the machine
// is running (a descheduled thread accrues none).
struct Clock {
  using time_point = double;
  static double now() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
  }
};

double seconds_since(Clock::time_point start) { return Clock::now() - start; }

/// The benchmark path, shaped like the procedure's: layers of constant depth (10, 14 and 18 mm)
/// from the entry, each swept as four rings of direction at 1/4 ... 4/4 of the way to its
/// boundary, where the tip is 1.5 mm (radially) from the true retina or meets the lens cone. The
/// tip moves at 5 mm/s along the rings and between them. One joint pose per tick, repeated as
/// needed.
std::vector<vitreo::JointVector> procedure_path(const vitreo::robot_sim::EyeModel& eye,
                                                const vitreo::LensCone& cone, int64_t ticks) {
  constexpr double kSpeedMmS = 5.0, kDt = 1e-3, kGapMm = 1.5;
  constexpr int kAzimuths = 72;
  std::vector<vitreo::JointVector> out;
  vitreo::JointVector here{0.0, 0.0, 0.0, 3.5};
  auto move_to = [&](const vitreo::JointVector& to) {  // straight in joint space at 5 mm/s
    const double z = std::max(here[3], to[3]);
    const double length =
        std::hypot(z * std::hypot(to[0] - here[0], to[1] - here[1]), to[3] - here[3]);
    const int steps = std::max(1, static_cast<int>(length / (kSpeedMmS * kDt)));
    for (int i = 1; i <= steps; ++i) {
      vitreo::JointVector q{};
      for (size_t j = 0; j < q.size(); ++j) q[j] = here[j] + (to[j] - here[j]) * i / steps;
      out.push_back(q);
    }
    here = to;
  };
  while (static_cast<int64_t>(out.size()) < ticks) {
    for (double depth : {10.0, 14.0, 18.0}) {
      std::array<double, kAzimuths> boundary{};
      for (int k = 0; k < kAzimuths; ++k) {
        const double a = 2.0 * M_PI * k / kAzimuths;
        auto inside = [&](double rho) {
          const Eigen::Vector3d d = vitreo::direction(rho * std::cos(a), rho * std::sin(a));
          const std::optional<double> r = eye.retina_range_mm(rho * std::cos(a), rho * std::sin(a));
          return r && *r - depth >= kGapMm && !cone.blocks(d);
        };
        double lo = 0.0, hi = 1.3;
        for (int i = 0; i < 40; ++i) (inside(0.5 * (lo + hi)) ? lo : hi) = 0.5 * (lo + hi);
        boundary[static_cast<size_t>(k)] = lo;
      }
      for (double fraction : {0.25, 0.5, 0.75, 1.0}) {
        auto ring = [&](double a) {
          const double t = a / (2.0 * M_PI) * kAzimuths;
          const int k = static_cast<int>(std::floor(t));
          const double w = t - k;
          const double rho = fraction * ((1.0 - w) * boundary[static_cast<size_t>(k % kAzimuths)] +
                                         w * boundary[static_cast<size_t>((k + 1) % kAzimuths)]);
          return vitreo::JointVector{rho * std::cos(a), rho * std::sin(a), 0.0, depth};
        };
        // Between layers and rings: back to the layer's centre line first, then out.
        move_to({0.0, 0.0, 0.0, here[3]});
        move_to({0.0, 0.0, 0.0, depth});
        move_to(ring(0.0));
        for (double a = 0.0; a < 2.0 * M_PI;) {
          const vitreo::JointVector q = ring(a);
          double step = 1e-3;  // in azimuth, scaled so that the tip moves 5 um per tick
          const vitreo::JointVector probe = ring(a + step);
          const double moved = depth * std::hypot(probe[0] - q[0], probe[1] - q[1]);
          if (moved > 1e-12) step *= kSpeedMmS * kDt / moved;
          a += step;
          out.push_back(ring(std::min(a, 2.0 * M_PI)));
          here = out.back();
        }
      }
    }
  }
  out.resize(static_cast<size_t>(ticks));
  return out;
}

/// Brute-force distance from p (eye frame) to the retina: the best of 20,000 directions spread
/// over the sphere, refined by shrinking grids around the best five.
double brute_force_distance(const vitreo::robot_sim::RetinaShape& retina, const Eigen::Vector3d& p,
                            double pulse) {
  constexpr int kSamples = 20000;
  std::vector<std::pair<double, Eigen::Vector3d>> best;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < kSamples; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / kSamples, r = std::sqrt(1.0 - z * z);
    const Eigen::Vector3d u(r * std::cos(golden * i), r * std::sin(golden * i), z);
    best.emplace_back((retina.surface_point(u, pulse) - p).norm(), u);
  }
  std::partial_sort(best.begin(), best.begin() + 5, best.end(),
                    [](const auto& a, const auto& b) { return a.first < b.first; });
  double answer = best.front().first;
  for (int k = 0; k < 5; ++k) {
    Eigen::Vector3d centre = best[static_cast<size_t>(k)].second;
    const Eigen::Vector3d e1 = centre.unitOrthogonal(), e2 = centre.cross(e1);
    double half = 0.03;  // rad: twice the sample spacing
    for (int level = 0; level < 5; ++level) {
      constexpr int kSide = 40;
      Eigen::Vector3d best_dir = centre;
      for (int i = 0; i <= kSide; ++i) {
        for (int j = 0; j <= kSide; ++j) {
          const Eigen::Vector3d u = (centre + (-half + 2.0 * half * i / kSide) * e1 +
                                     (-half + 2.0 * half * j / kSide) * e2)
                                        .normalized();
          const double d = (retina.surface_point(u, pulse) - p).norm();
          if (d < answer) {
            answer = d;
            best_dir = u;
          }
        }
      }
      centre = best_dir;
      half *= 4.0 / kSide;
    }
  }
  return answer;
}

}  // namespace

int bench_main(int argc, char** argv) {
  vitreo::CommandLine cli("vitreo-bench-robot-sim",
                          "Simulated ticks per second of robot_sim in lockstep, by part.");
  cli.option("ticks", "simulated ticks", "200000");
  cli.option("eye", "eye preset file (default: the configuration's)", "");
  cli.option("check-distance",
             "compare the tracked truth distance with brute force at N points (0: no)", "0");
  cli.check_number("ticks", vitreo::NumberRule::whole_number(1.0, 1e8));
  cli.check_number("check-distance", vitreo::NumberRule::whole_number(0.0, 1e8));
  if (!cli.parse(argc, argv)) return cli.exit_code();
  const int64_t ticks = cli.get_whole("ticks"), check_deep = cli.get_whole("check-distance");
  const std::string eye_file = cli.get("eye");
  vitreo::SystemConfig config =
      vitreo::load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  if (!eye_file.empty()) config.robot_sim.eye_file = eye_file;
  const vitreo::RobotModel robot = vitreo::RobotModel::load(config.robot_urdf);
  const std::vector<uint8_t> key_bytes(32, 7);
  lcm::LCM lcm("memq://");

  const Clock::time_point build_start = Clock::now();
  vitreo::RobotSimNode sim(&lcm, config, robot, vitreo::AuthKey::from_bytes(key_bytes), 0.0);
  const double build_s = seconds_since(build_start);

  const vitreo::LensCone cone(config.procedure.lens, config.procedure.instrument_radius_mm);
  const std::vector<vitreo::JointVector> route = procedure_path(sim.eye(), cone, ticks);
  auto path = [&](double t, vitreo::JointVector* velocity) {
    const auto k = std::min(static_cast<size_t>(std::llround(t * 1000.0)), route.size() - 1);
    const size_t next = std::min(k + 1, route.size() - 1);
    if (velocity) {
      for (size_t j = 0; j < velocity->size(); ++j)
        (*velocity)[j] = (route[next][j] - route[k][j]) * 1000.0;
    }
    return route[k];
  };
  // Commands are signed ahead of time: signing is the supervisor's work, not the robot's.
  vitreo::MessageSigner signer(vitreo::AuthKey::from_bytes(key_bytes));
  std::vector<std::vector<uint8_t>> commands(static_cast<size_t>(ticks));
  const int64_t period_us = 1000;
  for (int64_t k = 0; k < ticks; ++k) {
    vitreo::robot_command_t cmd{};
    cmd.utime = k * period_us;
    cmd.seq = k;
    cmd.state_seq = k - 1;
    cmd.mode = vitreo::robot_command_t::MODE_TRACK;
    vitreo::JointVector v{};
    const vitreo::JointVector q = path(static_cast<double>(cmd.utime) * 1e-6, &v);
    for (int j = 0; j < vitreo::kNumJoints; ++j) {
      cmd.joint_position[j] = q[static_cast<size_t>(j)];
      cmd.joint_velocity[j] = v[static_cast<size_t>(j)];
    }
    signer.sign(&cmd);
    std::vector<uint8_t>& bytes = commands[static_cast<size_t>(k)];
    bytes.resize(static_cast<size_t>(cmd.getEncodedSize()));
    cmd.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  }
  // Move to the start of the path first (not timed).
  {
    vitreo::robot_command_t cmd{};
    for (int k = 0; k < 3000; ++k) {
      cmd.utime = sim.utime();
      cmd.seq = -100000 + k;
      cmd.mode = vitreo::robot_command_t::MODE_TRACK;
      const vitreo::JointVector q = path(0.0, nullptr);
      for (int j = 0; j < vitreo::kNumJoints; ++j) {
        cmd.joint_position[j] = q[static_cast<size_t>(j)];
        cmd.joint_velocity[j] = 0.0;
      }
      signer.sign(&cmd);
      lcm.publish(vitreo::channels::kRobotCommand, &cmd);
      while (lcm.handleTimeout(0) > 0) {
      }
      sim.tick();
    }
  }
  const int64_t offset = sim.utime();
  for (int64_t k = 0; k < ticks; ++k) {  // re-time the commands after the approach
    vitreo::robot_command_t cmd{};
    std::vector<uint8_t>& bytes = commands[static_cast<size_t>(k)];
    cmd.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
    cmd.utime += offset;
    signer.sign(&cmd);
    cmd.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  }

  const Clock::time_point start = Clock::now();
  for (int64_t k = 0; k < ticks; ++k) {
    const std::vector<uint8_t>& bytes = commands[static_cast<size_t>(k)];
    lcm.publish(vitreo::channels::kRobotCommand, bytes.data(), static_cast<unsigned>(bytes.size()));
    while (lcm.handleTimeout(0) > 0) {
    }
    sim.tick();
  }
  const double node_s = seconds_since(start);
  const std::string summary = sim.finish_summary();

  // Breakdown: the same motion, part by part, outside the node.
  const vitreo::robot_sim::EyeModel& eye = sim.eye();
  vitreo::robot_sim::TruthMonitor truth(eye, config.procedure, config.robot_sim.truth_voxel_mm);
  vitreo::robot_sim::OctSensor oct(config.robot_sim, config.seed);
  vitreo::robot_sim::EyeMotion motion(config.robot_sim.disturbances, eye.preset().patient_movement,
                                      config.seed);
  std::vector<vitreo::JointVector> qs(static_cast<size_t>(ticks));
  for (int64_t k = 0; k < ticks; ++k) qs[static_cast<size_t>(k)] = route[static_cast<size_t>(k)];
  double sink = 0.0;
  Clock::time_point t0 = Clock::now();
  for (int64_t k = 0; k < ticks; ++k)
    sink += robot.tip_pose(qs[static_cast<size_t>(k)]).translation().x();
  const double fk_s = seconds_since(t0);
  t0 = Clock::now();
  for (int64_t k = 0; k < ticks; ++k) {
    const Eigen::Isometry3d tip = robot.tip_pose(qs[static_cast<size_t>(k)]);
    sink += truth
                .update(tip.translation(), tip.linear().col(2), qs[static_cast<size_t>(k)][3],
                        motion.pose_at(k * 1000))
                .tip_retina_mm;
  }
  const double truth_s = seconds_since(t0);
  t0 = Clock::now();
  const int64_t scans = ticks * 7 / 10;
  for (int64_t k = 0; k < scans; ++k) {
    const Eigen::Isometry3d o = robot.oct_pose(qs[static_cast<size_t>(k * 10 / 7)]);
    sink += oct.scan(eye, o.translation(), o.linear().col(2), motion.pose_at(k * 1429)).distance_mm;
  }
  const double oct_s = seconds_since(t0);
  // Command authentication (HMAC-SHA256 of each command), as the node does on every command.
  t0 = Clock::now();
  int64_t verified = 0;
  for (int64_t k = 0; k < ticks; ++k) {
    vitreo::robot_command_t cmd{};
    const std::vector<uint8_t>& bytes = commands[static_cast<size_t>(k)];
    cmd.decode(bytes.data(), 0, static_cast<int>(bytes.size()));
    verified += signer.verify(cmd);
  }
  const double hmac_s = seconds_since(t0);
  // The in-memory LCM transport alone: the same messages published and dispatched, no simulator.
  lcm::LCM bus("memq://");
  vitreo::robot_state_t state{};
  vitreo::sim_truth_t truth_msg{};
  vitreo::oct_scan_t scan{};
  t0 = Clock::now();
  for (int64_t k = 0; k < ticks; ++k) {
    const std::vector<uint8_t>& bytes = commands[static_cast<size_t>(k)];
    bus.publish(vitreo::channels::kRobotCommand, bytes.data(), static_cast<unsigned>(bytes.size()));
    while (bus.handleTimeout(0) > 0) {
    }
    bus.publish(vitreo::channels::kRobotState, &state);
    bus.publish(vitreo::channels::kSimTruth, &truth_msg);
    if (k % 10 < 7) bus.publish(vitreo::channels::kOctScan, &scan);
  }
  while (bus.handleTimeout(0) > 0) {
  }
  const double transport_s = seconds_since(t0);

  const double per_tick_us = 1e6 * node_s / static_cast<double>(ticks);
  std::cout << std::fixed << std::setprecision(2);
  std::cout << "eye " << eye.name() << ", " << ticks << " ticks (" << ticks / 1000.0
            << " s of robot time), start-up " << build_s << " s\n";
  std::cout << "whole node (commands, servo, OCT, truth, coverage, messages): "
            << std::setprecision(0) << ticks / node_s << " ticks/s, " << std::setprecision(2)
            << per_tick_us << " us/tick, " << std::setprecision(0) << 1000.0 / per_tick_us
            << "x real time\n";
  std::cout << std::setprecision(3) << "  forward kinematics   " << 1e6 * fk_s / ticks
            << " us/tick\n";
  std::cout << "  truth (distances, lens, coverage) " << 1e6 * truth_s / ticks << " us/tick\n";
  std::cout << "  OCT A-scan           " << 1e6 * oct_s / scans << " us/scan, "
            << 1e6 * oct_s / ticks << " us/tick at 700 Hz\n";
  std::cout << "  command HMAC check   " << 1e6 * hmac_s / ticks << " us/tick (" << verified
            << " verified)\n";
  std::cout << "  LCM memq transport   " << 1e6 * transport_s / ticks << " us/tick\n";
  const double own_us = per_tick_us - 1e6 * transport_s / ticks;
  std::cout << std::setprecision(0) << "simulator without the LCM transport: " << 1e6 / own_us
            << " ticks/s (" << std::setprecision(2) << own_us << " us/tick)\n";
  const double sim_us = own_us - 1e6 * hmac_s / ticks;
  std::cout << std::setprecision(0)
            << "robot + OCT + truth + coverage (no transport, no HMAC): " << 1e6 / sim_us
            << " ticks/s (" << std::setprecision(2) << sim_us << " us/tick)\n";
  std::cout << "cleared " << 100.0 * sim.truth().coverage().cleared_fraction() << " % of "
            << sim.truth().coverage().working_volume_mm3() << " mm^3 (checksum " << sink << ")\n";
  std::cout << summary;

  // Accuracy of the tracked truth distance along the route against brute force, at
  // --check-distance N ticks spread over it, binned by distance from the retina.
  if (check_deep > 0) {
    vitreo::robot_sim::TruthMonitor tracked(eye, config.procedure, 1.0);
    const int64_t every = std::max<int64_t>(1, ticks / check_deep);
    constexpr int kBins = 6;  // [0, 1), [1, 2), [2, 3.5), [3.5, 6), [6, 10), [10, inf) mm
    const double edges[kBins] = {1.0, 2.0, 3.5, 6.0, 10.0, 1e9};
    int64_t count[kBins] = {}, over[kBins] = {};
    double worst[kBins] = {}, below[kBins] = {};
    for (int64_t k = 0; k < ticks; ++k) {
      const vitreo::JointVector& q = qs[static_cast<size_t>(k)];
      const Eigen::Isometry3d tip = robot.tip_pose(q);
      const vitreo::robot_sim::EyePose pose = motion.pose_at(k * 1000);
      const double ours =
          tracked.update(tip.translation(), tip.linear().col(2), q[3], pose).tip_retina_mm +
          config.procedure.instrument_radius_mm;
      if (k % every != 0) continue;
      const double brute =
          brute_force_distance(eye.retina(), eye.to_eye(tip.translation(), pose), pose.pulse_mm);
      int bin = 0;
      while (brute >= edges[bin]) ++bin;
      ++count[bin];
      worst[bin] = std::max(worst[bin], ours - brute);
      below[bin] = std::max(below[bin], brute - ours);
      over[bin] += ours > brute + 1e-9;
    }
    std::cout << std::setprecision(6) << "truth distance vs brute force along the route:\n";
    const char* names[kBins] = {"0-1", "1-2", "2-3.5", "3.5-6", "6-10", "10+"};
    for (int b = 0; b < kBins; ++b) {
      if (count[b] == 0) continue;
      std::cout << "  " << names[b] << " mm: " << count[b] << " points, " << over[b]
                << " larger than brute force (worst by " << worst[b] << " mm), at most " << below[b]
                << " mm below it\n";
    }
  }
  return 0;
}

// A bad configuration or eye file is an error that names it, not an abort.
int main(int argc, char** argv) {
  return vitreo::guarded_main("vitreo-bench-robot-sim", [&] { return bench_main(argc, argv); });
}
