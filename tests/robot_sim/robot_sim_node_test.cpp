// The simulator node on the in-memory bus: command acceptance (authentication, replay, staleness,
// limits, the emergency-stop latch), the watchdog, HOLD within a tick, A-scans at their exact
// times with the pose at that time, determinism, truth, missed periods, and no allocation in
// tick().
#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <map>
#include <string>

#include "../support/heap_counter.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/config.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/system_config.hpp"
#include "vitreo/robot_sim/robot_sim_node.hpp"

namespace vitreo {
namespace {

using robot_sim::EyePose;

const std::vector<uint8_t> kKey(32, 0x5a);

class SimNode : public ::testing::Test {
 protected:
  void build(uint64_t seed, bool disturbances) {
    config_ = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    config_.seed = seed;
    if (!disturbances) config_.robot_sim.disturbances = DisturbanceConfig::none();
    config_.robot_sim.truth_voxel_mm = 0.5;
    robot_ = std::make_unique<RobotModel>(RobotModel::load(config_.robot_urdf));
    drain();  // whatever an earlier simulator left on the bus
    if (subscription_) lcm_.unsubscribe(subscription_);
    sim_ = std::make_unique<RobotSimNode>(&lcm_, config_, *robot_, AuthKey::from_bytes(kKey), 0.0);
    subscription_ = lcm_.subscribe(".*", &SimNode::on_message, this);
  }
  void SetUp() override { build(1, false); }

  void on_message(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
    ++messages_;
    const auto* bytes = static_cast<const uint8_t*>(buffer->data);
    uint64_t& h = hashes_[channel];
    if (h == 0) h = 1469598103934665603ULL;
    for (uint32_t i = 0; i < buffer->data_size; ++i) h = (h ^ bytes[i]) * 1099511628211ULL;
    if (channel == channels::kRobotState) {
      vitreo::robot_state_t s{};
      if (decode_checked(buffer->data, buffer->data_size, &s) == Reason::kNone)
        states_.push_back(s);
    } else if (channel == channels::kOctScan) {
      vitreo::oct_scan_t s{};
      if (decode_checked(buffer->data, buffer->data_size, &s) == Reason::kNone) scans_.push_back(s);
    } else if (channel == channels::kSimTruth) {
      decode_checked(buffer->data, buffer->data_size, &truth_);
    } else if (channel == channels::kRobotStatus) {
      decode_checked(buffer->data, buffer->data_size, &status_);
    }
  }
  void drain() {
    while (lcm_.handleTimeout(0) > 0) {
    }
  }
  vitreo::robot_command_t command(int8_t mode, const JointVector& q = {},
                                  const JointVector& v = {}) {
    vitreo::robot_command_t cmd{};
    cmd.utime = sim_->utime();
    cmd.seq = next_seq_++;
    cmd.state_seq = static_cast<int64_t>(states_.size()) - 1;
    cmd.mode = mode;
    for (int j = 0; j < kNumJoints; ++j) {
      cmd.joint_position[j] = q[static_cast<size_t>(j)];
      cmd.joint_velocity[j] = v[static_cast<size_t>(j)];
    }
    return cmd;
  }
  void send(vitreo::robot_command_t cmd, bool sign = true) {
    if (sign) signer_.sign(&cmd);
    lcm_.publish(channels::kRobotCommand, &cmd);
    drain();
  }
  void track(const JointVector& q, const JointVector& v = {}) {
    send(command(vitreo::robot_command_t::MODE_TRACK, q, v));
  }
  void ticks(int n) {
    for (int i = 0; i < n; ++i) {
      drain();
      sim_->tick();
    }
    drain();
  }
  /// Streams TRACK commands toward q for n ticks.
  void track_for(const JointVector& q, int n) {
    for (int i = 0; i < n; ++i) {
      track(q);
      sim_->tick();
    }
    drain();
  }
  const NodeIo& io() const { return sim_->io(); }

