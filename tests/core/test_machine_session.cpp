// The machine session (stagectl/session/machine_session.hpp): a machine of one computes exactly
// what the single-axis ServoSession does; a fault on any axis stops every axis (a controlled
// stop after a category-1 cause, every force off in the same cycle after a category-0 one);
// commands act on the whole machine; a beam's map changes nothing of the axes' physics; the
// machine's cycle allocates nothing.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/session/machine_session.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/alloc_guard.hpp"
#include "support/rigid_body.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);

ProfileSpec moves(double a, double b) {
  ProfileSpec p;
  p.moves = {MoveCommand{a, 0.02, std::nullopt}, MoveCommand{b, 0.02, std::nullopt}};
  return p;
}

PlantParams rigid_body() {
  PlantParams p;
  p.masses = {test::kRigidBodyMass};
  return p;
}

MachineConfig two_axes(const ControllerConfig& c, std::vector<double> map = {}) {
  MachineConfig m = machine_of_one(c);
  m.drives.push_back(DriveConfig{"y", c});
  m.axes.push_back(AxisConfig{"y", c});
  m.axes[0].name = "x";
  m.map.drive_from_axis = std::move(map);
  return m;
}

// Cycle k's input of every drive from its plant (identity map), enabled bits as sent.
MachineInput inputs(std::int64_t k, const std::vector<ChainPlant>& plants,
                    const std::array<bool, kMaxAxes>& enabled) {
  MachineInput in;
  in.cycle = k;
  for (std::size_t j = 0; j < plants.size(); ++j) {
    in.drives[j].fresh = true;
    in.drives[j].position = plants[j].measured_position();
    in.drives[j].status = enabled[j] ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
  }
  return in;
}

TEST(MachineSession, MachineOfOneIsTheServoSession) {
  const ControllerConfig c = test::rigid_body_learning_config();
  const ProfileSpec profile = moves(0.05, 0.0);
  ServoSession single(c, profile, SessionOptions{std::nullopt, std::nullopt, 0, true});
  std::vector<SetpointSchedule> schedules;
  schedules.emplace_back(profile, c.trajectory);
  MachineSession machine(machine_of_one(c), std::move(schedules),
                         {SessionOptions{std::nullopt, std::nullopt, 0, true}});
  const double ts = c.loop.sample_time();
  ChainPlant a(rigid_body(), ts), b(rigid_body(), ts);
  bool a_on = false;
  std::array<bool, kMaxAxes> b_on{};
  const auto n = static_cast<std::int64_t>(std::ceil(single.schedule().duration() / ts));
  for (std::int64_t k = 0; k < n; ++k) {
    LoopInput in;
    in.cycle = k;
    in.fresh = true;
    in.measured_position = a.measured_position();
    in.status = a_on ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
    if (k == 0) in.command = LoopCommand::kEnable;
    const LoopOutput out = single.loop().rt_step(in);
    MachineInput min = inputs(k, {b}, b_on);
    if (k == 0) min.command = LoopCommand::kEnable;
    const MachineOutput& mout = machine.loop().rt_step(min);
    ASSERT_EQ(mout.drives[0].force, out.force) << k;
    ASSERT_EQ(mout.drives[0].enable, out.enable) << k;
    if (out.send) a_on = out.enable;
    if (mout.drives[0].send) b_on[0] = mout.drives[0].enable;
    if (out.has_sample && single.learning().consume(out.sample, out.cycle.error)) {
      single.loop().rt_apply(single.learning().target());
    }
    SessionLearning& l = machine.learning().axis(0);
    if (mout.axes[0].has_sample && l.consume(mout.axes[0].sample, mout.axes[0].cycle.error)) {
      machine.loop().axis(0).rt_apply(l.target());
    }
    a.step(out.enable ? out.force : 0.0);
    b.step(mout.drives[0].enable ? mout.drives[0].force : 0.0);
  }
  EXPECT_EQ(machine.loop().axis(0).theta(), single.loop().theta());
  EXPECT_NE(single.loop().theta()[kA], 0.0);  // it learned: the comparison is not of zeros
}

struct TwoAxisRig {
  ControllerConfig c = test::rigid_body_servo_config();
  MachineSession session;
  std::vector<ChainPlant> plants;
  std::array<bool, kMaxAxes> enabled{};
  std::int64_t k = 0;

