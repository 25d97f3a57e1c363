#pragma once
// The loop's trace tap: what the real-time loop records of each cycle for traces and for the
// full-rate capture around a trigger (halscope-style), and the hand-over to the writer thread.
//
// Two outputs, both preallocated at construction:
//   - the stream: while a trace runs (start_stream), every cycle whose k is a multiple of the
//     decimation goes into an SPSC ring that the writer thread drains into the trace file. A full
//     ring refuses the sample and counts it (overflows(): the writer was behind); the loop never
//     waits.
//   - the capture: every cycle goes into a circular history of pre + post samples. A trigger — a
//     safety trip, or a request from any thread (request_trigger) — freezes the pre samples before
//     it; the post samples from the trigger cycle on are recorded, then the capture is ready and
//     the history is not written until the writer has read it and re-armed it. A trigger while a
//     capture is being completed or read is counted (missed_triggers) and otherwise ignored.
//
// Thread contract:
//   - from_rt (the loop thread): rt_record only. No allocation, lock, log or exception.
//   - the writer (one non-RT thread): pop, capture_ready, read_capture, rearm. read_capture is
//     also allowed on any thread once the loop thread has stopped (the end of a run, whatever the
//     capture's state).
//   - the controller of the stream (one non-RT thread at a time; the daemon serialises it):
//     start_stream, stop_stream.
//   - any thread: request_trigger and the counters.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/session/loop_machine.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

// One loop cycle as traced. Signals the cycle did not have are NaN: r, e, u_ff when the servo
// did not run (disabled, fault), y without a fresh encoder sample.
struct TraceSample {
  std::int64_t k = 0;  // the loop's cycle (k = 0: the first encoder sample)
  double t = 0.0;      // k·Ts [s]: the loop's time since its first encoder sample
  double r = 0.0;      // set-point position [m]
  double y = 0.0;      // measured position [m]
  double e = 0.0;      // r − y [m]
  double u = 0.0;      // force sent [N] (0 with enable = 0)
  double u_ff = 0.0;   // its feedforward part [N]
  Theta theta{};       // θ applied in this cycle
  MachineState state = MachineState::kDisabled;
  SafetyCause fault = SafetyCause::kNone;  // the latched fault's cause (none: not latched)
  std::uint32_t epoch = 0;                 // the stream it belongs to (start_stream's number)
};

enum class TraceTrigger : std::uint8_t { kNone = 0, kFault, kCommand };

struct TraceTapSettings {
  std::size_t ring_capacity = std::size_t{1} << 15;  // stream samples the writer may lag by
  std::int64_t pre_samples = 0;                      // capture: cycles kept before the trigger
  std::int64_t post_samples = 1;  // capture: cycles from the trigger on (the trigger included)
  double sample_time = 1e-4;      // Ts [s]
};
// From trace.pre_trigger_s and trace.post_trigger_s at loop.rate_hz (rounded to whole cycles; at
// least the trigger cycle itself after it).
TraceTapSettings trace_tap_settings(const ControllerConfig& config);

struct TraceCaptureInfo {
  TraceTrigger trigger = TraceTrigger::kNone;
  SafetyCause cause = SafetyCause::kNone;  // the trip's cause (kFault)
  std::int64_t trigger_k = -1;
  double trigger_t = 0.0;
  std::size_t pre = 0;    // samples before the trigger cycle
  std::size_t post = 0;   // samples from the trigger cycle on
  bool complete = false;  // all post samples were recorded (false: the loop ended first)
};

class TraceTap {
 public:
  // Allocates the ring and the history (throws std::invalid_argument on bad sizes).
  explicit TraceTap(const TraceTapSettings& settings);

  // from_rt. One call per cycle that reached the session's step. `fault_tripped`: a fault was
  // latched in this cycle (a trigger).
  void rt_record(const TraceSample& sample, bool fault_tripped) noexcept;
  // from_rt: the sample of cycle k from the session's decision and the θ it applied. With the
  // encoder clock a wait that timed out runs the step again on the same k: that repeat is not
  // a cycle of its own and is not recorded, unless it tripped (a trigger).
  void rt_record(std::int64_t k, const LoopInput& input, const LoopOutput& out, const Theta& theta,
                 SafetyCause latched_cause) noexcept;

  // Stream control. start_stream returns the stream's epoch (the samples of this stream carry
  // it); decimate ≥ 1. After stop_stream the loop pushes no sample of that stream, except one
  // it may be recording at that moment.
  std::uint32_t start_stream(int decimate) noexcept;
  void stop_stream() noexcept;
  bool streaming() const noexcept { return (stream_.load(std::memory_order_relaxed) >> 32) != 0; }

  // Writer: the stream's next sample. False when the ring is empty.
  bool pop(TraceSample& sample) noexcept { return ring_.pop(sample); }
  std::uint64_t overflows() const noexcept { return ring_.overflows(); }
  std::size_t ring_capacity() const noexcept { return ring_.capacity(); }

  // Any thread: ask for a capture at the loop's next cycle.
  void request_trigger() noexcept { trigger_requested_.store(true, std::memory_order_release); }

  // Writer: a capture is complete and waits to be read.
  bool capture_ready() const noexcept { return state_.load(std::memory_order_acquire) == kReady; }
  // Writer, once capture_ready() (or any thread once the loop stopped): the capture's samples in
  // cycle order into `out` (allocates). kNone when there is no capture (none triggered).
  TraceCaptureInfo read_capture(std::vector<TraceSample>& out) const;
  // Writer, after reading a ready capture: the history restarts empty, triggers count again.
  void rearm() noexcept;

  std::uint64_t captures() const noexcept { return captures_.load(std::memory_order_relaxed); }
  std::uint64_t missed_triggers() const noexcept {
    return missed_triggers_.load(std::memory_order_relaxed);
  }
  const TraceTapSettings& settings() const noexcept { return settings_; }

 private:
  enum : std::uint8_t { kArmed = 0, kPost = 1, kReady = 2 };

  TraceTapSettings settings_;
  SpscRing<TraceSample> ring_;
  // (decimation << 32) | epoch in one word, so that the loop never pairs one stream's
  // decimation with another's epoch. Decimation 0: no stream.
  std::atomic<std::uint64_t> stream_{0};
  std::uint32_t next_epoch_ = 0;  // the stream controller's

  std::size_t history_size_;
  std::unique_ptr<TraceSample[]> history_;
  // Loop-owned while armed or completing; the writer's while ready (and to rearm).
  std::int64_t last_k_ = -1;         // the loop's: the last cycle recorded
  std::uint64_t written_ = 0;        // samples written into the history since it was armed
  std::uint64_t trigger_index_ = 0;  // the trigger cycle's place in that count
  std::int64_t post_left_ = 0;
  TraceCaptureInfo info_{};
  std::atomic<std::uint8_t> state_{kArmed};
  std::atomic<bool> trigger_requested_{false};
  std::atomic<std::uint64_t> captures_{0};
  std::atomic<std::uint64_t> missed_triggers_{0};
};

}  // namespace stagectl
