// The coordinated stop along the path (stagectl/trajectory/path_stop.hpp): all axes decelerate
// together on the line, each within its own bounds; one axis is today's StopProfile bit for bit;
// each axis's stop is the per-axis StopProfile of its state with the path stop bounds scaled by
// |c_i| (the homogeneity the design rests on), computed here independently.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/path_stop.hpp"
#include "stagectl/trajectory/stop_profile.hpp"
#include "stagectl/trajectory/travel.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

constexpr MotionBounds kFast{1.0, 20.0, 2000.0, 5.0e5};
constexpr MotionBounds kHeavy{1.0, 5.0, 2000.0, 5.0e5};
// j̄²/d̄ = 50 > ā = 10: the acceleration bound is reached by a snap pulse.
constexpr MotionBounds kSnapPulse{0.5, 10.0, 5000.0, 5.0e5};
// [s] How far a rounding residue of the state can move a phase boundary of a stop: a square
// root of a difference of ~1e-16 relative, times the phase's time scale (~1e-2 s).
constexpr double kPhaseShift = 2e-7;

double value(const SetpointSample& s, int k) {
  const double v[5] = {s.position, s.velocity, s.acceleration, s.jerk, s.snap};
  return v[k];
}

double bound(const MotionBounds& b, int k) {
  const double v[4] = {b.velocity, b.acceleration, b.jerk, b.snap};
  return v[k - 1];
}

// Every state of a move of one axis, both directions: the coordinated stop is StopProfile.
TEST(PathStop, OneAxisIsTheSingleAxisStopExactly) {
  for (const MotionBounds& b : {kFast, kSnapPulse}) {
    for (const double distance : {0.3, -0.3, 0.004, -0.004}) {
      const Move move = Move::plan(0.0123, distance, b);
      for (int k = 0; k <= 200; ++k) {
        const SetpointSample state = move.sample(move.duration() * k / 200);
        const std::array<SetpointSample, 1> states{state};
        const auto path = path_state_of(states);
        ASSERT_TRUE(path.has_value());
        const std::array<MotionBounds, 1> bounds{b};
        const PathStop stop = PathStop::plan(*path, bounds);
        const StopProfile single = StopProfile::plan(state, b);
        ASSERT_EQ(stop.duration(), single.duration()) << k;
        ASSERT_EQ(stop.rest_position(0), single.rest_position()) << k;
        for (int i = -2; i <= 202; ++i) {
          const double t = single.duration() * i / 200;
          const SetpointSample a = stop.sample(0, t);
          const SetpointSample e = single.sample(t);
          for (int c = 0; c < 5; ++c)
            ASSERT_EQ(value(a, c), value(e, c)) << k << " " << t << " " << c;
        }
      }
    }
  }
}

struct Diagonal {
  CoordinatedMove move;
  std::array<MotionBounds, 3> bounds;
};

Diagonal diagonal() {
  const std::array<double, 3> start{-0.1, 0.02, 0.05};
  const std::array<double, 3> target{0.2, 0.12, 0.05};  // the third axis holds
  const std::array<MotionBounds, 3> bounds{kFast, kHeavy, kSnapPulse};
  return Diagonal{CoordinatedMove::plan(start, target, bounds), bounds};
}

