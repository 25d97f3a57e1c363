// The stop profile: from any set-point state to rest within the bounds, at the rest position it
// predicts; from cruise it is exactly the deceleration phase of the point-to-point planner.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/stop_profile.hpp"

namespace stagectl {
namespace {

// Bound sets covering both reduced families: j̄²/d̄ <= ā (jerk bound reached first) and
// j̄²/d̄ > ā (acceleration reached by a pure snap pulse).
std::vector<MotionBounds> bound_sets() {
  return {
      {1.0, 20.0, 2000.0, 5.0e5},  // three-body case (j̄²/d̄ = 8 <= 20)
      {0.5, 10.0, 400.0, 1.0e4},   // j̄²/d̄ = 16 > 10
      {2.0, 50.0, 5000.0, 1.0e6},  // j̄²/d̄ = 25 <= 50
      {0.25, 5.0, 100.0, 1.0e5},   // j̄²/d̄ = 0.1 <= 5
      {1.0, 1.0, 10.0, 10.0},      // j̄²/d̄ = 10 > 1
  };
}

TEST(StopProfile, FromCruiseIsThePlannersDecelerationPhase) {
  for (const MotionBounds& b : bound_sets()) {
    // A move long enough to cruise at v̄.
    const Move move = Move::plan(0.0, 100.0, b);
    const MoveTiming& t = move.timing();
    ASSERT_GT(t.t_v, 0.0);
    const double decel = 4.0 * t.t_d + 2.0 * t.t_j + t.t_a;
    const double t_cruise = move.duration() - decel - 0.5 * t.t_v;
    const SetpointSample s = move.sample(t_cruise);
    ASSERT_NEAR(s.velocity, b.velocity, 1e-12 * b.velocity);
    const StopProfile stop = StopProfile::plan(SetpointSample{s.position, s.velocity}, b);
    // Distance from the start of the planner's deceleration to its end.
    const double planner_decel = move.end() - move.sample(move.duration() - decel).position;
    EXPECT_NEAR(stop.stopping_distance(), planner_decel, 1e-9 * planner_decel);
    EXPECT_NEAR(stop.duration(), decel, 1e-12 * decel + 1e-15);
  }
}

TEST(StopProfile, ZeroStateIsAlreadyAtRest) {
  const StopProfile stop = StopProfile::plan(SetpointSample{0.123}, bound_sets()[0]);
  EXPECT_EQ(stop.duration(), 0.0);
  EXPECT_EQ(stop.rest_position(), 0.123);
  EXPECT_EQ(stop.segments(), 0);
  EXPECT_EQ(stop.sample(1.0).position, 0.123);
}

TEST(StopProfile, BadInputGivesAnEmptyProfileAtTheStart) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const StopProfile a = StopProfile::plan(SetpointSample{0.5, nan}, bound_sets()[0]);
  EXPECT_EQ(a.duration(), 0.0);
  EXPECT_EQ(a.rest_position(), 0.5);
  MotionBounds zero = bound_sets()[0];
  zero.snap = 0.0;
  const StopProfile b = StopProfile::plan(SetpointSample{0.5, 1.0}, zero);
  EXPECT_EQ(b.duration(), 0.0);
  EXPECT_EQ(b.rest_position(), 0.5);
}

// From every state a planned move passes through, the stop reaches rest at the predicted
// position, is continuous in position, velocity, acceleration and jerk, and never exceeds the
// bounds the move itself respects.
TEST(StopProfile, FromAnyPlannedStateStaysWithinBoundsAndRestsWhereItSays) {
  std::mt19937_64 rng(42);
  int stops = 0;
  double worst_excess = 0.0;
  for (const MotionBounds& b : bound_sets()) {
    std::uniform_real_distribution<double> distance(-0.3, 0.3);
    std::uniform_real_distribution<double> fraction(0.0, 1.0);
    for (int m = 0; m < 200; ++m) {
      const double dist = distance(rng);
      if (dist == 0.0) continue;
      const Move move = Move::plan(0.01, dist, b);
      const SetpointSample s = move.sample(fraction(rng) * move.duration());
      const StopProfile stop = StopProfile::plan(s, b);
      ++stops;
      const int n = 400;
      SetpointSample prev = stop.sample(0.0);
      EXPECT_EQ(prev.position, s.position);
      for (int k = 1; k <= n; ++k) {
        const SetpointSample x = stop.sample(stop.duration() * k / n);
        worst_excess =
            std::max({worst_excess, std::fabs(x.velocity) / b.velocity - 1.0,
                      std::fabs(x.acceleration) / b.acceleration - 1.0,
                      std::fabs(x.jerk) / b.jerk - 1.0, std::fabs(x.snap) / b.snap - 1.0});
        prev = x;
      }
      // At rest, where it said, and it does not go back past where it started.
      const SetpointSample end = stop.sample(stop.duration());
      EXPECT_EQ(end.velocity, 0.0);
      EXPECT_EQ(end.acceleration, 0.0);
      EXPECT_EQ(end.jerk, 0.0);
      EXPECT_EQ(end.position, stop.rest_position());
      // Continuity: just before the end the state is within the last segment's travel.
      const SetpointSample before = stop.sample(stop.duration() * (1.0 - 1e-9));
      EXPECT_NEAR(before.position, stop.rest_position(), 1e-9 * std::fabs(dist) + 1e-15);
      EXPECT_NEAR(before.velocity, 0.0, 1e-6 * b.velocity);
      EXPECT_NEAR(before.acceleration, 0.0, 1e-6 * b.acceleration);
      if (s.acceleration * s.velocity >= 0.0 && s.velocity != 0.0) {
        EXPECT_GE(stop.stopping_distance() * s.velocity, 0.0);
      }
    }
  }
  EXPECT_GT(stops, 900);
  EXPECT_LT(worst_excess, 1e-9);
}

TEST(StopProfile, ContinuousAtEverySegmentBoundary) {
  const MotionBounds b = bound_sets()[0];
  const Move move = Move::plan(0.0, 0.1, b);
  // Mid-acceleration with jerk: every phase is present.
  const SetpointSample s = move.sample(0.3 * move.duration() / 4.0);
  const StopProfile stop = StopProfile::plan(s, b);
  ASSERT_GE(stop.segments(), 7);
  const double eps = 1e-12 * stop.duration();
  for (int k = 1; k < 200; ++k) {
    const double t = stop.duration() * k / 200.0;
    const SetpointSample lo = stop.sample(t - eps);
    const SetpointSample hi = stop.sample(t + eps);
    EXPECT_NEAR(lo.position, hi.position, 1e-12);
    EXPECT_NEAR(lo.velocity, hi.velocity, 1e-9);
    EXPECT_NEAR(lo.acceleration, hi.acceleration, 1e-6);
    EXPECT_NEAR(lo.jerk, hi.jerk, 2.0 * b.snap * eps + 1e-9);
  }
}

TEST(StopProfile, StoppingDistanceGrowsWithSpeedAndIsOdd) {
  const MotionBounds b = bound_sets()[1];
  double previous = 0.0;
  for (int k = 1; k <= 50; ++k) {
    const double v = b.velocity * k / 50.0;
    const double d = StopProfile::plan(SetpointSample{0.0, v}, b).stopping_distance();
    EXPECT_GT(d, previous);
    EXPECT_EQ(StopProfile::plan(SetpointSample{0.0, -v}, b).stopping_distance(), -d);
    previous = d;
  }
}

TEST(VelocityChange, EachReducedCaseReachesTheRequestedVelocity) {
  for (const MotionBounds& b : bound_sets()) {
    for (double dv : {1e-6, 1e-3, 0.01, 0.1, 0.5, 1.0, 2.0}) {
      const VelocityChangeTiming t = plan_velocity_change(dv, b);
      // Δv = a_peak (2 t_d + t_j + t_a), a_peak = d̄ t_d (t_d + t_j).
      const double a_peak = b.snap * t.t_d * (t.t_d + t.t_j);
      EXPECT_NEAR(a_peak * (2.0 * t.t_d + t.t_j + t.t_a), dv, 1e-12 * dv) << dv;
      EXPECT_LE(a_peak, b.acceleration * (1.0 + 1e-12));
      EXPECT_LE(b.snap * t.t_d, b.jerk * (1.0 + 1e-12));
      EXPECT_GE(t.t_j, 0.0);
      EXPECT_GE(t.t_a, 0.0);
    }
  }
}

}  // namespace
}  // namespace stagectl
