// The servo session (stagectl/session/servo_session.hpp) on a 4 kg rigid body with the learning
// paper's PID and low-pass (van Keulen, Oomen, Heemels, eq. (11)) and m̂ = 1.02 m, learning θa:
// the plan derived from the configuration, the publication schedule (every
// round(rate_hz / publish_hz) samples, applied from the next cycle), the two halves driven
// through the daemon's SPSC ring and triple buffer giving exactly what direct calls give, and
// the learning side's handling of lost samples, cycle gaps and external freezes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/session/servo_session.hpp"
#include "support/rigid_body.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr double kMass = test::kRigidBodyMass;

ControllerConfig rigid_body_config() {
  return test::rigid_body_learning_config();
}

ProfileSpec two_moves() {
  ProfileSpec p;
  p.moves = {MoveCommand{0.05, 0.02, std::nullopt}, MoveCommand{0.0, 0.02, std::nullopt}};
  return p;
}

PlantParams rigid_body() {
  PlantParams p;
  p.masses = {kMass};
  return p;
}

TEST(SessionPlan, PublicationPeriodLearningAndInitialTheta) {
  ControllerConfig c = rigid_body_config();
  c.feedforward.theta[kA] = 0.01;
  SessionPlan plan = session_plan(c);
  EXPECT_EQ(plan.publish_every, 10);  // 10 kHz / 1 kHz
  EXPECT_TRUE(plan.learning);
  EXPECT_EQ(plan.theta_initial[kA], 0.01);
  EXPECT_EQ(plan.max_cycle_gap, 100);  // one horizon, 0.01 s at 10 kHz
  c.learning.publish_hz = 3000.0;      // 3.33 samples: rounded
  EXPECT_EQ(session_plan(c).publish_every, 3);
  c.learning.publish_hz = 30000.0;  // faster than the loop: every sample
  EXPECT_EQ(session_plan(c).publish_every, 1);
  EXPECT_FALSE(session_plan(c, SessionOptions{false, std::nullopt}).learning);
  // A fixed θ is the loop's θ and switches learning off, whatever learning_enabled says.
  Theta fixed{};
  fixed[kA] = -0.08;
  plan = session_plan(c, SessionOptions{true, fixed});
  EXPECT_FALSE(plan.learning);
  EXPECT_EQ(plan.theta_initial, fixed);
  ServoSession session(c, two_moves(), SessionOptions{true, fixed});
  EXPECT_EQ(session.learning().learner(), nullptr);
  EXPECT_EQ(session.loop().theta(), fixed);
}

// Runs the session against the rigid body, both halves called directly (what `stagectl sim`
// does). Checks the schedule on every sample.
TEST(ServoSession, PublishesEveryTenSamplesAndTheLoopAppliesItNextCycle) {
  const ControllerConfig c = rigid_body_config();
  ServoSession session(c, two_moves());
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  ChainPlant plant(rigid_body(), c.loop.sample_time());
  const auto samples =
      static_cast<std::int64_t>(std::ceil(session.schedule().duration() / c.loop.sample_time()));
  Theta applied = loop.theta();
  std::uint64_t publications = 0;
  for (std::int64_t k = 0; k < samples; ++k) {
    const ServoCycle cycle = loop.rt_cycle(k, plant.measured_position());
    const RtSample sample = loop.rt_sample(k, cycle);
    ASSERT_EQ(sample.push_sequence, static_cast<std::uint64_t>(k));
    ASSERT_EQ(sample.learning.theta_applied, applied) << k;
    const bool publish = learning.consume(sample, cycle.error);
    ASSERT_EQ(publish, (k + 1) % 10 == 0) << k;
    if (publish) {
      ++publications;
      ASSERT_EQ(learning.published(), learning.learner_theta());
      loop.rt_apply(learning.target());
      applied = learning.published();
    }
    ASSERT_EQ(loop.theta_target().theta, applied);
    plant.step(cycle.force);
  }
  EXPECT_EQ(learning.stats().publications, publications);
  EXPECT_EQ(learning.stats().samples, static_cast<std::uint64_t>(samples));
  EXPECT_EQ(learning.metrics().moves, 2);
  // θa moved from 0 towards θa* = m − m̂ = −0.08 kg, without overshooting it.
  const double theta_star =
      theta_optimal(rigid_body(), c.feedforward.mass, 0.0, c.loop.sample_time())[kA];
  EXPECT_NEAR(theta_star, -0.08, 1e-12);
  EXPECT_LT(applied[kA], 0.0);
  EXPECT_GT(applied[kA], theta_star);
}

// The daemon's handover (SPSC ring, triple buffer) in lockstep — the learning side drains the
// ring before the next cycle — reproduces the direct calls exactly.
TEST(ServoSession, RingAndTripleBufferGiveWhatDirectCallsGive) {
  const ControllerConfig c = rigid_body_config();
  auto run = [&](bool through_buffers) {
    ServoSession session(c, two_moves());
    SessionLoop& loop = session.loop();
    SessionLearning& learning = session.learning();
    SpscRing<RtSample> ring(16);
    TripleBuffer<ThetaTarget> theta(ThetaTarget{session.plan().theta_initial, 0});
    ChainPlant plant(rigid_body(), c.loop.sample_time());
    for (std::int64_t k = 0; k < 3000; ++k) {
      if (through_buffers) theta.rt_read(loop.rt_theta_slot());
      const ServoCycle cycle = loop.rt_cycle(k, plant.measured_position());
      if (through_buffers) {
        EXPECT_TRUE(ring.rt_push(loop.rt_sample(k, cycle)));
        RtSample sample;
        while (ring.pop(sample)) {
          if (learning.consume(sample, sample.learning.error)) theta.publish(learning.target());
        }
      } else if (learning.consume(loop.rt_sample(k, cycle), cycle.error)) {
        loop.rt_apply(learning.target());
      }
      plant.step(cycle.force);
    }
    return std::make_pair(loop.theta(), learning.metrics());
  };
  const auto direct = run(false);
  const auto buffered = run(true);
  EXPECT_NE(direct.first[kA], 0.0);
  EXPECT_EQ(direct.first, buffered.first);
  EXPECT_EQ(direct.second.first10.rms, buffered.second.first10.rms);
  EXPECT_EQ(direct.second.first10.peak, buffered.second.first10.peak);
}

