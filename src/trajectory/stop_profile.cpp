#include "stagectl/trajectory/stop_profile.hpp"

#include <algorithm>
#include <cmath>

namespace stagectl {

namespace {

bool usable(const MotionBounds& b) noexcept {
  const auto ok = [](double x) { return std::isfinite(x) && x > 0.0; };
  return ok(b.velocity) && ok(b.acceleration) && ok(b.jerk) && ok(b.snap);
}

double sign_of(double x) noexcept {
  return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0);
}

// Exact state after `duration` at constant `snap` (Taylor series of a quartic, no truncation).
SetpointSample advance(const SetpointSample& s, double snap, double duration) noexcept {
  const double t = duration;
  const double t2 = t * t;
  const double t3 = t2 * t;
  SetpointSample out;
  out.position = s.position + s.velocity * t + s.acceleration * t2 / 2.0 + s.jerk * t3 / 6.0 +
                 snap * t2 * t2 / 24.0;
  out.velocity = s.velocity + s.acceleration * t + s.jerk * t2 / 2.0 + snap * t3 / 6.0;
  out.acceleration = s.acceleration + s.jerk * t + snap * t2 / 2.0;
  out.jerk = s.jerk + snap * t;
  out.snap = snap;
  return out;
}

}  // namespace

VelocityChangeTiming plan_velocity_change(double delta_v, const MotionBounds& b) noexcept {
  VelocityChangeTiming t;
  const double dv = std::fabs(delta_v);
  if (!(dv > 0.0) || !usable(b)) return t;
  const double a = b.acceleration;
  const double j = b.jerk;
  const double s = b.snap;
  if (j * j / s <= a) {
    // The jerk bound is reached before the acceleration bound.
    const double td = j / s;
    const double tj_full = a / j - td;            // jerk plateau that reaches ā
    const double ramp_full = 2.0 * td + tj_full;  // = j̄/d̄ + ā/j̄
    if (dv >= a * ramp_full) {
      t.t_d = td;
      t.t_j = tj_full;
      t.t_a = dv / a - ramp_full;
    } else if (dv >= 2.0 * j * td * td) {
      // Peak acceleration j̄ (t_d + t_j) < ā: Δv = j̄ (t_d + t_j)(2 t_d + t_j), solved for t_j.
      t.t_d = td;
      t.t_j = std::max(0.0, (-3.0 * td + std::sqrt(td * td + 4.0 * dv / j)) / 2.0);
    } else {
      // Neither bound reached: Δv = 2 d̄ t_d³.
      t.t_d = std::cbrt(dv / (2.0 * s));
    }
  } else {
    // The acceleration bound is reached by a pure snap pulse: ā = d̄ t_d², peak jerk < j̄.
    const double td = std::sqrt(a / s);
    if (dv >= 2.0 * a * td) {
      t.t_d = td;
      t.t_a = dv / a - 2.0 * td;
    } else {
      t.t_d = std::cbrt(dv / (2.0 * s));
    }
  }
  return t;
}

void StopProfile::add_segment(double snap, double duration) noexcept {
  if (!(duration > 0.0) || count_ >= kMaxSegments) return;
  const SetpointSample from = count_ == 0 ? start_ : rest_;
  begin_[count_] = duration_;
  length_[count_] = duration;
  snap_[count_] = snap;
  state_[count_] = from;
  rest_ = advance(from, snap, duration);
  duration_ += duration;
  ++count_;
}

StopProfile StopProfile::plan(const SetpointSample& state, const MotionBounds& b) noexcept {
  StopProfile p;
  p.start_ = state;
  p.start_.snap = 0.0;
  p.rest_ = p.start_;
  const bool finite = std::isfinite(state.position) && std::isfinite(state.velocity) &&
                      std::isfinite(state.acceleration) && std::isfinite(state.jerk);
  if (!finite || !usable(b)) {
    p.rest_ = SetpointSample{std::isfinite(state.position) ? state.position : 0.0};
    p.start_ = p.rest_;
    return p;
  }
  const double s = b.snap;
  const double jmax = b.jerk;
  // Phase A, only for a jerk beyond j̄ (not a state the planner makes): jerk to zero first.
  if (std::fabs(state.jerk) > jmax)
    p.add_segment(-sign_of(state.jerk) * s, std::fabs(state.jerk) / s);
  // Phase B1: acceleration and jerk to zero together, time-optimally for |snap| <= d̄ and
  // |jerk| <= j̄. Stopping the jerk at once would leave a_stop = a + j|j|/(2 d̄); the jerk
  // is driven toward σ j_p with σ = −sign(a_stop), held at j̄ if the peak would exceed it, and
  // brought back to zero exactly as the acceleration reaches zero. Over a constant-snap
  // segment Δa = (j_end² − j_start²)/(2 snap), which gives j_p and the plateau below.
  const double a1 = p.rest_.acceleration;
  const double j1 = p.rest_.jerk;
  const double a_stop = a1 + j1 * std::fabs(j1) / (2.0 * s);
  if (a_stop == 0.0) {
    p.add_segment(-sign_of(j1) * s, std::fabs(j1) / s);
  } else {
    const double sigma = -sign_of(a_stop);
    double peak = std::sqrt(std::max(0.0, (j1 * j1 - 2.0 * sigma * a1 * s) / 2.0));
    double plateau = 0.0;
    if (peak > jmax) {
      peak = jmax;
      plateau = std::max(0.0, (-sigma * a1 - (2.0 * jmax * jmax - j1 * j1) / (2.0 * s)) / jmax);
    }
    p.add_segment(sigma * s, std::max(0.0, (peak - sigma * j1) / s));
    p.add_segment(0.0, plateau);
    p.add_segment(-sigma * s, peak / s);
  }
  // Phase B2: velocity to zero, the deceleration phase of a point-to-point move.
  const double v2 = p.rest_.velocity;
  const double d = sign_of(v2);
  const VelocityChangeTiming t = plan_velocity_change(v2, b);
  p.add_segment(-d * s, t.t_d);
  p.add_segment(0.0, t.t_j);
  p.add_segment(d * s, t.t_d);
  p.add_segment(0.0, t.t_a);
  p.add_segment(d * s, t.t_d);
  p.add_segment(0.0, t.t_j);
  p.add_segment(-d * s, t.t_d);
  // At rest: what is left of v, a, j is rounding (a few ulps of the values they came from).
  p.rest_ = SetpointSample{p.rest_.position};
  return p;
}

SetpointSample StopProfile::sample(double t) const noexcept {
  if (count_ == 0 || !(t < duration_)) return rest_;
  if (t <= 0.0)
    return SetpointSample{start_.position, start_.velocity, start_.acceleration, start_.jerk,
                          count_ > 0 ? snap_[0] : 0.0};
  int k = count_ - 1;
  while (k > 0 && t < begin_[k]) --k;
  return advance(state_[k], snap_[k], t - begin_[k]);
}

}  // namespace stagectl
