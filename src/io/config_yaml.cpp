// The strict YAML reader behind the configuration loader (see config_yaml.hpp).

#include "config_yaml.hpp"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

namespace stagectl::config_yaml {

std::string location(const std::string& file, const YAML::Mark& mark) {
  if (mark.is_null() || mark.line < 0 || mark.column < 0) return file;
  // yaml-cpp counts lines and columns from 0; editors and compilers count from 1.
  return file + ":" + std::to_string(mark.line + 1) + ":" + std::to_string(mark.column + 1);
}

void fail_at(const std::string& file, const YAML::Mark& mark, const std::string& path,
             const std::string& message) {
  throw ConfigError(location(file, mark) + ": " + (path.empty() ? "(document)" : path) + ": " +
                    message);
}

YAML::Node parse_document(const std::string& text, const std::string& file) {
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    // e.msg is yaml-cpp's description without its own (1-based) position prefix.
    throw ConfigError(location(file, e.mark) + ": (yaml): malformed YAML: " + e.msg);
  }
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    throw ConfigError(path + ": cannot open: " + std::strerror(err));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw ConfigError(path + ": read error");
  return text.str();
}

// --- Value -----------------------------------------------------------------------------------

Value::Value(const std::string* file, YAML::Node node, std::string path)
    : file_(file), node_(std::move(node)), path_(std::move(path)) {}

YAML::Mark Value::mark() const {
  return node_.Mark();
}

void Value::fail(const std::string& message) const {
  fail_at(*file_, mark(), path_, message);
}

std::string Value::kind() const {
  switch (node_.Type()) {
    case YAML::NodeType::Map:
      return "a mapping";
    case YAML::NodeType::Sequence:
      return "a sequence";
    case YAML::NodeType::Null:
      return "no value";
    case YAML::NodeType::Undefined:
      return "nothing";
    case YAML::NodeType::Scalar:
      if (node_.Tag() == "!") return "the quoted string \"" + node_.Scalar() + "\"";
      return "'" + node_.Scalar() + "'";
  }
  return "an unknown node";
}

namespace {

// A plain (unquoted) scalar: a quoted "1.0" is a string, and a string is not a number.
bool plain_scalar(const YAML::Node& node) {
  return node.Type() == YAML::NodeType::Scalar && node.Tag() != "!";
}

// Decimal integers only: yaml-cpp's own conversion reads "010" as octal.
std::optional<std::int64_t> parse_int(const std::string& text) {
  std::string_view s = text;
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  std::int64_t value = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (ec == std::errc() && end == s.data() + s.size() && !s.empty()) return value;
  // Accept integral floating-point spellings such as 1.0e6 for a bit rate.
  char* stop = nullptr;
  const double x = std::strtod(text.c_str(), &stop);
  if (stop != text.c_str() && *stop == '\0' && std::isfinite(x) && std::floor(x) == x &&
      std::fabs(x) <= 9.007199254740992e15) {
    return static_cast<std::int64_t>(x);
  }
  return std::nullopt;
}

}  // namespace

double Value::number(const Range& range) const {
  const std::string allowed = "must be " + range.describe();
  if (!plain_scalar(node_)) fail(allowed + " (got " + kind() + ")");
  double x = 0.0;
  if (!YAML::convert<double>::decode(node_, x)) fail(allowed + " (got " + kind() + ")");
  if (!range.contains(x)) fail(allowed + " (got " + num(x) + ")");
  return x;
}

std::int64_t Value::integer(const IntRange& range) const {
  const std::string allowed = "must be " + range.describe();
  if (!plain_scalar(node_)) fail(allowed + " (got " + kind() + ")");
  const auto value = parse_int(node_.Scalar());
  if (!value) fail(allowed + " (got " + kind() + ")");
  if (*value < range.lo || *value > range.hi) {
    fail(allowed + " (got " + std::to_string(*value) + ")");
  }
  return *value;
}

std::uint64_t Value::unsigned_integer() const {
  const std::string allowed = "must be a non-negative integer";
  if (!plain_scalar(node_)) fail(allowed + " (got " + kind() + ")");
  std::string_view s = node_.Scalar();
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  std::uint64_t value = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (ec == std::errc() && end == s.data() + s.size() && !s.empty()) return value;
  const auto signed_value = parse_int(node_.Scalar());
  if (signed_value && *signed_value >= 0) return static_cast<std::uint64_t>(*signed_value);
  fail(allowed + " in [0, 18446744073709551615] (got " + kind() + ")");
}

bool Value::boolean() const {
  bool b = false;
  if (!plain_scalar(node_) || !YAML::convert<bool>::decode(node_, b)) {
    fail("must be true or false (got " + kind() + ")");
  }
  return b;
}

std::string Value::string() const {
  if (node_.Type() != YAML::NodeType::Scalar) fail("must be a string (got " + kind() + ")");
  return node_.Scalar();
}

std::size_t Value::choice(std::initializer_list<std::string_view> words) const {
  return choice(std::vector<std::string>(words.begin(), words.end()));
}

std::size_t Value::choice(const std::vector<std::string>& list) const {
  const std::string allowed = "must be one of: " + join(list);
  if (node_.Type() != YAML::NodeType::Scalar) fail(allowed + " (got " + kind() + ")");
  for (std::size_t i = 0; i < list.size(); ++i) {
    if (node_.Scalar() == list[i]) return i;
  }
  fail(allowed + " (got " + kind() + ")");
}

