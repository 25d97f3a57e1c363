#pragma once
// `stagectl sim --json` for a machine of several axes (docs/machine.md): the summary header
// once (stagectl/io/summary_json.hpp), then "axes": {NAME: that axis's summary as a single
// axis's run reports it, without the header}, the machine's stop_reason and its first fault
// ("safety" with the axis it came from). A machine of one prints the single-axis summary
// (sim_summary_json) instead, unchanged. Not real-time code.

#include <string>

#include "stagectl/config/machine.hpp"

namespace stagectl {

struct MachineSimResult;  // stagectl/sim/simulator.hpp

std::string machine_sim_summary_json(const MachineSimResult& r, const MachineConfig& machine,
                                     double wall_s);

}  // namespace stagectl
