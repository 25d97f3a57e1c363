#pragma once
// The daemon's real-time loop: one servo cycle per encoder sample, over a CanTransport.
//
// What runs where:
//   - from_rt (the loop thread, SCHED_FIFO): RtLoop::rt_* — receive the encoder frame, classify
//     it, ServoController::rt_cycle, SafetyMonitor::rt_update, encode and send the actuator
//     frame, push an RtSample into the SPSC ring, read θ from the triple buffer, record the
//     statistics. No allocation, lock, log, exception or system call other than the CAN socket
//     (or the virtual bus's futex) and the clock.
//   - from_non_rt (the learning thread, LearningWorker): pops RtSamples, steps the Learner,
//     publishes θ into the triple buffer, feeds the error metrics.
//   - any thread: RtStats (relaxed atomics, lock-free histograms), RtLoop::status().
//
// Cycle contract, identical to `stagectl sim` (src/sim/simulator.cpp) so that the daemon in
// lockstep reproduces it: cycle k uses encoder sample k (quantised in the frame),
// ServoController::rt_cycle(k, y_k, θ_applied), sends force_to_counts(cycle.force), and pushes
// LearningSample{cycle.ff_reference, cycle.error, θ_applied, cycle.moving}; θ_applied is the
// newest θ the learning thread published before the cycle started.

#include <atomic>
#include <cstdint>

#include "stagectl/can/transport.hpp"
#include "stagectl/concurrency/histogram.hpp"
#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/os/realtime.hpp"

namespace stagectl {

// One closed-loop cycle, RT → learning thread.
struct RtSample {
  LearningSample learning;
  double time = 0.0;                // t_k [s]
  std::int64_t cycle = 0;           // k
  std::uint64_t push_sequence = 0;  // attempts so far (a jump: the ring overflowed)
  int move_index = -1;
};

// Per-cycle statistics. Histograms in nanoseconds except the sequence gap (frames).
struct RtStats {
  RtStats();
  LogHistogram wake_latency_ns;  // timer: wake − deadline; encoder: start − frame RX time
  LogHistogram compute_ns;       // cycle start → actuator frame sent
  LogHistogram frame_age_ns;     // frame RX time → used
  LogHistogram sequence_gap;     // difference of consecutive used sequence numbers (1: none)
  std::atomic<std::uint64_t> cycles{0};          // loop iterations (ticks or frames/timeouts)
  std::atomic<std::uint64_t> closed_cycles{0};   // servo cycles with a force sent, enabled
  std::atomic<std::uint64_t> safe_cycles{0};     // cycles in the safe state
  std::atomic<std::uint64_t> missed_cycles{0};   // cycles without a fresh encoder frame
  std::atomic<std::uint64_t> stale_frames{0};    // valid frames too old to use (timer clock)
  std::atomic<std::uint64_t> ignored_frames{0};  // jumps / duplicates not acted on
  std::atomic<std::uint64_t> retransmits{0};     // actuator resent for a duplicate encoder frame
  std::atomic<std::uint64_t> tx_queue_full{0};
  std::atomic<std::uint64_t> tx_errors{0};
  std::atomic<std::uint64_t> overruns{0};
  std::atomic<std::uint64_t> skipped_periods{0};
  std::atomic<std::uint64_t> shutdown_frames{0};
  std::atomic<std::int64_t> last_cycle{-1};  // k of the last servo cycle
  std::atomic<bool> safe_state{false};
  std::atomic<std::uint8_t> safety_cause{0};  // SafetyCause of the latch
  std::atomic<std::uint64_t> safety_trips{0};
  std::atomic<std::int64_t> safety_trip_cycle{-1};
  std::atomic<bool> running{false};
  std::atomic<bool> finished{false};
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
  RtLoop(const RtLoopSettings& settings, ServoController& servo, SafetyMonitor& safety,
         CanTransport& transport, SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
         RtStats& stats, const Theta& initial_theta);

  // Arms the clock. Call on the loop thread right before the first rt_cycle.
  void rt_start() noexcept;
  // One cycle per loop.clock. False once k reached end_cycle (the profile is done).
  bool rt_cycle() noexcept;
  // rt_start, cycles until `stop` or done, then rt_shutdown.
  void rt_run(const std::atomic<bool>& stop) noexcept;
  // Sends shutdown_frames zero-force, enable = 0 frames echoing the last sequence.
  void rt_shutdown() noexcept;

  const Theta& theta_applied() const noexcept { return theta_; }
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
  ServoController& servo_;
  SafetyMonitor& safety_;
  CanTransport& transport_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<Theta>& theta_buffer_;
  RtStats& stats_;
  EncoderFrameClassifier classifier_;
  std::uint32_t node_id_;
  PeriodicTimer timer_;

  Theta theta_{};
  EncoderMessage encoder_{};  // the frame this cycle uses
  std::int64_t encoder_rx_ns_ = 0;
  bool have_first_ = false;
  std::uint8_t last_used_sequence_ = 0;
  std::uint8_t last_answered_sequence_ = 0;
  bool answered_any_ = false;
  ActuatorMessage last_sent_{};
  std::int64_t k_next_ = 0;       // encoder clock: k of the next fresh frame
  std::int64_t tick_origin_ = 0;  // timer clock: the tick index of k = 0
  std::int64_t k_ = 0;
  std::uint64_t push_sequence_ = 0;
  // Encoder clock: arrival of the last fresh frame, periods without one accounted since, and
  // the periods the current update stands for.
  std::int64_t last_fresh_ns_ = 0;
  std::int64_t missed_accounted_ = 0;
  int pending_missed_ = 1;
};

}  // namespace stagectl
