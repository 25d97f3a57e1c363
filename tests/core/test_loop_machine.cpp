// The machine around the servo loop (stagectl/session/loop_machine.hpp, docs/stops.md), driven
// cycle by cycle through SessionLoop::rt_step against a 4 kg rigid body (the learning paper's
// PID and low-pass, m̂ = 1.02 m, θa fixed at its optimum) and an ideal drive written here: it
// applies the force of the frame answering sample k over [t_k, t_(k+1)) when that frame had
// enable = 1 (zero force otherwise) and reports its enabled state in the next sample's status,
// as the simulator's drive model does (src/sim/simulator.cpp). Checked: nothing moves without
// the enable command, the bumpless start and approach, the controlled stop's physics against
// StopProfile's prediction, every category-0 cause disabling in its detection cycle, the
// category-1 stop, the latch and clear, the drive's enable/disable handshake, and how faults
// end finite and endless runs.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/session/servo_session.hpp"
#include "stagectl/sim/simulator.hpp"
#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/stop_profile.hpp"
#include "support/rigid_body.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr double kMass = test::kRigidBodyMass;

ControllerConfig rigid_body_config() {
  ControllerConfig c = test::rigid_body_servo_config();
  c.safety.following_error_limit = 1e-3;
  return c;
}

PlantParams rigid_body() {
  PlantParams p;
  p.masses = {kMass};
  return p;
}

// One move of 0.5 m: with v̄ = 1 m/s, ā = 20 m/s² it cruises at 1 m/s for ~0.45 s.
ProfileSpec long_move(double start = 0.0) {
  ProfileSpec p;
  p.start_position = start;
  p.moves = {MoveCommand{start + 0.5, 0.05, std::nullopt}};
  return p;
}

enum class DriveModel { kIdeal, kNeverEnables, kStaysEnabled, kEnabledFromStart };

// The session, the plant and the ideal drive. `origin` is where the plant's 0 is on the
// encoder's scale (the stage "at 0.01 m").
struct Bench {
  ControllerConfig config;
  ProfileSpec profile;
  std::unique_ptr<ServoSession> session;
  ChainPlant plant;
  DriveModel drive = DriveModel::kIdeal;
  double origin = 0.0;
  bool drive_enabled = false;  // what the drive reports in the next status
  bool ever_enabled = false;   // the drive received enable = 1 once
  std::int64_t k = 0;
  LoopOutput last{};

  Bench(const ControllerConfig& c, const ProfileSpec& p, std::int64_t end_cycle = 0,
        double origin_m = 0.0)
      : config(c), profile(p), plant(rigid_body(), c.loop.sample_time()), origin(origin_m) {
    Theta theta{};
    theta[kA] = kMass - c.feedforward.mass;  // θa* = m − m̂ (no learning: the loop is steady)
    session = std::make_unique<ServoSession>(config, profile,
                                             SessionOptions{false, theta, end_cycle, true});
  }
  SessionLoop& loop() { return session->loop(); }
  double position() const { return plant.true_position() + origin; }
  double velocity() const { return plant.velocity_of(0); }

  // Cycle k: `edit` may change what the shell hands the session (faults, perturbations).
  LoopOutput step(LoopCommand command = LoopCommand::kNone,
                  const std::function<void(LoopInput&)>& edit = {}) {
    LoopInput in;
    in.cycle = k;
    in.fresh = true;
    in.measured_position = plant.measured_position() + origin;
    bool reports_enabled = drive_enabled;
    if (drive == DriveModel::kNeverEnables) reports_enabled = false;
    if (drive == DriveModel::kStaysEnabled) reports_enabled = drive_enabled || ever_enabled;
    if (drive == DriveModel::kEnabledFromStart) reports_enabled = true;
    in.status = reports_enabled ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
    in.command = command;
    if (edit) edit(in);
    last = loop().rt_step(in);
    if (last.send) {
      drive_enabled = last.enable;
      ever_enabled = ever_enabled || last.enable;
    }
    plant.step(last.send && last.enable ? last.force : 0.0);
    ++k;
    return last;
  }
  // Steps until pred(out) holds (true) or `limit` cycles pass (false).
  bool run_until(const std::function<bool(const LoopOutput&)>& pred, std::int64_t limit,
                 LoopCommand first = LoopCommand::kNone) {
    for (std::int64_t i = 0; i < limit; ++i) {
      if (pred(step(i == 0 ? first : LoopCommand::kNone))) return true;
    }
    return false;
  }
  // Enables and runs until the set-point's velocity reaches 0.99 v̄ (cruise: and its
  // acceleration is back to 0).
  bool enable_and_reach_full_speed(bool cruise = false) {
    step(LoopCommand::kEnable);
    return run_until(
        [&](const LoopOutput& o) {
          return o.closed && o.cycle.reference.velocity >= 0.99 * config.trajectory.velocity &&
                 (!cruise || std::fabs(o.cycle.reference.acceleration) < 1e-9);
        },
        200000);
  }
};

