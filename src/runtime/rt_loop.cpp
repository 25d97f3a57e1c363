#include "stagectl/runtime/rt_loop.hpp"

#include <algorithm>
#include <cmath>

namespace stagectl {

RtCounters RtStats::counters() const noexcept {
  RtCounters c;
#define STAGECTL_X(name) c.name = name.load(std::memory_order_relaxed);
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  return c;
}

std::vector<HistogramReport> RtStats::histograms() const {
  std::vector<HistogramReport> reports;
#define STAGECTL_X(name, lo, hi) reports.push_back({#name, name.summary()});
  STAGECTL_RT_HISTOGRAMS(STAGECTL_X)
#undef STAGECTL_X
  return reports;
}

RtLoopSettings rt_loop_settings(const ControllerConfig& config, double schedule_duration,
                                double tail_s, bool run_forever) {
  RtLoopSettings s;
  s.clock = config.loop.clock;
  s.period_ns = static_cast<std::int64_t>(std::llround(1e9 / config.loop.rate_hz));
  s.rx_window_ns = static_cast<std::int64_t>(std::llround(config.loop.rx_window_us * 1e3));
  s.node_id = config.can.node_id;
  s.fd = config.can.fd;
  s.scaling = FrameScaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};
  // Exactly the sample count of `stagectl sim` (src/sim/simulator.cpp): ceil(duration / Ts).
  s.end_cycle = run_forever ? 0
                            : static_cast<std::int64_t>(std::ceil((schedule_duration + tail_s) /
                                                                  config.loop.sample_time()));
  s.max_frame_age_ns = s.period_ns * std::max(1, config.safety.encoder_timeout_cycles);
  return s;
}

RtLoop::RtLoop(const RtLoopSettings& settings, SessionLoop& session, SafetyMonitor& safety,
               CanTransport& transport, SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
               RtStats& stats)
    : settings_(settings),
      session_(session),
      safety_(safety),
      transport_(transport),
      ring_(ring),
      theta_buffer_(theta),
      stats_(stats),
      classifier_(settings.node_id),
      node_id_(checked_node_id(settings.node_id)),
      timer_(settings.period_ns) {}

void RtLoop::rt_start() noexcept {
  // Deadlines on the CLOCK_MONOTONIC grid n·T (a real-time drive emulator phases itself to it).
  timer_.start(next_grid_deadline(monotonic_ns() + settings_.period_ns, settings_.period_ns, 0));
  stats_.running.store(true, std::memory_order_relaxed);
}

void RtLoop::rt_send_actuator(std::int32_t force_counts, bool enable) noexcept {
  ActuatorMessage message;
  message.force_counts = enable ? force_counts : 0;
  message.sequence = last_used_sequence_;
  message.enable = enable;
  last_sent_ = message;
  answered_any_ = true;
  last_answered_sequence_ = message.sequence;
  const TxStatus status = transport_.rt_send(encode_actuator(message, node_id_, settings_.fd));
  if (status == TxStatus::kQueueFull) {
    stats_.tx_queue_full.fetch_add(1, std::memory_order_relaxed);
  } else if (status == TxStatus::kError) {
    stats_.tx_errors.fetch_add(1, std::memory_order_relaxed);
  }
}

// Which received frames are acted on (only in-order frames; jumps, duplicates and
// malformed frames are counted by kind in the classifier and ignored), with two lockstep
// recoveries that never act on anything twice:
//   - a duplicate of the frame we last answered: resend that same actuator frame (our frame
//     was lost, the drive repeats its sample);
//   - a repeat of a frame that was ignored as a sequence jump (the drive resends the sample it
//     is waiting on): it is the drive's current sample and is used once.
RtLoop::Accept RtLoop::rt_accept(const CanFrame& frame, std::int64_t rx_ns,
                                 bool check_age) noexcept {
  EncoderMessage message;
  const FrameKind kind = classifier_.rt_classify(frame, message);
  bool use = false;
  if (kind == FrameKind::kOk) {
    use = true;
  } else if (kind == FrameKind::kDuplicate) {
    if (answered_any_ && message.sequence == last_answered_sequence_) {
      stats_.retransmits.fetch_add(1, std::memory_order_relaxed);
      transport_.rt_send(encode_actuator(last_sent_, node_id_, settings_.fd));
      return Accept::kRetransmit;
    }
    use = !have_first_ || message.sequence != last_used_sequence_;
    if (!use) stats_.ignored_frames.fetch_add(1, std::memory_order_relaxed);
  } else if (kind == FrameKind::kSequenceJump) {
    stats_.ignored_frames.fetch_add(1, std::memory_order_relaxed);
  }
  if (!use) return Accept::kNone;
  if (check_age && rx_ns > 0 && monotonic_ns() - rx_ns > settings_.max_frame_age_ns) {
    stats_.stale_frames.fetch_add(1, std::memory_order_relaxed);
    return Accept::kNone;
  }
  encoder_ = message;
  encoder_rx_ns_ = rx_ns;
  return Accept::kFresh;
}

