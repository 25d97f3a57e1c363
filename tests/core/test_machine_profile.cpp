// Machine profiles (stagectl/trajectory/machine_profile.hpp): one SetpointSchedule per axis with
// the same switch times for every axis of a move; a one-axis machine profile is today's schedule
// sample for sample.

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <vector>

#include "stagectl/trajectory/machine_profile.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {
namespace {

constexpr MotionBounds kFast{1.0, 20.0, 2000.0, 5.0e5};
constexpr MotionBounds kHeavy{0.5, 5.0, 1000.0, 2.0e5};
constexpr double kSampleTime = 1e-4;

void expect_same_schedule(const SetpointSchedule& a, const SetpointSchedule& b) {
  ASSERT_EQ(a.moves().size(), b.moves().size());
  EXPECT_EQ(a.duration(), b.duration());
  EXPECT_EQ(a.start_position(), b.start_position());
  for (std::size_t k = 0; k < a.moves().size(); ++k) {
    EXPECT_EQ(a.moves()[k].start_time, b.moves()[k].start_time) << k;
    EXPECT_EQ(a.moves()[k].dwell, b.moves()[k].dwell) << k;
  }
  const long n = static_cast<long>(std::ceil(a.duration() / kSampleTime)) + 20;
  for (long k = -5; k <= n; ++k) {
    const double t = static_cast<double>(k) * kSampleTime;
    const SetpointSample x = a.sample(t);
    const SetpointSample y = b.sample(t);
    ASSERT_EQ(x.position, y.position) << t;
    ASSERT_EQ(x.velocity, y.velocity) << t;
    ASSERT_EQ(x.acceleration, y.acceleration) << t;
    ASSERT_EQ(x.jerk, y.jerk) << t;
    ASSERT_EQ(x.snap, y.snap) << t;
    ASSERT_EQ(a.move_index_at(t), b.move_index_at(t)) << t;
    ASSERT_EQ(a.moving_at(t), b.moving_at(t)) << t;
  }
}

// A one-axis machine profile is the single-axis schedule, sample for sample: the random profile
// of config/profiles/three-body.yaml, and an explicit list with a bounds override, a
// zero-distance move, repeat and an initial dwell.
TEST(MachineProfile, OneAxisIsTheSingleAxisScheduleExactly) {
  ProfileSpec random;
  random.random = RandomProfileSpec{60, 0.001, 0.2, 0.01, 0.05, 1, 0.15, false};
  ProfileSpec listed;
  listed.start_position = 0.0123;
  listed.initial_dwell = 0.02;
  listed.repeat = 3;
  listed.moves = {MoveCommand{0.1, 0.01, std::nullopt},
                  MoveCommand{-0.0734, 0.0, MotionBounds{0.3, 4.0, 500.0, 1.0e5}},
                  MoveCommand{-0.0734, 0.005, std::nullopt},
                  MoveCommand{0.0123, 0.03, std::nullopt}};
  for (const ProfileSpec& spec : {random, listed}) {
    const SetpointSchedule single(spec, kFast);
    const std::array<MotionBounds, 1> bounds{kFast};
    const MachineSchedule machine(machine_profile_of(spec), bounds);
    ASSERT_EQ(machine.axes().size(), 1u);
    expect_same_schedule(machine.axes()[0], single);
    EXPECT_EQ(machine.duration(), single.duration());
  }
}

MachineProfileSpec xy_profile() {
  MachineProfileSpec spec;
  spec.start = {0.0, 0.0};
  spec.initial_dwell = 0.01;
  spec.repeat = 2;
  CoordinatedMoveCommand diagonal;
  diagonal.target = {0.1, 0.05};
  diagonal.dwell = 0.05;
  CoordinatedMoveCommand y_only;
  y_only.target = {std::nullopt, 0.0};
  y_only.dwell = 0.02;
  CoordinatedMoveCommand back;
  back.target = {0.0, std::nullopt};
  back.dwell = 0.0;
  back.bounds = {MotionBounds{0.2, 2.0, 200.0, 2.0e4}, std::nullopt};
  spec.moves = {diagonal, y_only, back};
  return spec;
}

TEST(MachineProfile, AxesShareTheirSwitchTimesAndHoldWhenNotNamed) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  const MachineSchedule m(xy_profile(), bounds);
  ASSERT_EQ(m.axes().size(), 2u);
  ASSERT_EQ(m.moves().size(), 6u);  // three moves, twice
  const SetpointSchedule& x = m.axes()[0];
  const SetpointSchedule& y = m.axes()[1];
  for (std::size_t k = 0; k < m.moves().size(); ++k) {
    EXPECT_EQ(x.moves()[k].start_time, m.moves()[k].start_time);
    EXPECT_EQ(y.moves()[k].start_time, m.moves()[k].start_time);
    EXPECT_EQ(x.moves()[k].move.duration(), m.moves()[k].move.duration());
    EXPECT_EQ(y.moves()[k].move.duration(), m.moves()[k].move.duration());
  }
  // Timing chains as SetpointSchedule's: initial dwell, then duration + dwell per move.
  double t = 0.01;
  for (const ScheduledPath& p : m.moves()) {
    EXPECT_EQ(p.start_time, t);
    t += p.move.duration() + p.dwell;
  }
  EXPECT_EQ(m.duration(), t);
  EXPECT_EQ(x.duration(), t);
  EXPECT_EQ(y.duration(), t);
  // Every sample: both axes are moving or both are not (held axes included).
  for (long k = 0; static_cast<double>(k) * kSampleTime <= m.duration() + 0.01; ++k) {
    const double time = static_cast<double>(k) * kSampleTime;
    ASSERT_EQ(x.moving_at(time), y.moving_at(time)) << time;
    ASSERT_EQ(x.move_index_at(time), y.move_index_at(time)) << time;
  }
  // Move 1 names y only: x holds exactly at 0.1 throughout it, and move 2 names x only.
  const ScheduledPath& y_only = m.moves()[1];
  for (int k = 0; k <= 100; ++k) {
    const double time = y_only.start_time + y_only.move.duration() * k / 100;
    EXPECT_EQ(x.sample(time).position, 0.1);
    EXPECT_EQ(x.sample(time).velocity, 0.0);
  }
  EXPECT_EQ(y.sample(y_only.start_time + y_only.move.duration()).position, 0.0);
  const ScheduledPath& back = m.moves()[2];
  EXPECT_EQ(back.move.cosine(1), 0.0);
  EXPECT_EQ(back.move.cosine(0), -1.0);
  // The override of x's bounds binds move 2 alone: x's peak velocity 0.2 exactly there.
  EXPECT_DOUBLE_EQ(back.move.axis_move(0).peaks().velocity, 0.2);
  EXPECT_LE(back.move.axis_move(0).peaks().acceleration, 2.0);
  // Each repetition starts where the previous ended.
  EXPECT_EQ(m.moves()[3].move.start(0), back.move.target(0));
  EXPECT_EQ(m.moves()[3].move.start(1), y_only.move.target(1));
  // The diagonal: both axes reach their targets at the same time.
  const ScheduledPath& d = m.moves()[0];
  const double end = d.start_time + d.move.duration();
  EXPECT_EQ(x.sample(end).position, 0.1);
  EXPECT_EQ(y.sample(end).position, 0.05);
  EXPECT_TRUE(x.moving_at(std::nextafter(end, 0.0)));
  EXPECT_TRUE(y.moving_at(std::nextafter(end, 0.0)));
  EXPECT_FALSE(x.moving_at(end));
  EXPECT_FALSE(y.moving_at(end));
}

