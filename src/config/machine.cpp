#include "stagectl/config/machine.hpp"

#include <array>
#include <limits>
#include <stdexcept>

#include "stagectl/config/machine_schema.hpp"

namespace stagectl {

namespace {

struct Placement {
  std::string_view path;
  Place place;
};

// Where the keys of a single-axis file go in a machine file (docs/machine.md). A key not
// under any entry stays at the top level. axis_members and drive_members name the same.
constexpr std::array<Placement, 13> kPlacements = {{
    {"trajectory", Place::kAxis},
    {"feedback", Place::kAxis},
    {"feedforward", Place::kAxis},
    {"learning", Place::kAxis},
    {"learning.thread", Place::kMachine},
    {"learning.save_interval_s", Place::kMachine},
    {"limits", Place::kAxis},
    {"safety.following_error_limit", Place::kAxis},
    {"safety.following_error_warning", Place::kAxis},
    {"can", Place::kDrive},
    {"encoder", Place::kDrive},
    {"actuator", Place::kDrive},
    {"drive", Place::kDrive},
}};

// `path` is `above` or a key below it.
bool at_or_below(std::string_view path, std::string_view above) {
  return path.size() >= above.size() && path.substr(0, above.size()) == above &&
         (path.size() == above.size() || path[above.size()] == '.');
}

}  // namespace

std::string_view place_name(Place place) {
  switch (place) {
    case Place::kMachine:
      return "the top level";
    case Place::kAxis:
      return "axes[i]";
    case Place::kDrive:
      return "drives[i]";
  }
  return "?";
}

Place place_of(std::string_view path) {
  Place place = Place::kMachine;
  std::size_t longest = 0;
  for (const Placement& p : kPlacements) {
    if (p.path.size() > longest && at_or_below(path, p.path)) {
      longest = p.path.size();
      place = p.place;
    }
  }
  return place;
}

std::string machine_key_path(std::string_view path, std::size_t axis) {
  // Built by appending only: a literal prepended to a temporary string ("[" + to_string(i))
  // trips GCC 12's bogus -Wrestrict at -O3.
  auto in = [&](std::string_view list, std::string_view rest) {
    std::string out(list);
    out.append("[").append(std::to_string(axis)).append("]").append(rest);
    return out;
  };
  if (path == kDriveKeys.moved) return in("drives", ".node_id");
  switch (place_of(path)) {
    case Place::kAxis:
      return in("axes", ".").append(path);
    case Place::kDrive:
      return in("drives", ".").append(path);
    case Place::kMachine:
      break;
  }
  return std::string(path);
}

schema::Keep PlaceTest::section(std::string_view path) const {
  const Place here = place_of(path);
  bool below_differs = false;
  bool below_kept = false;
  for (const Placement& p : kPlacements) {
    if (p.path.size() > path.size() && at_or_below(p.path, path)) {
      below_differs = below_differs || p.place != here;
      below_kept = below_kept || p.place == keep;
    }
  }
  if (!moved.empty() && at_or_below(moved, path)) below_differs = true;
  if (here == keep && !below_differs) return schema::Keep::kAll;
  if (here == keep || below_kept) return schema::Keep::kSome;
  return schema::Keep::kNone;
}

ControllerConfig axis_config(const MachineConfig& machine, std::size_t axis) {
  if (axis >= machine.axes.size() || axis >= machine.drives.size()) {
    throw std::out_of_range("axis_config: no axis " + std::to_string(axis));
  }
  ControllerConfig config = machine.wide;
  const auto copy = [](auto& to, const auto& from) { to = from; };
  axis_members(config, machine.axes[axis].part, copy);
  drive_members(config, machine.drives[axis].part, copy);
  return config;
}

void store_axis_config(MachineConfig& machine, std::size_t axis, const ControllerConfig& config) {
  if (axis >= machine.axes.size() || axis >= machine.drives.size()) {
    throw std::out_of_range("store_axis_config: no axis " + std::to_string(axis));
  }
  // The machine-wide part is every axis's: what one axis's checks derived there (defaults
  // filled from its own keys) is the same for all, so the last one stored stands.
  ControllerConfig wide = config;
  const auto copy = [](auto& to, const auto& from) { to = from; };
  axis_members(wide, machine.wide, copy);
  drive_members(wide, machine.wide, copy);
  machine.wide = wide;
  axis_members(machine.axes[axis].part, config, copy);
  drive_members(machine.drives[axis].part, config, copy);
}

MachineConfig machine_of_one(const ControllerConfig& config) {
  MachineConfig machine;
  machine.source = config.source;
  machine.wide = config;
  machine.drives.push_back(DriveConfig{"x", config});
  machine.axes.push_back(AxisConfig{"x", config});
  return machine;
}

AxisMap machine_map(const MachineConfig& machine) {
  const std::size_t n = machine.axes.size();
  if (machine.map.drive_from_axis.empty()) return AxisMap::identity(n);
  return AxisMap::constant(n, machine.map.drive_from_axis);
}

std::size_t axis_index(const MachineConfig& machine, std::string_view name) {
  for (std::size_t i = 0; i < machine.axes.size(); ++i) {
    if (machine.axes[i].name == name) return i;
  }
  return std::numeric_limits<std::size_t>::max();
}

}  // namespace stagectl
