#include "stagectl/trajectory/machine_profile.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

namespace stagectl {

namespace {

[[noreturn]] void fail(const std::string& what) {
  throw std::invalid_argument("machine profile: " + what);
}

void check_spec(const MachineProfileSpec& spec, std::size_t axes) {
  if (spec.start.size() != axes) {
    fail("start has " + std::to_string(spec.start.size()) + " positions for " +
         std::to_string(axes) + " axes");
  }
  if (axes > kMaxAxes) {
    fail(std::to_string(axes) + " axes, at most " + std::to_string(kMaxAxes));
  }
  if (spec.repeat < 1) fail("repeat must be >= 1, got " + std::to_string(spec.repeat));
  if (!std::isfinite(spec.initial_dwell) || spec.initial_dwell < 0.0) {
    fail("initial_dwell must be finite and >= 0");
  }
  for (std::size_t i = 0; i < axes; ++i) {
    if (!std::isfinite(spec.start[i])) fail("start[" + std::to_string(i) + "] must be finite");
  }
  for (std::size_t k = 0; k < spec.moves.size(); ++k) {
    const CoordinatedMoveCommand& cmd = spec.moves[k];
    const std::string where = "moves[" + std::to_string(k) + "]";
    if (cmd.target.size() != axes) {
      fail(where + ".to has " + std::to_string(cmd.target.size()) + " entries for " +
           std::to_string(axes) + " axes");
    }
    if (!cmd.bounds.empty() && cmd.bounds.size() != axes) {
      fail(where + ".bounds has " + std::to_string(cmd.bounds.size()) + " entries for " +
           std::to_string(axes) + " axes");
    }
    for (const std::optional<double>& t : cmd.target) {
      if (t && !std::isfinite(*t)) fail(where + ".to must be finite");
    }
    if (!std::isfinite(cmd.dwell) || cmd.dwell < 0.0) {
      fail(where + ".dwell must be finite and >= 0");
    }
  }
}

}  // namespace

MachineProfileSpec machine_profile_of(const ProfileSpec& spec) {
  MachineProfileSpec out;
  out.start = {spec.start_position};
  out.initial_dwell = spec.initial_dwell;
  out.repeat = 1;  // expand_profile has repeated the list already
  for (const MoveCommand& cmd : expand_profile(spec)) {
    CoordinatedMoveCommand c;
    c.target = {cmd.target};
    c.dwell = cmd.dwell;
    if (cmd.bounds) c.bounds = {cmd.bounds};
    out.moves.push_back(std::move(c));
  }
  return out;
}

MachineSchedule::MachineSchedule(const MachineProfileSpec& spec,
                                 std::span<const MotionBounds> default_bounds)
    : start_(spec.start) {
  const std::size_t n = default_bounds.size();
  check_spec(spec, n);
  std::vector<double> position = spec.start;
  std::vector<double> target(n);
  std::vector<MotionBounds> bounds(n);
  std::vector<std::vector<ScheduledMove>> axis_moves(n);
  moves_.reserve(spec.moves.size() * static_cast<std::size_t>(spec.repeat));
  double t = spec.initial_dwell;
  for (int r = 0; r < spec.repeat; ++r) {
    for (const CoordinatedMoveCommand& cmd : spec.moves) {
      for (std::size_t i = 0; i < n; ++i) {
        target[i] = cmd.target[i].value_or(position[i]);  // an axis not named holds
        bounds[i] =
            cmd.bounds.empty() ? default_bounds[i] : cmd.bounds[i].value_or(default_bounds[i]);
      }
      ScheduledPath sp;
      sp.start_time = t;
      sp.move = CoordinatedMove::plan(position, target, bounds);
      sp.dwell = cmd.dwell;
      for (std::size_t i = 0; i < n; ++i) {
        ScheduledMove sm;
        sm.start_time = t;
        sm.move = sp.move.axis_move(i);
        sm.dwell = cmd.dwell;
        axis_moves[i].push_back(sm);
        // Chain from end(), as SetpointSchedule does: continuous where start + (target −
        // start) rounds differently from target.
        position[i] = sm.move.end();
      }
      // The arithmetic of SetpointSchedule(ProfileSpec), so that one axis times alike.
      t += sp.move.duration() + sp.dwell;
      moves_.push_back(sp);
    }
  }
  duration_ = t;
  axes_.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    axes_.emplace_back(spec.start[i], std::move(axis_moves[i]), duration_);
  }
}

}  // namespace stagectl
