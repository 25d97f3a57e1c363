// The travel check along a coordinated path (stagectl/trajectory/travel.hpp): per axis, the
// start, the target and where a stop along the path (PathStop) begun at any time comes to rest.
// Expected rests are computed here from PathStop itself on a grid finer than the checker's.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "stagectl/trajectory/machine_profile.hpp"
#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/path_stop.hpp"
#include "stagectl/trajectory/travel.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

constexpr MotionBounds kFast{1.0, 20.0, 2000.0, 5.0e5};
constexpr MotionBounds kHeavy{1.0, 5.0, 2000.0, 5.0e5};
constexpr TravelLimits kTravel{-0.5, 0.5};

// Per axis, the farthest rest along that axis's direction of motion of PathStop begun on a
// uniform grid of `points` over the move, zoomed twice around the best point.
std::array<double, 2> grid_farthest(const CoordinatedMove& m,
                                    const std::array<MotionBounds, 2>& stop, int points) {
  std::array<double, 2> out{};
  for (std::size_t i = 0; i < 2; ++i) {
    const double sign = m.cosine(i) < 0.0 ? -1.0 : 1.0;
    double best = sign * m.start(i);
    double best_t = 0.0;
    double cell = m.duration() / points;
    const auto try_at = [&](double t, double spacing) {
      const double g = sign * PathStop::plan(m.state_at(t), stop).rest_position(i);
      if (g > best) {
        best = g;
        best_t = t;
        cell = spacing;
      }
    };
    for (int k = 0; k <= points; ++k) try_at(m.duration() * k / points, m.duration() / points);
    for (int zoom = 0; zoom < 2; ++zoom) {
      const double lo = std::max(0.0, best_t - cell);
      const double hi = std::min(m.duration(), best_t + cell);
      const double spacing = (hi - lo) / 1000.0;
      for (int k = 0; k <= 1000; ++k) try_at(lo + spacing * k, spacing);
    }
    out[i] = sign * best;
  }
  return out;
}

// A stop at the worst point of the path: the checker's farthest rest per axis is the maximum
// of the stops along the path on a much finer grid, for both axes at once.
TEST(PathTravel, TheFarthestStopOfEachAxisIsTheWorstPointOfThePath) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  for (const auto& target : {std::array<double, 2>{0.3, 0.1}, std::array<double, 2>{-0.2, 0.25},
                             std::array<double, 2>{0.01, -0.004}}) {
    const std::array<double, 2> start{0.0, 0.0};
    const CoordinatedMove m = CoordinatedMove::plan(start, target, bounds);
    const MotionBounds p =
        bounds_along_path(std::span<const double>(m.line().cosine.data(), 2), bounds);
    const StopRestExtent along = stop_rest_extent(m.path(), p);
    const std::array<double, 2> brute = grid_farthest(m, bounds, 3000);
    for (std::size_t i = 0; i < 2; ++i) {
      const double checked = m.start(i) + m.cosine(i) * along.farthest;
      EXPECT_NEAR(checked, brute[i], 1e-9) << "axis " << i;
      // Beyond the target along the axis's direction: the stop during braking overshoots it.
      EXPECT_GT(std::abs(checked - m.start(i)), std::abs(m.target(i) - m.start(i))) << i;
    }
  }
}

