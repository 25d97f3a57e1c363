#pragma once
// The travel check of a profile against a controller configuration, at start-up (stagectl
// sim, stagectld, check-config): every target and every controlled stop begun during a move
// must come to rest inside limits.position (stagectl/trajectory/travel.hpp). Not real-time
// code.

#include <string>

#include "stagectl/config/config.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

// Throws ConfigError (stagectl/io/config_loader.hpp) for the first start, target or stop
// outside config.limits, naming the profile, the move (its index in schedule.moves(), from 0)
// and where limits.position is set, e.g.
//   profiles/x.yaml: move 3 (to 0.6 m): a controlled stop begun 0.12 s into the move comes to
//   rest at 0.521301 m, outside limits.position [-0.5, 0.5] (config/demo.yaml:12:18)
// Stops are planned with config.trajectory, the bounds the daemon's controlled stop uses.
void check_profile_travel(const ControllerConfig& config, const SetpointSchedule& schedule,
                          const std::string& profile_source);

}  // namespace stagectl
