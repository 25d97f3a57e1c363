#include "stagectl/runtime/rt_loop.hpp"

#include <algorithm>
#include <cmath>

#include "stagectl/config/derived.hpp"
#include "stagectl/runtime/trace_tap.hpp"

namespace stagectl {

RtCounters RtStats::counters() const noexcept {
  RtCounters c;
#define STAGECTL_X(name, doc) c.name = name.load(std::memory_order_relaxed);
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  return c;
}

std::vector<HistogramReport> RtStats::histograms() const {
  std::vector<HistogramReport> reports;
#define STAGECTL_X(name, lo, hi, doc) reports.push_back({#name, name.summary()});
  STAGECTL_RT_HISTOGRAMS(STAGECTL_X)
#undef STAGECTL_X
  return reports;
}

std::int64_t run_end_cycle(const ControllerConfig& config, double schedule_duration, double tail_s,
                           bool run_forever) {
  // Exactly the sample count of `stagectl sim` (src/sim/simulator.cpp): ceil(duration / Ts).
  return run_forever ? 0
                     : static_cast<std::int64_t>(
                           std::ceil((schedule_duration + tail_s) / config.loop.sample_time()));
}

RtLoop::RtLoop(const RtLoopSettings& settings, SessionLoop& session, CanTransport& transport,
               SpscRing<RtSample>& ring, TripleBuffer<ThetaTarget>& theta,
               SpscRing<LoopRequest>& commands, RtStats& stats)
    : settings_(settings),
      session_(session),
      transport_(transport),
      ring_(ring),
      theta_buffer_(theta),
      commands_(commands),
      stats_(stats),
      classifier_(settings.node_id),
      node_id_(checked_node_id(settings.node_id)),
      timer_(settings.period_ns),
      pll_(settings.pll),
      slip_persistence_periods_(std::max<std::int64_t>(1, 100'000'000 / settings.period_ns)),
      servo_blocks_(static_cast<std::uint64_t>(std::max<std::int64_t>(
          1, std::llround(kServoBlockSeconds * 1e9 / static_cast<double>(settings.period_ns))))),
      ring_slack_(std::max<std::uint64_t>(1, ring.capacity() / 2)) {
  stats_.servo.block_cycles.store(servo_blocks_.block_cycles(), std::memory_order_relaxed);
}

void RtLoop::rt_start() noexcept {
  // Deadlines on the CLOCK_MONOTONIC grid n·T (a real-time drive emulator phases itself to it).
  // With the PLL the grid only serves until the first frame sets the phase.
  timer_.start(next_grid_deadline(monotonic_ns() + settings_.period_ns, settings_.period_ns, 0));
  pll_.rt_reset();
  slip_reference_ = false;
  pending_ = false;
  const std::int64_t now = monotonic_ns();
  last_active_ns_ = now;
  stats_.running.store(true, std::memory_order_relaxed);
}

void RtLoop::rt_send_actuator(double force, bool enable) noexcept {
  ActuatorMessage message;
  message.force_counts = enable ? force_to_counts(force, settings_.scaling) : 0;
  message.sequence = last_used_sequence_;
  message.enable = enable;
  last_sent_ = message;
  answered_any_ = true;
  last_answered_sequence_ = message.sequence;
  const TxStatus status = transport_.rt_send(encode_actuator(message, node_id_, settings_.fd));
  if (status == TxStatus::kOk) {
    consecutive_tx_failures_ = 0;
    return;
  }
  ++consecutive_tx_failures_;
  if (status == TxStatus::kQueueFull) {
    stats_.tx_queue_full.fetch_add(1, std::memory_order_relaxed);
  } else {  // kError, kNetDown, kNoDevice
    stats_.tx_errors.fetch_add(1, std::memory_order_relaxed);
  }
}

// Which received frames are acted on: in-order frames and forward jumps (the newest sample;
// the lost ones are counted); duplicates and frames behind the newest are counted and
// ignored, with one lockstep recovery: a duplicate of the frame we last answered gets that same
// actuator frame again (ours was lost, the drive repeats its sample).
RtLoop::Accept RtLoop::rt_accept(const CanFrame& frame, std::int64_t rx_ns,
                                 bool check_age) noexcept {
  EncoderMessage message;
  const FrameKind kind = classifier_.rt_classify(frame, message);
  int lost = 0;
  if (kind == FrameKind::kOk || kind == FrameKind::kSequenceJump || kind == FrameKind::kDuplicate) {
    peer_heard_ = true;
  }
  if (kind == FrameKind::kSequenceJump && have_first_) {
    lost = static_cast<int>(static_cast<Sequence>(message.sequence - last_used_sequence_)) - 1;
  } else if (kind == FrameKind::kDuplicate) {
    if (answered_any_ && message.sequence == last_answered_sequence_) {
      stats_.retransmits.fetch_add(1, std::memory_order_relaxed);
      transport_.rt_send(encode_actuator(last_sent_, node_id_, settings_.fd));
      return Accept::kRetransmit;
    }
    if (have_first_) {
      stats_.ignored_frames.fetch_add(1, std::memory_order_relaxed);
      return Accept::kNone;
    }
  } else if (kind == FrameKind::kBehind) {
    stats_.ignored_frames.fetch_add(1, std::memory_order_relaxed);  // older than the newest
    return Accept::kNone;
  } else if (kind != FrameKind::kOk && kind != FrameKind::kSequenceJump) {
    return Accept::kNone;  // malformed (counted by kind in the classifier)
  }
  if (check_age && rx_ns > 0 && monotonic_ns() - rx_ns > settings_.max_frame_age_ns) {
    stats_.stale_frames.fetch_add(1, std::memory_order_relaxed);
    return Accept::kNone;
  }
  encoder_ = message;
  encoder_rx_ns_ = rx_ns;
  encoder_lost_ = lost;
  return Accept::kFresh;
}

bool RtLoop::rt_wait_frame(std::int64_t deadline_ns, bool check_age, std::int64_t now_ns) noexcept {
  // now_ns: the caller's clock reading from right before, when it has one (a system call less
  // per cycle; under User-Mode Linux each is trapped, docs/vcan-harness.md); < 0: read it here.
  std::int64_t now = now_ns >= 0 ? now_ns : monotonic_ns();
  while (true) {
    const std::int64_t remaining = std::max<std::int64_t>(0, deadline_ns - now);
    CanFrame frame;
    std::int64_t rx_ns = 0;
    const RxStatus status = transport_.rt_receive(frame, remaining, &rx_ns);
    if (status != RxStatus::kFrame) return false;  // timeout, or an error (counted inside)
    if (rt_accept(frame, rx_ns, check_age) == Accept::kFresh) return true;
    if (remaining == 0) return false;
    now = monotonic_ns();
  }
}

// loop.clock encoder: the drive is the time master and the loop counts in its samples. Each
// fresh frame starts a cycle; k advances by the sequence difference, so samples the drive sent
// and we never got are missed cycles (a forward jump), whatever the wall clock did. A host stall
// (the whole process stopped) is therefore not a fault. A drive in another process that falls
// silent for peer_timeout_s of the loop's own running time is peer_lost.
bool RtLoop::rt_cycle_encoder_clock() noexcept {
  constexpr std::int64_t kWaitSliceNs = 20'000'000;  // latency of the stop flag and commands
  // Longer than this, the loop itself was not running (descheduled, SIGSTOP): past the deadline
  // of its wait. That time is left out of the peer's silence (the peer had no chance to be
  // heard), the rest of the time adds up.
  constexpr std::int64_t kStallNs = 10'000'000;
  // One clock reading per cycle here, `start`: each is a system call, trapped under User-Mode
  // Linux (docs/vcan-harness.md). The wait follows the previous cycle's control step at once,
  // so its slice counts from that cycle's start (last_active_ns_), and the loop's running time
  // goes from start to start: a stall anywhere in the cycle, the control step included, shows
  // as a wait that ended more than kStallNs past its deadline.
  const std::int64_t before = last_active_ns_;
  const std::int64_t deadline = before + kWaitSliceNs;
  const bool fresh = rt_wait_frame(deadline, false, before);
  const std::int64_t start = monotonic_ns();
  const std::int64_t stalled = std::max<std::int64_t>(0, start - deadline - kStallNs);
  if (stalled > 0) stats_.host_stalls.fetch_add(1, std::memory_order_relaxed);
  peer_silent_ns_ += std::max<std::int64_t>(0, start - last_active_ns_ - stalled);
  last_active_ns_ = start;
  if (peer_heard_) peer_silent_ns_ = 0;  // a valid frame from the drive during this wait
  peer_heard_ = false;
  LoopInput input;
  input.fresh = fresh;
  input.missed_cycles = 0;  // counted in the drive's samples (lost_samples), not in wall time
  if (fresh) {
    if (have_first_) {
      k_ += static_cast<Sequence>(encoder_.sequence - last_used_sequence_);
    } else {
      k_ = 0;
    }
    input.lost_samples = encoder_lost_;
    if (encoder_rx_ns_ > 0) {
      stats_.wake_latency_ns.record(static_cast<double>(start - encoder_rx_ns_));
    }
  } else if (have_first_ && settings_.peer_timeout_ns > 0 &&
             peer_silent_ns_ >= settings_.peer_timeout_ns) {
    input.shell_fault = SafetyCause::kPeerLost;
    input.shell_fault_value = static_cast<double>(peer_silent_ns_) * 1e-9;
  }
  input.cycle = k_;
  return rt_control(input, start, start);
}

// loop.clock timer: our own absolute deadlines; then the newest encoder frame, waiting at most
// loop.rx_window_us for a fresh one. Every period without a fresh sample is a missed cycle,
// the periods an overrun skipped included.
bool RtLoop::rt_cycle_timer_clock(LoopInput& input) noexcept {
  const TimerTick tick = timer_.wait_next();
  stats_.wake_latency_ns.record(static_cast<double>(tick.wake_ns - tick.deadline_ns));
  stats_.overruns.store(timer_.overruns(), std::memory_order_relaxed);
  stats_.skipped_periods.store(timer_.skipped_periods(), std::memory_order_relaxed);
  consecutive_overruns_ = tick.skipped > 0 ? consecutive_overruns_ + 1 : 0;
  bool fresh = false;
  CanFrame frame;
  std::int64_t rx_ns = 0;
  int lost = 0;
  // Following the drive's phase, a frame received after this deadline's receive window is the
  // next period's sample (this cycle woke late): it is kept for the next cycle, so that a late
  // wake-up does not take two samples in one period and none in the next.
  const bool pll = settings_.clock_sync == LoopParams::ClockSync::kPll;
  const bool hold_next = pll && pll_.phase_set();
  const std::int64_t horizon_ns = tick.deadline_ns + settings_.rx_window_ns;
  bool held = false;
  if (pending_) {
    pending_ = false;
    if (rt_accept(pending_frame_, pending_rx_ns_, true) == Accept::kFresh) {
      lost += encoder_lost_;
      fresh = true;
    }
  }
  auto drain = [&] {
    while (transport_.rt_receive(frame, 0, &rx_ns) == RxStatus::kFrame) {
      if (hold_next && rx_ns > horizon_ns) {
        pending_frame_ = frame;
        pending_rx_ns_ = rx_ns;
        pending_ = held = true;
        return;
      }
      if (rt_accept(frame, rx_ns, true) == Accept::kFresh) {
        lost += encoder_lost_;  // keep the newest; the older ones are counted, not lost
        fresh = true;
      }
    }
  };
  drain();
  if (!fresh && !held) {
    // Following the drive, the window ends rx_window_us after the deadline, however late this
    // cycle woke: a frame after that is the next period's.
    fresh =
        rt_wait_frame((hold_next ? tick.deadline_ns : tick.wake_ns) + settings_.rx_window_ns, true);
    if (fresh) lost = encoder_lost_;
    // PLL: a drive that was late sends the samples it owes back to back; the ones already
    // queued behind the late frame are this cycle's too (taking the late one alone and its
    // successors next cycle would count two slips for one late drive).
    if (fresh && pll) drain();
  }
  if (fresh) rt_count_slips(tick.index);
  if (settings_.clock_sync == LoopParams::ClockSync::kPll) rt_follow_drive(tick, fresh);
  if (!have_first_ && fresh) tick_origin_ = tick.index;
  k_ = tick.index - tick_origin_;
  input.cycle = k_;
  input.fresh = fresh;
  // Periods an overrun skipped are cycles the loop did not close, whether or not the drive's
  // frames for them arrived.
  input.lost_samples =
      fresh ? std::max<int>(lost, static_cast<int>(std::min<std::int64_t>(tick.skipped, 1 << 30)))
            : 0;
  if (have_first_) {
    // This tick and the periods the overrun skipped since the last fresh sample.
    input.missed_cycles = static_cast<int>(std::min<std::int64_t>(1 + tick.skipped, 1 << 30));
  }
  if (consecutive_overruns_ >= settings_.max_consecutive_overruns) {
    input.shell_fault = SafetyCause::kOverruns;
    input.shell_fault_value = consecutive_overruns_;
  }
  // The receive part ends here: what follows is the loop's own work (control_ns). One clock
  // reading more per cycle (vDSO on the host, no system call).
  return rt_control(input, tick.wake_ns, monotonic_ns());
}

// Per fresh cycle, the drive's samples since the last fresh cycle (the sequence difference:
// samples used or superseded by a newer one in the same cycle, and samples lost on the bus,
// which the drive did sample) against the loop periods elapsed. Host jitter — a frame late for
// its cycle, a late wake-up, a descheduled drive catching up — makes as many ahead as behind
// within a few cycles (samples_ahead, samples_behind); a slip between the two clocks shifts
// their running difference for good. sample_slips counts those lasting shifts: a difference
// that has held for slip_persistence_periods_ (0.1 s; the free grid at 100 ppm slips once a
// second, host jitter settles within a few periods).
void RtLoop::rt_count_slips(std::int64_t tick_index) noexcept {
  // Beyond half the 16-bit sequence range the sample count is ambiguous: start over (3 s of
  // silence at 10 kHz is an encoder timeout anyway).
  if (slip_reference_ && tick_index - last_fresh_tick_ < 32768) {
    const auto samples =
        static_cast<std::int64_t>(static_cast<Sequence>(encoder_.sequence - last_fresh_sequence_));
    const std::int64_t periods = tick_index - last_fresh_tick_;
    // Ahead and behind apart: a late frame or a late wake-up makes one of each (the difference
    // returns to zero), a drift between the clocks only one kind (samples_ahead −
    // samples_behind is the drive's samples minus the loop's periods over the run).
    const std::int64_t slips = samples > periods ? samples - periods : periods - samples;
    if (slips > 0) {
      auto& side = samples > periods ? stats_.samples_ahead : stats_.samples_behind;
      side.fetch_add(static_cast<std::uint64_t>(slips), std::memory_order_relaxed);
      sample_offset_ += samples - periods;
    }
  }
  if (sample_offset_ == settled_offset_) {
    displaced_since_tick_ = -1;
  } else if (displaced_since_tick_ < 0) {
    displaced_since_tick_ = tick_index;
  } else if (tick_index - displaced_since_tick_ >= slip_persistence_periods_) {
    const std::int64_t shift = sample_offset_ - settled_offset_;
    stats_.sample_slips.fetch_add(static_cast<std::uint64_t>(shift > 0 ? shift : -shift),
                                  std::memory_order_relaxed);
    settled_offset_ = sample_offset_;
    displaced_since_tick_ = -1;
  }
  slip_reference_ = true;
  last_fresh_sequence_ = encoder_.sequence;
  last_fresh_tick_ = tick_index;
}

// loop.clock_sync pll: the next deadline from the PLL on this cycle's frame (the newest used,
// by its receive time); a cycle without one, or a transport without receive times, holds over.
void RtLoop::rt_follow_drive(const TimerTick& tick, bool fresh) noexcept {
  const bool measured = fresh && encoder_rx_ns_ > 0;
  timer_.set_next_deadline(pll_.rt_update(tick.deadline_ns, measured, encoder_rx_ns_));
  if (pll_.phase_steps() != phase_steps_seen_) {
    // The phase was set directly: the next deadline moved by up to half a period (the wrap
    // keeps a period at least T/2 long), so the frame-to-period pairing restarts there. A shift
    // it makes is the new phase, not a slip: the count takes its reference at the next fresh
    // cycle.
    phase_steps_seen_ = pll_.phase_steps();
    slip_reference_ = false;
    settled_offset_ = sample_offset_;
    displaced_since_tick_ = -1;
  }
  stats_.pll_state.store(static_cast<std::uint8_t>(pll_.state()), std::memory_order_relaxed);
  stats_.pll_phase_error_ns.store(pll_.phase_error_ns(), std::memory_order_relaxed);
  stats_.pll_period_ppm.store(pll_.mean_period_ppm(), std::memory_order_relaxed);
  stats_.pll_locks.store(pll_.locks(), std::memory_order_relaxed);
  stats_.pll_losses.store(pll_.losses(), std::memory_order_relaxed);
}

bool RtLoop::rt_cycle() noexcept {
  stats_.iterations.fetch_add(1, std::memory_order_relaxed);
  if (settings_.clock == LoopParams::Clock::kEncoder) return rt_cycle_encoder_clock();
  LoopInput input;
  return rt_cycle_timer_clock(input);
}

// Faults the loop sees outside the frames: the transport's link, refused sends, requests
// from other threads. The first is reported once, on its edge.
SafetyCause RtLoop::rt_shell_fault() noexcept {
  const LinkState link = transport_.rt_link_state();
  SafetyCause cause = SafetyCause::kNone;
  if (link != link_state_) {
    link_state_ = link;
    stats_.link_state.store(static_cast<std::uint8_t>(link), std::memory_order_relaxed);
    switch (link) {
      case LinkState::kOk:
        break;
      case LinkState::kErrorPassive:
        cause = SafetyCause::kErrorPassive;
        break;
      case LinkState::kBusOff:
        cause = SafetyCause::kBusOff;
        break;
      case LinkState::kNetDown:
        cause = SafetyCause::kNetDown;
        break;
      case LinkState::kNoDevice:
        cause = SafetyCause::kNoDevice;
        break;
    }
  }
  if (cause == SafetyCause::kNone &&
      consecutive_tx_failures_ >= settings_.max_consecutive_tx_failures) {
    cause = SafetyCause::kTxFailure;
  }
  const std::uint8_t requested = requested_fault_.exchange(0, std::memory_order_acquire);
  if (cause == SafetyCause::kNone && requested != 0) cause = static_cast<SafetyCause>(requested);
  return cause;
}

namespace {

// A hint to the CPU that this is a spin-wait (it saves power and yields the core's pipeline to
// a sibling hyper-thread); no system call.
inline void spin_pause() noexcept {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__)
  asm volatile("yield");
#endif
}

}  // namespace

