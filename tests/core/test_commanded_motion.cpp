// Commanded motion (docs/stops.md, "Commanded motion"): SessionLoop::rt_step driven cycle by
// cycle with LoopRequests against a 4 kg rigid body (the learning paper's PID and low-pass,
// m̂ = 1.02 m, θa fixed at its optimum unless the test learns it) and an ideal drive (it applies
// the force of the frame answering sample k over [t_k, t_(k+1)) when that frame had enable = 1
// and reports its enabled state in the next sample's status), as tests/core/test_loop_machine.cpp.
// The session has no start-up profile: enabling holds where the stage is. Checked: a move ends
// at its target within the planner's bounds (with a velocity override), requests the machine
// refuses and why (outside the travel, busy, disabled, a fault, a stale start), a halt at speed
// decelerates along the stop profile and holds enabled, kStop still disables, a profile of three
// moves ends at its last target, with learning.from_commanded_motion off commanded cycles do not
// reach the learner, with
// learning.from_commanded_motion moves and holds teach it (θa → θa*), and no cycle allocates
// (tests/support/alloc_guard.hpp around every rt_step).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <optional>

#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/session/servo_session.hpp"
#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/stop_profile.hpp"
#include "stagectl/trajectory/travel.hpp"
#include "support/alloc_guard.hpp"
#include "support/rigid_body.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr double kMass = test::kRigidBodyMass;

ControllerConfig rigid_body_config() {
  ControllerConfig c = test::rigid_body_servo_config();
  c.safety.following_error_limit = 1e-3;
  c.limits.position_min = -0.2;
  c.limits.position_max = 0.2;
  return c;
}

PlantParams rigid_body() {
  PlantParams p;
  p.masses = {kMass};
  return p;
}

double theta_a_optimal(const ControllerConfig& c) {
  return kMass - c.feedforward.mass;  // θa* = m − m̂
}

struct Bench {
  ControllerConfig config;
  std::unique_ptr<ServoSession> session;
  ChainPlant plant;
  bool drive_enabled = false;
  std::int64_t k = 0;
  LoopOutput last{};
  double peak_plant_velocity = 0.0;
  double peak_plant_acceleration = 0.0;
  double previous_velocity = 0.0;
  std::uint64_t allocations = 0;  // in rt_step
  // The learning side's samples, fed as the simulator feeds them (a published θ applied from
  // the next cycle on): how many, and how many did not follow the previous one's cycle.
  std::uint64_t samples = 0;
  std::uint64_t sample_gaps = 0;
  std::int64_t last_sample_cycle = -1;
  ~Bench() { EXPECT_EQ(allocations, 0u) << "rt_step allocated"; }

  explicit Bench(const ControllerConfig& c, std::optional<Theta> fixed_theta = Theta{})
      : config(c), plant(rigid_body(), c.loop.sample_time()) {
    if (fixed_theta) (*fixed_theta)[kA] = theta_a_optimal(c);
    SessionOptions so;
    so.fixed_theta = fixed_theta;
    so.has_profile = false;
    session = std::make_unique<ServoSession>(config, ProfileSpec{}, so);
  }
  SessionLoop& loop() { return session->loop(); }
  double ts() const { return config.loop.sample_time(); }

