// The machine profile file (stagectl/io/machine_profile_loader.hpp). The keys a machine profile
// shares with the single-axis profile (repeat, initial_dwell, a move's dwell, the four bounds)
// are read through the single-axis schema (trajectory_schema.hpp), so their ranges and docs are
// written once; the per-axis mappings (start, to, bounds) are read here by hand.

#include "stagectl/io/machine_profile_loader.hpp"

#include <algorithm>
#include <initializer_list>
#include <stdexcept>
#include <string_view>
#include <utility>

#include "config_reader.hpp"
#include "config_yaml.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/trajectory/trajectory_schema.hpp"

namespace stagectl {

namespace {

using config_yaml::Map;
using config_yaml::ReadContext;
using config_yaml::Reader;
using config_yaml::Value;

// An archive that passes only the named keys of a visit_fields on to another archive: reads a
// few fields of a schema without restating their ranges.
template <class A>
class KeysOnly {
 public:
  KeysOnly(A& archive, std::initializer_list<std::string_view> keys)
      : archive_(archive), keys_(keys) {}

#define STAGECTL_FORWARD(method)                                 \
  template <class... R>                                          \
  void method(const schema::Field& f, R&&... rest) {             \
    if (wanted(f)) archive_.method(f, std::forward<R>(rest)...); \
  }
  STAGECTL_FORWARD(number)
  STAGECTL_FORWARD(optional_number)
  STAGECTL_FORWARD(integer)
  STAGECTL_FORWARD(seed)
  STAGECTL_FORWARD(boolean)
  STAGECTL_FORWARD(text)
  STAGECTL_FORWARD(choice)
  STAGECTL_FORWARD(section)
  STAGECTL_FORWARD(optional_section)
  STAGECTL_FORWARD(list)
  STAGECTL_FORWARD(numbers)
  STAGECTL_FORWARD(per_basis)
  STAGECTL_FORWARD(custom)
#undef STAGECTL_FORWARD

