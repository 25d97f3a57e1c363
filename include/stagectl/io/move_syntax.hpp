#pragma once
// The command line's coordinated move target, `x=0.1,y=0.05`: absolute targets [m] for some of
// the machine's axes (an axis not named holds). Pure text parsing, for the CLI and the daemon's
// move command; not real-time code.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace stagectl {

struct AxisTargets {
  // One entry per axis of the machine, in its order; nullopt: the axis is not named (holds).
  std::vector<std::optional<double>> target;
  // Empty when parsed; else what is wrong and what is allowed, e.g.
  //   "unknown axis 'z' in 'z=0.1'; the machine's axes: x, y"
  std::string error;
  bool ok() const { return error.empty(); }
};

// Comma-separated `axis=position` pairs; spaces around names, numbers and commas are ignored.
// Errors: empty text or an empty pair, a pair without '=', an unknown axis, an axis named twice,
// a position that is not a finite decimal number.
AxisTargets parse_axis_targets(std::string_view text, const std::vector<std::string>& axis_names);

}  // namespace stagectl
