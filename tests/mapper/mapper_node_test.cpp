// The mapper node on the in-memory LCM provider: the prior goes out at the first OCT_SCAN, models
// follow at the configured rate on robot time, scans map through the robot's kinematics, bad
// scans are counted.
#include "vitreo/mapper/mapper_node.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "vitreo/core/channels.hpp"
#include "vitreo/core/geometry.hpp"

namespace vitreo {
namespace {

class MapperNodeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = load_system_config(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
    config_.mapper.knot_spacing_mm = 3.0;  // small model: fast test
    config_.mapper.anatomical.samples = 64;
    config_.mapper.anatomical.modes = 6;
    configure(&config_);
    robot_ = std::make_unique<RobotModel>(RobotModel::load(config_.robot_urdf));
    node_ = std::make_unique<MapperNode>(&lcm_, config_, *robot_);
    listener_.subscribe<vitreo::retina_model_t>(channels::kRetinaModel, [this](const auto& m) {
      models_.push_back(m);
      return Reason::kNone;
    });
    listener_.subscribe<vitreo::mapper_status_t>(channels::kMapperStatus, [this](const auto& m) {
      status_ = m;
      ++statuses_;
      return Reason::kNone;
    });
  }

  virtual void configure(SystemConfig*) {}

  // The tip seeing nothing for 0.1 s, where the range's end lies 3 mm beyond the prior's
  // one-sided bound: returns the bound at that free point in the first and the last model, and
  // the point's depth.
  void linger_out_of_range(double* bound_before, double* bound_after, double* free_depth_mm) {
    const double k1 = sigma_multiplier(config_.procedure.confidence, BoundSide::kOneSided);
    const int64_t t0 = 1'000'000;
    send(t0, 0.1, 0.0, 7.0, false, 0.0);  // the prior goes out
    ASSERT_EQ(models_.size(), 1u);
    const RetinaModel prior = *RetinaModel::from_message(models_.front(), nullptr);
    auto free_point = [&](double depth) {
      const Eigen::Isometry3d oct = robot_->oct_pose(JointVector{0.1, 0.0, 0.3, depth});
      return to_direction_depth(oct.translation() + 3.7 * oct.linear().col(2));
    };
    // The free point's depth grows one for one with the insertion's.
    const DirectionDepth at7 = free_point(7.0);
    const double depth = 7.0 + prior.lower_bound(at7.phi, at7.psi, k1) + 3.0 - at7.depth_mm;
    for (int k = 1; k <= 70; ++k) send(t0 + k * 1'000'000 / 700, 0.1, 0.0, depth, false, 0.0);
    const DirectionDepth free = free_point(depth);
    *bound_before = prior.lower_bound(free.phi, free.psi, k1);
    *bound_after =
        RetinaModel::from_message(models_.back(), nullptr)->lower_bound(free.phi, free.psi, k1);
    *free_depth_mm = free.depth_mm;
  }

  void send(int64_t utime, double phi, double psi, double depth, bool in_range, double distance,
            double range = 3.7) {
    vitreo::oct_scan_t scan{};
    scan.utime = utime;
    scan.seq = seq_++;
    seq_at_utime_[utime] = scan.seq;
    scan.joint_position[kPhi] = phi;
    scan.joint_position[kPsi] = psi;
    scan.joint_position[kRoll] = 0.3;
    scan.joint_position[kInsertion] = depth;
    scan.in_range = in_range;
    scan.distance_mm = distance;
    scan.range_mm = range;
    const int size = scan.getEncodedSize();
    std::vector<uint8_t> bytes(static_cast<size_t>(size));
    scan.encode(bytes.data(), 0, size);
    lcm_.publish(channels::kOctScan, bytes.data(), static_cast<unsigned>(size));
    while (lcm_.handleTimeout(0) > 0) {
    }
  }

