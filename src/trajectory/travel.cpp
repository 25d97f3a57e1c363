#include "stagectl/trajectory/travel.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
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

namespace {

// The one travel rule of a move of one axis, shared by the single-axis and the path checks: the
// start, else the target, else the farthest stop, else the nearest (`extent`, a callable giving
// the StopRestExtent in the axis's positions, is asked only when start and target are inside).
template <class Extent>
std::optional<TravelViolation> axis_travel_violation(double start, double end, const Extent& extent,
                                                     const TravelLimits& limits) noexcept {
  const auto outside = [&](double x) { return !(x >= limits.min && x <= limits.max); };
  if (outside(start)) return TravelViolation{-1, 0.0, start, false};
  if (outside(end)) return TravelViolation{0, 0.0, end, false};
  const StopRestExtent rest = extent();
  if (outside(rest.farthest)) return TravelViolation{0, rest.farthest_time, rest.farthest, true};
  if (outside(rest.nearest)) return TravelViolation{0, rest.nearest_time, rest.nearest, true};
  return std::nullopt;
}

}  // namespace

std::optional<TravelViolation> check_move_travel(const Move& move, const MotionBounds& stop_bounds,
                                                 const TravelLimits& limits) noexcept {
  return axis_travel_violation(
      move.start(), move.end(), [&] { return stop_rest_extent(move, stop_bounds); }, limits);
}

std::optional<AxisTravelViolation> check_path_travel(
    const CoordinatedMove& move, std::span<const MotionBounds> stop_bounds,
    std::span<const TravelLimits> limits) noexcept {
  const std::size_t n = move.axis_count();
  if (stop_bounds.size() < n || limits.size() < n) {
    // An axis without limits or stop bounds is not inside any: refused at its start.
    const std::size_t axis = std::min(stop_bounds.size(), limits.size());
    return AxisTravelViolation{axis, TravelViolation{-1, 0.0, move.start(axis), false}};
  }
  // The stops along the path, searched once for all axes (planned lazily: only when some
  // axis's start and target are inside, which is the usual case).
  bool searched = false;
  StopRestExtent along{};
  const auto path_extent = [&]() -> const StopRestExtent& {
    if (!searched) {
      const MotionBounds bounds =
          move.length() > 0.0
              ? bounds_along_path(std::span<const double>(move.line().cosine.data(), n),
                                  stop_bounds.first(n))
              : MotionBounds{};
      along = stop_rest_extent(move.path(), bounds);
      searched = true;
    }
    return along;
  };
  for (std::size_t i = 0; i < n; ++i) {
    const double c = move.cosine(i);
    const double start = move.start(i);
    const auto extent = [&] {
      const StopRestExtent& s = path_extent();
      StopRestExtent out;
      out.farthest_time = s.farthest_time;
      out.farthest = start + c * s.farthest;
      out.nearest_time = s.nearest_time;
      out.nearest = start + c * s.nearest;
      return out;
    };
    if (auto v = axis_travel_violation(start, move.target(i), extent, limits[i])) {
      return AxisTravelViolation{i, *v};
    }
  }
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

std::optional<AxisTravelViolation> check_machine_schedule_travel(
    const MachineSchedule& schedule, std::span<const MotionBounds> stop_bounds,
    std::span<const TravelLimits> limits) {
  const std::size_t n = schedule.axis_count();
  if (stop_bounds.size() != n || limits.size() != n) {
    throw std::invalid_argument("check_machine_schedule_travel: " + std::to_string(n) + " axes, " +
                                std::to_string(stop_bounds.size()) + " stop bounds and " +
                                std::to_string(limits.size()) + " limits");
  }
  for (std::size_t i = 0; i < n; ++i) {
    const double start = schedule.start()[i];
    if (!(start >= limits[i].min && start <= limits[i].max)) {
      return AxisTravelViolation{i, TravelViolation{-1, 0.0, start, false}};
    }
  }
  const std::vector<ScheduledPath>& moves = schedule.moves();
  for (std::size_t k = 0; k < moves.size(); ++k) {
    // Move k > 0 starts at the targets of move k - 1, already checked.
    if (auto v = check_path_travel(moves[k].move, stop_bounds, limits)) {
      v->violation.move_index = static_cast<int>(k);
      return v;
    }
  }
  return std::nullopt;
}

}  // namespace stagectl
