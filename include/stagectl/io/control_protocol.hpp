#pragma once
// The control socket's protocol (docs/control.md): one JSON object per line, both ways.
//   request: {"id": <any JSON scalar>, "cmd": "<name>", "args": {...}}   ("args" optional)
//   reply:   {"id": <same>, "ok": true, "data": {...}}
//            {"id": <same>, "ok": false, "error": "<message>"}
// The command table below is the one place a command and its arguments are written: the
// request validator, `stagectl <cmd> --help` and docs/control.md's table (checked by a test)
// all come from it.
// Thread contract: pure functions over immutable tables; any thread. They allocate (never on
// the real-time thread).

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>

namespace stagectl {

// Requests longer than this (without the newline) are refused: the server stops reading the
// line, answers an error and closes the connection. The largest request, a profile path,
// is PATH_MAX (4 KiB) at most; 64 KiB leaves room and bounds a client's cost.
inline constexpr std::size_t kControlMaxLineBytes = 64 * 1024;

enum class ControlArgType { kNumber, kInteger, kString, kBool, kChoice };
std::string_view control_arg_type_name(ControlArgType type);

struct ControlArgSpec {
  std::string_view name;
  ControlArgType type;
  bool required;
  std::string_view doc;
  std::string_view choices = {};       // kChoice: the allowed values, separated by '|'
  std::optional<double> minimum = {};  // kNumber, kInteger: the smallest allowed value
};

struct ControlCommandSpec {
  std::string_view name;
  std::string_view doc;
  std::span<const ControlArgSpec> args;
  // The command changes the machine state, the motion, the configuration or the learning: the
  // daemon logs each request with its client's uid and the outcome (docs/control.md, "Audit").
  bool audit = false;
};

// Every command, in the order of docs/control.md.
std::span<const ControlCommandSpec> control_commands();
// The command called `name`, or null.
const ControlCommandSpec* find_control_command(std::string_view name);
// "status, enable, ..." for messages.
std::string control_command_list();

struct ControlRequest {
  nlohmann::ordered_json id;  // null when the request gave none
  std::string cmd;
  nlohmann::ordered_json args = nlohmann::ordered_json::object();  // validated against the table
};

// A request, or why not. `id` is the request's id whenever the line was an object with one,
// so that the error reply can carry it.
struct ControlParseResult {
  std::optional<ControlRequest> request;
  std::string error;
  nlohmann::ordered_json id;
};

// Parses and validates one line (without its newline): malformed JSON, not an object, a
// missing or non-string "cmd", an unknown command (the message lists the allowed ones), a
// non-object "args", a missing, unknown or wrong-typed argument (named by its path, e.g.
// "args.to"), a line over kControlMaxLineBytes.
ControlParseResult parse_control_request(std::string_view line);

// The request line a client sends (no newline).
std::string format_control_request(const nlohmann::ordered_json& id, std::string_view cmd,
                                   const nlohmann::ordered_json& args);
// The reply lines (no newline).
std::string format_control_ok(const nlohmann::ordered_json& id, const nlohmann::ordered_json& data);
std::string format_control_error(const nlohmann::ordered_json& id, std::string_view message);

// The commands table of docs/control.md (Markdown), from the table above.
std::string control_commands_markdown();

}  // namespace stagectl
