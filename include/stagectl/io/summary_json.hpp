#pragma once
// The JSON documents the programs print: the `stagectl sim` summary (the daemon's is
// daemon_summary_json in stagectl/runtime/daemon.hpp). Not real-time code.

#include <string>

#include "stagectl/config/config.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {

// `stagectl sim --json`: errors, settling, θ (final, initial, optimal), learning; wall_s is
// the wall-clock time the simulation took.
std::string sim_summary_json(const SimResult& r, const ControllerConfig& config, double wall_s);

}  // namespace stagectl
