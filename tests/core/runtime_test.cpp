// Loop timing statistics, the command line, and command authentication.
#include <gtest/gtest.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include <pthread.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>
#include <lcm/lcm-cpp.hpp>

#include <array>
#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "vitreo/core/auth.hpp"
#include "vitreo/core/node_cli.hpp"
#include "vitreo/core/node_runtime.hpp"
#include "vitreo/core/rate_loop.hpp"
#include "vitreo/robot_command_t.hpp"

namespace vitreo {
namespace {

TEST(LoopTiming, QuantilesFromTheHistogram) {
  LoopTiming timing(1000.0);
  for (int i = 0; i < 990; ++i) timing.record(5.0, false);   // bin [0, 10)
  for (int i = 0; i < 10; ++i) timing.record(2500.0, true);  // late by 2.5 periods
  EXPECT_EQ(timing.cycles(), 1000);
  EXPECT_EQ(timing.deadline_misses(), 10);
  EXPECT_DOUBLE_EQ(timing.quantile_us(0.99), 10.0);  // upper edge of the first bin
  EXPECT_DOUBLE_EQ(timing.quantile_us(1.0), 2510.0);
  EXPECT_DOUBLE_EQ(timing.max_lateness_us(), 2500.0);
  vitreo::node_health_t health{};
  timing.fill(&health);
  EXPECT_EQ(health.loop_cycles, 1000);
  EXPECT_DOUBLE_EQ(health.loop_period_us, 1000.0);
}

TEST(LoopTiming, BeyondTheHistogramReportsTheMaximum) {
  LoopTiming timing(1000.0);
  timing.record(123456.0, true);
  EXPECT_DOUBLE_EQ(timing.quantile_us(0.5), 123456.0);
}

std::vector<char*> argv_of(std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  return argv;
}

TEST(RateLoop, PeriodsBeyondOneSecondOrBelowOneMicrosecondAreRefused) {
  // A robot at x1e-7 would sleep 10^4 s between ticks, deaf to a shutdown; at x1e-300 the
  // period overflowed the clock and the loop ran flat out.
  EXPECT_NO_THROW(RateLoop(1000.0, 0.01));
  EXPECT_NO_THROW(RateLoop(1000.0, 100.0));
  EXPECT_THROW(RateLoop(1000.0, 1e-7), std::invalid_argument);
  EXPECT_THROW(RateLoop(1000.0, 1e-300), std::invalid_argument);
  EXPECT_THROW(RateLoop(1e9, 10.0), std::invalid_argument);
  EXPECT_THROW(RateLoop(0.5, 1.0), std::invalid_argument);
}

// Ctrl-C arrives while the loop waits in LCM: the wait fails with EINTR, which is the shutdown
// request and not an LCM failure (every node used to exit 1 on a clean stop).
TEST(EventLoop, ASignalDuringTheWaitStopsTheLoopCleanly) {
  lcm::LCM lcm("memq://");
  install_shutdown_handlers();
  g_shutdown_requested.store(false);
  const pthread_t loop_thread = pthread_self();
  const auto loop_tid = static_cast<long>(syscall(SYS_gettid));
  // Only once the loop's thread sleeps in a system call (the wait): a signal sent before it
  // started waiting set the request and the loop ended without one, whatever EINTR did.
  std::atomic<bool> in_wait{false};
  std::thread stopper([&] {
    const std::string stat = "/proc/self/task/" + std::to_string(loop_tid) + "/stat";
    for (int polls = 0; polls < 4000 && !in_wait.load(); ++polls) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      std::ifstream file(stat);
      std::string line;
      std::getline(file, line);
      // "pid (comm) S ...": the state follows the command's closing parenthesis.
      const size_t close = line.rfind(')');
      if (close != std::string::npos && close + 2 < line.size() && line[close + 2] == 'S')
        in_wait.store(true);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    pthread_kill(loop_thread, SIGINT);  // to the waiting thread itself
  });
  int cycles = 0;
  const auto started = std::chrono::steady_clock::now();
  const int status = run_event_loop(lcm, 5000, [&] { ++cycles; });
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  stopper.join();
  EXPECT_TRUE(in_wait.load()) << "the loop's thread was never seen waiting";
  EXPECT_EQ(status, 0) << "an interrupted wait is not an LCM failure";
  EXPECT_TRUE(g_shutdown_requested.load());
  EXPECT_EQ(cycles, 0);
  EXPECT_LT(waited_s, 4.5);  // the 5 s wait was cut short by the signal
  g_shutdown_requested.store(false);
}

TEST(CommandLine, ParsesOptionsAndRejectsUnknownOnes) {
  CommandLine cli("prog", "test");
  cli.node_options();
  cli.option("speed", "factor", "1");
  cli.flag("json", "json output");
  std::vector<std::string> args = {"prog", "--speed", "2.5", "--json", "--lcm-url=memq://"};
  auto argv = argv_of(args);
  ASSERT_TRUE(cli.parse(static_cast<int>(argv.size()), argv.data()));
  EXPECT_DOUBLE_EQ(cli.get_number("speed"), 2.5);
  EXPECT_TRUE(cli.is_set("json"));
  EXPECT_EQ(cli.get("lcm-url"), "memq://");
  EXPECT_EQ(cli.get("config"), kDefaultConfigFile);

  CommandLine strict("prog", "test");
  std::vector<std::string> bad = {"prog", "--speeed", "2"};
  auto bad_argv = argv_of(bad);
  testing::internal::CaptureStderr();
  EXPECT_FALSE(strict.parse(static_cast<int>(bad_argv.size()), bad_argv.data()));
  EXPECT_NE(testing::internal::GetCapturedStderr().find("unknown option --speeed"),
            std::string::npos);
  EXPECT_EQ(strict.exit_code(), 2);
}

TEST(CommandLine, NumbersAreChecked) {
  CommandLine cli("prog", "test");
  cli.option("speed", "factor", "1");
  std::vector<std::string> args = {"prog", "--speed", "2x"};
  auto argv = argv_of(args);
  ASSERT_TRUE(cli.parse(static_cast<int>(argv.size()), argv.data()));
  EXPECT_THROW(cli.get_number("speed"), std::invalid_argument);
}

TEST(Auth, SignVerifyAndTamper) {
  MessageSigner signer(AuthKey::from_bytes(std::vector<uint8_t>(32, 7)));
  vitreo::robot_command_t cmd{};
  cmd.seq = 5;
  cmd.mode = vitreo::robot_command_t::MODE_TRACK;
  cmd.joint_position[3] = 4.0;
  signer.sign(&cmd);
  EXPECT_TRUE(signer.verify(cmd));
  auto tampered = cmd;
  tampered.joint_position[3] = 4.5;
  EXPECT_FALSE(signer.verify(tampered));
  tampered = cmd;
  tampered.tag[31] ^= 1;
  EXPECT_FALSE(signer.verify(tampered));
  MessageSigner other(AuthKey::from_bytes(std::vector<uint8_t>(32, 8)));
  EXPECT_FALSE(other.verify(cmd));
}

std::string hex_of(const uint8_t* bytes, size_t size) {
  static const char* digits = "0123456789abcdef";
  std::string hex;
  for (size_t i = 0; i < size; ++i) {
    hex += digits[bytes[i] >> 4];
    hex += digits[bytes[i] & 15];
  }
  return hex;
}

TEST(Auth, KnownHmacSha256Vector) {
  const AuthKey key = AuthKey::from_bytes(std::vector<uint8_t>(32, 0x0b));
  const std::string data = "Hi There";
  const AuthTag tag = key.tag(reinterpret_cast<const uint8_t*>(data.data()), data.size());
  // Independent oracle: Python's hmac.new(bytes([0x0b] * 32), b"Hi There", hashlib.sha256).
  EXPECT_EQ(hex_of(tag.data(), tag.size()),
            "198a607eb44bfbc69903a0f1cf2bbdc5ba0aa3f3d9ae3c1c7a3b1696a0b68cf7");
}

// A key longer than SHA-256's block is hashed first (RFC 4231, test case 6).
TEST(Auth, AKeyLongerThanABlockIsHashedFirst) {
  const AuthKey key = AuthKey::from_bytes(std::vector<uint8_t>(131, 0xaa));
  const std::string data = "Test Using Larger Than Block-Size Key - Hash Key First";
  const AuthTag tag = key.tag(reinterpret_cast<const uint8_t*>(data.data()), data.size());
  EXPECT_EQ(hex_of(tag.data(), tag.size()),
            "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
}

// The tag from the precomputed pads against OpenSSL's own one-shot HMAC, over keys from 32 bytes
// to past two blocks and messages from empty to several blocks (every padding case of the
// final block).
TEST(Auth, TagsAgreeWithOpenSslsHmac) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> byte(0, 255);
  int compared = 0;
  for (size_t key_size : {32, 63, 64, 65, 100, 150}) {
    std::vector<uint8_t> key_bytes(key_size);
    for (auto& b : key_bytes) b = static_cast<uint8_t>(byte(rng));
    const AuthKey key = AuthKey::from_bytes(key_bytes);
    for (size_t size = 0; size <= 200; size += 1 + size / 16) {
      std::vector<uint8_t> data(size);
      for (auto& b : data) b = static_cast<uint8_t>(byte(rng));
      std::array<uint8_t, 32> expected{};
      unsigned int length = 0;
      ASSERT_NE(HMAC(EVP_sha256(), key_bytes.data(), static_cast<int>(key_bytes.size()),
                     data.data(), data.size(), expected.data(), &length),
                nullptr);
      ASSERT_EQ(length, 32u);
      const AuthTag tag = key.tag(data.data(), data.size());
      EXPECT_EQ(hex_of(tag.data(), tag.size()), hex_of(expected.data(), expected.size()))
          << "key of " << key_size << " bytes, message of " << size;
      ++compared;
    }
  }
  EXPECT_GT(compared, 300);
}

TEST(Auth, KeyFileIsCreatedPrivateAndValidated) {
  const std::string dir = ::testing::TempDir() + "/vitreo_key_test";
  std::filesystem::remove_all(dir);
  const std::string path = dir + "/command.key";
  AuthKey::create_if_missing(path);
  struct stat info {};
  ASSERT_EQ(::stat(path.c_str(), &info), 0);
  EXPECT_EQ(info.st_mode & 0777, 0600u);
  EXPECT_NO_THROW(AuthKey::load(path));
  ::chmod(path.c_str(), 0644);
  EXPECT_THROW(AuthKey::load(path), std::runtime_error);
  std::ofstream(dir + "/short.key") << "abcd\n";
  ::chmod((dir + "/short.key").c_str(), 0600);
  EXPECT_THROW(AuthKey::load(dir + "/short.key"), std::runtime_error);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vitreo
