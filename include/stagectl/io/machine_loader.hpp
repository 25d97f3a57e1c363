#pragma once
// YAML → a validated MachineConfig (docs/machine.md), once, at start-up. A file with drives:
// and axes: is a machine file; any other is today's single-axis file, read by
// load_controller_config and returned as a machine of one (machine_of_one). Errors are
// ConfigError naming the file, line, column and key path: a per-axis or per-drive key at the
// top level of a machine file says where it belongs; the map must be square, as many drives
// as axes, finite and well conditioned; names are [a-z][a-z0-9_]* and unique. Every axis's
// view (axis_config) passes the single-axis file's checks, blamed at the machine file's keys.

#include <string>
#include <vector>

#include "stagectl/config/machine.hpp"
#include "stagectl/io/config_loader.hpp"

namespace stagectl {

MachineConfig load_machine_config(const std::string& path);
MachineConfig parse_machine_config(const std::string& yaml_text,
                                   const std::string& source_name = "<string>");

// The plant of each axis of `machine`, in its axis order. A machine's plant file holds
// `axes: {NAME: <today's plant file>, ...}` with one entry per axis; today's plant file is the
// plant of a machine of one axis.
std::vector<PlantParams> load_machine_plant(const std::string& path, const MachineConfig& machine);
std::vector<PlantParams> parse_machine_plant(const std::string& yaml_text,
                                             const MachineConfig& machine,
                                             const std::string& source_name = "<string>");

}  // namespace stagectl