  LoopOutput step(const LoopRequest& request = {}) {
    LoopInput in;
    in.cycle = k;
    in.fresh = true;
    in.measured_position = plant.measured_position();
    in.status = drive_enabled ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
    in.command = request;
    {
      // Every cycle, commands included, allocates nothing (the loop thread's rule).
      test_support::AllocGuard guard;
      last = loop().rt_step(in);
      allocations += guard.stop();
    }
    if (last.send) drive_enabled = last.enable;
    if (last.has_sample) {
      if (samples > 0 && last.sample.cycle != last_sample_cycle + 1) ++sample_gaps;
      last_sample_cycle = last.sample.cycle;
      ++samples;
      if (session->learning().consume(last.sample, last.cycle.error)) {
        loop().rt_apply(session->learning().target());
      }
    }
    plant.step(last.send && last.enable ? last.force : 0.0);
    const double v = plant.velocity_of(0);
    peak_plant_velocity = std::max(peak_plant_velocity, std::fabs(v));
    peak_plant_acceleration =
        std::max(peak_plant_acceleration, std::fabs(v - previous_velocity) / ts());
    previous_velocity = v;
    ++k;
    return last;
  }
  void enable() {
    step(LoopCommand::kEnable);
    ASSERT_TRUE(last.enable);
    for (int i = 0; i < 100; ++i) step();
    ASSERT_EQ(last.motion, MotionState::kIdle);
  }
  // A move request from where the set-point rests now (what the daemon reads from RtStats).
  LoopRequest move(double target, double velocity) {
    LoopRequest r(LoopCommand::kMove);
    r.from = loop().rest_position(k);
    r.target = target;
    r.velocity = velocity;
    return r;
  }
};

bool within(const SetpointSample& s, const MotionBounds& b, double slack = 1e-9) {
  return std::fabs(s.velocity) <= b.velocity * (1 + slack) &&
         std::fabs(s.acceleration) <= b.acceleration * (1 + slack) &&
         std::fabs(s.jerk) <= b.jerk * (1 + slack);
}

TEST(CommandedMotion, AMoveEndsAtItsTargetWithinThePlannerBounds) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c);
  b.enable();
  constexpr double kTarget = 0.1;
  constexpr double kVelocity = 0.5;  // an override below v̄ = 1 m/s
  MotionBounds bounds = c.trajectory;
  bounds.velocity = kVelocity;
  const Move expected = Move::plan(b.loop().rest_position(b.k), kTarget, bounds);
  ASSERT_GE(expected.peaks().velocity, 0.999 * kVelocity) << "long enough to cruise";

  LoopOutput o = b.step(b.move(kTarget, kVelocity));
  ASSERT_FALSE(o.command_refused) << command_refusal_text(o.refusal);
  EXPECT_EQ(o.motion, MotionState::kMoving);
  EXPECT_TRUE(std::isnan(o.rest_position)) << "not at rest while moving";
  const std::int64_t k0 = b.k - 1;
  bool bounds_ok = true;
  double peak_velocity = 0.0;
  std::int64_t moving_samples = 0;
  while (!o.move_done) {
    ASSERT_LT(b.k - k0, 100000) << "the move never ends";
    ASSERT_FALSE(o.safety.latched) << safety_cause_name(o.safety.detected);
    ASSERT_TRUE(o.enable);
    bounds_ok = bounds_ok && within(o.cycle.reference, bounds);
    peak_velocity = std::max(peak_velocity, std::fabs(o.cycle.reference.velocity));
    // The same move the daemon's check planned, sampled on the loop's cycles.
    EXPECT_NEAR(o.cycle.reference.position,
                expected.sample(static_cast<double>(b.k - 1 - k0) * b.ts()).position, 1e-12);
    // Handed to the learning side by default (docs/stops.md, "Learning").
    ASSERT_TRUE(o.has_sample);
    if (o.cycle.reference.velocity != 0.0) ++moving_samples;
    o = b.step();
  }
  EXPECT_TRUE(bounds_ok);
  EXPECT_NEAR(peak_velocity, kVelocity, 1e-3 * kVelocity) << "the override is the bound";
  EXPECT_NEAR(static_cast<double>(moving_samples), expected.duration() / b.ts(), 1.5);
  EXPECT_EQ(o.motion, MotionState::kIdle);
  EXPECT_EQ(o.rest_position, expected.end());
  // The stage follows within the bounds (a few % of tracking error at most) and settles on X.
  EXPECT_LE(b.peak_plant_velocity, 1.02 * kVelocity);
  EXPECT_LE(b.peak_plant_acceleration, 1.05 * c.trajectory.acceleration);
  for (int i = 0; i < 500; ++i) o = b.step();
  EXPECT_TRUE(o.has_sample) << "by default the hold after a commanded move is learned from";
  EXPECT_NEAR(b.plant.true_position(), kTarget, 1e-6);
  EXPECT_EQ(o.state, MachineState::kEnabled);
}