// From states all over a diagonal move: the axes stop on the line, together, each within its
// bounds, the limiting axis at its snap bound; the stop agrees with the path's own state.
TEST(PathStop, DiagonalStopStaysOnTheLineWithinEveryAxisBounds) {
  const Diagonal d = diagonal();
  const CoordinatedMove& m = d.move;
  const double c0 = m.cosine(0), c1 = m.cosine(1);
  for (int k = 1; k < 100; ++k) {
    const double t0 = m.duration() * k / 100;
    std::array<SetpointSample, 3> states{};
    for (std::size_t i = 0; i < 3; ++i) states[i] = m.axis_move(i).sample(t0);
    const auto path = path_state_of(states);
    ASSERT_TRUE(path.has_value()) << t0;
    const PathStop stop = PathStop::plan(*path, d.bounds);
    ASSERT_GT(stop.duration(), 0.0);
    // The same stop as from the path's own state. The states differ by rounding (the
    // direction from the velocities, not the move's cosines), and StopProfile takes square
    // roots of differences that vanish on the move's own braking path (phase B1), so a
    // residue of 1e-16 moves a phase boundary by up to ~1e-7 s: the rest moves by far less.
    const PathStop direct = PathStop::plan(m.state_at(t0), d.bounds);
    for (std::size_t i = 0; i < 3; ++i) {
      EXPECT_NEAR(stop.rest_position(i), direct.rest_position(i), 1e-10) << t0;
    }
    EXPECT_NEAR(stop.duration(), direct.duration(), kPhaseShift);
    std::array<double, 3> peak_snap{};
    for (int i = 0; i <= 400; ++i) {
      const double t = stop.duration() * i / 400;
      const SetpointSample x = stop.sample(0, t);
      const SetpointSample y = stop.sample(1, t);
      const SetpointSample z = stop.sample(2, t);
      // On the line through the state's positions with the move's direction.
      const double off =
          (x.position - states[0].position) * c1 - (y.position - states[1].position) * c0;
      EXPECT_LE(std::abs(off), 1e-15) << t0 << " " << t;
      EXPECT_EQ(z.position, 0.05);  // the held axis stays exactly
      EXPECT_EQ(z.velocity, 0.0);
      const std::array<SetpointSample, 3> s{x, y, z};
      for (std::size_t a = 0; a < 3; ++a) {
        for (int c = 1; c <= 4; ++c) {
          EXPECT_LE(std::abs(value(s[a], c)), bound(d.bounds[a], c) * (1.0 + 1e-12))
              << "axis " << a << " derivative " << c << " t0 " << t0 << " t " << t;
        }
        peak_snap[a] = std::max(peak_snap[a], std::abs(s[a].snap));
      }
    }
    // Both moving axes at rest together at the end, and the snap bound of the limiting axis (x:
    // 5e5/0.95 < 5e5/0.32) reached.
    EXPECT_EQ(stop.sample(0, stop.duration()).velocity, 0.0);
    EXPECT_EQ(stop.sample(1, stop.duration()).velocity, 0.0);
    EXPECT_LE(std::abs(peak_snap[0] - kFast.snap) / kFast.snap, 1e-12);
    EXPECT_LT(peak_snap[1], kHeavy.snap * 0.5);
  }
}

// The homogeneity: axis i's stop is StopProfile of axis i's own state with the path stop bounds
// times |c_i|, planned on its own (same duration, same set-points to rounding).
TEST(PathStop, EachAxisIsItsOwnStopWithTheScaledPathBounds) {
  const Diagonal d = diagonal();
  const CoordinatedMove& m = d.move;
  for (int k = 1; k < 50; ++k) {
    const double t0 = m.duration() * k / 50;
    const PathStop stop = PathStop::plan(m.state_at(t0), d.bounds);
    const MotionBounds& p = stop.path_bounds();
    for (std::size_t i = 0; i < 2; ++i) {
      const double c = std::abs(m.cosine(i));
      const MotionBounds scaled{p.velocity * c, p.acceleration * c, p.jerk * c, p.snap * c};
      const StopProfile own = StopProfile::plan(m.axis_move(i).sample(t0), scaled);
      // To rounding, amplified at phase boundaries as above: a boundary shifted by kPhaseShift
      // changes velocity and acceleration by at most ā and j̄ times that near it.
      EXPECT_NEAR(own.duration(), stop.duration(), kPhaseShift) << t0;
      EXPECT_NEAR(own.rest_position(), stop.rest_position(i), 1e-10) << t0;
      for (int j = 0; j <= 100; ++j) {
        const double t = stop.duration() * j / 100;
        const SetpointSample a = own.sample(t);
        const SetpointSample b = stop.sample(i, t);
        EXPECT_NEAR(a.position, b.position, 1e-10) << t0 << " " << t;
        EXPECT_NEAR(a.velocity, b.velocity, 2.0 * d.bounds[i].acceleration * kPhaseShift)
            << t0 << " " << t;
        EXPECT_NEAR(a.acceleration, b.acceleration, 2.0 * d.bounds[i].jerk * kPhaseShift)
            << t0 << " " << t;
      }
    }
  }
}

