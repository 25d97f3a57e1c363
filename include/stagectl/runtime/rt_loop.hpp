#pragma once
// The daemon's real-time loop: one servo cycle per encoder sample, over a CanTransport.
//
// What runs where:
//   - from_rt (the loop thread, SCHED_FIFO): RtLoop::rt_* — receive the encoder frame, classify
//     it, take one command from the command queue, SessionLoop::rt_step (the machine, the servo
//     step, safety: stagectl/session/loop_machine.hpp), encode and send the actuator frame,
//     push the session's RtSample into the SPSC ring, read θ from the triple buffer, record the
//     statistics. No allocation, lock, log, exception or system call other than the CAN socket
//     (or the virtual bus's futex) and the clock.
//   - from_non_rt (the learning thread, LearningWorker): pops RtSamples into the session's
//     learning side (SessionLearning), publishes θ into the triple buffer when it says so.
//   - any thread: RtStats (relaxed atomics, lock-free histograms), RtLoop::request_fault.
//
// Cycle contract, the session's (stagectl/session/servo_session.hpp), which `stagectl sim`
// drives too, so that the daemon in lockstep reproduces it: cycle k uses encoder sample k
// (quantised in the frame), SessionLoop::rt_step with θ_applied, sends the force and enable bit
// it decides, and pushes the RtSample of every profile cycle; θ_applied is the newest θ the
// learning thread published before the cycle started. In the encoder clock (lockstep) that
// newest θ is a function of the sample count alone, as in `stagectl sim`: before a cycle whose
// count of samples handed over is a multiple of the publication interval the loop waits until
// the learning side has consumed them all (RtLoop::set_lockstep_handover), so θ published after
// sample s is applied from the next cycle on, however the threads were scheduled. The timer
// clock never waits: θ arrives when the learning thread gets to it.

#include <atomic>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "stagectl/can/transport.hpp"
#include "stagectl/concurrency/histogram.hpp"
#include "stagectl/concurrency/seqlock.hpp"
#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/clock_pll.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/session/servo_session.hpp"
#include "stagectl/session/servo_window.hpp"

