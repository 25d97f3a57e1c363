#include "stagectl/io/travel_check.hpp"

#include "stagectl/io/config_loader.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/travel.hpp"

namespace stagectl {

namespace {

using schema::num;

TravelLimits limits_of(const ControllerConfig& config) {
  return TravelLimits{config.limits.position_min, config.limits.position_max};
}

// Six digits for a position (a target is start + distance, a few ulps off the written one),
// unless they would print a limit itself.
std::string position_text(double x, const TravelLimits& limits) {
  const std::string six = schema::approx(x);
  return six == num(limits.min) || six == num(limits.max) ? num(x) : six;
}

// "outside limits.position [min, max] (where it is set)".
std::string outside_text(const ControllerConfig& config) {
  const TravelLimits limits = limits_of(config);
  const std::string where = config.limits_location.empty()
                                ? (config.source.empty() ? std::string("<config>") : config.source)
                                : config.limits_location;
  return "outside limits.position [" + num(limits.min) + ", " + num(limits.max) + "] (" + where +
         ")";
}

// The one wording of a violation, for one axis and for an axis of a machine. `head` leads the
// move's messages ("P: move 3 (to 0.6 m): ", plus "axis y: " on a machine); `start_subject`
// names the start ("the start position", "the start position of axis y"); `stop` says what
// kind of stop it is.
[[noreturn]] void throw_violation(const TravelViolation& v, const ControllerConfig& config,
                                  const std::string& profile_source,
                                  const std::string& start_subject, const std::string& head,
                                  const std::string& stop) {
  const TravelLimits limits = limits_of(config);
  const std::string outside = outside_text(config);
  if (v.move_index < 0) {
    throw ConfigError(profile_source + ": " + start_subject + " " +
                      position_text(v.position, limits) + " m is " + outside);
  }
  if (!v.stop_overshoot) throw ConfigError(head + "the target is " + outside);
  throw ConfigError(head + stop + " begun " + schema::approx(v.time) +
                    " s into the move comes to rest at " + position_text(v.position, limits) +
                    " m, " + outside);
}

}  // namespace

void check_profile_travel(const ControllerConfig& config, const SetpointSchedule& schedule,
                          const std::string& profile_source) {
  const TravelLimits limits = limits_of(config);
  const auto violation = check_schedule_travel(schedule, config.trajectory, limits);
  if (!violation) return;
  const TravelViolation& v = *violation;
  std::string head;
  if (v.move_index >= 0) {
    const Move& move = schedule.moves()[static_cast<std::size_t>(v.move_index)].move;
    head = profile_source + ": move " + std::to_string(v.move_index) + " (to " +
           position_text(move.end(), limits) + " m): ";
  }
  throw_violation(v, config, profile_source, "the start position", head, "a controlled stop");
}

void check_machine_profile_travel(std::span<const ControllerConfig> axis_configs,
                                  const std::vector<std::string>& axis_names,
                                  const MachineSchedule& schedule,
                                  const std::string& profile_source) {
  const std::size_t n = schedule.axis_count();
  if (axis_configs.size() != n || axis_names.size() != n) {
    throw ConfigError(profile_source + ": a profile of " + std::to_string(n) +
                      " axes for a machine of " + std::to_string(axis_configs.size()) + " axes (" +
                      std::to_string(axis_names.size()) + " names)");
  }
  std::vector<MotionBounds> stop_bounds;
  std::vector<TravelLimits> limits;
  for (const ControllerConfig& c : axis_configs) {
    stop_bounds.push_back(c.trajectory);
    limits.push_back(limits_of(c));
  }
  const auto violation = check_machine_schedule_travel(schedule, stop_bounds, limits);
  if (!violation) return;
  const std::size_t axis = violation->axis;
  const TravelViolation& v = violation->violation;
  const std::string& name = axis_names[axis];
  std::string head;
  if (v.move_index >= 0) {
    const CoordinatedMove& move = schedule.moves()[static_cast<std::size_t>(v.move_index)].move;
    std::string to;
    for (std::size_t i = 0; i < n; ++i) {
      if (move.cosine(i) == 0.0 && i != axis) continue;  // a held axis, unless it is the one
      to +=
          (to.empty() ? "" : ", ") + axis_names[i] + "=" + position_text(move.target(i), limits[i]);
    }
    head = profile_source + ": move " + std::to_string(v.move_index) + " (to " + to + " m): axis " +
           name + ": ";
  }
  throw_violation(v, axis_configs[axis], profile_source, "the start position of axis " + name, head,
                  "a controlled stop along the path");
}

}  // namespace stagectl
