#pragma once
// A machine profile: coordinated straight-line moves of several axes with dwell, repeated; it
// plans into one SetpointSchedule per axis whose moves share their start times and durations
// (stagectl/trajectory/path.hpp). A one-axis machine profile gives exactly the schedule of the
// single-axis ProfileSpec it came from. Built at configuration time; the schedules' sampling is
// real-time safe.

#include <optional>
#include <span>
#include <vector>

#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

struct CoordinatedMoveCommand {
  // Absolute target per axis [m], in the machine's axis order; nullopt: the axis holds.
  std::vector<std::optional<double>> target;
  double dwell = 0.0;  // rest after the move [s]
  // Per-axis override of that axis's trajectory bounds for this move (all four, as
  // MoveCommand::bounds); empty, or one entry per axis with nullopt for the axis's default.
  std::vector<std::optional<MotionBounds>> bounds;
};

struct MachineProfileSpec {
  std::vector<double> start;  // per axis [m]: the position before the first move
  std::vector<CoordinatedMoveCommand> moves;
  int repeat = 1;              // times the list of moves is played, as ProfileSpec::repeat
  double initial_dwell = 0.0;  // rest before the first move [s]
};

// The one-axis machine profile of a single-axis profile (random and repeat expanded by
// expand_profile, so its repeat is 1). Throws std::invalid_argument as expand_profile does.
MachineProfileSpec machine_profile_of(const ProfileSpec& spec);

struct ScheduledPath {
  double start_time = 0.0;  // [s] since the profile began
  CoordinatedMove move;
  double dwell = 0.0;
};

// The timed coordinated schedule. Move k starts where move k-1 ended, for every axis (its
// end(), as SetpointSchedule chains), at start_time = initial_dwell + Σ_{j<k} (duration_j +
// dwell_j), the arithmetic of SetpointSchedule.
class MachineSchedule {
 public:
  MachineSchedule() = default;
  // default_bounds: each axis's trajectory bounds, in the machine's axis order. Throws
  // std::invalid_argument for an invalid spec (sizes that do not match the axes, repeat < 1,
  // non-finite values, negative dwell) or bounds (CoordinatedMove::plan).
  MachineSchedule(const MachineProfileSpec& spec, std::span<const MotionBounds> default_bounds);

  std::size_t axis_count() const { return start_.size(); }
  const std::vector<double>& start() const { return start_; }
  const std::vector<ScheduledPath>& moves() const { return moves_; }
  double duration() const { return duration_; }
  // One schedule per axis: axis i's moves are moves()[k].move.axis_move(i) at the same start
  // times, so every axis is moving (moving_at) in exactly the same samples.
  const std::vector<SetpointSchedule>& axes() const { return axes_; }

 private:
  std::vector<double> start_;
  std::vector<ScheduledPath> moves_;
  std::vector<SetpointSchedule> axes_;
  double duration_ = 0.0;
};

}  // namespace stagectl
