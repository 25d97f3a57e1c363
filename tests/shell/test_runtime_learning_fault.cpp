// The learning worker survives an exception out of the learning side
// (stagectl/runtime/learning_worker.hpp): it records the cause, stops learning, keeps draining
// the ring (the loop never finds it full) and θ stays at its last publication. The threaded
// test runs the worker on its own thread against a producer that behaves like the RT loop;
// it is one of the TSan tests (tools/test picks "runtime" test programs).

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {
namespace {

std::string source(const std::string& relative) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + relative;
}

// A learning session with θ published every 10 samples, and the loop side's sample producer.
struct Rig {
  ControllerConfig config = [] {
    ControllerConfig c = load_controller_config(source("config/three-body.yaml"));
    c.loop.rate_hz = 10000.0;
    c.learning.publish_hz = 1000.0;
    return c;
  }();
  ProfileSpec profile = [] {
    ProfileSpec p;
    p.moves = {MoveCommand{0.01, 0.01, std::nullopt}};
    return p;
  }();
  ServoSession session{config, profile};
  SpscRing<RtSample> ring{64};
  TripleBuffer<ThetaTarget> theta;
  RtStats stats;
  LearningWorker worker{session.learning(), ring, theta, stats};
  std::uint64_t attempts = 0;

  // As RtLoop: a push_sequence per attempt; false when the ring was full.
  bool push_one() {
    const SetpointSchedule& schedule = session.schedule();
    RtSample s;
    s.cycle = static_cast<std::int64_t>(attempts);
    s.time = static_cast<double>(attempts) * config.loop.sample_time();
    s.learning.reference = schedule.sample(s.time);
    s.learning.moving = schedule.moving_at(s.time);
    s.move_index = schedule.move_index_at(s.time);
    s.push_sequence = attempts++;
    stats.last_cycle.store(s.cycle, std::memory_order_relaxed);
    return ring.rt_push(s);
  }
};

TEST(LearningWorkerFault, ExceptionFreezesLearningAndDrainingGoesOn) {
  Rig rig;
  ASSERT_TRUE(rig.session.plan().learning);
  ASSERT_EQ(rig.session.plan().publish_every, 10);
  constexpr std::int64_t kThrowAt = 55;
  rig.worker.set_step_hook_for_test([](const RtSample& s) {
    if (s.cycle == kThrowAt) throw std::runtime_error("injected learner failure");
  });
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(rig.push_one());
  EXPECT_EQ(rig.worker.drain(), 50u);
  EXPECT_FALSE(rig.worker.faulted());
  EXPECT_FALSE(rig.worker.fault().has_value());
  EXPECT_EQ(rig.theta.publications(), 5u);
  const Theta published = rig.session.learning().published();

  for (int i = 0; i < 50; ++i) ASSERT_TRUE(rig.push_one());  // cycles 50..99
  EXPECT_EQ(rig.worker.drain(), 50u);
  ASSERT_TRUE(rig.worker.faulted());
  const std::optional<std::string> cause = rig.worker.fault();
  ASSERT_TRUE(cause.has_value());
  EXPECT_NE(cause->find("injected learner failure"), std::string::npos) << *cause;
  EXPECT_NE(cause->find("cycle 55"), std::string::npos) << *cause;
  // Learned from 0..54, discarded 55..99 (the throwing one included).
  EXPECT_EQ(rig.session.learning().stats().samples, 55u);
  EXPECT_EQ(rig.worker.samples_discarded(), 45u);
  EXPECT_EQ(rig.worker.consumed().load(), rig.attempts);
  // Nothing published after the fault: the loop keeps the last θ.
  EXPECT_EQ(rig.theta.publications(), 5u);
  EXPECT_EQ(rig.session.learning().published(), published);

  // The safe state no longer reaches the learner either.
  rig.stats.safe_state = true;
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(rig.push_one());
  EXPECT_EQ(rig.worker.drain(), 10u);
  EXPECT_EQ(rig.session.learning().stats().freezes_external, 0u);
  EXPECT_EQ(rig.worker.samples_discarded(), 55u);
  EXPECT_EQ(rig.ring.overflows(), 0u);
}

// An exception that is not a std::exception, thrown by the first step.
TEST(LearningWorkerFault, NonStandardExceptionIsRecordedToo) {
  Rig rig;
  rig.worker.set_step_hook_for_test([](const RtSample&) { throw 42; });
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(rig.push_one());
  EXPECT_EQ(rig.worker.drain(), 3u);
  ASSERT_TRUE(rig.worker.faulted());
  EXPECT_NE(rig.worker.fault()->find("unknown exception"), std::string::npos);
  EXPECT_NE(rig.worker.fault()->find("cycle 0"), std::string::npos);
  EXPECT_EQ(rig.session.learning().stats().samples, 0u);
  EXPECT_EQ(rig.worker.samples_discarded(), 3u);
  EXPECT_EQ(rig.theta.publications(), 0u);
}

// The worker on its own thread (run), a producer at loop pace, the fault in the middle. The
// producer never waits for the worker (as the loop), and checks afterwards that the worker
// drained everything: a worker that died or stopped draining leaves the ring full.
TEST(LearningWorkerFault, ThreadedWorkerSurvivesAndKeepsTheRingEmpty) {
  Rig rig;
  constexpr std::int64_t kThrowAt = 2000;
  constexpr int kSamples = 20000;
  rig.worker.set_step_hook_for_test([](const RtSample& s) {
    // >=: the sample at kThrowAt itself may be one the ring refused under load.
    if (s.cycle >= kThrowAt) throw std::logic_error("learner state corrupt");
  });
  std::atomic<bool> done{false};
  std::thread learn([&] { rig.worker.run(done, 20'000); });
  std::uint64_t refused = 0;
  for (int i = 0; i < kSamples; ++i) {
    if (!rig.push_one()) ++refused;
    // 64 slots: at 1 sample per 20 µs the worker (idle sleep 20 µs) keeps up with margin.
    if (i % 8 == 7) std::this_thread::sleep_for(std::chrono::microseconds(160));
  }
  // Another thread may watch the fault while the worker runs (release/acquire on the flag).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (rig.worker.consumed().load(std::memory_order_acquire) < rig.attempts &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_TRUE(rig.worker.faulted());
  const std::optional<std::string> cause = rig.worker.fault();
  done.store(true, std::memory_order_release);
  learn.join();
  ASSERT_TRUE(cause.has_value());
  EXPECT_NE(cause->find("learner state corrupt"), std::string::npos) << *cause;
  EXPECT_EQ(rig.worker.consumed().load(), rig.attempts);
  EXPECT_EQ(rig.ring.size_approx(), 0u);
  const std::uint64_t learned = rig.session.learning().stats().samples;
  // Whatever the ring refused under load, every accepted sample was learned from or discarded.
  EXPECT_EQ(learned + rig.worker.samples_discarded() + refused,
            static_cast<std::uint64_t>(kSamples));
  EXPECT_LE(learned, static_cast<std::uint64_t>(kThrowAt));
  EXPECT_GE(rig.worker.samples_discarded(),
            static_cast<std::uint64_t>(kSamples - kThrowAt) - refused);
  std::printf("threaded learning fault: %llu learned, %llu discarded, %llu refused by the ring\n",
              static_cast<unsigned long long>(learned),
              static_cast<unsigned long long>(rig.worker.samples_discarded()),
              static_cast<unsigned long long>(refused));
}

}  // namespace
}  // namespace stagectl
