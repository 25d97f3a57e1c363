#pragma once
// The plant emulator: a ChainPlant that answers on the frame protocol (docs/protocol.md).
// EmulatorCore is the logic without I/O (given actuator frames, produce encoder frames);
// EmulatorRunner drives it over a CanTransport, in lockstep or on its own real-time clock.
// Used by `stagectl-emu` over SocketCAN and as a thread inside `stagectld` for
// `can.interface: virtual`.
//
// Thread contract: a core and its runner belong to the emulator (drive) thread, never the
// controller's loop thread: drive_* calls run there and allocate nothing, lock nothing, throw
// nothing. request_fault(), request_stop() and counters() may be called from any thread.

#include <atomic>
#include <cstdint>
#include <optional>
#include <random>
#include <string_view>

#include "stagectl/can/transport.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/scaling.hpp"

namespace stagectl {

// The faults a test drive can show. Each lasts until drive_clear_fault() (the drive's fault
// reset; SIGUSR2 in stagectl-emu), except the bursts, which end by themselves.
enum class EmulatorFault : std::uint8_t {
  kNone = 0,
  kStop,      // stop sending encoder frames (the drive goes silent, the process stays)
  kCorrupt,   // burst_frames encoder frames with a reserved status bit set, then normal again
  kFaultBit,  // the drive-fault status bit from then on
  kJitter,    // random extra delay of up to jitter_us before every encoder frame
  kDrop,      // burst_frames encoder frames lost on the wire, then normal again
};
std::string_view emulator_fault_name(EmulatorFault fault);
// "stop", "corrupt", "fault-bit", "jitter", "drop"; throws std::invalid_argument otherwise.
EmulatorFault parse_emulator_fault(std::string_view name);

struct EmulatorSettings {
  int node_id = 1;
  bool fd = true;
  FrameScaling scaling{};
  double sample_time = 1e-4;
  bool lockstep = true;
  std::int64_t fault_after_cycles = -1;  // < 0: only on request_fault()
  EmulatorFault fault = EmulatorFault::kNone;
  double jitter_us = 50.0;
  // Samples a corrupt or drop burst lasts. The drive's clock runs on through a burst, in
  // lockstep too (it steps with the force it has without waiting for an answer, which a
  // controller cannot give to a frame it never decoded): the controller sees burst_frames
  // samples lost in the sequence. 1..65535.
  int burst_frames = 1;
  std::uint64_t jitter_seed = 1;
  std::int64_t max_cycles = 0;  // 0: until stopped
  // Lockstep: resend the current encoder frame when no actuator frame echoed it within this
  // time (a lost or ignored frame must not stall the loop forever). Wall time.
  double resend_timeout_s = 0.02;
  // Drive command watchdog (docs/protocol.md, "Drive command watchdog"): after this many
  // periods without an accepted actuator frame (lockstep: resend timeouts without an answer)
  // the drive disables itself. The controller's drive.command_timeout_cycles. 1..1000000.
  int command_timeout_cycles = 3;
  // Lockstep: at most this many samples per second of wall time (0: as fast as the bus
  // allows). Sample k goes out at origin + k / rate on CLOCK_MONOTONIC (absolute sleeps, no
  // spinning): a sample that is late (the answer came late) goes out at once and the next ones
  // catch up, so the drive's time keeps to the wall's; behind by more than
  // kLockstepMaxBehindNs (a stall: SIGSTOP, a debugger) the grid restarts from now instead of
  // sending the missed samples in a burst. The sample rate gives real-time lockstep (stagectld
  // --pace realtime).
  double lockstep_max_rate_hz = 0.0;
  // Real-time mode: the tick phase on the CLOCK_MONOTONIC grid n·Ts + offset (the daemon's
  // timer ticks at offset 0). At each tick the drive steps with the newest force received in
  // the period before it (the answer to the last sample, when it came in time), then sends.
  double phase_offset_s = -0.25e-4;
  // Real-time mode: the drive's clock error [ppm], as a real drive's crystal is off the host's
  // (lockstep ignores it). 0: the ticks above, on the host's grid. Otherwise the drive runs its
  // own period sample_time / (1 + clock_ppm·1e-6) of CLOCK_MONOTONIC (+100: a fast clock) from
  // a phase of its own (its start), and never skips a sample: a tick it was late for is served
  // at once, as a drive whose clock does not stop when the host process is descheduled.
  double clock_ppm = 0.0;
};

// Paced lockstep (EmulatorSettings::lockstep_max_rate_hz): behind the grid by more than this,
// the drive was not running (the process stopped): the grid restarts. 1 s, as the real-time
// mode's: a loaded machine delays answers by up to a few hundred milliseconds now and then
// (0.1 s lost 10 % of the wall's time beside a CPU hog), and the grid catches up on those.
inline constexpr std::int64_t kLockstepMaxBehindNs = 1'000'000'000;

// The emulator's counters, one line each (type, name): EmulatorCounters holds them and the
// JSON outputs (stagectld's "emulator" object, stagectl-emu's summary) use the names as keys.
#define STAGECTL_EMULATOR_COUNTERS(X)                                                            \
  X(std::uint64_t, cycles)            /* plant steps */                                          \
  X(std::uint64_t, encoder_frames)    /* sent */                                                 \
  X(std::uint64_t, actuator_frames)   /* valid, accepted */                                      \
  X(std::uint64_t, actuator_stale)    /* valid, but not echoing the current sample (lockstep) */ \
  X(std::uint64_t, actuator_rejected) /* failed to decode (counted by kind in the classifier) */ \
  X(std::uint64_t, resends)           /* lockstep timeouts */                                    \
  X(std::uint64_t, tx_failures)       /* queue full or error */                                  \
  X(std::uint64_t, disabled_cycles)   /* steps with enable = 0 (zero force) */                   \
  X(std::uint64_t, faults_injected)                                                              \
  X(std::uint64_t, watchdog_trips) /* command watchdog disabled an enabled drive */              \
  X(std::uint64_t, end_stop_hits)  /* the plant's force body ran into an end stop */             \
  X(std::int32_t, last_force_counts)                                                             \
  X(bool, last_enable)

struct EmulatorCounters {
#define STAGECTL_X(type, name) type name{};
  STAGECTL_EMULATOR_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // f(name, value) for every counter, in the order above.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(type, name) f(#name, name);
    STAGECTL_EMULATOR_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
};

class EmulatorCore {
 public:
  // Throws std::invalid_argument on a bad node ID or plant.
  EmulatorCore(const PlantParams& plant, const EmulatorSettings& settings);

