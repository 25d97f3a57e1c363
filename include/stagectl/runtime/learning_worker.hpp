#pragma once
// The learning thread (from_non_rt, SCHED_OTHER or a low SCHED_FIFO priority): consumes the
// RT loop's samples from the SPSC ring in order, steps the Learner on each, publishes θ into
// the triple buffer every round(rate_hz / publish_hz) samples (the schedule `stagectl sim`
// models), and feeds the error metrics (the daemon's measured error).
// - A ring overflow shows up as a jump in RtSample::push_sequence: it is counted and the
//   learner restarts its window cleanly (Learner::restart_window) instead of learning across
//   the gap.
// - While the loop is in the safe state the learner is frozen (LearnerEvent::kFrozenExternal);
//   when the loop leaves it, learning resumes on a fresh window.
// The loop never waits for this thread. This thread may allocate (metrics, event log).

#include <atomic>
#include <cstdint>
#include <memory>
#include <vector>

#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/runtime/rt_loop.hpp"
#include "stagectl/session/metrics.hpp"
#include "stagectl/sim/simulator.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

struct LearningWorkerStats {
  std::uint64_t samples = 0;
  std::uint64_t publications = 0;
  std::uint64_t gaps = 0;          // ring overflows seen (sequence jumps)
  std::uint64_t lost_samples = 0;  // samples lost in them
  // Cycles the loop did not close between two samples (missed encoder frames, a safe state
  // that cleared between two drains): the window restarts rather than spanning the gap.
  std::uint64_t cycle_gaps = 0;
  std::uint64_t freezes_external = 0;
  // How far the learner ran behind the loop: cycles between a sample's cycle and the loop's
  // newest when the sample was processed (max and mean).
  std::int64_t max_lag_cycles = 0;
  double mean_lag_cycles = 0.0;
};

class LearningWorker {
 public:
  // learner may be null (learning disabled): the worker still drains the ring for the metrics.
  LearningWorker(std::unique_ptr<Learner> learner, const SetpointSchedule& schedule,
                 SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta, const RtStats& rt_stats,
                 std::int64_t publish_every);

  // Consumes until `rt_done` is set and the ring is empty (then returns). Sleeps idle_ns when
  // the ring is empty.
  void run(const std::atomic<bool>& rt_done, std::int64_t idle_ns = 100'000);
  // Processes what is in the ring now (tests drive the worker synchronously with this).
  std::size_t drain();
  // Cycle gaps up to this many cycles are tolerated (counted, window kept): a few missing
  // samples in a window of horizon/Ts perturb the least squares negligibly, while a restart
  // stops learning for the model loops' hold-off. Longer gaps restart the window. from_non_rt,
  // before the thread starts.
  void set_max_cycle_gap(std::int64_t cycles) { max_cycle_gap_ = cycles; }

  const Learner* learner() const { return learner_.get(); }
  // Push attempts consumed so far (the last processed push_sequence + 1); any thread.
  const std::atomic<std::uint64_t>& consumed() const { return consumed_; }
  const LearningWorkerStats& stats() const { return stats_; }
  const Theta& last_published() const { return last_published_; }
  MetricsSummary metrics() const { return metrics_.summary(); }
  const std::vector<LearningEventRecord>& events() const { return events_; }

 private:
  void process(const RtSample& sample);
  void follow_safety();

  std::unique_ptr<Learner> learner_;
  const SetpointSchedule& schedule_;
  SpscRing<RtSample>& ring_;
  TripleBuffer<Theta>& theta_;
  const RtStats& rt_stats_;
  std::int64_t publish_every_;
  std::uint64_t expected_sequence_ = 0;
  std::int64_t previous_cycle_ = -1;
  std::int64_t max_cycle_gap_ = 1;
  std::atomic<std::uint64_t> consumed_{0};
  bool frozen_by_safety_ = false;
  LearnerEvent last_event_ = LearnerEvent::kNone;
  Theta last_published_{};
  MetricsCollector metrics_;
  std::vector<LearningEventRecord> events_;
  LearningWorkerStats stats_;
  double last_time_ = 0.0;
};

}  // namespace stagectl