  SystemConfig config_;
  lcm::LCM lcm_{"memq://"};
  std::unique_ptr<RobotModel> robot_;
  std::unique_ptr<RobotSimNode> sim_;
  lcm::Subscription* subscription_ = nullptr;
  MessageSigner signer_{AuthKey::from_bytes(kKey)};
  int64_t next_seq_ = 0;
  std::map<std::string, uint64_t> hashes_;
  int64_t messages_ = 0;
  std::vector<vitreo::robot_state_t> states_;
  std::vector<vitreo::oct_scan_t> scans_;
  vitreo::sim_truth_t truth_{};
  vitreo::robot_status_t status_{};
};

const JointVector kWork{0.1, -0.05, 0.0, 8.0};

// A URDF whose tip is off the insertion axis (here the insertion joint moved 1 mm sideways)
// loads, but the simulator's trocar assumes the shaft through the entry point: it is refused,
// naming the file, as the supervisor's safety check refuses it. The simulator ran it, its tip
// 1.7 mm inside the retina at start.
TEST_F(SimNode, ARobotThatIsNotAnRcmRobotIsRefused) {
  std::ifstream in(config_.robot_urdf);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string from = "<child link=\"instrument\"/>\n    <origin xyz=\"0 0 0\"";
  const size_t at = text.find(from);
  ASSERT_NE(at, std::string::npos);
  text.replace(at, from.size(), "<child link=\"instrument\"/>\n    <origin xyz=\"0.001 0 0\"");
  const std::string path = ::testing::TempDir() + "not_rcm_" + std::to_string(::getpid()) + ".urdf";
  std::ofstream(path) << text;
  const RobotModel off_axis = RobotModel::load(path);
  try {
    RobotSimNode refused(&lcm_, config_, off_axis, AuthKey::from_bytes(kKey), 0.0);
    ADD_FAILURE() << "a robot off the RCM was simulated";
  } catch (const config::Error& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": the tool tip is not on the insertion axis"),
              std::string::npos)
        << e.what();
  }
  std::remove(path.c_str());
}

TEST_F(SimNode, ForgedCommandLatchesAnEmergencyStopThatOnlyAnAuthenticResetReleases) {
  ticks(10);
  track_for(kWork, 500);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_TRACKING);
  vitreo::robot_command_t forged =
      command(vitreo::robot_command_t::MODE_TRACK, {0.3, 0.3, 0.0, 15.0});
  signer_.sign(&forged);
  forged.joint_position[3] = 20.0;  // altered after signing
  send(forged, false);
  EXPECT_EQ(io().health().rejected(Reason::kAuth), 1);
  ticks(1);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_ESTOP);
  ticks(500);
  const JointVector stopped = sim_->joint_position();
  // Valid TRACK and HOLD are accepted but not executed while latched; a forged RESET is refused.
  track_for({0.0, 0.0, 0.0, 12.0}, 100);
  send(command(vitreo::robot_command_t::MODE_RESET), false);
  ticks(100);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_ESTOP);
  EXPECT_EQ(sim_->joint_position(), stopped);
  EXPECT_EQ(io().health().rejected(Reason::kAuth), 2);
  send(command(vitreo::robot_command_t::MODE_RESET));
  ticks(1);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_HOLD);
  track_for({0.0, 0.0, 0.0, 12.0}, 2000);
  EXPECT_NEAR(sim_->joint_position()[kInsertion], 12.0, 1e-6);
  EXPECT_EQ(sim_->estop_latches(), 1);
  ticks(100);  // a status went out
  EXPECT_EQ(status_.health.rejected_auth, 2);
  EXPECT_EQ(status_.estop_latches, 1);
}

