// control.socket alone (config_socket.hpp).

#include "stagectl/io/config_socket.hpp"

#include "config_yaml.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/io/config_loader.hpp"

namespace stagectl {

std::string read_control_socket(const std::string& path) {
  const YAML::Node root = config_yaml::parse_document(config_yaml::read_file(path), path);
  if (!root.IsMap()) {
    config_yaml::fail_at(path, root.Mark(), "",
                         "a configuration is a YAML mapping of sections (control: {socket: "
                         "PATH}, ...); this file is not one");
  }
  const YAML::Node control = root["control"];
  if (!control) return ControlParams{}.socket;
  if (!control.IsMap()) {
    config_yaml::fail_at(path, control.Mark(), "control",
                         "must be a mapping (control: {socket: PATH})");
  }
  const YAML::Node socket = control["socket"];
  if (!socket) return ControlParams{}.socket;
  if (!socket.IsScalar()) {
    config_yaml::fail_at(path, socket.Mark(), "control.socket", "must be a string (a path)");
  }
  const std::string value = socket.as<std::string>();
  if (value.empty()) {
    config_yaml::fail_at(path, socket.Mark(), "control.socket",
                         "is empty: the daemon runs without a control socket");
  }
  return value;
}

}  // namespace stagectl
