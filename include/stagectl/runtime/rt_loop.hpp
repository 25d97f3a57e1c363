#pragma once
// The daemon's real-time loop: one servo cycle per encoder sample, over a CanTransport.
//
// What runs where:
//   - from_rt (the loop thread, SCHED_FIFO): RtLoop::rt_* — receive the encoder frame, classify
//     it, SessionLoop::rt_cycle (the servo step), SafetyMonitor::rt_update, encode and send the
//     actuator frame, push the session's RtSample into the SPSC ring, read θ from the triple
//     buffer, record the statistics. No allocation, lock, log, exception or system call other than
//     the CAN socket (or the virtual bus's futex) and the clock.
//   - from_non_rt (the learning thread, LearningWorker): pops RtSamples into the session's
//     learning side (SessionLearning), publishes θ into the triple buffer when it says so.
//   - any thread: RtStats (relaxed atomics, lock-free histograms), RtLoop::status().
//
// Cycle contract, the session's (stagectl/session/servo_session.hpp), which `stagectl sim`
// drives too, so that the daemon in lockstep reproduces it: cycle k uses encoder sample k
// (quantised in the frame), SessionLoop::rt_cycle(k, y_k) with θ_applied, sends
// force_to_counts(cycle.force), and pushes SessionLoop::rt_sample(k, cycle); θ_applied is the
// newest θ the learning thread published before the cycle started.

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "stagectl/can/transport.hpp"
#include "stagectl/concurrency/histogram.hpp"
#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

// The loop's counters, one line each. RtStats holds them as relaxed atomics, RtCounters (the
// daemon's summary) as plain numbers, and the daemon's JSON "loop" object uses the names as keys.
#define STAGECTL_RT_COUNTERS(X)                                                   \
  X(iterations)      /* loop iterations (ticks, or frames and timeouts) */        \
  X(closed_cycles)   /* servo cycles with a force sent, enabled */                \
  X(safe_cycles)     /* cycles in the safe state */                               \
  X(missed_cycles)   /* cycles without a fresh encoder frame */                   \
  X(stale_frames)    /* valid encoder frames too old to use (timer clock) */      \
  X(ignored_frames)  /* encoder sequence jumps and duplicates not acted on */     \
  X(retransmits)     /* actuator frames resent for a duplicate encoder frame */   \
  X(tx_queue_full)   /* actuator frames refused by a full transmit queue */       \
  X(tx_errors)       /* actuator frames that failed to send */                    \
  X(overruns)        /* timer clock: cycles that ended after the next deadline */ \
  X(skipped_periods) /* timer clock: deadlines skipped after overruns */          \
  X(shutdown_frames) /* zero-force, enable = 0 frames sent at shutdown */

// The loop's histograms: name (with its unit) and range. 100 ns .. 1 s for times, 1 .. 256 for
// sequence gaps (frames); 20 bins per decade (12 % resolution, concurrency/histogram.hpp).
#define STAGECTL_RT_HISTOGRAMS(X)                                                                 \
  X(wake_latency_ns, 100.0, 1e9) /* timer: wake − deadline; encoder: start − frame RX time */ \
  X(compute_ns, 100.0, 1e9)      /* cycle start → actuator frame sent */                        \
  X(frame_age_ns, 100.0, 1e9)    /* frame RX time → used */                                     \
  X(sequence_gap, 1.0, 257.0)    /* consecutive used sequence numbers' difference (1: none) */

struct RtCounters {
#define STAGECTL_X(name) std::uint64_t name = 0;
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // f(name, value) for every counter, in the order above.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(name) f(#name, name);
    STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
};

struct HistogramReport {
  std::string name;
  HistogramSummary summary;
};

// Per-cycle statistics, written by the loop thread, read by any thread.
struct RtStats {
#define STAGECTL_X(name) std::atomic<std::uint64_t> name{0};
  STAGECTL_RT_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
#define STAGECTL_X(name, lo, hi) LogHistogram name{lo, hi};
  STAGECTL_RT_HISTOGRAMS(STAGECTL_X)
#undef STAGECTL_X
  std::atomic<std::int64_t> last_cycle{-1};  // k of the last servo cycle
  std::atomic<bool> safe_state{false};
  // The last trip (SafetyMonitor::last_trip), stored before safety_trips is incremented
  // (release): a reader that acquires safety_trips sees the trip it counts.
  std::atomic<std::uint8_t> safety_cause{0};
  std::atomic<std::int64_t> safety_trip_cycle{-1};
  std::atomic<double> safety_trip_value{0.0};
  std::atomic<std::uint64_t> safety_trips{0};  // the monitor's count (the summary's "safety")
  std::atomic<bool> running{false};
  std::atomic<bool> finished{false};

