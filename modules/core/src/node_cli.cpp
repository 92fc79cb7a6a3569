#include "vitreo/core/node_cli.hpp"

#include <cctype>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "vitreo/core/config.hpp"

namespace vitreo {

std::atomic<bool> g_shutdown_requested{false};

namespace {
extern "C" void on_shutdown_signal(int) { g_shutdown_requested.store(true); }

std::string number_text(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

}  // namespace

NumberRule NumberRule::between(double min, double max) {
  NumberRule rule;
  rule.min = min;
  rule.max = max;
  return rule;
}

NumberRule NumberRule::at_least(double min) {
  return between(min, std::numeric_limits<double>::infinity());
}

NumberRule NumberRule::above(double min) {
  NumberRule rule = at_least(min);
  rule.min_open = true;
  return rule;
}

NumberRule NumberRule::whole_number(double min, double max) {
  NumberRule rule = between(min, max);
  rule.whole = true;
  return rule;
}

std::string NumberRule::check(const std::string& text) const {
  double value = 0.0;
  bool parsed = false;
  if (whole) {  // decimal digits, as in the configuration: stod read 0x10 as 16
    long long whole_value = 0;
    parsed = config::parse_decimal_integer(text, &whole_value);
    value = static_cast<double>(whole_value);
  } else {
    parsed = config::parse_decimal_number(text, &value);
  }
  const bool ok = parsed && std::isfinite(value) && (min_open ? value > min : value >= min) &&
                  (max_open ? value < max : value <= max);
  if (ok) return "";
  std::string range;
  const bool has_min = std::isfinite(min), has_max = std::isfinite(max);
  if (has_min && has_max) {
    range = std::string(" in ") + (min_open ? "(" : "[") + number_text(min) + ", " +
            number_text(max) + (max_open ? ")" : "]");
  } else if (has_min) {
    range = (min_open ? " > " : " >= ") + number_text(min);
  } else if (has_max) {
    range = (max_open ? " < " : " <= ") + number_text(max);
  }
  return std::string("must be ") + (whole ? "a whole number" : "a finite number") + range +
         ", got '" + text + "'";
}

void install_shutdown_handlers() {
  struct sigaction action {};
  action.sa_handler = on_shutdown_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

CommandLine::CommandLine(std::string program, std::string summary)
    : program_(std::move(program)), summary_(std::move(summary)) {}

void CommandLine::option(const std::string& name, const std::string& help,
                         const std::string& default_value, bool required) {
  specs_[name] = Spec{help, default_value, true, required};
  order_.push_back(name);
}

void CommandLine::flag(const std::string& name, const std::string& help) {
  specs_[name] = Spec{help, "", false, false};
  order_.push_back(name);
}

void CommandLine::node_options() {
  option("config", "configuration file", kDefaultConfigFile);
  option("lcm-url", "LCM provider URL", kDefaultLcmUrl);
  check("lcm-url", lcm_url_problem);
}

std::string lcm_url_problem(const std::string& url) {
  // LCM takes an empty URL for its own default (or $LCM_DEFAULT_URL): not the bus asked for.
  return url.empty() ? "an empty URL would be LCM's default, not the one meant" : "";
}

void CommandLine::seed_option(const std::string& help, const std::string& default_value) {
  option("seed", help, default_value);
  // The configuration's range exactly (a double would round near 2^63).
  check("seed", [](const std::string& text) -> std::string {
    long long value = 0;
    if (config::parse_decimal_integer(text, &value) && value >= 0) return "";
    return "must be a whole number in [0, 2^63 - 1] (the range of a configuration's seed), got '" +
           text + "'";
  });
}

void CommandLine::check_number(const std::string& name, const NumberRule& rule) {
  check(name, [rule](const std::string& text) { return rule.check(text); });
}

void CommandLine::only_with(const std::string& name, const std::string& other,
                            const std::string& why) {
  add_pair_rule({name, other, why, true});
}

void CommandLine::not_with(const std::string& name, const std::string& other,
                           const std::string& why) {
  add_pair_rule({name, other, why, false});
}

void CommandLine::add_pair_rule(PairRule rule) {
  for (const std::string& option : {rule.name, rule.other}) {
    if (!specs_.count(option)) {
      throw std::logic_error(std::string(rule.together ? "only_with" : "not_with") +
                             ": undeclared option --" + option);
    }
  }
  pair_rules_.push_back(std::move(rule));
}

void CommandLine::check(const std::string& name,
                        std::function<std::string(const std::string&)> check) {
  if (!specs_.count(name) || !specs_.at(name).takes_value) {
    throw std::logic_error("CommandLine::check: --" + name + " is not an option with a value");
  }
  checks_[name].push_back(std::move(check));
}

bool CommandLine::fail(const std::string& message, bool with_usage) {
  std::cerr << program_ << ": " << message << "\n";
  if (with_usage) {
    const std::string text = usage();
    std::cerr << text.substr(0, text.find('\n')) << "  (--help lists the options)\n";
  }
  exit_code_ = 2;
  return false;
}

void CommandLine::allow_positional(const std::string& name, const std::string& help, size_t min,
                                   size_t max) {
  positional_name_ = name;
  positional_help_ = help;
  positional_min_ = min;
  positional_max_ = max;
}

std::string CommandLine::usage() const {
  std::ostringstream out;
  out << "usage: " << program_ << " [options]";
  if (positional_max_ > 0) out << " " << positional_name_;
  out << "\n" << summary_ << "\n\noptions:\n";
  if (positional_max_ > 0) out << "  " << positional_name_ << "  " << positional_help_ << "\n";
  for (const auto& name : order_) {
    const Spec& spec = specs_.at(name);
    out << "  --" << name << (spec.takes_value ? " VALUE" : "") << "  " << spec.help;
    if (spec.takes_value && !spec.default_value.empty())
      out << " (default " << spec.default_value << ")";
    if (spec.required) out << " (required)";
    out << "\n";
  }
  out << "  --help  show this text\n";
  return out.str();
}

bool CommandLine::parse(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::cout << usage();
      exit_code_ = 0;
      return false;
    }
    if (arg.rfind("--", 0) != 0) {
      if (positional_.size() >= positional_max_) {
        return fail("unexpected argument '" + arg + "'", true);
      }
      positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2), value;
    const size_t equals = name.find('=');
    const bool inline_value = equals != std::string::npos;
    if (inline_value) {
      value = name.substr(equals + 1);
      name = name.substr(0, equals);
    }
    auto spec = specs_.find(name);
    if (spec == specs_.end()) return fail("unknown option --" + name, true);
    if (!spec->second.takes_value && inline_value) {
      // --require-done=no must not quietly mean --require-done.
      return fail("option --" + name + " takes no value, got '" + arg + "'");
    }
    if (spec->second.takes_value && !inline_value) {
      if (i + 1 >= argc) return fail("option --" + name + " needs a value");
      // `--config --quiet` is a forgotten value, not a file named "--quiet".
      if (std::string(argv[i + 1]).rfind("--", 0) == 0) {
        return fail("option --" + name + " needs a value, got the option " + argv[i + 1]);
      }
      value = argv[++i];
    }
    // The last of two would win unseen (a script's default and the user's own, say).
    if (values_.count(name)) return fail("option --" + name + " given twice");
    values_[name] = spec->second.takes_value ? value : "1";
  }
  for (const auto& [name, spec] : specs_) {
    if (spec.required && !values_.count(name)) {
      return fail("option --" + name + " is required (see --help)");
    }
  }
  for (const PairRule& rule : pair_rules_) {
    if (is_set(rule.name) && is_set(rule.other) != rule.together) {
      return fail("--" + rule.name + (rule.together ? ": only with --" : ": not with --") +
                  rule.other + " (" + rule.why + ")");
    }
  }
  for (const auto& [name, checks] : checks_) {
    const std::string& value = get(name);
    if (value.empty() && !is_set(name)) continue;  // an optional option's default: not given
    for (const auto& check : checks) {
      const std::string complaint = check(value);
      if (!complaint.empty()) return fail("--" + name + ": " + complaint);
    }
  }
  // `--eye=` fell back to the configuration's eye and `--log=` recorded nothing, unsaid.
  for (const auto& [name, value] : values_) {
    const Spec& spec = specs_.at(name);
    if (spec.takes_value && value.empty()) {
      std::string hint;
      if (!spec.required) {
        hint = spec.default_value.empty()
                   ? " (leave the option out instead)"
                   : " (leave the option out for its default, '" + spec.default_value + "')";
      }
      return fail("--" + name + ": an empty value" + hint);
    }
  }
  if (positional_.size() < positional_min_) {
    return fail("missing " + positional_name_ + " (see --help)");
  }
  return true;
}

const std::string& CommandLine::get(const std::string& name) const {
  auto value = values_.find(name);
  if (value != values_.end()) return value->second;
  return specs_.at(name).default_value;
}

bool CommandLine::is_set(const std::string& name) const { return values_.count(name) > 0; }

double CommandLine::get_number(const std::string& name) const {
  const std::string& text = get(name);
  double value = 0.0;
  if (!config::parse_decimal_number(text, &value)) {
    throw std::invalid_argument("--" + name + ": expected a number, got '" + text + "'");
  }
  return value;
}

int64_t CommandLine::get_whole(const std::string& name) const {
  long long value = 0;
  if (!config::parse_decimal_integer(get(name), &value)) {
    throw std::invalid_argument("--" + name + ": expected a whole number, got '" + get(name) + "'");
  }
  return static_cast<int64_t>(value);
}

}  // namespace vitreo