TEST_F(SimNode, ReplayedReorderedStaleAndFutureCommandsAreRejectedAndCounted) {
  ticks(10);
  track_for(kWork, 100);
  const vitreo::robot_command_t latest = command(vitreo::robot_command_t::MODE_TRACK, kWork);
  send(latest);
  vitreo::robot_command_t replay = latest;
  send(replay, false);  // already signed: the same bytes again
  vitreo::robot_command_t reordered =
      command(vitreo::robot_command_t::MODE_TRACK, {0.5, 0.5, 0.0, 20.0});
  reordered.seq = latest.seq - 5;
  send(reordered);
  EXPECT_EQ(io().health().rejected(Reason::kOutOfOrder), 2);
  vitreo::robot_command_t stale =
      command(vitreo::robot_command_t::MODE_TRACK, {0.5, 0.5, 0.0, 20.0});
  stale.utime = sim_->utime() - static_cast<int64_t>(config_.robot_sim.command_timeout_s * 1e6) - 1;
  send(stale);
  vitreo::robot_command_t future =
      command(vitreo::robot_command_t::MODE_TRACK, {0.5, 0.5, 0.0, 20.0});
  future.utime = sim_->utime() + 1000;
  send(future);
  // Signed, and stamped so early that its age overflowed to a negative one: it was taken.
  vitreo::robot_command_t ancient =
      command(vitreo::robot_command_t::MODE_TRACK, {0.5, 0.5, 0.0, 20.0});
  ancient.utime = INT64_MIN + 5000;
  send(ancient);
  EXPECT_EQ(io().health().rejected(Reason::kStale), 3);
  ticks(30);  // none of them was executed: still on the way to the working pose
  for (int j = 0; j < 2; ++j) {
    EXPECT_LT(std::abs(sim_->joint_position()[static_cast<size_t>(j)]), 0.2);
  }
}

TEST_F(SimNode, SetpointsOutsideTheUrdfLimitsAreRejectedNeverExecuted) {
  ticks(10);
  track_for(kWork, 800);
  const JointVector before = sim_->joint_position();
  const double phi_max = robot_->limits(kPhi).upper;
  track({phi_max + 0.01, 0.0, 0.0, 8.0});
  track({0.0, 0.0, 0.0, robot_->limits(kInsertion).upper + 0.1});
  track(kWork, {robot_->limits(kPsi).velocity * 1.01, 0.0, 0.0, 0.0});
  vitreo::robot_command_t unknown = command(7, kWork);
  send(unknown);
  EXPECT_EQ(io().health().rejected(Reason::kInvalid), 4);
  ticks(1);
  for (size_t j = 0; j < before.size(); ++j) {
    EXPECT_NEAR(sim_->joint_position()[j], before[j], 1e-6);
  }
}

TEST_F(SimNode, WithoutFreshCommandsTheRobotHoldsByItself) {
  ticks(10);
  track_for({0.0, 0.0, 0.0, 20.0}, 300);  // moving at the insertion speed limit
  ASSERT_GT(sim_->joint_velocity()[kInsertion], 5.0);
  const int timeout_ticks = static_cast<int>(config_.robot_sim.command_timeout_s * 1000.0);
  ticks(timeout_ticks);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_TRACKING);
  ticks(2);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_HOLD);
  EXPECT_EQ(sim_->watchdog_holds(), 1);
  ticks(500);
  EXPECT_EQ(sim_->joint_velocity(), JointVector{});
}

TEST_F(SimNode, TheWatchdogCountsFromTheCommandsStampNotFromItsArrival) {
  // A command that arrives 40 ms after its stamp (within command_timeout_s, so accepted) buys
  // the robot only what is left of the timeout: the supervisor's stop reach assumes a coast
  // of command_timeout_s from the setpoint's time, not from when the command got through.
  ticks(10);
  track_for({0.0, 0.0, 0.0, 20.0}, 300);
  const int timeout_ticks = static_cast<int>(config_.robot_sim.command_timeout_s * 1000.0);
  const int late_ticks = 40;
  ASSERT_LT(late_ticks, timeout_ticks);
  vitreo::robot_command_t late = command(vitreo::robot_command_t::MODE_TRACK, {0, 0, 0, 20.0});
  ticks(late_ticks);
  send(late);
  ASSERT_EQ(sim_->commands_accepted(), 301);
  ticks(timeout_ticks - late_ticks);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_TRACKING);
  ticks(2);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_HOLD);
  EXPECT_EQ(sim_->watchdog_holds(), 1);
}

