#include "vitreo/core/config.hpp"

#include <yaml-cpp/yaml.h>

#include <cctype>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <map>
#include <sstream>

#include "vitreo/core/files.hpp"

namespace vitreo::config {

struct Section::Shared {
  std::string file;
  std::string directory;
  std::set<std::string> read_keys;  // dotted paths
};

namespace {

int edit_distance(const std::string& a, const std::string& b) {
  std::vector<int> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = static_cast<int>(j);
  for (size_t i = 1; i <= a.size(); ++i) {
    int diagonal = row[0];
    row[0] = static_cast<int>(i);
    for (size_t j = 1; j <= b.size(); ++j) {
      const int substitution = diagonal + (a[i - 1] == b[j - 1] ? 0 : 1);
      diagonal = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, substitution});
    }
  }
  return row[b.size()];
}

std::string describe(const YAML::Node& node) {
  if (node.IsScalar()) return "\"" + node.Scalar() + "\"";
  if (node.IsSequence())
    return "a list of " + std::to_string(node.size()) + (node.size() == 1 ? " item" : " items");
  if (node.IsMap()) return "a mapping";
  return "nothing";
}

// yaml-cpp keeps both of two equal keys and lookups find the first: a later line that means to
// override an earlier one would be ignored without a word. And a key must be a name: "[a, b]: 1"
// named itself "procedure.", as an unknown or a duplicate key.
void reject_duplicate_keys(const YAML::Node& node, const std::string& file,
                           const std::string& prefix) {
  if (node.IsSequence()) {
    for (size_t i = 0; i < node.size(); ++i) {
      reject_duplicate_keys(node[i], file, prefix + "[" + std::to_string(i) + "]");
    }
    return;
  }
  if (!node.IsMap()) return;
  std::map<std::string, int> first_line;
  for (const auto& entry : node) {
    const int line = entry.first.Mark().line + 1;
    if (!entry.first.IsScalar()) {
      throw Error(file + ":" + std::to_string(line) + ": " +
                  (prefix.empty() ? "a key" : prefix + ": a key") +
                  " that is a list or a mapping, not a name");
    }
    const std::string key = entry.first.Scalar();
    const std::string dotted = prefix.empty() ? key : prefix + "." + key;
    const auto [at, inserted] = first_line.emplace(key, line);
    if (!inserted) {
      throw Error(file + ":" + std::to_string(line) + ": " + dotted +
                  ": duplicate key (first at line " + std::to_string(at->second) + ")");
    }
    reject_duplicate_keys(entry.second, file, dotted);
  }
}

// The one document of a file: yaml-cpp's Load reads the first and ignores the rest, so a second
// one (a stray "---" and keys after it) would be dropped without a word.
YAML::Node only_document(const std::vector<YAML::Node>& documents, const std::string& name) {
  if (documents.size() > 1) {
    throw Error(name + ":" + std::to_string(documents[1].Mark().line + 1) +
                ": a second YAML document (after '---'): a configuration is one mapping of keys");
  }
  return documents.empty() ? YAML::Node() : documents.front();
}

}  // namespace

bool parse_decimal_integer(const std::string& text, long long* value) {
  // from_chars takes a leading '-' but no '+': one '+' before a digit is skipped, no more.
  const bool plus =
      text.size() > 1 && text[0] == '+' && std::isdigit(static_cast<unsigned char>(text[1]));
  const char* first = text.data() + (plus ? 1 : 0);
  const char* last = text.data() + text.size();
  long long result = 0;
  const auto [end, error] = std::from_chars(first, last, result, 10);
  if (first == last || error != std::errc() || end != last) return false;
  *value = result;
  return true;
}

bool parse_decimal_number(const std::string& text, double* value) {
  // from_chars in the general format reads no hex; like the integers, it takes no '+' itself.
  const bool plus = text.size() > 1 && text[0] == '+' &&
                    (std::isdigit(static_cast<unsigned char>(text[1])) || text[1] == '.');
  const char* first = text.data() + (plus ? 1 : 0);
  const char* last = text.data() + text.size();
  double result = 0.0;
  const auto [end, error] = std::from_chars(first, last, result, std::chars_format::general);
  if (first == last || error != std::errc() || end != last || !std::isfinite(result)) return false;
  *value = result;
  return true;
}

