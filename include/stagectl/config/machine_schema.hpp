#pragma once
// The machine file, described through the single-axis file's schema
// (stagectl/config/config_schema.hpp): its top level, drives[i] and axes[i] are views of
// visit_fields(ControllerConfig) that keep the keys the placement table (place_of) puts there,
// so every key keeps its one description. New here: the names, drives[i].node_id (can.node_id's
// entry, one level up) and map.

#include <string_view>

#include "stagectl/config/config_schema.hpp"
#include "stagectl/config/machine.hpp"
#include "stagectl/schema/view.hpp"

namespace stagectl {

// Keeps the keys of one place; `moved` (a path) is left out though it is of that place.
struct PlaceTest {
  Place keep = Place::kMachine;
  std::string_view moved = {};
  bool leaf(std::string_view path) const { return path != moved && place_of(path) == keep; }
  schema::Keep section(std::string_view path) const;
};

// Keeps one key.
struct OnlyKeyTest {
  std::string_view key;
  bool leaf(std::string_view path) const { return path == key; }
  schema::Keep section(std::string_view path) const {
    return path == key ? schema::Keep::kAll : schema::Keep::kNone;
  }
};

inline constexpr PlaceTest kMachineWideKeys{Place::kMachine};
inline constexpr PlaceTest kAxisKeys{Place::kAxis};
inline constexpr PlaceTest kDriveKeys{Place::kDrive, "can.node_id"};
inline constexpr OnlyKeyTest kDriveNodeIdKey{"node_id"};

// Axis and drive names: [a-z][a-z0-9_]* (they become trace columns and metric labels).
inline constexpr std::string_view kNameRule = "[a-z][a-z0-9_]*, unique";

template <class A, schema::Is<DriveConfig> P>
void visit_fields(A& a, P& d) {
  a.text({"name", "", "the drive's name", true, kNameRule}, d.name);
  schema::ViewArchive<A, OnlyKeyTest> node_id(a, kDriveNodeIdKey, "");
  visit_fields(node_id, d.part.can);  // can.node_id's entry, at the drive's level
  schema::ViewArchive<A, PlaceTest> part(a, kDriveKeys, "");
  visit_fields(part, d.part);
}

template <class A, schema::Is<AxisConfig> P>
void visit_fields(A& a, P& x) {
  a.text({"name", "", "the axis's name (x, y, ty, ...)", true, kNameRule}, x.name);
  schema::ViewArchive<A, PlaceTest> part(a, kAxisKeys, "");
  visit_fields(part, x.part);
}

template <class A, schema::Is<MapSpec> P>
void visit_fields(A& a, P& m) {
  a.custom({"drive_from_axis", "",
            "T of p = T q: drive positions (rows) from axis positions (columns); absent: the "
            "identity",
            false, "square, as many drives as axes, finite, condition number ≤ 1e6"},
           m, schema::Custom::kDriveFromAxis);
}

template <class A, schema::Is<MachineConfig> P>
void visit_fields(A& a, P& m) {
  schema::ViewArchive<A, PlaceTest> wide(a, kMachineWideKeys, "");
  visit_fields(wide, m.wide);
  a.list({"drives", "", "the drives: nodes on the bus", true}, m.drives);
  a.list({"axes", "", "the logical axes", true}, m.axes);
  a.section({"map", "", "drive positions from axis positions (p = T q)"}, m.map);
}

}  // namespace stagectl