TEST_F(SimNode, HoldAndEstopTakeEffectWithinOneTick) {
  for (int8_t mode : {+vitreo::robot_command_t::MODE_HOLD, +vitreo::robot_command_t::MODE_ESTOP}) {
    ticks(10);
    track_for({0.0, 0.0, 0.0, 3.6}, 3000);  // settled
    track_for({0.0, 0.0, 0.0, 22.0}, 300);
    const double v = sim_->joint_velocity()[kInsertion];
    ASSERT_GT(v, 5.0);
    send(command(mode));
    ticks(1);
    const double a = robot_->limits(kInsertion).acceleration;
    EXPECT_NEAR(sim_->joint_velocity()[kInsertion], std::max(0.0, v - a * 1e-3), 1e-9);
    ticks(1000);
    EXPECT_EQ(sim_->joint_velocity()[kInsertion], 0.0);
    send(command(vitreo::robot_command_t::MODE_RESET));
  }
}

TEST_F(SimNode, ScansCarryTheirExactTimeAndThePoseAtThatTime) {
  ticks(10);
  states_.clear();
  scans_.clear();
  // Accelerating motion, so that the pose within a tick is not linear.
  for (int i = 0; i < 300; ++i) {
    const double t = sim_->utime() * 1e-6;
    track({0.2 * std::sin(3.0 * t), 0.15 * std::cos(2.0 * t), 0.0, 6.0 + 4.0 * std::sin(t)},
          {0.6 * std::cos(3.0 * t), -0.3 * std::sin(2.0 * t), 0.0, 4.0 * std::cos(t)});
    sim_->tick();
  }
  drain();
  ASSERT_GT(scans_.size(), 150u);
  int off_tick = 0;
  size_t between_states = 0;
  for (const vitreo::oct_scan_t& scan : scans_) {
    EXPECT_EQ(scan.utime, std::llround((scan.seq + 1) * 1e6 / 700.0));
    off_tick += scan.utime % 1000 != 0;
    // The states at the two ticks around the scan: constant acceleration in between.
    const vitreo::robot_state_t* before = nullptr;
    const vitreo::robot_state_t* after = nullptr;
    for (size_t i = 1; i < states_.size(); ++i) {
      if (states_[i - 1].utime < scan.utime && scan.utime <= states_[i].utime) {
        before = &states_[i - 1];
        after = &states_[i];
      }
    }
    if (!before) continue;
    ++between_states;
    const double dt = (after->utime - before->utime) * 1e-6,
                 s = (scan.utime - before->utime) * 1e-6;
    JointVector q{};
    for (int j = 0; j < kNumJoints; ++j) {
      const double a = (after->joint_velocity[j] - before->joint_velocity[j]) / dt;
      q[static_cast<size_t>(j)] =
          before->joint_position[j] + before->joint_velocity[j] * s + 0.5 * a * s * s;
      EXPECT_NEAR(scan.joint_position[j], q[static_cast<size_t>(j)], 1e-12);
    }
    const Eigen::Isometry3d oct = robot_->oct_pose(q);
    const std::optional<double> truth =
        sim_->eye().ray_cast_mm(oct.translation(), oct.linear().col(2), 3.7);
    EXPECT_EQ(scan.in_range, truth.has_value());
    if (truth) {
      EXPECT_NEAR(scan.distance_mm, *truth, 1e-9);
    }
  }
  EXPECT_GT(off_tick, 100);  // 700 Hz scans fall between 1 kHz ticks
  EXPECT_GE(between_states + 2, scans_.size()) << "scans with no state on either side";
}