  // The encoder frame for the current sample; false while the stop fault is active.
  bool drive_encoder_frame(CanFrame& out) noexcept;
  // Offers a received frame. True when it is a valid actuator frame that echoes the current
  // sample (lockstep) or any valid actuator frame (real-time mode); its force becomes the one
  // applied at the next drive_step.
  bool drive_offer(const CanFrame& frame) noexcept;
  // Whether the last accepted actuator frame echoed the current sample.
  bool last_echo_current() const noexcept { return last_echo_current_; }
  // Applies the accepted force (zero when enable = 0) for one period and advances the sample.
  void drive_step() noexcept;
  // Command watchdog, real-time mode: one period ended; counts it as missed unless an actuator
  // frame was accepted since the last call. Lockstep: one resend timeout without an answer,
  // always missed. After settings.command_timeout_cycles missed periods in a row the drive
  // disables itself (zero force, status bit 2 clear) until a valid frame with enable = 1.
  void drive_watchdog_period() noexcept;
  void drive_watchdog_missed() noexcept;
  // Whether the drive applies force (the last accepted enable, unless the watchdog tripped).
  bool drive_enabled() const noexcept { return enable_; }
  // Activates `fault` from the current sample on (kNone: nothing).
  void drive_activate_fault(EmulatorFault fault) noexcept;
  // The drive's fault reset: no fault from the current sample on (a burst ends early).
  void drive_clear_fault() noexcept;
  // Whether the current sample's frame is lost or corrupt (a burst): no answer can come, and
  // the drive steps on without one.
  bool drive_frame_unanswerable() const noexcept { return burst_remaining_ > 0; }
  // Extra delay before the current frame under the jitter fault [ns] (0 otherwise).
  std::int64_t drive_jitter_ns() noexcept;