TEST(PathTravel, RefusalNamesTheAxis) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  const std::array<TravelLimits, 2> limits{kTravel, kTravel};
  const std::array<double, 2> start{0.0, 0.0};
  // y's target inside by half the overshoot of a stop along the path: y is refused, x is not.
  const std::array<double, 2> probe{0.25, 0.5};
  const CoordinatedMove pm = CoordinatedMove::plan(start, probe, bounds);
  const MotionBounds p =
      bounds_along_path(std::span<const double>(pm.line().cosine.data(), 2), bounds);
  const double over = pm.cosine(1) * (stop_rest_extent(pm.path(), p).farthest - pm.length());
  ASSERT_GT(over, 1e-4);
  const double y = 0.5 - over / 2.0;
  const std::array<double, 2> edge{y / 2.0, y};
  const CoordinatedMove m = CoordinatedMove::plan(start, edge, bounds);
  const auto v = check_path_travel(m, bounds, limits);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->axis, 1u);
  EXPECT_TRUE(v->violation.stop_overshoot);
  EXPECT_GT(v->violation.position, 0.5);
  EXPECT_GT(v->violation.time, 0.0);
  EXPECT_LT(v->violation.time, m.duration());
  // That stop, planned the way the machine plans it, does rest there.
  EXPECT_NEAR(PathStop::plan(m.state_at(v->violation.time), bounds).rest_position(1),
              v->violation.position, 1e-12);
  // Targets outside: the axis outside is named, as are starts.
  const std::array<double, 2> far_x{-0.6, 0.1};
  const auto t = check_path_travel(CoordinatedMove::plan(start, far_x, bounds), bounds, limits);
  ASSERT_TRUE(t.has_value());
  EXPECT_EQ(t->axis, 0u);
  EXPECT_FALSE(t->violation.stop_overshoot);
  EXPECT_EQ(t->violation.position, -0.6);
  const std::array<double, 2> off{0.1, 0.7};
  const auto s = check_path_travel(CoordinatedMove::plan(off, off, bounds), bounds, limits);
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->axis, 1u);
  EXPECT_EQ(s->violation.move_index, -1);
  // A move well inside passes.
  const std::array<double, 2> inside{0.2, -0.1};
  EXPECT_FALSE(check_path_travel(CoordinatedMove::plan(start, inside, bounds), bounds, limits));
}

// One axis: the path check and the single-axis check find the same violation.
TEST(PathTravel, OneAxisAgreesWithTheSingleAxisCheck) {
  const std::array<MotionBounds, 1> bounds{kFast};
  const std::array<TravelLimits, 1> limits{kTravel};
  for (const double target : {0.499, -0.499, 0.3, 0.6}) {
    const std::array<double, 1> s{0.0};
    const std::array<double, 1> t{target};
    const CoordinatedMove m = CoordinatedMove::plan(s, t, bounds);
    const auto path = check_path_travel(m, bounds, limits);
    const auto single = check_move_travel(m.axis_move(0), kFast, kTravel);
    ASSERT_EQ(path.has_value(), single.has_value()) << target;
    if (!single) continue;
    EXPECT_EQ(path->axis, 0u);
    EXPECT_EQ(path->violation.stop_overshoot, single->stop_overshoot);
    EXPECT_NEAR(path->violation.position, single->position, 1e-12) << target;
  }
}

TEST(PathTravel, ScheduleNamesTheMoveAndTheAxis) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  const std::array<TravelLimits, 2> limits{kTravel, TravelLimits{-0.5, 0.2}};
  MachineProfileSpec spec;
  spec.start = {0.0, 0.0};
  CoordinatedMoveCommand a;
  a.target = {0.3, 0.1};
  CoordinatedMoveCommand b;
  b.target = {std::nullopt, 0.3};  // beyond y's 0.2
  spec.moves = {a, b};
  const MachineSchedule schedule(spec, bounds);
  const auto v = check_machine_schedule_travel(schedule, bounds, limits);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->violation.move_index, 1);
  EXPECT_EQ(v->axis, 1u);
  EXPECT_FALSE(v->violation.stop_overshoot);
  const std::array<TravelLimits, 1> one{kTravel};
  EXPECT_THROW(check_machine_schedule_travel(schedule, bounds, one), std::invalid_argument);
}

TEST(PathTravel, CheckAllocatesNothing) {
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  const std::array<TravelLimits, 2> limits{kTravel, kTravel};
  const std::array<double, 2> start{-0.3, 0.1};
  const std::array<double, 2> target{0.3, -0.2};
  const CoordinatedMove m = CoordinatedMove::plan(start, target, bounds);
  test_support::AllocGuard guard;
  const auto v = check_path_travel(m, bounds, limits);
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_FALSE(v.has_value());
}

}  // namespace
}  // namespace stagectl