std::string format_number(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

Section::Section(std::shared_ptr<Shared> shared, std::unique_ptr<YAML::Node> node,
                 std::string prefix)
    : shared_(std::move(shared)), node_(std::move(node)), prefix_(std::move(prefix)) {}

Section::~Section() = default;
Section::Section(const Section& other)
    : shared_(other.shared_),
      node_(std::make_unique<YAML::Node>(*other.node_)),
      prefix_(other.prefix_) {}
Section& Section::operator=(const Section& other) {
  shared_ = other.shared_;
  node_ = std::make_unique<YAML::Node>(*other.node_);
  prefix_ = other.prefix_;
  return *this;
}

Section Section::parse(const std::string& text, const std::string& name,
                       const std::string& directory) {
  auto shared = std::make_shared<Shared>();
  shared->file = name;
  shared->directory = directory;
  YAML::Node root;
  try {
    root = only_document(YAML::LoadAll(text), name);
  } catch (const YAML::Exception& error) {
    throw Error(name + ":" + std::to_string(error.mark.line + 1) +
                ": not valid YAML: " + error.msg);
  }
  if (!root.IsMap()) throw Error(name + ":1: expected a mapping of keys at the top level");
  reject_duplicate_keys(root, name, "");
  return Section(shared, std::make_unique<YAML::Node>(root), "");
}

Section Section::load_file(const std::string& path, const std::string& what) {
  if (const std::string why = why_unreadable(path); !why.empty()) {
    throw Error(path + ": cannot read " + what + " (" + why + ")");
  }
  YAML::Node root;
  try {
    root = only_document(YAML::LoadAllFromFile(path), path);
  } catch (const YAML::BadFile&) {
    throw Error(path + ": cannot read " + what);
  } catch (const YAML::Exception& error) {
    throw Error(path + ":" + std::to_string(error.mark.line + 1) +
                ": not valid YAML: " + error.msg);
  }
  if (!root.IsMap()) throw Error(path + ":1: expected a mapping of keys at the top level");
  reject_duplicate_keys(root, path, "");
  auto shared = std::make_shared<Shared>();
  shared->file = path;
  shared->directory = std::filesystem::path(path).parent_path().string();
  if (shared->directory.empty()) shared->directory = ".";
  return Section(shared, std::make_unique<YAML::Node>(root), "");
}

const std::string& Section::file_name() const { return shared_->file; }
const std::string& Section::directory() const { return shared_->directory; }

std::string Section::dotted(const std::string& key) const {
  return prefix_.empty() ? key : prefix_ + "." + key;
}

std::string Section::where(const std::string& key) const {
  int line = node_->Mark().line;
  for (const auto& entry : *node_) {
    if (entry.first.Scalar() == key) {
      line = entry.first.Mark().line;
      break;
    }
  }
  return shared_->file + ":" + std::to_string(line + 1) + ": " + dotted(key);
}

void Section::fail(const std::string& key, const std::string& what) const {
  throw Error(where(key) + ": " + what);
}

void Section::fail_value(const std::string& key, const std::string& expected) const {
  const YAML::Node found = (*node_)[key];
  fail(key, "expected " + expected + ", got " + describe(found));
}

bool Section::has(const std::string& key) const { return static_cast<bool>((*node_)[key]); }

YAML::Node Section::value(const std::string& key) const {
  const YAML::Node found = (*node_)[key];
  if (!found) {
    std::string message = "missing key";
    for (const auto& entry : *node_) {
      const std::string& present = entry.first.Scalar();
      if (edit_distance(present, key) <= 2 && !shared_->read_keys.count(dotted(present))) {
        message += " (is '" + present + "' a misspelling of it?)";
        break;
      }
    }
    fail(key, message);
  }
  shared_->read_keys.insert(dotted(key));
  return found;
}

Section Section::section(const std::string& key) const {
  YAML::Node found = value(key);
  if (!found.IsMap()) fail_value(key, "a mapping of keys");
  return Section(shared_, std::make_unique<YAML::Node>(found), dotted(key));
}

double Section::number(const std::string& key, double min, double max) const {
  const YAML::Node found = value(key);
  double result = 0.0;
  const std::string range = "[" + format_number(min) + ", " + format_number(max) + "]";
  if (!found.IsScalar() || !YAML::convert<double>::decode(found, result) ||
      !std::isfinite(result)) {
    fail_value(key, "a number in " + range);
  }
  if (result < min || result > max) fail_value(key, "a number in " + range);
  return result;
}

double Section::positive(const std::string& key) const {
  const YAML::Node found = value(key);
  double result = 0.0;
  if (!found.IsScalar() || !YAML::convert<double>::decode(found, result) ||
      !std::isfinite(result) || result <= 0.0) {
    fail_value(key, "a positive number");
  }
  return result;
}

double Section::non_negative(const std::string& key) const {
  const YAML::Node found = value(key);
  double result = 0.0;
  if (!found.IsScalar() || !YAML::convert<double>::decode(found, result) ||
      !std::isfinite(result) || result < 0.0) {
    fail_value(key, "a number >= 0");
  }
  return result;
}

int64_t Section::integer(const std::string& key, int64_t min, int64_t max) const {
  const YAML::Node found = value(key);
  long long result = 0;
  const std::string range = "[" + std::to_string(min) + ", " + std::to_string(max) + "]";
  if (!found.IsScalar() || !parse_decimal_integer(found.Scalar(), &result)) {
    fail_value(key, "an integer in " + range);
  }
  if (result < min || result > max) fail_value(key, "an integer in " + range);
  return result;
}

bool Section::flag(const std::string& key) const {
  const YAML::Node found = value(key);
  bool result = false;
  if (!found.IsScalar() || !YAML::convert<bool>::decode(found, result)) {
    fail_value(key, "true or false");
  }
  return result;
}

std::string Section::text(const std::string& key) const {
  const YAML::Node found = value(key);
  if (!found.IsScalar()) fail_value(key, "a string");
  return found.Scalar();
}

std::string Section::choice(const std::string& key, const std::vector<std::string>& choices) const {
  const std::string result = text(key);
  std::string list;
  for (const auto& c : choices) {
    if (c == result) return result;
    list += (list.empty() ? "" : " | ") + c;
  }
  fail_value(key, "one of " + list);
}

std::string Section::path(const std::string& key) const {
  const std::string relative = text(key);
  if (relative.empty()) fail_value(key, "a file path");
  const std::filesystem::path p(relative);
  return (p.is_absolute() ? p : std::filesystem::path(shared_->directory) / p)
      .lexically_normal()
      .string();
}

std::string Section::existing_file(const std::string& key) const {
  const std::string resolved = path(key);
  if (const std::string why = why_unreadable(resolved); !why.empty()) {
    fail(key, (why == "no such file" ? why : "cannot read (" + why + ")") + ": " + resolved);
  }
  return resolved;
}

std::vector<double> Section::numbers(const std::string& key, size_t count) const {
  const YAML::Node found = value(key);
  const std::string expected = "a list of " + std::to_string(count) + " numbers";
  if (!found.IsSequence() || found.size() != count) fail_value(key, expected);
  std::vector<double> result;
  for (const auto& item : found) {
    double v = 0.0;
    if (!item.IsScalar() || !YAML::convert<double>::decode(item, v) || !std::isfinite(v)) {
      fail(key, "expected " + expected + ", but item " + std::to_string(result.size() + 1) +
                    " is " + describe(item) + ", not a finite number");
    }
    result.push_back(v);
  }
  return result;
}

std::array<double, 3> Section::vector3(const std::string& key) const {
  const std::vector<double> v = numbers(key, 3);
  return {v[0], v[1], v[2]};
}

void Section::expect_done() const {
  for (const auto& entry : *node_) {
    const std::string key = entry.first.Scalar();
    const std::string path = dotted(key);
    if (!shared_->read_keys.count(path)) {
      throw Error(shared_->file + ":" + std::to_string(entry.first.Mark().line + 1) + ": " + path +
                  ": unknown key");
    }
    if (entry.second.IsMap()) {
      Section(shared_, std::make_unique<YAML::Node>(entry.second), path).expect_done();
    }
  }
}

}  // namespace vitreo::config