  std::int64_t cycle() const noexcept { return cycle_; }
  std::uint16_t sequence() const noexcept { return static_cast<std::uint16_t>(cycle_ & 0xFFFF); }
  EmulatorFault active_fault() const noexcept { return active_; }
  const ChainPlant& plant() const noexcept { return plant_; }
  const EmulatorSettings& settings() const noexcept { return settings_; }
  EmulatorCounters counters() const noexcept;
  FrameCounters actuator_frame_counters() const noexcept { return classifier_.counters(); }

 private:
  void drive_check_fault_schedule() noexcept;

  EmulatorSettings settings_;
  ChainPlant plant_;
  ActuatorFrameClassifier classifier_;
  std::uint32_t node_id_;
  std::int64_t cycle_ = 0;
  double force_ = 0.0;  // applied at the next step [N], already quantised by the frame
  bool enable_ = false;
  EmulatorFault active_ = EmulatorFault::kNone;
  int burst_remaining_ = 0;  // samples left in a corrupt or drop burst, the current one included
  bool last_echo_current_ = false;
  bool commanded_ = false;  // an actuator frame was accepted in the current watchdog period
  int missed_periods_ = 0;  // consecutive watchdog periods without one
  std::mt19937_64 jitter_rng_;
  EmulatorCounters counters_{};
};

class EmulatorRunner {
 public:
  EmulatorRunner(EmulatorCore& core, CanTransport& transport);

  // Runs until request_stop(), `external_stop` (may be null) or settings.max_cycles.
  void run(const std::atomic<bool>* external_stop = nullptr) noexcept;
  void request_stop() noexcept { stop_.store(true, std::memory_order_relaxed); }
  // Any thread: activate the configured fault (kStop when none is) at the next cycle.
  void request_fault() noexcept { request_fault(EmulatorFault::kNone); }
  // Any thread: activate `fault` (kNone: the configured one) at the next cycle. Requests made
  // faster than the drive polls them (once a cycle) coalesce into the last one.
  void request_fault(EmulatorFault fault) noexcept {
    requested_fault_.store(fault, std::memory_order_relaxed);
    fault_requests_.fetch_add(1, std::memory_order_release);
  }
  // Any thread: the drive's fault reset at the next cycle (SIGUSR2 in stagectl-emu).
  void request_clear() noexcept { clear_requests_.fetch_add(1, std::memory_order_relaxed); }
  bool running() const noexcept { return running_.load(std::memory_order_relaxed); }
  // Snapshot for other threads (written by the runner at every cycle).
  std::uint64_t cycles() const noexcept { return cycles_.load(std::memory_order_relaxed); }
  // The core's counters plus the runner's (resends, tx failures). Call after run() returned
  // (or from the emulator thread).
  EmulatorCounters counters() const noexcept;

 private:
  bool drive_stopping(const std::atomic<bool>* external_stop) const noexcept;
  void drive_poll_fault_request() noexcept;
  bool drive_send_encoder() noexcept;
  void drive_run_lockstep(const std::atomic<bool>* external_stop) noexcept;
  void drive_run_realtime(const std::atomic<bool>* external_stop) noexcept;
  void drive_take_queued_frames() noexcept;

  EmulatorCore& core_;
  CanTransport& transport_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  std::atomic<std::uint32_t> fault_requests_{0};
  std::atomic<EmulatorFault> requested_fault_{EmulatorFault::kNone};
  std::uint32_t fault_requests_seen_ = 0;
  std::atomic<std::uint32_t> clear_requests_{0};
  std::uint32_t clear_requests_seen_ = 0;
  std::atomic<std::uint64_t> cycles_{0};
  std::uint64_t resends_ = 0;
  std::uint64_t tx_failures_ = 0;
};

}  // namespace stagectl