namespace stagectl {

class TraceTap;

// The loop's counters, one line each (name, what it counts: the metrics' HELP text). RtStats
// holds them as relaxed atomics, RtCounters (the daemon's summary) as plain numbers, and the
// daemon's JSON "loop" object uses the names as keys.
#define STAGECTL_RT_COUNTERS(X)                                                          \
  X(iterations, "loop iterations (ticks, or frames and timeouts)")                       \
  X(fresh_cycles, "cycles with a fresh encoder sample")                                  \
  X(closed_cycles, "servo cycles with a force sent, enabled")                            \
  X(learning_samples, "samples handed to the learning side (profile, commanded motion)") \
  X(safe_cycles, "cycles with a fault latched")                                          \
  X(missed_cycles, "cycles without a fresh encoder sample (timer clock)")                \
  X(lost_samples, "encoder samples lost in forward sequence jumps")                      \
  X(stale_frames, "valid encoder frames too old to use (timer clock)")                   \
  X(ignored_frames, "duplicates and frames behind the newest, not acted on")             \
  X(retransmits, "actuator frames resent for a duplicate encoder frame")                 \
  X(tx_queue_full, "actuator frames refused by a full transmit queue")                   \
  X(tx_errors, "actuator frames that failed to send")                                    \
  X(overruns, "timer clock: cycles that ended after the next deadline")                  \
  X(skipped_periods, "timer clock: deadlines skipped after overruns")                    \
  X(host_stalls, "encoder clock: the loop itself was not running (not a fault)")         \
  X(sample_slips, "timer clock: lasting shifts of drive samples against loop periods")   \
  X(samples_ahead, "timer clock: Σ drive samples beyond the loop periods, per cycle")    \
  X(samples_behind, "timer clock: Σ loop periods beyond the drive samples, per cycle")   \
  X(pll_locks, "timer clock, pll: the PLL locked (first lock and re-locks)")             \
  X(pll_losses, "timer clock, pll: the PLL lost its lock")                               \
  X(commands, "commands taken from the command queue")                                   \
  X(refused_commands, "commands that did not apply in the machine's state")              \
  X(moves_started, "commanded moves begun (move_to)")                                    \
  X(moves_done, "commanded moves that came to rest on their target")                     \
  X(profiles_started, "commanded profiles begun (play_profile)")                         \
  X(profiles_done, "commanded profiles played to their end")                             \
  X(motion_halts, "motions brought to rest by the halt command (stop_motion)")           \
  X(shutdown_frames, "zero-force, enable = 0 frames sent at shutdown")                   \
  X(shutdown_reads, "encoder frames read at shutdown (answered by the shutdown frames)") \
  X(shutdown_failures, "shutdown frames the transport refused")                          \
  X(retunes, "live retunes applied at a cycle boundary (reload)")                        \
  X(learner_waits, "encoder clock: cycles that waited for the learning side's θ")

// The loop's histograms: name (with its unit), range, and what it measures (the metrics' HELP
// text). 100 ns .. 1 s for times, 1 .. 65536 for sequence gaps (frames, the 16-bit sequence's
// range); 20 bins per decade (12 % resolution, concurrency/histogram.hpp).
#define STAGECTL_RT_HISTOGRAMS(X)                                                              \
  X(wake_latency_ns, 100.0, 1e9,                                                               \
    "timer clock: wake-up − deadline; encoder clock: cycle start − frame RX time")             \
  X(compute_ns, 100.0, 1e9, "cycle start (wake-up) → the actuator frame handed to the socket") \
  X(receive_ns, 100.0, 1e9,                                                                    \
    "cycle start (wake-up) → the encoder sample in hand: the receive part")                    \
  X(control_ns, 100.0, 1e9, "encoder sample in hand → the send begins: the computation alone") \
  X(send_ns, 100.0, 1e9, "the actuator frame's send call, until it returned")                  \
  X(frame_age_ns, 100.0, 1e9, "encoder frame RX time → used by a cycle")                       \
  X(sequence_gap, 1.0, 65537.0,                                                                \
    "consecutive used encoder sequence numbers' difference (1: none lost)")                    \
  X(encoder_to_actuator_ns, 100.0, 1e9,                                                        \
    "encoder frame RX time → the actuator frame answering it sent")

struct RtCounters {
#define STAGECTL_X(name, doc) std::uint64_t name = 0;
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // f(name, value) for every counter, in the order above.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(name, doc) f(#name, name);
    STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
  // f(name, doc, value) likewise, with what the counter counts.
  template <typename F>
  void visit_documented(F&& f) const {
#define STAGECTL_X(name, doc) f(#name, doc, name);
    STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
};

struct HistogramReport {
  std::string name;
  HistogramSummary summary;
};

// The servo for an operator (status, watch, metrics), written by the loop thread at every
// closed cycle (as closed_cycles counts them: the servo ran and its force went out enabled),
// read by any thread: that cycle's values; its e and u summed in blocks of
// kServoBlockSeconds of closed cycles (session/servo_window.hpp), the block being filled and
// the last kServoBlockRing completed ones (block i in slot i % kServoBlockRing). A reader merges
// the blocks since the one it names into its own window (read_servo_window), so any number of
// watchers ask for windows of their own without touching the loop's side.
struct ServoValues {
  std::int64_t cycle = -1;  // k of the last closed cycle (−1: none yet)
  double setpoint = 0.0;    // r(t_k) [m]
  double position = 0.0;    // y_k [m]
  double error = 0.0;       // e_k = r(t_k) − y_k [m]
  double force = 0.0;       // u_k, the force sent [N]
};
// 10 ms blocks: a watch line every 0.25 s (its default) starts within 4 % of its interval of
// the previous line; 4096 of them hold the last 41 s whatever the rate (229 KB).
inline constexpr double kServoBlockSeconds = 0.01;
inline constexpr std::size_t kServoBlockRing = 4096;
struct ServoPublication {
  SeqlockCell<ServoValues> last;
  SeqlockCell<ServoBlock> current;
  std::unique_ptr<SeqlockCell<ServoBlock>[]> completed =
      std::make_unique<SeqlockCell<ServoBlock>[]>(kServoBlockRing);
  std::atomic<std::uint64_t> block_cycles{1};  // closed cycles per block (set by the loop)
};

// A window read from the publication: blocks [first, next_since] merged (the last one the
// block being filled), window.index = first. Blocks the ring no longer holds are left out
// (complete false: the window starts later than asked).
struct ServoWindowRead {
  ServoBlock window{};
  std::uint64_t first = 0;
  std::uint64_t next_since = 0;  // the block being filled: the next window's `since`
  bool complete = true;
};
// Any thread (not the loop's: it copies up to kServoBlockRing blocks). since > the block being
// filled reads that block alone.
ServoWindowRead read_servo_window(const ServoPublication& servo, std::uint64_t since) noexcept;

// Per-cycle statistics, written by the loop thread, read by any thread.
struct RtStats {
#define STAGECTL_X(name, doc) std::atomic<std::uint64_t> name{0};
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
#define STAGECTL_X(name, lo, hi, doc) LogHistogram name{lo, hi};
  STAGECTL_RT_HISTOGRAMS(STAGECTL_X)
#undef STAGECTL_X
  std::atomic<std::int64_t> last_cycle{-1};    // k of the last servo cycle
  std::atomic<bool> safe_state{false};         // a fault is latched
  std::atomic<std::uint8_t> machine_state{0};  // MachineState
  std::atomic<std::uint8_t> run_end{0};        // RunEnd, once finished
  std::atomic<std::uint8_t> link_state{0};     // LinkState of the transport
  // The last trip (SafetyMonitor::last_trip), stored before safety_trips is incremented
  // (release): a reader that acquires safety_trips sees the trip it counts.
  std::atomic<std::uint8_t> safety_cause{0};
  std::atomic<std::int64_t> safety_trip_cycle{-1};
  std::atomic<double> safety_trip_value{0.0};
  std::atomic<std::uint64_t> safety_trips{0};  // the monitor's count (the summary's "safety")
  std::atomic<bool> running{false};
  std::atomic<bool> finished{false};
  // Timer clock with loop.clock_sync pll: the PLL's state (PllState), its last phase error and
  // its period estimate averaged over a second (ClockPll::mean_period_ppm), stored every cycle;
  // pll_locks / pll_losses count the edges (the supervisor logs them).
  std::atomic<std::uint8_t> pll_state{0};
  std::atomic<std::int64_t> pll_phase_error_ns{0};
  std::atomic<double> pll_period_ppm{0.0};
  // The last live retune (RtLoop::offer_retune): its generation and cycle; at the switch
  // |u_k − u_{k−1}| and |e_k − e_{k−1}|, and the peak per-cycle force step before it (decaying
  // by 1/e in 1000 cycles, 0.1 s at 10 kHz): what a bumpless switch is compared with. Stored
  // before the applied set is handed back (release), so its collector sees them.
  std::atomic<std::uint64_t> retune_generation{0};
  std::atomic<std::int64_t> retune_cycle{-1};
  std::atomic<double> retune_force_step{0.0};
  std::atomic<double> retune_error_step{0.0};
  std::atomic<double> retune_prior_force_step{0.0};
  std::atomic<double> measured_position{0.0};  // y of the last fresh encoder sample [m]
  // The stage's speed over the session's velocity window [m/s]; NaN until it is full.
  std::atomic<double> measured_velocity{std::numeric_limits<double>::quiet_NaN()};
  // Commanded motion, stored every cycle: the MotionState; where the set-point rests when idle
  // and enabled (NaN otherwise: the `from` of a move or profile request); the tag of the
  // commanded profile the loop is using (0: none; its owner may free the others it answered).
  std::atomic<std::uint8_t> motion_state{0};
  std::atomic<double> motion_rest_position{std::numeric_limits<double>::quiet_NaN()};
  std::atomic<std::uint32_t> motion_profile_tag{0};
  // The answer to the last tagged request the loop took: (tag << 8) | CommandRefusal, stored
  // (release) after the values above, so that a reader that acquires it sees them as of then.
  std::atomic<std::uint64_t> motion_answer{0};
  ServoPublication servo;