bool within_bounds(const SetpointSample& s, const MotionBounds& b, double slack = 1e-9) {
  return std::fabs(s.velocity) <= b.velocity * (1 + slack) &&
         std::fabs(s.acceleration) <= b.acceleration * (1 + slack) &&
         std::fabs(s.jerk) <= b.jerk * (1 + slack);
}

TEST(LoopMachine, NothingMovesWithoutTheEnableCommand) {
  Bench b(rigid_body_config(), long_move());
  for (int i = 0; i < 1000; ++i) {
    const LoopOutput o = b.step();
    ASSERT_FALSE(o.enable) << i;
    ASSERT_EQ(o.force, 0.0) << i;
    ASSERT_FALSE(o.closed) << i;
    ASSERT_EQ(o.state, MachineState::kDisabled) << i;
    ASSERT_FALSE(o.safety.latched) << i;
  }
  EXPECT_EQ(b.loop().profile_begin_cycle(), -1);
  EXPECT_EQ(b.position(), 0.0);
}

TEST(LoopMachine, TheEnableCommandEnablesAndThePlayBeginsAtTheStart) {
  Bench b(rigid_body_config(), long_move());
  for (int i = 0; i < 10; ++i) b.step();
  // A command in a cycle without a sample waits for the next fresh one.
  const LoopOutput waiting = b.step(LoopCommand::kEnable, [](LoopInput& in) { in.fresh = false; });
  EXPECT_FALSE(waiting.enable);
  EXPECT_FALSE(waiting.command_refused);
  const std::int64_t k_enable = b.k;
  const LoopOutput o = b.step();
  EXPECT_TRUE(o.enable);
  EXPECT_TRUE(o.closed);
  EXPECT_EQ(o.state, MachineState::kEnabled);
  EXPECT_EQ(b.loop().profile_begin_cycle(), k_enable) << "at the start: no approach";
  EXPECT_TRUE(o.has_sample);
  EXPECT_EQ(o.sample.cycle, 0) << "the profile's first cycle";
  // The profile plays: 100 cycles later the set-point is the schedule's sample at 10 ms.
  LoopOutput later;
  for (int i = 0; i < 100; ++i) later = b.step();
  const SetpointSample expected = b.session->schedule().sample(100 * b.config.loop.sample_time());
  EXPECT_DOUBLE_EQ(later.cycle.reference.position, expected.position);
  EXPECT_GT(later.cycle.reference.velocity, 0.0);
}

