// The strict configuration loader: every mistake is one line naming the file, line and key.
#include <gtest/gtest.h>

#include <unistd.h>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <utility>

#include "vitreo/core/config.hpp"
#include "vitreo/core/files.hpp"
#include "vitreo/core/robot_model.hpp"
#include "vitreo/core/system_config.hpp"

namespace vitreo {
namespace {

const std::string kSource = VITREO_SOURCE_DIR;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Writes the default configuration with one textual substitution into the config directory
// (so that its relative paths still resolve) and returns the loader's error message.
std::string error_after_edit(const std::string& from, const std::string& to) {
  std::string text = read_file(kSource + "/config/default.yaml");
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << "default.yaml no longer contains: " << from;
  text.replace(at, from.size(), to);
  const std::string path = kSource + "/config/test_edit_" + std::to_string(::getpid()) + ".yaml";
  std::ofstream(path) << text;
  std::string message;
  try {
    load_system_config(path);
  } catch (const config::Error& error) {
    message = error.what();
  }
  std::filesystem::remove(path);
  return message;
}

// Edits default.yaml and expects its load to fail with a message matching `pattern`.
void expect_error_after_edit(const std::string& from, const std::string& to,
                             const std::string& pattern) {
  const std::string message = error_after_edit(from, to);
  EXPECT_TRUE(std::regex_search(message, std::regex(pattern))) << message;
}

TEST(SystemConfig, DefaultFileLoads) {
  const SystemConfig c = load_system_config(kSource + "/config/default.yaml");
  EXPECT_EQ(c.procedure.safety_margin_mm, 0.5);
  EXPECT_TRUE(std::filesystem::exists(c.robot_urdf));
  EXPECT_TRUE(std::filesystem::exists(c.robot_sim.eye_file));
}

// A directory given for a file was called "no such file"; the cause is named now, here and
// wherever an input file is read (vitreo/core/files.hpp).
TEST(SystemConfig, AFileThatCannotBeReadIsNamedWithItsCause) {
  const std::string dir = ::testing::TempDir() + "vitreo_config_dir";
  std::filesystem::create_directories(dir);
  const std::pair<std::string, std::string> cases[] = {
      {dir, dir + ": cannot read configuration file (a directory, not a file)"},
      {dir + "/none.yaml", dir + "/none.yaml: cannot read configuration file (no such file)"}};
  for (const auto& [path, expected] : cases) {
    try {
      load_system_config(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const config::Error& e) {
      EXPECT_EQ(std::string(e.what()), expected);
    }
  }
  EXPECT_EQ(why_unreadable(dir), "a directory, not a file");
  EXPECT_EQ(why_unreadable("/dev/null"), "not a regular file");
  EXPECT_EQ(why_unreadable(std::string(VITREO_SOURCE_DIR) + "/config/default.yaml"), "");
  std::filesystem::remove_all(dir);
}

// vitreo-record and vitreo-world --log truncated an existing log without a word.
TEST(Files, AnExistingLogIsKeptUnlessOverwritingIsAsked) {
  const std::string dir = ::testing::TempDir() + "vitreo_new_log_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  const std::string log = dir + "/run.lcmlog";
  EXPECT_EQ(new_log_problem(log, false), "");
  std::ofstream(log) << "a record";
  EXPECT_EQ(new_log_problem(log, false), log + ": exists already (give --force to overwrite it)");
  EXPECT_EQ(new_log_problem(log, true), "");
  EXPECT_EQ(new_log_problem(dir, true), dir + ": a directory, not a log file");
  // A report is checked before the work that writes it, without truncating the one before.
  EXPECT_EQ(why_unwritable(log), "");
  EXPECT_EQ(std::filesystem::file_size(log), 8u);
  EXPECT_EQ(why_unwritable(dir + "/new.json"), "");
  EXPECT_FALSE(std::filesystem::exists(dir + "/new.json"));
  EXPECT_EQ(why_unwritable(dir), "a directory, not a file");
  EXPECT_EQ(why_unwritable(dir + "/missing/new.json"), "no such directory: " + dir + "/missing");
  // Not one of the run's inputs, also by another name: `vitreo-tsp --tour X.tsp X.tsp` wrote
  // the tour over the instance, `vitreo-fit --json` over the scans.
  const std::string other_name = dir + "/./run.lcmlog";
  EXPECT_EQ(why_unwritable(log, {dir + "/scans.csv", other_name}),
            "it is the input " + other_name + " itself");
  EXPECT_EQ(why_unwritable(dir + "/new.json", {log}), "");
  EXPECT_EQ(std::filesystem::file_size(log), 8u);
  std::filesystem::remove_all(dir);
}

TEST(SystemConfig, MisspeltKeyNamesFileLineAndKey) {
  const std::string message =
      error_after_edit("  safety_margin_mm: 0.5", "  safety_margin_mn: 0.5");
  EXPECT_TRUE(std::regex_search(
      message, std::regex(R"(test_edit_\d+\.yaml:\d+: procedure\.safety_margin_mm: missing key)")))
      << message;
  EXPECT_NE(message.find("safety_margin_mn"), std::string::npos) << message;  // suggests the typo
  EXPECT_EQ(message.find('\n'), std::string::npos) << "one line";
}

TEST(SystemConfig, StringWhereANumberBelongs) {
  const std::string message = error_after_edit("  tip_speed_mm_s: 5.0", "  tip_speed_mm_s: fast");
  EXPECT_TRUE(std::regex_search(
      message,
      std::regex(
          R"(\.yaml:\d+: procedure\.tip_speed_mm_s: expected a number in \[[^\]]+\], got "fast")")))
      << message;
}

TEST(SystemConfig, NegativeRate) {
  const std::string message = error_after_edit("  oct_rate_hz: 700.0", "  oct_rate_hz: -700.0");
  EXPECT_TRUE(std::regex_search(
      message, std::regex(R"(\.yaml:\d+: robot_sim\.oct_rate_hz: expected a number)")))
      << message;
  EXPECT_NE(message.find("-700"), std::string::npos) << message;
}

// The tour's costs are a dense matrix: 100,000 stops, which the range once allowed, are 80 GB.
TEST(SystemConfig, TheToursStopsAreBoundedByItsDenseCostMatrix) {
  const std::string old_line = "    max_checkpoints: 400";
  const std::string message = error_after_edit(old_line, "    max_checkpoints: 5001");
  EXPECT_TRUE(std::regex_search(
      message, std::regex(R"(\.yaml:\d+: planner\.tour\.max_checkpoints: expected an integer )"
                          R"(in \[1, 5000\])")))
      << message;
  EXPECT_EQ(error_after_edit(old_line, "    max_checkpoints: 5000"), "");
}

TEST(SystemConfig, KeepAliveOfAnUnchangedModelMustBeatTheSupervisorsTimeout) {
  // 2 Hz: a model every 0.5 s, as long as the supervisor waits for one.
  const std::string message =
      error_after_edit("  unchanged_model_rate_hz: 4.0", "  unchanged_model_rate_hz: 2.0");
  EXPECT_TRUE(std::regex_search(
      message,
      std::regex(R"(\.yaml:\d+: mapper\.unchanged_model_rate_hz: its period must be below)")))
      << message;
  const std::string faster =
      error_after_edit("  unchanged_model_rate_hz: 4.0", "  unchanged_model_rate_hz: 40.0");
  EXPECT_NE(faster.find("mapper.unchanged_model_rate_hz: must not exceed publish_rate_hz"),
            std::string::npos)
      << faster;
}

TEST(SystemConfig, TheSpliceLeadMustBeShorterThanTheSupervisorsTrajectoryAge) {
  // 0.5 s: as old as the supervisor lets a trajectory be.
  const std::string message = error_after_edit("  splice_lead_s: 0.3", "  splice_lead_s: 0.5");
  EXPECT_TRUE(
      std::regex_search(message, std::regex(R"(\.yaml:\d+: planner\.splice_lead_s: must be below )"
                                            R"(supervisor\.trajectory_max_age_s)")))
      << message;
  EXPECT_EQ(error_after_edit("  splice_lead_s: 0.3", "  splice_lead_s: 0.49"), "");
}

TEST(SystemConfig, ADuplicateKeyIsAnErrorNotASilentFirstWins) {
  const std::string message =
      error_after_edit("  knot_spacing_mm: 1.0", "  knot_spacing_mm: 1.0\n  knot_spacing_mm: 7.0");
  EXPECT_TRUE(std::regex_search(
      message,
      std::regex(R"(\.yaml:(\d+): mapper\.knot_spacing_mm: duplicate key \(first at line \d+\))")))
      << message;
}

TEST(SystemConfig, DropoutBurstsTooShortForTheFractionAreAnError) {
  // 90 % lost in bursts of 5: entering one would need a probability of 1.8 per scan (it was
  // clamped to 1, and 83 % were lost).
  std::string text = "    dropout_fraction: 0.9\n    dropout_mean_burst_scans: 5.0";
  const std::string message = error_after_edit(
      "    dropout_fraction: 0.01            # long-run share of A-scans lost ...\n"
      "    dropout_mean_burst_scans: 10.0",
      text);
  EXPECT_TRUE(std::regex_search(
      message, std::regex(R"(\.yaml:\d+: robot_sim\.[a-z_.]*dropout_mean_burst_scans: too short)")))
      << message;
}

TEST(SystemConfig, TheColonysEvaporationMustBePositive) {
  // rho 0 passed the loader and stopped the procedure minutes in, when the tour was planned.
  const std::string message = error_after_edit("    acs_rho: 0.1", "    acs_rho: 0.0");
  EXPECT_TRUE(std::regex_search(
      message, std::regex(R"(\.yaml:\d+: planner\.tour\.acs_rho: expected a number in)")))
      << message;
}

TEST(SystemConfig, ALensAroundTheEntryPointIsAnErrorNamingItsKey) {
  // No lens cone exists then; the nodes stopped at start-up with "lens cone: ..." and no key.
  const std::string message =
      error_after_edit("    centre_mm: [5.780, 0.0, 5.808]", "    centre_mm: [1.0, 0.0, 2.0]");
  EXPECT_TRUE(std::regex_search(
      message,
      std::regex(R"(\.yaml:\d+: procedure\.lens\.centre_mm: the entry point lies inside)")))
      << message;
}

TEST(SystemConfig, ALensOutsideTheEyeOrOfNoSizeIsAnErrorNamingItsKey) {
  // Both ran a whole procedure to DONE with the instrument 2 mm inside the true lens: the planner
  // and the supervisor keep out of the configured lens alone.
  expect_error_after_edit("    centre_mm: [5.780, 0.0, 5.808]", "    centre_mm: [50.0, 0.0, 50.0]",
                          R"(\.yaml:\d+: procedure\.lens\.centre_mm: lies 70\.7\d* mm from the )"
                          R"(entry point, beyond the globe)");
  expect_error_after_edit("    equatorial_radius_mm: 4.6", "    equatorial_radius_mm: 1e-300",
                          R"(\.yaml:\d+: procedure\.lens\.equatorial_radius_mm: expected a )"
                          R"(number in \[2\.5, 6\.5\])");
}

TEST(SystemConfig, ARetractionIntoTheTrocarIsAnErrorNamingItsKey) {
  expect_error_after_edit("  retract_depth_mm: 4.0", "  retract_depth_mm: 0.0",
                          R"(\.yaml:\d+: supervisor\.retract_depth_mm: must be at least )"
                          R"(procedure\.trocar_end_depth_mm \(3\.5 mm\))");
}

TEST(SystemConfig, UnknownKey) {
  const std::string message =
      error_after_edit("  confidence: 0.9999", "  colour: blue\n  confidence: 0.9999");
  EXPECT_TRUE(
      std::regex_search(message, std::regex(R"(\.yaml:\d+: procedure\.colour: unknown key)")))
      << message;
}

TEST(SystemConfig, LineNumberIsTheKeysLine) {
  const std::string text = read_file(kSource + "/config/default.yaml");
  const size_t at = text.find("  oct_rate_hz:");
  const int line =
      1 + static_cast<int>(std::count(text.begin(), text.begin() + static_cast<long>(at), '\n'));
  const std::string message = error_after_edit("  oct_rate_hz: 700.0", "  oct_rate_hz: -1");
  EXPECT_NE(message.find(".yaml:" + std::to_string(line) + ": robot_sim.oct_rate_hz"),
            std::string::npos)
      << message << " (expected line " << line << ")";
}

TEST(SystemConfig, MissingFile) {
  try {
    load_system_config("/nonexistent/vitreo.yaml");
    FAIL() << "no error";
  } catch (const config::Error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/vitreo.yaml"), std::string::npos);
  }
}

TEST(ConfigSection, TypesAndRanges) {
  const config::Section s = config::Section::parse(
      "a: 3\nb: [1, 2, 3]\nc: true\nd: text\ne: 1e400\nf: [1, x]\n", "inline.yaml");
  EXPECT_EQ(s.integer("a", 0, 10), 3);
  EXPECT_EQ(s.vector3("b")[2], 3.0);
  EXPECT_TRUE(s.flag("c"));
  EXPECT_EQ(s.choice("d", {"text", "other"}), "text");
  EXPECT_THROW(s.number("e", -1e9, 1e9), config::Error);  // infinity is not a number here
  EXPECT_THROW(s.numbers("f", 2), config::Error);
  EXPECT_THROW(s.integer("a", 4, 10), config::Error);
  EXPECT_THROW(s.text("missing"), config::Error);
  EXPECT_NO_THROW(s.expect_done());
}

// "expected a list of 3 numbers, got a list" said neither how long the list was nor which of its
// items was wrong.
TEST(ConfigSection, AListSaysItsLengthAndItsBadItem) {
  const config::Section s = config::Section::parse(
      "short: [5.78, 0.0]\nwords: [1, b, 3]\nnested: [1, [2], 3]\n", "lists.yaml");
  const std::pair<const char*, std::string> cases[] = {
      {"short", "lists.yaml:1: short: expected a list of 3 numbers, got a list of 2 items"},
      {"words",
       "lists.yaml:2: words: expected a list of 3 numbers, but item 2 is \"b\", not a "
       "finite number"},
      {"nested",
       "lists.yaml:3: nested: expected a list of 3 numbers, but item 2 is a list of 1 "
       "item, not a finite number"}};
  for (const auto& [key, expected] : cases) {
    try {
      s.vector3(key);
      ADD_FAILURE() << key << " accepted";
    } catch (const config::Error& e) {
      EXPECT_EQ(std::string(e.what()), expected);
    }
  }
}

TEST(ConfigSection, NotYaml) {
  try {
    config::Section::parse("a: [1, 2\nb: 3\n", "broken.yaml");
    FAIL() << "no error";
  } catch (const config::Error& error) {
    EXPECT_NE(std::string(error.what()).find("broken.yaml:"), std::string::npos) << error.what();
  }
}

// yaml-cpp read "seed: 010" as octal 8 and "0x10" as 16; an integer is decimal digits.
TEST(ConfigSection, IntegersAreDecimalDigitsOnly) {
  const config::Section s = config::Section::parse(
      "a: 010\nb: +7\nc: -12\nd: 0x10\ne: 5.0\nf: 1e3\ng: ''\nh: +-5\ni: ' 5'\n", "inline.yaml");
  EXPECT_EQ(s.integer("a", 0, 100), 10);
  EXPECT_EQ(s.integer("b", 0, 100), 7);
  EXPECT_EQ(s.integer("c", -100, 100), -12);
  for (const char* key : {"d", "e", "f", "g", "h", "i"}) {
    try {
      s.integer(key, -100, 100);
      ADD_FAILURE() << key << ": no error";
    } catch (const config::Error& error) {
      EXPECT_NE(std::string(error.what()).find(std::string(": ") + key + ": expected an integer"),
                std::string::npos)
          << error.what();
    }
  }
}

TEST(ConfigSection, AKeyThatIsNoNameIsAnErrorNamingItsLine) {
  // Two of them were "a.: duplicate key".
  try {
    config::Section::parse("a:\n  b: 1\n  [c, d]: 2\n  [e]: 3\n", "keys.yaml");
    FAIL() << "no error";
  } catch (const config::Error& error) {
    EXPECT_EQ(std::string(error.what()),
              "keys.yaml:3: a: a key that is a list or a mapping, not a name");
  }
}

// A second document was ignored: "---" and keys after it changed nothing, without a word.
TEST(ConfigSection, ASecondDocumentIsAnErrorNamingItsLine) {
  try {
    config::Section::parse("a: 1\nb: 2\n---\na: 5\n", "two.yaml");
    FAIL() << "no error";
  } catch (const config::Error& error) {
    EXPECT_NE(std::string(error.what()).find("two.yaml:4: a second YAML document"),
              std::string::npos)
        << error.what();
  }
}

// The robot description: check_urdf accepts it, and a broken one is reported by name.
TEST(RobotDescription, CheckUrdfAccepts) {
  const std::string command = "check_urdf " + kSource + "/config/robot.urdf > /dev/null 2>&1";
  EXPECT_EQ(std::system(command.c_str()), 0) << "check_urdf rejects config/robot.urdf";
}

TEST(RobotDescription, MissingInsertionJointIsNamed) {
  std::string text = read_file(kSource + "/config/robot.urdf");
  const std::regex insertion(R"(<joint name="insertion"[\s\S]*?</joint>)");
  ASSERT_TRUE(std::regex_search(text, insertion));
  text = std::regex_replace(text, insertion, "");
  const std::string path = ::testing::TempDir() + "/no_insertion.urdf";
  std::ofstream(path) << text;
  try {
    RobotModel::load(path);
    FAIL() << "no error";
  } catch (const config::Error& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find("joint 'insertion': missing"), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos);
  }
}

}  // namespace
}  // namespace vitreo
