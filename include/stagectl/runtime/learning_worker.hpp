#pragma once
// The learning thread (from_non_rt, SCHED_OTHER or a low SCHED_FIFO priority): drives the
// session's learning side (SessionLearning: learner, publication schedule, metrics, events)
// with the RT loop's samples from the SPSC ring, in order, and publishes θ into the triple
// buffer when the session says so.
// - A ring overflow shows up as a jump in RtSample::push_sequence; the session counts it and
//   restarts the learner's window cleanly instead of learning across the gap.
// - While the loop is in the safe state the learner is frozen (LearnerEvent::kFrozenExternal);
//   when the loop leaves it, learning resumes on a fresh window.
// The loop never waits for this thread. This thread may allocate (metrics, event log).

#include <atomic>
#include <cstdint>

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
  // the ring is empty.
  void run(const std::atomic<bool>& rt_done, std::int64_t idle_ns = 100'000);
  // Processes what is in the ring now (tests drive the worker synchronously with this).
  std::size_t drain();

  // Push attempts consumed so far (the last processed push_sequence + 1); any thread.
  const std::atomic<std::uint64_t>& consumed() const { return consumed_; }
  const LearningLag& lag() const { return lag_; }

 private:
  void process(const RtSample& sample);
  void follow_safety();

  SessionLearning& learning_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<Theta>& theta_;
  const RtStats& rt_stats_;
  std::atomic<std::uint64_t> consumed_{0};
  LearningLag lag_;
};

}  // namespace stagectl