  RtCounters counters() const noexcept;             // relaxed snapshot
  std::vector<HistogramReport> histograms() const;  // allocates: not for the loop thread
};

struct RtLoopSettings {
  LoopParams::Clock clock = LoopParams::Clock::kTimer;
  std::int64_t period_ns = 100'000;
  std::int64_t rx_window_ns = 30'000;
  int node_id = 1;
  bool fd = true;
  FrameScaling scaling{};
  // Cycles to run (k = 0 .. end_cycle − 1); 0: until stopped.
  std::int64_t end_cycle = 0;
  // Disable frames sent at shutdown (zero force, enable = 0).
  int shutdown_frames = 3;
  // A frame older than this is stale in the timer clock (encoder_timeout_cycles periods).
  std::int64_t max_frame_age_ns = 300'000;
};

// Settings from the configuration; end_cycle from the schedule's duration plus `tail_s`
// (the same count of samples `stagectl sim` runs), or 0 when run_forever.
RtLoopSettings rt_loop_settings(const ControllerConfig& config, double schedule_duration,
                                double tail_s, bool run_forever);

class RtLoop {
 public:
  // All references must outlive the loop. Construction allocates nothing further.
  // The loop starts with the θ the session's loop side holds.
  RtLoop(const RtLoopSettings& settings, SessionLoop& session, SafetyMonitor& safety,
         CanTransport& transport, SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
         RtStats& stats);

  // Arms the clock. Call on the loop thread right before the first rt_cycle.
  void rt_start() noexcept;
  // One cycle per loop.clock. False once k reached end_cycle (the profile is done).
  bool rt_cycle() noexcept;
  // rt_start, cycles until `stop` or done, then rt_shutdown.
  void rt_run(const std::atomic<bool>& stop) noexcept;
  // Sends shutdown_frames zero-force, enable = 0 frames echoing the last sequence.
  void rt_shutdown() noexcept;

  const Theta& theta_applied() const noexcept { return session_.theta(); }
  std::int64_t next_cycle() const noexcept { return k_next_; }
  bool started() const noexcept { return have_first_; }
  const EncoderFrameClassifier& classifier() const noexcept { return classifier_; }
  const SafetyMonitor& safety() const noexcept { return safety_; }
  const RtLoopSettings& settings() const noexcept { return settings_; }

 private:
  enum class Accept : std::uint8_t { kNone, kFresh, kRetransmit };
  Accept rt_accept(const CanFrame& frame, std::int64_t rx_ns, bool check_age) noexcept;
  bool rt_wait_frame(std::int64_t deadline_ns, bool check_age) noexcept;
  bool rt_cycle_encoder_clock() noexcept;
  bool rt_cycle_timer_clock() noexcept;
  // The cycle proper; returns false once the last cycle of the profile has run.
  bool rt_control(bool fresh, std::int64_t start_ns) noexcept;
  void rt_send_actuator(std::int32_t force_counts, bool enable) noexcept;

  RtLoopSettings settings_;
  SessionLoop& session_;
  SafetyMonitor& safety_;
  CanTransport& transport_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<Theta>& theta_buffer_;
  RtStats& stats_;
  EncoderFrameClassifier classifier_;
  std::uint32_t node_id_;
  PeriodicTimer timer_;

  EncoderMessage encoder_{};  // the frame this cycle uses
  std::int64_t encoder_rx_ns_ = 0;
  bool have_first_ = false;
  std::uint16_t last_used_sequence_ = 0;
  std::uint16_t last_answered_sequence_ = 0;
  bool answered_any_ = false;
  ActuatorMessage last_sent_{};
  std::int64_t k_next_ = 0;       // encoder clock: k of the next fresh frame
  std::int64_t tick_origin_ = 0;  // timer clock: the tick index of k = 0
  std::int64_t k_ = 0;
  // Encoder clock: arrival of the last fresh frame, periods without one accounted since, and
  // the periods the current update stands for.
  std::int64_t last_fresh_ns_ = 0;
  std::int64_t missed_accounted_ = 0;
  int pending_missed_ = 1;
};

}  // namespace stagectl