  RtCounters counters() const noexcept;             // relaxed snapshot
  std::vector<HistogramReport> histograms() const;  // allocates: not for the loop thread
  // f(name, doc, histogram) for every histogram, in the order of STAGECTL_RT_HISTOGRAMS.
  template <typename F>
  void visit_histograms(F&& f) const {
#define STAGECTL_X(name, lo, hi, doc) f(#name, doc, name);
    STAGECTL_RT_HISTOGRAMS(STAGECTL_X)
#undef STAGECTL_X
  }
};

// The profile cycles of a finite run: the schedule's duration plus `tail_s`, exactly the
// sample count `stagectl sim` runs, or 0 when run_forever.
std::int64_t run_end_cycle(const ControllerConfig& config, double schedule_duration, double tail_s,
                           bool run_forever);

class RtLoop {
 public:
  // All references must outlive the loop. Construction allocates nothing further.
  // The loop starts with the θ the session's loop side holds. Commands come through
  // `commands` (one producer, any non-RT thread; see Daemon::command).
  RtLoop(const RtLoopSettings& settings, SessionLoop& session, CanTransport& transport,
         SpscRing<RtSample>& ring, TripleBuffer<ThetaTarget>& theta,
         SpscRing<LoopRequest>& commands, RtStats& stats);

