// The travel check of a move and of a schedule (stagectl/trajectory/travel.hpp): the start, the
// target and the rest of every controlled stop begun during the move must lie in the travel.
// The expected overshoots are computed here from StopProfile itself on a grid ten times finer
// than the checker's, not copied from a run.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/stop_profile.hpp"
#include "stagectl/trajectory/travel.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

// The repository's three-body bounds (config/three-body.yaml): j̄²/d̄ = 8 <= ā = 20.
constexpr MotionBounds kFast{1.0, 20.0, 2000.0, 5.0e5};
// j̄²/d̄ = 50 > ā = 10: the acceleration bound is reached by a snap pulse.
constexpr MotionBounds kSnapPulse{0.5, 10.0, 5000.0, 5.0e5};
// Slow enough that a stop from anywhere in the move overshoots the target by far less than the
// margins used below.
constexpr MotionBounds kSlow{0.01, 0.1, 10.0, 1.0e3};
constexpr TravelLimits kTravel{-0.5, 0.5};
constexpr double kTolerance = 1e-9;  // [m] the grid-refinement tolerance the checker promises

// The largest rest position along the move's direction by brute force: a uniform grid of
// `points` per constant-snap segment, then two zooms of 1000 uniform points each over the two
// cells around the best point found so far (each zoom shrinks the spacing 500-fold, so the
// grid's own error, ~|r''| h²/8, ends far below 1e-12 m). Independent of the checker's
// golden-section refinement.
double grid_farthest(const Move& move, const MotionBounds& stop, int points) {
  const MoveTiming& t = move.timing();
  const double half[7] = {t.t_d, t.t_j, t.t_d, t.t_a, t.t_d, t.t_j, t.t_d};
  std::vector<double> lengths(half, half + 7);
  lengths.push_back(t.t_v);
  for (int k = 6; k >= 0; --k) lengths.push_back(half[k]);
  const double sign = move.distance() < 0.0 ? -1.0 : 1.0;
  double best = sign * move.start();
  double best_t = 0.0;
  double cell = 0.0;  // spacing around best_t
  const auto try_at = [&](double time, double spacing) {
    const double g = sign * stop_rest_at(move, stop, time);
    if (g > best) {
      best = g;
      best_t = time;
      cell = spacing;
    }
  };
  double begin = 0.0;
  for (const double len : lengths) {
    if (!(len > 0.0)) continue;
    for (int i = 0; i <= points; ++i) {
      try_at(std::min(begin + len * i / points, move.duration()), len / points);
    }
    begin += len;
  }
  for (int zoom = 0; zoom < 2; ++zoom) {
    const double lo = std::max(0.0, best_t - cell);
    const double hi = std::min(move.duration(), best_t + cell);
    const double spacing = (hi - lo) / 1000.0;
    for (int i = 0; i <= 1000; ++i) try_at(lo + spacing * i, spacing);
    cell = spacing;
  }
  return sign * best;
}

// Only the uniform grid (no zoom): what a finer grid alone finds.
double plain_grid_farthest(const Move& move, const MotionBounds& stop, int points) {
  const double sign = move.distance() < 0.0 ? -1.0 : 1.0;
  double best = sign * move.start();
  const int n = points * 15;
  for (int i = 0; i <= n; ++i) {
    best = std::max(best, sign * stop_rest_at(move, stop, move.duration() * i / n));
  }
  return sign * best;
}

TEST(Travel, TargetOutsideFailsAsTheTarget) {
  const Move move = Move::plan(0.0, 0.6, kSlow);
  const auto v = check_move_travel(move, kSlow, kTravel);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->move_index, 0);
  EXPECT_FALSE(v->stop_overshoot);
  EXPECT_EQ(v->position, move.end());
  EXPECT_EQ(v->time, 0.0);
}

TEST(Travel, StartOutsideFails) {
  const Move move = Move::plan(0.55, -0.1, kSlow);  // ends at 0.45, inside
  const auto v = check_move_travel(move, kSlow, kTravel);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->move_index, -1);
  EXPECT_FALSE(v->stop_overshoot);
  EXPECT_EQ(v->position, 0.55);
}

// A stop begun while the fast move brakes first relaxes the braking and then brakes again
// (docs/stop-profile.md, "Known cost"), so it comes to rest beyond the target.
TEST(Travel, FastMoveToTheEdgeOvershootsInAStop) {
  const Move probe = Move::plan(-0.4, 0.9, kFast);
  const double overshoot = grid_farthest(probe, kFast, 160) - probe.end();
  ASSERT_GT(overshoot, 1e-5) << "the stop must overshoot the target for this test to bite";
  // The target lies inside by less than the overshoot.
  const double epsilon = overshoot / 2.0;
  const Move move = Move::plan(-0.4, kTravel.max - epsilon + 0.4, kFast);
  ASSERT_LT(move.end(), kTravel.max);
  const auto v = check_move_travel(move, kFast, kTravel);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->move_index, 0);
  EXPECT_TRUE(v->stop_overshoot);
  EXPECT_GT(v->position, kTravel.max);
  // It is where that stop really comes to rest, and the stop begins while the move brakes.
  EXPECT_DOUBLE_EQ(v->position, stop_rest_at(move, kFast, v->time));
  EXPECT_GT(v->time, move.duration() / 2.0);
  EXPECT_LT(v->time, move.duration());

  // The same target reached slowly: every stop rests within the margin, so it passes.
  const Move slow = Move::plan(-0.4, kTravel.max - epsilon + 0.4, kSlow);
  EXPECT_LT(grid_farthest(slow, kSlow, 160) - slow.end(), epsilon);
  EXPECT_FALSE(check_move_travel(slow, kSlow, kTravel).has_value());
}

