#pragma once
// The control socket a configuration file names, read without validating the rest of the file:
// the client (stagectl disable, stop, status, ...) must reach the daemon whatever else is wrong
// in the file, a bad value or an unknown key elsewhere included. Only the YAML syntax and the
// control.socket key itself are checked. Non-real-time code (allocates, throws).

#include <string>

namespace stagectl {

// control.socket of the file at `path` as the daemon would bind it (the schema's default when
// the file has no control.socket). Throws ConfigError naming the file (and line and column):
// unreadable, not YAML, not a mapping at the top, control not a mapping, control.socket not a
// string, or empty (a daemon without a socket).
std::string read_control_socket(const std::string& path);

}  // namespace stagectl