TEST(LoopMachine, BumplessStartApproachesTheProfileStartWithinTheBounds) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c, long_move(0.0), 0, 0.01);  // the stage at 0.01 m, the profile starts at 0
  b.step();
  b.step(LoopCommand::kEnable);
  const LoopOutput first = b.last;
  ASSERT_TRUE(first.closed);
  const double tol = b.loop().machine().start_tolerance;
  EXPECT_LE(std::fabs(first.cycle.reference.position - first.cycle.measured), tol);
  EXPECT_LE(std::fabs(first.cycle.error), tol);
  EXPECT_EQ(b.loop().profile_begin_cycle(), -1) << "the approach comes first";
  double peak_error = 0.0;
  bool bounds_ok = true;
  while (b.loop().profile_begin_cycle() < 0 && b.k < 100000) {
    const LoopOutput o = b.step();
    ASSERT_FALSE(o.safety.latched) << safety_cause_name(o.safety.detected) << " at " << b.k;
    if (b.loop().profile_begin_cycle() >= 0) break;
    bounds_ok = bounds_ok && within_bounds(o.cycle.reference, c.trajectory);
    peak_error = std::max(peak_error, std::fabs(o.cycle.error));
    EXPECT_FALSE(o.has_sample) << "the approach is not learned from";
  }
  ASSERT_GE(b.loop().profile_begin_cycle(), 0) << "the approach ended";
  EXPECT_TRUE(bounds_ok);
  EXPECT_LT(peak_error, c.safety.following_error_limit);
  // The profile began where the approach ended: at its start, the stage there too.
  EXPECT_NEAR(b.last.cycle.reference.position, b.session->schedule().start_position(), 1e-12);
  EXPECT_NEAR(b.position(), 0.0, 1e-5);
  // Then the profile runs to its end without a trip.
  const auto profile_cycles =
      static_cast<std::int64_t>(std::ceil(b.session->schedule().duration() / c.loop.sample_time()));
  for (std::int64_t i = 0; i < profile_cycles; ++i) {
    ASSERT_FALSE(b.step().safety.latched) << i;
  }
  EXPECT_NEAR(b.position(), 0.5, 1e-5);
}

// Runs a controlled stop started at full speed by `command`; checks the physics.
void check_stop_at_speed(LoopCommand command) {
  const ControllerConfig c = rigid_body_config();
  Bench b(c, long_move());
  ASSERT_TRUE(b.enable_and_reach_full_speed());
  // The set-point's state at the stop cycle, from the schedule (not from the loop).
  const std::int64_t k_stop = b.k;
  const double t_stop =
      static_cast<double>(k_stop - b.loop().profile_begin_cycle()) * c.loop.sample_time();
  const SetpointSample at_stop = b.session->schedule().sample(t_stop);
  ASSERT_GE(at_stop.velocity, 0.99);
  const StopProfile predicted = StopProfile::plan(at_stop, c.trajectory);
  const double distance = predicted.stopping_distance();
  ASSERT_GT(distance, 0.0);

  LoopOutput o = b.step(command);
  EXPECT_FALSE(o.command_refused);
  EXPECT_NEAR(o.cycle.reference.velocity, at_stop.velocity, 1e-12) << "no step at the stop";
  EXPECT_EQ(o.state, MachineState::kStopping);
  EXPECT_EQ(b.loop().stop_begin_cycle(), k_stop);
  bool bounds_ok = true;
  std::int64_t hold = 0;
  while (o.state == MachineState::kStopping || o.state == MachineState::kStopHold) {
    ASSERT_TRUE(o.enable) << "powered during the stop and the hold";
    ASSERT_FALSE(o.safety.latched);
    if (o.state == MachineState::kStopping) {
      bounds_ok = bounds_ok && std::fabs(o.cycle.reference.acceleration) <=
                                   c.trajectory.acceleration * (1 + 1e-9);
      bounds_ok = bounds_ok && std::fabs(o.cycle.reference.jerk) <= c.trajectory.jerk * (1 + 1e-9);
    } else {
      ++hold;
    }
    ASSERT_LE(b.k, k_stop + 100000) << "the stop never ends";
    o = b.step();
  }
  EXPECT_TRUE(bounds_ok);
  EXPECT_EQ(hold, static_cast<std::int64_t>(std::llround(c.stop.hold_s * c.loop.rate_hz)));
  // At the end of the hold: at rest, where the stop profile said.
  EXPECT_LT(std::fabs(b.velocity()), 1e-4);
  EXPECT_NEAR(b.position() - at_stop.position, distance, 0.01 * distance);
  // The first cycle after the hold disables.
  EXPECT_EQ(o.state, MachineState::kDisabling);
  EXPECT_TRUE(o.send);
  EXPECT_FALSE(o.enable);
  EXPECT_EQ(o.force, 0.0);
  // The drive confirms in the next status.
  o = b.step();
  EXPECT_FALSE(o.enable);
  if (command == LoopCommand::kStop) {
    EXPECT_EQ(o.state, MachineState::kDisabled);
    EXPECT_FALSE(o.finished);
  } else {
    EXPECT_EQ(o.state, MachineState::kFinished);
    EXPECT_TRUE(o.finished);
    EXPECT_EQ(b.loop().run_end(), RunEnd::kStopped);
  }
  EXPECT_FALSE(o.safety.latched);
}