std::int64_t RtLoop::rt_wait_for_learner() noexcept {
  const std::uint64_t produced = stats_.learning_samples.load(std::memory_order_relaxed);
  const std::uint64_t consumed = learner_consumed_->load(std::memory_order_acquire);
  if (consumed >= produced) return 0;
  // Due: a publication may follow sample `produced`; or the ring is half full (a publication
  // interval longer than the ring must not overflow it). Waiting otherwise changes nothing
  // but the speed: the θ in the buffer is already the one published after the last multiple.
  const bool due = handover_every_ != 0 && produced % handover_every_ == 0;
  if (!due && produced - consumed < ring_slack_) return 0;
  stats_.learner_waits.fetch_add(1, std::memory_order_relaxed);
  // The learning thread takes a batch in a few microseconds once awake: spin that long first
  // (no system call), then sleep in slices so that a learning thread sharing this CPU (a
  // SCHED_FIFO loop would starve it by spinning) gets it, and a sleeping one is not raced.
  constexpr int kSpins = 2000;  // ≈ 10-100 µs of pause instructions
  constexpr std::int64_t kSliceNs = 20'000;
  // A slice that took longer than this, the loop itself was not running (SIGSTOP, the host):
  // that time is not the learning side's.
  constexpr std::int64_t kStallNs = 10'000'000;
  for (int i = 0; i < kSpins; ++i) {
    spin_pause();
    if (learner_consumed_->load(std::memory_order_acquire) >= produced) return 0;
  }
  std::int64_t waited_ns = 0;
  const std::int64_t began = monotonic_ns();
  std::int64_t before = began;
  while (learner_consumed_->load(std::memory_order_acquire) < produced) {
    if (waited_ns > settings_.learner_wait_timeout_ns) {
      // A dead learning side: a controlled stop with the cause, and no more waiting this run
      // (the loop runs on the last θ, as after a learning fault).
      handover_abandoned_ = true;
      std::uint8_t none = 0;
      requested_fault_.compare_exchange_strong(
          none, static_cast<std::uint8_t>(SafetyCause::kLearningStalled), std::memory_order_release,
          std::memory_order_relaxed);
      learner_stall_s_ = static_cast<double>(waited_ns) * 1e-9;
      break;
    }
    sleep_until_ns(before + kSliceNs);
    const std::int64_t now = monotonic_ns();
    if (now - before > kSliceNs + kStallNs) {
      stats_.host_stalls.fetch_add(1, std::memory_order_relaxed);  // as rt_cycle_encoder_clock
    }
    waited_ns += std::min(now - before, kSliceNs + kStallNs);
    before = now;
  }
  // The drive cannot send before it has our answer: the peer's silence and the loop's stalls
  // count from here (rt_cycle_encoder_clock).
  last_active_ns_ = monotonic_ns();
  return last_active_ns_ - began;
}

