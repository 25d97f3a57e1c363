#include "stagectl/io/summary_report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string_view>
#include <utility>

#include "stagectl/config/derived.hpp"
#include "stagectl/control/feedforward.hpp"

namespace stagectl {

namespace {

using Json = nlohmann::ordered_json;

std::string format(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
std::string format(const char* fmt, ...) {
  char buf[512];
  va_list args;
  va_start(args, fmt);
  const int n = std::vsnprintf(buf, sizeof buf, fmt, args);
  va_end(args);
  return std::string(buf, static_cast<std::size_t>(n < 0 ? 0 : std::min<int>(n, sizeof buf - 1)));
}

// At least three significant digits and no exponent in the range a length in nm takes (0.01 nm
// to 1 m: 0.0123, 1.23, 12.3, 123, 1234); outside it, %.3g.
std::string three_digits(double v) {
  const double a = std::fabs(v);
  if (!std::isfinite(v) || a == 0.0 || a < 0.01 || a >= 1e9) return format("%.3g", v);
  const int decimals = a >= 100 ? 0 : a >= 10 ? 1 : a >= 1 ? 2 : 3;
  return format("%.*f", decimals, v);
}

std::string nm(double metres) {
  return three_digits(metres * 1e9) + " nm";
}

// The bus the loop ran on: the interfaces, the frame format and the worst-case load per cycle.
std::string bus_line(const Json& summary, const ControllerConfig& config) {
  std::string bus;
  try {
    for (const BusBudget& b : bus_budgets(config)) {
      if (!bus.empty()) bus += ", ";
      bus += b.interface + format(" %.0f %%", b.load_worst * 100.0);
    }
    bus += config.can.fd ? " worst-case load (CAN FD)" : " worst-case load (CAN 2.0)";
  } catch (const std::invalid_argument&) {
    bus = config.can.interface;
  }
  if (summary.contains("clock")) {  // the daemon's
    const std::string clock = summary.at("clock").get<std::string>();
    return "bus      " + bus + "; clock " + clock +
           (clock == "encoder" ? " (lockstep with the drive)" : "");
  }
  const double delay = summary.at("plant").at("transport_delay_s").get<double>();
  return "bus      " + bus + "; simulated as " +
         (delay > 0.0 ? format("a %.1f us transport delay", delay * 1e6)
                      : std::string("no transport delay"));
}

// θ of the parameters that learned (without learning: the non-zero ones), each with θ*
// where the summary has it, in the JSON's names and units.
std::vector<std::string> theta_lines(const Json& summary, const ControllerConfig& config) {
  const Json& theta = summary.at("theta");
  const Json& units = summary.at("theta_units");
  const Json* optimal = summary.contains("theta_optimal") ? &summary.at("theta_optimal") : nullptr;
  const Json& learning = summary.at("learning");
  const bool learned = learning.at("enabled").get<bool>();
  std::vector<std::string> lines;
  std::string head = learned ? "θ learned" : "θ fixed (learning off)";
  if (learned && learning.at("frozen").get<bool>()) head += " (frozen)";
  if (learning.contains("converged_s") && learning.at("converged_s").is_number()) {  // sim's
    head += format(" (settled after %.2f s)", learning.at("converged_s").get<double>());
  }
  if (summary.contains("state")) {  // the daemon's: θ at start from the persisted state
    const Json& loaded = summary.at("state").at("loaded_from");
    if (loaded.is_string()) head += ", resumed from " + loaded.get<std::string>();
  }
  lines.push_back(head + (optimal != nullptr ? ", against the plant model's optimum θ*:" : ":"));
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const std::string name(kBasisNames[i]);
    if (!theta.contains(name)) continue;  // not in use (listed_bases): 0, not learned
    const double value = theta.at(name).get<double>();
    if (learned ? !config.learning.learn[i] : value == 0.0) continue;
    std::string line = format("  %-13s %-11.4g %-9s", name.c_str(), value,
                              units.at(name).get<std::string>().c_str());
    if (optimal != nullptr) {
      const double star = optimal->at(name).get<double>();
      line += format("  θ* %-11.4g", star);
      if (star != 0.0) line += format(" (%.2g %% off)", std::fabs(value / star - 1.0) * 100.0);
    }
    if (learned && learning.contains("excitation")) {
      // The excitation rule held it in every solved window: the moves never excited it, and
      // its θ is the one it started from (docs/learning.md, 4.2 "Excitation").
      const Json& held = learning.at("excitation").at("held");
      if (std::find(held.begin(), held.end(), Json(name)) != held.end()) {
        line += "  held: not excited";
      }
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    lines.push_back(line);
  }
  if (lines.size() == 1) lines.back() += " all zero";
  return lines;
}

std::string fault_line(const Json& summary) {
  const Json& safety = summary.at("safety");
  const std::string cause = safety.at("cause").get<std::string>();
  std::string line = "faults   ";
  if (cause == "none") {
    line += "none";
  } else {
    line += cause + format(" at cycle %lld (%.4g %s), stop category %d",
                           static_cast<long long>(safety.at("trip_cycle").get<std::int64_t>()),
                           safety.at("trip_value").get<double>(),
                           safety.at("trip_value_unit").get<std::string>().c_str(),
                           safety.at("category").get<int>());
  }
  const Json& learning_fault = summary.at("learning").value("fault", Json());
  if (learning_fault.is_string()) line += "; learning: " + learning_fault.get<std::string>();
  return line;
}

// The files, grouped by folder in the order given: "DIR/ (a.json, b.csv)".
std::vector<std::string> file_lines(const std::vector<std::string>& written) {
  std::vector<std::pair<std::string, std::string>> folders;
  for (const std::string& file : written) {
    if (file.empty()) continue;
    const std::filesystem::path p = std::filesystem::absolute(file).lexically_normal();
    const std::string dir = p.parent_path().string();
    const std::string name = p.filename().string();
    bool found = false;
    for (auto& [d, names] : folders) {
      if (d != dir) continue;
      found = true;
      if (names.find(name) == std::string::npos) names += ", " + name;
    }
    if (!found) folders.emplace_back(dir, name);
  }
  std::vector<std::string> lines;
  for (const auto& [dir, names] : folders) {
    lines.push_back(std::string(lines.empty() ? "files    " : "         ") + dir + "/ (" + names +
                    ")");
  }
  if (lines.empty()) lines.emplace_back("files    none written");
  return lines;
}

}  // namespace

std::string summary_report(const Json& summary, const ControllerConfig& config,
                           const SummaryReportRun& run) {
  std::vector<std::string> lines;
  const double simulated = summary.at("simulated_s").get<double>();
  const double wall = summary.at("wall_s").get<double>();
  lines.push_back(run.program + ": " + summary.at("stop_reason").get<std::string>() +
                  format(" after %.3f s of stage time (%.2f s wall), %d Hz loop", simulated, wall,
                         static_cast<int>(summary.at("rate_hz").get<double>())));
  lines.push_back("ran      config " + summary.at("config").get<std::string>() + ", plant " +
                  (run.plant.empty() ? std::string("none (a real drive)") : run.plant));
  lines.push_back("         profile " +
                  (run.profile.empty() ? std::string("none (held)") : run.profile) +
                  format(", %d move%s", summary.at("moves").get<int>(),
                         summary.at("moves").get<int>() == 1 ? "" : "s"));
  lines.push_back(bus_line(summary, config));
  for (std::string& l : theta_lines(summary, config)) lines.push_back(std::move(l));

  const Json& error = summary.at("error");
  const double first = error.at("first10").at("rms_m").get<double>();
  const double last = error.at("last10").at("rms_m").get<double>();
  const int moves = summary.at("moves").get<int>();
  if (moves == 0) {
    lines.emplace_back("error    no move ended");
  } else if (moves <= 10) {  // the first and the last ten are the same moves
    lines.push_back(format("error    RMS during the %d move%s ", moves, moves == 1 ? "" : "s") +
                    nm(first));
  } else {
    std::string ratio;
    if (last > 0.0 && first > 0.0) {
      ratio = first >= last ? format(": %.3g x lower", first / last)
                            : format(": %.3g x higher", last / first);
    }
    lines.push_back("error    RMS during the first 10 moves " + nm(first) + ", the last 10 " +
                    nm(last) + ratio);
  }
  const Json& settle = summary.at("settle");
  const int windows = settle.at("windows").get<int>();
  // The window is the metrics' fixed [5, 15] ms after each move's end (session/metrics.hpp).
  if (windows == 0) {
    lines.emplace_back("settling none: no move's [5, 15] ms after its end was observed whole");
  } else {
    lines.push_back("settling peak-to-peak " + nm(settle.at("p2p_last100_m").get<double>()) +
                    format(" in [5, 15] ms after a move's end, median of the last %d move%s",
                           std::min(windows, 100), windows == 1 ? "" : "s"));
  }
  lines.push_back(fault_line(summary));

  std::vector<std::string> written = run.written;
  if (summary.contains("state")) {  // the daemon's learned state
    const Json& saved = summary.at("state").at("saved_to");
    if (saved.is_string()) written.push_back(saved.get<std::string>());
  }
  for (std::string& l : file_lines(written)) lines.push_back(std::move(l));

  if (lines.size() > static_cast<std::size_t>(kSummaryReportMaxLines)) {
    lines.resize(kSummaryReportMaxLines - 1);
    lines.emplace_back("         … (the rest: --json)");
  }
  std::string text;
  for (const std::string& l : lines) text += l + '\n';
  return text;
}

}  // namespace stagectl
