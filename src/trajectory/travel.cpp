#include "stagectl/trajectory/travel.hpp"

#include <cmath>
#include <vector>

#include "stagectl/trajectory/stop_profile.hpp"

namespace stagectl {

namespace {

// Grid points per constant-snap segment of the move; the segments' ends, the move's switch
// times, are among them.
//
// Why this density suffices: along the move, the rest position r(t) of a stop begun at t is
// p(t) plus the stopping distance of the state (v, a, j)(t). The state is a polynomial of
// degree <= 4 on each of the move's 15 segments and the stopping distance is a smooth
// (algebraic: square and cube roots) function of it between the stop's case changes, so r is
// continuous, piecewise smooth, and varies on the time scale of the segment it lies in. In
// the acceleration phase and in cruise r rises or stays (it stays where the move follows the
// stop's own time-optimal path); in the deceleration phase it rises above the target and
// falls back to it at the end (the "known cost" of docs/stop-profile.md), in a few humps.
// 16 points per segment put several points on each hump; each hump of the grid is then
// refined by golden-section search inside its two neighbouring cells, which finds the peak
// to 0.618^kRefineSteps ≈ 1e-10 of the two cells: at most ~1e-11 s for the repository's moves
// (longest segment: a 0.44 s cruise), and with |dr/dt| of the order of the velocity (1 m/s)
// far below 1e-9 m even where the peak is a kink. tests/core/test_travel.cpp checks that the
// result equals the maximum of a grid ten times finer (zoomed in around its best point) to
// 1e-9 m and that a grid 100 times finer finds no rest farther along, over both bound
// families (j̄²/d̄ <= ā and > ā), short and long moves, both directions and stop bounds other
// than the move's; with the refinement switched off it fails by ~3e-6 m.
constexpr int kPointsPerSegment = 16;
constexpr int kRefineSteps = 48;
// [m] A grid point that rises less than this above both neighbours is flat, not a hump: a peak
// hidden between points that close lies above them by the same order, far below 1e-9 m.
constexpr double kHump = 1e-12;

// The 15 segment durations of a move, in order (planner.hpp: t_d, t_j, t_d, t_a, t_d, t_j,
// t_d, then t_v, then the mirror).
void segment_durations(const MoveTiming& t, double (&out)[Move::kSwitchCount - 1]) noexcept {
  const double half[7] = {t.t_d, t.t_j, t.t_d, t.t_a, t.t_d, t.t_j, t.t_d};
  for (int k = 0; k < 7; ++k) {
    out[k] = half[k];
    out[14 - k] = half[k];
  }
  out[7] = t.t_v;
}

// Golden-section search for the maximum of f on [lo, hi]; returns the best point seen.
template <class F>
void refine_maximum(const F& f, double lo, double hi, double& best_t, double& best) noexcept {
  constexpr double kInvPhi = 0.6180339887498949;  // (√5 − 1) / 2
  double x1 = hi - kInvPhi * (hi - lo);
  double x2 = lo + kInvPhi * (hi - lo);
  double f1 = f(x1);
  double f2 = f(x2);
  for (int i = 0; i < kRefineSteps; ++i) {
    if (f1 < f2) {
      lo = x1;
      x1 = x2;
      f1 = f2;
      x2 = lo + kInvPhi * (hi - lo);
      f2 = f(x2);
    } else {
      hi = x2;
      x2 = x1;
      f2 = f1;
      x1 = hi - kInvPhi * (hi - lo);
      f1 = f(x1);
    }
    if (f1 > best) {
      best = f1;
      best_t = x1;
    }
    if (f2 > best) {
      best = f2;
      best_t = x2;
    }
  }
}

}  // namespace

double stop_rest_at(const Move& move, const MotionBounds& stop_bounds, double t) noexcept {
  return StopProfile::plan(move.sample(t), stop_bounds).rest_position();
}

StopRestExtent stop_rest_extent(const Move& move, const MotionBounds& stop_bounds) noexcept {
  StopRestExtent out;
  out.farthest = move.start();
  out.nearest = move.start();
  const double duration = move.duration();
  if (!(duration > 0.0)) return out;
  // Along the direction of motion, so that "farthest" is a maximum for either sign.
  const double sign = move.distance() < 0.0 ? -1.0 : 1.0;
  const auto ahead = [&](double t) { return sign * stop_rest_at(move, stop_bounds, t); };

  double best = sign * move.start();
  double best_t = 0.0;
  double least = best;
  double least_t = 0.0;
  // The previous two grid points, to spot a grid-local maximum at the middle one.
  double t_prev2 = 0.0, g_prev2 = 0.0, t_prev = 0.0, g_prev = 0.0;
  int seen = 0;
  const auto visit = [&](double t) {
    const double g = ahead(t);
    if (g > best) {
      best = g;
      best_t = t;
    }
    if (g < least) {
      least = g;
      least_t = t;
    }
    // A hump of the grid: refine it. Parts of a move rest a stop at one point (starting the
    // stop later along the move's own time-optimal path changes nothing), and there rounding
    // makes flat "maxima" that refinement cannot raise; kHump skips them.
    if (seen >= 2 && g_prev > std::fmax(g_prev2, g) + kHump) {
      refine_maximum(ahead, t_prev2, t, best_t, best);
    }
    t_prev2 = t_prev;
    g_prev2 = g_prev;
    t_prev = t;
    g_prev = g;
    ++seen;
  };

  double durations[Move::kSwitchCount - 1];
  segment_durations(move.timing(), durations);
  double begin = 0.0;
  visit(0.0);
  for (const double length : durations) {
    if (!(length > 0.0)) continue;  // a vanished phase
    for (int i = 1; i <= kPointsPerSegment; ++i) {
      // The last point of the last segment is the move's end (its rest: the target).
      const double t = std::fmin(begin + length * i / kPointsPerSegment, duration);
      visit(t);
    }
    begin += length;
  }
  out.farthest = sign * best;
  out.farthest_time = best_t;
  out.nearest = sign * least;
  out.nearest_time = least_t;
  return out;
}

std::optional<TravelViolation> check_move_travel(const Move& move, const MotionBounds& stop_bounds,
                                                 const TravelLimits& limits) noexcept {
  const auto outside = [&](double x) { return !(x >= limits.min && x <= limits.max); };
  if (outside(move.start())) return TravelViolation{-1, 0.0, move.start(), false};
  if (outside(move.end())) return TravelViolation{0, 0.0, move.end(), false};
  const StopRestExtent rest = stop_rest_extent(move, stop_bounds);
  if (outside(rest.farthest)) return TravelViolation{0, rest.farthest_time, rest.farthest, true};
  if (outside(rest.nearest)) return TravelViolation{0, rest.nearest_time, rest.nearest, true};
  return std::nullopt;
}

std::optional<TravelViolation> check_schedule_travel(const SetpointSchedule& schedule,
                                                     const MotionBounds& stop_bounds,
                                                     const TravelLimits& limits) {
  const double start = schedule.start_position();
  if (!(start >= limits.min && start <= limits.max)) {
    return TravelViolation{-1, 0.0, start, false};
  }
  const std::vector<ScheduledMove>& moves = schedule.moves();
  for (std::size_t i = 0; i < moves.size(); ++i) {
    // Move i > 0 starts at the target of move i - 1, already checked: a violation here is the
    // target's or a stop's, never the start's.
    if (auto v = check_move_travel(moves[i].move, stop_bounds, limits)) {
      v->move_index = static_cast<int>(i);
      return v;
    }
  }
  return std::nullopt;
}

}  // namespace stagectl