// The rest position the travel check predicts is the one the stop reaches.
TEST(PathStop, RestsWhereTheTravelCheckPredicts) {
  const Diagonal d = diagonal();
  const CoordinatedMove& m = d.move;
  const MotionBounds p =
      bounds_along_path(std::span<const double>(m.line().cosine.data(), 3), d.bounds);
  for (int k = 0; k <= 50; ++k) {
    const double t0 = m.duration() * k / 50;
    const PathStop stop = PathStop::plan(m.state_at(t0), d.bounds);
    const double s = stop_rest_at(m.path(), p, t0);
    for (std::size_t i = 0; i < 3; ++i) {
      EXPECT_NEAR(stop.rest_position(i), m.start(i) + m.cosine(i) * s, 1e-15) << t0;
    }
  }
}

TEST(PathStop, StatesOffALineAtRestOrNotFinite) {
  // Velocities along one direction, accelerations along another: no line to stop along.
  const std::array<SetpointSample, 2> crooked{SetpointSample{0.0, 0.1, 1.0, 0.0, 0.0},
                                              SetpointSample{0.0, 0.1, -1.0, 0.0, 0.0}};
  EXPECT_FALSE(path_state_of(crooked).has_value());
  const std::array<SetpointSample, 2> nan{SetpointSample{0.0, std::nan(""), 0.0, 0.0, 0.0},
                                          SetpointSample{}};
  EXPECT_FALSE(path_state_of(nan).has_value());
  // At rest: an empty stop at the positions.
  const std::array<SetpointSample, 2> rest{SetpointSample{0.1}, SetpointSample{-0.2}};
  const auto path = path_state_of(rest);
  ASSERT_TRUE(path.has_value());
  const std::array<MotionBounds, 2> b{kFast, kHeavy};
  const PathStop stop = PathStop::plan(*path, b);
  EXPECT_EQ(stop.duration(), 0.0);
  EXPECT_EQ(stop.rest_position(0), 0.1);
  EXPECT_EQ(stop.rest_position(1), -0.2);
  // Only an acceleration (the first sample of a move has v = 0 in no sample but t = 0; a
  // state that has braked to v = 0 with a ≠ 0): the direction comes from the accelerations.
  const std::array<SetpointSample, 2> accel{SetpointSample{0.0, 0.0, 0.6, 3.0, 0.0},
                                            SetpointSample{0.0, 0.0, 0.8, 4.0, 0.0}};
  const auto a = path_state_of(accel);
  ASSERT_TRUE(a.has_value());
  EXPECT_NEAR(a->line.cosine[0], 0.6, 1e-15);
  EXPECT_NEAR(a->line.cosine[1], 0.8, 1e-15);
  EXPECT_NEAR(a->along.acceleration, 1.0, 1e-15);
  EXPECT_NEAR(a->along.jerk, 5.0, 1e-14);
}

// The machine's loop may plan its stop in the cycle: no allocation.
TEST(PathStop, PlanningAndSamplingAllocateNothing) {
  const Diagonal d = diagonal();
  std::array<SetpointSample, 3> states{};
  for (std::size_t i = 0; i < 3; ++i) states[i] = d.move.axis_move(i).sample(0.05);
  test_support::AllocGuard guard;
  const auto path = path_state_of(states);
  const PathStop stop = PathStop::plan(path.value_or(PathState{}), d.bounds);
  double sum = 0.0;
  for (int k = 0; k < 100; ++k) sum += stop.sample(1, k * 1e-3).position;
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_TRUE(path.has_value());
  EXPECT_GT(stop.duration(), 0.0);
  EXPECT_TRUE(std::isfinite(sum));
}

}  // namespace
}  // namespace stagectl
