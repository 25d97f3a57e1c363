#include "stagectl/io/travel_check.hpp"

#include "stagectl/io/config_loader.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/travel.hpp"

namespace stagectl {

void check_profile_travel(const ControllerConfig& config, const SetpointSchedule& schedule,
                          const std::string& profile_source) {
  const TravelLimits limits{config.limits.position_min, config.limits.position_max};
  const auto violation = check_schedule_travel(schedule, config.trajectory, limits);
  if (!violation) return;
  using schema::num;
  // Six digits for a position (a target is start + distance, a few ulps off the written one),
  // unless they would print a limit itself.
  const auto position = [&](double x) {
    const std::string six = schema::approx(x);
    return six == num(limits.min) || six == num(limits.max) ? num(x) : six;
  };
  const std::string where = config.limits_location.empty()
                                ? (config.source.empty() ? std::string("<config>") : config.source)
                                : config.limits_location;
  const std::string outside =
      "outside limits.position [" + num(limits.min) + ", " + num(limits.max) + "] (" + where + ")";
  const TravelViolation& v = *violation;
  if (v.move_index < 0) {
    throw ConfigError(profile_source + ": the start position " + position(v.position) + " m is " +
                      outside);
  }
  const Move& move = schedule.moves()[static_cast<std::size_t>(v.move_index)].move;
  const std::string head = profile_source + ": move " + std::to_string(v.move_index) + " (to " +
                           position(move.end()) + " m): ";
  if (!v.stop_overshoot) throw ConfigError(head + "the target is " + outside);
  throw ConfigError(head + "a controlled stop begun " + schema::approx(v.time) +
                    " s into the move comes to rest at " + position(v.position) + " m, " + outside);
}

}  // namespace stagectl
