#pragma once
// Coordinated straight-line motion of several axes (docs/planner.md, §11). A move from per-axis
// starts to per-axis targets is a straight line in axis space of length L with direction
// cosines c_i = (target_i − start_i)/L. The 4th-order planner (Move::plan) runs once along the
// path length s ∈ [0, L] with the path bounds b_path = min over moving axes of b_i/|c_i| (per
// derivative: velocity, acceleration, jerk, snap), and axis i follows start_i + c_i·s(t): its
// Move is the path move scaled by c_i (Move::along_path), with the path's switch times. So all
// axes start in the same sample and arrive in the same sample by construction, and axis i's
// peaks are |c_i| times the path's, within b_i (equal on the axis that set that path bound).
// Pure: planning and sampling allocate nothing (fixed maximum size kMaxAxes), so a move
// commanded at run time may be planned on the loop thread.

#include <array>
#include <cstddef>
#include <span>

#include "stagectl/schema/machine_size.hpp"
#include "stagectl/trajectory/planner.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// A straight line in axis space: axis i is at origin[i] + cosine[i]·s at path coordinate s.
struct PathLine {
  std::size_t axis_count = 0;
  std::array<double, kMaxAxes> origin{};
  std::array<double, kMaxAxes> cosine{};  // Σ cosine² = 1 up to rounding; 0 for a held axis
};

// The state of a coordinated motion: the line and the path set-point s, ṡ, s̈, s⃛ along it
// (its snap is ignored by the stop).
struct PathState {
  PathLine line;
  SetpointSample along;
};

class CoordinatedMove {
 public:
  CoordinatedMove() = default;
  // Plans the straight line from start to target (one entry per axis, the machine's axis
  // order; a held axis has target == start) within every axis's bounds. The path length is
  // L = m·√(Σ (d_i/m)²), m = max |d_i|, d_i = target_i − start_i (no overflow, and exactly |d|
  // when one axis moves, whose cosine is then exactly ±1 and its move bit for bit
  // Move::plan(start, d, bounds)). No axis moving gives an empty move (duration 0).
  // Throws std::invalid_argument for mismatched sizes, more than kMaxAxes axes, non-finite
  // positions, or bounds that Move::plan refuses (any axis's, moving or not).
  static CoordinatedMove plan(std::span<const double> start, std::span<const double> target,
                              std::span<const MotionBounds> axis_bounds);

  std::size_t axis_count() const { return axis_count_; }
  double length() const { return path_.distance(); }
  double duration() const { return path_.duration(); }
  // The move along the path coordinate s, from 0 over length().
  const Move& path() const { return path_; }
  // The bounds along the path: min over moving axes of b_i/|c_i|, lowered by an ulp where
  // rounding would let |c_i|·b_path exceed b_i.
  const MotionBounds& path_bounds() const { return path_.bounds(); }
  double cosine(std::size_t axis) const { return line_.cosine[axis]; }
  double start(std::size_t axis) const { return line_.origin[axis]; }
  double target(std::size_t axis) const { return axis_[axis].end(); }
  // Axis i's own move: the path move scaled by cosine(i), shifted to start(i).
  const Move& axis_move(std::size_t axis) const { return axis_[axis]; }
  const PathLine& line() const { return line_; }
  // The path state t since the move began (the line from the start point). Real-time safe.
  PathState state_at(double t) const;

 private:
  std::size_t axis_count_ = 0;
  Move path_;
  PathLine line_;
  std::array<Move, kMaxAxes> axis_{};
};

// The path bounds of a line with direction cosines `cosine` (entries with cosine 0 do not
// bound the path): per derivative, min over moving axes of bounds_i/|c_i|, then lowered by the
// ulp or two that makes fl(|c_i|·b_path) <= bounds_i for every moving axis. Needs at least
// one nonzero cosine. Used for the move and for the stop along the path alike.
MotionBounds bounds_along_path(std::span<const double> cosine,
                               std::span<const MotionBounds> bounds);

}  // namespace stagectl
