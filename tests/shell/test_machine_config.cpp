// The machine file (docs/machine.md): drives, axes and the map, read through the single-axis
// file's schema. A single-axis file is a machine of one whose axis view is the file's config;
// misplaced keys, bad maps and bad names are refused at their line and column.

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "stagectl/config/machine.hpp"
#include "stagectl/config/machine_schema.hpp"
#include "stagectl/io/config_json.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/machine_loader.hpp"

namespace stagectl {
namespace {

const std::string kRoot = STAGECTL_SOURCE_DIR;

std::string error_of(const std::string& text) {
  try {
    parse_machine_config(text, "m.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

// One axis's sections (three-body values), indented for an axes[] item.
const std::string kAxis = R"(
    trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
    feedback:
      pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}
      lowpass: {frequency_hz: 250, damping: 0.5}
      force_limit: 500
    feedforward: {mass: 4.08}
)";

std::string two_axes(const std::string& top, const std::string& map = "") {
  return "loop: {rate_hz: 10000}\n" + top +
         "drives:\n"
         "  - {name: x, node_id: 1, can: {interface: vcan0, tx_interface: vcan1}}\n"
         "  - {name: y, node_id: 2, can: {interface: vcan2, tx_interface: vcan3}}\n"
         "axes:\n"
         "  - name: x" +
         kAxis + "  - name: y" + kAxis + map;
}

TEST(MachineConfig, SingleAxisFileIsAMachineOfOneWithTheSameConfig) {
  const std::string path = kRoot + "/config/three-body.yaml";
  const ControllerConfig single = load_controller_config(path);
  const MachineConfig machine = load_machine_config(path);
  ASSERT_EQ(machine.axes.size(), 1u);
  ASSERT_EQ(machine.drives.size(), 1u);
  EXPECT_FALSE(machine.machine_file);
  const ControllerConfig view = axis_config(machine, 0);
  EXPECT_EQ(config_to_json(view), config_to_json(single));
  EXPECT_EQ(view.feedback_location, single.feedback_location);
  EXPECT_EQ(view.limits_location, single.limits_location);
  EXPECT_EQ(machine_map(machine).kind().name, "identity");
}

TEST(MachineConfig, XyTableAxesAreTheThreeBodyConfig) {
  const ControllerConfig single = load_controller_config(kRoot + "/config/three-body.yaml");
  const MachineConfig machine = load_machine_config(kRoot + "/config/machine/xy-table.yaml");
  ASSERT_EQ(machine.axes.size(), 2u);
  EXPECT_TRUE(machine.machine_file);
  EXPECT_EQ(machine.axes[0].name, "x");
  EXPECT_EQ(machine.axes[1].name, "y");
  for (std::size_t i = 0; i < 2; ++i) {
    const ControllerConfig c = axis_config(machine, i);
    EXPECT_EQ(config_to_json(c)["feedback"], config_to_json(single)["feedback"]) << i;
    EXPECT_EQ(config_to_json(c)["feedforward"], config_to_json(single)["feedforward"]) << i;
    EXPECT_EQ(config_to_json(c)["learning"], config_to_json(single)["learning"]) << i;
    EXPECT_EQ(c.start.enable, StartParams::Enable::kOnStart);
    EXPECT_EQ(c.can.node_id, static_cast<int>(i) + 1);
  }
  EXPECT_EQ(axis_config(machine, 1).can.interface, "vcan2");
}

TEST(MachineConfig, PlacementTableMatchesTheMembersItCopies) {
  // A value written at each axis's and drive's keys arrives in that axis's view only.
  const MachineConfig m =
      parse_machine_config(two_axes("", "map: {drive_from_axis: [[1, 0], [0, 1]]}\n"));
  MachineConfig changed = m;
  changed.axes[1].part.feedback.force_limit = 123.0;
  changed.axes[1].part.safety.following_error_limit = 2e-3;
  changed.drives[1].part.encoder.counts_per_meter = 5e9;
  changed.wide.stop.hold_s = 0.25;
  EXPECT_EQ(axis_config(changed, 1).feedback.force_limit, 123.0);
  EXPECT_EQ(axis_config(changed, 0).feedback.force_limit, 500.0);
  EXPECT_EQ(axis_config(changed, 1).safety.following_error_limit, 2e-3);
  EXPECT_EQ(axis_config(changed, 1).encoder.counts_per_meter, 5e9);
  EXPECT_EQ(axis_config(changed, 0).stop.hold_s, 0.25);
  EXPECT_EQ(axis_config(changed, 1).stop.hold_s, 0.25);
  EXPECT_EQ(place_of("feedback.pid.kp"), Place::kAxis);
  EXPECT_EQ(place_of("learning.thread.priority"), Place::kMachine);
  EXPECT_EQ(place_of("safety.following_error_warning"), Place::kAxis);
  EXPECT_EQ(place_of("safety.encoder_timeout_cycles"), Place::kMachine);
  EXPECT_EQ(place_of("encoder"), Place::kDrive);
  EXPECT_EQ(machine_key_path("can.node_id", 1), "drives[1].node_id");
  EXPECT_EQ(machine_key_path("learning.horizon", 0), "axes[0].learning.horizon");
  EXPECT_EQ(machine_key_path("learning.thread.priority", 0), "learning.thread.priority");
}

TEST(MachineConfig, SplitSectionsGoWhereTheyBelong) {
  const MachineConfig m =
      parse_machine_config(two_axes("learning: {save_interval_s: 5, thread: {priority: 3}}\n"
                                    "safety: {encoder_timeout_cycles: 4}\n"));
  const ControllerConfig c = axis_config(m, 1);
  EXPECT_EQ(c.learning_state.save_interval_s, 5.0);
  EXPECT_EQ(c.learning_thread.priority, 3);
  EXPECT_EQ(c.safety.encoder_timeout_cycles, 4);
}

TEST(MachineConfig, PerAxisKeyAtTheTopSaysWhereItBelongs) {
  const std::string e = error_of(two_axes("feedback: {force_limit: 3}\n"));
  EXPECT_NE(e.find("m.yaml:2:1: feedback: belongs in axes[i] in a machine config"),
            std::string::npos)
      << e;
  const std::string s = error_of(two_axes("safety: {following_error_limit: 1.0e-3}\n"));
  EXPECT_NE(s.find("m.yaml:2:10: safety.following_error_limit: belongs in axes[i].safety"),
            std::string::npos)
      << s;
  const std::string d = error_of(two_axes("encoder: {counts_per_meter: 1.0e10}\n"));
  EXPECT_NE(d.find("encoder: belongs in drives[i] in a machine config"), std::string::npos) << d;
}

TEST(MachineConfig, MisplacedKeysInsideAxesAndDrives) {
  std::string text = two_axes("");
  text.replace(text.find("  - name: y"), 11, "  - name: y\n    loop: {rate_hz: 1000}");
  EXPECT_NE(error_of(text).find("axes[1].loop: belongs in the top level"), std::string::npos)
      << error_of(text);
  std::string node = two_axes("");
  node.replace(node.find("can: {interface: vcan2"), 22, "can: {node_id: 3, interface: vcan2");
  EXPECT_NE(error_of(node).find("drives[1].can.node_id: belongs in drives[i].node_id"),
            std::string::npos)
      << error_of(node);
  std::string thread = two_axes("");
  thread.replace(thread.find("  - name: y"), 11,
                 "  - name: y\n    learning: {thread: {priority: 1}}");
  EXPECT_NE(error_of(thread).find("axes[1].learning.thread: belongs in the top level's learning"),
            std::string::npos)
      << error_of(thread);
}

TEST(MachineConfig, MapMustBeSquareFiniteAndWellConditioned) {
  EXPECT_NE(error_of(two_axes("", "map: {drive_from_axis: [[1, 0], [0]]}\n"))
                .find("map.drive_from_axis[1]: must have 2 entries: the map is square"),
            std::string::npos);
  const std::string three =
      error_of(two_axes("", "map: {drive_from_axis: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n"));
  EXPECT_NE(three.find("map.drive_from_axis: must be 2x2 (2 drives, 2 axes), got 3x3"),
            std::string::npos)
      << three;
  const std::string singular = error_of(two_axes("", "map: {drive_from_axis: [[1, 1], [1, 1]]}\n"));
  EXPECT_NE(singular.find("map.drive_from_axis: must be invertible and well conditioned"),
            std::string::npos)
      << singular;
  EXPECT_NE(singular.find("a singular matrix"), std::string::npos) << singular;
  const std::string poor =
      error_of(two_axes("", "map: {drive_from_axis: [[1, 1], [1, 1.0000000001]]}\n"));
  EXPECT_NE(poor.find("condition number"), std::string::npos) << poor;
  EXPECT_NE(poor.find("got 4"), std::string::npos) << poor;  // ~4e10
  const std::string nan = error_of(two_axes("", "map: {drive_from_axis: [[1, .nan], [0, 1]]}\n"));
  EXPECT_NE(nan.find("map.drive_from_axis[0][1]: must be a finite number"), std::string::npos)
      << nan;
  const std::string beam =
      error_of(two_axes("", "map: {drive_from_axis: [[1, 0.5], [1, -0.5]]}\n"));
  EXPECT_EQ(beam, "(no error)");
}

TEST(MachineConfig, DrivesAndAxesAgreeAndNamesAreUniqueWords) {
  std::string three = two_axes("");
  three.replace(three.find("axes:"), 5,
                "  - {name: z, node_id: 3, can: {interface: vcan4, tx_interface: vcan5}}\naxes:");
  EXPECT_NE(error_of(three).find("drives: must list as many drives as axes (the map is square): 2 "
                                 "axes, 3 drives"),
            std::string::npos)
      << error_of(three);
  std::string dup = two_axes("");
  dup.replace(dup.find("  - name: y"), 11, "  - name: x");
  EXPECT_NE(error_of(dup).find("axes[1].name: 'x' is the name of axes[0] too"), std::string::npos)
      << error_of(dup);
  std::string bad = two_axes("");
  bad.replace(bad.find("{name: y"), 8, "{name: Y2");
  EXPECT_NE(error_of(bad).find("drives[1].name: must be a name of the form [a-z][a-z0-9_]*"),
            std::string::npos)
      << error_of(bad);
}

TEST(MachineConfig, AxisChecksBlameTheMachineFilesKeys) {
  std::string text = two_axes("");
  // Axis y's low-pass above Nyquist: the single-axis check, blamed at axes[1].
  const auto at = text.rfind("frequency_hz: 250");
  text.replace(at, 17, "frequency_hz: 6000");
  const std::string e = error_of(text);
  EXPECT_NE(e.find("axes[1].feedback.lowpass.frequency_hz"), std::string::npos) << e;
  std::string can = two_axes("");
  can.replace(can.find("interface: vcan2"), 16, "interface: virtual");
  const std::string c = error_of(can);
  EXPECT_NE(c.find("drives[1].can."), std::string::npos) << c;
  EXPECT_EQ(error_of(two_axes("")), "(no error)");
}

TEST(MachinePlant, OnePlantPerAxisByName) {
  const MachineConfig m = load_machine_config(kRoot + "/config/machine/xy-table.yaml");
  const std::vector<PlantParams> plants =
      load_machine_plant(kRoot + "/config/machine/plant/xy-table.yaml", m);
  ASSERT_EQ(plants.size(), 2u);
  const PlantParams single = load_plant_config(kRoot + "/config/plant/three-body.yaml");
  for (const PlantParams& p : plants) {
    EXPECT_EQ(p.masses, single.masses);
    EXPECT_EQ(p.springs, single.springs);
    EXPECT_EQ(p.travel_max, single.travel_max);
  }
  const std::string missing = [&] {
    try {
      parse_machine_plant("axes:\n  x: {masses: [1.0]}\n", m, "p.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  }();
  EXPECT_NE(missing.find("axes.y: missing required key 'y'"), std::string::npos) << missing;
  const std::string one_for_two = [&] {
    try {
      parse_machine_plant("masses: [1.0]\n", m, "p.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  }();
  EXPECT_NE(one_for_two.find("is the plant of one axis, but the machine has 2 axes"),
            std::string::npos)
      << one_for_two;
  const std::string blamed = [&] {
    try {
      parse_machine_plant("axes:\n  x: {masses: [1.0]}\n  y: {masses: [1.0, 2.0]}\n", m, "p.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  }();
  EXPECT_NE(blamed.find("axes.y"), std::string::npos) << blamed;
}

}  // namespace
}  // namespace stagectl
