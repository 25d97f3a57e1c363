// The machine file (machine_loader.hpp): read through the machine schema
// (stagectl/config/machine_schema.hpp), then each axis's view checked as a single-axis file is.

#include "stagectl/io/machine_loader.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "config_reader.hpp"
#include "config_rules.hpp"
#include "config_yaml.hpp"
#include "stagectl/config/machine_schema.hpp"
#include "stagectl/plant/plant_schema.hpp"

namespace stagectl {

namespace config_yaml {

// map.drive_from_axis: rows of equal length, as many as entries per row (its size against the
// axes is checked once both are read).
void read_custom(const Value& v, MapSpec& p, schema::Custom kind, ReadContext&) {
  if (kind != schema::Custom::kDriveFromAxis) v.fail("internal: no reader for this key");
  const std::vector<Value> rows =
      v.sequence("rows (a square matrix as a list of lists of finite numbers)");
  if (rows.empty()) v.fail("must be a square matrix (a non-empty list of lists), got no rows");
  p.drive_from_axis.clear();
  for (const Value& row : rows) {
    const std::vector<double> entries = row.numbers(any());
    if (entries.size() != rows.size()) {
      row.fail("must have " + std::to_string(rows.size()) + " entries: the map is square (" +
               std::to_string(rows.size()) + " rows), got " + std::to_string(entries.size()));
    }
    p.drive_from_axis.insert(p.drive_from_axis.end(), entries.begin(), entries.end());
  }
}

}  // namespace config_yaml

namespace {

using config_yaml::ReadContext;
using config_yaml::Value;

// Every key path of the single-axis file, sections included.
class PathLister {
 public:
  PathLister(std::set<std::string>& out, std::string prefix)
      : out_(out), prefix_(std::move(prefix)) {}
  template <class... R>
  void number(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void optional_number(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void integer(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void seed(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void boolean(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void text(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void choice(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void optional_section(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void list(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void numbers(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void per_basis(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class... R>
  void custom(const schema::Field& f, R&&...) {
    add(f);
  }
  template <class S>
  void section(const schema::Field& f, S& s) {
    PathLister inner(out_, add(f));
    visit_fields(inner, s);
  }

 private:
  std::string add(const schema::Field& f) {
    std::string path = prefix_.empty() ? std::string(f.key) : prefix_ + "." + std::string(f.key);
    out_.insert(path);
    return path;
  }
  std::set<std::string>& out_;
  std::string prefix_;
};

const std::set<std::string>& single_axis_paths() {
  static const std::set<std::string> paths = [] {
    std::set<std::string> out;
    ControllerConfig config;
    PathLister lister(out, "");
    visit_fields(lister, config);
    return out;
  }();
  return paths;
}

// Where a single-axis key at `rel` goes, for the message.
std::string where_it_belongs(const std::string& rel) {
  if (rel == kDriveKeys.moved) return "drives[i].node_id";
  const Place place = place_of(rel);
  const auto cut = rel.find_last_of('.');
  const std::string parent = cut == std::string::npos ? std::string() : rel.substr(0, cut);
  if (place == Place::kMachine) {
    return parent.empty() ? "the top level" : "the top level's " + parent;
  }
  const std::string base(place_name(place));
  return parent.empty() ? base : base + "." + parent;
}

// A key of the single-axis file written where a machine file does not hold it: an error that
// says where it belongs. `node` is a mapping at place `here`; `rel` its single-axis path.
void check_places(const Value& node, Place here, const std::string& rel) {
  if (!node.node().IsMap()) return;  // the reader says what it must be
  const PlaceTest test{here, here == Place::kDrive ? kDriveKeys.moved : std::string_view{}};
  for (auto it = node.node().begin(); it != node.node().end(); ++it) {
    if (!it->first.IsScalar()) continue;
    const std::string key = it->first.Scalar();
    const std::string path = rel.empty() ? key : rel + "." + key;
    if (single_axis_paths().count(path) == 0) continue;  // unknown keys: the reader's error
    const std::string in_file = node.path().empty() ? key : node.path() + "." + key;
    const bool moved = here == Place::kDrive && path == kDriveKeys.moved;
    if (moved || (place_of(path) != here && test.section(path) == schema::Keep::kNone)) {
      config_yaml::fail_at(node.file(), it->first.Mark(), in_file,
                           "belongs in " + where_it_belongs(path) + " in a machine config");
    }
    if (test.section(path) == schema::Keep::kSome) {
      check_places(Value(&node.file(), it->second, in_file), here, path);
    }
  }
}

bool is_machine_document(const YAML::Node& doc) {
  return doc.IsMap() && (doc["drives"] || doc["axes"]);
}

// [a-z][a-z0-9_]*, by hand: std::regex trips GCC 12's bogus -Wmaybe-uninitialized in the
// sanitizer build.
bool is_name(const std::string& name) {
  auto lower = [](char c) { return c >= 'a' && c <= 'z'; };
  if (name.empty() || !lower(name.front())) return false;
  return std::all_of(name.begin(), name.end(),
                     [&](char c) { return lower(c) || (c >= '0' && c <= '9') || c == '_'; });
}

void check_names(const std::vector<std::string>& names, const char* list, const ReadContext& ctx) {
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string path = std::string(list) + "[" + std::to_string(i) + "].name";
    if (!is_name(names[i])) {
      ctx.blame(path, "must be a name of the form [a-z][a-z0-9_]* (got '" + names[i] + "')");
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (names[j] == names[i]) {
        ctx.blame(path, "'" + names[i] + "' is the name of " + list + "[" + std::to_string(j) +
                            "] too; names are unique");
      }
    }
  }
}

MachineConfig parse_machine_document(const YAML::Node& doc, const std::string& source) {
  ReadContext ctx;
  ctx.file = &source;
  const Value top(&source, doc, "");
  check_places(top, Place::kMachine, "");
  if (doc["drives"] && doc["drives"].IsSequence()) {
    for (std::size_t i = 0; i < doc["drives"].size(); ++i) {
      check_places(Value(&source, doc["drives"][i], "drives[" + std::to_string(i) + "]"),
                   Place::kDrive, "");
    }
  }
  if (doc["axes"] && doc["axes"].IsSequence()) {
    for (std::size_t i = 0; i < doc["axes"].size(); ++i) {
      check_places(Value(&source, doc["axes"][i], "axes[" + std::to_string(i) + "]"), Place::kAxis,
                   "");
    }
  }

  MachineConfig machine;
  machine.source = source;
  machine.machine_file = true;
  machine.wide.source = source;
  config_yaml::read_section(top, machine, ctx);

  const std::size_t n = machine.axes.size();
  if (n < 1 || n > kMaxAxes) {
    ctx.blame("axes", "must list 1 to " + std::to_string(kMaxAxes) + " axes (got " +
                          std::to_string(n) + ")");
  }
  if (machine.drives.size() != n) {
    ctx.blame("drives",
              "must list as many drives as axes (the map is square): " + std::to_string(n) +
                  " axes, " + std::to_string(machine.drives.size()) + " drives");
  }
  std::vector<std::string> names;
  for (const DriveConfig& d : machine.drives) names.push_back(d.name);
  check_names(names, "drives", ctx);
  names.clear();
  for (const AxisConfig& a : machine.axes) names.push_back(a.name);
  check_names(names, "axes", ctx);
  if (!machine.map.drive_from_axis.empty()) {
    const std::size_t rows = static_cast<std::size_t>(
        std::llround(std::sqrt(static_cast<double>(machine.map.drive_from_axis.size()))));
    if (rows != n) {
      ctx.blame("map.drive_from_axis", "must be " + std::to_string(n) + "x" + std::to_string(n) +
                                           " (" + std::to_string(n) + " drives, " +
                                           std::to_string(n) + " axes), got " +
                                           std::to_string(rows) + "x" + std::to_string(rows));
    }
  }
  try {
    (void)machine_map(machine);
  } catch (const std::invalid_argument& e) {
    ctx.blame("map.drive_from_axis", e.what());
  }

  // Each axis as a single-axis file: the same checks, blamed where its keys are in this file.
  for (std::size_t i = 0; i < n; ++i) {
    ControllerConfig config = axis_config(machine, i);
    ReadContext axis_ctx = ctx;
    axis_ctx.machine_axis = i;
    axis_ctx.parameter_order = ctx.parameter_orders["axes[" + std::to_string(i) + "].learning"];
    config.feedback_location = axis_ctx.has("feedback") ? axis_ctx.where("feedback") : source;
    config_rules::run_controller_checks(config, axis_ctx);
    store_axis_config(machine, i, config);
  }
  return machine;
}

MachineConfig parse_machine_text(const std::string& text, const std::string& source) {
  const YAML::Node doc = config_yaml::parse_document(text, source);
  if (!is_machine_document(doc)) return machine_of_one(parse_controller_config(text, source));
  return parse_machine_document(doc, source);
}

PlantParams read_plant(const Value& v, const std::string& prefix) {
  ReadContext ctx;
  ctx.file = &v.file();
  ctx.path_prefix = prefix;
  PlantParams p;
  config_yaml::read_section(v, p, ctx);
  config_rules::run_plant_checks(p, ctx);
  return p;
}

}  // namespace

MachineConfig parse_machine_config(const std::string& yaml_text, const std::string& source_name) {
  return parse_machine_text(yaml_text, source_name);
}

MachineConfig load_machine_config(const std::string& path) {
  return parse_machine_text(config_yaml::read_file(path), path);
}

std::vector<PlantParams> parse_machine_plant(const std::string& yaml_text,
                                             const MachineConfig& machine,
                                             const std::string& source_name) {
  const YAML::Node doc = config_yaml::parse_document(yaml_text, source_name);
  const Value top(&source_name, doc, "");
  std::vector<std::string> names;
  for (const AxisConfig& a : machine.axes) names.push_back(a.name);
  if (!(doc.IsMap() && doc["axes"])) {
    if (machine.axes.size() != 1) {
      top.fail("is the plant of one axis, but the machine has " +
               std::to_string(machine.axes.size()) + " axes (" + config_yaml::join(names) +
               "): give axes: {" + names.front() + ": <plant>, ...}");
    }
    return {parse_plant_config(yaml_text, source_name)};
  }
  const config_yaml::Map m = top.map({"axes"});
  const Value axes = m.require("axes");
  const config_yaml::Map plants = axes.map(names);
  std::vector<PlantParams> out;
  for (const std::string& name : names) {
    out.push_back(read_plant(plants.require(name), "axes." + name));
  }
  return out;
}

std::vector<PlantParams> load_machine_plant(const std::string& path, const MachineConfig& machine) {
  return parse_machine_plant(config_yaml::read_file(path), machine, path);
}

}  // namespace stagectl