TEST(LoopMachine, StopAtFullSpeedComesToRestWhereTheStopProfileSays) {
  check_stop_at_speed(LoopCommand::kStop);
}

TEST(LoopMachine, FinishAtFullSpeedStopsAndEndsTheRun) {
  check_stop_at_speed(LoopCommand::kFinish);
}

struct Category0Case {
  const char* name;
  SafetyCause cause;
  std::function<void(ControllerConfig&)> configure;
  std::function<void(LoopInput&)> inject;  // applied every cycle from the injection on
};

TEST(LoopMachine, EveryCategory0CauseDisablesInItsDetectionCycle) {
  const std::vector<Category0Case> cases = {
      {"drive fault bit",
       SafetyCause::kDriveFault,
       {},
       [](LoopInput& in) { in.status |= EncoderStatus::kDriveFault; }},
      {"encoder fault bit",
       SafetyCause::kEncoderFault,
       {},
       [](LoopInput& in) { in.status |= EncoderStatus::kEncoderFault; }},
      {"following error",
       SafetyCause::kFollowingError,
       {},
       [](LoopInput& in) { in.measured_position += 2e-3; }},
      {"force limit", SafetyCause::kForceLimit,
       [](ControllerConfig& c) { c.safety.following_error_limit = 0.0; },
       [](LoopInput& in) { in.measured_position += 2e-3; }},
      {"lost samples",
       SafetyCause::kEncoderTimeout,
       {},
       [](LoopInput& in) { in.lost_samples = 3; }},
      {"bus off",
       SafetyCause::kBusOff,
       {},
       [](LoopInput& in) { in.shell_fault = SafetyCause::kBusOff; }},
      {"net down",
       SafetyCause::kNetDown,
       {},
       [](LoopInput& in) { in.shell_fault = SafetyCause::kNetDown; }},
      {"no device",
       SafetyCause::kNoDevice,
       {},
       [](LoopInput& in) { in.shell_fault = SafetyCause::kNoDevice; }},
      {"peer lost",
       SafetyCause::kPeerLost,
       {},
       [](LoopInput& in) { in.shell_fault = SafetyCause::kPeerLost; }},
  };
  for (const auto& tc : cases) {
    SCOPED_TRACE(tc.name);
    ASSERT_EQ(stop_category(tc.cause), StopCategory::kImmediate);
    ControllerConfig c = rigid_body_config();
    if (tc.configure) tc.configure(c);
    ASSERT_EQ(c.safety.encoder_timeout_cycles, 3);  // the lost-samples case jumps by 3
    Bench b(c, long_move());
    b.step(LoopCommand::kEnable);
    for (int i = 0; i < 500; ++i) ASSERT_TRUE(b.step().enable);  // mid-move
    const std::int64_t k_inject = b.k;
    LoopOutput o;
    bool tripped = false;
    int saturated_run = 0;  // consecutive cycles with |u_ff + u_fb| at or beyond the limit
    for (int i = 0; i < 100 && !tripped; ++i) {
      o = b.step(LoopCommand::kNone, tc.inject);
      tripped = o.safety.tripped;
      const bool saturated = std::fabs(o.cycle.u_ff + o.cycle.u_fb) >= c.feedback.force_limit;
      saturated_run = saturated ? saturated_run + 1 : 0;
      if (!tripped) {
        ASSERT_TRUE(o.enable) << "disabled before the trip, cycle " << b.k - 1;
      }
    }
    ASSERT_TRUE(tripped);
    // The detection cycle's own frame disables.
    EXPECT_TRUE(o.send);
    EXPECT_FALSE(o.enable);
    EXPECT_EQ(o.force, 0.0);
    EXPECT_TRUE(o.safety.latched);
    EXPECT_EQ(o.state, MachineState::kFault);
    EXPECT_EQ(b.loop().safety().latch().cause, tc.cause)
        << safety_cause_name(b.loop().safety().latch().cause);
    EXPECT_EQ(b.loop().safety().latch().cycle, b.k - 1);
    // Sustained force saturation trips on its force_limit_cycles-th saturated cycle (the
    // low-pass delays the saturation itself); everything else trips at once.
    if (tc.cause == SafetyCause::kForceLimit) {
      EXPECT_EQ(saturated_run, SafetyLimits{}.force_limit_cycles);
    } else {
      EXPECT_EQ(b.k - 1, k_inject);
    }
  }
}