bool RtLoop::rt_control(LoopInput& input, std::int64_t start_ns, std::int64_t sample_ns) noexcept {
  // Encoder clock: θ tied to the sample count (set_lockstep_handover); then θ applied in this
  // cycle is the newest the learning thread has published (wait-free).
  if (learner_consumed_ != nullptr && !handover_abandoned_ &&
      settings_.clock == LoopParams::Clock::kEncoder) {
    // The wait is not the cycle's receive or computation time: its timings leave it out.
    const std::int64_t waited_ns = rt_wait_for_learner();
    start_ns += waited_ns;
    sample_ns += waited_ns;
  }
  theta_buffer_.rt_read(session_.rt_theta_slot());
  const bool fresh = input.fresh;
  if (!have_first_) {
    // Waiting for the drive: nothing to control, nothing to time out yet. A stop request ends
    // the run here: a drive that never answered was never enabled, so there is nothing to
    // bring to rest (the shutdown frames still go out).
    if (!fresh) return !(stop_ != nullptr && stop_->load(std::memory_order_relaxed));
    have_first_ = true;
    enable_requested_ = settings_.enable_on_start;
  } else if (fresh) {
    stats_.sequence_gap.record(
        static_cast<double>(static_cast<Sequence>(encoder_.sequence - last_used_sequence_)));
  }
  if (fresh) {
    last_used_sequence_ = encoder_.sequence;
    input.measured_position = counts_to_position(encoder_.position_counts, settings_.scaling);
    input.status = encoder_.status;
    stats_.measured_position.store(input.measured_position, std::memory_order_relaxed);
    stats_.fresh_cycles.fetch_add(1, std::memory_order_relaxed);
    if (input.lost_samples > 0) {
      stats_.lost_samples.fetch_add(static_cast<std::uint64_t>(input.lost_samples),
                                    std::memory_order_relaxed);
    }
    if (encoder_rx_ns_ > 0) {
      stats_.frame_age_ns.record(static_cast<double>(monotonic_ns() - encoder_rx_ns_));
    }
  } else if (input.missed_cycles > 0) {
    stats_.missed_cycles.fetch_add(static_cast<std::uint64_t>(input.missed_cycles),
                                   std::memory_order_relaxed);
  }
  if (input.shell_fault == SafetyCause::kNone) {
    input.shell_fault = rt_shell_fault();
    if (input.shell_fault == SafetyCause::kTxFailure) {
      input.shell_fault_value = consecutive_tx_failures_;
    } else if (input.shell_fault == SafetyCause::kLearningStalled) {
      input.shell_fault_value = learner_stall_s_;
    }
  }
  // One command per cycle: the stop flag first (and a vanished device, which ends the
  // process), then the start-up enable, then the queue.
  if (!finish_sent_ && ((stop_ && stop_->load(std::memory_order_relaxed)) ||
                        input.shell_fault == SafetyCause::kNoDevice)) {
    input.command = LoopCommand::kFinish;
    finish_sent_ = true;
  } else if (enable_requested_ && fresh) {
    input.command = LoopCommand::kEnable;
    enable_requested_ = false;
  } else if (commands_.pop(input.command)) {
    stats_.commands.fetch_add(1, std::memory_order_relaxed);
  }

  // A live retune: at this cycle boundary, before the step that uses it.
  RetuneSet* retuned = nullptr;
  if (retune_offer_.load(std::memory_order_relaxed) != nullptr) {
    retuned = retune_offer_.exchange(nullptr, std::memory_order_acquire);
    if (retuned != nullptr) session_.rt_retune(*retuned, k_);
  }
  const LoopOutput out = session_.rt_step(input);
  if (out.send || retuned != nullptr) rt_record_retune(out, retuned);
  if (out.cleared) classifier_.rt_reset_sequence();
  if (out.command_refused) stats_.refused_commands.fetch_add(1, std::memory_order_relaxed);
  rt_publish_motion(input.command, out);
  // The operator's servo: the cycles closed_cycles counts (the servo ran, its force sent with
  // enable = 1), not the last one of a stop, whose frame is the disable.
  if (out.closed && out.enable) rt_publish_servo(out);
  if (out.has_sample) {
    // A full ring is counted there; the push never waits (the lockstep handover waits at the
    // next cycle's start, before the θ it applies, and keeps the ring from filling).
    ring_.rt_push(out.sample);
    // The count the lockstep handover waits on (and the supervisor's stall check reads).
    stats_.learning_samples.fetch_add(1, std::memory_order_release);
  }
  if (out.send) {
    // Counted before the force goes out, so that whoever sees the force also sees the count.
    if (out.enable) stats_.closed_cycles.fetch_add(1, std::memory_order_release);
    const std::int64_t send_ns = monotonic_ns();
    rt_send_actuator(out.force, out.enable);
    const std::int64_t sent_ns = monotonic_ns();
    // compute = receive + control + send, each recorded for the cycles that sent a frame.
    stats_.receive_ns.record(static_cast<double>(sample_ns - start_ns));
    stats_.control_ns.record(static_cast<double>(send_ns - sample_ns));
    stats_.send_ns.record(static_cast<double>(sent_ns - send_ns));
    stats_.compute_ns.record(static_cast<double>(sent_ns - start_ns));
    if (fresh && encoder_rx_ns_ > 0) {
      stats_.encoder_to_actuator_ns.record(static_cast<double>(sent_ns - encoder_rx_ns_));
    }
  }
  if (out.safety.latched) stats_.safe_cycles.fetch_add(1, std::memory_order_relaxed);

  if (out.safety.tripped) {
    const SafetyLatch& trip = session_.safety().last_trip();
    stats_.safety_cause.store(static_cast<std::uint8_t>(trip.cause), std::memory_order_relaxed);
    stats_.safety_trip_cycle.store(trip.cycle, std::memory_order_relaxed);
    stats_.safety_trip_value.store(trip.value, std::memory_order_relaxed);
    stats_.safety_trips.store(session_.safety().trips(), std::memory_order_release);
  }
  stats_.last_cycle.store(k_, std::memory_order_relaxed);
  stats_.safe_state.store(out.safety.latched, std::memory_order_relaxed);
  // Released after the trip's cause and count: whoever acquires a fault state also sees the
  // trip that latched it (a status read between the two would report the previous cause).
  stats_.machine_state.store(static_cast<std::uint8_t>(out.state), std::memory_order_release);
  if (trace_) {
    trace_->rt_record(k_, input, out, session_.theta(), session_.safety().last_trip().cause);
  }
  if (out.finished) {
    stats_.run_end.store(static_cast<std::uint8_t>(session_.run_end()), std::memory_order_relaxed);
  }
  return !out.finished;
}