  // Arms the clock. Call on the loop thread right before the first rt_cycle.
  void rt_start() noexcept;
  // One cycle per loop.clock. False once the session finished.
  bool rt_cycle() noexcept;
  // rt_start, cycles until the session finished (`stop` asks it to finish: a controlled stop),
  // then rt_shutdown.
  void rt_run(const std::atomic<bool>& stop) noexcept;
  // Sends shutdown_frames zero-force, enable = 0 frames echoing the last sequence.
  void rt_shutdown() noexcept;
  // Any thread: a fault for the loop to latch at its next cycle (the supervisor's view of the
  // learning side, for instance). Lock-free.
  void request_fault(SafetyCause cause) noexcept {
    requested_fault_.store(static_cast<std::uint8_t>(cause), std::memory_order_release);
  }

  // A live retune, one non-RT producer (the reload): the loop takes an offered set at its next
  // cycle boundary, before the session's step (SessionLoop::rt_retune), and hands it back
  // applied. offer_retune is false while a previous set is offered or not yet collected;
  // withdraw_retune takes an offered set back if the loop has not taken it (else nullptr);
  // collect_retune returns the applied set once (else nullptr). Pointer handover, lock-free;
  // the loop neither allocates nor frees.
  bool offer_retune(RetuneSet* set) noexcept;
  RetuneSet* withdraw_retune() noexcept {
    return retune_offer_.exchange(nullptr, std::memory_order_acq_rel);
  }
  RetuneSet* collect_retune() noexcept {
    return retune_retired_.exchange(nullptr, std::memory_order_acquire);
  }

  const Theta& theta_applied() const noexcept { return session_.theta(); }
  bool started() const noexcept { return have_first_; }
  // y of the last encoder sample used [m].
  double last_measured_position() const noexcept {
    return counts_to_position(encoder_.position_counts, settings_.scaling);
  }
  const EncoderFrameClassifier& classifier() const noexcept { return classifier_; }
  const ClockPll& pll() const noexcept { return pll_; }
  const SessionLoop& session() const noexcept { return session_; }
  const RtLoopSettings& settings() const noexcept { return settings_; }
  // Before the loop starts, encoder clock only: tie the θ handover to the sample count. Before
  // a cycle whose count N of samples handed over is a multiple of `publish_every` (the
  // session's SessionPlan::publish_every), or when the ring holds half its capacity, the loop
  // waits until `consumed` (LearningWorker::consumed(), stored after the publication it
  // follows) reaches N: then the newest θ is the one published after sample N, exactly when
  // `stagectl sim` applies it. The wait spins briefly, then sleeps in short slices (the clock:
  // within the loop's rules), bounded by settings.learner_wait_timeout_ns. In lockstep the drive
  // waits for the loop's frame anyway, so the wait costs speed only. publish_every 0 (learning
  // off): only the ring's guard, so that no sample (and no error metric) is lost. The timer
  // clock ignores it: it never waits for the learning thread.
  void set_lockstep_handover(const std::atomic<std::uint64_t>* consumed,
                             std::int64_t publish_every) noexcept {
    learner_consumed_ = consumed;
    handover_every_ = publish_every > 0 ? static_cast<std::uint64_t>(publish_every) : 0;
  }
  // Before the loop starts: every cycle that reaches the session's step is recorded into `tap`
  // (runtime/trace_tap.hpp); nullptr records nothing. The tap must outlive the loop.
  void set_trace_tap(TraceTap* tap) noexcept { trace_ = tap; }