  explicit TwoAxisRig(std::vector<double> map = {})
      : session(two_axes(c, std::move(map)), schedules(c), {SessionOptions{}, SessionOptions{}}) {
    plants.emplace_back(rigid_body(), c.loop.sample_time());
    plants.emplace_back(rigid_body(), c.loop.sample_time());
  }
  static std::vector<SetpointSchedule> schedules(const ControllerConfig& c) {
    std::vector<SetpointSchedule> s;
    s.emplace_back(moves(0.05, 0.0), c.trajectory);
    s.emplace_back(moves(-0.03, 0.01), c.trajectory);
    return s;
  }
  // One cycle; `edit` may change the input first.
  template <class F>
  const MachineOutput& step(F&& edit) {
    MachineInput in = inputs(k, plants, enabled);
    edit(in);
    const MachineOutput& out = session.loop().rt_step(in);
    for (std::size_t j = 0; j < 2; ++j) {
      if (out.drives[j].send) enabled[j] = out.drives[j].enable;
      plants[j].step(out.drives[j].enable ? out.drives[j].force : 0.0);
    }
    ++k;
    return out;
  }
  const MachineOutput& step() {
    return step([](MachineInput&) {});
  }
};

TEST(MachineSession, CommandsActOnEveryAxis) {
  TwoAxisRig rig;
  rig.step([](MachineInput& in) { in.command = LoopCommand::kEnable; });
  for (int i = 0; i < 50; ++i) rig.step();
  EXPECT_EQ(rig.session.loop().state(), MachineState::kEnabled);
  EXPECT_EQ(rig.session.loop().axis(0).state(), MachineState::kEnabled);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kEnabled);
  rig.step([](MachineInput& in) { in.command = LoopCommand::kStop; });
  EXPECT_EQ(rig.session.loop().axis(0).state(), MachineState::kStopping);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kStopping);
  for (int i = 0; i < 20000 && rig.session.loop().state() != MachineState::kDisabled; ++i) {
    rig.step();
  }
  EXPECT_EQ(rig.session.loop().axis(0).state(), MachineState::kDisabled);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kDisabled);
  // Per-axis motion commands are not machine commands.
  EXPECT_TRUE(rig.step([](MachineInput& in) { in.command = LoopCommand::kMove; }).command_refused);
}

TEST(MachineSession, CategoryOneFaultStopsEveryAxisUnderControl) {
  TwoAxisRig rig;
  rig.step([](MachineInput& in) { in.command = LoopCommand::kEnable; });
  for (int i = 0; i < 300; ++i) rig.step();  // both axes moving
  const std::int64_t trip_cycle = rig.k;
  const MachineOutput& at = rig.step([](MachineInput& in) {
    in.drives[1].shell_fault = SafetyCause::kLearningDiverged;  // category 1
  });
  EXPECT_TRUE(at.tripped);
  EXPECT_EQ(at.fault.axis, 1u);
  EXPECT_EQ(at.fault.latch.cause, SafetyCause::kLearningDiverged);
  EXPECT_EQ(at.fault.latch.cycle, trip_cycle);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kStopping);
  EXPECT_TRUE(at.drives[0].enable);  // x is still under control in that cycle
  rig.step();
  const SessionLoop& x = rig.session.loop().axis(0);
  EXPECT_EQ(x.state(), MachineState::kStopping);
  EXPECT_EQ(x.safety().latch().cause, SafetyCause::kOtherAxisFault);
  EXPECT_EQ(x.safety().latch().value, 1.0);  // axis y's index
  EXPECT_EQ(x.safety().latch().cycle, trip_cycle + 1);
  // Both decelerate along their stop profiles, hold, and disable into the fault state.
  for (int i = 0; i < 20000 && rig.session.loop().axis(0).state() != MachineState::kFault; ++i) {
    rig.step();
  }
  for (int i = 0; i < 100; ++i) rig.step();
  EXPECT_EQ(rig.session.loop().state(), MachineState::kFault);
  EXPECT_EQ(rig.session.loop().axis(0).state(), MachineState::kFault);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kFault);
  EXPECT_EQ(rig.session.loop().fault().axis, 1u);  // the first fault stays the machine's
  EXPECT_LT(std::abs(rig.plants[0].velocity_of(0)), 1e-3);
  // The clear releases the machine; nothing re-enables it.
  const MachineOutput& cleared =
      rig.step([](MachineInput& in) { in.command = LoopCommand::kClear; });
  EXPECT_FALSE(cleared.fault.any());
  EXPECT_EQ(cleared.state, MachineState::kDisabled);
  for (int i = 0; i < 10; ++i) EXPECT_FALSE(rig.step().drives[0].enable);
}