bool RtLoop::rt_wait_frame(std::int64_t deadline_ns, bool check_age) noexcept {
  while (true) {
    const std::int64_t remaining = std::max<std::int64_t>(0, deadline_ns - monotonic_ns());
    CanFrame frame;
    std::int64_t rx_ns = 0;
    const RxStatus status = transport_.rt_receive(frame, remaining, &rx_ns);
    if (status != RxStatus::kFrame) return false;  // timeout, or an error (counted inside)
    if (rt_accept(frame, rx_ns, check_age) == Accept::kFresh) return true;
    if (remaining == 0) return false;
  }
}

// loop.clock encoder: the drive is the time master. Each fresh frame starts a cycle; a period
// without one is a missed cycle (the safety monitor counts them).
bool RtLoop::rt_cycle_encoder_clock() noexcept {
  // One blocking wait per cycle, not one per period: a lockstep drive may be slower than real
  // time (User-Mode Linux: milliseconds per frame), and waking every period to count would
  // steal its CPU. The missed periods are accounted for when the wait ends without a frame.
  const std::int64_t now = monotonic_ns();
  const std::int64_t period = settings_.period_ns;
  std::int64_t deadline = now + period;
  if (!have_first_) {
    deadline = now + 100'000'000;  // waiting for the drive: stop-flag latency 100 ms
  } else if (!safety_.safe_state()) {
    deadline = last_fresh_ns_ + safety_.limits().encoder_timeout_cycles * period;
    deadline = std::max(deadline, now + period / 4);
  }
  const bool fresh = rt_wait_frame(deadline, false);
  const std::int64_t start = monotonic_ns();
  pending_missed_ = 1;
  if (fresh) {
    if (have_first_) {
      k_ += static_cast<std::uint16_t>(encoder_.sequence - last_used_sequence_);
    } else {
      k_ = 0;
    }
    last_fresh_ns_ = start;
    missed_accounted_ = 0;
    if (encoder_rx_ns_ > 0) {
      stats_.wake_latency_ns.record(static_cast<double>(start - encoder_rx_ns_));
    }
  } else if (have_first_) {
    const std::int64_t elapsed = (start - last_fresh_ns_) / period;
    const std::int64_t increment = std::max<std::int64_t>(1, elapsed - missed_accounted_);
    missed_accounted_ += increment;
    pending_missed_ = static_cast<int>(std::min<std::int64_t>(increment, 1 << 30));
  }
  return rt_control(fresh, start);
}

// loop.clock timer: our own absolute deadlines; then the newest encoder frame, waiting at most
// loop.rx_window_us for a fresh one.
bool RtLoop::rt_cycle_timer_clock() noexcept {
  const TimerTick tick = timer_.wait_next();
  stats_.wake_latency_ns.record(static_cast<double>(tick.wake_ns - tick.deadline_ns));
  stats_.overruns.store(timer_.overruns(), std::memory_order_relaxed);
  stats_.skipped_periods.store(timer_.skipped_periods(), std::memory_order_relaxed);
  bool fresh = false;
  CanFrame frame;
  std::int64_t rx_ns = 0;
  while (transport_.rt_receive(frame, 0, &rx_ns) == RxStatus::kFrame) {
    if (rt_accept(frame, rx_ns, true) == Accept::kFresh) fresh = true;  // keep the newest
  }
  if (!fresh) fresh = rt_wait_frame(tick.wake_ns + settings_.rx_window_ns, true);
  if (!have_first_ && fresh) tick_origin_ = tick.index;
  k_ = tick.index - tick_origin_;
  return rt_control(fresh, tick.wake_ns);
}

bool RtLoop::rt_cycle() noexcept {
  stats_.iterations.fetch_add(1, std::memory_order_relaxed);
  return settings_.clock == LoopParams::Clock::kEncoder ? rt_cycle_encoder_clock()
                                                        : rt_cycle_timer_clock();
}

