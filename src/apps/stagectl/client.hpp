#pragma once
// stagectl's client commands: each sends one request to stagectld's control socket
// (docs/control.md) and prints the reply's data. Exit status: 0 ok, 1 the daemon answered an
// error (printed), 2 bad arguments, 3 the socket cannot be reached (the path is named).

#include <CLI/CLI.hpp>
#include <memory>
#include <optional>

namespace stagectl {

class ClientCommands;

// Adds status, enable, ..., watch, metrics to `app`. Call before parsing.
std::shared_ptr<ClientCommands> register_client_commands(CLI::App& app);

// After parsing: the exit status when one of the client commands was chosen, else nullopt.
std::optional<int> run_client_command(ClientCommands& commands);

}  // namespace stagectl
