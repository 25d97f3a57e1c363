// stagectld: the stage-controller daemon (docs/daemon.md).
//   stagectld --config C.yaml [--profile P.yaml] [--plant P.yaml] [--run-forever]
//             [--no-realtime] [--tail S] [--fault-after-cycles K --fault
//             stop|corrupt|fault-bit|jitter]
// Plays the profile once the loop runs, then exits and prints a JSON summary on stdout
// (also on SIGTERM/SIGINT, after zero-force enable = 0 frames). Without a profile it holds
// the start position until stopped. `--plant` (and the fault options) are for
// `can.interface: virtual`, where the emulator runs as a thread on an in-process bus.
// Exit status: 0 the run ended (profile done or signal; the JSON tells the safety state),
// 2 bad arguments, configuration or start-up failure (message on stderr), 1 internal error.

#include <cstdio>
#include <exception>
#include <iostream>
#include <map>
#include <set>
#include <stdexcept>
#include <string>

#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/os/signals.hpp"

namespace {

using namespace stagectl;

const char* kUsage =
    "usage: stagectld --config C.yaml [--profile P.yaml] [--plant P.yaml] [--run-forever]\n"
    "                 [--no-realtime] [--tail S]\n"
    "                 [--fault-after-cycles K --fault stop|corrupt|fault-bit|jitter]\n";

using UsageError = CliUsageError;

std::map<std::string, std::string> parse(int argc, char** argv, std::set<std::string>& flags) {
  const std::set<std::string> options = {
      "--config", "--profile", "--plant", "--tail", "--fault-after-cycles", "--fault"};
  const std::set<std::string> known_flags = {"--run-forever", "--no-realtime", "--help"};
  std::map<std::string, std::string> values;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (known_flags.count(arg)) {
      flags.insert(arg);
    } else if (options.count(arg)) {
      if (i + 1 >= argc) throw UsageError(arg + " needs a value");
      values[arg] = argv[++i];
    } else {
      throw UsageError("unknown argument '" + arg + "'");
    }
  }
  return values;
}

}  // namespace

int main(int argc, char** argv) {
  std::set<std::string> flags;
  DaemonOptions options;
  std::unique_ptr<Daemon> daemon;
  try {
    auto values = parse(argc, argv, flags);
    if (flags.count("--help")) {
      std::cout << kUsage;
      return 0;
    }
    if (!values.count("--config")) throw UsageError("--config is required");
    options.config = load_controller_config(values.at("--config"));
    // The command line wins over the config's run: section.
    if (values.count("--profile")) {
      options.profile = load_profile(values.at("--profile"));
    } else if (!options.config.run_profile.empty()) {
      options.profile = load_profile(options.config.run_profile);
    }
    if (!values.count("--plant") && !options.config.run_plant.empty() &&
        options.config.can.interface == "virtual") {
      values["--plant"] = options.config.run_plant;
    }
    if (values.count("--plant")) {
      options.plant = load_plant_config(values.at("--plant"));
      check_loop_stable(options.config, *options.plant, values.at("--plant"));
    }
    if (values.count("--plant") && options.config.can.interface != "virtual") {
      std::cerr << "stagectld: note: --plant is used only with can.interface: virtual\n";
    }
    if (values.count("--tail")) {
      options.tail_s = parse_cli_number("--tail", values.at("--tail"), 0.0, 3600.0);
    }
    if (values.count("--fault-after-cycles")) {
      options.emulator_fault_after_cycles = static_cast<std::int64_t>(parse_cli_number(
          "--fault-after-cycles", values.at("--fault-after-cycles"), 0.0, 1e12, true));
      options.emulator_fault = EmulatorFault::kStop;
    }
    if (values.count("--fault"))
      options.emulator_fault = parse_emulator_fault(values.at("--fault"));
    options.run_forever = flags.count("--run-forever") > 0;
    options.apply_realtime = flags.count("--no-realtime") == 0;
    options.on_realtime_report = [](const RealtimeReport& report) {
      for (const auto& step : report.steps) {
        if (!step.ok) {
          std::cerr << "stagectld: real-time set-up FAILED: " << step.what << " (" << step.message
                    << ")\n  fix: " << step.fix << "\n";
        }
      }
    };
    install_signal_handlers();
    daemon = std::make_unique<Daemon>(options);
  } catch (const UsageError& e) {
    std::cerr << "stagectld: " << e.what() << "\n" << kUsage;
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "stagectld: " << e.what() << "\n";
    return 2;
  }

  try {
    const DaemonSummary summary = daemon->run(stop_flag());
    std::cout << daemon_summary_json(summary, options.config) << std::endl;
    if (summary.safety_trips > 0) {
      std::cerr << "stagectld: safe state entered at cycle " << summary.safety_trip_cycle
                << ", cause " << safety_cause_name(summary.safety_cause) << "\n";
    }
    return 0;
  } catch (const RealtimeError& e) {
    std::cerr << "stagectld: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "stagectld: internal error: " << e.what() << "\n";
    return 1;
  }
}
