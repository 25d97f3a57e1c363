#pragma once
// `stagectl check-config FILE`: everything start-up would check, without starting anything.
// A configuration it accepts never fails later at construction. Not real-time code.

#include <string>
#include <vector>

namespace stagectl {

struct ConfigDiagnostic {
  enum class Severity { kWarning, kError };
  Severity severity = Severity::kError;
  // "file:line:col: key.path: what is wrong (allowed …)".
  std::string message;
};

struct ConfigCheckReport {
  std::vector<ConfigDiagnostic> diagnostics;
  bool has_errors() const;
  bool has_warnings() const;
  // 0 clean, 1 warnings only, 2 errors.
  int exit_code() const;
};

// Loads the controller configuration at `path` (and the plant and profile its run: section
// names), validates it and constructs every component from it. Never throws.
ConfigCheckReport check_config_file(const std::string& path);

}  // namespace stagectl
