#pragma once
// Strict YAML configuration. Every key a program expects must be present with the right type
// and in range, and every key present must be one the program reads. Each violation is an
// Error whose one-line message names the file, the line, the key and what was expected:
//
//   config/default.yaml:14: mapper.publish_rate_hz: expected a number in [1, 50], got -3
//
// Usage: read every field from a Section, then call expect_done() on the root.

#include <array>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace YAML {
class Node;
}

namespace vitreo::config {

/// Bad user input in a configuration file or value (thrown at setup, never in a loop).
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A number as an error message shows it: six significant digits, as printf's %g.
std::string format_number(double value);

/// The whole text as a decimal integer: an optional sign, then digits only (no blanks, no 0x,
/// no exponent; "010" is ten). False if it is not one or does not fit. The one reading of
/// integers for configuration files and command lines: yaml-cpp read "010" as octal 8, and
/// std::stod "0x10" as 16.
bool parse_decimal_integer(const std::string& text, long long* value);

/// The whole text as a finite decimal number: an optional sign, digits with an optional point,
/// an optional exponent ("2", "-0.5", "1e3"); no blanks, no 0x, no inf or nan. False if it is
/// not one. Command lines read numbers so, as the configuration does (std::stod took "0x2" as 2).
bool parse_decimal_number(const std::string& text, double* value);

class Section {
 public:
  /// Loads a YAML file whose top level is a mapping. Throws Error naming the file.
  /// `what` names the kind of file in the error when it cannot be read.
  static Section load_file(const std::string& path, const std::string& what = "configuration file");
  /// Parses YAML text; `name` stands for the file in messages and `directory` resolves paths.
  static Section parse(const std::string& text, const std::string& name,
                       const std::string& directory = ".");

  ~Section();
  Section(const Section&);
  Section& operator=(const Section&);

  bool has(const std::string& key) const;
  Section section(const std::string& key) const;

  double number(const std::string& key, double min, double max) const;  // inclusive range
  double positive(const std::string& key) const;                        // > 0, finite
  double non_negative(const std::string& key) const;                    // >= 0, finite
  int64_t integer(const std::string& key, int64_t min, int64_t max) const;
  bool flag(const std::string& key) const;
  std::string text(const std::string& key) const;
  std::string choice(const std::string& key, const std::vector<std::string>& choices) const;
  /// A path relative to this file's directory, resolved; the file must exist.
  std::string existing_file(const std::string& key) const;
  /// A path relative to this file's directory, resolved; it need not exist.
  std::string path(const std::string& key) const;
  /// A list of exactly `count` finite numbers.
  std::vector<double> numbers(const std::string& key, size_t count) const;
  std::array<double, 3> vector3(const std::string& key) const;

  /// Throws an Error for the first key present in the file that nobody read.
  void expect_done() const;

  /// "file:line: dotted.key" for messages about key (line of the key if present).
  std::string where(const std::string& key) const;
  /// Throws an Error "file:line: dotted.key: what".
  [[noreturn]] void fail(const std::string& key, const std::string& what) const;

  const std::string& file_name() const;
  const std::string& directory() const;
  std::string dotted(const std::string& key) const;

 private:
  struct Shared;
  Section(std::shared_ptr<Shared> shared, std::unique_ptr<YAML::Node> node, std::string prefix);
  YAML::Node value(const std::string& key) const;  // marks key as read; throws if missing
  [[noreturn]] void fail_value(const std::string& key, const std::string& expected) const;

  std::shared_ptr<Shared> shared_;
  std::unique_ptr<YAML::Node> node_;
  std::string prefix_;  // dotted path of this section, empty at the root
};

}  // namespace vitreo::config
