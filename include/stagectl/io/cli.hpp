#pragma once
// Command-line number parsing shared by stagectl, stagectld and stagectl-emu: a value that is
// not a finite number in the allowed range, or not whole where a count is expected, is a
// usage error (exit status 2) naming the option and what is allowed.

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace stagectl {

struct CliUsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

inline double parse_cli_number(const std::string& option, const std::string& text,
                               double min = -std::numeric_limits<double>::max(),
                               double max = std::numeric_limits<double>::max(),
                               bool whole = false) {
  double value = 0.0;
  bool parsed = false;
  try {
    std::size_t used = 0;
    value = std::stod(text, &used);
    parsed = used == text.size() && std::isfinite(value);
  } catch (const std::exception&) {
  }
  const auto allowed = [&] {
    std::string s = whole ? "a whole number" : "a finite number";
    if (min > -std::numeric_limits<double>::max()) s += " >= " + std::to_string(min);
    if (max < std::numeric_limits<double>::max()) s += " and <= " + std::to_string(max);
    return s;
  };
  if (!parsed || value < min || value > max || (whole && value != std::floor(value))) {
    throw CliUsageError(option + ": '" + text + "' is not allowed (must be " + allowed() + ")");
  }
  return value;
}

}  // namespace stagectl