bool RtLoop::offer_retune(RetuneSet* set) noexcept {
  if (retune_offer_.load(std::memory_order_acquire) != nullptr ||
      retune_retired_.load(std::memory_order_acquire) != nullptr) {
    return false;
  }
  retune_offer_.store(set, std::memory_order_release);
  return true;
}

// The force and error steps of every sent cycle (the scale a switch is judged against), and at
// a retune's cycle its record; then the applied set goes back to the reload.
void RtLoop::rt_record_retune(const LoopOutput& out, RetuneSet* retuned) noexcept {
  // 1/e in 1000 cycles: the recent peak forgets a past transient within ~0.1 s at 10 kHz.
  constexpr double kPeakDecay = 0.999;
  if (out.send) {
    const double step = std::abs(out.force - last_force_);
    if (retuned != nullptr) {
      stats_.retune_force_step.store(step, std::memory_order_relaxed);
      stats_.retune_prior_force_step.store(force_step_peak_, std::memory_order_relaxed);
    }
    force_step_peak_ = std::max(step, force_step_peak_ * kPeakDecay);
    last_force_ = out.force;
  }
  if (out.closed) {
    if (retuned != nullptr) {
      stats_.retune_error_step.store(std::abs(out.cycle.error - last_error_),
                                     std::memory_order_relaxed);
    }
    last_error_ = out.cycle.error;
  }
  if (retuned == nullptr) return;
  stats_.retune_generation.store(retuned->generation, std::memory_order_relaxed);
  stats_.retune_cycle.store(k_, std::memory_order_relaxed);
  stats_.retunes.fetch_add(1, std::memory_order_relaxed);
  retune_retired_.store(retuned, std::memory_order_release);
}