TEST(SessionLearning, LostSamplesAndLongCycleGapsRestartTheWindow) {
  const ControllerConfig c = rigid_body_config();
  ServoSession session(c, two_moves());
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  auto sample_at = [&](std::int64_t k) { return loop.rt_sample(k, loop.rt_cycle(k, 0.0)); };
  for (std::int64_t k = 0; k < 50; ++k) learning.consume(sample_at(k), 0.0);
  const std::uint64_t restarts = learning.learner_status().window_restarts;
  // Three samples produced but never delivered.
  for (std::int64_t k = 50; k < 53; ++k) sample_at(k);
  learning.consume(sample_at(53), 0.0);
  EXPECT_EQ(learning.stats().gaps, 1u);
  EXPECT_EQ(learning.stats().lost_samples, 3u);
  EXPECT_EQ(learning.learner_status().window_restarts, restarts + 1);
  // Cycles the loop did not close (nothing lost): up to one horizon tolerated, longer restarts.
  learning.consume(sample_at(54 + 100), 0.0);
  EXPECT_EQ(learning.stats().cycle_gaps, 1u);
  EXPECT_EQ(learning.learner_status().window_restarts, restarts + 1);
  learning.consume(sample_at(155 + 101), 0.0);
  EXPECT_EQ(learning.stats().cycle_gaps, 2u);
  EXPECT_EQ(learning.learner_status().window_restarts, restarts + 2);
  EXPECT_EQ(learning.stats().gaps, 1u);
  EXPECT_EQ(learning.consumed(), 56u);  // push_sequence 55 was the last
}

TEST(SessionLearning, AnExternalFreezeIsOneEventAtTheLastSample) {
  const ControllerConfig c = rigid_body_config();
  ServoSession session(c, two_moves());
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  for (std::int64_t k = 0; k < 20; ++k)
    learning.consume(loop.rt_sample(k, loop.rt_cycle(k, 0.0)), 0.0);
  const std::size_t before = learning.events().size();
  learning.freeze_external();
  learning.freeze_external();  // still frozen: no second event
  ASSERT_EQ(learning.events().size(), before + 1);
  EXPECT_EQ(learning.events().back().event, LearnerEvent::kFrozenExternal);
  EXPECT_DOUBLE_EQ(learning.events().back().t, 19 * c.loop.sample_time());
  EXPECT_TRUE(learning.learner_status().frozen);
  EXPECT_EQ(learning.stats().freezes_external, 1u);
  learning.resume();
  EXPECT_FALSE(learning.learner_status().frozen);
  EXPECT_FALSE(learning.frozen_external());
}

// A daemon that trips for months: the event list keeps the newest kMaxLearningEvents, oldest
// first, and counts the ones it dropped. Each round below is a sample, an external freeze and
// a resume; the resume restarts the window, which the next sample reports: rounds F0, R1 F1,
// R2 F2, ... make 2n − 1 events, the i-th at ceil(i/2) samples.
TEST(SessionLearning, TheEventListKeepsTheNewestAndCountsTheRest) {
  const ControllerConfig c = rigid_body_config();
  ServoSession session(c, two_moves());
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  const std::size_t rounds = 600;
  for (std::size_t i = 0; i < rounds; ++i) {
    const auto k = static_cast<std::int64_t>(i);
    learning.consume(loop.rt_sample(k, loop.rt_cycle(k, 0.0)), 0.0);
    learning.freeze_external();
    learning.resume();
  }
  const std::size_t total = 2 * rounds - 1;
  ASSERT_GT(total, kMaxLearningEvents);
  const auto& events = learning.events();
  ASSERT_EQ(events.size(), kMaxLearningEvents);
  EXPECT_EQ(learning.stats().freezes_external, rounds);
  const std::size_t dropped = total - kMaxLearningEvents;
  EXPECT_EQ(learning.stats().events_dropped, static_cast<std::uint64_t>(dropped));
  const double ts = c.loop.sample_time();
  for (std::size_t j = 0; j < events.size(); ++j) {
    const std::size_t i = dropped + j;  // its place among all the events
    EXPECT_EQ(events[j].event,
              i % 2 == 0 ? LearnerEvent::kFrozenExternal : LearnerEvent::kWindowRestarted)
        << j;
    EXPECT_DOUBLE_EQ(events[j].t, static_cast<double>((i + 1) / 2) * ts) << j;
  }
  EXPECT_EQ(events.back().event, LearnerEvent::kFrozenExternal);
  EXPECT_DOUBLE_EQ(events.back().t, static_cast<double>(rounds - 1) * ts);
}

}  // namespace
}  // namespace stagectl
