#pragma once
// A controlled stop from any set-point state: the set-point decelerates from its current
// velocity, acceleration and jerk to rest with |snap| <= d̄, |jerk| <= j̄ and, in the braking
// phase, |acceleration| <= ā (the terms of a category 1 stop, IEC 60204-1). The profile is
// exact piecewise-polynomial (constant snap per segment), so the rest position it predicts is
// the one the set-point reaches. docs/stop-profile.md derives the phases.
// Pure: planning allocates nothing and never throws; sampling is real-time safe.

#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

class StopProfile {
 public:
  // Phase A (one segment) + phase B1 (three) + phase B2 (seven).
  static constexpr int kMaxSegments = 11;

  StopProfile() = default;
  // Plans the stop from `state` (its snap is ignored). Bounds must be positive and finite
  // and the state finite; otherwise the profile is empty and rests at state.position.
  static StopProfile plan(const SetpointSample& state, const MotionBounds& bounds) noexcept;

  double duration() const noexcept { return duration_; }
  // Where the set-point comes to rest.
  double rest_position() const noexcept { return rest_.position; }
  // Signed distance from the start to the rest position.
  double stopping_distance() const noexcept { return rest_.position - start_.position; }
  // Position and derivatives at time t since the stop began; rest after duration().
  SetpointSample sample(double t) const noexcept;
  int segments() const noexcept { return count_; }

 private:
  void add_segment(double snap, double duration) noexcept;

  SetpointSample start_{};
  SetpointSample rest_{};
  double duration_ = 0.0;
  int count_ = 0;
  double begin_[kMaxSegments] = {};
  double length_[kMaxSegments] = {};
  double snap_[kMaxSegments] = {};
  SetpointSample state_[kMaxSegments] = {};
};

// The three durations of a symmetric snap-limited change of velocity by |delta_v| that starts
// and ends with zero acceleration and jerk: constant snap t_d, constant jerk t_j, constant
// acceleration t_a (total 4 t_d + 2 t_j + t_a). The same reduced cases as the deceleration
// phase of the point-to-point planner (van Keulen et al., Lemma 3).
struct VelocityChangeTiming {
  double t_d = 0.0;
  double t_j = 0.0;
  double t_a = 0.0;
};
VelocityChangeTiming plan_velocity_change(double delta_v, const MotionBounds& bounds) noexcept;

}  // namespace stagectl