void RtLoop::rt_publish_motion(const LoopRequest& request, const LoopOutput& out) noexcept {
  if (!out.command_refused) {
    if (request.command == LoopCommand::kMove) {
      stats_.moves_started.fetch_add(1, std::memory_order_relaxed);
    } else if (request.command == LoopCommand::kProfile) {
      stats_.profiles_started.fetch_add(1, std::memory_order_relaxed);
    } else if (request.command == LoopCommand::kHalt && out.motion == MotionState::kHalting) {
      stats_.motion_halts.fetch_add(1, std::memory_order_relaxed);
    }
  }
  if (out.move_done) stats_.moves_done.fetch_add(1, std::memory_order_relaxed);
  if (out.profile_done) stats_.profiles_done.fetch_add(1, std::memory_order_relaxed);
  stats_.motion_state.store(static_cast<std::uint8_t>(out.motion), std::memory_order_relaxed);
  stats_.motion_rest_position.store(out.rest_position, std::memory_order_relaxed);
  stats_.measured_velocity.store(out.measured_velocity, std::memory_order_relaxed);
  // Release: the schedule's owner frees it once it reads another tag (after the last use).
  stats_.motion_profile_tag.store(out.profile_tag, std::memory_order_release);
  if (request.tag != 0) {
    const auto refusal = out.command_refused ? out.refusal : CommandRefusal::kNone;
    stats_.motion_answer.store(
        (std::uint64_t{request.tag} << 8) | static_cast<std::uint64_t>(refusal),
        std::memory_order_release);
  }
}

