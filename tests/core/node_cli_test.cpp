// The command line's usage errors: each is found by parse(), names the option and exits 2.
#include "vitreo/core/node_cli.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace vitreo {
namespace {

// Parses args (the program's name first); on failure *error is what parse() printed.
bool parse(CommandLine* cli, std::vector<std::string> args, std::string* error = nullptr) {
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  ::testing::internal::CaptureStderr();
  const bool ok = cli->parse(static_cast<int>(argv.size()), argv.data());
  const std::string printed = ::testing::internal::GetCapturedStderr();
  if (error) *error = printed;
  return ok;
}

NumberRule positive() {
  NumberRule rule;
  rule.min = 0.0;
  rule.min_open = true;
  return rule;
}

// `vitreo-report --require-done=no` used to enforce --require-done.
TEST(CommandLine, AValueOnAFlagIsAnErrorNamingIt) {
  CommandLine cli("prog", "test");
  cli.flag("require-done", "fail unless DONE");
  std::string error;
  EXPECT_FALSE(parse(&cli, {"prog", "--require-done=no"}, &error));
  EXPECT_EQ(cli.exit_code(), 2);
  EXPECT_NE(error.find("--require-done takes no value"), std::string::npos) << error;
  EXPECT_FALSE(cli.is_set("require-done"));

  CommandLine fine("prog", "test");
  fine.flag("require-done", "fail unless DONE");
  EXPECT_TRUE(parse(&fine, {"prog", "--require-done"}));
  EXPECT_TRUE(fine.is_set("require-done"));
}

// `vitreo-world --config --quiet` read a configuration file named "--quiet", and of
// `--iterations 5 --iterations 6` the last won without a word.
TEST(CommandLine, AForgottenValueAndARepeatedOptionAreErrorsNamingThem) {
  const auto make = [] {
    CommandLine cli("prog", "test");
    cli.option("config", "file", "default.yaml");
    cli.option("iterations", "count", "1");
    cli.flag("quiet", "quiet");
    return cli;
  };
  const std::pair<std::vector<std::string>, std::string> cases[] = {
      {{"prog", "--config", "--quiet"}, "option --config needs a value, got the option --quiet"},
      {{"prog", "--iterations", "5", "--iterations", "6"}, "option --iterations given twice"},
      {{"prog", "--iterations=5", "--iterations", "6"}, "option --iterations given twice"},
      {{"prog", "--quiet", "--quiet"}, "option --quiet given twice"},
      {{"prog", "--config="}, "--config: an empty value"},
      {{"prog", "--config", ""}, "--config: an empty value"}};
  for (const auto& [args, expected] : cases) {
    CommandLine cli = make();
    std::string error;
    EXPECT_FALSE(parse(&cli, args, &error)) << expected;
    EXPECT_EQ(cli.exit_code(), 2);
    EXPECT_NE(error.find(expected), std::string::npos) << error;
  }
  CommandLine fine = make();
  EXPECT_TRUE(parse(&fine, {"prog", "--config", "eye.yaml", "--quiet", "--iterations", "-3"}));
  EXPECT_EQ(fine.get("config"), "eye.yaml");
  EXPECT_EQ(fine.get("iterations"), "-3");  // one dash is a value (a negative number)
}

// vitreo-world --force without --log exited 1 as if a file had failed.
TEST(CommandLine, AFlagThatOnlyQualifiesAnotherIsAUsageErrorAlone) {
  auto make = [] {
    CommandLine cli("prog", "test");
    cli.option("log", "log file", "");
    cli.flag("force", "overwrite the log");
    cli.only_with("force", "log", "it lets the log overwrite a file");
    return cli;
  };
  CommandLine alone = make();
  std::string error;
  EXPECT_FALSE(parse(&alone, {"prog", "--force"}, &error));
  EXPECT_EQ(alone.exit_code(), 2);
  EXPECT_NE(error.find("prog: --force: only with --log (it lets the log overwrite a file)"),
            std::string::npos)
      << error;
  CommandLine both = make();
  EXPECT_TRUE(parse(&both, {"prog", "--force", "--log", "x.lcmlog"}, &error)) << error;
  CommandLine neither = make();
  EXPECT_TRUE(parse(&neither, {"prog"}, &error)) << error;
}

// `vitreo-world --quiet --verbose` was accepted, and printed nothing.
TEST(CommandLine, FlagsThatContradictEachOtherAreAUsageErrorTogether) {
  auto make = [] {
    CommandLine cli("prog", "test");
    cli.flag("quiet", "no progress lines");
    cli.flag("verbose", "longer progress lines");
    cli.not_with("verbose", "quiet", "--quiet prints no progress line to say more in");
    return cli;
  };
  CommandLine both = make();
  std::string error;
  EXPECT_FALSE(parse(&both, {"prog", "--quiet", "--verbose"}, &error));
  EXPECT_EQ(both.exit_code(), 2);
  EXPECT_NE(error.find("prog: --verbose: not with --quiet (--quiet prints no progress line to say "
                       "more in)"),
            std::string::npos)
      << error;
  for (const char* one : {"--quiet", "--verbose"}) {
    CommandLine alone = make();
    EXPECT_TRUE(parse(&alone, {"prog", one}, &error)) << one << ": " << error;
  }
}

// `vitreo-ctl --lcm-url= status` asked LCM's default bus, and said it found no supervisor "on ".
TEST(CommandLine, AnEmptyLcmUrlIsAUsageError) {
  CommandLine cli("prog", "test");
  cli.node_options();
  std::string error;
  EXPECT_FALSE(parse(&cli, {"prog", "--lcm-url="}, &error));
  EXPECT_EQ(cli.exit_code(), 2);
  EXPECT_NE(error.find("--lcm-url: an empty URL would be LCM's default"), std::string::npos)
      << error;
  CommandLine fine("prog", "test");
  fine.node_options();
  EXPECT_TRUE(parse(&fine, {"prog", "--lcm-url", "memq://"}));
}

TEST(CommandLine, AnUnknownOptionPrintsTheUsageLine) {
  CommandLine cli("prog", "test");
  cli.option("ticks", "ticks", "1");
  std::string error;
  EXPECT_FALSE(parse(&cli, {"prog", "--tick", "5"}, &error));
  EXPECT_EQ(cli.exit_code(), 2);
  EXPECT_NE(error.find("unknown option --tick"), std::string::npos) << error;
  EXPECT_NE(error.find("usage: prog [options]"), std::string::npos) << error;
}

// vitreo-log-check --speed 0 / -1 / nan switched the rate check off; --timeout-s 1e300 of
// vitreo-ctl overflowed the clock.
TEST(CommandLine, NumberRulesRejectNonFiniteAndOutOfRangeValuesNamingTheOption) {
  NumberRule fraction;
  fraction.min = 0.0;
  fraction.max = 1.0;
  fraction.max_open = true;
  // Numbers as the configuration reads them: std::stod took "0x2" as 2 and "infinity" as inf.
  for (const std::string bad :
       {"0", "-1", "nan", "inf", "infinity", "abc", "", " 2", "2 ", "2x", "0x2", "++2", "1e999"}) {
    CommandLine cli("prog", "test");
    cli.option("speed", "factor", "1");
    cli.check_number("speed", positive());
    std::string error;
    EXPECT_FALSE(parse(&cli, {"prog", "--speed", bad}, &error)) << bad;
    EXPECT_EQ(cli.exit_code(), 2) << bad;
    EXPECT_NE(error.find("prog: --speed: must be a finite number > 0, got '" + bad + "'"),
              std::string::npos)
        << error;
  }
  for (const std::string good : {"2", "+2", "0.5", ".5", "2.", "1e1", "2.5E-1"}) {
    CommandLine cli("prog", "test");
    cli.option("speed", "factor", "1");
    cli.check_number("speed", positive());
    std::string error;
    EXPECT_TRUE(parse(&cli, {"prog", "--speed", good}, &error)) << good << ": " << error;
    EXPECT_DOUBLE_EQ(cli.get_number("speed"), std::stod(good)) << good;
  }
  for (const std::string bad : {"1", "nan", "-0.1", "1.5"}) {
    CommandLine cli("prog", "test");
    cli.option("tolerance", "relative", "0.1");
    cli.check_number("tolerance", fraction);
    std::string error;
    EXPECT_FALSE(parse(&cli, {"prog", "--tolerance=" + bad}, &error)) << bad;
    EXPECT_NE(error.find("--tolerance: must be a finite number in [0, 1), got"), std::string::npos)
        << error;
  }
  CommandLine cli("prog", "test");
  cli.option("speed", "factor", "1");
  cli.option("tolerance", "relative", "0.1");
  cli.check_number("speed", positive());
  cli.check_number("tolerance", fraction);
  EXPECT_TRUE(parse(&cli, {"prog", "--speed", "1e-3", "--tolerance", "0"}));
  EXPECT_DOUBLE_EQ(cli.get_number("speed"), 1e-3);
  CommandLine defaults("prog", "test");
  defaults.option("speed", "factor", "1");
  defaults.check_number("speed", positive());
  EXPECT_TRUE(parse(&defaults, {"prog"}));  // the default is checked too, and fine
}

// vitreo-world --seed -1 wrapped to 2^64 - 1, 1.7 became 1 and nan 2^63; 0x10 was 16 and 1e3
// a thousand (decimal digits, as in the configuration).
TEST(CommandLine, TheSeedIsAWholeNumberOrTheConfigurationsWhenNotGiven) {
  for (const std::string bad :
       {"-1", "1.7", "nan", "9223372036854775808", "abc", "", "0x10", "1e3", "+-5", "3.0"}) {
    CommandLine cli("prog", "test");
    cli.seed_option("seed");
    std::string error;
    EXPECT_FALSE(parse(&cli, {"prog", "--seed", bad}, &error)) << bad;
    EXPECT_EQ(cli.exit_code(), 2);
    EXPECT_NE(error.find("--seed: must be a whole number in [0, 2^63 - 1] (the range of a "
                         "configuration's seed), got '" +
                         bad + "'"),
              std::string::npos)
        << error;
  }
  CommandLine given("prog", "test");
  given.seed_option("seed");
  EXPECT_TRUE(parse(&given, {"prog", "--seed", "9223372036854775807"}));  // 2^63 - 1, exactly
  EXPECT_EQ(given.get_whole("seed"), INT64_MAX);
  CommandLine octal_looking("prog", "test");
  octal_looking.seed_option("seed");
  EXPECT_TRUE(parse(&octal_looking, {"prog", "--seed", "010"}));
  EXPECT_EQ(octal_looking.get_whole("seed"), 10);
  CommandLine absent("prog", "test");
  absent.seed_option("seed");
  EXPECT_TRUE(parse(&absent, {"prog"}));
  EXPECT_TRUE(absent.get("seed").empty());
  CommandLine with_default("prog", "test");  // vitreo-tsp's, which reads no configuration
  with_default.seed_option("seed", "1");
  EXPECT_TRUE(parse(&with_default, {"prog"}));
  EXPECT_EQ(with_default.get_whole("seed"), 1);
}

TEST(CommandLine, ACustomCheckNamesTheOption) {
  CommandLine cli("prog", "test");
  cli.option("sizes", "comma-separated", "");
  cli.check("sizes", [](const std::string& v) { return v == "ok" ? "" : "not ok: " + v; });
  std::string error;
  EXPECT_FALSE(parse(&cli, {"prog", "--sizes", "10,x"}, &error));
  EXPECT_NE(error.find("prog: --sizes: not ok: 10,x"), std::string::npos) << error;
  EXPECT_THROW(cli.check("nothing", [](const std::string&) { return std::string(); }),
               std::logic_error);
}

}  // namespace
}  // namespace vitreo
