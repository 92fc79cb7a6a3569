// vitreo-ctl's own errors, from the executable: a request whose command key cannot be read is
// named at once, before any wait for the supervisor (it was "no SUPERVISOR_STATUS", exit 3).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "../support/run_command.hpp"

namespace vitreo {
namespace {

using testing::run_command;

TEST(VitreoCtl, ARequestWhoseKeyCannotBeReadNamesTheKeyFileAtOnce) {
  // The default configuration beside its robot, with the key file pointing nowhere.
  const std::string dir =
      ::testing::TempDir() + "vitreo_ctl_" + std::to_string(static_cast<long>(::getpid()));
  std::filesystem::create_directories(dir);
  std::filesystem::copy_file(std::string(VITREO_SOURCE_DIR) + "/config/robot.urdf",
                             dir + "/robot.urdf");
  std::filesystem::copy(std::string(VITREO_SOURCE_DIR) + "/config/eyes", dir + "/eyes");
  std::ifstream in(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string from = "command_key_file: ../run/command.key";
  const size_t at = text.find(from);
  ASSERT_NE(at, std::string::npos);
  const std::string key = dir + "/missing.key";
  text.replace(at, from.size(), "command_key_file: " + key);
  std::ofstream(dir + "/default.yaml") << text;

  const std::string ctl = std::string(VITREO_BINARY_DIR) + "/bin/vitreo-ctl --config " + dir +
                          "/default.yaml --lcm-url memq:// --timeout-s 0.2 ";
  std::string output;
  EXPECT_EQ(run_command(ctl + "start", &output), 1) << output;
  EXPECT_NE(output.find(key + ": cannot read the command key file"), std::string::npos) << output;
  EXPECT_EQ(output.find("SUPERVISOR_STATUS"), std::string::npos) << output;
  // A status request signs nothing: it needs no key, and says there is no supervisor.
  EXPECT_EQ(run_command(ctl + "status", &output), 3) << output;
  EXPECT_NE(output.find("no SUPERVISOR_STATUS within 0.2 s"), std::string::npos) << output;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vitreo