std::vector<Value> Value::sequence(const std::string& what) const {
  if (!node_.IsSequence()) fail("must be a sequence of " + what + " (got " + kind() + ")");
  std::vector<Value> items;
  items.reserve(node_.size());
  for (std::size_t i = 0; i < node_.size(); ++i) {
    items.emplace_back(file_, node_[i], path_ + "[" + std::to_string(i) + "]");
  }
  return items;
}

std::vector<double> Value::numbers(const Range& range) const {
  std::vector<double> out;
  for (const Value& item : sequence("numbers, each " + range.describe())) {
    out.push_back(item.number(range));
  }
  return out;
}

Eigen::MatrixXd Value::matrix(Eigen::Index rows, Eigen::Index cols) const {
  const std::string shape = std::to_string(rows) + "x" + std::to_string(cols);
  const std::string what = "rows (a " + shape + " matrix as a list of lists of finite numbers)";
  const std::vector<Value> row_values = sequence(what);
  if (static_cast<Eigen::Index>(row_values.size()) != rows) {
    fail("must have " + std::to_string(rows) + " rows (a " + shape + " matrix), got " +
         std::to_string(row_values.size()));
  }
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index r = 0; r < rows; ++r) {
    const Value& row = row_values[static_cast<std::size_t>(r)];
    const std::vector<double> entries = row.numbers(any());
    if (static_cast<Eigen::Index>(entries.size()) != cols) {
      row.fail("must have " + std::to_string(cols) + " entries (a " + shape + " matrix), got " +
               std::to_string(entries.size()));
    }
    for (Eigen::Index c = 0; c < cols; ++c) m(r, c) = entries[static_cast<std::size_t>(c)];
  }
  return m;
}

Map Value::map(std::initializer_list<std::string_view> allowed) const {
  return Map(*this, std::vector<std::string>(allowed.begin(), allowed.end()));
}

Map Value::map(const std::vector<std::string>& allowed) const {
  return Map(*this, allowed);
}

// --- Map -------------------------------------------------------------------------------------

Map::Map(const Value& value, std::vector<std::string> allowed)
    : value_(value), allowed_(std::move(allowed)) {
  const YAML::Node& node = value_.node();
  if (!node.IsMap()) {
    value_.fail("must be a mapping with keys: " + allowed_text() + " (got " + value_.kind() + ")");
  }
  std::vector<std::string> seen;
  for (auto it = node.begin(); it != node.end(); ++it) {
    const YAML::Node key = it->first;  // a copy: the iterator yields a temporary pair
    const std::string key_path_prefix = value_.path().empty() ? "" : value_.path() + ".";
    if (!key.IsScalar()) {
      fail_at(value_.file(), key.Mark(), value_.path(),
              "keys must be plain words; allowed keys: " + allowed_text());
    }
    const std::string& name = key.Scalar();
    if (std::find(allowed_.begin(), allowed_.end(), name) == allowed_.end()) {
      fail_at(value_.file(), key.Mark(), key_path_prefix + name,
              "unknown key '" + name + "'; allowed keys: " + allowed_text());
    }
    // yaml-cpp keeps both copies of a repeated key; which one wins is unspecified, so refuse.
    if (std::find(seen.begin(), seen.end(), name) != seen.end()) {
      fail_at(value_.file(), key.Mark(), key_path_prefix + name,
              "duplicate key '" + name + "'; each key may appear once");
    }
    seen.push_back(name);
  }
}

std::string Map::allowed_text() const {
  return join(allowed_);
}

std::vector<std::string> Map::keys() const {
  std::vector<std::string> out;
  for (auto it = value_.node().begin(); it != value_.node().end(); ++it) {
    out.push_back(it->first.Scalar());
  }
  return out;
}

bool Map::has(std::string_view key) const {
  const YAML::Node& node = value_.node();
  for (auto it = node.begin(); it != node.end(); ++it) {
    if (it->first.Scalar() == key) return true;
  }
  return false;
}

std::optional<Value> Map::find(std::string_view key) const {
  const YAML::Node& node = value_.node();
  for (auto it = node.begin(); it != node.end(); ++it) {
    if (it->first.Scalar() == key) {
      const std::string prefix = value_.path().empty() ? "" : value_.path() + ".";
      return Value(&value_.file(), it->second, prefix + std::string(key));
    }
  }
  return std::nullopt;
}

Value Map::require(std::string_view key) const {
  auto found = find(key);
  if (!found) {
    const std::string prefix = value_.path().empty() ? "" : value_.path() + ".";
    // A missing key has no position of its own: point at the mapping that should hold it.
    fail_at(value_.file(), value_.mark(), prefix + std::string(key),
            "missing required key '" + std::string(key) + "'; allowed keys: " + allowed_text());
  }
  return *found;
}

double Map::number(std::string_view key, const Range& range) const {
  return require(key).number(range);
}

double Map::number_or(std::string_view key, const Range& range, double fallback) const {
  const auto found = find(key);
  return found ? found->number(range) : fallback;
}

std::int64_t Map::integer_or(std::string_view key, const IntRange& range,
                             std::int64_t fallback) const {
  const auto found = find(key);
  return found ? found->integer(range) : fallback;
}

bool Map::boolean_or(std::string_view key, bool fallback) const {
  const auto found = find(key);
  return found ? found->boolean() : fallback;
}

}  // namespace stagectl::config_yaml