TEST_F(SimNode, TruthIsTheEyeModelsAtEveryTick) {
  ticks(10);
  // Each tick's SIM_TRUTH, while the tip moves in (the first 300 ticks) and at rest.
  int compared = 0;
  for (int i = 0; i < 1500; ++i) {
    track(kWork);
    sim_->tick();
    drain();
    if (truth_.utime != sim_->utime()) continue;
    const Eigen::Vector3d tip = robot_->tip_position(sim_->joint_position());
    ASSERT_NEAR(truth_.tip_retina_distance_mm,
                sim_->eye().retina_distance_mm(tip) - config_.procedure.instrument_radius_mm, 1e-9)
        << "tick " << i;
    ++compared;
  }
  EXPECT_EQ(compared, 1500);
  EXPECT_FALSE(truth_.tip_in_trocar);
  EXPECT_GT(truth_.cleared_fraction, 0.0);
  EXPECT_GT(truth_.working_volume_mm3, 1000.0);
  track_for({0.0, 0.0, 0.0, 1.0}, 3000);  // back into the cannula
  EXPECT_TRUE(truth_.tip_in_trocar);
  const std::string summary = sim_->finish_summary();
  EXPECT_NE(summary.find("closest tip-retina"), std::string::npos);
  EXPECT_NE(summary.find("cleared vitreous"), std::string::npos);
}

TEST_F(SimNode, PulseSeenInTheTruthHasTheConfiguredDeviation) {
  sim_.reset();
  build(3, true);
  double sum = 0.0, square = 0.0;
  constexpr int kTicks = 100000;  // 100 s: 120 heartbeats, 25 breaths
  for (int i = 0; i < kTicks; ++i) {
    sim_->tick();
    drain();
    sum += truth_.retina_pulse_mm;
    square += truth_.retina_pulse_mm * truth_.retina_pulse_mm;
  }
  const double mean = sum / kTicks, sd = std::sqrt(square / kTicks - mean * mean);
  const double expected = std::hypot(config_.robot_sim.disturbances.heartbeat_sd_mm,
                                     config_.robot_sim.disturbances.breathing_sd_mm);
  EXPECT_NEAR(sd, expected, 0.05 * expected);
}

TEST_F(SimNode, SameSeedSameBytesAndAnotherSeedOthers) {
  auto run = [&](uint64_t seed) {
    sim_.reset();
    hashes_.clear();
    next_seq_ = 0;
    states_.clear();
    build(seed, true);
    ticks(10);
    for (int i = 0; i < 1500; ++i) {
      const double t = sim_->utime() * 1e-6;
      track({0.2 * std::sin(t), 0.1, 0.0, 6.0 + 2.0 * t});
      sim_->tick();
    }
    drain();
    return hashes_;
  };
  const auto a = run(5), b = run(5), c = run(6);
  EXPECT_EQ(a, b);
  EXPECT_NE(a.at(channels::kOctScan), c.at(channels::kOctScan));
  EXPECT_EQ(a.at(channels::kRobotState), c.at(channels::kRobotState));  // commands decide motion
}