TEST(CommandedMotion, RequestsTheMachineRefusesAndWhy) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c);
  // Disabled: refused, and nothing enables implicitly.
  LoopOutput o = b.step(b.move(0.05, 0.5));
  EXPECT_TRUE(o.command_refused);
  EXPECT_EQ(o.refusal, CommandRefusal::kNotEnabled);
  EXPECT_EQ(b.step(LoopCommand::kHalt).refusal, CommandRefusal::kNotEnabled);
  for (int i = 0; i < 50; ++i) {
    o = b.step();
    ASSERT_FALSE(o.enable);
    ASSERT_EQ(o.state, MachineState::kDisabled);
  }
  b.enable();
  const double rest = b.loop().rest_position(b.k);
  // Outside the travel, a velocity beyond v̄ or not positive, a stale start: refused, no motion.
  o = b.step(b.move(c.limits.position_max + 0.01, 0.5));
  EXPECT_EQ(o.refusal, CommandRefusal::kOutsideTravel);
  o = b.step(b.move(0.05, 1.5 * c.trajectory.velocity));
  EXPECT_EQ(o.refusal, CommandRefusal::kBadRequest);
  o = b.step(b.move(0.05, 0.0));
  EXPECT_EQ(o.refusal, CommandRefusal::kBadRequest);
  o = b.step(b.move(std::nan(""), 0.5));
  EXPECT_EQ(o.refusal, CommandRefusal::kBadRequest);
  LoopRequest stale = b.move(0.05, 0.5);
  stale.from += 1e-9;
  o = b.step(stale);
  EXPECT_EQ(o.refusal, CommandRefusal::kMovedSinceCheck);
  LoopRequest no_schedule(LoopCommand::kProfile);
  no_schedule.from = rest;
  EXPECT_EQ(b.step(no_schedule).refusal, CommandRefusal::kBadRequest);
  EXPECT_EQ(b.loop().refused_commands(), 8u);
  EXPECT_EQ(o.motion, MotionState::kIdle);
  EXPECT_EQ(b.loop().rest_position(b.k), rest) << "nothing moved";
  EXPECT_EQ(o.cycle.reference.velocity, 0.0);
  // Busy: a second move while the first runs.
  ASSERT_FALSE(b.step(b.move(0.05, 0.5)).command_refused);
  LoopRequest second(LoopCommand::kMove);
  second.from = 0.05;
  second.target = 0.0;
  second.velocity = 0.5;
  EXPECT_EQ(b.step(second).refusal, CommandRefusal::kBusyMove);
  // A fault: refused with its reason.
  while (!b.last.move_done) b.step();
  LoopInput in;
  in.cycle = b.k++;
  in.fresh = true;
  in.measured_position = b.plant.measured_position();
  in.status = EncoderStatus::kDriveEnabled | EncoderStatus::kDriveFault;
  ASSERT_TRUE(b.loop().rt_step(in).safety.tripped);
  b.drive_enabled = false;
  EXPECT_EQ(b.step(b.move(0.0, 0.5)).refusal, CommandRefusal::kFaultLatched);
}

