// Checked decoding and counted rejection of hostile input (docs/reliability.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "../support/encode.hpp"
#include "vitreo/core/channels.hpp"
#include "vitreo/core/lcm_io.hpp"
#include "vitreo/core/node_runtime.hpp"

namespace vitreo {
namespace {

using testing::encode;

vitreo::retina_model_t sample_model(int n = 12) {
  vitreo::retina_model_t m{};
  m.utime = 1000;
  m.seq = 3;
  m.degree = 2;
  m.num_phi = 4;
  m.num_psi = 3;
  m.num_control_points = n;
  m.control_points_mm.assign(static_cast<size_t>(n), 20.0);
  m.band_width = 13;
  m.num_band_values = n * 13;
  m.covariance_band_mm2.assign(static_cast<size_t>(n * 13), 0.01);
  return m;
}

vitreo::trajectory_t sample_trajectory() {
  vitreo::trajectory_t t{};
  t.seq = 1;
  t.num_points = 3;
  t.points.resize(3);
  for (int i = 0; i < 3; ++i) t.points[static_cast<size_t>(i)].utime = i * 1000;
  return t;
}

// Sequence numbers come from anyone on the bus: a gap between extreme ones overflowed (signed).
TEST(SequenceGate, CountsTheGapBetweenExtremeNumbersWithoutOverflow) {
  SequenceGate gate;
  int64_t missing = -1;
  ASSERT_TRUE(gate.admit(std::numeric_limits<int64_t>::min(), &missing));
  EXPECT_EQ(missing, 0);
  ASSERT_TRUE(gate.admit(std::numeric_limits<int64_t>::max(), &missing));
  EXPECT_EQ(missing, std::numeric_limits<int64_t>::max());  // 2^64 - 2, saturated
  EXPECT_FALSE(gate.admit(0, &missing));
  InputHealth health;
  health.add_gap(std::numeric_limits<int64_t>::max());
  health.add_gap(5);
  EXPECT_EQ(health.sequence_gaps(), std::numeric_limits<int64_t>::max());
  SequenceGate small;
  ASSERT_TRUE(small.admit(10, &missing));
  ASSERT_TRUE(small.admit(14, &missing));
  EXPECT_EQ(missing, 3);
}

TEST(DecodeChecked, RoundTrip) {
  const auto model = sample_model();
  const auto bytes = encode(model);
  vitreo::retina_model_t out{};
  ASSERT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kNone);
  EXPECT_EQ(out.control_points_mm, model.control_points_mm);
  EXPECT_EQ(out.covariance_band_mm2.size(), model.covariance_band_mm2.size());

  vitreo::node_health_t health{};
  health.last_reject = "OCT_SCAN: stale";
  vitreo::mapper_status_t status{};
  status.health = health;
  const auto status_bytes = encode(status);
  vitreo::mapper_status_t status_out{};
  ASSERT_EQ(decode_checked(status_bytes.data(), status_bytes.size(), &status_out), Reason::kNone);
  EXPECT_EQ(status_out.health.last_reject, "OCT_SCAN: stale");
}

TEST(DecodeChecked, WrongFingerprint) {
  const auto bytes = encode(sample_model());
  vitreo::trajectory_t out{};
  EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kFingerprint);
}

TEST(DecodeChecked, EveryTruncationIsMalformed) {
  const auto bytes = encode(sample_trajectory());
  for (size_t size = 0; size < bytes.size(); ++size) {
    vitreo::trajectory_t out{};
    EXPECT_EQ(decode_checked(bytes.data(), size, &out), Reason::kMalformed) << "size " << size;
  }
}

TEST(DecodeChecked, TrailingBytesAreMalformed) {
  auto bytes = encode(sample_trajectory());
  bytes.push_back(0);
  vitreo::trajectory_t out{};
  EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kMalformed);
}

TEST(DecodeChecked, NonFiniteFieldsAreRejected) {
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity()}) {
    auto model = sample_model();
    model.control_points_mm[5] = bad;
    const auto bytes = encode(model);
    vitreo::retina_model_t out{};
    const char* field = "";
    EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out, &field), Reason::kNonFinite);
    EXPECT_STREQ(field, "retina_model_t.control_points_mm");

    vitreo::oct_scan_t scan{};
    scan.joint_position[2] = bad;
    const auto scan_bytes = encode(scan);
    vitreo::oct_scan_t scan_out{};
    EXPECT_EQ(decode_checked(scan_bytes.data(), scan_bytes.size(), &scan_out), Reason::kNonFinite);
  }
  vitreo::coverage_t coverage{};
  coverage.num_remaining = 1;
  coverage.remaining_x_mm = {1.0f};
  coverage.remaining_y_mm = {std::numeric_limits<float>::quiet_NaN()};
  coverage.remaining_z_mm = {1.0f};
  const auto bytes = encode(coverage);
  vitreo::coverage_t out{};
  EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kNonFinite);
}

