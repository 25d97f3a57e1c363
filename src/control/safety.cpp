#include "stagectl/control/safety.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "stagectl/protocol/messages.hpp"

namespace stagectl {

std::string_view safety_cause_name(SafetyCause cause) {
  switch (cause) {
    case SafetyCause::kNone:
      return "none";
#define STAGECTL_X(name, json, category, unit) \
  case SafetyCause::name:                      \
    return json;
      STAGECTL_SAFETY_CAUSES(STAGECTL_X)
#undef STAGECTL_X
  }
  return "unknown";
}

std::string_view safety_cause_unit(SafetyCause cause) {
  switch (cause) {
    case SafetyCause::kNone:
      return "";
#define STAGECTL_X(name, json, category, unit) \
  case SafetyCause::name:                      \
    return unit;
      STAGECTL_SAFETY_CAUSES(STAGECTL_X)
#undef STAGECTL_X
  }
  return "";
}

StopCategory stop_category(SafetyCause cause) {
  switch (cause) {
    case SafetyCause::kNone:
      return StopCategory::kImmediate;
#define STAGECTL_X(name, json, category, unit) \
  case SafetyCause::name:                      \
    return category == 0 ? StopCategory::kImmediate : StopCategory::kControlled;
      STAGECTL_SAFETY_CAUSES(STAGECTL_X)
#undef STAGECTL_X
  }
  return StopCategory::kImmediate;
}

SafetyMonitor::SafetyMonitor(const SafetyLimits& limits) : limits_(limits) {
  if (limits.encoder_timeout_cycles < 1) {
    throw std::invalid_argument("safety.encoder_timeout_cycles must be ≥ 1, got " +
                                std::to_string(limits.encoder_timeout_cycles));
  }
  if (limits.force_limit_cycles < 1) {
    throw std::invalid_argument("safety force_limit_cycles must be ≥ 1, got " +
                                std::to_string(limits.force_limit_cycles));
  }
}

void SafetyMonitor::rt_trip(std::int64_t cycle, SafetyCause cause, double value) noexcept {
  if (latched()) return;  // the first cause stays latched
  latch_ = SafetyLatch{cause == SafetyCause::kNone ? SafetyCause::kExternal : cause, cycle, value};
  last_trip_ = latch_;
  ++trips_;
}

void SafetyMonitor::rt_clear() noexcept {
  latch_ = SafetyLatch{};
  missed_cycles_ = 0;
  saturated_cycles_ = 0;
}

SafetyDecision SafetyMonitor::rt_update(std::int64_t cycle, const SafetyInput& input) noexcept {
  const bool was_latched = latched();

  SafetyCause cause = SafetyCause::kNone;
  double value = 0.0;
  if (input.encoder_fresh) {
    // Samples lost right before this one were consecutive missed cycles.
    const int lost = std::max(0, input.lost_samples);
    if (missed_cycles_ + lost >= limits_.encoder_timeout_cycles) {
      cause = SafetyCause::kEncoderTimeout;
      value = missed_cycles_ + lost;
    }
    missed_cycles_ = 0;
    if (cause != SafetyCause::kNone) {
    } else if (input.encoder_status & EncoderStatus::kEncoderFault) {
      cause = SafetyCause::kEncoderFault;
      value = input.encoder_status;
    } else if (input.encoder_status & EncoderStatus::kDriveFault) {
      cause = SafetyCause::kDriveFault;
      value = input.encoder_status;
    }
  } else if (input.missed_cycles > 0 &&
             (missed_cycles_ += input.missed_cycles) >= limits_.encoder_timeout_cycles) {
    cause = SafetyCause::kEncoderTimeout;
    value = missed_cycles_;
  }

  // Conditions of the closed loop, meaningful only while it is closed.
  if (input.closed && cause == SafetyCause::kNone) {
    const double error = std::fabs(input.following_error);
    const double force = std::fabs(input.force_demand);
    if (limits_.following_error_limit > 0.0 &&
        !(error <= limits_.following_error_limit)) {  // NaN trips too
      cause = SafetyCause::kFollowingError;
      value = input.following_error;
    } else if (limits_.force_limit > 0.0 && !(force < limits_.force_limit) &&
               ++saturated_cycles_ >= limits_.force_limit_cycles) {
      cause = SafetyCause::kForceLimit;
      value = input.force_demand;
    } else if (limits_.following_error_warning > 0.0 && error > limits_.following_error_warning) {
      cause = SafetyCause::kFollowingErrorWarning;
      value = input.following_error;
    }
    if (limits_.force_limit > 0.0 && force < limits_.force_limit) saturated_cycles_ = 0;
  }

  if (cause != SafetyCause::kNone) rt_trip(cycle, cause, value);
  SafetyDecision decision;
  decision.latched = latched();
  decision.tripped = !was_latched && decision.latched;
  decision.detected = cause;
  return decision;
}

}  // namespace stagectl