 private:
  using Sequence = decltype(EncoderMessage::sequence);
  enum class Accept : std::uint8_t { kNone, kFresh, kRetransmit };
  Accept rt_accept(const CanFrame& frame, std::int64_t rx_ns, bool check_age) noexcept;
  bool rt_wait_frame(std::int64_t deadline_ns, bool check_age, std::int64_t now_ns = -1) noexcept;
  bool rt_cycle_encoder_clock() noexcept;
  bool rt_cycle_timer_clock(LoopInput& input) noexcept;
  // The cycle proper: the session's step, the frame, the statistics. False once finished.
  // start_ns: the cycle's start (the wake-up, or the frame's arrival in the encoder clock);
  // sample_ns: when the cycle had its sample in hand (the receive window's end at the latest).
  bool rt_control(LoopInput& input, std::int64_t start_ns, std::int64_t sample_ns) noexcept;
  void rt_send_actuator(double force, bool enable) noexcept;
  // Commanded motion into RtStats: counters, state, rest position, the answer to a tagged request.
  void rt_publish_motion(const LoopRequest& request, const LoopOutput& out) noexcept;
  // Timer clock: sample slips on a fresh cycle; the PLL's next deadline.
  void rt_count_slips(std::int64_t tick_index) noexcept;
  void rt_follow_drive(const TimerTick& tick, bool fresh) noexcept;
  SafetyCause rt_shell_fault() noexcept;
  // Encoder clock: waits until the learning side consumed every sample handed over (see
  // set_lockstep_handover), when a publication is due. Returns how long it slept [ns] (0 when
  // it did not wait or only spun).
  std::int64_t rt_wait_for_learner() noexcept;
  void rt_record_retune(const LoopOutput& out, RetuneSet* retuned) noexcept;
  // A closed cycle's values and its block into RtStats::servo.
  void rt_publish_servo(const LoopOutput& out) noexcept;

  RtLoopSettings settings_;
  SessionLoop& session_;
  CanTransport& transport_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<ThetaTarget>& theta_buffer_;
  SpscRing<LoopRequest>& commands_;
  RtStats& stats_;
  EncoderFrameClassifier classifier_;
  std::uint32_t node_id_;
  PeriodicTimer timer_;
  ClockPll pll_;
  std::atomic<std::uint8_t> requested_fault_{0};
  const std::atomic<bool>* stop_ = nullptr;
  bool finish_sent_ = false;

  EncoderMessage encoder_{};  // the frame this cycle uses
  std::int64_t encoder_rx_ns_ = 0;
  int encoder_lost_ = 0;  // samples lost right before it
  bool have_first_ = false;
  bool enable_requested_ = false;
  Sequence last_used_sequence_ = 0;
  Sequence last_answered_sequence_ = 0;
  bool answered_any_ = false;
  ActuatorMessage last_sent_{};
  std::int64_t tick_origin_ = 0;  // timer clock: the tick index of k = 0
  std::int64_t k_ = 0;
  // Timer clock: the tick index and sequence of the last fresh cycle (sample slips); overruns
  // in a row.
  std::int64_t last_fresh_tick_ = 0;
  Sequence last_fresh_sequence_ = 0;
  bool slip_reference_ = false;
  // Drive samples minus loop periods since the first fresh cycle; its lasting level (a shift
  // that held for slip_persistence_periods_), and since when it has differed from that level.
  std::int64_t sample_offset_ = 0;
  std::int64_t settled_offset_ = 0;
  std::int64_t displaced_since_tick_ = -1;
  std::int64_t slip_persistence_periods_ = 1000;
  std::uint64_t phase_steps_seen_ = 0;  // ClockPll::phase_steps at the last cycle
  // Timer clock, PLL locked: the next period's frame, received by a cycle that woke late.
  CanFrame pending_frame_{};
  std::int64_t pending_rx_ns_ = 0;
  bool pending_ = false;
  int consecutive_overruns_ = 0;
  // Encoder clock: when the peer was last heard of, and when the loop last ran (stalls).
  std::int64_t peer_silent_ns_ = 0;  // the loop's running time since the drive was last heard
  bool peer_heard_ = false;          // a valid frame arrived in the current wait
  std::int64_t last_active_ns_ = 0;  // the start of the last cycle (rt_start before the first)
  int consecutive_tx_failures_ = 0;
  LinkState link_state_ = LinkState::kOk;
  TraceTap* trace_ = nullptr;
  std::atomic<RetuneSet*> retune_offer_{nullptr};
  std::atomic<RetuneSet*> retune_retired_{nullptr};
  double last_force_ = 0.0;             // the force of the last frame sent
  double last_error_ = 0.0;             // e of the last closed cycle
  double force_step_peak_ = 0.0;        // decaying peak of |u_k − u_{k−1}|
  ServoBlockAccumulator servo_blocks_;  // the operator's blocks (RtStats::servo)
  // The lockstep handover (set_lockstep_handover); handover_abandoned_ once the wait timed out.
  const std::atomic<std::uint64_t>* learner_consumed_ = nullptr;
  std::uint64_t handover_every_ = 0;
  std::uint64_t ring_slack_ = 1;  // half the ring's capacity
  bool handover_abandoned_ = false;
  double learner_stall_s_ = 0.0;  // how long the abandoned wait lasted (the trip's value)
};

}  // namespace stagectl
