#pragma once
// Command-line plumbing shared by every node executable: option parsing with clear errors,
// the default LCM URL, and a shutdown flag set by SIGINT/SIGTERM.

#include <atomic>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <string>
#include <vector>

namespace vitreo {

/// Default LCM URL: UDP multicast that never leaves the machine (TTL 0) with a receive buffer
/// large enough for the biggest message burst (Linux does not enlarge it otherwise).
inline constexpr char kDefaultLcmUrl[] = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=16777216";

/// Default configuration file, relative to the working directory (the tools run from the
/// repository root).
inline constexpr char kDefaultConfigFile[] = "config/default.yaml";

/// What parse() requires of a number option's value: finite, within [min, max] (an open end
/// excludes its bound), and with whole = true a whole number. An optional option's empty
/// default is not checked when the option is not given.
struct NumberRule {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_open = false, max_open = false;
  bool whole = false;

  static NumberRule between(double min, double max);  // [min, max]
  static NumberRule at_least(double min);             // [min, infinity)
  static NumberRule above(double min);                // (min, infinity)
  /// The whole numbers in [min, max] (at most 9e15, below 2^53: every one is a double).
  static NumberRule whole_number(double min, double max = kMaxWholeNumber);
  static constexpr double kMaxWholeNumber = 9.0e15;
  /// "" if text is a number this rule accepts, else what is wrong, e.g. "must be a finite number
  /// in [0, 1), got 'nan'".
  std::string check(const std::string& text) const;
};

/// A small declarative parser for --name VALUE and --flag options. Every usage error (an
/// unknown option, a missing or unwanted value, a value that is itself an option, an option
/// given twice, a value its rule rejects) is found by parse(),
/// which names the option and sets exit code 2; an error later (a file) is the program's (1).
class CommandLine {
 public:
  CommandLine(std::string program, std::string summary);

  /// Declares --name VALUE with a default (empty default and required = true: must be given).
  void option(const std::string& name, const std::string& help, const std::string& default_value,
              bool required = false);
  /// Declares --name without a value.
  void flag(const std::string& name, const std::string& help);
  /// Declares the common --config and --lcm-url options.
  void node_options();
  /// Declares --seed: a whole number in [0, 2^63 - 1], the configuration's range. When it is
  /// not given, default_value (by default empty: the configuration's seed); read a number with
  /// get_whole("seed").
  void seed_option(const std::string& help, const std::string& default_value = "");

  /// parse() rejects a value of the declared option --name that rule does not accept.
  void check_number(const std::string& name, const NumberRule& rule);
  /// parse() rejects a value of --name for which check returns a complaint (not "").
  void check(const std::string& name, std::function<std::string(const std::string&)> check);
  /// parse() rejects --name given without --other ("--name: only with --other (why)").
  void only_with(const std::string& name, const std::string& other, const std::string& why);
  /// parse() rejects --name given with --other ("--name: not with --other (why)").
  void not_with(const std::string& name, const std::string& other, const std::string& why);

  /// Parses argv and checks every value given or defaulted against its check_number / check
  /// rules. On --help prints usage and returns false with exit_code 0; on an error prints one
  /// line naming the option (an unknown option or argument: and the usage line) and returns
  /// false with exit_code 2. A flag given a value (--flag=no) is an error.
  bool parse(int argc, char** argv);
  int exit_code() const { return exit_code_; }

  const std::string& get(const std::string& name) const;
  double get_number(const std::string& name) const;  // throws std::invalid_argument
  /// A whole number (checked by parse() with a NumberRule::whole_number rule). Throws
  /// std::invalid_argument if it is not one.
  int64_t get_whole(const std::string& name) const;
  bool is_set(const std::string& name) const;
  const std::vector<std::string>& positional() const { return positional_; }
  void allow_positional(const std::string& name, const std::string& help, size_t min, size_t max);
  std::string usage() const;

 private:
  bool fail(const std::string& message, bool with_usage = false);

  struct Spec {
    std::string help;
    std::string default_value;
    bool takes_value = true;
    bool required = false;
  };
  std::string program_, summary_;
  std::map<std::string, Spec> specs_;
  std::vector<std::string> order_;
  std::map<std::string, std::string> values_;
  std::map<std::string, std::vector<std::function<std::string(const std::string&)>>> checks_;
  struct PairRule {
    std::string name, other, why;
    bool together = true;  // only together (only_with), else never together (not_with)
  };
  std::vector<PairRule> pair_rules_;
  void add_pair_rule(PairRule rule);
  std::vector<std::string> positional_;
  std::string positional_name_, positional_help_;
  size_t positional_min_ = 0, positional_max_ = 0;
  int exit_code_ = 0;
};

/// The check of an --lcm-url value: "" if usable, else why not (an empty URL).
std::string lcm_url_problem(const std::string& url);

/// Set to true by SIGINT or SIGTERM once install_shutdown_handlers() has run.
extern std::atomic<bool> g_shutdown_requested;
void install_shutdown_handlers();

}  // namespace vitreo