TEST(LoopMachine, Category1CausesStopFirstThenLatch) {
  ControllerConfig c = rigid_body_config();
  c.safety.following_error_warning = 1e-4;  // the limit (1 mm) stays larger
  struct Case {
    const char* name;
    SafetyCause cause;
    std::function<void(LoopInput&)> inject;  // one cycle
  };
  const std::vector<Case> cases = {
      {"following error warning", SafetyCause::kFollowingErrorWarning,
       [](LoopInput& in) { in.measured_position -= 1.5e-4; }},
      {"error passive", SafetyCause::kErrorPassive,
       [](LoopInput& in) { in.shell_fault = SafetyCause::kErrorPassive; }},
  };
  for (const auto& tc : cases) {
    SCOPED_TRACE(tc.name);
    Bench b(c, long_move());
    ASSERT_TRUE(b.enable_and_reach_full_speed(true));
    const double v0 = b.last.cycle.reference.velocity;
    LoopOutput o = b.step(LoopCommand::kNone, tc.inject);
    EXPECT_TRUE(o.safety.tripped);
    EXPECT_TRUE(o.enable) << "category 1: the drive stays powered";
    EXPECT_EQ(o.state, MachineState::kStopping);
    double v_prev = v0;
    bool decelerates = true;
    while (o.state == MachineState::kStopping || o.state == MachineState::kStopHold) {
      o = b.step();
      if (o.state == MachineState::kStopping || o.state == MachineState::kStopHold) {
        ASSERT_TRUE(o.enable);
        decelerates = decelerates && o.cycle.reference.velocity <= v_prev + 1e-12;
        v_prev = o.cycle.reference.velocity;
      }
      ASSERT_LT(b.k, 100000);
    }
    EXPECT_TRUE(decelerates);
    EXPECT_NEAR(v_prev, 0.0, 1e-12);
    EXPECT_EQ(o.state, MachineState::kDisabling);
    EXPECT_FALSE(o.enable);
    o = b.step();  // the drive confirms
    EXPECT_EQ(o.state, MachineState::kFault);
    EXPECT_EQ(b.loop().safety().latch().cause, tc.cause);
    EXPECT_LT(std::fabs(b.velocity()), 1e-4);
  }
}

TEST(LoopMachine, ACategory0CauseDuringTheStopDisablesAtOnce) {
  ControllerConfig c = rigid_body_config();
  c.safety.following_error_warning = 1e-4;
  Bench b(c, long_move());
  ASSERT_TRUE(b.enable_and_reach_full_speed());
  LoopOutput o = b.step(LoopCommand::kNone, [](LoopInput& in) { in.measured_position -= 1.5e-4; });
  ASSERT_EQ(o.state, MachineState::kStopping);
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(b.step().enable);
  ASSERT_EQ(b.last.state, MachineState::kStopping);
  o = b.step(LoopCommand::kNone, [](LoopInput& in) { in.status |= EncoderStatus::kDriveFault; });
  EXPECT_TRUE(o.send);
  EXPECT_FALSE(o.enable);
  EXPECT_EQ(o.force, 0.0);
  EXPECT_EQ(o.state, MachineState::kFault);
  EXPECT_EQ(o.safety.detected, SafetyCause::kDriveFault);
  // The first cause stays latched.
  EXPECT_EQ(b.loop().safety().latch().cause, SafetyCause::kFollowingErrorWarning);
}

