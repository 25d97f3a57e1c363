#pragma once
// Component settings derived from the validated configuration (more than one key feeds each).
// Pure; runs at start-up, never on the loop thread.

#include "stagectl/config/config.hpp"
#include "stagectl/control/safety.hpp"

namespace stagectl {

// The limits from the configuration (safety.*, feedback.force_limit, loop.rate_hz).
// Throws std::invalid_argument on a non-positive timeout.
SafetyLimits safety_limits_from_config(const ControllerConfig& config);

}  // namespace stagectl
