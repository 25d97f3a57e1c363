#pragma once
// The safety monitor: a pure per-cycle decision (no I/O, no clock, no threads) that the servo
// session calls once per cycle. It detects faults and latches the first one; what to do about
// it (an immediate disable or a controlled stop) is the session's machine
// (stagectl/session/loop_machine.hpp), by the cause's stop category. Detected here:
//   - encoder samples missing for safety.encoder_timeout_cycles consecutive cycles (category 0),
//   - the encoder-fault or drive-fault status bit (category 0),
//   - |following error| > safety.following_error_limit (category 0), or above
//     safety.following_error_warning (category 1),
//   - the force demand at or beyond the actuator force limit for force_limit_cycles cycles
//     (category 0),
// and every cause the shell or the machine reports through rt_trip (transport faults, a drive
// that does not confirm enable or disable, a silent peer, overruns, learning divergence).
// A latched fault stays until clear(): only the operator's clear command releases it.
// Thread contract: owned by the real-time thread; rt_* allocate nothing and never throw.

#include <cstdint>
#include <string_view>

namespace stagectl {

// Every cause, with its stop category (IEC 60204-1): X(name, json name, category, value unit).
#define STAGECTL_SAFETY_CAUSES(X)                              \
  X(kEncoderTimeout, "encoder_timeout", 0, "cycles")           \
  X(kEncoderFault, "encoder_fault", 0, "status_bits")          \
  X(kDriveFault, "drive_fault", 0, "status_bits")              \
  X(kFollowingError, "following_error", 0, "m")                \
  X(kForceLimit, "force_limit", 0, "N")                        \
  X(kExternal, "external", 0, "")                              \
  X(kFollowingErrorWarning, "following_error_warning", 1, "m") \
  X(kDriveNotEnabled, "drive_not_enabled", 0, "frames")        \
  X(kDriveNotDisabled, "drive_not_disabled", 0, "frames")      \
  X(kBusOff, "bus_off", 0, "")                                 \
  X(kErrorPassive, "error_passive", 1, "")                     \
  X(kNetDown, "net_down", 0, "")                               \
  X(kNoDevice, "no_device", 0, "")                             \
  X(kPeerLost, "peer_lost", 0, "s")                            \
  X(kOverruns, "overruns", 0, "cycles")                        \
  X(kTxFailure, "tx_failure", 0, "frames")                     \
  X(kLearningDiverged, "learning_diverged", 1, "")             \
  X(kLearningStalled, "learning_stalled", 1, "s")

enum class SafetyCause : std::uint8_t {
  kNone = 0,
#define STAGECTL_X(name, json, category, unit) name,
  STAGECTL_SAFETY_CAUSES(STAGECTL_X)
#undef STAGECTL_X
};

// Category 0: the first disable frame goes out in the cycle the fault is detected.
// Category 1: a controlled stop (decelerate within the planner's bounds, hold, disable).
enum class StopCategory : std::uint8_t { kImmediate = 0, kControlled = 1 };

std::string_view safety_cause_name(SafetyCause cause);
// What SafetyLatch::value is in ("" when it carries nothing).
std::string_view safety_cause_unit(SafetyCause cause);
StopCategory stop_category(SafetyCause cause);

// Built from the configuration (safety_limits_from_config, stagectl/config/derived.hpp), whose
// schema holds the defaults; default-constructed, every check is off and the timeout 0, which
// SafetyMonitor refuses.
struct SafetyLimits {
  int encoder_timeout_cycles = 0;        // safety.encoder_timeout_cycles
  double following_error_limit = 0.0;    // safety.following_error_limit [m]; ≤ 0: off
  double following_error_warning = 0.0;  // safety.following_error_warning [m]; ≤ 0: off
  double force_limit = 0.0;              // feedback.force_limit [N]; ≤ 0: off
  // The force trip waits this many consecutive saturated cycles (10 = 1 ms at 10 kHz) so that
  // one noise spike does not stop the stage, while a sustained saturation, which means the
  // loop has lost control, does.
  int force_limit_cycles = 10;
};

struct SafetyInput {
  bool encoder_fresh = false;  // a new (not stale) encoder sample was used this cycle
  // Without a fresh sample: how many cycles without one this update stands for. The timer
  // clock counts its periods (skipped ones included); the encoder clock counts in the drive's
  // samples, so a wait that ended without a frame stands for 0 (lost samples show up as a
  // forward jump of the sequence).
  int missed_cycles = 1;
  // With a fresh sample: samples the drive sent that never arrived right before it (a forward
  // jump of the sequence). They count as consecutive missed cycles.
  int lost_samples = 0;
  std::uint8_t encoder_status = 0;  // status bits of that frame (EncoderStatus)
  bool closed = false;              // the loop was closed this cycle: error and force are real
  double following_error = 0.0;     // r − y [m]
  double force_demand = 0.0;        // u_ff + u_fb before saturation [N]
};

struct SafetyLatch {
  SafetyCause cause = SafetyCause::kNone;
  std::int64_t cycle = -1;  // cycle of the trip
  double value = 0.0;       // the offending value (safety_cause_unit)
};

struct SafetyDecision {
  bool latched = false;  // a fault is latched (the safe state)
  bool tripped = false;  // latched in this cycle
  // The cause detected in this cycle, even when an earlier one is latched: a category-0 cause
  // during a controlled stop escalates it to an immediate disable.
  SafetyCause detected = SafetyCause::kNone;
};

class SafetyMonitor {
 public:
  // Throws std::invalid_argument on a non-positive timeout or force-limit count.
  explicit SafetyMonitor(const SafetyLimits& limits);

  // Cycle k's decision. Real-time safe.
  SafetyDecision rt_update(std::int64_t cycle, const SafetyInput& input) noexcept;
  // Latches `cause` unless a fault is latched already (the first cause stays). Real-time safe.
  void rt_trip(std::int64_t cycle, SafetyCause cause, double value = 0.0) noexcept;
  // Releases the latch (the operator's clear command).
  void rt_clear() noexcept;

  bool latched() const noexcept { return latch_.cause != SafetyCause::kNone; }
  const SafetyLatch& latch() const noexcept { return latch_; }
  // Every trip since construction, and the cause of the last one (kept after a clear).
  std::uint64_t trips() const noexcept { return trips_; }
  const SafetyLatch& last_trip() const noexcept { return last_trip_; }
  int missed_cycles() const noexcept { return missed_cycles_; }
  const SafetyLimits& limits() const noexcept { return limits_; }

 private:
  SafetyLimits limits_;
  SafetyLatch latch_{};
  SafetyLatch last_trip_{};
  std::uint64_t trips_ = 0;
  int missed_cycles_ = 0;
  int saturated_cycles_ = 0;
};

}  // namespace stagectl
