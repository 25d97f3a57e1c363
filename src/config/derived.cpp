#include "stagectl/config/derived.hpp"

#include <algorithm>
#include <cmath>

namespace stagectl {

SafetyLimits safety_limits_from_config(const ControllerConfig& config) {
  SafetyLimits limits;
  limits.encoder_timeout_cycles = config.safety.encoder_timeout_cycles;
  limits.following_error_limit = config.safety.following_error_limit;
  limits.force_limit = config.feedback.force_limit;
  if (config.safety.auto_clear_s > 0.0) {
    limits.auto_clear_cycles =
        std::max<std::int64_t>(1, std::llround(config.safety.auto_clear_s * config.loop.rate_hz));
  }
  return limits;
}

}  // namespace stagectl
