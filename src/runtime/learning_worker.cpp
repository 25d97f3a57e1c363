#include "stagectl/runtime/learning_worker.hpp"

#include <algorithm>

#include "stagectl/os/realtime.hpp"

namespace stagectl {

LearningWorker::LearningWorker(SessionLearning& learning, SpscRing<RtSample>& ring,
                               TripleBuffer<Theta>& theta, const RtStats& rt_stats)
    : learning_(learning), ring_(ring), theta_(theta), rt_stats_(rt_stats) {}

void LearningWorker::follow_safety() {
  const bool safe = rt_stats_.safe_state.load(std::memory_order_relaxed);
  if (safe && !learning_.frozen_external()) {
    learning_.freeze_external();
  } else if (!safe && learning_.frozen_external()) {
    learning_.resume();
  }
}

void LearningWorker::process(const RtSample& sample) {
  // The daemon has no true position: its metrics record the measured error.
  if (learning_.consume(sample, sample.learning.error)) theta_.publish(learning_.published());
  const std::int64_t lag = std::max<std::int64_t>(
      0, rt_stats_.last_cycle.load(std::memory_order_relaxed) - sample.cycle);
  lag_.max_cycles = std::max(lag_.max_cycles, lag);
  lag_.mean_cycles += (static_cast<double>(lag) - lag_.mean_cycles) /
                      static_cast<double>(learning_.stats().samples);
  consumed_.store(learning_.consumed(), std::memory_order_release);  // after the publication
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