// The refined peak is the peak: it equals the brute-force maximum over a grid ten times finer
// than the checker's (16 points per segment) within 1e-9 m, and a finer plain grid never finds a
// rest position farther along than the one reported.
TEST(Travel, ReportedOvershootIsTheMaximumOfAFinerGrid) {
  struct Case {
    MotionBounds move;
    MotionBounds stop;
    double start;
    double distance;
  };
  const MotionBounds gentle_stop{1.0, 10.0, 1000.0, 2.0e5};
  const std::vector<Case> cases = {
      {kFast, kFast, -0.4, 0.9},             // cruise reached
      {kFast, kFast, 0.0, 0.01},             // short: no cruise, no acceleration plateau
      {kFast, kFast, 0.3, -0.7},             // the other direction
      {kSnapPulse, kSnapPulse, -0.2, 0.6},   // j̄²/d̄ > ā
      {kSnapPulse, kSnapPulse, 0.0, 0.002},  // short, snap-pulse family
      {kFast, gentle_stop, -0.3, 0.5},       // stops gentler than the move
      {kFast, gentle_stop, 0.2, -0.05},
  };
  for (const Case& c : cases) {
    const Move move = Move::plan(c.start, c.distance, c.move);
    const StopRestExtent extent = stop_rest_extent(move, c.stop);
    const double fine = grid_farthest(move, c.stop, 160);
    const double sign = c.distance < 0.0 ? -1.0 : 1.0;
    EXPECT_NEAR(extent.farthest, fine, kTolerance)
        << "start " << c.start << " distance " << c.distance;
    EXPECT_LE(sign * (plain_grid_farthest(move, c.stop, 1600) - extent.farthest), kTolerance)
        << "a 100x finer grid found a farther rest, start " << c.start << " distance "
        << c.distance;
    // It is a real stop of this move, not an artefact of the search.
    EXPECT_DOUBLE_EQ(extent.farthest, stop_rest_at(move, c.stop, extent.farthest_time));
    // Never behind the start.
    EXPECT_GE(sign * (extent.nearest - move.start()), -kTolerance);
  }
}

TEST(Travel, ScheduleNamesTheOffendingMove) {
  ProfileSpec spec;
  spec.moves = {{0.2, 0.01, std::nullopt}, {-0.3, 0.01, std::nullopt}, {0.45, 0.0, std::nullopt}};
  const SetpointSchedule inside(spec, kSlow);
  EXPECT_FALSE(check_schedule_travel(inside, kSlow, kTravel).has_value());
  // The third move at full speed: its target is inside, a stop during it is not.
  spec.moves[2].target = 0.5 - 1e-4;
  spec.moves[2].bounds = kFast;
  const SetpointSchedule fast(spec, kSlow);
  const auto v = check_schedule_travel(fast, kFast, kTravel);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->move_index, 2);
  EXPECT_TRUE(v->stop_overshoot);
  EXPECT_GT(v->position, kTravel.max);
  // A target outside: the second move.
  spec.moves[1].target = -0.6;
  const auto t = check_schedule_travel(SetpointSchedule(spec, kSlow), kSlow, kTravel);
  ASSERT_TRUE(t.has_value());
  EXPECT_EQ(t->move_index, 1);
  EXPECT_FALSE(t->stop_overshoot);
  EXPECT_DOUBLE_EQ(t->position, -0.6);
  // The start position outside.
  spec.start_position = 0.7;
  const auto s = check_schedule_travel(SetpointSchedule(spec, kSlow), kSlow, kTravel);
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->move_index, -1);
  EXPECT_EQ(s->position, 0.7);
}

TEST(Travel, EmptyMoveChecksItsPositionOnly) {
  const Move rest = Move::plan(0.1, 0.0, kFast);
  EXPECT_FALSE(check_move_travel(rest, kFast, kTravel).has_value());
  const Move outside = Move::plan(0.9, 0.0, kFast);
  const auto v = check_move_travel(outside, kFast, kTravel);
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(v->move_index, -1);
}

// The loop may check a move commanded at run time: no allocation.
TEST(Travel, MoveCheckAllocatesNothing) {
  const Move move = Move::plan(-0.4, 0.5, kFast);
  test_support::AllocGuard guard;
  const auto v = check_move_travel(move, kFast, kTravel);
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_FALSE(v.has_value());
}

}  // namespace
}  // namespace stagectl
