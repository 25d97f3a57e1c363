#pragma once
// The control socket's handlers, one per command of the table (stagectl/io/control_protocol.hpp
// kCommands), each registered by the feature that owns the command (daemon_<feature>.cpp, in its
// constructor). A command is its table row and its feature's handler, nothing else.
// Thread contract: add() at start-up only (Daemon's constructor, one thread); dispatch() from
// any non-RT thread afterwards (the table is read-only then).

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "stagectl/io/control_protocol.hpp"
#include "stagectl/runtime/daemon.hpp"

namespace stagectl {

// A command's handler: its arguments, already validated against the table (types, required,
// minimum, choices), to the reply. A handler may throw; the dispatcher's caller turns that
// into an error reply.
using ControlArgs = nlohmann::ordered_json;
using ControlHandler = std::function<ControlOutcome(const ControlArgs& args)>;

class ControlHandlers {
 public:
  // Throws std::logic_error for a command the table does not list or one with a handler.
  void add(std::string_view command, ControlHandler handler);
  // The request to its command's handler; an error outcome for a command without one.
  ControlOutcome dispatch(const ControlRequest& request) const;

 private:
  std::map<std::string, ControlHandler, std::less<>> handlers_;
};

}  // namespace stagectl
