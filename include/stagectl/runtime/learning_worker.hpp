#pragma once
// The learning thread (from_non_rt, SCHED_OTHER or a low SCHED_FIFO priority): drives the
// session's learning side (SessionLearning: learner, publication schedule, metrics, events)
// with the RT loop's samples from the SPSC ring, in order, and publishes θ into the triple
// buffer when the session says so.
// - A ring overflow shows up as a jump in RtSample::push_sequence; the session counts it and
//   restarts the learner's window cleanly instead of learning across the gap.
// - While the loop is in the safe state the learner is frozen (LearnerEvent::kFrozenExternal);
//   when the loop leaves it, learning resumes on a fresh window.
// - An exception out of the learning side (SessionLearning::consume, freeze_external, resume,
//   or anything else the worker calls for a sample) freezes learning for the rest of the run
//   instead of ending the process: the worker records the cause (fault()), logs it once, never
//   calls the learning side again, and keeps draining the ring (counted in
//   samples_discarded()), so the loop never finds the ring full and runs on the last θ it was
//   given. Half-updated learner state is never published: the publication follows a consume
//   that returned.
// The loop never waits for this thread. This thread may allocate (metrics, event log).

#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/runtime/rt_loop.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

// How far the learning side ran behind the loop: cycles between a sample's cycle and the
// loop's newest when the sample was processed.
struct LearningLag {
  std::int64_t max_cycles = 0;
  double mean_cycles = 0.0;
};

class LearningWorker {
 public:
  // All references must outlive the worker.
  LearningWorker(SessionLearning& learning, SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
                 const RtStats& rt_stats);

  // Consumes until `rt_done` is set and the ring is empty (then returns). Sleeps idle_ns when
  // the ring is empty. Returns normally after a learning fault too.
  void run(const std::atomic<bool>& rt_done, std::int64_t idle_ns = 100'000);
  // Processes what is in the ring now (tests drive the worker synchronously with this).
  std::size_t drain();

  // Push attempts consumed so far (the last processed push_sequence + 1), whether learned from
  // or discarded after a fault; any thread.
  const std::atomic<std::uint64_t>& consumed() const { return consumed_; }
  // Written by the worker thread; read it after the worker stopped.
  const LearningLag& lag() const { return lag_; }

  // True once the learning side threw; any thread.
  bool faulted() const noexcept { return faulted_.load(std::memory_order_acquire); }
  // The learner froze itself on divergence (LearnerEvent::kFrozenDivergence); any thread.
  bool diverged() const noexcept { return diverged_.load(std::memory_order_acquire); }
  // Any thread (the supervisor, when the worker stalls): learning stops for the rest of the run
  // with this cause, as after an exception; the worker records it at its next step. `cause`
  // must outlive the worker (a string literal).
  void request_freeze(const char* cause) noexcept {
    freeze_request_.store(cause, std::memory_order_release);
  }
  // The cause ("<what> at cycle <k>: <exception text>"), once faulted(); nullopt before.
  // Any thread: the text is written once, before faulted() turns true (release/acquire).
  std::optional<std::string> fault() const;
  // Samples popped but not learned from since the fault (the one whose step threw included).
  // Any thread.
  std::uint64_t samples_discarded() const noexcept {
    return discarded_.load(std::memory_order_relaxed);
  }

  // Test hook: called on the worker thread with each sample just before the learning side
  // consumes it; an exception it throws is handled as one out of SessionLearning::consume.
  // Set it before run() starts (or between drain() calls); production code leaves it empty.
  void set_step_hook_for_test(std::function<void(const RtSample&)> hook) {
    step_hook_ = std::move(hook);
  }

 private:
  void process(const RtSample& sample);
  void follow_safety();
  void record_fault(const char* where, std::int64_t cycle, const char* what) noexcept;

  SessionLearning& learning_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<Theta>& theta_;
  const RtStats& rt_stats_;
  std::atomic<std::uint64_t> consumed_{0};
  std::atomic<bool> diverged_{false};
  std::atomic<const char*> freeze_request_{nullptr};
  LearningLag lag_;
  std::uint64_t processed_ = 0;  // samples popped (the lag mean's count)
  std::function<void(const RtSample&)> step_hook_;

  // The fault: text written once by the worker thread, then published by faulted_.
  static constexpr std::size_t kFaultTextBytes = 512;
  char fault_text_[kFaultTextBytes] = {};
  std::atomic<bool> faulted_{false};
  std::atomic<std::uint64_t> discarded_{0};
};

}  // namespace stagectl