TEST(LoopMachine, AFaultLatchesAndClearComesUpDisabledHoldingWhereTheStageIs) {
  // Learning from the start-up profile only, so that the hold after the clear hands the
  // learning side no sample (with learning.from_commanded_motion, the default, it would).
  ControllerConfig config = rigid_body_config();
  config.learning.from_commanded_motion = false;
  Bench b(config, long_move());
  // The fault early in the move, while the set-point is still slow: the disabled stage
  // coasts (no friction) at ~0.8 mm/s, below start.standstill_velocity, so the enable after
  // the clear is taken, and the hold starts where the stage is measured.
  b.step(LoopCommand::kEnable);
  for (int i = 0; i < 20; ++i) b.step();
  const auto fault = [](LoopInput& in) { in.status |= EncoderStatus::kDriveFault; };
  ASSERT_TRUE(b.step(LoopCommand::kNone, fault).safety.tripped);
  for (int i = 0; i < 50; ++i) b.step();
  // Enable is refused while latched, and nothing enables afterwards either.
  LoopOutput o = b.step(LoopCommand::kEnable);
  EXPECT_TRUE(o.command_refused);
  for (int i = 0; i < 500; ++i) {
    o = b.step();
    ASSERT_FALSE(o.enable);
    ASSERT_EQ(o.state, MachineState::kFault);
  }
  o = b.step(LoopCommand::kClear);
  EXPECT_TRUE(o.cleared);
  EXPECT_EQ(o.state, MachineState::kDisabled);
  EXPECT_FALSE(o.enable);
  EXPECT_FALSE(o.safety.latched);
  for (int i = 0; i < 100; ++i) ASSERT_FALSE(b.step().enable) << "clear does not enable";
  // The next enable holds where the stage is; the profile is not resumed.
  o = b.step(LoopCommand::kEnable);
  ASSERT_TRUE(o.enable);
  const double hold = o.cycle.measured;
  EXPECT_EQ(o.cycle.reference.position, hold);
  for (int i = 0; i < 2000; ++i) {
    o = b.step();
    ASSERT_TRUE(o.enable);
    ASSERT_EQ(o.cycle.reference.position, hold) << i;
    ASSERT_EQ(o.cycle.reference.velocity, 0.0);
    ASSERT_FALSE(o.has_sample);
  }
  EXPECT_FALSE(o.safety.latched);
}

TEST(LoopMachine, AnEnableIsRefusedWhileTheStageCoastsAndTakenAtRest) {
  ControllerConfig c = rigid_body_config();
  c.start.standstill_velocity = 1.0e-3;
  Bench b(c, long_move());
  // A drive fault 0.1 s into the move, at 0.2 m/s or more: disabled at once, the stage
  // coasts (no friction in the plant).
  b.step(LoopCommand::kEnable);
  for (int i = 0; i < 1000; ++i) b.step();
  const auto fault = [](LoopInput& in) { in.status |= EncoderStatus::kDriveFault; };
  ASSERT_TRUE(b.step(LoopCommand::kNone, fault).safety.tripped);
  const double coasting = b.velocity();
  ASSERT_GT(coasting, 0.2);
  for (int i = 0; i < 50; ++i) b.step();
  ASSERT_EQ(b.step(LoopCommand::kClear).state, MachineState::kDisabled);
  // The loop's speed is the plant's (the slope over the last 16 samples of a constant speed).
  LoopOutput o = b.step();
  EXPECT_NEAR(o.measured_velocity, coasting, 1e-6 * coasting);
  // Refused, said why, and nothing enables on its own afterwards.
  o = b.step(LoopCommand::kEnable);
  EXPECT_TRUE(o.command_refused);
  EXPECT_EQ(o.refusal, CommandRefusal::kMoving);
  EXPECT_FALSE(o.enable);
  for (int i = 0; i < 100; ++i) {
    o = b.step();
    ASSERT_FALSE(o.enable);
    ASSERT_EQ(o.state, MachineState::kDisabled);
  }
  // The same rule the control socket asks before it queues an enable.
  EXPECT_TRUE(moving_too_fast_to_enable(o.measured_velocity, c.start.standstill_velocity));
  // Brought to rest (a brake, friction: outside the loop), within 16 samples the speed is known
  // to be 0 and the enable is taken, holding where the stage is.
  Eigen::VectorXd position(1), velocity(1);
  position << b.plant.true_position();
  velocity << 0.0;
  b.plant.set_state(position, velocity);
  for (int i = 0; i < SessionLoop::kVelocityWindow; ++i) o = b.step();
  EXPECT_EQ(o.measured_velocity, 0.0);
  EXPECT_FALSE(moving_too_fast_to_enable(o.measured_velocity, c.start.standstill_velocity));
  o = b.step(LoopCommand::kEnable);
  EXPECT_FALSE(o.command_refused);
  ASSERT_TRUE(o.enable);
  EXPECT_EQ(o.cycle.reference.position, o.cycle.measured);
  // Just above the limit is refused, just below is taken: the rule is the configured speed.
  EXPECT_TRUE(moving_too_fast_to_enable(1.01e-3, 1.0e-3));
  EXPECT_TRUE(moving_too_fast_to_enable(-1.01e-3, 1.0e-3));
  EXPECT_FALSE(moving_too_fast_to_enable(0.99e-3, 1.0e-3));
  // Unknown (fewer than 16 samples: the start-up enable at the first one) is not "moving".
  EXPECT_FALSE(moving_too_fast_to_enable(std::nan(""), 1.0e-3));
}

