#include "stagectl/io/move_syntax.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "stagectl/schema/field.hpp"

namespace stagectl {

namespace {

std::string_view trim(std::string_view s) {
  const auto space = [](char c) { return c == ' ' || c == '\t'; };
  while (!s.empty() && space(s.front())) s.remove_prefix(1);
  while (!s.empty() && space(s.back())) s.remove_suffix(1);
  return s;
}

// A finite decimal number, the whole text (an optional leading '+' or '-').
std::optional<double> parse_number(std::string_view s) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty() || s.front() == '+') return std::nullopt;
  double x = 0.0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), x);
  if (ec != std::errc() || end != s.data() + s.size() || !std::isfinite(x)) return std::nullopt;
  return x;
}

}  // namespace

AxisTargets parse_axis_targets(std::string_view text, const std::vector<std::string>& axis_names) {
  AxisTargets out;
  out.target.assign(axis_names.size(), std::nullopt);
  const std::string allowed = "the machine's axes: " + schema::join(axis_names);
  const std::string form = "give axis=position pairs separated by commas, e.g. " +
                           (axis_names.empty() ? std::string("x") : axis_names.front()) + "=0.1";
  const auto failed = [&](std::string message) {
    out.target.assign(axis_names.size(), std::nullopt);
    out.error = std::move(message);
    return out;
  };
  if (trim(text).empty()) return failed("no target: " + form + " (" + allowed + ")");
  std::size_t begin = 0;
  while (begin <= text.size()) {
    const std::size_t comma = std::min(text.find(',', begin), text.size());
    const std::string_view pair = trim(text.substr(begin, comma - begin));
    begin = comma + 1;
    if (pair.empty())
      return failed("an empty axis=position pair in '" + std::string(text) + "': " + form);
    std::string quoted = "'";  // appended: "'" + std::string(pair) trips GCC 12's -Wrestrict
    quoted.append(pair).append("'");
    const std::size_t eq = pair.find('=');
    if (eq == std::string_view::npos) {
      return failed("no '=' in " + quoted + ": " + form + " (" + allowed + ")");
    }
    const std::string_view name = trim(pair.substr(0, eq));
    const std::string_view value = trim(pair.substr(eq + 1));
    const auto it = std::find(axis_names.begin(), axis_names.end(), name);
    if (it == axis_names.end()) {
      return failed((name.empty() ? std::string("no axis name")
                                  : "unknown axis '" + std::string(name) + "'") +
                    " in " + quoted + "; " + allowed);
    }
    const auto axis = static_cast<std::size_t>(it - axis_names.begin());
    if (out.target[axis]) {
      return failed("axis '" + std::string(name) + "' named twice (in " + quoted +
                    "); each axis may appear once");
    }
    const auto x = parse_number(value);
    if (!x) {
      return failed("the position of axis '" + std::string(name) + "' in " + quoted +
                    " must be a finite number in metres (got '" + std::string(value) + "')");
    }
    out.target[axis] = *x;
  }
  return out;
}

}  // namespace stagectl