TEST(MachineSession, CategoryZeroFaultTakesEveryForceOffInTheSameCycle) {
  TwoAxisRig rig;
  rig.step([](MachineInput& in) { in.command = LoopCommand::kEnable; });
  for (int i = 0; i < 300; ++i) rig.step();
  const MachineOutput& at =
      rig.step([](MachineInput& in) { in.drives[0].status |= EncoderStatus::kDriveFault; });
  EXPECT_EQ(at.fault.axis, 0u);
  EXPECT_EQ(at.fault.latch.cause, SafetyCause::kDriveFault);
  for (std::size_t j = 0; j < 2; ++j) {
    EXPECT_TRUE(at.drives[j].send) << j;
    EXPECT_FALSE(at.drives[j].enable) << j;
    EXPECT_EQ(at.drives[j].force, 0.0) << j;
  }
  rig.step();
  const SessionLoop& y = rig.session.loop().axis(1);
  EXPECT_EQ(y.state(), MachineState::kFault);
  EXPECT_EQ(y.safety().latch().cause, SafetyCause::kOtherAxisTrip);
  EXPECT_EQ(y.safety().latch().value, 0.0);
  EXPECT_EQ(rig.session.loop().state(), MachineState::kFault);
}

TEST(MachineSession, CategoryZeroDuringTheStopsEscalatesEveryAxis) {
  TwoAxisRig rig;
  rig.step([](MachineInput& in) { in.command = LoopCommand::kEnable; });
  for (int i = 0; i < 300; ++i) rig.step();
  rig.step([](MachineInput& in) { in.drives[1].shell_fault = SafetyCause::kLearningDiverged; });
  for (int i = 0; i < 5; ++i) rig.step();
  EXPECT_EQ(rig.session.loop().axis(0).state(), MachineState::kStopping);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kStopping);
  const MachineOutput& at =
      rig.step([](MachineInput& in) { in.drives[0].status |= EncoderStatus::kDriveFault; });
  EXPECT_FALSE(at.drives[0].enable);
  EXPECT_FALSE(at.drives[1].enable);  // y's force off in the same cycle
  for (int i = 0; i < 3; ++i) EXPECT_FALSE(rig.step().drives[1].enable);
  EXPECT_EQ(rig.session.loop().axis(1).state(), MachineState::kFault);
  EXPECT_EQ(rig.session.loop().fault().axis, 1u);  // y's divergence stays the first fault
  EXPECT_EQ(rig.session.loop().fault().latch.cause, SafetyCause::kLearningDiverged);
}

// The simulated drives of a beam (translation and yaw on two drives) see p = T q and apply
// F = Tᵀ f: the axes' physics is the identity machine's, to rounding.
TEST(MachineSession, BeamMapLeavesTheAxesPhysicsAlone) {
  ControllerConfig c = test::rigid_body_learning_config();
  const std::vector<PlantParams> plants = {rigid_body(), rigid_body()};
  // Long enough for the window estimator to move θ (it holds θ until it has averaged
  // 1/ω_F of excited windows).
  const auto repeated = [](double a, double b) {
    ProfileSpec p = moves(a, b);
    p.repeat = 8;
    return p;
  };
  const auto schedules = [&] {
    std::vector<SetpointSchedule> s;
    s.emplace_back(repeated(0.05, 0.0), c.trajectory);
    s.emplace_back(repeated(0.02, -0.01), c.trajectory);
    return s;
  };
  MachineSimOptions options;
  options.common.frame_quantization = false;
  const MachineSimResult identity = simulate_machine(two_axes(c), plants, schedules(), options);
  const MachineSimResult beam =
      simulate_machine(two_axes(c, {1.0, 0.4, 1.0, -0.4}), plants, schedules(), options);
  ASSERT_EQ(beam.axes.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    const double theta = identity.axes[i].theta_final[kA];
    EXPECT_LT(theta, -0.01) << i;  // it learned, towards θa* = −0.08 kg
    EXPECT_NEAR(beam.axes[i].theta_final[kA], theta, 1e-9 * std::abs(theta)) << i;
    EXPECT_NEAR(beam.axes[i].metrics.all_moves.rms, identity.axes[i].metrics.all_moves.rms,
                1e-6 * identity.axes[i].metrics.all_moves.rms)
        << i;
  }
  EXPECT_EQ(beam.run_end, RunEnd::kProfileDone);
}

TEST(MachineSession, CycleAllocatesNothing) {
  TwoAxisRig rig({1.0, 0.4, 1.0, -0.4});
  rig.step([](MachineInput& in) { in.command = LoopCommand::kEnable; });
  for (int i = 0; i < 100; ++i) rig.step();
  MachineInput in = inputs(rig.k, rig.plants, rig.enabled);
  test_support::AllocGuard guard;
  for (int i = 0; i < 2000; ++i) {
    in.cycle = rig.k++;
    in.drives[0].position += 1e-9;
    (void)rig.session.loop().rt_step(in);
  }
  EXPECT_EQ(guard.stop(), 0u);
}

}  // namespace
}  // namespace stagectl
