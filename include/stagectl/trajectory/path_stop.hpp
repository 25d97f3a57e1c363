#pragma once
// The controlled (category 1) stop of a coordinated motion along its straight line: all axes
// decelerate together and stay on the line. StopProfile is homogeneous: scaling a state and the
// bounds by c > 0 scales its whole profile by c (every phase duration is a ratio of like
// powers), and a sign flip mirrors it. So the stop of axis i is the stop along the path
// coordinate, planned from the path state with the path stop bounds min_i b_i/|c_i|
// (path_bounds), scaled by c_i: axis i's |v|, |a|, |j|, |snap| stay within its own b_i, and all
// axes come to rest in the same instant. docs/stop-profile.md, "Along a path".
// Pure: planning allocates nothing and never throws; sampling is real-time safe.

#include <cstddef>
#include <optional>
#include <span>

#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/setpoint.hpp"
#include "stagectl/trajectory/stop_profile.hpp"

namespace stagectl {

class PathStop {
 public:
  PathStop() = default;
  // Plans the stop from `state` with each axis's stop bounds (one per axis of the line; a held
  // axis's bounds do not matter). A line without a moving axis, unusable bounds or a
  // non-finite state give an empty stop that rests where the state is.
  static PathStop plan(const PathState& state, std::span<const MotionBounds> axis_bounds) noexcept;

  std::size_t axis_count() const noexcept { return line_.axis_count; }
  double duration() const noexcept { return along_.duration(); }
  // Axis `axis`'s set-point t since the stop began: origin + c·(the path stop), derivatives
  // c times the path's; rest after duration().
  SetpointSample sample(std::size_t axis, double t) const noexcept;
  double rest_position(std::size_t axis) const noexcept;
  // The stop along the path coordinate and the path stop bounds it was planned with.
  const StopProfile& along() const noexcept { return along_; }
  const MotionBounds& path_bounds() const noexcept { return bounds_; }

 private:
  PathLine line_;
  StopProfile along_;
  MotionBounds bounds_{};
};

// The path state of per-axis set-point states that move along one straight line (as the
// set-points of a coordinated move do): the direction from the velocities (else the
// accelerations, else the jerks), the path derivatives their projections on it, and the line
// through the axes' positions with s = c·position there. For one axis the line's cosine is
// exactly ±1 and its origin exactly 0, so PathStop gives bit for bit StopProfile::plan of that
// axis's state. nullopt when the states are not collinear to `tolerance` (relative to each
// derivative's norm) or not finite, or there are more than kMaxAxes; every axis at rest gives a
// state with velocity, acceleration and jerk 0 (its stop is empty). Allocates nothing.
std::optional<PathState> path_state_of(std::span<const SetpointSample> axis_states,
                                       double tolerance = 1e-9) noexcept;

}  // namespace stagectl
