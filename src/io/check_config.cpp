#include "stagectl/io/check_config.hpp"

#include <exception>

#include "stagectl/io/config_loader.hpp"

namespace stagectl {

bool ConfigCheckReport::has_errors() const {
  for (const auto& d : diagnostics) {
    if (d.severity == ConfigDiagnostic::Severity::kError) return true;
  }
  return false;
}

bool ConfigCheckReport::has_warnings() const {
  for (const auto& d : diagnostics) {
    if (d.severity == ConfigDiagnostic::Severity::kWarning) return true;
  }
  return false;
}

int ConfigCheckReport::exit_code() const {
  if (has_errors()) return 2;
  return has_warnings() ? 1 : 0;
}

ConfigCheckReport check_config_file(const std::string& path) {
  ConfigCheckReport report;
  try {
    const ControllerConfig config = load_controller_config(path);
    if (!config.run_plant.empty())
      check_loop_stable(config, load_plant_config(config.run_plant), config.run_plant);
    if (!config.run_profile.empty()) load_profile(config.run_profile);
  } catch (const std::exception& e) {
    report.diagnostics.push_back({ConfigDiagnostic::Severity::kError, e.what()});
  }
  return report;
}

}  // namespace stagectl
