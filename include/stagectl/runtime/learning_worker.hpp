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
// With the timer clock the loop never waits for this thread; in lockstep it waits, at the
// sample counts a publication may follow, until consumed() has caught up (RtLoop::
// set_lockstep_handover): so consumed() is stored after the publication, and this thread's
// publications depend on the sample count alone. This thread may allocate (metrics, event log).

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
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

// What the learning side shows the non-real-time threads (the daemon's save, params, status):
// published by the learning thread at every θ publication and request it handles.
struct LearningSnapshot {
  Theta published{};  // the last θ published to the loop
  Theta learner{};    // the learner's θ then
  // The θ the loop applied in the last sample consumed (the session's initial θ before the
  // first): what is persisted, so that a saved θ is always one the loop has run with.
  Theta applied{};
  LearnerStatus status{};
  std::int64_t cycle = -1;  // the last sample consumed (−1: none yet)
  double time = 0.0;        // its time [s]
  bool learning = false;    // a learner exists (learning on)
  bool held = false;        // frozen by request_hold (until a reset)
  bool frozen_external = false;
  std::uint64_t resets = 0;  // reset requests handled
  std::uint64_t holds = 0;   // hold requests handled (also those that found it held)
};

class LearningWorker {
 public:
  // All references must outlive the worker.
  LearningWorker(SessionLearning& learning, SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
                 const RtStats& rt_stats);
  ~LearningWorker();
  LearningWorker(const LearningWorker&) = delete;
  LearningWorker& operator=(const LearningWorker&) = delete;

  // Consumes until `rt_done` is set and the ring is empty (then returns). Sleeps idle_ns when
  // the ring is empty. Returns normally after a learning fault too.
  void run(const std::atomic<bool>& rt_done, std::int64_t idle_ns = 100'000);
  // Processes what is in the ring now (tests drive the worker synchronously with this).
  std::size_t drain();

  // Push attempts consumed so far (the last processed push_sequence + 1), whether learned from
  // or discarded after a fault; any thread. The lockstep loop waits on it.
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
  // Operator requests (the daemon's freeze-learning, resume-learning, reset-learning and
  // restore-learning), lock-free from any thread; the learning thread handles them at its next
  // step (drain), in the order hold or release, then reset.
  // request_hold: SessionLearning::hold, θ held and published. request_release:
  // SessionLearning::release_hold. Of a hold and a release not yet taken, the later one wins
  // (the requesters are serialised by the daemon). request_reset: the learner replaced by
  // `learner` (SessionLearning::make_learner, built by the caller so that the learning thread
  // does not), its θ published. A reset not yet taken is replaced by a newer one. Ignored after
  // a fault (the learning side is never called again).
  void request_hold() noexcept { request_hold_state(true); }
  void request_release() noexcept { request_hold_state(false); }
  void request_reset(std::unique_ptr<Learner> learner);
  // Hold and release requests (holds_*) and resets handled so far (a requester waits for these
  // to pass its ticket); any thread.
  std::uint64_t holds_handled() const noexcept {
    return holds_handled_.load(std::memory_order_acquire);
  }
  std::uint64_t holds_requested() const noexcept {
    return hold_requests_.load(std::memory_order_acquire);
  }
  std::uint64_t resets_handled() const noexcept {
    return resets_handled_.load(std::memory_order_acquire);
  }
  // The newest snapshot; any non-RT thread (readers are serialised by a mutex the learning
  // thread never takes: its publication is wait-free).
  LearningSnapshot snapshot() const;
  // The θ the loop applied in the last sample consumed. The learning thread's own state: read
  // it from another thread only once the worker has returned (the daemon's end).
  const Theta& last_applied() const { return last_applied_; }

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
  void handle_requests();
  void publish_snapshot();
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

  void request_hold_state(bool held) noexcept {
    hold_wanted_.store(held, std::memory_order_relaxed);
    hold_requests_.fetch_add(1, std::memory_order_release);  // publishes hold_wanted_
  }

  std::atomic<std::uint64_t> hold_requests_{0};
  std::atomic<bool> hold_wanted_{false};  // the newest hold (true) or release (false) request
  std::atomic<std::uint64_t> holds_handled_{0};
  std::atomic<Learner*> reset_request_{nullptr};  // owned by whoever holds the pointer
  std::atomic<std::uint64_t> resets_handled_{0};
  std::int64_t last_cycle_ = -1;  // the learning thread's
  double last_time_ = 0.0;
  Theta last_applied_{};
  mutable TripleBuffer<LearningSnapshot> snapshot_;
  mutable std::mutex snapshot_readers_;
  mutable LearningSnapshot snapshot_read_{};

  // The fault: text written once by the worker thread, then published by faulted_.
  static constexpr std::size_t kFaultTextBytes = 512;
  char fault_text_[kFaultTextBytes] = {};
  std::atomic<bool> faulted_{false};
  std::atomic<std::uint64_t> discarded_{0};
};

}  // namespace stagectl