// A stall of the real-time loop: its missed periods must move the robot as ticks would (or
// robot time pauses, and every later state looks late to the supervisor), with nothing published
// for them and their A-scans never taken. The oracle is the same run ticked through the stall.
TEST_F(SimNode, MissedPeriodsMoveTheRobotAsTicksWouldAndPublishNothing) {
  struct Scan {
    int64_t utime;
    int64_t seq;
    bool in_range;
    double distance_mm;
  };
  struct Outcome {
    int64_t utime;
    JointVector q;
    int8_t mode;
    int64_t watchdog_holds;
    double last_tip_retina_mm;  // the truth's newest sample, at the stall's end
    double min_tip_retina_mm;
    double cleared_fraction;
    int64_t messages_in_stall;  // on every channel
    std::vector<Scan> scans_after;
  };
  auto run = [&](int stall_periods, bool ticked) {
    sim_.reset();
    scans_.clear();
    next_seq_ = 0;
    build(4, true);  // the eye moves, and the OCT has noise, dropouts and spurious readings
    ticks(10);
    track_for({0.0, 0.0, 0.0, 20.0}, 400);  // moving fast, then no command during the stall
    Outcome o{};
    const int64_t before = messages_;
    if (ticked) {
      ticks(stall_periods);
    } else {
      sim_->run_missed_periods(stall_periods);
      drain();
    }
    o.messages_in_stall = messages_ - before;
    o.utime = sim_->utime();
    o.q = sim_->joint_position();
    o.mode = sim_->mode();
    o.watchdog_holds = sim_->watchdog_holds();
    o.last_tip_retina_mm = sim_->truth().last().tip_retina_mm;
    const size_t scans_before = scans_.size();
    ticks(200);  // 0.2 s of scans after the stall, read with the same draws
    for (size_t i = scans_before; i < scans_.size(); ++i) {
      o.scans_after.push_back(
          {scans_[i].utime, scans_[i].seq, scans_[i].in_range != 0, scans_[i].distance_mm});
    }
    sim_->finish_summary();  // sweeps the coverage still buffered
    o.min_tip_retina_mm = sim_->truth().min_tip_retina_mm();
    o.cleared_fraction = sim_->truth().coverage().cleared_fraction();
    return o;
  };
  for (int stall : {19, 80}) {  // within command_timeout_s (50 ms), and beyond it
    const Outcome ticked = run(stall, true), missed = run(stall, false);
    const int64_t scans_missed = sim_->scans_missed();
    EXPECT_GT(ticked.messages_in_stall, 2 * stall);  // a state and a truth per tick, and scans
    EXPECT_EQ(missed.messages_in_stall, 0) << "nothing is published for a missed period";
    EXPECT_EQ(missed.utime, ticked.utime);
    EXPECT_EQ(missed.q, ticked.q) << "the same servo steps, in the same order";
    EXPECT_EQ(missed.mode, ticked.mode);
    EXPECT_EQ(missed.watchdog_holds, ticked.watchdog_holds);
    EXPECT_EQ(missed.watchdog_holds, stall > 50 ? 1 : 0);
    EXPECT_EQ(missed.last_tip_retina_mm, ticked.last_tip_retina_mm);
    EXPECT_EQ(missed.min_tip_retina_mm, ticked.min_tip_retina_mm);
    EXPECT_EQ(missed.cleared_fraction, ticked.cleared_fraction);
    EXPECT_EQ(sim_->missed_periods_run(), stall);
    // ROBOT_STATUS reports both counts (the status of the 0.2 s after the stall).
    EXPECT_EQ(status_.missed_periods_run, stall);
    EXPECT_EQ(status_.oct_not_taken, scans_missed);
    // The scans never taken use no seq (a gap in seq is a scan taken and lost, which SIM_TRUTH
    // accounts for) but make their draws: every later scan reads as in the ticked run.
    EXPECT_NEAR(static_cast<double>(scans_missed), 0.7 * stall, 1.0);  // 700 Hz
    ASSERT_EQ(missed.scans_after.size(), ticked.scans_after.size());
    ASSERT_GT(missed.scans_after.size(), 100u);
    for (size_t i = 0; i < missed.scans_after.size(); ++i) {
      const Scan &m = missed.scans_after[i], &t = ticked.scans_after[i];
      ASSERT_EQ(m.utime, t.utime) << "scan " << i << " after a stall of " << stall;
      EXPECT_EQ(t.seq - m.seq, scans_missed) << "scan " << i;
      EXPECT_EQ(m.in_range, t.in_range) << "scan " << i;
      EXPECT_EQ(m.distance_mm, t.distance_mm) << "scan " << i;
    }
  }
}

