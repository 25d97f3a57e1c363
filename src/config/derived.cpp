#include "stagectl/config/derived.hpp"

#include <algorithm>
#include <cmath>

namespace stagectl {

SafetyLimits safety_limits_from_config(const ControllerConfig& config) {
  SafetyLimits limits;
  limits.encoder_timeout_cycles = config.safety.encoder_timeout_cycles;
  limits.following_error_limit = config.safety.following_error_limit;
  limits.force_limit = config.feedback.force_limit;
  return limits;
}

}  // namespace stagectl
