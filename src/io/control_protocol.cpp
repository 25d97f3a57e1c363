#include "stagectl/io/control_protocol.hpp"

#include <array>
#include <cmath>

namespace stagectl {

namespace {

using Json = nlohmann::ordered_json;
using T = ControlArgType;

// The argument lists (static storage: the command table points into them).
constexpr std::array<ControlArgSpec, 1> kStatusArgs{{
    {"since",
     T::kInteger,
     false,
     "servo window from this block on: the servo.window.next_since of a previous reply "
     "(default: the last second)",
     {},
     0.0},
}};
constexpr std::array<ControlArgSpec, 2> kMoveArgs{{
    {"to", T::kNumber, true, "target position [m], inside limits.position"},
    {"velocity", T::kNumber, false, "peak velocity [m/s] (default: trajectory.velocity)", {}, 0.0},
}};
constexpr std::array<ControlArgSpec, 1> kProfileArgs{{
    {"file", T::kString, true, "a profile file (YAML), read by the daemon"},
}};
constexpr std::array<ControlArgSpec, 1> kParamsArgs{{
    {"yaml", T::kBool, false, "the values as a YAML snippet for the configuration"},
}};
constexpr std::array<ControlArgSpec, 3> kTraceArgs{{
    {"action", T::kChoice, true,
     "start or stop the recording, or trigger a full-rate capture (trace.pre_trigger_s before, "
     "trace.post_trigger_s after)",
     "start|stop|trigger"},
    {"file", T::kString, false, "the trace file (CSV), written by the daemon; required by start"},
    {"decimate", T::kInteger, false, "record every N-th cycle (default 1)", {}, 1.0},
}};

// The command changes the machine state, the motion, the configuration or the learning: the
// daemon logs each request with the client's uid (ControlCommandSpec::audit).
constexpr bool kAudit = true;

constexpr std::array<ControlCommandSpec, 17> kCommands{{
    {"status",
     "state, fault cause, servo (set-point, position, error, force), θ, counters, latency "
     "percentiles, CAN errors, PLL",
     kStatusArgs},
    {"enable", "enable the drive; it holds where the stage is and plays no profile", {}, kAudit},
    {"disable", "controlled stop, hold, then disable the drive", {}, kAudit},
    {"clear-fault", "release a latched fault (the drive comes up disabled)", {}, kAudit},
    {"stop", "stop the commanded motion (a controlled stop; stays enabled)", {}, kAudit},
    {"move", "a move planned by the daemon to a target", kMoveArgs, kAudit},
    {"profile", "play a profile of moves from a file", kProfileArgs, kAudit},
    {"params", "the learned parameters θ", kParamsArgs},
    {"reset-learning",
     "θ back to feedforward.theta; the previous θ is kept in state_dir as theta.json.prev",
     {},
     kAudit},
    {"restore-learning",
     "θ from state_dir's theta.json.prev (kept by reset-learning); learning restarts from it",
     {},
     kAudit},
    {"freeze-learning",
     "stop learning; the loop keeps the current θ (resume-learning ends it)",
     {},
     kAudit},
    {"resume-learning", "learning continues from the θ held by freeze-learning", {}, kAudit},
    {"save", "write θ to state_dir now", {}},
    {"config", "the running configuration as YAML, with the keys the last reload changed", {}},
    {"reload", "reload the configuration file (as SIGHUP); the daemon validates it", {}, kAudit},
    {"trace", "start or stop a trace recording, or trigger a capture", kTraceArgs},
    {"metrics", "counters and histograms in the Prometheus text format", {}},
}};

bool type_matches(const Json& v, ControlArgType type) {
  switch (type) {
    case T::kNumber:
      return v.is_number();
    case T::kInteger:
      return v.is_number_integer() || (v.is_number_float() && std::isfinite(v.get<double>()) &&
                                       v.get<double>() == std::floor(v.get<double>()));
    case T::kString:
    case T::kChoice:
      return v.is_string();
    case T::kBool:
      return v.is_boolean();
  }
  return false;
}

std::string choice_list(std::string_view choices) {
  std::string out;
  std::size_t start = 0;
  while (start <= choices.size()) {
    const std::size_t bar = choices.find('|', start);
    const std::string_view one =
        choices.substr(start, bar == std::string_view::npos ? std::string_view::npos : bar - start);
    out += (out.empty() ? "\"" : ", \"") + std::string(one) + "\"";
    if (bar == std::string_view::npos) break;
    start = bar + 1;
  }
  return out;
}

bool is_choice(std::string_view choices, std::string_view value) {
  std::size_t start = 0;
  while (start <= choices.size()) {
    const std::size_t bar = choices.find('|', start);
    if (choices.substr(
            start, bar == std::string_view::npos ? std::string_view::npos : bar - start) == value) {
      return true;
    }
    if (bar == std::string_view::npos) break;
    start = bar + 1;
  }
  return false;
}

std::string arg_names(const ControlCommandSpec& c) {
  if (c.args.empty()) return "none";
  std::string out;
  for (const auto& a : c.args) out += (out.empty() ? "" : ", ") + std::string(a.name);
  return out;
}

std::string describe_type(const ControlArgSpec& a) {
  std::string t(control_arg_type_name(a.type));
  if (a.type == T::kChoice) t += " (" + choice_list(a.choices) + ")";
  if (a.minimum) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", *a.minimum);
    t += std::string(" ≥ ") + buf;
  }
  return t;
}

// The argument checks: a message naming the path, or "".
std::string check_args(const ControlCommandSpec& c, const Json& args) {
  for (const auto& [key, value] : args.items()) {
    bool known = false;
    for (const auto& a : c.args) known = known || a.name == key;
    if (!known) {
      return "args." + key + ": unknown argument of '" + std::string(c.name) +
             "' (allowed: " + arg_names(c) + ")";
    }
  }
  for (const auto& a : c.args) {
    const std::string path = "args." + std::string(a.name);
    const auto it = args.find(std::string(a.name));
    if (it == args.end()) {
      if (a.required) {
        return path + ": required by '" + std::string(c.name) + "' (" + describe_type(a) + ")";
      }
      continue;
    }
    if (!type_matches(*it, a.type)) {
      return path + ": must be " + describe_type(a) + ", got " + it->dump();
    }
    if (a.type == T::kNumber && !std::isfinite(it->get<double>())) {
      return path + ": must be a finite number";
    }
    if (a.minimum && it->get<double>() < *a.minimum) {
      return path + ": must be " + describe_type(a) + ", got " + it->dump();
    }
    if (a.type == T::kChoice && !is_choice(a.choices, it->get<std::string>())) {
      return path + ": must be one of " + choice_list(a.choices) + ", got " + it->dump();
    }
  }
  // The one conditional requirement of the table (its doc says so).
  if (c.name == "trace" && args.at("action") == "start" && !args.contains("file")) {
    return "args.file: required by 'trace' when action is \"start\" (string)";
  }
  return {};
}

}  // namespace