TEST(LoopMachine, TheSpeedIsUnknownUntilTheWindowIsFull) {
  Bench b(rigid_body_config(), long_move());
  for (int i = 0; i + 1 < SessionLoop::kVelocityWindow; ++i) {
    ASSERT_TRUE(std::isnan(b.step().measured_velocity)) << i;
  }
  EXPECT_EQ(b.step().measured_velocity, 0.0);  // at rest, disabled
  // Samples that did not come do not count: the slope spans the cycles between them.
  const LoopOutput stale = b.step(LoopCommand::kNone, [](LoopInput& in) { in.fresh = false; });
  EXPECT_EQ(stale.measured_velocity, 0.0);
}

TEST(LoopMachine, ADriveThatNeverConfirmsEnableTrips) {
  ControllerConfig c = rigid_body_config();
  c.safety.enable_confirm_cycles = 7;
  Bench b(c, long_move());
  b.drive = DriveModel::kNeverEnables;
  b.step();
  const std::int64_t k_enable = b.k;
  ASSERT_TRUE(b.step(LoopCommand::kEnable).enable);
  // Statuses after the first enabled frame: enable_confirm_cycles may still say "disabled".
  for (int i = 0; i < c.safety.enable_confirm_cycles; ++i) {
    ASSERT_FALSE(b.step().safety.latched) << i;
  }
  const LoopOutput o = b.step();
  EXPECT_TRUE(o.safety.tripped);
  EXPECT_EQ(b.loop().safety().latch().cause, SafetyCause::kDriveNotEnabled);
  EXPECT_EQ(b.loop().safety().latch().value, c.safety.enable_confirm_cycles + 1);
  EXPECT_EQ(b.k - 1 - k_enable, c.safety.enable_confirm_cycles + 1);
  EXPECT_FALSE(o.enable);
  EXPECT_TRUE(o.send);
}

TEST(LoopMachine, ADriveThatStaysEnabledAfterTheDisableTrips) {
  ControllerConfig c = rigid_body_config();
  c.safety.disable_confirm_cycles = 9;
  c.stop.hold_s = 0.01;
  Bench b(c, long_move());
  b.drive = DriveModel::kStaysEnabled;
  b.step(LoopCommand::kEnable);
  for (int i = 0; i < 100; ++i) b.step();
  b.step(LoopCommand::kStop);
  ASSERT_TRUE(
      b.run_until([](const LoopOutput& o) { return o.state == MachineState::kDisabling; }, 100000));
  const std::int64_t k_disable = b.k - 1;  // the first frame with enable = 0
  ASSERT_FALSE(b.last.enable);
  for (int i = 0; i < c.safety.disable_confirm_cycles; ++i) {
    ASSERT_FALSE(b.step().safety.latched) << i;
  }
  const LoopOutput o = b.step();
  EXPECT_TRUE(o.safety.tripped);
  EXPECT_EQ(b.loop().safety().latch().cause, SafetyCause::kDriveNotDisabled);
  EXPECT_EQ(b.k - 1 - k_disable, c.safety.disable_confirm_cycles + 1);
  EXPECT_FALSE(o.enable);
}