// The halt (stop_motion) at full speed: the set-point decelerates from its state along the stop
// profile within the stop bounds, comes to rest where StopProfile predicted, and the stage
// holds there enabled (kStop would disable) and takes the next move from there.
TEST(CommandedMotion, AHaltAtSpeedDeceleratesWithinTheStopBoundsAndHoldsEnabled) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c);
  b.enable();
  ASSERT_FALSE(b.step(b.move(0.19, c.trajectory.velocity)).command_refused);
  while (b.last.cycle.reference.velocity < 0.99 * c.trajectory.velocity) {
    ASSERT_LT(b.k, 100000);
    b.step();
  }
  // The set-point's state at the halt cycle, from the move's own plan (not from the loop).
  const std::int64_t k_halt = b.k;
  const SetpointSample at_halt = b.loop().commanded_move().sample(
      static_cast<double>(k_halt - b.loop().commanded_move_begin_cycle()) * b.ts());
  const StopProfile predicted = StopProfile::plan(at_halt, c.trajectory);
  ASSERT_GT(predicted.stopping_distance(), 0.01);

  LoopOutput o = b.step(LoopCommand::kHalt);
  ASSERT_FALSE(o.command_refused) << command_refusal_text(o.refusal);
  EXPECT_EQ(o.motion, MotionState::kHalting);
  EXPECT_NEAR(o.cycle.reference.velocity, at_halt.velocity, 1e-12) << "no step at the halt";
  EXPECT_EQ(b.loop().stop_begin_cycle(), k_halt);
  bool bounds_ok = true;
  while (o.motion == MotionState::kHalting) {
    ASSERT_LT(b.k - k_halt, 100000) << "the halt never ends";
    ASSERT_EQ(o.state, MachineState::kEnabled);
    ASSERT_TRUE(o.enable);
    ASSERT_FALSE(o.has_sample) << "a stop is not learned from";
    bounds_ok = bounds_ok && within(o.cycle.reference, c.trajectory);
    o = b.step();
  }
  EXPECT_TRUE(bounds_ok);
  EXPECT_NEAR(static_cast<double>(b.k - 1 - k_halt) * b.ts(), predicted.duration(), 1.5 * b.ts());
  EXPECT_EQ(o.motion, MotionState::kIdle);
  EXPECT_EQ(o.rest_position, predicted.rest_position());
  // Held enabled: much longer than stop.hold_s, after which kStop would have disabled.
  const auto hold_cycles = static_cast<int>(4 * c.stop.hold_s * c.loop.rate_hz) + 1000;
  for (int i = 0; i < hold_cycles; ++i) {
    o = b.step();
    ASSERT_EQ(o.state, MachineState::kEnabled) << i;
    ASSERT_TRUE(o.enable) << i;
  }
  EXPECT_NEAR(b.plant.true_position(), predicted.rest_position(), 1e-6);
  EXPECT_LT(std::fabs(b.plant.velocity_of(0)), 1e-5);
  EXPECT_LE(predicted.rest_position(), c.limits.position_max);
  // The next move starts from the halt's rest.
  ASSERT_FALSE(b.step(b.move(0.0, 0.5)).command_refused);
  while (!b.last.move_done) b.step();
  for (int i = 0; i < 500; ++i) b.step();
  EXPECT_NEAR(b.plant.true_position(), 0.0, 1e-6);
  // kStop stops and disables (the halt does not).
  ASSERT_FALSE(b.step(b.move(0.1, 0.5)).command_refused);
  for (int i = 0; i < 500; ++i) b.step();
  o = b.step(LoopCommand::kStop);
  EXPECT_EQ(o.state, MachineState::kStopping);
  while (o.state != MachineState::kDisabled) {
    ASSERT_LT(b.k, 10'000'000);
    o = b.step();
  }
  EXPECT_FALSE(o.enable);
  EXPECT_EQ(o.motion, MotionState::kIdle);
}

