#pragma once
// Small, exact text matchers for the tests' checks of messages and exposition formats.
// std::regex is not used: GCC 12 warns (-Wmaybe-uninitialized, an error here) inside
// <regex>'s own automaton when the tests are built with the sanitizers.
// Header-only, pure functions; any thread.

#include <cctype>
#include <optional>
#include <string>
#include <string_view>

namespace stagectl::test_support {

// Skips one or more decimal digits at `pos`; npos when there is none.
inline std::size_t skip_digits(std::string_view text, std::size_t pos) {
  const std::size_t first = pos;
  while (pos < text.size() && std::isdigit(static_cast<unsigned char>(text[pos]))) ++pos;
  return pos == first ? std::string_view::npos : pos;
}

// Whether `text` is MAJOR.MINOR.PATCH, three runs of decimal digits.
inline bool is_version_triplet(std::string_view text) {
  std::size_t pos = 0;
  for (int field = 0; field < 3; ++field) {
    if (field > 0) {
      if (pos >= text.size() || text[pos] != '.') return false;
      ++pos;
    }
    pos = skip_digits(text, pos);
    if (pos == std::string_view::npos) return false;
  }
  return pos == text.size();
}

// Whether `text` starts with "PATH:LINE:COLUMN: " followed by `then` (the form of a
// configuration error: the file, its line and column, then the key path).
inline bool starts_with_place(std::string_view text, std::string_view path,
                              std::string_view then = {}) {
  if (text.substr(0, path.size()) != path) return false;
  std::size_t pos = path.size();
  for (int field = 0; field < 2; ++field) {
    if (pos >= text.size() || text[pos] != ':') return false;
    pos = skip_digits(text, pos + 1);
    if (pos == std::string_view::npos) return false;
  }
  if (text.substr(pos, 2) != ": ") return false;
  return text.substr(pos + 2, then.size()) == then;
}

// A Prometheus metric or label name: [a-zA-Z_:][a-zA-Z0-9_:]* (labels: no ':').
inline std::size_t skip_name(std::string_view text, std::size_t pos, bool colon_allowed) {
  const auto name_char = [&](char c, bool first) {
    const auto u = static_cast<unsigned char>(c);
    return std::isalpha(u) || c == '_' || (colon_allowed && c == ':') ||
           (!first && std::isdigit(u));
  };
  const std::size_t first = pos;
  while (pos < text.size() && name_char(text[pos], pos == first)) ++pos;
  return pos == first ? std::string_view::npos : pos;
}

// A sample value of the text exposition format: NaN, +Inf, -Inf or a decimal number.
inline bool is_prometheus_value(std::string_view v) {
  if (v == "NaN" || v == "+Inf" || v == "-Inf") return true;
  std::size_t pos = 0;
  if (pos < v.size() && v[pos] == '-') ++pos;
  pos = skip_digits(v, pos);
  if (pos == std::string_view::npos) return false;
  if (pos < v.size() && v[pos] == '.') {
    pos = skip_digits(v, pos + 1);
    if (pos == std::string_view::npos) return false;
  }
  if (pos < v.size() && (v[pos] == 'e' || v[pos] == 'E')) {
    ++pos;
    if (pos < v.size() && (v[pos] == '+' || v[pos] == '-')) ++pos;
    pos = skip_digits(v, pos);
    if (pos == std::string_view::npos) return false;
  }
  return pos == v.size();
}

// The metric name of a sample line `name{label="value",...} value`; nullopt when the line is not
// one.
inline std::optional<std::string> prometheus_sample_name(std::string_view line) {
  const std::size_t name_end = skip_name(line, 0, true);
  if (name_end == std::string_view::npos) return std::nullopt;
  std::size_t pos = name_end;
  if (pos < line.size() && line[pos] == '{') {
    ++pos;
    for (bool first = true;; first = false) {
      if (!first) {
        if (pos < line.size() && line[pos] == '}') break;
        if (pos >= line.size() || line[pos] != ',') return std::nullopt;
        ++pos;
      }
      pos = skip_name(line, pos, false);
      if (pos == std::string_view::npos || line.substr(pos, 2) != "=\"") return std::nullopt;
      pos += 2;
      while (pos < line.size() && line[pos] != '"') pos += line[pos] == '\\' ? 2 : 1;
      if (pos >= line.size()) return std::nullopt;
      ++pos;  // the closing quote
    }
    ++pos;  // the closing brace
  }
  if (pos >= line.size() || line[pos] != ' ') return std::nullopt;
  if (!is_prometheus_value(line.substr(pos + 1))) return std::nullopt;
  return std::string(line.substr(0, name_end));
}

// For "# TYPE name kind" and "# HELP name text": the name (and, for TYPE, the kind in `kind`).
inline std::optional<std::string> prometheus_comment_name(std::string_view line,
                                                          std::string_view keyword,
                                                          std::string* rest = nullptr) {
  const std::string prefix = "# " + std::string(keyword) + " ";
  if (line.substr(0, prefix.size()) != prefix) return std::nullopt;
  const std::size_t end = skip_name(line, prefix.size(), true);
  if (end == std::string_view::npos || end >= line.size() || line[end] != ' ' ||
      end + 1 == line.size()) {
    return std::nullopt;
  }
  if (rest != nullptr) *rest = std::string(line.substr(end + 1));
  return std::string(line.substr(prefix.size(), end - prefix.size()));
}

}  // namespace stagectl::test_support
