#pragma once
// Travel limits of a move and of a profile: the start, the target and the rest position of a
// controlled (category 1) stop begun at any time during a move must lie inside the travel.
// A stop during a move's deceleration does not end at the target: StopProfile first relaxes
// the braking and then brakes again (docs/stop-profile.md, "Known cost"), so a target at the
// edge of the travel can still be overshot by a stop. Pure: no I/O; check_move_travel
// allocates nothing (a move commanded at run time may be checked on the loop thread).

#include <cstddef>
#include <optional>
#include <span>

#include "stagectl/trajectory/machine_profile.hpp"
#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

struct TravelLimits {
  double min = 0.0;  // [m]
  double max = 0.0;  // [m]
};

struct TravelViolation {
  // -1: the start position; else the move (check_move_travel: 0; check_schedule_travel: its
  // index in SetpointSchedule::moves(), from 0).
  int move_index = -1;
  double time = 0.0;      // [s] since the move began (0 for a target or the start)
  double position = 0.0;  // the offending position [m]
  // true: where a controlled stop begun at `time` comes to rest; false: the target itself
  // (or the start, for move_index -1).
  bool stop_overshoot = false;
};

// A move is inside the limits when its start, its target and the rest position of a
// controlled stop (StopProfile::plan from its set-point state, with stop_bounds) begun at any
// time during the move lie within [min, max]. Reports the start, else the target, else the
// stop that comes to rest farthest along the move, if that is outside (its position found to
// within 1e-9 m, see travel.cpp). Allocation-free; it plans a few hundred stops (~0.15 ms of
// CPU for a move of config/three-body.yaml), so a loop at 10 kHz must not run it within one
// cycle.
std::optional<TravelViolation> check_move_travel(const Move& move, const MotionBounds& stop_bounds,
                                                 const TravelLimits& limits) noexcept;

// The schedule's start position, then each move in order; the first move that violates.
std::optional<TravelViolation> check_schedule_travel(const SetpointSchedule& schedule,
                                                     const MotionBounds& stop_bounds,
                                                     const TravelLimits& limits);

// Where stops begun during the move come to rest: farthest along the move's direction (the
// peak, refined) and nearest (the least, on the grid alone: from a state of a planned move a
// stop never comes to rest behind the position it began at, so this is the start up to
// rounding; it is checked as a guard). Exposed for the tests;
// check_move_travel uses it. Allocation-free.
struct StopRestExtent {
  double farthest_time = 0.0;  // [s] since the move began
  double farthest = 0.0;       // [m]
  double nearest_time = 0.0;   // [s]
  double nearest = 0.0;        // [m]
};
StopRestExtent stop_rest_extent(const Move& move, const MotionBounds& stop_bounds) noexcept;

// The rest position of a stop begun `t` into the move (StopProfile::plan of move.sample(t)).
double stop_rest_at(const Move& move, const MotionBounds& stop_bounds, double t) noexcept;

// --- Along a coordinated path ------------------------------------------------------------------
// The same rule per axis: a coordinated move is inside the limits when, for every axis, its
// start, its target and the rest position of the controlled stop along the path (PathStop: all
// axes decelerating together on the line, with the path stop bounds min_i b_i/|c_i| of the
// axes' stop bounds) begun at any time during the move lie within that axis's limits. Axis i
// rests at start_i + c_i·r(t), r(t) the path coordinate where the stop along the path begun at
// t rests, so the stop farthest along the path (stop_rest_extent of the path move) is the
// farthest along every moving axis at once: one search serves all axes.
struct AxisTravelViolation {
  std::size_t axis = 0;
  TravelViolation violation;  // its positions are axis `axis`'s
};

// stop_bounds and limits: one per axis of the move (an axis without them is refused at its
// start). The first axis (in order) that violates;
// per axis the start, else the target, else the farthest stop, else the nearest, as
// check_move_travel. Allocation-free.
std::optional<AxisTravelViolation> check_path_travel(const CoordinatedMove& move,
                                                     std::span<const MotionBounds> stop_bounds,
                                                     std::span<const TravelLimits> limits) noexcept;

// The schedule's start positions, then each coordinated move in order; the first violation
// (its move index in schedule.moves(), from 0; -1 for a start position). Throws
// std::invalid_argument unless stop_bounds and limits have one entry per axis.
std::optional<AxisTravelViolation> check_machine_schedule_travel(
    const MachineSchedule& schedule, std::span<const MotionBounds> stop_bounds,
    std::span<const TravelLimits> limits);

}  // namespace stagectl
