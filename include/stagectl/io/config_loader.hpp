#pragma once
// YAML → typed configuration, once, at start-up (never on the real-time thread).
// Every error names the file, line and column, the key path and what is allowed.
// Unknown keys are errors.

#include <stdexcept>
#include <string>

#include "stagectl/config/config.hpp"

namespace stagectl {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Each throws ConfigError. The controller config is also checked for Assumption 2 of van
// Keulen et al.: its feedback must stabilise its own rigid-body model (m̂, ζ̂).
ControllerConfig load_controller_config(const std::string& path);
ControllerConfig parse_controller_config(const std::string& yaml_text,
                                         const std::string& source_name = "<string>");
PlantParams load_plant_config(const std::string& path);
PlantParams parse_plant_config(const std::string& yaml_text,
                               const std::string& source_name = "<string>");
ProfileSpec load_profile(const std::string& path);
ProfileSpec parse_profile(const std::string& yaml_text,
                          const std::string& source_name = "<string>");

// Refuses (ConfigError) a controller whose sampled loop is unstable with the given plant.
void check_loop_stable(const ControllerConfig& config, const PlantParams& plant,
                       const std::string& plant_source);

}  // namespace stagectl