// Offset of num_control_points in an encoded retina_model_t: hash, 4 int64, int8, 4 doubles,
// 2 int32.
constexpr size_t kNumControlPointsOffset = 8 + 4 * 8 + 1 + 4 * 8 + 2 * 4;

void write_int32(std::vector<uint8_t>* bytes, size_t offset, int32_t value) {
  const auto u = static_cast<uint32_t>(value);
  for (int i = 0; i < 4; ++i)
    (*bytes)[offset + static_cast<size_t>(i)] = static_cast<uint8_t>(u >> (24 - 8 * i));
}

TEST(DecodeChecked, HostileLengthFieldsAreMalformed) {
  const auto good = encode(sample_model());
  for (int32_t hostile : {-1, std::numeric_limits<int32_t>::min(),
                          std::numeric_limits<int32_t>::max(), 1 << 29, 13, 11}) {
    auto bytes = good;
    write_int32(&bytes, kNumControlPointsOffset, hostile);
    vitreo::retina_model_t out{};
    EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kMalformed) << hostile;
  }
}

TEST(DecodeChecked, BooleansMustBeZeroOrOne) {
  vitreo::oct_scan_t scan{};
  auto bytes = encode(scan);
  const size_t in_range_offset = 8 + 2 * 8 + 4 * 8;
  bytes[in_range_offset] = 7;
  vitreo::oct_scan_t out{};
  EXPECT_EQ(decode_checked(bytes.data(), bytes.size(), &out), Reason::kInvalid);
}

// A mutation fuzzer: random byte flips, insertions and truncations of valid messages. The
// checked decoder must never crash (run under -DVITREO_SANITIZE=ON for over-reads), and what it
// accepts must re-encode to exactly the input.
template <typename T>
void fuzz(const T& seed_message, uint64_t seed, int iterations) {
  std::mt19937_64 rng(seed);
  const auto good = encode(seed_message);
  int accepted = 0;
  for (int i = 0; i < iterations; ++i) {
    auto bytes = good;
    const int mutations = 1 + static_cast<int>(rng() % 4);
    for (int m = 0; m < mutations; ++m) {
      const size_t at = rng() % bytes.size();
      switch (rng() % 4) {
        case 0:
          bytes[at] = static_cast<uint8_t>(rng());
          break;
        case 1:
          bytes[at] ^= static_cast<uint8_t>(1u << (rng() % 8));
          break;
        case 2:
          bytes.resize(at);
          break;
        default:
          bytes.insert(bytes.begin() + static_cast<long>(at), static_cast<uint8_t>(rng()));
          break;
      }
      if (bytes.empty()) bytes.push_back(0);
    }
    T out;
    if (decode_checked(bytes.data(), bytes.size(), &out) == Reason::kNone) {
      ++accepted;
      ASSERT_EQ(encode(out), bytes) << "accepted bytes must be a valid encoding";
    }
  }
  EXPECT_LT(accepted, iterations);
  // A flipped bit of a number often leaves a valid message: the re-encoding check above ran.
  EXPECT_GT(accepted, 0);
}

TEST(DecodeChecked, MutationFuzz) {
  fuzz(sample_model(), 1, 20000);
  fuzz(sample_trajectory(), 2, 20000);
  vitreo::supervisor_status_t status{};
  status.reason_text = "hold: OCT dropout";
  fuzz(status, 3, 20000);
  vitreo::coverage_t coverage{};
  coverage.num_remaining = 2;
  coverage.remaining_x_mm = coverage.remaining_y_mm = coverage.remaining_z_mm = {1.0f, 2.0f};
  fuzz(coverage, 4, 20000);
}

// NodeIo on the in-memory provider: bad messages are rejected and counted by reason, a
// throwing handler does not take the node down, and good messages keep flowing.
class NodeIoTest : public ::testing::Test {
 protected:
  lcm::LCM lcm_{"memq://"};
  NodeIo io_{&lcm_};
  int handled_ = 0;
  bool throw_next_ = false;
  void SetUp() override {
    ASSERT_TRUE(lcm_.good());
    io_.subscribe<vitreo::oct_scan_t>(channels::kOctScan, [this](const vitreo::oct_scan_t& scan) {
      if (throw_next_) {
        throw_next_ = false;
        throw std::runtime_error("boom");
      }
      if (scan.distance_mm < 0.0) return Reason::kInvalid;
      ++handled_;
      return Reason::kNone;
    });
  }
  void publish_raw(const std::vector<uint8_t>& bytes) {
    lcm_.publish(channels::kOctScan, bytes.data(), static_cast<unsigned>(bytes.size()));
    drain(lcm_);
  }
  vitreo::oct_scan_t scan(int64_t seq) {
    vitreo::oct_scan_t s{};
    s.seq = seq;
    s.range_mm = 3.7;
    return s;
  }
};