// The report judges the trocar on the published truth alone: a tip that was in the trocar only
// during a stall must still be seen there.
TEST_F(SimNode, ATipInTheTrocarOnlyDuringAStallIsInTheNextTruth) {
  const double protrusion = sim_->eye().trocar_protrusion_mm();
  ticks(10);
  track_for({0.0, 0.0, 0.0, protrusion - 0.02}, 1500);  // at rest, 20 um inside the trocar
  ASSERT_TRUE(truth_.tip_in_trocar);
  track({0.0, 0.0, 0.0, protrusion - 0.02}, {0.0, 0.0, 0.0, 5.0});  // then deeper at 5 mm/s
  sim_->run_missed_periods(40);
  ASSERT_GT(sim_->joint_position()[kInsertion], protrusion + 0.005) << "out during the stall";
  ticks(1);
  EXPECT_TRUE(truth_.tip_in_trocar) << "the stall's periods are in the next truth";
  ticks(1);
  EXPECT_FALSE(truth_.tip_in_trocar) << "and only in that one";
}

TEST_F(SimNode, AStallLongerThanASecondIsRunThroughForOneSecondOnly) {
  ticks(10);
  const int64_t before = sim_->utime();
  sim_->run_missed_periods(0);
  sim_->run_missed_periods(-3);
  EXPECT_EQ(sim_->utime(), before);
  sim_->run_missed_periods(int64_t{1} << 40);
  EXPECT_EQ(sim_->utime() - before, RobotSimNode::kMaxMissedRobotTimeUs);
}

// Commands are handled inside the fixed-rate loop too, and a forged one is exactly the input a
// loop must meet without allocating.
TEST_F(SimNode, HandlingAForgedCommandDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  ticks(10);
  track_for(kWork, 100);  // the bus and this fixture's own buffers have reached their sizes
  vitreo::robot_command_t forged = command(vitreo::robot_command_t::MODE_TRACK, kWork);
  forged.tag[0] ^= 1;
  lcm_.publish(channels::kRobotCommand, &forged);
  const int64_t before = testing::heap_allocations();
  drain();
  EXPECT_EQ(testing::heap_allocations() - before, 0);
  EXPECT_EQ(io().health().rejected(Reason::kAuth), 1);
  EXPECT_EQ(sim_->mode(), +vitreo::robot_state_t::MODE_ESTOP);
  // Nor do the ticks whose ROBOT_STATUS reports it, though its texts are the longest yet (the
  // encoding buffer grew for the first).
  int64_t in_ticks = 0;
  for (int i = 0; i < 300; ++i) {
    const int64_t before_tick = testing::heap_allocations();
    sim_->tick();
    in_ticks += testing::heap_allocations() - before_tick;
    drain();
  }
  EXPECT_EQ(in_ticks, 0);
}

TEST_F(SimNode, TickDoesNotAllocate) {
  VITREO_REQUIRE_HEAP_COUNTER();
  sim_.reset();
  build(2, true);
  ticks(10);
  track_for(kWork, 2000);  // every buffer has reached its size
  int64_t in_ticks = 0;
  for (int i = 0; i < 3000; ++i) {
    const double t = sim_->utime() * 1e-6;
    track({0.1 + 0.2 * std::sin(t), -0.05, 0.0, 8.0 + 3.0 * std::sin(0.5 * t)});  // outside tick()
    const int64_t before = testing::heap_allocations();
    if (i % 500 == 0) sim_->run_missed_periods(7);  // a stall, run through inside the loop
    sim_->tick();
    in_ticks += testing::heap_allocations() - before;
  }
  EXPECT_EQ(in_ticks, 0);
  EXPECT_EQ(sim_->missed_periods_run(), 42);
}

}  // namespace
}  // namespace vitreo