 private:
  bool wanted(const schema::Field& f) const {
    return std::find(keys_.begin(), keys_.end(), f.key) != keys_.end();
  }
  A& archive_;
  std::vector<std::string_view> keys_;
};

const std::vector<std::string> kProfileKeys = {"start", "moves", "repeat", "initial_dwell"};
const std::vector<std::string> kMoveKeys = {"to", "dwell", "bounds"};

// A mapping from axis names to entries; a key that is no axis of the machine is an error that
// lists the machine's axes. Returns the entry of each axis, in the machine's order.
std::vector<std::optional<Value>> axis_entries(const Value& v, const std::vector<std::string>& axes,
                                               const std::string& what, ReadContext& ctx) {
  const std::string names = schema::join(axes);
  if (!v.node().IsMap()) {
    v.fail("must be a mapping from axis names to " + what + "; the machine's axes: " + names +
           " (got " + v.kind() + ")");
  }
  const std::string prefix = v.path().empty() ? "" : v.path() + ".";
  for (auto it = v.node().begin(); it != v.node().end(); ++it) {
    const YAML::Node key = it->first;
    if (!key.IsScalar() || std::find(axes.begin(), axes.end(), key.Scalar()) == axes.end()) {
      const std::string name = key.IsScalar() ? key.Scalar() : std::string("?");
      config_yaml::fail_at(v.file(), key.Mark(), prefix + name,
                           "unknown axis '" + name + "'; the machine's axes: " + names);
    }
  }
  const Map m = v.map(axes);  // duplicates
  ctx.allowed[v.path()] = names;
  ctx.marks[v.path()] = v.mark();
  std::vector<std::optional<Value>> out(axes.size());
  for (std::size_t i = 0; i < axes.size(); ++i) {
    out[i] = m.find(axes[i]);
    if (out[i]) ctx.marks[out[i]->path()] = out[i]->mark();
  }
  return out;
}

std::vector<std::optional<double>> axis_positions(const Value& v,
                                                  const std::vector<std::string>& axes,
                                                  ReadContext& ctx) {
  std::vector<std::optional<double>> out(axes.size());
  const auto entries = axis_entries(v, axes, "positions [m]", ctx);
  for (std::size_t i = 0; i < axes.size(); ++i) {
    if (entries[i]) out[i] = entries[i]->number(schema::any());
  }
  return out;
}

CoordinatedMoveCommand read_move(const Value& item, const std::vector<std::string>& axes,
                                 ReadContext& ctx) {
  const Map m = item.map(kMoveKeys);
  ctx.allowed[item.path()] = schema::join(kMoveKeys);
  ctx.marks[item.path()] = item.mark();
  CoordinatedMoveCommand cmd;
  const Value to = m.require("to");
  cmd.target = axis_positions(to, axes, ctx);
  if (std::none_of(cmd.target.begin(), cmd.target.end(), [](const auto& t) { return t; })) {
    to.fail("must name at least one axis (an axis not named holds); the machine's axes: " +
            schema::join(axes));
  }
  MoveCommand single;  // dwell through the single-axis move's schema
  Reader reader(m, ctx);
  KeysOnly<Reader> dwell(reader, {"dwell"});
  visit_fields(dwell, single);
  cmd.dwell = single.dwell;
  if (const auto bounds = m.find("bounds")) {
    ctx.marks[bounds->path()] = bounds->mark();
    const auto entries =
        axis_entries(*bounds, axes,
                     "that axis's bounds {velocity, acceleration, jerk, snap} for this move", ctx);
    cmd.bounds.resize(axes.size());
    for (std::size_t i = 0; i < axes.size(); ++i) {
      if (!entries[i]) continue;
      MotionBounds b{};
      config_yaml::read_section(*entries[i], b, ctx);
      cmd.bounds[i] = b;
    }
  }
  return cmd;
}

MachineProfileSpec read_machine_document(const YAML::Node& doc, const std::string& source,
                                         const std::vector<std::string>& axes) {
  ReadContext ctx;
  ctx.file = &source;
  const Value root(&source, doc, "");
  if (doc.IsMap() && axes.size() != 1) {
    // The keys of a single-axis profile: say why they do not fit, not just that they are unknown.
    for (auto it = doc.begin(); it != doc.end(); ++it) {
      const YAML::Node key = it->first;
      if (key.IsScalar() && (key.Scalar() == "start_position" || key.Scalar() == "random")) {
        config_yaml::fail_at(source, key.Mark(), key.Scalar(),
                             "a single-axis profile key; a machine of axes " + schema::join(axes) +
                                 " takes start: {axis: position} and moves with to: {axis: "
                                 "target}; allowed keys: " +
                                 schema::join(kProfileKeys));
      }
    }
  }
  const Map top = root.map(kProfileKeys);
  ctx.allowed[""] = schema::join(kProfileKeys);
  MachineProfileSpec spec;
  ProfileSpec single;  // repeat and initial_dwell through the single-axis profile's schema
  Reader reader(top, ctx);
  KeysOnly<Reader> scalars(reader, {"repeat", "initial_dwell"});
  visit_fields(scalars, single);
  spec.repeat = single.repeat;
  spec.initial_dwell = single.initial_dwell;

  spec.start.assign(axes.size(), 0.0);  // start_position's default, per axis
  if (const auto start = top.find("start")) {
    ctx.marks[start->path()] = start->mark();
    const auto positions = axis_positions(*start, axes, ctx);
    for (std::size_t i = 0; i < axes.size(); ++i) spec.start[i] = positions[i].value_or(0.0);
  }
  const Value moves = top.require("moves");
  ctx.marks[moves.path()] = moves.mark();
  const std::vector<Value> items = moves.sequence("mappings with keys: " + schema::join(kMoveKeys));
  if (items.empty()) moves.fail("must be a non-empty sequence of {to, dwell, bounds} mappings");
  for (const Value& item : items) spec.moves.push_back(read_move(item, axes, ctx));
  return spec;
}

// A file in the machine shape: it has `start`, or a move whose `to` is a mapping. Anything
// else on a one-axis machine is read as a single-axis profile (whose reader reports its errors).
bool machine_shaped(const YAML::Node& doc) {
  if (!doc.IsMap()) return false;
  if (doc["start"]) return true;
  const YAML::Node moves = doc["moves"];
  if (!moves || !moves.IsSequence()) return false;
  for (const YAML::Node& m : moves) {
    if (m.IsMap() && m["to"] && m["to"].IsMap()) return true;
  }
  return false;
}

void check_axis_names(const std::vector<std::string>& axes) {
  if (axes.empty() || axes.size() > kMaxAxes) {
    throw std::invalid_argument("machine profile: a machine has 1 to " + std::to_string(kMaxAxes) +
                                " axes, got " + std::to_string(axes.size()));
  }
}

}  // namespace

MachineProfileSpec parse_machine_profile(const std::string& yaml_text,
                                         const std::vector<std::string>& axis_names,
                                         const std::string& source_name) {
  check_axis_names(axis_names);
  const YAML::Node doc = config_yaml::parse_document(yaml_text, source_name);
  if (axis_names.size() == 1 && !machine_shaped(doc)) {
    const ProfileSpec single = parse_profile(yaml_text, source_name);
    try {
      return machine_profile_of(single);
    } catch (const std::invalid_argument& e) {
      // expand_profile's rules beyond the reader's (a start outside ±random.limit): at the
      // random section, which they concern, else at the document.
      const YAML::Node random = doc["random"];
      config_yaml::fail_at(source_name, random ? random.Mark() : doc.Mark(), random ? "random" : "",
                           e.what());
    }
  }
  return read_machine_document(doc, source_name, axis_names);
}

MachineProfileSpec load_machine_profile(const std::string& path,
                                        const std::vector<std::string>& axis_names) {
  return parse_machine_profile(config_yaml::read_file(path), axis_names, path);
}

}  // namespace stagectl