void RtLoop::rt_publish_servo(const LoopOutput& out) noexcept {
  ServoPublication& servo = stats_.servo;
  servo.last.store(ServoValues{k_, out.cycle.reference.position, out.cycle.measured,
                               out.cycle.error, out.force});
  // A completed block goes into the ring before the next one is published as current: a reader
  // that sees block i being filled finds i − 1 in the ring.
  if (servo_blocks_.add(out.cycle.error, out.force)) {
    const ServoBlock& done = servo_blocks_.completed();
    servo.completed[done.index % kServoBlockRing].store(done);
  }
  servo.current.store(servo_blocks_.current());
}

ServoWindowRead read_servo_window(const ServoPublication& servo, std::uint64_t since) noexcept {
  ServoWindowRead r;
  const ServoBlock current = servo.current.load();
  r.next_since = current.index;
  // The oldest block the ring can still hold; the slot's own index tells whether it does.
  const std::uint64_t held_from =
      current.index > kServoBlockRing ? current.index - kServoBlockRing : 0;
  std::uint64_t first = std::min(since, current.index);
  if (first < held_from) {
    first = held_from;
    r.complete = false;
  }
  r.window.index = first;
  r.first = first;
  for (std::uint64_t i = first; i < current.index; ++i) {
    const ServoBlock block = servo.completed[i % kServoBlockRing].load();
    if (block.index != i) {  // overwritten meanwhile (or never written): start after it
      r.window = ServoBlock{};
      r.window.index = r.first = i + 1;
      r.complete = false;
      continue;
    }
    merge_block(r.window, block);
  }
  merge_block(r.window, current);
  return r;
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
    stats_.shutdown_reads.fetch_add(1, std::memory_order_relaxed);
    EncoderMessage message;
    const FrameKind kind = classifier_.rt_classify(frame, message);
    if (kind == FrameKind::kOk || kind == FrameKind::kSequenceJump) {
      last_used_sequence_ = message.sequence;
      wait_ns = 0;  // then only what is already queued
    }
  }
  // Each frame is checked: one refused by a full queue is retried once the queue has had a
  // period to drain, up to a few periods in all.
  for (int i = 0; i < settings_.shutdown_frames; ++i) {
    bool sent = false;
    for (int attempt = 0; attempt < 4 && !sent; ++attempt) {
      ActuatorMessage message;
      message.sequence = last_used_sequence_;
      sent = transport_.rt_send(encode_actuator(message, node_id_, settings_.fd)) == TxStatus::kOk;
      if (!sent) {
        stats_.shutdown_failures.fetch_add(1, std::memory_order_relaxed);
        sleep_until_ns(monotonic_ns() + settings_.period_ns);
      }
    }
    stats_.shutdown_frames.fetch_add(1, std::memory_order_relaxed);
  }
  stats_.running.store(false, std::memory_order_relaxed);
  stats_.finished.store(true, std::memory_order_relaxed);
}

void RtLoop::rt_run(const std::atomic<bool>& stop) noexcept {
  stop_ = &stop;
  rt_start();
  while (rt_cycle()) {
  }
  rt_shutdown();
}

}  // namespace stagectl
