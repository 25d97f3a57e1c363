#pragma once
// The parameters of set-points and profiles, described once (stagectl/schema/field.hpp).

#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

template <class A, schema::Is<MotionBounds> P>
void visit_fields(A& a, P& p) {
  using schema::positive;
  a.number({"velocity", "m/s", "velocity bound v̄", true}, p.velocity, positive());
  a.number({"acceleration", "m/s²", "acceleration bound ā", true}, p.acceleration, positive());
  a.number({"jerk", "m/s³", "jerk bound j̄", true}, p.jerk, positive());
  a.number({"snap", "m/s⁴", "snap bound d̄", true}, p.snap, positive());
}

template <class A, schema::Is<MoveCommand> P>
void visit_fields(A& a, P& p) {
  a.number({"to", "m", "absolute target", true}, p.target, schema::any());
  a.number({"dwell", "s", "rest after the move"}, p.dwell, schema::nonnegative());
  a.optional_section(
      {"bounds", "", "per-move bounds (all four; the loader does not see the controller file)"},
      p.bounds);
}

template <class A, schema::Is<RandomProfileSpec> P>
void visit_fields(A& a, P& p) {
  using schema::nonnegative;
  using schema::positive;
  a.integer({"count", "", "number of moves", true}, p.count, schema::IntRange{1, 10000000});
  a.number({"min_distance", "m", "shortest move", true}, p.min_distance, positive());
  a.number({"max_distance", "m", "longest move", true, ">= min_distance"}, p.max_distance,
           positive());
  a.number({"min_dwell", "s", "shortest rest after a move"}, p.min_dwell, nonnegative());
  a.number(
      {"max_dwell", "s", "longest rest after a move (default: min_dwell)", false, ">= min_dwell"},
      p.max_dwell, nonnegative());
  a.seed({"seed", "", "seed of std::mt19937_64 (docs/planner.md, §8)"}, p.seed);
  a.number({"limit", "m", "every target within ±limit", true,
            ">= min_distance / 2, so that a move of min_distance fits"},
           p.limit, positive());
}

template <class A, schema::Is<ProfileSpec> P>
void visit_fields(A& a, P& p) {
  a.list({"moves", "", "explicit moves {to, dwell, bounds}; exactly one of moves, random"},
         p.moves);
  a.optional_section({"random", "", "a seeded random sequence; exactly one of moves, random"},
                     p.random);
  a.integer({"repeat", "", "times the list of moves is played"}, p.repeat,
            schema::IntRange{1, 1000000});
  a.number({"start_position", "m", "position before the first move"}, p.start_position,
           schema::any());
  a.number({"initial_dwell", "s", "rest before the first move"}, p.initial_dwell,
           schema::nonnegative());
}

}  // namespace stagectl
