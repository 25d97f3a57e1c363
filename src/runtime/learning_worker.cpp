#include "stagectl/runtime/learning_worker.hpp"

#include <algorithm>
#include <stdexcept>

#include "stagectl/os/realtime.hpp"

namespace stagectl {

LearningWorker::LearningWorker(std::unique_ptr<Learner> learner, const SetpointSchedule& schedule,
                               SpscRing<RtSample>& ring, TripleBuffer<Theta>& theta,
                               const RtStats& rt_stats, std::int64_t publish_every)
    : learner_(std::move(learner)),
      schedule_(schedule),
      ring_(ring),
      theta_(theta),
      rt_stats_(rt_stats),
      publish_every_(publish_every) {
  if (publish_every_ < 1) throw std::invalid_argument("learning: publish_every must be ≥ 1");
  if (learner_) last_published_ = learner_->theta();
}

void LearningWorker::follow_safety() {
  if (!learner_) return;
  const bool safe = rt_stats_.safe_state.load(std::memory_order_relaxed);
  if (safe && !frozen_by_safety_) {
    learner_->freeze(LearnerEvent::kFrozenExternal);
    // No sample follows in the safe state, so the event is recorded here, not after a step.
    events_.push_back({last_time_, LearnerEvent::kFrozenExternal});
    last_event_ = LearnerEvent::kFrozenExternal;
    frozen_by_safety_ = true;
    ++stats_.freezes_external;
  } else if (!safe && frozen_by_safety_) {
    learner_->unfreeze();
    learner_->restart_window();
    frozen_by_safety_ = false;
  }
}

void LearningWorker::process(const RtSample& sample) {
  if (sample.push_sequence != expected_sequence_) {
    // The ring overflowed: samples expected_sequence_ .. push_sequence − 1 are gone.
    ++stats_.gaps;
    stats_.lost_samples += sample.push_sequence - expected_sequence_;
    if (learner_) learner_->restart_window();
  }
  const bool ring_gap = sample.push_sequence != expected_sequence_;
  expected_sequence_ = sample.push_sequence + 1;
  if (!ring_gap && previous_cycle_ >= 0 && sample.cycle != previous_cycle_ + 1) {
    // Not a ring overflow but cycles the loop did not close (missed encoder frames, a safe
    // state that cleared between two drains): beyond max_cycle_gap_ the samples are too far
    // from contiguous for the receding-horizon window to span them.
    ++stats_.cycle_gaps;
    if (learner_ && sample.cycle - previous_cycle_ - 1 > max_cycle_gap_) {
      learner_->restart_window();
    }
  }
  previous_cycle_ = sample.cycle;
  ++stats_.samples;
  last_time_ = sample.time;
  const std::int64_t lag = std::max<std::int64_t>(
      0, rt_stats_.last_cycle.load(std::memory_order_relaxed) - sample.cycle);
  stats_.max_lag_cycles = std::max(stats_.max_lag_cycles, lag);
  stats_.mean_lag_cycles +=
      (static_cast<double>(lag) - stats_.mean_lag_cycles) / static_cast<double>(stats_.samples);

  if (sample.move_index >= 0) {
    const auto& moves = schedule_.moves();
    const auto& m = moves[static_cast<std::size_t>(sample.move_index)];
    metrics_.add(sample.time, sample.move_index, sample.learning.moving, m.start_time,
                 m.start_time + m.move.duration(), m.move.distance(), sample.learning.error);
  }
  if (!learner_) {
    consumed_.store(expected_sequence_, std::memory_order_release);
    return;
  }
  learner_->step(sample.learning);
  const LearnerEvent event = learner_->status().last_event;
  if (event != last_event_ && event != LearnerEvent::kNone) events_.push_back({sample.time, event});
  last_event_ = event;
  // Publish on the sample count, as `stagectl sim` does: (k + 1) % publish_every == 0.
  if (static_cast<std::int64_t>(stats_.samples) % publish_every_ == 0) {
    last_published_ = learner_->theta();
    theta_.publish(last_published_);
    ++stats_.publications;
  }
  consumed_.store(expected_sequence_, std::memory_order_release);  // after the publication
}

std::size_t LearningWorker::drain() {
  follow_safety();
  std::size_t n = 0;
  RtSample sample;
  while (ring_.pop(sample)) {
    process(sample);
    ++n;
  }
  return n;
}

void LearningWorker::run(const std::atomic<bool>& rt_done, std::int64_t idle_ns) {
  while (true) {
    const bool done = rt_done.load(std::memory_order_acquire);
    if (drain() == 0) {
      if (done) break;
      sleep_until_ns(monotonic_ns() + idle_ns);
    }
  }
}

}  // namespace stagectl
