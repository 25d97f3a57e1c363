#pragma once
// The travel check of a profile against a controller configuration, at start-up (stagectl
// sim, stagectld, check-config): every target and every controlled stop begun during a move
// must come to rest inside limits.position (stagectl/trajectory/travel.hpp). Not real-time
// code.

#include <span>
#include <string>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/trajectory/machine_profile.hpp"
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

// The same check of a machine profile, per axis along the path (check_machine_schedule_travel):
// axis_configs are the axes' configurations (axis_config of each, in the machine's order), whose
// trajectory bounds plan the stop along the path and whose limits.position bound each axis.
// Throws ConfigError for the first violation, naming the move, its targets and the axis, e.g.
//   profiles/xy.yaml: move 0 (to x=0.4, y=0.45 m): axis y: a controlled stop along the path
//   begun 0.2 s into the move comes to rest at 0.5013 m, outside limits.position [-0.5, 0.5]
//   (config/xy.yaml:30:18)
void check_machine_profile_travel(std::span<const ControllerConfig> axis_configs,
                                  const std::vector<std::string>& axis_names,
                                  const MachineSchedule& schedule,
                                  const std::string& profile_source);

}  // namespace stagectl