TEST(CommandedMotion, AProfileOfThreeMovesEndsAtTheLastTarget) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c);
  b.enable();
  ProfileSpec spec;
  spec.start_position = b.loop().rest_position(b.k);
  spec.moves = {MoveCommand{0.05, 0.02, std::nullopt}, MoveCommand{-0.03, 0.01, std::nullopt},
                MoveCommand{0.08, 0.0, std::nullopt}};
  const SetpointSchedule schedule(spec, c.trajectory);
  ASSERT_FALSE(check_schedule_travel(schedule, c.trajectory,
                                     TravelLimits{c.limits.position_min, c.limits.position_max}));
  LoopRequest r(LoopCommand::kProfile);
  r.from = spec.start_position;
  r.schedule = &schedule;
  r.tag = 7;
  LoopOutput o = b.step(r);
  ASSERT_FALSE(o.command_refused) << command_refusal_text(o.refusal);
  const std::int64_t k0 = b.k - 1;
  EXPECT_EQ(o.motion, MotionState::kProfile);
  EXPECT_EQ(o.profile_tag, 7u);
  // Busy while it plays.
  o = b.step(b.move(0.0, 0.5));
  EXPECT_EQ(o.refusal, CommandRefusal::kBusyProfile);
  bool bounds_ok = true;
  while (!o.profile_done) {
    ASSERT_LT(b.k - k0, 200000);
    ASSERT_FALSE(o.safety.latched) << safety_cause_name(o.safety.detected);
    ASSERT_EQ(o.profile_tag, 7u);
    ASSERT_TRUE(o.has_sample) << "handed to the learning side by default";
    EXPECT_EQ(o.cycle.reference.position,
              schedule.sample(static_cast<double>(b.k - 1 - k0) * b.ts()).position);
    bounds_ok = bounds_ok && within(o.cycle.reference, c.trajectory);
    o = b.step();
  }
  EXPECT_TRUE(bounds_ok);
  EXPECT_NEAR(static_cast<double>(b.k - 1 - k0) * b.ts(), schedule.duration(), 1.5 * b.ts());
  EXPECT_EQ(o.profile_tag, 0u) << "the schedule is released";
  EXPECT_EQ(o.motion, MotionState::kIdle);
  EXPECT_EQ(o.rest_position, schedule.moves().back().move.end());
  for (int i = 0; i < 500; ++i) b.step();
  EXPECT_NEAR(b.plant.true_position(), 0.08, 1e-6);
}

// The rigid body learning θa alone from θa = 0 (θa* = −0.08 kg) with the window estimator, as
// the learning paper's case (T = 0.01 s, ω_F = 2 rad/s, θ^IV = 1.5 m̂).
ControllerConfig learning_theta_a_config(bool from_commanded_motion) {
  ControllerConfig c = rigid_body_config();
  c.learning.enabled = true;
  c.learning.from_commanded_motion = from_commanded_motion;
  c.learning.learn[kA] = true;
  c.learning.estimator = EstimatorKind::kWindow;
  c.learning.horizon = 0.01;
  c.learning.adaptation_rate[kA] = 2.0;
  c.learning.instruments[kA] = 1.5 * c.feedforward.mass;
  c.learning.publish_hz = 1000.0;
  c.feedforward.theta[kA] = 0.0;
  return c;
}

// With learning.from_commanded_motion: false commanded moves do not teach the learner: θ stays
// where the configuration (or the start-up profile) left it, however many moves run, and the
// learning side sees no sample.
TEST(CommandedMotion, WithTheKeyOffCommandedMovesDoNotTeachTheLearner) {
  const ControllerConfig c = learning_theta_a_config(false);
  Bench b(c, std::nullopt);
  ASSERT_TRUE(b.session->learning().learning());
  b.enable();
  const Theta before = b.loop().theta();
  for (int m = 0; m < 4; ++m) {
    ASSERT_FALSE(b.step(b.move(m % 2 == 0 ? 0.1 : -0.1, c.trajectory.velocity)).command_refused);
    for (bool done = false; !done;) {
      done = b.last.move_done;
      ASSERT_FALSE(b.last.has_sample);
      if (!done) b.step();
    }
    for (int i = 0; i < 200; ++i) {
      b.step();
      ASSERT_FALSE(b.last.has_sample);
    }
  }
  EXPECT_EQ(b.session->learning().stats().samples, 0u);
  EXPECT_EQ(b.loop().theta(), before);
}

