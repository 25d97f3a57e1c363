#pragma once
// The safety monitor: a pure per-cycle decision (no I/O, no clock, no threads) that the
// real-time loop calls once per cycle. Any of
//   - an encoder frame missing or stale for safety.encoder_timeout_cycles consecutive cycles,
//   - the encoder-fault or drive-fault status bit,
//   - |following error| > safety.following_error_limit,
//   - the force demand at or beyond the actuator force limit for force_limit_cycles cycles,
// trips the safe state. The first cause is latched (with the cycle and the offending value)
// until clear() or, when auto_clear_s > 0, until the inputs have been healthy for that long.
// In the safe state the loop sends enable = 0 with zero force and learning is frozen.
// Thread contract: owned by the real-time thread; rt_update allocates nothing and never throws.

#include <cstdint>
#include <string_view>

namespace stagectl {

enum class SafetyCause : std::uint8_t {
  kNone = 0,
  kEncoderTimeout,
  kEncoderFault,
  kDriveFault,
  kFollowingError,
  kForceLimit,
  kExternal,  // requested by the shell (e.g. a transport failure)
};

std::string_view safety_cause_name(SafetyCause cause);

struct SafetyLimits {
  int encoder_timeout_cycles = 3;       // safety.encoder_timeout_cycles
  double following_error_limit = 1e-3;  // safety.following_error_limit [m]; ≤ 0: off
  double force_limit = 0.0;             // feedback.force_limit [N]; ≤ 0: off
  // The force trip waits this many consecutive saturated cycles (10 = 1 ms at 10 kHz) so that
  // one noise spike does not stop the stage, while a sustained saturation, which means the
  // loop has lost control, does.
  int force_limit_cycles = 10;
  std::int64_t auto_clear_cycles = 0;  // 0: latched until clear()
};

struct SafetyInput {
  bool encoder_fresh = false;  // a new (not stale) encoder frame was used this cycle
  // Without a fresh frame: how many cycles without one this update stands for (≥ 1). The
  // encoder clock blocks for several periods at once and accounts for them in one update.
  int missed_cycles = 1;
  std::uint8_t encoder_status = 0;  // status bits of that frame (EncoderStatus)
  double following_error = 0.0;     // r − y [m] (ignored while safe: the reference runs on)
  double force_demand = 0.0;        // u_ff + u_fb before saturation [N]
};

struct SafetyLatch {
  SafetyCause cause = SafetyCause::kNone;
  std::int64_t cycle = -1;  // cycle of the trip
  double value = 0.0;       // the offending value (error [m], force [N], missed cycles, bits)
};

struct SafetyDecision {
  bool safe_state = false;  // send enable = 0, zero force; freeze learning
  bool tripped = false;     // entered the safe state in this cycle
  bool cleared = false;     // left it in this cycle
  SafetyCause cause = SafetyCause::kNone;
};

class SafetyMonitor {
 public:
  explicit SafetyMonitor(const SafetyLimits& limits);

  // Cycle k's decision. Real-time safe.
  SafetyDecision rt_update(std::int64_t cycle, const SafetyInput& input) noexcept;
  // Forces the safe state with cause kExternal (or the given cause). Real-time safe.
  void rt_trip(std::int64_t cycle, SafetyCause cause, double value = 0.0) noexcept;
  // Leaves the safe state (the operator's clear; later on the control socket).
  void clear() noexcept;

  bool safe_state() const noexcept { return latch_.cause != SafetyCause::kNone; }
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
  std::int64_t healthy_cycles_ = 0;
};

}  // namespace stagectl
