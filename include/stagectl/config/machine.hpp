#pragma once
// A machine: drives (nodes on the bus), logical axes, and the map between them
// (docs/machine.md). The YAML loader (stagectl/io/config_loader.hpp, load_machine_config)
// fills it once at start-up. Each axis is closed by today's single-axis session, on the view
// axis_config gives of it: a ControllerConfig made of the machine-wide sections, the axis's
// own sections and its drive's. A single-axis file is a machine of one (machine_of_one).

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/kinematics/axis_map.hpp"

namespace stagectl {

// Where a key of a single-axis file is in a machine file.
enum class Place : std::uint8_t {
  kMachine,  // the top level, for every axis (the loop, the bus-level safety, start, stop, ...)
  kAxis,     // axes[i]: trajectory, feedback, feedforward, learning, limits, following error
  kDrive,    // drives[i]: can, encoder, actuator, drive
};
std::string_view place_name(Place place);  // "the top level", "axes[i]", "drives[i]"

// The place of a key path of a single-axis file ("feedback.pid.kp", "learning.thread"): the
// longest entry of the placement table that is the path or a section above it; kMachine when
// none is.
Place place_of(std::string_view path);
// Where a key path of a single-axis file is in a machine file, for axis `axis` (and its drive):
// "feedback.kp" → "axes[1].feedback.kp", "can.node_id" → "drives[1].node_id", "loop.rate_hz"
// stays.
std::string machine_key_path(std::string_view path, std::size_t axis);

// The members that the placement table puts on an axis and on a drive, as pairs of the same
// member of two configs: f(to.member, from.member). axis_config and its inverse copy through
// these; test_machine_config checks them against the placement table.
template <class To, class From, class F>
void axis_members(To& to, From& from, F&& f) {
  f(to.trajectory, from.trajectory);
  f(to.feedback, from.feedback);
  f(to.feedforward, from.feedforward);
  f(to.learning, from.learning);
  f(to.limits, from.limits);
  f(to.safety.following_error_limit, from.safety.following_error_limit);
  f(to.safety.following_error_warning, from.safety.following_error_warning);
}
template <class To, class From, class F>
void drive_members(To& to, From& from, F&& f) {
  f(to.can, from.can);
  f(to.encoder, from.encoder);
  f(to.actuator, from.actuator);
  f(to.drive, from.drive);
}

// A drive: its name and the per-drive sections (its node id is can.node_id, written at
// drives[i].node_id). Only the kDrive members of `part` are used.
struct DriveConfig {
  std::string name;
  ControllerConfig part;
};

// A logical axis: its name and the per-axis sections. Only the kAxis members of `part` are
// used.
struct AxisConfig {
  std::string name;
  ControllerConfig part;
};

// map: drive positions from axis positions, p = T q. Empty: the identity (drive i is axis i).
struct MapSpec {
  std::vector<double> drive_from_axis;  // row-major n × n: drive rows, axis columns
};

struct MachineConfig {
  std::string source;  // the file it was loaded from
  // The machine-wide sections; its kAxis and kDrive members are not used.
  ControllerConfig wide;
  std::vector<DriveConfig> drives;
  std::vector<AxisConfig> axes;
  MapSpec map;
  // The machine shape was written (drives:, axes:); false for a single-axis file.
  bool machine_file = false;
};

// The per-axis view: the machine-wide sections, axis `axis`'s own and those of the drive the
// map ties to it (drive `axis`: T's rows and columns are numbered alike). A machine of one
// gives back exactly the ControllerConfig it was made of.
ControllerConfig axis_config(const MachineConfig& machine, std::size_t axis);
// The inverse for axis `axis`: its kAxis members into axes[axis], its kDrive members into the
// drive tied to it, the rest into the machine-wide part.
void store_axis_config(MachineConfig& machine, std::size_t axis, const ControllerConfig& config);

// A single-axis config as a machine of one drive and one axis (named "x"), the identity map.
MachineConfig machine_of_one(const ControllerConfig& config);

// The map of the machine's spec (identity when none is given). Throws std::invalid_argument
// as AxisMap::constant does.
AxisMap machine_map(const MachineConfig& machine);

// The axis named `name`; SIZE_MAX when none is.
std::size_t axis_index(const MachineConfig& machine, std::string_view name);

}  // namespace stagectl
