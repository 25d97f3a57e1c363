#include "stagectl/emulator/emulator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "stagectl/os/realtime.hpp"

namespace stagectl {

std::string_view emulator_fault_name(EmulatorFault fault) {
  switch (fault) {
    case EmulatorFault::kNone:
      return "none";
    case EmulatorFault::kStop:
      return "stop";
    case EmulatorFault::kCorrupt:
      return "corrupt";
    case EmulatorFault::kFaultBit:
      return "fault-bit";
    case EmulatorFault::kJitter:
      return "jitter";
    case EmulatorFault::kDrop:
      return "drop";
  }
  return "unknown";
}

EmulatorFault parse_emulator_fault(std::string_view name) {
  for (EmulatorFault f : {EmulatorFault::kStop, EmulatorFault::kCorrupt, EmulatorFault::kFaultBit,
                          EmulatorFault::kJitter, EmulatorFault::kDrop}) {
    if (name == emulator_fault_name(f)) return f;
  }
  throw std::invalid_argument("unknown fault '" + std::string(name) +
                              "': use stop, corrupt, fault-bit, jitter or drop");
}

EmulatorCore::EmulatorCore(const PlantParams& plant, const EmulatorSettings& settings)
    : settings_(settings),
      plant_(plant, settings.sample_time),
      classifier_(settings.node_id),
      node_id_(checked_node_id(settings.node_id)),
      jitter_rng_(settings.jitter_seed) {
  check_frame_scaling(settings.scaling);
  if (!(settings.sample_time > 0.0)) {
    throw std::invalid_argument("emulator: sample time must be > 0");
  }
  if (settings.jitter_us < 0.0) throw std::invalid_argument("emulator: jitter_us must be ≥ 0");
  // The 16-bit sequence: a longer burst would wrap it and hide the loss.
  if (settings.burst_frames < 1 || settings.burst_frames > 65535) {
    throw std::invalid_argument("emulator: burst_frames must be in 1..65535, got " +
                                std::to_string(settings.burst_frames));
  }
  // ±10 % is far beyond any clock; it guards the period against nonsense.
  if (!(std::fabs(settings.clock_ppm) <= 1e5)) {
    throw std::invalid_argument("emulator: clock_ppm must be within ±100000");
  }
  if (settings.command_timeout_cycles < 1 || settings.command_timeout_cycles > 1000000) {
    throw std::invalid_argument("emulator: command_timeout_cycles must be in 1..1000000, got " +
                                std::to_string(settings.command_timeout_cycles));
  }
}

void EmulatorCore::drive_activate_fault(EmulatorFault fault) noexcept {
  if (fault == EmulatorFault::kNone) return;
  active_ = fault;
  const bool burst = fault == EmulatorFault::kCorrupt || fault == EmulatorFault::kDrop;
  burst_remaining_ = burst ? settings_.burst_frames : 0;
  ++counters_.faults_injected;
}

void EmulatorCore::drive_clear_fault() noexcept {
  active_ = EmulatorFault::kNone;
  burst_remaining_ = 0;
}

void EmulatorCore::drive_check_fault_schedule() noexcept {
  if (settings_.fault_after_cycles >= 0 && cycle_ == settings_.fault_after_cycles &&
      active_ == EmulatorFault::kNone) {
    drive_activate_fault(settings_.fault);
  }
}

bool EmulatorCore::drive_encoder_frame(CanFrame& out) noexcept {
  drive_check_fault_schedule();
  if (active_ == EmulatorFault::kStop) return false;
  if (active_ == EmulatorFault::kDrop && burst_remaining_ > 0) return false;
  EncoderMessage message;
  // The same quantisation as `stagectl sim` (stagectl/protocol/scaling.hpp).
  message.position_counts = position_to_counts(plant_.measured_position(), settings_.scaling);
  message.sequence = sequence();
  // Bit 2 is the drive's actual state (a watchdog trip clears it), every frame.
  message.status = enable_ ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
  if (active_ == EmulatorFault::kFaultBit) message.status |= EncoderStatus::kDriveFault;
  // A limit switch: the drive reports a fault while the force body is at an end stop.
  if (plant_.at_end_stop()) message.status |= EncoderStatus::kDriveFault;
  out = encode_encoder(message, node_id_, settings_.fd);
  if (active_ == EmulatorFault::kCorrupt && burst_remaining_ > 0) {
    out.data[7] = static_cast<std::uint8_t>(out.data[7] | 0x80u);  // a reserved status bit
  }
  ++counters_.encoder_frames;
  return true;
}

bool EmulatorCore::drive_offer(const CanFrame& frame) noexcept {
  ActuatorMessage message;
  if (classifier_.drive_classify(frame, message) != FrameKind::kOk) {
    ++counters_.actuator_rejected;
    return false;
  }
  last_echo_current_ = message.sequence == sequence();
  if (settings_.lockstep && !last_echo_current_) {
    ++counters_.actuator_stale;
    return false;
  }
  enable_ = message.enable;
  force_ = message.enable ? counts_to_force(message.force_counts, settings_.scaling) : 0.0;
  commanded_ = true;
  missed_periods_ = 0;
  counters_.last_force_counts = message.force_counts;
  counters_.last_enable = message.enable;
  ++counters_.actuator_frames;
  return true;
}

void EmulatorCore::drive_step() noexcept {
  if (!enable_) ++counters_.disabled_cycles;
  plant_.step(enable_ ? force_ : 0.0);
  ++cycle_;
  ++counters_.cycles;
  if (burst_remaining_ > 0 && --burst_remaining_ == 0) active_ = EmulatorFault::kNone;
}

void EmulatorCore::drive_watchdog_period() noexcept {
  if (commanded_) {
    commanded_ = false;
    return;
  }
  drive_watchdog_missed();
}

void EmulatorCore::drive_watchdog_missed() noexcept {
  commanded_ = false;
  if (missed_periods_ < settings_.command_timeout_cycles) ++missed_periods_;
  if (missed_periods_ >= settings_.command_timeout_cycles && enable_) {
    // The controller went silent: a drive must not keep applying its last force. Only a new
    // valid frame with enable = 1 (drive_offer) enables it again.
    enable_ = false;
    force_ = 0.0;
    ++counters_.watchdog_trips;
  }
}

std::int64_t EmulatorCore::drive_jitter_ns() noexcept {
  if (active_ != EmulatorFault::kJitter || settings_.jitter_us <= 0.0) return 0;
  std::uniform_real_distribution<double> delay(0.0, settings_.jitter_us * 1e3);
  return static_cast<std::int64_t>(delay(jitter_rng_));
}

EmulatorCounters EmulatorCore::counters() const noexcept {
  EmulatorCounters c = counters_;
  c.end_stop_hits = plant_.end_stop_hits();
  return c;
}

EmulatorRunner::EmulatorRunner(EmulatorCore& core, CanTransport& transport)
    : core_(core), transport_(transport) {}

bool EmulatorRunner::drive_stopping(const std::atomic<bool>* external_stop) const noexcept {
  if (stop_.load(std::memory_order_relaxed)) return true;
  if (external_stop && external_stop->load(std::memory_order_relaxed)) return true;
  const std::int64_t max = core_.settings().max_cycles;
  return max > 0 && core_.cycle() >= max;
}

void EmulatorRunner::drive_poll_fault_request() noexcept {
  const std::uint32_t clears = clear_requests_.load(std::memory_order_relaxed);
  if (clears != clear_requests_seen_) {
    clear_requests_seen_ = clears;
    core_.drive_clear_fault();
  }
  const std::uint32_t requests = fault_requests_.load(std::memory_order_acquire);
  if (requests != fault_requests_seen_) {
    fault_requests_seen_ = requests;
    EmulatorFault fault = requested_fault_.load(std::memory_order_relaxed);
    if (fault == EmulatorFault::kNone) fault = core_.settings().fault;
    if (fault == EmulatorFault::kNone) fault = EmulatorFault::kStop;
    core_.drive_activate_fault(fault);
  }
}

bool EmulatorRunner::drive_send_encoder() noexcept {
  CanFrame frame;
  if (!core_.drive_encoder_frame(frame)) return false;
  const std::int64_t jitter = core_.drive_jitter_ns();
  if (jitter > 0) sleep_until_ns(monotonic_ns() + jitter);
  if (transport_.rt_send(frame) != TxStatus::kOk) return false;
  return true;
}

EmulatorCounters EmulatorRunner::counters() const noexcept {
  EmulatorCounters c = core_.counters();
  c.resends = resends_;
  c.tx_failures = tx_failures_;
  return c;
}

void EmulatorRunner::run(const std::atomic<bool>* external_stop) noexcept {
  running_.store(true, std::memory_order_relaxed);
  if (core_.settings().lockstep) {
    drive_run_lockstep(external_stop);
  } else {
    drive_run_realtime(external_stop);
  }
  running_.store(false, std::memory_order_relaxed);
}

// Lockstep: send encoder frame k, wait for the actuator frame echoing k, apply that force for
// one period, step. Deterministic: the plant sees exactly the forces of the daemon's cycles.
void EmulatorRunner::drive_run_lockstep(const std::atomic<bool>* external_stop) noexcept {
  const auto resend_ns = static_cast<std::int64_t>(core_.settings().resend_timeout_s * 1e9);
  constexpr std::int64_t kPollNs = 10'000'000;  // stop-flag latency while waiting
  const double max_rate = core_.settings().lockstep_max_rate_hz;
  // The paced grid: sample n at origin + n / rate, kept to a fraction of a nanosecond (an
  // integer period would be off by up to 5 ppm at 10 kHz).
  const double period_ns = max_rate > 0.0 ? 1e9 / max_rate : 0.0;
  std::int64_t origin_ns = monotonic_ns();
  std::int64_t slot = 0;
  while (!drive_stopping(external_stop)) {
    drive_poll_fault_request();
    if (period_ns > 0.0) {
      std::int64_t send_ns = origin_ns + static_cast<std::int64_t>(
                                             std::llround(static_cast<double>(slot) * period_ns));
      const std::int64_t now = monotonic_ns();
      if (now - send_ns > kLockstepMaxBehindNs) {
        origin_ns = now;  // a stall: start over rather than send its samples in a burst
        slot = 0;
        send_ns = now;
      }
      ++slot;
      if (send_ns > now) sleep_until_ns(send_ns);
    }
    const bool sent = drive_send_encoder();
    if (core_.drive_frame_unanswerable()) {
      // A frame lost on the wire or corrupt: the drive's clock runs on with the force it has.
      core_.drive_step();
      cycles_.store(static_cast<std::uint64_t>(core_.cycle()), std::memory_order_relaxed);
      continue;
    }
    if (!sent) {
      if (core_.active_fault() == EmulatorFault::kStop) {
        sleep_until_ns(monotonic_ns() + kPollNs);  // silent drive: idle until cleared or stopped
        continue;
      }
      ++tx_failures_;
    }
    // One clock reading per cycle in the usual case (the answer is the first frame in): each
    // is a system call, trapped under User-Mode Linux (docs/vcan-harness.md). The first wait
    // starts right after it; only a second one reads the clock again.
    std::int64_t sent_at = monotonic_ns();
    std::int64_t now = sent_at;
    bool answered = false;
    bool waited = false;
    while (!answered && !drive_stopping(external_stop)) {
      if (waited) now = monotonic_ns();
      waited = true;
      if (now - sent_at >= resend_ns) {
        // No answer within the timeout: one missed watchdog period. The plant does not
        // advance while waiting, but a killed controller still leaves the drive disabled.
        core_.drive_watchdog_missed();
        ++resends_;
        drive_send_encoder();
        sent_at = monotonic_ns();
        now = sent_at;
        waited = false;
        continue;
      }
      CanFrame frame;
      const std::int64_t wait = std::min(kPollNs, sent_at + resend_ns - now);
      if (transport_.rt_receive(frame, wait) == RxStatus::kFrame)
        answered = core_.drive_offer(frame);
    }
    if (!answered) break;
    core_.drive_step();
    cycles_.store(static_cast<std::uint64_t>(core_.cycle()), std::memory_order_relaxed);
  }
  // The answers queued when the stop came (the controller's shutdown frames among them).
  drive_take_queued_frames();
}

// Real-time mode: on its own clock (clock_ppm 0: phased to the daemon's grid; otherwise its own
// period and phase). At each tick, as a drive in synchronous mode (CANopen's SYNC) applies the
// commands of the last period at its next SYNC: take the frames that came in since the last
// tick, step the plant with the newest force (the one answering the last sample when it came
// in time), then send the new sample. The discrete dynamics are those of stepping as soon as
// the answer comes — x(k+1) from x(k) and u(k), y(k+1) sent at tick k+1 — but the drive never
// waits on the bus, so a controller's send hands the frame over without waking a waiting
// receiver (on the in-process bus, a futex wake of the drive's thread on the other CPU).
void EmulatorRunner::drive_run_realtime(const std::atomic<bool>* external_stop) noexcept {
  const auto period_ns =
      static_cast<std::int64_t>(std::llround(core_.settings().sample_time * 1e9));
  const auto offset_ns =
      static_cast<std::int64_t>(std::llround(core_.settings().phase_offset_s * 1e9));
  const double ppm = core_.settings().clock_ppm;
  PeriodicTimer timer(period_ns);
  timer.start(next_grid_deadline(monotonic_ns() + period_ns, period_ns, offset_ns));
  // The drive's own clock: tick n at origin + n·period, the period kept to a fraction of a
  // nanosecond (an integer period would be off by up to 5 ppm at 10 kHz).
  const double own_period_ns = static_cast<double>(period_ns) / (1.0 + ppm * 1e-6);
  std::int64_t origin_ns = monotonic_ns() + period_ns;
  std::int64_t tick_count = 0;
  // Behind by more than this, the process was stopped (SIGSTOP, a debugger): start over from
  // now rather than send a second of samples in a burst.
  const std::int64_t max_behind_ns = 1'000'000'000;
  bool sample_sent = false;  // a sample is out whose period ends at the next tick
  while (!drive_stopping(external_stop)) {
    if (ppm == 0.0) {
      timer.wait_next();
    } else {
      std::int64_t tick_ns =
          origin_ns +
          static_cast<std::int64_t>(std::llround(static_cast<double>(tick_count) * own_period_ns));
      const std::int64_t now = monotonic_ns();
      if (now - tick_ns > max_behind_ns) {
        origin_ns = now;
        tick_count = 0;
        tick_ns = now;
      }
      ++tick_count;
      sleep_until_ns(tick_ns);
    }
    if (sample_sent) {
      drive_take_queued_frames();
      // The frames of the period are in: the watchdog may disable the drive before the step.
      core_.drive_watchdog_period();
      core_.drive_step();
      cycles_.store(static_cast<std::uint64_t>(core_.cycle()), std::memory_order_relaxed);
      if (drive_stopping(external_stop)) break;
    }
    drive_poll_fault_request();
    if (!drive_send_encoder() && core_.active_fault() != EmulatorFault::kStop &&
        !core_.drive_frame_unanswerable()) {
      ++tx_failures_;
    }
    sample_sent = true;
  }
  // What came in since the last tick still reaches the drive (the controller's shutdown frames
  // disable it), with no step: the drive's clock has stopped.
  drive_take_queued_frames();
}

// Every frame queued on the drive's socket, offered in order, without waiting. At a stop this
// makes the drive's counters hold every frame the controller sent before the drive stopped,
// however late the drive's thread was scheduled.
void EmulatorRunner::drive_take_queued_frames() noexcept {
  CanFrame frame;
  while (transport_.rt_receive(frame, 0) == RxStatus::kFrame) core_.drive_offer(frame);
}

}  // namespace stagectl
