#pragma once
// The profile file of a machine (docs/configuration.md, "Machine profiles"): coordinated moves
// with per-axis targets,
//   start: {x: 0.0, y: 0.0}
//   moves:
//     - {to: {x: 0.1, y: 0.05}, dwell: 0.05}
//     - {to: {y: 0.0}, dwell: 0.05, bounds: {y: {velocity: 0.5, acceleration: 10, ...}}}
//   repeat: 1
//   initial_dwell: 0.0
// read for the machine's axis names (in the machine's order). An axis a move does not name
// holds; an axis `start` does not name starts at 0 (start_position's default). A single-axis
// profile file (`to: 0.1`, start_position, random) stays valid for a one-axis machine and reads
// as load_profile does. At start-up only; every error is a ConfigError that names the file,
// line, column and key path and says what is allowed.

#include <string>
#include <vector>

#include "stagectl/trajectory/machine_profile.hpp"

namespace stagectl {

MachineProfileSpec load_machine_profile(const std::string& path,
                                        const std::vector<std::string>& axis_names);
MachineProfileSpec parse_machine_profile(const std::string& yaml_text,
                                         const std::vector<std::string>& axis_names,
                                         const std::string& source_name = "<string>");

}  // namespace stagectl
