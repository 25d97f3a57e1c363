#include "control_handlers.hpp"

#include <stdexcept>
#include <utility>

namespace stagectl {

void ControlHandlers::add(std::string_view command, ControlHandler handler) {
  if (find_control_command(command) == nullptr) {
    throw std::logic_error("control handler for '" + std::string(command) +
                           "', a command the table (control_protocol.cpp kCommands) lacks");
  }
  if (!handlers_.emplace(std::string(command), std::move(handler)).second) {
    throw std::logic_error("a second control handler for '" + std::string(command) + "'");
  }
}

ControlOutcome ControlHandlers::dispatch(const ControlRequest& request) const {
  const auto it = handlers_.find(request.cmd);
  // Every command of the table has a handler (test_control_daemon, EveryCommandReachesAHandler).
  if (it == handlers_.end()) {
    return ControlOutcome::failure("cmd: '" + request.cmd + "' has no handler in this daemon");
  }
  return it->second(request.args);
}

}  // namespace stagectl
