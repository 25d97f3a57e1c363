#pragma once
// Command-line conventions shared by stagectl, stagectld and stagectl-emu, on CLI11: every
// option takes `--opt value` and `--opt=value`; `--help` (per command) and `--version` print on
// stdout and exit 0; every usage error (unknown option, missing value, a number that is not
// finite, out of range or not whole where a count is expected) exits 2 with a message that
// names the option. Start-up code only (not for the real-time thread): it allocates and logs.

#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>

namespace stagectl {

// Exit status of every binary for bad input: arguments, files, start-up.
inline constexpr int kExitBadInput = 2;

// A usage error found after parsing (a combination of options, or a value that only the
// loaded configuration can refuse). Reported like a parse error: exit status 2.
struct CliUsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Accepts a finite number in [min, max], whole where `whole` (a count), and rewrites the
// option's text so that CLI11's own conversion cannot differ from the number checked: a
// count as its decimal digits, any other number as its exact hexadecimal form (CLI11 reads
// floating point through strtold, whose rounding to double may differ from strtod's).
// Apply with Option::transform (Option::check discards the rewrite).
// A bound left at its default leaves that side open.
inline CLI::Validator cli_number(double min = -std::numeric_limits<double>::max(),
                                 double max = std::numeric_limits<double>::max(),
                                 bool whole = false) {
  const auto format = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return std::string(buf);
  };
  const bool no_min = min == -std::numeric_limits<double>::max();
  const bool no_max = max == std::numeric_limits<double>::max();
  std::string range = " in [" + format(min) + ", " + format(max) + "]";
  if (no_min && no_max) {
    range.clear();
  } else if (no_max) {
    range = " >= " + format(min);
  } else if (no_min) {
    range = " <= " + format(max);
  }
  const std::string allowed = std::string(whole ? "a whole number" : "a finite number") + range;
  return CLI::Validator(
      [=](std::string& text) -> std::string {
        char* end = nullptr;
        errno = 0;
        const double v = text.empty() ? NAN : std::strtod(text.c_str(), &end);
        const bool ok = !text.empty() && end == text.c_str() + text.size() && errno == 0 &&
                        std::isfinite(v) && v >= min && v <= max && (!whole || v == std::floor(v));
        if (!ok) return "'" + text + "' is not allowed (must be " + allowed + ")";
        char buf[48];
        if (whole) {
          std::snprintf(buf, sizeof buf, "%.0f", v);
        } else {
          std::snprintf(buf, sizeof buf, "%a", v);
        }
        text = buf;
        return {};
      },
      std::string(whole ? "whole" : "finite") + range);
}

// The subcommands the parser has entered, e.g. "plan" ("" for none), to name them in messages.
inline std::string cli_subcommand_path(const CLI::App& app) {
  std::string path;
  const CLI::App* at = &app;
  while (at != nullptr) {
    const auto subs = at->get_subcommands();
    at = subs.empty() ? nullptr : subs.front();
    if (at != nullptr) path += (path.empty() ? "" : " ") + at->get_name();
  }
  return path;
}

// Parses the command line. Returns the exit status when the program must stop now (0 after
// --help or --version; kExitBadInput after a usage error, logged with the option it names
// and where to find the allowed ones), std::nullopt to go on.
inline std::optional<int> cli_parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {  // --help, --version
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // The logger's name is the program's: the message adds only the subcommand.
    const std::string sub = cli_subcommand_path(app);
    const std::string command = sub.empty() ? app.get_name() : app.get_name() + " " + sub;
    spdlog::error("{}{}{} (run '{} --help' for the options)", sub, sub.empty() ? "" : ": ",
                  e.what(), command);
    return kExitBadInput;
  }
  return std::nullopt;
}

}  // namespace stagectl
