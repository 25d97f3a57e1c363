#include "stagectl/trajectory/path_stop.hpp"

#include <cmath>

namespace stagectl {

namespace {

bool finite(const SetpointSample& s) noexcept {
  return std::isfinite(s.position) && std::isfinite(s.velocity) && std::isfinite(s.acceleration) &&
         std::isfinite(s.jerk);
}

}  // namespace

PathStop PathStop::plan(const PathState& state,
                        std::span<const MotionBounds> axis_bounds) noexcept {
  PathStop p;
  p.line_ = state.line;
  const std::size_t n = state.line.axis_count <= kMaxAxes ? state.line.axis_count : 0;
  p.line_.axis_count = n;
  bool moving = false;
  for (std::size_t i = 0; i < n; ++i) moving = moving || state.line.cosine[i] != 0.0;
  if (!moving || axis_bounds.size() < n) {
    // Nothing moves along a line (or the bounds are missing): rest where the state is.
    p.along_ = StopProfile::plan(SetpointSample{state.along.position}, MotionBounds{});
    return p;
  }
  p.bounds_ =
      bounds_along_path(std::span<const double>(state.line.cosine.data(), n), axis_bounds.first(n));
  // StopProfile::plan refuses unusable bounds or a non-finite state with an empty stop itself.
  p.along_ = StopProfile::plan(state.along, p.bounds_);
  return p;
}

SetpointSample PathStop::sample(std::size_t axis, double t) const noexcept {
  if (axis >= line_.axis_count) return SetpointSample{};
  const SetpointSample s = along_.sample(t);
  const double c = line_.cosine[axis];
  return SetpointSample{line_.origin[axis] + c * s.position, c * s.velocity, c * s.acceleration,
                        c * s.jerk, c * s.snap};
}

double PathStop::rest_position(std::size_t axis) const noexcept {
  if (axis >= line_.axis_count) return 0.0;
  return line_.origin[axis] + line_.cosine[axis] * along_.rest_position();
}

std::optional<PathState> path_state_of(std::span<const SetpointSample> axis_states,
                                       double tolerance) noexcept {
  const std::size_t n = axis_states.size();
  if (n > kMaxAxes) return std::nullopt;
  for (const SetpointSample& s : axis_states) {
    if (!finite(s)) return std::nullopt;
  }
  PathState out;
  out.line.axis_count = n;
  // The direction: the first of velocity, acceleration, jerk that is not zero on every axis.
  const auto component = [&](std::size_t i, int k) {
    const SetpointSample& s = axis_states[i];
    return k == 0 ? s.velocity : (k == 1 ? s.acceleration : s.jerk);
  };
  // Norms scaled by the largest entry, as CoordinatedMove::plan's length: exact for one axis.
  const auto norm = [&](int k) {
    double largest = 0.0;
    for (std::size_t i = 0; i < n; ++i) largest = std::fmax(largest, std::abs(component(i, k)));
    if (largest == 0.0) return 0.0;
    double sum = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      const double r = component(i, k) / largest;
      sum += r * r;
    }
    return largest * std::sqrt(sum);
  };
  int direction_from = -1;
  double direction_norm = 0.0;
  for (int k = 0; k < 3 && direction_from < 0; ++k) {
    direction_norm = norm(k);
    if (direction_norm > 0.0) direction_from = k;
  }
  if (direction_from < 0) {
    // At rest: no line to stop along; the stop is empty and rests at the positions.
    for (std::size_t i = 0; i < n; ++i) out.line.origin[i] = axis_states[i].position;
    return out;
  }
  for (std::size_t i = 0; i < n; ++i) {
    out.line.cosine[i] = component(i, direction_from) / direction_norm;
  }
  // Projections on the direction; the line passes through the positions, where s = c·p.
  double s = 0.0, v = 0.0, a = 0.0, j = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double c = out.line.cosine[i];
    s += c * axis_states[i].position;
    v += c * axis_states[i].velocity;
    a += c * axis_states[i].acceleration;
    j += c * axis_states[i].jerk;
  }
  // Collinear: each derivative is its projection times the direction, to tolerance.
  const double along[3] = {v, a, j};
  for (int k = 0; k < 3; ++k) {
    const double scale = norm(k);
    for (std::size_t i = 0; i < n; ++i) {
      const double off = component(i, k) - out.line.cosine[i] * along[k];
      if (std::abs(off) > tolerance * scale) return std::nullopt;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    out.line.origin[i] = axis_states[i].position - out.line.cosine[i] * s;
  }
  out.along = SetpointSample{s, v, a, j, 0.0};
  return out;
}

}  // namespace stagectl