TEST(LoopMachine, ADriveReportingEnabledThoughNeverEnabledTrips) {
  ControllerConfig c = rigid_body_config();
  c.safety.disable_confirm_cycles = 5;
  Bench b(c, long_move());
  b.drive = DriveModel::kEnabledFromStart;
  // Frames 0 .. disable_confirm_cycles − 1 may still say "enabled".
  for (int i = 0; i < c.safety.disable_confirm_cycles; ++i) {
    ASSERT_FALSE(b.step().safety.latched) << i;
  }
  const LoopOutput o = b.step();
  EXPECT_TRUE(o.safety.tripped);
  EXPECT_EQ(b.loop().safety().latch().cause, SafetyCause::kDriveNotDisabled);
  EXPECT_FALSE(o.enable);
  EXPECT_EQ(o.state, MachineState::kFault);
}

TEST(LoopMachine, AFiniteRunEndsAtAFaultAnEndlessOneWaitsForClear) {
  const ControllerConfig c = rigid_body_config();
  const auto fault = [](LoopInput& in) { in.status |= EncoderStatus::kDriveFault; };
  {
    Bench b(c, long_move(), 20000);
    b.step(LoopCommand::kEnable);
    for (int i = 0; i < 1000; ++i) b.step();
    ASSERT_TRUE(b.step(LoopCommand::kNone, fault).safety.tripped);
    const std::int64_t k_trip = b.k - 1;
    const bool finished = b.run_until([](const LoopOutput& o) { return o.finished; },
                                      c.safety.disable_confirm_cycles + 2);
    EXPECT_TRUE(finished);
    EXPECT_LE(b.k - 1 - k_trip, c.safety.disable_confirm_cycles + 2);
    EXPECT_EQ(b.loop().run_end(), RunEnd::kFault);
    EXPECT_EQ(b.last.state, MachineState::kFinished);
  }
  {
    Bench b(c, long_move(), 0);
    b.step(LoopCommand::kEnable);
    for (int i = 0; i < 1000; ++i) b.step();
    ASSERT_TRUE(b.step(LoopCommand::kNone, fault).safety.tripped);
    for (int i = 0; i < 10000; ++i) {
      const LoopOutput o = b.step();
      ASSERT_EQ(o.state, MachineState::kFault);
      ASSERT_FALSE(o.finished);
      ASSERT_FALSE(o.enable);
    }
    EXPECT_EQ(b.loop().run_end(), RunEnd::kNone);
    EXPECT_EQ(b.step(LoopCommand::kClear).state, MachineState::kDisabled);
  }
}

TEST(LoopMachine, TheSimulatorApproachesAProfileThatStartsElsewhere) {
  ControllerConfig c = rigid_body_config();
  ProfileSpec p;
  p.start_position = 0.01;  // the plant starts at 0
  p.moves = {MoveCommand{0.03, 0.02, std::nullopt}, MoveCommand{0.01, 0.02, std::nullopt}};
  Theta theta{};
  theta[kA] = kMass - c.feedforward.mass;
  SimOptions so;
  so.fixed_theta = theta;
  const SimResult r = simulate(c, rigid_body(), p, so);
  EXPECT_EQ(r.fault.cause, SafetyCause::kNone) << safety_cause_name(r.fault.cause);
  EXPECT_EQ(r.run_end, RunEnd::kProfileDone);
  EXPECT_GT(r.approach_cycles, 0);
  EXPECT_EQ(r.metrics.moves, 2);
  // The approach is a planned move over the offset: its duration, within a cycle.
  const Move approach = Move::plan(0.0, 0.01, c.trajectory);
  EXPECT_NEAR(static_cast<double>(r.approach_cycles) * c.loop.sample_time(), approach.duration(),
              2 * c.loop.sample_time());
}

}  // namespace
}  // namespace stagectl