// learning.from_commanded_motion: moves, and the holds between them where each move's settling
// tail is, reach the learner as one contiguous stream, as a start-up profile's moves and dwells
// do, and θa converges from 0 to θa* = m − m̂ on moves alone; the error shrinks with it. A halt's
// deceleration is not learned from: the stream has a gap there and the window restarts.
TEST(CommandedMotion, WithFromCommandedMotionMovesAndTheirHoldsTeachTheLearner) {
  const ControllerConfig c = learning_theta_a_config(true);
  Bench b(c, std::nullopt);
  b.enable();
  EXPECT_TRUE(b.last.has_sample) << "the hold is handed over";
  const double theta_star = theta_a_optimal(c);
  const auto move_peak_error = [&b](double target) {
    EXPECT_FALSE(b.step(b.move(target, 1.0)).command_refused);
    double peak = 0.0;
    for (int guard = 0; !b.last.move_done && guard < 100000; ++guard) {
      EXPECT_TRUE(b.last.has_sample) << "a commanded move is handed over";
      peak = std::max(peak, std::fabs(b.last.cycle.error));
      b.step();
    }
    EXPECT_TRUE(b.last.move_done);
    for (int i = 0; i < 500; ++i) {
      b.step();  // the settling tail and the hold, handed over
      EXPECT_TRUE(b.last.has_sample);
    }
    return peak;
  };
  const double first_peak = move_peak_error(0.1);
  double last_peak = first_peak;
  for (int m = 1; m < 24; ++m) last_peak = move_peak_error(m % 2 == 0 ? 0.1 : -0.1);
  const double theta_a = b.loop().theta()[kA];
  std::printf("θa %.6f (θa* %.6f), peak error first move %.3g m, last %.3g m\n", theta_a,
              theta_star, first_peak, last_peak);
  EXPECT_EQ(b.sample_gaps, 0u) << "one stream across moves and holds";
  EXPECT_EQ(b.session->learning().learner_status().window_restarts, 0u);
  EXPECT_NEAR(theta_a, theta_star, 0.02 * std::fabs(theta_star));
  EXPECT_LT(last_peak, 0.1 * first_peak) << "the error shrinks with θa's mismatch";

  // Halts: a stop's deceleration is not handed over; after it the hold is, and the learning
  // side restarts its window there, for a stop at speed (longer than a horizon, a gap by its
  // length alone) and for one just after a move began (shorter than a horizon: the sample
  // after it says so).
  const auto halt_after = [&b](int cycles_into_move) {
    EXPECT_FALSE(
        b.step(b.move(b.loop().rest_position(b.k) > 0.0 ? -0.19 : 0.19, 1.0)).command_refused);
    for (int i = 0; i < cycles_into_move; ++i) b.step();
    EXPECT_FALSE(b.step(LoopCommand::kHalt).command_refused);
    int stop_cycles = 1;
    for (; b.last.motion == MotionState::kHalting && stop_cycles < 100000; ++stop_cycles) {
      EXPECT_FALSE(b.last.has_sample) << "a stop is not learned from";
      b.step();
    }
    for (int i = 0; i < 10; ++i) b.step();
    EXPECT_TRUE(b.last.has_sample);
    return stop_cycles;
  };
  const auto horizon_cycles = static_cast<int>(std::lround(c.learning.horizon * c.loop.rate_hz));
  EXPECT_GT(halt_after(2000), horizon_cycles) << "at speed";
  EXPECT_EQ(b.sample_gaps, 1u);
  EXPECT_EQ(b.session->learning().learner_status().window_restarts, 1u);
  EXPECT_LT(halt_after(2), horizon_cycles) << "just after the start";
  EXPECT_EQ(b.sample_gaps, 2u);
  EXPECT_EQ(b.session->learning().learner_status().window_restarts, 2u);
}

}  // namespace
}  // namespace stagectl
