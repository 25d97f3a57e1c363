#pragma once
// 4th-order (snap-limited) rest-to-rest point-to-point planner.
// Lambrechts, Boerlage, Steinbuch (2005); van Keulen et al., eqs. (18)-(22).
// Pure: no I/O, no clocks. Planning allocates nothing; sampling is real-time safe.
// The derivation of every reduced case is in docs/planner.md.

#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// The four phase durations of a symmetric snap-limited move (van Keulen et al., Lemma 3):
// constant snap t_d, constant jerk t_j, constant acceleration t_a, constant velocity t_v.
// A vanished phase has duration exactly 0. duration = 8 t_d + 4 t_j + 2 t_a + t_v.
struct MoveTiming {
  double t_d = 0.0;
  double t_j = 0.0;
  double t_a = 0.0;
  double t_v = 0.0;
  double duration = 0.0;
};

class Move {
 public:
  // Number of switch times of a (non-empty) move: 15 constant-snap segments, 16 boundaries.
  static constexpr int kSwitchCount = 16;

  Move() = default;
  // Plans the shortest move from `start` over signed `distance` within `bounds`.
  // A zero distance gives an empty move (duration 0) that rests at `start`.
  // Throws std::invalid_argument for non-positive or non-finite bounds, or for a non-finite
  // start or distance.
  static Move plan(double start, double distance, const MotionBounds& bounds);
  // One axis of a coordinated straight-line move (stagectl/trajectory/path.hpp): the move
  // `path`, planned along the path length (from 0 over a distance L >= 0), scaled by the
  // axis's direction cosine `cosine` and shifted to `start`. Its set-point is
  // start + cosine·s(t) with the derivatives cosine times the path's; its switch times, timing
  // and duration are the path's own (copied, not re-planned), so every axis of the path
  // starts and arrives with it. It ends at start + displacement (the axis's target − start,
  // cosine·L up to rounding); peaks() and bounds() are the path's times |cosine|. With
  // cosine = ±1 and displacement = ±L it is bit for bit Move::plan(start, ±L, path bounds);
  // with cosine = 0 the axis holds at start for the path's duration. Allocates nothing.
  static Move along_path(const Move& path, double start, double cosine, double displacement);

  const MoveTiming& timing() const { return timing_; }
  double duration() const { return timing_.duration; }
  double start() const { return start_; }
  double distance() const { return distance_; }
  double end() const { return start_ + distance_; }
  // The bounds the move was planned for.
  const MotionBounds& bounds() const { return bounds_; }
  // Analytic peak magnitudes of velocity, acceleration, jerk and snap reached by this move
  // (each <= the corresponding bound; equal where that bound is active). All 0 for an empty
  // move.
  MotionBounds peaks() const;

  // Analytic position and derivatives at time t since the move began. Clamped to rest
  // before 0 and after duration(); right-continuous at switch times (snap at t = 0 is the
  // snap of the first segment). Real-time safe.
  SetpointSample sample(double t) const;

 private:
  double start_ = 0.0;
  double distance_ = 0.0;
  // The set-point is start_ + scale_·(the unsigned state below): ±1 for a planned move, the
  // signed direction cosine for an axis of a path (along_path).
  double scale_ = 1.0;
  double snap_ = 0.0;  // magnitude of the snap actually used along the unsigned state
  MotionBounds bounds_{};
  MoveTiming timing_{};
  // Switch times t_0 = 0 ... t_15 = duration, the unsigned state (position relative to
  // start along the direction of motion) at each switch, and the snap of segment k in
  // [t_k, t_{k+1}) (entry 15 is unused), filled by plan().
  double switch_time_[kSwitchCount] = {};
  SetpointSample switch_state_[kSwitchCount] = {};
  double switch_snap_[kSwitchCount] = {};
  int switch_count_ = 0;
};

}  // namespace stagectl
