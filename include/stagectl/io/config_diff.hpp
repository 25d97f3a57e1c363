#pragma once
// What a reload changes (docs/reload.md): the keys two controller configurations differ in,
// split by the schema's Apply flag (stagectl/schema/field.hpp) into those a reload applies
// live and those that need a restart (the running configuration as YAML, `stagectl config`, is
// config_dump.hpp's). Not real-time code: allocates, may throw.

#include <string>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

struct ConfigChanges {
  // Key paths ("feedback.pid.kp", "feedback.notches[1].pole_damping", "feedback.notches" when
  // the list's length changed), in the order of config_diff (config_json.hpp).
  std::vector<std::string> live;     // applied by a reload
  std::vector<std::string> restart;  // refused live: they take effect at the next start
  bool empty() const { return live.empty() && restart.empty(); }
};

// The keys `loaded` changes against `running`.
ConfigChanges diff_config(const ControllerConfig& running, const ControllerConfig& loaded);

// The schema's flag of a key path (list indices allowed; a section's flag covers its keys).
// kRestart for a path the schema does not know.
schema::Apply key_apply(const std::string& path);
// Every key path of the controller file that a reload applies live (list elements as "[i]").
std::vector<std::string> live_keys();

// `running` with the live keys of `loaded` (what a reload applies); the rest stays.
ControllerConfig with_live_keys(const ControllerConfig& running, const ControllerConfig& loaded);

}  // namespace stagectl