  lcm::LCM lcm_{"memq://"};
  SystemConfig config_;
  std::unique_ptr<RobotModel> robot_;
  std::unique_ptr<MapperNode> node_;
  NodeIo listener_{&lcm_};
  std::vector<vitreo::retina_model_t> models_;
  vitreo::mapper_status_t status_{};
  int statuses_ = 0;
  int64_t seq_ = 0;
  std::map<int64_t, int64_t> seq_at_utime_;  // of the last scan sent at each utime
};

TEST_F(MapperNodeTest, PublishesThePriorAtTheFirstScanThenUnchangedModelsOnlyAsAKeepAlive) {
  const int64_t t0 = 5'000'000;
  send(t0, 0.1, 0.0, 12.0, false, 0.0);
  ASSERT_EQ(models_.size(), 1u);
  EXPECT_EQ(models_[0].utime, t0);
  EXPECT_EQ(models_[0].scans_used, 0);
  EXPECT_EQ(models_[0].last_scan_seq, -1);
  std::string error;
  EXPECT_TRUE(RetinaModel::from_message(models_[0], &error).has_value()) << error;
  // 700 Hz for one second of robot time, nothing in range: 20 more statuses at 20 Hz, but the
  // unchanged model only every 0.25 s (unchanged_model_rate_hz 4).
  ASSERT_EQ(config_.mapper.unchanged_model_rate_hz, 4.0);
  for (int k = 1; k <= 700; ++k) send(t0 + k * 1'000'000 / 700, 0.1, 0.0, 12.0, false, 0.0);
  EXPECT_EQ(statuses_, 21);
  EXPECT_EQ(models_.size(), 5u);
  for (size_t i = 1; i < models_.size(); ++i) {
    EXPECT_EQ(models_[i].seq, static_cast<int64_t>(i));
    EXPECT_GE(models_[i].utime - models_[i - 1].utime, 250'000 - 1'500);
    EXPECT_LE(models_[i].utime - models_[i - 1].utime, 250'000 + 50'000);
    EXPECT_EQ(models_[i].control_points_mm, models_[0].control_points_mm);
    // The newest A-scan handled, used or not (retina_model_t.lcm): the one that triggered it.
    EXPECT_EQ(models_[i].last_scan_seq, seq_at_utime_.at(models_[i].utime)) << "model " << i;
  }
  EXPECT_EQ(status_.scans_out_of_range, 701);
  EXPECT_EQ(status_.model_seq, models_.back().seq);
  EXPECT_GT(status_.representation_sigma_mm, 0.0);
}

// The keep-alive must hold its rate however late after their ticks the scans come: here a
// fifth of them are lost at random, as in the sensor's dropouts, so the scan that triggers a
// tick arrives 0 to several scan periods after it.
TEST_F(MapperNodeTest, TheKeepAliveHoldsItsRateThroughScanDropouts) {
  std::mt19937 random(7);
  std::bernoulli_distribution lost(0.2);
  const int64_t t0 = 2'000'000, scan_period_us = 1'000'000 / 700;
  int64_t longest_gap_us = 0, last_sent_us = t0;
  send(t0, 0.1, 0.0, 12.0, false, 0.0);
  for (int k = 1; k <= 3 * 700; ++k) {
    const int64_t t = t0 + k * 1'000'000 / 700;
    if (k < 3 * 700 && lost(random)) continue;
    longest_gap_us = std::max(longest_gap_us, t - last_sent_us);
    last_sent_us = t;
    send(t, 0.1, 0.0, 12.0, false, 0.0);
  }
  ASSERT_GE(longest_gap_us, 3 * scan_period_us) << "the dropouts must delay some ticks' scans";
  // 3 s at 4 Hz: the prior and 12 keep-alives, each due 0.25 s after the last one's tick.
  ASSERT_EQ(models_.size(), 13u);
  for (size_t i = 1; i < models_.size(); ++i) {
    const int64_t interval_us = models_[i].utime - models_[i - 1].utime;
    EXPECT_LE(interval_us, 250'000 + longest_gap_us) << "keep-alive " << i;
    EXPECT_GE(interval_us, 250'000 - longest_gap_us) << "keep-alive " << i;
  }
}

TEST_F(MapperNodeTest, PublishesEveryChangedModelAtTheConfiguredRate) {
  // The retina 2.5 mm beyond the tip, seen at 700 Hz for one second: every model is new, so
  // one goes out with every status, 20 Hz.
  const double phi = 0.2, psi = -0.1, depth = 17.0, distance = 2.5;
  const int64_t t0 = 1'000'000;
  for (int k = 0; k <= 700; ++k) {
    send(t0 + k * 1'000'000 / 700, phi + 1e-3 * std::sin(k * 0.01), psi, depth, true, distance);
  }
  EXPECT_EQ(statuses_, 21);
  ASSERT_EQ(models_.size(), 21u);
  for (size_t i = 1; i < models_.size(); ++i) {
    EXPECT_GE(models_[i].utime - models_[i - 1].utime, 50'000 - 1'500);
    EXPECT_GT(models_[i].scans_used, models_[i - 1].scans_used);
    EXPECT_EQ(models_[i].last_scan_seq, seq_at_utime_.at(models_[i].utime)) << "model " << i;
  }
}

// A scan's time is the mapper's clock. One stamped before the last, or a lone one far after it
// (forged: it would move the publications past every later scan), is rejected; a real silence
// of the OCT, after which the scans go on, is taken at the third scan after it.
TEST_F(MapperNodeTest, AScanOutOfTimeIsRejectedAndARealSilenceIsTakenAtTheThirdScan) {
  const double phi = 0.2, psi = -0.1, depth = 17.0, distance = 2.5;
  int64_t t = 1'000'000;
  for (int k = 0; k < 100; ++k, t += 1429) send(t, phi, psi, depth, true, distance);
  const auto invalid = [&] { return node_->io().health().rejected(Reason::kInvalid); };
  const int64_t before = invalid();
  send(t - 100000, phi, psi, depth, true, distance);  // before the last
  EXPECT_EQ(invalid() - before, 1);
  send(t + (int64_t{1} << 62), phi, psi, depth, true, distance);  // alone, far ahead
  send(t, phi, psi, depth, true, distance);                       // the stream goes on
  EXPECT_EQ(invalid() - before, 2) << node_->io().health().last_reject();
  // 6 s of silence, then scans: the first two are rejected, the third is taken.
  const size_t models_before = models_.size();
  const int64_t after = t + 6'000'000;
  for (int k = 0; k < 3; ++k) send(after + k * 1429, phi, psi, depth, true, distance);
  EXPECT_EQ(invalid() - before, 4);
  for (int k = 3; k < 700; ++k) send(after + k * 1429, phi, psi, depth, true, distance);
  EXPECT_EQ(invalid() - before, 4);
  EXPECT_GT(models_.size(), models_before) << "models go on after the silence";
}

TEST_F(MapperNodeTest, ScansMapThroughTheKinematicsAndBadOnesAreCounted) {
  // The retina 2.5 mm beyond a tip at 17 mm depth along (phi, psi) = (0.2, -0.1).
  const double phi = 0.2, psi = -0.1, depth = 17.0, distance = 2.5;
  int64_t t = 1'000'000;
  for (int k = 0; k < 3000; ++k, t += 1429) {
    send(t, phi + 1e-3 * std::sin(k * 0.01), psi, depth, true, distance);
  }
  send(t, phi, psi, depth, true, 5.0);                // beyond the sensor's range: invalid
  send(t + 1429, phi, psi, depth, true, -1.0);        // negative distance: invalid
  send(t + 2858, phi, psi, depth, true, 0.5);         // a spurious peak: no neighbour agrees
  send(t + 3500, phi, psi, depth, false, 0.0, 40.0);  // a range the sensor has not: invalid
  send(t + 3600, 1.4, psi, depth, true, distance);    // beyond the joint limit: invalid
  for (int k = 0; k < 40; ++k) send(t + 4287 + k * 1429, phi, psi, depth, true, distance);
  ASSERT_FALSE(models_.empty());
  std::string error;
  const auto model = RetinaModel::from_message(models_.back(), &error);
  ASSERT_TRUE(model.has_value()) << error;
  EXPECT_NEAR(model->mean(phi, psi), depth + distance, 0.01);
  // The status is as of the last publication (20 Hz); the counters are up to date.
  const MapperCounters& n = node_->mapper().counters();
  EXPECT_EQ(n.invalid, 4);
  EXPECT_EQ(n.gated, 0);  // it never reached the filter's gate
  EXPECT_EQ(node_->scans_unconfirmed(), 1);
  EXPECT_EQ(n.used, 3040);
  EXPECT_EQ(status_.scans_invalid, 4);
  EXPECT_EQ(status_.scans_gated, 0);
  EXPECT_LE(status_.scans_used, 3040);
  EXPECT_GE(status_.scans_used, 3000);
  EXPECT_EQ(status_.health.rejected_invalid, 4);
  // (phi 1.4 is beyond the URDF's limit too, which is checked first.)
  EXPECT_NE(status_.health.last_reject.find("joint_position outside the URDF limits"),
            std::string::npos)
      << status_.health.last_reject;
  EXPECT_GT(status_.update_time_p99_us, 0.0);
  EXPECT_GE(status_.update_time_p99_us, status_.update_time_p50_us);
  EXPECT_GT(status_.publish_time_ms, 0.0);
}

TEST(DurationHistogram, PercentilesAreConservativeBinEdges) {
  DurationHistogram h;
  EXPECT_EQ(h.percentile_us(0.5), 0.0);
  for (int i = 1; i <= 1000; ++i) h.add(i);  // 1 .. 1000 us
  EXPECT_GE(h.percentile_us(0.5), 500.0);
  EXPECT_LT(h.percentile_us(0.5), 500.0 * 1.07);
  EXPECT_GE(h.percentile_us(0.99), 990.0);
  EXPECT_LT(h.percentile_us(0.99), 990.0 * 1.07);
}

// Off (the default), A-scans that see nothing within range are only counted.
TEST_F(MapperNodeTest, OutOfRangeScansAreOnlyCountedByDefault) {
  double before = 0.0, after = 0.0, free_mm = 0.0;
  linger_out_of_range(&before, &after, &free_mm);
  EXPECT_EQ(status_.scans_out_of_range, 71);
  EXPECT_EQ(status_.scans_censored, 0);
  EXPECT_EQ(models_.size(), 1u) << "an unchanged model is not sent again within 0.25 s";
  EXPECT_EQ(models_.back().scans_used, 0);
  EXPECT_EQ(after, before);
}

// With censoring on, they reach the model through the kinematics: the free point at the
// range's end, once per fact; MAPPER_STATUS counts it and the model names it.
class MapperNodeCensorTest : public MapperNodeTest {
 protected:
  void configure(SystemConfig* config) override { config->mapper.censor_out_of_range = true; }
};

TEST_F(MapperNodeCensorTest, OutOfRangeScansAreUsedAsFreeSpace) {
  double before = 0.0, after = 0.0, free_mm = 0.0;
  linger_out_of_range(&before, &after, &free_mm);
  EXPECT_EQ(status_.scans_out_of_range, 71);
  EXPECT_EQ(status_.scans_censored, 1) << "the same free ray is one fact";
  EXPECT_EQ(status_.scans_used, 0);
  ASSERT_GE(models_.size(), 2u) << "a censored scan changes the model: it goes out at 20 Hz";
  EXPECT_EQ(models_.back().scans_used, 1);
  EXPECT_GT(after, before + 0.05);
  EXPECT_LT(after, free_mm);
  // A free point outside the model's domain is invalid, and rejected on the channel.
  send(1'200'000, 1.4, 0.0, 7.0, false, 0.0);
  send(1'300'000, 0.1, 0.0, 7.0, false, 0.0);  // the next status goes out
  EXPECT_EQ(status_.scans_invalid, 1);
  EXPECT_EQ(status_.health.rejected_invalid, 1);
}

}  // namespace
}  // namespace vitreo
