#pragma once
// Private to src/io: a strict reader over yaml-cpp nodes that remembers where every value came
// from. Every failure throws ConfigError as
//   <file>:<line>:<col>: <key.path>: <message>
// with 1-based line and column (yaml-cpp's Mark is 0-based) and a message that states what is
// allowed. Used only at configuration time; allocates and throws freely.

#include <yaml-cpp/yaml.h>

#include <Eigen/Dense>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl::config_yaml {

// "file:line:col" (1-based), or just "file" when the mark is unknown.
std::string location(const std::string& file, const YAML::Mark& mark);
using schema::approx;
using schema::join;
using schema::num;

[[noreturn]] void fail_at(const std::string& file, const YAML::Mark& mark, const std::string& path,
                          const std::string& message);

// Parses a whole document; malformed YAML becomes ConfigError at yaml-cpp's position.
YAML::Node parse_document(const std::string& text, const std::string& file);
// Reads a file; a missing or unreadable file is a ConfigError naming it.
std::string read_file(const std::string& path);

using schema::above_below;
using schema::any;
using schema::closed;
using schema::IntRange;
using schema::nonnegative;
using schema::positive;
using schema::Range;

class Map;

// One node and the key path that reached it.
class Value {
 public:
  Value(const std::string* file, YAML::Node node, std::string path);

  const YAML::Node& node() const { return node_; }
  const std::string& path() const { return path_; }
  const std::string& file() const { return *file_; }
  YAML::Mark mark() const;
  [[noreturn]] void fail(const std::string& message) const;
  // What the node is, for "got …" in messages.
  std::string kind() const;

  double number(const Range& range) const;
  std::int64_t integer(const IntRange& range) const;
  std::uint64_t unsigned_integer() const;
  bool boolean() const;
  std::string string() const;
  // One of the given words; returns its index.
  std::size_t choice(std::initializer_list<std::string_view> words) const;
  std::size_t choice(const std::vector<std::string>& words) const;

  // A sequence; each element's path is path[i].
  std::vector<Value> sequence(const std::string& what) const;
  std::vector<double> numbers(const Range& range) const;
  // A list of lists of finite numbers, each row `cols` long when cols ≥ 0.
  Eigen::MatrixXd matrix(Eigen::Index rows, Eigen::Index cols) const;

  Map map(std::initializer_list<std::string_view> allowed) const;
  Map map(const std::vector<std::string>& allowed) const;

 private:
  const std::string* file_;
  YAML::Node node_;
  std::string path_;
};

// A mapping checked against its allowed keys: unknown and duplicate keys are errors.
class Map {
 public:
  Map(const Value& value, std::vector<std::string> allowed);

  bool has(std::string_view key) const;
  std::optional<Value> find(std::string_view key) const;
  Value require(std::string_view key) const;  // missing: error at this mapping
  const Value& value() const { return value_; }
  [[noreturn]] void fail(const std::string& message) const { value_.fail(message); }
  // The keys present, in file order.
  std::vector<std::string> keys() const;

  double number(std::string_view key, const Range& range) const;  // required
  double number_or(std::string_view key, const Range& range, double fallback) const;
  std::int64_t integer_or(std::string_view key, const IntRange& range, std::int64_t fallback) const;
  bool boolean_or(std::string_view key, bool fallback) const;

 private:
  std::string allowed_text() const;
  Value value_;
  std::vector<std::string> allowed_;
};

}  // namespace stagectl::config_yaml