TEST(MachineProfile, RefusesInvalidSpecs) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  auto bad = xy_profile();
  bad.start = {0.0};
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
  bad = xy_profile();
  bad.moves[0].target = {0.1};
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
  bad = xy_profile();
  bad.moves[1].dwell = -1.0;
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
  bad = xy_profile();
  bad.repeat = 0;
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
  bad = xy_profile();
  bad.moves[0].target[1] = std::nan("");
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
  bad = xy_profile();
  bad.moves[2].bounds[0] = MotionBounds{-1.0, 1.0, 1.0, 1.0};
  EXPECT_THROW(MachineSchedule(bad, bounds), std::invalid_argument);
}

TEST(Schedule, ConstructorFromMovesRefusesOverlaps) {
  ScheduledMove a{0.0, Move::plan(0.0, 0.1, kFast), 0.01};
  ScheduledMove b{a.move.duration(), Move::plan(0.1, -0.1, kFast), 0.0};  // overlaps a's dwell
  EXPECT_THROW(SetpointSchedule(0.0, {a, b}, 10.0), std::invalid_argument);
  b.start_time = a.move.duration() + a.dwell;
  EXPECT_NO_THROW(SetpointSchedule(0.0, {a, b}, b.start_time + b.move.duration()));
  EXPECT_THROW(SetpointSchedule(0.0, {a, b}, b.start_time), std::invalid_argument);
}

}  // namespace
}  // namespace stagectl
