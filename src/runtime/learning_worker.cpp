#include "stagectl/runtime/learning_worker.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <exception>

#include "stagectl/os/realtime.hpp"

namespace stagectl {

LearningWorker::LearningWorker(SessionLearning& learning, SpscRing<RtSample>& ring,
                               TripleBuffer<Theta>& theta, const RtStats& rt_stats)
    : learning_(learning),
      ring_(ring),
      theta_(theta),
      rt_stats_(rt_stats),
      last_applied_(learning.published()) {
  publish_snapshot();
}

LearningWorker::~LearningWorker() {
  delete reset_request_.exchange(nullptr, std::memory_order_acq_rel);
}

void LearningWorker::request_reset(std::unique_ptr<Learner> learner) {
  // A previous request the learning thread has not taken comes back to us: drop it.
  delete reset_request_.exchange(learner.release(), std::memory_order_acq_rel);
}

LearningSnapshot LearningWorker::snapshot() const {
  const std::lock_guard<std::mutex> lock(snapshot_readers_);
  snapshot_.rt_read(snapshot_read_);
  return snapshot_read_;
}

void LearningWorker::publish_snapshot() {
  LearningSnapshot s;
  s.published = learning_.published();
  s.learner = learning_.learner_theta();
  s.applied = last_applied_;
  s.status = learning_.learner_status();
  s.cycle = last_cycle_;
  s.time = last_time_;
  s.learning = learning_.learning();
  s.held = learning_.held();
  s.frozen_external = learning_.frozen_external();
  s.resets = resets_handled_.load(std::memory_order_relaxed);
  s.holds = holds_handled_.load(std::memory_order_relaxed);
  snapshot_.publish(s);
}

void LearningWorker::handle_requests() {
  const std::uint64_t holds = hold_requests_.load(std::memory_order_acquire);
  std::unique_ptr<Learner> fresh(reset_request_.exchange(nullptr, std::memory_order_acq_rel));
  const bool hold = holds != holds_handled_.load(std::memory_order_relaxed);
  const bool reset = fresh != nullptr;
  if (!hold && !reset) return;
  if (!faulted_.load(std::memory_order_relaxed)) {
    try {
      if (hold && hold_wanted_.load(std::memory_order_relaxed)) {
        if (learning_.hold()) theta_.publish(learning_.published());
      } else if (hold) {
        learning_.release_hold();
      }
      if (fresh) {
        learning_.replace_learner(std::move(fresh));
        theta_.publish(learning_.published());
      }
    } catch (const std::exception& e) {
      record_fault("an operator request", last_cycle_, e.what());
    } catch (...) {
      record_fault("an operator request", last_cycle_, "unknown exception");
    }
  }
  // Counted handled even after a fault: a requester must not wait for what will never come.
  if (hold) holds_handled_.store(holds, std::memory_order_release);
  if (reset) resets_handled_.fetch_add(1, std::memory_order_release);
  publish_snapshot();
}

std::optional<std::string> LearningWorker::fault() const {
  if (!faulted()) return std::nullopt;
  return std::string(fault_text_);
}

void LearningWorker::record_fault(const char* where, std::int64_t cycle,
                                  const char* what) noexcept {
  if (faulted_.load(std::memory_order_relaxed)) return;  // only the first cause is kept
  // A fixed buffer: recording the fault must not allocate (the fault may be std::bad_alloc).
  std::snprintf(fault_text_, sizeof fault_text_, "%s at cycle %lld: %s", where,
                static_cast<long long>(cycle), what);
  faulted_.store(true, std::memory_order_release);
  try {
    spdlog::error(
        "learning stopped for the rest of the run ({}); the loop keeps the last "
        "published theta",
        fault_text_);
  } catch (...) {  // a failed log record must not end the worker either
  }
}

void LearningWorker::follow_safety() {
  if (faulted_.load(std::memory_order_relaxed)) return;
  const bool safe = rt_stats_.safe_state.load(std::memory_order_relaxed);
  try {
    if (safe && !learning_.frozen_external()) {
      learning_.freeze_external();
      publish_snapshot();
    } else if (!safe && learning_.frozen_external()) {
      learning_.resume();
      publish_snapshot();
    }
  } catch (const std::exception& e) {
    record_fault(safe ? "freezing the learner" : "resuming the learner",
                 rt_stats_.last_cycle.load(std::memory_order_relaxed), e.what());
  } catch (...) {
    record_fault(safe ? "freezing the learner" : "resuming the learner",
                 rt_stats_.last_cycle.load(std::memory_order_relaxed), "unknown exception");
  }
}

void LearningWorker::process(const RtSample& sample) {
  if (const char* cause = freeze_request_.load(std::memory_order_acquire)) {
    record_fault("supervisor", sample.cycle, cause);
  }
  if (!faulted_.load(std::memory_order_relaxed)) {
    try {
      if (step_hook_) step_hook_(sample);
      // The daemon has no true position: its metrics record the measured error.
      last_cycle_ = sample.cycle;
      last_time_ = sample.time;
      last_applied_ = sample.learning.theta_applied;
      if (learning_.consume(sample, sample.learning.error)) {
        theta_.publish(learning_.published());
        publish_snapshot();
      }
      if (learning_.learner_status().last_event == LearnerEvent::kFrozenDivergence) {
        diverged_.store(true, std::memory_order_release);
      }
    } catch (const std::exception& e) {
      record_fault("learning step", sample.cycle, e.what());
    } catch (...) {
      record_fault("learning step", sample.cycle, "unknown exception");
    }
  }
  if (faulted_.load(std::memory_order_relaxed)) {
    discarded_.fetch_add(1, std::memory_order_relaxed);
  }
  ++processed_;
  const std::int64_t lag = std::max<std::int64_t>(
      0, rt_stats_.last_cycle.load(std::memory_order_relaxed) - sample.cycle);
  lag_.max_cycles = std::max(lag_.max_cycles, lag);
  lag_.mean_cycles +=
      (static_cast<double>(lag) - lag_.mean_cycles) / static_cast<double>(processed_);
  // After the publication. This sample is done with either way (learned from or discarded), so
  // the lockstep loop waiting on consumed() never stalls on a fault.
  consumed_.store(sample.push_sequence + 1, std::memory_order_release);
}

std::size_t LearningWorker::drain() {
  follow_safety();
  handle_requests();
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
