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
    case SafetyCause::kEncoderTimeout:
      return "encoder_timeout";
    case SafetyCause::kEncoderFault:
      return "encoder_fault";
    case SafetyCause::kDriveFault:
      return "drive_fault";
    case SafetyCause::kFollowingError:
      return "following_error";
    case SafetyCause::kForceLimit:
      return "force_limit";
    case SafetyCause::kExternal:
      return "external";
  }
  return "unknown";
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
  if (limits.auto_clear_cycles < 0) {
    throw std::invalid_argument("safety.auto_clear_s must be ≥ 0");
  }
}

void SafetyMonitor::rt_trip(std::int64_t cycle, SafetyCause cause, double value) noexcept {
  healthy_cycles_ = 0;
  if (safe_state()) return;  // the first cause stays latched
  latch_ = SafetyLatch{cause == SafetyCause::kNone ? SafetyCause::kExternal : cause, cycle, value};
  last_trip_ = latch_;
  ++trips_;
}

void SafetyMonitor::clear() noexcept {
  latch_ = SafetyLatch{};
  missed_cycles_ = 0;
  saturated_cycles_ = 0;
  healthy_cycles_ = 0;
}

SafetyDecision SafetyMonitor::rt_update(std::int64_t cycle, const SafetyInput& input) noexcept {
  const bool was_safe = safe_state();

  // Conditions that keep the drive unsafe whatever state we are in.
  SafetyCause cause = SafetyCause::kNone;
  double value = 0.0;
  if (input.encoder_fresh) {
    missed_cycles_ = 0;
    if (input.encoder_status & EncoderStatus::kEncoderFault) {
      cause = SafetyCause::kEncoderFault;
      value = input.encoder_status;
    } else if (input.encoder_status & EncoderStatus::kDriveFault) {
      cause = SafetyCause::kDriveFault;
      value = input.encoder_status;
    }
  } else if ((missed_cycles_ += std::max(1, input.missed_cycles)) >=
             limits_.encoder_timeout_cycles) {
    cause = SafetyCause::kEncoderTimeout;
    value = missed_cycles_;
  }

  // Conditions of the closed loop, meaningful only while it is closed: in the safe state the
  // reference runs on while the force is zero, so the error grows by construction.
  if (!was_safe && cause == SafetyCause::kNone) {
    const double error = std::fabs(input.following_error);
    if (limits_.following_error_limit > 0.0 &&
        !(error <= limits_.following_error_limit)) {  // NaN trips too
      cause = SafetyCause::kFollowingError;
      value = input.following_error;
    } else if (limits_.force_limit > 0.0) {
      const double force = std::fabs(input.force_demand);
      if (!(force < limits_.force_limit)) {
        if (++saturated_cycles_ >= limits_.force_limit_cycles) {
          cause = SafetyCause::kForceLimit;
          value = input.force_demand;
        }
      } else {
        saturated_cycles_ = 0;
      }
    }
  }

  SafetyDecision decision;
  if (cause != SafetyCause::kNone) {
    rt_trip(cycle, cause, value);
  } else if (was_safe) {
    ++healthy_cycles_;
    if (limits_.auto_clear_cycles > 0 && healthy_cycles_ >= limits_.auto_clear_cycles) clear();
  }
  decision.safe_state = safe_state();
  decision.tripped = !was_safe && decision.safe_state;
  decision.cleared = was_safe && !decision.safe_state;
  decision.cause = latch_.cause;
  return decision;
}

}  // namespace stagectl