std::string_view control_arg_type_name(ControlArgType type) {
  switch (type) {
    case T::kNumber:
      return "number";
    case T::kInteger:
      return "integer";
    case T::kString:
      return "string";
    case T::kBool:
      return "bool";
    case T::kChoice:
      return "string";
  }
  return "?";
}

std::span<const ControlCommandSpec> control_commands() {
  return kCommands;
}

const ControlCommandSpec* find_control_command(std::string_view name) {
  for (const auto& c : kCommands) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

std::string control_command_list() {
  std::string out;
  for (const auto& c : kCommands) out += (out.empty() ? "" : ", ") + std::string(c.name);
  return out;
}

ControlParseResult parse_control_request(std::string_view line) {
  ControlParseResult r;
  if (line.size() > kControlMaxLineBytes) {
    r.error = "request line longer than " + std::to_string(kControlMaxLineBytes) + " bytes";
    return r;
  }
  Json j;
  try {
    j = Json::parse(line.begin(), line.end());
  } catch (const nlohmann::json::exception& e) {
    // The parser's message says where (byte offset) and what it expected; a number beyond a
    // double (1e400) is an out_of_range error of the same parser, not a parse_error.
    r.error = std::string("malformed JSON: ") + e.what();
    return r;
  }
  if (!j.is_object()) {
    r.error =
        std::string("a request is a JSON object {\"id\", \"cmd\", \"args\"}, got ") + j.type_name();
    return r;
  }
  if (const auto id = j.find("id"); id != j.end()) {
    if (id->is_structured()) {
      r.error = "id: must be a JSON scalar (number, string, bool or null)";
      return r;
    }
    r.id = *id;
  }
  for (const auto& [key, value] : j.items()) {
    if (key != "id" && key != "cmd" && key != "args") {
      r.error = key + ": unknown key of a request (allowed: id, cmd, args)";
      return r;
    }
  }
  const auto cmd = j.find("cmd");
  if (cmd == j.end()) {
    r.error = "cmd: required (one of " + control_command_list() + ")";
    return r;
  }
  if (!cmd->is_string()) {
    r.error = "cmd: must be a string, got " + cmd->dump();
    return r;
  }
  const ControlCommandSpec* spec = find_control_command(cmd->get<std::string>());
  if (spec == nullptr) {
    r.error = "cmd: unknown command '" + cmd->get<std::string>() +
              "' (allowed: " + control_command_list() + ")";
    return r;
  }
  Json args = Json::object();
  if (const auto a = j.find("args"); a != j.end() && !a->is_null()) {
    if (!a->is_object()) {
      r.error = "args: must be an object, got " + a->dump();
      return r;
    }
    args = *a;
  }
  if (std::string problem = check_args(*spec, args); !problem.empty()) {
    r.error = std::move(problem);
    return r;
  }
  r.request = ControlRequest{r.id, std::string(spec->name), std::move(args)};
  return r;
}

std::string format_control_request(const Json& id, std::string_view cmd, const Json& args) {
  Json j = {{"id", id}, {"cmd", cmd}};
  if (!args.empty()) j["args"] = args;
  return j.dump();
}

std::string format_control_ok(const Json& id, const Json& data) {
  // Invalid UTF-8 (a file name, say) is replaced rather than thrown on.
  return Json{{"id", id}, {"ok", true}, {"data", data}}.dump(-1, ' ', false,
                                                             Json::error_handler_t::replace);
}

std::string format_control_error(const Json& id, std::string_view message) {
  return Json{{"id", id}, {"ok", false}, {"error", message}}.dump(-1, ' ', false,
                                                                  Json::error_handler_t::replace);
}

std::string control_commands_markdown() {
  std::string out = "| command | argument | type | required | meaning |\n|---|---|---|---|---|\n";
  for (const auto& c : kCommands) {
    out += "| `" + std::string(c.name) + "` | | | | " + std::string(c.doc) +
           (c.audit ? " (audited)" : "") + " |\n";
    for (const auto& a : c.args) {
      out += "| | `" + std::string(a.name) + "` | " + describe_type(a) + " | " +
             (a.required ? "yes" : "no") + " | " + std::string(a.doc) + " |\n";
    }
  }
  return out;
}

}  // namespace stagectl