TEST_F(NodeIoTest, RejectsAndCountsEachReason) {
  publish_raw(encode(scan(1)));
  EXPECT_EQ(handled_, 1);
  publish_raw(encode(sample_model()));  // wrong type on the channel
  auto truncated = encode(scan(2));
  truncated.resize(truncated.size() - 3);
  publish_raw(truncated);
  auto nan_scan = scan(3);
  nan_scan.distance_mm = std::nan("");
  publish_raw(encode(nan_scan));
  publish_raw(encode(scan(1)));  // replayed
  auto invalid = scan(4);
  invalid.distance_mm = -1.0;
  publish_raw(encode(invalid));
  throw_next_ = true;
  publish_raw(encode(scan(5)));
  publish_raw(encode(scan(9)));  // good again; seq 6..8 missing
  const InputHealth& h = io_.health();
  EXPECT_EQ(h.rejected(Reason::kFingerprint), 1);
  EXPECT_EQ(h.rejected(Reason::kMalformed), 1);
  EXPECT_EQ(h.rejected(Reason::kNonFinite), 1);
  EXPECT_EQ(h.rejected(Reason::kOutOfOrder), 1);
  EXPECT_EQ(h.rejected(Reason::kInvalid), 2);  // range check + the throwing handler
  EXPECT_EQ(h.accepted(), 2);
  EXPECT_EQ(handled_, 2);
  EXPECT_EQ(h.sequence_gaps(), 7);  // 2..8 never accepted
  vitreo::node_health_t filled{};
  h.fill(&filled);
  EXPECT_EQ(filled.rejected_nonfinite, 1);
  EXPECT_NE(filled.last_reject.find("OCT_SCAN"), std::string::npos);
}

// A stream numbered from below again (its publisher restarted, or one message carried an absurd
// number) is taken back after kResyncAfter out-of-order messages in a row that number upwards;
// a lone late message, or a run that does not count upwards, is not. Without resync_after the
// gate stays shut for good.
class NodeIoResyncTest : public NodeIoTest {
 protected:
  void subscribe_resyncing(int resync_after) {
    io_.subscribe<vitreo::oct_scan_t>(
        "RESYNCING",
        [this](const vitreo::oct_scan_t&) {
          ++resyncing_handled_;
          return Reason::kNone;
        },
        SubscribeOptions{100, true, resync_after});
  }
  void publish_resyncing(int64_t seq) {
    const std::vector<uint8_t> bytes = encode(scan(seq));
    lcm_.publish("RESYNCING", bytes.data(), static_cast<unsigned>(bytes.size()));
    drain(lcm_);
  }
  int resyncing_handled_ = 0;
};

TEST_F(NodeIoResyncTest, AStreamNumberedFromBelowAgainIsTakenBackAfterARunThatCountsUp) {
  subscribe_resyncing(kResyncAfter);
  ASSERT_EQ(kResyncAfter, 3);
  for (int64_t seq = 1; seq <= 5; ++seq) publish_resyncing(seq);
  publish_resyncing(3);  // a lone late one
  publish_resyncing(6);
  EXPECT_EQ(resyncing_handled_, 6);
  EXPECT_EQ(io_.health().rejected(Reason::kOutOfOrder), 1);
  // Not upwards: 2, 2, 1 never make a run of three.
  for (const int64_t seq : {2, 2, 1}) publish_resyncing(seq);
  EXPECT_EQ(resyncing_handled_, 6);
  EXPECT_EQ(io_.health().sequence_resyncs(), 0);
  // One absurd number; then the stream goes on from 7: 7 and 8 are refused, 9 is taken back.
  publish_resyncing(int64_t{1} << 60);
  for (int64_t seq = 7; seq <= 11; ++seq) publish_resyncing(seq);
  EXPECT_EQ(resyncing_handled_, 7 + 3);  // 9, 10, 11
  EXPECT_EQ(io_.health().rejected(Reason::kOutOfOrder), 1 + 3 + 2);
  EXPECT_EQ(io_.health().sequence_resyncs(), 1);
  // A publisher that restarted from 0.
  for (int64_t seq = 0; seq <= 3; ++seq) publish_resyncing(seq);
  EXPECT_EQ(resyncing_handled_, 10 + 2);  // 2, 3
  EXPECT_EQ(io_.health().sequence_resyncs(), 2);
  vitreo::node_health_t filled{};
  io_.health().fill(&filled);
  EXPECT_EQ(filled.sequence_resyncs, 2);
}

TEST_F(NodeIoResyncTest, WithoutResyncAStreamLockedOutByAnAbsurdNumberStaysLockedOut) {
  subscribe_resyncing(0);
  publish_resyncing(1);
  publish_resyncing(int64_t{1} << 60);
  for (int64_t seq = 2; seq <= 50; ++seq) publish_resyncing(seq);
  EXPECT_EQ(resyncing_handled_, 2);
  EXPECT_EQ(io_.health().rejected(Reason::kOutOfOrder), 49);
  EXPECT_EQ(io_.health().sequence_resyncs(), 0);
}

}  // namespace
}  // namespace vitreo