bool RtLoop::rt_control(bool fresh, std::int64_t start_ns) noexcept {
  // θ applied in this cycle: the newest the learning thread has published (wait-free).
  theta_buffer_.rt_read(session_.rt_theta_slot());
  if (!have_first_) {
    // Waiting for the drive: nothing to control, nothing to time out yet.
    if (!fresh) return true;
    have_first_ = true;
  } else if (fresh) {
    stats_.sequence_gap.record(
        static_cast<double>(static_cast<std::uint16_t>(encoder_.sequence - last_used_sequence_)));
  }
  if (fresh) {
    last_used_sequence_ = encoder_.sequence;
    if (encoder_rx_ns_ > 0) {
      stats_.frame_age_ns.record(static_cast<double>(monotonic_ns() - encoder_rx_ns_));
    }
  } else {
    stats_.missed_cycles.fetch_add(static_cast<std::uint64_t>(pending_missed_),
                                   std::memory_order_relaxed);
  }

  SafetyInput input;
  input.encoder_fresh = fresh;
  input.missed_cycles = pending_missed_;
  input.encoder_status = fresh ? encoder_.status : std::uint8_t{0};
  ServoCycle cycle;
  const bool compute = fresh && !safety_.safe_state();
  if (compute) {
    const double y = counts_to_position(encoder_.position_counts, settings_.scaling);
    cycle = session_.rt_cycle(k_, y);
    input.following_error = cycle.error;
    input.force_demand = cycle.u_ff + cycle.u_fb;
  }
  const SafetyDecision decision = safety_.rt_update(k_, input);
  if (decision.cleared) session_.rt_reset();  // re-close the loop from a clean controller state

  if (decision.safe_state || (fresh && !compute)) {
    // Safe state (or the cycle that left it): every cycle a zero-force, enable = 0 frame, so
    // that a drive that missed one still stops; every fresh frame is answered (lockstep).
    rt_send_actuator(0, false);
    if (decision.safe_state) stats_.safe_cycles.fetch_add(1, std::memory_order_relaxed);
  } else if (compute) {
    ring_.rt_push(
        session_.rt_sample(k_, cycle));  // a full ring is counted there; the loop never waits
    // Counted before the force goes out, so that whoever sees the force also sees the count.
    stats_.closed_cycles.fetch_add(1, std::memory_order_release);
    rt_send_actuator(force_to_counts(cycle.force, settings_.scaling), true);
  }

  stats_.last_cycle.store(k_, std::memory_order_relaxed);
  stats_.safe_state.store(decision.safe_state, std::memory_order_relaxed);
  if (decision.tripped) {
    const SafetyLatch& trip = safety_.last_trip();
    stats_.safety_cause.store(static_cast<std::uint8_t>(trip.cause), std::memory_order_relaxed);
    stats_.safety_trip_cycle.store(trip.cycle, std::memory_order_relaxed);
    stats_.safety_trip_value.store(trip.value, std::memory_order_relaxed);
    stats_.safety_trips.store(safety_.trips(), std::memory_order_release);
  }
  stats_.compute_ns.record(static_cast<double>(monotonic_ns() - start_ns));
  k_next_ = k_ + 1;
  return !(fresh && settings_.end_cycle > 0 && k_ + 1 >= settings_.end_cycle);
}

void RtLoop::rt_shutdown() noexcept {
  // A lockstep drive waits for the echo of the sample it sent last: answer that one (if it is
  // queued) so that the zero force is applied, not just seen.
  // In the encoder clock the drive's next sample is usually in flight: wait up to two periods.
  CanFrame frame;
  std::int64_t rx_ns = 0;
  std::int64_t wait_ns =
      settings_.clock == LoopParams::Clock::kEncoder ? 2 * settings_.period_ns : 0;
  while (transport_.rt_receive(frame, wait_ns, &rx_ns) == RxStatus::kFrame) {
    EncoderMessage message;
    const FrameKind kind = classifier_.rt_classify(frame, message);
    if (kind == FrameKind::kOk || kind == FrameKind::kSequenceJump ||
        kind == FrameKind::kDuplicate) {
      last_used_sequence_ = message.sequence;
      wait_ns = 0;  // then only what is already queued
    }
  }
  for (int i = 0; i < settings_.shutdown_frames; ++i) {
    rt_send_actuator(0, false);
    stats_.shutdown_frames.fetch_add(1, std::memory_order_relaxed);
  }
  stats_.running.store(false, std::memory_order_relaxed);
  stats_.finished.store(true, std::memory_order_relaxed);
}

void RtLoop::rt_run(const std::atomic<bool>& stop) noexcept {
  rt_start();
  while (!stop.load(std::memory_order_relaxed)) {
    if (!rt_cycle()) break;
  }
  rt_shutdown();
}

}  // namespace stagectl
